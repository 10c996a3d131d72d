"""The full tricopter analysis on a log that real PX4 v1.16.0 SITL writes when it flies the bridge
(`sitl up --autopilot px4`, the generated configuration, take-off, 20 s hold, land): PX4's actuator_motors are
thrust set-points (not ESC commands), and the nominal vehicle's residuals are small and the fitted values
agree with the vehicle file. Instance 30. Skips where ../shared/px4-sitl is absent."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from px4_harness import PX4_DIR, PX4_TIMEOUT, Pilot, needs_px4
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.io import load_vehicle

pytestmark = [PX4_TIMEOUT, needs_px4, pytest.mark.sitl]
INSTANCE = 30


@pytest.fixture(scope="module")
def px4_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report_px4")
    rootfs = tmp / "rootfs"
    err = tmp / "sitl-up.err"
    with open(err, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "tricopter_gcs.cli", "sitl", "up", "--autopilot", "px4",
                                 "--px4-dir", str(PX4_DIR), "--instance", str(INSTANCE), "--speed", "max",
                                 "--rootfs", str(rootfs)], cwd=tmp, stdout=subprocess.DEVNULL, stderr=fh, text=True)
        try:
            end = time.monotonic() + 240
            while "sitl up: ready" not in err.read_text(errors="replace"):
                assert proc.poll() is None and time.monotonic() < end, err.read_text()[-3000:]
                time.sleep(0.25)
            pilot = Pilot(f"udpin:127.0.0.1:{14550 + INSTANCE}")
            try:
                pilot.takeoff_hold_land(20.0)
                pilot.wait_s(2.0)
            finally:
                pilot.close()
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
    logs = sorted(rootfs.glob("log/**/*.ulg"))
    assert logs, f"no PX4 log under {rootfs}/log"
    return max(logs, key=lambda p: p.stat().st_size)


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
    # z: the thrust changes between the 10 Hz actuator samples; measured 0.66 and 0.85 m/s^2 in two flights
    assert r["sf_x_rms"] < 0.05 and r["sf_y_rms"] < 0.3 and r["sf_z_rms"] < 1.0
    v = load_vehicle()
    f = rep["fitted"]
    assert f["kt_over_m_scale"][0] == pytest.approx(1.0, abs=0.03)  # measured 1.010 +- 0.043
    # at 10 Hz the angular fits are not trustworthy (measured Jyy 0.0051 +- 0.0004 against 0.00271 once the plant
    # had real ground contact; 0.0027 before): the report keeps them out of the fitted values and says why
    assert not {"jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_effectiveness"} & set(f)
    assert any("not identified (actuators at 10 Hz)" in n for n in rep["sections"]["ident"]["notes"])
