"""Pass criteria of a hover test's segments, from the telemetry it recorded (pure, numpy only).

Each criterion is a :class:`Criterion` (name, value, threshold, verdict); a value that does not exist (a
step that never settles) is None and fails.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from tricopter_gcs.flight.plan import Criteria, Segment

__all__ = ["Criterion", "SegmentRecord", "Series", "evaluate_segment", "step_response"]


@dataclass(frozen=True)
class Criterion:
    segment: str
    name: str
    value: float | None
    threshold: float
    op: str             # "<=" or ">="
    unit: str

    @property
    def passed(self) -> bool:
        if self.value is None or not math.isfinite(self.value):
            return False
        return self.value <= self.threshold if self.op == "<=" else self.value >= self.threshold

    def to_dict(self) -> dict[str, Any]:
        return {"segment": self.segment, "name": self.name, "value": self.value, "threshold": self.threshold,
                "op": self.op, "unit": self.unit, "verdict": "pass" if self.passed else "fail"}


@dataclass
class SegmentRecord:
    """One segment as flown: autopilot times and the set-points (take-off frame) before and after it."""

    segment: Segment
    t_start_s: float
    t_end_s: float | None = None
    sp_start: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)   # x, y, height, yaw_rad
    sp_end: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    completed: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"segment": self.segment.label, "type": self.segment.type, "t_start_s": self.t_start_s,
                "t_end_s": self.t_end_s, "setpoint_start": list(self.sp_start), "setpoint_end": list(self.sp_end),
                "completed": self.completed}


@dataclass
class Series:
    """Telemetry resampled onto the position messages' times (take-off frame)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    height_m: np.ndarray
    yaw_rad: np.ndarray          # unwrapped, relative to the take-off heading
    servo: np.ndarray            # tilt-servo output, normalised -1..1 (NaN where unknown)
    motor_max: np.ndarray        # highest motor output, normalised 0..1 (NaN where unknown)

    def window(self, t0: float, t1: float) -> "Series":
        k = (self.t_s >= t0) & (self.t_s <= t1)
        return Series(*(getattr(self, f)[k] for f in ("t_s", "x_m", "y_m", "height_m", "yaw_rad", "servo",
                                                        "motor_max")))


def _f(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def step_response(t: np.ndarray, y: np.ndarray, y0: float, y1: float, band: float) -> dict[str, float | None]:
    """Rise time (10-90 %), overshoot (% of the step) and settling time (into +-band of the target and
    staying there), times from t[0]."""
    out: dict[str, float | None] = {"rise_s": None, "overshoot_pct": None, "settling_s": None}
    step = y1 - y0
    if len(t) < 3 or abs(step) < 1e-9:
        return out
    r = (y - y0) / step
    t_rel = t - t[0]
    i10 = np.flatnonzero(r >= 0.1)
    i90 = np.flatnonzero(r >= 0.9)
    if len(i10) and len(i90):
        out["rise_s"] = float(t_rel[i90[0]] - t_rel[i10[0]])
    out["overshoot_pct"] = float(max(0.0, (np.max(r) - 1.0) * 100.0))
    outside = np.flatnonzero(np.abs(y - y1) > band)
    if len(outside) == 0:
        out["settling_s"] = 0.0
    elif outside[-1] < len(t) - 1:
        out["settling_s"] = float(t_rel[outside[-1] + 1])
    return out


def _hold_criteria(label: str, w: Series, sp: Sequence[float], c: Criteria) -> list[Criterion]:
    n = len(w.t_s)
    if n >= 2:
        eh = np.hypot(w.x_m - sp[0], w.y_m - sp[1])
        ez = w.height_m - sp[2]
        rms_h, max_h = float(np.sqrt(np.mean(eh ** 2))), float(np.max(eh))
        rms_z, max_z = float(np.sqrt(np.mean(ez ** 2))), float(np.max(np.abs(ez)))
        # the least-squares slope of yaw over time (a degree-1 polyfit), None when every sample has the same
        # time; sum(tc) = 0, so the yaw needs no centring
        slope = None
        if np.ptp(w.t_s) > 0.0:
            tc = w.t_s - np.mean(w.t_s)
            slope = float(np.sum(tc * w.yaw_rad) / np.sum(tc ** 2))
    else:
        rms_h = max_h = rms_z = max_z = slope = None
    out = [Criterion(label, "horizontal_rms_m", rms_h, c.hold_rms_m, "<=", "m"),
           Criterion(label, "horizontal_max_m", max_h, c.hold_max_m, "<=", "m"),
           Criterion(label, "height_rms_m", rms_z, c.height_rms_m, "<=", "m"),
           Criterion(label, "height_max_m", max_z, c.height_max_m, "<=", "m"),
           Criterion(label, "yaw_drift_rad_s", None if slope is None else abs(slope), c.yaw_drift_rad_s, "<=",
                     "rad/s")]
    sv = w.servo[np.isfinite(w.servo)]
    mm = w.motor_max[np.isfinite(w.motor_max)]
    out += [Criterion(label, "servo_trim", _f(abs(np.mean(sv))) if len(sv) else None, c.servo_trim_max, "<=", "1"),
            Criterion(label, "servo_spread", _f(np.std(sv)) if len(sv) else None, c.servo_spread_max, "<=", "1"),
            Criterion(label, "motor_headroom", _f(1.0 - np.max(mm)) if len(mm) else None, c.motor_headroom_min, ">=",
                      "1")]
    return out


def evaluate_segment(rec: SegmentRecord, s: Series) -> tuple[list[Criterion], dict[str, Any]]:
    """(criteria, figures) of one completed segment."""
    seg, c = rec.segment, rec.segment.criteria
    label = seg.label
    t0, t1 = rec.t_start_s, rec.t_end_s if rec.t_end_s is not None else rec.t_start_s
    figures: dict[str, Any] = {"duration_s": t1 - t0}
    if seg.type == "hold":
        w = s.window(t0 + c.settle_s, t1)
        crit = _hold_criteria(label, w, rec.sp_end, c)
        return crit, figures
    if seg.type in ("step", "goto"):
        a, b = np.array(rec.sp_start), np.array(rec.sp_end)
        d = b - a
        w = s.window(t0, t1)
        cols = {0: ("x", w.x_m), 1: ("y", w.y_m), 2: ("height", w.height_m), 3: ("yaw", w.yaw_rad)}
        crit: list[Criterion] = []
        for k in range(4):
            if abs(d[k]) < 1e-6:
                continue
            name, y = cols[k]
            band = max(c.settling_band * abs(d[k]), 0.02)
            r = step_response(w.t_s, y, float(a[k]), float(b[k]), band)
            figures[f"{name}_step"] = {"from": float(a[k]), "to": float(b[k]), **r}
            crit += [Criterion(label, f"{name}_rise_s", r["rise_s"], c.rise_s, "<=", "s"),
                     Criterion(label, f"{name}_overshoot_pct", r["overshoot_pct"], c.overshoot_pct, "<=", "%"),
                     Criterion(label, f"{name}_settling_s", r["settling_s"], c.settling_s, "<=", "s")]
        return crit, figures
    return [], figures
