"""Step responses of a flight log against the model's: the set-point steps the flight made and the measured
response to each (:func:`find_steps`, :func:`flight_metrics`), and the model's closed loop flying the same
step (:func:`step_model`): the paper's cascade with the log's gain set (reference vehicle) or PX4's controller
structure with the log's MC_*/MPC_* parameters. Rise, overshoot and settling are those of
``tricopter_gcs.sim.gain_check``. Reads no file but the reference vehicle's gain set (``io.load_gains``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from tricopter_gcs.analysis.base import euler_from_q, has, quat_array, resample
from tricopter_gcs.analysis.flight_data import REFERENCE_VEHICLE_SW
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["HOLD_S", "MIN_POSITION_STEP_M", "MIN_YAW_STEP_RAD", "MeasuredStep", "find_steps", "flight_metrics",
           "StepModel", "step_model"]

#: a step counts when its set-point then holds this long (s); the response is measured over it
HOLD_S = 4.0
MIN_POSITION_STEP_M = 0.1
MIN_YAW_STEP_RAD = 0.2

_STEP_SETPOINT = {"x": 0, "y": 1, "z": 2, "yaw": 3}  # index in the (x, y, z, yaw) set-point
_STEP_STATE = {"x": 0, "y": 1, "z": 2, "yaw": 8}  # index in the 12-state vector
_STEP_COLUMN = {"x": "x_m", "y": "y_m", "z": "z_m", "yaw": "yaw_rad"}  # column of the simulation logs


@dataclass
class MeasuredStep:
    """One set-point step of the flight and the response to it over :data:`HOLD_S`."""

    name: str  # "x +0.50 m", "yaw -0.30 rad"
    axis: str  # x, y, z or yaw
    step: float
    t0: float  # the step's log time (s)
    t: np.ndarray  # time from the step (s)
    y: np.ndarray  # the measured value (m or rad)
    y0: float  # the value at the step


def detect_steps(t: np.ndarray, sp: np.ndarray, min_step: float, hold_s: float) -> list[tuple[int, float]]:
    """(index, size) of every jump of at least ``min_step`` in the set-point ``sp`` that is steady (within 2 %
    of the step) for 1 s before and ``hold_s`` after."""
    out = []
    dsp = np.diff(sp)
    for i in np.flatnonzero(np.abs(np.nan_to_num(dsp)) >= min_step):
        k = i + 1
        after = (t > t[k]) & (t <= t[k] + hold_s)
        if after.sum() < 5 or t[-1] < t[k] + hold_s:
            continue
        if np.nanmax(np.abs(sp[after] - sp[k])) > 0.02 * abs(dsp[i]) + 1e-6:
            continue
        before = (t >= t[k] - 1.0) & (t < t[k])
        if before.sum() < 3 or np.nanmax(np.abs(sp[before] - sp[i])) > 0.02 * abs(dsp[i]) + 1e-6:
            continue
        out.append((k, float(dsp[i])))
    return out


def find_steps(d: ULogData) -> list[MeasuredStep]:
    """The position steps (x, y, z of vehicle_local_position_setpoint), then the yaw steps (yaw_body of
    vehicle_attitude_setpoint), in log order per axis."""
    found = []
    if has(d, "vehicle_local_position_setpoint", "x", "y", "z") and has(d, "vehicle_local_position", "x", "y", "z"):
        sp = d.topics["vehicle_local_position_setpoint"]
        lp = d.topics["vehicle_local_position"]
        for ax in ("x", "y", "z"):
            spa = np.asarray(sp[ax], dtype=float)
            for k, step in detect_steps(sp["t_s"], spa, MIN_POSITION_STEP_M, HOLD_S):
                t0 = sp["t_s"][k]
                mm = (lp["t_s"] >= t0) & (lp["t_s"] <= t0 + HOLD_S)
                y = np.asarray(lp[ax], dtype=float)[mm]
                y0 = float(resample(lp["t_s"], lp[ax], np.array([t0]))[0])
                found.append(MeasuredStep(f"{ax} {step:+.2f} m", ax, step, t0, lp["t_s"][mm] - t0, y, y0))
    if has(d, "vehicle_attitude_setpoint", "yaw_body") and has(d, "vehicle_attitude", "q[0]"):
        spt = d.topics["vehicle_attitude_setpoint"]
        ys = np.unwrap(np.asarray(spt["yaw_body"], dtype=float))
        ta = d.topics["vehicle_attitude"]["t_s"]
        yaw = np.unwrap(euler_from_q(quat_array(d, "vehicle_attitude"))[:, 2])
        for k, step in detect_steps(spt["t_s"], ys, MIN_YAW_STEP_RAD, HOLD_S):
            t0 = spt["t_s"][k]
            mm = (ta >= t0) & (ta <= t0 + HOLD_S)
            y0 = float(resample(ta, yaw, np.array([t0]))[0])
            found.append(MeasuredStep(f"yaw {step:+.2f} rad", "yaw", step, t0, ta[mm] - t0, yaw[mm], y0))
    return found


def flight_metrics(st: MeasuredStep):
    """Rise, overshoot and settling of the measured response (``gain_check``'s metrics)."""
    from tricopter_gcs.sim.gain_check import step_metrics

    return step_metrics("flight", st.name, st.t, st.y, st.y0, st.step, False)


class StepModel:
    """The model's response to a step on one axis: :meth:`curve` (time, response / step), and calling it
    gives the response's metrics. Each (axis, step) is simulated once."""

    def __init__(self, label: str, run: Callable[[str, float, float], tuple[np.ndarray, np.ndarray]]):
        self.label = label
        self._run = run
        self._cache: dict = {}

    def curve(self, ax: str, step: float, hold: float) -> tuple[np.ndarray, np.ndarray]:
        key = (ax, round(step, 4))
        if key not in self._cache:
            self._cache[key] = self._run(ax, step, hold)
        return self._cache[key]

    def __call__(self, ax: str, step: float, hold: float):
        from tricopter_gcs.sim.gain_check import step_metrics

        t, y = self.curve(ax, step, hold)
        return step_metrics("model", ax, t, y * step, 0.0, step, not np.all(np.isfinite(y)))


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
