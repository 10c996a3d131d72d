"""The nonlinear model of the paper: forces and torques (eqs. 3-8) and Newton-Euler dynamics (eqs. 9-11).

Frames: FRD body, NED world. The wrench is ``[Fx, Fy, Fz, tau_x, tau_y, tau_z]`` in FRD (N, N m).
Two attitude parametrisations of the same equations: Euler angles with eq. (2) (the paper's form, used by
the offline simulator) and a scalar-first quaternion (singularity-free, used by the HIL plant). Both share
:func:`wrench`, the translational law (9) and the rotational law (11); a test checks they agree.

Everything is compiled with numba (``cache=True``); parameters come as ``TricopterParams.to_array()``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from tricopter_gcs.model.frames import (
    COS_THETA_MIN,
    euler_rate_matrix,
    quat_to_rot_frd_to_ned,
    rot_frd_to_ned,
)
from tricopter_gcs.model.vehicle import P

__all__ = [
    "wrench",
    "derivative_euler",
    "derivative_quat",
    "rk4_step_euler",
    "rk4_step_quat",
    "OK",
    "SINGULAR",
]

#: eq. (2) restricts theta to (-pi/2, pi/2); within COS_THETA_MIN of the bound the model is singular
_THETA_MAX = math.pi / 2 - COS_THETA_MIN

OK = 0
#: eq. (2) is singular: theta reached +-(pi/2 - COS_THETA_MIN).
SINGULAR = 1


@njit(cache=True)
def wrench(w1, w2, w3, alpha, p):
    """Eq. (8) in full: total rotor forces and torques in FRD for rotor speeds w1..w3 (rad/s) and tail tilt
    alpha (rad), including F_y = -kt w3^2 sin(alpha) and the -kd w3^2 sin(alpha) term of tau_y."""
    kt = p[P.KT]
    kd = p[P.KD]
    l, l1, l2 = p[P.L], p[P.L1], p[P.L2]
    o1, o2, o3 = w1 * w1, w2 * w2, w3 * w3
    ca, sa = math.cos(alpha), math.sin(alpha)
    out = np.empty(6)
    out[0] = 0.0
    out[1] = -kt * o3 * sa
    out[2] = -kt * (o1 + o2 + o3 * ca)
    out[3] = l1 * kt * (o2 - o1)
    out[4] = l2 * kt * (o1 + o2) - l * kt * o3 * ca - kd * o3 * sa
    out[5] = l * kt * o3 * sa - kd * (o1 + o2 + o3 * ca)
    return out


@njit(cache=True)
def _angular_accel(pr, qr, rr, tx, ty, tz, p, out, k):
    # eq. (11) with J = diag(Jxx, Jyy, Jzz): w_dot = J^-1 (-w x J w + tau)
    jx, jy, jz = p[P.JXX], p[P.JYY], p[P.JZZ]
    out[k] = ((jy - jz) * qr * rr + tx) / jx
    out[k + 1] = ((jz - jx) * pr * rr + ty) / jy
    out[k + 2] = ((jx - jy) * pr * qr + tz) / jz


@njit(cache=True)
def _translational_accel(rbe, wr, f_ext_ned, p, out, k):
    # eq. (9): xi_ddot = (R_e^b^T F_m^b + F_g^e) / m, with R_e^b^T = R_b^e; plus external NED forces
    m = p[P.MASS]
    fx, fy, fz = wr[0], wr[1], wr[2]
    for i in range(3):
        out[k + i] = (rbe[i, 0] * fx + rbe[i, 1] * fy + rbe[i, 2] * fz + f_ext_ned[i]) / m
    out[k + 2] += p[P.G]


@njit(cache=True)
def derivative_euler(x, wr, f_ext_ned, p, out):
    """dx/dt of the 12-state Euler model (see :mod:`tricopter_gcs.model.state`). Returns OK or SINGULAR
    (then ``out`` is not valid): the restriction theta in (-pi/2, pi/2) of eq. (2) is never silently broken."""
    phi, theta, psi = x[6], x[7], x[8]
    if abs(theta) >= _THETA_MAX:
        return SINGULAR
    pr, qr, rr = x[9], x[10], x[11]
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    _translational_accel(rot_frd_to_ned(phi, theta, psi), wr, f_ext_ned, p, out, 3)
    g = euler_rate_matrix(phi, theta)
    for i in range(3):
        out[6 + i] = g[i, 0] * pr + g[i, 1] * qr + g[i, 2] * rr
    _angular_accel(pr, qr, rr, wr[3], wr[4], wr[5], p, out, 9)
    return OK


@njit(cache=True)
def derivative_quat(x, wr, f_ext_ned, p, out):
    """dx/dt of the 13-state quaternion model: same eqs. (8), (9), (11); attitude q_dot = q (x) [0, w] / 2."""
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    q = x[6:10]
    _translational_accel(quat_to_rot_frd_to_ned(q), wr, f_ext_ned, p, out, 3)
    pr, qr, rr = x[10], x[11], x[12]
    w, a, b, c = q[0], q[1], q[2], q[3]
    out[6] = 0.5 * (-a * pr - b * qr - c * rr)
    out[7] = 0.5 * (w * pr + b * rr - c * qr)
    out[8] = 0.5 * (w * qr + c * pr - a * rr)
    out[9] = 0.5 * (w * rr + a * qr - b * pr)
    _angular_accel(pr, qr, rr, wr[3], wr[4], wr[5], p, out, 10)
    return OK


@njit(cache=True)
def rk4_step_euler(x, wr, f_ext_ned, p, dt):
    """One fixed step of classic RK4 with the wrench held over the step. Returns (x_next, status)."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    if derivative_euler(x, wr, f_ext_ned, p, k1) != OK:
        return x.copy(), SINGULAR
    if derivative_euler(x + 0.5 * dt * k1, wr, f_ext_ned, p, k2) != OK:
        return x.copy(), SINGULAR
    if derivative_euler(x + 0.5 * dt * k2, wr, f_ext_ned, p, k3) != OK:
        return x.copy(), SINGULAR
    if derivative_euler(x + dt * k3, wr, f_ext_ned, p, k4) != OK:
        return x.copy(), SINGULAR
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if abs(xn[7]) >= _THETA_MAX:
        return x.copy(), SINGULAR
    return xn, OK


@njit(cache=True)
def rk4_step_quat(x, wr, f_ext_ned, p, dt):
    """RK4 step of the quaternion model; the quaternion is renormalised after the step."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    derivative_quat(x, wr, f_ext_ned, p, k1)
    derivative_quat(x + 0.5 * dt * k1, wr, f_ext_ned, p, k2)
    derivative_quat(x + 0.5 * dt * k2, wr, f_ext_ned, p, k3)
    derivative_quat(x + dt * k3, wr, f_ext_ned, p, k4)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    nq = math.sqrt(xn[6] ** 2 + xn[7] ** 2 + xn[8] ** 2 + xn[9] ** 2)
    for i in range(6, 10):
        xn[i] /= nq
    return xn
