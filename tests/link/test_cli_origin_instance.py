"""`tricopter-gcs origin --instance N`: the URL is the ground port of instance N, as for `params` and `logs`.

A scripted vehicle (real MAVLink 2 bytes on loopback UDP) sends its heartbeats to 14550+N, as PX4 SITL
instance N and the reference vehicle do, and answers SET_GPS_GLOBAL_ORIGIN with GPS_GLOBAL_ORIGIN, as EKF2
does once it has taken the origin."""
from __future__ import annotations

import json
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from tricopter_gcs.cli.main import main


def _vehicle(port: int, stop: threading.Event, got: list) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.01)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0, next_hb = time.monotonic(), 0.0
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                s.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3).pack(mav),
                         ("127.0.0.1", port))
                s.sendto(mav.system_time_encode(0, int((now - t0) * 1000)).pack(mav), ("127.0.0.1", port))
            try:
                data, addr = s.recvfrom(4096)
            except socket.timeout:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "SET_GPS_GLOBAL_ORIGIN":
                    got.append((m.latitude, m.longitude, m.altitude))
                    s.sendto(mav.gps_global_origin_encode(m.latitude, m.longitude, m.altitude, 0).pack(mav), addr)
    finally:
        s.close()


def test_origin_on_an_instance(loop_instance, capsys):
    stop, got = threading.Event(), []
    th = threading.Thread(target=_vehicle, args=(14550 + loop_instance, stop, got), daemon=True)
    th.start()
    try:
        assert main(["origin", "--instance", str(loop_instance), "--lat-deg", "47.3977", "--lon-deg", "8.5456",
                     "--alt-m", "488", "--timeout-s", "5", "--json"]) == 0
    finally:
        stop.set()
        th.join(timeout=5)
    doc = json.loads(capsys.readouterr().out)
    assert doc["confirmed"] is True and doc["vehicle"] == 1
    assert got[0] == (473977000, 85456000, 488000)  # degE7, degE7, mm as sent
