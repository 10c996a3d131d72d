"""Shared pieces of the log analysis: the section/figure/table records (plain JSON-able dicts), time-base
helpers on pandas, quaternion -> Euler for arrays, flight-mode names. Pure (no I/O)."""
from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd
from numba import njit

from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.frames import quat_to_euler
from tricopter_gcs.px4.modes import NAV_STATES

__all__ = [
    "section", "figure", "series", "table", "missing", "field", "has", "resample", "euler_from_q",
    "NAV_STATES", "mode_name", "mode_at", "rms", "finite", "param_at", "param_changes",
    "flight_start_s", "airborne_at", "parameter_changes", "as_flown",
]


#: which logger setting provides a topic (PX4 SDLOG_PROFILE bits)
LOGGING_HINT = {
    "vehicle_optical_flow": "an optical-flow sensor (SENS_FLOW_*) and the default logger profile",
    "distance_sensor": "a range finder (SENS_EN_* / a distance-sensor driver) and the default logger profile",
    "estimator_aid_src_optical_flow": "EKF2_OF_CTRL 1 and SDLOG_PROFILE bit 0 (default) on PX4 >= v1.14",
    "sensor_combined": "SDLOG_PROFILE bit 0 (default set)",
    "vehicle_angular_velocity": "SDLOG_PROFILE bit 0 (default set)",
    "actuator_motors": "PX4 >= v1.13 (control allocation) with SDLOG_PROFILE bit 0",
    "actuator_servos": "PX4 >= v1.13 with a servo output (CA_SV_TL_COUNT >= 1)",
    "vehicle_local_position_setpoint": "a position-controlled mode (POSCTL, AUTO, OFFBOARD)",
    "vehicle_rates_setpoint": "SDLOG_PROFILE bit 0 (default set)",
    "vehicle_attitude_setpoint": "SDLOG_PROFILE bit 0 (default set)",
    "hover_thrust_estimate": "PX4 >= v1.12 in a multicopter altitude mode",
    # PX4 v1.16.0 SDLOG_PROFILE bits (parameter metadata): 8 raw FIFO gyro, 9 raw FIFO accel; bit 2 (thermal
    # calibration) logs sensor_accel at a few Hz only
    "sensor_accel": "sensor_combined (SDLOG_PROFILE bit 0) at the IMU's 200-250 Hz, or bit 9 (raw FIFO accel, "
                    "sensor_accel_fifo) for spectra at the sensor's own rate",
}


def section(sid: str, title: str, available: bool = True, reason: str = "", **kw: Any) -> dict:
    d = {"id": sid, "title": title, "available": bool(available), "reason": reason, "numbers": {}, "tables": [],
         "figures": [], "notes": []}
    d.update(kw)
    return d


def missing(sid: str, title: str, topics: Iterable[str], what: str = "") -> dict:
    ts = list(topics)
    hints = "; ".join(f"{t}: {LOGGING_HINT[t]}" for t in ts if t in LOGGING_HINT)
    reason = f"topic{'s' if len(ts) > 1 else ''} {', '.join(ts)} not in the log" + (f" ({what})" if what else "")
    if hints:
        reason += f"; logged with {hints}"
    return section(sid, title, False, reason)


def _thin(x: np.ndarray, n: int) -> np.ndarray:
    if len(x) <= n:
        return x
    idx = np.linspace(0, len(x) - 1, n).astype(int)
    return x[idx]


def series(label: str, x: Sequence[float], y: Sequence[float], max_points: int = 800, style: str = "-") -> dict:
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = min(len(xa), len(ya))
    xa, ya = _thin(xa[:n], max_points), _thin(ya[:n], max_points)
    return {"label": label, "x": _jlist(np.round(xa, 5)), "y": _jlist(_sig(ya, 6)), "style": style}


