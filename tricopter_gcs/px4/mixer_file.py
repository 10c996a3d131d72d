"""PX4 legacy mixer files (v1.13 and earlier): parser, evaluator and the tricopter ``.main.mix`` generator.

Syntax (PX4 ``ROMFS/px4fmu_common/mixers/README.md`` v1.7.3 and PX4-user_guide ``concept/mixing.md``): only
lines that start with a capital letter and a colon are significant, everything else is a comment.

* ``Z:`` null mixer: one output, always 0.
* ``M: <n>`` simple mixer, then an optional ``O: <-ve scale> <+ve scale> <offset> <lower> <upper>`` output
  scaler (optional since v1.9; default 10000 10000 0 -10000 10000) and ``n`` lines
  ``S: <group> <index> <-ve scale> <+ve scale> <offset> <lower> <upper>``.
* ``R: <geometry> [<roll> <pitch> <yaw> <idle>]`` multirotor mixer on a geometry compiled into PX4
  (the short form ``R: 3y`` of v1.12 uses 10000 10000 10000 0).
* ``H: <n>`` helicopter: ``T:`` throttle curve (5 points), ``P:`` pitch curve (5 points), then ``n`` swash
  plate servo lines ``S: <angle deg> <arm length> <scale> <offset> <min> <max>``.

Numbers are integers scaled by 10000. A scaler maps x to (x < 0 ? neg : pos) * x + offset, clamped to
[lower, upper] (PX4 ``Mixer::scale``); a simple mixer's output is the output scaler applied to the sum of its
input scalers. The evaluator covers ``Z:`` and ``M:`` exactly; ``R:`` and ``H:`` depend on PX4's compiled
geometry tables and helicopter logic and are parsed and validated, not evaluated.

The generator writes the tricopter's mixer from the model's mixer matrix (``model.allocation``): simple
mixers for the three motors (roll, pitch and thrust rows of M^-1, in thrust units) and the yaw servo with the
hover tilt as its offset. Pure code.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from tricopter_gcs.errors import InputError
from tricopter_gcs.model.allocation import hover_trim, mixer_matrix
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = [
    "Scaler",
    "NullMixer",
    "SimpleMixer",
    "MultirotorMixer",
    "HelicopterMixer",
    "MixerFile",
    "parse_mixer",
    "evaluate",
    "LegacyScales",
    "legacy_scales",
    "legacy_main_mix",
    "legacy_config_txt",
    "legacy_airframe",
    "GROUP_ATTITUDE",
]

SCALE = 10000.0
GROUP_ATTITUDE = 0
_LINE = re.compile(r"^([A-Z]):(.*)$")


@dataclass(frozen=True)
class Scaler:
    neg: float
    pos: float
    offset: float
    lower: float
    upper: float

    def apply(self, x: float) -> float:
        y = x * (self.neg if x < 0.0 else self.pos) + self.offset
        return min(max(y, self.lower), self.upper)


DEFAULT_OUTPUT = Scaler(1.0, 1.0, 0.0, -1.0, 1.0)


@dataclass(frozen=True)
class NullMixer:
    line: int

    n_outputs = 1


@dataclass(frozen=True)
class SimpleMixer:
    line: int
    output: Scaler
    inputs: tuple[tuple[int, int, Scaler], ...]  # (group, index, scaler)

    n_outputs = 1


@dataclass(frozen=True)
class MultirotorMixer:
    line: int
    geometry: str
    roll_scale: float
    pitch_scale: float
    yaw_scale: float
    idle: float

    @property
    def n_outputs(self) -> int:
        m = re.match(r"(\d+)", self.geometry)
        return int(m.group(1)) if m else 0


@dataclass(frozen=True)
class HelicopterMixer:
    line: int
    throttle_curve: tuple[float, ...]
    pitch_curve: tuple[float, ...]
    servos: tuple[tuple[float, ...], ...]  # angle deg, arm length, scale, offset, min, max

    @property
    def n_outputs(self) -> int:
        return 1 + len(self.servos)  # throttle plus the swash plate servos


Mixer = NullMixer | SimpleMixer | MultirotorMixer | HelicopterMixer


@dataclass(frozen=True)
class MixerFile:
    source: str
    mixers: tuple[Mixer, ...]

    @property
    def n_outputs(self) -> int:
        return sum(m.n_outputs for m in self.mixers)


def _ints(source: str, lineno: int, text: str, n_min: int, n_max: int | None = None) -> list[float]:
    parts = text.split()
    n_max = n_min if n_max is None else n_max
    if not n_min <= len(parts) <= n_max:
        raise InputError(
            f"{source}: line {lineno}: expected {n_min if n_min == n_max else f'{n_min}-{n_max}'} numbers, "
            f"got {len(parts)}: {text.strip()!r}"
        )
    out = []
    for p in parts:
        try:
            out.append(float(int(p)))
        except ValueError:
            raise InputError(f"{source}: line {lineno}: {p!r} is not an integer") from None
    return out


def _scaler(source: str, lineno: int, vals: Sequence[float]) -> Scaler:
    neg, pos, off, lo, hi = (x / SCALE for x in vals)
    if lo > hi:
        raise InputError(f"{source}: line {lineno}: lower limit {vals[3]:.0f} above upper limit {vals[4]:.0f}")
    return Scaler(neg, pos, off, lo, hi)


def parse_mixer(text: str, source: str = "<mixer>") -> MixerFile:
    """Parse a PX4 mixer file. :class:`InputError` names the file, line and text of the first problem."""
    lines = [(i + 1, m.group(1), m.group(2)) for i, raw in enumerate(text.splitlines())
             if (m := _LINE.match(raw.rstrip("\r")))]
    mixers: list[Mixer] = []
    k = 0
    while k < len(lines):
        lineno, tag, rest = lines[k]
        k += 1
        if tag == "Z":
            mixers.append(NullMixer(lineno))
        elif tag == "M":
            (n,) = _ints(source, lineno, rest, 1)
            out = DEFAULT_OUTPUT
            if k < len(lines) and lines[k][1] == "O":
                ol, _, orest = lines[k]
                out = _scaler(source, ol, _ints(source, ol, orest, 5))
                k += 1
            inputs = []
            for _ in range(int(n)):
                if k >= len(lines) or lines[k][1] != "S":
                    raise InputError(f"{source}: line {lineno}: 'M: {int(n)}' needs {int(n)} S: lines")
                sl, _, srest = lines[k]
                v = _ints(source, sl, srest, 7)
                inputs.append((int(v[0]), int(v[1]), _scaler(source, sl, v[2:])))
                k += 1
            mixers.append(SimpleMixer(lineno, out, tuple(inputs)))
        elif tag == "R":
            parts = rest.split()
            if len(parts) not in (1, 5):
                raise InputError(f"{source}: line {lineno}: 'R:' needs a geometry and 0 or 4 numbers: {rest.strip()!r}")
            geo = parts[0]
            if not re.fullmatch(r"\d+[a-z+\-]*[a-z0-9+\-]*", geo):
                raise InputError(f"{source}: line {lineno}: unknown multirotor geometry {geo!r}")
            s = _ints(source, lineno, " ".join(parts[1:]), 4) if len(parts) == 5 else [SCALE, SCALE, SCALE, 0.0]
            mixers.append(MultirotorMixer(lineno, geo, s[0] / SCALE, s[1] / SCALE, s[2] / SCALE, s[3] / SCALE))
        elif tag == "H":
            (n,) = _ints(source, lineno, rest, 1)
            curves: dict[str, tuple[float, ...]] = {}
            for want in ("T", "P"):
                if k >= len(lines) or lines[k][1] != want:
                    raise InputError(f"{source}: line {lineno}: 'H:' must be followed by T: and P: curves")
                cl, _, crest = lines[k]
                curves[want] = tuple(x / SCALE for x in _ints(source, cl, crest, 5))
                k += 1
            servos = []
            for _ in range(int(n)):
                if k >= len(lines) or lines[k][1] != "S":
                    raise InputError(f"{source}: line {lineno}: 'H: {int(n)}' needs {int(n)} S: lines")
                sl, _, srest = lines[k]
                v = _ints(source, sl, srest, 6)
                servos.append((v[0], v[1] / SCALE, v[2] / SCALE, v[3] / SCALE, v[4] / SCALE, v[5] / SCALE))
                k += 1
            mixers.append(HelicopterMixer(lineno, curves["T"], curves["P"], tuple(servos)))
        else:
            raise InputError(f"{source}: line {lineno}: unexpected '{tag}:' line: {tag}:{rest}")
    if not mixers:
        raise InputError(f"{source}: no mixer definitions found")
    return MixerFile(source, tuple(mixers))


def evaluate(mf: MixerFile, controls: Mapping[int, Sequence[float]]) -> np.ndarray:
    """Outputs (-1..1) of a file of ``Z:``/``M:`` mixers for control groups ``{group: [values...]}``."""
    out: list[float] = []
    for m in mf.mixers:
        if isinstance(m, NullMixer):
            out.append(0.0)
        elif isinstance(m, SimpleMixer):
            s = 0.0
            for group, index, sc in m.inputs:
                vals = controls.get(group, ())
                x = float(vals[index]) if index < len(vals) else 0.0
                s += sc.apply(x)
            out.append(m.output.apply(s))
        else:
            raise NotImplementedError(
                f"{mf.source}: line {m.line}: {type(m).__name__} uses PX4's compiled tables; not evaluated here"
            )
    return np.array(out)


# ----------------------------------------------------------------------------- generator
@dataclass(frozen=True)
class LegacyScales:
    """Physical meaning of the legacy mixer's inputs (actuator_controls_0, roll/pitch/yaw -1..1, thrust 0..1).

    roll 1 = roll_nm, pitch 1 = pitch_nm (FRD torques), thrust 1 = thrust_n (upwards, = 3 kt omega_max^2);
    motor outputs are thrust fractions f = w^2 / omega_max^2 mapped to -1..1 (out = 2 f - 1), the rear motor
    carrying the vertical component of its thrust; yaw 1 moves the servo by yaw_servo (of its -1..1 range)
    from the hover tilt servo_offset."""

    roll_nm: float
    pitch_nm: float
    thrust_n: float
    servo_offset: float
    yaw_servo: float = 1.0
    coeffs: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # f_i = coeffs @ [roll, pitch, thrust]


def legacy_scales(v: TricopterParams) -> LegacyScales:
    """Scales and motor coefficients from the model's mixer matrix M (eq. 13).

    M's first three rows involve only Omega_1..3 (u_psi alone involves Omega_4), so Omega_1..3 =
    A^-1 [u_z, u_phi, u_theta] with A = M[:3, :3], exactly; with u_z = -thrust * thrust_n, u_phi = roll *
    roll_nm, u_theta = pitch * pitch_nm: f = Omega / omega_max^2 = coeffs @ [roll, pitch, thrust]."""
    w2 = v.omega_max_rad_s**2
    kt = v.kt_n_per_rad2_s2
    roll_nm = v.l1_m * kt * w2
    pitch_nm = v.l2_m * kt * w2
    thrust_n = 3.0 * kt * w2
    a_inv = np.linalg.inv(mixer_matrix(v)[:3, :3])
    scale = np.diag([-thrust_n, roll_nm, pitch_nm])  # [thrust, roll, pitch] -> [u_z, u_phi, u_theta]
    c_trp = a_inv @ scale / w2  # columns thrust, roll, pitch
    coeffs = c_trp[:, [1, 2, 0]]  # columns roll, pitch, thrust
    ht = hover_trim(v)
    lo, hi = v.tilt_min_rad, v.tilt_max_rad
    servo = 2.0 * (ht.alpha_rad - lo) / (hi - lo) - 1.0
    return LegacyScales(roll_nm, pitch_nm, thrust_n, servo, 1.0, coeffs)


def _s(x: float) -> int:
    return int(round(x * SCALE))


def legacy_main_mix(v: TricopterParams, header: str, servo_output: int = 4, name: str = "tricopter") -> str:
    """The tricopter's ``.main.mix``: three motor simple mixers (MAIN1..3) and the yaw servo on
    ``servo_output`` (null mixers fill the channels in between)."""
    sc = legacy_scales(v)
    out = [header.rstrip("\n"), ""]
    out += [
        f"Single-tilt tricopter mixer for PX4 up to v1.13 (SYS_CTRL_ALLOC 0): {name}",
        "Derived from the model's mixer matrix M (eq. 13): motor thrust fractions f = w^2/omega_max^2 are",
        "f = coeffs . [roll, pitch, thrust]; each motor output is 2 f - 1 (O: line), i.e. PWM min..max.",
        f"Inputs (control group 0): roll 1 = {sc.roll_nm:.5f} N m, pitch 1 = {sc.pitch_nm:.5f} N m, "
        f"thrust 1 = {sc.thrust_n:.4f} N;",
        "yaw 1 = +1 on the servo (positive alpha, thrust to the left, +yaw rotation) from the hover tilt offset.",
        "Legacy simple mixers apply no THR_MDL_FAC: the ESC should be linear in thrust (w^2); the rear motor",
        "output carries the vertical thrust (its 1/cos(alpha) = "
        f"{1 / math.cos(hover_trim(v).alpha_rad):.4f} at hover is left to the integrators).",
        "",
    ]
    labels = ("front right (rotor 1)", "front left (rotor 2)", "rear, on the tilt servo (rotor 3)")
    for i in range(3):
        out.append(f"Motor {i + 1}: {labels[i]}")
        out.append("M: 3")
        out.append(f"O: {_s(2.0):6d} {_s(2.0):6d} {_s(-1.0):6d} {_s(-1.0):6d} {_s(1.0):6d}")
        for idx, col in ((0, 0), (1, 1), (3, 2)):
            c = _s(sc.coeffs[i, col])
            out.append(f"S: 0 {idx} {c:6d} {c:6d} {0:6d} {_s(-1.0):6d} {_s(1.0):6d}")
        out.append("")
    for ch in range(4, servo_output):
        out += [f"Output {ch}: unused", "Z:", ""]
    out.append(f"Yaw servo (output {servo_output}): hover tilt {math.degrees(hover_trim(v).alpha_rad):.2f} deg "
               f"= servo {sc.servo_offset:+.4f} as the offset")
    out.append("M: 1")
    out.append(f"O: {_s(1.0):6d} {_s(1.0):6d} {_s(sc.servo_offset):6d} {_s(-1.0):6d} {_s(1.0):6d}")
    out.append(f"S: 0 2 {_s(sc.yaw_servo):6d} {_s(sc.yaw_servo):6d} {0:6d} {_s(-1.0):6d} {_s(1.0):6d}")
    out.append("")
    return "\n".join(out)


def legacy_config_txt(header: str, mixer_name: str) -> str:
    """``/fs/microsd/etc/config.txt`` lines that load the mixer (copy the .main.mix to /fs/microsd/etc/mixers/)."""
    return "\n".join([
        header.rstrip("\n"),
        f"# Copy {mixer_name}.main.mix to /fs/microsd/etc/mixers/ and this file to /fs/microsd/etc/config.txt.",
        "# PX4 v1.13 only: param set SYS_CTRL_ALLOC 0 (legacy mixing) and reboot first.",
        f"set MIXER {mixer_name}",
        "# motors at PWM_RATE; the servo channel stays at the 50 Hz default",
        "set PWM_OUT 123",
        "",
    ])


def legacy_airframe(header: str, mixer_name: str, airframe_name: str, params: Mapping[str, float],
                    servo_output: int) -> str:
    """A legacy (v1.12/v1.13) airframe file, the shape of PX4's 14001_tri_y_yaw+."""
    out = [
        "#!/bin/sh",
        header.rstrip("\n"),
        "#",
        f"# @name {airframe_name} (legacy mixer)",
        "#",
        "# @type Tricopter Y+",
        "# @class Copter",
        "#",
        "# @output MAIN1 motor 1",
        "# @output MAIN2 motor 2",
        "# @output MAIN3 motor 3",
        f"# @output MAIN{servo_output} yaw servo",
        "#",
        "# @board px4_fmu-v2 exclude",
        "#",
        "",
        ". ${R}etc/init.d/rc.mc_defaults",
        "",
        "# MAV_TYPE_TRICOPTER 15",
        "param set-default MAV_TYPE 15",
        "",
    ]
    for name, value in params.items():
        out.append(f"param set-default {name} {value}")
    out += ["", f"set MIXER {mixer_name}", "", "# motors at PWM_RATE; the servo channel stays at the 50 Hz default",
            "set PWM_OUT 123", ""]
    return "\n".join(out)
