"""The hover-test runner: gates, segments, the safety envelope and the abort, through MAVSDK.

MAVSDK (the native ``mavsdk`` 4.x binding) commands the flight on the vehicle's API link (Action: arm,
land, hold, kill; Offboard: position set-points) and delivers its telemetry. Telemetry is read through
MAVSDK's MavlinkDirect plugin rather than its Telemetry plugin because the hover test needs the
autopilot's own timestamps (``time_boot_ms``) on every sample, and the raw fields that Telemetry does not
expose (OPTICAL_FLOW_RAD quality, DISTANCE_SENSOR, SERVO_OUTPUT_RAW, SYS_STATUS health bits).
Parameters (pull and diff against the configuration file) and the ULog download go through
:mod:`tricopter_gcs.link` (pymavlink): MAVSDK 4.x's Param plugin reads one parameter at a time by name and
cannot diff a whole configuration, and the project's verified log downloader already exists there.

Every time here is autopilot time (the newest ``time_boot_ms``), except two limits that cannot be: the
link's silence (no message = no autopilot time) and the wait to confirm landing after an abort; both are
wall-clock limits of the ground side and are named so.

The runner returns a :class:`RunResult`; it prints nothing (the CLI renders; ``progress`` gets a dict).
"""
from __future__ import annotations

import json
import logging
import math
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.envelope import Breach, VehicleState, check_envelope
from tricopter_gcs.flight.gates import (EST_POS_HORIZ_REL, EXIT_ABORTED, EXIT_FAIL, EXIT_INPUT, EXIT_NO_VEHICLE,
                                        EXIT_PASS, EXIT_UNCONFIRMED, MAIN_OFFBOARD, Gate)
from tricopter_gcs.flight.link_budget import Arrivals, stream_bytes_per_s, stream_rates
from tricopter_gcs.flight.metrics import Criterion, SegmentRecord, Series, evaluate_segment
from tricopter_gcs.flight.plan import Plan, Segment
from tricopter_gcs.px4.modes import MainMode, SubMode, decode_custom_mode

__all__ = ["RunOptions", "RunResult", "HoverTest", "EXIT_PASS", "EXIT_FAIL", "EXIT_INPUT", "EXIT_NO_VEHICLE",
           "EXIT_ABORTED", "EXIT_UNCONFIRMED", "TELEMETRY_MESSAGES"]

log = logging.getLogger(__name__)

# the exit codes, the vehicle and sensor constants the gates judge and the gate verdicts: flight/gates.py
ARMED_FLAG = 128
# PX4 custom modes
MAIN_AUTO = MainMode.AUTO
SUB_LOITER, SUB_LAND = SubMode.LOITER, SubMode.LAND
LANDED_ON_GROUND = 1

TELEMETRY_MESSAGES = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED",
                      "OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "BATTERY_STATUS", "ESTIMATOR_STATUS", "STATUSTEXT",
                      "SERVO_OUTPUT_RAW")
#: wall-clock limits of the ground side
CONNECT_TIMEOUT_S = 30.0
GATE_WALL_TIMEOUT_S = 20.0
COMMAND_RETRY_WALL_S = 1.0
#: a take-off, step or goto that has not reached its set-point this long after its ramp: abort
SETPOINT_TIMEOUT_S = 15.0
#: wall seconds to wait after disarm for the flight's log to be listed (and its size to hold still)
LOG_APPEAR_TIMEOUT_S = 15.0
TAKEOFF_REACHED_M = 0.05
#: autopilot seconds of offboard set-points before asking for offboard
OFFBOARD_PRESTREAM_S = 0.3


@dataclass
class RunOptions:
    mavsdk_url: str                       # e.g. udpin://127.0.0.1:14540 (the API link)
    link_url: str | None = None           # e.g. udpout:127.0.0.1:18570 (parameters, logs); None: neither
    out_dir: Path = Path("hover-results")
    params_file: str | None = None        # overrides the plan's params_file
    allow_diff: bool = False
    yes: bool = False
    simulation: bool | None = None        # None: decided from the URLs (loopback = simulation)
    confirm: Callable[[str], str] | None = None   # asks the operator (returns the typed text)
    progress: Callable[[dict], None] | None = None
    download_log: bool = True
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    link_baud: int | None = None          # the vehicle's serial baud rate (None: a network link)
    link_stats: Callable[[], dict] | None = None   # the router's figures (link/router.py), when there is one
    say: Callable[[str], None] | None = None       # one line for the operator (what the test waits for)


@dataclass
class RunResult:
    plan: Plan
    exit_code: int = EXIT_FAIL
    status: str = ""                      # passed, failed, gate_failed, aborted, unconfirmed, no_vehicle
    message: str = ""
    setpoint_mode: str = ""
    vehicle: dict[str, Any] = field(default_factory=dict)
    gates: list[dict[str, Any]] = field(default_factory=list)
    segments: list[SegmentRecord] = field(default_factory=list)
    criteria: list[Criterion] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    abort: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    telemetry: list[dict[str, Any]] = field(default_factory=list)
    setpoints: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, x, y, h, yaw
    params_text: str | None = None
    param_diff: list[dict[str, Any]] = field(default_factory=list)
    log: dict[str, Any] | None = None
    origin: dict[str, float] | None = None
    landed_confirmed: bool | None = None
    t_armed_s: float | None = None
    t_disarmed_s: float | None = None
    wall_s: dict[str, float] = field(default_factory=dict)
    motor_channels: list[int] = field(default_factory=lambda: [1, 2, 3])
    servo_channels: list[int] = field(default_factory=lambda: [4])   # every output with function 201 (Servo 1)


