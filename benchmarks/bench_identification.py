"""Benchmark of the report's identification: does the stated 2-sigma interval cover the truth?

N plants perturbed at random (seeded): kt +-10 %, each of Jxx, Jyy, Jzz +-15 % (redrawn until the rigid-body
triangle inequality holds: Jxx + Jyy >= Jzz, Jyy + Jzz >= Jxx, Jzz + Jxx >= Jyy), tilt-servo lag 10-40 ms.
Each is flown on the reference vehicle (`sitl up --vehicle PLANT.toml --speed max`, the generated tuned
parameters) through the shipped plan ``tricopter_gcs/plans/identify.toml`` (its set-points, segment by
segment, sent as offboard position targets), and the report is run on the log with the *nominal* vehicle file
(the paper's): what a user does who has not measured the vehicle. Per (plant, parameter): whether the truth
is inside the stated 2-sigma interval, the signed error; per parameter: bias (mean signed error), spread
(standard deviation of the error), coverage. The identifiability verdict (what --fit-vehicle would write) is
counted too.

    python benchmarks/bench_identification.py [--plants 20] [--seed 26] [--keep DIR] [--logs DIR]

``--keep DIR`` keeps the logs and plant files there (DIR/plant-NN.ulg, DIR/plant-NN.toml, DIR/truth.json);
``--logs DIR`` re-analyses such a folder without flying (a changed estimator on the same flights). Flights run
one at a time (2 shared cores). Prints its figures."""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]  # this checkout's code, then the test harness

#: (report's fitted key, vehicle attribute of the truth)
PARAMS = (("kt_n_per_rad2_s2", "kt_n_per_rad2_s2"), ("jxx_kg_m2", "jxx_kg_m2"), ("jyy_kg_m2", "jyy_kg_m2"),
          ("jzz_kg_m2", "jzz_kg_m2"), ("servo_lag_s", "servo_time_constant_s"))


