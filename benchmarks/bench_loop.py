"""Benchmark of the whole hardware-free loop: bridge + reference vehicle (``tricopter-gcs sitl up --speed
max``, two processes, lockstep at 250 Hz sensor rate), driven by a MAVLink client over UDP.

    /tmp/venv0/bin/python benchmarks/bench_loop.py [--instance N] [--hover-s 30]

Prints the speed (simulated seconds per wall second) on the ground (disarmed: estimator, commander,
telemetry) and in flight (armed: plus the cascade, allocation and the ULog file), measured from the
vehicle's own clock (ATTITUDE.time_boot_ms) against the wall clock. Target: >= 10x real time.
"""
from __future__ import annotations

import argparse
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
sys.path.insert(0, str(REPO / "tests"))  # harness.instances: free loop instances
from harness.instances import take_instance  # noqa: E402

from tricopter_gcs.link.commands import command_long  # noqa: E402
from tricopter_gcs.link.connection import open_link  # noqa: E402


def sim_s(link) -> float:
    m = link.recv(types={"ATTITUDE"}, timeout_s=5.0)
    if m is None:
        raise RuntimeError("no ATTITUDE from the vehicle within 5 s")
    return m.time_boot_ms * 1e-3


def run_for(link, seconds: float) -> tuple[float, float]:
    t0s, t0w = sim_s(link), time.monotonic()
    t = t0s
    while t - t0s < seconds:
        t = sim_s(link)
    return t - t0s, time.monotonic() - t0w


def command(link, cmd: int, *p: float) -> int:
    r = command_long(link, cmd, *p, timeout_s=5.0, retries=0)
    if r.result is None:
        raise RuntimeError(f"no COMMAND_ACK for {cmd}")
    return r.result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", type=int, default=None,
                    help="loop instance N (default: a free one, its ports locked and checked as the tests take them)")
    ap.add_argument("--ground-s", type=float, default=10.0)
    ap.add_argument("--hover-s", type=float, default=30.0)
    ap.add_argument("--cpu", default="auto", help="passed to sitl up --cpu (auto: bridge and vehicle on one CPU)")
    args = ap.parse_args()
    if args.instance is None:
        args.instance = take_instance()
    tmp = tempfile.mkdtemp(prefix="bench_loop_")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--speed", "max",
                             "--instance", str(args.instance), "--rootfs", tmp, "--cpu", args.cpu], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        link = open_link(f"udpin:127.0.0.1:{14550 + args.instance}", heartbeat_timeout_s=60.0)
        run_for(link, 1.0)  # warm-up (numba caches, boot)
        gs, gw = run_for(link, args.ground_s)
        assert command(link, 400, 1) == 0, "arming refused"
        assert command(link, 22, 0, 0, 0, math.nan, 0, 0, 0.45) == 0, "take-off refused"
        run_for(link, 3.0)
        fs, fw = run_for(link, args.hover_s)
        link.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    print(f"whole loop (bridge + vehicle, 2 processes, lockstep, 250 Hz sensors) on {os.cpu_count()} cores, "
          f"sitl up --cpu {args.cpu}:")
    print(f"  on the ground, disarmed: {gs:6.1f} s simulated in {gw:5.2f} s wall = {gs / gw:5.1f}x real time")
    print(f"  hovering, armed, logging: {fs:6.1f} s simulated in {fw:5.2f} s wall = {fs / fw:5.1f}x real time")
    print(f"  per lockstep step in flight: {fw / (fs * 250) * 1e6:6.0f} us (bridge + vehicle + 2 TCP hops)")
    for line in out.splitlines():
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
