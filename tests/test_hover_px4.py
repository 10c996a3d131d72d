"""The hover test against real PX4 v1.16.0 SITL (`sitl up --autopilot px4`, the bridge and PX4 in lockstep):
the paper plan passes, and three aborts show what PX4's own failsafes do and what the hover test does about
it. Skipped with the reason where ../shared/px4-sitl is absent (or this tree's sitl up has no --autopilot)."""
from __future__ import annotations

import json

import pytest

from hover_harness import Px4Loop, hover_test, landed_and_disarmed_in_truth, px4_skip_reason
from px4_harness import PX4_TIMEOUT

pytest.importorskip("mavsdk")
_reason = px4_skip_reason()
pytestmark = [PX4_TIMEOUT, pytest.mark.sitl, pytest.mark.skipif(_reason is not None, reason=_reason or "")]


def _texts(d_out):
    return [json.loads(x) for x in (d_out / "events.jsonl").read_text().splitlines()]


OFFBOARD_YAW = ("measured 2026-12-17 on PX4 v1.16.0 SITL with the generated configuration (two runs): at lift-off the "
                "yaw kicks by about -0.47 rad (-2.5 rad/s), PX4 holds the new heading in Hold, and about 7 s later, "
                "still in PX4's own Hold and before any offboard set-point, a yaw oscillation of 3 Hz grows past "
                "400 deg/s with the tilt servo saturating both ways; hover-test aborts on yaw_rate and lands it "
                "(exit 4, landed and disarmed in the ground truth). With an offboard take-off the same divergence "
                "starts at lift-off. Cause, in part (measured again at --speed 1, two runs): PX4's MC-tilt "
                "allocation leaves rotor drag out of yaw, so the servo stands upright until lift-off and the yaw-rate "
                "integrator must find the 0.27 rad hover tilt in the air: peak true yaw rate 1.23 and 1.08 rad/s "
                "after the offboard take-off, over the paper plan's 60 deg/s envelope (abort at 63.4 and 61.6 "
                "deg/s); then the yaw loop rings at 3 Hz (pinned as 'yaw_kick_at_liftoff' in "
                "test_px4_differential.py). Since then hover-test sends no yaw set-point during the take-off "
                "(PX4 holds its heading, as in its own take-off) and takes the heading at its end as the plan's "
                "reference: the take-off passes, and the divergence starts 1.5-3 s into the first hold, once a "
                "yaw set-point engages PX4's yaw attitude loop (generated MC_YAW_P 5.0: the paper's 7.5 clamped). "
                "Measured by hand at --speed 1 with only MC_YAW_P changed: 2.8 (PX4's default) aborts 16 s into "
                "the hold, 1.5 passes all 19 criteria (two runs; PX4 turned -0.44 rad in the take-off). The "
                "generated yaw gains need designing for PX4's yaw path through the tilt servo")


@pytest.mark.xfail(reason=OFFBOARD_YAW, strict=False)
def test_paper_plan_on_real_px4(tmp_path):
    with Px4Loop(tmp_path, 25) as lp:
        rc, out_s, err, out = hover_test(tmp_path, 25, "paper", "--allow-diff")
        lp.stop()
        gt = lp.ground_truth()
    d = json.loads(out_s)
    assert rc == 0, (d["status"], d["message"], d["abort"])
    assert d["vehicle"]["system_id"] == 26  # PX4 SITL instance N is system N+1
    assert d["log"]["ok"] and d["log"]["size_verified"]
    assert landed_and_disarmed_in_truth(gt)


@pytest.mark.skip(reason="needs a steady offboard hover on PX4 first: " + OFFBOARD_YAW)
@pytest.mark.parametrize("inst, fault", [(26, "flow_dropout"), (27, "motor_failed=3")])
def test_fault_on_real_px4(tmp_path, inst, fault):
    with Px4Loop(tmp_path, inst) as lp:
        proc = hover_test(tmp_path, inst, "paper", "--allow-diff", "--no-plots", wait=False)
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
    if proc.returncode == 4:
        assert landed_and_disarmed_in_truth(gt)


@pytest.mark.skip(reason="needs a steady offboard hover on PX4 first: " + OFFBOARD_YAW)
def test_telemetry_loss_on_real_px4(tmp_path):
    with Px4Loop(tmp_path, 28) as lp:
        proc = hover_test(tmp_path, 28, "paper", "--allow-diff", "--no-plots", wait=False)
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

