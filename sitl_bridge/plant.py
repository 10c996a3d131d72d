"""The tricopter plant behind the bridge: the foundation's nonlinear model plus what a real flight needs.

Pure (no I/O). The rigid-body equations are not copied here: every step calls
:func:`tricopter_gcs.model.dynamics.wrench` (eq. 8) and :func:`tricopter_gcs.model.dynamics.rk4_step_quat`
(eqs. 9, 11 with a quaternion). This module adds, in one compiled kernel (:func:`advance`):

- first-order rotor-speed dynamics, ``dw/dt = (w_cmd - w) / motor_time_constant_s`` (exact discretisation);
- the tilt servo: first-order lag (``servo_time_constant_s``) with a rate limit (``servo_rate_max_rad_s``);
- ground contact: a rigid, inelastic, high-friction floor at ``z = ground_z_m`` (NED, the CG height of the
  vehicle standing on its legs). On the ground the vehicle is *landed*: at rest, level, at its yaw, with no
  sinking, bouncing or sliding; it lifts off when the upward rotor force exceeds its weight; on touchdown
  it comes to rest level at its current yaw;
- optional wind and isotropic linear drag ``F = -c (v - v_wind)`` (NED, N), passed to the model as its
  external force.

Actuators (:class:`ActuatorMap`) follow PX4's output semantics for HIL_ACTUATOR_CONTROLS:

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
> 0``, the yaw PX4 asked for (px4-reference.md B.4 reaches the same ``s = -c_yaw``; PX4 v1.16 SITL was
measured to move the servo to +0.10 for a +0.5 rad/s yaw-rate error, i.e. to demand negative yaw torque
with a positive servo command).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np
from numba import njit

from tricopter_gcs.model.dynamics import rk4_step_quat, wrench
from tricopter_gcs.model.frames import euler_to_quat, quat_to_euler, quat_to_rot_frd_to_ned
from tricopter_gcs.model.state import N_STATE_QUAT, Q
from tricopter_gcs.model.vehicle import P, TricopterParams

__all__ = [
    "replace_actuators",
    "ActuatorMapConfig",
    "ActuatorMap",
    "PlantConfig",
    "PlantState",
    "Plant",
    "advance",
    "MOTOR_CURVES",
]

MOTOR_CURVES = ("thrust", "speed")

# aux array layout of the kernel
_A_DRAG, _A_WN, _A_WE, _A_WD, _A_GROUND, _A_LIFTOFF = range(6)
_N_AUX = 6


@dataclass(frozen=True)
class ActuatorMapConfig:
    """How HIL_ACTUATOR_CONTROLS channels drive the rotors and the tilt servo.

    Defaults match PX4's tricopter with PWM_MAIN_FUNC1..4 = 101, 102, 103, 201 (Motor1-3, Servo1) and
    airframe 14001's tilt (CA_SV_TL0_MINA -45, MAXA 45, TD 90)."""

    motor_channels: tuple[int, int, int] = (0, 1, 2)
    servo_channel: int = 3
    motor_curve: str = "thrust"
    thr_mdl_fac: float = 0.0
    tilt_min_deg: float = -45.0  # CA_SV_TL0_MINA
    tilt_max_deg: float = 45.0  # CA_SV_TL0_MAXA
    tilt_direction_deg: float = 90.0  # CA_SV_TL0_TD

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
            for n in range(1, 17):
                v = params.get(f"{pre}_FUNC{n}")
                if v is not None and int(v) in (101, 102, 103, 201):
                    chans[int(v)] = n - 1
            if chans:
                break
        motors = tuple(chans.get(101 + i, b.motor_channels[i]) for i in range(3))
        servo = chans.get(201, b.servo_channel)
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
        # alpha = sign * theta_px4 (see module docstring)
        self._sign = -1.0 if abs((c.tilt_direction_deg % 360.0) - 90.0) < 1e-9 else 1.0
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


