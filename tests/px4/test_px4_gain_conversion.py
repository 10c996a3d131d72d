"""Gain conversion to PX4 units and its check in PX4's control structure flying the nonlinear model."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tricopter_gcs.px4.airframe import ca_params, px4_hover_trim
from tricopter_gcs.px4.allocation import build_mix, geometry_from_params
from tricopter_gcs.px4.gain_conversion import convert_gains
from tricopter_gcs.px4.metadata import check_params, param_table
from tricopter_gcs.sim.gain_check import compare_steps, hover_check
from tricopter_gcs.sim.px4_structure import flight_params


def _setup(v, g, version="1.16"):
    geom = geometry_from_params(ca_params(v))
    mix = build_mix(geom)
    trim = px4_hover_trim(v, mix)
    conv = convert_gains(g, v, mix, trim, version)
    params = dict(ca_params(v))
    params.update(conv.params)
    defaults = {n: m.default for n, m in param_table(version).items()}
    return mix, trim, conv, params, flight_params(params, mix, defaults)


def test_torque_gains_match_analytic(paper_vehicle, paper_gains):
    v = paper_vehicle
    mix, trim, conv, _, _ = _setup(v, paper_gains)
    ct = v.kt_n_per_rad2_s2 * v.omega_max_rad_s**2
    pos = v.rotor_positions_frd_m()
    g_roll = sum(-pos[i, 1] * ct * mix.mix[i, 0] for i in range(3))
    assert conv.torque_gain_nm["roll"] == pytest.approx(g_roll, rel=1e-5)
    # pitch: the rear rotor's moment arm acts with cos(alpha) of its thrust, plus the kd sin(alpha) term
    ca, sa = math.cos(trim.alpha_rad), math.sin(trim.alpha_rad)
    kd_kt = v.kd_nm_per_rad2_s2 / v.kt_n_per_rad2_s2
    g_pitch = sum(pos[i, 0] * ct * mix.mix[i, 1] for i in range(2)) + (
        -v.arm_length_m * ca - kd_kt * sa) * ct * mix.mix[2, 1]
    assert conv.torque_gain_nm["pitch"] == pytest.approx(g_pitch, rel=1e-5)
    # yaw: c -> s (mix 1) -> alpha = s * 90 deg; d tau_z / d alpha = l F3 cos(alpha) + kd w3^2 sin(alpha)
    f3 = trim.rotor_thrust_n[2]
    g_yaw = (math.pi / 2) * (v.arm_length_m * f3 * ca + kd_kt * f3 * sa)
    assert conv.torque_gain_nm["yaw"] == pytest.approx(g_yaw, rel=1e-5)


def test_rate_and_altitude_formulas(paper_vehicle, paper_gains):
    v, g = paper_vehicle, paper_gains
    _, _, conv, params, _ = _setup(v, g)
    for ax, name in (("roll", "ROLLRATE"), ("pitch", "PITCHRATE"), ("yaw", "YAWRATE")):
        r, a = g.pid("rate", ax), g.pid("attitude", ax)
        G = conv.torque_gain_nm[ax]
        k = params[f"MC_{name}_K"]
        assert params[f"MC_{name}_P"] * k * G == pytest.approx(r.kp * (1 + a.kd), rel=1e-4)
        assert params[f"MC_{name}_I"] * k * G == pytest.approx(r.ki * (1 + a.kd), rel=1e-4)
    # paper's altitude PID has an exact PX4 equivalent: kd Pp^2 - kp Pp + ki = 0 and Pv = kd / m
    z = g.pid("position", "z")
    pp, pv, iv = params["MPC_Z_P"], params["MPC_Z_VEL_P_ACC"], params["MPC_Z_VEL_I_ACC"]
    m = v.mass_kg
    assert pv == pytest.approx(z.kd / m, rel=1e-4)
    assert pv * pp + iv == pytest.approx(z.kp / m, rel=1e-3)  # position-proportional path
    assert iv * pp == pytest.approx(z.ki / m, rel=1e-3)  # integral path
    check_params(params, "1.16")
    # every non-exact conversion is listed as an approximation
    inexact = [r.param for r in conv.rows if not r.exact]
    assert "MPC_XY_VEL_P_ACC" in inexact and conv.approximations


@pytest.mark.parametrize("gains_name", ["paper", "tuned"])
def test_hover_yaw_trim_settles_in_px4_structure(paper_vehicle, gains_name):
    """The tilt trim against the rotors' drag torque is held by the yaw-rate integrator inside
    MC_YR_INT_LIM: the yaw rate settles to zero in hover and the servo sits at the model's hover tilt."""
    from tricopter_gcs.io import load_gains

    v = paper_vehicle
    _, trim, conv, params, fp = _setup(v, load_gains(gains_name))
    hc = hover_check(v, fp, trim)
    assert hc.settled
    assert abs(hc.yaw_drift_rad_s) < 1e-5
    assert hc.yaw_integrator == pytest.approx(trim.control[2], abs=2e-3)
    assert hc.servo_command == pytest.approx(trim.servo_command, abs=2e-3)
    assert trim.servo_command == pytest.approx(0.271 / (math.pi / 2), abs=3e-3)


