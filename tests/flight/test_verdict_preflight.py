"""The gates before arming as the runner gathers them (flight/preflight.py: ``run_gates``, ``_param_gate``): the
telemetry wait, the order and recording of every gate (``r.gates`` and a ``gate`` event each), ``r.vehicle``, the
parameter pull over the parameter link and its comparison with the configuration (a file, a text, neither;
--allow-diff from the option and from the plan; names known by the vehicle's PX4 version), the output channels
set on the tracker, the logs listed before the flight, and the operator's confirmation. Both sides of each
decision.

Real parts: the parameter link talks to the project's parameter vehicle (``sitl_bridge.param_vehicle``'s
ParamResponder, PX4's parameter protocol on loopback UDP, port 0: no loop instance), with the reference vehicle's
log server added for the log list; the telemetry is a real :class:`TelemetryTracker` fed real MAVLink 2 frames
(encoded with the project's codec and decoded again, the fields handed over as the JSON MAVSDK's MavlinkDirect
delivers). The MAVSDK session is a stand-in (:class:`FedSession`) with the three things run_gates uses (``tel``,
``sysid``, ``wait(predicate, timeout_s)``): run_gates only reads the tracker the session feeds, and a real MAVSDK
session needs a running vehicle (a loop instance, seconds per test). Its ``wait`` pumps the scripted frames one
by one until the predicate holds, so the autopilot time at which the wait ended is exact; when the frames run
out it returns False, as the real one does at its wall timeout.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

import pytest

from sitl_bridge import param_vehicle
from sitl_bridge.param_vehicle import ParamResponder
from sitl_bridge.vehicle.log_server import LogServer
from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import Outgoing
from tricopter_gcs.errors import InputError
from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight import preflight
from tricopter_gcs.flight.plan import load_plan
from tricopter_gcs.flight.preflight import run_gates
from tricopter_gcs.flight.run_types import RunOptions, RunResult
from tricopter_gcs.flight.telemetry import TelemetryTracker
from tricopter_gcs.link import log_download
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.px4.param_file import parse_param_text
from tricopter_gcs.px4.params import PX4Param

MAVSDK = "udpin://127.0.0.1:14540"
ORDER = ["vehicle", "disarmed", "parameters", "optical_flow", "range_finder", "local_position", "arming_checks",
         "battery", "operator"]
#: every sensor bit PX4 SITL reports for this vehicle, all healthy
SENSORS = 1 | 2 | G.SENSOR_OPTICAL_FLOW | G.SENSOR_LASER | G.SENSOR_PREARM
def the_plan():
    """The built-in acceptance plan with a 55 % battery minimum and a 0.8 s sensor window: 0.8 s + 0.2 s is
    exactly 1.0 in binary, so the wait's end falls on a message's time and its edge is tested."""
    plan = load_plan("acceptance")
    return replace(plan, gates=replace(plan.gates, min_battery_pct=55.0, sensor_window_s=0.8))


# ------------------------------------------------------------------ telemetry: real MAVLink frames
_VEHICLE, _GROUND = MavCodec(source_system=1, source_component=1), MavCodec()


def frame(name: str, **fields: Any) -> tuple[str, str]:
    """(name, fields as JSON) of one MAVLink 2 frame, encoded and decoded again (what MAVSDK hands over)."""
    (m,) = _GROUND.parse(_VEHICLE.encode(name, **fields))
    d = m.to_dict()
    d.pop("mavpackettype")
    return m.get_type(), json.dumps(d)


def telemetry(t0_ms: int, t1_ms: int, *, flow: bool = True, heartbeat: bool = True, battery: int = 80,
              mav_type: int = 15, armed: bool = False,
              statustext: tuple[int, str] | None = None) -> list[tuple[str, str]]:
    """What PX4 streams from ``t0_ms`` to ``t1_ms`` (autopilot time): ATTITUDE and LOCAL_POSITION_NED at 50 Hz,
    OPTICAL_FLOW_RAD at 25 Hz, DISTANCE_SENSOR at 10 Hz, SYS_STATUS and ESTIMATOR_STATUS at 2 Hz, HEARTBEAT at
    1 Hz (each message's own period, so that a period filed under the wrong name shows); ``statustext``: (ms,
    text) of one STATUSTEXT."""
    out = []
    for ms in range(t0_ms, t1_ms + 1, 20):
        out.append(frame("ATTITUDE", time_boot_ms=ms, roll=0.0, pitch=0.0, yaw=0.1, rollspeed=0.0, pitchspeed=0.0,
                         yawspeed=0.0))
        out.append(frame("LOCAL_POSITION_NED", time_boot_ms=ms, x=0.0, y=0.0, z=-0.05, vx=0.0, vy=0.0, vz=0.0))
        if flow and ms % 40 == 0:
            out.append(frame("OPTICAL_FLOW_RAD", time_usec=ms * 1000, sensor_id=0, integration_time_us=40000,
                             integrated_x=0.0, integrated_y=0.0, integrated_xgyro=0.0, integrated_ygyro=0.0,
                             integrated_zgyro=0.0, temperature=2500, quality=200, time_delta_distance_us=0,
                             distance=0.1))
        if ms % 100 == 0:
            out.append(frame("DISTANCE_SENSOR", time_boot_ms=ms, min_distance=8, max_distance=800,
                             current_distance=10, type=0, id=0, orientation=25, covariance=0, signal_quality=100))
        if ms % 500 == 0:
            out.append(frame("SYS_STATUS", onboard_control_sensors_present=SENSORS,
                             onboard_control_sensors_enabled=SENSORS, onboard_control_sensors_health=SENSORS,
                             load=300, voltage_battery=12000, current_battery=-1, battery_remaining=battery,
                             drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0, errors_count3=0,
                             errors_count4=0))
            out.append(frame("ESTIMATOR_STATUS", time_usec=ms * 1000, flags=0x3FF, vel_ratio=0.1,
                             pos_horiz_ratio=0.1, pos_vert_ratio=0.1, mag_ratio=0.1, hagl_ratio=0.1, tas_ratio=0.0,
                             pos_horiz_accuracy=0.1, pos_vert_accuracy=0.1))
        if heartbeat and ms % 1000 == 0:
            out.append(frame("HEARTBEAT", type=mav_type, autopilot=12, base_mode=29 | (128 if armed else 0),
                             custom_mode=0x03040000, system_status=4 if armed else 3, mavlink_version=3))
        if statustext is not None and statustext[0] == ms:
            out.append(frame("STATUSTEXT", severity=3, text=statustext[1].encode()))
    return out


class FedSession:
    """The MAVSDK session as run_gates sees it (see the module docstring): a real tracker fed frames in order,
    each update's events recorded in ``r.events`` as the runner records them (HoverTest._on_update)."""

    def __init__(self, r: RunResult, before: list[tuple[str, str]], during: list[tuple[str, str]],
                 sysid: int | None = 1) -> None:
        self.tel, self.sysid, self.r = TelemetryTracker(), sysid, r
        self.frames = deque(before)
        while self.frames:
            self._pump()
        self.frames = deque(during)
        self.waits: list[tuple[float, bool]] = []   # (wall timeout asked, predicate met)

    def _pump(self) -> None:
        name, fields_json = self.frames.popleft()
        for e in self.tel.update(name, json.loads(fields_json)).events:
            self.r.events.append({"t_s": e.t_s, "kind": e.kind, **e.data})

    def wait(self, until, wall_timeout_s: float, sim_timeout_s=None, check=None) -> bool:
        while not until():
            if not self.frames:
                self.waits.append((wall_timeout_s, False))
                return False
            self._pump()
        self.waits.append((wall_timeout_s, True))
        return True

    def event(self, kind: str, **data: Any) -> None:
        """The runner's event recorder (HoverTest._event): autopilot time, kind, the data."""
        self.r.events.append({"t_s": self.tel.now, "kind": kind, **data})


