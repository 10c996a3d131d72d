"""Physical and protocol constants: the only place they live.

SI units everywhere inside the package; names carry units where a value is not plain SI.
"""
from __future__ import annotations

import math

__all__ = ["G0_M_S2", "DEG_PER_RAD", "RAD_PER_DEG", "RPM_PER_RAD_S", "deg2rad", "rad2deg"]

#: Standard gravity (ISO 80000-3). The paper's vehicle file states its own g (9.8 m/s^2, implied by the
#: paper's hover thrust 7.2422 N = 0.739 kg * 9.8 m/s^2); every model function takes g from the vehicle.
G0_M_S2 = 9.80665

DEG_PER_RAD = 180.0 / math.pi
RAD_PER_DEG = math.pi / 180.0
#: rev/min per rad/s
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def deg2rad(x_deg: float) -> float:
    return x_deg * RAD_PER_DEG


def rad2deg(x_rad: float) -> float:
    return x_rad * DEG_PER_RAD
