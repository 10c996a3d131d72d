"""`tricopter-gcs sitl up` as a user runs it: bridge and vehicle in lockstep, faster than real time, then a
clean stop that leaves the bridge's ground truth renamed into place beside the vehicle's files."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

INSTANCE = 39  # ports 4599, 14589, 18609, 14579, 14619: used by no other test


def test_sitl_up_runs_faster_than_real_time_and_stops_cleanly(tmp_path):
    rootfs = tmp_path / "rootfs"
    proc = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--instance", str(INSTANCE),
                             "--speed", "max", "--rootfs", str(rootfs), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    t0 = time.monotonic()
    time.sleep(6.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, err
    d = json.loads(out)  # stdout carries exactly one JSON object
    assert d["instance"] == INSTANCE and d["steps"] > 1000
    # lockstep at 250 Hz: 4 ms of simulated time per step plus the 14 boot sensor messages PX4 does not answer,
    # and faster than the wall clock
    assert abs(d["sim_time_s"] - (d["steps"] + 14) * 0.004) <= 0.004 + 1e-9  # within one step
    assert d["sim_time_s"] > wall
    gt = list((rootfs / "groundtruth").iterdir())
    assert len(gt) == 1 and gt[0].suffix == ".csv" and not gt[0].name.startswith(".")
    lines = gt[0].read_text().splitlines()
    assert len(lines) > 1000 and lines[0].startswith("t_s")
    assert not list(tmp_path.glob("sitl-groundtruth-*.csv"))  # nothing dropped into the current folder
