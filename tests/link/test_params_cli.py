"""`tricopter-gcs params pull|diff|push` end to end over UDP: outputs, files and exit codes."""
from __future__ import annotations

import json
import socket

import pytest

from harness.param_vehicle import snapshot_raw, vehicle
from tricopter_gcs.cli.main import main
from tricopter_gcs.px4.param_file import parse_qgc_params


def _edit(text: str, changes: dict[str, str], extra: str = "") -> str:
    out = []
    for line in text.splitlines():
        cols = line.split("\t")
        if len(cols) == 5 and cols[2] in changes:
            cols[3] = changes[cols[2]]
            line = "\t".join(cols)
        out.append(line)
    return "\n".join(out) + "\n" + extra


def test_pull_writes_a_qgc_file(tmp_path, capsys):
    out = tmp_path / "vehicle.params"
    with vehicle() as r:
        assert main(["params", "pull", "--url", r.url, "-o", str(out)]) == 0
        ps, h = parse_qgc_params(out.read_text(), str(out))
        assert ps == r.server.params()
    assert h.version == "1.16.0 official" and h.stack == "PX4 Pro" and h.vehicle_type == "Multi-Rotor"
    assert "parameters from vehicle 1" in capsys.readouterr().out
    rows = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert [r.split("\t")[2] for r in rows] == sorted(r.split("\t")[2] for r in rows)
    assert "1\t1\tSYS_AUTOSTART\t10016\t6" in rows and "1\t1\tMC_ROLLRATE_P\t0.15\t9" in rows


