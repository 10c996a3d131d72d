"""Crash and failsafe verdicts (`analysis.incidents`, through `build_report` and the CLI) on ULog flights
written in the test with the project's encoder (harness.synth_flight) and on the shared real PX4 logs
that contain a crash or a failsafe (skipped with the reason when ../shared/data is absent).

Every limit is tried both ways and at the limit itself: the limit passes (PX4's failure detector trips on
``|roll| > FD_FAIL_R``), the next float beyond it fails."""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from harness.paths import CLI, env
from harness.synth_flight import deg, hop, write_flight
from tricopter_gcs.analysis.incidents import incidents
from tricopter_gcs.analysis.report import ReportOptions, build_report, load_thresholds, verdict
from tricopter_gcs.analysis.ulog_loader import load_ulog
from harness.paths import REPO

SHARED = REPO.parent / "shared" / "data" / "ulog"


def _checks(path, limits=None):
    s, checks = incidents(load_ulog(path), limits)
    return s, {c["name"]: c for c in checks}


def _clean(tmp_path, **kw):
    z, landed = hop()
    return write_flight(tmp_path / "clean.ulg", 10.0, z=z, landed=landed, **kw)


def test_clean_flight_passes_every_incident_check(tmp_path):
    s, c = _checks(_clean(tmp_path))
    assert set(c) == {"ends upright", "roll within FD_FAIL_R (PX4 attitude failure)",
                      "pitch within FD_FAIL_P (PX4 attitude failure)", "touchdown speed", "no PX4 failsafe"}
    assert all(x["passed"] for x in c.values()), c
    assert c["touchdown speed"]["value"] == pytest.approx(0.7, abs=1e-3)
    assert s["events"] == []
    rep = build_report(tmp_path / "clean.ulg", ReportOptions())
    assert rep["verdict"] == f"ok: all {len(rep['checks'])} checks passed"


def _flip(t_flip: float, to_deg: float):
    return lambda t: 0.0 if t < t_flip else deg(to_deg)


@pytest.mark.parametrize("end_deg,kind", [(180.0, "inverted"), (95.0, "tipped over")])
def test_a_flight_that_ends_upset_fails_with_its_time(tmp_path, end_deg, kind):
    z, landed = hop()
    p = write_flight(tmp_path / "upset.ulg", 10.0, z=z, landed=landed, roll=_flip(8.6, end_deg), armed=lambda t: t < 9.0)
    s, c = _checks(p)
    e = c["ends upright"]
    assert not e["passed"] and e["value"] == pytest.approx(end_deg, abs=0.01)
    assert e["t_s"] == pytest.approx(8.6, abs=1e-6) and e["incident"] == f"ends {kind}"
    # the verdict names it first, with the time; the CLI exits 1 and says it on the first line of the page
    out = tmp_path / "out"
    r = subprocess.run(CLI + ["report", str(p), "--out", str(out)], capture_output=True, text=True, env=env())
    assert r.returncode == 1, r.stderr
    # (armed and past 60 deg for 0.4 s, it is also PX4's attitude failure, 0.3 s after the flip)
    said = f"INCIDENT: ends {kind} at 8.60 s; attitude failure (roll) at 8.90 s"
    assert r.stdout.splitlines()[0] == f"{p}: {said}"
    md = (out / "upset.md").read_text().splitlines()[0]
    assert md == f"# Flight report: upset.ulg: {said}"


def test_end_tilt_at_the_limit_passes_and_beyond_fails(tmp_path):
    z, landed = hop()
    p = write_flight(tmp_path / "tilted.ulg", 10.0, z=z, landed=landed, roll=_flip(8.6, 70.0), armed=lambda t: t < 9.0)
    value = _checks(p)[1]["ends upright"]["value"]  # float32 quaternion: about 70 deg
    assert value == pytest.approx(70.0, abs=1e-3)
    assert _checks(p, {"end_tilt_deg": value})[1]["ends upright"]["passed"]
    assert not _checks(p, {"end_tilt_deg": math.nextafter(value, 0.0)})[1]["ends upright"]["passed"]
    assert _checks(p)[1]["ends upright"]["passed"] is False  # the built-in 60 deg
    assert load_thresholds()["crash"]["end_tilt_deg"] == 60.0


