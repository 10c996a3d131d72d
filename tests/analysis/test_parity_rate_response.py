"""PX4 Flight Review's rate-loop step-response estimate (analysis.step_response): on a log written in the
test (harness.synth_setpoints) whose measured rate follows the rate set-point through a known first-order
lag, the estimate's rise time, delay and final value match the lag's within the method's stated tolerance;
a slower lag reads slower; and every shared real log gives the section (or says why not) without error.

The stated tolerance (docs/report-parity.md): Flight Review's windowed deconvolution (1 s frames, Hann)
reads a first-order lag's rise time short, the more the slower the lag (measured over three seeds: 15-19 %
at 30 ms, 20-26 % at 45 ms, 25-32 % at 60 ms), its delay 22-26 % short and its final value 6-12 % low; never
long or high. The bounds below are those with a margin of a few per cent."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.paths import ULOG
from harness.synth_setpoints import write_rate_flight
from tricopter_gcs.analysis import step_response as sr
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.analysis.ulog_loader import load_ulog

TAU_S = (0.03, 0.045, 0.06)  # roll, pitch, yaw
#: the lowest rise time the method reads, as a fraction of the lag's true rise time (see above)
RISE_LOW = {0.03: 0.78, 0.045: 0.70, 0.06: 0.64}
RATE_HZ = 250.0


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    log = write_rate_flight(tmp_path_factory.mktemp("rate") / "rate.ulg", 40.0, TAU_S, RATE_HZ)
    return build_report(log, ReportOptions())


def test_estimate_matches_the_known_lag(rep):
    s = rep["sections"]["rate_response"]
    assert s["available"], s.get("reason")
    n = s["numbers"]
    for ax, tau in zip(("roll", "pitch", "yaw"), TAU_S):
        rise, delay = tau * math.log(9.0), tau * math.log(2.0)  # of 1/(tau s + 1)
        assert RISE_LOW[tau] * rise <= n[f"{ax}_rise_s"] <= 1.02 * rise, (ax, n[f"{ax}_rise_s"], rise)
        assert 0.70 * delay <= n[f"{ax}_delay_s"] <= 1.02 * delay, (ax, n[f"{ax}_delay_s"], delay)
        assert 0.85 <= n[f"{ax}_final"] <= 1.02, (ax, n[f"{ax}_final"])
        assert n[f"{ax}_overshoot_pct"] < 5.0, ax  # a first-order lag does not overshoot
        assert n[f"{ax}_frames"] > 500, ax
    # twice the lag reads clearly slower (the estimate follows the lag, not the method's window)
    assert n["yaw_rise_s"] > 1.5 * n["roll_rise_s"] and n["roll_rise_s"] < n["pitch_rise_s"] < n["yaw_rise_s"]


def test_estimate_directly_on_the_signals():
    """The estimator alone, on arrays: the same lag read from the signals as the section reads it from the log,
    and a mis-scaled measurement (half the rate) reads half the final value."""
    dt = 1.0 / RATE_HZ
    n = int(40 * RATE_HZ)
    from harness.synth_setpoints import lag, random_rate_setpoint

    u = random_rate_setpoint(n, RATE_HZ, 3)
    y = lag(u, dt, 0.03)
    t = np.arange(n) * dt
    full = sr.step_metrics(*_curve(sr.estimate("roll", t, u, t, y)))
    half = sr.step_metrics(*_curve(sr.estimate("roll", t, u, t, 0.5 * y)))
    assert half["final"] == pytest.approx(0.5 * full["final"], rel=0.02)
    assert RISE_LOW[0.03] * 0.03 * math.log(9.0) <= full["rise_s"] <= 1.02 * 0.03 * math.log(9.0)


def _curve(r):
    assert r is not None
    return r.t, r.step


def test_too_little_excitation_says_so(tmp_path):
    """A hover (set-point under 20 deg/s): no estimate, and the reason names the excitation."""
    log = write_rate_flight(tmp_path / "calm.ulg", 20.0, TAU_S, RATE_HZ)
    d = load_ulog(log)
    rs = d.topics["vehicle_rates_setpoint"]
    for k in ("roll", "pitch", "yaw"):
        rs[k] = np.asarray(rs[k]) * (math.radians(15.0) / 3.0)  # peaks at 15 deg/s
    s = sr.rate_response_section(d)
    assert not s["available"] and "too little rate excitation" in s["reason"]


@pytest.mark.skipif(not ULOG.is_dir(), reason=f"shared real logs not found at {ULOG}")
def test_every_shared_log_gives_the_section_without_error():
    with_rates = 0
    for p in sorted(ULOG.glob("*.ulg")):
        d = load_ulog(p)
        s = sr.rate_response_section(d)  # raises on an error (the report would hide it as "analysis failed")
        assert s["id"] == "rate_response" and (s["available"] or s["reason"]), p.name
        if s["available"]:
            with_rates += 1
            for ax in ("roll", "pitch", "yaw"):
                f = s["numbers"].get(f"{ax}_final")
                assert f is None or (math.isfinite(f) and -0.5 < f < 2.5), (p.name, ax, f)
    # the real multicopter flights with logged rate set-points (auterion, brownout, ekf failure, gps, octo)
    assert with_rates >= 5


def _tricopter_params(**override: float) -> list[tuple[str, float, bool]]:
    """The project's generated PX4 parameters for the paper's tricopter, as a log's header holds them."""
    from harness.paths import GENERATED_PARAMS
    from tricopter_gcs.px4.param_file import parse_param_text
    from tricopter_gcs.px4.params import ParamType

    ps, _ = parse_param_text(GENERATED_PARAMS.read_text())
    vals = {k: (p.value, p.type == ParamType.INT32) for k, p in ps.items()}
    vals.update({k: (v, False) for k, v in override.items()})
    return [(k, v, i) for k, (v, i) in vals.items()]


