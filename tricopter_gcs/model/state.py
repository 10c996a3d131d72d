"""Layout of the rigid-body state vector, defined once.

``x = [x, y, z (NED, m), vn, ve, vd (NED, m/s), phi, theta, psi (rad, z-y-x Euler), p, q, r (FRD, rad/s)]``
as in the paper's linearisation (Section 4.1). The quaternion form used by the HIL plant replaces the three
Euler angles with ``q_frd_to_ned = [qw, qx, qy, qz]`` (13 states).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["X", "N_STATE", "Q", "N_STATE_QUAT", "RigidBodyState", "STATE_NAMES"]


class X:
    POS = slice(0, 3)
    VEL = slice(3, 6)
    EUL = slice(6, 9)
    RATE = slice(9, 12)
    PN, PE, PD, VN, VE, VD, PHI, THETA, PSI, P, Q, R = range(12)


N_STATE = 12
STATE_NAMES = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
               "p_rad_s", "q_rad_s", "r_rad_s")


class Q:
    POS = slice(0, 3)
    VEL = slice(3, 6)
    QUAT = slice(6, 10)
    RATE = slice(10, 13)
    QW, QX, QY, QZ = 6, 7, 8, 9
    P, Q, R = 10, 11, 12


N_STATE_QUAT = 13


@dataclass(frozen=True)
class RigidBodyState:
    """Named view of the Euler state vector (NED position/velocity, Euler angles, FRD body rates)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    euler_rad: np.ndarray
    rates_frd_rad_s: np.ndarray

    def to_vector(self) -> np.ndarray:
        return np.concatenate([self.pos_ned_m, self.vel_ned_m_s, self.euler_rad, self.rates_frd_rad_s]).astype(float)

    @classmethod
    def from_vector(cls, x: np.ndarray) -> "RigidBodyState":
        x = np.asarray(x, dtype=float)
        if x.shape != (N_STATE,):
            raise ValueError(f"state vector must have shape ({N_STATE},), got {x.shape}")
        return cls(x[X.POS].copy(), x[X.VEL].copy(), x[X.EUL].copy(), x[X.RATE].copy())

    @classmethod
    def hover(cls, z_m: float = 0.0) -> "RigidBodyState":
        z3 = np.zeros(3)
        return cls(np.array([0.0, 0.0, z_m]), z3.copy(), z3.copy(), z3.copy())
