"""hover-test's terminal output while it waits for a vehicle: one line saying so, MAVSDK's own log lines in
the results folder (and on stderr only with -v), never raw with colour codes, never inside --json stdout."""
from __future__ import annotations

import json
import subprocess

from harness.paths import CLI, GENERATED_PARAMS, env


def _run(tmp_path, instance, *extra):
    out = tmp_path / "res"
    p = subprocess.run(CLI + [*extra, "hover-test", "paper", "--instance", str(instance), "--link-url", "none",
                              "--params", str(GENERATED_PARAMS), "--connect-timeout-s", "2", "--out", str(out),
                              "--json"],
                       cwd=tmp_path, env=env(), capture_output=True, text=True, timeout=120)
    return p, out


def test_no_vehicle_one_notice_line_and_mavsdk_log_in_the_results(tmp_path, loop_instance):
    p, out = _run(tmp_path, loop_instance)
    assert p.returncode == 3
    assert p.stderr.splitlines() == [f"hover-test: connecting to the autopilot on udpin://127.0.0.1:"
                                     f"{14540 + loop_instance} (up to 2 s)..."]
    assert json.loads(p.stdout)["status"] == "no_vehicle"  # stdout: the JSON object only
    log = (out / "mavsdk.log").read_text()
    assert "INFO  MAVSDK version: v" in log and "\x1b[" not in log


def test_verbose_shows_mavsdk_lines_through_logging(tmp_path, loop_instance):
    p, _ = _run(tmp_path, loop_instance, "-v")
    assert p.returncode == 3 and "\x1b[" not in p.stderr
    assert any(ln.startswith("INFO mavsdk: MAVSDK version: v") for ln in p.stderr.splitlines())
