"""The plant's ground contact (issue 13): landing gear from the vehicle file, feet with a spring-damper and
Coulomb friction, no frozen landed state, and an IMU that feels the touchdown.

Physics is checked against independent quantities: the contact impulse of a step from the change of
momentum of the state (m dv - m g dt, motors off), the tipping angle from the feet's geometry, the sliding
acceleration from Coulomb's law, the resting attitude from the plane of the feet."""
from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.plant import Plant, PlantConfig
from sitl_bridge.sensors import SensorSuite
from tricopter_gcs.errors import InputError
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.model.frames import euler_to_quat, quat_to_rot_frd_to_ned
from tricopter_gcs.model.vehicle import LandingGear, TricopterParams
from harness.paths import DATA, REPO

DT = 0.004  # the bridge's sensor period
PAPER_TOML = REPO / "tricopter_gcs" / "vehicles" / "paper.toml"


# ------------------------------------------------------------------------------------------ helpers
def drop(vehicle, height_m=0.0, vz_m_s=0.0, vn_m_s=0.0, euler_rad=(0.0, 0.0, 0.0), seconds=1.5, config=None):
    """Release the vehicle (motors off) with its lowest foot ``height_m`` above the floor; record every step."""
    p = Plant(vehicle, config)
    q = euler_to_quat(*euler_rad)
    r = quat_to_rot_frd_to_ned(q)
    lowest = max(float((r @ f)[2]) for f in p.gear.feet_array())
    z = p.floor_z_m - lowest - height_m
    p.reset(pos_ned_m=(0.0, 0.0, z), vel_ned_m_s=(vn_m_s, 0.0, vz_m_s), euler_rad=euler_rad)
    rec = {k: [] for k in ("t", "x", "v", "sf", "euler", "rates", "impulse", "fn", "feet", "landed")}
    m, g = vehicle.mass_kg, vehicle.gravity_m_s2
    for _ in range(int(round(seconds / DT))):
        v0 = p.x[3:6].copy()
        p.step(DT)
        s = p.snapshot()
        rec["t"].append(s.t_s)
        rec["x"].append(s.pos_ned_m)
        rec["v"].append(s.vel_ned_m_s)
        rec["sf"].append(s.specific_force_frd_m_s2)
        rec["euler"].append(s.euler_rad)
        rec["rates"].append(s.rates_frd_rad_s)
        # the contact impulse of the step from the change of momentum (no rotors, no drag): J = m dv - m g dt
        rec["impulse"].append(m * (s.vel_ned_m_s - v0) - np.array([0.0, 0.0, m * g * DT]))
        rec["fn"].append(s.foot_normal_forces_n)
        rec["feet"].append(s.feet_in_contact)
        rec["landed"].append(s.landed)
    out = {k: np.array(v) for k, v in rec.items()}
    out["plant"] = p
    return out


def first_contact(rec) -> int:
    return int(np.argmax(rec["feet"] > 0))


def with_gear(vehicle: TricopterParams, **changes) -> TricopterParams:
    return replace(vehicle, landing_gear=replace(vehicle.gear, **changes))


def paper_text_with_gear(gear_toml: str | None) -> str:
    text = PAPER_TOML.read_text()
    head = text[:text.index("[landing_gear]")]
    return head + ("" if gear_toml is None else "[landing_gear]\n" + gear_toml)


# ------------------------------------------------------------------------------------------ vehicle file
def test_paper_gear_values_and_tipping_angle(paper_vehicle):
    g = paper_vehicle.gear
    l = paper_vehicle.arm_length_m
    assert not g.derived and g.n_feet == 3
    # one foot under each rotor hub, 0.10 m below the CG
    hubs = paper_vehicle.rotor_positions_frd_m()
    assert g.feet_array()[:, :2] == pytest.approx(hubs[:, :2], abs=1e-6)
    assert g.feet_array()[:, 2] == pytest.approx([0.10] * 3)
    # 1 mm static deflection per foot (rounded), critical damping of the vertical bounce
    k, m = g.stiffness_n_per_m, paper_vehicle.mass_kg
    assert paper_vehicle.weight_n / 3 / k == pytest.approx(0.001, rel=0.01)
    assert g.damping_n_s_per_m == pytest.approx(2 * math.sqrt(3 * k * m) / 3, rel=0.001)
    # tips over an edge of the foot triangle (inradius l/2) at atan((l/2) / 0.10)
    assert math.degrees(g.tipping_angle_rad()) == pytest.approx(math.degrees(math.atan2(l / 2, 0.10)), abs=1e-3)
    assert math.degrees(g.tipping_angle_rad()) == pytest.approx(39.09, abs=0.01)


