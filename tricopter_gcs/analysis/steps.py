"""Step responses of a flight log against the model's: the set-point steps the flight made and the measured
response to each (:func:`find_steps`, :func:`flight_metrics`), and the model's closed loop flying the same
step (:func:`step_model`): the paper's cascade with the log's gain set (reference vehicle) or PX4's controller
structure with the log's MC_*/MPC_* parameters. Rise, overshoot and settling are those of
``tricopter_gcs.sim.gain_check``. Reads no file but the reference vehicle's gain set (``io.load_gains``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from tricopter_gcs.analysis.base import airborne_at, euler_from_q, has, quat_array, resample
from tricopter_gcs.analysis.flight_data import REFERENCE_VEHICLE_SW
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["HOLD_S", "BEFORE_S", "RAMP_MAX_S", "MIN_POSITION_STEP_M", "MIN_YAW_STEP_RAD", "MeasuredStep", "detect_steps",
           "find_steps", "flight_metrics",
           "StepModel", "step_model"]

#: a step counts when its set-point then holds this long (s); the response is measured over it
HOLD_S = 4.0
#: and was steady this long before it (s)
BEFORE_S = 1.0
#: the set-point may take this long to move to its new value (s): PX4's yaw set-point moves over 1.2-1.4 s
#: in its SITL logs (docs/report-parity.md), the reference vehicle's jumps in one sample
RAMP_MAX_S = 3.0
MIN_POSITION_STEP_M = 0.1
MIN_YAW_STEP_RAD = 0.2
#: "steady": within this fraction of the smallest step counted (5 mm, 0.01 rad)
STEADY_FRACTION = 0.05
PLATEAU_SAMPLES = 200

_STEP_SETPOINT = {"x": 0, "y": 1, "z": 2, "yaw": 3}  # index in the (x, y, z, yaw) set-point
_STEP_STATE = {"x": 0, "y": 1, "z": 2, "yaw": 8}  # index in the 12-state vector
_STEP_COLUMN = {"x": "x_m", "y": "y_m", "z": "z_m", "yaw": "yaw_rad"}  # column of the simulation logs


@dataclass
class MeasuredStep:
    """One set-point step of the flight and the response to it over :data:`HOLD_S` after the set-point arrived."""

    name: str  # "x +0.50 m", "yaw -0.30 rad"
    axis: str  # x, y, z or yaw
    step: float
    t0: float  # the step's log time (s): the set-point's first move
    t: np.ndarray  # time from the step (s)
    y: np.ndarray  # the measured value (m or rad)
    y0: float  # the value at the step
    ramp_s: float = 0.0  # how long the set-point took to reach its new value (0: in one sample)
    source: str = ""  # the set-point's topic and field


def _runs(sp: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """[i, j) index runs over which the set-point stays within ``tol`` of the run's first value (NaN ends a run
    and belongs to none). A ramp gives many short runs, a held set-point one long run."""
    n = len(sp)
    fin = np.isfinite(sp)
    out = []
    i = 0
    while i < n:
        if not fin[i]:
            nxt = np.flatnonzero(fin[i:])
            if not len(nxt):
                break
            i += int(nxt[0])
        j, w = i + 1, 32
        while j < n:
            bad = ~(np.abs(sp[j:j + w] - sp[i]) <= tol)  # NaN counts as a departure
            if bad.any():
                j += int(np.argmax(bad))
                break
            j += w
            w *= 2
        j = min(j, n)
        out.append((i, j))
        i = j
    return out


def detect_steps(t: np.ndarray, sp: np.ndarray, min_step: float, hold_s: float = HOLD_S,
                 before_s: float = BEFORE_S, ramp_max_s: float = RAMP_MAX_S) -> list[tuple[int, float, float]]:
    """(index of the set-point's first move, size, ramp duration [s]) of every step of at least ``min_step``:
    the set-point steady (within :data:`STEADY_FRACTION` of ``min_step``) for ``before_s``, then moving to a
    new value within ``ramp_max_s`` without leaving the span between the two values (no overshoot of the
    set-point, no gap), then steady there for ``hold_s``. A set-point that wanders slowly or oscillates is no
    step."""
    t = np.asarray(t, dtype=float)
    sp = np.asarray(sp, dtype=float)
    if len(t) < 5:
        return []
    tol = STEADY_FRACTION * min_step
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    runs = _runs(sp, tol)

    def held(i: int, j: int) -> float:  # a value holds until the next sample (the last: to its own time)
        return (t[j] if j < len(t) else t[-1]) - t[i]

    longs = [(i, j) for i, j in runs if held(i, j) >= before_s - 0.5 * dt]
    out = []
    for (a0, a1), (b0, b1) in zip(longs, longs[1:]):
        if held(b0, b1) < hold_s - 0.5 * dt:
            continue
        # each plateau's value: the median of its samples nearest the move (at most PLATEAU_SAMPLES)
        va = float(np.median(sp[max(a0, a1 - PLATEAU_SAMPLES):a1]))
        vb = float(np.median(sp[b0:min(b1, b0 + PLATEAU_SAMPLES)]))
        step = vb - va
        if abs(step) < min_step:
            continue
        # the move's ends, to a tenth of the tolerance: a ramp's first and last samples lie within the
        # tolerance of the plateaus and were counted in them
        fine = 0.1 * tol
        while a1 - 1 > a0 and abs(sp[a1 - 1] - va) > fine:
            a1 -= 1
        while b0 + 1 < b1 and abs(sp[b0] - vb) > fine:
            b0 += 1
        ramp = t[b0] - t[a1]
        mid = sp[a1:b0]
        if ramp > ramp_max_s + 0.5 * dt or not np.all(np.isfinite(mid)):
            continue
        if len(mid) and (mid.min() < min(va, vb) - tol or mid.max() > max(va, vb) + tol):
            continue
        out.append((a1, step, float(ramp)))
    return out


def _yaw_setpoint(d: ULogData) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(t, unwrapped yaw set-point, source): the position controller's yaw set-point
    (vehicle_local_position_setpoint.yaw, the field PX4 v1.16 and the reference vehicle log), else the
    attitude set-point's yaw_body (PX4 before v1.14), else the yaw of its q_d."""
    if has(d, "vehicle_local_position_setpoint", "yaw"):
        sp = d.topics["vehicle_local_position_setpoint"]
        y = np.asarray(sp["yaw"], dtype=float)
        if np.isfinite(y).sum() > 5:
            return sp["t_s"], _unwrap_finite(y), "vehicle_local_position_setpoint.yaw"
    if has(d, "vehicle_attitude_setpoint", "yaw_body"):
        sp = d.topics["vehicle_attitude_setpoint"]
        return sp["t_s"], _unwrap_finite(np.asarray(sp["yaw_body"], dtype=float)), "vehicle_attitude_setpoint.yaw_body"
    if has(d, "vehicle_attitude_setpoint", "q_d[0]"):
        sp = d.topics["vehicle_attitude_setpoint"]
        yaw = euler_from_q(quat_array(d, "vehicle_attitude_setpoint", "q_d"))[:, 2]
        return sp["t_s"], _unwrap_finite(yaw), "vehicle_attitude_setpoint.q_d"
    return None


def _unwrap_finite(y: np.ndarray) -> np.ndarray:
    """np.unwrap over the finite samples (NaN kept in place: a NaN would otherwise spoil all that follow)."""
    out = y.copy()
    ok = np.isfinite(y)
    out[ok] = np.unwrap(y[ok])
    return out


def find_steps(d: ULogData) -> list[MeasuredStep]:
    """The position steps (x, y, z of vehicle_local_position_setpoint), then the yaw steps (:func:`_yaw_setpoint`),
    in log order per axis; only those made in the air (armed and, where the log has a land detector, not
    landed when the set-point moves: a take-off is no step from hover)."""
    found = []
    if has(d, "vehicle_local_position_setpoint", "x", "y", "z") and has(d, "vehicle_local_position", "x", "y", "z"):
        sp = d.topics["vehicle_local_position_setpoint"]
        lp = d.topics["vehicle_local_position"]
        for ax in ("x", "y", "z"):
            spa = np.asarray(sp[ax], dtype=float)
            for k, step, ramp in detect_steps(sp["t_s"], spa, MIN_POSITION_STEP_M):
                found.append(_measured(d, f"{ax} {step:+.2f} m", ax, step, float(sp["t_s"][k]), ramp,
                                       lp["t_s"], np.asarray(lp[ax], dtype=float), f"vehicle_local_position_setpoint.{ax}"))
    ys = _yaw_setpoint(d)
    if ys is not None and has(d, "vehicle_attitude", "q[0]"):
        ts, yaw_sp, src = ys
        ta = d.topics["vehicle_attitude"]["t_s"]
        yaw = np.unwrap(euler_from_q(quat_array(d, "vehicle_attitude"))[:, 2])
        for k, step, ramp in detect_steps(ts, yaw_sp, MIN_YAW_STEP_RAD):
            found.append(_measured(d, f"yaw {step:+.2f} rad ({math.degrees(step):+.0f} deg)", "yaw", step,
                                   float(ts[k]), ramp, ta, yaw, src))
    if not found:
        return []
    air = airborne_at(d, np.array([st.t0 for st in found]))
    return [st for st, a in zip(found, air) if a]


def _measured(d: ULogData, name: str, ax: str, step: float, t0: float, ramp: float, tm: np.ndarray,
              y: np.ndarray, source: str) -> MeasuredStep:
    i0 = int(np.searchsorted(tm, t0, side="left"))
    i1 = min(int(np.searchsorted(tm, t0 + ramp + HOLD_S, side="right")), len(tm))
    lo = max(int(i0) - 2, 0)  # the value at the step: interpolated between the samples around it
    y0 = float(resample(tm[lo:i0 + 2], y[lo:i0 + 2], np.array([t0]))[0])
    return MeasuredStep(name, ax, step, t0, tm[i0:i1] - t0, y[i0:i1], y0, ramp, source)


def flight_metrics(st: MeasuredStep):
    """Rise, overshoot and settling of the measured response (``gain_check``'s metrics)."""
    from tricopter_gcs.sim.gain_check import step_metrics

    return step_metrics("flight", st.name, st.t, st.y, st.y0, st.step, False)


class StepModel:
    """The model's response to a step on one axis: :meth:`curve` (time, response / step), and calling it
    gives the response's metrics. Each (axis, step) is simulated once. With ``ramp_s`` the set-point moves
    to its new value over that time, as the flight's did: the step response averaged over the ramp (the
    response of a linear loop to a ramp, by superposition)."""

    def __init__(self, label: str, run: Callable[[str, float, float], tuple[np.ndarray, np.ndarray]]):
        self.label = label
        self._run = run
        self._cache: dict = {}

    def curve(self, ax: str, step: float, hold: float, ramp_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        length = hold + math.ceil(ramp_s * 2.0) / 2.0  # ramps of a flight share a few simulations
        key = (ax, round(step, 2), length)  # the normalised response of steps a centimetre apart is the same
        if key not in self._cache:
            self._cache[key] = self._run(ax, step, length)
        t, y = self._cache[key]
        return (t, ramped(t, y, ramp_s)) if ramp_s > 0 else (t, y)

    def __call__(self, ax: str, step: float, hold: float, ramp_s: float = 0.0):
        from tricopter_gcs.sim.gain_check import step_metrics

        key = ("metrics", ax, round(step, 2), hold, round(ramp_s, 2))
        if key not in self._cache:
            t, y = self.curve(ax, step, hold, ramp_s)
            self._cache[key] = step_metrics("model", ax, t, y * step, 0.0, step, not np.all(np.isfinite(y)))
        return self._cache[key]


def ramped(t: np.ndarray, y: np.ndarray, ramp_s: float) -> np.ndarray:
    """The response to a set-point ramped over ``ramp_s`` from the step response ``y(t)`` (0 before t = 0):
    the mean of y(t - u) over u in [0, ramp_s], from the running integral of y."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if ramp_s <= 0 or len(t) < 2:
        return y
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    before = np.interp(t - ramp_s, t, integral, left=0.0)
    return (integral - before) / ramp_s


def _step_start(ht, ax: str, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial state (at rest in hover, with the hover roll) and the stepped set-point of a model step."""
    from tricopter_gcs.sim.gain_check import HOVER_Z_M

    x0 = np.zeros(12)
    x0[2] = HOVER_Z_M
    x0[6] = ht.roll_rad
    sp = np.array([0.0, 0.0, HOVER_Z_M, 0.0])
    sp[_STEP_SETPOINT[ax]] += step
    return x0, sp


def step_model(d: ULogData, v: TricopterParams) -> StepModel | None:
    """The model's closed loop for the same gains: the paper cascade with the log's gain set (reference
    vehicle) or PX4's structure with the log's MC_*/MPC_* parameters (sim.px4_structure); None when the log has
    neither."""
    gain_set = d.info.get("gain_set")
    if REFERENCE_VEHICLE_SW in str(d.info.get("ver_sw", "")) and gain_set:
        try:
            from tricopter_gcs.control.gains import CascadeGains  # noqa: F401
            from tricopter_gcs.io import load_gains
            from tricopter_gcs.model.allocation import control_limits, mixer_inverse
            from tricopter_gcs.sim.closed_loop import LOG_COLUMNS, run_closed_loop

            g = load_gains(str(gain_set))
        except Exception:  # noqa: BLE001
            return None
        p = v.to_array()
        ht = hover_trim(v)
        ci = {c: i for i, c in enumerate(LOG_COLUMNS)}

        def run(ax, step, hold):
            x0, sp = _step_start(ht, ax, step)
            n = int(round(hold / 0.001))
            log, status, kk = run_closed_loop(x0, p, p, g.gains_array(), g.limits_array(), control_limits(v),
                                              mixer_inverse(v), sp, 0.001, 4, n, 10)
            log = log[:kk]
            return log[:, ci["t_s"]], (log[:, ci[_STEP_COLUMN[ax]]] - x0[_STEP_STATE[ax]]) / step

        return StepModel(f"model: the paper's cascade with gain set '{gain_set}' (the reference vehicle's controller), "
                         "ideal sensors, from rest at hover", run)
    params = d.initial_parameters
    if not all(k in params for k in ("MC_ROLLRATE_P", "MPC_XY_P", "CA_ROTOR_COUNT")):
        return None
    try:
        from tricopter_gcs.px4.allocation import build_mix, geometry_from_params
        from tricopter_gcs.sim.px4_structure import FLIGHT_LOG_COLUMNS, flight_params, simulate_px4
        from tricopter_gcs.px4.metadata import param_table

        mix = build_mix(geometry_from_params(params))
        fp = flight_params(dict(params), mix, {k: m.default for k, m in param_table("1.16").items()})
    except Exception:  # noqa: BLE001 - geometry the PX4 model does not cover
        return None
    ht = hover_trim(v)
    cf = {c: i for i, c in enumerate(FLIGHT_LOG_COLUMNS)}

    def run_px4(ax, step, hold):
        x0, sp = _step_start(ht, ax, step)
        lf, div = simulate_px4(v, fp, tuple(float(c) for c in sp), hold, x0)
        y = (lf[:, cf[_STEP_COLUMN[ax]]] - x0[_STEP_STATE[ax]]) / step
        if div:
            y = y * np.nan
        return lf[:, cf["t_s"]], y

    return StepModel("model: PX4's controller structure (sim.px4_structure) with the log's MC_*/MPC_* parameters, "
                     "ideal sensors, from rest at hover", run_px4)
