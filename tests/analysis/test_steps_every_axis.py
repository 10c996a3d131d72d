"""Every set-point step the flight made, on x, y, z and yaw, of both signs, found and measured; a step just
under the detection threshold is not. The log is written in the test (harness.synth_setpoints) in PX4
v1.16's format: vehicle_attitude_setpoint without yaw_body, the yaw set-point in
vehicle_local_position_setpoint.yaw, a yaw step ramped by a slew limit as PX4 ramps it. The measured
position and yaw follow the set-point through a first-order lag of TAU_S, so the rise time of each hard step
is known: TAU_S ln 9."""
from __future__ import annotations

import math

import pytest

from harness.synth_setpoints import START_US, write_position_flight
from tricopter_gcs.analysis import steps
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.analysis.ulog_loader import load_ulog

TAU_S = 0.5
RATE_HZ = 50.0
YAW15 = math.radians(15.0)
Z0 = -1.0
# (from [s], axis, change, ramp [s]): each then held 5-6 s
EVENTS = [(3.0, "x", +0.3, 0.0), (8.0, "x", -0.3, 0.0), (13.0, "y", +0.3, 0.0), (18.0, "y", -0.3, 0.0),
          (23.0, "z", -0.3, 0.0), (28.0, "z", +0.3, 0.0), (33.0, "yaw", +YAW15, 1.0), (39.0, "yaw", -YAW15, 0.0)]
# just under the thresholds: must not be listed
UNDER = [(45.0, "x", +0.95 * steps.MIN_POSITION_STEP_M, 0.0), (50.0, "x", -0.95 * steps.MIN_POSITION_STEP_M, 0.0),
         (55.0, "yaw", +0.95 * steps.MIN_YAW_STEP_RAD, 0.0), (61.0, "yaw", -0.95 * steps.MIN_YAW_STEP_RAD, 0.0)]
DURATION_S = 67.0
AXES = ("x", "y", "z", "yaw")


def _setpoint(t: float) -> tuple[float, float, float, float]:
    v = [0.0, 0.0, Z0, 0.0]
    for t0, ax, dv, ramp in EVENTS + UNDER:
        i = AXES.index(ax)
        if t >= t0 + ramp:
            v[i] += dv
        elif t >= t0:
            v[i] += dv * (t - t0) / ramp
    return tuple(v)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return write_position_flight(tmp_path_factory.mktemp("steps") / "steps.ulg", DURATION_S, _setpoint, TAU_S, RATE_HZ)


def test_every_step_is_found_and_none_under_the_threshold(log):
    d = load_ulog(log)
    found = steps.find_steps(d)
    got = sorted((round(st.t0 - START_US * 1e-6, 3), st.axis, st.step, st.ramp_s) for st in found)
    assert [ax for _, ax, *_ in got] == [ax for _, ax, _, _ in EVENTS], got
    dt = 1.0 / RATE_HZ
    for (t0, ax, dv, ramp), (gt0, gax, gdv, gramp) in zip(EVENTS, got):
        assert gdv == pytest.approx(dv, abs=1e-6), (ax, t0)
        # the set-point's first move: the sample after t0 (the step is logged from there); a ramp within a sample
        assert t0 <= gt0 <= t0 + dt + 1e-6 and gramp == pytest.approx(ramp, abs=dt + 1e-6), (ax, t0, gt0, gramp)
    yaw = [st for st in found if st.axis == "yaw"]
    assert {st.source for st in yaw} == {"vehicle_local_position_setpoint.yaw"}


def test_measured_rise_is_the_known_lag(log):
    d = load_ulog(log)
    for st in steps.find_steps(d):
        if st.ramp_s:
            continue
        m = steps.flight_metrics(st)
        # a first-order lag rises from 10 % to 90 % in tau ln 9; the metric reads it at the log's samples
        assert m.rise_s == pytest.approx(TAU_S * math.log(9.0), abs=2.0 / RATE_HZ), st.name
        assert m.overshoot_pct == pytest.approx(0.0, abs=0.5), st.name


def test_report_lists_every_step(log):
    rep = build_report(log, ReportOptions())
    s = rep["sections"]["steps"]
    assert s["available"], s.get("reason")
    rows = s["tables"][0]["rows"]
    assert [r[0] for r in rows] == ["x +0.30 m", "x -0.30 m", "y +0.30 m", "y -0.30 m", "z -0.30 m", "z +0.30 m",
                                    "yaw +0.26 rad (+15 deg)", "yaw -0.26 rad (-15 deg)"]
    assert s["numbers"]["steps"] == len(EVENTS)
    assert s["tables"][0]["max_rows"] >= 1000  # a long flight's every step on the page (render's default: 60/80)
    ramp_col = s["tables"][0]["columns"].index("set-point ramp [s]")
    assert [r[ramp_col] for r in rows] == pytest.approx([ramp for *_, ramp in EVENTS], abs=1.0 / RATE_HZ + 1e-6)


def test_model_response_to_a_ramp_is_the_step_response_averaged_over_it():
    """steps.ramped on a first-order lag's step response 1 - exp(-t/tau) against the lag's exact response to a
    ramp of length T: t - tau (1 - exp(-t/tau)) over T while ramping, 1 - (tau/T)(exp(T/tau) - 1) exp(-t/tau)
    after."""
    import numpy as np

    tau, T = 0.4, 1.3
    t = np.arange(0.0, 6.0, 0.001)
    got = steps.ramped(t, 1.0 - np.exp(-t / tau), T)
    exact = np.where(t <= T, (t - tau * (1.0 - np.exp(-t / tau))) / T,
                     1.0 - tau / T * (np.exp(T / tau) - 1.0) * np.exp(-t / tau))
    assert np.max(np.abs(got - exact)) < 1e-5
    assert steps.ramped(t, 1.0 - np.exp(-t / tau), 0.0) == pytest.approx(1.0 - np.exp(-t / tau))


def test_a_step_held_exactly_the_hold_time_counts_and_one_held_less_does_not():
    """The reference vehicle holds each step exactly HOLD_S (4 s) before the next: a value holds until the next
    sample, so that step counts; one held 0.1 s less does not."""
    import numpy as np

    t = np.arange(0.0, 12.0, 0.004)
    for hold, expect in ((steps.HOLD_S, 2), (steps.HOLD_S - 0.1, 1)):
        sp = np.where((t >= 2.0) & (t < 2.0 + hold), 0.4, 0.0)
        got = steps.detect_steps(t, sp, steps.MIN_POSITION_STEP_M)
        # the first step needs its hold; the step back is held to the end of the log
        assert len(got) == expect, (hold, got)
