"""The pure telemetry tracker (flight/telemetry.py): MAVLink fields in (as MAVSDK's MavlinkDirect decodes
them), events and telemetry rows out, no socket. Each transition on both sides: a changed state gives its
event, the same state again gives none."""
from __future__ import annotations

import math

import pytest

from tricopter_gcs.flight.telemetry import Event, TelemetryTracker, takeoff_origin, wrap_angle
from tricopter_gcs.px4.modes import MainMode, SubMode, encode_custom_mode

OFFBOARD = encode_custom_mode(MainMode.OFFBOARD)
HOLD = encode_custom_mode(MainMode.AUTO, SubMode.LOITER)


def _att(ms, yaw=0.0):
    return {"time_boot_ms": ms, "roll": 0.01, "pitch": -0.02, "yaw": yaw, "yawspeed": 0.1}


def _hb(armed=False, custom_mode=HOLD, autopilot=12):
    return {"type": 15, "autopilot": autopilot, "base_mode": 1 + 128 * armed, "custom_mode": custom_mode}


def _kinds(update):
    return [(e.kind, dict(e.data)) for e in update.events]


def _clocked(ms=1000):
    tel = TelemetryTracker()
    tel.update("ATTITUDE", _att(ms))
    return tel


def test_nothing_before_the_autopilot_clock_and_the_clock_never_runs_back():
    tel = TelemetryTracker()
    u = tel.update("HEARTBEAT", _hb())
    assert u.events == [] and u.row is None and tel.heartbeat is None and tel.now is None
    tel.update("OPTICAL_FLOW_RAD", {"time_boot_ms": 5000, "quality": 200})   # not a clock message
    assert tel.now is None
    tel.update("ATTITUDE", _att(2000))
    tel.update("LOCAL_POSITION_NED", {"time_boot_ms": 1500, "x": 0.0, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0,
                                      "vz": 0.0})
    assert tel.now == 2.0


def test_heartbeat_events_on_change_only():
    tel = _clocked(1000)
    u = tel.update("HEARTBEAT", _hb())
    assert _kinds(u) == [("vehicle_state", {"armed": False, "main_mode": 4, "sub_mode": 3})]
    assert u.events[0] == Event("vehicle_state", 1.0, {"armed": False, "main_mode": 4, "sub_mode": 3})
    assert u.row == {"armed": 0, "main_mode": 4, "sub_mode": 3, "t_s": 1.0, "message": "HEARTBEAT"}
    assert tel.update("HEARTBEAT", _hb()).events == []                 # unchanged: no event
    tel.update("ATTITUDE", _att(1500))
    u = tel.update("HEARTBEAT", _hb(armed=True))
    assert _kinds(u) == [("armed", {})] and u.events[0].t_s == 1.5
    assert tel.armed and tel.s.t_armed_s == 1.5
    assert tel.update("HEARTBEAT", _hb(armed=True)).events == []
    u = tel.update("HEARTBEAT", _hb(armed=True, custom_mode=OFFBOARD))
    assert _kinds(u) == [("mode", {"main_mode": 6, "sub_mode": 0})] and tel.mode == (6, 0)
    assert tel.update("HEARTBEAT", _hb(armed=True, custom_mode=OFFBOARD)).events == []
    u = tel.update("HEARTBEAT", _hb(armed=False, custom_mode=HOLD))
    assert _kinds(u) == [("disarmed", {}), ("mode", {"main_mode": 4, "sub_mode": 3})]
    assert tel.s.t_armed_s == 1.5                                     # the arming time stays


def test_a_heartbeat_from_a_component_that_is_no_autopilot_is_ignored():
    tel = _clocked()
    u = tel.update("HEARTBEAT", _hb(armed=True, autopilot=8))
    assert u.events == [] and u.row is None and tel.heartbeat is None and not tel.armed


def test_landed_state_event_on_change_only():
    tel = _clocked()
    u = tel.update("EXTENDED_SYS_STATE", {"landed_state": 1})
    assert _kinds(u) == [("landed_state", {"landed_state": 1})] and u.row["landed_state"] == 1
    assert tel.update("EXTENDED_SYS_STATE", {"landed_state": 1}).events == []
    assert _kinds(tel.update("EXTENDED_SYS_STATE", {"landed_state": 2})) == [("landed_state", {"landed_state": 2})]


def test_statustext_is_an_event_and_no_row():
    tel = _clocked()
    u = tel.update("STATUSTEXT", {"severity": 3, "text": "Preflight Fail: flow\x00\x00"})
    assert _kinds(u) == [("statustext", {"severity": 3, "text": "Preflight Fail: flow"})] and u.row is None


