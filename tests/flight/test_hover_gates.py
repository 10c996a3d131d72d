"""Gates: each refuses with its reason before anything is sent that arms (exit 1, nothing flown): the
vehicle's parameters differ from the configuration, no optical flow, a vehicle already armed."""
from __future__ import annotations

import json
import struct
import time

from harness.hover_harness import Loop, hover_test

import mavsdk  # noqa: F401  a hard dependency: a broken wheel fails these tests, never skips them

def _refused(rc, out_s, err, gate):
    assert rc == 1, err[-3000:]
    d = json.loads(out_s)
    assert d["status"] == "gate_failed"
    failed = [g["gate"] for g in d["gates"] if not g["passed"]]
    assert gate in failed, d["gates"]
    assert d["t_armed_s"] is None and d["segments"] == []
    return d


def _events(out):
    return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]


def test_parameter_mismatch_refuses_and_lists_the_differences(tmp_path, loop_instance):
    with Loop(tmp_path, loop_instance, params=None) as lp:  # the vehicle's stock values, not the generated configuration
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "paper")
        lp.stop()
        gt = lp.ground_truth()
    d = _refused(rc, out_s, err, "parameters")
    names = {x["name"] for x in d["parameter_differences"]}
    assert "PWM_MAIN_FUNC5" in names or "CA_SV_TL0_MAXA" in names, names
    assert (out / "params.params").is_file()   # the pulled parameters are saved with the results
    assert not any(e["kind"] == "arm_command" for e in _events(out))
    assert max(gt["armed"]) == 0


def test_no_flow_refuses(tmp_path, loop_instance):
    with Loop(tmp_path, loop_instance, faults="flow_dropout") as lp:
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "paper")
        lp.stop()
        gt = lp.ground_truth()
    d = _refused(rc, out_s, err, "optical_flow")
    # the vehicle's own pre-arm check fails for the same reason; nothing else
    assert set(g["gate"] for g in d["gates"] if not g["passed"]) <= {"optical_flow", "arming_checks"}
    assert max(gt["armed"]) == 0


def test_already_armed_refuses(tmp_path, loop_instance):
    from tricopter_gcs.link.connection import open_link

    with Loop(tmp_path, loop_instance) as lp:
        with open_link(f"udpout:127.0.0.1:{18570 + loop_instance}", heartbeat_timeout_s=30) as link:
            link.send("PARAM_SET", target_system=1, target_component=1, param_id="COM_DISARM_PRFLT",
                      param_value_raw=struct.pack("<f", 0.0), param_type=9)  # stay armed on the ground
            assert link.recv(types={"PARAM_VALUE"}, timeout_s=5.0) is not None
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.telemetry import Telemetry

        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            m.add_any_connection(lp.proxy.mavsdk_url)
            system = m.first_autopilot(30)
            Action(system).arm()
            tel = Telemetry(system)
            deadline = time.monotonic() + 10
            while not tel.armed() and time.monotonic() < deadline:
                time.sleep(0.05)
            assert tel.armed()
        finally:
            m.destroy()
        rc, out_s, err, out = hover_test(tmp_path, loop_instance, "paper")
        lp.stop()
        gt = lp.ground_truth()
    d = _refused(rc, out_s, err, "disarmed")
    assert "already armed" in [g for g in d["gates"] if g["gate"] == "disarmed"][0]["detail"]
    assert not any(e["kind"] in ("arm_command", "land_command") for e in _events(out))
    assert min(gt["z_m"]) > -0.05  # it never left the ground
