"""`params show`, `params set`, `params diff --changed-only` and `--instance N`, end to end over loopback UDP
against the PX4-semantics parameter vehicle (real MAVLink bytes)."""
from __future__ import annotations

import json

import pytest

from harness.param_vehicle import snapshot_raw, vehicle
from tricopter_gcs.cli.main import main
from tricopter_gcs.px4.param_file import parse_qgc_params


@pytest.fixture
def at_instance(loop_instance):
    """A parameter vehicle that sends to the ground port of instance N, as `sitl up --instance N` does."""
    with vehicle(gcs_port=14550 + loop_instance) as r:
        yield loop_instance, r


def test_show_by_name_and_wildcard_on_an_instance(at_instance, capsys):
    n, r = at_instance
    assert main(["params", "show", "--instance", str(n), "MC_ROLLRATE_P", "SYS_AUTOSTART"]) == 0
    assert capsys.readouterr().out.splitlines() == ["MC_ROLLRATE_P              0.15  REAL32",
                                                    "SYS_AUTOSTART             10016  INT32"]
    assert main(["params", "show", "--instance", str(n), "mc_rollrate_?", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(doc["params"]) == ["MC_ROLLRATE_D", "MC_ROLLRATE_I", "MC_ROLLRATE_K", "MC_ROLLRATE_P"]
    assert doc["params"]["MC_ROLLRATE_P"] == {"value": pytest.approx(0.15, rel=1e-7), "type": "REAL32"}


def test_show_an_unknown_name_is_bad_input_after_the_known_ones(at_instance, capsys):
    n, _ = at_instance
    assert main(["params", "show", "--instance", str(n), "MC_ROLL_P", "NOT_A_PARAM"]) == 2
    cap = capsys.readouterr()
    assert cap.out.split() == ["MC_ROLL_P", "6.5", "REAL32"]
    assert cap.err.strip() == "tricopter-gcs: error: NOT_A_PARAM is not on the vehicle"


def test_set_goes_through_the_verified_transaction(at_instance, tmp_path, capsys):
    n, r = at_instance
    assert main(["params", "set", "--instance", str(n), "MC_ROLLRATE_P", "0.2", "MC_AIRMODE", "1",
                 "--backup-dir", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["command"] == "params set" and doc["status"] == "done"
    assert sorted(doc["verified"]) == ["MC_AIRMODE", "MC_ROLLRATE_P"]
    with r.lock:
        assert r.server.params()["MC_ROLLRATE_P"].value == pytest.approx(0.2, rel=1e-7)
        assert r.server.params()["MC_AIRMODE"].value == 1
    (backup,) = tmp_path.glob("params-backup-vehicle1-*.params")
    old, _ = parse_qgc_params(backup.read_text(), str(backup))
    assert set(old) == {"MC_ROLLRATE_P", "MC_AIRMODE"} and old["MC_ROLLRATE_P"].value == pytest.approx(0.15, rel=1e-7)
    assert old["MC_AIRMODE"].value == 0
    # the backup restores it, as after a push
    assert main(["params", "push", str(backup), "--instance", str(n)]) == 0
    with r.lock:
        assert r.server.params()["MC_ROLLRATE_P"].value == pytest.approx(0.15, rel=1e-7)


def test_set_a_rejected_value_rolls_back(tmp_path, loop_instance, capsys):
    with vehicle(gcs_port=14550 + loop_instance, reject_sets=["MC_PITCHRATE_P"]) as r:
        before = snapshot_raw(r)
        assert main(["params", "set", "--instance", str(loop_instance), "MC_ROLLRATE_P", "0.2",
                     "MC_PITCHRATE_P", "0.3", "--backup-dir", str(tmp_path)]) == 1
        assert snapshot_raw(r) == before
    assert "rolled back" in capsys.readouterr().err


@pytest.mark.parametrize("words, message", [
    (["MC_ROLL_P"], "1 word(s); expected NAME VALUE pairs"),
    (["NOT_A_PARAM", "1"], "not on the vehicle: NOT_A_PARAM; nothing sent"),
    (["SYS_AUTOSTART", "0.5"], "SYS_AUTOSTART '0.5': expected an integer (INT32 on the vehicle)"),
    (["MC_ROLL_P", "fast"], "MC_ROLL_P 'fast': expected a number (REAL32 on the vehicle)"),
    (["MC_ROLL_P", "1", "MC_ROLL_P", "2"], "MC_ROLL_P: given twice"),
])
def test_set_bad_input_sends_nothing(at_instance, tmp_path, capsys, words, message):
    n, r = at_instance
    before = snapshot_raw(r)
    assert main(["params", "set", "--instance", str(n), *words, "--backup-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tricopter-gcs: error: ") and message in err and len(err.splitlines()) == 1
    assert snapshot_raw(r) == before and r.received.get("PARAM_SET", 0) == 0
    assert not list(tmp_path.iterdir())


def test_diff_changed_only_lists_what_a_push_would_change(at_instance, tmp_path, capsys):
    n, r = at_instance
    f = tmp_path / "mine.params"
    f.write_text("1\t1\tMC_ROLL_P\t6.5\t9\n1\t1\tMC_ROLLRATE_P\t0.17\t9\n1\t1\tNEW_ONE\t3\t6\n")
    assert main(["params", "diff", "vehicle", str(f), "--instance", str(n), "--changed-only"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[:2] == ["changed        MC_ROLLRATE_P    0.15 -> 0.17", "only in B      NEW_ONE          3"]
    assert out[2].startswith("1 changed, 0 only in A (vehicle), 1 only in B") and out[2].endswith("1 equal")
    assert len(out) == 3
    # without the flag, the vehicle's other parameters are listed too
    assert main(["params", "diff", "vehicle", str(f), "--instance", str(n)]) == 0
    assert sum(ln.startswith("only in A") for ln in capsys.readouterr().out.splitlines()) == r.server.param_count - 2


def test_waiting_for_a_heartbeat_says_so(loop_instance, capsys):
    assert main(["params", "show", "MC_ROLL_P", "--instance", str(loop_instance),
                 "--heartbeat-timeout-s", "1.6"]) == 3
    err = capsys.readouterr().err.splitlines()
    url = f"udpin:127.0.0.1:{14550 + loop_instance}"
    assert err[0] == f"waiting for a heartbeat on {url} (up to 1.6 s)..."
    assert err[1] == f"tricopter-gcs: error: {url}: no heartbeat from vehicle within 1.6 s"


def test_url_and_instance_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as e:
        main(["params", "show", "X", "--url", "udpin:127.0.0.1:1", "--instance", "3"])
    assert e.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
