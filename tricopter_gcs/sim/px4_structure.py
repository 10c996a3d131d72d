"""PX4's multicopter control structure flying the nonlinear model (numba): the simulation behind ``sim.gain_check``
and the PX4-structure prediction of ``analysis.model_check``.

The loops follow PX4's source (v1.14-v1.16):

* ``PositionControl`` (mc_pos_control): P position -> velocity set-point (|v_xy| <= MPC_XY_VEL_MAX,
  v_z in [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]); PID velocity -> acceleration with D on the filtered
  velocity derivative (MPC_VELD_LP), vertical integrator clamped to +-g after each update; ``_accelerationControl`` with
  MPC_ACC_DECOUPLE = 1 (body z from (-a_x, -a_y, g), tilt limited to MPC_TILTMAX_AIR, collective thrust
  (a_z THR_HOVER / g - THR_HOVER) / cos, at most -MPC_THR_MIN); vertical priority with the
  MPC_THR_XY_MARG horizontal margin; tracking anti-windup on x/y (gain 2 / MPC_XY_VEL_P_ACC); vertical
  anti-windup at the thrust limits. The hover-thrust estimator is not modelled (MPC_THR_HOVER fixed).
* ``ControlMath::thrustToAttitude``: attitude set-point with body z along -thrust and the yaw set-point.
* ``AttitudeControl::update``: reduced (tilt-first) attitude, yaw error scaled by MC_YAW_WEIGHT with the
  yaw gain divided by it, rate set-point = 2 imag(q^-1 q_d) * P, clamped to MC_*RATE_MAX.
* ``RateControl``: torque = P e + integral - D d(omega)/dt (K already multiplied into P, I, D), the
  integral with the i-factor (1 - (e / 400 deg/s)^2), clamped to MC_*_INT_LIM, frozen in the direction of
  allocator saturation (MC-tilt: yaw saturated when the tilt servo sits at its limit). D acts on the
  angular acceleration low-passed at 30 Hz (IMU_DGYRO_CUTOFF). The yaw torque then passes v1.16's first-order
  low-pass at MC_YAW_TQ_CUTOFF (``MulticopterRateControl``'s ``_output_lpf_yaw``; 0 or absent: none).
* Allocation: ``px4.allocation.allocate_kernel`` (sequential desaturation, airmode off) and the tilt offset;
  motor command m from THR_MDL_FAC, w = m omega_max, alpha = lerp(MINA, MAXA, (s + 1) / 2).

All loops run every ``ctrl_every`` physics steps (default 4 = 250 Hz, PX4 SITL's IMU rate); the plant is
``model.dynamics.rk4_step_quat`` at ``dt`` (1 kHz). Actuators are ideal (as in ``sim.closed_loop``) unless
``actuator_lag`` is set (first-order rotor speed with motor_time_constant_s, servo with its time constant and
rate limit). Ground truth is measured (no estimator). Pure; compiled with numba.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tricopter_gcs.constants import G0_M_S2  # PX4's CONSTANTS_ONE_G
from tricopter_gcs.model.dynamics import rk4_step_quat, wrench
from tricopter_gcs.model.frames import (
    euler_to_quat, quat_conjugate, quat_from_dcm, quat_from_two_vectors, quat_multiply, quat_to_euler, quat_z_axis,
)
from tricopter_gcs.model.vehicle import P, TricopterParams
from tricopter_gcs.px4.allocation import PX4Mix, allocate_kernel, thrust_to_motor_command

__all__ = ["Px4FlightParams", "FLIGHT_LOG_COLUMNS", "run_px4_flight", "simulate_px4", "flight_params"]


FLIGHT_LOG_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
    "p_rad_s", "q_rad_s", "r_rad_s", "m1", "m2", "m3", "servo", "alpha_rad",
    "tau_roll", "tau_pitch", "tau_yaw", "thrust", "int_roll", "int_pitch", "int_yaw",
    "vx_sp_m_s", "vy_sp_m_s", "vz_sp_m_s",
)
N_FLOG = len(FLIGHT_LOG_COLUMNS)

# layout of the packed parameter vector ``k``
(K_XY_P, K_Z_P, K_XY_VP, K_XY_VI, K_XY_VD, K_Z_VP, K_Z_VI, K_Z_VD, K_VXY_MAX, K_VZ_UP, K_VZ_DN, K_TILT_MAX,
 K_THR_MIN, K_THR_MAX, K_THR_HOVER, K_THR_XY_MARG, K_VELD_LP_HZ, K_ROLL_P, K_PITCH_P, K_YAW_P, K_YAW_W,
 K_RR_MAX, K_PR_MAX, K_YR_MAX, K_RP, K_RI, K_RD, K_PP, K_PI, K_PD, K_YP, K_YI, K_YD, K_RIL, K_PIL, K_YIL,
 K_THR_MDL, K_DGYRO_HZ, K_YAW_TQ_HZ) = range(39)
N_K = 39


@dataclass(frozen=True)
class Px4FlightParams:
    """PX4 parameters the simulation uses, as a packed array plus the allocation matrices."""

    k: np.ndarray
    mix: np.ndarray
    offsets: np.ndarray
    act_min: np.ndarray
    act_max: np.ndarray
    tilt_min_rad: float
    tilt_max_rad: float


def flight_params(params: dict[str, float], mix: PX4Mix, defaults: dict[str, float] | None = None) -> Px4FlightParams:
    """Pack generated PX4 parameters (missing ones from ``defaults``, e.g. a metadata table's defaults)."""
    d = dict(defaults or {})
    d.update(params)

    def param(n: str, fallback: float | None = None) -> float:
        if n in d:
            return float(d[n])
        if fallback is None:
            raise KeyError(n)
        return fallback

    k = np.zeros(N_K)
    k[K_XY_P] = param("MPC_XY_P")
    k[K_Z_P] = param("MPC_Z_P")
    k[K_XY_VP] = param("MPC_XY_VEL_P_ACC")
    k[K_XY_VI] = param("MPC_XY_VEL_I_ACC")
    k[K_XY_VD] = param("MPC_XY_VEL_D_ACC")
    k[K_Z_VP] = param("MPC_Z_VEL_P_ACC")
    k[K_Z_VI] = param("MPC_Z_VEL_I_ACC")
    k[K_Z_VD] = param("MPC_Z_VEL_D_ACC")
    k[K_VXY_MAX] = param("MPC_XY_VEL_MAX")
    k[K_VZ_UP] = param("MPC_Z_VEL_MAX_UP")
    k[K_VZ_DN] = param("MPC_Z_VEL_MAX_DN")
    k[K_TILT_MAX] = math.radians(param("MPC_TILTMAX_AIR"))
    k[K_THR_MIN] = param("MPC_THR_MIN", 0.12)
    k[K_THR_MAX] = param("MPC_THR_MAX", 1.0)
    k[K_THR_HOVER] = param("MPC_THR_HOVER")
    k[K_THR_XY_MARG] = param("MPC_THR_XY_MARG", 0.3)
    k[K_VELD_LP_HZ] = param("MPC_VELD_LP", 5.0)
    k[K_ROLL_P] = param("MC_ROLL_P")
    k[K_PITCH_P] = param("MC_PITCH_P")
    k[K_YAW_P] = param("MC_YAW_P")
    k[K_YAW_W] = param("MC_YAW_WEIGHT", 0.4)
    k[K_RR_MAX] = math.radians(param("MC_ROLLRATE_MAX"))
    k[K_PR_MAX] = math.radians(param("MC_PITCHRATE_MAX"))
    k[K_YR_MAX] = math.radians(param("MC_YAWRATE_MAX"))
    for base, (kp, ki, kd) in (("ROLLRATE", (K_RP, K_RI, K_RD)), ("PITCHRATE", (K_PP, K_PI, K_PD)),
                               ("YAWRATE", (K_YP, K_YI, K_YD))):
        kk = param(f"MC_{base}_K", 1.0)
        k[kp] = kk * param(f"MC_{base}_P")
        k[ki] = kk * param(f"MC_{base}_I")
        k[kd] = kk * param(f"MC_{base}_D")
    k[K_RIL] = param("MC_RR_INT_LIM")
    k[K_PIL] = param("MC_PR_INT_LIM")
    k[K_YIL] = param("MC_YR_INT_LIM")
    k[K_THR_MDL] = param("THR_MDL_FAC", 0.0)
    k[K_DGYRO_HZ] = param("IMU_DGYRO_CUTOFF", 30.0)
    k[K_YAW_TQ_HZ] = param("MC_YAW_TQ_CUTOFF", 0.0)  # v1.16+ (default 2 Hz there); absent before: no filter
    t = mix.geometry.tilts[0]
    return Px4FlightParams(k, mix.mix.copy(), mix.tilt_offsets.copy(), mix.act_min.copy(), mix.act_max.copy(),
                           math.radians(t.min_deg), math.radians(t.max_deg))


@njit(cache=True)
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


# ----------------------------------------------------------------------------- the loop
@njit(cache=True)
def run_px4_flight(x0, p, k, mix, offsets, amin, amax, tilt_min, tilt_max, sp, dt, ctrl_every, n_steps,
                   log_every, actuator_lag, int0):
    """Fly ``n_steps`` of ``dt`` from the 13-state ``x0`` towards ``sp`` = [x, y, z (NED m), yaw (rad)].

    ``int0`` holds initial rate-integrator values (normalised; zeros for a cold start). Returns
    (log, n_logged, diverged) with rows following :data:`FLIGHT_LOG_COLUMNS`."""
    n_log = n_steps // log_every + 1
    log = np.full((n_log, N_FLOG), np.nan)
    x = x0.copy()
    f_ext = np.zeros(3)
    dtc = dt * ctrl_every
    vel_int = np.zeros(3)
    rate_int = int0.copy()
    prev_vel = x0[3:6].copy()
    vel_dot = np.zeros(3)
    prev_rate = x0[10:13].copy()
    ang_acc = np.zeros(3)
    sat_pos = np.zeros(3)
    sat_neg = np.zeros(3)
    a_v = dtc / (dtc + 1.0 / (2.0 * math.pi * k[K_VELD_LP_HZ])) if k[K_VELD_LP_HZ] > 0 else 1.0
    a_g = dtc / (dtc + 1.0 / (2.0 * math.pi * k[K_DGYRO_HZ])) if k[K_DGYRO_HZ] > 0 else 1.0
    # mc_rate_control's AlphaFilter on the yaw torque (MC_YAW_TQ_CUTOFF; 0 = pass-through)
    a_y = dtc / (dtc + 1.0 / (2.0 * math.pi * k[K_YAW_TQ_HZ])) if k[K_YAW_TQ_HZ] > 0 else 1.0
    tau_yaw_f = int0[2]
    gain_pos = np.array([k[K_XY_P], k[K_XY_P], k[K_Z_P]])
    gvp = np.array([k[K_XY_VP], k[K_XY_VP], k[K_Z_VP]])
    gvi = np.array([k[K_XY_VI], k[K_XY_VI], k[K_Z_VI]])
    gvd = np.array([k[K_XY_VD], k[K_XY_VD], k[K_Z_VD]])
    yaw_w = _clamp(k[K_YAW_W], 0.0, 1.0)
    att_p = np.array([k[K_ROLL_P], k[K_PITCH_P], k[K_YAW_P]])
    if yaw_w > 1e-4:
        att_p[2] /= yaw_w
    rate_max = np.array([k[K_RR_MAX], k[K_PR_MAX], k[K_YR_MAX]])
    rp = np.array([k[K_RP], k[K_PP], k[K_YP]])
    ri = np.array([k[K_RI], k[K_PI], k[K_YI]])
    rd = np.array([k[K_RD], k[K_PD], k[K_YD]])
    ril = np.array([k[K_RIL], k[K_PIL], k[K_YIL]])
    hover = k[K_THR_HOVER]
    wmax = p[P.OMEGA_MAX]
    w_act = np.zeros(3)
    alpha_act = 0.0
    first = True
    wr = np.zeros(6)
    act = np.zeros(4)
    tau = np.zeros(3)
    thr_body = 0.0
    vel_sp = np.zeros(3)
    k_log = 0
    diverged = False
    for i in range(n_steps + 1):
        if i % ctrl_every == 0:
            pos = x[0:3]
            vel = x[3:6]
            q = x[6:10]
            rate = x[10:13]
            # filtered derivatives
            if not first:
                for j in range(3):
                    vel_dot[j] += a_v * ((vel[j] - prev_vel[j]) / dtc - vel_dot[j])
                    ang_acc[j] += a_g * ((rate[j] - prev_rate[j]) / dtc - ang_acc[j])
            prev_vel[:] = vel
            prev_rate[:] = rate
            # --- position control
            vsp = np.empty(3)
            for j in range(3):
                vsp[j] = (sp[j] - pos[j]) * gain_pos[j]
            nxy = math.sqrt(vsp[0] ** 2 + vsp[1] ** 2)
            if nxy > k[K_VXY_MAX]:
                vsp[0] *= k[K_VXY_MAX] / nxy
                vsp[1] *= k[K_VXY_MAX] / nxy
            vsp[2] = _clamp(vsp[2], -k[K_VZ_UP], k[K_VZ_DN])
            vel_sp[:] = vsp
            # --- velocity control
            verr = vsp - vel
            acc_sp = verr * gvp + vel_int - vel_dot * gvd
            # acceleration control (MPC_ACC_DECOUPLE = 1)
            bz = np.array([-acc_sp[0], -acc_sp[1], G0_M_S2])
            bz = bz / math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
            dotp = bz[2]
            ang = math.acos(_clamp(dotp, -1.0, 1.0))
            ang = min(ang, k[K_TILT_MAX])
            rej = np.array([bz[0], bz[1], 0.0])
            nrej = math.sqrt(rej[0] ** 2 + rej[1] ** 2)
            if nrej * nrej < 1.1920929e-07:
                rej[0] = 1.0
                nrej = 1.0
            bz = math.cos(ang) * np.array([0.0, 0.0, 1.0]) + math.sin(ang) * rej / nrej
            thrust_ned_z = acc_sp[2] * (hover / G0_M_S2) - hover
            coll = min(thrust_ned_z / bz[2], -k[K_THR_MIN])
            thr_sp = bz * coll
            # vertical anti-windup
            if (thr_sp[2] >= -k[K_THR_MIN] and verr[2] >= 0.0) or (thr_sp[2] <= -k[K_THR_MAX] and verr[2] <= 0.0):
                verr[2] = 0.0
            # vertical priority with horizontal margin
            txy = math.sqrt(thr_sp[0] ** 2 + thr_sp[1] ** 2)
            tmax2 = k[K_THR_MAX] ** 2
            alloc_h = min(txy, k[K_THR_XY_MARG])
            thr_sp[2] = max(thr_sp[2], -math.sqrt(max(tmax2 - alloc_h * alloc_h, 0.0)))
            txy_max2 = tmax2 - thr_sp[2] ** 2
            txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
            if txy > txy_max:
                thr_sp[0] *= txy_max / txy
                thr_sp[1] *= txy_max / txy
            # tracking anti-windup in x/y
            ax_prod = thr_sp[0] * (G0_M_S2 / hover)
            ay_prod = thr_sp[1] * (G0_M_S2 / hover)
            if acc_sp[0] ** 2 + acc_sp[1] ** 2 > ax_prod ** 2 + ay_prod ** 2:
                lx, ly = ax_prod, ay_prod
            else:
                lx, ly = acc_sp[0], acc_sp[1]
            arw = 2.0 / gvp[0] if gvp[0] > 0 else 0.0
            verr[0] -= arw * (acc_sp[0] - lx)
            verr[1] -= arw * (acc_sp[1] - ly)
            vel_int += verr * gvi * dtc
            vel_int[2] = _clamp(vel_int[2], -G0_M_S2, G0_M_S2)  # limit thrust integral
            # --- thrust -> attitude set-point (ControlMath::thrustToAttitude)
            body_z = -thr_sp
            nb = math.sqrt(body_z[0] ** 2 + body_z[1] ** 2 + body_z[2] ** 2)
            if nb * nb < 1.1920929e-07:
                body_z = np.array([0.0, 0.0, 1.0])
            else:
                body_z = body_z / nb
            y_c = np.array([-math.sin(sp[3]), math.cos(sp[3]), 0.0])
            body_x = np.cross(y_c, body_z)
            if body_z[2] < 0.0:
                body_x = -body_x
            body_x = body_x / math.sqrt(body_x[0] ** 2 + body_x[1] ** 2 + body_x[2] ** 2)
            body_y = np.cross(body_z, body_x)
            rsp = np.empty((3, 3))
            for j in range(3):
                rsp[j, 0] = body_x[j]
                rsp[j, 1] = body_y[j]
                rsp[j, 2] = body_z[j]
            qd = quat_from_dcm(rsp)
            thr_body = -math.sqrt(thr_sp[0] ** 2 + thr_sp[1] ** 2 + thr_sp[2] ** 2)
            # --- attitude control (AttitudeControl::update)
            ez = quat_z_axis(q)
            ezd = quat_z_axis(qd)
            qd_red = quat_from_two_vectors(ez, ezd)
            if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
                qd_red = qd.copy()
            else:
                qd_red = quat_multiply(qd_red, q)
            qd_dyaw = quat_multiply(quat_conjugate(qd_red), qd)
            if qd_dyaw[0] < 0.0:
                qd_dyaw = -qd_dyaw
            c0 = _clamp(qd_dyaw[0], -1.0, 1.0)
            c3 = _clamp(qd_dyaw[3], -1.0, 1.0)
            qyaw = np.array([math.cos(yaw_w * math.acos(c0)), 0.0, 0.0, math.sin(yaw_w * math.asin(c3))])
            qdf = quat_multiply(qd_red, qyaw)
            qe = quat_multiply(quat_conjugate(q), qdf)
            if qe[0] < 0.0:
                qe = -qe
            rate_sp = np.empty(3)
            for j in range(3):
                rate_sp[j] = _clamp(2.0 * qe[j + 1] * att_p[j], -rate_max[j], rate_max[j])
            # --- rate control (RateControl::update)
            err = rate_sp - rate
            for j in range(3):
                tau[j] = rp[j] * err[j] + rate_int[j] - rd[j] * ang_acc[j]
            # the yaw torque low-pass after the PID (MulticopterRateControl: _output_lpf_yaw), before allocation
            tau_yaw_f += a_y * (tau[2] - tau_yaw_f)
            tau[2] = tau_yaw_f
            for j in range(3):
                e = err[j]
                if sat_pos[j] > 0.0:
                    e = min(e, 0.0)
                if sat_neg[j] > 0.0:
                    e = max(e, 0.0)
                fi = e / math.radians(400.0)
                fi = max(0.0, 1.0 - fi * fi)
                ri_new = rate_int[j] + fi * ri[j] * e * dtc
                rate_int[j] = _clamp(ri_new, -ril[j], ril[j])
            # --- allocation
            c = np.zeros(6)
            c[0], c[1], c[2] = tau[0], tau[1], tau[2]
            c[5] = thr_body
            act = allocate_kernel(mix, offsets, amin, amax, c, 0)
            # saturation status for the next update (control_allocator_status)
            raw = act - offsets
            # roll/pitch (control_allocator_status.unallocated_torque): a motor at its limit while the demand
            # pushes it further
            for j in range(2):
                sat_pos[j] = 0.0
                sat_neg[j] = 0.0
            # the motors' roll/pitch saturation: any motor at a limit while its mix entry pushes further
            for j in range(2):
                for m_ in range(3):
                    col = mix[m_, j]
                    if abs(col) < 1e-6:
                        continue
                    if (raw[m_] >= amax[m_] - 1e-9 and col * c[j] > 0) or (raw[m_] <= amin[m_] + 1e-9 and col * c[j] < 0):
                        if c[j] > 0:
                            sat_pos[j] = 1.0
                        else:
                            sat_neg[j] = 1.0
            # yaw: MC-tilt flags, all yaw tilts at their limit
            sat_pos[2] = 0.0
            sat_neg[2] = 0.0
            ysign = mix[3, 2]
            if ysign > 0:
                if act[3] >= amax[3] - 1.1920929e-07:
                    sat_pos[2] = 1.0
                if act[3] <= amin[3] + 1.1920929e-07:
                    sat_neg[2] = 1.0
            elif ysign < 0:
                if act[3] >= amax[3] - 1.1920929e-07:
                    sat_neg[2] = 1.0
                if act[3] <= amin[3] + 1.1920929e-07:
                    sat_pos[2] = 1.0
            first = False
        # --- actuators -> rotor speeds and tilt
        wcmd = np.empty(3)
        for j in range(3):
            wcmd[j] = thrust_to_motor_command(act[j], k[K_THR_MDL]) * wmax
        acmd = tilt_min + (tilt_max - tilt_min) * (act[3] + 1.0) / 2.0
        if actuator_lag and i > 0:
            for j in range(3):
                w_act[j] += dt / p[P.MOTOR_TAU] * (wcmd[j] - w_act[j])
            da = dt / p[P.SERVO_TAU] * (acmd - alpha_act)
            dmax = p[P.SERVO_RATE] * dt
            alpha_act += _clamp(da, -dmax, dmax)
        else:
            w_act[:] = wcmd
            alpha_act = acmd
        wr = wrench(w_act[0], w_act[1], w_act[2], alpha_act, p)
        if i % log_every == 0 and k_log < n_log:
            row = log[k_log]
            row[0] = i * dt
            row[1:7] = x[0:6]
            e3 = quat_to_euler(x[6:10])
            row[7:10] = e3
            row[10:13] = x[10:13]
            for j in range(3):
                row[13 + j] = thrust_to_motor_command(act[j], k[K_THR_MDL])
            row[16] = act[3]
            row[17] = alpha_act
            row[18:21] = tau
            row[21] = thr_body
            row[22:25] = rate_int
            row[25:28] = vel_sp
            k_log += 1
        if i == n_steps:
            break
        xn = rk4_step_quat(x, wr, f_ext, p, dt)
        bad = False
        for j in range(13):
            if not math.isfinite(xn[j]):
                bad = True
        if bad or abs(xn[0]) + abs(xn[1]) + abs(xn[2]) > 1000.0:
            diverged = True
            break
        x = xn
    return log, k_log, diverged


def simulate_px4(
    v: TricopterParams,
    fp: Px4FlightParams,
    setpoint: tuple[float, float, float, float],
    duration_s: float,
    x0_euler: np.ndarray | None = None,
    dt: float = 0.001,
    ctrl_every: int = 4,
    log_every: int = 10,
    actuator_lag: bool = False,
    rate_int0: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, bool]:
    """Run :func:`run_px4_flight` from a 12-state Euler ``x0_euler`` (default: at rest at the origin, level).

    Returns (log, diverged) with the log trimmed to the rows written."""
    x12 = np.zeros(12) if x0_euler is None else np.asarray(x0_euler, dtype=float)
    x13 = np.zeros(13)
    x13[0:6] = x12[0:6]
    x13[6:10] = euler_to_quat(x12[6], x12[7], x12[8])
    x13[10:13] = x12[9:12]
    n = int(round(duration_s / dt))
    log, k, div = run_px4_flight(
        x13, v.to_array(), fp.k, fp.mix, fp.offsets, fp.act_min, fp.act_max, fp.tilt_min_rad, fp.tilt_max_rad,
        np.asarray(setpoint, dtype=float), dt, ctrl_every, n, log_every, actuator_lag,
        np.asarray(rate_int0, dtype=float),
    )
    return log[:k], bool(div)