def _sig(y: np.ndarray, digits: int) -> np.ndarray:
    """Round to ``digits`` significant digits (vectorised)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.where(np.isfinite(y) & (y != 0), np.floor(np.log10(np.abs(y))), 0.0)
        scale = 10.0 ** (digits - 1 - mag)
        return np.round(y * scale) / scale


def _jlist(a: np.ndarray) -> list:
    """JSON list with None for NaN/inf."""
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def figure(fid: str, title: str, xlabel: str, panels: list[dict], kind: str = "line", spans: list | None = None) -> dict:
    """A figure: stacked panels, each {"ylabel", "series": [...]}; spans = [(t0, t1, label)] shaded."""
    return {"id": fid, "title": title, "xlabel": xlabel, "panels": panels, "kind": kind, "spans": spans or []}


def table(title: str, columns: list[str], rows: list[list[Any]]) -> dict:
    return {"title": title, "columns": columns, "rows": [[_j(v) for v in r] for r in rows]}


def _j(v: Any) -> Any:
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return float(f"{f:.6g}") if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def finite(x: float) -> float | None:
    return float(f"{x:.6g}") if x is not None and math.isfinite(x) else None


def has(d: ULogData, topic: str, *fields: str) -> bool:
    t = d.topics.get(topic)
    return t is not None and len(t["t_s"]) > 1 and all(f in t for f in fields)


def field(d: ULogData, topic: str, name: str) -> np.ndarray:
    return np.asarray(d.topics[topic][name], dtype=float)


def resample(t_src: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of y(t_src) at t (NaN outside the source span and where y is NaN)."""
    t_src = np.asarray(t_src, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y) & np.isfinite(t_src)
    if ok.sum() < 2:
        return np.full(len(t), np.nan)
    ts, ys = t_src[ok], y[ok]
    order = np.argsort(ts, kind="stable")
    ts, ys = ts[order], ys[order]
    out = np.interp(t, ts, ys)
    out[(t < ts[0]) | (t > ts[-1])] = np.nan
    return out


@njit(cache=True)
def _euler_rows(q):
    out = np.full((q.shape[0], 3), np.nan)
    for i in range(q.shape[0]):
        if np.all(np.isfinite(q[i])):
            out[i] = quat_to_euler(q[i])
    return out


def euler_from_q(q: np.ndarray) -> np.ndarray:
    """(n, 4) scalar-first quaternions -> (n, 3) roll, pitch, yaw (rad), with the model's quat_to_euler."""
    return _euler_rows(np.ascontiguousarray(q, dtype=np.float64))


def quat_array(d: ULogData, topic: str, name: str = "q") -> np.ndarray:
    t = d.topics[topic]
    return np.column_stack([np.asarray(t[f"{name}[{i}]"], dtype=float) for i in range(4)])


def mode_name(v: int) -> str:
    return NAV_STATES.get(int(v), f"nav_state {int(v)}")


def mode_at(d: ULogData, t: np.ndarray) -> np.ndarray:
    """Flight-mode name at each time (zero-order hold of vehicle_status.nav_state); '' before the first."""
    if not has(d, "vehicle_status", "nav_state"):
        return np.full(len(t), "unknown", dtype=object)
    vs = d.topics["vehicle_status"]
    idx = np.searchsorted(vs["t_s"], t, side="right") - 1
    names = np.array([mode_name(v) for v in vs["nav_state"]], dtype=object)
    out = np.where(idx >= 0, names[np.clip(idx, 0, None)], "before first status")
    return out.astype(object)


def armed_at(d: ULogData, t: np.ndarray) -> np.ndarray:
    if not has(d, "vehicle_status", "arming_state"):
        return np.ones(len(t), dtype=bool)
    vs = d.topics["vehicle_status"]
    idx = np.searchsorted(vs["t_s"], t, side="right") - 1
    armed = np.asarray(vs["arming_state"]) == 2
    return np.where(idx >= 0, armed[np.clip(idx, 0, None)], False)


def rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def per_mode_stats(err: pd.DataFrame, modes: np.ndarray) -> list[list[Any]]:
    """Rows [mode, axis, n, rms, max |e|] of error columns grouped by mode (pandas groupby)."""
    df = err.copy()
    df["mode"] = modes
    rows: list[list[Any]] = []
    for mode, g in df.groupby("mode", sort=False):
        for col in err.columns:
            v = g[col].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            if len(v) == 0:
                continue
            rows.append([mode, col, len(v), float(np.sqrt(np.mean(v * v))), float(np.max(np.abs(v)))])
    return rows


