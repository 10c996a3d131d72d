"""The hover test against real PX4 v1.16.0 SITL (`sitl up --autopilot px4`, the bridge and PX4 in lockstep):
both shipped plans pass, and three aborts show what PX4's own failsafes do and what the hover test does about
it. Skipped with the reason where ../shared/px4-sitl is absent (or this tree's sitl up has no --autopilot)."""
from __future__ import annotations

import json
import subprocess

import pytest

from harness.hover_harness import (Px4Loop, check_acceptance_truth, down_and_disarmed_in_truth, hover_test,
                           landed_and_disarmed_in_truth, px4_skip_reason, truth_frame)
from harness.paths import CLI, env
from harness.px4_harness import PX4_TIMEOUT

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them

_reason = px4_skip_reason()
pytestmark = [PX4_TIMEOUT, pytest.mark.px4, pytest.mark.skipif(_reason is not None, reason=_reason or "")]


def _texts(d_out):
    return [json.loads(x) for x in (d_out / "events.jsonl").read_text().splitlines()]


def test_paper_plan_on_real_px4(tmp_path, loop_instance):
    with Px4Loop(tmp_path, loop_instance) as lp:
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "paper")
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert rc == 0, (d["status"], d["message"], d["abort"])
    # the gate compared for real (no override flag): SITL lacks the file's hardware PWM output rows, which
    # are named apart as params push names them, and every other value is equal
    gate = {g["gate"]: g for g in d["gates"]}["parameters"]
    assert gate["passed"] and gate["detail"].startswith("vehicle parameters equal"), gate["detail"]
    assert "not on this vehicle" in gate["detail"] and "PWM_MAIN_DIS1" in gate["detail"], gate["detail"]
    assert d["vehicle"]["system_id"] == loop_instance + 1  # PX4 SITL instance N is system N+1
    assert d["log"]["ok"] and d["log"]["size_verified"]
    assert landed_and_disarmed_in_truth(gt)


def test_acceptance_plan_on_real_px4(tmp_path, loop_instance):
    """The longer plan (60 s hold, x/y/z steps, a 20 deg yaw step) on PX4, its figures checked in the ground
    truth as on the reference vehicle. Measured by hand first: all 40 criteria passed. No log download here
    (the paper plan's test checks it; this log took 108 s on the loaded machine)."""
    with Px4Loop(tmp_path, loop_instance) as lp:
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "acceptance", "--no-plots", "--no-log")
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert rc == 0, (d["status"], d["message"], d["abort"])
    assert d["n_passed"] == d["n_criteria"] >= 40, ([(c["segment"], c["name"], c["verdict"]) for c in d["criteria"] if c["verdict"] != "pass"], d["n_passed"], d["n_criteria"])
    assert landed_and_disarmed_in_truth(gt)
    check_acceptance_truth(d, *truth_frame(gt, d))


@pytest.mark.parametrize("fault", ["flow_dropout", "motor_failed=3"])
def test_fault_on_real_px4(tmp_path, fault, loop_instance):
    inst = loop_instance
    with Px4Loop(tmp_path, inst) as lp:
        proc = hover_test(tmp_path, inst, "paper", "--no-plots", wait=False)
        lp.wait_airborne(4.0)
        lp.control(fault)
        out_s, err = proc.communicate(timeout=300)
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert proc.returncode in (4, 5), (d["status"], d["message"])
    ev = _texts(proc.out_dir)
    px4_said = [e["text"] for e in ev if e["kind"] == "statustext"]
    modes = [(e["main_mode"], e["sub_mode"]) for e in ev if e["kind"] == "mode"]
    print(f"{fault}: hover-test {d['abort']['reason']}: {d['abort']['text']}; PX4 said {px4_said[-6:]}; modes {modes}")
    if fault == "flow_dropout":
        # PX4's own failsafe lands it ("Failsafe activated", "Landing at current position"); hover-test lands too
        assert proc.returncode == 4 and d["abort"]["reason"] == "flow_lost", d["abort"]
        assert landed_and_disarmed_in_truth(gt)
    else:
        # without its rear rotor the single-tilt tricopter cannot be held: on PX4 it flipped onto its back from
        # 0.3 m (true roll 180 deg, measured; the reference vehicle too, test_hover_aborts.py) and PX4 disarmed it
        # on the ground ("Disarmed by landing"). So: down, at rest and disarmed in the ground truth.
        down, upright = down_and_disarmed_in_truth(gt)
        print(f"after the motor failure: down and disarmed {down}, upright {upright}, true roll "
              f"{gt['roll_rad'][-1]:.2f} rad")
        assert down
        # and the report on PX4's own log of it calls it an incident, with its time, and exits 1
        ulg = proc.out_dir / "flight.ulg"
        assert d["log"]["ok"], d["log"]
        r = subprocess.run(CLI + ["report", str(ulg), "--out", str(tmp_path / "report"), "--json"],
                           capture_output=True, text=True, env=env(), timeout=300)
        rep = json.loads(r.stdout)
        print("report:", rep["verdict"])
        assert r.returncode == 1 and rep["verdict"].startswith("INCIDENT: "), (r.returncode, rep["verdict"])
        assert any(c.get("incident", "").startswith(("attitude failure", "ends ", "hit the ground", "PX4 failsafe"))
                   for c in rep["checks"]), rep["checks"]


def test_telemetry_loss_on_real_px4(tmp_path, loop_instance):
    with Px4Loop(tmp_path, loop_instance) as lp:
        proc = hover_test(tmp_path, loop_instance, "paper", "--no-plots", wait=False)
        lp.wait_airborne(4.0)
        lp.proxy.drop(6.0)
        out_s, err = proc.communicate(timeout=300)
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert proc.returncode == 4 and d["abort"]["reason"] == "telemetry_lost", (d["status"], d["message"])
    ev = _texts(proc.out_dir)
    print("PX4 said:", [e["text"] for e in ev if e["kind"] == "statustext"][-8:])
    assert landed_and_disarmed_in_truth(gt)

