"""The flight sections every PX4 multicopter log gets: flight facts, parameters, tracking, actuators (the
sensing sections are in ``sensing``). Each function takes a :class:`ULogData` and returns a section dict (see
``base``)."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import pandas as pd

from tricopter_gcs.analysis.base import (
    armed_at, euler_from_q, flight_start_s, parameter_changes, field, figure, finite, has, missing, mode_at, mode_name, per_mode_stats,
    quat_array, resample, rms, section, series, table, wrap_pi,
)
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.px4.modes import MAV_TYPE_NAMES as MAV_TYPES

__all__ = ["facts", "parameters", "tracking", "actuators", "intervals", "mode_spans", "event_markers", "MAV_TYPES"]

LEVELS = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}


def _version(d: ULogData) -> tuple[str, str]:
    rel = d.info.get("ver_sw_release")
    ver = ""
    if isinstance(rel, int) and rel > 0:
        major, minor, patch, typ = (rel >> 24) & 0xFF, (rel >> 16) & 0xFF, (rel >> 8) & 0xFF, rel & 0xFF
        kind = {255: "", 192: " rc", 128: " beta", 64: " alpha", 0: " dev"}.get(typ, f" type {typ}")
        ver = f"v{major}.{minor}.{patch}{kind}"
    return ver, str(d.info.get("ver_sw", ""))


def intervals(t: np.ndarray, flag: np.ndarray, t_end: float) -> list[tuple[float, float]]:
    """[(t_start, t_end)] where ``flag`` is true (zero-order hold)."""
    out = []
    start = None
    for ti, f in zip(t, flag):
        if f and start is None:
            start = ti
        elif not f and start is not None:
            out.append((float(start), float(ti)))
            start = None
    if start is not None:
        out.append((float(start), float(t_end)))
    return out


#: at most this many logged messages are marked on the time plots (the most severe first)
MAX_MARKERS = 60


def mode_spans(d: ULogData) -> list[tuple[float, float, str]]:
    """[(from, to, mode name)] of the flight modes (vehicle_status.nav_state), times from the log start: the
    shaded spans of the time plots."""
    if not has(d, "vehicle_status", "nav_state"):
        return []
    vs = d.topics["vehicle_status"]
    t = vs["t_s"]
    nav = np.asarray(vs["nav_state"]).astype(int)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(nav)) + 1])
    ends = [t[i] for i in starts[1:]] + [d.end_s]
    return [(float(t[i] - d.start_s), float(e - d.start_s), mode_name(nav[i])) for i, e in zip(starts, ends)]


def event_markers(d: ULogData) -> list[tuple[float, str]]:
    """[(t, text)] marked on the time plots: each mode change and the logged messages (STATUSTEXT), the
    most severe first when there are more than :data:`MAX_MARKERS`."""
    out = [(a, f"mode {name}") for a, _, name in mode_spans(d)[1:]]
    msgs = sorted(d.messages, key=lambda m: (m.level, m.t_s))[:MAX_MARKERS]
    out += [(m.t_s - d.start_s, f"{LEVELS.get(m.level, str(m.level))}: {m.text}") for m in msgs]
    return sorted(out)


def _time_figure(d: ULogData, fig: dict) -> dict:
    """A time plot with the flight modes shaded and the events marked."""
    fig["spans"] = fig.get("spans") or mode_spans(d)
    fig["markers"] = event_markers(d)
    return fig


def facts(d: ULogData) -> dict:
    s = section("facts", "Flight facts")
    ver, sw = _version(d)
    p = d.initial_parameters
    mav_type = p.get("MAV_TYPE")
    vt = None
    if has(d, "vehicle_status", "vehicle_type"):
        vt = int(np.asarray(d.topics["vehicle_status"]["vehicle_type"])[-1])
    elif has(d, "vehicle_status", "is_rotary_wing"):
        vt = 1 if bool(np.asarray(d.topics["vehicle_status"]["is_rotary_wing"])[-1]) else 2
    n = s["numbers"]
    n.update({
        "px4_version": ver or None, "git_hash": sw or None, "hardware": d.info.get("ver_hw"),
        "sys_name": d.info.get("sys_name"),
        "airframe": int(p["SYS_AUTOSTART"]) if "SYS_AUTOSTART" in p else None,
        "mav_type": int(mav_type) if mav_type is not None else None,
        "mav_type_name": MAV_TYPES.get(int(mav_type), f"MAV_TYPE {int(mav_type)}") if mav_type is not None else None,
        "vehicle_type": {1: "rotary wing", 2: "fixed wing", 3: "rover", 4: "airship"}.get(vt, vt) if vt is not None else None,
        "duration_s": finite(d.duration_s), "ulog_format_version": d.file_version, "file_bytes": d.file_size,
        "topics": len(d.topics), "appended_data": d.appended,
    })
    # arming, modes, failsafes
    if has(d, "vehicle_status", "nav_state"):
        vs = d.topics["vehicle_status"]
        t = vs["t_s"]
        if "arming_state" in vs:
            arm = intervals(t, np.asarray(vs["arming_state"]) == 2, d.end_s)
            n["armed_s"] = finite(sum(b - a for a, b in arm))
            s["tables"].append(table("Armed", ["from [s]", "to [s]", "duration [s]"],
                                     [[a - d.start_s, b - d.start_s, b - a] for a, b in arm]))
        nav = np.asarray(vs["nav_state"]).astype(int)
        spans = mode_spans(d)
        s["tables"].append(table("Flight modes", ["mode", "from [s]", "duration [s]"],
                                 [[name, a, b - a] for a, b, name in spans]))
        if "failsafe" in vs:
            fs = intervals(t, np.asarray(vs["failsafe"]).astype(bool), d.end_s)
            n["failsafes"] = len(fs)
            if fs:
                s["tables"].append(table("Failsafes", ["from [s]", "to [s]"], [[a - d.start_s, b - d.start_s] for a, b in fs]))
        states = sorted(set(nav.tolist()))
        s["figures"].append(_time_figure(d, figure("modes", "Flight modes and arming", "t [s]", [
            {"ylabel": "nav_state", "yticks": [(v, mode_name(v)) for v in states],
             "ylim": (min(states) - 0.5, max(states) + 0.5),
             "series": [series("nav_state", t - d.start_s, nav, style="steps")]},
            {"ylabel": "armed", "yticks": [(0, "disarmed"), (1, "armed")], "ylim": (-0.25, 1.25),
             "series": [series("armed", t - d.start_s,
                               (np.asarray(vs.get("arming_state", np.zeros(len(t)))) == 2) * 1.0, style="steps")]},
        ], spans=spans)))
    else:
        s["notes"].append("no vehicle_status: arming, modes and failsafes are unknown")
    # messages, errors and warnings first
    msgs = sorted(d.messages, key=lambda m: (m.level, m.t_s))
    s["tables"].append(table("Logged messages (most severe first)", ["t [s]", "level", "text"],
                             [[m.t_s - d.start_s, LEVELS.get(m.level, str(m.level)), m.text] for m in msgs[:200]]))
    n["messages"] = len(d.messages)
    n["errors"] = sum(1 for m in d.messages if m.level <= 3)
    n["warnings"] = sum(1 for m in d.messages if m.level == 4)
    # completeness
    damage = []
    if d.corrupt:
        damage.append("the parser met corrupt bytes and skipped or stopped at them")
    damage += d.parser_notes[:5]
    if d.dropouts:
        damage.append(f"{d.dropouts} logger dropouts, {d.dropout_s:.3f} s of data lost")
    ends_armed = False
    if has(d, "vehicle_status", "arming_state"):
        ends_armed = bool(np.asarray(d.topics["vehicle_status"]["arming_state"])[-1] == 2)
        if ends_armed:
            damage.append("the log ends while armed (truncated, power loss or logging stopped early)")
    n["dropouts"] = d.dropouts
    n["dropout_s"] = finite(d.dropout_s)
    n["corrupt"] = d.corrupt
    n["ends_armed"] = ends_armed
    n["complete"] = not damage
    s["damage"] = damage
    return s


def _param_rows(values: Mapping[str, float], defaults: Mapping[str, float]) -> list[list[Any]]:
    rows = []
    for k in sorted(values):
        v = values[k]
        dv = defaults.get(k)
        if dv is None or not _same(v, dv):
            rows.append([k, v, dv])
    return rows


def _same(a: float, b: float) -> bool:
    a, b = float(a), float(b)
    return a == b or (math.isfinite(a) and math.isfinite(b) and abs(a - b) <= 1e-6 * max(1.0, abs(a), abs(b)))


def parameters(d: ULogData, meant: Mapping[str, float] | None = None, meant_source: str = "") -> dict:
    """Non-default parameters (against the log's own defaults, else PX4 v1.16's table) and, with ``meant``,
    the difference from the configuration the user meant to fly."""
    s = section("params", "Parameters")
    p = d.initial_parameters
    from tricopter_gcs.px4.metadata import param_table

    ver, _ = _version(d)
    try:
        tab = param_table(ver or "1.16")
        src = f"PX4 {ver or 'v1.16'} parameter metadata"
    except Exception:  # noqa: BLE001 - unsupported version: use the newest table, say so
        tab = param_table("1.16")
        src = f"PX4 v1.16 parameter metadata (the log's version {ver or 'unknown'} has no table)"
    defaults: dict[str, float] = {k: m.default for k, m in tab.items()}
    if d.default_parameters:  # the log's own defaults (airframe defaults included) take precedence
        defaults.update(d.default_parameters)
        src = f"the defaults stored in the log, else {src}"
    rows = [r for r in _param_rows(p, defaults) if r[2] is not None]
    unknown = [k for k in p if k not in defaults]
    s["numbers"].update({"parameters": len(p), "non_default": len(rows), "not_in_defaults": len(unknown),
                         "defaults_from": src})
    s["tables"].append(table(f"Non-default parameters (against {src})", ["name", "value", "default"], rows))
    changes = parameter_changes(d)
    flown_from = flight_start_s(d)
    if d.boot_parameters:
        s["notes"].append("values as flown: the boot values plus the changes logged before the flight started"
                          + (f" ({flown_from - d.start_s:.2f} s)" if flown_from is not None else " (all: the log never flies)"))
    s["numbers"]["changed_during_log"] = len(changes)
    s["numbers"]["changed_in_flight"] = sum(1 for c in changes if c["when"] == "in flight")
    if changes:
        s["tables"].append(table("Parameters changed during the log", ["t [s]", "name", "from", "to", "when"],
                                 [[c["t_s"] - d.start_s, c["name"], c["old"], c["new"], c["when"]] for c in changes[:300]]))
    for c in changes:
        if c["when"] == "in flight":
            s["notes"].append(f"{c['name']} changed in flight at {c['t_s'] - d.start_s:.2f} s: {c['old']} -> {c['new']} "
                              "(the model sections use the value at take-off)")
    if meant is not None:
        diff = []
        for k in sorted(meant):
            if k not in p:
                diff.append([k, meant[k], None, "not on the vehicle"])
            elif not _same(p[k], meant[k]):
                diff.append([k, meant[k], p[k], "differs"])
        s["numbers"]["differs_from_file"] = len(diff)
        s["numbers"]["file_parameters"] = len(meant)
        s["tables"].append(table(f"Difference from {meant_source or 'the parameter file'} (meant vs flown)",
                                 ["name", "in the file", "in the log", "status"], diff))
    return s


#: (kind, measured topic, set-point topic, display unit); attitude and rates are shown in degrees as Flight
#: Review shows them, while the section's numbers stay in SI (rad, rad/s)
_TRACK = [
    ("attitude", "vehicle_attitude", "vehicle_attitude_setpoint", "deg"),
    ("rates", "vehicle_angular_velocity", "vehicle_rates_setpoint", "deg/s"),
    ("position", "vehicle_local_position", "vehicle_local_position_setpoint", "m"),
    ("velocity", "vehicle_local_position", "vehicle_local_position_setpoint", "m/s"),
]


def _track_pair(d: ULogData, kind: str) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray] | None:
    """(t, axis names, measured (n, k), set-point (n, k)) on the set-point's time base."""
    if kind == "attitude":
        if not (has(d, "vehicle_attitude", "q[0]") and has(d, "vehicle_attitude_setpoint")):
            return None
        sp = d.topics["vehicle_attitude_setpoint"]
        t = sp["t_s"]
        if "q_d[0]" in sp:
            e_sp = euler_from_q(quat_array(d, "vehicle_attitude_setpoint", "q_d"))
        elif "roll_body" in sp:
            e_sp = np.column_stack([field(d, "vehicle_attitude_setpoint", k) for k in ("roll_body", "pitch_body", "yaw_body")])
        else:
            return None
        e = euler_from_q(quat_array(d, "vehicle_attitude"))
        ta = d.topics["vehicle_attitude"]["t_s"]
        yaw_u = np.unwrap(e[:, 2])
        meas = np.column_stack([resample(ta, e[:, 0], t), resample(ta, e[:, 1], t), resample(ta, yaw_u, t)])
        meas[:, 2] = wrap_pi(meas[:, 2])
        return t, ["roll", "pitch", "yaw"], meas, e_sp
    if kind == "rates":
        if not has(d, "vehicle_rates_setpoint", "roll"):
            return None
        src = "vehicle_angular_velocity" if has(d, "vehicle_angular_velocity", "xyz[0]") else None
        if src is None and has(d, "sensor_combined", "gyro_rad[0]"):
            src = "sensor_combined"
        if src is None:
            return None
        names = [f"xyz[{i}]" for i in range(3)] if src == "vehicle_angular_velocity" else [f"gyro_rad[{i}]" for i in range(3)]
        t = d.topics["vehicle_rates_setpoint"]["t_s"]
        ts = d.topics[src]["t_s"]
        meas = np.column_stack([resample(ts, field(d, src, k), t) for k in names])
        spv = np.column_stack([field(d, "vehicle_rates_setpoint", k) for k in ("roll", "pitch", "yaw")])
        return t, ["p", "q", "r"], meas, spv
    keys = ("x", "y", "z") if kind == "position" else ("vx", "vy", "vz")
    if not (has(d, "vehicle_local_position", *keys) and has(d, "vehicle_local_position_setpoint", *keys)):
        return None
    t = d.topics["vehicle_local_position_setpoint"]["t_s"]
    tl = d.topics["vehicle_local_position"]["t_s"]
    meas = np.column_stack([resample(tl, field(d, "vehicle_local_position", k), t) for k in keys])
    spv = np.column_stack([field(d, "vehicle_local_position_setpoint", k) for k in keys])
    return t, ["north", "east", "down"], meas, spv


