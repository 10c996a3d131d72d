"""`tricopter-gcs report` on every real ULog in ../shared/data/ulog: a report without a traceback, sections
that do not apply say why, numbers checked against what the logs contain; exit codes 0/1/2."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tricopter_gcs.analysis.report import ReportOptions, build_report, report_one
from tricopter_gcs.analysis.ulog_loader import load_ulog
from harness.paths import ULOG

LOGS = sorted(ULOG.glob("*.ulg")) if ULOG.is_dir() else []
needs_logs = pytest.mark.skipif(not LOGS, reason=f"{ULOG} not present (shared real ULogs)")


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "report", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def reports():
    return {p.name: build_report(p, ReportOptions()) for p in LOGS}


@needs_logs
def test_every_shared_log_reports_and_model_sections_say_why(reports):
    assert len(reports) == 13
    for name, rep in reports.items():
        for sid, s in rep["sections"].items():
            assert "analysis failed" not in s["reason"], (name, sid, s["reason"])
            if not s["available"]:
                assert len(s["reason"]) > 20, (name, sid)
        assert not rep["model"]["applies"], name  # no tricopter among them
        assert rep["sections"]["hover"]["reason"].startswith("not a single-tilt tricopter"), name
        json.dumps(rep)  # JSON-able


@needs_logs
def test_facts_match_the_logs(reports):
    f = {k: r["sections"]["facts"]["numbers"] for k, r in reports.items()}
    assert f["frrs_gps_interference.ulg"]["px4_version"] == "v1.16.0"
    assert f["auterion_quadrotor_local.ulg"]["airframe"] == 4001
    assert f["fsyr_octo_log_123_2024-3-1-14-47-02.ulg"]["airframe"] == 12001
    assert f["frrs_ekf_selector_whipsaw.ulg"]["vehicle_type"] == "fixed wing"
    assert f["pyulog_sample.ulg"]["ulog_format_version"] == 0
    assert f["pyulog_sample.ulg"]["dropouts"] == 4
    assert not f["pyulog_sample.ulg"]["complete"]
    assert f["pyulog_sample_appended_multiple.ulg"]["appended_data"]
    assert abs(f["auterion_quadrotor_local.ulg"]["duration_s"] - 92.54) < 0.01


@needs_logs
def test_missing_topics_named_with_logging_hint(reports):
    w = reports["frrs_ekf_selector_whipsaw.ulg"]["sections"]
    assert not w["actuators"]["available"] and "actuator_motors" in w["actuators"]["reason"]
    assert not w["vibration"]["available"] and "sensor_combined" in w["vibration"]["reason"]
    ind = reports["auterion_quadrotor_local.ulg"]["sections"]["indoor"]
    assert not ind["available"] and "optical-flow" in ind["reason"]
    # the motor-failure log has a downward LidarLite: the indoor section shows the range finder
    mf = reports["frrs_motor_failure.ulg"]["sections"]["indoor"]
    assert mf["available"] and mf["numbers"]["range_max_m"] > 1.0


@needs_logs
def test_tracking_numbers_are_the_rms_of_the_logged_error(reports):
    """Recompute the roll-rate RMS of one log directly from the topics (armed samples)."""
    d = load_ulog(ULOG / "frrs_gps_interference.ulg")
    sp = d.topics["vehicle_rates_setpoint"]
    av = d.topics["vehicle_angular_velocity"]
    vs = d.topics["vehicle_status"]
    armed = np.asarray(vs["arming_state"])[np.clip(np.searchsorted(vs["t_s"], sp["t_s"], side="right") - 1, 0, None)] == 2
    meas = np.interp(sp["t_s"], av["t_s"], av["xyz[0]"])
    e = (meas - sp["roll"])[armed & (sp["t_s"] >= av["t_s"][0]) & (sp["t_s"] <= av["t_s"][-1])]
    got = reports["frrs_gps_interference.ulg"]["sections"]["tracking"]["numbers"]["rates_p_rms"]
    assert got == pytest.approx(float(np.sqrt(np.mean(e ** 2))), rel=1e-3)
    assert 0.0 < got < 1.0


@needs_logs
def test_actuator_headroom_is_one_minus_the_largest_output(reports):
    """The brownout log flies on actuator_motors; the saturation time is the armed time within 1 % of 1."""
    d = load_ulog(ULOG / "frrs_battery_brownout.ulg")
    am = d.topics["actuator_motors"]
    rep = reports["frrs_battery_brownout.ulg"]["sections"]["actuators"]
    assert rep["numbers"]["source"] == "actuator_motors"
    u = np.asarray(am["control[0]"], dtype=float)
    assert rep["numbers"]["motor1_headroom"] == pytest.approx(1.0 - np.nanmax(u[np.isfinite(u)]), abs=0.02)


@needs_logs
def test_vibration_peak_is_the_psd_maximum(reports):
    v = reports["pyulog_sample_px4_events.ulg"]["sections"]["vibration"]
    assert v["available"] and 0 < v["numbers"]["accel_z_peak_hz"] <= v["numbers"]["nyquist_hz"]


@needs_logs
def test_cli_one_log_json_and_files(tmp_path):
    log = ULOG / "roboto_test_v1.12.3_fmuv5.ulg"
    r = _cli(str(log), "--out", str(tmp_path), "--json", "--csv", cwd=tmp_path)
    # armed with 4 % battery: PX4 v1.12's battery warning EMERGENCY ("Dangerous battery level!, please land!")
    # from 0.14 s, a PX4 failsafe: the report is written and exits 1
    assert r.returncode == 1, r.stderr
    rep = json.loads(r.stdout)
    assert rep["verdict"] == "INCIDENT: PX4 failsafe at 0.14 s"
    assert rep["name"] == log.name
    stem = log.stem
    for ext in (".html", ".md", ".report.json", ".csv"):
        assert (tmp_path / f"{stem}{ext}").stat().st_size > 100
    import pandas as pd

    df = pd.read_csv(tmp_path / f"{stem}.csv")
    assert df["t_s"].iloc[0] == 0.0 and abs(df["t_s"].diff().median() - 0.02) < 1e-9
    assert "vehicle_attitude.q[0]" in df.columns
    md = (tmp_path / f"{stem}.md").read_text()
    assert "## Hover trim" in md and "not a single-tilt tricopter" in md


@needs_logs
def test_params_file_difference_is_listed(tmp_path):
    """--params: the log's value against the file's (one changed value, one absent from the log)."""
    d = load_ulog(ULOG / "frrs_gps_interference.ulg")
    v = d.initial_parameters["MPC_XY_P"]
    f = tmp_path / "meant.params"
    f.write_text(f"1\t1\tMPC_XY_P\t{v + 0.5}\t9\n1\t1\tTRI_NOT_THERE\t3\t6\n"
                 f"1\t1\tMPC_Z_P\t{d.initial_parameters['MPC_Z_P']}\t9\n")
    rep = build_report(ULOG / "frrs_gps_interference.ulg", ReportOptions(params=str(f)))
    p = rep["sections"]["params"]
    assert p["numbers"]["differs_from_file"] == 2
    rows = {r[0]: r for r in p["tables"][-1]["rows"]}
    assert rows["MPC_XY_P"][3] == "differs" and rows["TRI_NOT_THERE"][3] == "not on the vehicle"


def test_unreadable_inputs_exit_2_one_line(tmp_path):
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"not a ulog file at all" * 10)
    for path, words in ((empty, "empty file"), (junk, "not a readable ULog"), (tmp_path / "nope.ulg", "no such")):
        r = _cli(str(path), "--out", str(tmp_path / "o"), cwd=tmp_path)
        assert r.returncode == 2, (path, r.stderr)
        assert r.stderr.count("\n") == 1 and words in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()  # nothing written


@needs_logs
def test_bad_thresholds_file_exit_2(tmp_path):
    t = tmp_path / "t.toml"
    t.write_text("[hover]\ntilt_error_rad = -1\n")
    r = _cli(str(LOGS[0]), "--out", str(tmp_path), "--thresholds", str(t), cwd=tmp_path)
    assert r.returncode == 2 and "hover.tilt_error_rad" in r.stderr and "Traceback" not in r.stderr


@needs_logs
def test_batch_index_and_parallel_results_equal_serial(tmp_path):
    from tricopter_gcs.analysis.report import run_batch

    few = [str(ULOG / n) for n in ("roboto_test_v1.12.3_fmuv5.ulg", "pyulog_sample_appended_multiple.ulg",
                                   "frrs_ekf_selector_whipsaw.ulg")]
    opts = ReportOptions(out=str(tmp_path), formats=("json", "md"))
    par = run_batch(few, opts, workers=2)
    ser = [report_one(p, ReportOptions(formats=("json",))) for p in few]
    # roboto: battery EMERGENCY while armed (test above); whipsaw: accel vibration in Flight Review's red band
    assert [r.exit_code for r in par] == [1, 0, 1]
    assert [r.summary for r in par] == [r.summary for r in ser]
    idx = (tmp_path / "index.md").read_text()
    assert all(Path(p).name in idx for p in few)
