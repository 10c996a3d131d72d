"""The two shipped plans fly on the reference vehicle with the generated configuration (`sitl up --speed 4
--px4-params`; why 4, not max: hover_harness.REFERENCE_SPEED), pass, and their figures agree with the bridge's ground truth."""
from __future__ import annotations

import json
import numpy as np
import pytest

from harness.hover_harness import Loop, check_acceptance_truth, hover_test, landed_and_disarmed_in_truth, truth_frame

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them


def _window(tt, seg, settle):
    return (tt >= seg["t_start_s"] + settle) & (tt <= seg["t_end_s"])


def _check_bundle(out, d):
    for f in ("plan.toml", "params.params", "telemetry.csv", "events.jsonl", "flight.ulg", "results.json",
              "summary.md", "position.png", "height.png", "yaw.png", "actuators.png"):
        assert (out / f).is_file(), f
    assert d["log"]["ok"] and d["log"]["size_verified"]
    ulg = (out / "flight.ulg").read_bytes()
    assert ulg[:7] == b"ULog\x01\x12\x35" and len(ulg) == d["log"]["size_bytes"]
    ev = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["gate"] for e in ev if e["kind"] == "gate"] == [g["gate"] for g in d["gates"]]
    assert all(g["passed"] for g in d["gates"])
    assert d["criteria"] and all(c["verdict"] == "pass" for c in d["criteria"]), \
        [c for c in d["criteria"] if c["verdict"] != "pass"]


def test_paper_plan_passes_and_agrees_with_ground_truth(tmp_path, loop_instance):
    inst = loop_instance
    with Loop(tmp_path, inst) as lp:
        rc, out_s, err, out = hover_test(tmp_path, inst, "paper")
        lp.stop()
        gt = lp.ground_truth()
    assert rc == 0, (json.loads(out_s)["abort"], json.loads(out_s)["message"], err[-1500:])
    d = json.loads(out_s)
    assert d["status"] == "passed" and d["setpoint_mode"] == "offboard"
    _check_bundle(out, d)
    assert landed_and_disarmed_in_truth(gt)
    tt, x, y, h, yaw = truth_frame(gt, d)
    segs = {s["segment"]: s for s in d["segments"]}
    h1 = _window(tt, segs["2:hold"], 2.0)
    h2 = _window(tt, segs["4:hold"], 2.0)
    # the true hover height and the true step, as the paper's Section 5 test asks
    assert abs(np.mean(h[h1]) - 0.45) < 0.03
    assert abs(np.mean(h[h2]) - 0.45) < 0.03
    assert abs((np.mean(x[h2]) - np.mean(x[h1])) - 0.25) < 0.02
    assert abs(np.mean(y[h2]) - np.mean(y[h1])) < 0.02
    # true yaw drift agrees with the figure the test reports (rad/s)
    drift_true = abs(np.polyfit(tt[h1], yaw[h1], 1)[0])
    c = {(k["segment"], k["name"]): k["value"] for k in d["criteria"]}
    assert abs(drift_true - c[("2:hold", "yaw_drift_rad_s")]) < 0.005
    # the true height error in the hold agrees with the estimate's within 3 cm. The truth is aligned at the
    # arming instant the test saw (its telemetry's clock): under load that was off enough for the window's
    # first samples to catch the take-off overshoot's tail (0.057 m true against 0.022 m estimated, CI): the
    # truth's maximum is taken from 0.5 s into the window
    h1_late = _window(tt, segs["2:hold"], 2.5)
    assert abs(np.max(np.abs(h[h1_late] - 0.45)) - c[("2:hold", "height_max_m")]) < 0.03
    # the step: the true x crosses 90 % of the step about when the estimate does
    st = segs["3:step"]
    k = (tt >= st["t_start_s"]) & (tt <= st["t_end_s"])
    x0 = np.mean(x[h1])
    r = (x[k] - x0) / 0.25
    t90 = tt[k][np.flatnonzero(r >= 0.9)[0]] - tt[k][np.flatnonzero(r >= 0.1)[0]]
    assert abs(t90 - c[("3:step", "x_rise_s")]) < 0.3
    # durations are autopilot time: the plan's holds last what the plan says
    assert abs((segs["2:hold"]["t_end_s"] - segs["2:hold"]["t_start_s"]) - 8.0) < 0.1
    # no yaw set-point during the take-off (PX4 turns at lift-off: issue 10); the heading at its end is the
    # plan's yaw reference, captured once when the first hold starts
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    hc = [e for e in ev if e["kind"] == "heading_captured"]
    assert len(hc) == 1 and abs(hc[0]["t_s"] - segs["2:hold"]["t_start_s"]) < 0.01
    assert d["origin"]["yaw_rad"] == pytest.approx(hc[0]["yaw_rad"], abs=1e-4)


def test_acceptance_plan_passes_and_agrees_with_ground_truth(tmp_path, loop_instance):
    inst = loop_instance
    with Loop(tmp_path, inst) as lp:
        rc, out_s, err, out = hover_test(tmp_path, inst, "acceptance", "--no-plots")
        lp.stop()
        gt = lp.ground_truth()
    assert rc == 0, (json.loads(out_s)["abort"], json.loads(out_s)["message"], err[-1500:])
    d = json.loads(out_s)
    assert d["status"] == "passed"
    assert landed_and_disarmed_in_truth(gt)
    tt, x, y, h, yaw = truth_frame(gt, d)
    check_acceptance_truth(d, tt, x, y, h, yaw)


def test_hold_mode_plan_uses_px4_hold_and_passes(tmp_path, loop_instance):
    """setpoints = "hold": the holds fly in PX4's own Hold mode (AUTO/LOITER), and the results say so.

    Hold holds where the vehicle is when it engages (PX4: navigator/loiter.h, set_loiter_position "based on the
    current local position"), so the take-off settles 3 s first:
    with the abort plan's 1 s the 1 m/s climb's overshoot (to 0.515 m, still 0.47 m 3 s later) was handed to
    Hold in about 1 run of 4, hold height RMS 0.030-0.045 m against the 0.04 m criterion (this test was a
    non-strict xfail for it); with 3 s, 0.021-0.027 m in 4 runs (2026-12-18)."""
    from harness.hover_harness import DATA

    plan = tmp_path / "holdmode.toml"
    plan.write_text((DATA / "hover_short.toml").read_text().replace('setpoints = "offboard"', 'setpoints = "hold"')
                    .replace("duration_s = 12", "duration_s = 6").replace("duration_s = 1.0", "duration_s = 3.0"))
    inst = loop_instance
    with Loop(tmp_path, inst) as lp:
        rc, out_s, err, out = hover_test(tmp_path, inst, plan, "--no-plots", "--no-log")
    d = json.loads(out_s)
    assert rc == 0, (d["abort"], d["message"])
    assert d["setpoint_mode"] == "hold" and "Hold mode" in d["setpoint_mode_text"]
    ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    i = next(k for k, e in enumerate(ev) if e["kind"] == "segment_start" and e["segment"] == "2:hold")
    assert any(e["kind"] == "mode" and (e["main_mode"], e["sub_mode"]) == (4, 3) for e in ev[i:])