def test_sensor_messages_change_the_state_without_events():
    tel = _clocked(2000)
    u = tel.update("DISTANCE_SENSOR", {"time_boot_ms": 2000, "orientation": 25, "current_distance": 50,
                                       "min_distance": 8, "max_distance": 800, "signal_quality": 100})
    assert u.events == [] and u.row["range_valid"] == 1 and tel.s.t_range_s == 2.0
    u = tel.update("DISTANCE_SENSOR", {"time_boot_ms": 2100, "orientation": 25, "current_distance": 50,
                                       "min_distance": 8, "max_distance": 800, "signal_quality": 1})
    assert u.row["range_valid"] == 0 and not tel.s.range_valid and tel.s.t_range_s == 2.0   # invalid: not fresh
    assert tel.update("DISTANCE_SENSOR", {"time_boot_ms": 2200, "orientation": 0, "current_distance": 50,
                                          "min_distance": 8, "max_distance": 800}).row is None   # not downward
    u = tel.update("SYS_STATUS", {"battery_remaining": 77, "voltage_battery": 11900,
                                  "onboard_control_sensors_health": 5})
    assert u.events == [] and tel.s.battery_pct == 77.0 and u.row["voltage_v"] == pytest.approx(11.9)
    tel.update("ESTIMATOR_STATUS", {"flags": 0})
    assert tel.est_flags == 0 and not tel.s.position_valid


def test_positions_in_the_take_off_frame_and_the_actuators():
    tel = _clocked()
    tel.update("ATTITUDE", _att(1000, yaw=3.0))
    tel.update("SERVO_OUTPUT_RAW", {"port": 0, "servo1_raw": 1500, "servo2_raw": 1750, "servo3_raw": 1600,
                                    "servo4_raw": 1750})
    lpned = {"time_boot_ms": 1000, "x": 1.0, "y": 2.0, "z": -0.1, "vx": 0.0, "vy": 0.0, "vz": 0.0}
    row = tel.update("LOCAL_POSITION_NED", lpned).row
    assert "x_m" not in row and row["n_m"] == 1.0 and row["servo"] == 0.5 and row["motor_max"] == 0.75
    n, e, d = takeoff_origin([row])
    tel.set_origin(n, e, d, -3.0)
    row = tel.update("LOCAL_POSITION_NED", {**lpned, "x": 1.5, "z": -0.6}).row
    assert (row["x_m"], row["y_m"]) == (0.5, 0.0) and row["height_m"] == pytest.approx(0.5)
    assert row["yaw_rel_rad"] == pytest.approx(wrap_angle(6.0)) and abs(row["yaw_rel_rad"]) < math.pi
    assert takeoff_origin([]) == (0.0, 0.0, 0.0)


def test_px4_says_quotes_warnings_since_a_time_and_joins_chunks():
    """What an abort quotes: PX4's STATUSTEXTs at warning severity or worse since the given time, a 50-character
    chunk joined to its continuation, each text once; information lines and older warnings are left out."""
    from tricopter_gcs.flight.telemetry import px4_says

    first = "Arming denied: Resolve system health failures firs"
    assert len(first) == 50
    ev = [{"kind": "statustext", "t_s": 1.0, "severity": 2, "text": "Failsafe: old news"},
          {"kind": "statustext", "t_s": 5.0, "severity": 6, "text": "Armed by external command"},
          {"kind": "statustext", "t_s": 5.1, "severity": 2, "text": first},
          {"kind": "statustext", "t_s": 5.1, "severity": 2, "text": "t\t"},
          {"kind": "mode", "t_s": 5.2, "text": "not a statustext"},
          {"kind": "statustext", "t_s": 5.3, "severity": 4, "text": "Preflight Fail: height estimate not stable"},
          {"kind": "statustext", "t_s": 5.4, "severity": 2, "text": first},
          {"kind": "statustext", "t_s": 5.4, "severity": 2, "text": "t\t"}]
    assert px4_says(ev, 4.0) == ["Arming denied: Resolve system health failures first",
                                 "Preflight Fail: height estimate not stable"]
    assert px4_says(ev, 0.0)[0] == "Failsafe: old news"
    assert px4_says(ev, 6.0) == []
    assert px4_says(ev, 4.0, max_severity=3) == ["Arming denied: Resolve system health failures first"]
    # an information line between a full chunk and the next warning breaks the join
    ev2 = [{"kind": "statustext", "t_s": 1.0, "severity": 3, "text": "x" * 50},
           {"kind": "statustext", "t_s": 1.1, "severity": 6, "text": "info"},
           {"kind": "statustext", "t_s": 1.2, "severity": 3, "text": "second"}]
    assert px4_says(ev2, 0.0) == ["x" * 50, "second"]
