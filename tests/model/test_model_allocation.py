"""Control allocation (Section 4.2): round trips, saturation, and the errata of eq. (14)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tricopter_gcs.io import load_vehicle
from tricopter_gcs.model.allocation import (
    allocate,
    control_limits,
    hover_trim,
    mixer_inverse,
    mixer_inverse_as_printed,
    mixer_matrix,
)
from tricopter_gcs.model.dynamics import wrench

V = load_vehicle()
P = V.to_array()


@pytest.mark.parametrize("exact", [False, True])
def test_mixer_times_inverse_is_identity(exact):
    assert np.allclose(mixer_matrix(V, exact) @ mixer_inverse(V, exact), np.eye(4), atol=1e-12)


def test_printed_eq14_is_not_the_inverse_of_eq13():
    # erratum: the u_theta column of Omega_1,2 has a spurious factor l and Omega_4 lacks 1/l
    prod = mixer_matrix(V) @ mixer_inverse_as_printed(V)
    assert not np.allclose(prod, np.eye(4), atol=1e-3)
    inv = mixer_inverse(V)
    pr = mixer_inverse_as_printed(V)
    assert pr[0, 2] == pytest.approx(V.arm_length_m * inv[0, 2], rel=1e-12)
    assert pr[3, 3] == pytest.approx(V.arm_length_m * inv[3, 3], rel=1e-12)
    # the columns of u_z, u_phi of Omega_1..3 agree
    assert np.allclose(pr[:3, :2], inv[:3, :2], rtol=1e-12)


def _hover_u():
    return np.array(hover_trim(V).u)


demand = st.tuples(
    st.floats(-7.8, -6.5), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-0.04, 0.06)
)


@settings(max_examples=200, deadline=None)
@given(demand)
def test_allocation_then_eq8_returns_the_demand(u):
    u = np.array(u)
    out = allocate(u, mixer_inverse(V, True), P)
    assert out[4] == 0.0  # nothing saturates in this range
    wr = wrench(out[0], out[1], out[2], out[3], P)
    assert np.allclose([wr[2], wr[3], wr[4], wr[5]], u, rtol=1e-9, atol=1e-12)
    # second allocation: u_y = -kt w3^2 sin(alpha)
    assert wr[1] == pytest.approx(-V.kt_n_per_rad2_s2 * out[2] ** 2 * math.sin(out[3]), rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(demand)
def test_paper_mixer_misses_tau_y_by_exactly_the_neglected_term(u):
    u = np.array(u)
    out = allocate(u, mixer_inverse(V, False), P)
    wr = wrench(out[0], out[1], out[2], out[3], P)
    neglected = -V.kd_nm_per_rad2_s2 * out[2] ** 2 * math.sin(out[3])
    assert np.allclose([wr[2], wr[3], wr[5]], u[[0, 1, 3]], rtol=1e-9, atol=1e-12)
    assert wr[4] == pytest.approx(u[2] + neglected, rel=1e-9, abs=1e-12)


def test_hover_allocation_balances_weight_and_torques():
    # HoverTrim.u is the demand as the paper's mixer M sees it (tau_y includes the neglected term)
    out = allocate(_hover_u(), mixer_inverse(V, False), P)
    h = hover_trim(V)
    assert np.allclose(out[:3], h.omega_rad_s, rtol=1e-9)
    assert out[3] == pytest.approx(h.alpha_rad, rel=1e-9)


def test_saturation_clamps_to_motor_and_servo_range():
    out = allocate(np.array([-30.0, 0.0, 0.0, 0.0]), mixer_inverse(V), P)
    assert out[4] == 1.0 and max(out[:3]) == pytest.approx(V.omega_max_rad_s)
    out = allocate(np.array([-7.0, 0.0, 0.0, 5.0]), mixer_inverse(V), P)
    assert out[4] == 1.0 and -math.pi / 2 <= out[3] <= math.pi / 2
    out = allocate(np.array([0.5, 0.0, 0.0, 0.0]), mixer_inverse(V), P)  # upward force demanded: rotors stop
    assert out[4] == 1.0 and min(out[:2]) == 0.0


def test_control_limits_as_printed():
    lim = control_limits(V)
    f = V.kt_n_per_rad2_s2 * V.omega_max_rad_s**2
    assert lim[0, 0] == pytest.approx(-2 * f) and lim[0, 1] == 0.0
    assert lim[1, 1] == pytest.approx(V.l1_m * f)
    assert lim[3, 0] == pytest.approx(-2 * V.kd_nm_per_rad2_s2 * V.omega_max_rad_s**2)
