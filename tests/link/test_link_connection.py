"""The connection layer: URL forms, heartbeat wait, target choice, MAVLink 2 on the wire, signing, and every
transport against a PX4-semantics vehicle (UDP both ways, TCP, a serial pty)."""
from __future__ import annotations

import os
import select
import socket
import threading
import time

import pytest

from harness.param_vehicle import link_to, vehicle
from sitl_bridge.vehicle.param_server import PX4ParamServer
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.link.connection import load_signing_key, open_link
from tricopter_gcs.link.url import Endpoint, parse_url
from tricopter_gcs.link.param_pull import read_params
from tricopter_gcs.link.param_wire import ParamCodec, param_value_raw

PARAMS = default_px4_params()


@pytest.mark.parametrize("url, ep", [
    ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
    ("udpout:127.0.0.1:18570", Endpoint("udpout", "127.0.0.1", 18570)),
    ("tcp:localhost:5760", Endpoint("tcp", "localhost", 5760)),
    ("serial:/dev/ttyACM0:57600", Endpoint("serial", device="/dev/ttyACM0", baud=57600)),
    ("serial:/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0", Endpoint("serial", device="/dev/ttyACM0", baud=57600)),
    ("/dev/ttyACM0:921600", Endpoint("serial", device="/dev/ttyACM0", baud=921600)),
])
def test_parse_url(url, ep):
    assert parse_url(url) == ep


@pytest.mark.parametrize("bad", ["udpin:0.0.0.0", "udpin:0.0.0.0:port", "ftp:host:1", "14550", "udpout:h:70000"])
def test_parse_url_rejects(bad):
    with pytest.raises(InputError, match="--url"):
        parse_url(bad)


def test_no_vehicle_is_a_link_error_after_the_timeout():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port where nobody answers
    port = s.getsockname()[1]
    try:
        t0 = time.monotonic()
        with pytest.raises(LinkError, match="no heartbeat"):
            open_link(f"udpout:127.0.0.1:{port}", heartbeat_timeout_s=0.3)
        assert 0.25 < time.monotonic() - t0 < 3.0
    finally:
        s.close()