def _model_rise(tmp_path, name: str, **override: float) -> dict[str, float]:
    log = write_rate_flight(tmp_path / name, 4.0, TAU_S, RATE_HZ, params=_tricopter_params(**override))
    s = build_report(log, ReportOptions())["sections"]["rate_response"]
    assert s["available"] and s["notes"][0].startswith("model: PX4's rate controller"), s["notes"]
    return {ax: s["numbers"][f"{ax}_model_rise_s"] for ax in ("roll", "pitch", "yaw")}


def test_model_rate_step_beside_the_estimate_follows_the_gains(tmp_path):
    """The model's rate step (PX4's rate controller with the log's MC_* gains on the vehicle file's plant) is in
    the section beside the estimate, and it follows the log's gains: MC_ROLLRATE_K 2 (twice P, I and D on
    roll) makes roll faster and leaves pitch and yaw as they were."""
    base = _model_rise(tmp_path, "base.ulg")
    assert all(0.01 < x < 0.3 for x in base.values()), base
    fast = _model_rise(tmp_path, "fast.ulg", MC_ROLLRATE_K=2.0)
    assert fast["roll"] < 0.8 * base["roll"], (fast, base)
    assert fast["pitch"] == pytest.approx(base["pitch"], rel=1e-6) and fast["yaw"] == pytest.approx(base["yaw"], rel=1e-6)


def test_no_model_rate_step_for_a_log_without_px4_tricopter_parameters(rep):
    s = rep["sections"]["rate_response"]
    assert "roll_model_rise_s" not in s["numbers"] and s["notes"][0].startswith("no model rate step")


def test_model_rate_step_follows_the_actuator_lags(tmp_path):
    """Slower motors slow the roll and pitch steps; a slower tilt servo slows yaw's (a little: PX4's yaw torque
    low-pass, MC_YAW_TQ_CUTOFF, is slower than the servo) and leaves roll's."""
    import dataclasses

    from tricopter_gcs.io import load_vehicle

    d = load_ulog(write_rate_flight(tmp_path / "p.ulg", 2.0, TAU_S, RATE_HZ, params=_tricopter_params()))
    v = load_vehicle(None)

    def rise(vv):
        _, curves = sr.model_rate_steps(d, vv)
        return {ax: sr.step_metrics(*curves[ax])["rise_s"] for ax in curves}

    base = rise(v)
    slow_m = rise(dataclasses.replace(v, motor_time_constant_s=3 * v.motor_time_constant_s))
    slow_s = rise(dataclasses.replace(v, servo_time_constant_s=3 * v.servo_time_constant_s))
    assert slow_m["roll"] > 1.1 * base["roll"] and slow_m["pitch"] > 1.1 * base["pitch"], (base, slow_m)
    assert slow_s["yaw"] > 1.02 * base["yaw"] and slow_s["roll"] == pytest.approx(base["roll"], rel=1e-9), (base, slow_s)