@dataclass(frozen=True)
class PlantConfig:
    """Plant options beyond the vehicle file. Units in names; NED world."""

    actuators: ActuatorMapConfig = field(default_factory=ActuatorMapConfig)
    #: isotropic linear drag coefficient (N per m/s of air-relative velocity); 0 = none
    linear_drag_n_per_m_s: float = 0.0
    #: steady wind (NED, m/s); only acts through the drag
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: NED z of the CG when the vehicle stands on the ground
    ground_z_m: float = 0.0
    #: the longest integration sub-step; longer steps are split
    max_substep_s: float = 0.002
    #: upward force above the weight needed to lift off (N), so that exact hover thrust on the ground
    #: does not make the vehicle hop
    liftoff_margin_n: float = 1e-6

    def validate(self) -> "PlantConfig":
        self.actuators.validate()
        if not self.linear_drag_n_per_m_s >= 0.0:
            raise ValueError(f"linear_drag_n_per_m_s must be >= 0, got {self.linear_drag_n_per_m_s!r}")
        if not 1e-5 <= self.max_substep_s <= 0.01:
            raise ValueError(f"max_substep_s must be in [1e-5, 0.01] s, got {self.max_substep_s!r}")
        if len(self.wind_ned_m_s) != 3 or not all(math.isfinite(w) for w in self.wind_ned_m_s):
            raise ValueError(f"wind_ned_m_s must be 3 finite numbers, got {self.wind_ned_m_s!r}")
        return self


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the plant (ground truth)."""

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    q_frd_to_ned: np.ndarray
    rates_frd_rad_s: np.ndarray
    euler_rad: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad: float
    specific_force_frd_m_s2: np.ndarray
    accel_ned_m_s2: np.ndarray
    landed: bool

    @property
    def height_m(self) -> float:
        """Height of the CG above its resting height (m, up positive)."""
        return -float(self.pos_ned_m[2])


@njit(cache=True)
def _level_keep_yaw(x):
    e = quat_to_euler(x[6:10])
    q = euler_to_quat(0.0, 0.0, e[2])
    for i in range(4):
        x[6 + i] = q[i]


@njit(cache=True)
def advance(x, act, cmd, p, aux, dt, nsub, landed, sf_out, acc_out):
    """Advance the plant by ``dt`` seconds in ``nsub`` equal sub-steps, in place.

    x: 13-state (pos NED, vel NED, q_frd_to_ned, rates FRD); act: [w1, w2, w3, alpha] actual actuator
    state; cmd: [w1, w2, w3, alpha] commands; p: ``TricopterParams.to_array()``; aux: [drag, wind n, e, d,
    ground z, liftoff margin]. Writes the specific force (FRD, m/s^2) and the kinematic acceleration
    (NED, m/s^2) at the end of the step into sf_out / acc_out. Returns the landed flag (0/1)."""
    h = dt / nsub
    tau_m = p[P.MOTOR_TAU]
    tau_s = p[P.SERVO_TAU]
    km = 1.0 - math.exp(-h / tau_m)
    ks = 1.0 - math.exp(-h / tau_s)
    rate_step = p[P.SERVO_RATE] * h
    m = p[P.MASS]
    g = p[P.G]
    drag = aux[_A_DRAG]
    f_ext = np.zeros(3)
    wr = np.zeros(6)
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
            f_ext[i] = -drag * (x[3 + i] - aux[_A_WN + i])
        if landed == 1:
            r = quat_to_rot_frd_to_ned(x[6:10])
            fz_ned = r[2, 0] * wr[0] + r[2, 1] * wr[1] + r[2, 2] * wr[2]
            if fz_ned + m * g < -aux[_A_LIFTOFF]:
                landed = 0  # net upward force: lift off and integrate this sub-step
            else:
                continue
        x[:] = rk4_step_quat(x, wr, f_ext, p, h)
        if x[2] >= aux[_A_GROUND]:
            # touchdown: rigid, inelastic, no sliding; comes to rest level at its yaw
            x[2] = aux[_A_GROUND]
            for i in range(3, 6):
                x[i] = 0.0
            for i in range(10, 13):
                x[i] = 0.0
            _level_keep_yaw(x)
            landed = 1
    r = quat_to_rot_frd_to_ned(x[6:10])
    if landed == 1:
        for i in range(3):
            acc_out[i] = 0.0
            # specific force = -R^T g_ned with g_ned = (0, 0, g)
            sf_out[i] = -r[2, i] * g
    else:
        for i in range(3):
            f_ext[i] = -drag * (x[3 + i] - aux[_A_WN + i])
        for i in range(3):
            sf_out[i] = (wr[i] + r[0, i] * f_ext[0] + r[1, i] * f_ext[1] + r[2, i] * f_ext[2]) / m
        for i in range(3):
            acc_out[i] = r[i, 0] * sf_out[0] + r[i, 1] * sf_out[1] + r[i, 2] * sf_out[2]
        acc_out[2] += g
    return landed


class Plant:
    """The simulated tricopter: state arrays, actuator map, faults, one :meth:`step` per lockstep step.

    Faults (set by the bridge): ``motor_failed`` (rotor 1, 2 or 3 produces nothing: its speed command is
    0) and ``servo_stuck_rad`` (the tilt command is frozen at that angle)."""

    def __init__(self, vehicle: TricopterParams, config: PlantConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = (config or PlantConfig()).validate()
        self.actuator_map = ActuatorMap(vehicle, self.config.actuators)
        self._p = vehicle.to_array()
        c = self.config
        self._aux = np.zeros(_N_AUX)
        self._aux[_A_DRAG] = c.linear_drag_n_per_m_s
        self._aux[_A_WN:_A_WD + 1] = c.wind_ned_m_s
        self._aux[_A_GROUND] = c.ground_z_m
        self._aux[_A_LIFTOFF] = c.liftoff_margin_n
        self.x = np.zeros(N_STATE_QUAT)
        self.act = np.zeros(4)
        self.cmd = np.zeros(4)
        self.sf = np.zeros(3)
        self.acc = np.zeros(3)
        self.landed = True
        self.t_s = 0.0
        self.motor_failed: int | None = None
        self.servo_stuck_rad: float | None = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(
        self,
        pos_ned_m: Sequence[float] | None = None,
        vel_ned_m_s: Sequence[float] = (0.0, 0.0, 0.0),
        euler_rad: Sequence[float] = (0.0, 0.0, 0.0),
        rates_frd_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
        omega_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
        alpha_rad: float = 0.0,
        t_s: float = 0.0,
    ) -> None:
        """Put the vehicle somewhere. Default: at rest on the ground at the origin, level, rotors stopped.
        A position above the ground (z < ground_z_m) spawns it airborne with the given velocity, attitude,
        rates and rotor speeds (the commands are set equal, so it starts in the trim it is given)."""
        z0 = self.config.ground_z_m
        pos = np.array([0.0, 0.0, z0] if pos_ned_m is None else pos_ned_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"pos_ned_m must be 3 finite numbers, got {pos_ned_m!r}")
        self.x[:] = 0.0
        self.x[Q.POS] = pos
        self.landed = bool(pos[2] >= z0)
        if self.landed:
            self.x[2] = z0
            self.x[Q.QUAT] = euler_to_quat(0.0, 0.0, float(euler_rad[2]))
        else:
            self.x[Q.VEL] = np.asarray(vel_ned_m_s, dtype=float)
            self.x[Q.QUAT] = euler_to_quat(float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2]))
            self.x[Q.RATE] = np.asarray(rates_frd_rad_s, dtype=float)
        self.act[:3] = np.asarray(omega_rad_s, dtype=float)
        self.act[3] = float(alpha_rad)
        self.cmd[:] = self.act
        self.t_s = float(t_s)
        self._update_outputs()

    def _update_outputs(self) -> None:
        # specific force / acceleration consistent with the current state
        r = quat_to_rot_frd_to_ned(self.x[6:10])
        g = self._p[P.G]
        if self.landed:
            self.sf[:] = -r[2, :] * g
            self.acc[:] = 0.0
        else:
            wr = wrench(self.act[0], self.act[1], self.act[2], self.act[3], self._p)
            f_ext = -self.config.linear_drag_n_per_m_s * (self.x[3:6] - np.asarray(self.config.wind_ned_m_s))
            self.sf[:] = (wr[:3] + r.T @ f_ext) / self._p[P.MASS]
            self.acc[:] = r @ self.sf + np.array([0.0, 0.0, g])

    # ------------------------------------------------------------------ stepping
    def set_controls(self, controls: Sequence[float]) -> None:
        """Set the actuator commands from HIL_ACTUATOR_CONTROLS.controls (16 values)."""
        w, a = self.actuator_map.commands(controls)
        self.set_commands(w, a)

    def set_commands(self, omega_rad_s: Sequence[float], alpha_rad: float) -> None:
        """Set rotor speed commands (rad/s) and the tilt command (rad), applying the faults."""
        self.cmd[0] = omega_rad_s[0]
        self.cmd[1] = omega_rad_s[1]
        self.cmd[2] = omega_rad_s[2]
        self.cmd[3] = alpha_rad
        self._apply_faults()

    def _apply_faults(self) -> None:
        if self.motor_failed is not None:
            self.cmd[self.motor_failed - 1] = 0.0
        if self.servo_stuck_rad is not None:
            self.cmd[3] = self.servo_stuck_rad

    def set_faults(self, motor_failed: int | None = None, servo_stuck_rad: float | None = None) -> None:
        if motor_failed is not None and motor_failed not in (1, 2, 3):
            raise ValueError(f"motor_failed must be rotor 1, 2 or 3 (or None), got {motor_failed!r}")
        self.motor_failed = motor_failed
        self.servo_stuck_rad = None if servo_stuck_rad is None else float(servo_stuck_rad)
        self._apply_faults()

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` with the current commands (compiled; sub-stepped to ``max_substep_s``)."""
        if dt_s <= 0.0:
            return
        nsub = max(1, int(math.ceil(dt_s / self.config.max_substep_s - 1e-9)))
        self.landed = bool(advance(self.x, self.act, self.cmd, self._p, self._aux, dt_s, nsub,
                                   1 if self.landed else 0, self.sf, self.acc))
        self.t_s += dt_s

    # ------------------------------------------------------------------ views
    @property
    def rotation_frd_to_ned(self) -> np.ndarray:
        return quat_to_rot_frd_to_ned(self.x[6:10])

    def snapshot(self) -> PlantState:
        return PlantState(
            t_s=self.t_s,
            pos_ned_m=self.x[0:3].copy(),
            vel_ned_m_s=self.x[3:6].copy(),
            q_frd_to_ned=self.x[6:10].copy(),
            rates_frd_rad_s=self.x[10:13].copy(),
            euler_rad=quat_to_euler(self.x[6:10]),
            omega_rad_s=self.act[:3].copy(),
            alpha_rad=float(self.act[3]),
            specific_force_frd_m_s2=self.sf.copy(),
            accel_ned_m_s2=self.acc.copy(),
            landed=self.landed,
        )


def replace_actuators(config: PlantConfig, **changes) -> PlantConfig:
    """A copy of ``config`` with actuator-map fields changed (e.g. ``motor_curve="speed"``)."""
    return replace(config, actuators=replace(config.actuators, **changes))