def test_give_up_ends_the_heartbeat_wait_with_its_reason():
    """A start-up whose vehicle process has exited stops waiting at once (issue 27: start-up failures are
    fast), with the reason; while give_up says nothing the wait runs to its timeout."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    asked = []

    def give_up():
        asked.append(time.monotonic())
        return "PX4 exited (exit code 1)" if len(asked) >= 3 else None

    try:
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=r"stopped waiting for a heartbeat: PX4 exited \(exit code 1\)"):
            open_link(f"udpout:127.0.0.1:{port}", heartbeat_timeout_s=60.0, give_up=give_up)
        assert len(asked) == 3 and time.monotonic() - t0 < 30.0  # asked every 0.5 s, not after the 60 s
        with pytest.raises(LinkError, match="no heartbeat from vehicle within 0.6 s"):
            open_link(f"udpout:127.0.0.1:{port}", heartbeat_timeout_s=0.6, give_up=lambda: None)
    finally:
        s.close()


def test_udpin_waits_for_the_vehicle_and_speaks_mavlink2():
    # the GCS listens (PX4 sends to 14550); a raw socket plays the vehicle and records what comes back
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", 0))
    codec = ParamCodec(7, 1)
    gcs_hb = ParamCodec(200, 190).encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                                         system_status=4, mavlink_version=3)
    stop = threading.Event()

    def beat():
        while not stop.is_set():
            veh.sendto(gcs_hb, ("127.0.0.1", port))  # another GCS on the network: must not be picked
            veh.sendto(codec.encode("HEARTBEAT", type=15, autopilot=12, base_mode=29, custom_mode=0,
                                    system_status=3, mavlink_version=3), ("127.0.0.1", port))
            time.sleep(0.05)

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        with open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=3) as link:
            assert (link.target_system, link.target_component, link.autopilot, link.vehicle_type) == (7, 1, 12, 15)
            link.send("PARAM_REQUEST_LIST", target_system=7, target_component=1)
            frames = []
            deadline = time.monotonic() + 2
            while time.monotonic() < deadline and len(frames) < 1:
                r, _, _ = select.select([veh], [], [], 0.1)
                if r:
                    data = veh.recv(65535)
                    frames.append(data)
            assert frames and all(f[0] == 0xFD for f in frames)  # MAVLink 2, whatever MAVLINK20 says
            msgs = ParamCodec(7, 1).parse(b"".join(frames))
            assert {m.get_srcSystem() for m in msgs} == {255} and {m.get_srcComponent() for m in msgs} == {190}
    finally:
        stop.set()
        th.join()
        veh.close()


def test_target_system_option_picks_the_right_vehicle():
    with vehicle(system_id=1) as a, vehicle(system_id=2) as b:
        with link_to(b.url, target_system=2) as link:
            assert link.target_system == 2
        with pytest.raises(LinkError):
            open_link(a.url, target_system=2, heartbeat_timeout_s=0.3)


@pytest.mark.parametrize("target", [1, 2])
def test_two_autopilots_on_one_udpin_port(target):
    """Two PX4s sending to the same GCS port (as every PX4 SITL instance sends to 14550), each from its own
    address: with --target-system N the link picks N and its requests reach N's address with target N."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    socks = {}
    for sysid in (1, 2):
        socks[sysid] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        socks[sysid].bind(("127.0.0.1", 0))
    hbs = {sysid: ParamCodec(sysid, 1).encode("HEARTBEAT", type=15, autopilot=12, base_mode=29, custom_mode=0,
                                             system_status=3, mavlink_version=3) for sysid in (1, 2)}
    stop = threading.Event()

    def beat():
        while not stop.is_set():
            for sysid in (1, 2):  # both, the other one last half of the time
                socks[sysid].sendto(hbs[sysid], ("127.0.0.1", port))
            for sysid in (2, 1):
                socks[sysid].sendto(hbs[sysid], ("127.0.0.1", port))
            time.sleep(0.02)

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        with open_link(f"udpin:127.0.0.1:{port}", target_system=target, heartbeat_timeout_s=3) as link:
            assert link.target_system == target
            for _ in range(5):
                # read for a while (both systems' heartbeats, either one last), then ask
                assert link.recv(types={"NO_SUCH_MESSAGE"}, timeout_s=0.05) is None
                link.send("PARAM_REQUEST_READ", target_system=link.target_system,
                          target_component=link.target_component, param_id="SYS_AUTOSTART", param_index=-1)
            got = {}
            for sysid, sk in socks.items():
                data = b""
                while select.select([sk], [], [], 0.2)[0]:
                    data += sk.recv(65535)
                got[sysid] = [m for m in ParamCodec(sysid, 1).parse(data) if m.get_type() == "PARAM_REQUEST_READ"]
            assert len(got[target]) == 5, {k: len(v) for k, v in got.items()}
            assert all(m.target_system == target for m in got[target])
            assert got[3 - target] == []
    finally:
        stop.set()
        th.join()
        for sk in socks.values():
            sk.close()


class _StreamVehicle:
    """The parameter server behind a byte stream (TCP socket or the master side of a pty)."""

    def __init__(self, read, write):
        self.read, self.write = read, write
        self.server = PX4ParamServer(PARAMS)
        self.codec = ParamCodec(1, 1)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        t0 = time.monotonic()
        next_hb = 0.0
        while not self.stop.is_set():
            data = self.read(0.01)
            now = time.monotonic() - t0
            out = []
            for m in self.codec.parse(data) if data else []:
                raw = param_value_raw(m) if m.get_type() == "PARAM_SET" else None
                out += self.server.handle(m, now, raw_value=raw)
            out += self.server.poll(now)
            if now >= next_hb:
                next_hb = now + 0.05
                self.write(self.codec.encode("HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=0,
                                             system_status=3, mavlink_version=3))
            for o in out:
                self.write(self.codec.encode(o.name, **o.fields))


def test_tcp_transport():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    holder = {}

    def accept():
        conn, _ = srv.accept()
        holder["conn"] = conn

        def read(t):
            r, _, _ = select.select([conn], [], [], t)
            return conn.recv(65535) if r else b""

        v = _StreamVehicle(read, conn.sendall)
        holder["v"] = v
        v._run()

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        with link_to(f"tcp:127.0.0.1:{port}") as link:
            got, missing = read_params(link, ["SYS_AUTOSTART", "MC_ROLLRATE_P"])
            assert got["SYS_AUTOSTART"].value == 10016 and not missing
    finally:
        if "v" in holder:
            holder["v"].stop.set()
        th.join(timeout=5)
        holder.get("conn") and holder["conn"].close()
        srv.close()


