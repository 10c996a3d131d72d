"""Measure what the gain conversion costs: step responses of the paper's structure (``sim.closed_loop``)
against PX4's structure with the converted parameters (``px4.flight_sim``), and the hover trim check.

Both start from rest at the hover position (x = y = 0, z = -0.45 m, level except the model's hover roll),
integrators empty, ideal actuators, RK4 at 1 kHz, controllers at 250 Hz. Pure code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.allocation import control_limits, mixer_inverse
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.airframe import Px4HoverTrim
from tricopter_gcs.px4.flight_sim import FLIGHT_LOG_COLUMNS, Px4FlightParams, simulate_px4
from tricopter_gcs.sim.closed_loop import LOG_COLUMNS, STATUS_OK, run_closed_loop

__all__ = ["StepMetrics", "StepComparison", "HoverCheck", "compare_steps", "hover_check", "STEPS", "HOVER_Z_M"]

HOVER_Z_M = -0.45
#: (name, set-point offset from the hover point [dx, dy, dz, dyaw], monitored column, size)
STEPS = (
    ("x 0.25 m", (0.25, 0.0, 0.0, 0.0), "x_m"),
    ("y 0.25 m", (0.0, 0.25, 0.0, 0.0), "y_m"),
    ("z -0.25 m (up)", (0.0, 0.0, -0.25, 0.0), "z_m"),
    ("yaw 0.5 rad", (0.0, 0.0, 0.0, 0.5), "yaw_rad"),
)


@dataclass(frozen=True)
class StepMetrics:
    """Response of one structure to one step: rise 10-90 % (s), overshoot (% of the step), 5 % settling time
    (s, inf if never), final error (units of the axis) averaged over the last 2 s, and whether it diverged."""

    structure: str
    step: str
    rise_s: float
    overshoot_pct: float
    settling_s: float
    final_error: float
    diverged: bool


@dataclass(frozen=True)
class StepComparison:
    step: str
    paper: StepMetrics
    px4: StepMetrics


@dataclass(frozen=True)
class HoverCheck:
    """Hover hold in PX4's structure: the yaw rate must settle to zero and the heading to its set-point, with
    the yaw-rate integrator holding the tilt trim inside MC_YR_INT_LIM. A trim beyond the limit leaves a
    steady heading error (the attitude P loop supplies the rest of the servo command) or, when the yaw is
    rate-controlled (MC_YAW_P = 0, as with the yaw stick held), a steady rotation."""

    yaw_rate_final_rad_s: float
    yaw_drift_rad_s: float  # mean yaw rate over the last 5 s
    yaw_error_rad: float  # heading error at the end (set-point 0)
    yaw_integrator: float
    yaw_trim: float
    yaw_int_limit: float
    servo_command: float
    settled: bool


def _metrics(structure: str, name: str, t: np.ndarray, y: np.ndarray, y0: float, step: float,
             diverged: bool) -> StepMetrics:
    if diverged or not np.all(np.isfinite(y)):
        return StepMetrics(structure, name, math.inf, math.inf, math.inf, math.inf, True)
    r = (y - y0) / step
    try:
        t10 = t[np.argmax(r >= 0.1)] if np.any(r >= 0.1) else math.inf
        t90 = t[np.argmax(r >= 0.9)] if np.any(r >= 0.9) else math.inf
        rise = float(t90 - t10)
    except ValueError:
        rise = math.inf
    over = float(max(0.0, (np.max(r) - 1.0) * 100.0))
    outside = np.nonzero(np.abs(r - 1.0) > 0.05)[0]
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(r) - 1:
        settle = math.inf
    else:
        settle = float(t[outside[-1] + 1])
    tail = t >= t[-1] - 2.0
    final = float(np.mean(y[tail] - (y0 + step)))
    return StepMetrics(structure, name, rise, over, settle, final, False)


def _x0(trim: Px4HoverTrim) -> np.ndarray:
    x0 = np.zeros(12)
    x0[2] = HOVER_Z_M
    x0[6] = trim.roll_rad
    return x0


def compare_steps(v: TricopterParams, g: CascadeGains, fp: Px4FlightParams, trim: Px4HoverTrim,
                  duration_s: float = 20.0) -> tuple[StepComparison, ...]:
    """Each step of :data:`STEPS` in both structures."""
    p = v.to_array()
    x0 = _x0(trim)
    n = int(round(duration_s / 0.001))
    out = []
    cp = {c: i for i, c in enumerate(LOG_COLUMNS)}
    cf = {c: i for i, c in enumerate(FLIGHT_LOG_COLUMNS)}
    for name, d, col in STEPS:
        sp = np.array([d[0], d[1], HOVER_Z_M + d[2], d[3]])
        k = {"x_m": 0, "y_m": 1, "z_m": 2, "yaw_rad": 3}[col]
        step = d[k]
        y0 = x0[{"x_m": 0, "y_m": 1, "z_m": 2, "yaw_rad": 8}[col]]
        log, status, kk = run_closed_loop(x0, p, p, g.gains_array(), g.limits_array(), control_limits(v),
                                          mixer_inverse(v), sp, 0.001, 4, n, 10)
        log = log[:kk]
        paper = _metrics("paper", name, log[:, cp["t_s"]], log[:, cp[col]], y0, step, status != STATUS_OK)
        lf, div = simulate_px4(v, fp, tuple(sp), duration_s, x0)
        px4 = _metrics("px4", name, lf[:, cf["t_s"]], lf[:, cf[col]], y0, step, div)
        out.append(StepComparison(name, paper, px4))
    return tuple(out)


def hover_check(v: TricopterParams, fp: Px4FlightParams, trim: Px4HoverTrim, duration_s: float = 30.0,
                rate_int0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> HoverCheck:
    """Hold the hover point in PX4's structure from a cold start; report the yaw-rate trim."""
    from tricopter_gcs.px4.flight_sim import K_YIL

    x0 = _x0(trim)
    lf, div = simulate_px4(v, fp, (0.0, 0.0, HOVER_Z_M, 0.0), duration_s, x0, rate_int0=rate_int0)
    cf = {c: i for i, c in enumerate(FLIGHT_LOG_COLUMNS)}
    t = lf[:, cf["t_s"]]
    r = lf[:, cf["r_rad_s"]]
    tail = t >= t[-1] - 5.0
    drift = float(np.mean(r[tail])) if not div else math.inf
    yint = float(lf[-1, cf["int_yaw"]])
    lim = float(fp.k[K_YIL])
    yaw_err = float(lf[-1, cf["yaw_rad"]]) if not div else math.inf
    settled = (not div) and abs(drift) < 1e-3 and abs(yaw_err) < 0.01 and abs(yint) < lim - 1e-6
    return HoverCheck(float(r[-1]), drift, yaw_err, yint, trim.control[2], lim, float(lf[-1, cf["servo"]]),
                      settled)
