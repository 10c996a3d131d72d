"""What PX4's actuator set-points mean physically for the tricopter, read from PX4 parameter values (pure).

The one definition of PX4's output map: the log analysis reads it as :class:`OutputMap`, the bridge's
``ActuatorMapConfig.from_px4_params`` (sitl_bridge/actuators.py) takes its channels from :func:`output_functions`
and its tilt sign from :func:`tilt_sign`.

- ``actuator_motors.control[i]`` is the allocator's normalised *thrust* u in [0, 1] (thrust = CA_ROTORi_CT u);
  PX4's output turns it into the ESC command m with THR_MDL_FAC f (``f m^2 + (1 - f) m = u``), and the
  bridge's motor turns m into rotor speed ``w = w_max sqrt(f m^2 + (1 - f) m)``, i.e. ``w = w_max sqrt(u)``
  whatever f is (below ``omega_min`` the rotor idles at ``omega_min``; u <= 0 stops it);
- ``actuator_servos.control[0]`` is the tilt command s in [-1, 1]: PX4 angle theta =
  lerp(CA_SV_TL0_MINA, CA_SV_TL0_MAXA, (s + 1) / 2) towards CA_SV_TL0_TD; the model's alpha is +theta for
  TD = 270 and -theta for TD = 90 (derivation in sitl_bridge/actuators.py);
- output channels (``actuator_outputs``): PWM_MAIN_FUNCn = 101..103 (Motor1..3), 201 (Servo1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from tricopter_gcs.px4.allocation import motor_command_to_thrust

__all__ = ["OutputMap", "output_map_from_params", "output_functions", "tilt_sign", "MOTOR_FUNCTIONS",
           "SERVO_FUNCTION"]

#: PX4 output functions (PWM_MAIN_FUNCn values) of Motor1..3 and Servo1
MOTOR_FUNCTIONS = (101, 102, 103)
SERVO_FUNCTION = 201


def output_functions(params: Mapping[str, float], prefix: str = "PWM_MAIN") -> dict[int, int]:
    """{output function: channel index (n - 1)} of ``<prefix>_FUNC1..16`` for Motor1..3 and Servo1; a
    function set on two channels maps to the last one."""
    chans: dict[int, int] = {}
    for n in range(1, 17):
        v = params.get(f"{prefix}_FUNC{n}")
        if v is not None and int(v) in (*MOTOR_FUNCTIONS, SERVO_FUNCTION):
            chans[int(v)] = n - 1
    return chans


def tilt_sign(direction_deg: float) -> float:
    """alpha = sign * PX4's tilt angle: +1 for CA_SV_TL0_TD = 270, -1 for 90, NaN for a non-lateral tilt
    (derivation in sitl_bridge/actuators.py)."""
    td = direction_deg % 360.0
    if abs(td - 270.0) < 1e-6:
        return 1.0
    if abs(td - 90.0) < 1e-6:
        return -1.0
    return math.nan


@dataclass(frozen=True)
class OutputMap:
    motor_channels: tuple[int | None, int | None, int | None]
    servo_channel: int | None
    thr_mdl_fac: float
    tilt_min_deg: float
    tilt_max_deg: float
    tilt_direction_deg: float
    #: which parameters were missing from the log (their PX4 defaults were used)
    defaulted: tuple[str, ...] = ()

    @property
    def alpha_sign(self) -> float:
        """alpha = sign * theta (+1 for TD = 270, -1 for TD = 90, NaN for a non-lateral tilt)."""
        return tilt_sign(self.tilt_direction_deg)

    def tilt_rad(self, s: np.ndarray) -> np.ndarray:
        """Model tilt alpha (rad) for servo commands s (clipped to [-1, 1])."""
        s = np.clip(np.asarray(s, dtype=float), -1.0, 1.0)
        lo, hi = math.radians(self.tilt_min_deg), math.radians(self.tilt_max_deg)
        return self.alpha_sign * (lo + (hi - lo) * (s + 1.0) * 0.5)

    def servo_command(self, alpha_rad: float) -> float:
        """Inverse of :meth:`tilt_rad`."""
        lo, hi = math.radians(self.tilt_min_deg), math.radians(self.tilt_max_deg)
        return 2.0 * (alpha_rad * self.alpha_sign - lo) / (hi - lo) - 1.0

    def rotor_speed(self, u: np.ndarray, omega_max_rad_s: float, omega_min_rad_s: float = 0.0) -> np.ndarray:
        """Commanded rotor speed (rad/s) for allocator thrust set-points u (``actuator_motors``)."""
        u = np.clip(np.nan_to_num(np.asarray(u, dtype=float), nan=0.0), 0.0, 1.0)
        w = omega_max_rad_s * np.sqrt(u)
        return np.where(u > 0.0, np.maximum(w, omega_min_rad_s), 0.0)

    def esc_to_thrust(self, m: np.ndarray) -> np.ndarray:
        """Relative thrust for ESC commands m in [0, 1] (PX4's THR_MDL_FAC model)."""
        m = np.clip(np.asarray(m, dtype=float), 0.0, 1.0)
        return np.vectorize(lambda x: motor_command_to_thrust(float(x), self.thr_mdl_fac), otypes=[float])(m)


_DEFAULTS = {"THR_MDL_FAC": 0.0, "CA_SV_TL0_MINA": 0.0, "CA_SV_TL0_MAXA": 90.0, "CA_SV_TL0_TD": 0.0}


def output_map_from_params(params: Mapping[str, float], prefix: str = "PWM_MAIN") -> OutputMap:
    """The map PX4 uses with these parameter values; missing ones take PX4's defaults (and are listed)."""
    chans = output_functions(params, prefix)
    missing = tuple(k for k in _DEFAULTS if k not in params)
    g = lambda k: float(params.get(k, _DEFAULTS[k]))  # noqa: E731
    return OutputMap(
        motor_channels=tuple(chans.get(f) for f in MOTOR_FUNCTIONS),  # type: ignore[arg-type]
        servo_channel=chans.get(SERVO_FUNCTION),
        thr_mdl_fac=g("THR_MDL_FAC"),
        tilt_min_deg=g("CA_SV_TL0_MINA"),
        tilt_max_deg=g("CA_SV_TL0_MAXA"),
        tilt_direction_deg=g("CA_SV_TL0_TD"),
        defaulted=missing,
    )
