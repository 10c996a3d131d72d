"""Against the model (tricopter flights): hover trim, residuals of the model's specific force and angular
acceleration, least-squares identification with uncertainty, tail-servo sanity, step responses.

The model is ``tricopter_gcs.model`` (vehicle file, ``dynamics.wrench``, ``allocation.hover_trim``); the
meaning of the logged actuator set-points comes from the log's own parameters through
``tricopter_gcs.px4.output_map`` (PWM_MAIN_FUNCn, THR_MDL_FAC, CA_SV_TL0_*). Pure (no I/O).

Identifiability (stated in the report): an accelerometer sees force / mass, so a flight log gives the
ratio kt / m, not kt and m apart. The report gives kt at the vehicle file's mass (or at ``mass_kg`` when
the user weighed the vehicle) and the mass that the vehicle file's kt implies. The yaw axis sees the tilt
servo's torque divided by Jzz: Jzz is fitted assuming the servo's angle map (CA_SV_TL0_MINA/MAXA) is right.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit

from tricopter_gcs.analysis.base import (
    armed_at, figure, finite, has, mode_at, resample, rms, section, series, table,
)
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.output_map import OutputMap, output_map_from_params

__all__ = ["tricopter_applies", "prepare", "FlightData", "hover_section", "residual_section", "identification",
           "steps_section", "fitted_vehicle", "REFERENCE_VEHICLE_SW"]

#: the reference vehicle logs the ESC command (after THR_MDL_FAC) in actuator_motors, PX4 the thrust set-point
REFERENCE_VEHICLE_SW = "tricopter-gcs reference vehicle"
#: rows count as flown once the estimated height is this far above where the vehicle armed
LIFTOFF_HEIGHT_M = 0.05


def tricopter_applies(d: ULogData) -> tuple[bool, str]:
    p = d.initial_parameters
    is_tri = (int(p.get("MAV_TYPE", 0)) == 15 or int(p.get("SYS_AUTOSTART", 0)) in (14001, 14002)
              or (int(p.get("CA_AIRFRAME", -1)) == 8 and int(p.get("CA_ROTOR_COUNT", 0)) == 3
                  and int(p.get("CA_SV_TL_COUNT", 0)) >= 1))
    if not is_tri:
        what = []
        if "MAV_TYPE" in p:
            what.append(f"MAV_TYPE {int(p['MAV_TYPE'])}")
        if "SYS_AUTOSTART" in p:
            what.append(f"airframe {int(p['SYS_AUTOSTART'])}")
        if "CA_ROTOR_COUNT" in p:
            what.append(f"CA_ROTOR_COUNT {int(p['CA_ROTOR_COUNT'])}")
        if "CA_SV_TL_COUNT" in p:
            what.append(f"CA_SV_TL_COUNT {int(p['CA_SV_TL_COUNT'])}")
        return False, ("not a single-tilt tricopter (" + (", ".join(what) or "no MAV_TYPE/SYS_AUTOSTART/CA_* parameters")
                       + "; needs MAV_TYPE 15, airframe 14001/14002 or CA_AIRFRAME 8 with 3 rotors and a tilt servo)")
    need = [t for t in ("actuator_motors", "actuator_servos") if not has(d, t, "control[0]")]
    if not has(d, "sensor_combined", "accelerometer_m_s2[0]"):
        need.append("sensor_combined")
    if not has(d, "vehicle_angular_velocity", "xyz[0]") and not has(d, "sensor_combined", "gyro_rad[0]"):
        need.append("vehicle_angular_velocity")
    if need:
        return False, (f"a tricopter, but {', '.join(need)} not in the log (PX4 >= v1.13 logs actuator_motors and "
                       "actuator_servos with the default SDLOG_PROFILE)")
    return True, ""


@dataclass
class FlightData:
    """Everything on one time base (actuator_motors' timestamps); the commands of row k are those of the
    interval (t[k-1], t[k]]: the mean of its two samples."""

    t: np.ndarray
    w_cmd: np.ndarray  # (n, 3) commanded rotor speeds, rad/s
    w: np.ndarray  # (n, 3) after the motor lag
    s: np.ndarray  # servo command [-1, 1]
    alpha_cmd: np.ndarray
    thrust_frac: np.ndarray  # (n, 3) thrust / max thrust
    acc: np.ndarray  # (n, 3) measured specific force FRD (m/s^2), averaged over each interval
    gyro: np.ndarray  # (n, 3) rad/s
    dgyro: np.ndarray  # (n, 3) rad/s^2 (central difference)
    air: np.ndarray  # bool: armed and flying
    hover: np.ndarray  # bool: in the air and steady
    omap: OutputMap
    esc_commands: bool
    vehicle: TricopterParams


def _lag(x: np.ndarray, t: np.ndarray, tau: float) -> np.ndarray:
    """First-order lag with time constant tau (exact discretisation on the sample times)."""
    if tau <= 0:
        return np.array(x, dtype=float)
    dt = np.diff(t, prepend=t[0])
    a = 1.0 - np.exp(-np.maximum(dt, 0.0) / tau)
    return _lag_kernel(np.ascontiguousarray(x, dtype=np.float64), a)


@njit(cache=True)
def _lag_kernel(x, a):
    y = x.copy()
    for k in range(1, len(y)):
        y[k] = y[k - 1] + a[k] * (x[k] - y[k - 1])
    return y


@njit(cache=True)
def _wrench_rows(w, al, p):
    out = np.empty((w.shape[0], 6))
    for k in range(w.shape[0]):
        out[k] = wrench(w[k, 0], w[k, 1], w[k, 2], al[k], p)
    return out


def _window_mean(t_src: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Mean of y over (t[k-1], t[k]] for every k (the accelerometer averaged over each control interval)."""
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    t_src, y = t_src[ok], y[ok]
    c = np.concatenate([[0.0], np.cumsum(y)])
    idx = np.searchsorted(t_src, t, side="right")
    lo = np.concatenate([[idx[0]], idx[:-1]])
    n = idx - lo
    out = np.full(len(t), np.nan)
    m = n > 0
    out[m] = (c[idx[m]] - c[lo[m]]) / n[m]
    return out


def prepare(d: ULogData, v: TricopterParams) -> FlightData:
    omap = output_map_from_params(d.initial_parameters)
    am = d.topics["actuator_motors"]
    t = np.asarray(am["t_s"], dtype=float)
    u = np.column_stack([np.asarray(am[f"control[{i}]"], dtype=float) for i in range(3)])
    esc = REFERENCE_VEHICLE_SW in str(d.info.get("ver_sw", ""))
    # The logged commands are samples of a faster control loop (the reference vehicle and PX4 SITL: 250 Hz,
    # logged at 50 Hz by default). Over an interval (t[k-1], t[k]] the actuators ran on the commands between
    # its two samples, so the interval's input is their mean (_iavg), held over it; holding the end sample
    # instead leads the input by half an interval, which the servo-lag fit took up as lag (0.035 s for the
    # file's 0.020 s at 50 Hz) and, a lag attenuating where a delay does not, read the yaw gain high (by 3 % on
    # average over six flights, up to 6 %)
    u0 = _iavg(np.nan_to_num(u, nan=0.0))
    if esc:  # ESC command m: relative thrust f m^2 + (1 - f) m
        frac = omap.esc_to_thrust(u0)
    else:
        frac = np.clip(u0, 0.0, 1.0)
    w_cmd = np.where(frac > 0, np.maximum(v.omega_max_rad_s * np.sqrt(frac), v.omega_min_rad_s), 0.0)
    w = np.column_stack([_lag(w_cmd[:, i], t, v.motor_time_constant_s) for i in range(3)])
    sv = d.topics["actuator_servos"]
    s = resample(sv["t_s"], np.asarray(sv["control[0]"], dtype=float), t)
    s = _iavg(np.nan_to_num(s, nan=0.0))  # the interval's mean, as the motors' above
    alpha_cmd = omap.tilt_rad(s)
    sc = d.topics["sensor_combined"]
    acc = np.column_stack([_window_mean(sc["t_s"], sc[f"accelerometer_m_s2[{i}]"], t) for i in range(3)])
    if has(d, "vehicle_angular_velocity", "xyz[0]"):
        av = d.topics["vehicle_angular_velocity"]
        gyro = np.column_stack([resample(av["t_s"], av[f"xyz[{i}]"], t) for i in range(3)])
    else:
        gyro = np.column_stack([_window_mean(sc["t_s"], sc[f"gyro_rad[{i}]"], t) for i in range(3)])
    # mean angular acceleration over each actuator interval (t[k-1], t[k]]: the gyro difference over it; the
    # model side is averaged over the same interval (_iavg), so sparse actuator logging stays consistent
    dt = np.diff(t, prepend=np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        dgyro = np.vstack([np.full((1, 3), np.nan), np.diff(gyro, axis=0)]) / np.where(dt > 0, dt, np.nan)[:, None]
    armed = armed_at(d, t)
    landed = np.zeros(len(t), dtype=bool)
    if has(d, "vehicle_land_detected", "landed"):
        ld = d.topics["vehicle_land_detected"]
        idx = np.searchsorted(ld["t_s"], t, side="right") - 1
        lv = np.asarray(ld["landed"]).astype(bool) | np.asarray(ld.get("maybe_landed", ld["landed"])).astype(bool)
        landed = np.where(idx >= 0, lv[np.clip(idx, 0, None)], True)
    # off the ground: PX4's land detector clears "landed" during the spool-up, while the feet still carry the
    # weight and the torques (a PX4 v1.16 SITL flight: 1 s on the ground with a predicted yaw acceleration
    # of -20 rad/s^2 and none measured), so the estimated height above the arming point must show a lift-off
    off_ground = _above_arming_height(d, t, armed, landed, LIFTOFF_HEIGHT_M)
    # drop the first/last 0.5 s of each airborne stretch (take-off and touchdown transients); then the rows
    # without a measurement. Not the other way round: at full-rate logging single actuator intervals hold no
    # IMU sample, and eroding around each of those gaps kept 8 of 9,000 rows of a PX4 flight
    air = _erode(armed & ~landed & off_ground & np.all(frac > 0.05, axis=1), t, 0.5)
    air &= np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyro), axis=1)
    steady = air & (np.linalg.norm(np.nan_to_num(gyro), axis=1) < 0.15)
    if has(d, "vehicle_local_position", "vx", "vy", "vz"):
        lp = d.topics["vehicle_local_position"]
        vel = np.column_stack([resample(lp["t_s"], lp[k], t) for k in ("vx", "vy", "vz")])
        steady &= np.nan_to_num(np.linalg.norm(vel, axis=1), nan=9.0) < 0.15
    return FlightData(t, w_cmd, w, s, alpha_cmd, frac, acc, gyro, dgyro, air, steady, omap, esc, v)


