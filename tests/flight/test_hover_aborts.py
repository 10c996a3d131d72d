"""Every abort of the safety envelope, end to end: a fault in the loop (the bridge's run-time control
channel, wind, a proxy that stops forwarding, the vehicle's battery parameters, a signal), then exit 4,
the vehicle landed and disarmed in the bridge's ground truth, and the reason in the results."""
from __future__ import annotations

import json
import signal

from harness.hover_harness import down_and_disarmed_in_truth, DATA, Loop, hover_test, landed_and_disarmed_in_truth

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them

SHORT = DATA / "hover_short.toml"


def _fly_with_fault(tmp_path, inst, fault=None, plan=SHORT, after_s=3.0, loop_kw=None, extra=()):
    with Loop(tmp_path, inst, control=True, **(loop_kw or {})) as lp:
        proc = hover_test(tmp_path, inst, plan, "--no-plots", *extra, wait=False)
        if fault is not None:
            lp.wait_airborne(after_s)
            if callable(fault):
                fault(lp, proc)
            else:
                lp.control(fault)
        out_s, err = proc.communicate(timeout=240)
        lp.stop()
        gt = lp.ground_truth()
    return proc.returncode, out_s, err, gt


def _assert_aborted(rc, out_s, err, gt, reason):
    assert rc == 4, err[-3000:]
    d = json.loads(out_s)
    assert d["status"] == "aborted" and d["abort"]["reason"] == reason, d["abort"]
    assert d["landed_and_disarmed"] is True
    assert landed_and_disarmed_in_truth(gt)
    # the abort happened in flight, after the take-off, and the results say when (autopilot time)
    assert d["t_armed_s"] < d["abort"]["t_s"] < d["t_disarmed_s"]
    return d


def test_flow_dropout_aborts_and_lands(tmp_path, loop_instance):
    d = _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, "flow_dropout"), "flow_lost")
    assert d["abort"]["segment"] == "2:hold"


def test_range_dropout_aborts_and_lands(tmp_path, loop_instance):
    def glitch(lp, _proc):
        # 2 s of simulated time without the range finder, then it returns: the reference vehicle's land
        # detector needs the range to see the ground (without it, it stayed 'landing' for a minute in 1 run
        # of 5, and hover-test then rightly exits 5)
        t0 = lp.control("range_dropout")["sim_time_s"]
        while lp.control("status")["sim_time_s"] < t0 + 2.0:
            pass
        lp.control("range_dropout=false")

    _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, glitch), "range_lost")


def test_motor_failure_aborts_and_lands(tmp_path, loop_instance):
    rc, out_s, err, gt = _fly_with_fault(tmp_path, loop_instance, "motor_failed=3")
    assert rc == 4, err[-3000:]
    d = json.loads(out_s)
    # a tricopter with its rear motor out falls: what trips first is a tilt, height or speed limit
    assert d["abort"]["reason"] in ("tilt", "min_height", "speed", "yaw_rate", "vehicle_failsafe"), d["abort"]
    # with real ground contact (issue 13) it does not land: it falls (measured: on its back, roll 180 deg);
    # what the test can demand is that it ends disarmed and at rest on the floor, and that hover-test said so
    down, upright = down_and_disarmed_in_truth(gt)
    print(f"motor failure: down and disarmed {down}, upright {upright}; hover-test: {d['abort']}")
    assert down


def test_stuck_tilt_servo_trips_the_yaw_rate_limit(tmp_path, loop_instance):
    rc, out_s, err, gt = _fly_with_fault(tmp_path, loop_instance, "servo_stuck_deg=12")
    assert rc == 4, err[-3000:]
    d = json.loads(out_s)
    assert d["status"] == "aborted" and d["abort"]["reason"] == "yaw_rate" and d["abort"]["value"] > 30.0, d["abort"]
    # the landing with a servo stuck at 12 deg spins: it may come down on its feet or tip (real ground contact)
    down, upright = down_and_disarmed_in_truth(gt)
    print(f"stuck servo: down and disarmed {down}, upright {upright}")
    assert down


def test_wind_pushes_the_vehicle_out_of_the_box(tmp_path, loop_instance):
    plan = tmp_path / "tight.toml"
    plan.write_text(SHORT.read_text().replace("box_half_m = 0.8", "box_half_m = 0.15")
                    .replace("max_speed_m_s = 1.0", "max_speed_m_s = 3.0").replace("max_tilt_deg = 30", "max_tilt_deg = 45"))
    d = _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, None, plan=plan, loop_kw={"wind": "3,0,0", "drag": 0.6}), "box")
    assert d["abort"]["value"] > 0.15


def test_telemetry_loss_aborts_and_lands_when_the_link_returns(tmp_path, loop_instance):
    def cut(lp, _proc):
        lp.proxy.drop(6.0)  # wall seconds of silence, both ways (the limit: 3 s)

    rc, out_s, err, gt = _fly_with_fault(tmp_path, loop_instance, cut)
    d = _assert_aborted(rc, out_s, err, gt, "telemetry_lost")
    assert d["abort"]["value"] > 3.0