def test_serial_transport_over_a_pty():
    master, slave = os.openpty()
    dev = os.ttyname(slave)

    def read(t):
        r, _, _ = select.select([master], [], [], t)
        return os.read(master, 4096) if r else b""

    v = _StreamVehicle(read, lambda b: os.write(master, b))
    v.thread.start()
    try:
        with link_to(f"serial:{dev}:115200") as link:
            got, _ = read_params(link, ["CA_ROTOR_COUNT"])
            assert got["CA_ROTOR_COUNT"].value == 4
        with link_to(dev) as link:  # bare device path, default baud
            assert link.target_system == 1
    finally:
        v.stop.set()
        v.thread.join(timeout=5)
        os.close(master)
        os.close(slave)


def test_signing(tmp_path):
    key = bytes(range(32))
    key_file = tmp_path / "key.hex"
    key_file.write_text(key.hex() + "\n")
    assert load_signing_key(key_file) == key
    (tmp_path / "raw.key").write_bytes(key)
    assert load_signing_key(tmp_path / "raw.key") == key
    (tmp_path / "short.key").write_bytes(b"123")
    with pytest.raises(InputError, match="32 raw bytes"):
        load_signing_key(tmp_path / "short.key")
    with vehicle(signing_key=key) as r:
        with link_to(r.url, signing_key_file=key_file) as link:
            got, _ = read_params(link, ["SYS_AUTOSTART"])
            assert got["SYS_AUTOSTART"].value == 10016
        wrong = tmp_path / "wrong.key"
        wrong.write_bytes(bytes(32))
        with pytest.raises(LinkError, match="no heartbeat"):  # the vehicle's signatures do not verify
            open_link(r.url, signing_key_file=wrong, heartbeat_timeout_s=0.3)
        with link_to(r.url) as link:  # unsigned: heartbeats are heard, but the vehicle refuses our requests
            got, missing = read_params(link, ["SYS_AUTOSTART"], attempts=2)
            assert not got and missing == ("SYS_AUTOSTART",)


def test_recv_of_one_type_steps_over_the_rest_and_still_hears_the_vehicle():
    """`recv(types=...)` over real UDP: the wanted frames come in order, the telemetry between them is stepped
    over undecoded, and a vehicle that sends only unwanted frames still counts as heard (``last_rx_s``)."""
    from harness.udp_ports import free_udp_port
    port = free_udp_port()
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", 0))
    codec = ParamCodec(7, 1)
    hb = codec.encode("HEARTBEAT", type=15, autopilot=12, base_mode=29, custom_mode=0, system_status=3,
                      mavlink_version=3)

    def attitude(k):
        return codec.encode("ATTITUDE", time_boot_ms=k, roll=0, pitch=0, yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0)

    stop = threading.Event()

    def beat():
        while not stop.is_set():
            veh.sendto(hb, ("127.0.0.1", port))
            time.sleep(0.05)

    th = threading.Thread(target=beat, daemon=True)
    th.start()
    try:
        with open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=3) as link:
            stop.set()
            th.join()
            for k in range(5):
                veh.sendto(attitude(k) + codec.encode("LOG_DATA", id=0, ofs=90 * k, count=90, data=[k] * 90)
                           + attitude(k), ("127.0.0.1", port))
            got = [link.recv(types={"LOG_DATA"}, timeout_s=2.0) for _ in range(5)]
            assert [m.ofs for m in got] == [0, 90, 180, 270, 360] and got[4].data[0] == 4
            assert link.codec.frames_skipped >= 10
            before = link.last_rx_s
            time.sleep(0.05)
            veh.sendto(attitude(9), ("127.0.0.1", port))
            assert link.recv(types={"PARAM_VALUE"}, timeout_s=0.3) is None
            assert link.last_rx_s > before  # heard, though nothing of it was decoded
    finally:
        stop.set()
        th.join()
        veh.close()
