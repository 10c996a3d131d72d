"""Pure parts of the reference vehicle: ULog encoding (read back by pyulog), the log server's byte-exact
chunking, the commander's PX4 conventions, the estimator's flow sign convention, the controller's gain
parameters and actuator mapping (the inverse of the bridge plant's)."""
from __future__ import annotations

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from sitl_bridge.actuators import ActuatorMap
from sitl_bridge.vehicle.commander import Commander, LandedState, MainMode, SubMode, custom_mode_of
from sitl_bridge.vehicle.controller import LOOP_CODES, FlightController, gain_param_defaults
from sitl_bridge.vehicle.estimator import Estimate, Estimator
from sitl_bridge.vehicle.log_server import LOG_DATA_CHUNK, LogServer
from sitl_bridge.vehicle.ulog_writer import PX4_FORMATS, ULogEncoder
from tricopter_gcs.analysis.ulog_loader import load_ulog
from tricopter_gcs.io import load_gains, load_vehicle


# ------------------------------------------------------------------------------------------- ULog
def _ulog_bytes() -> bytes:
    enc = ULogEncoder()
    b = enc.header(1_000_000, {"sys_name": "PX4", "ver_sw_release": 0x011000FF, "f": 1.5},
                   [("MC_ROLL_P", 6.5, False), ("SYS_AUTOSTART", 14001, True)])
    b += enc.subscribe("vehicle_local_position")
    b += enc.subscribe("actuator_motors")
    for i in range(10):
        t = 1_000_000 + i * 20_000
        b += enc.data("vehicle_local_position", t, t, True, True, True, True, 0.1 * i, -0.2, -0.45, 0, 0, 0, 0, 0,
                      0, 0.0, 0.45, True, 0.1, 0.1, 0.1, 0.1, False, 1.0, 1.0, 0.08, 5.0)
        b += enc.data("actuator_motors", t, t, 0, [0.5, 0.6, 0.7] + [math.nan] * 9)
    b += enc.logging(4, 1_100_000, "hello ULog")
    b += enc.param_change("MC_ROLL_P", 7.0, False)
    return b


def test_ulog_header_is_the_spec_header():
    b = _ulog_bytes()
    assert b[:7] == b"ULog\x01\x12\x35" and b[7] == 1
    assert struct.unpack("<Q", b[8:16])[0] == 1_000_000
    size, kind = struct.unpack("<HB", b[16:19])
    assert kind == ord("B") and size == 40  # flag bits first


def test_ulog_reads_back_with_pyulog(tmp_path):
    p = tmp_path / "t.ulg"
    p.write_bytes(_ulog_bytes())
    u = load_ulog(p)
    lp = u.topic("vehicle_local_position")
    np.testing.assert_allclose(lp["x"], 0.1 * np.arange(10), atol=1e-6)
    np.testing.assert_allclose(lp["t_s"], 1.0 + 0.02 * np.arange(10))
    assert lp["xy_valid"].dtype == bool or set(np.unique(lp["xy_valid"])) <= {0, 1}
    m = u.topic("actuator_motors")
    assert m["control[2]"][0] == pytest.approx(0.7) and math.isnan(m["control[3]"][0])
    assert u.initial_parameters == {"MC_ROLL_P": 6.5, "SYS_AUTOSTART": 14001}
    assert u.changed_parameters[0][1:] == ("MC_ROLL_P", 7.0)
    assert u.info["sys_name"] == "PX4" and u.info["ver_sw_release"] == 0x011000FF
    assert [(m.level, m.text) for m in u.messages] == [(4, "hello ULog")]


