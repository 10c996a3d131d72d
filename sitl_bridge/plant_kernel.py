"""The plant's compiled step (numba, pure): rotor and servo dynamics, ground contact, integration.

:func:`advance` steps the foundation's nonlinear model: every sub-step calls
:func:`tricopter_gcs.model.dynamics.wrench` (eq. 8) and :func:`tricopter_gcs.model.dynamics.rk4_step_quat`
(eqs. 9, 11 with a quaternion); the rigid-body equations are not copied here. It adds:

- first-order rotor-speed dynamics, ``dw/dt = (w_cmd - w) / motor_time_constant_s`` (exact discretisation);
- the tilt servo: first-order lag (``servo_time_constant_s``) with a rate limit (``servo_rate_max_rad_s``);
- ground contact through the contact points (the landing gear's feet first, then the rotor hubs and the top
  of the fuselage, so a vehicle that tips over lies on its arms): a normal spring-damper against a flat floor
  (the floor only pushes: ``F_n = max(0, k d + c d_dot)`` for a penetration d) and Coulomb friction: a foot
  that sticks is held by a tangential spring-damper (the same k and c) to the point where it touched, until
  that force exceeds ``friction_static F_n``; then it slides with ``friction_sliding F_n`` against its
  velocity until it slows below the stick speed and sticks again, its spring holding the last sliding force
  (no creep under a steady push below friction). A stiff contact is integrated stably by sub-steps of at
  most ``h_contact`` whenever a contact point can reach the floor within the step;
- the IMU's inputs: the step's mean specific force (FRD: rotor, drag and contact forces over the mass, the
  touchdown impulse included) and mean kinematic acceleration (NED, ``dv / dt``);
- isotropic linear drag against the wind and an external push at the CG, as the model's external force.

The parameter arrays are built by :func:`aux_array` and :func:`gear_array` (their layouts are this module's).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

from tricopter_gcs.model.dynamics import rk4_step_quat, wrench
from tricopter_gcs.model.frames import quat_to_rot_frd_to_ned
from tricopter_gcs.model.vehicle import P, LandingGear

__all__ = ["advance", "aux_array", "set_push", "gear_array", "N_CONTACT_STATE", "STICK_SPEED_M_S"]

# aux array layout: drag coefficient, wind (NED), push at the CG (NED, N)
A_DRAG, A_WN, A_WE, A_WD, A_PN, A_PE, A_PD = range(7)
N_AUX = 7
# gear array layout: per-foot k, c, friction static / sliding, floor z (NED), stick speed
G_K, G_C, G_MUS, G_MUK, G_FLOOR, G_VSTICK = range(6)
N_GEAR = 6
# contact state per point: in contact, sliding, anchor north, anchor east (where the sticking foot is held)
C_IN, C_SLIP, C_AN, C_AE = range(4)
N_CONTACT_STATE = 4

#: a sliding foot sticks again below this speed (m/s)
STICK_SPEED_M_S = 0.005


def aux_array(drag_n_per_m_s: float, wind_ned_m_s: Sequence[float]) -> np.ndarray:
    """The kernel's ``aux`` for a drag coefficient and a steady wind (no push)."""
    aux = np.zeros(N_AUX)
    aux[A_DRAG] = drag_n_per_m_s
    aux[A_WN:A_WD + 1] = wind_ned_m_s
    return aux


def set_push(aux: np.ndarray, force_ned_n: np.ndarray) -> None:
    """Set the external force at the CG (NED, N) in ``aux``."""
    aux[A_PN:A_PD + 1] = force_ned_n


def gear_array(gear: LandingGear, floor_z_m: float) -> np.ndarray:
    """The kernel's ``gp`` for a landing gear and the floor's NED z."""
    gp = np.zeros(N_GEAR)
    gp[G_K] = gear.stiffness_n_per_m
    gp[G_C] = gear.damping_n_s_per_m
    gp[G_MUS] = gear.friction_static
    gp[G_MUK] = gear.friction_sliding
    gp[G_VSTICK] = STICK_SPEED_M_S
    gp[G_FLOOR] = floor_z_m
    return gp


