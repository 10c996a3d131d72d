"""The vehicle's geometry and actuators as PX4 control-allocation parameters (CA_AIRFRAME 8) and outputs.

Conventions (the single place they are defined; the SITL bridge and the reference vehicle use the same):

* Rotors: CA_ROTOR0 = paper rotor 1 (front right, +y), CA_ROTOR1 = rotor 2 (front left), CA_ROTOR2 =
  rotor 3 (rear, x = -l) on tilt servo 1 (CA_ROTOR2_TILT 1). Positions in FRD metres.
* Thrust model: the motor command m in [0, 1] sets the rotor speed w = m * omega_max, so the thrust is
  F = kt omega_max^2 m^2: CA_ROTORn_CT = kt omega_max^2 (N) and THR_MDL_FAC = 1 (PX4's rel_thrust =
  f m^2 + (1 - f) m with f = 1). PX4's allocator then works in thrust: u = F / CT.
* Reaction torque: every rotor of the paper's vehicle gives -kd w^2 about body z (all spin the same way),
  i.e. torque = -(kd/kt) F; PX4's yaw moment is +CT KM u, so CA_ROTORn_KM = -kd/kt (negative = CW).
  With a yaw tilt servo PX4 ignores KM for control (yaw by differential thrust disabled); the reaction
  torque becomes a steady yaw trim that the yaw-rate integrator holds (see gain_conversion).
* Tilt servo: paper alpha > 0 tilts rotor 3's thrust towards -y (left) and gives +yaw torque. PX4's tilt
  angle is measured towards CA_SV_TL0_TD, so TD = 270 (left) makes PX4's angle equal to alpha:
  alpha = lerp(MINA, MAXA, (s + 1) / 2) for the servo command s in [-1, 1], MINA/MAXA = the vehicle's
  tilt_min_deg/tilt_max_deg. PX4's servo effectiveness is then +1 on yaw (updateTorqueSign).
* Outputs: Motor1..3 (functions 101..103) on MAIN 1..3, Servo1 (201) on the servo output; motors [0, 1] ->
  PWM min..max, servo [-1, 1] -> PWM min..max.

Pure code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from tricopter_gcs.errors import InputError, cut
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.allocation import (
    CAGeometry,
    PX4Mix,
    Rotor,
    TiltServo,
    build_mix,
    motor_command_to_thrust,
    thrust_to_motor_command,
    tilt_angle_rad,
    tilt_command_for_angle,
)

__all__ = [
    "OutputOptions",
    "options_from_mapping",
    "px4_geometry",
    "ca_params",
    "output_params",
    "actuators_to_rotors",
    "Px4HoverTrim",
    "px4_hover_trim",
    "THR_MDL_FAC",
    "TILT_DIRECTION_DEG",
]

#: the thrust model stated above (w proportional to the motor command)
THR_MDL_FAC = 1.0
#: PX4 tilt direction towards MAXA: 270 = left, so PX4's tilt angle is the paper's alpha
TILT_DIRECTION_DEG = 270


@dataclass(frozen=True)
class OutputOptions:
    """PX4 output settings that are not part of the vehicle's physics (generator options file / CLI)."""

    airframe_id: int = 14101
    motor_outputs: tuple[int, int, int] = (1, 2, 3)
    servo_output: int = 5
    motor_pwm_min_us: int = 1000
    motor_pwm_max_us: int = 2000
    motor_pwm_disarmed_us: int = 1000
    servo_pwm_min_us: int = 1000
    servo_pwm_max_us: int = 2000
    servo_pwm_disarmed_us: int = 1500
    #: PWM_MAIN_TIM<n> of the servo's timer group (None: leave all timers at PX4's 400 Hz default).
    #: Pixhawk boards with an IO processor (boards/px4/io-v2/src/timer_config.cpp: io timer 0 = TIM2 on MAIN
    #: 1-2, 1 = TIM4 on MAIN 3-4, 2 = TIM3 on MAIN 5-8) drive MAIN5-8 from PWM_MAIN_TIM2, so the servo on MAIN5
    #: shares no timer with a motor. Board-specific: check your board's groups in QGC's Actuators page.
    servo_timer_group: int | None = 2
    servo_rate_hz: int = 50
    #: integrator-limit margin over the hover trim: limit = max(PX4 default, margin * |trim|)
    trim_margin: float = 1.5
    #: add the indoor optical-flow estimator, arming and logging settings (tricopter_gcs.px4.indoor)
    indoor_flow: bool = True
    extra: dict[str, float] = field(default_factory=dict)
    #: the options file, for messages
    source: str = field(default="<options>", compare=False)

    def check(self, source: str = "<options>") -> None:
        outs = list(self.motor_outputs) + [self.servo_output]
        if len(set(outs)) != len(outs) or any(not 1 <= o <= 8 for o in outs):
            raise InputError(f"{source}: outputs {cut(outs)} must be distinct MAIN channels 1..8")
        if self.servo_timer_group is not None and not 0 <= self.servo_timer_group <= 3:
            raise InputError(f"{source}: servo_timer_group = {cut(self.servo_timer_group)} must be 0..3")
        if not self.trim_margin >= 1.0:
            raise InputError(f"{source}: trim_margin = {cut(self.trim_margin)} must be >= 1")


