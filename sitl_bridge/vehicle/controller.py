"""Flight controller of the reference vehicle: the paper's cascaded PID and allocation (pure: no I/O).

Runs :func:`tricopter_gcs.control.cascade.cascade_step` (position -> velocity -> attitude -> rate -> u ->
allocation) and maps the rotor speeds and tilt to PX4-style actuator commands, which the bridge's plant
maps back (the inverse of :func:`actuator_commands`):

- motor i command ``m_i = omega_i / omega_max`` in [0, 1] (so thrust = kt omega_max^2 m_i^2, PX4's
  ``CA_ROTORn_CT u^2`` thrust model);
- tilt servo command ``s = 2 (alpha - tilt_min) / (tilt_max - tilt_min) - 1`` in [-1, 1] (PX4's
  ``lerp(CA_SV_TL0_MINA, CA_SV_TL0_MAXA, (s + 1) / 2)``; with the paper's symmetric +-90 deg, s = alpha/90deg).

The gains are parameters: ``TRI_<loop>_P/I/D`` with loop codes of :data:`LOOP_CODES` (rate RR RP RY,
attitude AR AP AY, velocity VX VY, position PX PY PZ) in the paper's SI units, and the set-point limits
``TRI_MAX_RATE`` (deg/s), ``TRI_MAX_YAWR`` (deg/s), ``TRI_MAX_TILT`` (deg), ``TRI_MAX_VXY`` (m/s),
``TRI_D_CUTOFF`` (Hz). A parameter push therefore changes how the vehicle flies.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from tricopter_gcs.control.cascade import C, cascade_step, new_controller_state
from tricopter_gcs.control.gains import LOOPS, CascadeGains, L, Lim
from tricopter_gcs.model.allocation import control_limits, hover_trim, mixer_inverse
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = [
    "LOOP_CODES", "gain_param_defaults", "FlightController", "ControlOutput", "actuator_commands",
    "IDLE_MOTOR_COMMAND", "rotor_speed_of_command", "tilt_of_command",
]

#: parameter code of each loop, in :data:`tricopter_gcs.control.gains.LOOPS` order
LOOP_CODES = ("RR", "RP", "RY", "AR", "AP", "AY", "VX", "VY", "PX", "PY", "PZ")
_LIMIT_PARAMS = (
    ("TRI_MAX_RATE", Lim.MAX_RATE, True),
    ("TRI_MAX_YAWR", Lim.MAX_YAW_RATE, True),
    ("TRI_MAX_TILT", Lim.MAX_TILT, True),
    ("TRI_MAX_VXY", Lim.MAX_SPEED_XY, False),
    ("TRI_D_CUTOFF", Lim.D_CUTOFF_HZ, False),
)
#: motor command while armed on the ground (PX4 spins motors at idle)
IDLE_MOTOR_COMMAND = 0.001
assert len(LOOP_CODES) == len(LOOPS)


def gain_param_defaults(gains: CascadeGains) -> dict[str, float]:
    """``TRI_*`` parameter values (FLOAT) of a gain set."""
    out: dict[str, float] = {}
    ga = gains.gains_array()
    for i, code in enumerate(LOOP_CODES):
        out[f"TRI_{code}_P"], out[f"TRI_{code}_I"], out[f"TRI_{code}_D"] = (float(v) for v in ga[i])
    lim = gains.limits_array()
    for name, idx, deg in _LIMIT_PARAMS:
        out[name] = math.degrees(lim[idx]) if deg else float(lim[idx])
    return out


def actuator_commands(w: np.ndarray, alpha: float, v: TricopterParams) -> tuple[np.ndarray, float]:
    motors = np.clip(np.asarray(w, float) / v.omega_max_rad_s, 0.0, 1.0)
    servo = 2.0 * (alpha - v.tilt_min_rad) / (v.tilt_max_rad - v.tilt_min_rad) - 1.0
    return motors, float(min(1.0, max(-1.0, servo)))


def rotor_speed_of_command(m: float, v: TricopterParams) -> float:
    """Inverse of the motor mapping (what the plant does with a motor command)."""
    return min(1.0, max(0.0, m)) * v.omega_max_rad_s


def tilt_of_command(s: float, v: TricopterParams) -> float:
    s = min(1.0, max(-1.0, s))
    return v.tilt_min_rad + (s + 1.0) * 0.5 * (v.tilt_max_rad - v.tilt_min_rad)


@dataclass
class ControlOutput:
    motors: np.ndarray          # rotor speed / omega_max x 3 (channel values come from the actuator map)
    servo: float                # unused by the runtime (tilt is out.raw[C.ALPHA])
    raw: np.ndarray             # cascade output vector (layout C), zeros when not running
    thrust_norm_frd: np.ndarray  # PX4 vehicle_thrust_setpoint.xyz
    torque_norm_frd: np.ndarray  # PX4 vehicle_torque_setpoint.xyz
    running: bool


class FlightController:
    def __init__(self, vehicle: TricopterParams, gains: CascadeGains) -> None:
        self.v = vehicle
        self.p = vehicle.to_array()
        self.minv = mixer_inverse(vehicle)
        self.ulim = control_limits(vehicle)
        self.g = gains.gains_array()
        self.lim = gains.limits_array()
        self.st = new_controller_state()
        self.trim = hover_trim(vehicle)
        w2 = vehicle.omega_max_rad_s ** 2
        kt = vehicle.kt_n_per_rad2_s2
        self._thrust_max_n = 3.0 * kt * w2
        self._torque_max = np.array([self.ulim[1, 1], self.ulim[2, 1], self.ulim[3, 1]])
        _, self.hover_servo = actuator_commands(np.zeros(3), self.trim.alpha_rad, vehicle)

    def set_gains(self, param: Callable[[str], float] | Mapping[str, float]) -> None:
        get = param.__getitem__ if isinstance(param, Mapping) else param
        for i, code in enumerate(LOOP_CODES):
            for j, s in enumerate("PID"):
                self.g[i, j] = max(0.0, float(get(f"TRI_{code}_{s}")))
        for name, idx, deg in _LIMIT_PARAMS:
            val = float(get(name))
            self.lim[idx] = math.radians(val) if deg else val

    def reset(self) -> None:
        """New flight: clear the PID state and preload the y-velocity integrator with the hover roll that
        balances the tail rotor's side force (tan(roll) = F_y / F_z), so the take-off does not drift."""
        self.st[:] = 0.0
        ki = self.g[L.VEL_Y, 1]
        if ki > 0.0:
            self.st[0, L.VEL_Y] = self.trim.roll_rad / ki

    def idle(self, armed: bool) -> ControlOutput:
        m = np.full(3, IDLE_MOTOR_COMMAND if armed else 0.0)
        return ControlOutput(m, 0.0, np.zeros(len(C)), np.zeros(3), np.zeros(3), False)

    def update(self, meas12: np.ndarray, sp_pos_ned_m: np.ndarray, sp_yaw_rad: float, dt_s: float,
               freeze_integrators: bool) -> ControlOutput:
        sp4 = np.array([sp_pos_ned_m[0], sp_pos_ned_m[1], sp_pos_ned_m[2], sp_yaw_rad])
        self.st[3, 1] = 1.0 if freeze_integrators else 0.0
        out = cascade_step(np.asarray(meas12, float), sp4, self.g, self.lim, self.ulim, self.st, dt_s, self.p,
                           self.minv)
        # (the runtime maps rotor speeds and tilt to channel values with the bridge's actuator map;
        # motors/servo here are the linear-in-speed view for callers without one)
        wmax = self.v.omega_max_rad_s
        motors = out[C.W1:C.W3 + 1] / wmax
        servo = 0.0
        thrust = np.array([0.0, 0.0, out[C.U_Z] / self._thrust_max_n])
        torque = out[C.U_PHI:C.U_PSI + 1] / self._torque_max
        return ControlOutput(motors, servo, out, thrust, torque, True)
