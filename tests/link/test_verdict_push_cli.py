"""`tricopter-gcs params push` against the faulty parameter vehicle: exit code, the verdict's lines and the
last line, for a refused set (a separate `python -m tricopter_gcs.cli` process), a refused rollback and
appeared parameters gone again (in process, --json)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

from harness.param_vehicle import snapshot_raw, vehicle
from harness.paths import CLI, env
from tricopter_gcs.cli.main import main

ROWS = "1\t1\tMC_ROLL_P\t7.5\t9\n1\t1\tMC_PITCH_P\t7.5\t9\n1\t1\tMC_YAW_P\t3.5\t9\n"


def test_cli_refused_set_exit_1_rolled_back_vehicle_unchanged(tmp_path):
    f = tmp_path / "three.params"
    f.write_text(ROWS)
    with vehicle(reject_sets=["MC_PITCH_P"]) as r:
        before = snapshot_raw(r)
        p = subprocess.run([*CLI, "params", "push", str(f), "--url", r.url],
                           capture_output=True, text=True, timeout=120, env=env(), cwd=tmp_path)
        assert p.returncode == 1, p.stderr
        out = p.stdout.splitlines()
        assert [ln.split()[:2] for ln in out if ln.startswith("FAILED")] == [["FAILED", "MC_PITCH_P"]]
        assert out[-1] == "rollback: 3 restored, 0 gone again, 0 failed"
        last = p.stderr.strip().splitlines()[-1]
        assert last.startswith("tricopter-gcs: error: verification failed for MC_PITCH_P; rolled back to the "
                               "backup ") and last.endswith("(vehicle verified unchanged)")
        backup = last.split("rolled back to the backup ")[1].split(" (vehicle")[0]
        assert Path(backup).name.startswith("params-backup-vehicle1-") and Path(backup).is_file()
        assert snapshot_raw(r) == before


def test_cli_refused_rollback_exit_1_rollback_failed_names_it(tmp_path, capsys):
    f = tmp_path / "three.params"
    f.write_text(ROWS)
    with vehicle(reject_sets=["MC_PITCH_P"]) as r:
        r.reject_sets("MC_YAW_P", after_sets=1)  # the push's set taken, the rollback's refused
        assert main(["params", "push", str(f), "--url", r.url]) == 1
        cap = capsys.readouterr()
        assert cap.out.splitlines()[-1] == "rollback: 2 restored, 0 gone again, 1 failed"
        last = cap.err.strip().splitlines()[-1]
        assert last.startswith("tricopter-gcs: error: verification failed for MC_PITCH_P and the ROLLBACK FAILED "
                               "for MC_YAW_P: the vehicle differs from the backup ")
        assert r.server.value("MC_YAW_P") == 3.5


def test_cli_json_appeared_parameters_gone_again(tmp_path, capsys):
    f = tmp_path / "rotors.params"
    f.write_text("1\t1\tCA_ROTOR_COUNT\t6\t6\n1\t1\tCA_ROTOR4_PX\t-0.3\t9\n1\t1\tCA_ROTOR5_PY\t0.4\t9\n")
    with vehicle(reject_sets=["CA_ROTOR5_PY"]) as r:
        before = snapshot_raw(r)
        assert main(["params", "push", str(f), "--url", r.url, "--json"]) == 1
        cap = capsys.readouterr()
        doc = json.loads(cap.out)
        assert doc["status"] == "rolled_back" and doc["failed"] == ["CA_ROTOR5_PY"]
        assert doc["appeared"] == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
        rb = doc["rollback"]
        assert rb["ok"] is True and rb["restored"] == ["CA_ROTOR_COUNT"] and rb["failed"] == []
        assert sorted(rb["gone"]) == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
        assert "verification failed for CA_ROTOR5_PY; rolled back" in cap.err.strip().splitlines()[-1]
        assert snapshot_raw(r) == before
