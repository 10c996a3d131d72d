"""`vehicle show` gives the built-in vehicle file byte for byte; `vehicle check` validates and summarises."""
from __future__ import annotations

import json
import subprocess

import pytest

from harness.paths import CLI, REPO, env
from tricopter_gcs.cli.main import main


def test_show_prints_the_shipped_file_and_check_accepts_it(tmp_path):
    shipped = (REPO / "tricopter_gcs" / "vehicles" / "paper.toml").read_bytes()
    p = subprocess.run(CLI + ["vehicle", "show"], cwd=tmp_path, env=env(), capture_output=True, timeout=60)
    assert p.returncode == 0 and p.stdout == shipped and p.stderr == b""
    (tmp_path / "my.toml").write_bytes(p.stdout)
    c = subprocess.run(CLI + ["vehicle", "check", "my.toml"], cwd=tmp_path, env=env(), capture_output=True,
                       text=True, timeout=60)
    assert c.returncode == 0 and c.stderr == ""
    lines = c.stdout.splitlines()
    assert lines[0] == "my.toml: ok, vehicle 'abara-single-tilt-tricopter'"
    assert lines[1] == "  mass 0.739 kg, weight 7.242 N, arm 0.1625 m"  # 0.739 kg x 9.8 m/s^2 (the paper's g)


def test_check_json_hover_thrust_adds_up_to_the_weight(capsys):
    assert main(["vehicle", "check", "paper", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is True and d["mass_kg"] == 0.739
    # the rotors' thrust (tail tilted, vehicle rolled) carries the weight
    assert 7.242 < sum(d["hover_rotor_thrust_n"]) < 7.242 * 1.05
    assert d["thrust_to_weight"] == pytest.approx(3 * 1.591e-6 * 1639.0 ** 2 / (0.739 * 9.8), rel=1e-9)


def test_check_a_heavier_vehicle_changes_the_summary(tmp_path, capsys):
    text = (REPO / "tricopter_gcs" / "vehicles" / "paper.toml").read_text()
    f = tmp_path / "heavy.toml"
    f.write_text(text.replace("mass_kg = 0.739 ", "mass_kg = 1.1   "))
    assert main(["vehicle", "check", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mass_kg"] == 1.1


@pytest.mark.parametrize("edit, message", [
    (("mass_kg = 0.739 ", 'mass_kg = "x" '), "key 'body.mass_kg' must be a number, got 'x'"),
    (("[rotor]", "[rotor\n"), "heavy.toml"),
])
def test_check_a_bad_file_is_one_line_exit_2(tmp_path, capsys, edit, message):
    text = (REPO / "tricopter_gcs" / "vehicles" / "paper.toml").read_text()
    f = tmp_path / "heavy.toml"
    f.write_text(text.replace(*edit))
    assert main(["vehicle", "check", str(f)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and len(cap.err.splitlines()) == 1 and message in cap.err


def test_show_an_unknown_name_is_bad_input(capsys):
    assert main(["vehicle", "show", "nope"]) == 2
    assert "vehicle 'nope': not built in (built in: paper)" in capsys.readouterr().err