def gates_run(opt: RunOptions, plan=None, before=None, during=None, sysid: int | None = 1):
    """run_gates on a vehicle whose telemetry ran 4-5 s before the gates (``before``) and goes on to 7 s
    (``during``): (gates, logs listed, the result, the session)."""
    plan = plan if plan is not None else the_plan()
    r = RunResult(plan=plan)
    s = FedSession(r, telemetry(4000, 5000) if before is None else before,
                   telemetry(5020, 7000) if during is None else during, sysid)
    gates, logs = run_gates(plan, opt, r, s, s.event)
    return gates, logs, r, s


def by_name(gates) -> dict[str, G.Gate]:
    return {g.name: g for g in gates}


def kinds(r: RunResult, *names: str) -> list[dict]:
    return [e for e in r.events if e["kind"] in names]


# ------------------------------------------------------------------ the parameter vehicle
def vehicle_params(**values: float) -> dict[str, PX4Param]:
    """A small PX4 v1.16 parameter set (the rate controllers, the outputs, the range finder's EKF settings;
    a full pull of the default 1,300 takes most of a second), ``values`` changed."""
    d = default_px4_params()
    ps = {n: p for n, p in d.items() if n.startswith(("MC_", "PWM_MAIN_FUNC", "EKF2_RNG", "SYS_AUTOSTART", "MAV_TYPE"))}
    for n, v in values.items():
        ps[n] = PX4Param(n, v, ps[n].type)
    return ps


