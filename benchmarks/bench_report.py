"""Benchmark of `tricopter-gcs report`: a long log (default the longest real one, 19.6 min; --fly: a
10-minute hover test flown on the reference vehicle) and the biggest real log: the full report (HTML + Markdown + JSON) against the time pyulog alone
takes to parse the same file; the batch of every log in ../shared/data/ulog on the machine's cores.

    python benchmarks/bench_report.py [--log LONG.ulg] [--workers N]

Prints its figures; targets (issue 11): report <= 3x pyulog and < 10 s; batch < 30 s."""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
ULOG = REPO.parent / "shared" / "data" / "ulog"


def _best(fn, n: int = 3, budget_s: float = 2.0, n_max: int = 30) -> float:
    """Best (minimum) of at least ``n`` runs, more while under ``budget_s`` in all (up to ``n_max``): a 0.04 s
    parse timed 3 times on a busy machine is mostly the other jobs' noise (as timeit, the minimum)."""
    ts = []
    while len(ts) < n or (sum(ts) < budget_s and len(ts) < n_max):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def one(path: Path, out: Path) -> None:
    from pyulog import ULog

    from tricopter_gcs.analysis.report import ReportOptions, report_one

    t_parse = _best(lambda: ULog(str(path)))
    t_rep = _best(lambda: report_one(str(path), ReportOptions(out=str(out))))
    r = report_one(str(path), ReportOptions(out=str(out)), keep_report=True)
    dur = r.report["sections"]["facts"]["numbers"]["duration_s"]
    print(f"{path.name}: {dur / 60:.1f} min, {path.stat().st_size / 1e6:.1f} MB; pyulog parse {t_parse:.2f} s, "
          f"full report {t_rep:.2f} s = {t_rep / t_parse:.2f}x pyulog (target <= 3x and < 10 s)")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", help="a long log (default: the longest shared log by duration, "
                    "pyulog_sample_log_small.ulg, 19.6 min)")
    ap.add_argument("--fly", action="store_true", help="fly a 10-minute hover test on the reference vehicle instead")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_report_"))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (figures on a loaded machine are slower)")
    if a.log:
        long_log = Path(a.log)
    elif not a.fly and ULOG.is_dir():
        long_log = ULOG / "pyulog_sample_log_small.ulg"
    else:
        from harness.instances import take_instance
        from harness.report_flight import fly

        long_log = fly(tmp, take_instance(), repeat=18)  # 8 steps x 4 s x 18 + take-off: ~10 min of flight
    one(long_log, tmp / "long")
    if ULOG.is_dir():
        longest = max(ULOG.glob("*.ulg"), key=lambda p: p.stat().st_size)  # the biggest file
        one(longest, tmp / "real")
        from tricopter_gcs.analysis.report import ReportOptions, run_batch

        logs = sorted(str(p) for p in ULOG.glob("*.ulg"))
        t0 = time.perf_counter()
        res = run_batch(logs, ReportOptions(out=str(tmp / "batch")), workers=a.workers)
        t = time.perf_counter() - t0
        print(f"batch of {len(logs)} shared logs on {a.workers or os.cpu_count()} processes: {t:.1f} s "
              f"(target < 30 s); exit codes {sorted(set(r.exit_code for r in res))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
