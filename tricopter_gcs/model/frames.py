"""Rotations between NED world and FRD body: eq. (1) of the paper, eq. (2), quaternions (scalar first).

All functions are compiled with numba and work on plain floats / float64 arrays.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "rot_ned_to_frd",
    "rot_frd_to_ned",
    "euler_rate_matrix",
    "euler_to_quat",
    "quat_to_euler",
    "quat_to_rot_frd_to_ned",
    "quat_normalize",
    "quat_multiply",
    "quat_conjugate",
    "quat_z_axis",
    "quat_from_two_vectors",
    "quat_from_dcm",
    "COS_THETA_MIN",
]

#: |cos(theta)| below which eq. (2) is treated as singular (theta within ~1e-6 rad of +-pi/2).
COS_THETA_MIN = 1e-6


@njit(cache=True)
def rot_ned_to_frd(phi, theta, psi):
    """R_e^b of eq. (1): transforms NED vectors into FRD body coordinates (z-y-x sequence)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r = np.empty((3, 3))
    r[0, 0] = ct * cp
    r[0, 1] = ct * sp
    r[0, 2] = -st
    r[1, 0] = sf * st * cp - cf * sp
    r[1, 1] = sf * st * sp + cf * cp
    r[1, 2] = sf * ct
    r[2, 0] = cf * st * cp + sf * sp
    r[2, 1] = cf * st * sp - sf * cp
    r[2, 2] = cf * ct
    return r


@njit(cache=True)
def rot_frd_to_ned(phi, theta, psi):
    return rot_ned_to_frd(phi, theta, psi).T.copy()


@njit(cache=True)
def euler_rate_matrix(phi, theta):
    """Gamma of eq. (2): Euler-angle rates from FRD body rates. Raises nothing: callers check
    ``abs(cos(theta)) > COS_THETA_MIN`` first (the restriction theta in (-pi/2, pi/2))."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    g = np.empty((3, 3))
    g[0, 0] = 1.0
    g[0, 1] = sf * tt
    g[0, 2] = cf * tt
    g[1, 0] = 0.0
    g[1, 1] = cf
    g[1, 2] = -sf
    g[2, 0] = 0.0
    g[2, 1] = sf / ct
    g[2, 2] = cf / ct
    return g


@njit(cache=True)
def euler_to_quat(phi, theta, psi):
    """Scalar-first quaternion q_frd_to_ned for z-y-x Euler angles."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit(cache=True)
def quat_to_euler(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    theta = math.asin(s)
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    out = np.empty(3)
    out[0] = phi
    out[1] = theta
    out[2] = psi
    return out


@njit(cache=True)
def quat_to_rot_frd_to_ned(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def quat_normalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@njit(cache=True)
def quat_multiply(a, b):
    """Hamilton product a * b of scalar-first quaternions."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit(cache=True)
def quat_conjugate(q):
    """The conjugate (the inverse of a unit quaternion)."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@njit(cache=True)
def quat_z_axis(q):
    """The body z axis in the world frame: the third column of the rotation matrix of q."""
    a, b, c, d = q[0], q[1], q[2], q[3]
    out = np.empty(3)
    out[0] = 2.0 * (a * c + b * d)
    out[1] = 2.0 * (c * d - a * b)
    out[2] = a * a - b * b - c * c + d * d
    return out


@njit(cache=True)
def quat_from_two_vectors(src, dst):
    """The shortest rotation turning direction ``src`` into ``dst`` (PX4's ``Quaternion(src, dst)``); for
    opposite vectors, a half turn about an axis orthogonal to ``src``."""
    cr = np.cross(src, dst)
    dt = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    q = np.empty(4)
    if math.sqrt(cr[0] ** 2 + cr[1] ** 2 + cr[2] ** 2) < 1e-5 and dt < 0:
        cr = np.array([abs(src[0]), abs(src[1]), abs(src[2])])
        if cr[0] < cr[1]:
            if cr[0] < cr[2]:
                cr = np.array([1.0, 0.0, 0.0])
            else:
                cr = np.array([0.0, 0.0, 1.0])
        else:
            if cr[1] < cr[2]:
                cr = np.array([0.0, 1.0, 0.0])
            else:
                cr = np.array([0.0, 0.0, 1.0])
        q[0] = 0.0
        c2 = np.cross(src, cr)
        q[1], q[2], q[3] = c2[0], c2[1], c2[2]
    else:
        q[0] = dt
        q[1], q[2], q[3] = cr[0], cr[1], cr[2]
        q[0] += math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    return quat_normalize(q)


@njit(cache=True)
def quat_from_dcm(r):
    """The unit quaternion of rotation matrix ``r`` (Shepperd's method: the largest diagonal term first)."""
    q = np.empty(4)
    t = r[0, 0] + r[1, 1] + r[2, 2]
    if t > 0.0:
        s = math.sqrt(t + 1.0) * 2.0
        q[0] = 0.25 * s
        q[1] = (r[2, 1] - r[1, 2]) / s
        q[2] = (r[0, 2] - r[2, 0]) / s
        q[3] = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
        q[0] = (r[2, 1] - r[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (r[0, 1] + r[1, 0]) / s
        q[3] = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
        q[0] = (r[0, 2] - r[2, 0]) / s
        q[1] = (r[0, 1] + r[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
        q[0] = (r[1, 0] - r[0, 1]) / s
        q[1] = (r[0, 2] + r[2, 0]) / s
        q[2] = (r[1, 2] + r[2, 1]) / s
        q[3] = 0.25 * s
    return quat_normalize(q)
