"""The full tricopter analysis on logs the reference vehicle writes (`tricopter-gcs sitl up --speed max` with
the generated PX4 parameters, a hover test with offboard steps in x, y, z and yaw):

- the nominal vehicle: hover trim, residuals and identification agree with the vehicle file (exit code 0);
- a vehicle file whose mass is -8 % and thrust coefficient +8 % (the bridge flies it, the report is run
  with the nominal file): the identification recovers kt/m = 1.08 / 0.92 and, at the weighed mass, kt; the
  checks fail (exit code 1); --fit-vehicle writes a vehicle file with the fitted kt;
- the same analysis on the HTML page in headless Chromium (test_report_browser.py uses these logs).
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from harness.instances import instance
from harness.report_flight import fly
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.io import load_vehicle

MASS_F, KT_F = 0.92, 1.08


def _modified_vehicle(tmp: Path) -> Path:
    v = load_vehicle()
    text = Path(v.source).read_text()
    text = re.sub(r"(?m)^mass_kg = [0-9.e-]+", f"mass_kg = {v.mass_kg * MASS_F:.6g}", text)
    text = re.sub(r"(?m)^thrust_coeff_n_per_rad2_s2 = [0-9.e-]+", f"thrust_coeff_n_per_rad2_s2 = {v.kt_n_per_rad2_s2 * KT_F:.6g}", text)
    p = tmp / "heavy-weak.toml"
    p.write_text(text)
    w = load_vehicle(p)
    assert w.mass_kg == pytest.approx(v.mass_kg * MASS_F) and w.kt_n_per_rad2_s2 == pytest.approx(v.kt_n_per_rad2_s2 * KT_F)
    return p


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report_ref")
    with instance() as a:
        nominal = fly(tmp, a)
    modified_file = _modified_vehicle(tmp)
    with instance() as b:
        modified = fly(tmp, b, vehicle=modified_file)
    return {"tmp": tmp, "nominal": nominal, "modified": modified, "modified_file": modified_file}


@pytest.mark.slow
def test_nominal_flight_agrees_with_the_model(flights):
    rep = build_report(flights["nominal"], ReportOptions())
    assert rep["model"]["applies"] and rep["model"]["actuator_motors_meaning"].startswith("ESC command")
    s = rep["sections"]
    h = s["hover"]["numbers"]
    assert h["alpha_model_rad"] == pytest.approx(0.2709, abs=1e-3)  # the paper's vehicle: tilt 0.271 rad
    assert abs(h["alpha_error_rad"]) < 0.01
    assert abs(h["thrust_error_rel"]) < 0.02
    r = s["residuals"]["numbers"]
    assert r["sf_z_rms"] < 0.5 and r["sf_x_rms"] < 0.1 and r["sf_y_rms"] < 0.2
    f = rep["fitted"]
    v = load_vehicle()
    assert f["kt_over_m_scale"][0] == pytest.approx(1.0, abs=0.01)
    assert f["kt_over_m_scale"][1] < 0.01
    # The angular fits, six flights on 2026-12-22 (after the interval-mean commands in flight_data.prepare):
    # Jxx -0.9 to -2.3 %, Jyy +0.1 to -2.0 %, Jzz -0.5 to +4.0 %, servo effectiveness 0.962-1.005 (the yaw pair
    # is one number, eff = Jzz_file / Jzz_fit), lag 0.020-0.025 s (file 0.020). With the end sample held over
    # each interval, as before, the same six logs read eff 0.987-1.059, Jzz to -5.6 % and lag 0.035 s: the
    # lag bound below fails that code on all six. The flight-to-flight scatter (about 0.017 in eff) is
    # several times the fit's stated 1-sigma (0.002-0.006).
    for k in ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2"):
        assert f[k][0] == pytest.approx(getattr(v, k), rel=0.06), (k, f[k], getattr(v, k))
    assert f["servo_effectiveness"][0] == pytest.approx(1.0, abs=0.06)
    assert f["servo_lag_s"][0] == pytest.approx(v.servo_time_constant_s, abs=0.0101)  # the 5 ms grid: 0.010-0.030 s
    assert not s["servo"]["numbers"]["reversed"] and not s["servo"]["numbers"]["mis_trimmed"]
    assert s["steps"]["available"] and s["steps"]["numbers"]["steps"] >= 6
    assert rep["failed"] == []


@pytest.mark.slow
def test_identification_recovers_mass_and_thrust_coefficient(flights, tmp_path):
    v = load_vehicle()
    true_mass = v.mass_kg * MASS_F
    rep = build_report(flights["modified"], ReportOptions(mass_kg=true_mass))
    f = rep["fitted"]
    assert f["kt_over_m_scale"][0] == pytest.approx(KT_F / MASS_F, rel=0.01)
    assert f["kt_n_per_rad2_s2"][0] == pytest.approx(v.kt_n_per_rad2_s2 * KT_F, rel=0.01)
    # the nominal file no longer fits: the checks say so
    assert "identified kt/m against the vehicle file" in rep["failed"]
    # the CLI: exit code 1, and --fit-vehicle writes a vehicle file that loads with the fitted kt
    out = tmp_path / "fitted.toml"
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "report", str(flights["modified"]), "--out",
                        str(tmp_path), "--mass-kg", str(true_mass), "--fit-vehicle", str(out), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    assert json.loads(r.stdout)["failed"]
    w = load_vehicle(out)
    assert w.kt_n_per_rad2_s2 == pytest.approx(v.kt_n_per_rad2_s2 * KT_F, rel=0.01)
    assert w.mass_kg == pytest.approx(true_mass)
    # with the true vehicle file the same log passes
    rep2 = build_report(flights["modified"], ReportOptions(vehicle=str(flights["modified_file"])))
    assert rep2["fitted"]["kt_over_m_scale"][0] == pytest.approx(1.0, abs=0.01)
    assert rep2["failed"] == []


@pytest.mark.slow
def test_against_lists_the_differences(flights, tmp_path):
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "report", str(flights["nominal"]), "--against",
                        str(flights["modified"]), "--out", str(tmp_path), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr
    c = json.loads(r.stdout)["comparison"]
    names = {(row[0], row[1]) for row in c["differences"]}
    assert ("ident", "kt_over_m_scale") in names  # 1.0 against 1.17
