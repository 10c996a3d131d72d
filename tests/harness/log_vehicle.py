"""A scripted vehicle that serves flight logs over the MAVLink log protocol: real MAVLink 2 bytes on loopback
UDP, the reference vehicle's log server (PX4's mavlink_log_handler behaviour) over a folder of ULog files.

It sends its heartbeats to 127.0.0.1:PORT, as PX4 SITL instance N sends them to the ground port 14550+N, so
a tool listening there (``--instance N``, ``udpin:127.0.0.1:PORT``) finds it.
"""
from __future__ import annotations

import contextlib
import socket
import threading
import time
from pathlib import Path
from typing import Iterator

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.vehicle.log_server import LogServer


def put_log(root: Path, name: str, data: bytes) -> Path:
    """``data`` as a log file where PX4 keeps logs (``log/<date>/<time>.ulg`` under ``root``)."""
    d = root / "log" / "2026-12-18"
    d.mkdir(parents=True, exist_ok=True)
    p = d / name
    p.write_bytes(data)
    return p


class _Vehicle:
    def __init__(self, port: int, root: Path, quiet_after: int | None) -> None:
        self.port, self.root, self.quiet_after = port, root, quiet_after
        self.stop = threading.Event()
        self.sent = 0
        self.requests: list[tuple[int, int]] = []  # (ofs, count) of every LOG_REQUEST_DATA

    def run(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.002)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        srv = LogServer(self.root / "log", burst=16)
        next_hb = 0.0
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                if now >= next_hb:
                    next_hb = now + 0.2
                    s.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                  3).pack(mav), ("127.0.0.1", self.port))
                try:
                    data, addr = s.recvfrom(4096)
                    for m in mav.parse_buffer(data) or []:
                        if m.get_type() == "LOG_REQUEST_DATA":
                            self.requests.append((int(m.ofs), int(m.count)))
                        for name, fields in srv.handle(m):
                            s.sendto(getattr(mav, name.lower() + "_encode")(**fields).pack(mav), addr)
                except socket.timeout:
                    pass
                if self.quiet_after is None or self.sent < self.quiet_after:
                    for name, fields in srv.pump():
                        s.sendto(getattr(mav, name.lower() + "_encode")(**fields).pack(mav), ("127.0.0.1", self.port))
                        self.sent += 1
        finally:
            srv.close()
            s.close()


@contextlib.contextmanager
def log_vehicle(port: int, root: Path, quiet_after: int | None = None) -> Iterator[_Vehicle]:
    """Serve the logs under ``root/log`` to 127.0.0.1:``port``; silent for good after ``quiet_after`` LOG_DATA
    messages (a link that drops half-way)."""
    v = _Vehicle(port, root, quiet_after)
    th = threading.Thread(target=v.run, daemon=True)
    th.start()
    try:
        yield v
    finally:
        v.stop.set()
        th.join(timeout=5)
