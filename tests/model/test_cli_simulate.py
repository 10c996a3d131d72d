"""`tricopter-gcs simulate` end to end: JSON contract, files, errors."""
from __future__ import annotations

import json
import math

import pytest

from tricopter_gcs.cli.main import main

REQUIRED = ("gain_set", "duration_s", "wall_time_s", "real_time_factor", "settling_time_s", "hover",
            "max_abs_torque_nm", "max_omega_rad_s", "claims")


def test_simulate_json_contract_and_files(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in REQUIRED:
        assert k in d, k
    assert d["gain_set"] == "paper" and d["duration_s"] == pytest.approx(40.0)
    assert set(d["settling_time_s"]) >= {"x", "z", "attitude"}
    h = d["hover"]
    assert len(h["omega_rad_s"]) == 3 and len(h["rotor_thrust_n"]) == 3 and "alpha_rad" in h and "u_z_n" in h
    assert len(d["claims"]) == 9 and all(set(c) == {"claim", "paper", "simulated", "verdict"} for c in d["claims"])
    tuned = d["comparison"][0]
    assert tuned["gain_set"] == "tuned"
    assert all(c["verdict"] in ("reproduced", "better") for c in tuned["claims"])
    for name in ("fig6_position.png", "fig7_attitude.png", "fig8_inputs.png", "summary.json", "fidelity.md",
                 "timeseries_paper.csv", "timeseries_tuned.csv"):
        assert (tmp_path / name).stat().st_size > 100, name
    head = (tmp_path / "timeseries_tuned.csv").read_text().splitlines()
    assert head[0].startswith("t_s,x_m,y_m,z_m") and len(head) == 4002
    assert d["real_time_factor"] > 1.0 and math.isfinite(d["real_time_factor"])


def test_simulate_gains_file_and_unknown_gains(tmp_path, capsys, paper_gains):
    g = tmp_path / "mine.toml"
    g.write_text(paper_gains.to_toml().replace('name = "paper"', 'name = "mine"'))
    assert main(["simulate", "--gains", str(g), "--compare", "none", "--no-figures", "--duration", "2",
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["gain_set"] == "mine" and d["comparison"] == []
    assert main(["simulate", "--gains", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "nope.toml: file not found" in err and not (tmp_path / "o2").exists()


def test_simulate_monte_carlo_json(tmp_path, capsys):
    assert main(["simulate", "--gains", "tuned", "--monte-carlo", "6", "--seed", "1", "--out", str(tmp_path),
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["runs"] == 6 and d["settling_time_s"]["x"]["settled"] == 6
    assert d["settling_time_s"]["x"]["p05"] <= d["settling_time_s"]["x"]["p95"]


def test_every_subcommand_has_help(capsys):
    for cmd in ("simulate", "tune", "inertia", "fit-thrust"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
        assert "usage: tricopter-gcs " + cmd in capsys.readouterr().out
