"""`sitl up --autopilot px4` stops soon after its bridge or PX4 exits during start-up, and passes the reason on:
a bad vehicle file is the bridge's one line and exit 2 (it used to wait 120 s for a heartbeat and fail on
that), PX4 killed during the configuration boot ends the start with a message naming PX4 (real PX4 SITL)."""
from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from harness import process
from harness.paths import CLI, PX4_DIR, env
from harness.px4_harness import PX4_TIMEOUT, needs_px4

pytestmark = [needs_px4, PX4_TIMEOUT, pytest.mark.px4]


def _sitl_up(tmp_path, n, *extra):
    cmd = [*CLI, "sitl", "up", "--autopilot", "px4", "--instance", str(n), "--speed", "max", "--px4-dir",
           str(PX4_DIR), "--rootfs", str(tmp_path / "rootfs"), *extra]
    return cmd


def test_bad_vehicle_file_is_exit_2_with_the_bridges_line_not_a_heartbeat_wait(tmp_path, loop_instance):
    bad = tmp_path / "BAD.toml"
    bad.write_text('name = "x"\n[mass]\nm_kg = "heavy"\n')
    t0 = time.monotonic()
    p = subprocess.run(_sitl_up(tmp_path, loop_instance, "--vehicle", str(bad), "--json"), capture_output=True,
                       text=True, timeout=120, env=env(), cwd=tmp_path)
    took = time.monotonic() - t0
    assert p.returncode == 2, (p.stdout[-800:], p.stderr[-1500:])
    assert "heartbeat" not in p.stderr, p.stderr[-1500:]
    assert "BAD.toml" in p.stderr and "Traceback" not in p.stderr, p.stderr[-1500:]
    # a start that waited for PX4's heartbeat took 120 s; python start-up, the bridge's own start and the
    # give-up poll (0.5 s) are all that is left
    assert took < 60, took


def _px4_pids(rootfs) -> list[int]:
    pids = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = open(f"/proc/{d}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        if cmd and cmd[0].endswith(b"/px4") and str(rootfs).encode() in cmd:
            pids.append(int(d))
    return pids


def test_px4_killed_during_start_up_ends_the_start_within_seconds(tmp_path, loop_instance):
    err = tmp_path / "err.txt"
    with open(err, "w") as fh:
        proc = process.start(_sitl_up(tmp_path, loop_instance), cwd=tmp_path, stderr=fh)
        try:
            process.wait_until(lambda: _px4_pids(tmp_path / "rootfs"), proc=proc, timeout_s=120, what="PX4 started")
            time.sleep(1.0)
            for pid in _px4_pids(tmp_path / "rootfs"):
                os.kill(pid, signal.SIGKILL)
            t_kill = time.monotonic()
            proc.wait(timeout=60)
            took = time.monotonic() - t_kill
        finally:
            if proc.poll() is None:
                process.stop(proc, signal.SIGINT, 30.0)
    text = err.read_text()
    assert proc.returncode not in (0, None), text[-1500:]
    assert "PX4 exited" in text and "Traceback" not in text, text[-1500:]
    assert took < 10, (took, text[-800:])  # the goal is 2 s idle; the bound leaves room for a loaded machine
