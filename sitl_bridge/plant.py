"""The tricopter plant behind the bridge: the foundation's nonlinear model plus what a real flight needs.

Pure (no I/O). :class:`Plant` holds the state and steps it with the compiled kernel
(:func:`sitl_bridge.plant_kernel.advance`: rotor and servo dynamics, ground contact, the model's
integration); the HIL_ACTUATOR_CONTROLS channels are turned into rotor speed and tilt commands by
:class:`~sitl_bridge.actuators.ActuatorMap`.

- Ground contact is through the vehicle's landing gear (``TricopterParams.gear``, the vehicle file's
  ``[landing_gear]``), the rotor hubs and the top of the fuselage. There is no landed state in the physics:
  on the ground the rigid body keeps integrating with the feet's forces and torques (it rests at the
  attitude its feet give, slides when pushed beyond friction, tips over when its CG passes beyond the feet).
  The floor is placed so that the CG of the vehicle standing level on its feet rests at ``z = ground_z_m``
  (exact when the feet are at one depth and share the weight equally, as the default gear does). "Landed" is
  only reported (:attr:`PlantState.landed`: all feet in contact and at rest).
- What the IMU needs: the step's mean specific force (FRD) and mean kinematic acceleration (NED), and the
  body rates.
- Optional wind and isotropic linear drag ``F = -c (v - v_wind)`` (NED, N), and a push at the CG.
- Faults: a failed motor and a stuck servo (:meth:`Plant.set_faults`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from sitl_bridge.actuators import ActuatorMap, ActuatorMapConfig
from sitl_bridge.plant_kernel import N_CONTACT_STATE, advance, aux_array, gear_array, set_push
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.model.frames import euler_to_quat, quat_to_euler, quat_to_rot_frd_to_ned
from tricopter_gcs.model.state import N_STATE_QUAT, Q
from tricopter_gcs.model.vehicle import P, TricopterParams

__all__ = [
    "replace_actuators",
    "PlantConfig",
    "PlantState",
    "Plant",
    "flight_state",
    "tilt_deg",
]

#: tilt from upright (deg) beyond which the vehicle is upset: on its side or back, or tumbling (PX4's attitude
#: failure default, FD_FAIL_R / FD_FAIL_P 60 deg)
UPSET_TILT_DEG = 60.0
#: "landed" (ground truth): all feet in contact, speed and body rates below these
LANDED_SPEED_M_S = 0.01
LANDED_RATE_RAD_S = 0.02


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
        self._aux = aux_array(c.linear_drag_n_per_m_s, c.wind_ned_m_s)
        gear = vehicle.gear
        self.gear = gear
        self.n_feet = gear.n_feet
        feet = gear.feet_array()
        # body points that touch when it tips over: the rotor hubs and the top of the fuselage
        body = np.vstack((vehicle.rotor_positions_frd_m(), [[0.0, 0.0, -0.5 * vehicle.fuselage_height_m]]))
        self.contact_points_frd_m = np.ascontiguousarray(np.vstack((feet, body)))
        #: NED z of the floor: the feet are compressed by the weight's equal share when the CG is at ground_z_m
        self.floor_z_m = c.ground_z_m + float(feet[:, 2].max()) - vehicle.weight_n / (gear.n_feet * gear.stiffness_n_per_m)
        self._gp = gear_array(gear, self.floor_z_m)
        self._cs = np.zeros((self.contact_points_frd_m.shape[0], N_CONTACT_STATE))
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
        set_push(self._aux, f)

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