def test_missing_gear_section_gives_documented_defaults(tmp_path):
    f = tmp_path / "nogear.toml"
    f.write_text(paper_text_with_gear(None))
    v = load_vehicle(f)
    g = v.gear
    l, m, gr = v.arm_length_m, v.mass_kg, v.gravity_m_s2
    assert g.derived
    assert g.feet_array() == pytest.approx(np.array([[l / 2, l * math.sin(math.pi / 3), 0.6 * l],
                                                      [l / 2, -l * math.sin(math.pi / 3), 0.6 * l],
                                                      [-l, 0.0, 0.6 * l]]))
    assert g.stiffness_n_per_m == pytest.approx(m * gr / (3 * 0.001))
    assert g.damping_n_s_per_m == pytest.approx(2 * math.sqrt(3 * g.stiffness_n_per_m * m) / 3)
    assert (g.friction_static, g.friction_sliding) == (0.7, 0.5)
    # keys left out of a present section take the same defaults; four feet are allowed
    f.write_text(paper_text_with_gear("feet_frd_m = [[0.1, 0.1, 0.08], [0.1, -0.1, 0.08], [-0.1, -0.1, 0.08], "
                                      "[-0.1, 0.1, 0.08]]\nfriction_static = 0.9\n"))
    g4 = load_vehicle(f).gear
    assert g4.n_feet == 4 and g4.friction_static == 0.9 and g4.friction_sliding == 0.5
    assert g4.stiffness_n_per_m == pytest.approx(m * gr / (4 * 0.001))
    assert math.degrees(g4.tipping_angle_rad()) == pytest.approx(math.degrees(math.atan2(0.1, 0.08)))


@pytest.mark.parametrize("gear, key", [
    ("feet_frd_m = [[0.1, 0.1, 0.1], [0.1, -0.1, 0.1]]\n", "landing_gear.feet_frd_m"),
    ("feet_frd_m = [[0.1, 0.1, 0.1], [0.1, -0.1, 0.1], [-0.1, 0.0]]\n", "landing_gear.feet_frd_m[2]"),
    ("feet_frd_m = [[0.1, 0.1, 0.1], [0.1, -0.1, 0.1], [-0.1, 0.0, -0.02]]\n", "landing_gear.feet_frd_m[2]"),
    ("feet_frd_m = [[0.1, 0.1, 0.1], [0.1, -0.1, 0.1], [0.2, 0.0, 0.1]]\n", "landing_gear.feet_frd_m"),
    ("stiffness_n_per_m = -5.0\n", "landing_gear.stiffness_n_per_m"),
    ("damping_n_s_per_m = \"soft\"\n", "landing_gear.damping_n_s_per_m"),
    ("friction_static = 0.3\nfriction_sliding = 0.5\n", "landing_gear.friction_sliding"),
    ("leg_colour = 3\n", "landing_gear.leg_colour"),
])
def test_bad_gear_is_one_line_naming_file_and_key(tmp_path, gear, key):
    f = tmp_path / "bad.toml"
    f.write_text(paper_text_with_gear(gear))
    with pytest.raises(InputError) as e:
        load_vehicle(f)
    msg = str(e.value)
    assert "\n" not in msg and str(f) in msg and f"'{key}'" in msg


