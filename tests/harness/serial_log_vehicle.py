"""A vehicle on a serial line that sends LOG_DATA blindly, as PX4 SITL does: the reference vehicle's log server
(PX4's mavlink_log_handler behaviour) over a folder of ULog files, on the vehicle's end of a
:class:`~harness.serial_link.ThrottledLine`.

PX4 built for Linux cannot see a serial port's free transmit space (``Mavlink::get_free_tx_buf`` returns a
constant), so its log handler writes up to 256 kB of LOG_DATA per loop iteration, whatever the line carries;
the line's transmit buffer keeps what fits and drops the rest. This vehicle does the same: every
``loop_s`` it writes every chunk of the request in progress (up to ``MAX_BYTES_PER_LOOP``) into the pty at
once, a HEARTBEAT every second and, with ``stream_B_s``, ATTITUDE messages at that many bytes per second
(PX4's own streams: 2880 B/s in Config mode at 57600 baud). Not a test module.
"""
from __future__ import annotations

import contextlib
import os
import select
import threading
import time
from pathlib import Path
from typing import Iterator

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.vehicle.log_server import LOG_DATA_CHUNK, LogServer

#: PX4's MavlinkLogHandler::send: at most this many bytes of LOG_DATA per call
MAX_BYTES_PER_LOOP = 256 * 1024


class SerialLogVehicle:
    def __init__(self, device: str, log_root: Path, stream_B_s: float = 0.0, loop_s: float = 0.005) -> None:
        self.device, self.log_root, self.stream_B_s, self.loop_s = device, Path(log_root), stream_B_s, loop_s
        self.stop = threading.Event()
        self.sent_chunks = 0   # LOG_DATA written
        self.sent_frames = 0   # every message written
        self.requests: list[tuple[int, int]] = []   # (ofs, count) of every LOG_REQUEST_DATA
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        srv = LogServer(self.log_root, burst=MAX_BYTES_PER_LOOP // LOG_DATA_CHUNK)

        def write(data: bytes) -> None:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]

        def send(name: str, fields: dict) -> None:
            write(getattr(mav, name.lower() + "_encode")(**fields).pack(mav))
            self.sent_frames += 1

        next_hb, t_stream = 0.0, time.monotonic()
        att = mav.attitude_encode(0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
        att_len = len(att.pack(mav))
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                if now >= next_hb:
                    next_hb = now + 1.0
                    send("HEARTBEAT", dict(type=mavlink.MAV_TYPE_TRICOPTER, autopilot=mavlink.MAV_AUTOPILOT_PX4,
                                           base_mode=0, custom_mode=0, system_status=3))
                n_att = int((now - t_stream) * self.stream_B_s / att_len)
                if n_att:
                    t_stream += n_att * att_len / self.stream_B_s
                    write(b"".join(att.pack(mav) for _ in range(n_att)))
                    self.sent_frames += n_att
                r, _, _ = select.select([fd], [], [], self.loop_s)
                if r:
                    for m in mav.parse_buffer(os.read(fd, 4096)) or []:
                        if m.get_type() == "LOG_REQUEST_DATA":
                            self.requests.append((int(m.ofs), int(m.count)))
                        for name, fields in srv.handle(m):
                            send(name, fields)
                out = srv.pump()   # the whole request, as fast as the loop runs (no free-space check)
                if out:
                    write(b"".join(getattr(mav, n.lower() + "_encode")(**f).pack(mav) for n, f in out))
                    self.sent_chunks += len(out)
                    self.sent_frames += len(out)
        finally:
            srv.close()
            os.close(fd)

    def start(self) -> "SerialLogVehicle":
        self._t.start()
        return self

    def close(self) -> None:
        self.stop.set()
        self._t.join(timeout=5)


@contextlib.contextmanager
def serial_log_vehicle(device: str, log_root: Path, stream_B_s: float = 0.0) -> Iterator[SerialLogVehicle]:
    """Serve the logs under ``log_root`` (``<date>/<time>.ulg``) on the pty ``device``."""
    v = SerialLogVehicle(device, log_root, stream_B_s).start()
    try:
        yield v
    finally:
        v.close()
