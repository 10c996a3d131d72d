"""PX4's control allocation (v1.14+, CA_AIRFRAME 8 "Multirotor with Tilt") re-implemented in numpy/numba.

What this follows, read in PX4/PX4-Autopilot ``src/modules/control_allocator/``:

* ``ActuatorEffectivenessRotors::computeEffectivenessMatrix``: for rotor i with axis a (unit), position r,
  thrust coefficient CT and moment ratio KM: thrust column = CT a, moment column = CT (r x a) - CT KM a.
  MC-tilt uses ``AxisConfiguration::FixedUpwards`` (a = (0, 0, -1); CA_ROTORn_AX/AY/AZ are ignored) and,
  when a tilt servo has yaw control, ``enableYawByDifferentialThrust(false)`` zeroes the motors' yaw row.
* ``ActuatorEffectivenessTilts::updateTorqueSign``: each tilt servo gets a unit column, yaw = +-1, the
  sign from the y of the rotor's position rotated by -TD about z (y < -0.01 -> +1, y > 0.01 -> -1).
  The servo columns come after the motors (actuator order: Motor1..n, then Servo1..).
* ``ActuatorEffectivenessMCTilt``: after allocation, a constant offset ``-1 - 2 MINA / (MAXA - MINA)`` is
  added to each tilt servo so that control 0 is the upright rotor; the matrix is not updated with the
  actual tilt ("TODO: dynamic matrix update").
* ``ActuatorEffectivenessRotors::tiltedAxis``: axis = Dcm(Euler(0, -angle, TD)) (0, 0, -1), angle =
  lerp(MINA, MAXA, (s + 1) / 2); used here by :func:`tilt_angle_rad` and :func:`tilted_axis`.
* ``ControlAllocationPseudoInverse``: mix = pinv(B) (``matrix::geninv``), then with normalize_rpy (true
  for rotor sources): roll and pitch columns divided by ``max(sqrt(|col|^2 / (n_nonzero / 2)))`` over
  roll and pitch (n_nonzero counts entries > 1e-3), the yaw column by its largest entry if that is > 0,
  the thrust columns by the mean norm of the non-zero rows of the thrust block; entries < 1e-3 set to 0.
* ``ControlAllocationSequentialDesaturation`` (CA_METHOD 2 "auto" selects it for MC and MC-tilt),
  ``mixAirmodeDisabled`` (MC_AIRMODE 0): mix roll/pitch/thrust, desaturate with the thrust column
  (decrease only), then roll, then pitch, then ``mixYaw``: add yaw, desaturate with the yaw column against
  a max raised by 15 % of the range, then thrust (decrease only). ``computeDesaturationGain`` skips
  actuators whose desaturation-vector entry is below 0.2 in magnitude and returns k_min + k_max; each
  desaturation applies the gain and then half the recomputed gain. Airmode RP and RPY are included.
* Output: the allocator's motor values are normalised *thrust* (thrust = CT u); ``mixer_module``'s motor
  output function turns thrust into the ESC command m with THR_MDL_FAC f by solving f m^2 + (1 - f) m = u
  (:func:`thrust_to_motor_command`). Motors are clipped to [0, 1], servos to [-1, 1].

Computed in float64 (PX4 uses float32; differences are ~1e-7 relative). Pure code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from tricopter_gcs.errors import InputError

__all__ = [
    "Rotor",
    "TiltServo",
    "CAGeometry",
    "PX4Mix",
    "geometry_from_params",
    "effectiveness_matrix",
    "build_mix",
    "allocate",
    "allocate_kernel",
    "thrust_to_motor_command",
    "motor_command_to_thrust",
    "tilt_angle_rad",
    "tilt_command_for_angle",
    "tilted_axis",
    "AXES",
]

#: rows of PX4's effectiveness matrix / columns of its mix
AXES = ("roll", "pitch", "yaw", "thrust_x", "thrust_y", "thrust_z")
ROLL, PITCH, YAW, TX, TY, TZ = range(6)


@dataclass(frozen=True)
class Rotor:
    """One CA_ROTORn: position in FRD metres, CT (N at full normalised thrust), KM (m; + = CCW)."""

    px_m: float
    py_m: float
    pz_m: float
    ct: float
    km: float
    tilt: int = 0  # CA_ROTORn_TILT: 0 none, 1..4 = tilt servo 0..3


@dataclass(frozen=True)
class TiltServo:
    """One CA_SV_TLn: angles in degrees (0 = upwards), TD = direction towards MAXA (0 front, 90 right)."""

    min_deg: float
    max_deg: float
    direction_deg: int
    control: int = 1  # 0 none, 1 yaw, 2 pitch, 3 yaw and pitch


@dataclass(frozen=True)
class CAGeometry:
    rotors: tuple[Rotor, ...]
    tilts: tuple[TiltServo, ...]

    @property
    def n_motors(self) -> int:
        return len(self.rotors)

    @property
    def n_actuators(self) -> int:
        return len(self.rotors) + len(self.tilts)

    def has_yaw_tilt(self) -> bool:
        return any(t.control in (1, 3) for t in self.tilts)


def geometry_from_params(params: Mapping[str, float]) -> CAGeometry:
    """Read a CA_AIRFRAME 8 geometry from CA_* parameter values (missing ones take PX4's defaults)."""
    if int(params.get("CA_AIRFRAME", 8)) != 8:
        raise InputError(f"CA_AIRFRAME = {params.get('CA_AIRFRAME')}: only 8 (multirotor with tilt) is modelled")
    n = int(params.get("CA_ROTOR_COUNT", 0))
    rotors = tuple(
        Rotor(
            float(params.get(f"CA_ROTOR{i}_PX", 0.0)),
            float(params.get(f"CA_ROTOR{i}_PY", 0.0)),
            float(params.get(f"CA_ROTOR{i}_PZ", 0.0)),
            float(params.get(f"CA_ROTOR{i}_CT", 6.5)),
            float(params.get(f"CA_ROTOR{i}_KM", 0.05)),
            int(params.get(f"CA_ROTOR{i}_TILT", 0)),
        )
        for i in range(n)
    )
    nt = int(params.get("CA_SV_TL_COUNT", 0))
    tilts = tuple(
        TiltServo(
            float(params.get(f"CA_SV_TL{i}_MINA", 0.0)),
            float(params.get(f"CA_SV_TL{i}_MAXA", 90.0)),
            int(params.get(f"CA_SV_TL{i}_TD", 0)),
            int(params.get(f"CA_SV_TL{i}_CT", 1)),
        )
        for i in range(nt)
    )
    return CAGeometry(rotors, tilts)


def _euler_dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """PX4 matrix::Dcm(Euler(roll, pitch, yaw)) = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cp * cy, -cr * sy + sr * sp * cy, sr * sy + cr * sp * cy],
            [cp * sy, cr * cy + sr * sp * sy, -sr * cy + cr * sp * sy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def tilted_axis(angle_rad: float, direction_rad: float) -> np.ndarray:
    """ActuatorEffectivenessRotors::tiltedAxis: the thrust axis (FRD unit vector) of a rotor tilted by
    ``angle_rad`` towards ``direction_rad`` (0 front, pi/2 right)."""
    return _euler_dcm(0.0, -angle_rad, direction_rad) @ np.array([0.0, 0.0, -1.0])


def tilt_angle_rad(tilt: TiltServo, command: float) -> float:
    """Tilt angle (rad, towards TD) for a servo command in [-1, 1]: lerp(MINA, MAXA, (s + 1) / 2)."""
    lo, hi = math.radians(tilt.min_deg), math.radians(tilt.max_deg)
    return lo + (hi - lo) * (command + 1.0) / 2.0


def tilt_command_for_angle(tilt: TiltServo, angle_rad: float) -> float:
    """Inverse of :func:`tilt_angle_rad`."""
    lo, hi = math.radians(tilt.min_deg), math.radians(tilt.max_deg)
    return 2.0 * (angle_rad - lo) / (hi - lo) - 1.0


def effectiveness_matrix(geom: CAGeometry) -> np.ndarray:
    """PX4's 6 x n effectiveness B (rows roll, pitch, yaw torque, thrust x, y, z; columns motors, servos)."""
    n = geom.n_actuators
    b = np.zeros((6, n))
    yaw_by_diff_thrust = not geom.has_yaw_tilt()
    axis = np.array([0.0, 0.0, -1.0])  # FixedUpwards
    for i, r in enumerate(geom.rotors):
        if abs(r.ct) < 1.1920929e-07:
            continue
        pos = np.array([r.px_m, r.py_m, r.pz_m])
        moment = r.ct * np.cross(pos, axis) - r.ct * r.km * axis
        thrust = r.ct * axis
        b[0:3, i] = moment
        b[3:6, i] = thrust
        if not yaw_by_diff_thrust:
            b[2, i] = 0.0
    # ActuatorEffectivenessTilts::updateTorqueSign
    for i, r in enumerate(geom.rotors):
        ti = r.tilt - 1
        if ti < 0 or ti >= len(geom.tilts):
            continue
        t = geom.tilts[ti]
        if t.control in (1, 3):
            td = math.radians(float(t.direction_deg))
            rot = _euler_dcm(0.0, 0.0, -td) @ np.array([r.px_m, r.py_m, r.pz_m])
            if rot[1] < -0.01:
                b[2, geom.n_motors + ti] = 1.0
            elif rot[1] > 0.01:
                b[2, geom.n_motors + ti] = -1.0
        if t.control in (2, 3):
            forwards = int(t.direction_deg) < 90 or int(t.direction_deg) > 270
            b[1, geom.n_motors + ti] = -1.0 if forwards else 1.0
    return b


@dataclass(frozen=True)
class PX4Mix:
    """Everything PX4's allocator holds for one geometry."""

    geometry: CAGeometry
    effectiveness: np.ndarray  # (6, n)
    mix_raw: np.ndarray  # (n, 6) pinv before normalisation
    scale: np.ndarray  # (6,) the normalisation divisors
    mix: np.ndarray  # (n, 6) normalised, small entries zeroed
    tilt_offsets: np.ndarray  # (n,) added to the servo outputs after allocation
    act_min: np.ndarray  # (n,)
    act_max: np.ndarray  # (n,)


def build_mix(geom: CAGeometry, normalize_rpy: bool = True) -> PX4Mix:
    """Effectiveness, pseudo-inverse and PX4's normalisation (ControlAllocationPseudoInverse)."""
    n = geom.n_actuators
    if geom.n_motors == 0:
        raise InputError("CA_ROTOR_COUNT = 0: no rotors to allocate to")
    b = effectiveness_matrix(geom)
    mix = np.linalg.pinv(b)
    raw = mix.copy()
    scale = np.ones(6)
    if normalize_rpy:
        nr = int(np.sum(np.abs(mix[:, ROLL]) > 1e-3))
        npi = int(np.sum(np.abs(mix[:, PITCH]) > 1e-3))
        rs = math.sqrt(float(mix[:, ROLL] @ mix[:, ROLL]) / (nr / 2.0)) if nr > 0 else 1.0
        ps = math.sqrt(float(mix[:, PITCH] @ mix[:, PITCH]) / (npi / 2.0)) if npi > 0 else 1.0
        scale[ROLL] = scale[PITCH] = max(rs, ps)
        scale[YAW] = float(np.max(mix[:, YAW]))
    norms = np.linalg.norm(mix[:, 3:6], axis=1)
    nz = int(np.sum(norms > 1.1920929e-07))
    if nz > 0:
        scale[TX] = scale[TY] = scale[TZ] = float(np.sum(norms)) / nz
    eps = 1.1920929e-07
    if scale[ROLL] > eps:
        mix[:, ROLL] /= scale[ROLL]
        mix[:, PITCH] /= scale[PITCH]
    if scale[YAW] > eps:
        mix[:, YAW] /= scale[YAW]
    if scale[TX] > eps:
        mix[:, 3:6] /= scale[TX]
    mix[np.abs(mix) < 1e-3] = 0.0
    offsets = np.zeros(n)
    for i, t in enumerate(geom.tilts):
        d = t.max_deg - t.min_deg
        if d > eps:
            offsets[geom.n_motors + i] = -1.0 - 2.0 * t.min_deg / d
    act_min = np.concatenate([np.zeros(geom.n_motors), -np.ones(len(geom.tilts))])
    act_max = np.ones(n)
    return PX4Mix(geom, b, raw, scale, mix, offsets, act_min, act_max)


@njit(cache=True)
def _gain(vec, sp, amin, amax):
    k_min = 0.0
    k_max = 0.0
    for i in range(sp.shape[0]):
        if abs(vec[i]) < 0.2:
            continue
        if sp[i] < amin[i]:
            k = (amin[i] - sp[i]) / vec[i]
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
        if sp[i] > amax[i]:
            k = (amax[i] - sp[i]) / vec[i]
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
    return k_min + k_max


@njit(cache=True)
def _desaturate(sp, vec, amin, amax, increase_only):
    g = _gain(vec, sp, amin, amax)
    if increase_only and g < 0.0:
        return
    for i in range(sp.shape[0]):
        sp[i] += g * vec[i]
    g = 0.5 * _gain(vec, sp, amin, amax)
    for i in range(sp.shape[0]):
        sp[i] += g * vec[i]


@njit(cache=True)
def allocate_kernel(mix, offsets, amin, amax, c, airmode):
    """Sequential desaturation (PX4 ControlAllocationSequentialDesaturation), tilt offsets, clipping.

    mix: (n, 6) normalised mix; c: control set-point [roll, pitch, yaw torque, thrust x, y, z] (normalised;
    thrust z is negative upwards). airmode: MC_AIRMODE (0 disabled, 1 roll/pitch, 2 roll/pitch/yaw).
    Returns the actuator set-points (n,): motors as normalised thrust in [0, 1], servos in [-1, 1]."""
    n = mix.shape[0]
    sp = np.zeros(n)
    tz = mix[:, 5].copy()
    yaw = mix[:, 2].copy()
    if airmode == 2:
        for i in range(n):
            s = 0.0
            for j in range(6):
                s += mix[i, j] * c[j]
            sp[i] = s
        _desaturate(sp, tz, amin, amax, False)
        _desaturate(sp, yaw, amin, amax, False)
    else:
        for i in range(n):
            s = 0.0
            for j in (0, 1, 3, 4, 5):
                s += mix[i, j] * c[j]
            sp[i] = s
        if airmode == 1:
            _desaturate(sp, tz, amin, amax, False)
        else:
            _desaturate(sp, tz, amin, amax, True)
            _desaturate(sp, mix[:, 0].copy(), amin, amax, False)
            _desaturate(sp, mix[:, 1].copy(), amin, amax, False)
        # mixYaw
        for i in range(n):
            sp[i] += mix[i, 2] * c[2]
        amax2 = amax + (amax - amin) * 0.15
        _desaturate(sp, yaw, amin, amax2, False)
        _desaturate(sp, tz, amin, amax, True)
    for i in range(n):
        sp[i] += offsets[i]
        if sp[i] < amin[i]:
            sp[i] = amin[i]
        elif sp[i] > amax[i]:
            sp[i] = amax[i]
    return sp


def allocate(px4mix: PX4Mix, control: np.ndarray, airmode: int = 0) -> np.ndarray:
    """Actuator set-points for a 6-vector of normalised torque and thrust demands (see allocate_kernel)."""
    c = np.asarray(control, dtype=float)
    if c.shape != (6,):
        raise ValueError("control must have 6 entries [roll, pitch, yaw, thrust_x, thrust_y, thrust_z]")
    return allocate_kernel(px4mix.mix, px4mix.tilt_offsets, px4mix.act_min, px4mix.act_max, c, airmode)


@njit(cache=True)
def thrust_to_motor_command(u, f):
    """mixer_module FunctionMotors::updateValues: ESC command m with f m^2 + (1 - f) m = u (f = THR_MDL_FAC)."""
    if f <= 0.0 or f > 1.0:
        return u
    a = f
    b = 1.0 - f
    t1 = b / (2.0 * a)
    t2 = b * b / (4.0 * a * a)
    if u > 0.0:
        return -t1 + math.sqrt(t2 + u / a)
    if u < 0.0:
        return t1 - math.sqrt(t2 - u / a)
    return 0.0


@njit(cache=True)
def motor_command_to_thrust(m, f):
    """The thrust model PX4 assumes: relative thrust = f m^2 + (1 - f) m."""
    return f * m * m + (1.0 - f) * m
