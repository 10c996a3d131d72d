"""Benchmark of `tricopter-gcs hover-test paper` against `sitl up --speed max` (the reference vehicle with
the generated configuration), as a user runs it.

    python benchmarks/bench_hover.py [--instance N] [--runs 3]

Prints, per run: the flight's simulated duration (arming to disarm, autopilot time), the wall time the
hover test spent flying it, the loop's own hovering speed measured beforehand without the hover test
(as benchmarks/bench_loop.py measures it), the ratio wall / (simulated / loop speed) (target <= 1.5: the
tool must not be the bottleneck), and the whole run's wall time from start to exit including the gates,
the parameter pull, the log download over MAVLink and the plots (target < 15 s).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO / "tests"))  # harness.instances: free loop instances
from harness.instances import take_instance  # noqa: E402
PARAMS = REPO / "px4_params" / "abara-single-tilt-tricopter-tuned.params"
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _up(instance: int, rootfs: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--speed", "max", "--instance",
                             str(instance), "--rootfs", rootfs, "--px4-params", str(PARAMS)], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)


def loop_speed(instance: int, hover_s: float) -> float:
    """The loop's hovering speed (simulated s per wall s) with a minimal MAVLink client."""
    from bench_loop import command, run_for
    from tricopter_gcs.link.connection import open_link

    proc = _up(instance, tempfile.mkdtemp(prefix="bench_hover_loop_"))
    try:
        with open_link(f"udpin:127.0.0.1:{14550 + instance}", heartbeat_timeout_s=60.0) as link:
            run_for(link, 4.0)
            assert command(link, 400, 1) == 0, "arming refused"
            assert command(link, 22, 0, 0, 0, math.nan, 0, 0, 0.45) == 0, "take-off refused"
            run_for(link, 3.0)
            s, w = run_for(link, hover_s)
    finally:
        _stop(proc)
    return s / w


def hover_run(instance: int) -> dict:
    from tricopter_gcs.link.connection import open_link

    tmp = tempfile.mkdtemp(prefix="bench_hover_")
    proc = _up(instance, str(Path(tmp) / "rootfs"))
    try:
        # listen where the vehicle sends (14550+N), as hover-test does: a udpout client would become the
        # vehicle's GCS partner (PX4 keeps its first one; the reference vehicle does as PX4) and hover-test's
        # own udpin link would then hear nothing ("no heartbeat within 10 s", measured)
        with open_link(f"udpin:127.0.0.1:{14550 + instance}", heartbeat_timeout_s=60.0):
            pass
        time.sleep(1.0)  # sensors settle (the gates need a second of flow and range)
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "hover-test", "paper", "--instance", str(instance),
                            "--params", str(PARAMS), "--out", str(Path(tmp) / "results"), "--json"], env=ENV,
                           capture_output=True, text=True, timeout=300)
        wall = time.monotonic() - t0
    finally:
        _stop(proc)
    try:
        d = json.loads(r.stdout)
    except ValueError:
        d = {}
    if r.returncode != 0:
        failed = [c for c in d.get("criteria", []) if c.get("verdict") != "pass"]
        raise RuntimeError(f"hover-test exit {r.returncode}: {d.get('message')}; {failed or r.stderr[-1500:]}")
    return {"total_wall_s": wall, "flight_sim_s": d["t_disarmed_s"] - d["t_armed_s"], "wall_s": d["wall_s"],
            "log_bytes": d["log"]["size_bytes"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", type=int, default=None,
                    help="loop instance N (default: a free one, its ports locked and checked as the tests take them)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--hover-s", type=float, default=20.0, help="simulated seconds of the loop-speed measurement")
    args = ap.parse_args()
    if args.instance is None:
        args.instance = take_instance()
    speed = loop_speed(args.instance, args.hover_s)
    print(f"loop alone (sitl up --speed max, hovering, minimal client): {speed:.1f}x real time on {os.cpu_count()} cores")
    for k in range(args.runs):
        m = hover_run(args.instance)
        flight_wall = m["wall_s"]["flight"]
        ratio = flight_wall / (m["flight_sim_s"] / speed)
        print(f"run {k + 1}: flight {m['flight_sim_s']:.1f} s simulated in {flight_wall:.2f} s wall "
              f"({m['flight_sim_s'] / flight_wall:.1f}x); ratio to the loop alone {ratio:.2f} (target <= 1.5); "
              f"MAVSDK connect {m['wall_s']['connect']:.2f} s, gates + parameter pull {m['wall_s']['gates']:.2f} s, log download {m['wall_s'].get('log_download', 0):.2f} s "
              f"({m['log_bytes'] / 1e6:.2f} MB), start-up + results + plots "
              f"{m['total_wall_s'] - m['wall_s']['total_before_results']:.2f} s; whole run {m['total_wall_s']:.2f} s wall (target < 15 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
