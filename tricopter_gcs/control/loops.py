"""Linear analysis of the cascade, loop by loop, on the linearised model (12) of the paper.

Each chain is the paper's loop structure around eq. (12) in continuous time with an ideal (unsaturated)
allocation: derivative terms act on the measurement, as in eq. (15). For the lateral chains the velocity loop
drives the angle that eq. (12) allows (x: theta with sign -1, y: phi), so both reduce to

    v' = g a,   a' = w,   J w' = u,   w_d = PID_att(a_d - a),   u = PID_rate(w_d - w),
    a_d = PID_vel(v_d - v),   v_d = kp_pos (p_d - p).

:func:`chain_eigenvalues` returns the closed-loop eigenvalues with the loops closed from the inside out
(``rate``, ``attitude``, ``velocity``, ``position``), which is the evidence for what the published gains can do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tricopter_gcs.control.gains import PID, CascadeGains
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["LoopReport", "lateral_chain", "yaw_chain", "z_chain", "chain_eigenvalues", "analyse_gains"]


@dataclass(frozen=True)
class LoopReport:
    axis: str
    level: str
    eigenvalues: tuple[complex, ...]

    @property
    def stable(self) -> bool:
        return max(e.real for e in self.eigenvalues) < 0.0

    @property
    def max_real(self) -> float:
        return max(e.real for e in self.eigenvalues)

    @property
    def min_damping(self) -> float:
        zs = [(-e.real / abs(e)) for e in self.eigenvalues if abs(e.imag) > 1e-9]
        return min(zs) if zs else 1.0

    def to_dict(self) -> dict:
        return {
            "axis": self.axis,
            "loops_closed": self.level,
            "stable": self.stable,
            "max_real_part_1_s": self.max_real,
            "min_damping_ratio": self.min_damping,
            "eigenvalues": [[e.real, e.imag] for e in self.eigenvalues],
        }


def lateral_chain(j: float, g: float, rate: PID, att: PID, vel: PID | None, pos_kp: float | None) -> np.ndarray:
    """State matrix of the lateral chain with the given loops closed (vel/pos ``None`` = open there).

    States: [w, Iw, a, Ia] (+ [v, Iv]) (+ [p]). Set-points of the outermost closed loop are zero."""
    n = 4 + (2 if vel is not None else 0) + (1 if pos_kp is not None else 0)
    a_m = np.zeros((n, n))
    W, IW, A, IA = 0, 1, 2, 3
    V, IV, PP = 4, 5, 6
    # a_d as a linear function of the state (row vector)
    ad = np.zeros(n)
    if vel is not None:
        vd = np.zeros(n)
        if pos_kp is not None:
            vd[PP] = -pos_kp
        # a_d = kp (vd - v) + ki Iv - kd v' ;  v' = g a
        ad += vel.kp * vd
        ad[V] -= vel.kp
        ad[IV] += vel.ki
        ad[A] -= vel.kd * g
        # Iv' = vd - v
        a_m[IV] += vd
        a_m[IV, V] -= 1.0
        a_m[V, A] = g
        if pos_kp is not None:
            a_m[PP, V] = 1.0
    # w_d = kp (a_d - a) + ki Ia - kd a' ; a' = w
    wd = att.kp * ad
    wd[A] -= att.kp
    wd[IA] += att.ki
    wd[W] -= att.kd
    a_m[IA] += ad
    a_m[IA, A] -= 1.0
    a_m[A, W] = 1.0
    # u = kp (w_d - w) + ki Iw ; J w' = u  (kd of the rate loop acts on w', zero in every gain set here)
    u = rate.kp * wd
    u[W] -= rate.kp
    u[IW] += rate.ki
    if rate.kd != 0.0:
        # J w' = u - kd w'  ->  w' = u / (J + kd)
        a_m[W] = u / (j + rate.kd)
    else:
        a_m[W] = u / j
    a_m[IW] += wd
    a_m[IW, W] -= 1.0
    return a_m


def yaw_chain(j: float, rate: PID, att: PID | None) -> np.ndarray:
    return lateral_chain(j, 0.0, rate, att, None, None) if att is not None else np.array(
        [[-rate.kp / j, rate.ki / j], [-1.0, 0.0]]
    )


def z_chain(m: float, pos: PID) -> np.ndarray:
    """m z'' = kp (z_d - z) + ki Iz - kd z' (hover feed-forward cancels the weight). States [z, w, Iz]."""
    return np.array([[0.0, 1.0, 0.0], [-pos.kp / m, -pos.kd / m, pos.ki / m], [-1.0, 0.0, 0.0]])


def _drop_unused_states(a_m: np.ndarray) -> np.ndarray:
    """Remove states nothing depends on (an integrator whose ki is 0 has an all-zero column): such a state adds
    a structural eigenvalue 0 that says nothing about stability."""
    keep = [i for i in range(a_m.shape[0]) if np.any(a_m[:, i] != 0.0) or i == 0]
    while True:
        sub = a_m[np.ix_(keep, keep)]
        nk = [k for j, k in enumerate(keep) if np.any(sub[:, j] != 0.0)]
        if nk == keep:
            return sub
        keep = nk


def chain_eigenvalues(a_m: np.ndarray) -> tuple[complex, ...]:
    ev = np.linalg.eigvals(_drop_unused_states(a_m))
    return tuple(sorted((complex(e) for e in ev), key=lambda e: (-e.real, e.imag)))


def analyse_gains(v: TricopterParams, gains: CascadeGains) -> list[LoopReport]:
    """Eigenvalues of every loop of every axis, closed from the inside out."""
    g = v.gravity_m_s2
    out: list[LoopReport] = []
    for axis, j, angle, vel_axis, pos_axis in (
        ("roll/y", v.jxx_kg_m2, "roll", "y", "y"),
        ("pitch/x", v.jyy_kg_m2, "pitch", "x", "x"),
    ):
        rate, att = gains.pid("rate", angle), gains.pid("attitude", angle)
        vel, pos = gains.pid("velocity", vel_axis), gains.pid("position", pos_axis)
        r_only = np.array([[-rate.kp / j, rate.ki / j], [-1.0, 0.0]])
        out.append(LoopReport(axis, "rate", chain_eigenvalues(r_only)))
        out.append(LoopReport(axis, "rate+attitude", chain_eigenvalues(lateral_chain(j, g, rate, att, None, None))))
        out.append(LoopReport(axis, "rate+attitude+velocity", chain_eigenvalues(lateral_chain(j, g, rate, att, vel, None))))
        out.append(LoopReport(axis, "rate+attitude+velocity+position",
                              chain_eigenvalues(lateral_chain(j, g, rate, att, vel, pos.kp))))
    jz = v.jzz_kg_m2
    out.append(LoopReport("yaw", "rate", chain_eigenvalues(yaw_chain(jz, gains.pid("rate", "yaw"), None))))
    out.append(LoopReport("yaw", "rate+attitude",
                          chain_eigenvalues(yaw_chain(jz, gains.pid("rate", "yaw"), gains.pid("attitude", "yaw")))))
    out.append(LoopReport("z", "position", chain_eigenvalues(z_chain(v.mass_kg, gains.pid("position", "z")))))
    return out