def test_touchdown_speed_both_ways_and_at_the_limit(tmp_path):
    z, landed = hop(speed_m_s=3.0, t_down=8.0)
    p = write_flight(tmp_path / "hard.ulg", 10.0, z=z, landed=landed)
    c = _checks(p)[1]["touchdown speed"]
    assert not c["passed"] and c["value"] == pytest.approx(3.0, abs=1e-3) and c["incident"] == "hit the ground at 3.0 m/s"
    # the first contact: by height, the first sample within 0.1 m of the ground (z = -0.04 m at 8.32 s; the
    # land detector says so at 8.44 s)
    assert c["t_s"] == pytest.approx(8.32, abs=1e-6)
    v = c["value"]
    assert _checks(p, {"touchdown_speed_m_s": v})[1]["touchdown speed"]["passed"]
    assert not _checks(p, {"touchdown_speed_m_s": math.nextafter(v, 0.0)})[1]["touchdown speed"]["passed"]


def test_touchdown_without_a_land_detector_contact_is_found_by_height(tmp_path):
    """A fall the land detector never reported (it still says 'in the air' at the end)."""
    z, _ = hop(speed_m_s=2.5, t_down=8.0)
    p = write_flight(tmp_path / "fall.ulg", 10.0, z=z, landed=lambda t: t <= 1.0)
    c = _checks(p)[1]["touchdown speed"]
    assert not c["passed"] and c["value"] == pytest.approx(2.5, abs=1e-3)


def _roll_pulse(t0: float, dur: float, to_deg: float):
    return lambda t: deg(to_deg) if t0 <= t < t0 + dur else 0.0


