"""PX4 control allocation re-implementation: the doc's worked example (airframe 14001), sign conventions,
desaturation, and the round trip of the generated CA_* geometry against the model's hover."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.px4.airframe import actuators_to_rotors, ca_params, px4_hover_trim
from tricopter_gcs.px4.allocation import (
    allocate,
    build_mix,
    geometry_from_params,
    thrust_to_motor_command,
    motor_command_to_thrust,
    tilt_angle_rad,
    tilted_axis,
)

AIRFRAME_14001 = {
    "CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3,
    "CA_ROTOR0_PX": 0.25, "CA_ROTOR0_PY": 0.433, "CA_ROTOR1_PX": 0.25, "CA_ROTOR1_PY": -0.43,
    "CA_ROTOR2_PX": -0.5, "CA_ROTOR2_PY": 0.0, "CA_ROTOR2_TILT": 1,
    "CA_SV_TL_COUNT": 1, "CA_SV_TL0_MAXA": 45.0, "CA_SV_TL0_MINA": -45.0, "CA_SV_TL0_TD": 90,
}


def test_worked_example_14001():
    """docs/px4-facts.md B: roll (-0.7071, 0.7071, 0), pitch (0.4054, 0.4082, -0.8136), yaw servo -1,
    Tz (-0.997, -1.004, -1.0)."""
    m = build_mix(geometry_from_params(AIRFRAME_14001))
    np.testing.assert_allclose(m.mix[:, 0], [-0.7071, 0.7071, 0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(m.mix[:, 1], [0.4054, 0.4082, -0.8136, 0.0], atol=1e-4)
    np.testing.assert_allclose(m.mix[:, 2], [0.0, 0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(m.mix[:, 5], [-0.9965, -1.0035, -1.0, 0.0], atol=1e-4)
    # yaw by differential thrust is disabled with a yaw tilt: motors' yaw row is zero
    assert np.all(m.effectiveness[2, :3] == 0.0)
    # symmetric range: no tilt offset; G_roll = G_pitch ~ 0.610 F_max (doc)
    assert m.tilt_offsets[3] == 0.0
    ct = 6.5
    g_roll = sum(-AIRFRAME_14001[f"CA_ROTOR{i}_PY"] * m.mix[i, 0] for i in range(3))
    g_pitch = sum(AIRFRAME_14001[f"CA_ROTOR{i}_PX"] * m.mix[i, 1] for i in range(3))
    assert g_roll == pytest.approx(0.610, abs=2e-3) and g_pitch == pytest.approx(0.610, abs=2e-3)
    del ct


def test_tilted_axis_and_offset():
    # TD = 90 (right): a positive angle tilts the thrust to +y
    np.testing.assert_allclose(tilted_axis(math.radians(30), math.radians(90)), [0, 0.5, -math.sqrt(3) / 2], atol=1e-12)
    # asymmetric range: control 0 must be upright after the offset
    p = dict(AIRFRAME_14001, CA_SV_TL0_MINA=-30.0, CA_SV_TL0_MAXA=60.0)
    m = build_mix(geometry_from_params(p))
    off = m.tilt_offsets[3]
    assert off == pytest.approx(-1 - 2 * (-30) / 90)
    sp = allocate(m, np.array([0, 0, 0, 0, 0, -0.5]))
    assert tilt_angle_rad(geometry_from_params(p).tilts[0], sp[3]) == pytest.approx(0.0, abs=1e-12)


def test_thrust_model_inverse():
    for f in (0.0, 0.3, 1.0):
        for u in (0.0, 0.1, 0.57, 1.0):
            assert motor_command_to_thrust(thrust_to_motor_command(u, f), f) == pytest.approx(u, abs=1e-12)


def test_desaturation_keeps_roll_pitch_over_yaw_and_clips():
    m = build_mix(geometry_from_params(AIRFRAME_14001))
    sp = allocate(m, np.array([0.0, 0.0, 0.0, 0, 0, -1.3]))  # more thrust than available: thrust reduced
    assert np.all(sp[:3] <= 1.0) and max(sp[:3]) == pytest.approx(1.0, abs=1e-6)
    sp = allocate(m, np.array([0.6, 0.0, 0.0, 0, 0, -0.9]))  # roll at high thrust: thrust decreased only
    c = np.array([0.6, 0.0, 0.0, 0, 0, -0.9])
    resid = sp - m.mix @ c  # only the thrust was changed: the residual is a multiple of the thrust column
    k = resid[:3] @ m.mix[:3, 5] / (m.mix[:3, 5] @ m.mix[:3, 5])
    np.testing.assert_allclose(resid[:3], k * m.mix[:3, 5], atol=1e-9)
    assert k > 0  # thrust magnitude decreased (the thrust column is negative; airmode off never adds thrust)
    assert np.all(sp[:3] <= 1.0 + 1e-9) and np.all(sp[:3] >= 0.0)
    sp = allocate(m, np.array([0.0, 0.0, 3.0, 0, 0, -0.5]))
    assert sp[3] == pytest.approx(-1.0)  # servo clipped to -1 (yaw column is -1 for TD 90)


def test_round_trip_hover_through_px4_allocation(paper_vehicle):
    """Generated CA_* -> PX4 allocation at the hover set-point -> motor thrusts within 5e-5 of the model's
    hover trim and the model's hover tilt; the model's wrench then balances."""
    v = paper_vehicle
    params = ca_params(v)
    geom = geometry_from_params(params)  # what PX4 reads back from the parameters
    m = build_mix(geom)
    trim = px4_hover_trim(v, m)
    ht = hover_trim(v)
    sp = allocate(m, np.array(trim.control))
    thrusts = [sp[i] * params[f"CA_ROTOR{i}_CT"] for i in range(3)]
    np.testing.assert_allclose(thrusts, ht.rotor_thrust_n, rtol=5e-5)  # the method delivers 8.6e-6
    w1, w2, w3, alpha = actuators_to_rotors(sp, v, geom)
    assert alpha == pytest.approx(ht.alpha_rad, abs=1e-4)
    assert alpha == pytest.approx(0.271, abs=2e-3)
    wr = wrench(w1, w2, w3, alpha, v.to_array())
    np.testing.assert_allclose(wr[3:], 0.0, atol=2e-4)
    assert math.hypot(wr[1], wr[2]) == pytest.approx(v.weight_n, rel=2e-3)


def test_sign_conventions(paper_vehicle):
    """+roll torque lifts the left rotor, +pitch the front, +yaw moves the servo to +alpha (+yaw in the model)."""
    v = paper_vehicle
    geom = geometry_from_params(ca_params(v))
    m = build_mix(geom)
    p = v.to_array()
    base = np.array([0, 0, 0, 0, 0, -0.57])
    w0 = wrench(*actuators_to_rotors(allocate(m, base), v, geom), p)
    for axis, row in ((0, 3), (1, 4), (2, 5)):
        c = base.copy()
        c[axis] = 0.05
        w = wrench(*actuators_to_rotors(allocate(m, c), v, geom), p)
        assert w[row] - w0[row] > 1e-3, (axis, w - w0)


# PX4's own unit tests (ControlAllocationSequentialDesaturationTest.cpp): quad-x at (+-1, +-1), CT 1,
# KM +-0.05, raw pseudo-inverse (UPDATE_NORMALIZATION_SCALE false), airmode disabled.
def _px4_quad_alloc(c):
    from tricopter_gcs.px4.allocation import CAGeometry, Rotor, allocate_kernel, effectiveness_matrix

    geom = CAGeometry((Rotor(1, 1, 0, 1, 0.05), Rotor(-1, -1, 0, 1, 0.05), Rotor(1, -1, 0, 1, -0.05),
                       Rotor(-1, 1, 0, 1, -0.05)), ())
    mix = np.linalg.pinv(effectiveness_matrix(geom))
    return allocate_kernel(mix, np.zeros(4), np.zeros(4), np.ones(4), np.asarray(c, float), 0)


@pytest.mark.parametrize(
    "name, c, expected",
    [
        ("OnlyYaw", [0, 0, 1, 0, 0, 0], [0, 0, 0, 0]),
        ("ThrustZ", [0, 0, 0, 0, 0, -0.75], [0.1875] * 4),
        ("ThrustAndYaw", [0, 0, 0.02, 0, 0, -0.75], [0.2875, 0.2875, 0.0875, 0.0875]),
        ("ThrustAndSaturatedYaw", [0, 0, 0.25, 0, 0, -0.75], [0.375, 0.375, 0.0, 0.0]),
        ("ThrustAndPitch", [0, 0.1, 0, 0, 0, -0.75], [0.2125, 0.1625, 0.2125, 0.1625]),
        ("ReducedThrustAndYaw", [0, 0, 1, 0, 0, -3.2], [1.0, 1.0, 0.3, 0.3]),
        ("ReducedThrustAndPitch", [0, 2, 0, 0, 0, -3.0], [1.0, 0.0, 1.0, 0.0]),
    ],
)
def test_sequential_desaturation_matches_px4_unit_tests(name, c, expected):
    np.testing.assert_allclose(_px4_quad_alloc(c), expected, atol=1e-4, err_msg=name)