def test_integrator_limit_below_trim_leaves_heading_error_or_rotation(paper_vehicle, paper_gains):
    """The check can fail: with MC_YR_INT_LIM below the hover yaw trim the integrator is pinned at the limit;
    the heading loop then holds a steady heading error, and with the yaw rate-controlled (MC_YAW_P = 0,
    yaw stick held) the vehicle turns for ever at -(trim - limit) / MC_YAWRATE_P."""
    v = paper_vehicle
    mix, trim, conv, params, _ = _setup(v, paper_gains)
    defaults = {n: m.default for n, m in param_table("1.16").items()}
    lim = 0.10
    short = trim.control[2] - lim
    p_heading = dict(params, MC_YR_INT_LIM=lim)
    hc = hover_check(v, flight_params(p_heading, mix, defaults), trim, duration_s=20.0)
    assert not hc.settled
    assert hc.yaw_integrator == pytest.approx(lim, abs=1e-9)
    # steady heading error: rate P * (MC_YAW_P * error) supplies the missing servo command
    assert -hc.yaw_error_rad == pytest.approx(short / (params["MC_YAWRATE_P"] * params["MC_YAW_P"]), rel=0.1)
    p_rate = dict(p_heading, MC_YAW_P=0.0)
    hc = hover_check(v, flight_params(p_rate, mix, defaults), trim, duration_s=20.0)
    assert hc.yaw_drift_rad_s == pytest.approx(-short / params["MC_YAWRATE_P"], rel=0.05)
    # and with the generated limit the same rate-controlled hover does not turn
    hc = hover_check(v, flight_params(dict(params, MC_YAW_P=0.0), mix, defaults), trim, duration_s=20.0)
    assert abs(hc.yaw_drift_rad_s) < 1e-4


def test_narrow_tilt_range_raises_yaw_integrator_limit(paper_vehicle, paper_gains):
    """With a +-45 deg servo the hover yaw trim (0.345) exceeds PX4's default limit 0.30: the generated
    MC_YR_INT_LIM covers it and the yaw rate settles."""
    v = dataclasses.replace(paper_vehicle, tilt_min_rad=-math.pi / 4, tilt_max_rad=math.pi / 4)
    _, trim, conv, params, fp = _setup(v, paper_gains)
    assert trim.control[2] == pytest.approx(0.271 / (math.pi / 4), abs=5e-3)
    assert params["MC_YR_INT_LIM"] >= 1.5 * trim.control[2] > 0.30
    assert hover_check(v, fp, trim).settled


def test_step_responses_px4_structure_tuned(paper_vehicle):
    """Tuned gains: PX4's structure with the converted parameters tracks every step (no divergence, final
    error below 5 mm or 0.01 rad, overshoot below 25 %) as the paper's structure does."""
    from tricopter_gcs.io import load_gains

    v = paper_vehicle
    g = load_gains("tuned")
    _, trim, conv, params, fp = _setup(v, g)
    for s in compare_steps(v, g, fp, trim):
        assert not s.px4.diverged and not s.paper.diverged, s.step
        assert abs(s.px4.final_error) < (0.01 if "yaw" in s.step else 0.005), s
        assert s.px4.overshoot_pct < 25.0, s
        assert s.px4.settling_s < 10.0, s


