"""The linearised model (12) as state-space matrices, and a numerical Jacobian of the nonlinear model.

State ``x = (x, y, z, u, v, w, phi, theta, psi, p, q, r)`` (NED, Euler, FRD rates) and input the wrench deviation
``du = (F_y, dF_z, tau_x, tau_y, tau_z)`` about level hover (F_z = -m g):

    phi'' = tau_x/Jxx, theta'' = tau_y/Jyy, psi'' = tau_z/Jzz, x'' = -g theta, y'' = g phi + F_y/m, z'' = dF_z/m.
"""
from __future__ import annotations

import numpy as np

from tricopter_gcs.model.dynamics import OK, derivative_euler
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["paper_linear_model", "numerical_jacobian", "hover_wrench"]


def hover_wrench(v: TricopterParams) -> np.ndarray:
    return np.array([0.0, 0.0, -v.weight_n, 0.0, 0.0, 0.0])


def paper_linear_model(v: TricopterParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of eq. (12): A (12x12), B (12x5) for inputs (F_y, dF_z, tau_x, tau_y, tau_z)."""
    g, m = v.gravity_m_s2, v.mass_kg
    a = np.zeros((12, 12))
    for i in range(3):
        a[i, 3 + i] = 1.0  # position' = velocity
        a[6 + i, 9 + i] = 1.0  # Euler' = body rates (small angles)
    a[3, 7] = -g  # x'' = -g theta
    a[4, 6] = g  # y'' = g phi
    b = np.zeros((12, 5))
    b[4, 0] = 1.0 / m
    b[5, 1] = 1.0 / m
    b[9, 2] = 1.0 / v.jxx_kg_m2
    b[10, 3] = 1.0 / v.jyy_kg_m2
    b[11, 4] = 1.0 / v.jzz_kg_m2
    return a, b


def numerical_jacobian(v: TricopterParams, x0: np.ndarray | None = None, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians of the nonlinear model (eqs. 9-11) at ``x0`` (default level hover) with
    respect to the state and the wrench inputs (F_y, F_z, tau_x, tau_y, tau_z)."""
    p = v.to_array()
    x0 = np.zeros(12) if x0 is None else np.asarray(x0, dtype=float)
    w0 = hover_wrench(v)
    f_ext = np.zeros(3)

    def f(x, w):
        out = np.empty(12)
        if derivative_euler(x, w, f_ext, p, out) != OK:
            raise ValueError("linearisation point is singular (theta = +-pi/2)")
        return out

    a = np.zeros((12, 12))
    for j in range(12):
        d = np.zeros(12)
        d[j] = eps
        a[:, j] = (f(x0 + d, w0) - f(x0 - d, w0)) / (2 * eps)
    b = np.zeros((12, 5))
    for k, j in enumerate((1, 2, 3, 4, 5)):
        d = np.zeros(6)
        d[j] = eps
        b[:, k] = (f(x0, w0 + d) - f(x0, w0 - d)) / (2 * eps)
    return a, b