def options_from_mapping(data: Mapping[str, Any], source: str = "<options>") -> OutputOptions:
    """Options from a parsed TOML document with one ``[px4_output]`` table. Every key is typed: a string where
    a number or true/false is wanted, a float where a whole number is wanted, an unknown key: InputError."""
    from tricopter_gcs.model.schema import Section

    root = Section(data, source)
    sec = root.section("px4_output", optional=True)
    root.done()
    if sec is None:
        return OutputOptions(source=source)
    d = OutputOptions()
    kw: dict[str, Any] = {"source": source}
    for name in ("airframe_id", "servo_output", "motor_pwm_min_us", "motor_pwm_max_us", "motor_pwm_disarmed_us",
                 "servo_pwm_min_us", "servo_pwm_max_us", "servo_pwm_disarmed_us", "servo_rate_hz"):
        kw[name] = sec.integer(name, default=getattr(d, name))
    kw["motor_outputs"] = sec.integers("motor_outputs", count=3, default=d.motor_outputs)
    if sec.has("servo_timer_group") and sec.raw("servo_timer_group") in ("none", -1):
        kw["servo_timer_group"] = None  # "none" or -1: leave the timers at PX4's default
    else:
        kw["servo_timer_group"] = sec.integer("servo_timer_group", default=d.servo_timer_group)
    kw["trim_margin"] = sec.number("trim_margin", default=d.trim_margin)
    kw["indoor_flow"] = sec.boolean("indoor_flow", default=d.indoor_flow)
    extra = sec.section("extra", optional=True)
    if extra is not None:
        # whole numbers stay whole (INT32 parameters); anything else must be a finite number
        kw["extra"] = {k: extra.integer(k) if type(extra.raw(k)) is int else extra.number(k) for k in extra.keys()}
        extra.done()
    sec.done()
    opts = OutputOptions(**kw)
    opts.check(source)
    return opts


def px4_geometry(v: TricopterParams) -> CAGeometry:
    """The CA_AIRFRAME 8 geometry of the vehicle (conventions in the module docstring)."""
    pos = v.rotor_positions_frd_m()
    ct = v.kt_n_per_rad2_s2 * v.omega_max_rad_s**2
    km = -v.kd_nm_per_rad2_s2 / v.kt_n_per_rad2_s2
    rotors = tuple(
        Rotor(float(pos[i, 0]), float(pos[i, 1]), float(pos[i, 2]), ct, km, 1 if i == 2 else 0) for i in range(3)
    )
    tilt = TiltServo(math.degrees(v.tilt_min_rad), math.degrees(v.tilt_max_rad), TILT_DIRECTION_DEG, 1)
    return CAGeometry(rotors, (tilt,))


