"""The vehicle file: every Table 1 value, strict validation with one-line errors."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tricopter_gcs.errors import InputError
from tricopter_gcs.io import builtin_path, load_vehicle, read_toml
from tricopter_gcs.model.vehicle import TricopterParams

TABLE1 = {
    "arm_length_m": 1.625e-1, "fuselage_length_m": 9.221e-2, "fuselage_width_m": 4.968e-2,
    "fuselage_height_m": 8.493e-2, "motor_mass_kg": 4e-2, "fuselage_mass_kg": 5.83e-1, "motor_radius_m": 1.375e-2,
    "motor_height_m": 3.276e-2, "kt_n_per_rad2_s2": 1.591e-6, "kd_nm_per_rad2_s2": 2.354e-8, "jxx_kg_m2": 2.33e-3,
    "jyy_kg_m2": 2.71e-3, "jzz_kg_m2": 4.36e-3, "jxy_kg_m2": 1.12e-7, "jxz_kg_m2": -1.0e-5, "jyz_kg_m2": 1.44e-8,
}


def test_paper_vehicle_holds_every_table1_value(paper_vehicle):
    for key, val in TABLE1.items():
        assert getattr(paper_vehicle, key) == pytest.approx(val, rel=1e-12), key
    assert paper_vehicle.mass_kg == 0.739
    assert paper_vehicle.gravity_m_s2 == 9.8
    assert paper_vehicle.omega_max_rad_s == 1639.0
    # Table 1 lists l1 = 1.4073e-1 and l2 = 8.125e-2: both follow from l
    assert paper_vehicle.l1_m == pytest.approx(1.4073e-1, rel=1e-4)
    assert paper_vehicle.l2_m == pytest.approx(8.125e-2, rel=1e-12)
    # the paper's hover thrust 7.2422 N is m g with g = 9.8
    assert paper_vehicle.weight_n == pytest.approx(7.2422, abs=1e-9)


def _doc():
    return read_toml(builtin_path("vehicles", "paper"))


def _write(tmp_path, doc):
    lines = []
    for sec, tab in doc.items():
        lines.append(f"[{sec}]")
        for k, v in tab.items():
            lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    p = tmp_path / "v.toml"
    p.write_text("\n".join(lines).replace("nan", "nan").replace("inf", "inf") + "\n")
    return p


@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda d: d["body"].pop("mass_kg"), "missing key 'body.mass_kg'"),
        (lambda d: d["body"].__setitem__("mass_lb", 1.0), "unknown key 'body.mass_lb'"),
        (lambda d: d["rotor"].__setitem__("thrust_coeff_n_per_rad2_s2", -1.0), "'rotor.thrust_coeff_n_per_rad2_s2' must be > 0"),
        (lambda d: d["inertia"].__setitem__("jxx_kg_m2", float("nan")), "'inertia.jxx_kg_m2' must be finite"),
        (lambda d: d["body"].__setitem__("arm_length_m", 0.0), "'body.arm_length_m' must be > 0"),
        (lambda d: d["rotor"].__setitem__("omega_max_rad_s", "fast"), "'rotor.omega_max_rad_s' must be a number"),
        (lambda d: d.pop("inertia"), "missing table [inertia]"),
    ],
)
def test_bad_vehicle_files_name_file_and_key(tmp_path, mutate, expect):
    doc = _doc()
    mutate(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(InputError) as ei:
        load_vehicle(path)
    msg = str(ei.value)
    assert expect in msg and str(path) in msg and "\n" not in msg


def test_rewritten_paper_file_loads_equal(tmp_path, paper_vehicle):
    assert load_vehicle(_write(tmp_path, _doc())) == paper_vehicle


def test_cli_bad_vehicle_exits_2_with_one_line(tmp_path):
    doc = _doc()
    doc["body"]["mass_kg"] = -0.5
    path = _write(tmp_path, doc)
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "inertia", "--vehicle", str(path)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "body.mass_kg" in r.stderr and "Traceback" not in r.stderr


def test_from_mapping_rejects_unknown_section():
    doc = _doc()
    doc["gps"] = {"enabled": True}
    with pytest.raises(InputError, match="unknown key 'gps'"):
        TricopterParams.from_mapping(doc, "x.toml")
