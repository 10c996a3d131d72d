"""`tricopter-gcs sitl bridge` as a user runs it: a real process, a real port, a PX4 stand-in."""
from __future__ import annotations

import json
import re
import select
import subprocess
import sys
import time

import pytest

from harness import process
from harness.paths import CLI
from harness.bridge_standin import Px4StandIn
from tricopter_gcs.cli.main import main


def _start(args, timeout_s=180.0):  # a wall-clock guard: a fresh checkout compiles the plant before the banner
    proc = process.start(CLI + ["sitl", "bridge", *args])
    deadline = time.monotonic() + timeout_s
    line = ""
    while (left := deadline - time.monotonic()) > 0:
        # never block past the deadline on a bridge that prints nothing
        ready, _, _ = select.select([proc.stderr], [], [], min(left, 1.0))
        if not ready:
            if proc.poll() is not None:
                break
            continue
        line = proc.stderr.readline()
        m = re.search(r"tcp 127\.0\.0\.1:(\d+)", line)
        if m:
            return proc, int(m.group(1)), line
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"bridge did not start: {line!r}")


def test_cli_bridge_serves_one_session_and_writes_the_log(tmp_path):
    log = tmp_path / "truth.csv"
    proc, port, banner = _start(["--port", "0", "--sessions", "1", "--log", str(log), "--json", "--seed", "3",
                                 "--faults", "noise_scale=2", "--control-port", "0"])
    try:
        assert "motors on channels 0,1,2, tilt servo on channel 3" in banner
        cport = int(re.search(r"control: udp 127\.0\.0\.1:(\d+)", banner).group(1))
        assert main(["sitl", "fault", "status", "--control-port", str(cport)]) == 0
        px4 = Px4StandIn(port).connect(timeout_s=10.0)
        try:
            rx = px4.run(until_sim_s=0.5)
        finally:
            px4.close()
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["sessions"] == 1 and summary["steps"] > 50
    assert summary["log_files"] == [str(log)]
    assert log.read_text().startswith("t_s,x_m,y_m,z_m")
    assert len(rx.sensors) >= 125


def test_the_plant_kernel_is_compiled_before_the_bridge_listens():
    """In a fresh process, building a Bridge compiles (or loads) the plant's numba kernel, so the stall of a
    fresh checkout (16 s idle, 46 s beside four CPU-bound jobs) comes before the banner, not in the first
    lockstep step, where the client's 20 s wait ran out."""
    code = ("from sitl_bridge.plant_kernel import advance\n"
            "from sitl_bridge.bridge import Bridge, BridgeConfig\n"
            "from tricopter_gcs.io import load_vehicle\n"
            "before = len(advance.signatures)\n"
            "Bridge(load_vehicle(), BridgeConfig(port=0))\n"
            "print(before, len(advance.signatures))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True).stdout
    assert out.split() == ["0", "1"]


def test_cli_bridge_px4_params_file_sets_channel_map(tmp_path):
    params = tmp_path / "tri.params"
    params.write_text(
        "# Onboard parameters for Vehicle 1\n"
        "1\t1\tPWM_MAIN_FUNC1\t101\t6\n1\t1\tPWM_MAIN_FUNC2\t102\t6\n1\t1\tPWM_MAIN_FUNC3\t103\t6\n"
        "1\t1\tPWM_MAIN_FUNC5\t201\t6\n1\t1\tCA_SV_TL0_MINA\t-90\t9\n1\t1\tCA_SV_TL0_MAXA\t90\t9\n"
        "1\t1\tCA_SV_TL0_TD\t270\t6\n1\t1\tTHR_MDL_FAC\t1\t9\n"
    )
    proc, port, banner = _start(["--port", "0", "--px4-params", str(params), "--accept-timeout-s", "0.2", "--no-log"])
    out, err = proc.communicate(timeout=30)
    assert "tilt servo on channel 4 (tilt -90..90 deg towards 270)" in banner
    assert proc.returncode == 3  # nobody connected
    assert "no autopilot connected" in err


@pytest.mark.parametrize("argv,needle", [
    (["--faults", "motor_failed=7"], "motor_failed"),
    (["--speed", "fast-ish"], "--speed"),
    (["--wind", "1,2"], "--wind"),
    (["--px4-params", "/nonexistent/x.params"], "x.params: file not found"),
])
def test_cli_bridge_bad_input_exits_2(argv, needle, capsys):
    assert main(["sitl", "bridge", "--port", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_cli_fault_command_changes_a_running_bridge(capsys):
    from harness.bridge_standin import running_bridge
    from tricopter_gcs.io import load_vehicle

    with running_bridge(load_vehicle(), control_port=0) as (bridge, h):
        port = str(bridge.control_port)
        assert main(["sitl", "fault", "motor_failed=3,flow_dropout", "--control-port", port]) == 0
        out = capsys.readouterr().out
        assert "motor_failed=3" in out and "flow_dropout" in out and "landed" in out
        assert bridge.faults.motor_failed == 3 and bridge.faults.flow_dropout
        assert main(["sitl", "fault", "flow_dropout=false", "--control-port", port, "--json"]) == 0
        reply = json.loads(capsys.readouterr().out)
        assert reply["faults"]["motor_failed"] == 3 and reply["faults"]["flow_dropout"] is False
        assert main(["sitl", "fault", "motor_failed=9", "--control-port", port]) == 2
        assert "motor_failed" in capsys.readouterr().err
        assert bridge.faults.motor_failed == 3
    # nobody there any more: a clear link error, exit 3
    assert main(["sitl", "fault", "status", "--control-port", port, "--timeout-s", "0.3"]) == 3