def _r(x: float, nd: int = 6) -> float:
    y = round(float(x), nd)
    return 0.0 if y == 0 else y


def ca_params(v: TricopterParams) -> dict[str, int | float]:
    """CA_* and THR_MDL_FAC for the vehicle (ordered as PX4's airframe files list them)."""
    g = px4_geometry(v)
    out: dict[str, int | float] = {"CA_AIRFRAME": 8, "CA_METHOD": 2, "CA_ROTOR_COUNT": 3}
    for i, r in enumerate(g.rotors):
        out[f"CA_ROTOR{i}_PX"] = _r(r.px_m)
        out[f"CA_ROTOR{i}_PY"] = _r(r.py_m)
        out[f"CA_ROTOR{i}_PZ"] = _r(r.pz_m)
        out[f"CA_ROTOR{i}_CT"] = _r(r.ct, 4)
        out[f"CA_ROTOR{i}_KM"] = _r(r.km, 6)
    out["CA_ROTOR2_TILT"] = 1
    t = g.tilts[0]
    out["CA_SV_TL_COUNT"] = 1
    out["CA_SV_TL0_CT"] = 1
    out["CA_SV_TL0_MINA"] = _r(t.min_deg, 3)
    out["CA_SV_TL0_MAXA"] = _r(t.max_deg, 3)
    out["CA_SV_TL0_TD"] = int(t.direction_deg)
    out["THR_MDL_FAC"] = THR_MDL_FAC
    return out


def geometry_as_written(v: TricopterParams) -> CAGeometry:
    """The geometry PX4 will see from the rounded values of :func:`ca_params`."""
    from tricopter_gcs.px4.allocation import geometry_from_params

    return geometry_from_params(ca_params(v))


#: PX4 v1.16's MAIN outputs (PWM_MAIN_FUNC1..8 in its parameter metadata, src/drivers/pwm_out/module.yaml)
MAIN_OUTPUTS = 8
#: output function "Disabled" (src/lib/mixer_module/output_functions.yaml)
FUNCTION_DISABLED = 0


def output_params(opts: OutputOptions) -> dict[str, int | float]:
    """PWM_MAIN_FUNC/MIN/MAX/DIS for Motor1..3 and Servo1, the servo's timer group rate, and every other MAIN
    output disabled (FUNC 0), so that a function the vehicle had before (the stock tricopter's servo on MAIN4,
    say) is not left driving a second output after the push."""
    out: dict[str, int | float] = {}
    used = set(opts.motor_outputs) | {opts.servo_output}
    for ch in range(1, MAIN_OUTPUTS + 1):
        if ch not in used:
            out[f"PWM_MAIN_FUNC{ch}"] = FUNCTION_DISABLED
    for k, ch in enumerate(opts.motor_outputs):
        out[f"PWM_MAIN_FUNC{ch}"] = 101 + k
        out[f"PWM_MAIN_MIN{ch}"] = opts.motor_pwm_min_us
        out[f"PWM_MAIN_MAX{ch}"] = opts.motor_pwm_max_us
        out[f"PWM_MAIN_DIS{ch}"] = opts.motor_pwm_disarmed_us
    ch = opts.servo_output
    out[f"PWM_MAIN_FUNC{ch}"] = 201
    out[f"PWM_MAIN_MIN{ch}"] = opts.servo_pwm_min_us
    out[f"PWM_MAIN_MAX{ch}"] = opts.servo_pwm_max_us
    out[f"PWM_MAIN_DIS{ch}"] = opts.servo_pwm_disarmed_us
    if opts.servo_timer_group is not None:
        out[f"PWM_MAIN_TIM{opts.servo_timer_group}"] = opts.servo_rate_hz
    return out


