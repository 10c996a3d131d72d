"""Unknown names in a pushed file (issue 27): a name neither on the vehicle nor a known PX4 v1.16 parameter is
listed, nothing is sent, exit 1, unless --skip-unknown; PWM output-driver names a SITL build lacks are their own
explained class, not unknown."""
from __future__ import annotations

from harness.param_vehicle import snapshot_raw, vehicle
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.cli.main import main

ROWS = "1\t1\tMC_ROLL_P\t7.5\t9\n1\t1\tNOT_A_PARAM\t1\t6\n1\t1\tMC_PICH_P\t7.5\t9\n"


def test_unknown_names_listed_nothing_sent_exit_1(tmp_path, capsys):
    f = tmp_path / "typo.params"
    f.write_text(ROWS)
    with vehicle() as r:
        before = snapshot_raw(r)
        assert main(["params", "push", str(f), "--url", r.url]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1] == ("tricopter-gcs: error: 2 name(s) are neither on the vehicle nor known PX4 parameters: "
                           "MC_PICH_P, NOT_A_PARAM; nothing sent (check the spelling, or use --skip-unknown to push "
                           "the rest)")
        assert r.received.get("PARAM_SET", 0) == 0 and snapshot_raw(r) == before
        assert not list(tmp_path.glob("params-backup-*"))  # no backup either: nothing was about to change


def test_only_a_misspelt_name_is_not_nothing_to_do(tmp_path, capsys):
    f = tmp_path / "one.params"
    f.write_text("1\t1\tNOT_A_PARAM\t1\t6\n")
    with vehicle() as r:
        assert main(["params", "push", str(f), "--url", r.url]) == 1
        assert "NOT_A_PARAM; nothing sent" in capsys.readouterr().err


def test_skip_unknown_pushes_the_rest(tmp_path, capsys):
    f = tmp_path / "typo.params"
    f.write_text(ROWS)
    with vehicle() as r:
        assert main(["params", "push", str(f), "--url", r.url, "--skip-unknown"]) == 0
        cap = capsys.readouterr()
        assert "warning: 2 name(s) neither on the vehicle nor known PX4 parameters, skipped: MC_PICH_P, " \
               "NOT_A_PARAM" in cap.err
        assert cap.out.startswith("pushed and verified 1 parameters") and r.server.value("MC_ROLL_P") == 7.5
        assert r.sets_of == {"MC_ROLL_P": 1}


def test_pwm_driver_names_a_sitl_target_lacks_are_explained_not_unknown(tmp_path, capsys):
    f = tmp_path / "pwm.params"
    f.write_text("1\t1\tMC_ROLL_P\t7.5\t9\n1\t1\tPWM_MAIN_MIN1\t1100\t6\n1\t1\tPWM_MAIN_TIM2\t50\t6\n")
    sitl = {n: p for n, p in default_px4_params().items() if not n.startswith(("PWM_MAIN_MIN", "PWM_MAIN_TIM"))}
    with vehicle(params=sitl) as r:
        assert main(["params", "push", str(f), "--url", r.url]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0].startswith("pushed and verified 1 parameters")
        assert ("hardware PWM output parameter this vehicle lacks (a SITL build has no PWM driver), not set: "
                "PWM_MAIN_MIN1, PWM_MAIN_TIM2") in out
