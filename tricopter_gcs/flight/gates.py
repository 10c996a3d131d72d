"""The verdicts of a hover test that are not the envelope or a criterion (pure: plain data in, results out):
the gates before arming (and the inputs they judge, taken from the telemetry tracker), the parameter
comparison, which envelope checks apply in which phase, the in-flight breach (the operator's stop, a silent
link, the envelope, the vehicle's own failsafe, a disarm), the cause named when the vehicle's failsafe acts
first, and the run's verdict from its criteria. The runner's modules (:mod:`.preflight`, :mod:`.sequence`)
gather the data over MAVSDK and the parameter link, call these, and record what they return.

Every time here is autopilot time (seconds), except ``silent_s`` of :func:`telemetry_breach` and
:func:`in_flight_breach`, which is the ground side's wall time (a silent link brings no autopilot time to
measure its silence with).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

from tricopter_gcs.flight.envelope import Breach, VehicleState, check_envelope
from tricopter_gcs.flight.metrics import Criterion
from tricopter_gcs.flight.plan import Envelope
from tricopter_gcs.flight.telemetry import TelemetryTracker
from tricopter_gcs.px4.params import HARDWARE_ONLY_WHY, PX4Param, diff, is_hardware_only
from tricopter_gcs.px4.modes import (EST_POS_HORIZ_REL, MAV_AUTOPILOT_PX4, MAV_TYPE_TRICOPTER, SENSOR_LASER,
                                     SENSOR_OPTICAL_FLOW, SENSOR_PREARM, MainMode)

__all__ = ["Gate", "SensorInputs", "EXIT_PASS", "EXIT_FAIL", "EXIT_INPUT", "EXIT_NO_VEHICLE", "EXIT_ABORTED",
           "EXIT_UNCONFIRMED", "MAV_TYPE_TRICOPTER", "MAV_AUTOPILOT_PX4", "MAIN_OFFBOARD", "SENSOR_OPTICAL_FLOW",
           "SENSOR_LASER", "SENSOR_PREARM", "EST_POS_HORIZ_REL", "FAILSAFE_CAUSE_AGE_S", "vehicle_gates", "fresh",
           "arming_failures", "sensor_inputs", "readiness_gates", "gates_passed", "failed_gates_message", "param_diff_rows", "split_absent", "parameters_gate",
           "parameters_gate_without_link", "parameters_verdict", "output_channels", "is_simulation", "operator_gate", "envelope_flags",
           "offboard_expected", "telemetry_breach", "failsafe_breach", "in_flight_breach", "run_verdict"]

EXIT_PASS, EXIT_FAIL, EXIT_INPUT, EXIT_NO_VEHICLE, EXIT_ABORTED, EXIT_UNCONFIRMED = 0, 1, 2, 3, 4, 5

MAIN_OFFBOARD = MainMode.OFFBOARD
#: when the vehicle's failsafe acts first, a sensor silent this long (autopilot time) is named as the cause
FAILSAFE_CAUSE_AGE_S = 0.25
#: the phases in which the vehicle is airborne under the plan's control (the minimum height, the range
#: finder, the estimator and, above flow_min_height_m, the optical flow are checked)
AIRBORNE_PHASES = ("hold", "step", "goto")
#: the phases flown offboard whatever the plan's set-point mode (in "hold" mode only holds are not)
OFFBOARD_PHASES = ("step", "goto", "takeoff")
#: at most this many differing parameters are listed in the gate's detail (all are in the results)
PARAM_DETAIL_MAX = 8
#: at most this many failed criteria are named in the run's message (all are in the results)
FAILED_NAMED_MAX = 6


@dataclass(frozen=True)
class Gate:
    """One gate's verdict; ``extra`` goes into the results beside it (a value the gate judged)."""

    name: str
    passed: bool
    detail: str
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"gate": self.name, "passed": bool(self.passed), "detail": self.detail, **self.extra}


