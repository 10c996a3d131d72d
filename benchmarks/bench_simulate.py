"""Benchmark: one paper scenario (40 s, 1 kHz RK4 physics, 250 Hz controller) and a 1,000-run Monte Carlo.

Targets (issue 2): the scenario >= 200x real time; 1,000 Monte-Carlo runs < 60 s. Compilation is done before
timing (numba caches compiled kernels in __pycache__; the first run of a fresh install compiles for a few s).
Run: python benchmarks/bench_simulate.py [--runs 1000]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.sim.monte_carlo import monte_carlo
from tricopter_gcs.sim.scenario import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    v = load_vehicle()
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    for name in ("paper", "tuned"):
        g = load_gains(name)
        simulate(v, g)  # warm-up / compile
        rtf = [simulate(v, g).real_time_factor for _ in range(a.repeat)]
        print(f"scenario ({name} gains): 40 s simulated, median {statistics.median(rtf):.0f}x real time "
              f"(min {min(rtf):.0f}x, {a.repeat} runs; target >= 200x)")
    g = load_gains("tuned")
    monte_carlo(v, g, 2, seed=0)  # compile the parallel kernel
    t0 = time.perf_counter()
    res = monte_carlo(v, g, a.runs, seed=0)
    wall = time.perf_counter() - t0
    s = res.summary()["settling_time_s"]["x"]
    print(f"monte carlo: {a.runs} runs in {wall:.1f} s ({a.runs / wall:.0f} runs/s; target < 60 s); "
          f"x settling p05/p50/p95 = {s['p05']:.2f}/{s['p50']:.2f}/{s['p95']:.2f} s")


if __name__ == "__main__":
    main()