def _above_arming_height(d: ULogData, t: np.ndarray, armed: np.ndarray, landed: np.ndarray,
                         height_m: float) -> np.ndarray:
    """True where the estimated height (vehicle_local_position z) is more than ``height_m`` above its value
    at the start of the armed stretch; everywhere True when the log has no usable local position, and over
    a stretch that the land detector says began in the air (a log that starts in flight)."""
    out = np.ones(len(t), dtype=bool)
    if not has(d, "vehicle_local_position", "z") or not len(t):
        return out
    lp = d.topics["vehicle_local_position"]
    z = resample(lp["t_s"], lp["z"], t)
    a = armed.astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate([[0], a])) == 1)
    ends = np.flatnonzero(np.diff(np.concatenate([a, [0]])) == -1) + 1
    detector = has(d, "vehicle_land_detected", "landed")
    for i0, i1 in zip(starts, ends):
        z0 = z[i0]
        if math.isfinite(z0) and (landed[i0] or not detector):
            out[i0:i1] = np.nan_to_num(z0 - z[i0:i1], nan=-1.0) > height_m
    return out


def _erode(mask: np.ndarray, t: np.ndarray, margin_s: float) -> np.ndarray:
    out = mask.copy()
    edges = np.flatnonzero(np.diff(mask.astype(int)) != 0)
    for e in edges:
        te = t[e]
        out &= ~((t >= te - margin_s) & (t <= te + margin_s))
    if len(t):
        out &= ~(t <= t[0] + margin_s) | ~mask  # a stretch starting at the log start keeps its start
    return out