@njit(cache=True)
def _contact_possible(x, pts, floor_z, g, dt):
    # can any contact point reach the floor within dt? (start state, falling with g, rotating at |w|)
    r = quat_to_rot_frd_to_ned(x[6:10])
    wmag = math.sqrt(x[10] * x[10] + x[11] * x[11] + x[12] * x[12])
    vz = x[5] if x[5] > 0.0 else 0.0
    for i in range(pts.shape[0]):
        z = x[2] + r[2, 0] * pts[i, 0] + r[2, 1] * pts[i, 1] + r[2, 2] * pts[i, 2]
        reach = math.sqrt(pts[i, 0] ** 2 + pts[i, 1] ** 2 + pts[i, 2] ** 2)
        if z + (vz + wmag * reach) * dt + 0.5 * g * dt * dt + 0.002 >= floor_z:
            return True
    return False


@njit(cache=True)
def _contact_wrench(x, pts, gp, cs, f_ned, tau_frd, fn):
    """Contact forces of all points for the state x (held over the sub-step): adds the NED force to f_ned
    and the torque about the CG (FRD) to tau_frd, writes the normal forces into fn, updates cs."""
    r = quat_to_rot_frd_to_ned(x[6:10])
    k, c = gp[G_K], gp[G_C]
    mus, muk = gp[G_MUS], gp[G_MUK]
    floor_z = gp[G_FLOOR]
    w0, w1, w2 = x[10], x[11], x[12]
    for i in range(pts.shape[0]):
        rx, ry, rz = pts[i, 0], pts[i, 1], pts[i, 2]
        oz = r[2, 0] * rx + r[2, 1] * ry + r[2, 2] * rz
        d = x[2] + oz - floor_z
        if d <= 0.0:
            cs[i, C_IN] = 0.0
            cs[i, C_SLIP] = 0.0
            fn[i] = 0.0
            continue
        ox = r[0, 0] * rx + r[0, 1] * ry + r[0, 2] * rz
        oy = r[1, 0] * rx + r[1, 1] * ry + r[1, 2] * rz
        # velocity of the point: v + R (w x r)
        bx = w1 * rz - w2 * ry
        by = w2 * rx - w0 * rz
        bz = w0 * ry - w1 * rx
        vn = x[3] + r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz
        ve = x[4] + r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz
        vd = x[5] + r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz
        f_n = k * d + c * vd
        if f_n < 0.0:
            f_n = 0.0  # the floor does not pull
        pn = x[0] + ox
        pe = x[1] + oy
        if cs[i, C_IN] == 0.0:  # touches: held where it touched
            cs[i, C_IN] = 1.0
            cs[i, C_SLIP] = 0.0
            cs[i, C_AN] = pn
            cs[i, C_AE] = pe
        vt = math.sqrt(vn * vn + ve * ve)
        ftn = 0.0
        fte = 0.0
        if cs[i, C_SLIP] != 0.0:
            if vt < gp[G_VSTICK]:
                # slowed down: sticks, its spring holding the last sliding force (anchor kept)
                cs[i, C_SLIP] = 0.0
            else:
                ftn = -muk * f_n * vn / vt
                fte = -muk * f_n * ve / vt
                cs[i, C_AN] = pn + ftn / k
                cs[i, C_AE] = pe + fte / k
        if cs[i, C_SLIP] == 0.0:
            ftn = -k * (pn - cs[i, C_AN]) - c * vn
            fte = -k * (pe - cs[i, C_AE]) - c * ve
            ft = math.sqrt(ftn * ftn + fte * fte)
            if ft > mus * f_n:  # static friction exceeded: slides
                cs[i, C_SLIP] = 1.0
                s = muk * f_n / ft
                ftn *= s
                fte *= s
                cs[i, C_AN] = pn + ftn / k
                cs[i, C_AE] = pe + fte / k
        fz = -f_n
        f_ned[0] += ftn
        f_ned[1] += fte
        f_ned[2] += fz
        # torque about the CG in FRD: r x (R^T F)
        fx = r[0, 0] * ftn + r[1, 0] * fte + r[2, 0] * fz
        fy = r[0, 1] * ftn + r[1, 1] * fte + r[2, 1] * fz
        fzb = r[0, 2] * ftn + r[1, 2] * fte + r[2, 2] * fz
        tau_frd[0] += ry * fzb - rz * fy
        tau_frd[1] += rz * fx - rx * fzb
        tau_frd[2] += rx * fy - ry * fx
        fn[i] = f_n