def actuators_to_rotors(sp: np.ndarray, v: TricopterParams, geom: CAGeometry, thr_mdl_fac: float = THR_MDL_FAC):
    """PX4 actuator set-points (motor thrusts u in [0, 1], servo s in [-1, 1]) -> (w1, w2, w3, alpha).

    Motor: ESC command m = thrust_to_motor_command(u, THR_MDL_FAC), w = m omega_max. Servo: alpha =
    lerp(MINA, MAXA, (s + 1) / 2) (TD = 270, see the module docstring)."""
    w = [thrust_to_motor_command(float(sp[i]), thr_mdl_fac) * v.omega_max_rad_s for i in range(3)]
    alpha = tilt_angle_rad(geom.tilts[0], float(sp[3]))
    return w[0], w[1], w[2], alpha


@dataclass(frozen=True)
class Px4HoverTrim:
    """The model's exact hover expressed in PX4's units.

    actuator_sp: allocator outputs (motor thrust fractions u = F/CT, servo command s); motor_command: ESC
    commands m; control: the normalised set-point [roll, pitch, yaw, Tx, Ty, Tz] whose allocation gives
    actuator_sp (the trims PX4's rate integrators must hold, and -Tz the hover thrust)."""

    actuator_sp: tuple[float, ...]
    motor_command: tuple[float, float, float]
    servo_command: float
    control: tuple[float, ...]
    alpha_rad: float
    roll_rad: float
    rotor_thrust_n: tuple[float, float, float]

    @property
    def thrust_hover(self) -> float:
        return -self.control[5]


def px4_hover_trim(v: TricopterParams, mix: PX4Mix | None = None) -> Px4HoverTrim:
    """Hover of the full model (``model.allocation.hover_trim``) mapped into PX4's allocation.

    Raises :class:`InputError` when the hover is beyond the actuators (a motor above full thrust or the
    hover tilt beyond the servo range)."""
    geom = px4_geometry(v)
    if mix is None:
        mix = build_mix(geom)
    ht = hover_trim(v)
    ct = geom.rotors[0].ct
    u = [f / ct for f in ht.rotor_thrust_n]
    worst = max(range(3), key=lambda i: u[i])
    if u[worst] > 1.0:
        raise InputError(
            f"vehicle '{v.name}' ({v.source}): hover needs {ht.rotor_thrust_n[worst]:.3f} N from rotor {worst + 1}, "
            f"more than its maximum kt*omega_max^2 = {ct:.3f} N (mass_kg = {v.mass_kg})"
        )
    if not v.tilt_min_rad <= ht.alpha_rad <= v.tilt_max_rad:
        raise InputError(
            f"vehicle '{v.name}': hover tilt {math.degrees(ht.alpha_rad):.1f} deg is outside the servo range "
            f"[{math.degrees(v.tilt_min_rad):.1f}, {math.degrees(v.tilt_max_rad):.1f}] deg"
        )
    s = tilt_command_for_angle(geom.tilts[0], ht.alpha_rad)
    sp = np.array(u + [s])
    # the control vector that PX4's (linear, unsaturated) allocation maps to sp: mix c = sp - offset
    cols = [0, 1, 2, 5]
    c4 = np.linalg.solve(mix.mix[:, cols], sp - mix.tilt_offsets)
    c = np.zeros(6)
    c[cols] = c4
    m = tuple(thrust_to_motor_command(x, THR_MDL_FAC) for x in u)
    # self-check: the model's wrench from these commands is the hover wrench
    w = actuators_to_rotors(sp, v, geom)
    wr = wrench(w[0], w[1], w[2], w[3], v.to_array())
    if not np.allclose(wr[3:], 0.0, atol=1e-9):
        raise AssertionError(f"hover trim does not balance the torques: {wr[3:]}")
    return Px4HoverTrim(
        actuator_sp=tuple(float(x) for x in sp),
        motor_command=m,  # type: ignore[arg-type]
        servo_command=float(s),
        control=tuple(float(x) for x in c),
        alpha_rad=ht.alpha_rad,
        roll_rad=ht.roll_rad,
        rotor_thrust_n=ht.rotor_thrust_n,
    )


_ = motor_command_to_thrust  # re-exported helper used by callers of this module
