"""Monte-Carlo batch of the paper scenario with randomised vehicles (pure; compiled and parallel).

Each run draws mass (+-10 %), each principal inertia (+-20 %), kt and kd (+-10 %) uniformly, and an initial
attitude (roll, pitch uniform in +-0.2 rad, yaw in +-0.5 rad), from a seeded generator. The plant flies the
randomised vehicle; the controller knows only the nominal one (its mixer, control limits and hover feed-forward),
as on a real vehicle.

Random draws are derived per run, not per process: the draws of run ``i`` of ``N`` are fixed numbers of the
seeded stream (draw ``k`` of run ``i`` is number ``k N + i`` of ``PCG64(seed)``, the stream the batch has always
used), which :func:`run_chunk` reaches by jumping the generator ahead. So a chunk of runs can be computed
anywhere (this process, another process, another machine) and gives bit for bit the same runs as the whole batch
computed here, whatever the chunking. Each chunk reduces its runs to their metrics before returning, so memory
does not grow with the number of runs.

Where the chunks run is the caller's choice: ``monte_carlo(..., map_chunks=...)`` takes any mapper with the
signature of :meth:`tricopter_gcs.parallel.Executor.map_chunks` (this package does not import it: pure code
does no I/O); without one, the chunks run here, in order, on all cores (numba ``prange``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable, Sequence

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.allocation import control_limits, mixer_inverse
from tricopter_gcs.model.vehicle import P, TricopterParams
from tricopter_gcs.sim.closed_loop import LOG_COLUMNS, STATUS_OK, run_batch
from tricopter_gcs.sim.metrics import ATTITUDE_BAND_RAD, SETTLE_FRACTION, settling_time
from tricopter_gcs.sim.scenario import PAPER_SCENARIO, Scenario

__all__ = ["MonteCarloResult", "MonteCarloPlan", "ChunkMetrics", "monte_carlo", "plan_monte_carlo", "run_chunk",
           "run_draws", "SPREAD"]

#: relative half-widths of the uniform distributions
SPREAD = {"mass": 0.10, "inertia": 0.20, "kt": 0.10, "kd": 0.10}
INITIAL_TILT_RAD = 0.2
INITIAL_YAW_RAD = 0.5
_COLS = ("t_s", "x_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad", "tau_x_nm", "tau_y_nm", "tau_z_nm")
#: uniform draws per run, in the order the stream holds them (one block of N per quantity)
N_DRAWS = 9
_D_MASS, _D_JXX, _D_JYY, _D_JZZ, _D_KT, _D_KD, _D_ROLL, _D_PITCH, _D_YAW = range(N_DRAWS)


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


@dataclass(frozen=True)
class MonteCarloPlan:
    """Everything a chunk of runs needs (small and picklable: no per-run arrays)."""

    runs: int
    seed: int
    nominal_p: np.ndarray
    initial_state: np.ndarray
    minv: np.ndarray
    ulim: np.ndarray
    gains: np.ndarray
    limits: np.ndarray
    setpoint: np.ndarray
    dt_s: float
    ctrl_every: int
    n_steps: int
    log_every: int
    target_x_m: float
    target_z_m: float
    initial_x_m: float
    initial_z_m: float


@dataclass(frozen=True)
class ChunkMetrics:
    """Per-run metrics of a chunk of runs (in the order of the chunk's run indices)."""

    settling_x_s: np.ndarray
    settling_z_s: np.ndarray
    settling_attitude_s: np.ndarray
    max_abs_torque_nm: np.ndarray
    status: np.ndarray


def plan_monte_carlo(vehicle: TricopterParams, gains: CascadeGains, runs: int, seed: int = 0,
                     scenario: Scenario = PAPER_SCENARIO) -> MonteCarloPlan:
    sc = replace(scenario, log_rate_hz=50.0)
    return MonteCarloPlan(
        runs=int(runs), seed=int(seed), nominal_p=vehicle.to_array(),
        initial_state=np.asarray(sc.initial_state, dtype=float),
        # the controller knows only the nominal vehicle: its mixer, limits and feed-forward mass
        minv=mixer_inverse(vehicle, sc.exact_tau_y), ulim=control_limits(vehicle),
        gains=gains.gains_array(), limits=gains.limits_array(), setpoint=sc.setpoint(),
        dt_s=sc.dt_s, ctrl_every=sc.ctrl_every, n_steps=sc.n_steps, log_every=sc.log_every,
        target_x_m=float(sc.target_ned_m[0]), target_z_m=float(sc.target_ned_m[2]),
        initial_x_m=float(sc.initial_state[0]), initial_z_m=float(sc.initial_state[2]),
    )


def run_draws(runs: int, seed: int, indices: Sequence[int]) -> np.ndarray:
    """The uniform draws in [-1, 1) of the given runs of an ``runs``-run batch: shape (N_DRAWS, len(indices)).

    Draw ``k`` of run ``i`` is number ``k * runs + i`` of the stream of ``np.random.default_rng(seed)``; the
    generator jumps there (``PCG64.advance``), one jump per contiguous stretch of indices."""
    idx = np.asarray(indices, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= runs):
        raise ValueError(f"run indices must lie in [0, {runs}), got {idx.min()}..{idx.max()}")
    out = np.empty((N_DRAWS, idx.size))
    start = np.random.PCG64(seed).state
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    for seg in np.split(np.arange(idx.size), breaks):
        if seg.size == 0:
            continue
        first = int(idx[seg[0]])
        for k in range(N_DRAWS):
            bg = np.random.PCG64()
            bg.state = start
            bg.advance(k * runs + first)
            out[k, seg] = np.random.Generator(bg).uniform(-1.0, 1.0, seg.size)
    return out


def run_chunk(plan: MonteCarloPlan, indices: Sequence[int]) -> ChunkMetrics:
    """Fly the runs ``indices`` of the batch (in parallel over the cores numba may use) and reduce each to its
    settling times, peak torque and status. A top-level function of picklable arguments: it runs anywhere."""
    n = len(indices)
    u = run_draws(plan.runs, plan.seed, indices)
    ps = np.repeat(plan.nominal_p[None, :], n, axis=0)
    ps[:, P.MASS] *= 1 + SPREAD["mass"] * u[_D_MASS]
    for k, d in ((P.JXX, _D_JXX), (P.JYY, _D_JYY), (P.JZZ, _D_JZZ)):
        ps[:, k] *= 1 + SPREAD["inertia"] * u[d]
    ps[:, P.KT] *= 1 + SPREAD["kt"] * u[_D_KT]
    ps[:, P.KD] *= 1 + SPREAD["kd"] * u[_D_KD]
    x0s = np.zeros((n, 12))
    x0s[:, :] = plan.initial_state
    x0s[:, 6] = INITIAL_TILT_RAD * u[_D_ROLL]
    x0s[:, 7] = INITIAL_TILT_RAD * u[_D_PITCH]
    x0s[:, 8] = INITIAL_YAW_RAD * u[_D_YAW]
    minvs = np.repeat(plan.minv[None], n, axis=0)
    ulims = np.repeat(plan.ulim[None], n, axis=0)
    cols = np.array([LOG_COLUMNS.index(c) for c in _COLS], dtype=np.int64)
    logs, status = run_batch(x0s, ps, plan.nominal_p, plan.gains, plan.limits, ulims, minvs, plan.setpoint,
                             plan.dt_s, plan.ctrl_every, plan.n_steps, plan.log_every, cols)
    # the logged time column (row k at step k * log_every), whether or not a run diverged
    t = (np.arange(plan.n_steps // plan.log_every + 1) * plan.log_every) * plan.dt_s
    stx, stz, sta, tq = (np.full(n, math.nan) for _ in range(4))
    tx, tz = plan.target_x_m, plan.target_z_m
    band_x = max(abs(tx - plan.initial_x_m) * SETTLE_FRACTION, 1e-3)
    band_z = max(abs(tz - plan.initial_z_m) * SETTLE_FRACTION, 1e-3)
    sel = t >= t[-1] - 5.0
    for r in range(n):
        if status[r] != STATUS_OK:
            continue
        lg = logs[r]
        stx[r] = settling_time(t, lg[:, 1], tx, band_x)
        stz[r] = settling_time(t, lg[:, 2], tz, band_z)
        att = [settling_time(t, lg[:, j], float(np.mean(lg[sel, j])), ATTITUDE_BAND_RAD) for j in (3, 4, 5)]
        sta[r] = math.nan if any(math.isnan(a) for a in att) else max(att)
        tq[r] = float(np.max(np.abs(lg[:, 6:9])))
    return ChunkMetrics(stx, stz, sta, tq, status.astype(np.int64))


def monte_carlo(
    vehicle: TricopterParams,
    gains: CascadeGains,
    runs: int,
    seed: int = 0,
    scenario: Scenario = PAPER_SCENARIO,
    chunk: int = 50,
    progress: Callable[[int], None] | None = None,
    map_chunks: Callable | None = None,
) -> MonteCarloResult:
    """``runs`` randomised runs in chunks of ``chunk``. ``map_chunks(fn, items, chunk_size, progress=...,
    batched=True)`` (see :mod:`tricopter_gcs.parallel`) decides where the chunks run; the results do not depend
    on it, nor on ``chunk``."""
    if runs < 1 or chunk < 1:
        raise ValueError(f"runs and chunk must be positive, got runs={runs}, chunk={chunk}")
    plan = plan_monte_carlo(vehicle, gains, runs, seed, scenario)
    fn = partial(run_chunk, plan)
    if map_chunks is None:
        fn(range(1))  # warm-up compile on one run (not timed)
        t0 = time.perf_counter()
        parts = []
        for a in range(0, runs, chunk):
            parts.append(fn(range(a, min(runs, a + chunk))))
            if progress is not None:
                progress(len(parts[-1].status))
    else:
        t0 = time.perf_counter()
        parts = list(map_chunks(fn, range(runs), chunk, progress=progress, batched=True).results)
    wall = time.perf_counter() - t0
    cat = {f: np.concatenate([getattr(p, f) for p in parts]) for f in ChunkMetrics.__dataclass_fields__}
    if cat["status"].size != runs:  # a mapper that lost or duplicated chunks
        raise RuntimeError(f"monte carlo: {cat['status'].size} results for {runs} runs")
    st = {"x": cat["settling_x_s"], "z": cat["settling_z_s"], "attitude": cat["settling_attitude_s"]}
    return MonteCarloResult(runs, seed, st, cat["max_abs_torque_nm"], cat["status"], wall)