def test_every_px4_format_has_timestamp_first_and_encodes(tmp_path):
    """One sample of every logged format, each field a distinct value, read back by pyulog field by field."""
    enc = ULogEncoder()
    b = enc.header(1_000_000, {"sys_name": "PX4"}, [])
    expect: dict[str, dict[str, object]] = {}
    k = 0
    for name, fmt in PX4_FORMATS.items():
        assert fmt.startswith("uint64_t timestamp;"), name
        sub = enc.subscribe(name)  # ADD_LOGGED_MSG 'A': msg_id (uint16), then the topic name
        assert sub[2:3] == b"A" and sub.endswith(name.encode())
        assert enc.is_subscribed(name)
        b += sub
        values: list[object] = []
        fields: dict[str, object] = {}
        for fld in fmt.strip(";").split(";"):
            ftype, fname = fld.split()
            base, _, n = ftype.partition("[")
            count = int(n.rstrip("]")) if n else 0

            def one(i: int) -> object:
                if base == "float":
                    return 0.25 * (i % 97) - 3.0  # exact in float32
                if base == "bool":
                    return bool(i % 2)
                if base.startswith("int"):
                    return (i % 100) - 50
                return i % 200

            if fname == "timestamp":
                v: object = 2_000_000 + 20_000 * k
                fields[fname] = v
            elif count:
                v = [one(k * 31 + j + len(values)) for j in range(count)]
                for j, vj in enumerate(v):
                    fields[f"{fname}[{j}]"] = vj
            else:
                v = one(k * 31 + len(values))
                fields[fname] = v
            values.append(v)
        b += enc.data(name, *values)
        expect[name] = fields
        k += 1
    p = tmp_path / "all.ulg"
    p.write_bytes(b)
    u = load_ulog(p)
    for name, fields in expect.items():
        t = u.topic(name)
        for fname, v in fields.items():
            got = t[fname] if fname != "timestamp" else np.round(t["t_s"] * 1e6)
            assert len(got) == 1, (name, fname)
            assert got[0] == v, (name, fname, got[0], v)


def test_ulog_rejects_wrong_field_count():
    enc = ULogEncoder()
    enc.subscribe("vehicle_thrust_setpoint")
    with pytest.raises(ValueError):
        enc.data("vehicle_thrust_setpoint", 1, 1, [0.0, 0.0])


# ------------------------------------------------------------------------------------------- log server
def _msg(kind: str, **f):
    return SimpleNamespace(get_type=lambda: kind, **f)


def _fetch(srv: LogServer, log_id: int, ofs: int, count: int) -> list[dict]:
    assert srv.handle(_msg("LOG_REQUEST_DATA", id=log_id, ofs=ofs, count=count)) == []
    out = []
    for _ in range(10_000):
        burst = srv.pump()
        if not burst:
            break
        out += [f for _, f in burst]
    return out


