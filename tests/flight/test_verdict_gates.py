"""The gate verdicts and the runner's in-flight decisions (flight/gates.py), both sides of every rule and at its
edge: the vehicle and disarmed gates, the freshness window and SYS_STATUS health of each sensor gate, the
arming checks, the battery gate and that its result counts, the parameter diff (values, types, parameters only
in the file) and its gate, the output channels, the operator gate, which envelope checks apply in which phase
(the flow check not below flow_min_height_m), the link-silence limit, the failsafe cause, the run's verdict.
Then the runner's own gate sequence (HoverTest._gates, flight/preflight.py) on MAVLink fields as MAVSDK delivers them."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.envelope import VehicleState
from tricopter_gcs.flight.gates import Gate, SensorInputs
from tricopter_gcs.flight.metrics import Criterion
from tricopter_gcs.flight.plan import Envelope, parse_plan
from tricopter_gcs.px4.params import ParamType, PX4Param, diff

NOW = 50.0
WINDOW = 0.75          # exact in binary: NOW - WINDOW is exactly at the edge
EPS = 1e-6
ALL = 0xFFFFFFFF       # every SYS_STATUS bit: a check that reads the wrong bit is caught
BITS = {"optical_flow": G.SENSOR_OPTICAL_FLOW, "range_finder": G.SENSOR_LASER, "arming_checks": G.SENSOR_PREARM}
ORDER = ["optical_flow", "range_finder", "local_position", "arming_checks", "battery"]
TIMES = {"optical_flow": "t_flow_s", "range_finder": "t_range_s", "local_position": "t_position_s"}


def ok_inputs(**kw) -> SensorInputs:
    i = SensorInputs(now_s=NOW, window_s=WINDOW, t_flow_s=NOW, t_range_s=NOW - 0.1, t_position_s=NOW - 0.2,
                     flow_quality=173, sensors_present=ALL, sensors_health=ALL, estimator_flags=0xFF,
                     arming_failures=(), battery_pct=80.0, min_battery_pct=45.0)
    return replace(i, **kw)


def by_name(gates: list[Gate]) -> dict[str, Gate]:
    return {g.name: g for g in gates}


def failed(gates: list[Gate]) -> list[str]:
    return [g.name for g in gates if not g.passed]


# ------------------------------------------------------------------ vehicle and disarmed
@pytest.mark.parametrize("mav_type, autopilot, ok", [(15, 12, True), (14, 12, False), (16, 12, False),
                                                     (2, 12, False), (15, 11, False), (15, 13, False),
                                                     (15, 8, False), (-1, -1, False)])
def test_vehicle_gate_wants_a_px4_tricopter(mav_type, autopilot, ok):
    v, d = G.vehicle_gates(mav_type, autopilot, armed=False)
    assert (v.name, v.passed) == ("vehicle", ok)
    assert v.detail == f"HEARTBEAT type {mav_type}, autopilot {autopilot} (a PX4 tricopter is type 15, autopilot 12)"
    assert (d.name, d.passed, d.detail) == ("disarmed", True, "the vehicle is disarmed")


def test_disarmed_gate_refuses_an_armed_vehicle():
    v, d = G.vehicle_gates(15, 12, armed=True)
    assert v.passed and (d.name, d.passed, d.detail) == ("disarmed", False, "the vehicle is already armed")
    assert d.to_dict() == {"gate": "disarmed", "passed": False, "detail": "the vehicle is already armed"}


# ------------------------------------------------------------------ the freshness window
def test_fresh_at_the_edge_of_the_window_and_not_past_it():
    assert NOW - (NOW - WINDOW) == WINDOW
    assert G.fresh(NOW, NOW - WINDOW, WINDOW)
    assert not G.fresh(NOW, NOW - WINDOW - EPS, WINDOW)
    assert G.fresh(NOW, NOW, WINDOW) and G.fresh(NOW, NOW, 0.0)
    assert not G.fresh(NOW, None, WINDOW) and not G.fresh(NOW, None, math.inf)


def test_every_gate_passes_on_fresh_healthy_sensors_and_a_full_battery():
    gates = G.readiness_gates(ok_inputs())
    assert [g.name for g in gates] == ORDER
    assert failed(gates) == [] and G.gates_passed(gates)
    d = by_name(gates)
    assert d["optical_flow"].detail == "optical flow arriving and healthy"
    assert d["optical_flow"].to_dict() == {"gate": "optical_flow", "passed": True,
                                           "detail": "optical flow arriving and healthy", "quality": 173}
    assert d["range_finder"].detail == "range finder valid and within its limits"
    assert d["local_position"].detail == "local position valid (ESTIMATOR_STATUS: relative horizontal position)"
    assert d["arming_checks"].detail == "no arming-check failure"
    assert d["battery"].detail == "battery 80 % (plan minimum 45 %)"
    assert d["battery"].extra == {"battery_pct": 80.0}


@pytest.mark.parametrize("gate", ["optical_flow", "range_finder", "local_position"])
def test_each_sensor_gate_at_the_edge_of_the_window_and_just_past_it(gate):
    key = TIMES[gate]
    at = G.readiness_gates(ok_inputs(**{key: NOW - WINDOW}))
    assert failed(at) == []
    past = G.readiness_gates(ok_inputs(**{key: NOW - WINDOW - EPS}))
    assert failed(past) == [gate]                       # that gate only
    never = G.readiness_gates(ok_inputs(**{key: None}))
    assert failed(never) == [gate]
    # the window is the plan's: a wider one takes the same message
    assert failed(G.readiness_gates(ok_inputs(window_s=2.0, **{key: NOW - 1.5}))) == []
    assert failed(G.readiness_gates(ok_inputs(window_s=1.25, **{key: NOW - 1.5}))) == [gate]


def test_sensor_gate_details_when_they_fail():
    d = by_name(G.readiness_gates(ok_inputs(t_flow_s=NOW - 1.25, t_range_s=None, t_position_s=None,
                                            sensors_health=ALL & ~G.SENSOR_OPTICAL_FLOW)))
    assert d["optical_flow"].detail == ("no healthy optical flow within 0.75 s (last message 1.25 s ago, "
                                        "SYS_STATUS health bad)")
    assert d["range_finder"].detail == "no valid range reading within 0.75 s"
    assert d["local_position"].detail == "the estimator's local position is not valid or not arriving"
    d = by_name(G.readiness_gates(ok_inputs(t_flow_s=None)))
    assert d["optical_flow"].detail == "no healthy optical flow within 0.75 s (last message never, SYS_STATUS health ok)"
    assert d["optical_flow"].extra == {"quality": 173}


@pytest.mark.parametrize("gate", ["optical_flow", "range_finder", "arming_checks"])
def test_a_sensor_reported_unhealthy_fails_its_gate_only(gate):
    bit = BITS[gate]
    gates = G.readiness_gates(ok_inputs(sensors_health=ALL & ~bit))
    assert failed(gates) == [gate]
    assert not G.gates_passed(gates)


@pytest.mark.parametrize("gate", ["optical_flow", "range_finder", "arming_checks"])
def test_a_sensor_the_vehicle_does_not_report_is_not_judged_by_its_health(gate):
    bit = BITS[gate]
    gates = G.readiness_gates(ok_inputs(sensors_present=ALL & ~bit, sensors_health=ALL & ~bit))
    assert failed(gates) == []
    # nothing reported and nothing healthy: fresh messages decide
    assert failed(G.readiness_gates(ok_inputs(sensors_present=0, sensors_health=0))) == []


def test_local_position_wants_the_relative_horizontal_position_flag():
    d = by_name(G.readiness_gates(ok_inputs(estimator_flags=0xFF & ~G.EST_POS_HORIZ_REL)))
    assert not d["local_position"].passed
    d = by_name(G.readiness_gates(ok_inputs(estimator_flags=G.EST_POS_HORIZ_REL)))
    assert d["local_position"].passed
    # a vehicle that sends no ESTIMATOR_STATUS: the fresh position decides, and the detail does not claim it
    d = by_name(G.readiness_gates(ok_inputs(estimator_flags=None)))
    assert d["local_position"].passed and d["local_position"].detail == "local position valid"
    assert not by_name(G.readiness_gates(ok_inputs(estimator_flags=0)))["local_position"].passed


def test_arming_check_failures_from_statustext():
    texts = ["Preflight Fail: ekf2 missing data", "takeoff detected", "Arming denied: Resolve system health failures",
             "Preflight OK", "preflight fail: lower case is another message"]
    fails = G.arming_failures(texts)
    assert fails == ("Preflight Fail: ekf2 missing data", "Arming denied: Resolve system health failures")
    d = by_name(G.readiness_gates(ok_inputs(arming_failures=fails)))
    assert failed(list(d.values())) == ["arming_checks"]
    assert d["arming_checks"].detail == ("arming checks fail: Preflight Fail: ekf2 missing data; "
                                         "Arming denied: Resolve system health failures")
    d = by_name(G.readiness_gates(ok_inputs(sensors_health=ALL & ~G.SENSOR_PREARM)))
    assert d["arming_checks"].detail == "arming checks fail: SYS_STATUS pre-arm check unhealthy"
    assert G.arming_failures([]) == () and G.arming_failures(["Preflight OK"]) == ()


# ------------------------------------------------------------------ battery
def test_battery_gate_at_its_minimum_and_just_below_and_unknown():
    d = by_name(G.readiness_gates(ok_inputs(battery_pct=45.0)))
    assert d["battery"].passed
    low = G.readiness_gates(ok_inputs(battery_pct=44.99))
    assert failed(low) == ["battery"]
    assert by_name(low)["battery"].detail == "battery 45 % (plan minimum 45 %)"   # 44.99 rounds to 45 in the text
    unknown = G.readiness_gates(ok_inputs(battery_pct=None))
    assert failed(unknown) == ["battery"]
    assert by_name(unknown)["battery"].detail == "battery unknown (plan minimum 45 %)"
    assert by_name(unknown)["battery"].extra == {"battery_pct": None}
    # the plan's minimum, not a fixed one
    assert failed(G.readiness_gates(ok_inputs(battery_pct=80.0, min_battery_pct=80.5))) == ["battery"]
    assert failed(G.readiness_gates(ok_inputs(battery_pct=0.0, min_battery_pct=0.0))) == []


def test_a_failed_battery_gate_alone_refuses_the_flight():
    gates = G.vehicle_gates(15, 12, False) + [Gate("parameters", True, "ok")]
    gates += G.readiness_gates(ok_inputs(battery_pct=30.0))
    assert failed(gates) == ["battery"]
    assert G.gates_passed(gates) is False
    assert G.failed_gates_message(gates) == "battery 30 % (plan minimum 45 %)"


@pytest.mark.parametrize("k", range(4))
def test_gates_passed_needs_every_gate(k):
    gates = [Gate(f"g{j}", j != k, f"detail {j}") for j in range(4)]
    assert G.gates_passed(gates) is False
    assert G.failed_gates_message(gates) == f"detail {k}"
    assert G.gates_passed([replace(g, passed=True) for g in gates]) is True
    two = [Gate(f"g{j}", j not in (k, 3 - k), f"d{j}") for j in range(4)]
    assert G.failed_gates_message(two) == "; ".join(f"d{j}" for j in sorted({k, 3 - k}))


# ------------------------------------------------------------------ parameters
def _p(name, value, t=ParamType.REAL32) -> PX4Param:
    return PX4Param(name, value, t)


def _sets():
    file = {p.name: p for p in [_p("MC_ROLL_P", 6.5), _p("MC_PITCH_P", 6.5), _p("CA_SV_TL0_MAXA", 45.0),
                                _p("EKF2_OF_CTRL", 1, ParamType.INT32), _p("PWM_MAIN_FUNC4", 201, ParamType.INT32),
                                _p("SENS_FLOW_ROT", 1.5)]}
    vehicle = {p.name: p for p in [_p("MC_ROLL_P", 6.5), _p("MC_PITCH_P", 7.0), _p("EKF2_OF_CTRL", 1, ParamType.INT32),
                                   _p("PWM_MAIN_FUNC4", 201, ParamType.INT32), _p("COM_ARM_WO_GPS", 1, ParamType.INT32),
                                   _p("SENS_FLOW_ROT", 2 ** 30 + 1, ParamType.INT32)]}
    return file, vehicle


def test_param_diff_rows_list_changed_mismatched_and_file_only_parameters():
    file, vehicle = _sets()
    d = diff(file, vehicle)
    rows = G.param_diff_rows(d)
    assert rows == [{"name": "MC_PITCH_P", "file": 6.5, "vehicle": 7.0},
                    {"name": "SENS_FLOW_ROT", "file": 1.5, "vehicle": "type INT32"},
                    {"name": "CA_SV_TL0_MAXA", "file": 45.0, "vehicle": None}]   # only in the file: a difference
    # a parameter only on the vehicle is not (COM_ARM_WO_GPS)
    assert "COM_ARM_WO_GPS" not in {r["name"] for r in rows}
    assert G.param_diff_rows(diff(file, file)) == []
    # only in the file, alone, is still a difference (and fails the gate)
    only = diff({"CA_SV_TL0_MAXA": file["CA_SV_TL0_MAXA"]}, {})
    rows = G.param_diff_rows(only)
    assert rows == [{"name": "CA_SV_TL0_MAXA", "file": 45.0, "vehicle": None}]
    g = G.parameters_gate(rows, "t.params", only.n_equal, allow=False)
    assert not g.passed and g.detail == "1 parameter(s) differ from t.params: CA_SV_TL0_MAXA None (file 45.0)"


def test_parameters_gate_equal_different_and_allowed():
    g = G.parameters_gate([], "a.params", 412, allow=False)
    assert (g.passed, g.detail, g.extra) == (True, "vehicle parameters equal a.params (412 compared)",
                                             {"differences": 0})
    g = G.parameters_gate([], "a.params", 412, allow=True)
    assert g.passed and g.detail == "vehicle parameters equal a.params (412 compared)"
    rows = [{"name": "MC_PITCH_P", "file": 6.5, "vehicle": 7.0}]
    g = G.parameters_gate(rows, "a.params", 3, allow=False)
    assert (g.name, g.passed, g.extra) == ("parameters", False, {"differences": 1})
    assert g.detail == "1 parameter(s) differ from a.params: MC_PITCH_P 7.0 (file 6.5)"
    g = G.parameters_gate(rows, "a.params", 3, allow=True)
    assert g.passed and g.detail == "1 parameter(s) differ from a.params: MC_PITCH_P 7.0 (file 6.5) (--allow-diff: flying anyway)"


def test_names_the_vehicle_lacks_are_listed_apart_as_push_lists_them():
    """The gate agrees with ``params push``: a hardware PWM output row a SITL build lacks, or a known PX4 name
    not on the vehicle, is named apart and is no difference; a name PX4 does not know (misspelt) still fails,
    and so does a real mismatch beside the absent rows."""
    known = {"MC_ROLL_P", "MC_PITCH_P", "CA_SV_TL0_MAXA", "PWM_MAIN_DIS1", "PWM_MAIN_MIN2"}.__contains__
    file = {p.name: p for p in [_p("MC_ROLL_P", 6.5), _p("PWM_MAIN_DIS1", 1000, ParamType.INT32),
                                _p("PWM_AUX_TIM0", 400, ParamType.INT32), _p("CA_SV_TL0_MAXA", 45.0)]}
    vehicle = {"MC_ROLL_P": _p("MC_ROLL_P", 6.5)}
    g, rows = G.parameters_verdict(file, vehicle, "f.params", allow=False, known_name=known)
    assert g.passed and rows == []
    assert g.detail == ("vehicle parameters equal f.params (1 compared); not on this vehicle, not compared: "
                        "2 hardware PWM output parameter(s) (a SITL build has no PWM driver): PWM_AUX_TIM0, "
                        "PWM_MAIN_DIS1; 1 other(s): CA_SV_TL0_MAXA")
    assert g.extra == {"differences": 0, "not_on_vehicle": ["CA_SV_TL0_MAXA", "PWM_AUX_TIM0", "PWM_MAIN_DIS1"]}
    # a misspelt name: neither on the vehicle nor a PX4 parameter, as push refuses it
    typo = dict(file, MC_ROLL_PP=_p("MC_ROLL_PP", 6.5))
    g, rows = G.parameters_verdict(typo, vehicle, "f.params", allow=False, known_name=known)
    assert not g.passed and rows == [{"name": "MC_ROLL_PP", "file": 6.5, "vehicle": None}]
    assert g.detail.startswith("1 parameter(s) differ from f.params: MC_ROLL_PP None (file 6.5); not on this vehicle")
    # a real mismatch fails beside the absent rows; --allow-diff still flies it
    wrong = {"MC_ROLL_P": _p("MC_ROLL_P", 7.0)}
    g, rows = G.parameters_verdict(file, wrong, "f.params", allow=False, known_name=known)
    assert not g.passed and rows == [{"name": "MC_ROLL_P", "file": 6.5, "vehicle": 7.0}]
    assert G.parameters_verdict(file, wrong, "f.params", allow=True, known_name=known)[0].passed
    # hardware rows are apart even where the table does not know them; without a table no name is unknown
    g, _ = G.parameters_verdict(file, vehicle, "f.params", allow=False, known_name=lambda n: False)
    assert not g.passed and g.extra["differences"] == 1 and g.extra["not_on_vehicle"] == ["PWM_AUX_TIM0", "PWM_MAIN_DIS1"]
    assert G.parameters_verdict(typo, vehicle, "f.params", allow=False)[0].passed


def test_parameters_gate_lists_at_most_eight():
    rows = [{"name": f"P{k}", "file": k, "vehicle": k + 1} for k in range(9)]
    eight = G.parameters_gate(rows[:8], "f", 0, allow=False).detail
    assert eight == "8 parameter(s) differ from f: " + ", ".join(f"P{k} {k + 1} (file {k})" for k in range(8))
    nine = G.parameters_gate(rows, "f", 0, allow=False).detail
    assert nine == "9 parameter(s) differ from f: " + ", ".join(f"P{k} {k + 1} (file {k})" for k in range(8)) + " ..."
    assert G.parameters_gate(rows, "f", 0, allow=False).extra == {"differences": 9}


def test_parameters_gate_without_a_link_is_skipped_and_says_what_was_not_compared():
    # --link-url none: the operator chose to fly without the comparison (main's serial branch)
    g = G.parameters_gate_without_link(None)
    assert (g.name, g.passed, g.detail, g.extra) == ("parameters", True, "skipped: no parameter link (--link-url none)",
                                                     {"skipped": True})
    g = G.parameters_gate_without_link("x.params")
    assert (g.passed, g.detail, g.extra) == (True, "skipped: no parameter link (--link-url none); the vehicle's "
                                                   "parameters are not compared with x.params", {"skipped": True})


def test_output_channels_from_the_output_functions():
    vals = {"PWM_MAIN_FUNC1": 103, "PWM_MAIN_FUNC2": 201, "PWM_MAIN_FUNC3": 101, "PWM_MAIN_FUNC5": 102,
            "PWM_MAIN_FUNC6": 201, "PWM_MAIN_FUNC7": 100, "PWM_MAIN_FUNC8": 104, "PWM_AUX_FUNC1": 101,
            "MC_ROLL_P": 101.0, "PWM_MAIN_FUNC10": 202}
    assert G.output_channels(vals) == ([3, 5, 1], [2, 6])     # motors 1, 2, 3 in that order; both servo-1 outputs
    assert G.output_channels({k: v for k, v in vals.items() if k != "PWM_MAIN_FUNC5"}) is None   # two motors
    assert G.output_channels({k: v for k, v in vals.items() if v != 201}) is None                # no servo
    four = dict(vals, PWM_MAIN_FUNC9=101)
    assert G.output_channels(four) is None                                                       # four motors
    assert G.output_channels({"PWM_MAIN_FUNC12": 101.0, "PWM_MAIN_FUNC11": 102.0, "PWM_MAIN_FUNC4": 103.0,
                              "PWM_MAIN_FUNC9": 201.0}) == ([12, 11, 4], [9])


# ------------------------------------------------------------------ the operator
@pytest.mark.parametrize("mavsdk, link, sim", [
    ("udpin://127.0.0.1:14540", "udpout:127.0.0.1:18570", True), ("udpin://localhost:14540", None, True),
    ("udpin://127.0.0.1:14540", "udpout:192.168.1.10:14550", False), ("udpin://0.0.0.0:14540", None, False),
    ("serial:///dev/ttyUSB0:57600", "udpout:127.0.0.1:18570", False),
    ("udpin://192.168.1.2:14540", "udpout:localhost:18570", False),
])
def test_a_simulation_is_every_link_on_loopback(mavsdk, link, sim):
    assert G.is_simulation(mavsdk, link) is sim
    assert G.is_simulation(mavsdk, link, simulation=True) is True
    assert G.is_simulation(mavsdk, link, simulation=False) is False


def test_operator_gate():
    assert G.operator_gate(True, False, None, "fly x") == Gate("operator", True, "simulation (loopback links)")
    assert G.operator_gate(True, True, None, "fly x") == Gate("operator", True, "simulation (loopback links)")
    assert G.operator_gate(False, True, None, "fly x") == Gate("operator", True, "--yes given")
    assert G.operator_gate(False, False, "  fly x \n", "fly x") == Gate("operator", True, "operator confirmed")
    no = "no operator confirmation (type it at the prompt, or --yes)"
    for typed in (None, "", "fly", "fly xy", "FLY X", "yes"):
        assert G.operator_gate(False, False, typed, "fly x") == Gate("operator", False, no), typed


# ------------------------------------------------------------------ in flight: which checks apply
ENV = Envelope(flow_min_height_m=0.3, telemetry_timeout_s=2.5)


@pytest.mark.parametrize("phase", ["hold", "step", "goto"])
def test_airborne_phases_check_the_flow_from_flow_min_height_up(phase):
    assert G.envelope_flags(phase, 0.3, ENV) == (True, True)        # at flow_min_height_m: checked
    assert G.envelope_flags(phase, 0.3 - EPS, ENV) == (True, False)  # just below: not (quality 0 by design)
    assert G.envelope_flags(phase, 0.0, ENV) == (True, False)
    assert G.envelope_flags(phase, 1.2, ENV) == (True, True)


@pytest.mark.parametrize("phase", ["arming", "takeoff", "land", "abort", "gates"])
def test_other_phases_are_not_airborne_and_check_no_flow(phase):
    for h in (0.0, 0.3, 1.2):
        assert G.envelope_flags(phase, h, ENV) == (False, False)


def test_offboard_expected():
    for phase in ("hold", "step", "goto", "takeoff", "arming"):
        assert G.offboard_expected("offboard", phase) is True
    for phase in ("step", "goto", "takeoff"):
        assert G.offboard_expected("hold", phase) is True
    for phase in ("hold", "arming"):
        assert G.offboard_expected("hold", phase) is False      # PX4's Hold mode flies the holds


def test_telemetry_breach_at_the_limit_and_just_past_it():
    assert G.telemetry_breach(2.5, ENV) is None
    assert G.telemetry_breach(0.0, ENV) is None
    b = G.telemetry_breach(2.5 + EPS, ENV)
    assert (b.reason, b.value, b.limit) == ("telemetry_lost", 2.5 + EPS, 2.5)
    assert b.text == "telemetry silent for 2.5 s of wall time (> 2.5 s)"
    # the plan's limit, not a fixed one (the default is 3 s)
    assert G.telemetry_breach(2.6, Envelope()) is None
    assert G.telemetry_breach(3.0 + EPS, Envelope()).limit == Envelope().telemetry_timeout_s == 3.0


# ------------------------------------------------------------------ the failsafe cause
def _state(**kw) -> VehicleState:
    return replace(VehicleState(t_s=NOW, height_m=0.6, t_range_s=NOW, t_flow_s=NOW), **kw)


TOOK = "the vehicle left offboard mode by itself (mode 4/3): its own failsafe took over"


def test_failsafe_names_a_silent_range_finder():
    age = G.FAILSAFE_CAUSE_AGE_S
    assert G.failsafe_breach(_state(t_range_s=NOW - age), NOW, ENV, (4, 3)).reason == "vehicle_failsafe"
    b = G.failsafe_breach(_state(t_range_s=NOW - age - 0.01), NOW, ENV, (4, 3))
    assert (b.reason, b.limit) == ("range_lost", age) and b.value == pytest.approx(age + 0.01, abs=1e-12)
    assert b.text == f"range finder silent for 0.26 s; {TOOK}"
    b = G.failsafe_breach(_state(t_range_s=None, height_m=0.0), NOW, ENV, (4, 3))
    assert (b.reason, b.value) == ("range_lost", math.inf)          # at any height


def test_failsafe_names_a_silent_flow_only_from_flow_min_height_up():
    age = G.FAILSAFE_CAUSE_AGE_S
    assert G.failsafe_breach(_state(t_flow_s=NOW - age), NOW, ENV, (4, 3)).reason == "vehicle_failsafe"
    b = G.failsafe_breach(_state(t_flow_s=NOW - 1.0), NOW, ENV, (4, 3))
    assert (b.reason, b.value, b.limit) == ("flow_lost", 1.0, age)
    assert b.text == f"optical flow silent for 1.00 s; {TOOK}"
    assert G.failsafe_breach(_state(t_flow_s=None, height_m=0.3), NOW, ENV, (4, 3)).reason == "flow_lost"
    below = G.failsafe_breach(_state(t_flow_s=None, height_m=0.3 - EPS), NOW, ENV, (4, 3))
    assert below.reason == "vehicle_failsafe"
    # the range finder is named first when both are silent
    assert G.failsafe_breach(_state(t_flow_s=None, t_range_s=None), NOW, ENV, (4, 3)).reason == "range_lost"


def test_failsafe_without_a_silent_sensor_is_the_vehicle_failsafe():
    b = G.failsafe_breach(_state(), NOW, ENV, (4, 6))
    assert (b.reason, b.value, b.limit) == ("vehicle_failsafe", 4.0, 6.0)
    assert b.text == "the vehicle left offboard mode by itself (mode 4/6): its own failsafe took over"


# ------------------------------------------------------------------ the run's verdict
def _crit(name, value, threshold, op="<="):
    return Criterion("2:hold", name, value, threshold, op, "m")


def test_run_verdict_passed_and_failed():
    ok = [_crit("height_max_m", 0.05, 0.08), _crit("motor_headroom", 0.3, 0.25, ">=")]
    assert G.run_verdict(ok) == (0, "passed", "all 2 criteria passed")
    assert G.run_verdict([]) == (0, "passed", "all 0 criteria passed")
    ge = ok + [_crit("motor_headroom", 0.2, 0.25, ">=")]
    assert G.run_verdict(ge) == (1, "failed", "1 of 3 criteria failed: 2:hold motor_headroom")
    le = [_crit("height_max_m", 0.09, 0.08)] + ok
    assert G.run_verdict(le) == (1, "failed", "1 of 3 criteria failed: 2:hold height_max_m")
    none = [_crit("x_settling_s", None, 6.0)]
    assert G.run_verdict(none) == (1, "failed", "1 of 1 criteria failed: 2:hold x_settling_s")
    assert (G.EXIT_PASS, G.EXIT_FAIL) == (0, 1)


def test_run_verdict_names_at_most_six_failures():
    crit = [_crit(f"c{k}", 1.0, 0.5) for k in range(7)] + [_crit("fine", 0.1, 0.5)]
    code, status, msg = G.run_verdict(crit)
    assert (code, status) == (1, "failed")
    assert msg == "7 of 8 criteria failed: " + ", ".join(f"2:hold c{k}" for k in range(6))
    assert G.run_verdict(crit[1:])[2] == "6 of 7 criteria failed: " + ", ".join(f"2:hold c{k}" for k in range(1, 7))


def test_exit_codes_are_the_documented_ones():
    from tricopter_gcs.flight import runner

    assert (G.EXIT_PASS, G.EXIT_FAIL, G.EXIT_INPUT, G.EXIT_NO_VEHICLE, G.EXIT_ABORTED, G.EXIT_UNCONFIRMED) == \
        (0, 1, 2, 3, 4, 5)
    assert (runner.EXIT_PASS, runner.EXIT_FAIL, runner.EXIT_INPUT, runner.EXIT_NO_VEHICLE, runner.EXIT_ABORTED,
            runner.EXIT_UNCONFIRMED) == (0, 1, 2, 3, 4, 5)


# ------------------------------------------------------------------ the runner's gate sequence
PLAN = """
[plan]
name = "gates"
[gates]
min_battery_pct = 55
sensor_window_s = 0.5
[[segment]]
type = "takeoff"
height_m = 0.5
[[segment]]
type = "hold"
duration_s = 5
[[segment]]
type = "land"
"""


def _runner_gates(battery=80, flow_until_ms=2000, health=ALL, statustext=None, est_flags=0xFF, armed=False,
                  mav_type=15, simulation=None, yes=False, confirm=None, mavsdk="udpin://127.0.0.1:1"):
    """HoverTest._gates on the MAVLink fields MAVSDK's MavlinkDirect delivers (JSON), 0..2 s of autopilot time:
    every sensor at 20 Hz (the flow until ``flow_until_ms``), a HEARTBEAT and SYS_STATUS at 1 Hz."""
    from tricopter_gcs.flight.runner import HoverTest, RunOptions

    ht = HoverTest(parse_plan(PLAN, "gates.toml"),
                   RunOptions(mavsdk_url=mavsdk, link_url=None, simulation=simulation, yes=yes, confirm=confirm))
    q = ht.session.inbox
    for k in range(0, 41):
        ms = 50 * k
        q.put(("ATTITUDE", json.dumps({"time_boot_ms": ms, "roll": 0.0, "pitch": 0.0, "yaw": 0.1, "yawspeed": 0.0})))
        q.put(("LOCAL_POSITION_NED", json.dumps({"time_boot_ms": ms, "x": 0.0, "y": 0.0, "z": 0.0, "vx": 0.0,
                                                 "vy": 0.0, "vz": 0.0})))
        q.put(("DISTANCE_SENSOR", json.dumps({"time_boot_ms": ms, "orientation": 25, "current_distance": 10,
                                              "min_distance": 8, "max_distance": 800, "signal_quality": 100})))
        if ms <= flow_until_ms:
            q.put(("OPTICAL_FLOW_RAD", json.dumps({"time_usec": ms * 1000, "quality": 200})))
        if ms % 1000 == 0:
            q.put(("HEARTBEAT", json.dumps({"type": mav_type, "autopilot": 12, "base_mode": 128 * armed + 1,
                                            "custom_mode": 0, "system_status": 3})))
            q.put(("SYS_STATUS", json.dumps({"onboard_control_sensors_present": ALL,
                                             "onboard_control_sensors_health": health, "battery_remaining": battery,
                                             "voltage_battery": 12000})))
            q.put(("ESTIMATOR_STATUS", json.dumps({"flags": est_flags})))
    if statustext:
        q.put(("STATUSTEXT", json.dumps({"severity": 3, "text": statustext})))
    gates = ht._gates()
    assert ht.r.gates == [g.to_dict() for g in gates]            # every gate recorded as judged
    assert [e["gate"] for e in ht.r.events if e["kind"] == "gate"] == [g.name for g in gates]
    return ht, gates


def test_runner_gates_pass_on_a_ready_vehicle():
    ht, gates = _runner_gates()
    assert [g.name for g in gates] == ["vehicle", "disarmed", "parameters"] + ORDER + ["operator"]
    assert failed(gates) == [] and G.gates_passed(gates)
    assert ht.r.vehicle == {"system_id": None, "mav_type": 15, "autopilot": 12, "url": "udpin://127.0.0.1:1"}
    assert by_name(gates)["battery"].detail == "battery 80 % (plan minimum 55 %)"
    assert by_name(gates)["operator"].detail == "simulation (loopback links)"


def test_runner_gates_battery_below_the_plans_minimum():
    _, gates = _runner_gates(battery=54)
    assert failed(gates) == ["battery"]
    _, gates = _runner_gates(battery=55)
    assert failed(gates) == []


def test_runner_gates_use_the_plans_freshness_window():
    # the newest message is at 2.0 s: flow last at 1.5 s is at the edge of the 0.5 s window, 1.45 s past it
    _, gates = _runner_gates(flow_until_ms=1500)
    assert failed(gates) == []
    _, gates = _runner_gates(flow_until_ms=1450)
    assert failed(gates) == ["optical_flow"]
    assert by_name(gates)["optical_flow"].detail.startswith("no healthy optical flow within 0.5 s (last message 0.55 s ago")


def test_runner_gates_health_estimator_statustext_and_vehicle():
    assert failed(_runner_gates(health=ALL & ~G.SENSOR_LASER)[1]) == ["range_finder"]
    assert failed(_runner_gates(est_flags=0xFF & ~G.EST_POS_HORIZ_REL)[1]) == ["local_position"]
    assert failed(_runner_gates(statustext="Preflight Fail: flow sensor")[1]) == ["arming_checks"]
    assert failed(_runner_gates(mav_type=2)[1]) == ["vehicle"]
    assert failed(_runner_gates(armed=True)[1]) == ["disarmed"]


def test_runner_gates_ask_the_operator_only_off_loopback_and_only_when_the_rest_passed():
    asked = []

    def confirm(prompt):
        asked.append(prompt)
        return "fly gates"

    ht, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540", confirm=confirm)
    assert asked == ["Not a simulation. Type 'fly gates' to arm and fly: "]
    assert by_name(gates)["operator"] == Gate("operator", True, "operator confirmed")
    asked.clear()
    _, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540", confirm=lambda p: asked.append(p) or "fly")
    assert failed(gates) == ["operator"]
    asked.clear()
    _, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540", confirm=confirm, battery=10)
    assert asked == [] and "operator" not in {g.name for g in gates} and failed(gates) == ["battery"]
    _, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540", yes=True)
    assert by_name(gates)["operator"].detail == "--yes given"
    _, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540", simulation=True)
    assert by_name(gates)["operator"].detail == "simulation (loopback links)"
    _, gates = _runner_gates(mavsdk="udpin://192.168.1.20:14540")                 # nobody to ask
    assert failed(gates) == ["operator"]


# ------------------------------------------------------------------ the runner's in-flight check (Flight.check)
def _checker(**state):
    from tricopter_gcs.flight.runner import HoverTest, RunOptions

    plan = parse_plan(PLAN.replace("[gates]", "[envelope]\nflow_min_height_m = 0.3\nsensor_timeout_s = 0.5\n[gates]"),
                      "check.toml")
    ht = HoverTest(plan, RunOptions(mavsdk_url="udpin://127.0.0.1:1", link_url=None))
    ht.tel.clock_ms = int(NOW * 1000)
    ht.tel.s = VehicleState(t_s=NOW, t_armed_s=NOW - 5.0, height_m=0.6, t_position_s=NOW, t_flow_s=NOW,
                            flow_quality=200, t_range_s=NOW, battery_pct=90.0)
    ht.tel.s = replace(ht.tel.s, **state)
    ht.tel.armed = True
    ht.r.t_armed_s = NOW - 5.0
    return ht


def _stop_reason(ht, phase):
    from tricopter_gcs.flight.sequence import Stop

    try:
        ht.flight.check(phase)
    except Stop as stop:
        return stop.args[0].reason
    return None


def test_runner_check_applies_the_flow_check_from_flow_min_height_up_in_holds_only():
    assert _stop_reason(_checker(), "hold") is None
    assert _stop_reason(_checker(t_flow_s=NOW - 1.0, height_m=0.3), "hold") == "flow_lost"
    assert _stop_reason(_checker(t_flow_s=NOW - 1.0, height_m=0.3 - EPS), "hold") is None
    assert _stop_reason(_checker(flow_quality=3, height_m=0.3 - EPS), "hold") is None
    assert _stop_reason(_checker(flow_quality=3, height_m=0.3), "step") == "flow_quality"
    # the take-off and the landing are not airborne phases: no flow, range or minimum-height check
    assert _stop_reason(_checker(t_flow_s=None, t_range_s=None, height_m=0.05), "takeoff") is None
    assert _stop_reason(_checker(t_range_s=None, height_m=0.05), "hold") == "min_height"
    assert _stop_reason(_checker(t_range_s=None), "goto") == "range_lost"


def test_runner_check_names_the_cause_when_the_vehicle_leaves_offboard():
    ht = _checker(t_range_s=NOW - 0.3)
    ht.flight.offboard_started, ht.tel.mode = True, (4, 3)
    assert _stop_reason(ht, "hold") == "range_lost"          # 0.3 s > 0.25 s: named, inside the envelope's 0.5 s
    ht = _checker()
    ht.flight.offboard_started, ht.tel.mode = True, (4, 3)
    assert _stop_reason(ht, "hold") == "vehicle_failsafe"
    ht.tel.mode = (G.MAIN_OFFBOARD, 0)
    assert _stop_reason(ht, "hold") is None
    ht = _checker()
    ht.flight.offboard_started, ht.tel.mode = True, (4, 3)      # PX4's Hold flying a hold of a "hold" plan
    ht.flight.plan = replace(ht.flight.plan, setpoints="hold")
    assert _stop_reason(ht, "hold") is None and _stop_reason(ht, "step") == "vehicle_failsafe"
    ht = _checker()
    ht.tel.armed = False
    assert _stop_reason(ht, "hold") == "disarmed_in_flight"
    ht.request_stop("SIGINT")
    assert _stop_reason(ht, "hold") == "operator"
