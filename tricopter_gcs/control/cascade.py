"""The cascaded PID of Section 4.3 (Fig. 5): position -> velocity -> attitude -> rate -> u -> allocation.

Each loop is eq. (15): ``u = kp e + ki integral(e) - kd d(measurement)/dt`` (derivative on the measurement,
no derivative kick), with conditional-integration anti-windup against the loop's output limit.

- position x, y -> velocity set-points (clamped to max_speed_xy); position z -> u_z (N) plus the optional
  hover feed-forward -m g, clamped to the u_z limits of Section 5;
- velocity (heading frame) -> theta_d = -PID_x, phi_d = +PID_y (eq. 12: x'' = -g theta, y'' = g phi);
- attitude -> body-rate set-points; rate -> u_phi, u_theta, u_psi clamped to the Section 5 limits;
- allocation (Section 4.2) -> rotor speeds and tilt.

All state lives in a caller-owned array, so the same compiled code serves the offline simulator, the
Monte-Carlo batch and the reference vehicle. Pure: no I/O.
"""
from __future__ import annotations

from enum import IntEnum

import math

import numpy as np
from numba import njit

from tricopter_gcs.control.gains import L, Lim
from tricopter_gcs.model.allocation import allocate
from tricopter_gcs.model.vehicle import P

__all__ = ["C", "N_CTRL_OUT", "new_controller_state", "cascade_step", "reset_controller_state", "wrap_pi"]


class C(IntEnum):
    """Layout of the controller output vector."""

    U_Z = 0
    U_PHI = 1
    U_THETA = 2
    U_PSI = 3
    W1 = 4
    W2 = 5
    W3 = 6
    ALPHA = 7
    SAT = 8
    PHI_D = 9
    THETA_D = 10
    PSI_D = 11
    P_D = 12
    Q_D = 13
    R_D = 14
    VX_D = 15
    VY_D = 16


N_CTRL_OUT = 17
_ROW_INTEG, _ROW_PREV, _ROW_DFILT, _ROW_FLAGS = 0, 1, 2, 3
FLAG_INIT, FLAG_FREEZE_I = 0, 1


def new_controller_state() -> np.ndarray:
    """Integrators, previous measurements, filtered derivatives and flags, shape (4, 11)."""
    return np.zeros((4, 11))


def reset_controller_state(st: np.ndarray) -> None:
    st[:] = 0.0


