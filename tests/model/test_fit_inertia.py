"""fit-thrust (Section 3.2) and the inertia estimate (Section 3.1)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tricopter_gcs.cli.main import main
from tricopter_gcs.errors import InputError
from tricopter_gcs.model.inertia import estimate_inertia
from tricopter_gcs.model.thrust_fit import fit_thrust, parse_thrust_csv


def _synthetic(kt=1.591e-6, kd=2.354e-8, n=40, seed=7, rpm=False):
    rng = np.random.default_rng(seed)
    w = np.linspace(200, 1639, n)
    thrust = kt * w**2 * (1 + 0.01 * rng.standard_normal(n))
    torque = kd * w**2 * (1 + 0.01 * rng.standard_normal(n))
    col = "speed_rpm" if rpm else "speed_rad_s"
    sp = w * 60 / (2 * np.pi) if rpm else w
    return f"{col},thrust_n,torque_nm\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(sp, thrust, torque))


@pytest.mark.parametrize("rpm", [False, True])
def test_fit_recovers_constants_within_1_percent(rpm):
    fit = fit_thrust(parse_thrust_csv(_synthetic(rpm=rpm)))
    assert fit.kt_n_per_rad2_s2 == pytest.approx(1.591e-6, rel=0.01)
    assert fit.kd_nm_per_rad2_s2 == pytest.approx(2.354e-8, rel=0.01)
    assert fit.r2_thrust > 0.99 and fit.r2_torque > 0.99
    # negative control: data of a propeller with kt 2 % higher fails the same 1 % check
    off = fit_thrust(parse_thrust_csv(_synthetic(kt=1.591e-6 * 1.02, rpm=rpm)))
    assert off.kt_n_per_rad2_s2 != pytest.approx(1.591e-6, rel=0.01)


@pytest.mark.parametrize(
    "text, expect",
    [
        ("rpm,thrust_n,torque_nm\n1,2,3\n", "missing column 'speed_rad_s' or 'speed_rpm'"),
        ("speed_rad_s,thrust_n\n1,2\n", "missing column 'torque_nm'"),
        ("speed_rad_s,thrust_n,torque_nm\n100,1,0.1\n200,abc,0.2\n300,3,0.3\n", "line 3: column 'thrust_n': not a number"),
        ("speed_rad_s,thrust_n,torque_nm\n100,1,0.1\n200,nan,0.2\n300,3,0.3\n", "line 3: column 'thrust_n': not finite"),
        ("speed_rad_s,thrust_n,torque_nm\n-100,1,0.1\n200,2,0.2\n300,3,0.3\n", "line 2: column 'speed_rad_s': negative speed"),
        ("speed_rad_s,thrust_n,torque_nm\n100,1,0.1\n200,2,0.2\n", "2 data rows; at least 3"),
    ],
)
def test_bad_csv_is_rejected_with_line_and_column(text, expect):
    with pytest.raises(InputError, match=expect.replace("(", r"\(").replace(")", r"\)")):
        parse_thrust_csv(text, "stand.csv")


def test_cli_fit_thrust_json_and_plot(tmp_path, capsys):
    p = tmp_path / "stand.csv"
    p.write_text(_synthetic())
    png = tmp_path / "fig4.png"
    assert main(["fit-thrust", str(p), "--json", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["kt"] == pytest.approx(1.591e-6, rel=0.01) and d["kd"] == pytest.approx(2.354e-8, rel=0.01)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_fit_thrust_bad_file_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("speed_rad_s,thrust_n,torque_nm\n1,2\n")
    assert main(["fit-thrust", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv: line 2" in err and err.count("\n") == 1


def test_inertia_estimate_by_hand(paper_vehicle):
    v = paper_vehicle
    e = estimate_inertia(v)
    m0, a, b, c = v.fuselage_mass_kg, v.fuselage_length_m, v.fuselage_width_m, v.fuselage_height_m
    m1, r, h, l = v.motor_mass_kg, v.motor_radius_m, v.motor_height_m, v.arm_length_m
    jzz = m0 * (a * a + b * b) / 12 + 3 * 0.5 * m1 * r * r + 3 * m1 * l * l  # every hub is at distance l
    assert e.jzz_kg_m2 == pytest.approx(jzz, rel=1e-12)
    jxx = m0 * (b * b + c * c) / 12 + 3 * m1 * (3 * r * r + h * h) / 12 + 2 * m1 * v.l1_m**2
    assert e.jxx_kg_m2 == pytest.approx(jxx, rel=1e-12)
    # the simple geometry underestimates the CAD values by 11-15 %
    for row in e.comparison(v):
        assert -0.16 < row["relative_difference"] < -0.10


def test_cli_inertia_json(capsys):
    assert main(["inertia", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [r["axis"] for r in d["rows"]] == ["xx", "yy", "zz"]
    assert d["modelled_mass_kg"] == pytest.approx(0.703)
