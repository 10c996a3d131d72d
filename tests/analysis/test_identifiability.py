"""`tricopter-gcs report LOG --fit-vehicle OUT.toml` writes only what the flight identified, on logs the
reference vehicle writes:

- a perturbed plant (kt +6 %, Jxx -12 %, Jyy +10 %, Jzz +5 %, servo lag 35 ms against the paper's 20 ms)
  flown through the shipped plan ``plans/identify.toml``, the report run with the paper's (nominal) file:
  every parameter passes the identifiability test and is written, each within its stated 2 sigma of the
  plant's value and nearer to it than the nominal file's;
- a hover without steps on the nominal vehicle: kt is written; Jxx, Jyy, Jzz and the servo lag are withheld
  (the file keeps its values), each with the excitation it had, the limit, and the flight that would
  identify it, in the vehicle file's header, on stderr and in report.json;
- the paper's plan (plans/paper.toml: one 0.25 m x step, no y or yaw step), the flight of the issue whose
  fit wrote Jxx 15 % low and a servo lag of 0.01 s for 0.02 s: Jxx and the lag are withheld;
- the limits are the thresholds file's: lowered with --thresholds, the hover's Jxx is written.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from harness.paths import REPO
from harness.plan_flight import IDENTIFY_PLAN, fly_plan
from harness.report_flight import fly
from tricopter_gcs.analysis.identify import EXCITATION
from tricopter_gcs.analysis.report import load_thresholds
from tricopter_gcs.io import load_vehicle

pytestmark = pytest.mark.slow

FACTORS = {"thrust_coeff_n_per_rad2_s2": 1.06, "jxx_kg_m2": 0.88, "jyy_kg_m2": 1.10, "jzz_kg_m2": 1.05}
LAG_S = 0.035
#: report attribute -> vehicle attribute
ATTR = {"kt_n_per_rad2_s2": "kt_n_per_rad2_s2", "jxx_kg_m2": "jxx_kg_m2", "jyy_kg_m2": "jyy_kg_m2",
        "jzz_kg_m2": "jzz_kg_m2", "servo_lag_s": "servo_time_constant_s"}


def _plant(tmp: Path) -> Path:
    v = load_vehicle()
    text = Path(v.source).read_text()
    for k, f in FACTORS.items():
        text = re.sub(rf"(?m)^{k} = [0-9.e+-]+", lambda m, k=k, f=f: f"{k} = {float(m.group(0).split('=')[1]) * f:.6g}", text)
    text = re.sub(r"(?m)^time_constant_s = [0-9.e+-]+", f"time_constant_s = {LAG_S}", text)
    p = tmp / "plant.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def logs(tmp_path_factory, module_instance):
    tmp = tmp_path_factory.mktemp("identifiability")
    plant = _plant(tmp)
    return {"plant": plant, "identify": fly_plan(tmp / "ident", module_instance, plant, IDENTIFY_PLAN),
            "hover": fly(tmp / "hover", module_instance, steps=False, hold_s=12.0),
            "paper": fly_plan(tmp / "paper", module_instance, None, REPO / "tricopter_gcs" / "plans" / "paper.toml")}


def _report(log: Path, out: Path, *extra: str) -> tuple[subprocess.CompletedProcess, dict, Path]:
    vfile = out / "fitted.toml"
    r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "report", str(log), "--out", str(out),
                        "--fit-vehicle", str(vfile), "--json", *extra], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr
    return r, json.loads(r.stdout), vfile


def test_identification_flight_writes_every_parameter_near_the_truth(logs, tmp_path):
    r, rep, vfile = _report(logs["identify"], tmp_path)
    truth, nominal, written = load_vehicle(logs["plant"]), load_vehicle(), load_vehicle(vfile)
    assert rep["identifiable"]["withheld"] == [], rep["identifiable"]
    assert sorted(rep["identifiable"]["written"]) == sorted(EXCITATION)
    for name, attr in ATTR.items():
        val, sig = rep["fitted"][name]
        assert getattr(written, attr) == pytest.approx(val, rel=1e-3), name  # the file: 4-6 significant digits
        assert abs(val - getattr(truth, attr)) <= 2 * sig, (name, val, sig, getattr(truth, attr))
        assert abs(val - getattr(truth, attr)) < abs(getattr(nominal, attr) - getattr(truth, attr)), name
    assert "fitted kt_n_per_rad2_s2, jxx_kg_m2" in r.stderr


def test_hover_writes_kt_and_withholds_the_unexcited_axes(logs, tmp_path):
    r, rep, vfile = _report(logs["hover"], tmp_path)
    nominal, written = load_vehicle(), load_vehicle(vfile)
    limits = load_thresholds()["identifiability"]
    assert rep["identifiable"]["written"] == ["kt_n_per_rad2_s2"]
    assert written.kt_n_per_rad2_s2 == pytest.approx(rep["fitted"]["kt_n_per_rad2_s2"][0], rel=1e-4)
    assert written.kt_n_per_rad2_s2 == pytest.approx(nominal.kt_n_per_rad2_s2, rel=0.005)  # the plant is nominal
    withheld = {w["name"]: w for w in rep["identifiable"]["withheld"]}
    assert sorted(withheld) == ["jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_lag_s"]
    for name, (_, lim_key, unit, what, _, hint) in EXCITATION.items():
        if name not in withheld:
            continue
        assert getattr(written, ATTR[name]) == getattr(nominal, ATTR[name]), name  # the file's value kept
        w = withheld[name]
        assert f"{what} " in w["reason"] and f"< {limits[lim_key]:g} {unit} needed" in w["reason"], w
        assert w["hint"] == hint and "hover-test identify" in hint
        assert f"not written, the vehicle file's value kept: {name}: {w['reason']}" in r.stderr
        assert f"# not fitted, the file's value kept: {name}: {w['reason']}" in vfile.read_text()
    # the report's own table says the same
    ident = rep["sections"]["ident"]
    assert ident["numbers"]["fit_vehicle_withholds"] == sorted(withheld, key=list(EXCITATION).index)
    assert ident["numbers"]["excitation_jxx_kg_m2"] < limits["roll_excitation_rad_s2"]


def test_paper_plan_withholds_roll_inertia_and_servo_lag(logs, tmp_path):
    _, rep, vfile = _report(logs["paper"], tmp_path)
    nominal, written = load_vehicle(), load_vehicle(vfile)
    withheld = {w["name"]: w for w in rep["identifiable"]["withheld"]}
    assert "kt_n_per_rad2_s2" in rep["identifiable"]["written"]
    for name, what in (("jxx_kg_m2", "roll excitation"), ("servo_lag_s", "RMS commanded tilt rate")):
        assert name in withheld and withheld[name]["reason"].startswith(what), withheld.get(name)
        assert getattr(written, ATTR[name]) == getattr(nominal, ATTR[name])


def test_the_limits_come_from_the_thresholds_file(logs, tmp_path):
    t = tmp_path / "loose.toml"
    t.write_text("[identifiability]\nroll_excitation_rad_s2 = 0.01\nsigma_max_rel = 0.5\n")
    _, rep, vfile = _report(logs["hover"], tmp_path, "--thresholds", str(t))
    assert "jxx_kg_m2" in rep["identifiable"]["written"]
    assert load_vehicle(vfile).jxx_kg_m2 == pytest.approx(rep["fitted"]["jxx_kg_m2"][0], rel=1e-4)
