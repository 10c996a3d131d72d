"""The full tricopter analysis on a log that real PX4 v1.16.0 SITL writes when it flies the bridge
(`sitl up --autopilot px4`, the generated configuration, take-off, 20 s hold, land): PX4's actuator_motors are
thrust set-points (not ESC commands), and the nominal vehicle's residuals are small and the fitted values
agree with the vehicle file. Skips where ../shared/px4-sitl is absent."""
from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

from harness import process
from harness.instances import instance
from harness.paths import CLI, GENERATED_PARAMS, PX4_DIR
from harness.process import READY_TIMEOUT_S
from harness.px4_harness import PX4_TIMEOUT, Pilot, needs_px4
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.io import load_vehicle

pytestmark = [PX4_TIMEOUT, needs_px4, pytest.mark.px4]

#: PX4's logger profile: default set (bit 0) + "high rate" (bit 4: actuator_motors, actuator_servos and the
#: rate-loop topics at full rate, `add_high_rate_topics` in v1.16's logged_topics.cpp)
SDLOG_PROFILE_HIGH_RATE = 17


def _fly(tmp: Path, px4_params: Path | None = None) -> Path:
    rootfs = tmp / "rootfs"
    err = tmp / "sitl-up.err"
    extra = ["--px4-params", str(px4_params)] if px4_params else []
    with instance() as inst, open(err, "w") as fh:
        proc = process.start(CLI + ["sitl", "up", "--autopilot", "px4", "--px4-dir", str(PX4_DIR), "--instance",
                                    str(inst), "--speed", "max", "--rootfs", str(rootfs), *extra], cwd=tmp,
                             stdout=subprocess.DEVNULL, stderr=fh)
        try:
            process.wait_ready_line(proc, lambda: err.read_text(errors="replace"), READY_TIMEOUT_S)
            pilot = Pilot(f"udpin:127.0.0.1:{14550 + inst}")
            try:
                pilot.takeoff_hold_land(20.0)
                pilot.wait_s(2.0)
            finally:
                pilot.close()
        finally:
            process.stop(proc, signal.SIGINT, 60.0)
    logs = sorted(rootfs.glob("log/**/*.ulg"))
    assert logs, f"no PX4 log under {rootfs}/log"
    return max(logs, key=lambda p: p.stat().st_size)


@pytest.fixture(scope="module")
def px4_log(tmp_path_factory):
    """The generated configuration as it is: PX4's default logging (actuators at 10 Hz)."""
    return _fly(tmp_path_factory.mktemp("report_px4"))


@pytest.fixture(scope="module")
def px4_log_high_rate(tmp_path_factory):
    """The generated configuration with SDLOG_PROFILE 17, as the report's note tells the user to set."""
    tmp = tmp_path_factory.mktemp("report_px4_high_rate")
    params = tmp / "tuned-high-rate.params"
    text = GENERATED_PARAMS.read_text()
    params.write_text(text + f"1\t1\tSDLOG_PROFILE\t{SDLOG_PROFILE_HIGH_RATE}\t6\n")
    return _fly(tmp, params)


def test_real_px4_log_full_tricopter_analysis(px4_log):
    rep = build_report(px4_log, ReportOptions())
    print({k: (s["available"], s["reason"][:120]) for k, s in rep["sections"].items()})
    print(rep["checks"])
    print(rep["fitted"])
    assert rep["model"]["applies"], rep["model"]["reason"]
    assert rep["model"]["actuator_motors_meaning"].startswith("allocator thrust")
    assert rep["sections"]["facts"]["numbers"]["px4_version"].startswith("v1.16.0")
    h = rep["sections"]["hover"]["numbers"]
    assert abs(h["alpha_error_rad"]) < 0.01  # measured -0.0004 rad
    assert abs(h["thrust_error_rel"]) < 0.01  # measured -0.0002
    r = rep["sections"]["residuals"]["numbers"]
    # PX4's default logging writes actuator_motors at 10 Hz: the report says so and checks no angular residual
    assert r["actuator_rate_hz"] == pytest.approx(10.0, abs=1.0)
    assert not any(c["name"].startswith("residual angular") for c in rep["checks"])
    # the rows on the ground before the lift-off are left out (PX4's land detector clears "landed" during the
    # spool-up): with them, sf_z was 0.66 and 0.85 m/s^2 and kt/m 1.010 +- 0.043; without, one flight: 0.010,
    # 0.010, 0.032 m/s^2 and kt/m 0.9985 +- 0.0003
    assert r["sf_x_rms"] < 0.05 and r["sf_y_rms"] < 0.05 and r["sf_z_rms"] < 0.1
    v = load_vehicle()
    f = rep["fitted"]
    assert f["kt_over_m_scale"][0] == pytest.approx(1.0, abs=0.01)
    # at 10 Hz the angular fits are biased (one flight: Jxx +11 %, Jyy +18 %): the report keeps them out of the
    # fitted values and says why
    assert not {"jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_effectiveness"} & set(f)
    assert any("not identified (actuators at 10 Hz)" in n for n in rep["sections"]["ident"]["notes"])
    assert rep["failed"] == [], rep["failed"]


def test_real_px4_log_at_full_rate_identifies_the_inertias_and_the_servo(px4_log_high_rate):
    """With PX4 logging actuators at full rate (SDLOG_PROFILE 17) the angular accelerations are usable: the
    inertias and the tilt servo's effectiveness of the nominal vehicle come out as in the vehicle file, and
    the angular residuals are checked. Measured on two flights (2026-12-22): Jxx +3.9 / +1.6 %, Jyy +3.8 / +2.6 %,
    Jzz -2.2 / -1.1 %, servo effectiveness 1.023 / 1.011 (+- 0.020), kt/m 0.9984 +- 0.0001, angular residual RMS
    0.28-0.30 rad/s^2 per axis."""
    rep = build_report(px4_log_high_rate, ReportOptions())
    print(rep["fitted"])
    print(rep["sections"]["residuals"]["numbers"])
    assert rep["model"]["applies"], rep["model"]["reason"]
    r = rep["sections"]["residuals"]["numbers"]
    assert r["actuator_rate_hz"] == pytest.approx(250.0, rel=0.05)
    assert rep["sections"]["ident"]["numbers"]["samples"] > 4000  # about 25 s in the air at 250 Hz
    angular = [c for c in rep["checks"] if c["name"].startswith("residual angular")]
    assert len(angular) == 3 and all(c["passed"] for c in angular), angular
    assert max(r["dw_x_rms"], r["dw_y_rms"], r["dw_z_rms"]) < 1.0
    v = load_vehicle()
    f = rep["fitted"]
    assert f["kt_over_m_scale"][0] == pytest.approx(1.0, abs=0.01)
    for k in ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2"):
        assert f[k][0] == pytest.approx(getattr(v, k), rel=0.08), (k, f[k], getattr(v, k))
    assert f["servo_effectiveness"][0] == pytest.approx(1.0, abs=0.06)
    assert not rep["sections"]["servo"]["numbers"]["reversed"]
    assert rep["failed"] == [], rep["failed"]