def test_bad_gear_through_the_cli_exits_2_without_traceback(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(paper_text_with_gear("friction_static = 0.3\nfriction_sliding = 0.5\n"))
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "generate", "--vehicle", str(f), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "landing_gear.friction_sliding" in lines[0] and "Traceback" not in r.stderr


# ------------------------------------------------------------------------------------------ at rest
def test_stands_on_its_feet_with_the_cg_at_ground_z(paper_vehicle):
    p = Plant(paper_vehicle, PlantConfig(ground_z_m=0.0))
    assert p.landed and p.feet_in_contact == 3
    for _ in range(250):
        p.step(DT)
    # the floor carries the weight, shared by the three feet; nothing moves
    assert p.foot_normal_forces_n == pytest.approx([paper_vehicle.weight_n / 3] * 3, rel=1e-9)
    assert np.abs(p.x[0:6]).max() < 1e-12 and np.abs(p.x[10:13]).max() < 1e-12
    assert p.landed and p.feet_in_contact == 3
    assert p.sf == pytest.approx([0.0, 0.0, -paper_vehicle.gravity_m_s2], abs=1e-9)


# ------------------------------------------------------------------------------------------ drops
@pytest.mark.parametrize("height_m, vz_m_s", [(0.3, 0.0), (0.0, 0.3), (0.0, 0.7), (0.0, 1.5)])
def test_drop_no_bounce_rest_within_half_a_second_accel_is_the_impulse(paper_vehicle, height_m, vz_m_s):
    rec = drop(paper_vehicle, height_m=height_m + 1e-4, vz_m_s=vz_m_s)
    k = first_contact(rec)
    v_touch = float(rec["v"][k - 1, 2]) if k > 0 else vz_m_s
    if height_m > 0:
        assert v_touch == pytest.approx(math.sqrt(2 * paper_vehicle.gravity_m_s2 * height_m), rel=0.02)
    z_rest = float(rec["x"][-1, 2])
    # the CG comes to rest where it stands (ground_z_m), no bounce: never 0.05 m (nor even 1 mm) above rest
    assert z_rest == pytest.approx(0.0, abs=1e-6)
    assert -(rec["x"][k:, 2] - z_rest).min() < 0.001
    # at rest within 0.5 s of the first contact, all three feet down, landed, and it stays there
    k_rest = k + int(0.5 / DT)
    assert np.abs(rec["v"][k_rest:]).max() < 1e-3 and np.abs(rec["rates"][k_rest:]).max() < 1e-3
    assert rec["landed"][k_rest:].all() and (rec["feet"][k_rest:] == 3).all()
    assert not rec["landed"][:k].any()
    # friction holds it: no horizontal motion at all (a straight drop)
    assert np.abs(rec["x"][:, 0:2]).max() < 1e-9
    # the accelerometer (through the sensor suite, with its noise and bias) peaks at the step's contact
    # impulse over the step (from the change of momentum), within 10 %
    suite = SensorSuite(seed=3)
    acc_z = []
    for i in range(len(rec["t"])):
        x = np.concatenate((rec["x"][i], rec["v"][i], euler_to_quat(*rec["euler"][i]), rec["rates"][i]))
        r = quat_to_rot_frd_to_ned(x[6:10])
        acc_z.append(suite.sample(4000 * (i + 1), x, r, rec["sf"][i]).imu.accel_frd_m_s2[2])
    j_peak = -rec["impulse"][:, 2].min()  # upward impulse of the floor, N s
    expected_peak = j_peak / (paper_vehicle.mass_kg * DT)
    assert -min(acc_z) == pytest.approx(expected_peak, rel=0.10)
    assert expected_peak > 5 * paper_vehicle.gravity_m_s2 * max(v_touch, 0.3)  # a real spike, not g
    # the feet's normal forces carry that impulse (ground-truth CSV columns)
    i_peak = int(np.argmin(rec["impulse"][:, 2]))
    assert rec["fn"][i_peak].sum() * DT == pytest.approx(j_peak, rel=0.01)
    # total impulse of the floor = the momentum it took out (m v at contact) plus the weight it carried
    t_contact = (len(rec["t"]) - k) * DT
    assert -rec["impulse"][k:, 2].sum() == pytest.approx(
        paper_vehicle.mass_kg * (v_touch + paper_vehicle.gravity_m_s2 * t_contact), rel=0.01)


def test_touchdown_while_moving_sideways_stops_on_friction(paper_vehicle):
    rec = drop(paper_vehicle, height_m=1e-4, vz_m_s=0.7, vn_m_s=0.3)
    k = first_contact(rec)
    # sliding on its weight alone, 0.3 m/s would go v^2 / (2 mu_k g) = 9.2 mm; the impact's normal impulse
    # (m 0.7 m/s) times mu_k takes out more than 0.3 m/s, so the feet stop during the impact
    weight_only = 0.3 ** 2 / (2 * paper_vehicle.gear.friction_sliding * paper_vehicle.gravity_m_s2)
    assert rec["x"][:, 0].max() < 0.5 * weight_only
    assert 0.0 < rec["x"][-1, 0] < 0.5 * weight_only
    k_rest = k + int(0.5 / DT)
    assert np.abs(rec["v"][k_rest:]).max() < 1e-3 and rec["landed"][k_rest:].all()
    assert np.ptp(rec["x"][k_rest:, 0]) < 1e-6  # and then it does not creep


def test_contact_is_stable_and_converged_at_the_bridge_step(paper_vehicle):
    # the default contact sub-step (12 per 4 ms step) gives the touchdown of one 10x finer: accelerometer
    # peak within 5 % (measured 4 %: the contact force is held over each sub-step), resting place within
    # 0.5 mm; and a 10x stiffer gear gets a finer sub-step and stays stable
    a = drop(paper_vehicle, height_m=1e-4, vz_m_s=1.5, euler_rad=(0.2, -0.1, 0.0), seconds=1.0)
    b = drop(paper_vehicle, height_m=1e-4, vz_m_s=1.5, euler_rad=(0.2, -0.1, 0.0), seconds=1.0,
             config=PlantConfig(contact_substep_s=a["plant"].contact_substep_s / 10))
    assert a["plant"].contact_substep_s < 0.0005 and math.ceil(DT / a["plant"].contact_substep_s) == 12
    assert a["sf"][:, 2].min() == pytest.approx(b["sf"][:, 2].min(), rel=0.05)
    assert a["x"][-1] == pytest.approx(b["x"][-1], abs=0.0005)
    assert a["landed"][-1] and np.abs(np.degrees(a["euler"][-1][:2])).max() < 0.01
    stiff = with_gear(paper_vehicle, stiffness_n_per_m=24000.0,
                      damping_n_s_per_m=LandingGear.critical_damping_n_s_per_m(24000.0, 3, paper_vehicle.mass_kg))
    c = drop(stiff, height_m=1e-4, vz_m_s=1.5, seconds=1.0)
    assert c["plant"].contact_substep_s < a["plant"].contact_substep_s
    assert c["landed"][-50:].all() and np.abs(c["x"][-1]).max() < 1e-4


# ------------------------------------------------------------------------------------------ tipping
@pytest.mark.parametrize("margin_deg, tips", [(-8.0, False), (-2.0, False), (2.0, True), (8.0, True)])
def test_tilted_on_its_front_feet_rights_below_the_tipping_angle_falls_above(paper_vehicle, margin_deg, tips):
    # nose down about the front edge (feet 1-2): the CG is above that edge at the tipping angle
    tip = math.degrees(paper_vehicle.gear.tipping_angle_rad())
    pitch = -math.radians(tip + margin_deg)
    rec = drop(paper_vehicle, height_m=0.0, euler_rad=(0.0, pitch, 0.0), seconds=3.0)
    e_end = rec["euler"][-1]
    p = rec["plant"]
    tilt_end = math.degrees(math.acos(p.rotation_frd_to_ned[2, 2]))
    if tips:
        # over the front edge: it falls over (onto its back, lying on the rear hub and the fuselage top)
        assert tilt_end > 90.0
        assert not rec["landed"][-1] and rec["feet"][-1] < 3
        assert np.abs(rec["v"][-1]).max() < 1e-3  # lying still
        # on the floor, not through it: the CG stays above the floor by more than the fuselage half-height
        assert rec["x"][:, 2].max() < p.floor_z_m - 0.03
    else:
        assert abs(math.degrees(e_end[0])) < 0.01 and abs(math.degrees(e_end[1])) < 0.01
        assert rec["landed"][-1] and rec["feet"][-1] == 3


def test_tilted_descending_touchdown_rights_itself(paper_vehicle):
    # a 20-degree roll at 0.5 m/s down: first one side's feet, then all three, level, at rest
    rec = drop(paper_vehicle, height_m=0.01, vz_m_s=0.5, euler_rad=(math.radians(20.0), 0.0, 0.0))
    k = first_contact(rec)
    assert rec["feet"][k] < 3
    assert rec["landed"][-1] and np.abs(np.degrees(rec["euler"][-1][:2])).max() < 0.01
    # the gyroscope saw the righting: body roll rate of the order of the 20 degrees over its duration
    assert rec["rates"][k:, 0].min() < -1.0
    assert -(rec["x"][k:, 2] - rec["x"][-1, 2]).min() < 0.05  # no bounce above 0.05 m


# ------------------------------------------------------------------------------------------ friction
def push(plant, force_n, direction, ramp_s=0.5, hold_s=1.5):
    """A hand pushing at the CG: force ramped up over ramp_s, then held; returns positions and velocities."""
    xs, vs = [], []
    for i in range(int((ramp_s + hold_s) / DT)):
        f = force_n * min(1.0, i * DT / ramp_s)
        plant.set_push((direction[0] * f, direction[1] * f, 0.0))
        plant.step(DT)
        xs.append(plant.x[0:2].copy())
        vs.append(plant.x[3:5].copy())
    return np.array(xs), np.array(vs)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0)])
