"""The MAVLink router (tricopter_gcs.link.router): one owner of a serial port (a real pseudo-terminal here),
whole frames to every local UDP endpoint, whole frames back, never two clients' frames interleaved, a clean
stop. Real MAVLink bytes from pymavlink throughout; a PX4-semantics parameter server behind the pty."""
from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

import pytest

from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import PX4ParamServer
from tricopter_gcs.errors import InputError
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.link.param_pull import pull
from tricopter_gcs.link.param_wire import ParamCodec, param_value_raw
from tricopter_gcs.link.router import FrameSplitter, Router, needs_router, parse_forward

HB = dict(type=15, autopilot=12, base_mode=29, custom_mode=0, system_status=3, mavlink_version=3)


def _pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def _read_all(fd: int, quiet_s: float = 0.3, limit_s: float = 5.0) -> bytes:
    """Everything readable from ``fd`` until it has been quiet for ``quiet_s``."""
    out = bytearray()
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        r, _, _ = select.select([fd], [], [], quiet_s)
        if not r:
            break
        out += os.read(fd, 65536)
    return bytes(out)


def _listener() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


# ---------------------------------------------------------------------------------------------- framing
def test_splitter_finds_whole_frames_across_reads_and_through_noise():
    c = MavCodec(1, 1)
    frames = [c.encode("HEARTBEAT", **HB), c.encode("PARAM_VALUE", param_id=b"MC_ROLL_P", param_value=6.5,
                                                       param_type=9, param_count=882, param_index=3),
              c.encode("STATUSTEXT", severity=6, text=b"x" * 50)]
    v1 = bytes(frames[0])  # a MAVLink 1 frame too (PX4 answers v1 to a v1 GCS)
    from pymavlink.dialects.v10 import common as m1

    mv1 = m1.MAVLink(None, srcSystem=1, srcComponent=1)
    v1 = m1.MAVLink_heartbeat_message(**HB).pack(mv1)
    noise = b"\x00\xfd\x07\x55\xfe"  # start bytes that begin no valid frame
    stream = noise + frames[0] + frames[1] + v1 + b"\x13\x37" + frames[2]
    sp = FrameSplitter()
    got = []
    for k in range(0, len(stream), 7):  # seven bytes a read: every frame is split across reads
        got += sp.feed(stream[k:k + 7])
    assert got == [frames[0], frames[1], v1, frames[2]]
    assert sp.bad_bytes == len(noise) + 2


def test_splitter_drops_a_frame_with_a_bad_crc():
    c = MavCodec(1, 1)
    good = c.encode("HEARTBEAT", **HB)
    bad = bytearray(c.encode("HEARTBEAT", **HB))
    bad[-1] ^= 0xFF
    sp = FrameSplitter()
    assert sp.feed(bytes(bad) + good) == [good]
    assert sp.bad_bytes == len(bad)


def test_splitter_passes_signed_frames_whole():
    c = MavCodec(1, 1, signing_key=bytes(range(32)))
    f = c.encode("HEARTBEAT", **HB)
    assert f[2] & 1 and len(f) == 12 + 9 + 13
    assert FrameSplitter().feed(f + f) == [f, f]


@pytest.mark.parametrize("bad", ["udp:127.0.0.1", "tcp:127.0.0.1:5760", "udp:127.0.0.1:0", "udp::14550",
                                 "udp:host:port"])
def test_bad_forward_is_input_error_naming_it(bad):
    with pytest.raises(InputError, match="--forward"):
        parse_forward(bad)


def test_needs_router():
    assert needs_router("serial:/dev/ttyACM0:57600")
    assert needs_router("/dev/ttyUSB0")
    assert not needs_router("udpin:0.0.0.0:14550")
    assert needs_router("udpin:0.0.0.0:14550", ["udp:127.0.0.1:14551"])
    assert not needs_router(None) and not needs_router("none")