class _WithLogs:
    """A parameter server that also answers the log protocol (the reference vehicle's LogServer): the vehicle
    PX4 is, parameters and logs on one link."""

    def __init__(self, server: Any, logs: LogServer) -> None:
        self._server, self._logs = server, logs

    def __getattr__(self, name: str) -> Any:
        return getattr(self._server, name)

    def handle(self, m: Any, now_s: float, raw_value: bytes | None = None) -> list[Outgoing]:
        if m.get_type().startswith("LOG_"):
            return [Outgoing(now_s, 0, n, f) for n, f in self._logs.handle(m)]
        return self._server.handle(m, now_s, raw_value=raw_value)


class ParamAndLogVehicle(ParamResponder):
    def __init__(self, log_root: Path, **kw: Any) -> None:
        self.logs = LogServer(log_root / "log")
        super().__init__(**kw)

    def _boot(self) -> Any:
        return _WithLogs(super()._boot(), self.logs)


@contextlib.contextmanager
def vehicle(params: dict[str, PX4Param] | None = None, logs: Path | None = None,
            log_protocol: bool = True) -> Iterator[ParamResponder]:
    """The parameter vehicle on loopback (fast heartbeats), serving the logs under ``logs`` (None: an empty
    folder; ``log_protocol=False``: the parameter vehicle alone, which does not answer the log protocol)."""
    kw = dict(params=params if params is not None else vehicle_params(), heartbeat_period_s=0.05)
    with tempfile.TemporaryDirectory() as empty:
        v = (ParamAndLogVehicle(Path(empty) if logs is None else logs, **kw) if log_protocol
             else ParamResponder(**kw)).start()
        try:
            yield v
        finally:
            v.close()


def put_logs(root: Path) -> set[tuple[int, int]]:
    """Two ULogs where PX4 keeps them; their (time, size) keys."""
    keys = set()
    logs = [("10_00_00.ulg", 1000, 1_766_000_000), ("10_30_00.ulg", 2345, 1_766_001_800)]
    for k, (name, size, mtime) in enumerate(logs):
        d = root / "log" / "2026-12-18"
        d.mkdir(parents=True, exist_ok=True)
        p = d / name
        p.write_bytes(bytes([k]) * size)
        os.utime(p, (mtime, mtime))
        keys.add((mtime, size))
    return keys


def params_file(tmp_path: Path, name: str, **values: float) -> str:
    p = tmp_path / name
    p.write_text("".join(f"param set {n} {v}\n" for n, v in values.items()))
    return str(p)


