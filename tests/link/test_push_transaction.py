"""`params push` is a transaction on any link (issue 27): a real `tricopter-gcs` subprocess pushes the generated
file through the loopback relay to the parameter vehicle; slow links succeed, signals and cuts roll back, and in
every case the vehicle ends bit for bit in its old or its new state, the exit code and last line saying which.
The long cells of the matrix are in benchmarks/bench_push_matrix.py."""
from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

from harness.param_vehicle import snapshot_raw
from harness.paths import CLI, env
from harness.push_cells import Cell, run_cell


def _check(o, state: str, code: int) -> None:
    assert o.fired, "the push ended before its interruption"
    assert (o.returncode, o.state) == (code, state), (o.returncode, o.state, o.stdout[-500:], o.stderr[-800:])
    assert o.says == state, o.last_line


def test_only_slow_link_30_packets_per_s_push_succeeds_new_state(tmp_path):
    o = run_cell(Cell(rate=30), tmp_path)
    _check(o, "new", 0)
    # nothing resent: a queue is not a loss (resending into it only lengthens it)
    assert "pushed and verified 55 parameters" in o.stdout and "(55 sets, 0 retries, 2 stage(s))" in o.stdout
    assert o.relay["max_queue_up"] >= 8  # the link really queued


def test_only_slow_link_300_ms_delay_push_succeeds_new_state(tmp_path):
    o = run_cell(Cell(delay_ms=300), tmp_path)
    _check(o, "new", 0)
    assert "(55 sets, 0 retries, 2 stage(s))" in o.stdout


def test_sigint_before_first_set_exit_130_unchanged(tmp_path):
    o = run_cell(Cell(rate=30, event="SIGINT", moment="plan"), tmp_path)
    _check(o, "old", 130)
    assert o.last_line == ("tricopter-gcs: error: interrupted (SIGINT) before any parameter was set: the vehicle "
                           "is unchanged")


def test_sigint_mid_apply_rolls_back_exit_130_names_backup(tmp_path):
    o = run_cell(Cell(rate=30, event="SIGINT", moment="apply"), tmp_path)
    _check(o, "old", 130)
    assert o.last_line.startswith("tricopter-gcs: error: interrupted (SIGINT) during apply; rolled back to the "
                                  "backup ")
    assert Path(o.backup).parent == tmp_path and Path(o.backup).is_file()
    assert o.stdout.splitlines()[-1] == "rollback: 53 restored, 0 gone again, 0 failed"


def test_sigterm_mid_verify_rolls_back_exit_143(tmp_path):
    o = run_cell(Cell(event="SIGTERM", moment="verify"), tmp_path)
    _check(o, "old", 143)
    assert "interrupted (SIGTERM) during verify; rolled back to the backup" in o.last_line


def test_second_sigint_abandons_rollback_and_the_printed_command_restores(tmp_path):
    def restore(o, r, rel, old):
        assert o.returncode == 130 and "ROLLBACK ABANDONED" in o.last_line
        cmd = shlex.split(o.last_line.split("restore it with ")[1].strip("'"))
        assert cmd[:3] == ["tricopter-gcs", "params", "push"] and cmd[4:] == ["--url", rel.url]
        p = subprocess.run([*CLI, *cmd[1:]], capture_output=True, text=True, timeout=300, env=env())
        assert p.returncode == 0, p.stderr
        assert snapshot_raw(r) == old

    o = run_cell(Cell(rate=30, event="SIGINT", moment="apply", second_sigint_s=0.3), tmp_path, after=restore)
    assert o.state == "MIXED" and o.says == "unknown"  # abandoned part-way: and the line says so


def test_link_cut_10_s_mid_apply_rolled_back_when_it_returns(tmp_path):
    o = run_cell(Cell(event="cut", moment="apply"), tmp_path)
    _check(o, "old", 1)
    assert "link lost during" in o.last_line and "rolled back to the backup" in o.last_line


def test_vehicle_gone_for_good_rollback_failed_prints_restore_command(tmp_path):
    def restore(o, r, rel, old):
        rel.cut(0)  # the link comes back
        cmd = shlex.split(o.last_line.split("restore it with ")[1].strip("'"))
        p = subprocess.run([*CLI, *cmd[1:]], capture_output=True, text=True, timeout=300, env=env())
        assert p.returncode == 0, p.stderr
        assert snapshot_raw(r) == old

    o = run_cell(Cell(event="dead", moment="apply", extra_args=("--link-timeout-s", "1", "--rollback-timeout-s", "3")),
                 tmp_path, after=restore)
    assert o.returncode == 3 and o.state == "MIXED" and o.says == "unknown"
    assert "ROLLBACK FAILED" in o.last_line
    assert "link lost during rollback: nothing from vehicle 1 for 3.0 s): the vehicle may differ" in o.last_line