def test_low_battery_aborts_and_lands(tmp_path, loop_instance):
    from tricopter_gcs.link.connection import open_link

    inst = loop_instance

    with Loop(tmp_path, inst, control=True) as lp:
        # PX4 SITL's battery simulator parameters: drain fast, down to 10 %
        with open_link(f"udpout:127.0.0.1:{18570 + inst}", heartbeat_timeout_s=30) as link:
            import struct
            for name, v in (("SIM_BAT_DRAIN", 12.0), ("SIM_BAT_MIN_PCT", 10.0)):
                link.send("PARAM_SET", target_system=1, target_component=1, param_id=name,
                          param_value_raw=struct.pack("<f", v), param_type=9)
                assert link.recv(types={"PARAM_VALUE"}, timeout_s=5.0) is not None
        proc = hover_test(tmp_path, inst, SHORT, "--no-plots", wait=False)
        out_s, err = proc.communicate(timeout=240)
        lp.stop()
        gt = lp.ground_truth()
    d = _assert_aborted(proc.returncode, out_s, err, gt, "battery")
    assert d["abort"]["value"] < 20.0


def test_time_limit_aborts_holds_then_lands(tmp_path, loop_instance):
    plan = tmp_path / "timed.toml"
    plan.write_text(SHORT.read_text().replace("max_time_s = 60", 'max_time_s = 14\nabort_action = "hold_then_land"\n'
                                                                  "abort_hold_s = 2.0"))
    d = _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, None, plan=plan), "time_limit")
    assert d["abort"]["value"] > 14.0 and d["abort"]["action"] == "hold_then_land"
    ev = [json.loads(x) for x in (tmp_path / f"results{loop_instance}" / "events.jsonl").read_text().splitlines()]
    i_hold = next(i for i, e in enumerate(ev) if e["kind"] == "abort_action" and e["action"] == "hold")
    modes = [(e["t_s"], e["main_mode"], e["sub_mode"]) for e in ev[i_hold:] if e["kind"] == "mode"]
    # PX4 Hold (AUTO/LOITER) first, Land (AUTO/LAND) at least abort_hold_s of autopilot time later
    assert modes[0][1:] == (4, 3) and modes[1][1:] == (4, 6), modes
    assert modes[1][0] - ev[i_hold]["t_s"] >= 2.0


def test_sigterm_mid_hold_aborts_and_lands(tmp_path, loop_instance):
    d = _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, lambda lp, proc: proc.send_signal(signal.SIGTERM)),
                        "operator")
    assert "SIGTERM" in d["abort"]["text"]


def test_link_lost_for_good_exits_5_and_says_so(tmp_path, loop_instance):
    plan = tmp_path / "confirm.toml"
    plan.write_text(SHORT.read_text().replace("max_time_s = 60", "max_time_s = 60\nconfirm_timeout_s = 4"))

    def cut(lp, _proc):
        lp.proxy.drop(1e6)  # the link never returns

    rc, out_s, err, gt = _fly_with_fault(tmp_path, loop_instance, cut, plan=plan)
    assert rc == 5, err[-2000:]
    d = json.loads(out_s)
    assert d["status"] == "unconfirmed" and d["abort"]["reason"] == "telemetry_lost"
    assert d["landed_and_disarmed"] is False
    assert "COULD NOT BE CONFIRMED" in d["message"] and "WARNING" in err
    # meanwhile the vehicle's own offboard-loss failsafe held it in the air or landed it: it was not left
    # flying the last set-point blindly (the ground truth shows it either landed or hovering near it)
    assert abs(gt["x_m"][-1]) < 0.5 and abs(gt["y_m"][-1]) < 0.5


def _kill_plan(tmp_path, below_m):
    plan = tmp_path / "kill.toml"
    plan.write_text(SHORT.read_text().replace(
        "max_time_s = 60", f'max_time_s = 14\nabort_action = "disarm"\ndisarm_below_m = {below_m}'))
    return plan


def _abort_actions(tmp_path, inst):
    ev = [json.loads(x) for x in (tmp_path / f"results{inst}" / "events.jsonl").read_text().splitlines()]
    return [e for e in ev if e["kind"] == "abort_action"]


def test_disarm_abort_kills_the_motors_below_its_height(tmp_path, loop_instance):
    """abort_action = "disarm" below disarm_below_m: the motors stop in the air (MAVSDK kill), the vehicle
    drops from the 0.45 m hover, and hover-test still waits until it is down and disarmed (exit 4)."""
    rc, out_s, err, gt = _fly_with_fault(tmp_path, loop_instance, None, plan=_kill_plan(tmp_path, 1.0))
    assert rc == 4, err[-3000:]
    d = json.loads(out_s)
    assert d["abort"]["reason"] == "time_limit" and d["abort"]["action"] == "disarm", d["abort"]
    acts = _abort_actions(tmp_path, loop_instance)
    assert [a["action"] for a in acts] == ["kill"] and 0.3 < acts[0]["height_m"] < 1.0, acts
    # the ground truth: disarmed while still in the air (a kill, not a landing), then at rest on the floor
    i_arm = gt["armed"].index(1)
    i_off = next(i for i in range(i_arm, len(gt["armed"])) if gt["armed"][i] == 0)
    assert -gt["z_m"][i_off] > 0.3, -gt["z_m"][i_off]
    down, upright = down_and_disarmed_in_truth(gt)
    print(f"killed at {-gt['z_m'][i_off]:.2f} m true height; down {down}, upright {upright}")
    assert down and d["landed_and_disarmed"] is True


def test_disarm_abort_lands_above_its_height(tmp_path, loop_instance):
    """Above disarm_below_m the same abort lands instead (the motors are never cut high up)."""
    d = _assert_aborted(*_fly_with_fault(tmp_path, loop_instance, None, plan=_kill_plan(tmp_path, 0.1)), "time_limit")
    assert d["abort"]["action"] == "disarm"
    assert [a["action"] for a in _abort_actions(tmp_path, loop_instance)] == ["land"]
