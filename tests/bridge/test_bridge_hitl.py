"""HITL: the bridge over a serial port (here a pseudo-terminal pair), real time, PX4's HITL flag semantics."""
from __future__ import annotations

import os
import time

import pytest

from harness.bridge_standin import SerialPx4StandIn, hover_spawn
from sitl_bridge.bridge import Bridge, BridgeConfig
from tricopter_gcs.model.allocation import hover_trim


@pytest.fixture()
def pty_pair():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    try:
        yield master, path
    finally:
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


def test_hitl_over_pty_real_time_with_heartbeats(paper_vehicle, pty_pair):
    master, path = pty_pair
    bridge = Bridge(paper_vehicle, BridgeConfig(serial_device=path, baud=921600, spawn=hover_spawn(paper_vehicle, 1.0)))
    h = bridge.run_in_thread()
    try:
        tr = hover_trim(paper_vehicle)
        ctl = bridge.plant.actuator_map.controls_for(tr.omega_rad_s, tr.alpha_rad)
        px4 = SerialPx4StandIn(master, controller=lambda t, s: ctl)
        t0 = time.monotonic()
        rx = px4.run(until_sim_s=1.2, timeout_s=10.0)
        wall = time.monotonic() - t0
    finally:
        st = h.stop()
    # real time, not as fast as possible: 1.2 s of simulation took about 1.2 s
    assert wall == pytest.approx(1.2, abs=0.35)
    # HEARTBEATs so PX4 starts MAVLink on USB
    assert len(rx.heartbeats) >= 1
    # the motor bitmask in flags is not mistaken for the lockstep flag; the vehicle hovers on the commands
    assert st.actuator_messages > 200
    assert st.steps >= 280
    alts = [(s.alt - 50_000) / 1000 for s in rx.states]
    assert alts and max(abs(a - 1.0) for a in alts) < 0.01
    assert rx.sensors and rx.sensors[-1].id == 0


def test_hitl_timeout_message_names_the_device(paper_vehicle, pty_pair):
    master, path = pty_pair
    bridge = Bridge(paper_vehicle, BridgeConfig(serial_device=path, actuator_timeout_s=0.3))
    h = bridge.run_in_thread()
    try:
        deadline = time.monotonic() + 5.0
        while bridge.stats().timeouts == 0 and time.monotonic() < deadline:
            os.read(master, 65536) if _readable(master) else time.sleep(0.02)
    finally:
        st = h.stop()
    assert st.timeouts >= 1
    assert path in st.last_warning and "SYS_HITL=1" in st.last_warning


def _readable(fd: int) -> bool:
    import select

    r, _, _ = select.select([fd], [], [], 0.05)
    return bool(r)


def test_hitl_motor_bitmask_checked_against_channel_map(paper_vehicle, pty_pair):
    master, path = pty_pair
    bridge = Bridge(paper_vehicle, BridgeConfig(serial_device=path))
    h = bridge.run_in_thread()
    try:
        px4 = SerialPx4StandIn(master, motor_mask=0b111000)  # PX4 says: motors on channels 3, 4, 5
        px4.run(until_sim_s=0.2, timeout_s=5.0)
    finally:
        st = h.stop()
    assert "motors on channels [3, 4, 5]" in st.last_warning and "[0, 1, 2]" in st.last_warning
