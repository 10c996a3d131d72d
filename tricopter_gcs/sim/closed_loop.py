"""Closed-loop simulation of the nonlinear model (eqs. 1-11) under the cascaded PID and allocation.

Fixed-step RK4 at the physics rate (default 1 kHz); the controller runs every ``ctrl_every`` physics steps
(default 4: 250 Hz) and its rotor speeds and tilt are held in between (zero-order hold). The whole loop is
one compiled kernel so a 40 s scenario runs in milliseconds and a Monte-Carlo batch runs in parallel.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from tricopter_gcs.control.cascade import N_CTRL_OUT, cascade_step
from tricopter_gcs.model.dynamics import OK, rk4_step_euler, wrench

__all__ = ["LOG_COLUMNS", "run_closed_loop", "run_batch", "STATUS_OK", "STATUS_SINGULAR", "STATUS_DIVERGED"]

STATUS_OK = 0
STATUS_SINGULAR = 1
STATUS_DIVERGED = 2

LOG_COLUMNS = (
    "t_s",
    "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
    "p_rad_s", "q_rad_s", "r_rad_s",
    "u_z_n", "u_phi_nm", "u_theta_nm", "u_psi_nm",
    "omega1_rad_s", "omega2_rad_s", "omega3_rad_s", "alpha_rad", "saturated",
    "fx_n", "fy_n", "fz_n", "tau_x_nm", "tau_y_nm", "tau_z_nm",
    "roll_sp_rad", "pitch_sp_rad", "yaw_sp_rad", "p_sp_rad_s", "q_sp_rad_s", "r_sp_rad_s",
    "vx_sp_m_s", "vy_sp_m_s",
)
N_LOG = len(LOG_COLUMNS)

#: position magnitude (m) beyond which a run is declared diverged
DIVERGED_POS_M = 1000.0


@njit(cache=True)
def run_closed_loop(x0, p, p_ctrl, g, lim, ulim, minv, sp, dt, ctrl_every, n_steps, log_every):
    """Simulate ``n_steps`` physics steps of ``dt`` from ``x0`` towards the set-point ``sp``.

    ``p`` is the plant's vehicle array, ``p_ctrl`` the controller's belief of it (feed-forward mass, actuator
    ranges); they differ in Monte-Carlo runs, where the controller only knows the nominal vehicle.

    Returns (log, status, n_logged): log rows follow :data:`LOG_COLUMNS`, one every ``log_every`` steps
    (the first at t = 0)."""
    n_log = n_steps // log_every + 1
    log = np.full((n_log, N_LOG), np.nan)
    st = np.zeros((4, 11))
    x = x0.copy()
    f_ext = np.zeros(3)
    ctrl = np.zeros(N_CTRL_OUT)
    wr = np.zeros(6)
    status = STATUS_OK
    k = 0
    dt_c = dt * ctrl_every
    for i in range(n_steps + 1):
        if i % ctrl_every == 0:
            ctrl = cascade_step(x, sp, g, lim, ulim, st, dt_c, p_ctrl, minv)
            wr = wrench(ctrl[4], ctrl[5], ctrl[6], ctrl[7], p)
        if i % log_every == 0 and k < n_log:
            row = log[k]
            row[0] = i * dt
            row[1:13] = x
            row[13:22] = ctrl[0:9]
            row[22:28] = wr
            row[28:36] = ctrl[9:17]
            k += 1
        if i == n_steps:
            break
        xn, s = rk4_step_euler(x, wr, f_ext, p, dt)
        if s != OK:
            status = STATUS_SINGULAR
            break
        bad = False
        for j in range(12):
            if not math.isfinite(xn[j]):
                bad = True
        if bad or abs(xn[0]) + abs(xn[1]) + abs(xn[2]) > DIVERGED_POS_M:
            status = STATUS_DIVERGED
            break
        x = xn
    return log, status, k


@njit(cache=True, parallel=True)
def run_batch(x0s, ps, p_ctrl, g, lim, ulims, minvs, sp, dt, ctrl_every, n_steps, log_every, cols):
    """Monte-Carlo batch: run ``len(ps)`` independent vehicles in parallel. Returns (logs, status) with logs of
    shape (n_runs, n_log, len(cols)) holding only the selected log columns."""
    n = ps.shape[0]
    n_log = n_steps // log_every + 1
    out = np.full((n, n_log, cols.shape[0]), np.nan)
    status = np.zeros(n, dtype=np.int64)
    for r in prange(n):
        log, s, k = run_closed_loop(x0s[r], ps[r], p_ctrl, g, lim, ulims[r], minvs[r], sp, dt, ctrl_every, n_steps,
                                    log_every)
        status[r] = s
        for j in range(cols.shape[0]):
            out[r, :, j] = log[:, cols[j]]
    return out, status
