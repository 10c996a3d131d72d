"""Gain sets of the cascaded PID (paper Tables 2-5) and the controller's structural limits.

Loop order and array layout are defined here once (:data:`LOOPS`, :class:`L`).
Units of each loop's gains (output per unit error): rate loops N m per rad/s; attitude loops rad/s per rad;
velocity loops rad per m/s; position x/y m/s per m; position z N per m.

Table 4 labels "(V_x, V_xd) -> phi_d" and "(V_y, V_yd) -> theta_d". Eq. (12) says x'' = -g theta and
y'' = g phi + F_y/m, so x velocity can only be steered by pitch and y velocity by roll. Decision: the gains
stay with their velocity axis (the x column drives theta_d, with the sign -1 that eq. 12 requires; the y
column drives phi_d); only the angle each one drives follows the physics.
"""
from __future__ import annotations

from enum import IntEnum

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from tricopter_gcs.errors import InputError
from tricopter_gcs.model.schema import Section

__all__ = ["LOOPS", "L", "PID", "CascadeGains", "Lim", "N_LIMITS"]

LOOPS = (
    ("rate", "roll"),
    ("rate", "pitch"),
    ("rate", "yaw"),
    ("attitude", "roll"),
    ("attitude", "pitch"),
    ("attitude", "yaw"),
    ("velocity", "x"),
    ("velocity", "y"),
    ("position", "x"),
    ("position", "y"),
    ("position", "z"),
)


class L(IntEnum):
    RATE_ROLL = 0
    RATE_PITCH = 1
    RATE_YAW = 2
    ATT_ROLL = 3
    ATT_PITCH = 4
    ATT_YAW = 5
    VEL_X = 6
    VEL_Y = 7
    POS_X = 8
    POS_Y = 9
    POS_Z = 10


class Lim(IntEnum):
    """Layout of :meth:`CascadeGains.limits_array`."""

    MAX_RATE = 0  # rad/s, attitude-loop output (body rate set-point) limit
    MAX_YAW_RATE = 1
    MAX_TILT = 2  # rad, velocity-loop output (roll/pitch set-point) limit
    MAX_SPEED_XY = 3  # m/s, position-loop output limit
    MAX_SPEED_Z = 4  # m/s (used by structures with a velocity loop on z)
    WEIGHT_FF = 5  # 1.0: u_z includes the hover feed-forward -m g
    D_CUTOFF_HZ = 6  # derivative low-pass cut-off (0 = none)


N_LIMITS = 7


@dataclass(frozen=True)
class PID:
    kp: float
    ki: float
    kd: float


@dataclass(frozen=True)
class CascadeGains:
    name: str
    loops: dict[str, PID]
    max_rate_rad_s: float
    max_yaw_rate_rad_s: float
    max_tilt_rad: float
    max_speed_xy_m_s: float
    max_speed_z_m_s: float
    weight_feedforward: bool
    derivative_cutoff_hz: float
    description: str = ""
    source: str = field(default="", compare=False)

    def pid(self, group: str, axis: str) -> PID:
        return self.loops[f"{group}.{axis}"]

    def gains_array(self) -> np.ndarray:
        """(11, 3) array [kp, ki, kd] in :data:`LOOPS` order (compiled kernels)."""
        a = np.zeros((len(LOOPS), 3))
        for i, (g, ax) in enumerate(LOOPS):
            k = self.loops[f"{g}.{ax}"]
            a[i] = (k.kp, k.ki, k.kd)
        return a

    def limits_array(self) -> np.ndarray:
        a = np.zeros(N_LIMITS)
        a[Lim.MAX_RATE] = self.max_rate_rad_s
        a[Lim.MAX_YAW_RATE] = self.max_yaw_rate_rad_s
        a[Lim.MAX_TILT] = self.max_tilt_rad
        a[Lim.MAX_SPEED_XY] = self.max_speed_xy_m_s
        a[Lim.MAX_SPEED_Z] = self.max_speed_z_m_s
        a[Lim.WEIGHT_FF] = 1.0 if self.weight_feedforward else 0.0
        a[Lim.D_CUTOFF_HZ] = self.derivative_cutoff_hz
        return a

    def with_loop(self, group: str, axis: str, pid: PID, name: str | None = None) -> "CascadeGains":
        loops = dict(self.loops)
        loops[f"{group}.{axis}"] = pid
        return _replace(self, loops=loops, name=name or self.name)

    def to_toml(self, header: str = "") -> str:
        """TOML text that :meth:`from_mapping` reads back to an equal gain set."""
        out = [header.rstrip("\n")] if header else []
        out += ["[gain_set]", f"name = {_q(self.name)}", f"description = {_q(self.description)}", ""]
        groups: dict[str, list[str]] = {}
        for g, ax in LOOPS:
            k = self.loops[f"{g}.{ax}"]
            groups.setdefault(g, []).append(f"{ax} = {{ kp = {k.kp!r}, ki = {k.ki!r}, kd = {k.kd!r} }}")
        for g, lines in groups.items():
            out += [f"[{g}]", *lines, ""]
        out += [
            "[limits]",
            f"max_rate_deg_s = {math.degrees(self.max_rate_rad_s)!r}",
            f"max_yaw_rate_deg_s = {math.degrees(self.max_yaw_rate_rad_s)!r}",
            f"max_tilt_deg = {math.degrees(self.max_tilt_rad)!r}",
            f"max_speed_xy_m_s = {self.max_speed_xy_m_s!r}",
            f"max_speed_z_m_s = {self.max_speed_z_m_s!r}",
            f"weight_feedforward = {'true' if self.weight_feedforward else 'false'}",
            f"derivative_cutoff_hz = {self.derivative_cutoff_hz!r}",
            "",
        ]
        return "\n".join(out)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<gains>") -> "CascadeGains":
        root = Section(data, source)
        meta = root.section("gain_set")
        name = meta.text("name")
        desc = meta.text("description", default="")
        meta.done()
        loops: dict[str, PID] = {}
        axes_by_group: dict[str, list[str]] = {}
        for g, ax in LOOPS:
            axes_by_group.setdefault(g, []).append(ax)
        for g, axes in axes_by_group.items():
            sec = root.section(g)
            for ax in axes:
                if not sec.has(ax):
                    raise InputError(f"{source}: gain set has no {g} loop for axis '{ax}' (missing key '{g}.{ax}')")
                t = sec.section(ax)
                loops[f"{g}.{ax}"] = PID(
                    t.number("kp", nonnegative=True), t.number("ki", nonnegative=True), t.number("kd", nonnegative=True)
                )
                t.done()
            sec.done()
        lim = root.section("limits")
        gains = cls(
            name=name,
            loops=loops,
            max_rate_rad_s=math.radians(lim.number("max_rate_deg_s", positive=True)),
            max_yaw_rate_rad_s=math.radians(lim.number("max_yaw_rate_deg_s", positive=True)),
            max_tilt_rad=math.radians(lim.number("max_tilt_deg", positive=True, hi=80.0)),
            max_speed_xy_m_s=lim.number("max_speed_xy_m_s", positive=True),
            max_speed_z_m_s=lim.number("max_speed_z_m_s", positive=True),
            weight_feedforward=lim.boolean("weight_feedforward"),
            derivative_cutoff_hz=lim.number("derivative_cutoff_hz", nonnegative=True),
            description=desc,
            source=source,
        )
        lim.done()
        root.done()
        return gains


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _replace(g: CascadeGains, **kw: Any) -> CascadeGains:
    from dataclasses import replace

    return replace(g, **kw)
