"""`wait_position_settled` (sent before the EKF origin): real MAVLink bytes on loopback UDP from a scripted
vehicle whose ESTIMATOR_STATUS carries the horizontal accuracy timeline measured on PX4 v1.16.0 SITL (eph
14.14 m while EKF2's fake-position fusion starts, then 0.014 m) or the stuck one (14.14 m for good)."""
from __future__ import annotations

import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from tricopter_gcs.link.commands import wait_position_settled
from tricopter_gcs.link.connection import open_link
from harness.udp_ports import free_udp_port


def _vehicle(port: int, eph_at, stop: threading.Event, dt_s: float = 0.02, speed: float = 10.0) -> None:
    """Send HEARTBEAT and ESTIMATOR_STATUS every ``dt_s`` of vehicle time (``speed`` x faster than the wall)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t = 0.0
    try:
        while not stop.is_set():
            hb = mav.heartbeat_encode(mavlink.MAV_TYPE_TRICOPTER, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
            es = mav.estimator_status_encode(int(t * 1e6), 1 | 8, 0, 0, 0, 0, 0, 0, eph_at(t), 0.05)
            for m in (hb, es):
                s.sendto(m.pack(mav), ("127.0.0.1", port))
            t += dt_s
            time.sleep(dt_s / speed)
    finally:
        s.close()


def _run(eph_at, **kw):
    port = free_udp_port()
    stop = threading.Event()
    th = threading.Thread(target=_vehicle, args=(port, eph_at, stop), daemon=True)
    th.start()
    try:
        with open_link(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=5.0) as link:
            return wait_position_settled(link, **kw)
    finally:
        stop.set()
        th.join(timeout=5)


def test_waits_through_the_fake_position_start_and_returns_the_settled_accuracy():
    # PX4's timeline: nothing useful before 1.16 s, 14.14 m until 1.364 s, then 0.014 m
    def eph(t):
        return 14.142 if t < 1.364 else 0.014
    got = _run(eph, timeout_s=10.0)
    assert got is not None and abs(got - 0.014) < 1e-6


def test_a_stuck_uncertainty_is_reported_as_not_settled():
    got = _run(lambda t: 14.142, timeout_s=2.0, wall_timeout_s=20.0)
    assert got is None


def test_a_short_dip_is_not_enough():
    # below 1 m for 0.2 s only, then back up: the 0.5 s hold must not pass
    def eph(t):
        return 0.02 if 1.0 <= t < 1.2 else 14.142
    assert _run(eph, timeout_s=3.0, wall_timeout_s=20.0) is None