# ---------------------------------------------------------------------------------------------- over a pty
def test_vehicle_frames_reach_every_endpoint_and_theirs_reach_the_port():
    master, slave, dev = _pty()
    mavsdk_side, qgc = _listener(), _listener()
    r = Router(f"serial:{dev}:57600", forwards=[f"udp:127.0.0.1:{qgc.getsockname()[1]}"])
    # stand in for MAVSDK on its URL: bind the port the router sends to
    port = int(r.mavsdk_url.rsplit(":", 1)[1])
    mavsdk_side.close()
    mavsdk_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mavsdk_side.bind(("127.0.0.1", port))
    mavsdk_side.settimeout(2.0)
    veh = MavCodec(1, 1)
    try:
        r.start()
        hb = veh.encode("HEARTBEAT", **HB)
        stop = threading.Event()

        def beat():
            while not stop.is_set():
                os.write(master, hb)
                time.sleep(0.05)

        th = threading.Thread(target=beat, daemon=True)
        th.start()
        try:
            assert mavsdk_side.recvfrom(1024)[0] == hb   # one frame per datagram
            assert qgc.recvfrom(1024)[0] == hb
            with open_link(r.link_url, heartbeat_timeout_s=3.0) as link:   # the parameter link's endpoint
                assert (link.target_system, link.target_component) == (1, 1)
                link.send("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id=b"MC_ROLL_P",
                          param_index=-1)
            gcs = MavCodec(255, 0)
            mavsdk_frame = gcs.encode("COMMAND_LONG", target_system=1, target_component=1, command=511,
                                      confirmation=0, param1=30, param2=20000, param3=0, param4=0, param5=0,
                                      param6=0, param7=0)
            mavsdk_side.sendto(mavsdk_frame, r.endpoints[0].sock.getsockname())
            qgc_frame = gcs.encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                                   mavlink_version=3)
            qgc.sendto(qgc_frame, r.endpoints[2].sock.getsockname())
        finally:
            stop.set()
            th.join(2)
        back = _read_all(master)
        sp = FrameSplitter()
        frames = sp.feed(back)
        assert sp.bad_bytes == 0 and not sp._buf
        ids = [(f[5], f[7] | f[8] << 8) for f in frames]   # (source system, message id)
        assert (255, 20) in ids            # the link's PARAM_REQUEST_READ
        assert mavsdk_frame in frames      # MAVSDK's command, byte for byte
        assert qgc_frame in frames         # and the forward listener's (QGroundControl's heartbeat)
        st = r.stats()
        assert st["frames_from_vehicle"] >= 2 and st["bad_bytes"] == 0 and st["error"] is None
    finally:
        r.stop()
        for s in (mavsdk_side, qgc):
            s.close()
        os.close(master)
        os.close(slave)


def test_two_clients_flooding_a_full_port_never_interleave_frames():
    """Two endpoints each send 300 frames of 200+ bytes at once while nobody reads the pty: the kernel takes
    frames in part and the rest waits. Read back, every byte belongs to a whole frame, each client's in order."""
    master, slave, dev = _pty()
    r = Router(f"serial:{dev}:921600", mavsdk=True, link=True)
    r.max_pending_bytes = 10 ** 7   # keep every frame: this test is about order, not the drop limit
    clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    n = 300
    try:
        r.start()
        for c in clients:
            c.bind(("127.0.0.1", 0))

        def flood(k: int) -> None:
            codec = MavCodec(200 + k, 1)
            dest = r.endpoints[k].sock.getsockname()
            for i in range(n):
                clients[k].sendto(codec.encode("STATUSTEXT", severity=6, text=(f"{k}:{i:04d}:" + "z" * 40).encode())
                                  + codec.encode("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=1,
                                                 target_component=1, payload=[k] * 251), dest)

        ths = [threading.Thread(target=flood, args=(k,)) for k in range(2)]
        for t in ths:
            t.start()
        for t in ths:
            t.join()
        time.sleep(0.5)   # the port has been full; now read it all
        back = _read_all(master, quiet_s=0.5, limit_s=20.0)
        sp = FrameSplitter()
        frames = sp.feed(back)
        assert sp.bad_bytes == 0 and not sp._buf, "a partial frame was interleaved with another"
        assert len(frames) == 4 * n and r.frames_dropped == 0
        for k in range(2):
            seqs = [f[4] for f in frames if f[5] == 200 + k]
            assert seqs == [i % 256 for i in range(2 * n)]
        assert r.stats()["bytes_to_vehicle"] == len(back)
    finally:
        r.stop()
        for c in clients:
            c.close()
        os.close(master)
        os.close(slave)


