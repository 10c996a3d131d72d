"""Faults and PX4 behaviours of the reference vehicle over real UDP, in lockstep faster than real time:
preflight refusal without flow, auto-disarm when armed and not taking off (COM_DISARM_PRFLT), optical flow
dropping out in flight (it lands instead of flying away), a lost offboard stream (it leaves offboard per
COM_OBL_RC_ACT), parameters persisting across a restart and a reboot. Every test ends disarmed."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from harness.vehicle_loop import (
    MAIN_AUTO, MAIN_OFFBOARD, MAIN_POSCTL, MAV_RESULT_ACCEPTED, SUB_LAND, SUB_LOITER, Loop,
)
from tricopter_gcs.analysis.report import build_report

MAV_RESULT_DENIED = 2


def _takeoff(lp: Loop, alt_m: float = 0.45) -> None:
    lp.run_for(2.0)
    assert lp.command(400, 1) == MAV_RESULT_ACCEPTED
    assert lp.command(22, 0, 0, 0, math.nan, 0, 0, alt_m) == MAV_RESULT_ACCEPTED
    assert lp.run_for(15.0, until=lambda: lp.mode() == (MAIN_AUTO, SUB_LOITER)), "take-off did not complete"
    lp.run_for(2.0)


def _offboard(lp: Loop, x: float, y: float, z: float, sim_s: float) -> None:
    lp.run_for(0.5, each=lambda: lp.setpoint(x, y, z))
    # the stream goes on while the switch is acknowledged (a pause there longer than COM_OF_LOSS_T loses it)
    assert lp.command(176, 1, MAIN_OFFBOARD, 0, each=lambda: lp.setpoint(x, y, z)) == MAV_RESULT_ACCEPTED
    n_hb = lp.counts.get("HEARTBEAT", 0)
    lp.run_for(sim_s, each=lambda: lp.setpoint(x, y, z))
    # the mode is read from a HEARTBEAT sent after the switch (1 Hz: there may be none within sim_s)
    lp.run_for(1.1, each=lambda: lp.setpoint(x, y, z), until=lambda: lp.counts.get("HEARTBEAT", 0) > n_hb)
    assert lp.mode() == (MAIN_OFFBOARD, 0)


def _land_and_disarm(lp: Loop) -> None:
    if lp.armed():
        assert lp.command(21) == MAV_RESULT_ACCEPTED
        assert lp.run_for(25.0, until=lambda: not lp.armed()), "did not disarm after landing"
    assert not lp.armed()


def test_arming_without_flow_is_accepted_as_px4_does(tmp_path, loop_instance):
    """PX4 v1.16.0 (measured in tests/loop/test_px4_differential.py) arms without optical flow on the ground: the
    stand-in used to refuse, which no real PX4 does with SYS_HAS_NUM_OF 0."""
    with Loop(tmp_path, loop_instance) as lp:
        lp.bridge.set_faults(flow_dropout=True)
        lp.run_for(2.0)
        assert lp.command(400, 1) == MAV_RESULT_ACCEPTED
        lp.run_for(1.5)  # the next HEARTBEAT (1 Hz) shows it
        assert lp.armed()
        assert lp.command(400, 0, 21196) == MAV_RESULT_ACCEPTED  # force disarm
        lp.run_for(1.5)  # the next HEARTBEAT (1 Hz) shows it
        assert not lp.armed()
        # flow back: arming works, and with no take-off PX4 disarms after COM_DISARM_PRFLT (10 s)
        lp.bridge.set_faults(flow_dropout=False)
        lp.run_for(1.0)
        assert lp.command(400, 1) == MAV_RESULT_ACCEPTED
        t_arm = lp.sim_s()
        lp.run_for(1.5)
        assert lp.armed()
        assert lp.run_for(12.0, until=lambda: not lp.armed())
        assert 9.5 < lp.sim_s() - t_arm < 11.5
        assert lp.bridge.truth().landed


@pytest.mark.parametrize("fault", ["flow_dropout", "range_dropout"])
def test_sensor_dropout_in_flight_lands_instead_of_flying_away(tmp_path, fault, loop_instance):
    """Without flow, or without the range finder the flow needs, there is no position aiding: after
    EKF2_NOAID_TOUT the vehicle lands (height from the barometer when the range finder is gone)."""
    with Loop(tmp_path, loop_instance) as lp:
        _takeoff(lp)
        p0 = lp.bridge.truth().pos_ned_m.copy()
        lp.bridge.set_faults(**{fault: True})
        track = []
        landed = lp.run_for(30.0, each=lambda: track.append(lp.bridge.truth().pos_ned_m.copy()), every_sim_s=0.1,
                            until=lambda: not lp.armed())
        track = np.array(track)
        assert landed, "did not land and disarm after losing flow"
        assert any("Failsafe" in t for t in lp.statustexts), lp.statustexts
        excursion = np.max(np.hypot(track[:, 0] - p0[0], track[:, 1] - p0[1]))
        print(f"{fault}: largest horizontal excursion {excursion:.3f} m before landing")
        assert excursion < 0.3, "flew away"
        assert lp.bridge.truth().landed
    # the flight's log says what PX4's says (tests/loop/test_px4_differential.py): the landing without a position
    # is PX4's Descend (nav_state DESCEND; Land needs a position), and the battery was measured while armed
    log, = lp.rootfs.glob("log/**/*.ulg")
    rep = build_report(log)
    modes = [r[0] for r in next(t for t in rep["sections"]["facts"]["tables"] if t["title"] == "Flight modes")["rows"]]
    assert modes == ["AUTO_LOITER", "AUTO_TAKEOFF", "AUTO_LOITER", "DESCEND", "AUTO_LOITER"], modes
    checks = {c["name"]: c["passed"] for c in rep["checks"]}
    assert checks["battery measured while armed"] and not checks["no PX4 failsafe"], checks


@pytest.mark.parametrize("obl_act,expect", [(0, (MAIN_POSCTL, 0)), (4, (MAIN_AUTO, SUB_LAND))])
def test_lost_offboard_stream_leaves_offboard(tmp_path, obl_act, expect, loop_instance):
    with Loop(tmp_path, loop_instance) as lp:
        if obl_act:
            echo = lp.param_set("COM_OBL_RC_ACT", obl_act, 6)
            assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == obl_act
        _takeoff(lp)
        hold = lp.bridge.truth().pos_ned_m.copy()
        _offboard(lp, hold[0] + 0.1, hold[1], -0.45, 3.0)
        t_stop = lp.sim_s()
        left = lp.run_for(5.0, until=lambda: lp.mode() != (MAIN_OFFBOARD, 0))
        assert left, "still in offboard 5 s after the set-points stopped"
        dt = lp.sim_s() - t_stop
        assert 0.9 < dt < 2.0, dt  # COM_OF_LOSS_T = 1 s
        lp.run_for(0.5)
        assert lp.mode() == expect
        assert any("offboard" in t.lower() for t in lp.statustexts)
        if expect[0] == MAIN_POSCTL:
            lp.run_for(3.0)
            pos = lp.bridge.truth().pos_ned_m
            assert abs(pos[2] + 0.45) < 0.1 and math.hypot(pos[0] - hold[0] - 0.1, pos[1] - hold[1]) < 0.15
        _land_and_disarm(lp)


def test_parameters_persist_across_restart_and_reboot(tmp_path, loop_instance):
    with Loop(tmp_path, loop_instance) as lp:
        echo = lp.param_set("TRI_PZ_P", 7.25, 9)
        assert echo.param_value == pytest.approx(7.25)
        echo = lp.param_set("COM_DISARM_PRFLT", 4.0, 9)
        lp.run_for(1.0)  # the vehicle saves changed parameters after 0.3 s
    # restart the vehicle with the same rootfs
    with Loop(tmp_path, loop_instance, actuator_timeout_s=2.0) as lp:
        lp.allowed_timeouts = 10 ** 6  # nothing flies here; its times are the vehicle's own (messages)
        lp.link.send("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="TRI_PZ_P", param_index=-1)
        m = lp.link.recv(types={"PARAM_VALUE"}, timeout_s=5.0)
        assert m is not None and m.param_value == pytest.approx(7.25)
        # the changed COM_DISARM_PRFLT is in force: armed without take-off it disarms after 4 s
        lp.run_for(2.0)
        assert lp.command(400, 1) == MAV_RESULT_ACCEPTED
        t_arm = lp.sim_s()
        lp.run_for(1.5)  # HEARTBEAT is 1 Hz
        assert lp.armed()
        assert lp.run_for(8.0, until=lambda: not lp.armed())
        assert 3.5 < lp.sim_s() - t_arm < 5.5
        # reboot (disarmed: accepted) keeps the parameters
        assert lp.command(246, 1) == MAV_RESULT_ACCEPTED
        # a rebooted PX4 leaves its first 14 sensors unanswered: the bridge waits out its actuator timeout
        # (2 s here) and free-wheels until the vehicle answers again (set above: nothing flies in this loop)
        lp.run_for(1.0)
        lp.link.send("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="TRI_PZ_P", param_index=-1)
        m = lp.link.recv(types={"PARAM_VALUE"}, timeout_s=5.0)
        assert m is not None and m.param_value == pytest.approx(7.25)
        assert not lp.armed()


def test_parameter_push_changes_how_it_flies(tmp_path, loop_instance):
    """TRI_MAX_VXY (the position loop's speed limit) pushed over MAVLink slows the 0.25 m offboard step."""
    with Loop(tmp_path, loop_instance) as lp:
        echo = lp.param_set("TRI_MAX_VXY", 0.05, 9)
        assert echo.param_value == pytest.approx(0.05)
        _takeoff(lp)
        x0 = lp.bridge.truth().pos_ned_m[0]
        hold = lp.last["LOCAL_POSITION_NED"]
        track = []

        def send():
            lp.setpoint(hold.x + 0.25, hold.y, -0.45)
            track.append((lp.sim_s(), lp.bridge.truth().pos_ned_m[0] - x0))

        _offboard(lp, hold.x + 0.25, hold.y, -0.45, 0.5)
        lp.run_for(2.5, each=send)
        t = np.array(track)
        speed = np.polyfit(t[:, 0], t[:, 1], 1)[0]
        assert 0.035 < speed < 0.06, f"x speed {speed:.3f} m/s with TRI_MAX_VXY 0.05 (default limit 0.15)"
        _land_and_disarm(lp)


def test_generated_px4_parameter_file_matches_the_vehicle_table(generated_params):
    """Every parameter `tricopter-gcs generate` writes for PX4 v1.16 exists on the vehicle with PX4's type."""
    from pathlib import Path

    from sitl_bridge.vehicle.params import vehicle_params
    from tricopter_gcs.io import load_gains, load_vehicle
    from tricopter_gcs.px4.param_file import parse_qgc_params

    path = generated_params
    if not path.exists():
        pytest.skip(f"{path} not generated in this tree")
    ps, _ = parse_qgc_params(path.read_text("utf-8"), str(path))
    table = {p.name: p for p in vehicle_params(load_vehicle(), load_gains("tuned"))}
    assert len(ps) > 20
    assert [n for n in ps if n not in table] == []
    assert [n for n in ps if table[n].type != ps[n].type] == []