def test_attitude_failure_follows_px4s_rule(tmp_path):
    z, landed = hop()
    name = "roll within FD_FAIL_R (PX4 attitude failure)"
    # 70 deg for 0.5 s > FD_FAIL_R 60 for FD_FAIL_R_TTRI 0.3 s: fails at onset + 0.3 s
    p = write_flight(tmp_path / "a.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, 70.0))
    c = _checks(p)[1][name]
    assert not c["passed"] and c["t_s"] == pytest.approx(4.3, abs=1e-6) and c["incident"] == "attitude failure (roll)"
    # shorter than FD_FAIL_R_TTRI: passes, although above the angle
    p = write_flight(tmp_path / "b.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.2, 70.0))
    c = _checks(p)[1][name]
    assert c["passed"] and c["value"] > 60.0
    # the log's own FD_FAIL_R (80 deg) and FD_FAIL_R_TTRI (0.1 s) are used
    p = write_flight(tmp_path / "c.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, 70.0),
                     params=[("FD_FAIL_R", 80, True)])
    assert _checks(p)[1][name]["passed"]
    p = write_flight(tmp_path / "d.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.2, 70.0),
                     params=[("FD_FAIL_R_TTRI", 0.1, False)])
    assert _checks(p)[1][name]["t_s"] == pytest.approx(4.1, abs=1e-6)
    # a change in flight counts from when it arrived: 45 deg from 3 s, a 50 deg roll at 4 s fails
    p = write_flight(tmp_path / "e.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, 50.0),
                     params=[("FD_FAIL_R", 60, True)], changes=[(3.0, "FD_FAIL_R", 45, True)])
    c = _checks(p)[1][name]
    assert not c["passed"] and c["t_s"] == pytest.approx(4.3, abs=1e-6)
    # the pitch rule is the pitch's own
    p = write_flight(tmp_path / "f.ulg", 10.0, z=z, landed=landed, pitch=_roll_pulse(4.0, 0.5, 65.0))
    cs = _checks(p)[1]
    assert not cs["pitch within FD_FAIL_P (PX4 attitude failure)"]["passed"] and cs[name]["passed"]
    # FD_FAIL_R = 0 switches PX4's check off, and this one
    p = write_flight(tmp_path / "g.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, 70.0),
                     params=[("FD_FAIL_R", 0, True)])
    s, cs = _checks(p)
    assert name not in cs and any("FD_FAIL_R = 0" in x for x in s["notes"])


def test_attitude_limit_at_the_angle_passes_and_beyond_fails(tmp_path):
    """PX4 trips on |roll| > FD_FAIL_R: a roll at exactly the angle passes."""
    z, landed = hop()
    p = write_flight(tmp_path / "a.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, 45.0),
                     params=[("FD_FAIL_R", 45, True)])
    c = _checks(p)[1]["roll within FD_FAIL_R (PX4 attitude failure)"]
    peak = c["value"]
    assert peak == pytest.approx(45.0, abs=1e-3)
    # the float32 quaternion gives 45 deg to about 1e-5: the rule is on the logged value, so nudge the angle
    for angle, ok in ((45.0 - 1e-3, True), (45.0 + 1e-3, False)):
        p = write_flight(tmp_path / "b.ulg", 10.0, z=z, landed=landed, roll=_roll_pulse(4.0, 0.5, angle),
                         params=[("FD_FAIL_R", 45, True)])
        assert _checks(p)[1]["roll within FD_FAIL_R (PX4 attitude failure)"]["passed"] is ok, angle


def test_failsafe_while_armed_fails_with_its_time_and_not_when_disarmed(tmp_path):
    z, landed = hop()
    p = write_flight(tmp_path / "fs.ulg", 10.0, z=z, landed=landed, failsafe=lambda t: 5.0 <= t < 6.0)
    c = _checks(p)[1]["no PX4 failsafe"]
    assert not c["passed"] and c["t_s"] == pytest.approx(5.0, abs=1e-6) and c["value"] == 1.0
    # the same flag on the ground before arming is a pre-flight condition, not an in-flight failsafe
    p = write_flight(tmp_path / "pre.ulg", 10.0, z=z, landed=landed, failsafe=lambda t: t < 0.5,
                     armed=lambda t: t >= 0.8)
    assert _checks(p)[1]["no PX4 failsafe"]["passed"]
    # termination counts as a failsafe
    p = write_flight(tmp_path / "term.ulg", 10.0, z=z, landed=landed, nav=lambda t: 13 if t >= 6.0 else 2)
    c = _checks(p)[1]["no PX4 failsafe"]
    assert not c["passed"] and c["t_s"] == pytest.approx(6.0, abs=1e-6)


def test_verdict_orders_incidents_by_time_then_the_model_checks():
    checks = [
        {"name": "hover tilt error", "passed": False},
        {"name": "no PX4 failsafe", "passed": False, "t_s": 5.0, "incident": "PX4 failsafe"},
        {"name": "ends upright", "passed": False, "t_s": 3.25, "incident": "ends inverted"},
        {"name": "touchdown speed", "passed": True, "t_s": 1.0, "incident": ""},
    ]
    assert verdict(checks) == ("INCIDENT: ends inverted at 3.25 s; PX4 failsafe at 5.00 s; "
                               "1 model check failed (hover tilt error)")
    assert verdict([{"name": "x", "passed": True}]) == "ok: all 1 checks passed"
    assert verdict([checks[0]]) == "FAILED: 1 model check failed (hover tilt error)"


# ------------------------------------------------------------------ the shared real PX4 logs
def _shared(name):
    p = SHARED / name
    if not p.is_file():
        pytest.skip(f"{p} not present (the shared real PX4 logs live in ../shared/data/ulog)")
    return p


def test_ekf_failure_log_is_an_attitude_failure_and_a_failsafe():
    """PX4 v1.15: the vehicle rolled past 110 deg at 68 s; PX4's failure detector flagged roll at 68.14 s and
    said "Failsafe activated" at 68.15 s."""
    p = _shared("frrs_ekf_failure.ulg")
    s, c = _checks(p)
    roll = c["roll within FD_FAIL_R (PX4 attitude failure)"]
    assert not roll["passed"] and roll["value"] == pytest.approx(112.8, abs=0.1)
    assert roll["t_s"] == pytest.approx(68.148, abs=0.01)
    fs = c["no PX4 failsafe"]
    assert not fs["passed"] and fs["t_s"] == pytest.approx(68.136, abs=0.005)
    assert "failure detector: roll" in fs["detail"] and "Failsafe activated" in fs["detail"]
    assert c["ends upright"]["passed"] and c["touchdown speed"]["passed"]
    rep = build_report(p, ReportOptions())
    # and its IMU 0 vibrates in Flight Review's red band (analysis.vibration; 471 accelerometer clippings)
    assert rep["verdict"] == ("INCIDENT: PX4 failsafe at 68.14 s; attitude failure (roll) at 68.15 s; high vibration: "
                              "accel vibration metric (95 % in the air) 19 m/s^2 > 9.81")
    from tricopter_gcs.analysis.render import markdown

    # the one-line summary under the verdict: modes, max tilt, touchdown, failsafe evidence
    assert markdown(rep).splitlines()[2] == ("- flight: modes MANUAL -> POSCTL; max tilt 112 deg; touchdown 0.96 m/s; "
                                             "PX4 failsafe events 2")


def test_battery_brownout_log_is_a_flight_without_a_measured_battery():
    """PX4 v1.15.1: battery_status says connected = false and at most 0.13 V for the whole flight (the 5 V
    rail is fine): PX4 raised no warning because it measured no battery."""
    p = _shared("frrs_battery_brownout.ulg")
    s, c = _checks(p)
    b = c["battery measured while armed"]
    assert not b["passed"] and b["value"] == pytest.approx(0.133, abs=0.001) and b["incident"] == "battery not measured"
    assert [n for n, x in c.items() if not x["passed"]] == ["battery measured while armed"]


def test_motor_failure_log_shows_no_crash_and_says_what_it_shows():
    """PX4 v1.9 mission: roll and pitch swing to 25-28 deg at 17-26 s, RTL from 22.1 s, a 0.65 m/s
    touchdown upright; all four ESCs report speed to the end and no failsafe flag is set. The data hold no
    crash, so the report says the incident checks passed and gives the figures (the file's name is the
    fixture's, not a reading of the data)."""
    p = _shared("frrs_motor_failure.ulg")
    s, c = _checks(p)
    assert all(x["passed"] for x in c.values()), c
    n = s["numbers"]
    assert n["max_tilt_deg"] == pytest.approx(32.7, abs=0.1) and n["end_tilt_deg"] < 2.0
    assert n["touchdown_speed_m_s"] == pytest.approx(0.648, abs=0.002)


def test_batch_index_names_each_incident_and_exits_1(tmp_path):
    logs = [_shared(n) for n in ("frrs_ekf_failure.ulg", "frrs_battery_brownout.ulg", "frrs_motor_failure.ulg")]
    r = subprocess.run(CLI + ["report", *map(str, logs), "--out", str(tmp_path), "--workers", "1", "--json"],
                       capture_output=True, text=True, env=env())
    assert r.returncode == 1, r.stderr
    rows = {x["path"].rsplit("/", 1)[-1]: x for x in json.loads(r.stdout)["logs"]}
    assert rows["frrs_ekf_failure.ulg"]["summary"]["verdict"].startswith("INCIDENT: PX4 failsafe at 68.14 s")
    assert rows["frrs_battery_brownout.ulg"]["summary"]["verdict"].startswith("INCIDENT: battery not measured")
    assert rows["frrs_motor_failure.ulg"]["exit_code"] == 0
    idx = (tmp_path / "index.md").read_text()
    assert "INCIDENT: PX4 failsafe at 68.14 s; attitude failure (roll) at 68.15 s" in idx
    assert "INCIDENT: battery not measured at 0.05 s" in idx


def test_a_bench_log_that_never_armed_does_not_tip_over(tmp_path):
    """Held on its side on the bench (a calibration), never armed: no crash."""
    p = write_flight(tmp_path / "bench.ulg", 5.0, roll=deg(90.0), armed=False, landed=True)
    s, c = _checks(p)
    assert c["ends upright"]["passed"] and s["numbers"]["end_tilt_deg"] == pytest.approx(90.0, abs=0.01)
    assert c["no PX4 failsafe"]["passed"]