class _PtyVehicle:
    """A PX4-semantics parameter server on the master side of a pty (heartbeats at 20 Hz)."""

    def __init__(self, master: int) -> None:
        self.master = master
        self.server = PX4ParamServer(default_px4_params())
        self.codec = ParamCodec(1, 1)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        t0, next_hb = time.monotonic(), 0.0
        while not self.stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.01)
            data = os.read(self.master, 4096) if r else b""
            now = time.monotonic() - t0
            out = []
            for m in self.codec.parse(data) if data else []:
                raw = param_value_raw(m) if m.get_type() == "PARAM_SET" else None
                out += self.server.handle(m, now, raw_value=raw)
            out += self.server.poll(now)
            if now >= next_hb:
                next_hb = now + 0.05
                out_b = self.codec.encode("HEARTBEAT", **HB)
                os.write(self.master, out_b)
            for o in out:
                os.write(self.master, self.codec.encode(o.name, **o.fields))


def test_a_parameter_pull_through_the_router_while_mavsdk_side_and_forward_listen():
    master, slave, dev = _pty()
    qgc = _listener()
    v = _PtyVehicle(master)
    r = Router(f"serial:{dev}:115200", forwards=[f"udp:127.0.0.1:{qgc.getsockname()[1]}"]).start()
    try:
        with open_link(r.link_url, heartbeat_timeout_s=3.0) as link:
            rep = pull(link)
        assert len(rep.params) == rep.param_count > 1000 and rep.n_rerequested == 0
        seen = set()
        qgc.setblocking(False)
        while True:   # what has queued at the listener during the pull
            try:
                seen.add(qgc.recvfrom(1024)[0][7])
            except BlockingIOError:
                break
        assert 0 in seen and 22 in seen   # the listener watched heartbeats and the PARAM_VALUEs go by
    finally:
        r.stop()
        v.stop.set()
        v.thread.join(2)
        qgc.close()
        os.close(master)
        os.close(slave)


def test_stop_is_clean_and_frees_the_port():
    master, slave, dev = _pty()
    r = Router(f"serial:{dev}:57600").start()
    socks = [e.sock for e in r.endpoints]
    t0 = time.monotonic()
    r.stop()
    assert time.monotonic() - t0 < 1.5
    assert not r.alive and all(s.fileno() == -1 for s in socks)
    # the port is closed: opening it again works, and a new router runs on it
    r2 = Router(f"serial:{dev}:57600").start()
    assert r2.alive
    r2.stop()
    os.close(master)
    os.close(slave)


def test_an_unplugged_port_stops_the_router_with_the_reason():
    master, slave, dev = _pty()
    r = Router(f"serial:{dev}:57600").start()
    os.close(master)   # the far side goes: reads on the pty fail (EIO), as an unplugged USB port's do
    os.close(slave)
    deadline = time.monotonic() + 3.0
    while r.alive and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not r.alive and r.error is not None and "unplugged" in r.error
    r.stop()


def test_a_udpout_vehicle_is_greeted_and_then_served_like_a_serial_one():
    """``--url udpout:HOST:PORT``: the vehicle sends only to a ground station it has heard, so the router
    greets it with a heartbeat until it answers; then the parameter link works through the router."""
    from harness.param_vehicle import vehicle

    with vehicle() as v:   # a PX4-semantics parameter server that answers whoever sent last
        r = Router(v.url, mavsdk=False).start()   # udpout:127.0.0.1:PORT
        try:
            with open_link(r.link_url, heartbeat_timeout_s=5.0) as link:
                rep = pull(link)
            assert len(rep.params) == rep.param_count > 1000
        finally:
            r.stop()
