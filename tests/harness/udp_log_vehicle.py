"""A scripted vehicle serving a folder of logs over loopback UDP: HEARTBEATs, LOG_ENTRY answers and LOG_DATA
through the reference vehicle's log server, throttled to a chunk rate, and silent for good after a given
number of chunks (a radio that drops out mid-download). Not a test module."""
from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.vehicle.log_server import LogServer


def log_vehicle(port: int, root, stop: threading.Event, chunks_per_s: float, quiet_after: int | None) -> None:
    """HEARTBEATs, LOG_ENTRY answers and LOG_DATA at ``chunks_per_s``; silent for good once ``quiet_after``
    chunks have gone out."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.005)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    srv = LogServer(root, burst=1)
    sent, next_hb, next_chunk = 0, 0.0, 0.0
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                s.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(mav),
                         ("127.0.0.1", port))
            try:
                data, addr = s.recvfrom(4096)
                for m in mav.parse_buffer(data) or []:
                    for name, fields in srv.handle(m):
                        s.sendto(getattr(mav, name.lower() + "_encode")(**fields).pack(mav), addr)
            except socket.timeout:
                pass
            if now >= next_chunk and (quiet_after is None or sent < quiet_after):
                for name, fields in srv.pump():
                    s.sendto(getattr(mav, name.lower() + "_encode")(**fields).pack(mav), ("127.0.0.1", port))
                    sent += 1
                next_chunk = now + 1.0 / chunks_per_s
    finally:
        srv.close()
        s.close()