# ------------------------------------------------------------------ the sequence, recorded
def test_every_gate_in_order_recorded_with_its_event_on_a_ready_simulated_vehicle(tmp_path):
    said: list[str] = []
    cfg = params_file(tmp_path, "tri.params", MC_ROLL_P=6.5, MC_PITCH_P=6.5, EKF2_RNG_A_HMAX=5.0)
    with vehicle(logs=tmp_path) as v:
        keys = put_logs(tmp_path)
        opt = RunOptions(mavsdk_url=MAVSDK, link_url=v.url, params_file=cfg, say=said.append)
        gates, logs, r, s = gates_run(opt)
    assert [g.name for g in gates] == ORDER and G.gates_passed(gates)
    assert r.gates == [g.to_dict() for g in gates]
    assert [{k: e[k] for k in e if k not in ("t_s", "kind")} for e in kinds(r, "gate")] == r.gates
    assert {e["t_s"] for e in kinds(r, "gate")} == {6.0}
    # nothing was missing: no line for the operator, the wait ended at the window's end (5.0 + 0.8 + 0.2 s)
    assert said == []
    assert [e["kind"] for e in kinds(r, "gate_wait", "gate_periods", "gate")] == \
        ["gate_wait", "gate_periods"] + ["gate"] * len(ORDER)
    assert kinds(r, "gate_wait") == [{"t_s": 5.0, "kind": "gate_wait", "waiting_for": []}]
    assert s.waits == [(20.0, True)] and s.tel.now == 6.0
    (periods,) = kinds(r, "gate_periods")
    assert periods == {"t_s": 6.0, "kind": "gate_periods", "OPTICAL_FLOW_RAD": pytest.approx(0.04),
                       "DISTANCE_SENSOR": pytest.approx(0.1), "LOCAL_POSITION_NED": pytest.approx(0.02),
                       "SYS_STATUS": pytest.approx(0.5)}
    assert r.vehicle == {"system_id": 1, "mav_type": 15, "autopilot": 12, "url": MAVSDK,
                         "px4_version": "1.16.0 official"}
    g = by_name(gates)
    assert g["parameters"] == G.Gate("parameters", True, f"vehicle parameters equal {cfg} (3 compared)",
                                     {"differences": 0})
    assert g["operator"] == G.Gate("operator", True, "simulation (loopback links)")
    assert r.param_diff == []
    pulled, _ = parse_param_text(r.params_text, "pulled")
    assert dict(pulled) == vehicle_params()
    assert logs == keys and v.received.get("LOG_REQUEST_LIST", 0) >= 1
    assert kinds(r, "log_list_failed") == []


def test_the_wait_ends_when_every_gate_message_arrived_twice_and_the_window_passed():
    # the gates start before the first timestamped message: every gate message is missing and said
    said: list[str] = []
    gates, _, r, s = gates_run(RunOptions(mavsdk_url=MAVSDK, say=said.append), before=[],
                               during=telemetry(0, 3000))
    missing = ["HEARTBEAT", "SYS_STATUS", "OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "LOCAL_POSITION_NED"]
    assert said == ["gates: waiting up to 20 s for " + ", ".join(missing)]
    assert kinds(r, "gate_wait") == [{"t_s": None, "kind": "gate_wait", "waiting_for": missing}]
    # the window counts from 0 s (no time before the first message); the second HEARTBEAT comes at 1.0 s
    assert s.waits == [(20.0, True)] and s.tel.now == 1.0
    assert G.gates_passed(gates)


def test_the_wait_lasts_the_window_even_when_nothing_is_missing():
    # every message arrived twice before the gates (4-5 s): the wait still lasts 0.8 + 0.2 s from 5.0 s,
    # and ends on the first message at or after it (5.98 s is too early, 6.0 s is the edge)
    _, _, _, s = gates_run(RunOptions(mavsdk_url=MAVSDK), during=telemetry(5020, 5980) + telemetry(6000, 6000))
    assert s.waits == [(20.0, True)] and s.tel.now == 6.0 and len(s.frames) == len(telemetry(6000, 6000)) - 1


def test_a_sensor_that_never_comes_is_waited_for_said_and_judged():
    said: list[str] = []
    gates, _, r, s = gates_run(RunOptions(mavsdk_url=MAVSDK, say=said.append), before=telemetry(4000, 5000, flow=False),
                               during=telemetry(5020, 7000, flow=False))
    assert said == ["gates: waiting up to 20 s for OPTICAL_FLOW_RAD"]
    assert kinds(r, "gate_wait")[0]["waiting_for"] == ["OPTICAL_FLOW_RAD"]
    assert s.waits == [(20.0, False)] and s.tel.now == 7.0     # waited to the end, then judged anyway
    g = by_name(gates)
    assert [x.name for x in gates if not x.passed] == ["optical_flow"]
    assert g["optical_flow"].detail.startswith("no healthy optical flow within 0.8 s (last message never")
    assert kinds(r, "gate_periods")[0]["OPTICAL_FLOW_RAD"] is None


def test_no_line_is_said_without_a_listener():
    gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, say=None), before=[], during=telemetry(0, 3000))
    assert kinds(r, "gate_wait")[0]["waiting_for"] and [g.name for g in gates] == ORDER


