"""The paper's scenario (Section 5) and the Python face of the compiled closed loop.

Default: 40 s from rest at the origin (NED, level), commanded at t = 0 to x = 0.25 m and an altitude of
0.45 m (z = -0.45 m NED); physics 1 kHz (RK4), controller 250 Hz.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.allocation import control_limits, hover_trim, mixer_inverse
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.sim.closed_loop import (
    LOG_COLUMNS,
    STATUS_DIVERGED,
    STATUS_OK,
    STATUS_SINGULAR,
    run_closed_loop,
)
from tricopter_gcs.sim.metrics import ATTITUDE_BAND_RAD, SETTLE_FRACTION, settling_time

__all__ = ["Scenario", "SimResult", "simulate", "PAPER_SCENARIO", "kernel_args"]

_STATUS_TEXT = {
    STATUS_OK: "ok",
    STATUS_SINGULAR: "singular: pitch reached +-90 deg, where the Euler model (eq. 2) is undefined",
    STATUS_DIVERGED: "diverged: the state left the +-1000 m box or became non-finite",
}


@dataclass(frozen=True)
class Scenario:
    duration_s: float = 40.0
    physics_rate_hz: float = 1000.0
    controller_rate_hz: float = 250.0
    log_rate_hz: float = 100.0
    target_ned_m: tuple[float, float, float] = (0.25, 0.0, -0.45)
    yaw_sp_rad: float = 0.0
    initial_state: tuple[float, ...] = (0.0,) * 12
    #: keep the -kd w3^2 sin(alpha) term of tau_y in the allocation (the paper neglects it)
    exact_tau_y: bool = False

    def __post_init__(self) -> None:
        ratio = self.physics_rate_hz / self.controller_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError("physics_rate_hz must be an integer multiple of controller_rate_hz")
        lr = self.physics_rate_hz / self.log_rate_hz
        if abs(lr - round(lr)) > 1e-9 or lr < 1:
            raise ValueError("physics_rate_hz must be an integer multiple of log_rate_hz")
        if len(self.initial_state) != 12:
            raise ValueError("initial_state needs 12 values")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.physics_rate_hz

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s * self.physics_rate_hz))

    @property
    def ctrl_every(self) -> int:
        return int(round(self.physics_rate_hz / self.controller_rate_hz))

    @property
    def log_every(self) -> int:
        return int(round(self.physics_rate_hz / self.log_rate_hz))

    def setpoint(self) -> np.ndarray:
        return np.array([*self.target_ned_m, self.yaw_sp_rad], dtype=float)

    def with_initial_attitude(self, roll: float, pitch: float, yaw: float) -> "Scenario":
        x0 = list(self.initial_state)
        x0[6:9] = [roll, pitch, yaw]
        return replace(self, initial_state=tuple(x0))


PAPER_SCENARIO = Scenario()


@dataclass(frozen=True)
class SimResult:
    vehicle: TricopterParams
    gains: CascadeGains
    scenario: Scenario
    columns: tuple[str, ...]
    data: np.ndarray
    status: int
    wall_time_s: float
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def status_text(self) -> str:
        return _STATUS_TEXT[self.status]

    def col(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    @property
    def t_s(self) -> np.ndarray:
        return self.col("t_s")

    @property
    def simulated_s(self) -> float:
        return float(self.t_s[-1]) if self.data.shape[0] else 0.0

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    # ----------------------------------------------------------------- metrics
    def settling_times_s(self) -> dict[str, float]:
        sc = self.scenario
        t = self.t_s
        x0 = sc.initial_state
        out = {}
        for key, col, idx in (("x", "x_m", 0), ("z", "z_m", 2)):
            step = sc.target_ned_m[idx] - x0[idx]
            band = max(abs(step) * SETTLE_FRACTION, 1e-3)
            out[key] = settling_time(t, self.col(col), sc.target_ned_m[idx], band)
        att = []
        for col in ("roll_rad", "pitch_rad", "yaw_rad"):
            y = self.col(col)
            final = self.final_value(col)
            att.append(settling_time(t, y, final, ATTITUDE_BAND_RAD))
        out["attitude"] = math.nan if any(math.isnan(a) for a in att) else max(att)
        out["roll"], out["pitch"], out["yaw"] = att
        return out

    def final_value(self, col: str, window_s: float = 5.0) -> float:
        t = self.t_s
        if not self.ok:
            return math.nan
        sel = t >= t[-1] - window_s
        return float(np.mean(self.col(col)[sel]))

    def hover(self, window_s: float = 5.0) -> dict:
        kt = self.vehicle.kt_n_per_rad2_s2
        w = [self.final_value(f"omega{i}_rad_s", window_s) for i in (1, 2, 3)]
        alpha = self.final_value("alpha_rad", window_s)
        thrust = [kt * w[0] ** 2, kt * w[1] ** 2, kt * w[2] ** 2]
        return {
            "alpha_rad": alpha,
            "roll_rad": self.final_value("roll_rad", window_s),
            "omega_rad_s": w,
            "rotor_thrust_n": thrust,
            "rotor3_vertical_thrust_n": thrust[2] * math.cos(alpha) if self.ok else math.nan,
            "u_z_n": self.final_value("u_z_n", window_s),
        }

    def max_abs_torque_nm(self) -> float:
        return float(np.nanmax(np.abs(self.data[:, [self.columns.index(c) for c in ("tau_x_nm", "tau_y_nm", "tau_z_nm")]])))

    def max_abs_torque_by_axis_nm(self) -> dict[str, float]:
        return {c[:-3]: float(np.nanmax(np.abs(self.col(c)))) for c in ("tau_x_nm", "tau_y_nm", "tau_z_nm")}

    def max_omega_rad_s(self) -> float:
        return float(np.nanmax(self.data[:, [self.columns.index(f"omega{i}_rad_s") for i in (1, 2, 3)]]))

    def summary(self) -> dict:
        st = self.settling_times_s()
        return {
            "gain_set": self.gains.name,
            "vehicle": self.vehicle.name,
            "status": self.status_text,
            "duration_s": self.simulated_s,
            "physics_rate_hz": self.scenario.physics_rate_hz,
            "controller_rate_hz": self.scenario.controller_rate_hz,
            "wall_time_s": self.wall_time_s,
            "real_time_factor": self.real_time_factor,
            "settling_time_s": {"x": st["x"], "z": st["z"], "attitude": st["attitude"],
                                "roll": st["roll"], "pitch": st["pitch"], "yaw": st["yaw"]},
            "hover": self.hover(),
            "max_abs_torque_nm": self.max_abs_torque_nm(),
            "max_abs_torque_by_axis_nm": self.max_abs_torque_by_axis_nm(),
            "max_omega_rad_s": self.max_omega_rad_s(),
            "saturated_fraction": float(np.nanmean(self.col("saturated"))),
        }


def kernel_args(vehicle: TricopterParams, gains: CascadeGains, scenario: Scenario) -> tuple:
    """Arguments of :func:`tricopter_gcs.sim.closed_loop.run_closed_loop` for this vehicle, gain set and scenario."""
    return (
        np.asarray(scenario.initial_state, dtype=float),
        vehicle.to_array(),
        vehicle.to_array(),
        gains.gains_array(),
        gains.limits_array(),
        control_limits(vehicle),
        mixer_inverse(vehicle, scenario.exact_tau_y),
        scenario.setpoint(),
        scenario.dt_s,
        scenario.ctrl_every,
        scenario.n_steps,
        scenario.log_every,
    )


def simulate(vehicle: TricopterParams, gains: CascadeGains, scenario: Scenario = PAPER_SCENARIO) -> SimResult:
    """Run the closed loop; the wall time counts the simulation only (not compilation: a warm-up call of a
    tiny scenario compiles the kernel first when needed)."""
    args = kernel_args(vehicle, gains, scenario)
    _warm_up(args)
    t0 = time.perf_counter()
    log, status, n = run_closed_loop(*args)
    wall = time.perf_counter() - t0
    return SimResult(vehicle, gains, scenario, LOG_COLUMNS, log[:n].copy(), int(status), wall)


_warm = False


def _warm_up(args: tuple) -> None:
    global _warm
    if _warm:
        return
    a = list(args)
    a[10] = 8  # n_steps
    run_closed_loop(*a)
    _warm = True


def hover_reference(vehicle: TricopterParams) -> dict:
    h = hover_trim(vehicle)
    return {"alpha_rad": h.alpha_rad, "roll_rad": h.roll_rad, "omega_rad_s": list(h.omega_rad_s),
            "rotor_thrust_n": list(h.rotor_thrust_n), "u_z_n": h.u_z_n}
