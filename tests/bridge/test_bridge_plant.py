"""The bridge's plant (pure): ground contact, actuator dynamics, actuator map and the servo sign vs PX4."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_bridge.actuators import ActuatorMap, ActuatorMapConfig
from sitl_bridge.plant import Plant, PlantConfig
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.px4.allocation import YAW, build_mix, geometry_from_params
from tricopter_gcs.px4.airframe import px4_geometry

DT = 0.004

# PX4's stock tricopter airframe 14001_generic_mc_with_tilt (CA_* values)
PX4_14001 = {
    "CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3,
    "CA_ROTOR0_PX": 0.25, "CA_ROTOR0_PY": 0.433, "CA_ROTOR1_PX": 0.25, "CA_ROTOR1_PY": -0.43,
    "CA_ROTOR2_PX": -0.5, "CA_ROTOR2_PY": 0.0, "CA_ROTOR2_TILT": 1,
    "CA_SV_TL_COUNT": 1, "CA_SV_TL0_CT": 1, "CA_SV_TL0_MINA": -45, "CA_SV_TL0_MAXA": 45, "CA_SV_TL0_TD": 90,
}


def trim_plant(v, height_m=1.0, **cfg):
    tr = hover_trim(v)
    p = Plant(v, PlantConfig(**cfg))
    p.reset(pos_ned_m=(0.0, 0.0, -height_m), euler_rad=(tr.roll_rad, 0.0, 0.0), omega_rad_s=tr.omega_rad_s,
            alpha_rad=tr.alpha_rad)
    return p, tr


def test_rests_on_ground_without_drift(paper_vehicle):
    p = Plant(paper_vehicle)
    assert p.landed
    # stopped rotors, then half the hover thrust at the trim tilt: it rests on its feet and does not move
    # beyond their compliance (the feet carry what the rotors do not; friction holds the tail's side force)
    tr = hover_trim(paper_vehicle)
    for scale, moves_m in ((0.0, 1e-12), (math.sqrt(0.5), 0.002)):
        p.set_commands([scale * w for w in tr.omega_rad_s], tr.alpha_rad if scale else 0.0)
        for _ in range(2500):  # 10 s
            p.step(DT)
        assert p.landed and p.feet_in_contact == 3
        assert np.abs(p.x[0:3]).max() < moves_m
        assert np.abs(p.x[3:6]).max() < 1e-9 and np.abs(p.x[10:13]).max() < 1e-9
        x_rest = p.x[0:3].copy()
        for _ in range(250):
            p.step(DT)
        assert np.abs(p.x[0:3] - x_rest).max() < 1e-9  # no drift
    # at rest the accelerometer sees -g along its (nearly level) body z, the rest being carried by the feet
    r = p.rotation_frd_to_ned
    assert p.sf == pytest.approx(-r.T @ np.array([0.0, 0.0, paper_vehicle.gravity_m_s2]), abs=1e-6)
    assert p.foot_normal_forces_n.sum() == pytest.approx(0.5 * paper_vehicle.weight_n, rel=0.01)


def test_exact_hover_holds_altitude(paper_vehicle):
    p, tr = trim_plant(paper_vehicle)
    for _ in range(500):  # 2 s
        p.step(DT)
    assert not p.landed
    assert p.x[2] == pytest.approx(-1.0, abs=1e-6)
    assert np.abs(p.x[3:6]).max() < 1e-6
    assert p.snapshot().euler_rad[0] == pytest.approx(tr.roll_rad, abs=1e-6)


def test_liftoff_and_landing_come_to_rest(paper_vehicle):
    tr = hover_trim(paper_vehicle)
    p = Plant(paper_vehicle)
    p.set_commands([1.15 * w for w in tr.omega_rad_s], tr.alpha_rad)
    for _ in range(200):
        p.step(DT)
    assert not p.landed and p.feet_in_contact == 0 and p.x[2] < -0.05
    p.set_commands([0.0, 0.0, 0.0], 0.0)
    heights = []
    for _ in range(1000):
        p.step(DT)
        heights.append(-p.x[2])
    assert p.landed
    k = next(i for i, h in enumerate(heights) if h <= 0.0)
    # it fell from 1.08 m: touchdown at 3.9 m/s down and 0.78 m/s sideways, on two feet first. After it: no
    # bounce above 0.05 m (the feet compress by 17 mm and the CG rebounds 8 mm), at rest on its feet, level
    assert max(heights[k:]) < 0.05
    assert abs(heights[-1]) < 1e-6
    x_rest = p.x[0:2].copy()
    for _ in range(250):
        p.step(DT)
    assert np.abs(p.x[0:2] - x_rest).max() < 1e-9  # no sliding
    assert np.abs(p.x[3:6]).max() < 1e-9
    e = p.snapshot().euler_rad
    assert abs(e[0]) < 1e-9 and abs(e[1]) < 1e-9


def test_motor_first_order_lag(paper_vehicle):
    p = Plant(paper_vehicle)
    tau = paper_vehicle.motor_time_constant_s
    n = int(round(tau / DT))
    p.set_commands([1000.0, 1000.0, 1000.0], 0.0)
    for _ in range(n):
        p.step(DT)
    # w(tau) = (1 - 1/e) w_cmd for a first-order lag (exact discretisation)
    assert p.act[0] == pytest.approx(1000.0 * (1 - math.exp(-n * DT / tau)), rel=1e-9)


def test_servo_rate_limit_and_lag(paper_vehicle):
    p = Plant(paper_vehicle)
    rate = paper_vehicle.servo_rate_max_rad_s
    p.set_commands([0.0, 0.0, 0.0], 1.0)
    p.step(DT)
    assert p.act[3] == pytest.approx(rate * DT, rel=1e-9)  # rate-limited at first
    for _ in range(500):
        p.step(DT)
    assert p.act[3] == pytest.approx(1.0, abs=1e-6)  # then settles on the command
    # small step: pure first-order lag
    p.set_commands([0.0, 0.0, 0.0], 1.001)
    tau = paper_vehicle.servo_time_constant_s
    for _ in range(5):
        p.step(DT)
    assert p.act[3] - 1.0 == pytest.approx(0.001 * (1 - math.exp(-5 * DT / tau)), rel=1e-6)


def test_drag_and_wind(paper_vehicle):
    # hovering in a 2 m/s north wind with drag c: the air pushes it north towards the wind speed
    p, _ = trim_plant(paper_vehicle, linear_drag_n_per_m_s=0.5, wind_ned_m_s=(2.0, 0.0, 0.0))
    for _ in range(2500):
        p.step(DT)
    assert p.x[3] == pytest.approx(2.0, abs=0.01)  # time constant m/c = 1.5 s, 10 s run


@pytest.mark.parametrize("curve,fac", [("thrust", 0.0), ("thrust", 0.4), ("thrust", 1.0), ("speed", 0.0)])
def test_actuator_map_inverse(paper_vehicle, curve, fac):
    amap = ActuatorMap(paper_vehicle, ActuatorMapConfig(motor_curve=curve, thr_mdl_fac=fac))
    wmax = paper_vehicle.omega_max_rad_s
    for w in (0.1 * wmax, 0.5 * wmax, 0.77 * wmax, wmax):
        assert amap.motor_speed(amap.motor_command(w)) == pytest.approx(w, rel=1e-9)
    for a in (-0.7, -0.1, 0.0, 0.27, 0.7):
        assert amap.tilt(amap.servo_command(a)) == pytest.approx(a, abs=1e-12)
    assert amap.motor_speed(0.0) == 0.0 and amap.motor_speed(float("nan")) == 0.0


def test_thr_mdl_fac_semantics(paper_vehicle):
    """PX4: relative thrust = f u^2 + (1 - f) u; thrust ~ w^2."""
    f = 0.3
    amap = ActuatorMap(paper_vehicle, ActuatorMapConfig(thr_mdl_fac=f))
    wmax = paper_vehicle.omega_max_rad_s
    for u in (0.2, 0.5, 0.9):
        assert (amap.motor_speed(u) / wmax) ** 2 == pytest.approx(f * u * u + (1 - f) * u, rel=1e-12)
    lin = ActuatorMap(paper_vehicle, ActuatorMapConfig(motor_curve="speed"))
    assert lin.motor_speed(0.5) == pytest.approx(0.5 * wmax)


def test_servo_lerp_semantics(paper_vehicle):
    """tilt = lerp(MINA, MAXA, (s + 1) / 2) towards TD; TD 90 (right) is minus the model's alpha."""
    amap = ActuatorMap(paper_vehicle, ActuatorMapConfig(tilt_min_deg=-30, tilt_max_deg=60, tilt_direction_deg=90))
    assert amap.tilt(-1.0) == pytest.approx(math.radians(30))
    assert amap.tilt(1.0) == pytest.approx(math.radians(-60))
    assert amap.tilt(0.0) == pytest.approx(math.radians(-15))
    left = ActuatorMap(paper_vehicle, ActuatorMapConfig(tilt_min_deg=-30, tilt_max_deg=60, tilt_direction_deg=270))
    assert left.tilt(1.0) == pytest.approx(math.radians(60))
    with pytest.raises(ValueError):
        ActuatorMapConfig(tilt_direction_deg=0).validate()