def test_a_vehicle_that_sends_no_heartbeat_is_type_and_autopilot_minus_one():
    gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK), before=telemetry(4000, 5000, heartbeat=False),
                               during=telemetry(5020, 6000, heartbeat=False), sysid=None)
    assert r.vehicle == {"system_id": None, "mav_type": -1, "autopilot": -1, "url": MAVSDK}
    assert gates[0] == G.Gate("vehicle", False, "HEARTBEAT type -1, autopilot -1 (a PX4 tricopter is type 15, "
                                                "autopilot 12)")


def test_an_arming_failure_the_vehicle_said_fails_its_gate_and_nobody_is_asked():
    asked: list[str] = []
    opt = RunOptions(mavsdk_url="udpin://0.0.0.0:14540", confirm=lambda p: asked.append(p) or "fly acceptance")
    said = (5500, "Preflight Fail: ekf2 missing data")
    gates, _, _, _ = gates_run(opt, during=telemetry(5020, 7000, statustext=said))
    assert [g.name for g in gates] == ORDER[:-1] and asked == []
    assert by_name(gates)["arming_checks"] == G.Gate("arming_checks", False,
                                                     "arming checks fail: Preflight Fail: ekf2 missing data")


# ------------------------------------------------------------------ the parameters gate
def test_link_url_none_skips_the_comparison_and_names_the_file_not_compared(tmp_path):
    cfg = params_file(tmp_path, "tri.params", MC_ROLL_P=6.5)
    plan = replace(the_plan(), params_file=cfg)
    gates, logs, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=None), plan=plan)
    assert by_name(gates)["parameters"] == G.Gate(
        "parameters", True, f"skipped: no parameter link (--link-url none); the vehicle's parameters are not "
                            f"compared with {cfg}", {"skipped": True})
    assert logs == set() and r.params_text is None and "px4_version" not in r.vehicle


def test_a_difference_fails_the_gate_and_is_listed(tmp_path):
    cfg = params_file(tmp_path, "tri.params", MC_ROLL_P=7.0, MC_PITCH_P=6.5)
    with vehicle() as v:
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url, params_file=cfg))
    assert by_name(gates)["parameters"] == G.Gate(
        "parameters", False, f"1 parameter(s) differ from {cfg}: MC_ROLL_P 6.5 (file 7.0)", {"differences": 1})
    assert r.param_diff == [{"name": "MC_ROLL_P", "file": 7.0, "vehicle": 6.5}]
    assert [g.name for g in gates if not g.passed] == ["parameters"]
    assert gates[-1] == G.Gate("operator", True, "simulation (loopback links)")   # a simulation asks nobody


def test_the_options_file_wins_over_the_plans(tmp_path):
    plan_cfg = params_file(tmp_path, "plan.params", MC_ROLL_P=7.0)
    opt_cfg = params_file(tmp_path, "opt.params", MC_ROLL_P=6.5)
    plan = replace(the_plan(), params_file=plan_cfg)
    with vehicle() as v:
        gates, _, _, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url, params_file=opt_cfg,
                                              params_text=("generated", "param set MC_ROLL_P 9.0\n")), plan=plan)
        assert by_name(gates)["parameters"].detail == f"vehicle parameters equal {opt_cfg} (1 compared)"
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url), plan=plan)
    assert by_name(gates)["parameters"].detail == f"1 parameter(s) differ from {plan_cfg}: MC_ROLL_P 6.5 (file 7.0)"
    assert r.param_diff == [{"name": "MC_ROLL_P", "file": 7.0, "vehicle": 6.5}]


def test_a_configuration_text_is_compared_under_its_label():
    with vehicle() as v:
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url,
                                              params_text=("tri (generated)", "param set MC_ROLL_P 7.25\n")))
    assert by_name(gates)["parameters"] == G.Gate(
        "parameters", False, "1 parameter(s) differ from tri (generated): MC_ROLL_P 6.5 (file 7.25)",
        {"differences": 1})
    assert r.param_diff == [{"name": "MC_ROLL_P", "file": 7.25, "vehicle": 6.5}]


def test_without_a_configuration_the_gate_passes_on_the_pull_alone():
    with vehicle() as v:
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url))
    n = len(vehicle_params())
    assert by_name(gates)["parameters"] == G.Gate("parameters", True, f"{n} parameters pulled (no configuration "
                                                                      "file named)")
    assert r.param_diff == [] and r.params_text is not None and r.vehicle["px4_version"] == "1.16.0 official"