# ------------------------------------------------------------------------------------------ gates
def vehicle_gates(mav_type: int, autopilot: int, armed: bool) -> list[Gate]:
    """The vehicle is a PX4 tricopter (HEARTBEAT type and autopilot), and it is disarmed."""
    return [Gate("vehicle", mav_type == MAV_TYPE_TRICOPTER and autopilot == MAV_AUTOPILOT_PX4,
                 f"HEARTBEAT type {mav_type}, autopilot {autopilot} (a PX4 tricopter is type {MAV_TYPE_TRICOPTER}, "
                 f"autopilot {MAV_AUTOPILOT_PX4})"),
            Gate("disarmed", not armed, "the vehicle is already armed" if armed else "the vehicle is disarmed")]


def fresh(now_s: float, t_s: float | None, window_s: float) -> bool:
    """A message of autopilot time ``t_s`` arrived within ``window_s`` before ``now_s`` (the edge counts)."""
    return t_s is not None and now_s - t_s <= window_s


def _reported_healthy(present: int, health: int, bit: int) -> bool:
    """SYS_STATUS: a sensor the vehicle does not report is not judged; one it reports must be healthy."""
    return not (present & bit) or bool(health & bit)


@dataclass(frozen=True)
class SensorInputs:
    """What the gates before arming judge, as the runner last saw it."""

    now_s: float                        # autopilot time of the newest message
    window_s: float                     # plan.gates.sensor_window_s
    t_flow_s: float | None = None       # newest OPTICAL_FLOW_RAD
    t_range_s: float | None = None      # newest valid DISTANCE_SENSOR
    t_position_s: float | None = None   # newest LOCAL_POSITION_NED
    flow_quality: int | None = None
    sensors_present: int = 0            # SYS_STATUS onboard_control_sensors_present
    sensors_health: int = 0             # SYS_STATUS onboard_control_sensors_health
    estimator_flags: int | None = None  # ESTIMATOR_STATUS flags (None: the vehicle sends none)
    arming_failures: tuple[str, ...] = ()   # STATUSTEXTs saying an arming check failed
    battery_pct: float | None = None
    min_battery_pct: float = 50.0       # plan.gates.min_battery_pct
    #: freshness windows per sensor where the link's measured periods widen them (a slow link: the runner's
    #: link budget, flight/link_budget.py); None: ``window_s``
    window_flow_s: float | None = None
    window_range_s: float | None = None
    window_position_s: float | None = None


def arming_failures(texts: Iterable[str]) -> tuple[str, ...]:
    """The STATUSTEXTs that say an arming check failed."""
    return tuple(t for t in texts if "Preflight Fail" in t or "Arming denied" in t)


def sensor_inputs(tel: TelemetryTracker, window_s: float, min_battery_pct: float,
                  statustexts: Iterable[str]) -> SensorInputs:
    """What the readiness gates judge, from the tracker's state and the STATUSTEXTs received so far; each
    sensor's window widened to the period its messages arrive at (a slow link)."""
    s, ss, arr = tel.s, tel.sys_status or {}, tel.arrivals
    return SensorInputs(
        now_s=tel.now or 0.0, window_s=window_s, t_flow_s=s.t_flow_s, t_range_s=s.t_range_s,
        t_position_s=s.t_position_s, flow_quality=s.flow_quality,
        sensors_present=int(ss.get("onboard_control_sensors_present", 0)),
        sensors_health=int(ss.get("onboard_control_sensors_health", 0)), estimator_flags=tel.est_flags,
        arming_failures=arming_failures(statustexts), battery_pct=s.battery_pct, min_battery_pct=min_battery_pct,
        window_flow_s=arr.window_s("OPTICAL_FLOW_RAD", window_s),
        window_range_s=arr.window_s("DISTANCE_SENSOR", window_s),
        window_position_s=arr.window_s("LOCAL_POSITION_NED", window_s))


