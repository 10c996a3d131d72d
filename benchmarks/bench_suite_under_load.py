"""The whole test suite with CPU-bound jobs beside it (issue 23: one run beside two jobs passes; issues 9 and
15: five runs), as the loaded runs in the README were made by hand until now.

Each run clones this repository at one commit into a fresh folder (``--work``/suite-runK, by default beside this
checkout so that the clone's ``../shared`` holds real PX4 and the shared logs, as here), makes its own virtual environment
(``pip install -e '.[dev]'``, as the README's second command) and runs ``python -m pytest -q`` there, one run
after another, with ``--hogs`` processes of ``while True: pass`` running all the time; the suite runs on the
pytest-xdist workers of pyproject's addopts (``-n``, ``--dist loadgroup``), as the README's command does.
With ``--ci`` the last run is ``.ci/run`` instead (both README commands in one fresh environment).
``/proc/loadavg`` is sampled every 30 s. Prints one line per run (workers, pytest's result and time, the
wall time with the install, the highest load) and a summary table; exit code 0 when every run passed.

    python benchmarks/bench_suite_under_load.py                 # one run beside two CPU-bound jobs
    python benchmarks/bench_suite_under_load.py --runs 5 --hogs 2 --ci
    python benchmarks/bench_suite_under_load.py --runs 5 --hogs 4 --ci --record benchmarks/records/suite-under-load.jsonl

``--lanes N`` runs the pytest runs N at a time, each in its own network and mount namespace (``unshare``:
its own loopback, so that two suites' fixed ports and SITL instances do not meet, and its own ``/tmp``,
where PX4 SITL keeps its lock and socket files by instance), so that each has the CPU-bound jobs AND the other
lanes' suites beside it: more load than ``--hogs`` alone, never less. The environment is made outside the
namespace (pip needs the registry); ``--ci``'s ``.ci/run`` installs for itself, so it runs last and alone.
Needs root (or user namespaces); each lane's ``/tmp`` is kept in ``--work``/suite-runK.tmp.

``--record FILE`` appends one JSON object per run (commit, result line, wall time, maximum load) as it ends,
so the figures of a series survive a session that stops half-way (keep FILE in the checkout, e.g.
``benchmarks/records/suite-under-load.jsonl``, which holds the series behind the README's figures). ``--python PY`` runs pytest with an
existing interpreter instead of a fresh environment (a quick check of this script, not a loaded run as
the issues mean it); ``--pytest-args`` replaces ``-q`` (e.g. a single test file for that check).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SUMMARY = re.compile(r"^=*\s*(\d+ (passed|failed|error).*?) in ([0-9.]+)s", re.M)


class LoadSampler(threading.Thread):
    """The 1-minute load average every ``period_s`` seconds while it runs."""

    def __init__(self, period_s: float = 30.0) -> None:
        super().__init__(daemon=True)
        self.period_s = period_s
        self.samples: list[float] = []
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            self.samples.append(float(Path("/proc/loadavg").read_text().split()[0]))
            self._halt.wait(self.period_s)

    def stop(self) -> float:
        self._halt.set()
        self.join(timeout=5)
        return max(self.samples, default=float("nan"))


def summary_line(output: str) -> str:
    """pytest's last summary line ('530 passed, 1 warning'), or the output's last line when there is none."""
    found = SUMMARY.findall(output)
    if found:
        return found[-1][0]
    lines = [l for l in output.strip().splitlines() if l.strip()]
    return lines[-1][:200] if lines else "(no output)"


def pytest_seconds(output: str) -> float | None:
    """The time pytest itself reports in its last summary line (the install not included)."""
    found = SUMMARY.findall(output)
    return float(found[-1][2]) if found else None


def workers(clone: Path) -> str:
    """The ``-n`` / ``--dist`` of the clone's pyproject addopts (what the README's command runs with)."""
    import tomllib

    opts = shlex.split(tomllib.loads((clone / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
                       .get("addopts", ""))
    picked = [f"{o} {opts[i + 1]}" for i, o in enumerate(opts[:-1]) if o in ("-n", "--numprocesses", "--dist")]
    return ", ".join(picked) or "no -n (one process)"


def isolated(cmd: str, tmp: Path) -> list[str]:
    """``cmd`` in new network and mount namespaces: loopback up, ``tmp`` bound over /tmp."""
    inner = (f"ip link set lo up && mount --bind {shlex.quote(str(tmp))} /tmp && exec bash -c {shlex.quote(cmd)}")
    return ["unshare", "--net", "--mount", "--propagation", "private", "bash", "-c", inner]


def one_run(k: int, commit: str, work: Path, ci: bool, python: str | None, pytest_args: list[str],
            log_dir: Path, isolate: bool = False) -> dict:
    d = work / f"suite-run{k}"
    subprocess.run(["rm", "-rf", str(d), f"{d}.tmp"], check=True)
    subprocess.run(["git", "clone", "-q", str(REPO), str(d)], check=True)
    subprocess.run(["git", "-C", str(d), "checkout", "-q", commit], check=True)
    setup = ""
    if ci:
        cmd = "CI=true .ci/run"
    elif python:
        cmd = shlex.join([python, "-m", "pytest", *pytest_args])
    else:
        setup = ("python3 -m venv .venv && . .venv/bin/activate && python -m pip install -q --upgrade pip && "
                 "pip install -q -e '.[dev]'")
        cmd = ". .venv/bin/activate && " + shlex.join(["python", "-m", "pytest", *pytest_args])
    log = log_dir / f"run{k}.log"
    sampler = LoadSampler()
    sampler.start()
    t0 = time.monotonic()
    with open(log, "w") as f:
        rc = subprocess.run(["bash", "-c", setup], cwd=d, stdout=f, stderr=subprocess.STDOUT).returncode if setup else 0
        if rc == 0:
            if isolate:
                tmp = Path(f"{d}.tmp")
                tmp.mkdir()
                argv = isolated(cmd, tmp)
            else:
                argv = ["bash", "-c", cmd]
            rc = subprocess.run(argv, cwd=d, stdout=f, stderr=subprocess.STDOUT).returncode
    wall = time.monotonic() - t0
    max_load = sampler.stop()
    out = log.read_text(errors="replace")
    return {"run": k, "commit": commit, "kind": ".ci/run" if ci else "pytest", "rc": rc,
            "result": summary_line(out), "pytest_s": pytest_seconds(out), "workers": workers(d),
            "wall_s": round(wall, 1),
            "max_load_1min": max_load, "log": str(log), "isolated": isolate,
            "end_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1, help="runs one after another (default 1)")
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound jobs beside the suite (default 2)")
    ap.add_argument("--commit", default="HEAD", help="commit to test (default HEAD of this checkout)")
    ap.add_argument("--ci", action="store_true", help="make the last run .ci/run")
    ap.add_argument("--work", type=Path, default=REPO.parent,
                    help="folder for the clones (suite-runK) and logs (suite-logs); default this checkout's parent, "
                         "so that each clone's ../shared is this checkout's ../shared")
    ap.add_argument("--lanes", type=int, default=1,
                    help="pytest runs at a time, each in its own network and mount namespace (default 1)")
    ap.add_argument("--record", type=Path, help="append one JSON line per run to this file")
    ap.add_argument("--python", help="run pytest with this interpreter instead of a fresh environment")
    ap.add_argument("--pytest-args", default="-q", help="pytest's arguments (default -q)")
    a = ap.parse_args(argv)
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", a.commit], check=True,
                            capture_output=True, text=True).stdout.strip()
    if (REPO.parent / "shared").is_dir() and not (a.work / "shared").is_dir():
        # the tests find real PX4 and the shared logs at ../shared; a clone without it skips them quietly
        print(f"--work {a.work}: no {a.work / 'shared'} beside the clones, so the real-PX4 and shared-data tests "
              f"would skip (this checkout has {REPO.parent / 'shared'})", file=sys.stderr)
        return 2
    a.work.mkdir(parents=True, exist_ok=True)
    log_dir = a.work / "suite-logs"
    log_dir.mkdir(exist_ok=True)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.hogs)]
    print(f"{a.runs} runs of {commit} beside {a.hogs} CPU-bound jobs, {os.cpu_count()} CPUs; logs in {log_dir}",
          flush=True)
    results: list[dict] = []
    lock = threading.Lock()

    def run(k: int, ci: bool, isolate: bool) -> None:
        r = one_run(k, commit, a.work, ci, a.python, shlex.split(a.pytest_args), log_dir, isolate)
        with lock:
            results.append(r)
            print(f"run {k} ({r['kind']}{', own namespaces' if isolate else ''}, {r['workers']}): rc {r['rc']}, "
                  f"{r['result']}, pytest {r['pytest_s'] or float('nan'):.0f} s, {r['wall_s']:.0f} s in all, "
                  f"max load {r['max_load_1min']:.2f}", flush=True)
            if a.record:
                with open(a.record, "a") as f:
                    f.write(json.dumps({**r, "hogs": a.hogs, "lanes": a.lanes}) + "\n")

    try:
        plain = list(range(1, a.runs + (0 if a.ci else 1)))
        if a.lanes <= 1:
            for k in plain:
                run(k, False, False)
        else:
            for i in range(0, len(plain), a.lanes):
                lanes = [threading.Thread(target=run, args=(k, False, True)) for k in plain[i:i + a.lanes]]
                for t in lanes:
                    t.start()
                for t in lanes:
                    t.join()
        if a.ci:
            run(a.runs, True, False)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    print("\n| run | commit | kind | workers | result | pytest | wall (install included) | max load (1 min) |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in sorted(results, key=lambda r: r["run"]):
        print(f"| {r['run']} | {r['commit']} | {r['kind']} | {r['workers']} | {r['result']} | "
              f"{r['pytest_s'] or float('nan'):.0f} s | {r['wall_s']:.0f} s | {r['max_load_1min']:.2f} |")
    ok = all(r["rc"] == 0 for r in results)
    print(f"\n{sum(r['rc'] == 0 for r in results)} of {len(results)} runs passed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