def test_lateral_push_below_static_friction_does_not_move_it(paper_vehicle, direction):
    # 0.8 of the static friction of the weight, forward, backward, sideways
    m, g = paper_vehicle.mass_kg, paper_vehicle.gravity_m_s2
    gear = paper_vehicle.gear
    f = 0.8 * gear.friction_static * m * g
    p = Plant(paper_vehicle)
    xs, vs = push(p, f, direction)
    # held by static friction: only the feet's compliance (f / (3 k) = 0.56 mm plus the lean), and no creep
    assert np.abs(xs[-1]).max() < 0.002
    assert np.ptp(xs[-125:], axis=0).max() < 1e-7 and np.abs(vs[-1]).max() < 1e-6
    assert p.landed and p.feet_in_contact == 3


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0)])
def test_lateral_push_above_static_friction_slides_it_under_coulombs_law(paper_vehicle, direction):
    m, g = paper_vehicle.mass_kg, paper_vehicle.gravity_m_s2
    gear = paper_vehicle.gear
    f = 1.05 * gear.friction_static * m * g
    p = Plant(paper_vehicle)
    xs, vs = push(p, f, direction)
    d = np.array(direction)
    # sliding on its feet: m dv/dt = f - mu_k m g along the push (measured over the last second)
    k0, k1 = len(vs) - int(1.0 / DT) - 1, len(vs) - 1
    a = float((vs[k1] - vs[k0]) @ d) / ((k1 - k0) * DT)
    assert a == pytest.approx((f - gear.friction_sliding * m * g) / m, rel=0.02)
    assert float(xs[-1] @ d) > 0.5
    assert p.feet_in_contact == 3 and not p.landed
    assert abs(p.snapshot().euler_rad[1]) < math.radians(5.0) and abs(p.snapshot().euler_rad[0]) < math.radians(5.0)


