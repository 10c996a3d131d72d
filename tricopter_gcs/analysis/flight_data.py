"""A tricopter flight log on the model's terms: whether the model comparison applies to a log
(:func:`tricopter_applies`), and the logged actuators, accelerometer and gyro on one time base
(:func:`prepare` -> :class:`FlightData`), with the masks of the rows flown and hovered.

The meaning of the logged actuator set-points comes from the log's own parameters through
``tricopter_gcs.px4.output_map`` (PWM_MAIN_FUNCn, THR_MDL_FAC, CA_SV_TL0_*). Also the interval primitives the
prediction and the identification share (:func:`interval_mean`, :func:`first_order_lag`). Pure (no I/O).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tricopter_gcs.analysis.base import armed_at, has, resample
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.output_map import OutputMap, output_map_from_params

__all__ = ["REFERENCE_VEHICLE_SW", "LIFTOFF_HEIGHT_M", "ANGULAR_MIN_RATE_HZ", "tricopter_applies", "FlightData",
           "prepare", "actuator_rate_hz", "interval_mean", "window_mean", "first_order_lag"]

#: the reference vehicle logs the ESC command (after THR_MDL_FAC) in actuator_motors, PX4 the thrust set-point
REFERENCE_VEHICLE_SW = "tricopter-gcs reference vehicle"
#: rows count as flown once the estimated height is this far above where the vehicle armed
LIFTOFF_HEIGHT_M = 0.05
#: actuators logged slower than this give angular accelerations averaged over too long an interval to check
#: or fit (the residual checks and the angular fits leave them out)
ANGULAR_MIN_RATE_HZ = 40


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


def first_order_lag(x: np.ndarray, t: np.ndarray, tau: float) -> np.ndarray:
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


def window_mean(t_src: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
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


def interval_mean(x: np.ndarray) -> np.ndarray:
    """Mean of the two ends of each interval (t[k-1], t[k]] (trapezoid), first sample kept."""
    x = np.asarray(x, dtype=float)
    out = x.copy()
    out[1:] = 0.5 * (x[1:] + x[:-1])
    return out


def prepare(d: ULogData, v: TricopterParams) -> FlightData:
    omap = output_map_from_params(d.initial_parameters)
    am = d.topics["actuator_motors"]
    t = np.asarray(am["t_s"], dtype=float)
    u = np.column_stack([np.asarray(am[f"control[{i}]"], dtype=float) for i in range(3)])
    esc = REFERENCE_VEHICLE_SW in str(d.info.get("ver_sw", ""))
    # The logged commands are samples of a faster control loop: over an interval (t[k-1], t[k]] the actuators
    # ran on the commands between its two samples, so the interval's input is their mean, held over it.
    # Holding the end sample instead would lead the input by half an interval, which the servo-lag fit would
    # take up as lag and, a lag attenuating where a delay does not, read as a higher yaw gain.
    u0 = interval_mean(np.nan_to_num(u, nan=0.0))
    if esc:  # ESC command m: relative thrust f m^2 + (1 - f) m
        frac = omap.esc_to_thrust(u0)
    else:
        frac = np.clip(u0, 0.0, 1.0)
    w_cmd = np.where(frac > 0, np.maximum(v.omega_max_rad_s * np.sqrt(frac), v.omega_min_rad_s), 0.0)
    w = np.column_stack([first_order_lag(w_cmd[:, i], t, v.motor_time_constant_s) for i in range(3)])
    sv = d.topics["actuator_servos"]
    s = resample(sv["t_s"], np.asarray(sv["control[0]"], dtype=float), t)
    s = interval_mean(np.nan_to_num(s, nan=0.0))  # the interval's mean, as the motors' above
    alpha_cmd = omap.tilt_rad(s)
    sc = d.topics["sensor_combined"]
    acc = np.column_stack([window_mean(sc["t_s"], sc[f"accelerometer_m_s2[{i}]"], t) for i in range(3)])
    if has(d, "vehicle_angular_velocity", "xyz[0]"):
        av = d.topics["vehicle_angular_velocity"]
        gyro = np.column_stack([resample(av["t_s"], av[f"xyz[{i}]"], t) for i in range(3)])
    else:
        gyro = np.column_stack([window_mean(sc["t_s"], sc[f"gyro_rad[{i}]"], t) for i in range(3)])
    # mean angular acceleration over each actuator interval (t[k-1], t[k]]: the gyro difference over it; the
    # model side is averaged over the same interval (interval_mean), so sparse actuator logging stays consistent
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
    # weight and the torques, so the estimated height above the arming point must also show a lift-off
    off_ground = _above_arming_height(d, t, armed, landed, LIFTOFF_HEIGHT_M)
    # drop the first/last 0.5 s of each airborne stretch (take-off and touchdown transients), then the rows
    # without a measurement. Not the other way round: at full-rate logging single actuator intervals hold no
    # IMU sample, and eroding around each of those gaps would leave almost no rows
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


def actuator_rate_hz(fd: FlightData) -> float:
    dt = np.diff(fd.t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else math.nan
