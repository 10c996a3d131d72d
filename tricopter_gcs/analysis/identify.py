"""Least-squares identification from a flight log: kt/m from the accelerometer, Jxx and Jyy from the roll and
pitch accelerations, the tilt servo's yaw effectiveness, lag and Jzz from the yaw acceleration
(:func:`fit_parameters`), each with a stated 1-sigma: the block jackknife (:func:`jackknife_sigma`) or the
white-noise formula corrected for correlated residuals, the larger, with the estimator's model-error floor in
quadrature; which parameters a flight identified (:func:`identifiability`: excitation of the axis, sigma under
a fraction of the value); and the vehicle with the fitted values (:func:`fitted_vehicle`). Pure (no I/O).
Figures and the reasons: docs/identification.md.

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

__all__ = ["Fit", "fit_parameters", "fitted_vehicle", "ols", "jackknife_sigma",
           "MODEL_ERROR_FLOOR_REL", "JACKKNIFE_BLOCKS",
           "BlockLS", "identifiability", "Verdict", "EXCITATION"]

#: contiguous stretches of the in-air rows for the delete-one-block jackknife (jackknife_sigma)
JACKKNIFE_BLOCKS = 10
#: the tilt-servo lag grid (s) searched by the yaw fit
TAU_STEP_S = 0.005
TAU_GRID_S = np.arange(0.0, 0.155, TAU_STEP_S)
#: the estimator's model-error floor, relative, added in quadrature to the statistical sigma. The statistical
#: sigma (jackknife) measures the scatter along one flight, not an error the model makes the same way all
#: flight (the reference vehicle flies dynamics the fit leaves out: the servo's rate limit, products of
#: inertia, the logged commands' interval mean). Each floor is |bias| + spread of the fit's error on the
#: development plants of benchmarks/bench_identification.py (3 plants, seed 7, not the 20 of the coverage
#: table), rounded up to 0.5 % (kt: 0.05 %); the lag's in seconds, rounded up to 0.5 ms. docs/identification.md
MODEL_ERROR_FLOOR_REL = {"kt_n_per_rad2_s2": 0.002, "jxx_kg_m2": 0.03, "jyy_kg_m2": 0.03, "jzz_kg_m2": 0.035}
MODEL_ERROR_FLOOR_S = {"servo_lag_s": 0.003}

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
    #: name -> the statistical 1-sigma alone (before the model-error floor)
    sigma_statistical: dict[str, float] = field(default_factory=dict)
    #: name -> the excitation measure of its axis (see EXCITATION)
    excitation: dict[str, float] = field(default_factory=dict)


class BlockLS:
    """Least squares y = x b on rows cut into ``blocks`` contiguous stretches (time order), kept as each
    stretch's sums (x'x, x'y, y'y): the fit on any set of stretches is a sum and a small solve, so the
    delete-one-block jackknife (:meth:`fit_all`) costs no pass over the rows."""

    def __init__(self, x: np.ndarray, y: np.ndarray, blocks: int = JACKKNIFE_BLOCKS) -> None:
        x = np.asarray(x, dtype=float).reshape(len(y), -1)
        y = np.asarray(y, dtype=float)
        sizes = [len(i) for i in np.array_split(np.arange(len(y)), min(blocks, len(y)))]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.xtx = np.add.reduceat(x[:, :, None] * x[:, None, :], starts, axis=0)
        self.xty = np.add.reduceat(x * y[:, None], starts, axis=0)
        self.yty = np.add.reduceat(y * y, starts)

    def fit(self, keep: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """(coefficients, residual sum of squares) over the kept stretches (all when None)."""
        w = np.ones(len(self.yty)) if keep is None else np.asarray(keep, dtype=float)
        b, rss = self._solve(w[None, :])
        return b[0], float(rss[0])

    def fit_all(self) -> tuple[np.ndarray, np.ndarray]:
        """The fit on every stretch (row 0) and with each stretch left out (rows 1..blocks): coefficients
        (blocks + 1, k) and residual sums of squares (blocks + 1)."""
        nb = len(self.yty)
        return self._solve(np.vstack([np.ones(nb), 1.0 - np.eye(nb)]))

    def _solve(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xtx = np.einsum("fb,bij->fij", w, self.xtx)
        xty = w @ self.xty
        b = (np.linalg.pinv(xtx) @ xty[:, :, None])[:, :, 0]
        return b, w @ self.yty - np.sum(b * xty, axis=1)


def jackknife_sigma(leave_one_out: np.ndarray) -> np.ndarray:
    """Delete-one-block jackknife standard error from the estimates with each of k contiguous stretches of
    the in-air rows left out in turn (rows of ``leave_one_out``; :meth:`BlockLS.fit_all`). Each stretch is
    seconds long, far longer than the residuals' correlation, and holds its own part of the excitation, so
    the scatter between the leave-one-out fits measures what the white-noise formula cannot: correlated
    residuals, a model error that changes along the flight, an estimate that rests on a few manoeuvres."""
    v = np.asarray(leave_one_out, dtype=float)
    k = len(v)
    return np.sqrt((k - 1) / k * np.sum((v - v.mean(axis=0)) ** 2, axis=0))


def _stated(value: float, sigma_stat: float, floor_rel: float) -> float:
    """The stated 1-sigma: the statistical one and the estimator's model-error floor, in quadrature."""
    return float(math.hypot(sigma_stat, floor_rel * abs(value)))


