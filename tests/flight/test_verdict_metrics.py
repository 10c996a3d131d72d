"""Pass criteria (flight/metrics.py) against hand-made series whose figures are known exactly, and the verdict
that turns a failed criterion into status ``failed`` (flight/evaluate.py, no vehicle):
settling time to the sample, the settling band (and its 2 cm floor), rise and overshoot, the hold statistics
with errors on both sides of the set-point, and both kinds of criterion (<= and >=) at their thresholds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tricopter_gcs.flight.evaluate import evaluate
from tricopter_gcs.flight.metrics import Criterion, SegmentRecord, Series, evaluate_segment, step_response
from tricopter_gcs.flight.plan import Criteria, Segment, parse_plan
from tricopter_gcs.flight.results import results_dict
from tricopter_gcs.flight.runner import EXIT_FAIL, EXIT_PASS, HoverTest, RunOptions

DT = 0.125   # exact in binary: sample times are exact


def _t(n: int, t0: float = 0.0) -> np.ndarray:
    return t0 + DT * np.arange(n)


# ------------------------------------------------------------------ step_response
def test_settling_time_is_the_first_sample_after_the_last_one_outside_the_band():
    t = _t(81, t0=100.0)               # 10 s, starting at autopilot time 100 s (times count from t[0])
    y = np.full(81, 0.5)
    y[:24] = 0.5                       # samples 0..23 (t 0..2.875 s) outside +-0.1 of 1.0
    y[24:] = 0.95                      # from sample 24 (t = 3.0 s) inside, to the end
    r = step_response(t, y, 0.0, 1.0, band=0.1)
    assert r["settling_s"] == 3.0      # exactly: one sample early (2.875) or late (3.125) is wrong


def test_settling_counts_from_the_last_exit_not_the_first_entry():
    t = _t(81)
    y = np.full(81, 1.0)
    y[:8] = 0.0                        # inside from t = 1.0 s ...
    y[40] = 1.2                        # ... out again at 5.0 s (one sample) ...
    r = step_response(t, y, 0.0, 1.0, band=0.1)
    assert r["settling_s"] == 5.125    # ... so settled only from 5.125 s
    y[40] = 0.85                       # out below the target as well (the band is on both sides)
    assert step_response(t, y, 0.0, 1.0, band=0.1)["settling_s"] == 5.125


def test_settling_band_edge_is_inside_and_the_never_settled_and_always_settled_cases():
    t = _t(41)
    y = np.full(41, 0.75)              # |0.75 - 1| = 0.25 exactly: on the edge, inside
    y[:4] = 0.0
    assert step_response(t, y, 0.0, 1.0, band=0.25)["settling_s"] == 0.5
    y[-1] = 0.7                        # the last sample outside: it never settled
    assert step_response(t, y, 0.0, 1.0, band=0.25)["settling_s"] is None
    assert step_response(t, np.full(41, 1.01), 0.0, 1.0, band=0.25)["settling_s"] == 0.0   # inside throughout


def test_rise_time_and_overshoot_of_a_hand_made_step():
    t = _t(41)
    y = np.zeros(41)
    y[3:] = 0.1                        # r = 0.1 exactly from t = 0.375 (step 0 -> 1: r = y)
    y[10:] = 0.9                       # r = 0.9 exactly from t = 1.25
    y[12:] = 1.25                      # 25 % overshoot
    y[16:] = 1.0
    r = step_response(t, y, 0.0, 1.0, band=0.125)
    assert r["rise_s"] == 1.25 - 0.375
    assert r["overshoot_pct"] == 25.0
    assert r["settling_s"] == 2.0
    # a step down, from 1.0 to -1.0 (r = (y - 1) / -2), overshooting to -1.5 (25 %)
    y = np.full(41, 1.0)
    y[3:] = 0.75                       # r = 0.125
    y[10:] = -0.875                    # r = 0.9375
    y[12:] = -1.5                      # r = 1.25
    y[16:] = -1.0
    r = step_response(t, y, 1.0, -1.0, band=0.1)
    assert r["rise_s"] == 1.25 - 0.375
    assert r["overshoot_pct"] == 25.0
    assert r["settling_s"] == 2.0
    # an undershooting step: overshoot 0, not negative
    assert step_response(t, np.where(t < 1, 0.0, 0.9), 0.0, 1.0, band=0.2)["overshoot_pct"] == 0.0


def test_no_step_or_too_few_samples_gives_no_figures():
    t = _t(10)
    none = {"rise_s": None, "overshoot_pct": None, "settling_s": None}
    assert step_response(t, np.ones(10), 1.0, 1.0, band=0.1) == none
    assert step_response(t[:2], np.ones(2), 0.0, 1.0, band=0.1) == none


# ------------------------------------------------------------------ evaluate_segment: steps and the band
def _series(t, x=None, y=None, h=None, yaw=None, servo=None, motor=None) -> Series:
    n = len(t)
    z = np.zeros(n)
    return Series(np.asarray(t, float), z if x is None else np.asarray(x, float), z if y is None else np.asarray(y, float),
                  z if h is None else np.asarray(h, float), z if yaw is None else np.asarray(yaw, float),
                  np.full(n, np.nan) if servo is None else np.asarray(servo, float),
                  np.full(n, np.nan) if motor is None else np.asarray(motor, float))


def _step_record(d, crit: Criteria, t0=10.0, t1=20.0, start=(0.0, 0.0, 0.5, 0.0)) -> SegmentRecord:
    seg = Segment(index=2, type="step", duration_s=t1 - t0, criteria=crit)
    end = tuple(a + b for a, b in zip(start, d))
    return SegmentRecord(segment=seg, t_start_s=t0, t_end_s=t1, sp_start=start, sp_end=end, completed=True)


def test_step_settling_band_is_a_fraction_of_the_step():
    # x steps 0 -> 0.5 m; settling_band 0.1: +-0.05 m. Inside +-0.1 m from 1 s, inside +-0.05 m from 3 s
    t = _t(81, t0=10.0)
    x = np.full(81, 0.5)
    x[:8] = 0.0
    x[8:24] = 0.42                     # 8 cm short: inside 0.1, outside 0.05
    rec = _step_record((0.5, 0.0, 0.0, 0.0), Criteria(settling_band=0.1, settling_s=2.5))
    crit, figs = evaluate_segment(rec, _series(t, x=x, h=np.full(81, 0.5)))
    c = {k.name: k for k in crit}
    assert set(c) == {"x_rise_s", "x_overshoot_pct", "x_settling_s"}      # only the axis that steps
    assert c["x_settling_s"].value == 3.0 and not c["x_settling_s"].passed   # 3.0 > 2.5
    assert figs["x_step"]["settling_s"] == 3.0 and figs["x_step"]["to"] == 0.5
    # a band twice as wide settles at 1.0 s and passes
    crit2, _ = evaluate_segment(_step_record((0.5, 0.0, 0.0, 0.0), Criteria(settling_band=0.2, settling_s=2.5)),
                                _series(t, x=x, h=np.full(81, 0.5)))
    c2 = {k.name: k for k in crit2}
    assert c2["x_settling_s"].value == 1.0 and c2["x_settling_s"].passed


def test_step_settling_band_has_a_2_cm_floor():
    # a 0.1 m height step with band 0.1 would be +-1 cm: the floor makes it +-2 cm
    t = _t(81, t0=10.0)
    h = np.full(81, 0.6)
    h[:8] = 0.5
    h[8:16] = 0.585                    # 1.5 cm short: inside 2 cm (from 1 s), outside 1 cm (until 2 s)
    rec = _step_record((0.0, 0.0, 0.1, 0.0), Criteria(settling_band=0.1))
    crit, figs = evaluate_segment(rec, _series(t, h=h))
    c = {k.name: k for k in crit}
    assert set(c) == {"height_rise_s", "height_overshoot_pct", "height_settling_s"}
    assert c["height_settling_s"].value == 1.0
    h[8:16] = 0.575                    # 2.5 cm short: outside the floor too
    crit, _ = evaluate_segment(rec, _series(t, h=h))
    assert {k.name: k for k in crit}["height_settling_s"].value == 2.0


def test_yaw_step_and_step_criteria_thresholds():
    t = _t(81, t0=10.0)
    yaw = np.full(81, math.radians(-20))
    yaw[:4] = 0.0
    rec = _step_record((0.0, 0.0, 0.0, math.radians(-20)), Criteria(rise_s=0.0, overshoot_pct=0.0, settling_s=0.5))
    crit, _ = evaluate_segment(rec, _series(t, h=np.full(81, 0.5), yaw=yaw))
    c = {k.name: k for k in crit}
    assert c["yaw_rise_s"].value == 0.0 and c["yaw_rise_s"].passed         # 0 <= 0
    assert c["yaw_overshoot_pct"].value == 0.0 and c["yaw_overshoot_pct"].passed
    assert c["yaw_settling_s"].value == 0.5 and c["yaw_settling_s"].passed  # at its threshold: passes
    assert all(k.op == "<=" for k in crit)


# ------------------------------------------------------------------ evaluate_segment: holds
def _hold_record(crit: Criteria, t0=10.0, t1=20.0, sp=(0.2, -0.1, 0.5, 0.0)) -> SegmentRecord:
    seg = Segment(index=1, type="hold", duration_s=t1 - t0, criteria=crit)
    return SegmentRecord(segment=seg, t_start_s=t0, t_end_s=t1, sp_start=sp, sp_end=sp, completed=True)


def test_height_max_counts_a_dip_below_the_set_point():
    t = _t(81, t0=10.0)                # 10..20 s; statistics from 13 s (settle_s 3)
    h = np.full(81, 0.52)              # 2 cm above ...
    h[50] = 0.41                       # ... and one dip 9 cm below at 16.25 s
    rec = _hold_record(Criteria(settle_s=3.0, height_max_m=0.08))
    c = {k.name: k for k in evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=h))[0]}
    assert c["height_max_m"].value == pytest.approx(0.09, abs=1e-12) and not c["height_max_m"].passed
    w = h[t >= 13.0] - 0.5
    assert c["height_rms_m"].value == pytest.approx(math.sqrt(np.mean(w ** 2)), abs=1e-12)


def test_hold_statistics_start_after_settle_s():
    t = _t(81, t0=10.0)
    h = np.full(81, 0.5)
    h[23] = 0.2                        # 12.875 s: before the statistics start (13 s), ignored
    rec = _hold_record(Criteria(settle_s=3.0))
    series = _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=h)
    c = {k.name: k for k in evaluate_segment(rec, series)[0]}
    assert c["height_max_m"].value == 0.0
    h[24] = 0.45                       # 13.0 s: the first sample counted
    c = {k.name: k for k in evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=h))[0]}
    assert c["height_max_m"].value == pytest.approx(0.05, abs=1e-12)


def test_horizontal_error_is_the_distance_in_both_axes_and_both_signs():
    t = _t(81, t0=10.0)
    x = np.full(81, 0.2)
    y = np.full(81, -0.1)
    x[40] = 0.2 - 0.03                 # 3 cm short in x and 4 cm past in y (negative side): 5 cm
    y[40] = -0.1 - 0.04
    rec = _hold_record(Criteria(hold_max_m=0.05, hold_rms_m=0.01))
    c = {k.name: k for k in evaluate_segment(rec, _series(t, x=x, y=y, h=np.full(81, 0.5)))[0]}
    assert c["horizontal_max_m"].value == pytest.approx(0.05, abs=1e-12)
    n = int(np.sum(t >= 13.0))
    assert c["horizontal_rms_m"].value == pytest.approx(0.05 / math.sqrt(n), abs=1e-12)
    assert c["horizontal_rms_m"].passed is (0.05 / math.sqrt(n) <= 0.01)


def test_yaw_drift_is_the_size_of_the_slope():
    t = _t(81, t0=10.0)
    yaw = -0.03 * (t - 10.0)           # -0.03 rad/s
    rec = _hold_record(Criteria(yaw_drift_rad_s=0.02))
    c = {k.name: k for k in evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1),
                                                          h=np.full(81, 0.5), yaw=yaw))[0]}
    assert c["yaw_drift_rad_s"].value == pytest.approx(0.03, abs=1e-9) and not c["yaw_drift_rad_s"].passed


def test_servo_and_motor_criteria():
    t = _t(81, t0=10.0)
    servo = np.where(np.arange(81) % 2 == 0, -0.5, -0.7)   # mean -0.6 (trim), std 0.1
    servo[30] = np.nan                                      # unknown samples are left out
    motor = np.full(81, 0.6)
    motor[60] = 0.92                                        # the highest output: headroom 0.08
    motor[20] = 0.99                                        # before settle_s: not counted
    rec = _hold_record(Criteria(servo_trim_max=0.6, servo_spread_max=0.1, motor_headroom_min=0.08))
    base = dict(x=np.full(81, 0.2), y=np.full(81, -0.1), h=np.full(81, 0.5))
    c = {k.name: k for k in evaluate_segment(rec, _series(t, servo=servo, motor=motor, **base))[0]}
    k = (t >= 13.0) & np.isfinite(servo)
    assert c["servo_trim"].value == pytest.approx(abs(np.mean(servo[k])), abs=1e-12)
    assert c["servo_spread"].value == pytest.approx(np.std(servo[k]), abs=1e-12)
    assert c["motor_headroom"].value == pytest.approx(0.08, abs=1e-12) and c["motor_headroom"].op == ">="
    rec2 = _hold_record(Criteria(motor_headroom_min=0.0801))
    c2 = {k.name: k for k in evaluate_segment(rec2, _series(t, servo=servo, motor=motor, **base))[0]}
    assert not c2["motor_headroom"].passed
    # no servo or motor data: no value, and that fails
    c3 = {k.name: k for k in evaluate_segment(rec, _series(t, **base))[0]}
    assert c3["servo_trim"].value is None and not c3["servo_trim"].passed
    assert c3["motor_headroom"].value is None and not c3["motor_headroom"].passed


def test_a_hold_with_fewer_than_two_samples_fails_every_criterion():
    t = _t(81, t0=10.0)
    rec = _hold_record(Criteria(settle_s=9.99))         # one sample (20.0 s) in the window
    crit, _ = evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=np.full(81, 0.5),
                                            servo=np.zeros(81), motor=np.full(81, 0.5)))
    c = {k.name: k for k in crit}
    for name in ("horizontal_rms_m", "horizontal_max_m", "height_rms_m", "height_max_m", "yaw_drift_rad_s"):
        assert c[name].value is None and not c[name].passed, name


# ------------------------------------------------------------------ Criterion verdicts
@pytest.mark.parametrize("value, threshold, op, passed", [
    (0.1, 0.1, "<=", True), (0.1000001, 0.1, "<=", False), (0.0999999, 0.1, "<=", True),
    (0.1, 0.1, ">=", True), (0.0999999, 0.1, ">=", False), (0.1000001, 0.1, ">=", True),
    (None, 0.1, "<=", False), (None, 0.1, ">=", False), (math.nan, 0.1, "<=", False), (math.inf, 0.1, ">=", False),
    (-math.inf, 0.1, "<=", False),
])
def test_criterion_verdict(value, threshold, op, passed):
    c = Criterion("2:hold", "x", value, threshold, op, "m")
    assert c.passed is passed
    assert c.to_dict()["verdict"] == ("pass" if passed else "fail")


# ------------------------------------------------------------------ the run's verdict (evaluate)
PLAN = """
[plan]
name = "verdict"
[criteria]
motor_headroom_min = 0.25
[[segment]]
type = "takeoff"
height_m = 0.5
[[segment]]
type = "hold"
duration_s = 10
[[segment]]
type = "land"
"""


def _run_with_hold(motor_max: float, status: str = "completed", dip: float = 0.0, completed: bool = True):
    plan = parse_plan(PLAN, "verdict.toml")
    ht = HoverTest(plan, RunOptions(mavsdk_url="udpin://127.0.0.1:1", link_url=None))
    r = ht.r
    r.status, r.exit_code = status, (EXIT_PASS if status == "completed" else 4)
    r.t_armed_s, r.t_disarmed_s = 8.0, 25.0
    t = _t(81, t0=10.0)
    for k, tk in enumerate(t):
        r.telemetry.append({"t_s": float(tk), "message": "LOCAL_POSITION_NED", "x_m": 0.0, "y_m": 0.0,
                            "height_m": 0.5 - (dip if k == 60 else 0.0), "yaw_rel_rad": 0.0, "servo": 0.1,
                            "motor_max": motor_max})
        r.telemetry.append({"t_s": float(tk), "message": "ATTITUDE", "roll_rad": 0.0})
    hold = plan.segments[1]
    r.segments.append(SegmentRecord(segment=plan.segments[0], t_start_s=8.5, t_end_s=10.0, sp_start=(0, 0, 0, 0),
                                    sp_end=(0, 0, 0.5, 0), completed=True))
    r.segments.append(SegmentRecord(segment=hold, t_start_s=10.0, t_end_s=20.0, sp_start=(0, 0, 0.5, 0),
                                    sp_end=(0, 0, 0.5, 0), completed=completed))
    evaluate(r)
    return r


def test_all_criteria_met_passes_with_exit_0():
    r = _run_with_hold(motor_max=0.75)                 # headroom 0.25 >= 0.25: at the threshold
    assert r.criteria and all(c.passed for c in r.criteria)
    assert (r.status, r.exit_code) == ("passed", EXIT_PASS)
    assert r.message == f"all {len(r.criteria)} criteria passed"
    assert r.figures["flight_s"] == 17.0


def test_a_failed_ge_criterion_fails_the_run_with_exit_1():
    r = _run_with_hold(motor_max=0.85)                 # headroom 0.15 < 0.25
    failed = [c for c in r.criteria if not c.passed]
    assert [(c.segment, c.name) for c in failed] == [("2:hold", "motor_headroom")]
    assert (r.status, r.exit_code) == ("failed", EXIT_FAIL)
    assert r.message == f"1 of {len(r.criteria)} criteria failed: 2:hold motor_headroom"
    d = results_dict(r)
    assert d["status"] == "failed" and d["exit_code"] == 1 and d["n_passed"] == len(r.criteria) - 1
    assert [c["name"] for c in d["criteria"] if c["verdict"] == "fail"] == ["motor_headroom"]


def test_a_failed_le_criterion_fails_the_run_and_is_named():
    r = _run_with_hold(motor_max=0.75, dip=0.09)        # height 9 cm below the set-point once
    failed = [c.name for c in r.criteria if not c.passed]
    assert failed == ["height_max_m"], failed
    assert (r.status, r.exit_code) == ("failed", EXIT_FAIL) and "2:hold height_max_m" in r.message


def test_an_aborted_run_keeps_its_verdict_and_incomplete_segments_are_not_judged():
    r = _run_with_hold(motor_max=0.85, status="aborted")
    assert (r.status, r.exit_code) == ("aborted", 4)
    r2 = _run_with_hold(motor_max=0.85, completed=False)   # the hold not completed: no hold criteria
    assert r2.criteria == [] and (r2.status, r2.exit_code) == ("passed", EXIT_PASS)


# ------------------------------------------------------------------ what the results say: every field
def test_hold_criteria_as_written_to_the_results():
    t = _t(81, t0=10.0)
    h = np.full(81, 0.5)
    h[40] = 0.53
    rec = _hold_record(Criteria(settle_s=3.0, hold_rms_m=0.011, hold_max_m=0.012, height_rms_m=0.013,
                                height_max_m=0.014, yaw_drift_rad_s=0.015, servo_trim_max=0.5, servo_spread_max=0.25,
                                motor_headroom_min=0.2))
    crit, figs = evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=h,
                                               servo=np.full(81, -0.25), motor=np.full(81, 0.75)))
    assert figs == {"duration_s": 10.0}
    n = int(np.sum(t >= 13.0))
    got = [c.to_dict() for c in crit]
    want = [("horizontal_rms_m", 0.0, 0.011, "<=", "m"), ("horizontal_max_m", 0.0, 0.012, "<=", "m"),
            ("height_rms_m", pytest.approx(0.03 / math.sqrt(n), abs=1e-12), 0.013, "<=", "m"),
            ("height_max_m", pytest.approx(0.03, abs=1e-12), 0.014, "<=", "m"),
            ("yaw_drift_rad_s", 0.0, 0.015, "<=", "rad/s"), ("servo_trim", 0.25, 0.5, "<=", "1"),
            ("servo_spread", 0.0, 0.25, "<=", "1"), ("motor_headroom", 0.25, 0.2, ">=", "1")]
    assert got == [{"segment": "2:hold", "name": nm, "value": v, "threshold": th, "op": op, "unit": u,
                    "verdict": "fail" if nm in ("height_max_m",) else "pass"} for nm, v, th, op, u in want]


def test_step_criteria_as_written_to_the_results_for_every_axis_that_moves():
    # a goto moving x (+0.5), y (-0.5) and yaw (+0.5 rad) at once, the height held
    t = _t(81, t0=10.0)
    yv = np.full(81, -0.5)
    yv[:4] = 0.0
    x = np.full(81, 0.5)
    x[:4] = 0.0
    yaw = np.full(81, 0.5)
    yaw[:4] = 0.0
    seg = Segment(index=3, type="goto", duration_s=10.0, criteria=Criteria(rise_s=1.0, overshoot_pct=5.0,
                                                                           settling_s=0.25))
    rec = SegmentRecord(segment=seg, t_start_s=10.0, t_end_s=20.0, sp_start=(0.0, 0.0, 0.5, 0.0),
                        sp_end=(0.5, -0.5, 0.5, 0.5), completed=True)
    crit, figs = evaluate_segment(rec, _series(t, x=x, y=yv, h=np.full(81, 0.5), yaw=yaw))
    step = {"rise_s": 0.0, "overshoot_pct": 0.0, "settling_s": 0.5}
    assert figs == {"duration_s": 10.0, "x_step": {"from": 0.0, "to": 0.5, **step},
                    "y_step": {"from": 0.0, "to": -0.5, **step}, "yaw_step": {"from": 0.0, "to": 0.5, **step}}
    want = []
    for ax in ("x", "y", "yaw"):
        want += [{"segment": "4:goto", "name": f"{ax}_rise_s", "value": 0.0, "threshold": 1.0, "op": "<=", "unit": "s",
                  "verdict": "pass"},
                 {"segment": "4:goto", "name": f"{ax}_overshoot_pct", "value": 0.0, "threshold": 5.0, "op": "<=",
                  "unit": "%", "verdict": "pass"},
                 {"segment": "4:goto", "name": f"{ax}_settling_s", "value": 0.5, "threshold": 0.25, "op": "<=",
                  "unit": "s", "verdict": "fail"}]
    assert [c.to_dict() for c in crit] == want


def test_segment_record_as_written_to_the_results():
    seg = Segment(index=1, type="hold", duration_s=4.0)
    rec = SegmentRecord(segment=seg, t_start_s=12.5, t_end_s=16.75, sp_start=(0.1, -0.2, 0.5, 0.25),
                        sp_end=(0.3, 0.4, 0.6, -0.5), completed=True)
    assert rec.to_dict() == {"segment": "2:hold", "type": "hold", "t_start_s": 12.5, "t_end_s": 16.75,
                             "setpoint_start": [0.1, -0.2, 0.5, 0.25], "setpoint_end": [0.3, 0.4, 0.6, -0.5],
                             "completed": True}
    assert SegmentRecord(segment=seg, t_start_s=1.0).to_dict()["completed"] is False


def test_a_segment_without_an_end_time_lasts_zero_and_other_types_have_no_criteria():
    t = _t(81, t0=10.0)
    s = _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1), h=np.full(81, 0.5))
    rec = SegmentRecord(segment=Segment(index=1, type="hold", duration_s=10.0), t_start_s=15.0, t_end_s=None,
                        sp_start=(0.2, -0.1, 0.5, 0.0), sp_end=(0.2, -0.1, 0.5, 0.0))
    crit, figs = evaluate_segment(rec, s)
    assert figs == {"duration_s": 0.0}
    assert [c.value for c in crit[:5]] == [None] * 5          # no window: nothing to judge
    for typ in ("takeoff", "land"):
        rec = SegmentRecord(segment=Segment(index=0, type=typ, height_m=0.5), t_start_s=10.0, t_end_s=12.0,
                            sp_start=(0.0, 0.0, 0.0, 0.0), sp_end=(0.0, 0.0, 0.5, 0.0), completed=True)
        assert evaluate_segment(rec, s) == ([], {"duration_s": 2.0})


# ------------------------------------------------------------------ edges of step_response and the hold window
def test_three_samples_are_enough_for_a_step_two_are_not():
    t = np.array([0.0, 0.5, 1.0])
    r = step_response(t, np.array([0.0, 1.0, 1.0]), 0.0, 1.0, band=0.1)
    assert r == {"rise_s": 0.0, "overshoot_pct": 0.0, "settling_s": 0.5}
    assert step_response(t[:2], np.array([0.0, 1.0]), 0.0, 1.0, band=0.1)["settling_s"] is None


def test_the_smallest_step_is_1e_9():
    t = _t(10)
    y = np.full(10, 1e-9)
    y[:2] = 0.0
    assert step_response(t, y, 0.0, 1e-9, band=1e-10)["settling_s"] == 0.25
    assert step_response(t, y * 0.999, 0.0, 1e-9 * 0.999, band=1e-10)["settling_s"] is None


def test_settled_on_the_last_sample():
    t = _t(10)
    y = np.ones(10)
    y[8] = 0.5                                  # the second-to-last sample outside
    assert step_response(t, y, 0.0, 1.0, band=0.1)["settling_s"] == 1.125
    y[9] = 0.5                                  # the last one outside too: never settled
    assert step_response(t, y, 0.0, 1.0, band=0.1)["settling_s"] is None


def test_an_axis_moving_by_1e_6_is_a_step_less_is_not():
    t = _t(81, t0=10.0)
    seg = Segment(index=2, type="step", duration_s=10.0)
    for d, judged in ((1e-6, True), (0.999e-6, False)):
        rec = SegmentRecord(segment=seg, t_start_s=10.0, t_end_s=20.0, sp_start=(0.0, 0.0, 0.5, 0.0),
                            sp_end=(d, 0.0, 0.5, 0.0), completed=True)
        crit, figs = evaluate_segment(rec, _series(t, x=np.full(81, d), h=np.full(81, 0.5)))
        assert ("x_step" in figs) is judged and len(crit) == (3 if judged else 0)


def test_a_hold_of_two_samples_is_judged_and_of_equal_times_has_no_drift():
    t = np.array([13.0, 14.0])
    rec = _hold_record(Criteria(settle_s=3.0), t0=10.0, t1=14.0)
    base = dict(x=[0.2, 0.2], y=[-0.1, -0.1], h=[0.5, 0.54])
    c = {k.name: k for k in evaluate_segment(rec, _series(t, yaw=[0.0, 0.01], **base))[0]}
    assert c["height_max_m"].value == pytest.approx(0.04, abs=1e-12)
    assert c["yaw_drift_rad_s"].value == pytest.approx(0.01, abs=1e-12)
    # two samples at the same time: the statistics exist, a drift does not
    c = {k.name: k for k in evaluate_segment(rec, _series(np.array([13.5, 13.5]), yaw=[0.0, 0.01], **base))[0]}
    assert c["height_max_m"].value == pytest.approx(0.04, abs=1e-12)
    assert c["yaw_drift_rad_s"].value is None and not c["yaw_drift_rad_s"].passed


@pytest.mark.parametrize("times, slope", [([13.0, 13.0, 13.5], 0.02), ([13.0, 13.5, 13.5], 0.02),
                                          ([13.0, 13.125, 13.25], 0.02), ([13.0, 13.0, 13.0], None)])
def test_yaw_drift_with_repeated_times(times, slope):
    t = np.array(times)
    rec = _hold_record(Criteria(settle_s=3.0), t0=10.0, t1=14.0)
    yaw = -0.02 * (t - 13.0) + 0.3
    c = {k.name: k for k in evaluate_segment(rec, _series(t, x=[0.2] * 3, y=[-0.1] * 3, h=[0.5] * 3, yaw=yaw))[0]}
    if slope is None:
        assert c["yaw_drift_rad_s"].value is None
    else:
        assert c["yaw_drift_rad_s"].value == pytest.approx(slope, abs=1e-12)


@pytest.mark.filterwarnings("error")
def test_no_servo_or_motor_samples_give_no_value_and_no_numpy_warning():
    t = _t(81, t0=10.0)
    rec = _hold_record(Criteria())
    base = dict(x=np.full(81, 0.2), y=np.full(81, -0.1), h=np.full(81, 0.5))
    c = {k.name: k for k in evaluate_segment(rec, _series(t, **base))[0]}
    assert (c["servo_trim"].value, c["servo_spread"].value, c["motor_headroom"].value) == (None, None, None)


def test_a_figure_that_overflows_is_no_value():
    t = _t(81, t0=10.0)
    servo = np.where(np.arange(81) % 2 == 0, 1e308, -1e308)
    rec = _hold_record(Criteria())
    with np.errstate(over="ignore", invalid="ignore"):
        c = {k.name: k for k in evaluate_segment(rec, _series(t, x=np.full(81, 0.2), y=np.full(81, -0.1),
                                                              h=np.full(81, 0.5), servo=servo))[0]}
    assert c["servo_spread"].value is None and not c["servo_spread"].passed