def tracking(d: ULogData) -> dict:
    s = section("tracking", "Tracking: measured against set-point")
    rows_all: list[list[Any]] = []
    any_ok = False
    for kind, mtopic, stopic, unit in _TRACK:
        pair = _track_pair(d, kind)
        if pair is None:
            s["notes"].append(f"{kind}: needs {mtopic} and {stopic} (not both in the log with the fields used)")
            continue
        t, axes, meas, spv = pair
        err = meas - spv
        if kind == "attitude":
            err[:, 2] = wrap_pi(err[:, 2])
        armed = armed_at(d, t)
        err[~armed] = np.nan
        if not np.isfinite(err).any():
            s["notes"].append(f"{kind}: no armed samples with a finite set-point")
            continue
        any_ok = True
        for i, ax in enumerate(axes):
            s["numbers"][f"{kind}_{ax}_rms"] = finite(rms(err[:, i]))
        k = math.degrees(1.0) if unit.startswith("deg") else 1.0
        df = pd.DataFrame(err * k, columns=axes)
        modes = mode_at(d, t)
        for r in per_mode_stats(df, modes):
            rows_all.append([kind, r[0], r[1], r[2], r[3], r[4], unit])
        tt = t - d.start_s
        s["figures"].append(_time_figure(d, figure(f"track_{kind}", f"{kind.capitalize()} and set-point", "t [s]", [
            {"ylabel": f"{ax} [{unit}]", "series": [series("measured", tt, meas[:, i] * k),
                                                    series("set-point", tt, spv[:, i] * k, style="--")]}
            for i, ax in enumerate(axes)
        ])))
    s["tables"].append(table("Tracking error per flight mode (armed; the numbers above in rad, rad/s, m, m/s)",
                             ["quantity", "mode", "axis", "samples", "RMS", "max |e|", "unit"], rows_all))
    if not any_ok:
        s["available"] = False
        s["reason"] = "no measured/set-point pair in the log: " + "; ".join(s["notes"])
    return s