def _yaw_torque_for_px4_yaw_demand(vehicle, ca: dict, amap_cfg: ActuatorMapConfig, c_yaw: float) -> float:
    """PX4's allocation (pinv + normalisation, replicated in tricopter_gcs.px4.allocation) turns a yaw
    demand into a servo command; the bridge maps it to a tilt; eq. (8) gives the yaw torque."""
    mix = build_mix(geometry_from_params(ca))
    n_m = 3
    ds = mix.mix[n_m, YAW] * c_yaw  # servo output change for the demand
    amap = ActuatorMap(vehicle, amap_cfg)
    tr = hover_trim(vehicle)
    s0 = amap.servo_command(0.0)
    alpha = amap.tilt(s0 + ds)
    w = tr.omega_rad_s
    return float(wrench(w[0], w[1], w[2], alpha, vehicle.to_array())[5]) - float(
        wrench(w[0], w[1], w[2], 0.0, vehicle.to_array())[5])


def test_servo_sign_matches_px4_allocation_14001(paper_vehicle):
    mix = build_mix(geometry_from_params(PX4_14001))
    # updateTorqueSign: rear rotor (-0.5, 0) rotated by -90 deg -> y' = +0.5 > 0 -> effectiveness -1,
    # so PX4 commands s = -c_yaw (docs/px4-facts.md B)
    assert mix.effectiveness[YAW, 3] == -1.0
    assert mix.mix[3, YAW] == pytest.approx(-1.0)
    for c in (0.05, 0.2):
        assert _yaw_torque_for_px4_yaw_demand(paper_vehicle, PX4_14001, ActuatorMapConfig(), c) > 0.0
        assert _yaw_torque_for_px4_yaw_demand(paper_vehicle, PX4_14001, ActuatorMapConfig(), -c) < 0.0


