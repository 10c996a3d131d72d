"""A documented, reproducible tuning procedure for the paper's cascade (``tricopter-gcs tune``).

The structure and every loop of Tables 2-5 are kept; only the numbers change. Design, per axis, on the
linearised model (12):

1. Rate loops (PI): ``kp = J w_r``, ``ki = kp w_r / 4`` (double closed-loop pole at -w_r/2 on J w' = u).
2. Attitude loops (P): ``kp = w_r / s`` (bandwidth separation ``s`` from the rate loop).
3. Velocity loops (PI): ``kp = kp_att / (s g)``; ``ki = kp (g kp) / 5`` (holds the steady roll that F_y needs).
4. Position x, y (P): ``kp = g kp_vel / s``.
5. Altitude (PID on u_z, hover feed-forward): triple pole at -w_z: ``kd = 3 m w_z``, ``kp = 3 m w_z^2``,
   ``ki = m w_z^3``.

Then a fixed grid over (w_r, s, horizontal speed limit) and then w_z is searched in order; each candidate must be stable on every linear chain
(:mod:`tricopter_gcs.control.loops`) and, in the nonlinear simulation of the paper's scenario, meet or beat every
Section 5 claim with every settling time at most the paper's figure and every torque within 0.05 N m. Among
those the smallest ``t_x/5 + t_z/10 + t_att/6 + max|tau|/0.05`` wins. The same inputs always give the same gains.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable

from tricopter_gcs.control.gains import PID, CascadeGains
from tricopter_gcs.control.loops import analyse_gains
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.sim.claims import evaluate_claims, meets_or_beats
from tricopter_gcs.sim.scenario import PAPER_SCENARIO, Scenario, simulate

__all__ = ["design_gains", "tune", "score_candidate", "TuneResult", "RATE_BANDWIDTHS_RAD_S", "SEPARATIONS",
           "Z_BANDWIDTHS_RAD_S", "GRID_SIZE"]

RATE_BANDWIDTHS_RAD_S = (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
SEPARATIONS = (2.0, 2.5, 3.0, 3.5, 4.0)
Z_BANDWIDTHS_RAD_S = (0.8, 1.0, 1.2, 1.5, 2.0)
MAX_SPEEDS_XY_M_S = (0.1, 0.15, 0.2, 0.3)
#: candidates scored by :func:`tune` (both stages)
GRID_SIZE = len(MAX_SPEEDS_XY_M_S) * len(RATE_BANDWIDTHS_RAD_S) * len(SEPARATIONS) + len(Z_BANDWIDTHS_RAD_S) - 1


def design_gains(v: TricopterParams, base: CascadeGains, w_r: float, sep: float, w_z: float,
                 max_speed_xy_m_s: float | None = None, name: str = "tuned") -> CascadeGains:
    g = v.gravity_m_s2
    loops = dict(base.loops)
    for axis, j in (("roll", v.jxx_kg_m2), ("pitch", v.jyy_kg_m2), ("yaw", v.jzz_kg_m2)):
        kp = j * w_r
        loops[f"rate.{axis}"] = PID(_r(kp), _r(kp * w_r / 4.0), 0.0)
        loops[f"attitude.{axis}"] = PID(_r(w_r / sep), 0.0, 0.0)
    kp_att = w_r / sep
    kp_vel = kp_att / (sep * g)
    ki_vel = kp_vel * (g * kp_vel) / 5.0
    for axis in ("x", "y"):
        loops[f"velocity.{axis}"] = PID(_r(kp_vel), _r(ki_vel), 0.0)
        loops[f"position.{axis}"] = PID(_r(g * kp_vel / sep), 0.0, 0.0)
    m = v.mass_kg
    loops["position.z"] = PID(_r(3 * m * w_z**2), _r(m * w_z**3), _r(3 * m * w_z))
    vmax = base.max_speed_xy_m_s if max_speed_xy_m_s is None else max_speed_xy_m_s
    desc = (f"tricopter-gcs tune: rate bandwidth {w_r:g} rad/s, loop separation {sep:g}, altitude poles "
            f"{w_z:g} rad/s, horizontal speed limit {vmax:g} m/s (tricopter_gcs/sim/tune.py)")
    return replace(base, loops=loops, name=name, description=desc, max_speed_xy_m_s=vmax)


def _r(x: float) -> float:
    """Gains are rounded to 4 significant digits, so the gain file is readable and exactly reproducible."""
    if x == 0.0:
        return 0.0
    return float(f"{x:.4g}")


@dataclass(frozen=True)
class TuneResult:
    gains: CascadeGains
    w_r_rad_s: float
    separation: float
    w_z_rad_s: float
    max_speed_xy_m_s: float
    score: float
    candidates_tried: int
    candidates_accepted: int


def _ratios(res) -> tuple[float, ...]:
    st = res.settling_times_s()
    return (st["x"] / 5.0, st["z"] / 10.0, st["attitude"] / 6.0, res.max_abs_torque_nm() / 0.05)


def _accept(v, gains, scenario):
    if not all(r.stable for r in analyse_gains(v, gains)):
        return None
    res = simulate(v, gains, scenario)
    if not res.ok:
        return None
    if not meets_or_beats(evaluate_claims(res)):
        return None
    ratios = _ratios(res)
    # meet or beat: every settling time at most the paper's figure, torques inside the bound
    if not all(math.isfinite(q) and q <= 1.0 for q in ratios):
        return None
    return sum(ratios)


def score_candidate(v: TricopterParams, base: CascadeGains, scenario: Scenario,
                    point: tuple[float, float, float, float]) -> float | None:
    """Score of one grid point ``(v_max, w_r, separation, w_z)``, or None when it fails a check. A top-level
    function of picklable arguments, so the grid can be scored anywhere (see :func:`tune`)."""
    vmax, w_r, sep, w_z = point
    return _accept(v, design_gains(v, base, w_r, sep, w_z, vmax), scenario)


def tune(v: TricopterParams, base: CascadeGains, scenario: Scenario = PAPER_SCENARIO,
         map_chunks: Callable | None = None, chunk: int = 10,
         progress: Callable[[int], None] | None = None) -> TuneResult:
    """Search the fixed grid (see module doc); raises ValueError when no candidate meets every claim.

    ``map_chunks(fn, items, chunk_size)`` (see :mod:`tricopter_gcs.parallel`) decides where the candidates of each
    stage are scored; without it they are scored here, one after the other. The choice is made over the scores
    in grid order, so the result does not depend on where they were computed."""
    score = partial(score_candidate, v, base, scenario)

    def scores(points):
        if map_chunks is not None:
            return list(map_chunks(score, points, chunk, progress=progress).results)
        out = []
        for pt in points:
            out.append(score(pt))
            if progress is not None:
                progress(1)
        return out

    tried = accepted = 0
    best = None
    # lateral/yaw loops first, with the middle altitude bandwidth
    wz0 = Z_BANDWIDTHS_RAD_S[len(Z_BANDWIDTHS_RAD_S) // 2]
    stage1 = [(vmax, w_r, sep, wz0) for vmax in MAX_SPEEDS_XY_M_S for w_r in RATE_BANDWIDTHS_RAD_S
              for sep in SEPARATIONS]
    for (vmax, w_r, sep, _), s in zip(stage1, scores(stage1)):
        tried += 1
        if s is not None:
            accepted += 1
            if best is None or s < best[0]:
                best = (s, w_r, sep, wz0, vmax)
    if best is None:
        raise ValueError(f"no candidate of the tuning grid meets every claim ({tried} tried)")
    _, w_r, sep, _, vmax = best
    stage2 = [(vmax, w_r, sep, w_z) for w_z in Z_BANDWIDTHS_RAD_S if w_z != wz0]
    for (_, _, _, w_z), s in zip(stage2, scores(stage2)):
        tried += 1
        if s is not None:
            accepted += 1
            if s < best[0]:
                best = (s, w_r, sep, w_z, vmax)
    s, w_r, sep, w_z, vmax = best
    return TuneResult(design_gains(v, base, w_r, sep, w_z, vmax), w_r, sep, w_z, vmax, s, tried, accepted)
