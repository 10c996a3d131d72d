"""Measure what the gain conversion costs: step responses of the paper's structure (``sim.closed_loop``)
against PX4's structure with the converted parameters (``sim.px4_structure``), and the hover trim check.

Both start from rest at the hover position (x = y = 0, z = -0.45 m, level except the model's hover roll),
integrators empty, ideal actuators, RK4 at 1 kHz, controllers at 250 Hz. :func:`check_generated` is the check
``px4.generate.generate`` takes: both measurements on the generated parameters, as the summary's last sections.
Pure code.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.allocation import control_limits, mixer_inverse
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.airframe import Px4HoverTrim
from tricopter_gcs.px4.generate import CheckReport, Px4Config
from tricopter_gcs.px4.generate import format_signless as _f
from tricopter_gcs.sim.closed_loop import LOG_COLUMNS, STATUS_OK, run_closed_loop
from tricopter_gcs.sim.px4_structure import FLIGHT_LOG_COLUMNS, K_YIL, Px4FlightParams, flight_params, simulate_px4

__all__ = ["StepMetrics", "StepComparison", "HoverCheck", "compare_steps", "hover_check", "check_generated",
           "STEPS", "HOVER_Z_M"]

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


def step_metrics(structure: str, name: str, t: np.ndarray, y: np.ndarray, y0: float, step: float,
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
        paper = step_metrics("paper", name, log[:, cp["t_s"]], log[:, cp[col]], y0, step, status != STATUS_OK)
        lf, div = simulate_px4(v, fp, tuple(sp), duration_s, x0)
        px4 = step_metrics("px4", name, lf[:, cf["t_s"]], lf[:, cf[col]], y0, step, div)
        out.append(StepComparison(name, paper, px4))
    return tuple(out)


def hover_check(v: TricopterParams, fp: Px4FlightParams, trim: Px4HoverTrim, duration_s: float = 30.0,
                rate_int0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> HoverCheck:
    """Hold the hover point in PX4's structure from a cold start; report the yaw-rate trim."""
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


def check_generated(config: Px4Config) -> CheckReport:
    """The steps of :data:`STEPS` in both structures and the hover hold, on the generated parameters."""
    v, trim = config.vehicle, config.trim
    fp = flight_params(config.params, config.mix, config.defaults)
    steps = compare_steps(v, config.gains, fp, trim)
    hc = hover_check(v, fp, trim)
    summary = {
        "steps": [{"step": s.step, "paper": asdict(s.paper), "px4": asdict(s.px4)} for s in steps],
        "hover": asdict(hc),
    }
    return CheckReport(_report_md(steps, hc), summary)


def _report_md(steps: tuple[StepComparison, ...], hc: HoverCheck) -> str:
    """The summary.md sections of the check (the committed summaries hold them: keep the format)."""
    lines = [
        "## Step responses: paper structure vs PX4 structure with these parameters",
        "",
        "Nonlinear model, RK4 1 kHz, controllers 250 Hz, ideal actuators, from rest at the hover point "
        "(z = -0.45 m), integrators empty, 20 s.",
        "",
        "| step | structure | rise 10-90 % [s] | overshoot [%] | settling 5 % [s] | final error |",
        "|---|---|---|---|---|---|",
    ]
    for s in steps:
        for m in (s.paper, s.px4):
            if m.diverged:
                lines.append(f"| {s.step} | {m.structure} | diverged | | | |")
            else:
                lines.append(f"| {s.step} | {m.structure} | {_f(m.rise_s, '{:.2f}')} | "
                             f"{_f(m.overshoot_pct, '{:.0f}')} | {_f(m.settling_s, '{:.1f}')} | "
                             f"{_f(m.final_error, '{:+.3f}')} |")
    lines += [
        "",
        "## Hover hold in PX4's structure (30 s from a cold start)",
        "",
        f"- yaw-rate integrator {_f(hc.yaw_integrator, '{:+.4f}')} (trim {_f(hc.yaw_trim, '{:+.4f}')}, "
        f"limit {hc.yaw_int_limit:g})",
        "- mean yaw rate over the last 5 s: "
        + ("|r| < 1e-6 rad/s" if abs(hc.yaw_drift_rad_s) < 1e-6 else f"{hc.yaw_drift_rad_s:+.1e} rad/s")
        + f"; servo {hc.servo_command:+.4f}",
        f"- settled (yaw rate -> 0 inside the integrator limit): {'yes' if hc.settled else 'NO'}",
        "",
    ]
    return "\n".join(lines)

