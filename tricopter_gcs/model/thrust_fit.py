"""Thrust and drag-torque constants from thrust-stand data (Section 3.2, Fig. 4).

kt and kd are least-squares slopes through the origin of thrust and of drag torque against omega^2:
``k = sum(y w^2) / sum(w^4)``. Pure: the CSV text comes in as a string.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import numpy as np

from tricopter_gcs.constants import RPM_PER_RAD_S
from tricopter_gcs.errors import InputError, cut

__all__ = ["ThrustStandData", "ThrustFit", "parse_thrust_csv", "fit_thrust"]

MIN_ROWS = 3


@dataclass(frozen=True)
class ThrustStandData:
    speed_rad_s: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray
    source: str


@dataclass(frozen=True)
class ThrustFit:
    kt_n_per_rad2_s2: float
    kd_nm_per_rad2_s2: float
    r2_thrust: float
    r2_torque: float
    thrust_residuals_n: np.ndarray
    torque_residuals_nm: np.ndarray
    data: ThrustStandData

    def to_dict(self) -> dict:
        return {
            "kt": self.kt_n_per_rad2_s2,
            "kd": self.kd_nm_per_rad2_s2,
            "kt_unit": "N/(rad/s)^2",
            "kd_unit": "N m/(rad/s)^2",
            "r2_thrust": self.r2_thrust,
            "r2_torque": self.r2_torque,
            "rows": int(self.data.speed_rad_s.size),
            "thrust_residual_rms_n": float(np.sqrt(np.mean(self.thrust_residuals_n**2))),
            "torque_residual_rms_nm": float(np.sqrt(np.mean(self.torque_residuals_nm**2))),
            "thrust_residuals_n": self.thrust_residuals_n.tolist(),
            "torque_residuals_nm": self.torque_residuals_nm.tolist(),
        }

#: the largest magnitude accepted per column: 10^5 rad/s is about 955,000 rpm, 10^6 N a hundred tonnes of thrust
LIMITS = {"speed_rad_s": 1e5, "speed_rpm": 1e5 * RPM_PER_RAD_S, "thrust_n": 1e6, "torque_nm": 1e6}


def parse_thrust_csv(text: str, source: str = "<csv>") -> ThrustStandData:
    """Columns ``speed_rad_s`` or ``speed_rpm``, ``thrust_n``, ``torque_nm`` (header row required)."""
    reader = csv.reader(io.StringIO(text))
    try:
        rows = [(i + 1, r) for i, r in enumerate(reader) if r and any(c.strip() for c in r)]
    except csv.Error as exc:  # a field over the csv module's 128 kB limit, a NUL byte, a stray quote
        raise InputError(f"{source}: line {reader.line_num}: not CSV: {cut(str(exc), 120)[1:-1]}") from None
    if not rows:
        raise InputError(f"{source}: empty file (expected a header with speed_rad_s or speed_rpm, thrust_n, torque_nm)")
    _, header = rows[0]
    names = [h.strip() for h in header]
    if "speed_rad_s" in names:
        speed_col, scale = "speed_rad_s", 1.0
    elif "speed_rpm" in names:
        speed_col, scale = "speed_rpm", 1.0 / RPM_PER_RAD_S
    else:
        raise InputError(f"{source}: line 1: missing column 'speed_rad_s' or 'speed_rpm' (found {cut(', '.join(names))[1:-1]})")
    for col in ("thrust_n", "torque_nm"):
        if col not in names:
            raise InputError(f"{source}: line 1: missing column '{col}' (found {cut(', '.join(names))[1:-1]})")
    idx = {n: names.index(n) for n in (speed_col, "thrust_n", "torque_nm")}
    w, t, q = [], [], []
    for line, r in rows[1:]:
        if len(r) != len(names):
            raise InputError(f"{source}: line {line}: {len(r)} columns, header has {len(names)}")
        vals = {}
        for n, j in idx.items():
            cell = r[j].strip()
            try:
                x = float(cell)
            except ValueError:
                raise InputError(f"{source}: line {line}: column '{n}': not a number: {cut(cell)}") from None
            if not math.isfinite(x):
                raise InputError(f"{source}: line {line}: column '{n}': not finite: {cut(cell)}")
            vals[n] = x
        if vals[speed_col] < 0:
            raise InputError(f"{source}: line {line}: column '{speed_col}': negative speed {vals[speed_col]!r}")
        for n, x in vals.items():  # far beyond any rotor or stand; beyond these the squares and sums overflow
            lim = LIMITS[n]
            if abs(x) > lim:
                raise InputError(f"{source}: line {line}: column '{n}': {x!r} is beyond {lim:g} (not a "
                                 "thrust-stand value)")
        w.append(vals[speed_col] * scale)
        t.append(vals["thrust_n"])
        q.append(vals["torque_nm"])
    if len(w) < MIN_ROWS:
        raise InputError(f"{source}: {len(w)} data rows; at least {MIN_ROWS} are needed for a fit")
    return ThrustStandData(np.array(w), np.array(t), np.array(q), source)


def _slope_through_origin(x: np.ndarray, y: np.ndarray) -> tuple[float, float, np.ndarray]:
    k = float(np.dot(x, y) / np.dot(x, x))
    res = y - k * x
    ss_tot = float(np.sum((y - np.mean(y)) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else math.nan
    return k, r2, res


def fit_thrust(d: ThrustStandData) -> ThrustFit:
    w2 = d.speed_rad_s**2
    if not np.any(w2 > 0):
        raise InputError(f"{d.source}: every speed is zero: nothing to fit")
    kt, r2t, rt = _slope_through_origin(w2, d.thrust_n)
    kd, r2q, rq = _slope_through_origin(w2, d.torque_nm)
    if not (math.isfinite(kt) and math.isfinite(kd)):  # only reachable by calling with unchecked data
        raise InputError(f"{d.source}: the fit is not finite (kt = {kt!r}, kd = {kd!r})")
    return ThrustFit(kt, kd, r2t, r2q, rt, rq, d)
