"""Plan validation (flight/plan.py), both ways: every rule accepts at its limit and refuses just past it, the
plan is a TOML file in tmp_path read through load_plan, and a refusal is one line that starts with the file
and names the key and the value."""
from __future__ import annotations

import math

import pytest

from tricopter_gcs.errors import InputError
from tricopter_gcs.flight.plan import Criteria, Envelope, Gates, load_plan
from tricopter_gcs.flight import plan as plan_mod


def toml(plan: str = "", envelope: str = "", gates: str = "", criteria: str = "", segments: str | None = None,
         takeoff: str = "height_m = 0.5\nclimb_m_s = 0.5", hold: str = "duration_s = 2") -> str:
    """A valid plan (nominal 3 s: 0.5 m at 0.5 m/s, a 2 s hold) with lines added to each table."""
    if segments is None:
        segments = (f'[[segment]]\ntype = "takeoff"\n{takeoff}\n\n[[segment]]\ntype = "hold"\n{hold}\n\n'
                    '[[segment]]\ntype = "land"\n')
    return (f'[plan]\nname = "v"\n{plan}\n\n[envelope]\n{envelope}\n\n[gates]\n{gates}\n\n[criteria]\n{criteria}\n\n'
            f"{segments}")


def load(tmp_path, text: str):
    p = tmp_path / "plan.toml"
    p.write_text(text)
    return load_plan(p)


def refused(tmp_path, text: str, key: str, value: str, why: str = "") -> str:
    with pytest.raises(InputError) as ei:
        load(tmp_path, text)
    msg = str(ei.value)
    assert msg.startswith(f"{tmp_path / 'plan.toml'}: "), msg
    assert "\n" not in msg, msg
    assert f"{key} = {value}" in msg, (key, value, msg)
    assert why in msg, (why, msg)
    return msg


def test_the_base_plan_is_valid(tmp_path):
    p = load(tmp_path, toml())
    assert [s.type for s in p.segments] == ["takeoff", "hold", "land"]
    assert p.nominal_duration_s() == pytest.approx(3.0)