def draw_plants(n: int, seed: int) -> list[dict[str, float]]:
    """Scale factors and the servo lag of n plants."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        kt = rng.uniform(0.9, 1.1)
        fx, fy, fz = rng.uniform(0.85, 1.15, 3)
        out.append({"kt": kt, "jxx": fx, "jyy": fy, "jzz": fz, "servo_lag_s": rng.uniform(0.010, 0.040)})
    return out


def plant_file(factors: dict[str, float], path: Path) -> Path:
    """The paper's vehicle file with the plant's values (comments kept)."""
    from tricopter_gcs.io import load_vehicle

    v = load_vehicle()
    text = Path(v.source).read_text()
    new = {"thrust_coeff_n_per_rad2_s2": v.kt_n_per_rad2_s2 * factors["kt"], "jxx_kg_m2": v.jxx_kg_m2 * factors["jxx"],
           "jyy_kg_m2": v.jyy_kg_m2 * factors["jyy"], "jzz_kg_m2": v.jzz_kg_m2 * factors["jzz"],
           "time_constant_s": factors["servo_lag_s"]}
    for k, val in new.items():
        text, n = re.subn(rf"(?m)^{k} = [0-9.e+-]+", f"{k} = {val:.6g}", text)
        assert n == 1, k
    path.write_text(text)
    return path


def triangle_ok(v, f: dict[str, float]) -> bool:
    """The perturbed inertias (scale factors f on vehicle v) satisfy the rigid-body triangle inequality."""
    a, b, c = v.jxx_kg_m2 * f["jxx"], v.jyy_kg_m2 * f["jyy"], v.jzz_kg_m2 * f["jzz"]
    return a + b >= c and b + c >= a and c + a >= b


def fly_all(n: int, seed: int, keep: Path) -> None:
    from harness.instances import instance
    from tricopter_gcs.io import load_vehicle

    keep.mkdir(parents=True, exist_ok=True)
    truth: dict[str, dict] = {}
    nominal = load_vehicle()
    rng_plants = draw_plants(10 * n, seed)
    k = 0
    for f in rng_plants:
        if k == n:
            break
        name = f"plant-{k:02d}"
        if not triangle_ok(nominal, f):
            continue  # redrawn: the vehicle file's loader refuses an impossible rigid body
        pf = plant_file(f, keep / f"{name}.toml")
        v = load_vehicle(pf)
        t0 = time.monotonic()
        from harness.plan_flight import fly_plan

        with instance() as inst:
            for attempt in range(2):
                try:
                    log = fly_plan(Path(tempfile.mkdtemp(prefix="bench_ident_")), inst, pf)
                    break
                except RuntimeError as exc:
                    if attempt == 1:
                        raise
                    print(f"{name}: retry after {exc}", flush=True)
        shutil.copy(log, keep / f"{name}.ulg")
        truth[name] = {a: getattr(v, a) for _, a in PARAMS} | {"factors": f}
        (keep / "truth.json").write_text(json.dumps(truth, indent=1))
        print(f"{name}: flown in {time.monotonic() - t0:.0f} s wall (kt x{f['kt']:.3f}, Jxx x{f['jxx']:.3f}, "
              f"Jyy x{f['jyy']:.3f}, Jzz x{f['jzz']:.3f}, servo lag {f['servo_lag_s'] * 1e3:.1f} ms)", flush=True)
        k += 1


def analyse(folder: Path) -> dict:
    from tricopter_gcs.analysis.report import ReportOptions, build_report

    truth = json.loads((folder / "truth.json").read_text())
    rows = []
    for name, tr in sorted(truth.items()):
        rep = build_report(folder / f"{name}.ulg", ReportOptions())
        fitted = rep["fitted"]
        ident = rep["sections"]["ident"]["numbers"]
        for key, attr in PARAMS:
            if key not in fitted:
                rows.append({"plant": name, "param": key, "missing": True})
                continue
            val, sig = fitted[key]
            raw = ident.get(key + "_sigma_statistical", sig)
            true = tr[attr]
            rows.append({"plant": name, "param": key, "true": true, "fit": val, "sigma": sig, "sigma_stat": raw,
                         "err_rel": val / true - 1.0, "z": (val - true) / sig if sig > 0 else math.inf,
                         "z_stat": (val - true) / raw if raw > 0 else math.inf,
                         "written": key in (rep.get("identifiable") or {}).get("written", [])})
    return {"rows": rows, "plants": len(truth)}


def table(res: dict) -> None:
    rows = [r for r in res["rows"] if not r.get("missing")]
    missing = [r for r in res["rows"] if r.get("missing")]
    w = sys.stdout.write
    w(f"{res['plants']} plants, {len(rows)} (plant, parameter) pairs fitted, {len(missing)} not fitted\n")
    w("per plant: error (relative; the lag in ms), error / stated sigma, * = outside 2 sigma\n")
    for plant in sorted({r["plant"] for r in rows}):
        cells = []
        for r in (r for r in rows if r["plant"] == plant):
            e = f"{(r['fit'] - r['true']) * 1e3:+.2f} ms" if r["param"] == "servo_lag_s" else f"{r['err_rel'] * 100:+.2f} %"
            cells.append(f"{r['param'].split('_')[0]} {e} ({r['z']:+.1f}){'*' if abs(r['z']) > 2 else ''}")
        w(f"  {plant}: " + ", ".join(cells) + "\n")
    w("| parameter | pairs | bias (mean error) | spread (sd of error) | max abs error | median stated 1-sigma "
      "| coverage 2-sigma, statistical sigma | coverage 2-sigma, stated sigma | written by --fit-vehicle |\n")
    w("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n")
    tot_stat = tot = n_all = 0
    for key, _ in PARAMS:
        rr = [r for r in rows if r["param"] == key]
        if not rr:
            continue
        lag = key == "servo_lag_s"
        err = np.array([(r["fit"] - r["true"]) * 1e3 if lag else r["err_rel"] * 100 for r in rr])
        sig = np.array([r["sigma"] * 1e3 if lag else r["sigma"] / r["true"] * 100 for r in rr])
        unit = " ms" if lag else " %"
        c_stat = sum(abs(r["z_stat"]) <= 2 for r in rr)
        c = sum(abs(r["z"]) <= 2 for r in rr)
        tot_stat, tot, n_all = tot_stat + c_stat, tot + c, n_all + len(rr)
        w(f"| {key} | {len(rr)} | {err.mean():+.2f}{unit} | {err.std(ddof=1) if len(rr) > 1 else 0:.2f}{unit} "
          f"| {np.abs(err).max():.2f}{unit} | {np.median(sig):.2f}{unit} | {c_stat}/{len(rr)} | {c}/{len(rr)} "
          f"| {sum(r['written'] for r in rr)}/{len(rr)} |\n")
    w(f"all pairs: truth inside 2 sigma {tot_stat}/{n_all} ({100 * tot_stat / max(n_all, 1):.0f} %) with the "
      f"statistical sigma alone, {tot}/{n_all} ({100 * tot / max(n_all, 1):.0f} %) with the stated sigma (goal >= 95 %)\n")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--seed", type=int, default=26)
    ap.add_argument("--keep", help="keep logs, plant files and truth.json in this folder")
    ap.add_argument("--logs", help="analyse a folder written by --keep (no flights)")
    ap.add_argument("--json", help="also write every (plant, parameter) row to this file")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    if a.logs:
        folder = Path(a.logs)
    else:
        folder = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_ident_keep_"))
        t0 = time.monotonic()
        fly_all(a.plants, a.seed, folder)
        print(f"{a.plants} flights in {time.monotonic() - t0:.0f} s wall; logs in {folder}")
    t0 = time.monotonic()
    res = analyse(folder)
    print(f"analysis {time.monotonic() - t0:.1f} s")
    table(res)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
