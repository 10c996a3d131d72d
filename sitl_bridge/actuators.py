"""How PX4's HIL_ACTUATOR_CONTROLS drive the simulated tricopter's rotors and tilt servo (pure).

The channels, the tilt range and direction and the thrust model come from PX4's parameters through the one
definition of PX4's output map, :mod:`tricopter_gcs.px4.output_map` (defaults: airframe 14001,
:data:`tricopter_gcs.px4.airframe.AIRFRAME_14001`):

- motors: ``controls[motor_channels[i]]`` in [0, 1]. ``motor_curve="thrust"`` is PX4's ``THR_MDL_FAC``
  model: rotor thrust / max thrust ``= f u^2 + (1 - f) u`` (f = ``thr_mdl_fac``, PX4 default 0), i.e.
  ``w = w_max sqrt(f u^2 + (1 - f) u)``; ``motor_curve="speed"`` is linear in speed,
  ``w = w_min + u (w_max - w_min)``. ``u <= 0`` (disarmed, PX4 sends 0) stops the rotor.
- the tilt servo: ``s = controls[servo_channel]`` in [-1, 1] gives PX4's tilt angle
  ``theta = lerp(CA_SV_TL0_MINA, CA_SV_TL0_MAXA, (s + 1) / 2)`` towards ``CA_SV_TL0_TD``.

Servo sign (derivation, checked against PX4 source): PX4's ``ActuatorEffectivenessRotors::tiltedAxis``
returns ``Dcm(Euler(0, -theta, TD)) * (0, 0, -1)``. ``Ry(-theta) (0,0,-1) = (sin theta, 0, -cos theta)``
and ``Rz(TD = 90 deg)`` turns x into y, so the thrust axis is ``(0, sin theta, -cos theta)``: a positive
PX4 tilt with TD = 90 (towards the right) pushes the rear rotor's thrust towards **+y** body. The model's
alpha has ``F_y = -kt w3^2 sin(alpha)``: thrust towards **-y** for positive alpha. Hence
``alpha = -theta`` for TD = 90 (and ``alpha = +theta`` for TD = 270); other TD values are not a single
lateral tilt and are rejected. Check of the yaw sign: the rear rotor sits at x = -l < 0, so the yaw torque
``tau_z = x F_y`` is ``-l T sin(theta) < 0`` for positive theta. PX4 agrees:
``ActuatorEffectivenessTilts::updateTorqueSign`` rotates the rotor position (-l, 0, 0) by -TD, giving
y' = +l > 0, and sets the servo's yaw effectiveness to -1. The pseudo-inverse therefore commands
``s = -c_yaw``: a positive yaw demand gives s < 0, theta < 0, alpha > 0 and ``tau_z = l kt w3^2 sin(alpha)
> 0``, the yaw PX4 asked for (docs/px4-facts.md B reaches the same ``s = -c_yaw``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numpy as np

from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.airframe import AIRFRAME_14001
from tricopter_gcs.px4.output_map import (
    MOTOR_FUNCTIONS, SERVO_FUNCTION, output_functions, output_map_from_params, tilt_sign,
)

__all__ = ["ActuatorMapConfig", "ActuatorMap", "MOTOR_CURVES"]

MOTOR_CURVES = ("thrust", "speed")

#: PX4's stock tricopter outputs (airframe 14001; THR_MDL_FAC at PX4's default, 0): the default actuator map
_STOCK = output_map_from_params(AIRFRAME_14001)


@dataclass(frozen=True)
class ActuatorMapConfig:
    """How HIL_ACTUATOR_CONTROLS channels drive the rotors and the tilt servo.

    Defaults: PX4's stock tricopter, airframe 14001 (``tricopter_gcs.px4.airframe.AIRFRAME_14001``:
    PWM_MAIN_FUNC1..4 = Motor1-3, Servo1; CA_SV_TL0_MINA -45, MAXA 45, TD 90)."""

    motor_channels: tuple[int, int, int] = _STOCK.motor_channels  # type: ignore[assignment]
    servo_channel: int = _STOCK.servo_channel  # type: ignore[assignment]
    motor_curve: str = "thrust"
    thr_mdl_fac: float = _STOCK.thr_mdl_fac
    tilt_min_deg: float = _STOCK.tilt_min_deg  # CA_SV_TL0_MINA
    tilt_max_deg: float = _STOCK.tilt_max_deg  # CA_SV_TL0_MAXA
    tilt_direction_deg: float = _STOCK.tilt_direction_deg  # CA_SV_TL0_TD

    @classmethod
    def from_px4_params(cls, params: Mapping[str, float], base: "ActuatorMapConfig | None" = None,
                        prefix: str | tuple[str, ...] = "PWM_MAIN") -> "ActuatorMapConfig":
        """The map PX4 will use with these parameter values (name -> number): motor channels from
        ``<prefix>_FUNCn`` = 101..103, the servo channel from ``_FUNCn`` = 201 (channel index n - 1, the
        order of HIL_ACTUATOR_CONTROLS.controls), tilt from CA_SV_TL0_MINA/MAXA/TD, THR_MDL_FAC.
        Missing values keep ``base`` (default: this class's defaults). SITL uses ``PWM_MAIN`` (pwm_out_sim),
        HITL ``HIL_ACT``; with a tuple of prefixes the first one that assigns any function is used."""
        b = base or cls()
        chans: dict[int, int] = {}
        for pre in ((prefix,) if isinstance(prefix, str) else prefix):
            chans = output_functions(params, pre)
            if chans:
                break
        motors = tuple(chans.get(f, b.motor_channels[i]) for i, f in enumerate(MOTOR_FUNCTIONS))
        servo = chans.get(SERVO_FUNCTION, b.servo_channel)
        fac = params.get("THR_MDL_FAC")
        return replace(
            b,
            motor_channels=motors,  # type: ignore[arg-type]
            servo_channel=servo,
            motor_curve="thrust" if fac is not None else b.motor_curve,
            thr_mdl_fac=float(fac) if fac is not None else b.thr_mdl_fac,
            tilt_min_deg=float(params.get("CA_SV_TL0_MINA", b.tilt_min_deg)),
            tilt_max_deg=float(params.get("CA_SV_TL0_MAXA", b.tilt_max_deg)),
            tilt_direction_deg=float(params.get("CA_SV_TL0_TD", b.tilt_direction_deg)),
        ).validate()

    @classmethod
    def for_toolkit_params(cls, vehicle: TricopterParams) -> "ActuatorMapConfig":
        """The map that matches the PX4 parameters this toolkit generates for ``vehicle``
        (``tricopter_gcs.px4.airframe``: its CA_* values, THR_MDL_FAC and default output functions)."""
        from tricopter_gcs.px4.airframe import OutputOptions, ca_params, output_params

        values: dict[str, float] = {}
        values.update(ca_params(vehicle))
        values.update(output_params(OutputOptions()))
        return cls.from_px4_params(values)

    def validate(self) -> "ActuatorMapConfig":
        chans = list(self.motor_channels) + [self.servo_channel]
        if len(self.motor_channels) != 3:
            raise ValueError(f"motor_channels must name 3 channels, got {self.motor_channels!r}")
        if any((not isinstance(c, int)) or c < 0 or c > 15 for c in chans):
            raise ValueError(f"channels must be integers 0..15, got motors {self.motor_channels!r} servo {self.servo_channel!r}")
        if len(set(chans)) != 4:
            raise ValueError(f"channels must be distinct, got motors {self.motor_channels!r} servo {self.servo_channel!r}")
        if self.motor_curve not in MOTOR_CURVES:
            raise ValueError(f"motor_curve must be one of {MOTOR_CURVES}, got {self.motor_curve!r}")
        if not 0.0 <= self.thr_mdl_fac <= 1.0:
            raise ValueError(f"thr_mdl_fac must be in [0, 1] (PX4 THR_MDL_FAC), got {self.thr_mdl_fac!r}")
        if not self.tilt_min_deg < self.tilt_max_deg:
            raise ValueError(f"tilt_min_deg ({self.tilt_min_deg}) must be < tilt_max_deg ({self.tilt_max_deg})")
        td = self.tilt_direction_deg % 360.0
        if not (abs(td - 90.0) < 1e-9 or abs(td - 270.0) < 1e-9):
            raise ValueError(
                f"tilt_direction_deg must be 90 or 270 (a lateral tilt, as in the model), got {self.tilt_direction_deg!r}"
            )
        return self


class ActuatorMap:
    """HIL_ACTUATOR_CONTROLS channels <-> rotor speed commands (rad/s) and model tilt alpha (rad).

    Also gives the inverse (:meth:`motor_command`, :meth:`servo_command`), which a PX4 stand-in needs to
    command a given rotor speed or tilt."""

    def __init__(self, vehicle: TricopterParams, config: ActuatorMapConfig | None = None) -> None:
        self.config = (config or ActuatorMapConfig()).validate()
        self.vehicle = vehicle
        c = self.config
        self._wmax = vehicle.omega_max_rad_s
        self._wmin = vehicle.omega_min_rad_s
        self._f = c.thr_mdl_fac
        self._lo = math.radians(c.tilt_min_deg)
        self._hi = math.radians(c.tilt_max_deg)
        # alpha = sign * theta_px4 (see the module docstring); validate() admits TD = 90 or 270 only
        self._sign = tilt_sign(c.tilt_direction_deg)
        self._mch = tuple(c.motor_channels)
        self._sch = c.servo_channel

    # ---------------------------------------------------------------- forward
    def motor_speed(self, u: float) -> float:
        """Rotor speed command (rad/s) for a motor channel value u in [0, 1] (clipped)."""
        if not u > 0.0:  # also NaN
            return 0.0
        if u > 1.0:
            u = 1.0
        if self.config.motor_curve == "speed":
            return self._wmin + u * (self._wmax - self._wmin)
        frac = self._f * u * u + (1.0 - self._f) * u
        return max(self._wmin, self._wmax * math.sqrt(frac))

    def tilt(self, s: float) -> float:
        """Model tilt alpha (rad) for a servo channel value s in [-1, 1] (clipped; NaN -> centre)."""
        if not math.isfinite(s):
            s = 0.0
        s = min(1.0, max(-1.0, s))
        theta = self._lo + (self._hi - self._lo) * (s + 1.0) * 0.5
        return self._sign * theta

    def commands(self, controls: Sequence[float]) -> tuple[np.ndarray, float]:
        """(rotor speed commands [w1, w2, w3] rad/s, alpha command rad) from the 16 controls."""
        w = np.array([self.motor_speed(float(controls[ch])) for ch in self._mch])
        return w, self.tilt(float(controls[self._sch]))

    # ---------------------------------------------------------------- inverse
    def motor_command(self, omega_rad_s: float) -> float:
        """The motor channel value u in [0, 1] that commands rotor speed ``omega_rad_s``."""
        w = min(max(omega_rad_s, 0.0), self._wmax)
        if w <= 0.0:
            return 0.0
        if self.config.motor_curve == "speed":
            return min(1.0, max(0.0, (w - self._wmin) / (self._wmax - self._wmin)))
        frac = (w / self._wmax) ** 2
        f = self._f
        if f < 1e-12:
            return frac
        # f u^2 + (1 - f) u - frac = 0
        return (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * frac)) / (2.0 * f)

    def servo_command(self, alpha_rad: float) -> float:
        """The servo channel value s in [-1, 1] that commands model tilt ``alpha_rad``."""
        theta = self._sign * alpha_rad
        s = 2.0 * (theta - self._lo) / (self._hi - self._lo) - 1.0
        return min(1.0, max(-1.0, s))

    def controls_for(self, omega_rad_s: Sequence[float], alpha_rad: float, n: int = 16) -> list[float]:
        """A full controls[] vector commanding rotor speeds and tilt (other channels 0)."""
        out = [0.0] * n
        for ch, w in zip(self._mch, omega_rad_s):
            out[ch] = self.motor_command(float(w))
        out[self._sch] = self.servo_command(alpha_rad)
        return out