@njit(cache=True)
def wrap_pi(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _pid(i, err, meas, dt, g, st, lo, hi, d_alpha):
    kp, ki, kd = g[i, 0], g[i, 1], g[i, 2]
    if st[_ROW_FLAGS, FLAG_INIT] == 0.0:
        d = 0.0
    else:
        draw = (meas - st[_ROW_PREV, i]) / dt
        if d_alpha < 1.0:
            d = st[_ROW_DFILT, i] + d_alpha * (draw - st[_ROW_DFILT, i])
        else:
            d = draw
    st[_ROW_DFILT, i] = d
    st[_ROW_PREV, i] = meas
    integ = st[_ROW_INTEG, i]
    if ki > 0.0 and st[_ROW_FLAGS, FLAG_FREEZE_I] == 0.0:
        cand = integ + err * dt
        u_c = kp * err + ki * cand - kd * d
        # conditional integration: do not integrate further into a saturated output
        if not ((u_c > hi and err > 0.0) or (u_c < lo and err < 0.0)):
            integ = cand
        # keep the integral term itself inside the output range
        if ki * integ > hi - lo:
            integ = (hi - lo) / ki
        elif ki * integ < -(hi - lo):
            integ = -(hi - lo) / ki
        st[_ROW_INTEG, i] = integ
    u = kp * err + ki * integ - kd * d
    if u > hi:
        u = hi
    elif u < lo:
        u = lo
    return u


@njit(cache=True)
def cascade_step(meas, sp, g, lim, ulim, st, dt, p, minv):
    """One controller update.

    meas: 12-state measurement (NED position/velocity, Euler angles, FRD rates); sp: [x_d, y_d, z_d, psi_d]
    (NED m, rad); g: (11, 3) gains; lim: structural limits; ulim: (4, 2) control limits of Section 5;
    st: controller state (4, 11), updated in place; dt: controller period (s); p: vehicle array;
    minv: inverse mixer. Returns the output vector laid out by :class:`C`.
    """
    out = np.zeros(N_CTRL_OUT)
    fc = lim[Lim.D_CUTOFF_HZ]
    d_alpha = 1.0
    if fc > 0.0:
        d_alpha = dt / (dt + 1.0 / (2.0 * math.pi * fc))
    psi = meas[8]
    cp, sp_ = math.cos(psi), math.sin(psi)

    # position loops
    vmax = lim[Lim.MAX_SPEED_XY]
    vxd_w = _pid(L.POS_X, sp[0] - meas[0], meas[0], dt, g, st, -vmax, vmax, d_alpha)
    vyd_w = _pid(L.POS_Y, sp[1] - meas[1], meas[1], dt, g, st, -vmax, vmax, d_alpha)
    ff = -p[P.MASS] * p[P.G] * lim[Lim.WEIGHT_FF]
    u_z = ff + _pid(L.POS_Z, sp[2] - meas[2], meas[2], dt, g, st, ulim[0, 0] - ff, ulim[0, 1] - ff, d_alpha)

    # velocity loops in the heading frame
    vxd = cp * vxd_w + sp_ * vyd_w
    vyd = -sp_ * vxd_w + cp * vyd_w
    vx = cp * meas[3] + sp_ * meas[4]
    vy = -sp_ * meas[3] + cp * meas[4]
    tmax = lim[Lim.MAX_TILT]
    theta_d = -_pid(L.VEL_X, vxd - vx, vx, dt, g, st, -tmax, tmax, d_alpha)
    phi_d = _pid(L.VEL_Y, vyd - vy, vy, dt, g, st, -tmax, tmax, d_alpha)

    # attitude loops
    rmax = lim[Lim.MAX_RATE]
    ymax = lim[Lim.MAX_YAW_RATE]
    p_d = _pid(L.ATT_ROLL, phi_d - meas[6], meas[6], dt, g, st, -rmax, rmax, d_alpha)
    q_d = _pid(L.ATT_PITCH, theta_d - meas[7], meas[7], dt, g, st, -rmax, rmax, d_alpha)
    r_d = _pid(L.ATT_YAW, wrap_pi(sp[3] - psi), psi, dt, g, st, -ymax, ymax, d_alpha)

    # rate loops -> torques, clamped to the control limits of Section 5
    u_phi = _pid(L.RATE_ROLL, p_d - meas[9], meas[9], dt, g, st, ulim[1, 0], ulim[1, 1], d_alpha)
    u_theta = _pid(L.RATE_PITCH, q_d - meas[10], meas[10], dt, g, st, ulim[2, 0], ulim[2, 1], d_alpha)
    u_psi = _pid(L.RATE_YAW, r_d - meas[11], meas[11], dt, g, st, ulim[3, 0], ulim[3, 1], d_alpha)
    st[_ROW_FLAGS, FLAG_INIT] = 1.0

    u = np.empty(4)
    u[0] = u_z
    u[1] = u_phi
    u[2] = u_theta
    u[3] = u_psi
    a = allocate(u, minv, p)
    out[0:4] = u
    out[4:9] = a
    out[C.PHI_D] = phi_d
    out[C.THETA_D] = theta_d
    out[C.PSI_D] = sp[3]
    out[C.P_D] = p_d
    out[C.Q_D] = q_d
    out[C.R_D] = r_d
    out[C.VX_D] = vxd_w
    out[C.VY_D] = vyd_w
    return out
