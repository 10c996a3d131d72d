"""MAVSDK (PyPI ``mavsdk`` 4.1, the native binding) as a real third-party client of the reference vehicle on
its API/offboard port: it sees a PX4 tricopter, reads and sets a parameter, arms, takes off, flies an
offboard position set-point and lands. The sim runs in lockstep at 4x real time (MAVSDK streams offboard
set-points at 20 Hz of wall time, i.e. 5 Hz of vehicle time, well inside COM_OF_LOSS_T).

MAVSDK is a hard dependency (pyproject): it is imported plainly, so a broken wheel fails here instead of
turning this test into a skip. The harness returns only once the bridge and the vehicle are in lockstep;
before the fix of the bridge's boot free-wheeling, a loaded machine let the vehicle start on a backlog of old
sensors while the plant ran ahead on stale commands (a take-off to 0.45 m climbed to 0.67 m)."""
from __future__ import annotations

import time

import mavsdk
import numpy as np
import pytest

from harness.vehicle_loop import Loop

WAIT_S = 90.0  # wall-clock limits only (a loaded machine runs the simulation far below 4x)


def _wait(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def test_mavsdk_flies_the_reference_vehicle(tmp_path, loop_instance):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    with Loop(tmp_path, loop_instance, speed=4.0, open_client=False) as lp:
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            m.add_any_connection(f"udpin://127.0.0.1:{14540 + loop_instance}")
            system = m.first_autopilot(WAIT_S)
            assert system is not None, "MAVSDK found no autopilot"
            assert int(system.autopilot_type()) == int(mavsdk.Autopilot.PX4)
            par, act, off, tel = Param(system), Action(system), Offboard(system), Telemetry(system)
            # parameters: PX4 types, bytewise INT32, set + read back
            assert par.get_param_int("SYS_AUTOSTART") == 14001
            assert par.get_param_int("MAV_TYPE") == 15
            assert par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
            par.set_param_float("MIS_TAKEOFF_ALT", 0.45)
            assert par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(0.45, abs=1e-6)
            # arm and take off (MAVSDK sends NAV_TAKEOFF without an altitude: MIS_TAKEOFF_ALT)
            _wait(lambda: lp.sim_s() > 3.0, WAIT_S, "sensors to settle")
            act.arm()
            _wait(tel.armed, WAIT_S, "armed telemetry")
            act.takeoff()
            _wait(lambda: tel.flight_mode() == FlightMode.HOLD and lp.bridge.truth().pos_ned_m[2] < -0.4,
                  WAIT_S, "take-off to complete (HOLD at 0.45 m)")
            z_hold = lp.bridge.truth().pos_ned_m[2]
            assert -0.56 < z_hold < -0.35
            # offboard position set-point 0.2 m north of where the vehicle thinks it is (its local frame,
            # read through MAVSDK's telemetry); the ground truth must move by the same 0.2 m
            lp_ned = tel.position_velocity_ned().position
            assert abs(lp_ned.down_m + 0.45) < 0.1
            x0 = lp.bridge.truth().pos_ned_m[0]
            y0 = lp.bridge.truth().pos_ned_m[1]
            off.set_position_ned(PositionNedYaw(lp_ned.north_m + 0.2, lp_ned.east_m, -0.45, 0.0))
            off.start()
            _wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, WAIT_S, "OFFBOARD mode")
            t_sim = lp.sim_s()
            _wait(lambda: lp.sim_s() > t_sim + 6.0, WAIT_S, "6 s of offboard flight")
            pos = lp.bridge.truth().pos_ned_m
            assert abs(pos[0] - (x0 + 0.2)) < 0.05 and abs(pos[1] - y0) < 0.05, (pos, x0, y0)
            assert abs(pos[2] + 0.45) < 0.1, pos
            act.land()
            _wait(lambda: not tel.armed(), 2 * WAIT_S, "landing and auto-disarm")
            lp.check_lockstep()  # no actuator timeout: the whole flight was lockstep
            t = lp.bridge.truth()
            assert t.landed
            assert np.all(np.abs(t.pos_ned_m[:2] - np.array([x0 + 0.2, y0])) < 0.15)
        finally:
            m.destroy()