def wrap_pi(x: np.ndarray) -> np.ndarray:
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def param_changes(d: ULogData, name: str) -> list[tuple[float, float]]:
    """[(t_s, value)] of the log's changes of parameter ``name`` (ULog 'P' messages in the data section, in
    log order; pyulog stamps each with the last timestamp it had read)."""
    return [(float(t), float(v)) for t, k, v in d.changed_parameters if k == name]


def param_at(d: ULogData, name: str, t: np.ndarray | float, default: float | None = None) -> np.ndarray:
    """The value of parameter ``name`` in effect at each time ``t`` (zero-order hold of the initial value and
    the log's changes); ``default`` where the log never has it (NaN when that is None)."""
    ta = np.atleast_1d(np.asarray(t, dtype=float))
    init = (d.boot_parameters or d.initial_parameters).get(name, default)
    out = np.full(len(ta), np.nan if init is None else float(init))
    for tc, v in param_changes(d, name):
        out[ta >= tc] = v
    return out


def airborne_at(d: ULogData, t: np.ndarray) -> np.ndarray:
    """Armed and not landed at each time (vehicle_land_detected.landed; armed alone without a land detector)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    air = armed_at(d, t)
    if has(d, "vehicle_land_detected", "landed"):
        ld = d.topics["vehicle_land_detected"]
        idx = np.searchsorted(ld["t_s"], t, side="right") - 1
        landed = np.asarray(ld["landed"]).astype(bool)
        air &= np.where(idx >= 0, ~landed[np.clip(idx, 0, None)], False)
    return air


def flight_start_s(d: ULogData) -> float | None:
    """The first time the vehicle is airborne (armed and not landed), else the first armed time, else None."""
    for topic, key in (("vehicle_land_detected", "landed"), ("vehicle_status", "arming_state")):
        if has(d, topic, key):
            t = np.asarray(d.topics[topic]["t_s"], dtype=float)
            a = airborne_at(d, t) if topic == "vehicle_land_detected" else armed_at(d, t)
            if a.any():
                return float(t[np.argmax(a)])
    return None


def parameter_changes(d: ULogData) -> list[dict]:
    """The log's parameter changes that change a value, in order: t_s (absolute), name, old, new, and when
    ("before take-off", "in flight", "after landing": airborne_at, with the first flight's start)."""
    vals = dict(d.boot_parameters or d.initial_parameters)
    ch = d.changed_parameters
    if not ch:
        return []
    t = np.array([c[0] for c in ch], dtype=float)
    air = airborne_at(d, t) if has(d, "vehicle_status", "arming_state") else np.zeros(len(t), dtype=bool)
    t_fly = flight_start_s(d)
    out = []
    for (tc, k, v), a in zip(ch, air):
        old = vals.get(k)
        vals[k] = v
        if old is not None and float(old) == float(v):
            continue
        when = "in flight" if a else ("before take-off" if t_fly is None or tc <= t_fly else "after landing")
        out.append({"t_s": float(tc), "name": k, "old": old, "new": v, "when": when})
    return out


def as_flown(d: ULogData) -> ULogData:
    """``d`` with ``initial_parameters`` replaced by the values in effect when the first flight started (the
    boot values plus every change logged before it; all changes when the log never flies), the boot values
    kept in ``boot_parameters``. PX4 can boot on its defaults and receive its configuration as parameter
    changes a moment later: the model sections must read what the vehicle flew with."""
    import dataclasses

    if not d.changed_parameters or d.boot_parameters:
        return d
    t_fly = flight_start_s(d)
    vals = dict(d.initial_parameters)
    for tc, k, v in d.changed_parameters:
        if t_fly is None or tc <= t_fly:
            vals[k] = v
    return dataclasses.replace(d, initial_parameters=vals, boot_parameters=dict(d.initial_parameters))