def readiness_gates(i: SensorInputs) -> list[Gate]:
    """optical_flow, range_finder, local_position, arming_checks, battery (in this order)."""
    now, gw = i.now_s, i.window_s
    w_flow = gw if i.window_flow_s is None else i.window_flow_s
    w_range = gw if i.window_range_s is None else i.window_range_s
    w_pos = gw if i.window_position_s is None else i.window_position_s
    present, health = i.sensors_present, i.sensors_health
    out: list[Gate] = []
    flow_ok = fresh(now, i.t_flow_s, w_flow) and _reported_healthy(present, health, SENSOR_OPTICAL_FLOW)
    out.append(Gate("optical_flow", flow_ok,
                    "optical flow arriving and healthy" if flow_ok else
                    f"no healthy optical flow within {w_flow:.2g} s (last message "
                    f"{'never' if i.t_flow_s is None else f'{now - i.t_flow_s:.2f} s ago'}, SYS_STATUS health "
                    f"{'ok' if health & SENSOR_OPTICAL_FLOW else 'bad'})", {"quality": i.flow_quality}))
    range_ok = fresh(now, i.t_range_s, w_range) and _reported_healthy(present, health, SENSOR_LASER)
    out.append(Gate("range_finder", range_ok, "range finder valid and within its limits" if range_ok else
                    f"no valid range reading within {w_range:.2g} s"))
    est = i.estimator_flags
    pos_ok = fresh(now, i.t_position_s, w_pos) and (est is None or bool(est & EST_POS_HORIZ_REL))
    out.append(Gate("local_position", pos_ok,
                    ("local position valid" + (" (ESTIMATOR_STATUS: relative horizontal position)"
                                               if est is not None else "")) if pos_ok else
                    "the estimator's local position is not valid or not arriving"))
    fails = i.arming_failures
    prearm_ok = _reported_healthy(present, health, SENSOR_PREARM) and not fails
    out.append(Gate("arming_checks", prearm_ok, "no arming-check failure" if prearm_ok else
                    "arming checks fail: " + ("; ".join(fails) if fails else "SYS_STATUS pre-arm check unhealthy")))
    b = i.battery_pct
    bat_ok = b is not None and b >= i.min_battery_pct
    out.append(Gate("battery", bat_ok, f"battery {'unknown' if b is None else f'{b:.0f} %'} "
                    f"(plan minimum {i.min_battery_pct:g} %)", {"battery_pct": b}))
    return out


def gates_passed(gates: Sequence[Gate]) -> bool:
    """Every gate passed."""
    return all(g.passed for g in gates)


def failed_gates_message(gates: Sequence[Gate]) -> str:
    return "; ".join(g.detail for g in gates if not g.passed)


# ------------------------------------------------------------------------------------------ parameters
def param_diff_rows(d: Any) -> list[dict[str, Any]]:
    """The differences of a :class:`tricopter_gcs.px4.params.ParamDiff` (file = side A, vehicle = side B):
    changed values, type mismatches and parameters in the file the vehicle does not have (vehicle None).
    Parameters only on the vehicle are not differences: the file names what the test depends on."""
    rows = [{"name": a.name, "file": a.value, "vehicle": b.value} for a, b in d.changed]
    rows += [{"name": a.name, "file": a.value, "vehicle": f"type {b.type.name}"} for a, b in d.type_mismatch]
    rows += [{"name": a.name, "file": a.value, "vehicle": None} for a in d.only_in_a]
    return rows