def test_a_bad_configuration_is_refused_naming_its_source(tmp_path):
    cfg = tmp_path / "bad.params"
    cfg.write_text("param set MC_ROLL_P abc\n")
    with pytest.raises(InputError, match="^" + re.escape(f"{cfg}:1: MC_ROLL_P")):
        gates_run(RunOptions(mavsdk_url=MAVSDK, link_url="udpout:127.0.0.1:9", params_file=str(cfg)))
    with pytest.raises(InputError, match="^tri \\(generated\\):1: MC_ROLL_P"):
        gates_run(RunOptions(mavsdk_url=MAVSDK, link_url="udpout:127.0.0.1:9",
                             params_text=("tri (generated)", "param set MC_ROLL_P abc\n")))


@pytest.mark.parametrize("opt_allow, plan_allow", [(True, False), (False, True), (False, False)])
def test_allow_diff_from_the_option_or_the_plan(tmp_path, opt_allow, plan_allow):
    cfg = params_file(tmp_path, "tri.params", MC_ROLL_P=7.0)
    plan = the_plan()
    plan = replace(plan, gates=replace(plan.gates, allow_param_diff=plan_allow))
    with vehicle() as v:
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url, params_file=cfg,
                                              allow_diff=opt_allow), plan=plan)
    allowed = opt_allow or plan_allow
    p = by_name(gates)["parameters"]
    assert p.passed is allowed
    assert p.detail == f"1 parameter(s) differ from {cfg}: MC_ROLL_P 6.5 (file 7.0)" + \
        (" (--allow-diff: flying anyway)" if allowed else "")
    assert r.param_diff == [{"name": "MC_ROLL_P", "file": 7.0, "vehicle": 6.5}]


@pytest.mark.parametrize("version, known", [(0x011000FF, True), (0x010E00FF, False)])
def test_names_the_vehicle_lacks_are_judged_by_its_own_px4_version(tmp_path, monkeypatch, version, known):
    # EKF2_RNG_FOG is a PX4 v1.16 parameter, not a v1.14 one; MC_ROLL_PP is nobody's
    monkeypatch.setattr(param_vehicle, "PX4_V1_16_0_SW_VERSION", version)
    params = vehicle_params()
    del params["EKF2_RNG_FOG"]
    cfg = params_file(tmp_path, "tri.params", EKF2_RNG_FOG=3.0, MC_ROLL_PP=1.0)
    with vehicle(params) as v:
        gates, _, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url, params_file=cfg))
    p = by_name(gates)["parameters"]
    assert r.vehicle["px4_version"] == ("1.16.0 official" if known else "1.14.0 official")
    misspelt = {"name": "MC_ROLL_PP", "file": 1.0, "vehicle": None}
    if known:
        assert r.param_diff == [misspelt]
        assert p.extra == {"differences": 1, "not_on_vehicle": ["EKF2_RNG_FOG"]}
        assert p.detail.endswith("; not on this vehicle, not compared: 1 other(s): EKF2_RNG_FOG")
    else:
        assert sorted(r.param_diff, key=lambda x: x["name"]) == [{"name": "EKF2_RNG_FOG", "file": 3.0,
                                                                   "vehicle": None}, misspelt]
        assert p.extra == {"differences": 2}
    assert p.passed is False


def test_the_output_channels_the_vehicle_names_are_set_on_the_tracker():
    with vehicle(vehicle_params(PWM_MAIN_FUNC1=103, PWM_MAIN_FUNC2=201, PWM_MAIN_FUNC3=101,
                                PWM_MAIN_FUNC4=102)) as v:
        _, _, _, s = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url))
    assert (s.tel.motor_channels, s.tel.servo_channels) == ([3, 4, 1], [2])
    # outputs that are not three motors and a servo (every PWM_MAIN_FUNC 0 here) leave the tracker's defaults
    with vehicle() as v:
        _, _, _, s = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url))
    assert (s.tel.motor_channels, s.tel.servo_channels) == ([1, 2, 3], [4])


