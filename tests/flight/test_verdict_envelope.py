"""The safety envelope (flight/envelope.py, check_envelope), both sides of every limit: each breach fires just
outside its limit and not at the limit itself, on every axis and with both signs, airborne or not, with the
flow sensor checked or not. The envelope used has a different value for every limit, so a check that reads
the wrong limit (or the wrong state field) is caught too."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from tricopter_gcs.flight.envelope import VehicleState, check_envelope
from tricopter_gcs.flight.plan import Envelope

ENV = Envelope(box_half_m=0.7, max_height_m=1.3, min_height_m=0.25, max_tilt_deg=28.0, max_speed_m_s=1.1,
               max_yaw_rate_deg_s=60.0, min_flow_quality=50, flow_min_height_m=0.2, sensor_timeout_s=0.375,
               min_battery_pct=22.0, max_time_s=100.0)
T = 50.0            # autopilot time of the newest message
EPS = 1e-6
assert T - (T - ENV.sensor_timeout_s) == ENV.sensor_timeout_s  # exact in binary: "at the limit" is at it


def ok_state(**kw) -> VehicleState:
    """Inside every limit, every sensor fresh (airborne, flow checked)."""
    s = VehicleState(t_s=T, t_armed_s=T - 10.0, x_m=0.1, y_m=-0.1, height_m=0.6, vn_m_s=0.1, ve_m_s=-0.1,
                     roll_rad=0.02, pitch_rad=-0.02, yaw_rate_rad_s=0.05, t_position_s=T, flow_quality=180,
                     t_flow_s=T, range_valid=True, t_range_s=T, battery_pct=80.0, position_valid=True)
    return replace(s, **kw)


def check(s: VehicleState, airborne: bool = True, flow_checked: bool = True):
    return check_envelope(s, ENV, airborne=airborne, flow_checked=flow_checked)


def reason(s: VehicleState, **kw) -> str | None:
    b = check(s, **kw)
    return None if b is None else b.reason


@pytest.mark.parametrize("airborne, flow_checked", [(True, True), (True, False), (False, False), (False, True)])
def test_a_state_inside_every_limit_breaks_none(airborne, flow_checked):
    assert check(ok_state(), airborne, flow_checked) is None


# ------------------------------------------------------------------ the box: x and y, both signs
@pytest.mark.parametrize("axis", ["x_m", "y_m"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_box_fires_just_outside_on_every_axis_and_sign(axis, sign):
    other = "y_m" if axis == "x_m" else "x_m"
    at = ok_state(**{axis: sign * ENV.box_half_m, other: 0.0})
    assert check(at) is None                        # on the edge: inside (the limit is >)
    out = ok_state(**{axis: sign * (ENV.box_half_m + EPS), other: 0.0})
    b = check(out)
    assert b is not None and b.reason == "box", b
    assert b.value == pytest.approx(ENV.box_half_m + EPS, abs=1e-12) and b.limit == ENV.box_half_m
    # on the ground too: the box is not an airborne-only limit
    assert reason(out, airborne=False, flow_checked=False) == "box"


def test_box_is_a_square_not_a_circle():
    # both coordinates just inside: the corner (distance 0.99 m) is inside the 0.7 m half-side square
    c = ENV.box_half_m - EPS
    assert check(ok_state(x_m=c, y_m=-c)) is None
    assert check(ok_state(x_m=-c, y_m=c)) is None


# ------------------------------------------------------------------ heights
def test_max_height_both_sides_airborne_or_not():
    for airborne in (True, False):
        assert check(ok_state(height_m=ENV.max_height_m), airborne, False) is None
        b = check(ok_state(height_m=ENV.max_height_m + EPS), airborne, False)
        assert b is not None and b.reason == "max_height" and b.limit == ENV.max_height_m, b


def test_min_height_both_sides_only_when_airborne():
    assert check(ok_state(height_m=ENV.min_height_m)) is None
    b = check(ok_state(height_m=ENV.min_height_m - EPS))
    assert b is not None and b.reason == "min_height" and b.limit == ENV.min_height_m, b
    assert b.value == pytest.approx(ENV.min_height_m - EPS, abs=1e-12)
    # on the ground (before the take-off ends, during the landing) a low height is no breach
    assert check(ok_state(height_m=0.0), airborne=False, flow_checked=False) is None
    assert check(ok_state(height_m=ENV.min_height_m - EPS), airborne=False, flow_checked=False) is None


# ------------------------------------------------------------------ tilt: roll and pitch, both signs
@pytest.mark.parametrize("axis", ["roll_rad", "pitch_rad"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_tilt_fires_just_outside_on_roll_and_pitch_both_signs(axis, sign):
    other = "pitch_rad" if axis == "roll_rad" else "roll_rad"
    lim = math.radians(ENV.max_tilt_deg)
    assert check(ok_state(**{axis: sign * (lim - EPS), other: 0.0})) is None
    b = check(ok_state(**{axis: sign * (lim + EPS), other: 0.0}))
    assert b is not None and b.reason == "tilt", b
    assert b.value == pytest.approx(ENV.max_tilt_deg, abs=1e-3) and b.limit == ENV.max_tilt_deg
    assert reason(ok_state(**{axis: sign * (lim + EPS), other: 0.0}), airborne=False, flow_checked=False) == "tilt"


def test_tilt_combines_roll_and_pitch():
    # 20.2 deg roll and 20.2 deg pitch: each alone is well inside 28 deg, together they tilt 28.27 deg
    r = math.radians(20.2)
    tilt = math.degrees(math.acos(math.cos(r) ** 2))
    assert tilt > ENV.max_tilt_deg
    b = check(ok_state(roll_rad=r, pitch_rad=-r))
    assert b is not None and b.reason == "tilt" and b.value == pytest.approx(tilt, abs=1e-9), b
    assert check(ok_state(roll_rad=math.radians(19.0), pitch_rad=math.radians(19.0))) is None


# ------------------------------------------------------------------ horizontal speed
@pytest.mark.parametrize("axis", ["vn_m_s", "ve_m_s"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_speed_fires_just_outside_on_both_axes_and_signs(axis, sign):
    other = "ve_m_s" if axis == "vn_m_s" else "vn_m_s"
    assert check(ok_state(**{axis: sign * ENV.max_speed_m_s, other: 0.0})) is None
    b = check(ok_state(**{axis: sign * (ENV.max_speed_m_s + EPS), other: 0.0}))
    assert b is not None and b.reason == "speed" and b.limit == ENV.max_speed_m_s, b
    assert b.value == pytest.approx(ENV.max_speed_m_s + EPS, abs=1e-12)


def test_speed_is_the_horizontal_norm():
    v = ENV.max_speed_m_s / math.sqrt(2)
    assert check(ok_state(vn_m_s=-v * (1 - 1e-6), ve_m_s=v * (1 - 1e-6))) is None
    b = check(ok_state(vn_m_s=-v * (1 + 1e-6), ve_m_s=v * (1 + 1e-6)))  # each component well inside
    assert b is not None and b.reason == "speed", b


# ------------------------------------------------------------------ yaw rate
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_yaw_rate_fires_just_outside_both_signs(sign):
    lim = math.radians(ENV.max_yaw_rate_deg_s)
    assert check(ok_state(yaw_rate_rad_s=sign * (lim - EPS))) is None
    b = check(ok_state(yaw_rate_rad_s=sign * (lim + EPS)))
    assert b is not None and b.reason == "yaw_rate" and b.limit == ENV.max_yaw_rate_deg_s, b
    assert b.value == pytest.approx(ENV.max_yaw_rate_deg_s, abs=1e-3)


# ------------------------------------------------------------------ range finder and estimator (airborne only)
def test_range_lost_at_the_timeout_only_when_airborne():
    at = ok_state(t_range_s=T - ENV.sensor_timeout_s)
    assert check(at) is None
    stale = ok_state(t_range_s=T - ENV.sensor_timeout_s - EPS)
    b = check(stale)
    assert b is not None and b.reason == "range_lost" and b.limit == ENV.sensor_timeout_s, b
    assert b.value == pytest.approx(ENV.sensor_timeout_s + EPS, abs=1e-9)
    never = check(ok_state(t_range_s=None))
    assert never is not None and never.reason == "range_lost" and never.value == math.inf
    for s in (stale, ok_state(t_range_s=None)):
        assert check(s, airborne=False, flow_checked=False) is None


def test_estimator_position_invalid_only_when_airborne():
    b = check(ok_state(position_valid=False))
    assert b is not None and b.reason == "position_invalid", b
    assert check(ok_state(position_valid=False), airborne=False, flow_checked=False) is None


def test_stale_local_position_aborts_when_airborne():
    assert check(ok_state(t_position_s=T - ENV.sensor_timeout_s)) is None
    b = check(ok_state(t_position_s=T - ENV.sensor_timeout_s - 0.01))
    assert b is not None and b.reason == "position_invalid", b
    assert b.value == pytest.approx(ENV.sensor_timeout_s + 0.01, abs=1e-9) and b.limit == ENV.sensor_timeout_s
    assert "no local position" in b.text
    # with the flow check off as well (the position check is not part of it)
    b2 = check(ok_state(t_position_s=T - 2.0), airborne=True, flow_checked=False)
    assert b2 is not None and b2.reason == "position_invalid" and b2.value == pytest.approx(2.0)
    # on the ground, or before any position arrived: no breach
    assert check(ok_state(t_position_s=T - 2.0), airborne=False, flow_checked=False) is None
    assert check(ok_state(t_position_s=None)) is None


# ------------------------------------------------------------------ optical flow (only where it is checked)
def test_flow_lost_at_the_timeout_only_when_flow_checked():
    assert check(ok_state(t_flow_s=T - ENV.sensor_timeout_s)) is None
    stale = ok_state(t_flow_s=T - ENV.sensor_timeout_s - EPS)
    b = check(stale)
    assert b is not None and b.reason == "flow_lost" and b.limit == ENV.sensor_timeout_s, b
    assert b.value == pytest.approx(ENV.sensor_timeout_s + EPS, abs=1e-9)
    never = check(ok_state(t_flow_s=None))
    assert never is not None and never.reason == "flow_lost" and never.value == math.inf
    # not checked (below flow_min_height_m, on the ground): silent flow is no breach
    for s in (stale, ok_state(t_flow_s=None)):
        assert check(s, airborne=True, flow_checked=False) is None
        assert check(s, airborne=False, flow_checked=False) is None
    # the flag alone decides, not the airborne phase
    assert reason(stale, airborne=False, flow_checked=True) == "flow_lost"


@pytest.mark.parametrize("env", [ENV, Envelope()], ids=["plan", "default"])
def test_flow_quality_one_below_the_minimum_fires(env):
    s = ok_state(height_m=0.6, t_armed_s=None)
    lim = env.min_flow_quality
    assert env is ENV or lim == 50          # the default of the plan format
    assert check_envelope(replace(s, flow_quality=lim), env, True, True) is None
    b = check_envelope(replace(s, flow_quality=lim - 1), env, True, True)
    assert b is not None and b.reason == "flow_quality" and b.value == lim - 1 and b.limit == lim, b
    assert check_envelope(replace(s, flow_quality=lim - 1), env, True, False) is None
    assert check_envelope(replace(s, flow_quality=None), env, True, True) is None  # no quality field yet


# ------------------------------------------------------------------ battery and time
def test_battery_both_sides_and_unknown():
    for airborne in (True, False):
        assert check(ok_state(battery_pct=ENV.min_battery_pct), airborne, False) is None
        b = check(ok_state(battery_pct=ENV.min_battery_pct - 0.01), airborne, False)
        assert b is not None and b.reason == "battery" and b.limit == ENV.min_battery_pct, b
        assert b.value == pytest.approx(ENV.min_battery_pct - 0.01)
    assert check(ok_state(battery_pct=None)) is None


def test_time_limit_both_sides_and_before_arming():
    assert check(ok_state(t_armed_s=T - ENV.max_time_s)) is None
    b = check(ok_state(t_armed_s=T - ENV.max_time_s - 0.01))
    assert b is not None and b.reason == "time_limit" and b.limit == ENV.max_time_s, b
    assert b.value == pytest.approx(ENV.max_time_s + 0.01, abs=1e-9)
    assert reason(ok_state(t_armed_s=T - ENV.max_time_s - 0.01), airborne=False, flow_checked=False) == "time_limit"
    assert check(ok_state(t_armed_s=None)) is None


# ------------------------------------------------------------------ what is reported when several break
def test_the_first_limit_in_order_is_reported():
    # every limit broken at once: the time limit comes first, then the box, ...
    s = ok_state(t_armed_s=T - 200, x_m=-2.0, height_m=5.0, roll_rad=1.0, vn_m_s=-5.0, yaw_rate_rad_s=-5.0,
                 t_range_s=None, t_flow_s=None, flow_quality=0, t_position_s=T - 5, battery_pct=1.0)
    order = ["time_limit", "box", "max_height", "tilt", "speed", "yaw_rate", "range_lost", "flow_lost",
             "position_invalid", "battery"]
    fixes = {"time_limit": {"t_armed_s": None}, "box": {"x_m": 0.0}, "max_height": {"height_m": 0.6},
             "tilt": {"roll_rad": 0.0}, "speed": {"vn_m_s": 0.0}, "yaw_rate": {"yaw_rate_rad_s": 0.0},
             "range_lost": {"t_range_s": T}, "flow_lost": {"t_flow_s": T, "flow_quality": 200},
             "position_invalid": {"t_position_s": T}, "battery": {"battery_pct": 90.0}}
    for r in order:
        assert reason(s) == r
        s = replace(s, **fixes[r])
    assert check(s) is None


# ------------------------------------------------------------------ exactly at the computed limits
def test_tilt_and_yaw_rate_exactly_at_their_limit_are_inside():
    # the limit set to the very value the state gives (its degrees, computed as the envelope does)
    s = ok_state(roll_rad=0.3, pitch_rad=-0.2, yaw_rate_rad_s=-1.1)
    tilt = math.degrees(math.acos(math.cos(0.3) * math.cos(-0.2)))
    yr = math.degrees(1.1)
    env = replace(ENV, max_tilt_deg=tilt, max_yaw_rate_deg_s=yr)
    assert check_envelope(s, env, True, True) is None
    b = check_envelope(s, replace(env, max_tilt_deg=math.nextafter(tilt, 0.0)), True, True)
    assert b is not None and (b.reason, b.value) == ("tilt", tilt), b
    b = check_envelope(s, replace(env, max_yaw_rate_deg_s=math.nextafter(yr, 0.0)), True, True)
    assert b is not None and (b.reason, b.value) == ("yaw_rate", yr), b


# ------------------------------------------------------------------ what each breach says (value, limit, text)
def test_every_breach_reports_its_value_limit_and_text():
    cases = [
        (ok_state(t_armed_s=T - 100.25), {}, ("time_limit", 100.25, 100.0,
                                               "plan time limit: 100.2 s since arming > 100 s")),
        (ok_state(x_m=-0.75, y_m=0.5), {}, ("box", 0.75, 0.7, "left the box: x -0.75 m, y +0.50 m (half side 0.7 m)")),
        (ok_state(x_m=0.25, y_m=-0.875), {}, ("box", 0.875, 0.7,
                                              "left the box: x +0.25 m, y -0.88 m (half side 0.7 m)")),
        (ok_state(height_m=1.375), {}, ("max_height", 1.375, 1.3, "height 1.38 m > 1.3 m")),
        (ok_state(height_m=0.125), {}, ("min_height", 0.125, 0.25, "height 0.12 m < 0.25 m")),
        (ok_state(roll_rad=0.0, pitch_rad=math.radians(30.0)), {}, ("tilt", pytest.approx(30.0, abs=1e-9), 28.0,
                                                                       "tilt 30.0 deg > 28 deg")),
        (ok_state(vn_m_s=0.75, ve_m_s=-1.0), {}, ("speed", 1.25, 1.1, "horizontal speed 1.25 m/s > 1.1 m/s")),
        (ok_state(yaw_rate_rad_s=-math.radians(75.0)), {}, ("yaw_rate", pytest.approx(75.0, abs=1e-9),
                                                              60.0, "yaw rate 75.0 deg/s > 60 deg/s")),
        (ok_state(t_range_s=T - 0.5), {}, ("range_lost", 0.5, 0.375,
                                           "range finder invalid or silent for 0.50 s (> 0.375 s)")),
        (ok_state(t_range_s=None), {}, ("range_lost", math.inf, 0.375,
                                        "range finder invalid or silent for inf s (> 0.375 s)")),
        (ok_state(position_valid=False), {}, ("position_invalid", 0.0, 1.0,
                                              "the estimator's local position is not valid")),
        (ok_state(t_flow_s=T - 1.25), {}, ("flow_lost", 1.25, 0.375, "optical flow silent for 1.25 s (> 0.375 s)")),
        (ok_state(flow_quality=12), {}, ("flow_quality", 12, 50, "optical-flow quality 12 < 50")),
        (ok_state(t_position_s=T - 0.625), {}, ("position_invalid", 0.625, 0.375, "no local position for 0.62 s")),
        (ok_state(battery_pct=21.5), {}, ("battery", 21.5, 22.0, "battery 22 % < 22 %")),
        (ok_state(battery_pct=9.0), {}, ("battery", 9.0, 22.0, "battery 9 % < 22 %")),
    ]
    for s, kw, (reason_, value, limit, text) in cases:
        b = check(s, **kw)
        assert b is not None, (reason_, s)
        assert (b.reason, b.limit, b.text) == (reason_, limit, text), b
        assert b.value == value, b
