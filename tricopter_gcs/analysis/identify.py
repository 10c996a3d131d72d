"""Least-squares identification from a flight log: kt/m from the accelerometer, Jxx and Jyy from the roll and
pitch accelerations, the tilt servo's yaw effectiveness, lag and Jzz from the yaw acceleration
(:func:`fit_parameters`), each with a 1-sigma corrected for correlated residuals; and the vehicle with the
fitted values (:func:`fitted_vehicle`). Pure (no I/O).

Identifiability: an accelerometer sees force / mass, so a flight log gives the ratio kt / m, not kt and m
apart. kt is stated at the vehicle file's mass (or at ``mass_kg`` when the user weighed the vehicle), beside
the mass that the vehicle file's kt implies. The yaw axis sees the tilt servo's torque divided by Jzz: Jzz is
fitted assuming the servo's angle map (CA_SV_TL0_MINA/MAXA) is right.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tricopter_gcs.analysis.flight_data import (
    ANGULAR_MIN_RATE_HZ, FlightData, actuator_rate_hz, first_order_lag, interval_mean,
)
from tricopter_gcs.analysis.prediction import gyroscopic_torque
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["Fit", "fit_parameters", "fitted_vehicle", "ols"]

#: the fitted values that come from angular accelerations (not used when the actuators are logged too slowly)
ANGULAR = ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_effectiveness", "servo_lag_s", "yaw_torque_bias_nm")


def ols(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Least squares y = x b: (b, standard errors corrected for correlated residuals, residual RMS, n_eff)."""
    b, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ b
    n, k = x.shape
    s2 = float(r @ r) / max(n - k, 1)
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if n > 3 and np.std(r) > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    n_eff = n * (1 - rho) / (1 + rho)
    cov = s2 * np.linalg.pinv(x.T @ x) * (n / max(n_eff, 1.0))
    return b, np.sqrt(np.maximum(np.diag(cov), 0.0)), math.sqrt(s2), n_eff


