"""Control allocation of Section 4.2: the mixer M of eq. (13), its inverse, rotor speeds and tilt.

``u = [u_z, u_phi, u_theta, u_psi] = [F_z, tau_x, tau_y, tau_z]`` (N, N m, FRD) and
``Omega = [w1^2, w2^2, w3^2 cos(alpha), w3^2 sin(alpha)]``; ``u = M Omega``.

Two errata of the printed paper are handled here (see ``docs/paper-fidelity.md``):
- eq. (14), the printed inverse, is not the inverse of eq. (13): the u_theta coefficient of Omega_1,2 carries a
  spurious factor l, and Omega_4 lacks a factor 1/l. :func:`mixer_inverse_as_printed` keeps the printed form
  so a test can show it; the toolkit uses the exact inverse.
- "w3 = sqrt(Omega_3 + Omega_4^2)" is dimensionally inconsistent; w3^2 = sqrt(Omega_3^2 + Omega_4^2).

``exact_tau_y=True`` keeps the -kd w3^2 sin(alpha) term of tau_y (eq. 8) that the paper neglects in M, so
that allocation followed by eq. (8) reproduces u exactly; the paper's scheme (``False``) is the default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tricopter_gcs.model.vehicle import P, TricopterParams

__all__ = [
    "mixer_matrix",
    "mixer_inverse",
    "mixer_inverse_as_printed",
    "allocate",
    "control_limits",
    "HoverTrim",
    "hover_trim",
    "lateral_force",
]


def mixer_matrix(v: TricopterParams, exact_tau_y: bool = False) -> np.ndarray:
    """M of eq. (13) (4x4). With ``exact_tau_y`` the (tau_y, Omega_4) entry is -kd instead of 0."""
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l, l1, l2 = v.arm_length_m, v.l1_m, v.l2_m
    return np.array(
        [
            [-kt, -kt, -kt, 0.0],
            [-l1 * kt, l1 * kt, 0.0, 0.0],
            [l2 * kt, l2 * kt, -l * kt, -kd if exact_tau_y else 0.0],
            [-kd, -kd, -kd, l * kt],
        ]
    )


def mixer_inverse(v: TricopterParams, exact_tau_y: bool = False) -> np.ndarray:
    """The inverse of :func:`mixer_matrix` (computed, not the printed eq. 14)."""
    return np.linalg.inv(mixer_matrix(v, exact_tau_y))


def mixer_inverse_as_printed(v: TricopterParams) -> np.ndarray:
    """Eq. (14) exactly as printed in the paper (for the erratum check; do not fly with it)."""
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l, l1, l2 = v.arm_length_m, v.l1_m, v.l2_m
    a = l / (2 * kt * (l + l2))
    return np.array(
        [
            [-a, -1 / (2 * l1 * kt), a, 0.0],
            [-a, 1 / (2 * l1 * kt), a, 0.0],
            [-l2 / (kt * (l + l2)), 0.0, -1 / (kt * (l + l2)), 0.0],
            [-kd / kt**2, 0.0, 0.0, 1 / kt],
        ]
    )


def control_limits(v: TricopterParams) -> np.ndarray:
    """The control limits of Section 5 as printed, (4, 2) rows [lo, hi] for u_z, u_phi, u_theta, u_psi:
    u_z in (-2 kt wmax^2, 0), u_phi in +-l1 kt wmax^2, u_theta in (-l2 kt wmax^2, 2 l2 kt wmax^2),
    u_psi in (-2 kd wmax^2, l kt wmax^2)."""
    w2 = v.omega_max_rad_s**2
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    return np.array(
        [
            [-2 * kt * w2, 0.0],
            [-v.l1_m * kt * w2, v.l1_m * kt * w2],
            [-v.l2_m * kt * w2, 2 * v.l2_m * kt * w2],
            [-2 * kd * w2, v.arm_length_m * kt * w2],
        ]
    )


@njit(cache=True)
def allocate(u, minv, p):
    """Rotor speeds and tilt for the demand ``u`` (Section 4.2) with saturation to the motor's
    [omega_min, omega_max] and the servo's [tilt_min, tilt_max].

    Returns ``[w1, w2, w3, alpha, saturated]`` (rad/s, rad, 0/1)."""
    om = np.zeros(4)
    for i in range(4):
        for j in range(4):
            om[i] += minv[i, j] * u[j]
    wmin2 = p[P.OMEGA_MIN] ** 2
    wmax2 = p[P.OMEGA_MAX] ** 2
    sat = 0.0
    out = np.empty(5)
    for i in range(2):
        o = om[i]
        if o < wmin2:
            o = wmin2
            sat = 1.0
        elif o > wmax2:
            o = wmax2
            sat = 1.0
        out[i] = math.sqrt(o)
    w3sq = math.sqrt(om[2] * om[2] + om[3] * om[3])
    alpha = math.atan2(om[3], om[2])
    if alpha < p[P.TILT_MIN]:
        alpha = p[P.TILT_MIN]
        sat = 1.0
    elif alpha > p[P.TILT_MAX]:
        alpha = p[P.TILT_MAX]
        sat = 1.0
    if w3sq < wmin2:
        w3sq = wmin2
        sat = 1.0
    elif w3sq > wmax2:
        w3sq = wmax2
        sat = 1.0
    out[2] = math.sqrt(w3sq)
    out[3] = alpha
    out[4] = sat
    return out


def lateral_force(v: TricopterParams, w3_rad_s: float, alpha_rad: float) -> float:
    """The second allocation of Section 4.2: u_y = F_y = -kt w3^2 sin(alpha) (N, FRD)."""
    return -v.kt_n_per_rad2_s2 * w3_rad_s**2 * math.sin(alpha_rad)


@dataclass(frozen=True)
class HoverTrim:
    """Exact steady hover of the full model (eq. 8): zero net torque, net force equal to the weight.

    F_y = -kt w3^2 sin(alpha) is not zero in hover, so the vehicle hangs at a small roll angle that tilts
    the total force vertical (tan(roll) = F_y / F_z)."""

    omega_rad_s: tuple[float, float, float]
    alpha_rad: float
    roll_rad: float
    rotor_thrust_n: tuple[float, float, float]
    force_frd_n: tuple[float, float, float]
    #: the demand [u_z, u_phi, u_theta, u_psi] as the paper's mixer M (eq. 13) sees this trim: its u_theta
    #: carries kd w3^2 sin(alpha), the tau_y term M neglects, so that allocate(u, mixer_inverse(v)) gives the trim
    u: tuple[float, float, float, float]

    @property
    def u_z_n(self) -> float:
        return self.u[0]


def hover_trim(v: TricopterParams) -> HoverTrim:
    """Solve the hover equilibrium of eq. (8) with all its terms (no small-angle assumptions)."""
    kt, kd = v.kt_n_per_rad2_s2, v.kd_nm_per_rad2_s2
    l, l2 = v.arm_length_m, v.l2_m

    # tau_y = 0: 2 a l2 kt = o3 (l kt cos(alpha) + kd sin(alpha)), a = w1^2 = w2^2 (tau_x = 0)
    def ratio(al: float) -> float:  # 2a / o3
        return (l * kt * math.cos(al) + kd * math.sin(al)) / (l2 * kt)

    # tau_z = 0: l kt o3 sin(alpha) = kd (2a + o3 cos(alpha))
    def tz(al: float) -> float:
        return l * kt * math.sin(al) - kd * (ratio(al) + math.cos(al))

    lo, hi = 0.0, math.pi / 2 - 1e-9
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if tz(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    al = 0.5 * (lo + hi)
    ca, sa = math.cos(al), math.sin(al)
    # |F| = m g : kt o3 sqrt((ratio + ca)^2 + sa^2) = m g
    o3 = v.weight_n / (kt * math.hypot(ratio(al) + ca, sa))
    a = 0.5 * ratio(al) * o3
    w12, w3 = math.sqrt(a), math.sqrt(o3)
    fy = -kt * o3 * sa
    fz = -kt * (2 * a + o3 * ca)
    # world y-force cos(roll) F_y - sin(roll) F_z = 0  ->  tan(roll) = F_y / F_z (both < 0: roll > 0)
    roll = math.atan(fy / fz)
    u = (fz, 0.0, l2 * kt * 2 * a - l * kt * o3 * ca, l * kt * o3 * sa - kd * (2 * a + o3 * ca))
    return HoverTrim(
        omega_rad_s=(w12, w12, w3),
        alpha_rad=al,
        roll_rad=roll,
        rotor_thrust_n=(kt * a, kt * a, kt * o3),
        force_frd_n=(0.0, fy, fz),
        u=u,
    )