def _iavg(x: np.ndarray) -> np.ndarray:
    """Mean of the two ends of each interval (t[k-1], t[k]] (trapezoid), first sample kept."""
    x = np.asarray(x, dtype=float)
    out = x.copy()
    out[1:] = 0.5 * (x[1:] + x[:-1])
    return out


def actuator_rate_hz(fd: FlightData) -> float:
    dt = np.diff(fd.t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else math.nan


def predict(fd: FlightData, v: TricopterParams, alpha: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model specific force (n, 3) and angular acceleration (n, 3) from the logged actuators, averaged over
    each actuator interval like the measurements."""
    p = v.to_array()
    al = fd.alpha_cmd if alpha is None else alpha
    wr = _wrench_rows(np.ascontiguousarray(fd.w, dtype=np.float64), np.ascontiguousarray(al, dtype=np.float64), p)
    sf = wr[:, :3] / v.mass_kg
    jd = np.array([v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2])
    om = np.nan_to_num(fd.gyro)
    gyro_t = -np.cross(om, om * jd)
    dom = (wr[:, 3:] + gyro_t) / jd
    return _iavg(sf), _iavg(dom)


def hover_section(fd: FlightData, d: ULogData, v: TricopterParams) -> dict:
    s = section("hover", "Hover trim: measured against the model's hover solution")
    ht = hover_trim(v)
    if fd.hover.sum() < 25:
        s["available"] = False
        s["reason"] = (f"only {int(fd.hover.sum())} steady in-air samples (|rates| < 0.15 rad/s, |v| < 0.15 m/s): "
                       "the log has no hover of at least 0.5 s")
        return s
    h = fd.hover
    tmax = v.kt_n_per_rad2_s2 * v.omega_max_rad_s ** 2
    model_frac = [f / tmax for f in ht.rotor_thrust_n]
    meas_frac = [float(np.median(fd.thrust_frac[h, i])) for i in range(3)]
    alpha_meas = float(np.median(fd.alpha_cmd[h]))
    s_meas = float(np.median(fd.s[h]))
    s_model = fd.omap.servo_command(ht.alpha_rad)
    thrust_meas = sum(meas_frac) * tmax
    rows = [[f"motor {i + 1} thrust / max", meas_frac[i], model_frac[i], meas_frac[i] - model_frac[i]] for i in range(3)]
    rows.append(["tilt alpha [rad]", alpha_meas, ht.alpha_rad, alpha_meas - ht.alpha_rad])
    rows.append(["servo command [-1, 1]", s_meas, s_model, s_meas - s_model])
    rows.append(["total thrust [N] (from the outputs, vehicle file's kt)", thrust_meas, sum(ht.rotor_thrust_n),
                 thrust_meas - sum(ht.rotor_thrust_n)])
    n = s["numbers"]
    n.update({"samples": int(h.sum()), "alpha_meas_rad": finite(alpha_meas), "alpha_model_rad": finite(ht.alpha_rad),
              "alpha_error_rad": finite(alpha_meas - ht.alpha_rad),
              "thrust_error_rel": finite(thrust_meas / sum(ht.rotor_thrust_n) - 1.0),
              "motor_error_max": finite(max(abs(a - b) for a, b in zip(meas_frac, model_frac)))})
    # PX4's normalised hover thrust (collective thrust / CA thrust scale) against the model's
    try:
        from tricopter_gcs.px4.airframe import px4_hover_trim

        trim = px4_hover_trim(v)
        n["thrust_hover_model"] = finite(trim.thrust_hover)
    except Exception as exc:  # noqa: BLE001 - a vehicle file whose hover is beyond its actuators
        trim = None
        s["notes"].append(f"model hover thrust in PX4 units not available: {exc}")
    if has(d, "vehicle_thrust_setpoint", "xyz[2]"):
        ts = d.topics["vehicle_thrust_setpoint"]
        th = -resample(ts["t_s"], ts["xyz[2]"], fd.t)
        n["thrust_setpoint_hover"] = finite(float(np.nanmedian(th[h])))
        rows.append(["PX4 collective thrust set-point (hover)", n["thrust_setpoint_hover"], n.get("thrust_hover_model"), None])
    if has(d, "hover_thrust_estimate", "hover_thrust"):
        he = d.topics["hover_thrust_estimate"]
        val = np.asarray(he["hover_thrust"], dtype=float)
        if "valid" in he and np.any(np.asarray(he["valid"]).astype(bool)):
            val = val[np.asarray(he["valid"]).astype(bool)]
        n["hover_thrust_estimate"] = finite(float(val[-1]))
        rows.append(["PX4 hover_thrust_estimate (last valid)", n["hover_thrust_estimate"], n.get("thrust_hover_model"), None])
    else:
        s["notes"].append("no hover_thrust_estimate topic (PX4's hover-thrust estimator runs in altitude modes, PX4 >= v1.12)")
    if "MPC_THR_HOVER" in d.initial_parameters:
        rows.append(["MPC_THR_HOVER (parameter)", float(d.initial_parameters["MPC_THR_HOVER"]), n.get("thrust_hover_model"), None])
    for r in rows:
        if r[3] is None and r[1] is not None and r[2] is not None:
            r[3] = r[1] - r[2]
    s["tables"].append(table(f"Hover trim over {int(h.sum())} steady samples (medians)", ["quantity", "measured", "model", "difference"], rows))
    return s


def residual_section(fd: FlightData, v: TricopterParams) -> tuple[dict, dict]:
    s = section("residuals", "Residuals: measured minus model (specific force, angular acceleration)")
    m = fd.air
    if m.sum() < 50:
        s["available"] = False
        s["reason"] = f"only {int(m.sum())} in-air samples (armed, not landed, all motors above 5 % thrust)"
        return s, {}
    sf, dom = predict(fd, v)
    r_sf = fd.acc - sf
    r_dom = fd.dgyro - dom
    rows = []
    numbers = s["numbers"]
    for name, r, meas, unit in (("specific force", r_sf, fd.acc, "m/s^2"), ("angular acceleration", r_dom, fd.dgyro, "rad/s^2")):
        for i, ax in enumerate("xyz"):
            e = r[m, i]
            rows.append([name, ax, rms(e), float(np.nanmean(e)), rms(meas[m, i]), unit])
            key = "sf" if name == "specific force" else "dw"
            numbers[f"{key}_{ax}_rms"] = finite(rms(e))
            numbers[f"{key}_{ax}_mean"] = finite(float(np.nanmean(e)))
    numbers["samples"] = int(m.sum())
    rate = actuator_rate_hz(fd)
    numbers["actuator_rate_hz"] = finite(rate)
    if rate < 40:
        s["notes"].append(f"actuator_motors logged at {rate:.0f} Hz: angular-acceleration residuals are averages over "
                          f"{1000 / rate:.0f} ms and not checked (needs >= 40 Hz)")
    s["tables"].append(table(f"Residual statistics over {int(m.sum())} in-air samples",
                             ["quantity", "axis", "RMS residual", "mean residual", "RMS measured", "unit"], rows))
    tt = fd.t - fd.t[0]
    ma = np.where(m, 1.0, np.nan)
    s["figures"].append(figure("residuals_sf", "Specific force: accelerometer against the model", "t [s] (from the first actuator sample)", [
        {"ylabel": f"f_{ax} [m/s^2]", "series": [series("accelerometer", tt, fd.acc[:, i] * ma), series("model", tt, sf[:, i] * ma, style="--")]}
        for i, ax in enumerate("xyz")]))
    s["figures"].append(figure("residuals_dw", "Angular acceleration: differentiated gyro against the model", "t [s] (from the first actuator sample)", [
        {"ylabel": f"dw_{ax}/dt [rad/s^2]", "series": [series("d gyro / dt", tt, fd.dgyro[:, i] * ma), series("model", tt, dom[:, i] * ma, style="--")]}
        for i, ax in enumerate("xyz")]))
    return s, {"sf": sf, "dom": dom}


def _ols(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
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
class Identification:
    section: dict
    fitted: dict[str, tuple[float, float]]  # name -> (value, 1-sigma)


def identification(fd: FlightData, v: TricopterParams, mass_kg: float | None = None) -> Identification:
    s = section("ident", "Identification: least-squares fit of the parameters that matter for control")
    m = fd.air & np.all(np.isfinite(fd.dgyro), axis=1) & np.all(np.isfinite(fd.acc), axis=1)
    rate = actuator_rate_hz(fd)
    s["numbers"]["actuator_rate_hz"] = finite(rate)
    if rate < 40:
        s["notes"].append(f"actuator_motors logged at {rate:.0f} Hz: the angular accelerations (inertias, servo "
                          "effectiveness and lag) need >= 50 Hz; log actuator_motors/actuator_servos faster (PX4 logger "
                          "profile, SDLOG_PROFILE bit 4 'high rate', or a topic interval) for them")
    if m.sum() < max(100, int(2 * rate)) and not (rate < 40 and m.sum() >= 20):
        s["available"] = False
        s["reason"] = f"only {int(m.sum())} in-air samples; at least 100 (2 s at 50 Hz) are needed"
        return Identification(s, {})
    p = v.to_array()
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l1, l2, l = v.l1_m, v.l2_m, v.arm_length_m
    o_all = fd.w ** 2
    o = o_all[m]
    al = fd.alpha_cmd[m]
    ia = lambda x_all: _iavg(x_all)[m]  # noqa: E731 - a regressor averaged over each interval, in-air rows
    fitted: dict[str, tuple[float, float]] = {}
    rows = []
    # 1. thrust: accelerometer z = theta * model specific force z (theta = (kt/m) / (kt0/m0))
    fz_model = ia(-(kt * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(fd.alpha_cmd))) / v.mass_kg)
    b, se, res, neff = _ols(fz_model[:, None], fd.acc[m, 2])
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
    om_all = np.nan_to_num(fd.gyro)
    jd = np.array([v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2])
    gyro_t = np.column_stack([ia(c) for c in (-np.cross(om_all, om_all * jd)).T])
    # 2. roll and pitch inertia: dw = tau / J + gyroscopic / J + c
    ca_all = np.cos(fd.alpha_cmd)
    tx = ia(l1 * kt_use * (o_all[:, 1] - o_all[:, 0]))
    ty = ia(l2 * kt_use * (o_all[:, 0] + o_all[:, 1]) - l * kt_use * o_all[:, 2] * ca_all - kd * o_all[:, 2] * np.sin(fd.alpha_cmd))
    for name, tau, ax, j0 in (("jxx_kg_m2", tx, 0, v.jxx_kg_m2), ("jyy_kg_m2", ty, 1, v.jyy_kg_m2)):
        y = fd.dgyro[m, ax] - gyro_t[:, ax] / j0
        x = np.column_stack([tau, np.ones(len(tau))])
        b, se, res, _ = _ols(x, y)
        if abs(b[0]) < 1e-12 or np.std(tau) < 1e-6:
            rows.append([name, None, j0, None, "kg m^2", "no excitation on this axis"])
            continue
        j, sj = 1.0 / b[0], se[0] / b[0] ** 2
        fitted[name] = (float(j), float(sj))
        rows.append([name, j, j0, sj, "kg m^2", f"torque bias {b[1] * j:+.2e} N m"])
    # 3. yaw: servo effectiveness (sign) and lag, reaction-torque bias, Jzz
    best = None
    for tau_s in np.arange(0.0, 0.155, 0.005):
        alf = _lag(fd.alpha_cmd, fd.t, tau_s)
        servo_term = ia(l * kt_use * o_all[:, 2] * np.sin(alf))
        drag_term = ia(-kd * (o_all[:, 0] + o_all[:, 1] + o_all[:, 2] * np.cos(alf)))
        y = fd.dgyro[m, 2] - gyro_t[:, 2] / v.jzz_kg_m2
        x = np.column_stack([servo_term, np.ones(len(y))])
        b, se, res, _ = _ols(x, y - drag_term / v.jzz_kg_m2)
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
    if rate < 40:
        # angular fits from actuator samples this sparse are biased: averages over 100 ms of a loop that moves in
        # 4 ms (PX4 v1.16.0 SITL's default 10 Hz logging, nominal vehicle: Jxx +11 %, Jyy +18 %, about 2.5 sigma;
        # at 250 Hz the same flight's fits are within 4 %): shown, never used
        angular = ("jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_effectiveness", "servo_lag_s", "yaw_torque_bias_nm")
        dropped = [k for k in angular if k in fitted]
        for k in dropped:
            del fitted[k]
        for r in rows:
            if isinstance(r[0], str) and (r[0].split(" ")[0] in angular or r[0].startswith(("tilt-servo", "yaw torque"))):
                r[5] = (r[5] + "; " if r[5] else "") + f"not used: actuators logged at {rate:.0f} Hz (< 40 Hz)"
        if dropped:
            s["notes"].append(f"not identified (actuators at {rate:.0f} Hz): {', '.join(dropped)}; --fit-vehicle keeps "
                              "the vehicle file's values for them")
    for k, (val, sd) in fitted.items():
        s["numbers"][k] = finite(val)
        s["numbers"][k + "_sigma"] = finite(sd)
    s["numbers"]["samples"] = int(m.sum())
    s["tables"].append(table(f"Fitted values (1-sigma, corrected for correlated residuals) over {int(m.sum())} in-air samples",
                             ["parameter", "fitted", "vehicle file", "1-sigma", "unit", "note"], rows))
    s["notes"].append("An accelerometer sees force / mass: the log gives kt/m. kt is stated at the vehicle file's mass "
                      "(or the mass given with --mass-kg); the mass at the file's kt is the other reading of the same number.")
    return Identification(s, fitted)


def servo_sanity(ident: Identification, hover: dict, v: TricopterParams, max_alpha_err_rad: float) -> dict:
    s = section("servo", "Tail-servo sanity")
    eff = ident.fitted.get("servo_effectiveness")
    verdict = []
    if eff is None:
        s["available"] = False
        s["reason"] = "no yaw excitation or no identification (see Identification)"
        return s
    e, se = eff
    if e < 0 and abs(e) > 3 * se:
        verdict.append(f"REVERSED: yaw acceleration follows the servo command with the opposite sign (effectiveness {e:+.2f} +- {se:.2f})")
    elif abs(e) < 3 * se:
        verdict.append(f"the servo shows no clear yaw effect (effectiveness {e:+.2f} +- {se:.2f})")
    else:
        verdict.append(f"servo direction correct (effectiveness {e:+.2f} +- {se:.2f})")
    da = hover.get("numbers", {}).get("alpha_error_rad")
    if da is not None:
        if abs(da) > max_alpha_err_rad:
            verdict.append(f"MIS-TRIMMED: hover tilt differs from the model's by {math.degrees(da):+.1f} deg "
                           f"({da:+.3f} rad; limit {max_alpha_err_rad:.3f} rad)")
        else:
            verdict.append(f"trim within {max_alpha_err_rad:.3f} rad of the model's hover tilt ({da:+.3f} rad)")
    s["numbers"]["reversed"] = bool(e < 0 and abs(e) > 3 * se)
    s["numbers"]["mis_trimmed"] = bool(da is not None and abs(da) > max_alpha_err_rad)
    s["notes"].extend(verdict)
    return s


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


# --------------------------------------------------------------------------------------------- steps
def _detect_steps(t: np.ndarray, sp: np.ndarray, min_step: float, hold_s: float) -> list[tuple[int, float]]:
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


def steps_section(d: ULogData, v: TricopterParams) -> dict:
    from tricopter_gcs.sim.gain_check import _metrics

    s = section("steps", "Step responses (set-point steps the flight made) against the model")
    hold = 4.0
    found = []
    if has(d, "vehicle_local_position_setpoint", "x", "y", "z") and has(d, "vehicle_local_position", "x", "y", "z"):
        sp = d.topics["vehicle_local_position_setpoint"]
        lp = d.topics["vehicle_local_position"]
        for ax, col in (("x", "x_m"), ("y", "y_m"), ("z", "z_m")):
            spa = np.asarray(sp[ax], dtype=float)
            for k, step in _detect_steps(sp["t_s"], spa, 0.1, hold):
                t0 = sp["t_s"][k]
                mm = (lp["t_s"] >= t0) & (lp["t_s"] <= t0 + hold)
                y = np.asarray(lp[ax], dtype=float)[mm]
                y0 = float(resample(lp["t_s"], lp[ax], np.array([t0]))[0])
                found.append((f"{ax} {step:+.2f} m", col, t0, lp["t_s"][mm] - t0, y, y0, spa[k - 1] - y0, step, (ax, step)))
    if has(d, "vehicle_attitude_setpoint", "yaw_body") and has(d, "vehicle_attitude", "q[0]"):
        from tricopter_gcs.analysis.base import euler_from_q, quat_array

        spt = d.topics["vehicle_attitude_setpoint"]
        ys = np.unwrap(np.asarray(spt["yaw_body"], dtype=float))
        ta = d.topics["vehicle_attitude"]["t_s"]
        yaw = np.unwrap(euler_from_q(quat_array(d, "vehicle_attitude"))[:, 2])
        for k, step in _detect_steps(spt["t_s"], ys, 0.2, hold):
            t0 = spt["t_s"][k]
            mm = (ta >= t0) & (ta <= t0 + hold)
            y0 = float(resample(ta, yaw, np.array([t0]))[0])
            found.append((f"yaw {step:+.2f} rad", "yaw_rad", t0, ta[mm] - t0, yaw[mm], y0, ys[k - 1] - y0, step, ("yaw", step)))
    if not found:
        s["available"] = False
        s["reason"] = ("no set-point step of at least 0.1 m (position) or 0.2 rad (yaw) held for 4 s: "
                       "the excitation is too small to measure a step response (fly offboard/position steps)")
        return s
    sim = _step_model(d, v)
    rows = []
    panels = []
    for name, col, t0, tt, y, y0, offset, step, (ax, st) in found[:12]:
        meas = _metrics("flight", name, tt, y, y0, step, False)
        mod = sim(ax, st, hold) if sim is not None else None
        rows.append([name, t0 - d.start_s, meas.rise_s, meas.overshoot_pct, meas.settling_s,
                     mod.rise_s if mod else None, mod.overshoot_pct if mod else None, mod.settling_s if mod else None])
        panels.append({"ylabel": f"{name} (normalised)", "series": [series("flight", tt, (y - y0) / step)]
                       + ([series("model", mod_t, mod_y, style="--") for mod_t, mod_y in [_model_curve(sim, ax, st, hold)]] if sim else [])})
    s["tables"].append(table("Step responses (rise 10-90 %, overshoot % of the step, 5 % settling)",
                             ["step", "at [s]", "rise [s]", "overshoot [%]", "settling [s]", "model rise [s]", "model overshoot [%]", "model settling [s]"], rows))
    s["numbers"]["steps"] = len(found)
    s["figures"].append(figure("steps", "Step responses, normalised (0 = start, 1 = set-point)", "t from the step [s]", panels[:6]))
    if sim is None:
        s["notes"].append("model prediction not available for this controller (needs the reference vehicle's gain set or PX4's MC_*/MPC_* parameters)")
    else:
        s["notes"].append(sim.label)
    return s


def _model_curve(sim, ax, step, hold):
    return sim.curve(ax, step, hold)


class _StepModel:
    def __init__(self, label: str, run):
        self.label = label
        self._run = run
        self._cache: dict = {}

    def curve(self, ax: str, step: float, hold: float) -> tuple[np.ndarray, np.ndarray]:
        key = (ax, round(step, 4))
        if key not in self._cache:
            self._cache[key] = self._run(ax, step, hold)
        return self._cache[key]

    def __call__(self, ax: str, step: float, hold: float):
        from tricopter_gcs.sim.gain_check import _metrics

        t, y = self.curve(ax, step, hold)
        return _metrics("model", ax, t, y * step, 0.0, step, not np.all(np.isfinite(y)))


_STEP_SETPOINT = {"x": 0, "y": 1, "z": 2, "yaw": 3}  # index in the (x, y, z, yaw) set-point
_STEP_STATE = {"x": 0, "y": 1, "z": 2, "yaw": 8}  # index in the 12-state vector
_STEP_COLUMN = {"x": "x_m", "y": "y_m", "z": "z_m", "yaw": "yaw_rad"}  # column of the simulation logs


def _step_start(ht, ax: str, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial state (at rest in hover, with the hover roll) and the stepped set-point of a model step."""
    from tricopter_gcs.sim.gain_check import HOVER_Z_M

    x0 = np.zeros(12)
    x0[2] = HOVER_Z_M
    x0[6] = ht.roll_rad
    sp = np.array([0.0, 0.0, HOVER_Z_M, 0.0])
    sp[_STEP_SETPOINT[ax]] += step
    return x0, sp


def _step_model(d: ULogData, v: TricopterParams) -> _StepModel | None:
    """The model's closed loop for the same gains: the paper cascade with the log's gain set (reference
    vehicle) or PX4's structure with the log's MC_*/MPC_* parameters (px4.flight_sim)."""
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

        return _StepModel(f"model: the paper's cascade with gain set '{gain_set}' (the reference vehicle's controller), "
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

    return _StepModel("model: PX4's controller structure (px4.flight_sim) with the log's MC_*/MPC_* parameters, "
                      "ideal sensors, from rest at hover", run_px4)