@pytest.mark.parametrize("gains_name", ["paper", "tuned"])
def test_px4_structure_with_actuator_lag(paper_vehicle, gains_name):
    """With the motor lag (motor_time_constant_s) and the servo lag and rate limit of the vehicle file, PX4's
    structure with the converted parameters still reaches a 0.25 m x/y step within 5 mm."""
    from tricopter_gcs.io import load_gains
    from tricopter_gcs.sim.px4_structure import FLIGHT_LOG_COLUMNS, simulate_px4

    v = paper_vehicle
    _, trim, conv, params, fp = _setup(v, load_gains(gains_name))
    col = {c: i for i, c in enumerate(FLIGHT_LOG_COLUMNS)}
    x0 = np.zeros(12)
    x0[2] = -0.45
    x0[6] = trim.roll_rad
    for sp, k in (((0.25, 0.0, -0.45, 0.0), "x_m"), ((0.0, 0.25, -0.45, 0.0), "y_m")):
        log, div = simulate_px4(v, fp, sp, 20.0, x0, actuator_lag=True)
        assert not div
        assert log[-1, col[k]] == pytest.approx(0.25, abs=5e-3)
        assert abs(log[-1, col["r_rad_s"]]) < 1e-3


def _yaw_step(v, mix, trim, params, tq_hz):
    """A 0.3 rad yaw step from hover in PX4's structure with the servo's and motors' dynamics."""
    from tricopter_gcs.sim.px4_structure import FLIGHT_LOG_COLUMNS, simulate_px4
    from tricopter_gcs.sim.gain_check import HOVER_Z_M

    defaults = {n: m.default for n, m in param_table("1.16").items()}
    fp = flight_params(dict(params, MC_YAW_TQ_CUTOFF=tq_hz), mix, defaults)
    x0 = np.zeros(12)
    x0[2], x0[6] = HOVER_Z_M, trim.roll_rad
    lf, div = simulate_px4(v, fp, (0.0, 0.0, HOVER_Z_M, 0.3), 15.0, x0, actuator_lag=True,
                           rate_int0=(0.0, 0.0, trim.control[2]))
    cf = {c: i for i, c in enumerate(FLIGHT_LOG_COLUMNS)}
    t, yaw, r = lf[:, cf["t_s"]], lf[:, cf["yaw_rad"]], lf[:, cf["r_rad_s"]]
    tail = t >= 10.0
    return div, float(np.max(np.abs(r[tail]))), float(yaw[-1]), float((np.max(yaw) / 0.3 - 1.0) * 100.0)


def test_yaw_torque_filter_is_off_and_would_destabilise_the_tilt_yaw(paper_vehicle):
    """v1.16's MC_YAW_TQ_CUTOFF (2 Hz default) adds lag inside the tilt servo's yaw loop. With the generated
    MC_YAW_P 5.0 it diverges (as real PX4 v1.16.0 SITL did in hover-test's first hold); the generated 0
    settles the same step with no overshoot. The 2 Hz case must fail, or the check proves nothing."""
    from tricopter_gcs.io import load_gains

    v = paper_vehicle
    mix, trim, conv, params, _ = _setup(v, load_gains("tuned"))
    assert params["MC_YAW_TQ_CUTOFF"] == 0.0 and params["MC_YAW_P"] == 5.0
    assert "MC_YAW_TQ_CUTOFF" not in _setup(v, load_gains("tuned"), "1.15")[2].params  # absent before v1.16
    div, r_tail, yaw_end, over = _yaw_step(v, mix, trim, params, 0.0)
    assert not div and r_tail < 1e-3 and yaw_end == pytest.approx(0.3, abs=1e-3) and over < 5.0
    div, r_tail, yaw_end, over = _yaw_step(v, mix, trim, params, 2.0)
    assert div or r_tail > 1.0, (r_tail, yaw_end, over)  # measured: 24.7 rad/s after 15 s
    # a gentler heading loop survives the filter (measured on PX4: MC_YAW_P 1.5 passed the paper plan)
    div, r_tail, yaw_end, over = _yaw_step(v, mix, trim, dict(params, MC_YAW_P=1.5), 2.0)
    assert not div and r_tail < 0.05 and over < 10.0