def _yaw_best(res2: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Lag with the least residual over TAU_GRID_S, refined by the parabola through the best grid point and its
    two neighbours; the regression coefficients interpolated at it the same way."""
    i = int(np.argmin(res2))
    if 0 < i < len(TAU_GRID_S) - 1:
        y0, y1, y2 = res2[i - 1], res2[i], res2[i + 1]
        den = y0 - 2 * y1 + y2
        u = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        u = min(max(u, -0.5), 0.5)
        # quadratic (Lagrange) interpolation of b at i + u
        bb = b[i] + u * (b[i + 1] - b[i - 1]) / 2 + u * u * (b[i + 1] - 2 * b[i] + b[i - 1]) / 2
        return float(TAU_GRID_S[i] + u * TAU_STEP_S), bb
    return float(TAU_GRID_S[i]), b[i]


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
    n = int(m.sum())
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l1, l2, l = v.l1_m, v.l2_m, v.arm_length_m
    o_all = fd.w ** 2
    ia = lambda x_all: interval_mean(x_all)[m]  # noqa: E731 - a regressor averaged over each interval, in-air rows
    fitted, rows, sst, exc = out.fitted, out.rows, out.sigma_statistical, out.excitation
    dt_air = np.diff(fd.t, prepend=fd.t[0])[m]
    exc["air_time_s"] = float(np.sum(np.clip(dt_air, 0.0, 0.1)))
    # 1. thrust: accelerometer z = theta * model specific force z (theta = (kt/m) / (kt0/m0))
    fz_model = ia(-(kt * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(fd.alpha_cmd))) / v.mass_kg)
    az = fd.acc[m, 2]
    b, se, res, neff = ols(fz_model[:, None], az)
    theta = float(b[0])
    jk = jackknife_sigma(BlockLS(fz_model, az).fit_all()[0][1:])
    sth_stat = max(float(se[0]), float(jk[0]))
    sth = _stated(theta, sth_stat, MODEL_ERROR_FLOOR_REL["kt_n_per_rad2_s2"])
    m_ref = mass_kg if mass_kg is not None else v.mass_kg
    kt_fit = theta * kt * m_ref / v.mass_kg
    fitted["kt_over_m_scale"] = (theta, sth)
    fitted["kt_n_per_rad2_s2"] = (kt_fit, sth * kt * m_ref / v.mass_kg)
    sst["kt_n_per_rad2_s2"] = sth_stat * kt * m_ref / v.mass_kg
    fitted["mass_kg_at_file_kt"] = (v.mass_kg / theta, v.mass_kg * sth / theta ** 2)
    rows.append(["kt/m scale (accelerometer z)", theta, 1.0, sth, "-", "kt and m are not separable from a log"])
    rows.append([f"kt at mass {m_ref:.4g} kg" + (" (given)" if mass_kg is not None else " (vehicle file)"),
                 kt_fit, kt, fitted["kt_n_per_rad2_s2"][1], "N/(rad/s)^2", ""])
    rows.append(["mass at the vehicle file's kt", v.mass_kg / theta, v.mass_kg, fitted["mass_kg_at_file_kt"][1], "kg", ""])
    kt_use = kt_fit
    gyro_t = ia(gyroscopic_torque(fd.gyro, v))
    # 2. yaw: servo effectiveness (sign) and lag (a 5 ms grid refined by a parabola), reaction-torque bias, Jzz
    y = fd.dgyro[m, 2] - gyro_t[:, 2] / v.jzz_kg_m2
    xs, ys, bls = [], [], []
    for tau_s in TAU_GRID_S:
        alf = first_order_lag(fd.alpha_cmd, fd.t, tau_s)
        servo_term = ia(l * kt_use * o_all[:, 2] * np.sin(alf))
        drag_term = ia(-kd * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(alf)))
        x_t = np.column_stack([servo_term, np.ones(n)])
        xs.append(x_t)
        ys.append(y - drag_term / v.jzz_kg_m2)
        bls.append(BlockLS(x_t, ys[-1]))

    fits = [bl.fit_all() for bl in bls]  # per lag: the fit on all stretches and with each left out
    res2_all = np.array([f[1] for f in fits])  # (lags, 1 + blocks)
    b_all = np.array([f[0] for f in fits])  # (lags, 1 + blocks, 2)
    yaw = [_yaw_best(res2_all[:, j], b_all[:, j]) for j in range(res2_all.shape[1])]
    tau_s, b = yaw[0]
    yaw_loo = np.array([[t, bb[0] * v.jzz_kg_m2, 1.0 / bb[0] if bb[0] > 0 else math.nan, bb[1] * v.jzz_kg_m2]
                        for t, bb in yaw[1:]])
    i_best = int(np.argmin(np.abs(TAU_GRID_S - tau_s)))
    servo_term = xs[i_best][:, 0]
    se = ols(xs[i_best], ys[i_best])[1]  # the white-noise formula's sigma (n_eff-corrected), at the nearest grid lag
    exc["jzz_kg_m2"] = float(np.std(servo_term) / v.jzz_kg_m2)
    tilt_rate = np.diff(fd.alpha_cmd) / np.maximum(np.diff(fd.t), 1e-6)  # commanded, rad/s, per interval
    exc["servo_lag_s"] = float(np.sqrt(np.mean(np.square(tilt_rate[m[1:]]))))
    if np.std(servo_term) < 1e-6:
        rows.append(["tilt servo", None, None, None, "", "no yaw excitation"])
    else:
        jk = jackknife_sigma(yaw_loo)
        eff = float(b[0] * v.jzz_kg_m2)  # 1 = as the model says (with the file's Jzz)
        s_eff = max(float(se[0] * v.jzz_kg_m2), float(jk[1]))
        fitted["servo_effectiveness"] = (eff, s_eff)
        if b[0] > 0:
            jzz = float(1.0 / b[0])
            sz_stat = max(float(se[0] / b[0] ** 2), float(jk[2]))
            fitted["jzz_kg_m2"] = (jzz, _stated(jzz, sz_stat, MODEL_ERROR_FLOOR_REL["jzz_kg_m2"]))
            sst["jzz_kg_m2"] = sz_stat
        else:
            fitted["jzz_kg_m2"] = (math.nan, math.nan)
        # the lag's own statistical sigma: the jackknife's, and never below the grid's resolution after the
        # parabola (a quarter step)
        sl_stat = max(float(jk[0]), TAU_STEP_S / 4)
        fitted["servo_lag_s"] = (float(tau_s), float(math.hypot(sl_stat, MODEL_ERROR_FLOOR_S["servo_lag_s"])))
        sst["servo_lag_s"] = sl_stat
        fitted["yaw_torque_bias_nm"] = (float(b[1] * v.jzz_kg_m2), max(float(se[1] * v.jzz_kg_m2), float(jk[3])))
        rows.append(["tilt-servo yaw effectiveness (1 = model, < 0 = reversed)", eff, 1.0, fitted["servo_effectiveness"][1], "-", ""])
        rows.append(["jzz_kg_m2 (servo angle map assumed right)", fitted["jzz_kg_m2"][0], v.jzz_kg_m2, fitted["jzz_kg_m2"][1], "kg m^2", ""])
        rows.append(["tilt-servo lag (first order; 5 ms grid and parabola)", tau_s, v.servo_time_constant_s,
                     fitted["servo_lag_s"][1], "s", ""])
        rows.append(["yaw torque bias (rear motor reaction / trim)", fitted["yaw_torque_bias_nm"][0], 0.0, fitted["yaw_torque_bias_nm"][1], "N m", ""])
    # 3. roll and pitch inertia: dw = tau / J + gyroscopic / J + c, the rear rotor tilted by the servo
    # through the lag just fitted (the commanded tilt would lead the pitch torque by the lag)
    alf_all = first_order_lag(fd.alpha_cmd, fd.t, fitted["servo_lag_s"][0]) if "servo_lag_s" in fitted else fd.alpha_cmd
    ca_all = np.cos(alf_all)
    tx = ia(l1 * kt_use * (o_all[:, 1] - o_all[:, 0]))
    ty = ia(l2 * kt_use * (o_all[:, 0] + o_all[:, 1]) - l * kt_use * o_all[:, 2] * ca_all - kd * o_all[:, 2] * np.sin(alf_all))
    for name, tau, ax, j0, what in (("jxx_kg_m2", tx, 0, v.jxx_kg_m2, "roll"), ("jyy_kg_m2", ty, 1, v.jyy_kg_m2, "pitch")):
        y = fd.dgyro[m, ax] - gyro_t[:, ax] / j0
        x = np.column_stack([tau, np.ones(len(tau))])
        exc[name] = float(np.std(tau) / j0)
        b, se, res, _ = ols(x, y)
        if abs(b[0]) < 1e-12 or np.std(tau) < 1e-6:
            rows.insert(3 + ax, [name, None, j0, None, "kg m^2", f"no excitation on this axis ({what})"])
            continue
        j = 1.0 / b[0]
        jk = jackknife_sigma(1.0 / BlockLS(x, y).fit_all()[0][1:, :1])
        sj_stat = max(float(se[0] / b[0] ** 2), float(jk[0]))
        sj = _stated(j, sj_stat, MODEL_ERROR_FLOOR_REL[name])
        fitted[name] = (float(j), sj)
        sst[name] = sj_stat
        rows.insert(3 + ax, [name, j, j0, sj, "kg m^2", f"torque bias {b[1] * j:+.2e} N m"])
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


#: per written parameter: (excitation key in Fit.excitation, threshold key in [identifiability], unit, what the
#: measure is, the sigma threshold key, the flight that excites it)
EXCITATION = {
    "kt_n_per_rad2_s2": ("air_time_s", "air_time_s", "s", "in-air time", "sigma_max_rel",
                         "a hover of at least 10 s (any plan)"),
    "jxx_kg_m2": ("jxx_kg_m2", "roll_excitation_rad_s2", "rad/s^2", "roll excitation (RMS roll torque / Jxx)",
                  "sigma_max_rel", ("roll: y position steps there and back "
                                   "(`hover-test identify`: +-0.4 m legs, twice)")),
    "jyy_kg_m2": ("jyy_kg_m2", "pitch_excitation_rad_s2", "rad/s^2", "pitch excitation (RMS pitch torque / Jyy)",
                  "sigma_max_rel", ("pitch: x position steps there and back "
                                    "(`hover-test identify`: +-0.4 m legs, twice)")),
    "jzz_kg_m2": ("jzz_kg_m2", "yaw_excitation_rad_s2", "rad/s^2", "yaw excitation (RMS tilt-servo yaw torque / Jzz)",
                  "sigma_max_rel", "yaw: yaw steps there and back (`hover-test identify`: +-30 deg, twice)"),
    "servo_lag_s": ("servo_lag_s", "tilt_rate_rad_s", "rad/s", "RMS commanded tilt rate", "servo_lag_sigma_max_rel",
                    "fast tilt-servo swings: yaw steps (`hover-test identify`: +-30 deg, twice)"),
}


@dataclass
class Verdict:
    """Whether --fit-vehicle writes one parameter: the excitation measure against its limit, the stated
    sigma against its fraction, and (withheld) the reason and the flight that would identify it."""

    name: str
    written: bool
    excitation: float | None
    excitation_min: float
    unit: str
    sigma_rel: float | None
    sigma_max_rel: float
    reason: str = ""
    hint: str = ""


def identifiability(fit: Fit, limits: dict[str, float]) -> list[Verdict]:
    """The identifiability test of each parameter --fit-vehicle can write (EXCITATION), in that order.
    ``limits``: the [identifiability] table of the thresholds."""
    out = []
    for name, (ek, lk, unit, what, sk, hint) in EXCITATION.items():
        e = fit.excitation.get(ek)
        emin, smax = float(limits[lk]), float(limits[sk])
        val = fit.fitted.get(name)
        srel = (val[1] / abs(val[0]) if val is not None and math.isfinite(val[0]) and val[0] != 0
                and math.isfinite(val[1]) else None)
        why = []
        if val is None or not math.isfinite(val[0]):
            why.append(fit.reason or "not fitted (see the identification table)")
        if e is None or not e >= emin:
            why.append(f"{what} {e if e is not None else 0:.3g} {unit} < {emin:g} {unit} needed")
        if srel is not None and not srel <= smax:
            why.append(f"1-sigma {100 * srel:.1f} % of the value > {100 * smax:g} %")
        if val is not None and math.isfinite(val[0]) and val[0] <= 0:
            why.append("not positive")
        out.append(Verdict(name, not why, e, emin, unit, srel, smax, "; ".join(why), "" if not why else hint))
    return out


def fitted_vehicle(v: TricopterParams, fitted: dict[str, tuple[float, float]], mass_kg: float | None,
                   write: set[str] | None = None) -> TricopterParams:
    """The vehicle with the fitted values of ``write`` (default: every fitted one) and the given mass."""
    def ok(k: str) -> bool:
        return k in fitted and (write is None or k in write) and math.isfinite(fitted[k][0]) and fitted[k][0] > 0

    changes: dict[str, Any] = {}
    if ok("kt_n_per_rad2_s2"):
        changes["kt_n_per_rad2_s2"] = fitted["kt_n_per_rad2_s2"][0]
    if mass_kg is not None:
        changes["mass_kg"] = mass_kg
    for k in ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2"):
        if ok(k):
            changes[k] = fitted[k][0]
    if ok("servo_lag_s"):
        changes["servo_time_constant_s"] = max(fitted["servo_lag_s"][0], 1e-3)
    return replace(v, **changes)