def test_servo_sign_matches_px4_allocation_toolkit_params(paper_vehicle):
    from tricopter_gcs.px4.airframe import ca_params

    ca = ca_params(paper_vehicle)
    cfg = ActuatorMapConfig.for_toolkit_params(paper_vehicle)
    assert cfg.tilt_direction_deg == 270 and cfg.servo_channel == 4
    assert px4_geometry(paper_vehicle).tilts[0].direction_deg == 270
    for c in (0.05, 0.2):
        assert _yaw_torque_for_px4_yaw_demand(paper_vehicle, ca, cfg, c) > 0.0
        assert _yaw_torque_for_px4_yaw_demand(paper_vehicle, ca, cfg, -c) < 0.0


def test_actuator_map_from_px4_params():
    cfg = ActuatorMapConfig.from_px4_params({"PWM_MAIN_FUNC1": 103, "PWM_MAIN_FUNC2": 101, "PWM_MAIN_FUNC3": 102,
                                             "PWM_MAIN_FUNC6": 201, "THR_MDL_FAC": 0.5, "CA_SV_TL0_MINA": -40,
                                             "CA_SV_TL0_MAXA": 40, "CA_SV_TL0_TD": 270})
    assert cfg.motor_channels == (1, 2, 0) and cfg.servo_channel == 5
    assert cfg.thr_mdl_fac == 0.5 and cfg.tilt_direction_deg == 270 and cfg.tilt_max_deg == 40


def test_motor_failed_fault(paper_vehicle):
    p, tr = trim_plant(paper_vehicle)
    p.set_faults(motor_failed=3)
    p.set_commands(tr.omega_rad_s, tr.alpha_rad)
    for _ in range(50):
        p.step(DT)
    assert p.act[2] < 0.01 * tr.omega_rad_s[2]
    assert p.x[11] > 0.5  # rear thrust gone: nose pitches up (tau_y = l2 kt (w1^2 + w2^2) > 0)


def test_actuator_map_hitl_prefix_falls_back_to_pwm_main():
    both = {"HIL_ACT_FUNC1": 101, "HIL_ACT_FUNC2": 102, "HIL_ACT_FUNC3": 103, "HIL_ACT_FUNC7": 201,
            "PWM_MAIN_FUNC5": 201}
    assert ActuatorMapConfig.from_px4_params(both, prefix=("HIL_ACT", "PWM_MAIN")).servo_channel == 6
    only_main = {"PWM_MAIN_FUNC1": 101, "PWM_MAIN_FUNC2": 102, "PWM_MAIN_FUNC3": 103, "PWM_MAIN_FUNC5": 201}
    assert ActuatorMapConfig.from_px4_params(only_main, prefix=("HIL_ACT", "PWM_MAIN")).servo_channel == 4