# ------------------------------------------------------------------------------------------ the IMU at rest
def test_at_rest_with_motors_idle_the_imu_reads_gravity_at_the_feets_attitude(paper_vehicle):
    # shorter rear leg (0.06 m instead of 0.10): the vehicle rests nose-up on the plane of its feet
    feet = ((0.08125, 0.140729, 0.10), (0.08125, -0.140729, 0.10), (-0.1625, 0.0, 0.06))
    v = with_gear(paper_vehicle, feet_frd_m=feet)
    p = Plant(v)
    idle = 0.1 * v.omega_max_rad_s
    p.set_commands([idle, idle, idle], 0.0)
    for _ in range(int(2.0 / DT)):
        p.step(DT)
    assert p.landed
    # the attitude the feet give: the body pitches until the plane through the feet is level
    f = np.array(feet)
    normal = np.cross(f[1] - f[0], f[2] - f[0])
    expected_pitch = math.atan2(abs(normal[0]), abs(normal[2]))  # the rear sits lower: nose up
    e = p.snapshot().euler_rad
    assert e[1] == pytest.approx(expected_pitch, abs=math.radians(0.3))
    assert abs(expected_pitch) > math.radians(5.0)
    r = p.rotation_frd_to_ned
    g_body = -r.T @ np.array([0.0, 0.0, v.gravity_m_s2])
    assert g_body[0] > 0.5  # a real x component, not -g on z
    suite = SensorSuite(seed=11)
    n = 2000
    acc, gyro = [], []
    for i in range(n):
        p.step(DT)
        s = suite.sample(4000 * (i + 1), p.x, p.rotation_frd_to_ned, p.sf, p.landed)
        acc.append(s.imu.accel_frd_m_s2)
        gyro.append(s.imu.gyro_frd_rad_s)
    acc, gyro = np.array(acc), np.array(gyro)
    c = suite.config
    tol = 4 * c.accel_noise_m_s2 / math.sqrt(n)
    assert acc.mean(axis=0) - suite.accel_bias == pytest.approx(g_body, abs=tol)
    assert acc.std(axis=0) == pytest.approx([c.accel_noise_m_s2] * 3, rel=0.1)  # with noise
    assert gyro.mean(axis=0) - suite.gyro_bias == pytest.approx([0.0] * 3, abs=4 * c.gyro_noise_rad_s / math.sqrt(n))
    assert gyro.std(axis=0) == pytest.approx([c.gyro_noise_rad_s] * 3, rel=0.1)


