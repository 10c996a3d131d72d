"""The tricopter plant behind the bridge: the foundation's nonlinear model plus what a real flight needs.

Pure (no I/O). The rigid-body equations are not copied here: every step calls
:func:`tricopter_gcs.model.dynamics.wrench` (eq. 8) and :func:`tricopter_gcs.model.dynamics.rk4_step_quat`
(eqs. 9, 11 with a quaternion). This module adds, in one compiled kernel (:func:`advance`):

- first-order rotor-speed dynamics, ``dw/dt = (w_cmd - w) / motor_time_constant_s`` (exact discretisation);
- the tilt servo: first-order lag (``servo_time_constant_s``) with a rate limit (``servo_rate_max_rad_s``);
- ground contact through the vehicle's landing gear (``TricopterParams.gear``, the vehicle file's
  ``[landing_gear]``): every foot is a contact point with a normal spring-damper against a flat floor (the
  floor only pushes: ``F_n = max(0, k d + c d_dot)`` for a penetration d) and Coulomb friction: a foot that
  sticks is held by a tangential spring-damper (the same k and c) to the point where it touched, until
  that force exceeds ``friction_static F_n``; then it slides with ``friction_sliding F_n`` against its
  velocity until it slows below ``STICK_SPEED_M_S`` and sticks again, its spring holding the last sliding
  force (no creep under a steady push below friction). The rotor hubs and the top of the fuselage are contact
  points too (same law), so a vehicle that tips over lies on its arms instead of falling through the
  floor. There is no landed state in the physics: on the ground the rigid body keeps integrating with the
  feet's forces and torques (it rests at the attitude its feet give, slides when pushed beyond friction,
  tips over when its CG passes beyond the feet). The floor is placed so that the CG of the vehicle standing
  level on its feet rests at ``z = ground_z_m`` (exact when the feet are at one depth and share the weight
  equally, as the default gear does). "Landed" is only reported (:attr:`PlantState.landed`: all feet in
  contact and at rest). A stiff contact is integrated stably by sub-steps of at most
  ``contact_substep_s`` (0.25 ms) whenever a contact point can reach the floor within the step;
- what the IMU needs: the step's mean specific force (FRD: rotor, drag and contact forces over the mass,
  the touchdown impulse included) and mean kinematic acceleration (NED, ``dv / dt``), and the body rates;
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
> 0``, the yaw PX4 asked for (docs/px4-facts.md B reaches the same ``s = -c_yaw``; PX4 v1.16 SITL was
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
_A_DRAG, _A_WN, _A_WE, _A_WD, _A_PN, _A_PE, _A_PD = range(7)
_N_AUX = 7
# gear array layout of the kernel: per-foot k, c, friction static / sliding, floor z (NED), stick speed
_G_K, _G_C, _G_MUS, _G_MUK, _G_FLOOR, _G_VSTICK = range(6)
_N_GEAR = 6
# contact state per point: in contact, sliding, anchor north, anchor east (where the sticking foot is held)
_C_IN, _C_SLIP, _C_AN, _C_AE = range(4)

#: a sliding foot sticks again below this speed (m/s)
STICK_SPEED_M_S = 0.005
#: "landed" (ground truth): all feet in contact, speed and body rates below these
#: tilt from upright (deg) beyond which the vehicle is upset: on its side or back, or tumbling (PX4's attitude
#: failure default, FD_FAIL_R / FD_FAIL_P 60 deg)
UPSET_TILT_DEG = 60.0


def tilt_deg(q_frd_to_ned) -> float:
    """Angle between the body z axis and the vertical (deg) of a scalar-first quaternion."""
    w, x, y, z = (float(v) for v in q_frd_to_ned)
    n2 = w * w + x * x + y * y + z * z
    c33 = 1.0 - 2.0 * (x * x + y * y) / n2 if n2 > 0 else 1.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c33))))


def flight_state(state: "PlantState") -> str:
    """``upset`` (tilted beyond UPSET_TILT_DEG, in the air or on the floor), ``landed`` (all feet on the floor,
    at rest), ``on the ground`` (a foot touches, not at rest), or ``flying`` (no foot touches)."""
    if tilt_deg(state.q_frd_to_ned) > UPSET_TILT_DEG:
        return "upset"
    if state.landed:
        return "landed"
    return "on the ground" if state.feet_in_contact > 0 else "flying"


LANDED_SPEED_M_S = 0.01
LANDED_RATE_RAD_S = 0.02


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
    #: NED z of the CG when the vehicle stands level on its feet (the floor is below, at the feet)
    ground_z_m: float = 0.0
    #: the longest integration sub-step in the air; longer steps are split
    max_substep_s: float = 0.002
    #: the longest sub-step while a contact point can touch the floor (the stiff contact's step); the
    #: plant also keeps it under half the contact's fastest time constant (:attr:`Plant.contact_substep_s`)
    contact_substep_s: float = 0.0005

    def validate(self) -> "PlantConfig":
        self.actuators.validate()
        if not self.linear_drag_n_per_m_s >= 0.0:
            raise ValueError(f"linear_drag_n_per_m_s must be >= 0, got {self.linear_drag_n_per_m_s!r}")
        if not 1e-5 <= self.max_substep_s <= 0.01:
            raise ValueError(f"max_substep_s must be in [1e-5, 0.01] s, got {self.max_substep_s!r}")
        if not 1e-5 <= self.contact_substep_s <= self.max_substep_s:
            raise ValueError(f"contact_substep_s must be in [1e-5, max_substep_s] s, got {self.contact_substep_s!r}")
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
    #: all feet in contact and at rest (speed < LANDED_SPEED_M_S, rates < LANDED_RATE_RAD_S)
    landed: bool
    #: how many feet touch the floor at the end of the step
    feet_in_contact: int = 0
    #: mean normal force of each foot over the step (N)
    foot_normal_forces_n: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def height_m(self) -> float:
        """Height of the CG above its resting height (m, up positive)."""
        return -float(self.pos_ned_m[2])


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
    k, c = gp[_G_K], gp[_G_C]
    mus, muk = gp[_G_MUS], gp[_G_MUK]
    floor_z = gp[_G_FLOOR]
    w0, w1, w2 = x[10], x[11], x[12]
    for i in range(pts.shape[0]):
        rx, ry, rz = pts[i, 0], pts[i, 1], pts[i, 2]
        oz = r[2, 0] * rx + r[2, 1] * ry + r[2, 2] * rz
        d = x[2] + oz - floor_z
        if d <= 0.0:
            cs[i, _C_IN] = 0.0
            cs[i, _C_SLIP] = 0.0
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
        if cs[i, _C_IN] == 0.0:  # touches: held where it touched
            cs[i, _C_IN] = 1.0
            cs[i, _C_SLIP] = 0.0
            cs[i, _C_AN] = pn
            cs[i, _C_AE] = pe
        vt = math.sqrt(vn * vn + ve * ve)
        ftn = 0.0
        fte = 0.0
        if cs[i, _C_SLIP] != 0.0:
            if vt < gp[_G_VSTICK]:
                # slowed down: sticks, its spring holding the last sliding force (anchor kept)
                cs[i, _C_SLIP] = 0.0
            else:
                ftn = -muk * f_n * vn / vt
                fte = -muk * f_n * ve / vt
                cs[i, _C_AN] = pn + ftn / k
                cs[i, _C_AE] = pe + fte / k
        if cs[i, _C_SLIP] == 0.0:
            ftn = -k * (pn - cs[i, _C_AN]) - c * vn
            fte = -k * (pe - cs[i, _C_AE]) - c * ve
            ft = math.sqrt(ftn * ftn + fte * fte)
            if ft > mus * f_n:  # static friction exceeded: slides
                cs[i, _C_SLIP] = 1.0
                s = muk * f_n / ft
                ftn *= s
                fte *= s
                cs[i, _C_AN] = pn + ftn / k
                cs[i, _C_AE] = pe + fte / k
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
    contact = _contact_possible(x, pts, gp[_G_FLOOR], g, dt)
    nsub = nsub_air
    if contact:
        nc = int(math.ceil(dt / h_contact - 1e-9))
        if nc > nsub:
            nsub = nc
    else:
        for i in range(npts):
            cs[i, _C_IN] = 0.0
            cs[i, _C_SLIP] = 0.0
    h = dt / nsub
    tau_m = p[P.MOTOR_TAU]
    tau_s = p[P.SERVO_TAU]
    km = 1.0 - math.exp(-h / tau_m)
    ks = 1.0 - math.exp(-h / tau_s)
    rate_step = p[P.SERVO_RATE] * h
    drag = aux[_A_DRAG]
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
            f_ext[i] = -drag * (x[3 + i] - aux[_A_WN + i]) + aux[_A_PN + i]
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
        if x[2] + r[2, 0] * pts[i, 0] + r[2, 1] * pts[i, 1] + r[2, 2] * pts[i, 2] > gp[_G_FLOOR]:
            n_in += 1
    return n_in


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
        gear = vehicle.gear
        self.gear = gear
        self.n_feet = gear.n_feet
        feet = gear.feet_array()
        # body points that touch when it tips over: the rotor hubs and the top of the fuselage
        body = np.vstack((vehicle.rotor_positions_frd_m(), [[0.0, 0.0, -0.5 * vehicle.fuselage_height_m]]))
        self.contact_points_frd_m = np.ascontiguousarray(np.vstack((feet, body)))
        self._gp = np.zeros(_N_GEAR)
        self._gp[_G_K] = gear.stiffness_n_per_m
        self._gp[_G_C] = gear.damping_n_s_per_m
        self._gp[_G_MUS] = gear.friction_static
        self._gp[_G_MUK] = gear.friction_sliding
        self._gp[_G_VSTICK] = STICK_SPEED_M_S
        #: NED z of the floor: the feet are compressed by the weight's equal share when the CG is at ground_z_m
        self.floor_z_m = c.ground_z_m + float(feet[:, 2].max()) - vehicle.weight_n / (gear.n_feet * gear.stiffness_n_per_m)
        self._gp[_G_FLOOR] = self.floor_z_m
        self._cs = np.zeros((self.contact_points_frd_m.shape[0], 4))
        #: the contact's fastest decay rate (1/s): the feet's damping against the mass and against each
        #: principal inertia (normal and tangential damping on every foot at once)
        ft = feet
        j = (vehicle.jxx_kg_m2, vehicle.jyy_kg_m2, vehicle.jzz_kg_m2)
        arm2 = (float(np.sum(ft[:, 1] ** 2 + ft[:, 2] ** 2)), float(np.sum(ft[:, 0] ** 2 + ft[:, 2] ** 2)),
                float(np.sum(ft[:, 0] ** 2 + ft[:, 1] ** 2)))
        cd = gear.damping_n_s_per_m
        self.contact_rate_1_s = max([gear.n_feet * cd / vehicle.mass_kg] + [cd * a / ji for a, ji in zip(arm2, j)])
        #: the contact sub-step used: explicit contact forces are stable for h * rate < 2; this keeps 4x margin
        self.contact_substep_s = min(c.contact_substep_s, 0.5 / self.contact_rate_1_s)
        self.x = np.zeros(N_STATE_QUAT)
        self.act = np.zeros(4)
        self.cmd = np.zeros(4)
        self.sf = np.zeros(3)
        self.acc = np.zeros(3)
        self.fn = np.zeros(self.contact_points_frd_m.shape[0])
        self.feet_in_contact = 0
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
        """Put the vehicle somewhere. Default: at rest standing on its feet at the origin, level, rotors
        stopped. A position above the ground (z < ground_z_m) spawns it airborne with the given velocity,
        attitude, rates and rotor speeds (the commands are set equal, so it starts in the trim it is given);
        z >= ground_z_m puts it at rest on its feet at the given yaw."""
        z0 = self.config.ground_z_m
        pos = np.array([0.0, 0.0, z0] if pos_ned_m is None else pos_ned_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"pos_ned_m must be 3 finite numbers, got {pos_ned_m!r}")
        self.x[:] = 0.0
        self.x[Q.POS] = pos
        on_ground = bool(pos[2] >= z0)
        if on_ground:
            self.x[2] = z0
            self.x[Q.QUAT] = euler_to_quat(0.0, 0.0, float(euler_rad[2]))
        else:
            self.x[Q.VEL] = np.asarray(vel_ned_m_s, dtype=float)
            self.x[Q.QUAT] = euler_to_quat(float(euler_rad[0]), float(euler_rad[1]), float(euler_rad[2]))
            self.x[Q.RATE] = np.asarray(rates_frd_rad_s, dtype=float)
        self._cs[:] = 0.0
        self.act[:3] = np.asarray(omega_rad_s, dtype=float)
        self.act[3] = float(alpha_rad)
        self.cmd[:] = self.act
        self.t_s = float(t_s)
        self._update_outputs(on_ground)

    def _update_outputs(self, on_ground: bool) -> None:
        # specific force / acceleration / contact consistent with the current state (after a reset)
        r = quat_to_rot_frd_to_ned(self.x[6:10])
        g = self._p[P.G]
        self.fn[:] = 0.0
        if on_ground:
            # at rest on its feet: the floor carries what the rotors do not
            self.sf[:] = -r[2, :] * g
            self.acc[:] = 0.0
            self.fn[:self.n_feet] = self.vehicle.weight_n / self.n_feet
            self.feet_in_contact = self.n_feet
        else:
            wr = wrench(self.act[0], self.act[1], self.act[2], self.act[3], self._p)
            f_ext = -self.config.linear_drag_n_per_m_s * (self.x[3:6] - np.asarray(self.config.wind_ned_m_s))
            self.sf[:] = (wr[:3] + r.T @ f_ext) / self._p[P.MASS]
            self.acc[:] = r @ self.sf + np.array([0.0, 0.0, g])
            self.feet_in_contact = 0
        self._update_landed()

    def _update_landed(self) -> None:
        x = self.x
        self.landed = bool(
            self.feet_in_contact == self.n_feet
            and x[3] * x[3] + x[4] * x[4] + x[5] * x[5] < LANDED_SPEED_M_S ** 2
            and x[10] * x[10] + x[11] * x[11] + x[12] * x[12] < LANDED_RATE_RAD_S ** 2)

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
        """Advance by ``dt_s`` with the current commands (compiled; sub-stepped to ``max_substep_s``, and to
        ``contact_substep_s`` near the floor)."""
        if dt_s <= 0.0:
            return
        c = self.config
        nsub = max(1, int(math.ceil(dt_s / c.max_substep_s - 1e-9)))
        self.feet_in_contact = int(advance(self.x, self.act, self.cmd, self._p, self._aux, dt_s, nsub,
                                           self.contact_substep_s, self.contact_points_frd_m, self.n_feet, self._gp,
                                           self._cs, self.sf, self.acc, self.fn))
        self.t_s += dt_s
        self._update_landed()

    def set_push(self, force_ned_n: Sequence[float]) -> None:
        """An external force at the CG (NED, N), held until changed (e.g. a hand pushing the vehicle)."""
        f = np.asarray(force_ned_n, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force_ned_n must be 3 finite numbers, got {force_ned_n!r}")
        self._aux[_A_PN:_A_PD + 1] = f

    @property
    def foot_normal_forces_n(self) -> np.ndarray:
        """Mean normal force of each foot over the last step (N), a view."""
        return self.fn[:self.n_feet]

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
            feet_in_contact=self.feet_in_contact,
            foot_normal_forces_n=self.foot_normal_forces_n.copy(),
        )


def replace_actuators(config: PlantConfig, **changes) -> PlantConfig:
    """A copy of ``config`` with actuator-map fields changed (e.g. ``motor_curve="speed"``)."""
    return replace(config, actuators=replace(config.actuators, **changes))