# ------------------------------------------------------------------ the box: x and y, both signs, at 80 %
@pytest.mark.parametrize("key", ["dx_m", "dy_m"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_step_set_point_box_at_80_percent_in_x_and_y_both_signs(tmp_path, key, sign):
    env = "box_half_m = 1.0"
    seg = lambda d: toml(envelope=env, hold=f"duration_s = 2\n\n[[segment]]\ntype = \"step\"\n{key} = {d!r}\nduration_s = 2")  # noqa: E731
    p = load(tmp_path, seg(sign * 0.8))
    assert p.setpoint_track()[2][0 if key == "dx_m" else 1] == sign * 0.8
    val = (sign * 0.801, 0.0) if key == "dx_m" else (0.0, sign * 0.801)
    refused(tmp_path, seg(sign * 0.801), "segment[3] set-point x_m, y_m", repr(val), "80 % of the envelope box")


@pytest.mark.parametrize("axis", ["x_m", "y_m"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_goto_set_point_box_in_x_and_y_both_signs(tmp_path, axis, sign):
    env = "box_half_m = 0.5"
    seg = lambda v: toml(envelope=env, hold=f"duration_s = 2\n\n[[segment]]\ntype = \"goto\"\n{axis} = {v!r}\nduration_s = 2")  # noqa: E731
    load(tmp_path, seg(sign * 0.4))
    val = (sign * 0.41, 0.0) if axis == "x_m" else (0.0, sign * 0.41)
    refused(tmp_path, seg(sign * 0.41), "segment[3] set-point x_m, y_m", repr(val))


def test_the_box_holds_the_sum_of_the_steps(tmp_path):
    two = ('duration_s = 2\n\n[[segment]]\ntype = "step"\ndy_m = -0.5\nduration_s = 2\n\n'
           '[[segment]]\ntype = "step"\ndy_m = {d}\nduration_s = 2')
    load(tmp_path, toml(envelope="box_half_m = 1.0", hold=two.format(d=-0.3)))        # -0.8: on the margin
    refused(tmp_path, toml(envelope="box_half_m = 1.0", hold=two.format(d=-0.31)), "segment[4] set-point x_m, y_m",
            "(0.0, -0.81)")


# ------------------------------------------------------------------ heights: the 90 % ceiling and the floor
def test_ceiling_margin_is_90_percent_of_max_height(tmp_path):
    env = "max_height_m = 1.0"
    p = load(tmp_path, toml(envelope=env, takeoff="height_m = 0.9\nclimb_m_s = 0.5"))
    assert p.segments[0].height_m == 0.9
    refused(tmp_path, toml(envelope=env, takeoff="height_m = 0.901\nclimb_m_s = 0.5"), "segment[1] set-point height_m",
            "0.901", "above 90 % of envelope.max_height_m (1)")
    # a step up to the ceiling, and just past it
    step = 'duration_s = 2\n\n[[segment]]\ntype = "step"\ndz_m = {d}\nduration_s = 2'
    load(tmp_path, toml(envelope="max_height_m = 2.0", hold=step.format(d=1.3)))        # 0.5 + 1.3 = 1.8
    refused(tmp_path, toml(envelope="max_height_m = 2.0", hold=step.format(d=1.31)), "segment[3] set-point height_m",
            "1.81")


def test_floor_is_min_height_plus_5_cm_except_for_the_land(tmp_path):
    env = "min_height_m = 0.2"
    load(tmp_path, toml(envelope=env, takeoff="height_m = 0.25\nclimb_m_s = 0.5"))
    refused(tmp_path, toml(envelope=env, takeoff="height_m = 0.249\nclimb_m_s = 0.5"), "segment[1] set-point height_m",
            "0.249", "below envelope.min_height_m + 0.05 m (0.25)")
    step = 'duration_s = 2\n\n[[segment]]\ntype = "step"\ndz_m = {d}\nduration_s = 2'
    refused(tmp_path, toml(envelope=env, hold=step.format(d=-0.26)), "segment[3] set-point height_m", "0.24")
    # the land segment's set-point is 0 m: no floor (and the ceiling is not checked for it either)
    assert load(tmp_path, toml(envelope=env)).setpoint_track()[-1][2] == 0.0


def test_min_height_must_be_below_max_height(tmp_path):
    load(tmp_path, toml(envelope="min_height_m = 0.3\nmax_height_m = 1.0", takeoff="height_m = 0.5\nclimb_m_s = 0.5"))
    refused(tmp_path, toml(envelope="min_height_m = 1.0\nmax_height_m = 1.0"), "envelope.min_height_m", "1.0",
            "must be below envelope.max_height_m (1)")


# ------------------------------------------------------------------ durations
@pytest.mark.parametrize("typ, body", [("hold", ""), ("step", "dx_m = 0.1\n"), ("goto", "x_m = 0.1\n")])
def test_zero_length_hold_step_goto_refused(tmp_path, typ, body):
    seg = lambda d: toml(hold=f'duration_s = 2\n\n[[segment]]\ntype = "{typ}"\n{body}{d}')  # noqa: E731
    # 0 is inside the number's range (>= 0): the refusal is the segment's own rule "> 0"
    refused(tmp_path, seg("duration_s = 0"), "segment[3].duration_s", "0.0", f"a {typ} needs a duration_s > 0")
    refused(tmp_path, seg(""), "segment[3].duration_s", "None", f"a {typ} needs a duration_s > 0")
    refused(tmp_path, seg("duration_s = -0.001"), "segment[3].duration_s", "-0.001", "expected >= 0")
    assert load(tmp_path, seg("duration_s = 0.001")).segments[2].duration_s == 0.001


@pytest.mark.parametrize("typ", ["takeoff", "land"])
def test_takeoff_and_land_may_have_no_duration(tmp_path, typ):
    p = load(tmp_path, toml(takeoff="height_m = 0.5\nclimb_m_s = 0.5\nduration_s = 0"))
    assert p.segments[0].duration_s == 0.0 and p.segments[-1].duration_s == 0.0


def test_plan_must_fit_in_max_time(tmp_path):
    # nominal 3 s: 0.5 m at 0.5 m/s and a 2 s hold
    assert load(tmp_path, toml(envelope="max_time_s = 3.0")).envelope.max_time_s == 3.0
    refused(tmp_path, toml(envelope="max_time_s = 2.99"), "envelope.max_time_s", "2.99",
            "shorter than the plan's nominal duration (3.0 s)")


def test_takeoff_needs_a_height(tmp_path):
    refused(tmp_path, toml(takeoff="climb_m_s = 0.5"), "segment[1].height_m", "None", "a takeoff needs height_m")


# ------------------------------------------------------------------ order of the segments
def test_segment_order(tmp_path):
    hold = '[[segment]]\ntype = "hold"\nduration_s = 1\n'
    take = '[[segment]]\ntype = "takeoff"\nheight_m = 0.5\n'
    land = '[[segment]]\ntype = "land"\n'
    refused(tmp_path, toml(segments=hold + land), "segment[1].type", "'hold'", "the first segment must be a takeoff")
    refused(tmp_path, toml(segments=take + hold), "segment[2].type", "'hold'", "the last segment must be a land")
    refused(tmp_path, toml(segments=take + take + land), "segment[2].type", "'takeoff'", "takeoff only first")
    refused(tmp_path, toml(segments=take + land + hold + land), "segment[2].type", "'land'", "land only last")
    refused(tmp_path, toml(segments=""), "segment", "None", "expected at least one [[segment]]")
    msg = refused(tmp_path, "segment = []\n" + toml(segments=""), "segment", "[]", "expected at least one [[segment]]")
    assert ": segment = []" in msg
    assert [s.type for s in load(tmp_path, toml(segments=take + land)).segments] == ["takeoff", "land"]


@pytest.mark.parametrize("typ, key, val", [("hold", "dx_m", "0.1"), ("land", "height_m", "0.5"),
                                           ("takeoff", "x_m", "0.1"), ("step", "yaw_deg", "10"),
                                           ("goto", "dyaw_deg", "5")])
def test_keys_of_another_segment_type_refused(tmp_path, typ, key, val):
    segs = {"takeoff": 0, "hold": 1, "land": 2}
    text = toml(hold=f"duration_s = 2\n\n[[segment]]\ntype = \"{typ}\"\nduration_s = 1\n{key} = {val}") \
        if typ in ("step", "goto") else None
    if text is None:
        i = segs[typ]
        base = toml()
        parts = base.split("[[segment]]")
        parts[i + 1] = parts[i + 1].rstrip("\n") + f"\n{key} = {val}\n\n"
        text = "[[segment]]".join(parts)
        where = f"segment[{i + 1}].{key}"
    else:
        where = f"segment[3].{key}"
    refused(tmp_path, text, where, val, "unknown key")


# ------------------------------------------------------------------ segment values
@pytest.mark.parametrize("key, lo, hi", [("dx_m", -50.0, 50.0), ("dy_m", -50.0, 50.0), ("dz_m", -50.0, 50.0),
                                         ("dyaw_deg", -180.0, 180.0)])
def test_step_values_range(tmp_path, key, lo, hi):
    seg = lambda v: toml(envelope="box_half_m = 50\nmax_height_m = 100\nmin_height_m = 0", hold=(  # noqa: E731
        f'duration_s = 2\n\n[[segment]]\ntype = "step"\n{key} = {v!r}\nduration_s = 2'))
    for bad in (lo - 0.001, hi + 0.001):
        refused(tmp_path, seg(bad), f"segment[3].{key}", repr(bad), "expected")
    for edge in (lo, hi):
        # at the edge the number passes; a set-point that far is refused by the envelope instead (or flies)
        try:
            load(tmp_path, seg(edge))
        except InputError as exc:
            assert "set-point" in str(exc) and f".{key} =" not in str(exc), str(exc)


def test_takeoff_height_is_open_at_zero_and_climb_rate_range(tmp_path):
    refused(tmp_path, toml(takeoff="height_m = 0.0"), "segment[1].height_m", "0.0", "expected > 0")
    msg = refused(tmp_path, toml(takeoff="height_m = 0.001"), "segment[1] set-point height_m", "0.001")
    assert "expected >" not in msg
    refused(tmp_path, toml(takeoff="height_m = 100.001"), "segment[1].height_m", "100.001", "expected <= 100")
    for c in (0.05, 3.0):
        assert load(tmp_path, toml(takeoff=f"height_m = 0.5\nclimb_m_s = {c}", envelope="max_time_s = 20"))\
            .segments[0].climb_m_s == c
    for c in (0.049, 3.001):
        refused(tmp_path, toml(takeoff=f"height_m = 0.5\nclimb_m_s = {c}"), "segment[1].climb_m_s", repr(c))
    refused(tmp_path, toml(takeoff='height_m = 0.5\nmethod = "manual"'), "segment[1].method", "'manual'",
            "expected one of px4, offboard")
    assert load(tmp_path, toml(takeoff='height_m = 0.5\nclimb_m_s = 0.5\nmethod = "px4"')).segments[0].method == "px4"
    refused(tmp_path, toml(hold="duration_s = 3600.001"), "segment[2].duration_s", "3600.001", "expected <= 3600")
    refused(tmp_path, toml(hold='duration_s = 2\n\n[[segment]]\ntype = "goto"\nyaw_deg = -180.5\nduration_s = 1'),
            "segment[3].yaw_deg", "-180.5")
    refused(tmp_path, toml(hold='duration_s = 2\n\n[[segment]]\ntype = "loiter"'), "segment[3].type", "'loiter'")


# ------------------------------------------------------------------ every numeric limit of the tables
#: the plan format's ranges, written out here (not read from plan.py: a changed limit must fail a test)
LIMITS = {
    "envelope": {"box_half_m": (0.05, 50.0), "max_height_m": (0.1, 100.0), "min_height_m": (0.0, 10.0),
                 "max_tilt_deg": (1.0, 90.0), "max_speed_m_s": (0.05, 20.0), "max_yaw_rate_deg_s": (1.0, 1000.0),
                 "min_flow_quality": (0, 255, True), "flow_min_height_m": (0.0, 10.0),
                 "sensor_timeout_s": (0.01, 10.0), "telemetry_timeout_s": (0.1, 60.0),
                 "min_battery_pct": (0.0, 100.0), "max_time_s": (1.0, 3600.0), "abort_hold_s": (0.0, 60.0),
                 "disarm_below_m": (0.0, 5.0), "confirm_timeout_s": (1.0, 600.0)},
    "gates": {"min_battery_pct": (0.0, 100.0), "sensor_window_s": (0.05, 30.0)},
    "criteria": {"settle_s": (0.0, 600.0), "hold_rms_m": (0.0, 10.0), "hold_max_m": (0.0, 10.0),
                 "height_rms_m": (0.0, 10.0), "height_max_m": (0.0, 10.0), "yaw_drift_rad_s": (0.0, 10.0),
                 "rise_s": (0.0, 600.0), "overshoot_pct": (0.0, 1000.0), "settling_s": (0.0, 600.0),
                 "settling_band": (0.001, 1.0), "servo_trim_max": (0.0, 1.0), "servo_spread_max": (0.0, 2.0),
                 "motor_headroom_min": (0.0, 1.0)},
}


def _cases():
    return [(table, key, lim[0], lim[1], len(lim) == 3) for table, keys in LIMITS.items() for key, lim in keys.items()]


def test_every_numeric_key_has_its_range_written_here():
    assert set(LIMITS["envelope"]) == set(plan_mod._LIMITS_ENVELOPE)
    assert set(LIMITS["gates"]) == set(plan_mod._LIMITS_GATES)
    assert set(LIMITS["criteria"]) == set(plan_mod._LIMITS_CRITERIA)


#: what else a value at its limit needs to make the plan valid
_CONTEXT = {
    ("envelope", "max_height_m", "lo"): dict(envelope="min_height_m = 0.0", takeoff="height_m = 0.09\nclimb_m_s = 0.5"),
    ("envelope", "min_height_m", "hi"): dict(envelope="max_height_m = 20.0", takeoff="height_m = 12\nclimb_m_s = 3.0"),
    ("envelope", "max_time_s", "lo"): dict(takeoff="height_m = 0.5\nclimb_m_s = 1.0", hold="duration_s = 0.5"),
}


@pytest.mark.parametrize("table, key, lo, hi, integer", _cases(), ids=[f"{c[0]}.{c[1]}" for c in _cases()])
def test_every_table_limit_both_ways(tmp_path, table, key, lo, hi, integer):
    def text(v, side):
        ctx = dict(_CONTEXT.get((table, key, side), {}))
        extra = ctx.pop(table, "")
        ctx[table] = f"{key} = {'true' if v is True else repr(v)}\n{extra}"
        return toml(**ctx)

    step = 1 if integer else 0.001
    for side, edge, bad in (("lo", lo, lo - step), ("hi", hi, hi + step)):
        p = load(tmp_path, text(int(edge) if integer else float(edge), side))
        got = getattr(getattr(p, table), key)
        assert got == edge and type(got) is (int if integer else float), (key, got)
        refused(tmp_path, text(bad, side), f"{table}.{key}", repr(bad), f"expected {'>=' if side == 'lo' else '<='}")
    refused(tmp_path, text(True, "lo"), f"{table}.{key}", "True", "expected a number")
    refused(tmp_path, text("1", "lo"), f"{table}.{key}", "'1'", "expected a number")
    if integer:
        refused(tmp_path, text(float(lo) + 1.0, "lo"), f"{table}.{key}", repr(float(lo) + 1.0), "expected an integer")
    # TOML's nan and inf
    for special in ("nan", "inf"):
        with pytest.raises(InputError) as ei:
            load(tmp_path, toml(**{table: f"{key} = {special}"}))
        assert f"{table}.{key} = {special}" in str(ei.value), str(ei.value)


def test_a_segment_may_override_criteria_and_is_checked_too(tmp_path):
    text = toml(criteria="hold_rms_m = 0.07", hold="duration_s = 2\ncriteria = { hold_max_m = 0.2 }")
    p = load(tmp_path, text)
    assert p.segments[1].criteria.hold_max_m == 0.2 and p.segments[1].criteria.hold_rms_m == 0.07
    assert p.segments[0].criteria.hold_max_m == Criteria().hold_max_m and p.criteria.hold_rms_m == 0.07
    refused(tmp_path, toml(hold="duration_s = 2\ncriteria = { hold_max_m = 10.5 }"), "segment[2].criteria.hold_max_m",
            "10.5", "expected <= 10")
    refused(tmp_path, toml(hold="duration_s = 2\ncriteria = { hold_max_cm = 5 }"), "segment[2].criteria.hold_max_cm",
            "5", "wrong unit? this key is hold_max_m")


# ------------------------------------------------------------------ the [plan] table and the file itself
def test_plan_table_rules(tmp_path):
    refused(tmp_path, toml(plan='setpoints = "manual"'), "plan.setpoints", "'manual'", "expected one of offboard, hold")
    assert load(tmp_path, toml(plan='setpoints = "hold"')).setpoints == "hold"
    for r in (1.0, 100.0):
        assert load(tmp_path, toml(plan=f"setpoint_rate_hz = {r}")).setpoint_rate_hz == r
    for r in (0.999, 100.001):
        refused(tmp_path, toml(plan=f"setpoint_rate_hz = {r}"), "plan.setpoint_rate_hz", repr(r))
    refused(tmp_path, toml().replace('name = "v"', 'name = "  "'), "plan.name", "'  '", "non-empty string")
    refused(tmp_path, toml().replace('name = "v"', "name = 3"), "plan.name", "3", "non-empty string")
    assert load(tmp_path, toml().replace('name = "v"', 'name = " padded "')).name == "padded"
    assert load(tmp_path, toml().replace('name = "v"\n', "")).name == "plan"   # the file's stem
    refused(tmp_path, toml(plan="description = 5"), "plan.description", "5", "expected a string")
    refused(tmp_path, toml(plan='params_file = ""'), "plan.params_file", "''", "expected a file name")
    refused(tmp_path, toml(plan="params_file = 7"), "plan.params_file", "7", "expected a file name")
    refused(tmp_path, toml(plan="author = 'x'"), "plan.author", "'x'", "unknown key")
    refused(tmp_path, toml() + "\n[extra]\na = 1\n", "extra", "{'a': 1}", "unknown key")
    refused(tmp_path, "gates = 3\n" + toml().replace("[gates]\n", "", 1), "gates", "3", "expected a table")
    refused(tmp_path, toml(envelope='abort_action = "flip"'), "envelope.abort_action", "'flip'",
            "expected one of land, hold_then_land, disarm")
    for a in ("land", "hold_then_land", "disarm"):
        assert load(tmp_path, toml(envelope=f'abort_action = "{a}"')).envelope.abort_action == a
    refused(tmp_path, toml(gates='allow_param_diff = "yes"'), "gates.allow_param_diff", "'yes'", "expected true or false")
    assert load(tmp_path, toml(gates="allow_param_diff = true")).gates.allow_param_diff is True


def test_params_file_resolved_beside_the_plan(tmp_path):
    (tmp_path / "cfg.params").write_text("# nothing\n")
    p = load(tmp_path, toml(plan='params_file = "cfg.params"'))
    assert p.params_file == str(tmp_path / "cfg.params")
    q = load(tmp_path, toml(plan='params_file = "missing.params"'))
    assert q.params_file == "missing.params"  # left as given: the CLI names it when it is not found


def test_invalid_toml_names_the_file(tmp_path):
    with pytest.raises(InputError) as ei:
        load(tmp_path, toml() + "\n[envelope\n")
    assert str(ei.value).startswith(f"{tmp_path / 'plan.toml'}: invalid TOML")


def test_defaults_of_the_plan_format():
    # the documented defaults (plan.py): a plan that leaves a table out flies these
    e, g, c = Envelope(), Gates(), Criteria()
    assert (e.box_half_m, e.max_height_m, e.min_height_m, e.max_tilt_deg, e.max_speed_m_s, e.max_yaw_rate_deg_s,
            e.min_flow_quality, e.flow_min_height_m, e.sensor_timeout_s, e.min_battery_pct, e.max_time_s) == \
        (1.0, 1.5, 0.15, 35.0, 1.5, 90.0, 50, 0.2, 0.5, 20.0, 180.0)
    assert (g.min_battery_pct, g.sensor_window_s, g.allow_param_diff) == (50.0, 1.0, False)
    assert (c.settle_s, c.settling_band, c.motor_headroom_min) == (3.0, 0.1, 0.1)
    assert math.isclose(Envelope().max_height_m * 0.9, 1.35)


# ------------------------------------------------------------------ the set-point track and the nominal duration
TRACK = '''[plan]
name = "track"
description = "every segment type"
[envelope]
box_half_m = 2.0
max_height_m = 2.0
[[segment]]
type = "takeoff"
height_m = 0.5
climb_m_s = 0.25
duration_s = 1.5
[[segment]]
type = "step"
dx_m = 0.25
dy_m = -0.5
dz_m = 0.125
dyaw_deg = 90
duration_s = 3
[[segment]]
type = "goto"
y_m = 0.75
duration_s = 2
[[segment]]
type = "goto"
x_m = -0.5
height_m = 1.0
yaw_deg = -45
climb_m_s = 0.5
duration_s = 4
[[segment]]
type = "hold"
duration_s = 5
[[segment]]
type = "step"
dz_m = -0.5
duration_s = 2.5
[[segment]]
type = "land"
duration_s = 0.5
'''


def test_set_point_track_of_every_segment_type(tmp_path):
    p = load(tmp_path, TRACK)
    q = math.pi / 2
    assert p.setpoint_track() == [(0.0, 0.0, 0.5, 0.0), (0.25, -0.5, 0.625, q), (0.25, 0.75, 0.625, q),
                                  (-0.5, 0.75, 1.0, math.radians(-45)), (-0.5, 0.75, 1.0, math.radians(-45)),
                                  (-0.5, 0.75, 0.5, math.radians(-45)), (-0.5, 0.75, 0.0, math.radians(-45))]
    # the take-off climbs 0.5 m at 0.25 m/s (2 s) and waits 1.5 s; every other segment counts its duration
    assert p.nominal_duration_s() == 2.0 + 1.5 + 3 + 2 + 4 + 5 + 2.5 + 0.5
    assert [s.label for s in p.segments] == ["1:takeoff", "2:step", "3:goto", "4:goto", "5:hold", "6:step", "7:land"]
    s = p.segments
    assert (s[0].height_m, s[0].climb_m_s, s[0].method) == (0.5, 0.25, "offboard")
    assert (s[1].dx_m, s[1].dy_m, s[1].dz_m, s[1].dyaw_deg) == (0.25, -0.5, 0.125, 90.0)
    assert (s[2].x_m, s[2].y_m, s[2].height_m, s[2].yaw_deg) == (None, 0.75, None, None)
    assert (s[3].x_m, s[3].height_m, s[3].yaw_deg, s[3].climb_m_s) == (-0.5, 1.0, -45.0, 0.5)
    assert (p.name, p.description, p.source, p.text) == ("track", "every segment type", str(tmp_path / "plan.toml"),
                                                         TRACK)
    assert (p.setpoints, p.setpoint_rate_hz, p.params_file) == ("offboard", 10.0, None)


def test_nominal_duration_counts_the_climb_from_the_height_before():
    from tricopter_gcs.flight.plan import parse_plan

    text = TRACK.replace("height_m = 0.5\nclimb_m_s = 0.25", "height_m = 0.75\nclimb_m_s = 0.25")
    p = parse_plan(text, "t.toml")
    assert p.nominal_duration_s() == 3.0 + 1.5 + 3 + 2 + 4 + 5 + 2.5 + 0.5
    assert p.source == "t.toml" and p.params_file is None


# ------------------------------------------------------------------ messages: unit hints, tables, finite numbers
def test_unknown_key_hints(tmp_path):
    msg = refused(tmp_path, toml(criteria="motor_pct = 5"), "criteria.motor_pct", "5",
                  "unknown key (wrong unit? this key is motor_headroom_min)")
    msg = refused(tmp_path, toml(takeoff="height_cm = 50\nclimb_m_s = 0.5"), "segment[1].height_cm", "50",
                  "unknown key (wrong unit? this key is height_m)")
    msg = refused(tmp_path, toml(envelope="colour = 'red'"), "envelope.colour", "'red'", "unknown key (known: ")
    assert "wrong unit" not in msg
    assert msg.endswith("(known: abort_action, abort_hold_s, box_half_m, confirm_timeout_s, disarm_below_m, "
                        "flow_min_height_m, max_height_m, max_speed_m_s, max_tilt_deg, max_time_s, "
                        "max_yaw_rate_deg_s, min_battery_pct, min_flow_quality, min_height_m, sensor_timeout_s, "
                        "telemetry_timeout_s)"), msg


def test_segment_tables_and_finite_numbers(tmp_path):
    refused(tmp_path, 'segment = [1]\n' + toml(segments=""), "segment[1]", "1", "expected a table")
    refused(tmp_path, 'segment = "x"\n' + toml(segments=""), "segment", "'x'", "expected at least one [[segment]]")
    refused(tmp_path, toml(hold="duration_s = 2\ncriteria = 3"), "segment[2].criteria", "3", "expected a table")
    refused(tmp_path, toml(envelope="max_tilt_deg = nan"), "envelope.max_tilt_deg", "nan", "expected a finite number")
    refused(tmp_path, toml(hold="duration_s = inf"), "segment[2].duration_s", "inf", "expected a finite number")
    refused(tmp_path, toml(envelope="min_flow_quality = 50.5"), "envelope.min_flow_quality", "50.5",
            "expected an integer")
    refused(tmp_path, toml(takeoff='height_m = "0.5"'), "segment[1].height_m", "'0.5'", "expected a number")


def test_params_file_absolute_or_without_a_base_dir_is_kept(tmp_path):
    from tricopter_gcs.flight.plan import parse_plan

    (tmp_path / "cfg.params").write_text("# nothing\n")
    absolute = str(tmp_path / "cfg.params")
    assert load(tmp_path, toml(plan=f'params_file = "{absolute}"')).params_file == absolute
    assert parse_plan(toml(plan='params_file = "cfg.params"'), "p.toml").params_file == "cfg.params"
    assert parse_plan(toml(plan='params_file = "cfg.params"'), "p.toml", base_dir=tmp_path).params_file == absolute


def test_builtin_plans_and_criteria_fields(tmp_path, monkeypatch):
    from tricopter_gcs.flight.plan import BUILTIN_PLANS, builtin_plan, criteria_fields

    assert BUILTIN_PLANS == ("paper", "acceptance", "identify")
    for name in BUILTIN_PLANS:
        path = builtin_plan(name)
        assert path.name == f"{name}.toml" and path.parent.name == "plans" and path.is_file()
        p = load_plan(name)
        assert p.source == str(path) and [s.type for s in p.segments][0] == "takeoff"
    # a file of that name in the working folder is read instead of the built-in plan
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").write_text(toml())
    assert load_plan("paper").name == "v" and load_plan("paper").source == "paper"
    assert criteria_fields() == list(plan_mod._LIMITS_CRITERIA)


# ------------------------------------------------------------------ every refusal, its whole line
STEP = 'duration_s = 2\n\n[[segment]]\ntype = "step"\n{}\nduration_s = 2'
_T = '[[segment]]\ntype = "takeoff"\nheight_m = 0.5\n'
_H = '[[segment]]\ntype = "hold"\nduration_s = 1\n'
_L = '[[segment]]\ntype = "land"\n'
MESSAGES = [
    (toml(envelope="box_half_m = true"), "envelope.box_half_m = True: expected a number"),
    (toml(envelope="min_flow_quality = 50.5"), "envelope.min_flow_quality = 50.5: expected an integer"),
    (toml(envelope="max_tilt_deg = nan"), "envelope.max_tilt_deg = nan: expected a finite number"),
    (toml(envelope="box_half_m = 0.04"), "envelope.box_half_m = 0.04: expected >= 0.05"),
    (toml(envelope="box_half_m = 50.5"), "envelope.box_half_m = 50.5: expected <= 50"),
    (toml(takeoff="height_m = 0"), "segment[1].height_m = 0: expected > 0"),
    ("plan = 3\n" + toml().replace('[plan]\nname = "v"\n', ""), "plan = 3: expected a table"),
    ("envelope = 3\n" + toml().replace("[envelope]\n", "", 1), "envelope = 3: expected a table"),
    ("gates = 3\n" + toml().replace("[gates]\n", "", 1), "gates = 3: expected a table"),
    ("criteria = 3\n" + toml().replace("[criteria]\n", "", 1), "criteria = 3: expected a table"),
    (toml(criteria="motor_pct = 5"), "criteria.motor_pct = 5: unknown key (wrong unit? this key is "
                                     "motor_headroom_min) (known: height_max_m, height_rms_m, hold_max_m, hold_rms_m, "
                                     "motor_headroom_min, overshoot_pct, rise_s, servo_spread_max, servo_trim_max, "
                                     "settle_s, settling_band, settling_s, yaw_drift_rad_s)"),
    (toml(criteria="height_rms_cm = 5"), "criteria.height_rms_cm = 5: unknown key (wrong unit? this key is "
                                         "height_rms_m) (known: height_max_m, height_rms_m, hold_max_m, hold_rms_m, "
                                         "motor_headroom_min, overshoot_pct, rise_s, servo_spread_max, servo_trim_max, "
                                         "settle_s, settling_band, settling_s, yaw_drift_rad_s)"),
    (toml(criteria="hold_cm = 5"), "criteria.hold_cm = 5: unknown key (wrong unit? this key is hold_max_m) (known: "
                                   "height_max_m, height_rms_m, hold_max_m, hold_rms_m, motor_headroom_min, "
                                   "overshoot_pct, rise_s, servo_spread_max, servo_trim_max, settle_s, settling_band, "
                                   "settling_s, yaw_drift_rad_s)"),
    (toml(takeoff='height_m = 0.5\nmethod_x = 1'), "segment[1].method_x = 1: unknown key (wrong unit? this key is "
                                                   "method) (known: climb_m_s, duration_s, height_m, method)"),
    (toml(plan="author = 'x'"), "plan.author = 'x': unknown key (known: description, name, params_file, "
                                "setpoint_rate_hz, setpoints)"),
    (toml() + "\n[plan_b]\n", "plan_b = {}: unknown key (wrong unit? this key is plan) (known: criteria, envelope, "
                              "gates, plan, segment)"),
    (toml().replace('name = "v"', 'name = ""'), "plan.name = '': expected a non-empty string"),
    (toml(plan="description = 5"), "plan.description = 5: expected a string"),
    (toml(plan='setpoints = "manual"'), "plan.setpoints = 'manual': expected one of offboard, hold"),
    (toml(plan='params_file = ""'), "plan.params_file = '': expected a file name"),
    (toml(gates='allow_param_diff = 1'), "gates.allow_param_diff = 1: expected true or false"),
    (toml(envelope='abort_action = "flip"'), "envelope.abort_action = 'flip': expected one of land, hold_then_land, "
                                             "disarm"),
    (toml(envelope="min_height_m = 1.5"), "envelope.min_height_m = 1.5: must be below envelope.max_height_m (1.5)"),
    (toml(segments=""), "segment = None: expected at least one [[segment]]"),
    ('segment = [1]\n' + toml(segments=""), "segment[1] = 1: expected a table"),
    (toml(hold='duration_s = 2\ncriteria = 3'), "segment[2].criteria = 3: expected a table"),
    (toml(segments=_T + '[[segment]]\ntype = "loiter"\n' + _L),
     "segment[2].type = 'loiter': expected one of takeoff, hold, step, goto, land"),
    (toml(takeoff='height_m = 0.5\nmethod = "manual"'), "segment[1].method = 'manual': expected one of px4, offboard"),
    (toml(takeoff="climb_m_s = 0.5"), "segment[1].height_m = None: a takeoff needs height_m"),
    (toml(hold="duration_s = 0"), "segment[2].duration_s = 0.0: a hold needs a duration_s > 0"),
    (toml(segments=_H + _L), "segment[1].type = 'hold': the first segment must be a takeoff"),
    (toml(segments=_T + _H), "segment[2].type = 'hold': the last segment must be a land"),
    (toml(segments=_T + _L + _H + _L), "segment[2].type = 'land': takeoff only first, land only last"),
    (toml(hold=STEP.format("dy_m = -0.85")), "segment[3] set-point x_m, y_m = (0.0, -0.85): outside 80 % of the "
                                             "envelope box (envelope.box_half_m = 1)"),
    (toml(hold=STEP.format("dx_m = 0.85001\ndy_m = 0.10001")), "segment[3] set-point x_m, y_m = (0.85, 0.1): "
                                                                "outside 80 % of the envelope box (envelope.box_half_m = 1)"),
    (toml(envelope="max_height_m = 1.0", takeoff="height_m = 0.90001\nclimb_m_s = 0.5"),
     "segment[1] set-point height_m = 0.9: above 90 % of envelope.max_height_m (1)"),
    (toml(envelope="min_height_m = 0.2", takeoff="height_m = 0.24999\nclimb_m_s = 0.5"),
     "segment[1] set-point height_m = 0.25: below envelope.min_height_m + 0.05 m (0.25)"),
    (toml(envelope="max_time_s = 2.5"), "envelope.max_time_s = 2.5: shorter than the plan's nominal duration (3.0 s)"),
]


@pytest.mark.parametrize("text, line", MESSAGES, ids=[m[1].split(":")[0] for m in MESSAGES])
def test_every_refusal_is_its_whole_line(tmp_path, text, line):
    with pytest.raises(InputError) as ei:
        load(tmp_path, text)
    assert str(ei.value) == f"{tmp_path / 'plan.toml'}: {line}"


def test_a_plan_without_a_plan_table_is_named_after_its_file(tmp_path):
    p = load(tmp_path, toml().replace('[plan]\nname = "v"\n', ""))
    assert (p.name, p.description, p.setpoints, p.setpoint_rate_hz) == ("plan", "", "offboard", 10.0)


def test_a_plan_text_without_a_source_is_named_plan_in_brackets():
    from tricopter_gcs.flight.plan import parse_plan

    with pytest.raises(InputError) as ei:
        parse_plan(toml(envelope="box_half_m = 0.04"))
    assert str(ei.value) == "<plan>: envelope.box_half_m = 0.04: expected >= 0.05"
    assert parse_plan(toml()).source == "<plan>"


@pytest.mark.parametrize("climb, warned", [(0.3, True), (0.6, True), (0.61, False), (1.0, False)])
def test_a_take_off_that_keeps_the_flow_sensor_blind_is_warned_with_the_numbers(tmp_path, climb, warned):
    """Issue 24: an offboard take-off that climbs through the PX4Flow's 0.3 m minimum distance for half PX4's
    position-loss delay (COM_POS_FS_DELAY, 1 s) or longer is warned of, with the numbers; a faster one is not."""
    p = load(tmp_path, toml(takeoff=f"height_m = 0.5\nclimb_m_s = {climb}"))
    if not warned:
        assert p.warnings == ()
        return
    (w,) = p.warnings
    assert w.startswith(f"segment[1] takeoff: climb_m_s = {climb:g} keeps the flow sensor below its 0.3 m minimum "
                        f"distance for {0.3 / climb:.2f} s, not under 0.5 s"), w
    assert "COM_POS_FS_DELAY" in w and "more than 0.6 m/s" in w


def test_px4_take_off_and_the_built_in_plans_are_not_warned(tmp_path):
    assert load(tmp_path, toml(takeoff='height_m = 0.5\nclimb_m_s = 0.3\nmethod = "px4"')).warnings == ()
    from tricopter_gcs.flight.plan import load_plan

    assert load_plan("paper").warnings == () and load_plan("acceptance").warnings == ()
