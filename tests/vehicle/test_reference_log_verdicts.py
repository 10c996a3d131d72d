"""The reference vehicle's own ULog files say what PX4's say, and the report's verdicts on them are true:

- one vehicle process flies twice: a hover test whose telemetry stops for 6 s (the vehicle's offboard-loss
  failsafe takes over, hover-test lands it when the link returns), then a clean one. The first log has its failsafe, with its time; the second has
  none (the failsafe was cleared on disarm), reads as a rotary-wing tricopter, ends disarmed and complete;
- a rear-motor failure in the hover: the vehicle falls and ends on its back or side. `sitl fault status`
  says "upset" (not "flying"), and the report of its log exits 1 with the incident on its first line.

Real loop (bridge + reference vehicle on loopback, hover-test as a subprocess)."""
from __future__ import annotations

import json
import math
import subprocess

import pytest

from harness.hover_harness import DATA, Loop, hover_test
from harness.paths import CLI, env
from sitl_bridge.vehicle.commander import Commander
from tricopter_gcs.analysis.report import ReportOptions, build_report

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them

SHORT = DATA / "hover_short.toml"


def _logs(lp: Loop) -> list:
    return sorted(lp.rootfs.glob("log/**/*.ulg"), key=lambda p: p.stat().st_mtime)


def _fault_flight(tmp, lp, inst, fault):
    proc = hover_test(tmp, inst, SHORT, "--no-plots", "--no-log", wait=False)
    lp.wait_airborne(3.0)
    if callable(fault):
        fault(lp)
    else:
        lp.control(fault)
    out_s, err = proc.communicate(timeout=240)
    return proc.returncode, out_s, err


@pytest.fixture(scope="module")
def two_flights(tmp_path_factory, module_instance):
    tmp = tmp_path_factory.mktemp("twoflights")
    with Loop(tmp, module_instance, control=True) as lp:
        rc1, out1, err1 = _fault_flight(tmp, lp, module_instance, lambda lp: lp.proxy.drop(6.0))
        rc2, out2, err2, _ = hover_test(tmp, module_instance, SHORT, "--no-plots", "--no-log")
        logs = _logs(lp)
        lp.stop()
    return {"rc": (rc1, rc2), "err": (err1, err2), "logs": logs}


def test_failsafe_flight_then_clean_flight(two_flights):
    rc1, rc2 = two_flights["rc"]
    assert rc1 == 4 and rc2 == 0, two_flights["err"][1][-3000:]
    logs = two_flights["logs"]
    assert len(logs) == 2, logs
    first, second = (build_report(p, ReportOptions()) for p in logs)
    for rep in (first, second):
        f = rep["sections"]["facts"]["numbers"]
        # PX4 v1.16's enums: vehicle_type 1 (rotary wing), arming_state 1 after the disarm
        assert (f["mav_type_name"], f["vehicle_type"]) == ("tricopter", "rotary wing"), f
        assert f["ends_armed"] is False and f["complete"] is True, rep["sections"]["facts"]["damage"]
    c1 = {c["name"]: c for c in first["checks"]}
    fs = c1["no PX4 failsafe"]
    assert not fs["passed"] and fs["incident"] == "PX4 failsafe"
    assert "vehicle_status.failsafe set" in fs["detail"], fs
    assert first["sections"]["facts"]["numbers"]["failsafes"] == 1
    # the failsafe lasts from its onset to the disarm, not to the end of every later flight
    fs_table = next(t for t in first["sections"]["facts"]["tables"] if t["title"] == "Failsafes")
    (t_on, t_off), = fs_table["rows"]
    armed = next(t for t in first["sections"]["facts"]["tables"] if t["title"] == "Armed")["rows"]
    assert t_on == pytest.approx(fs["t_s"], abs=1e-3) and t_off == pytest.approx(armed[-1][1], abs=1e-3)
    c2 = {c["name"]: c for c in second["checks"]}
    assert second["sections"]["facts"]["numbers"]["failsafes"] == 0
    assert all(c2[n]["passed"] for n in ("no PX4 failsafe", "ends upright", "touchdown speed",
                                         "roll within FD_FAIL_R (PX4 attitude failure)",
                                         "pitch within FD_FAIL_P (PX4 attitude failure)")), c2
    # the modes are PX4's nav_state numbers: hold 4 when armed, offboard 14 (hover-test takes off in it), land
    # 18, hold again after the disarm (the commander leaves LAND for LOITER, as PX4 does)
    modes = [r[0] for r in next(t for t in second["sections"]["facts"]["tables"] if t["title"] == "Flight modes")["rows"]]
    assert modes == ["AUTO_LOITER", "OFFBOARD", "AUTO_LAND", "AUTO_LOITER"], modes


def test_motor_failure_is_an_incident_and_the_bridge_says_upset(tmp_path, loop_instance):
    with Loop(tmp_path, loop_instance, control=True) as lp:
        rc, out_s, err = _fault_flight(tmp_path, lp, loop_instance, "motor_failed=3")
        st = lp.control("status")
        said = subprocess.run(CLI + ["sitl", "fault", "status", "--control-port", str(lp.control_port)],
                              capture_output=True, text=True, env=env(), timeout=60)
        logs = _logs(lp)
        lp.stop()
        gt = lp.ground_truth()
    assert rc == 4, err[-3000:]
    # the ground truth at the end: at rest on the floor, disarmed; its tilt decides what the bridge must say
    w, x, y = gt["qw"][-1], gt["qx"][-1], gt["qy"][-1]
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / (w * w + x * x + y * y + gt["qz"][-1] ** 2)))))
    print(f"motor failure: true tilt at the end {tilt:.0f} deg; bridge: {st['state']}; {said.stdout.strip()}")
    assert st["state"] == ("upset" if tilt > 60.0 else "landed") and st["tilt_deg"] == pytest.approx(tilt, abs=2.0)
    assert said.returncode == 0 and st["state"] in said.stdout and "flying" not in said.stdout
    assert logs, "no flight log"
    out = tmp_path / "report"
    r = subprocess.run(CLI + ["report", str(logs[-1]), "--out", str(out), "--json"], capture_output=True, text=True,
                       env=env(), timeout=300)
    assert r.returncode == 1, r.stderr[-2000:]
    rep = json.loads(r.stdout)
    assert rep["verdict"].startswith("INCIDENT: "), rep["verdict"]
    inc = [c for c in rep["checks"] if c.get("incident")]
    # falling without its rear rotor, it rolls or pitches past FD_FAIL_R/P (60 deg) for more than 0.3 s
    assert any(c["incident"].startswith("attitude failure") for c in inc), inc
    if tilt > 120.0:
        assert any(c["incident"] == "ends inverted" for c in inc), inc
    md_first = next(out.glob("*.md")).read_text().splitlines()[0]
    assert md_first.endswith(rep["verdict"]) and "INCIDENT" in md_first


def test_commander_clears_the_failsafe_on_disarm():
    """Pure: a failsafe raised in flight is gone after the disarm (PX4 clears vehicle_status.failsafe), and a
    new commander (a reboot) starts without one."""
    params = {"COM_OBL_RC_ACT": 5, "COM_DISARM_PRFLT": 10.0}
    c = Commander(lambda n: params.get(n, 0.0))
    c.armed = True
    c._offboard_lost()
    assert c.failsafe_reason == "offboard connection lost"
    assert c.disarm(force=True) == 0
    assert c.failsafe_reason == ""
    assert Commander(lambda n: 0.0).failsafe_reason == ""