def motor_outputs(d: ULogData) -> tuple[np.ndarray, np.ndarray, str, float, float] | None:
    """(t, (n, k) outputs, source, lower, upper): actuator_motors (thrust set-points, 0..1) or actuator_outputs."""
    if has(d, "actuator_motors", "control[0]"):
        am = d.topics["actuator_motors"]
        cols = []
        for i in range(12):
            k = f"control[{i}]"
            if k in am and np.isfinite(np.asarray(am[k], dtype=float)).any():
                cols.append(np.asarray(am[k], dtype=float))
        if cols:
            return am["t_s"], np.column_stack(cols), "actuator_motors", 0.0, 1.0
    if has(d, "actuator_outputs", "output[0]"):
        ao = d.topics["actuator_outputs"]
        n = int(np.max(ao["noutputs"])) if "noutputs" in ao else 8
        cols = [np.asarray(ao[f"output[{i}]"], dtype=float) for i in range(min(n, 16)) if f"output[{i}]" in ao]
        cols = [c for c in cols if np.nanmax(np.abs(c)) > 0]
        if cols:
            arr = np.column_stack(cols)
            pwm = np.nanmax(arr) > 100
            lo = float(d.initial_parameters.get("PWM_MAIN_MIN", 1000.0)) if pwm else 0.0
            hi = float(d.initial_parameters.get("PWM_MAIN_MAX", 2000.0)) if pwm else 1.0
            return ao["t_s"], arr, "actuator_outputs" + (" (PWM us)" if pwm else ""), lo, hi
    return None


