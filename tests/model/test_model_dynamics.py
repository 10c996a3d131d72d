"""Physics of eqs. (1)-(11): hover balance, signs in FRD, Euler vs quaternion, the eq. (2) restriction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.dynamics import OK, SINGULAR, derivative_euler, rk4_step_euler, rk4_step_quat, wrench
from tricopter_gcs.model.frames import euler_to_quat, quat_to_euler, rot_frd_to_ned, rot_ned_to_frd
from tricopter_gcs.model.linear import numerical_jacobian, paper_linear_model


def test_hover_trim_balances_weight_and_all_torques(paper_vehicle):
    v = paper_vehicle
    h = hover_trim(v)
    wr = wrench(*h.omega_rad_s, h.alpha_rad, v.to_array())
    assert np.linalg.norm(wr[:3]) == pytest.approx(v.weight_n, rel=1e-12)
    assert np.max(np.abs(wr[3:])) < 1e-12
    # hanging at the trim roll the total force is vertical: the vehicle does not accelerate
    x = np.zeros(12)
    x[6] = h.roll_rad
    out = np.empty(12)
    assert derivative_euler(x, wr, np.zeros(3), v.to_array(), out) == OK
    assert np.max(np.abs(out[3:6])) < 1e-12 and np.max(np.abs(out[9:])) < 1e-9
    # the paper's Section 5 values
    assert h.alpha_rad == pytest.approx(0.27, abs=0.005)
    assert h.omega_rad_s[2] > h.omega_rad_s[0] == h.omega_rad_s[1]
    assert h.rotor_thrust_n[0] == pytest.approx(2.424, abs=0.002)
    assert h.rotor_thrust_n[2] * math.cos(h.alpha_rad) == pytest.approx(2.364, abs=0.002)


def test_wrench_signs_in_frd(paper_vehicle):
    p = paper_vehicle.to_array()
    base = wrench(1200.0, 1200.0, 1200.0, 0.0, p)
    # rotor 1 (front right, +y) faster: right side up -> roll left (negative tau_x in FRD)
    assert wrench(1250.0, 1200.0, 1200.0, 0.0, p)[3] < base[3]
    # rear rotor faster: tail up -> nose down (negative tau_y)
    assert wrench(1200.0, 1200.0, 1250.0, 0.0, p)[4] < base[4]
    # positive tilt: thrust towards -y, yaw torque +z (nose right); the kd w3^2 sin(alpha) term appears in tau_y
    t = wrench(1200.0, 1200.0, 1200.0, 0.2, p)
    kt, kd, l = paper_vehicle.kt_n_per_rad2_s2, paper_vehicle.kd_nm_per_rad2_s2, paper_vehicle.arm_length_m
    o = 1200.0**2
    assert t[1] == pytest.approx(-kt * o * math.sin(0.2), rel=1e-12)
    assert t[5] == pytest.approx(l * kt * o * math.sin(0.2) - kd * o * (2 + math.cos(0.2)), rel=1e-12)
    assert t[4] == pytest.approx(paper_vehicle.l2_m * kt * 2 * o - l * kt * o * math.cos(0.2) - kd * o * math.sin(0.2),
                                 rel=1e-12)


def test_free_fall_accelerates_at_g(paper_vehicle):
    out = np.empty(12)
    derivative_euler(np.zeros(12), np.zeros(6), np.zeros(3), paper_vehicle.to_array(), out)
    assert out[5] == pytest.approx(paper_vehicle.gravity_m_s2) and np.allclose(out[3:5], 0)


def test_rotation_matrices_are_orthonormal_and_inverse():
    r = rot_ned_to_frd(0.3, -0.4, 1.2)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert np.allclose(rot_frd_to_ned(0.3, -0.4, 1.2), r.T)
    e = quat_to_euler(euler_to_quat(0.3, -0.4, 1.2))
    assert np.allclose(e, [0.3, -0.4, 1.2], atol=1e-12)


def test_euler_and_quaternion_forms_agree(paper_vehicle):
    p = paper_vehicle.to_array()
    wr = wrench(1230.0, 1240.0, 1245.0, 0.25, p)
    xe = np.zeros(12)
    xe[6:9] = (0.1, -0.05, 0.3)
    xe[9:12] = (0.2, -0.1, 0.05)
    xq = np.zeros(13)
    xq[6:10] = euler_to_quat(0.1, -0.05, 0.3)
    xq[10:13] = xe[9:12]
    for _ in range(500):
        xe, s = rk4_step_euler(xe, wr, np.zeros(3), p, 1e-3)
        assert s == OK
        xq = rk4_step_quat(xq, wr, np.zeros(3), p, 1e-3)
    assert np.allclose(xe[:6], xq[:6], atol=1e-9)
    assert np.allclose(xe[9:], xq[10:], atol=1e-9)
    assert np.allclose(xe[6:9], quat_to_euler(xq[6:10]), atol=1e-9)


def test_euler_singularity_is_reported_not_nan(paper_vehicle):
    p = paper_vehicle.to_array()
    x = np.zeros(12)
    x[7] = math.pi / 2 - 1e-3
    x[10] = 5.0  # pitching up through 90 deg
    status = OK
    for _ in range(200):
        x, status = rk4_step_euler(x, np.zeros(6), np.zeros(3), p, 1e-3)
        assert np.all(np.isfinite(x))
        if status != OK:
            break
    assert status == SINGULAR


def test_linearised_model_matches_numerical_jacobian(paper_vehicle):
    a, b = paper_linear_model(paper_vehicle)
    an, bn = numerical_jacobian(paper_vehicle)
    assert np.max(np.abs(a - an)) < 1e-8
    assert np.max(np.abs(b - bn)) < 1e-6
    assert a[3, 7] == -paper_vehicle.gravity_m_s2 and a[4, 6] == paper_vehicle.gravity_m_s2