def split_absent(rows: Sequence[Mapping[str, Any]], known_name: Callable[[str], bool] | None = None
                 ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(differences, not on this vehicle) of :func:`param_diff_rows`: a name the vehicle lacks is listed apart,
    as ``params push`` skips it, when it is a hardware PWM output parameter (a SITL build has no PWM driver) or
    a known PX4 parameter (``known_name``; None: every name is known); an unknown name (misspelt?) stays a
    difference, as push refuses it."""
    diffs, absent = [], []
    for x in rows:
        n = x["name"]
        if x["vehicle"] is None and (is_hardware_only(n) or known_name is None or known_name(n)):
            absent.append({"name": n, "file": x["file"],
                           "why": HARDWARE_ONLY_WHY if is_hardware_only(n) else "not on the vehicle"})
        else:
            diffs.append(dict(x))
    return diffs, absent


def parameters_gate(rows: Sequence[Mapping[str, Any]], path: str, n_equal: int, allow: bool,
                    absent: Sequence[Mapping[str, Any]] = ()) -> Gate:
    """The vehicle's parameters against the file ``path``: passes with no difference, or when differences are
    allowed (--allow-diff, gates.allow_param_diff), and says so; ``absent`` (names this vehicle lacks, see
    :func:`split_absent`) are named apart and are no difference."""
    if not rows:
        detail = f"vehicle parameters equal {path} ({n_equal} compared)"
    else:
        detail = (f"{len(rows)} parameter(s) differ from {path}: " +
                  ", ".join(f"{x['name']} {x['vehicle']} (file {x['file']})" for x in rows[:PARAM_DETAIL_MAX]) +
                  (" ..." if len(rows) > PARAM_DETAIL_MAX else "") + (" (--allow-diff: flying anyway)" if allow else ""))
    if absent:
        hw = [x["name"] for x in absent if x["why"] == HARDWARE_ONLY_WHY]
        other = [x["name"] for x in absent if x["why"] != HARDWARE_ONLY_WHY]
        parts = ([f"{len(hw)} hardware PWM output parameter(s) (a SITL build has no PWM driver): "
                  + _names(hw)] if hw else []) + ([f"{len(other)} other(s): " + _names(other)] if other else [])
        detail += f"; not on this vehicle, not compared: {'; '.join(parts)}"
    extra: dict[str, Any] = {"differences": len(rows)}
    if absent:
        extra["not_on_vehicle"] = [x["name"] for x in absent]
    return Gate("parameters", not rows or allow, detail, extra)


def _names(names: Sequence[str]) -> str:
    return ", ".join(names[:PARAM_DETAIL_MAX]) + (" ..." if len(names) > PARAM_DETAIL_MAX else "")


def parameters_gate_without_link(path: str | None) -> Gate:
    """No parameter link (``--link-url none``): the operator chose to fly without the comparison, so the gate
    is skipped, and says what was not compared."""
    return Gate("parameters", True, "skipped: no parameter link (--link-url none)" +
                ("" if path is None else f"; the vehicle's parameters are not compared with {path}"),
                {"skipped": True})


def parameters_verdict(expected: Mapping[str, PX4Param] | None, pulled: Mapping[str, PX4Param], path: str | None,
                       allow: bool, known_name: Callable[[str], bool] | None = None
                       ) -> tuple[Gate, list[dict[str, Any]]]:
    """(the parameters gate, the differences) of the parameters pulled from the vehicle against those of the
    configuration ``path`` names (``expected``; None: none named, the gate passes on the pull alone). Names the
    vehicle lacks are sorted as ``params push`` sorts them (:func:`split_absent`)."""
    if expected is None:
        return Gate("parameters", True, f"{len(pulled)} parameters pulled (no configuration file named)"), []
    d = diff(expected, pulled)
    rows, absent = split_absent(param_diff_rows(d), known_name)
    return parameters_gate(rows, str(path), d.n_equal, allow, absent), rows


def output_channels(values: Mapping[str, float]) -> tuple[list[int], list[int]] | None:
    """(motor channels in motor order 1, 2, 3; tilt-servo channels) from the PWM_MAIN_FUNCn values (101-103:
    motors 1-3, 201: servo 1), or None unless there are exactly three motors and a servo."""
    prefix = "PWM_MAIN_FUNC"
    motors = sorted((int(v), n) for n, v in values.items() if n.startswith(prefix) and 101 <= int(v) <= 103)
    servo = [n for n, v in values.items() if n.startswith(prefix) and int(v) == 201]
    if len(motors) != 3 or not servo:
        return None
    return [int(n[len(prefix):]) for _, n in motors], sorted(int(n[len(prefix):]) for n in servo)


# ------------------------------------------------------------------------------------------ the operator
def _is_loopback(url: str | None) -> bool:
    return url is not None and ("127.0.0.1" in url or "localhost" in url)


def is_simulation(mavsdk_url: str, link_url: str | None, simulation: bool | None = None) -> bool:
    """``simulation`` if given; otherwise a simulation when every link is on loopback."""
    if simulation is not None:
        return simulation
    return _is_loopback(mavsdk_url) and (link_url is None or _is_loopback(link_url))


def operator_gate(simulation: bool, yes: bool, typed: str | None, want: str) -> Gate:
    """A simulation or --yes passes; otherwise the operator must have typed ``want`` (``typed``: what was
    typed, None when nothing could be asked)."""
    if simulation or yes:
        return Gate("operator", True, "simulation (loopback links)" if simulation else "--yes given")
    ok = typed is not None and typed.strip() == want
    return Gate("operator", ok, "operator confirmed" if ok else
                "no operator confirmation (type it at the prompt, or --yes)")


# ------------------------------------------------------------------------------------------ in flight
def envelope_flags(phase: str, height_m: float, env: Envelope) -> tuple[bool, bool]:
    """(airborne, flow_checked) for :func:`tricopter_gcs.flight.envelope.check_envelope`: airborne in the
    plan's hold, step and goto phases; the optical flow checked while airborne at or above
    ``flow_min_height_m`` (below it the sensor reports quality 0 by design)."""
    airborne = phase in AIRBORNE_PHASES
    return airborne, airborne and height_m >= env.flow_min_height_m


def offboard_expected(setpoints: str, phase: str) -> bool:
    """The vehicle must be in offboard mode in this phase (once offboard has started)."""
    return setpoints == "offboard" or phase in OFFBOARD_PHASES


def telemetry_breach(silent_s: float, env: Envelope) -> Breach | None:
    """The link silent longer than ``telemetry_timeout_s`` (wall time)."""
    lim = env.telemetry_timeout_s
    if silent_s > lim:
        return Breach("telemetry_lost", silent_s, lim, f"telemetry silent for {silent_s:.1f} s of wall time "
                                                       f"(> {lim:g} s)")
    return None


def failsafe_breach(s: VehicleState, now_s: float, env: Envelope, mode: tuple[int, int]) -> Breach:
    """The vehicle left offboard mode by itself: its own failsafe acted (perhaps on a sensor loss before the
    envelope's timeout ran out). Names a silent range finder or optical flow (the flow only at or above
    ``flow_min_height_m``) as the cause, else the failsafe itself."""
    took = f"the vehicle left offboard mode by itself (mode {mode[0]}/{mode[1]}): its own failsafe took over"
    sensors = [("range_lost", s.t_range_s, "range finder")]
    if s.height_m >= env.flow_min_height_m:
        sensors.append(("flow_lost", s.t_flow_s, "optical flow"))
    for key, t_last, what in sensors:
        age = math.inf if t_last is None else now_s - t_last
        if age > FAILSAFE_CAUSE_AGE_S:
            return Breach(key, age, FAILSAFE_CAUSE_AGE_S, f"{what} silent for {age:.2f} s; {took}")
    return Breach("vehicle_failsafe", float(mode[0]), float(MAIN_OFFBOARD), took)


def in_flight_breach(phase: str, tel: TelemetryTracker, env: Envelope, setpoints: str, silent_s: float,
                     offboard_started: bool, t_armed_s: float | None, stop_reason: str | None) -> Breach | None:
    """The first reason to abort now, in this order: the operator's stop (``stop_reason``), the link silent
    (``silent_s``, wall time), the envelope in this phase, the vehicle out of offboard mode where the plan
    flies offboard (its own failsafe: the cause named), the vehicle disarmed after arming."""
    if stop_reason is not None:
        return Breach("operator", 0.0, 0.0, f"stopped by the operator ({stop_reason})")
    b = telemetry_breach(silent_s, env)
    if b is not None:
        return b
    airborne, flow_checked = envelope_flags(phase, tel.s.height_m, env)
    b = check_envelope(tel.s, env, airborne=airborne, flow_checked=flow_checked)
    if b is not None:
        return b
    if offboard_started and tel.armed and offboard_expected(setpoints, phase) and tel.mode[0] != MAIN_OFFBOARD:
        return failsafe_breach(tel.s, tel.now or 0.0, env, tel.mode)
    if tel.armed is False and t_armed_s is not None:
        return Breach("disarmed_in_flight", 0.0, 0.0, "the vehicle disarmed during the test")
    return None


# ------------------------------------------------------------------------------------------ the run's verdict
def run_verdict(criteria: Sequence[Criterion]) -> tuple[int, str, str]:
    """(exit code, status, message) of a completed flight: passed (exit 0) when every criterion passed,
    failed (exit 1) naming the failed ones otherwise."""
    failed = [c for c in criteria if not c.passed]
    if failed:
        return EXIT_FAIL, "failed", (f"{len(failed)} of {len(criteria)} criteria failed: " +
                                     ", ".join(f"{c.segment} {c.name}" for c in failed[:FAILED_NAMED_MAX]))
    return EXIT_PASS, "passed", f"all {len(criteria)} criteria passed"