@njit(cache=True)
def advance(x, act, cmd, p, aux, dt, nsub_air, h_contact, pts, nfeet, gp, cs, sf_out, acc_out, fn_out):
    """Advance the plant by ``dt`` seconds, in place: ``nsub_air`` equal sub-steps, or sub-steps of at most
    ``h_contact`` when a contact point can reach the floor within the step.

    x: 13-state (pos NED, vel NED, q_frd_to_ned, rates FRD); act: [w1, w2, w3, alpha] actual actuator
    state; cmd: [w1, w2, w3, alpha] commands; p: ``TricopterParams.to_array()``; aux: [drag, wind n, e, d,
    push n, e, d (N, at the CG)];
    pts: (n, 3) contact points (FRD from the CG; the first ``nfeet`` are the feet); gp: gear array; cs:
    (n, 4) contact state. Each sub-step holds the rotor wrench and the contact forces of its start state and
    integrates the model (:func:`rk4_step_quat`). Writes the step's mean specific force (FRD, m/s^2), mean
    kinematic acceleration (NED, m/s^2) and mean normal force per point (N) into sf_out / acc_out / fn_out.
    Returns how many feet touch the floor at the end of the step."""
    m = p[P.MASS]
    g = p[P.G]
    npts = pts.shape[0]
    contact = _contact_possible(x, pts, gp[G_FLOOR], g, dt)
    nsub = nsub_air
    if contact:
        nc = int(math.ceil(dt / h_contact - 1e-9))
        if nc > nsub:
            nsub = nc
    else:
        for i in range(npts):
            cs[i, C_IN] = 0.0
            cs[i, C_SLIP] = 0.0
    h = dt / nsub
    tau_m = p[P.MOTOR_TAU]
    tau_s = p[P.SERVO_TAU]
    km = 1.0 - math.exp(-h / tau_m)
    ks = 1.0 - math.exp(-h / tau_s)
    rate_step = p[P.SERVO_RATE] * h
    drag = aux[A_DRAG]
    f_ext = np.zeros(3)
    tau_c = np.zeros(3)
    fn = np.zeros(npts)
    v0 = np.empty(3)
    for i in range(3):
        v0[i] = x[3 + i]
        sf_out[i] = 0.0
    for i in range(npts):
        fn_out[i] = 0.0
    for _ in range(nsub):
        for i in range(3):
            act[i] += km * (cmd[i] - act[i])
            if act[i] < 0.0:
                act[i] = 0.0
        da = ks * (cmd[3] - act[3])
        if da > rate_step:
            da = rate_step
        elif da < -rate_step:
            da = -rate_step
        act[3] += da
        if act[3] < p[P.TILT_MIN]:
            act[3] = p[P.TILT_MIN]
        elif act[3] > p[P.TILT_MAX]:
            act[3] = p[P.TILT_MAX]
        wr = wrench(act[0], act[1], act[2], act[3], p)
        for i in range(3):
            f_ext[i] = -drag * (x[3 + i] - aux[A_WN + i]) + aux[A_PN + i]
        if contact:
            tau_c[:] = 0.0
            _contact_wrench(x, pts, gp, cs, f_ext, tau_c, fn)
            for i in range(3):
                wr[3 + i] += tau_c[i]
            for i in range(npts):
                fn_out[i] += fn[i] * h
        r = quat_to_rot_frd_to_ned(x[6:10])
        for i in range(3):
            sf_out[i] += (wr[i] + r[0, i] * f_ext[0] + r[1, i] * f_ext[1] + r[2, i] * f_ext[2]) * h / m
        x[:] = rk4_step_quat(x, wr, f_ext, p, h)
    for i in range(3):
        sf_out[i] /= dt
        acc_out[i] = (x[3 + i] - v0[i]) / dt
    for i in range(npts):
        fn_out[i] /= dt
    r = quat_to_rot_frd_to_ned(x[6:10])
    n_in = 0
    for i in range(nfeet):
        if x[2] + r[2, 0] * pts[i, 0] + r[2, 1] * pts[i, 1] + r[2, 2] * pts[i, 2] > gp[G_FLOOR]:
            n_in += 1
    return n_in
