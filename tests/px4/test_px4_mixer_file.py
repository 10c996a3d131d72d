"""PX4 legacy mixer files: every PX4 mixer in ../shared/data parses; the generated tricopter mixer passes the
parser and, evaluated, gives the motor outputs of the model's allocation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.paths import REPO
from tricopter_gcs.errors import InputError
from tricopter_gcs.model.allocation import hover_trim, mixer_inverse
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.px4.mixer_file import (
    HelicopterMixer,
    MultirotorMixer,
    NullMixer,
    SimpleMixer,
    evaluate,
    legacy_main_mix,
    legacy_scales,
    parse_mixer,
)


def test_every_shared_mixer_parses(shared_data):
    files = sorted((shared_data / "mixers").rglob("*.mix"))
    assert len(files) >= 20
    kinds = set()
    for f in files:
        mf = parse_mixer(f.read_text(), str(f))
        kinds |= {type(m) for m in mf.mixers}
        if f.name.startswith("tri_y"):
            assert isinstance(mf.mixers[0], MultirotorMixer) and mf.mixers[0].geometry == "3y"
            assert mf.n_outputs == 4
    assert kinds == {NullMixer, SimpleMixer, MultirotorMixer, HelicopterMixer}


def test_tricopter_yaw_servo_directions(shared_data):
    for ver in ("v1.7.3", "v1.11.3", "v1.12.3"):
        plus = parse_mixer((shared_data / "mixers/tricopter" / ver / "tri_y_yaw+.main.mix").read_text())
        minus = parse_mixer((shared_data / "mixers/tricopter" / ver / "tri_y_yaw-.main.mix").read_text())
        servo_p = plus.mixers[1]
        servo_m = minus.mixers[1]
        ctl = {0: [0.0, 0.0, 0.3, 0.5]}
        assert evaluate(type(plus)(plus.source, (servo_p,)), ctl)[0] == pytest.approx(0.3)
        assert evaluate(type(minus)(minus.source, (servo_m,)), ctl)[0] == pytest.approx(-0.3)
        assert plus.mixers[0].roll_scale == 1.0 and plus.mixers[0].idle == 0.0


@pytest.mark.parametrize(
    "text, match",
    [
        ("M: 2\nS: 0 0 10000 10000 0 -10000 10000\n", "line 1: 'M: 2' needs 2 S: lines"),
        ("M: 1\nO: 10000 10000 0 10000 -10000\nS: 0 0 1 1 0 -1 1\n", "line 2: lower limit"),
        ("M: 1\nS: 0 0 1.5 1 0 -1 1\n", "line 2: '1.5' is not an integer"),
        ("R: 3y 10000\n", "line 1: 'R:' needs"),
        ("Q: 1\n", "line 1: unexpected 'Q:'"),
        ("just a comment\n", "no mixer definitions"),
    ],
)
def test_malformed_mixers_name_the_line(text, match):
    with pytest.raises(InputError, match=match):
        parse_mixer(text, "bad.mix")


DEMANDS = [
    (0.0, 0.0, 0.0, 0.57),
    (0.2, 0.0, 0.0, 0.57),
    (-0.15, 0.0, 0.0, 0.5),
    (0.0, 0.25, 0.0, 0.6),
    (0.0, -0.3, 0.0, 0.6),
    (0.1, -0.1, 0.4, 0.55),
    (0.0, 0.0, -0.5, 0.4),
]


@pytest.mark.parametrize("vehicle_file", [None, "tests/data/vehicle_large_tricopter.toml"])
def test_generated_mixer_matches_model_allocation(vehicle_file):
    """Evaluated by the parser, the generated mixer's motor outputs equal the model's allocation
    (M^-1 of eq. 13) for roll/pitch/yaw/thrust demands, and the servo holds the model's hover tilt."""
    from tricopter_gcs.io import load_vehicle

    v = load_vehicle(vehicle_file and REPO / vehicle_file)  # the repository's tests/data, from any folder
    text = legacy_main_mix(v, "# test", servo_output=4)
    mf = parse_mixer(text, "gen.main.mix")
    assert mf.n_outputs == 4
    minv = mixer_inverse(v)
    w2 = v.omega_max_rad_s**2
    # the scales, computed here from the geometry and PX4's mixer semantics (not from legacy_scales): an
    # input of 1 is the torque or thrust of the rotors at full speed (omega_max) on their arms, i.e. roll 1 =
    # l1 kt wmax^2, pitch 1 = l2 kt wmax^2, thrust 1 = 3 kt wmax^2; the servo's output range -1..1 spans
    # tilt_min..tilt_max, so zero yaw sits at the model's hover tilt
    roll_nm, pitch_nm, thrust_n = v.l1_m * v.kt_n_per_rad2_s2 * w2, v.l2_m * v.kt_n_per_rad2_s2 * w2, \
        3.0 * v.kt_n_per_rad2_s2 * w2
    servo_offset = 2.0 * (hover_trim(v).alpha_rad - v.tilt_min_rad) / (v.tilt_max_rad - v.tilt_min_rad) - 1.0
    sc = legacy_scales(v)
    assert (sc.roll_nm, sc.pitch_nm, sc.thrust_n) == pytest.approx((roll_nm, pitch_nm, thrust_n), rel=1e-12)
    assert sc.servo_offset == pytest.approx(servo_offset, abs=1e-12)
    for r, p, y, t in DEMANDS:
        out = evaluate(mf, {0: [r, p, y, t]})
        u = np.array([-t * thrust_n, r * roll_nm, p * pitch_nm, 0.0])
        omega = minv @ u
        f_model = omega[:3] / w2  # the model's rotor-1/2 w^2 and rotor-3 vertical w^2 cos(alpha)
        np.testing.assert_allclose((out[:3] + 1.0) / 2.0, f_model, atol=2e-4)
        assert out[3] == pytest.approx(max(-1.0, min(1.0, servo_offset + y)), abs=1e-4)
    # zero yaw demand: the servo sits at the model's hover tilt, and the hover wrench balances
    out = evaluate(mf, {0: [0.0, 0.0, 0.0, 0.0]})
    lo, hi = v.tilt_min_rad, v.tilt_max_rad
    alpha = lo + (hi - lo) * (out[3] + 1) / 2
    ht = hover_trim(v)
    assert alpha == pytest.approx(ht.alpha_rad, abs=2e-4)
    # +yaw demand -> more alpha -> +yaw torque (model eq. 8)
    pa = v.to_array()
    om = ht.omega_rad_s
    tz0 = wrench(om[0], om[1], om[2], alpha, pa)[5]
    tz1 = wrench(om[0], om[1], om[2], alpha + (hi - lo) / 2 * 0.1, pa)[5]
    assert tz1 > tz0 + 1e-3
    assert math.isclose(tz0, 0.0, abs_tol=1e-4)
