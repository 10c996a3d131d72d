"""Robustness run: bad input to every command line reader, each case a subprocess of `tricopter-gcs`.

    python benchmarks/robustness.py [--workers 2] [--repo PATH] [--no-generated] [--record FILE]

Cases:
* the table of tests/harness/robustness_cases.py (issue #27 points 6-11 and more), each run twice: as given and
  with --json;
* generated: every key of the built-in options, vehicle, gains, plan and thresholds documents made wrong once
  (the kinds of harness.malformed in turn: a string where a number is wanted, true/false, a list, a table, a
  5,000-digit integer, an array nested 3,000 deep, NaN, inf, a non-integral float for whole-number keys, a
  number where text is wanted) plus an unknown key in every table; through `generate --options`, `inertia
  --vehicle`, `simulate --gains`, `hover-test PLAN` and `report --thresholds`.

A case fails on: a traceback, an exit code other than the expected one (2 for bad input), not exactly one stderr
line, an error line that does not name the file/key/line, a file written or changed, with --json stdout that is
not the JSON error object, a check that comes after the work (more seconds than the case allows). Folder
permission cases are skipped as root (root ignores them), with the reason.

``--repo PATH`` runs another tree's command line (e.g. /work/main before the fixes) against the same cases.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from harness.malformed import DEEP_ARRAY, HUGE_INT, Raw, leaf_paths, table_paths, to_toml  # noqa: E402
from harness.malformed import _get, _set  # noqa: E402
from harness.robustness_cases import CASES, Case, Outcome, is_root, run_case  # noqa: E402

CATEGORIES = [("traceback", "traceback"), ("exit", "wrong exit code"), ("stderr lines", "not one line"),
              ("does not name", "unnamed"), ("error line of", "too long"), ("wrote", "file written"),
              ("JSON", "not JSON"), ("took", "after the work"), ("no exit", "hung")]


def _builtin(kind: str, name: str) -> dict:
    return tomllib.loads(resources.files("tricopter_gcs").joinpath(kind, f"{name}.toml").read_text("utf-8"))


def _wrong_values(v, whole: bool) -> list:
    """The wrong values tried for a key holding ``v`` (one per kind)."""
    if isinstance(v, bool):
        return ["yes", 1, 0.5, [True]]
    if isinstance(v, (int, float)):
        out = ["1.0", True, [1, 2], {"a": 1}, Raw(HUGE_INT), Raw(DEEP_ARRAY), math.nan, math.inf, "y" * 200_000]
        return out + ([v + 0.5] if whole else [])
    if isinstance(v, str):
        return [7, 1.5, False, ["a"], {"a": 1}, Raw(DEEP_ARRAY)]
    return [5, "x", ["a", "b", "c"], Raw(DEEP_ARRAY)]


def generated_cases() -> list[Case]:
    thresholds = tomllib.loads(resources.files("tricopter_gcs.analysis").joinpath("thresholds.toml")
                               .read_text("utf-8"))
    plan = _builtin("plans", "acceptance")
    plan["plan"] = {k: v for k, v in plan["plan"].items() if k != "params_file"}
    options = {"px4_output": {"airframe_id": 14101, "motor_outputs": [1, 2, 3], "servo_output": 5,
                              "motor_pwm_min_us": 1000, "motor_pwm_max_us": 2000, "servo_timer_group": 2,
                              "servo_rate_hz": 50, "trim_margin": 1.5, "indoor_flow": True}}
    readers = [
        ("options", options, ("generate", "--no-sim", "--out", "{d}/gen", "--options", "in.toml"),
         {k for k, v in options["px4_output"].items() if type(v) is int}),
        ("vehicle", _builtin("vehicles", "paper"), ("inertia", "--vehicle", "in.toml"), set()),
        ("gains", _builtin("gains", "paper"), ("simulate", "--gains", "in.toml", "--no-figures", "--out", "{d}/s"),
         set()),
        ("plan", plan, ("hover-test", "in.toml", "--link-url", "none", "--out", "{d}/h"), {"min_flow_quality"}),
        ("thresholds", thresholds, ("report", "{ulog}", "--thresholds", "in.toml", "--out", "{d}/r"), set()),
    ]
    cases = []
    for reader, doc, argv, whole in readers:
        n = 0
        for path in leaf_paths(doc):
            if not path:
                continue
            values = _wrong_values(_get(doc, path), str(path[-1]) in whole)
            for j in (n % len(values), (n + 3) % len(values)):  # two kinds per key, rotating
                bad = values[j]
                key = path[-1] if not isinstance(path[-1], int) else f"[{path[-1] + 1}]"
                cases.append(Case(f"{reader}: {'.'.join(map(str, path))} = {str(bad)[:24]}", argv,
                                  {"in.toml": to_toml(_set(doc, path, bad))},
                                  names="in.toml" if isinstance(bad, Raw) else str(key), source=f"generated {reader}"))
            n += 1
        for tpath in table_paths(doc):
            tbl = _get(doc, tpath)
            cases.append(Case(f"{reader}: unknown key in [{'.'.join(map(str, tpath))}]", argv,
                              {"in.toml": to_toml(_set(doc, tpath, {**tbl, "zz_unknown": 1}))},
                              names="zz_unknown", source=f"generated {reader}"))
    return cases


def _category(failure: str) -> str:
    for key, name in CATEGORIES:
        if failure.startswith(key) or key in failure.split(",")[0]:
            return name
    return "other"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repo", type=Path, default=None, help="run this tree's command line (default: this one)")
    ap.add_argument("--no-generated", action="store_true")
    ap.add_argument("--record", type=Path, help="append the counts as one JSON line to this file")
    ap.add_argument("-v", "--verbose", action="store_true", help="print every failing case")
    args = ap.parse_args()

    jobs: list[tuple[Case, bool]] = [(c, j) for c in CASES for j in (False, True)]
    if not args.no_generated:
        jobs += [(c, False) for c in generated_cases()]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(args.workers) as ex:
        outcomes: list[Outcome] = list(ex.map(lambda cj: run_case(cj[0], cj[1], repo=args.repo), jobs))
    wall = time.perf_counter() - t0

    groups: dict[str, dict] = {}
    for (case, _), o in zip(jobs, outcomes):
        g = groups.setdefault(case.source if case.source.startswith("generated") else
                              ("issue #27 list" if case.source.startswith("#27") else "added"),
                              {"tried": 0, "failed": 0, "skipped": 0, "by": {}})
        if o.skipped:
            g["skipped"] += 1
            continue
        g["tried"] += 1
        if o.failures:
            g["failed"] += 1
            for f in o.failures:
                c = _category(f)
                g["by"][c] = g["by"].get(c, 0) + 1
            if args.verbose:
                print(f"FAIL [{o.variant}] {o.case}: {'; '.join(o.failures)} | {o.stderr[:160]}")
    tried = sum(g["tried"] for g in groups.values())
    failed = sum(g["failed"] for g in groups.values())
    skipped = sum(g["skipped"] for g in groups.values())
    w = sys.stdout.write
    w(f"{'group':<22} {'tried':>6} {'failed':>7} {'skipped':>8}  failures by kind\n")
    for name, g in groups.items():
        by = ", ".join(f"{k} {v}" for k, v in sorted(g["by"].items())) or "-"
        w(f"{name:<22} {g['tried']:>6} {g['failed']:>7} {g['skipped']:>8}  {by}\n")
    w(f"{'total':<22} {tried:>6} {failed:>7} {skipped:>8}\n")
    slowest = max((o for o in outcomes if not o.skipped), key=lambda o: o.seconds)
    w(f"{len(jobs)} runs in {wall:.0f} s with {args.workers} workers; slowest case {slowest.seconds:.1f} s "
      f"({slowest.case}); running as {'root' if is_root() else 'uid ' + str(os.getuid())}\n")
    machine = {"host": platform.node(), "cpus": os.cpu_count(), "load_1min": round(os.getloadavg()[0], 2),
               "python": platform.python_version(), "root": is_root()}
    w(f"machine: {json.dumps(machine)}\n")
    if args.record:
        rec = {"when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "repo": str(args.repo or ROOT),
               "tried": tried, "failed": failed, "skipped": skipped, "wall_s": round(wall, 1), "groups": groups,
               "machine": machine}
        with open(args.record, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