def test_pull_to_stdout_and_json(capsys):
    with vehicle() as r:
        assert main(["params", "pull", "--url", r.url]) == 0
        text = capsys.readouterr().out
        assert parse_qgc_params(text, "stdout")[0] == r.server.params()
        assert main(["params", "pull", "--url", r.url, "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["n_params"] == r.server.param_count and doc["params"]["SYS_AUTOSTART"] == {"value": 10016,
                                                                                             "type": "INT32"}


def test_diff_files_and_vehicle(tmp_path, capsys):
    a = tmp_path / "a.params"
    b = tmp_path / "b.params"
    with vehicle() as r:
        assert main(["params", "pull", "--url", r.url, "-o", str(a)]) == 0
        b.write_text(_edit(a.read_text(), {"MC_ROLLRATE_P": "0.17", "SYS_AUTOSTART": "14001"},
                           "1\t1\tNEW_ONE\t1\t6\n"))
        capsys.readouterr()
        assert main(["params", "diff", str(a), str(b), "--json"]) == 0
        captured = capsys.readouterr()
        doc = json.loads(captured.out)
        assert {c["name"] for c in doc["changed"]} == {"MC_ROLLRATE_P", "SYS_AUTOSTART"}
        assert [p["name"] for p in doc["only_in_b"]] == ["NEW_ONE"] and doc["only_in_a"] == []
        assert any("different airframes" in w for w in doc["warnings"]) and "warning:" in captured.err
        # float32-aware: 0.15 written with QGC's full precision equals 0.15
        b.write_text(_edit(a.read_text(), {"MC_ROLLRATE_P": "0.150000005960464478"}))
        assert main(["params", "diff", "vehicle", str(b), "--url", r.url]) == 0
        assert "0 changed" in capsys.readouterr().out


def test_push_dry_run_then_push_then_nothing(tmp_path, capsys):
    f = tmp_path / "set.params"
    f.write_text("1\t1\tMC_ROLL_P\t7.0\t9\n1\t1\tSYS_AUTOSTART\t14001\t6\n1\t1\tCA_ROTOR_COUNT\t3\t6\n")
    with vehicle() as r:
        before = snapshot_raw(r)
        assert main(["params", "push", str(f), "--url", r.url, "--dry-run"]) == 0
        out = capsys.readouterr().out
        assert "SYS_AUTOSTART    10016 -> 14001  (reboot)" in out and "nothing sent" in out
        assert snapshot_raw(r) == before and r.received.get("PARAM_SET", 0) == 0
        assert not list(tmp_path.glob("params-backup-*"))
        assert main(["params", "push", str(f), "--url", r.url, "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["status"] == "done" and sorted(doc["verified"]) == ["CA_ROTOR_COUNT", "MC_ROLL_P", "SYS_AUTOSTART"]
        assert doc["reboot_required"] == ["SYS_AUTOSTART"]  # from PX4's metadata table
        backup = parse_qgc_params(open(doc["backup"]).read(), doc["backup"])[0]
        assert backup["SYS_AUTOSTART"].value == 10016 and backup["CA_ROTOR_COUNT"].value == 4
        assert r.server.value("SYS_AUTOSTART") == 14001 and r.server.value("CA_ROTOR_COUNT") == 3
        assert main(["params", "push", str(f), "--url", r.url]) == 0
        assert "nothing to do" in capsys.readouterr().out


def test_push_nsh_script(tmp_path):
    f = tmp_path / "tri.sh"
    f.write_text("param set-default CA_AIRFRAME 8\nparam set CA_ROTOR_COUNT 3\nparam set MC_ROLLRATE_P 0.2\n")
    with vehicle() as r:
        assert main(["params", "push", str(f), "--url", r.url]) == 0
        assert r.server.value("CA_AIRFRAME") == 8 and r.server.value("CA_ROTOR_COUNT") == 3


@pytest.mark.parametrize("content", [
    "1\t1\tMC_ROLL_P\t7.0\t9\n1\t1\tSYS_AUTOSTART\t14001\n",  # 4 columns
    "1\t1\tMC_ROLL_P\t7.0\t9\n1\t1\tSYS_AUTOSTART\t14001\t7\n",  # unknown type code
    "1\t1\tMC_ROLL_P\t7.0\t9\n1\t1\tMC_PITCH_P\tnan\t9\n",  # NaN
    "1\t1\tMC_ROLL_P\t7.0\t9\n1\t1\tMC_ROLL_P\t7.5\t9\n",  # duplicate
])
def test_malformed_file_exit_2_with_line_and_nothing_sent(tmp_path, capsys, content):
    f = tmp_path / "bad.params"
    f.write_text(content)
    with vehicle() as r:
        before = snapshot_raw(r)
        assert main(["params", "push", str(f), "--url", r.url]) == 2
        err = capsys.readouterr().err
        assert f"{f}:2:" in err and err.count("\n") == 1
        assert r.received.get("PARAM_SET", 0) == 0 and snapshot_raw(r) == before


def test_verification_failure_exit_1_and_rolled_back(tmp_path, capsys):
    f = tmp_path / "many.params"
    with vehicle() as r:
        names = [n for n in r.server.used_names() if n.startswith("MPC_")][:40]
        rows = "".join(f"1\t1\t{n}\t{float(r.server.value(n)) + 0.5}\t9\n" for n in names
                       if r.server.param(n).type == 9)
        f.write_text(rows)
        before = snapshot_raw(r)
        r.server.stop_accepting_sets_after(10, untouched_only=True)  # takes no new parameters after 10
        assert main(["params", "push", str(f), "--url", r.url]) == 1
        err = capsys.readouterr().err
        assert "rolled back" in err and "verification failed" in err
        assert snapshot_raw(r) == before


def test_armed_refused_exit_2_and_forced(tmp_path, capsys):
    f = tmp_path / "one.params"
    f.write_text("1\t1\tMC_ROLL_P\t7.0\t9\n")
    with vehicle() as r:
        r.server.armed = True
        assert main(["params", "push", str(f), "--url", r.url]) == 2
        assert "armed" in capsys.readouterr().err and r.server.value("MC_ROLL_P") == 6.5
        assert main(["params", "push", str(f), "--url", r.url, "--force"]) == 0
        assert r.server.value("MC_ROLL_P") == 7.0


def test_no_vehicle_exit_3(tmp_path, capsys):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        url = f"udpout:127.0.0.1:{s.getsockname()[1]}"
        assert main(["params", "pull", "--url", url, "--heartbeat-timeout-s", "0.2"]) == 3
        assert "no heartbeat" in capsys.readouterr().err
    finally:
        s.close()


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["params", "push", str(tmp_path / "nope.params"), "--url", "udpout:127.0.0.1:9"]) == 2
    assert "file not found" in capsys.readouterr().err


def test_link_lost_mid_push_exit_3_names_the_backup(tmp_path, capsys):
    import threading
    import time

    f = tmp_path / "many.params"
    with vehicle() as r:
        names = [n for n in r.server.used_names() if r.server.param(n).type == 9][:100]
        f.write_text("".join(f"1\t1\t{n}\t{float(r.server.value(n)) + 0.25}\t9\n" for n in names))

        def cut():
            deadline = time.monotonic() + 10
            while r.server.sets_accepted < 30 and time.monotonic() < deadline:
                time.sleep(0.0005)
            r.go_silent(30.0)

        th = threading.Thread(target=cut, daemon=True)
        th.start()
        # the rollback waits for the vehicle for --rollback-timeout-s, then gives up: ROLLBACK FAILED, exit 3
        assert main(["params", "push", str(f), "--url", r.url, "--link-timeout-s", "0.5",
                     "--rollback-timeout-s", "1"]) == 3
        th.join()
        err = capsys.readouterr().err
        assert "link lost" in err and "ROLLBACK FAILED" in err and "params-backup-vehicle1-" in err
        assert "restore it with 'tricopter-gcs params push " in err