class _Stop(Exception):
    pass


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class HoverTest:
    """``HoverTest(plan, options).run()`` -> :class:`RunResult`. :meth:`request_stop` (any thread, e.g. a
    signal handler) aborts the flight like an envelope breach."""

    def __init__(self, plan: Plan, options: RunOptions) -> None:
        self.plan = plan
        self.opt = options
        self.r = RunResult(plan=plan, setpoint_mode=plan.setpoints)
        self._q: "queue.Queue[tuple[str, str]]" = queue.Queue()
        self._stop_reason: str | None = None
        self.s = VehicleState()
        self._clock_ms: int | None = None
        self._armed = False
        self._mode = (0, 0)
        self._landed_state = 0
        self._heartbeat: dict[str, Any] | None = None
        self._sys_status: dict[str, Any] | None = None
        self._est_flags: int | None = None
        self._origin: tuple[float, float, float, float] | None = None   # n, e, d, yaw
        self._last_rx_wall = time.monotonic()
        self._z_ned = 0.0
        self._yaw = 0.0
        self._yaw_unwrapped: float | None = None
        self._servo_raw: list[int] | None = None
        self._mav: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._direct: Any = None
        self._sp = (0.0, 0.0, 0.0, 0.0)
        self._t_last_sp: float | None = None
        # during the take-off there is no yaw set-point (NaN: the autopilot holds its heading, as PX4's own
        # take-off does); the heading at its end is the plan's yaw reference. PX4's MC-tilt allocation leaves
        # rotor drag out of yaw, so the vehicle turns at lift-off until the yaw-rate integrator finds the hover
        # tilt (0.4-2.5 rad/s measured): pulling it back to the arming heading made its yaw loop ring and diverge
        self._yaw_free = True
        self._segment_label = "gates"
        self._offboard_started = False
        self._logs_before: set[tuple[int, int]] = set()
        self._sysid: int | None = None
        self._takeoff_alt_before: float | None = None
        self._arrivals = Arrivals()

    # ------------------------------------------------------------------ public
    def request_stop(self, reason: str = "operator") -> None:
        self._stop_reason = reason

    def run(self) -> RunResult:
        t0 = time.monotonic()
        r = self.r
        try:
            if not self._connect():
                r.exit_code, r.status = EXIT_NO_VEHICLE, "no_vehicle"
                return r
            r.wall_s["connect"] = time.monotonic() - t0
            gates = self._gates()
            if not G.gates_passed(gates):
                r.exit_code, r.status = EXIT_FAIL, "gate_failed"
                r.message = G.failed_gates_message(gates)
                return r
            r.wall_s["gates"] = time.monotonic() - t0 - r.wall_s["connect"]
            t_fly = time.monotonic()
            self._fly()
            r.wall_s["flight"] = time.monotonic() - t_fly
        finally:
            self._close_mavsdk()
        if r.t_armed_s is not None and self.opt.download_log and self.opt.link_url and r.landed_confirmed:
            t_log = time.monotonic()
            self._download_log()
            r.wall_s["log_download"] = time.monotonic() - t_log
        self._evaluate()
        r.wall_s["total_before_results"] = time.monotonic() - t0
        return r

    # ------------------------------------------------------------------ events and telemetry
    def _event(self, kind: str, **kw: Any) -> None:
        e = {"t_s": self._now(), "kind": kind, **kw}
        self.r.events.append(e)
        log.info("event %s", e)

    def _now(self) -> float | None:
        return None if self._clock_ms is None else self._clock_ms * 1e-3

    def _on_message(self, msg: Any, _ud: Any) -> None:  # MAVSDK's thread: only queue it
        if msg.message_name == "HEARTBEAT" and self._sysid is None and '"autopilot":12' in msg.fields_json.replace(" ", ""):
            self._sysid = int(msg.system_id)  # PX4 SITL instance N is system N+1
        self._q.put((msg.message_name, msg.fields_json))
        self._last_rx_wall = time.monotonic()  # here, not in _pump: a blocking MAVSDK call is not a silent link

    def _pump(self, timeout_s: float) -> int:
        """Handle every queued message (waiting up to ``timeout_s`` wall for the first); returns the count."""
        n = 0
        try:
            item = self._q.get(timeout=timeout_s)
        except queue.Empty:
            return 0
        while True:
            self._handle(*item)
            n += 1
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
        return n

    def _handle(self, name: str, fields_json: str) -> None:
        try:
            f = json.loads(fields_json)
        except ValueError:
            return
        tb = f.get("time_boot_ms")
        if isinstance(tb, int) and name in ("ATTITUDE", "LOCAL_POSITION_NED", "DISTANCE_SENSOR"):
            if self._clock_ms is None or tb >= self._clock_ms:
                self._clock_ms = tb
        if self._clock_ms is None:
            return
        t = self._clock_ms * 1e-3
        self._arrivals.add(name, t)
        s = self.s
        s.t_s = t
        row: dict[str, Any] | None = None
        if name == "HEARTBEAT":
            if int(f.get("autopilot", 0)) == 8:  # MAV_AUTOPILOT_INVALID: not the autopilot
                return
            first = self._heartbeat is None
            self._heartbeat = f
            armed = bool(int(f["base_mode"]) & ARMED_FLAG)
            mode = decode_custom_mode(int(f["custom_mode"]))
            if first:  # the state found at connection, not a transition
                self._event("vehicle_state", armed=armed, main_mode=mode[0], sub_mode=mode[1])
                self._armed, self._mode = armed, mode
            if armed != self._armed:
                self._event("armed" if armed else "disarmed")
                if armed:
                    self.r.t_armed_s = t
                    s.t_armed_s = t
                else:
                    self.r.t_disarmed_s = t
            if mode != self._mode:
                self._event("mode", main_mode=mode[0], sub_mode=mode[1])
            self._armed, self._mode = armed, mode
            row = {"armed": int(armed), "main_mode": mode[0], "sub_mode": mode[1]}
        elif name == "EXTENDED_SYS_STATE":
            ls = int(f.get("landed_state", 0))
            if ls != self._landed_state:
                self._event("landed_state", landed_state=ls)
            self._landed_state = ls
            row = {"landed_state": ls}
        elif name == "SYS_STATUS":
            self._sys_status = f
            b = int(f.get("battery_remaining", -1))
            if b >= 0:
                s.battery_pct = float(b)
            row = {"battery_pct": b, "voltage_v": int(f.get("voltage_battery", 0)) * 1e-3,
                   "health": int(f.get("onboard_control_sensors_health", 0))}
        elif name == "BATTERY_STATUS":
            b = int(f.get("battery_remaining", -1))
            if b >= 0:
                s.battery_pct = float(b)
            row = {"battery_pct": b}
        elif name == "ATTITUDE":
            s.roll_rad, s.pitch_rad = float(f["roll"]), float(f["pitch"])
            s.yaw_rate_rad_s = float(f["yawspeed"])
            self._yaw = float(f["yaw"])
            row = {"roll_rad": s.roll_rad, "pitch_rad": s.pitch_rad, "yaw_rad": self._yaw,
                   "yaw_rate_rad_s": s.yaw_rate_rad_s}
        elif name == "LOCAL_POSITION_NED":
            n, e, d = float(f["x"]), float(f["y"]), float(f["z"])
            self._z_ned = d
            s.vn_m_s, s.ve_m_s = float(f["vx"]), float(f["vy"])
            s.t_position_s = t
            if self._origin is not None:
                o = self._origin
                s.x_m, s.y_m, s.height_m = n - o[0], e - o[1], -(d - o[2])
            row = {"n_m": n, "e_m": e, "d_m": d, "vn_m_s": s.vn_m_s, "ve_m_s": s.ve_m_s, "vd_m_s": float(f["vz"])}
            if self._origin is not None:
                row.update({"x_m": s.x_m, "y_m": s.y_m, "height_m": s.height_m,
                            "yaw_rel_rad": _wrap(self._yaw - self._origin[3])})
            if self._servo_raw is not None:
                row["servo"] = self._servo_norm()
                row["motor_max"] = self._motor_max()
        elif name == "OPTICAL_FLOW_RAD":
            s.flow_quality = int(f.get("quality", 0))
            s.t_flow_s = t
            row = {"flow_quality": s.flow_quality}
        elif name == "DISTANCE_SENSOR":
            if int(f.get("orientation", 25)) != 25:
                return
            dist = int(f["current_distance"])
            valid = int(f["min_distance"]) <= dist <= int(f["max_distance"]) and int(f.get("signal_quality", 0)) != 1
            s.range_valid = valid
            if valid:
                s.t_range_s = t
            row = {"range_m": dist * 0.01, "range_valid": int(valid)}
        elif name == "ESTIMATOR_STATUS":
            self._est_flags = int(f.get("flags", 0))
            s.position_valid = bool(self._est_flags & EST_POS_HORIZ_REL)
            row = {"estimator_flags": self._est_flags}
        elif name == "SERVO_OUTPUT_RAW":
            if int(f.get("port", 0)) != 0:
                return
            self._servo_raw = [int(f.get(f"servo{k}_raw", 0)) for k in range(1, 17)]
            row = {f"servo{k}_raw": self._servo_raw[k - 1] for k in range(1, 17) if self._servo_raw[k - 1]}
        elif name == "STATUSTEXT":
            text = str(f.get("text", "")).rstrip("\x00")
            self._event("statustext", severity=int(f.get("severity", 6)), text=text)
            return
        if row is not None:
            row["t_s"] = t
            row["message"] = name
            self.r.telemetry.append(row)

    def _servo_norm(self) -> float:
        # the first Servo-1 output that carries a value (a configuration may assign the function twice)
        for ch in self.r.servo_channels:
            raw = self._servo_raw[ch - 1] if self._servo_raw else 0
            if raw:
                return (raw - 1500) / 500.0
        return float("nan")

    def _motor_max(self) -> float:
        if not self._servo_raw:
            return float("nan")
        vals = [self._servo_raw[c - 1] for c in self.r.motor_channels]
        if not all(vals):
            return float("nan")
        return (max(vals) - 1000) / 1000.0

    def _wait(self, until: Callable[[], bool], wall_timeout_s: float, sim_timeout_s: float | None = None,
              check: Callable[[], None] | None = None) -> bool:
        """Pump messages until ``until()``; False on a wall or autopilot-time timeout."""
        wall_end = time.monotonic() + wall_timeout_s
        t0 = self._now()
        while not until():
            if time.monotonic() > wall_end:
                return False
            self._pump(0.05)
            if check is not None:
                check()
            now = self._now()
            if sim_timeout_s is not None and t0 is not None and now is not None and now - t0 > sim_timeout_s:
                return False
        return True

    # ------------------------------------------------------------------ connect
    def _connect(self) -> bool:
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.offboard import Offboard

        r = self.r
        self._mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        res = self._mav.add_any_connection(self.opt.mavsdk_url)
        if int(res) != 0:
            raise InputError(f"--mavsdk-url {self.opt.mavsdk_url!r}: MAVSDK cannot open it ({res.name})")
        self._system = self._mav.first_autopilot(self.opt.connect_timeout_s)
        if self._system is None:
            r.message = f"no autopilot on {self.opt.mavsdk_url} within {self.opt.connect_timeout_s:g} s"
            return False
        self._action = Action(self._system)
        self._offboard = Offboard(self._system)
        self._direct = MavlinkDirect(self._system)
        for name in TELEMETRY_MESSAGES:
            self._direct.subscribe_message(name, self._on_message)
        ok = self._wait(lambda: self._heartbeat is not None and self._clock_ms is not None, 10.0)
        if not ok:
            r.message = f"{self.opt.mavsdk_url}: the autopilot sends no heartbeat or timestamped telemetry"
            return False
        self._request_streams()
        return True

    def _request_streams(self) -> None:
        """Ask for the streams the test reads (PX4's onboard link does not send all of them by default);
        a vehicle that already streams them just acknowledges."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        from tricopter_gcs.flight.link_budget import QUIET_ON_SLOW_LINKS, STREAMS

        # rates the link can carry (flight/link_budget.py): full rates on a network link
        hz_of = stream_rates(self.opt.link_baud)
        self._event("stream_rates", baud=self.opt.link_baud, bytes_per_s=round(stream_bytes_per_s(hz_of)),
                    rates_hz={k: round(v, 2) for k, v in hz_of.items()})
        asks = [(STREAMS[n][0], int(1e6 / hz)) for n, hz in hz_of.items()]
        if hz_of != stream_rates(None):   # a slow link: PX4's other streams off, so the ones asked for fit
            asks += [(mid, -1) for mid in QUIET_ON_SLOW_LINKS]
        for mid, interval_us in asks:
            sysid = self._sysid or 1
            body = {"target_system": sysid, "target_component": 1, "command": 511, "confirmation": 0,
                    "param1": float(mid), "param2": float(interval_us), "param3": 0.0, "param4": 0.0,
                    "param5": 0.0, "param6": 0.0, "param7": 0.0}
            try:
                self._direct.send_message(MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                                                         target_system_id=sysid, target_component_id=1,
                                                         fields_json=json.dumps(body)))
            except Exception as exc:  # best effort: the defaults may do
                log.info("SET_MESSAGE_INTERVAL %d: %s", mid, exc)

    def _close_mavsdk(self) -> None:
        if self._mav is not None:
            try:
                self._mav.destroy()
            except Exception:  # pragma: no cover - teardown
                log.exception("MAVSDK teardown")
            self._mav = None

    # ------------------------------------------------------------------ gates
    def _gate(self, g: Gate) -> Gate:
        d = g.to_dict()
        self.r.gates.append(d)
        self._event("gate", **d)
        return g

    def _gates(self) -> list[Gate]:
        """Every gate, recorded as it is judged (the verdicts: flight/gates.py); the operator is asked only
        when every other gate passed."""
        plan, s = self.plan, self.s
        gw = plan.gates.sensor_window_s
        t_start = self._now() or 0.0
        # sensors need a window of autopilot time to be judged, and each gate's messages at least twice (a
        # period measured): on a slow link a message may come every second or two
        waiting = self._arrivals.missing()
        if waiting and self.opt.say is not None:
            self.opt.say(f"gates: waiting up to {GATE_WALL_TIMEOUT_S:g} s for " + ", ".join(waiting))
        self._event("gate_wait", waiting_for=waiting)
        self._wait(lambda: (self._now() or 0.0) - t_start >= gw + 0.2 and not self._arrivals.missing(),
                   GATE_WALL_TIMEOUT_S)
        self._event("gate_periods", **{n: self._arrivals.period_s(n) for n in
                                       ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "LOCAL_POSITION_NED", "SYS_STATUS")})
        hb = self._heartbeat or {}
        vt, ap = int(hb.get("type", -1)), int(hb.get("autopilot", -1))
        self.r.vehicle = {"system_id": self._sysid, "mav_type": vt, "autopilot": ap, "url": self.opt.mavsdk_url}
        out = [self._gate(g) for g in G.vehicle_gates(vt, ap, self._armed)]
        out.append(self._gate(self._param_gate()))
        ss = self._sys_status or {}
        inputs = G.SensorInputs(
            now_s=self._now() or 0.0, window_s=gw, t_flow_s=s.t_flow_s, t_range_s=s.t_range_s,
            t_position_s=s.t_position_s, flow_quality=s.flow_quality,
            sensors_present=int(ss.get("onboard_control_sensors_present", 0)),
            sensors_health=int(ss.get("onboard_control_sensors_health", 0)), estimator_flags=self._est_flags,
            arming_failures=G.arming_failures(e["text"] for e in self.r.events if e["kind"] == "statustext"),
            battery_pct=s.battery_pct, min_battery_pct=plan.gates.min_battery_pct,
            window_flow_s=self._arrivals.window_s("OPTICAL_FLOW_RAD", gw),
            window_range_s=self._arrivals.window_s("DISTANCE_SENSOR", gw),
            window_position_s=self._arrivals.window_s("LOCAL_POSITION_NED", gw))
        out += [self._gate(g) for g in G.readiness_gates(inputs)]
        sim = G.is_simulation(self.opt.mavsdk_url, self.opt.link_url, self.opt.simulation)
        if sim or self.opt.yes:
            out.append(self._gate(G.operator_gate(sim, self.opt.yes, None, "")))
        elif G.gates_passed(out):  # no confirmation is asked for a test that will not fly
            want = f"fly {plan.name}"
            typed = self.opt.confirm(f"Not a simulation. Type '{want}' to arm and fly: ") if self.opt.confirm else None
            out.append(self._gate(G.operator_gate(False, False, typed, want)))
        return out

    def _param_gate(self) -> Gate:
        from tricopter_gcs.io import read_text
        from tricopter_gcs.px4.param_file import format_qgc_params, parse_param_text
        from tricopter_gcs.px4.params import diff

        path = self.opt.params_file or self.plan.params_file
        if self.opt.link_url is None:  # --link-url none: the operator chose to fly without the comparison
            return G.parameters_gate_without_link(path)
        from tricopter_gcs.link.connection import open_link
        from tricopter_gcs.link.log_download import list_logs
        from tricopter_gcs.link.param_pull import pull
        from tricopter_gcs.link.vehicle_info import vehicle_info

        expected = None
        if path is not None:
            expected, _ = parse_param_text(read_text(path), source=path)
        try:
            with open_link(self.opt.link_url, heartbeat_timeout_s=10.0) as link:
                info = vehicle_info(link)
                rep = pull(link)
                if self.opt.download_log:
                    try:
                        self._logs_before = {(e.time_utc_s, e.size_bytes) for e in list_logs(link)}
                    except LinkError as exc:
                        self._event("log_list_failed", detail=str(exc))
        except LinkError as exc:
            return Gate("parameters", False, f"cannot pull the parameters: {exc}")
        self.r.params_text = format_qgc_params(rep.params)
        self.r.vehicle["px4_version"] = info.version_string
        vals = {p.name: p.value for p in rep.params.values()}
        channels = G.output_channels(vals)
        if channels is not None:
            self.r.motor_channels, self.r.servo_channels = channels
        if expected is None:
            return Gate("parameters", True, f"{len(rep.params)} parameters pulled (no configuration file named)")
        d = diff(expected, rep.params)
        rows = G.param_diff_rows(d)
        self.r.param_diff = rows
        return G.parameters_gate(rows, path, d.n_equal, self.opt.allow_diff or self.plan.gates.allow_param_diff)

    # ------------------------------------------------------------------ flight
    def _progress(self, seg: str) -> None:
        if self.opt.progress is None:
            return
        s = self.s
        sp = self._sp
        self.opt.progress({"segment": seg, "t_s": self._now(), "x_m": s.x_m, "y_m": s.y_m, "height_m": s.height_m,
                           "err_h_m": math.hypot(s.x_m - sp[0], s.y_m - sp[1]), "err_z_m": s.height_m - sp[2]})

    def _send_setpoint(self, force: bool = False) -> None:
        from mavsdk.plugins.offboard import PositionNedYaw

        now = self._now() or 0.0
        if not force and self._t_last_sp is not None and now - self._t_last_sp < 1.0 / self.plan.setpoint_rate_hz:
            return
        o = self._origin
        x, y, h, yaw = self._sp
        # NaN: no yaw set-point, the autopilot holds its heading (PX4 and the reference vehicle)
        yaw_abs = math.nan if self._yaw_free else _wrap(o[3] + yaw)
        self._offboard.set_position_ned(PositionNedYaw(o[0] + x, o[1] + y, o[2] - h, math.degrees(yaw_abs)))
        self._t_last_sp = now
        self.r.setpoints.append((now, x, y, h, yaw))

    def _check(self, phase: str) -> None:
        """Envelope, link silence and operator stop; raises _Stop(breach) on the first."""
        if self._stop_reason is not None:
            raise _Stop(Breach("operator", 0.0, 0.0, f"stopped by the operator ({self._stop_reason})"))
        env = self.plan.envelope
        b = G.telemetry_breach(time.monotonic() - self._last_rx_wall, env)
        if b is not None:
            raise _Stop(b)
        airborne, flow_checked = G.envelope_flags(phase, self.s.height_m, env)
        b = check_envelope(self.s, env, airborne=airborne, flow_checked=flow_checked)
        if b is not None:
            raise _Stop(b)
        if (self._offboard_started and self._armed and G.offboard_expected(self.plan.setpoints, phase)
                and self._mode[0] != MAIN_OFFBOARD):
            # the vehicle's own failsafe took over (it may act on a sensor loss before the envelope's timeout
            # runs out): name the cause the telemetry shows, if any
            raise _Stop(G.failsafe_breach(self.s, self._now() or 0.0, env, self._mode))
        if self._armed is False and self.r.t_armed_s is not None:
            raise _Stop(Breach("disarmed_in_flight", 0.0, 0.0, "the vehicle disarmed during the test"))

    def _fly(self) -> None:
        r = self.r
        try:
            self._arm_and_start()
            for seg in self.plan.segments:
                self._run_segment(seg)
            r.exit_code, r.status = EXIT_PASS, "completed"
        except _Stop as stop:
            b = stop.args[0]
            r.abort = {"reason": b.reason, "text": b.text, "value": b.value, "limit": b.limit, "t_s": self._now(),
                       "segment": self._segment_label, "action": self.plan.envelope.abort_action}
            self._event("abort", **r.abort)
            if r.t_armed_s is None and not self._armed:
                r.exit_code, r.status = EXIT_FAIL, "failed"
                r.message = b.text
                return
            self._abort(b)

    def _arm_and_start(self) -> None:
        from mavsdk.plugins.action import ActionError

        s = self.s
        # the take-off frame: where the vehicle stands when it arms
        n = e = d = yaw = 0.0
        last = [row for row in self.r.telemetry[-400:] if row["message"] == "LOCAL_POSITION_NED"][-10:]
        if last:
            n, e, d = (float(np.mean([row[k] for row in last])) for k in ("n_m", "e_m", "d_m"))
        yaw = self._yaw
        self._origin = (n, e, d, yaw)
        self.r.origin = {"n_m": n, "e_m": e, "d_m": d, "yaw_rad": yaw, "t_s": self._now()}
        s.x_m = s.y_m = s.height_m = 0.0
        self._segment_label = "arming"
        self._sp = (0.0, 0.0, 0.0, 0.0)
        self._send_setpoint(force=True)
        first = self.plan.segments[0]
        if first.type == "takeoff" and first.method == "px4":
            # PX4's take-off climbs to MIS_TAKEOFF_ALT (MAVSDK writes it); the value found is put back after
            try:
                self._takeoff_alt_before = float(self._action.get_takeoff_altitude())
                self._action.set_takeoff_altitude(float(first.height_m))
            except ActionError as exc:
                raise _Stop(Breach("takeoff_refused", 0.0, 0.0, f"cannot set MIS_TAKEOFF_ALT: {exc}")) from None
        self._event("arm_command")
        try:
            self._action.arm()
        except ActionError as exc:
            raise _Stop(Breach("arm_refused", 0.0, 0.0, f"arming refused: {exc}")) from None
        if not self._wait(lambda: self._armed, 5.0, check=lambda: self._check("arming")):
            raise _Stop(Breach("arm_refused", 0.0, 0.0, "the vehicle did not report armed"))
        first = self.plan.segments[0]
        if first.type == "takeoff" and first.method == "px4":
            return  # PX4 takes off by itself; offboard starts in Hold at the take-off height
        self._start_offboard()

    def _start_offboard(self) -> None:
        from mavsdk.plugins.offboard import OffboardError

        # a stream of set-points first (PX4 and the reference vehicle refuse offboard without one)
        t0 = self._now() or 0.0
        self._send_setpoint(force=True)
        self._wait(lambda: (self._now() or 0.0) - t0 >= OFFBOARD_PRESTREAM_S, 2.0, check=self._send_setpoint)
        try:
            self._offboard.start()
        except OffboardError as exc:
            raise _Stop(Breach("offboard_refused", 0.0, 0.0, f"offboard refused: {exc}")) from None
        # PX4 reports the mode change with its next heartbeat (1 Hz): wait for it before judging the mode
        if not self._wait(lambda: self._mode[0] == MAIN_OFFBOARD, 5.0, sim_timeout_s=2.5, check=self._send_setpoint):
            raise _Stop(Breach("offboard_refused", 0.0, 0.0, "the vehicle did not switch to offboard"))
        self._offboard_started = True

    def _run_segment(self, seg: Segment) -> None:
        from mavsdk.plugins.action import ActionError

        r = self.r
        self._segment_label = seg.label
        rec = SegmentRecord(segment=seg, t_start_s=self._now() or 0.0, sp_start=self._sp)
        r.segments.append(rec)
        self._event("segment_start", segment=seg.label, type=seg.type)
        t0 = rec.t_start_s
        if seg.type != "takeoff" and self._yaw_free:
            self._capture_heading()
        x, y, h, yaw = self._sp
        if seg.type == "land":
            self._land_and_confirm(reason=None)
            rec.sp_end = (x, y, 0.0, yaw)
            rec.t_end_s = self._now()
            rec.completed = bool(r.landed_confirmed)
            self._event("segment_end", segment=seg.label)
            if not r.landed_confirmed:
                raise _Stop(Breach("landing_unconfirmed", 0.0, 0.0, "landing and disarm could not be confirmed"))
            return
        if seg.type == "takeoff":
            target = (x, y, float(seg.height_m), yaw)
        elif seg.type == "step":
            target = (x + seg.dx_m, y + seg.dy_m, h + seg.dz_m, yaw + math.radians(seg.dyaw_deg))
        elif seg.type == "goto":
            target = (seg.x_m if seg.x_m is not None else x, seg.y_m if seg.y_m is not None else y,
                      seg.height_m if seg.height_m is not None else h,
                      math.radians(seg.yaw_deg) if seg.yaw_deg is not None else yaw)
        else:
            target = (x, y, h, yaw)
        rec.sp_end = target
        if seg.type == "takeoff" and seg.method == "px4":
            self._px4_takeoff(seg, target)
            rec.t_end_s = self._now()
            rec.completed = True
            self._event("segment_end", segment=seg.label)
            return
        use_hold = seg.type == "hold" and self.plan.setpoints == "hold"
        if use_hold:
            try:
                self._action.hold()
            except ActionError as exc:
                raise _Stop(Breach("hold_refused", 0.0, 0.0, f"Hold mode refused: {exc}")) from None
            self._event("px4_hold")
            self._wait(lambda: self._mode == (MAIN_AUTO, SUB_LOITER), 5.0, sim_timeout_s=2.5)
        elif self.plan.setpoints == "hold" and self._mode[0] != MAIN_OFFBOARD:
            self._send_setpoint(force=True)
            self._offboard.start()
            self._wait(lambda: self._mode[0] == MAIN_OFFBOARD, 5.0, sim_timeout_s=2.5)
        ramp = seg.type in ("takeoff", "goto")
        dist = math.dist(self._sp[:3], target[:3])
        ramp_s = dist / seg.climb_m_s if ramp else 0.0
        phase = "takeoff" if seg.type == "takeoff" else ("goto" if seg.type == "goto" else seg.type)
        start = self._sp
        if not ramp:
            self._sp = target
            if not use_hold:
                self._send_setpoint(force=True)
        while True:
            self._pump(0.05)
            now = self._now() or t0
            el = now - t0
            if ramp:
                a = min(1.0, el / ramp_s) if ramp_s > 0 else 1.0
                self._sp = tuple(start[k] + a * (target[k] - start[k]) for k in range(4))  # type: ignore[assignment]
            if not use_hold:
                self._send_setpoint()
            self._check(phase if el > ramp_s or seg.type != "takeoff" else "takeoff")
            self._progress(seg.label)
            if seg.type == "takeoff":
                if el >= ramp_s and abs(self.s.height_m - target[2]) < TAKEOFF_REACHED_M and el >= ramp_s + seg.duration_s:
                    break
                if el > ramp_s + SETPOINT_TIMEOUT_S:
                    raise _Stop(Breach("setpoint_not_reached", self.s.height_m, target[2],
                                       f"take-off height {target[2]:g} m not reached {SETPOINT_TIMEOUT_S:g} s after the climb"))
            elif el >= ramp_s + seg.duration_s:
                break
        rec.t_end_s = self._now()
        rec.completed = True
        self._event("segment_end", segment=seg.label)

    def _capture_heading(self) -> None:
        """End of the take-off: the heading now is the plan's yaw reference (yaw offsets count from it)."""
        o = self._origin
        self._yaw_free = False
        if o is not None:
            self._origin = (o[0], o[1], o[2], self._yaw)
            self.r.origin["yaw_rad"] = self._yaw
            self._event("heading_captured", yaw_rad=round(self._yaw, 4), turned_rad=round(_wrap(self._yaw - o[3]), 4))

    def _px4_takeoff(self, seg: Segment, target: tuple[float, float, float, float]) -> None:
        """PX4's own take-off (MAV_CMD_NAV_TAKEOFF through MAVSDK) to Hold at the height, then the plan's
        set-point mode: PX4 spools the motors up and handles its integrators on the ground itself."""
        from mavsdk.plugins.action import ActionError

        try:
            self._action.takeoff()
        except ActionError as exc:
            raise _Stop(Breach("takeoff_refused", 0.0, 0.0, f"take-off refused: {exc}")) from None
        t0 = self._now() or 0.0
        t_reached: float | None = None
        while True:
            self._pump(0.05)
            self._check("takeoff")
            self._progress(seg.label)
            now = self._now() or t0
            # PX4 v1.16.0 reported "Using default takeoff altitude: 0.4 m" for MIS_TAKEOFF_ALT 0.45: accept its
            # Hold within 0.1 m; the next segment's set-point is the plan's height
            at = abs(self.s.height_m - target[2]) < 2 * TAKEOFF_REACHED_M and self._mode == (MAIN_AUTO, SUB_LOITER)
            if at and t_reached is None:
                t_reached = now
            if t_reached is not None and now - t_reached >= seg.duration_s:
                break
            if now - t0 > target[2] / 0.1 + SETPOINT_TIMEOUT_S:
                raise _Stop(Breach("setpoint_not_reached", self.s.height_m, target[2],
                                   f"PX4's take-off did not reach {target[2]:g} m in Hold"))
        self._sp = target
        self._capture_heading()
        if self.plan.setpoints == "offboard" or self.plan.segments[1].type != "hold":
            self._start_offboard()

    # ------------------------------------------------------------------ abort and landing
    def _async(self, fn_name: str) -> None:
        """Fire an Action command without blocking the telemetry loop (the link may be gone)."""
        def done(result: Any, _ud: Any) -> None:
            self._q.put(("__ack__", json.dumps({"command": fn_name, "result": str(result)})))
        try:
            getattr(self._action, f"{fn_name}_async")(done)
        except Exception as exc:
            self._event("command_error", command=fn_name, detail=str(exc))

    def _landed_and_disarmed(self) -> bool:
        return not self._armed and self._landed_state in (LANDED_ON_GROUND, 0) and self.r.t_armed_s is not None

    def _land_and_confirm(self, reason: str | None) -> None:
        """Command a landing (repeated until the vehicle is in Land or on the ground) and wait until it is
        landed and disarmed. Wall-clock bounded by envelope.confirm_timeout_s."""
        env = self.plan.envelope
        self._segment_label = "land" if reason is None else "abort"
        wall_end = time.monotonic() + env.confirm_timeout_s
        t_cmd = -1e9
        t_on_ground: float | None = None
        self._event("land_command")
        while not self._landed_and_disarmed():
            if time.monotonic() > wall_end:
                break
            in_land = self._mode == (MAIN_AUTO, SUB_LAND)
            if not in_land and self._armed and time.monotonic() - t_cmd > COMMAND_RETRY_WALL_S:
                self._async("land")
                t_cmd = time.monotonic()
            self._pump(0.05)
            # a vehicle on the ground that does not disarm by itself (COM_DISARM_LAND) is disarmed
            if self._armed and self._landed_state == LANDED_ON_GROUND:
                now = self._now() or 0.0
                t_on_ground = now if t_on_ground is None else t_on_ground
                if now - t_on_ground > 4.0 and time.monotonic() - t_cmd > COMMAND_RETRY_WALL_S:
                    self._async("disarm")
                    t_cmd = time.monotonic()
            else:
                t_on_ground = None
            if self._stop_reason is not None and reason is None:
                reason = self._stop_reason  # Ctrl-C during the landing: keep landing
                self._event("operator_stop_during_land")
        ok = self._landed_and_disarmed() and time.monotonic() - self._last_rx_wall < env.telemetry_timeout_s
        self.r.landed_confirmed = ok
        if ok and self._takeoff_alt_before is not None:
            try:
                self._action.set_takeoff_altitude(self._takeoff_alt_before)
                self._event("takeoff_altitude_restored", value_m=self._takeoff_alt_before)
                self._takeoff_alt_before = None
            except Exception as exc:  # the flight is over; say so and go on
                self._event("command_error", command="set_takeoff_altitude", detail=str(exc))
        self._event("landed_and_disarmed" if ok else "landing_unconfirmed")

    def _abort(self, b: Breach) -> None:
        from mavsdk.plugins.action import ActionError

        env = self.plan.envelope
        r = self.r
        act = env.abort_action
        try:
            if act == "disarm" and self.s.height_m < env.disarm_below_m:
                self._event("abort_action", action="kill", height_m=self.s.height_m)
                self._async("kill")
            elif act == "hold_then_land" and b.reason not in ("telemetry_lost",):
                self._event("abort_action", action="hold", hold_s=env.abort_hold_s)
                try:
                    self._action.hold()
                except ActionError as exc:
                    self._event("command_error", command="hold", detail=str(exc))
                t_h = self._now() or 0.0
                self._wait(lambda: (self._now() or 0.0) - t_h >= env.abort_hold_s, env.confirm_timeout_s)
            else:
                self._event("abort_action", action="land")
        finally:
            self._land_and_confirm(reason=b.reason)
        if r.landed_confirmed:
            r.exit_code, r.status = EXIT_ABORTED, "aborted"
            r.message = f"aborted: {b.text}; the vehicle is landed and disarmed"
        else:
            r.exit_code, r.status = EXIT_UNCONFIRMED, "unconfirmed"
            r.message = (f"aborted: {b.text}; THE VEHICLE'S STATE COULD NOT BE CONFIRMED (armed "
                         f"{self._armed}, landed state {self._landed_state}, last message "
                         f"{time.monotonic() - self._last_rx_wall:.1f} s ago): check it before approaching")

    # ------------------------------------------------------------------ after the flight
    def _download_log(self) -> None:
        from tricopter_gcs.link.connection import open_link
        from tricopter_gcs.link.log_download import download_log, list_logs

        out = Path(self.opt.out_dir)
        try:
            with open_link(self.opt.link_url, heartbeat_timeout_s=10.0) as link:
                # The vehicle closes the log file at disarm: wait until the new log is listed with the same size
                # twice (still being written otherwise). New = not in the list taken before arming, by (time,
                # size): PX4's ids follow its directory listing (measured [3, 2, 1, 0] and [1, 0, 2, 3]), so they can shift. Measured in CI at
                # --speed 1: 10 lists in 3 s did not show PX4's new 18 MB log yet.
                entry, last_size, deadline = None, -1, time.monotonic() + LOG_APPEAR_TIMEOUT_S
                while time.monotonic() < deadline:
                    new = [e for e in list_logs(link) if (e.time_utc_s, e.size_bytes) not in self._logs_before
                           and e.size_bytes > 0]
                    if new:
                        cand = max(new, key=lambda e: (e.time_utc_s, e.id))
                        if entry is not None and cand.time_utc_s == entry.time_utc_s and cand.size_bytes == last_size:
                            entry = cand
                            break
                        entry, last_size = cand, cand.size_bytes
                    time.sleep(0.5)
                if entry is None:
                    self.r.log = {"ok": False, "detail": f"no new log on the vehicle within {LOG_APPEAR_TIMEOUT_S:g} s "
                                                         "after the flight"}
                    return
                res = download_log(link, entry, out / "flight.ulg")
                self.r.log = {"ok": True, "id": entry.id, "size_bytes": res.size_bytes, "path": "flight.ulg",
                              "duration_s": res.duration_s, "size_verified": res.size_bytes == entry.size_bytes}
        except Exception as exc:  # a failed download must not lose the results
            self.r.log = {"ok": False, "detail": f"{type(exc).__name__}: {exc}"}
        self._event("log_download", **self.r.log)

    def series(self) -> Series:
        rows = [row for row in self.r.telemetry if row["message"] == "LOCAL_POSITION_NED" and "x_m" in row]
        g = lambda k: np.array([row.get(k, np.nan) for row in rows], float)  # noqa: E731
        yaw = g("yaw_rel_rad")
        if len(yaw):
            yaw = np.unwrap(yaw)
        return Series(g("t_s"), g("x_m"), g("y_m"), g("height_m"), yaw, g("servo"), g("motor_max"))

    def _evaluate(self) -> None:
        r = self.r
        if r.t_armed_s is None:
            return
        s = self.series()
        for rec in r.segments:
            if not rec.completed or rec.t_end_s is None:
                continue
            crit, figs = evaluate_segment(rec, s)
            r.criteria += crit
            r.figures[rec.segment.label] = figs
        if r.t_armed_s is not None and r.t_disarmed_s is not None:
            r.figures["flight_s"] = r.t_disarmed_s - r.t_armed_s
        if r.status == "completed":
            r.exit_code, r.status, r.message = G.run_verdict(r.criteria)