def test_a_vehicle_gone_fails_the_parameters_gate_and_the_rest_are_still_judged(monkeypatch):
    assert preflight._LINK_HEARTBEAT_S == 10.0
    monkeypatch.setattr(preflight, "_LINK_HEARTBEAT_S", 0.3)   # the wait is the constant's, shortened here
    with vehicle() as v:
        url = v.url
    gates, logs, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=url))
    p = by_name(gates)["parameters"]
    assert p.passed is False
    assert p.to_dict() == {"gate": "parameters", "passed": False,
                           "detail": f"cannot pull the parameters: {url}: no heartbeat from vehicle within 0.3 s"}
    assert [g.name for g in gates] == ORDER and [g.name for g in gates if not g.passed] == ["parameters"]
    assert logs == set() and r.params_text is None and r.param_diff == [] and "px4_version" not in r.vehicle
    assert kinds(r, "log_list_failed") == []


# ------------------------------------------------------------------ the logs before the flight
def test_no_log_list_without_a_download(tmp_path):
    with vehicle(logs=tmp_path) as v:
        put_logs(tmp_path)
        gates, logs, _, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url, download_log=False))
    assert logs == set() and "LOG_REQUEST_LIST" not in v.received and G.gates_passed(gates)


def test_a_log_list_failure_is_recorded_and_the_gate_stands(monkeypatch):
    # the parameter vehicle alone does not answer the log protocol: the list times out (shortened here)
    monkeypatch.setattr(log_download.list_logs, "__defaults__", (0.2, 1))
    with vehicle(log_protocol=False) as v:
        gates, logs, r, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=v.url))
    assert logs == set()
    (e,) = kinds(r, "log_list_failed")
    assert e == {"t_s": 6.0, "kind": "log_list_failed",
                 "detail": f"{v.url}: no complete LOG_ENTRY list within 1 x 0.2 s"}
    assert by_name(gates)["parameters"].passed and r.params_text is not None


# ------------------------------------------------------------------ the operator
def test_off_a_simulation_the_operator_types_the_plans_name(tmp_path):
    # 127.1 is 127.0.0.1 written short: the parameter vehicle answers, but the link does not read as loopback,
    # as a radio's would not; the API link alone on loopback does not make a simulation
    asked: list[str] = []
    with vehicle() as v:
        url = f"udpout:127.1:{v.port}"
        gates, _, _, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=url,
                                              confirm=lambda p: asked.append(p) or " fly acceptance\n"))
        assert asked == ["Not a simulation. Type 'fly acceptance' to arm and fly: "]
        assert gates[-1] == G.Gate("operator", True, "operator confirmed") and G.gates_passed(gates)
        gates, _, _, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, link_url=url, confirm=lambda p: "fly"))
    assert gates[-1] == G.Gate("operator", False, "no operator confirmation (type it at the prompt, or --yes)")


@pytest.mark.parametrize("kw, detail", [
    (dict(yes=True), "--yes given"),
    (dict(simulation=True), "simulation (loopback links)"),
    (dict(), "no operator confirmation (type it at the prompt, or --yes)"),   # nobody to ask
])
def test_off_loopback_yes_a_declared_simulation_or_nobody_to_ask(kw, detail):
    gates, _, _, _ = gates_run(RunOptions(mavsdk_url="udpin://0.0.0.0:14540", **kw))
    assert gates[-1] == G.Gate("operator", bool(kw), detail)
    assert [g.name for g in gates] == ORDER


def test_yes_or_a_simulation_asks_nobody():
    asked: list[str] = []
    confirm = lambda p: asked.append(p) or "fly acceptance"  # noqa: E731
    for kw in (dict(yes=True), dict(simulation=True)):
        gates, _, _, _ = gates_run(RunOptions(mavsdk_url="udpin://0.0.0.0:14540", confirm=confirm, **kw))
        assert gates[-1].passed and asked == []
    gates, _, _, _ = gates_run(RunOptions(mavsdk_url=MAVSDK, simulation=False, confirm=confirm))
    assert asked == ["Not a simulation. Type 'fly acceptance' to arm and fly: "]
    assert gates[-1].detail == "operator confirmed"


def test_a_failed_gate_means_no_confirmation_is_asked():
    asked: list[str] = []
    gates, _, _, _ = gates_run(RunOptions(mavsdk_url="udpin://0.0.0.0:14540",
                                          confirm=lambda p: asked.append(p) or "fly acceptance"),
                               during=telemetry(5020, 7000, battery=54))
    assert asked == [] and [g.name for g in gates] == ORDER[:-1]
    assert by_name(gates)["battery"] == G.Gate("battery", False, "battery 54 % (plan minimum 55 %)",
                                               {"battery_pct": 54.0})
