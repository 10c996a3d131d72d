"""Monte-Carlo batch of the paper scenario with randomised vehicles (pure; compiled and parallel).

Each run draws mass (+-10 %), each principal inertia (+-20 %), kt and kd (+-10 %) uniformly, and an initial
attitude (roll, pitch uniform in +-0.2 rad, yaw in +-0.5 rad), from a seeded generator. The plant flies the
randomised vehicle; the controller knows only the nominal one (its mixer, control limits and hover feed-forward),
as on a real vehicle.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.allocation import control_limits, mixer_inverse
from tricopter_gcs.model.vehicle import P, TricopterParams
from tricopter_gcs.sim.closed_loop import LOG_COLUMNS, STATUS_OK, run_batch
from tricopter_gcs.sim.metrics import ATTITUDE_BAND_RAD, SETTLE_FRACTION, settling_time
from tricopter_gcs.sim.scenario import PAPER_SCENARIO, Scenario

__all__ = ["MonteCarloResult", "monte_carlo", "SPREAD"]

#: relative half-widths of the uniform distributions
SPREAD = {"mass": 0.10, "inertia": 0.20, "kt": 0.10, "kd": 0.10}
INITIAL_TILT_RAD = 0.2
INITIAL_YAW_RAD = 0.5
_COLS = ("t_s", "x_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad", "tau_x_nm", "tau_y_nm", "tau_z_nm")


@dataclass(frozen=True)
class MonteCarloResult:
    runs: int
    seed: int
    settling_time_s: dict[str, np.ndarray]
    max_abs_torque_nm: np.ndarray
    status: np.ndarray
    wall_time_s: float

    def summary(self) -> dict:
        out = {"runs": self.runs, "seed": self.seed, "wall_time_s": self.wall_time_s,
               "runs_per_s": self.runs / self.wall_time_s if self.wall_time_s > 0 else math.inf,
               "diverged": int(np.sum(self.status != STATUS_OK)), "settling_time_s": {}}
        for k, v in self.settling_time_s.items():
            ok = v[np.isfinite(v)]
            out["settling_time_s"][k] = {
                "settled": int(ok.size),
                "not_settled": int(v.size - ok.size),
                "mean": float(np.mean(ok)) if ok.size else math.nan,
                "std": float(np.std(ok)) if ok.size else math.nan,
                "p05": float(np.percentile(ok, 5)) if ok.size else math.nan,
                "p50": float(np.percentile(ok, 50)) if ok.size else math.nan,
                "p95": float(np.percentile(ok, 95)) if ok.size else math.nan,
                "max": float(np.max(ok)) if ok.size else math.nan,
            }
        t = self.max_abs_torque_nm[np.isfinite(self.max_abs_torque_nm)]
        out["max_abs_torque_nm"] = {"p50": float(np.percentile(t, 50)) if t.size else math.nan,
                                    "p95": float(np.percentile(t, 95)) if t.size else math.nan}
        return out


def monte_carlo(
    vehicle: TricopterParams,
    gains: CascadeGains,
    runs: int,
    seed: int = 0,
    scenario: Scenario = PAPER_SCENARIO,
    chunk: int = 50,
    progress: Callable[[int], None] | None = None,
) -> MonteCarloResult:
    rng = np.random.default_rng(seed)
    sc = replace(scenario, log_rate_hz=50.0)
    n_steps, log_every = sc.n_steps, sc.log_every
    base_p = vehicle.to_array()
    ps = np.repeat(base_p[None, :], runs, axis=0)
    u = lambda n: rng.uniform(-1.0, 1.0, n)  # noqa: E731
    ps[:, P.MASS] *= 1 + SPREAD["mass"] * u(runs)
    for k in (P.JXX, P.JYY, P.JZZ):
        ps[:, k] *= 1 + SPREAD["inertia"] * u(runs)
    ps[:, P.KT] *= 1 + SPREAD["kt"] * u(runs)
    ps[:, P.KD] *= 1 + SPREAD["kd"] * u(runs)
    x0s = np.zeros((runs, 12))
    x0s[:, :] = np.asarray(sc.initial_state)
    x0s[:, 6] = INITIAL_TILT_RAD * u(runs)
    x0s[:, 7] = INITIAL_TILT_RAD * u(runs)
    x0s[:, 8] = INITIAL_YAW_RAD * u(runs)
    # the controller knows only the nominal vehicle: its mixer, limits and feed-forward mass
    minv = mixer_inverse(vehicle, sc.exact_tau_y)
    ulim = control_limits(vehicle)
    minvs = np.repeat(minv[None], runs, axis=0)
    ulims = np.repeat(ulim[None], runs, axis=0)
    cols = np.array([LOG_COLUMNS.index(c) for c in _COLS], dtype=np.int64)
    g, lim, sp = gains.gains_array(), gains.limits_array(), sc.setpoint()
    # warm-up compile on one tiny run (not timed)
    run_batch(x0s[:1], ps[:1], base_p, g, lim, ulims[:1], minvs[:1], sp, sc.dt_s, sc.ctrl_every, 8, log_every, cols)
    t0 = time.perf_counter()
    logs = np.empty((runs, n_steps // log_every + 1, cols.size))
    status = np.empty(runs, dtype=np.int64)
    for a in range(0, runs, chunk):
        b = min(runs, a + chunk)
        lg, stt = run_batch(x0s[a:b], ps[a:b], base_p, g, lim, ulims[a:b], minvs[a:b], sp, sc.dt_s, sc.ctrl_every,
                            n_steps, log_every, cols)
        logs[a:b] = lg
        status[a:b] = stt
        if progress is not None:
            progress(b - a)
    wall = time.perf_counter() - t0
    t = logs[0, :, 0]
    st = {k: np.full(runs, math.nan) for k in ("x", "z", "attitude")}
    tq = np.full(runs, math.nan)
    tx, tz = sc.target_ned_m[0], sc.target_ned_m[2]
    for r in range(runs):
        if status[r] != STATUS_OK:
            continue
        lg = logs[r]
        st["x"][r] = settling_time(t, lg[:, 1], tx, max(abs(tx - sc.initial_state[0]) * SETTLE_FRACTION, 1e-3))
        st["z"][r] = settling_time(t, lg[:, 2], tz, max(abs(tz - sc.initial_state[2]) * SETTLE_FRACTION, 1e-3))
        sel = t >= t[-1] - 5.0
        att = [settling_time(t, lg[:, j], float(np.mean(lg[sel, j])), ATTITUDE_BAND_RAD) for j in (3, 4, 5)]
        st["attitude"][r] = math.nan if any(math.isnan(a) for a in att) else max(att)
        tq[r] = float(np.max(np.abs(lg[:, 6:9])))
    return MonteCarloResult(runs, seed, st, tq, status, wall)