def test_four_feet_from_a_vehicle_file_stand_level(tmp_path):
    v = load_vehicle(DATA / "vehicle_large_tricopter.toml")
    assert v.gear.n_feet == 4 and not v.gear.derived
    rec = drop(v, height_m=0.05, seconds=1.0)
    p = rec["plant"]
    assert rec["landed"][-1] and rec["feet"][-1] == 4
    assert p.foot_normal_forces_n.sum() == pytest.approx(v.weight_n, rel=1e-6)
    assert np.abs(np.degrees(rec["euler"][-1][:2])).max() < 0.01


# ------------------------------------------------------------------------------------------ through the bridge
def test_bridge_csv_has_foot_forces_and_contact_state_and_px4_feels_the_touchdown(paper_vehicle, tmp_path):
    from harness.bridge_standin import Px4StandIn, running_bridge
    from sitl_bridge.bridge_config import SpawnState

    log = tmp_path / "gt.csv"
    spawn = SpawnState(pos_ned_m=(0.0, 0.0, -0.2))  # released 0.2 m up, rotors stopped
    with running_bridge(paper_vehicle, spawn=spawn, log_path=str(log)) as (bridge, h):
        px4 = Px4StandIn(h.port, controller=lambda t, s: [0.0] * 16).connect()
        try:
            rx = px4.run(until_sim_s=1.5)
        finally:
            px4.close()
        truth = bridge.truth()
        for _ in range(100):  # the CSV appears once the session is over
            if bridge.stats().log_files:
                break
            import time
            time.sleep(0.02)
    assert truth.landed and truth.feet_in_contact == 3
    assert truth.foot_normal_forces_n.sum() == pytest.approx(paper_vehicle.weight_n, rel=1e-6)
    lines = log.read_text().splitlines()
    head = lines[0].split(",")
    assert head[-6:] == ["foot1_normal_force_n", "foot2_normal_force_n", "foot3_normal_force_n", "feet_in_contact",
                         "armed", "landed"]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {name: i for i, name in enumerate(head)}
    fn = rows[:, [col["foot1_normal_force_n"], col["foot2_normal_force_n"], col["foot3_normal_force_n"]]]
    feet, landed = rows[:, col["feet_in_contact"]], rows[:, col["landed"]]
    k = int(np.argmax(feet > 0))
    assert k > 10 and (fn[:k] == 0).all() and (landed[:k] == 0).all()
    assert feet[-1] == 3 and landed[-1] == 1
    assert fn[-1].sum() == pytest.approx(paper_vehicle.weight_n, rel=1e-3)
    # falling 0.2 m: 1.98 m/s at contact; the feet's peak force is many times the weight
    assert fn.sum(axis=1).max() > 10 * paper_vehicle.weight_n
    # and PX4 is told: the HIL_SENSOR accelerometer spikes at touchdown (free fall reads ~0 before it)
    zacc = np.array([m.zacc for m in rx.sensors])
    assert zacc.min() < -10 * paper_vehicle.gravity_m_s2
    t = np.array([m.time_usec for m in rx.sensors]) * 1e-6
    falling = (t > 0.05) & (t < 0.15)
    assert np.abs(zacc[falling]).max() < 0.5