@pytest.mark.parametrize("size", [0, 1, 89, 90, 91, 900, 12345])
def test_log_server_chunks_reassemble_byte_exact(tmp_path, size):
    data = bytes((i * 7 + 3) % 256 for i in range(size))
    d = tmp_path / "log" / "2026-12-13"
    d.mkdir(parents=True)
    (d / "10_00_00.ulg").write_bytes(data)
    srv = LogServer(tmp_path / "log")
    entries = srv.handle(_msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    assert [e[1]["size"] for e in entries] == [size] and entries[0][1]["num_logs"] == 1
    chunks = _fetch(srv, 0, 0, 0xFFFFFFFF)
    got = b"".join(bytes(c["data"][: c["count"]]) for c in chunks)
    assert got == data
    assert all(c["count"] == LOG_DATA_CHUNK for c in chunks[:-1])
    assert [c["ofs"] for c in chunks] == list(range(0, LOG_DATA_CHUNK * len(chunks), LOG_DATA_CHUNK))
    if size % LOG_DATA_CHUNK or size == 0:
        assert chunks[-1]["count"] < LOG_DATA_CHUNK  # a short chunk ends the file
    # a partial re-request returns exactly that range
    if size > 200:
        part = _fetch(srv, 0, 180, 95)
        assert b"".join(bytes(c["data"][: c["count"]]) for c in part) == data[180:275]


def test_log_server_lists_in_order_and_erases(tmp_path):
    root = tmp_path / "log"
    for day, name in (("2026-12-13", "09_00_00.ulg"), ("2026-12-13", "10_00_00.ulg"), ("2026-12-14", "08_00_00.ulg")):
        (root / day).mkdir(parents=True, exist_ok=True)
        (root / day / name).write_bytes(name.encode())
    (root / "2026-12-14" / "09_00_00.ulg.tmp").write_bytes(b"in progress")
    srv = LogServer(root)
    e = srv.handle(_msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    assert [x[1]["size"] for x in e] == [12, 12, 12] and [x[1]["id"] for x in e] == [0, 1, 2]
    assert bytes(_fetch(srv, 2, 0, 1000)[0]["data"][:12]) == b"08_00_00.ulg"
    assert srv.handle(_msg("LOG_REQUEST_LIST", start=1, end=1))[0][1]["id"] == 1
    srv.handle(_msg("LOG_ERASE"))
    assert srv.handle(_msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))[0][1]["num_logs"] == 0


# ------------------------------------------------------------------------------------------- commander
PARAMS = {"COM_DISARM_PRFLT": 10.0, "COM_DISARM_LAND": 2.0, "MIS_TAKEOFF_ALT": 2.5, "MPC_TKO_SPEED": 1.5,
          "MPC_LAND_SPEED": 0.7, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "SYS_FAILURE_EN": 0}


def _healthy(flow: bool = True, rng: bool = True) -> Estimate:
    e = Estimate()
    e.attitude_valid = True
    e.flow_healthy = flow
    e.range_healthy = rng
    e.xy_valid = flow
    return e


def test_px4_custom_mode_encoding():
    assert custom_mode_of(MainMode.AUTO, SubMode.LOITER) == 0x03040000  # measured on PX4 v1.16 SITL
    c = Commander(PARAMS.__getitem__)
    assert c.custom_mode == 0x03040000 and c.base_mode == 29


def test_arming_follows_px4_v1_16_without_flow_and_in_modes_that_cannot_run():
    """Measured on PX4 v1.16.0 SITL (tests/loop/test_px4_differential.py): no flow or range does not stop arming;
    Position mode without RC and Offboard without set-points do (TEMPORARILY_REJECTED, with the reason)."""
    c = Commander(PARAMS.__getitem__)
    c.step(1.0, _healthy(flow=False, rng=False))
    assert c.arm() == 0 and c.armed  # MAV_RESULT_ACCEPTED
    c.disarm(force=True)
    c.pop_statustexts()
    assert c.set_mode(3) == 0  # POSCTL accepted on the ground, as PX4 does
    assert c.arm() == 1 and not c.armed  # MAV_RESULT_TEMPORARILY_REJECTED
    assert any("Resolve system health failures" in t for _, t in c.pop_statustexts())
    assert c.set_mode(6) == 0  # OFFBOARD accepted while disarmed even without set-points
    assert c.arm() == 1 and not c.armed


def test_auto_disarm_preflight_and_takeoff_altitude_default():
    c = Commander(PARAMS.__getitem__)
    c.step(0.0, _healthy())
    c.arm()
    c.step(9.9, _healthy())
    assert c.armed
    c.step(10.1, _healthy())
    assert not c.armed
    c.step(11.0, _healthy())
    c.arm()
    assert c.takeoff(float("nan")) == 0
    assert (c.main_mode, c.sub_mode) == (MainMode.AUTO, SubMode.TAKEOFF)
    sp = c.step(12.0, _healthy())
    assert sp.run_controller and sp.pos_ned_m[2] == pytest.approx(-1.5, abs=1e-9)  # MPC_TKO_SPEED ramp
    sp = c.step(14.0, _healthy())
    assert sp.pos_ned_m[2] == pytest.approx(-2.5)  # MIS_TAKEOFF_ALT


def test_offboard_needs_a_signal_and_disarm_in_air_is_refused():
    c = Commander(PARAMS.__getitem__)
    e = _healthy()
    c.step(0.0, e)
    assert c.set_mode(MainMode.OFFBOARD) == 0  # disarmed: accepted without set-points (PX4 v1.16.0, measured)
    assert c.arm() == 1 and not c.armed  # ... but it will not arm without them
    c.offboard_setpoint(0b0000_1001_1111_1000, 1, (0.0, 0.0, -0.5), (0, 0, 0), 0.0)
    assert c.set_mode(MainMode.OFFBOARD) == 0
    c.arm()
    e.pos_ned_m = np.array([0.0, 0.0, -0.3])
    c.step(0.1, e)
    c.step(0.2, e)
    assert c.landed_state == LandedState.IN_AIR
    assert c.disarm() == 2 and c.armed
    # set-points stop: after COM_OF_LOSS_T it leaves offboard for COM_OBL_RC_ACT 0 = Position
    for k in range(1, 15):
        c.step(0.2 + 0.1 * k, e)
    assert c.main_mode == MainMode.POSCTL
    assert c.disarm(force=True) == 0


# ------------------------------------------------------------------------------------------- estimator
def test_flow_sign_convention_forward_motion_is_plus_y():
    est = Estimator()
    est.on_ground = False
    g = 9.80665
    est.mag(0.0, (0.2, 0.0, 0.4))
    for k in range(200):
        est.imu(0.004 * k, (0.0, 0.0, -g), (0.0, 0.0, 0.0))
        if k % 10 == 0:
            est.range(0.004 * k, 1.1, 0.05, 25.0)
            # 0.5 m/s forward, 0.2 m/s right at 1.0 m height (range 1.1 - 0.1 on the ground): PX4 convention
            d = 1.1
            est.flow(0.004 * k, 0.04, (-0.2 / d * 0.04, 0.5 / d * 0.04), (0.0, 0.0), 255, None)
    v = est.est.vel_ned_m_s
    assert v[0] == pytest.approx(0.5, abs=0.02) and v[1] == pytest.approx(0.2, abs=0.02)
    assert est.est.pos_ned_m[2] == pytest.approx(-1.0, abs=0.02)


# ------------------------------------------------------------------------------------------- controller
def test_gain_parameters_drive_the_controller():
    v = load_vehicle()
    g = load_gains("tuned")
    fc = FlightController(v, g)
    p = gain_param_defaults(g)
    assert set(f"TRI_{c}_{s}" for c in LOOP_CODES for s in "PID") <= set(p)
    np.testing.assert_allclose(fc.g, g.gains_array())
    p["TRI_RR_P"] = 0.5
    p["TRI_MAX_TILT"] = 10.0
    fc.set_gains(p)
    assert fc.g[0, 0] == 0.5 and fc.lim[2] == pytest.approx(math.radians(10.0))
    # the same roll-rate error now produces a much larger roll torque
    meas = np.zeros(12)
    meas[9] = -0.1
    fc2 = FlightController(v, g)
    u_hi = fc.update(meas, np.zeros(3), 0.0, 0.004, True).raw[1]
    u_lo = fc2.update(meas, np.zeros(3), 0.0, 0.004, True).raw[1]
    assert u_hi > 5 * u_lo > 0


def test_actuator_commands_invert_the_bridge_plant_map():
    v = load_vehicle()
    amap = ActuatorMap(v)
    for w in (0.0, 400.0, 1200.0, 1639.0):
        assert amap.motor_speed(amap.motor_command(w)) == pytest.approx(w, abs=1e-6)
    for a in (-0.5, 0.0, 0.27, 0.7):
        assert amap.tilt(amap.servo_command(a)) == pytest.approx(a, abs=1e-9)


def test_offboard_velocity_setpoint_moves_the_target():
    c = Commander(PARAMS.__getitem__)
    e = _healthy()
    e.pos_ned_m = np.array([0.0, 0.0, -0.5])
    c.step(0.0, e)
    # velocity only (position bits ignored): 0.2 m/s north, yaw ignored
    mask = 0b0000_0100_0000_0111 | 1024
    c.offboard_setpoint(mask, 1, (0.0, 0.0, 0.0), (0.2, 0.0, 0.0), 0.0)
    assert c.arm() == 0 and c.set_mode(MainMode.OFFBOARD) == 0
    sp = None
    for k in range(1, 11):
        c.offboard_setpoint(mask, 1, (0.0, 0.0, 0.0), (0.2, 0.0, 0.0), 0.0)
        sp = c.step(0.1 * k, e)
    assert sp.pos_ned_m[0] == pytest.approx(0.2, abs=1e-9) and sp.pos_ned_m[2] == pytest.approx(-0.5)
    # a frame other than LOCAL_NED is ignored (no set-point): the offboard signal times out
    c.offboard_setpoint(mask, 8, (0.0, 0.0, 0.0), (5.0, 0.0, 0.0), 0.0)
    for k in range(11, 40):
        c.step(0.1 * k, e)
    assert c.main_mode != MainMode.OFFBOARD


def test_battery_warning_follows_px4_thresholds():
    """battery_status.warning from the charge against BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR (PX4's
    Battery::determineWarning): drained past each threshold, the level steps up by one."""
    from sitl_bridge.vehicle.battery import SimBattery
    from sitl_bridge.vehicle.param_defaults import default_px4_params

    ps = default_px4_params()
    vals = {n: p.value for n, p in ps.items()}
    vals.update({"SIM_BAT_MIN_PCT": 0.0, "SIM_BAT_DRAIN": 100.0})
    b = SimBattery()
    b.update(0.0, True, vals.__getitem__)
    levels = []
    for t in np.arange(0.0, 100.0, 0.5):
        b.update(float(t), True, vals.__getitem__)
        levels.append((b.remaining, b.warning(vals.__getitem__)))
    for thr, level in ((vals["BAT_LOW_THR"], 1), (vals["BAT_CRIT_THR"], 2), (vals["BAT_EMERGEN_THR"], 3)):
        # every sample below the threshold at this level or worse, every one at or above it better
        assert max(r for r, w in levels if w >= level) < thr <= min(r for r, w in levels if w < level), (thr, level)
    assert {w for _, w in levels} == {0, 1, 2, 3}
    b.update(100.5, False, vals.__getitem__)  # disarmed: full again
    assert b.warning(vals.__getitem__) == 0
