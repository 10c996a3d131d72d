"""Parameters as flown: the log's parameter changes (ULog 'P' messages in the data section, pyulog's
changed_parameters) applied when they happen. A log that boots on PX4's quadrotor defaults and receives the
tricopter configuration 0.19 s later is read as the tricopter; the changes are listed with their time and
when they happened (before take-off, in flight, after landing); a change in flight is said so; PX4's
attitude-failure limit follows a change in flight. Logs written in the test with the project's ULog
encoder (harness.synth_flight)."""
from __future__ import annotations

import pytest

from harness.synth_flight import START_US, deg, hop, write_flight
from tricopter_gcs.analysis import flight_data
from tricopter_gcs.analysis.base import as_flown, param_at, parameter_changes
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.analysis.ulog_loader import load_ulog

QUAD_BOOT = [("MAV_TYPE", 2, True), ("SYS_AUTOSTART", 10016, True), ("CA_AIRFRAME", 0, True),
             ("CA_ROTOR_COUNT", 4, True), ("CA_SV_TL_COUNT", 0, True), ("MPC_XY_VEL_MAX", 12.0, False)]
TRI_CONFIG = [(0.19, "MAV_TYPE", 15, True), (0.19, "SYS_AUTOSTART", 14001, True), (0.19, "CA_AIRFRAME", 8, True),
              (0.19, "CA_ROTOR_COUNT", 3, True), (0.19, "CA_SV_TL_COUNT", 1, True)]
# in flight (airborne 1.0-8.53 s), a no-op (same value), and one after the landing
LATER = [(5.0, "MPC_XY_VEL_MAX", 2.0, False), (6.0, "CA_ROTOR_COUNT", 3, True), (9.5, "MPC_XY_VEL_MAX", 12.0, False)]


@pytest.fixture
def log(tmp_path):
    z, landed = hop()
    return write_flight(tmp_path / "late_config.ulg", 10.0, z=z, landed=landed, params=QUAD_BOOT,
                        changes=TRI_CONFIG + LATER)


def test_configuration_after_boot_is_read_as_the_tricopter(log):
    d = load_ulog(log)
    # read at boot alone it is airframe 10016's quadrotor
    ok, why = flight_data.tricopter_applies(d)
    assert not ok and why.startswith("not a single-tilt tricopter (MAV_TYPE 2, airframe 10016, CA_ROTOR_COUNT 4")
    f = as_flown(d)
    assert (f.initial_parameters["MAV_TYPE"], f.initial_parameters["SYS_AUTOSTART"]) == (15, 14001)
    assert f.boot_parameters["MAV_TYPE"] == 2 and f.initial_parameters["MPC_XY_VEL_MAX"] == 12.0  # the in-flight change is not the take-off value
    ok, why = flight_data.tricopter_applies(f)
    # the tricopter now; this test log has no actuator or IMU topics, so the model says what is missing
    assert not ok and why.startswith("a tricopter, but actuator_motors, actuator_servos"), why
    rep = build_report(log, ReportOptions())
    facts = rep["sections"]["facts"]["numbers"]
    assert (facts["mav_type_name"], facts["airframe"]) == ("tricopter", 14001)
    assert rep["model"]["reason"].startswith("a tricopter, but")


def test_changes_are_listed_with_when_they_happened(log):
    d = load_ulog(log)
    ch = parameter_changes(d)
    # pyulog stamps a change with the last timestamp it read: the sample before it (0.18 s, 4.98 s, ...)
    got = [(round(c["t_s"] - START_US * 1e-6, 2), c["name"], c["old"], c["new"], c["when"]) for c in ch]
    assert got == [(0.18, "MAV_TYPE", 2, 15, "before take-off"), (0.18, "SYS_AUTOSTART", 10016, 14001, "before take-off"),
                   (0.18, "CA_AIRFRAME", 0, 8, "before take-off"), (0.18, "CA_ROTOR_COUNT", 4, 3, "before take-off"),
                   (0.18, "CA_SV_TL_COUNT", 0, 1, "before take-off"),
                   (4.98, "MPC_XY_VEL_MAX", 12.0, 2.0, "in flight"),
                   (9.48, "MPC_XY_VEL_MAX", 2.0, 12.0, "after landing")]
    rep = build_report(log, ReportOptions())
    p = rep["sections"]["params"]
    assert p["numbers"]["changed_during_log"] == 7 and p["numbers"]["changed_in_flight"] == 1
    table = next(t for t in p["tables"] if t["title"] == "Parameters changed during the log")
    assert table["columns"] == ["t [s]", "name", "from", "to", "when"]
    assert [r[1:] for r in table["rows"]] == [list(g[1:]) for g in got]
    assert any(n.startswith("MPC_XY_VEL_MAX changed in flight at 4.98 s: 12.0 -> 2.0") for n in p["notes"]), p["notes"]
    assert rep["model"]["parameters_changed_in_flight"] == ["MPC_XY_VEL_MAX 12.0 -> 2.0 at 4.98 s"]


def test_a_log_without_changes_is_left_as_it_is(tmp_path):
    z, landed = hop()
    d = load_ulog(write_flight(tmp_path / "plain.ulg", 10.0, z=z, landed=landed, params=QUAD_BOOT))
    assert as_flown(d) is d and parameter_changes(d) == []


def test_attitude_limit_follows_the_value_in_effect(tmp_path):
    z, landed = hop()
    p = write_flight(tmp_path / "fd.ulg", 10.0, z=z, landed=landed, params=[("FD_FAIL_R", 60, True)],
                     changes=[(4.0, "FD_FAIL_R", 30, True)], roll=lambda t: deg(40.0) if 3.0 <= t < 3.5 or 5.0 <= t < 5.5 else 0.0)
    d = load_ulog(p)
    t0 = START_US * 1e-6
    assert list(param_at(d, "FD_FAIL_R", [t0 + 3.0, t0 + 5.0])) == [60.0, 30.0]
    rep = build_report(p, ReportOptions())
    c = next(c for c in rep["checks"] if c["name"].startswith("roll within"))
    # the 40 deg roll at 3 s was inside the 60 deg then; the one at 5 s is beyond the 30 deg in effect
    assert not c["passed"] and c["t_s"] == pytest.approx(5.3, abs=1e-6)