@dataclass
class Fit:
    """What :func:`fit_parameters` found: ``fitted`` name -> (value, 1-sigma); ``rows`` one per quantity
    (parameter, fitted, vehicle file, 1-sigma, unit, note); ``reason`` set when too few samples were flown to fit."""

    rate_hz: float
    samples: int
    fitted: dict[str, tuple[float, float]] = field(default_factory=dict)
    rows: list[list[Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    reason: str = ""


def fit_parameters(fd: FlightData, v: TricopterParams, mass_kg: float | None = None) -> Fit:
    m = fd.air & np.all(np.isfinite(fd.dgyro), axis=1) & np.all(np.isfinite(fd.acc), axis=1)
    rate = actuator_rate_hz(fd)
    out = Fit(rate, int(m.sum()))
    if rate < ANGULAR_MIN_RATE_HZ:
        out.notes.append(f"actuator_motors logged at {rate:.0f} Hz: the angular accelerations (inertias, servo "
                         "effectiveness and lag) need >= 50 Hz; log actuator_motors/actuator_servos faster (PX4 logger "
                         "profile, SDLOG_PROFILE bit 4 'high rate', or a topic interval) for them")
    if m.sum() < max(100, int(2 * rate)) and not (rate < ANGULAR_MIN_RATE_HZ and m.sum() >= 20):
        out.reason = f"only {int(m.sum())} in-air samples; at least 100 (2 s at 50 Hz) are needed"
        return out
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l1, l2, l = v.l1_m, v.l2_m, v.arm_length_m
    o_all = fd.w ** 2
    ia = lambda x_all: interval_mean(x_all)[m]  # noqa: E731 - a regressor averaged over each interval, in-air rows
    fitted, rows = out.fitted, out.rows
    # 1. thrust: accelerometer z = theta * model specific force z (theta = (kt/m) / (kt0/m0))
    fz_model = ia(-(kt * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(fd.alpha_cmd))) / v.mass_kg)
    b, se, res, neff = ols(fz_model[:, None], fd.acc[m, 2])
    theta, sth = float(b[0]), float(se[0])
    m_ref = mass_kg if mass_kg is not None else v.mass_kg
    kt_fit = theta * kt * m_ref / v.mass_kg
    fitted["kt_over_m_scale"] = (theta, sth)
    fitted["kt_n_per_rad2_s2"] = (kt_fit, sth * kt * m_ref / v.mass_kg)
    fitted["mass_kg_at_file_kt"] = (v.mass_kg / theta, v.mass_kg * sth / theta ** 2)
    rows.append(["kt/m scale (accelerometer z)", theta, 1.0, sth, "-", "kt and m are not separable from a log"])
    rows.append([f"kt at mass {m_ref:.4g} kg" + (" (given)" if mass_kg is not None else " (vehicle file)"),
                 kt_fit, kt, fitted["kt_n_per_rad2_s2"][1], "N/(rad/s)^2", ""])
    rows.append(["mass at the vehicle file's kt", v.mass_kg / theta, v.mass_kg, fitted["mass_kg_at_file_kt"][1], "kg", ""])
    kt_use = kt_fit
    gyro_t = ia(gyroscopic_torque(fd.gyro, v))
    # 2. roll and pitch inertia: dw = tau / J + gyroscopic / J + c
    ca_all = np.cos(fd.alpha_cmd)
    tx = ia(l1 * kt_use * (o_all[:, 1] - o_all[:, 0]))
    ty = ia(l2 * kt_use * (o_all[:, 0] + o_all[:, 1]) - l * kt_use * o_all[:, 2] * ca_all - kd * o_all[:, 2] * np.sin(fd.alpha_cmd))
    for name, tau, ax, j0 in (("jxx_kg_m2", tx, 0, v.jxx_kg_m2), ("jyy_kg_m2", ty, 1, v.jyy_kg_m2)):
        y = fd.dgyro[m, ax] - gyro_t[:, ax] / j0
        x = np.column_stack([tau, np.ones(len(tau))])
        b, se, res, _ = ols(x, y)
        if abs(b[0]) < 1e-12 or np.std(tau) < 1e-6:
            rows.append([name, None, j0, None, "kg m^2", "no excitation on this axis"])
            continue
        j, sj = 1.0 / b[0], se[0] / b[0] ** 2
        fitted[name] = (float(j), float(sj))
        rows.append([name, j, j0, sj, "kg m^2", f"torque bias {b[1] * j:+.2e} N m"])
    # 3. yaw: servo effectiveness (sign) and lag (the best of a 5 ms grid), reaction-torque bias, Jzz
    best = None
    for tau_s in np.arange(0.0, 0.155, 0.005):
        alf = first_order_lag(fd.alpha_cmd, fd.t, tau_s)
        servo_term = ia(l * kt_use * o_all[:, 2] * np.sin(alf))
        drag_term = ia(-kd * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(alf)))
        y = fd.dgyro[m, 2] - gyro_t[:, 2] / v.jzz_kg_m2
        x = np.column_stack([servo_term, np.ones(len(y))])
        b, se, res, _ = ols(x, y - drag_term / v.jzz_kg_m2)
        if best is None or res < best[0] - 1e-12:
            best = (res, tau_s, b, se, servo_term)
    res, tau_s, b, se, servo_term = best
    if np.std(servo_term) < 1e-6:
        rows.append(["tilt servo", None, None, None, "", "no yaw excitation"])
    else:
        eff = float(b[0] * v.jzz_kg_m2)  # 1 = as the model says (with the file's Jzz)
        fitted["servo_effectiveness"] = (eff, float(se[0] * v.jzz_kg_m2))
        fitted["jzz_kg_m2"] = (float(1.0 / b[0]), float(se[0] / b[0] ** 2)) if b[0] > 0 else (math.nan, math.nan)
        fitted["servo_lag_s"] = (float(tau_s), 0.005)
        fitted["yaw_torque_bias_nm"] = (float(b[1] * v.jzz_kg_m2), float(se[1] * v.jzz_kg_m2))
        rows.append(["tilt-servo yaw effectiveness (1 = model, < 0 = reversed)", eff, 1.0, fitted["servo_effectiveness"][1], "-", ""])
        rows.append(["jzz_kg_m2 (servo angle map assumed right)", fitted["jzz_kg_m2"][0], v.jzz_kg_m2, fitted["jzz_kg_m2"][1], "kg m^2", ""])
        rows.append(["tilt-servo lag (first order, grid 5 ms)", tau_s, v.servo_time_constant_s, 0.005, "s", ""])
        rows.append(["yaw torque bias (rear motor reaction / trim)", fitted["yaw_torque_bias_nm"][0], 0.0, fitted["yaw_torque_bias_nm"][1], "N m", ""])
    if rate < ANGULAR_MIN_RATE_HZ:
        # an actuator sample this sparse is the average over many control-loop steps: the angular fits from it
        # are biased, so they are shown and never used
        dropped = [k for k in ANGULAR if k in fitted]
        for k in dropped:
            del fitted[k]
        for r in rows:
            if isinstance(r[0], str) and (r[0].split(" ")[0] in ANGULAR or r[0].startswith(("tilt-servo", "yaw torque"))):
                r[5] = (r[5] + "; " if r[5] else "") + f"not used: actuators logged at {rate:.0f} Hz (< 40 Hz)"
        if dropped:
            out.notes.append(f"not identified (actuators at {rate:.0f} Hz): {', '.join(dropped)}; --fit-vehicle keeps "
                             "the vehicle file's values for them")
    return out


def fitted_vehicle(v: TricopterParams, fitted: dict[str, tuple[float, float]], mass_kg: float | None) -> TricopterParams:
    changes: dict[str, Any] = {}
    if "kt_n_per_rad2_s2" in fitted:
        changes["kt_n_per_rad2_s2"] = fitted["kt_n_per_rad2_s2"][0]
    if mass_kg is not None:
        changes["mass_kg"] = mass_kg
    for k in ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2"):
        if k in fitted and math.isfinite(fitted[k][0]) and fitted[k][0] > 0:
            changes[k] = fitted[k][0]
    if "servo_lag_s" in fitted:
        changes["servo_time_constant_s"] = max(fitted["servo_lag_s"][0], 1e-3)
    return replace(v, **changes)
