"""`tricopter-gcs sitl up` as a user runs it: bridge and vehicle in lockstep, as fast as they can, then a
clean stop that leaves the bridge's ground truth renamed into place beside the vehicle's files."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("background", [False, True], ids=["foreground", "background-job"])
def test_sitl_up_runs_in_lockstep_and_stops_cleanly(tmp_path, background, loop_instance):
    """background-job: started as a script's `sitl up &` is, with SIGINT inherited as ignored (POSIX shells do
    that to background jobs): SIGINT must still stop it. Before the fix it ran on (measured: 30 minutes)."""
    from tricopter_gcs.link.connection import open_link

    rootfs = tmp_path / "rootfs"
    proc = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--instance", str(loop_instance),
                             "--speed", "max", "--rootfs", str(rootfs), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            preexec_fn=_ignore_sigint if background else None)
    # the vehicle is up (its heartbeat) before the 6 s start: on a busy machine starting two Python
    # processes can take longer than that, and a stop before the vehicle connected waits for the bridge
    with open_link(f"udpin:127.0.0.1:{14550 + loop_instance}", heartbeat_timeout_s=120):
        pass
    t0 = time.monotonic()
    time.sleep(6.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, err
    d = json.loads(out)  # stdout carries exactly one JSON object
    assert d["instance"] == loop_instance and d["steps"] > 1000
    # lockstep at 250 Hz: 4 ms of simulated time per step plus the 14 boot sensor messages PX4 does not answer
    # (how much faster than the wall clock is a figure of the machine: benchmarks/bench_loop.py)
    print(f"sitl up: {d['sim_time_s']:.1f} s simulated in {wall:.1f} s of wall time")
    assert abs(d["sim_time_s"] - (d["steps"] + 14) * 0.004) <= 0.004 + 1e-9  # within one step
    gt = list((rootfs / "groundtruth").iterdir())
    assert len(gt) == 1 and gt[0].suffix == ".csv" and not gt[0].name.startswith(".")
    lines = gt[0].read_text().splitlines()
    assert len(lines) > 1000 and lines[0].startswith("t_s")
    assert not list(tmp_path.glob("sitl-groundtruth-*.csv"))  # nothing dropped into the current folder


def test_generated_px4_configuration_flies_in_the_loop(tmp_path, loop_instance):
    """`generate` -> the committed px4_params file (servo on MAIN5, tilt -90..90 deg towards 270, THR_MDL_FAC 1)
    loaded into both the reference vehicle and the bridge: the loop hovers at MIS_TAKEOFF_ALT with a steady
    heading. A mismatch of output mapping between the two (e.g. the servo on the wrong channel) crashes it."""
    import math
    from pathlib import Path

    from tricopter_gcs.link.connection import open_link

    from harness.paths import GENERATED_PARAMS as params
    inst = loop_instance
    proc = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--instance", str(inst),
                             "--speed", "max", "--rootfs", str(tmp_path / "rf"), "--px4-params", str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        with open_link(f"udpin:127.0.0.1:{14550 + inst}", heartbeat_timeout_s=60) as link:
            def sim_s():
                m = link.recv(types={"ATTITUDE"}, timeout_s=5.0)
                assert m is not None, "no ATTITUDE from the vehicle"
                return m.time_boot_ms * 1e-3, m

            def wait_sim(dt):
                t0, m = sim_s()
                while True:
                    t, m = sim_s()
                    if t - t0 >= dt:
                        return m

            def command(cmd, *p):
                p = list(p) + [0.0] * (7 - len(p))
                link.send("COMMAND_LONG", target_system=1, target_component=1, command=cmd, confirmation=0,
                          **{f"param{i + 1}": float(p[i]) for i in range(7)})
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    a = link.recv(types={"COMMAND_ACK"}, timeout_s=0.5)
                    if a is not None and a.command == cmd:
                        return a.result
                raise AssertionError(f"no COMMAND_ACK for {cmd}")

            wait_sim(3.0)
            assert command(400, 1.0) == 0  # arm
            assert command(22, 0, 0, 0, math.nan, math.nan, math.nan, 0.45) == 0  # take off to 0.45 m
            wait_sim(12.0)
            hover = [wait_sim(0.1) for _ in range(30)]  # 3 s of hover
            yaws = [m.yaw for m in hover]
            # the hover window in the bridge's time (the vehicle's boot time starts at its first sensor, 4 ms)
            t0_s, t1_s = hover[0].time_boot_ms * 1e-3 + 0.004, hover[-1].time_boot_ms * 1e-3 + 0.004
            assert command(21) == 0  # land accepted
            wait_sim(1.0)
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    assert "tilt servo on channel 4 (tilt -90..90 deg towards 270)" in err
    # lockstep from the vehicle's first answer on (an actuator timeout would free-wheel the plant on stale
    # commands); a timeout during the vehicle's boot (cold numba cache after an install) is harmless
    import re

    late = [float(t) for t in re.findall(r"no HIL_ACTUATOR_CONTROLS for .*?sim time ([0-9.]+) s", err)]
    assert all(t < 1.0 for t in late), err[-3000:]
    assert max(yaws) - min(yaws) < 0.02, yaws  # no slow turn: the yaw trim is covered
    # the truth, not the vehicle's estimate: the bridge's ground truth over the hover window
    import numpy as np

    (gt,) = (tmp_path / "rf" / "groundtruth").glob("*.csv")
    d = np.genfromtxt(gt, delimiter=",", names=True)
    w = (d["t_s"] >= t0_s) & (d["t_s"] <= t1_s)
    assert t1_s < d["t_s"][-1] and w.sum() >= 0.95 * 250 * (t1_s - t0_s)  # the window is in the file, 250 Hz
    height = -d["z_m"][w]
    assert abs(height.mean() - 0.45) < 0.02, height.mean()
    assert np.max(np.abs(height - 0.45)) < 0.05, np.max(np.abs(height - 0.45))
    # after the land command the true height goes down
    after = d["t_s"] > t1_s
    assert -d["z_m"][after][-1] < height.mean() - 0.1
