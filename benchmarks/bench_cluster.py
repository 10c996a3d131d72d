"""Benchmark: Monte Carlo on this machine's cores vs through a Dask cluster of worker processes (issue 12).

Prints runs per second in this process (numba prange on every core, what `simulate --monte-carlo N` does) and
through `--scheduler local:W` (W worker processes, one thread each), the overhead per run that Dask adds, the
cluster's start-up time, and Dask's own cost per task (no-op tasks through the same scheduler and workers).

Two measures of the overhead: wall time (what a user waits; on a machine shared with other work it carries that
load's noise), and CPU time (user + system seconds of every process involved: this one, which holds the client
and the local cluster's scheduler, plus each worker and its nanny), which another load on the machine does not
change. Local and cluster batches alternate (--repeat times) so that a load that comes and goes hits both alike;
medians are printed. Target: the overhead under 5 % at 10,000 runs.

Run: python benchmarks/bench_cluster.py [--runs 2000] [--chunk 50] [--workers 2] [--repeat 2]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import psutil  # a dependency of dask.distributed

from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.parallel import Executor
from tricopter_gcs.sim.monte_carlo import monte_carlo


def _same(a, b) -> bool:
    return (all(np.array_equal(a.settling_time_s[k], b.settling_time_s[k], equal_nan=True) for k in a.settling_time_s)
            and np.array_equal(a.max_abs_torque_nm, b.max_abs_torque_nm, equal_nan=True)
            and np.array_equal(a.status, b.status))


def _cpu_s(procs) -> float:
    t = 0.0
    for p in procs:
        c = p.cpu_times()
        t += c.user + c.system
    return t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--noop-tasks", type=int, default=400)
    ap.add_argument("--idle-s", type=float, default=10.0)
    a = ap.parse_args()
    v, g = load_vehicle(), load_gains("tuned")
    load = os.getloadavg()
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; load average at start {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    monte_carlo(v, g, 2, seed=0)  # compile / load the kernel here
    me = psutil.Process()
    t0 = time.perf_counter()
    with Executor(f"local:{a.workers}") as ex:
        t_start = time.perf_counter() - t0
        pids = ex.client.run(os.getpid)
        workers = [psutil.Process(pid) for pid in pids.values()]
        everyone = [me] + workers + [w.parent() for w in workers]  # this process, the workers, their nannies
        # each worker loads the compiled kernel once (numba's cache) before timing: one tiny chunk per worker
        monte_carlo(v, g, 2 * a.workers, seed=0, chunk=1, map_chunks=ex.map_chunks)
        # what the scheduler, workers and nannies burn with nothing to do (heartbeats, monitors): per second of wall
        c0, t0 = _cpu_s(everyone), time.perf_counter()
        time.sleep(a.idle_s)
        idle_cores = (_cpu_s(everyone) - c0) / (time.perf_counter() - t0)
        wall = {"local": [], "cluster": []}
        cpu = {"local": [], "cluster": []}
        for _ in range(a.repeat):
            c0, t0 = _cpu_s([me]), time.perf_counter()
            here = monte_carlo(v, g, a.runs, seed=0, chunk=a.chunk)
            wall["local"].append(time.perf_counter() - t0)
            cpu["local"].append(_cpu_s([me]) - c0)
            c0, t0 = _cpu_s(everyone), time.perf_counter()
            there = monte_carlo(v, g, a.runs, seed=0, chunk=a.chunk, map_chunks=ex.map_chunks)
            wall["cluster"].append(time.perf_counter() - t0)
            cpu["cluster"].append(_cpu_s(everyone) - c0)
            assert _same(here, there), "cluster results differ from local results"
        c0, t0 = _cpu_s(everyone), time.perf_counter()
        ex.map_chunks(abs, range(a.noop_tasks), 1)
        per_task_s = (time.perf_counter() - t0) / a.noop_tasks
        per_task_cpu_s = (_cpu_s(everyone) - c0) / a.noop_tasks
        info = ex.info()
    tl, tc = statistics.median(wall["local"]), statistics.median(wall["cluster"])
    cl, cc = statistics.median(cpu["local"]), statistics.median(cpu["cluster"])
    tasks = -(-a.runs // a.chunk)

    def runs(xs):
        return ", ".join(f"{x:.1f}" for x in xs)

    print(f"local (this process, numba on {os.cpu_count()} cores): {a.runs} runs in {tl:.1f} s = "
          f"{a.runs / tl:.1f} runs/s; CPU {cl / a.runs * 1e3:.1f} ms per run "
          f"(wall {runs(wall['local'])} s; CPU {runs(cpu['local'])} s)")
    print(f"cluster local:{a.workers} ({a.workers} worker processes x 1 thread, {tasks} tasks of {a.chunk} runs): "
          f"{a.runs} runs in {tc:.1f} s = {a.runs / tc:.1f} runs/s; CPU {cc / a.runs * 1e3:.1f} ms per run "
          f"(wall {runs(wall['cluster'])} s; CPU {runs(cpu['cluster'])} s); results identical run for run: yes; "
          f"tasks retried: {info['tasks_retried']}")
    print(f"overhead Dask adds, wall time: {(tc - tl) / a.runs * 1e3:+.2f} ms per run = {100 * (tc / tl - 1):+.1f} %; "
          f"CPU time: {(cc - cl) / a.runs * 1e3:+.2f} ms per run = {100 * (cc / cl - 1):+.1f} % "
          f"(medians of {a.repeat})")
    print(f"Dask's own cost per task (no-op tasks, same cluster): {per_task_s * 1e3:.2f} ms wall, "
          f"{per_task_cpu_s * 1e3:.2f} ms CPU = {per_task_cpu_s / a.chunk * 1e3:.3f} ms CPU per run at {a.chunk} runs "
          f"per task ({100 * per_task_cpu_s / a.chunk / (cl / a.runs):.2f} % of a run's CPU)")
    print(f"cluster start-up (once per command): {t_start:.1f} s; an idle cluster burns {100 * idle_cores:.1f} % of "
          f"one core (scheduler, workers, nannies)")
    n = 10_000
    over_wall = (tc - tl) / a.runs
    print(f"at {n:,} runs, extrapolated from {a.runs:,} (per-run overhead x {n:,}, plus the start-up once): wall "
          f"{100 * over_wall / (tl / a.runs):+.1f} % ({100 * (over_wall * n + t_start) / (tl / a.runs * n):+.1f} % with "
          f"start-up); CPU {100 * (cc / cl - 1):+.1f} %")
    # on an idle machine a run's wall time is its CPU time shared over the cores; Dask adds its idle burn over that
    # wall time, its per-task cost and the start-up
    cores = os.cpu_count() or 1
    wall_idle = n * (cl / a.runs) / cores
    extra = idle_cores * wall_idle / cores + per_task_cpu_s * (n / a.chunk) / cores + t_start
    print(f"projection for an idle {cores}-core machine, {n:,} runs: local {wall_idle:.0f} s (CPU per run measured "
          f"here), Dask adds {extra:.1f} s = {100 * extra / wall_idle:.1f} % (idle burn {idle_cores * wall_idle / cores:.1f}"
          f" s, tasks {per_task_cpu_s * (n / a.chunk) / cores:.1f} s, start-up {t_start:.1f} s)")


if __name__ == "__main__":
    main()
