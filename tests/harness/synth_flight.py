"""Write a small ULog flight with the project's own encoder (sitl_bridge.vehicle.ulog_writer.ULogEncoder):
vehicle_status, vehicle_attitude, vehicle_local_position and vehicle_land_detected at 50 Hz from functions
of time, plus parameters and in-log parameter changes. A helper for the report tests (not a test module).

Each signal is a function of t [s from the log start] (a constant is allowed): ``z`` (NED, m), ``vz``
(m/s down; default the derivative of z), ``roll``/``pitch`` (rad), ``armed``, ``failsafe``, ``landed``
(bool), ``nav`` (nav_state)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterable, Union

from sitl_bridge.vehicle.ulog_writer import ULogEncoder
from sitl_bridge.vehicle.estimator import quat_from_euler

START_US = 1_000_000
RATE_HZ = 50.0
Signal = Union[float, bool, int, Callable[[float], float]]


def _f(x: Signal) -> Callable[[float], float]:
    return x if callable(x) else (lambda t, v=x: v)


def write_flight(path: Path, duration_s: float, *, z: Signal = 0.0, vz: Signal | None = None, roll: Signal = 0.0,
                 pitch: Signal = 0.0, armed: Signal = True, failsafe: Signal = False, landed: Signal = False,
                 nav: Signal = 2, vehicle_type: int = 1, params: Iterable[tuple[str, float, bool]] = (),
                 changes: Iterable[tuple[float, str, float, bool]] = (), info: dict | None = None) -> Path:
    enc = ULogEncoder()
    inf = {"sys_name": "PX4", "ver_sw_release": 0x01100000 | 0xFF}
    inf.update(info or {})
    out = [enc.header(START_US, inf, list(params))]
    for tp in ("vehicle_status", "vehicle_attitude", "vehicle_local_position", "vehicle_land_detected"):
        out.append(enc.subscribe(tp))
    fz, froll, fpitch, farm, ffs, fland, fnav = map(_f, (z, roll, pitch, armed, failsafe, landed, nav))
    fvz = _f(vz) if vz is not None else (lambda t: (fz(t + 1e-4) - fz(t - 1e-4)) / 2e-4)
    pending = sorted(changes, key=lambda c: c[0])
    n = int(round(duration_s * RATE_HZ)) + 1
    for k in range(n):
        t = k / RATE_HZ
        us = START_US + int(round(t * 1e6))
        while pending and pending[0][0] <= t:
            _, name, val, is_int = pending.pop(0)
            out.append(enc.param_change(name, val, is_int))
        a = bool(farm(t))
        out.append(enc.data("vehicle_status", us, 0, 0, 2 if a else 1, 0, 0, int(fnav(t)), int(fnav(t)), vehicle_type,
                            bool(ffs(t)), 2, 1, 1, False, False, True))
        q = quat_from_euler(float(froll(t)), float(fpitch(t)), 0.0)
        out.append(enc.data("vehicle_attitude", us, us, tuple(float(x) for x in q), (0.0,) * 4, 0))
        zz, vv = float(fz(t)), float(fvz(t))
        out.append(enc.data("vehicle_local_position", us, us, True, True, True, True, 0.0, 0.0, zz, 0.0, 0.0, vv,
                            0.0, 0.0, 0.0, 0.0, -zz, True, 0.1, 0.1, 0.1, 0.1, False, 5.0, 3.0, 0.1, 5.0))
        ld = bool(fland(t))
        out.append(enc.data("vehicle_land_detected", us, False, ld, ld, ld, False, False))
    path.write_bytes(b"".join(out))
    return path


def hop(t_up: float = 1.0, t_down: float = 7.0, height_m: float = 1.0, speed_m_s: float = 0.7,
        t_end: float = 10.0) -> tuple[Callable[[float], float], Callable[[float], bool]]:
    """(z(t), landed(t)): on the ground until t_up, climb at 1 m/s to ``height_m``, hold, descend from t_down at
    ``speed_m_s`` to the ground, stay there until t_end."""
    t_top = t_up + height_m
    t_ground = t_down + height_m / speed_m_s

    def z(t: float) -> float:
        if t <= t_up:
            return 0.0
        if t <= t_top:
            return -(t - t_up)
        if t <= t_down:
            return -height_m
        if t <= t_ground:
            return -height_m + speed_m_s * (t - t_down)
        return 0.0

    def landed(t: float) -> bool:
        return t <= t_up or t >= t_ground + 0.1

    assert t_ground < t_end, (t_ground, t_end)
    return z, landed


def deg(x: float) -> float:
    return math.radians(x)
