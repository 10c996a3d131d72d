"""The gates before arming, as the runner collects them: the telemetry window the sensors are judged on,
the vehicle's parameters pulled over the parameter link (:mod:`tricopter_gcs.link`) and compared with the
configuration file, and the operator's confirmation off a simulation. The verdicts are :mod:`.gates`'s
(pure); this module gathers their inputs and records each gate as it is judged (``r.gates`` and an event).

Parameters go through the parameter link rather than MAVSDK: MAVSDK 4.x's Param plugin reads one parameter
at a time by name and cannot diff a whole configuration.
"""
from __future__ import annotations

from typing import Callable

from tricopter_gcs.errors import LinkError
from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.gates import Gate
from tricopter_gcs.flight.log_fetch import LogKey, log_keys
from tricopter_gcs.flight.mavsdk_session import MavsdkSession
from tricopter_gcs.flight.plan import Plan
from tricopter_gcs.flight.run_types import RunOptions, RunResult

__all__ = ["GATE_WALL_TIMEOUT_S", "run_gates"]

#: wall seconds to wait for the messages the gates judge
GATE_WALL_TIMEOUT_S = 20.0
#: wall seconds the parameter link waits for the vehicle's heartbeat
_LINK_HEARTBEAT_S = 10.0
#: the periods recorded before the gates (the messages whose freshness they judge)
_PERIOD_MESSAGES = ("OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "LOCAL_POSITION_NED", "SYS_STATUS")


def run_gates(plan: Plan, opt: RunOptions, r: RunResult, session: MavsdkSession,
              event: Callable[..., None]) -> tuple[list[Gate], set[LogKey]]:
    """Every gate, recorded as it is judged; the operator is asked only when every other gate passed. Also
    the logs on the vehicle before the flight (:mod:`.log_fetch`), listed while the parameter link is open."""
    tel = session.tel
    gw = plan.gates.sensor_window_s
    t_start = tel.now or 0.0

    def record(g: Gate) -> Gate:
        d = g.to_dict()
        r.gates.append(d)
        event("gate", **d)
        return g

    # sensors need a window of autopilot time to be judged, and each gate's messages at least twice (a
    # period measured): on a slow link a message may come every second or two
    waiting = tel.arrivals.missing()
    if waiting and opt.say is not None:
        opt.say(f"gates: waiting up to {GATE_WALL_TIMEOUT_S:g} s for " + ", ".join(waiting))
    event("gate_wait", waiting_for=waiting)
    session.wait(lambda: (tel.now or 0.0) - t_start >= gw + 0.2 and not tel.arrivals.missing(), GATE_WALL_TIMEOUT_S)
    event("gate_periods", **{n: tel.arrivals.period_s(n) for n in _PERIOD_MESSAGES})
    hb = tel.heartbeat or {}
    vt, ap = int(hb.get("type", -1)), int(hb.get("autopilot", -1))
    r.vehicle = {"system_id": session.sysid, "mav_type": vt, "autopilot": ap, "url": opt.mavsdk_url}
    out = [record(g) for g in G.vehicle_gates(vt, ap, tel.armed)]
    param_gate, logs_before = _param_gate(plan, opt, r, session, event)
    out.append(record(param_gate))
    statustexts = (e["text"] for e in r.events if e["kind"] == "statustext")
    out += [record(g) for g in G.readiness_gates(G.sensor_inputs(tel, gw, plan.gates.min_battery_pct, statustexts))]
    sim = G.is_simulation(opt.mavsdk_url, opt.link_url, opt.simulation)
    if sim or opt.yes:
        out.append(record(G.operator_gate(sim, opt.yes, None, "")))
    elif G.gates_passed(out):  # no confirmation is asked for a test that will not fly
        want = f"fly {plan.name}"
        typed = opt.confirm(f"Not a simulation. Type '{want}' to arm and fly: ") if opt.confirm else None
        out.append(record(G.operator_gate(False, False, typed, want)))
    return out, logs_before


def known_param_name(version: str | None) -> Callable[[str], bool] | None:
    """Whether a name is a parameter of the vehicle's PX4 version (the project's metadata table, the v1.16 one
    for an unknown version), as ``params push`` asks; None without a table (no name is then called unknown)."""
    try:
        from tricopter_gcs.px4.metadata import param_table_for

        table, _ = param_table_for(version)
    except Exception:
        return None
    return lambda n: n in table


def _param_gate(plan: Plan, opt: RunOptions, r: RunResult, session: MavsdkSession,
                event: Callable[..., None]) -> tuple[Gate, set[LogKey]]:
    """The parameters gate (the vehicle's parameters pulled and compared with the file), with the pulled
    parameters, the PX4 version and the differences in ``r``, the actuator channels the parameters name set
    on the tracker, and the logs on the vehicle (when the log is to be downloaded)."""
    from tricopter_gcs.io import read_text
    from tricopter_gcs.px4.param_file import format_qgc_params, parse_param_text

    path = opt.params_file or plan.params_file
    if opt.link_url is None:  # --link-url none: the operator chose to fly without the comparison
        return G.parameters_gate_without_link(path), set()
    from tricopter_gcs.link.connection import open_link
    from tricopter_gcs.link.param_pull import pull
    from tricopter_gcs.link.vehicle_info import vehicle_info

    expected = None
    if path is not None:
        expected, _ = parse_param_text(read_text(path), source=path)
    elif opt.params_text is not None:
        path, text = opt.params_text
        expected, _ = parse_param_text(text, source=path)
    logs_before: set[LogKey] = set()
    try:
        with open_link(opt.link_url, heartbeat_timeout_s=_LINK_HEARTBEAT_S) as link:
            info = vehicle_info(link)
            rep = pull(link)
            if opt.download_log:
                try:
                    logs_before = log_keys(link)
                except LinkError as exc:
                    event("log_list_failed", detail=str(exc))
    except LinkError as exc:
        return Gate("parameters", False, f"cannot pull the parameters: {exc}"), logs_before
    r.params_text = format_qgc_params(rep.params)
    r.vehicle["px4_version"] = info.version_string
    channels = G.output_channels({p.name: p.value for p in rep.params.values()})
    if channels is not None:
        session.tel.motor_channels, session.tel.servo_channels = channels
    gate, r.param_diff = G.parameters_verdict(expected, rep.params, path,
                                              opt.allow_diff or plan.gates.allow_param_diff,
                                              known_param_name(info.px4_version))
    return gate, logs_before