def actuators(d: ULogData) -> dict:
    mo = motor_outputs(d)
    if mo is None:
        return missing("actuators", "Actuators", ["actuator_motors", "actuator_outputs"])
    s = section("actuators", "Actuators: motors, tilt servo, saturation, headroom")
    t, u, src, lo, hi = mo
    armed = armed_at(d, t)
    tt = t - d.start_s
    dt = np.diff(t, append=t[-1])
    rows = []
    span = hi - lo
    for i in range(u.shape[1]):
        ui = u[:, i]
        ok = armed & np.isfinite(ui)
        if not ok.any():
            continue
        sat_hi = ok & (ui >= hi - 0.01 * span)
        sat_lo = ok & (ui <= lo + 0.01 * span)
        head = (hi - np.nanmax(ui[ok])) / span
        rows.append([f"motor {i + 1}", float(np.nanmean(ui[ok])), float(np.nanmin(ui[ok])), float(np.nanmax(ui[ok])),
                     float(np.sum(dt[sat_hi])), float(np.sum(dt[sat_lo])), head])
        s["numbers"][f"motor{i + 1}_saturated_s"] = finite(float(np.sum(dt[sat_hi])))
        s["numbers"][f"motor{i + 1}_headroom"] = finite(head)
    panels = [{"ylabel": src, "series": [series(f"motor {i + 1}", tt, u[:, i]) for i in range(u.shape[1])]}]
    if has(d, "actuator_servos", "control[0]"):
        sv = d.topics["actuator_servos"]
        ts = sv["t_s"]
        sarm = armed_at(d, ts)
        sser = []
        for i in range(8):
            k = f"control[{i}]"
            if k not in sv:
                continue
            si = np.asarray(sv[k], dtype=float)
            ok = sarm & np.isfinite(si)
            if not ok.any():
                continue
            dts = np.diff(ts, append=ts[-1])
            sat = ok & (np.abs(si) >= 0.99)
            rows.append([f"servo {i + 1}", float(np.mean(si[ok])), float(np.min(si[ok])), float(np.max(si[ok])),
                         float(np.sum(dts[ok & (si >= 0.99)])), float(np.sum(dts[ok & (si <= -0.99)])),
                         float(1.0 - np.max(np.abs(si[ok])))])
            s["numbers"][f"servo{i + 1}_saturated_s"] = finite(float(np.sum(dts[sat])))
            sser.append(series(f"servo {i + 1}", ts - d.start_s, si))
        if sser:
            panels.append({"ylabel": "actuator_servos [-1, 1]", "series": sser})
    else:
        s["notes"].append("no actuator_servos: no tilt-servo output in the log (PX4 >= v1.13 with CA_SV_TL_COUNT >= 1 logs it)")
    s["numbers"]["source"] = src
    s["tables"].append(table(f"Outputs while armed ({src}); saturation = within 1 % of a limit",
                             ["output", "mean", "min", "max", "at upper limit [s]", "at lower limit [s]", "headroom (fraction of range)"], rows))
    s["figures"].append(_time_figure(d, figure("actuators", "Actuator outputs: motors and tilt servo", "t [s]", panels)))
    return s
