"""Write ULog flights with set-points and responses, with the project's own encoder
(sitl_bridge.vehicle.ulog_writer.ULogEncoder): a helper for the step and rate-response tests (not a test
module).

:func:`write_position_flight`: armed and airborne throughout (offboard), vehicle_local_position_setpoint
(x, y, z, yaw) from a function of time and the measured position and yaw following it through a first-order
lag. :func:`write_rate_flight`: vehicle_rates_setpoint and vehicle_angular_velocity at one rate, the measured
rate the exact discrete first-order lag of the held set-point (plus seeded noise)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np

from sitl_bridge.vehicle.ulog_writer import PX4_FORMATS, ULogEncoder
from tricopter_gcs.model.frames import euler_to_quat

START_US = 1_000_000
OFFBOARD = 14

#: PX4 v1.16's vehicle_attitude_setpoint has no roll_body/pitch_body/yaw_body (q_d only)
V116_ATT_SP = "uint64_t timestamp;float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;bool reset_integral;"


def _status(enc: ULogEncoder, us: int) -> bytes:
    return enc.data("vehicle_status", us, 0, 0, 2, 0, 0, OFFBOARD, OFFBOARD, 1, False, 2, 1, 1, False, False, True)


def lag(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """The exact response of 1/(tau s + 1) to ``u`` held over each interval ``dt`` (y[0] = u[0])."""
    a = math.exp(-dt / tau)
    y = np.empty(len(u))
    y[0] = u[0]
    for i in range(1, len(u)):
        y[i] = a * y[i - 1] + (1.0 - a) * u[i - 1]
    return y


def write_position_flight(path: Path, duration_s: float, setpoint: Callable[[float], tuple[float, float, float, float]],
                          tau_s: float = 0.5, rate_hz: float = 50.0) -> Path:
    """``setpoint(t)`` -> (x, y, z, yaw) [m, rad]; the measured x, y, z and yaw lag it by ``tau_s``."""
    enc = ULogEncoder(dict(PX4_FORMATS, vehicle_attitude_setpoint=V116_ATT_SP))
    out = [enc.header(START_US, {"sys_name": "PX4", "ver_sw_release": 0x01100000 | 0xFF}, [])]
    for tp in ("vehicle_status", "vehicle_attitude", "vehicle_local_position", "vehicle_local_position_setpoint",
               "vehicle_attitude_setpoint", "vehicle_land_detected"):
        out.append(enc.subscribe(tp))
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz)) + 1
    sp = np.array([setpoint(k * dt) for k in range(n)], dtype=float)
    meas = np.column_stack([lag(sp[:, i], dt, tau_s) for i in range(4)])
    for k in range(n):
        us = START_US + int(round(k * dt * 1e6))
        out.append(_status(enc, us))
        x, y, z, yaw = (float(v) for v in meas[k])
        out.append(enc.data("vehicle_attitude", us, us, tuple(float(q) for q in euler_to_quat(0.0, 0.0, yaw)),
                            (0.0,) * 4, 0))
        out.append(enc.data("vehicle_local_position", us, us, True, True, True, True, x, y, z, 0.0, 0.0, 0.0,
                            0.0, 0.0, 0.0, yaw, -z, True, 0.1, 0.1, 0.1, 0.1, False, 5.0, 3.0, 0.1, 5.0))
        sx, sy, sz, syaw = (float(v) for v in sp[k])
        out.append(enc.data("vehicle_local_position_setpoint", us, sx, sy, sz, math.nan, math.nan, math.nan,
                            (math.nan,) * 3, (0.0, 0.0, -0.5), syaw, 0.0))
        qd = tuple(float(q) for q in euler_to_quat(0.0, 0.0, syaw))
        out.append(enc.data("vehicle_attitude_setpoint", us, 0.0, qd, (0.0, 0.0, -0.5), False))
        out.append(enc.data("vehicle_land_detected", us, False, False, False, False, False, False))
    path.write_bytes(b"".join(out))
    return path


def random_rate_setpoint(n: int, rate_hz: float, seed: int, amplitude_rad_s: float = 3.0) -> np.ndarray:
    """Piecewise-constant set-point: holds of 0.05-0.4 s at random levels within +-amplitude (30 % of them 0),
    like stick inputs."""
    rng = np.random.default_rng(seed)
    u = np.zeros(n)
    k = 0
    while k < n:
        m = max(1, int(rng.uniform(0.05, 0.4) * rate_hz))
        u[k:k + m] = rng.uniform(-amplitude_rad_s, amplitude_rad_s) if rng.random() < 0.7 else 0.0
        k += m
    return u


def write_rate_flight(path: Path, duration_s: float, tau_s: tuple[float, float, float], rate_hz: float = 250.0,
                      seed: int = 7, noise_rad_s: float = 0.02, params: list[tuple[str, float, bool]] = ()) -> Path:
    """Each axis' rate set-point :func:`random_rate_setpoint` (its own seed), its measured rate
    :func:`lag` by that axis' ``tau_s`` plus Gaussian noise of ``noise_rad_s``; armed and airborne; ``params``
    [(name, value, is_int)] in the header."""
    enc = ULogEncoder()
    out = [enc.header(START_US, {"sys_name": "PX4", "ver_sw_release": 0x01100000 | 0xFF}, list(params))]
    for tp in ("vehicle_status", "vehicle_rates_setpoint", "vehicle_angular_velocity", "vehicle_land_detected"):
        out.append(enc.subscribe(tp))
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    sp = np.column_stack([random_rate_setpoint(n, rate_hz, seed + i) for i in range(3)])
    rng = np.random.default_rng(seed + 100)
    meas = np.column_stack([lag(sp[:, i], dt, tau_s[i]) for i in range(3)]) + rng.normal(0.0, noise_rad_s, (n, 3))
    for k in range(n):
        us = START_US + int(round(k * dt * 1e6))
        if k % 25 == 0:
            out.append(_status(enc, us))
            out.append(enc.data("vehicle_land_detected", us, False, False, False, False, False, False))
        out.append(enc.data("vehicle_rates_setpoint", us, *(float(v) for v in sp[k]), (0.0, 0.0, -0.5), False))
        out.append(enc.data("vehicle_angular_velocity", us, us, tuple(float(v) for v in meas[k]), (0.0,) * 3))
    path.write_bytes(b"".join(out))
    return path


def write_actuator_flight(path: Path, duration_s: float, modes: list[tuple[float, int]],
                          messages: list[tuple[float, int, str]], rate_hz: float = 50.0) -> Path:
    """Armed throughout; nav_state from ``modes`` [(from t, nav_state)]; three motors (actuator_motors, thrust
    0.5-0.7) and the tilt servo (actuator_servos, +-0.3) as sines; logged messages [(t, level, text)]."""
    enc = ULogEncoder()
    out = [enc.header(START_US, {"sys_name": "PX4", "ver_sw_release": 0x01100000 | 0xFF}, [])]
    for tp in ("vehicle_status", "actuator_motors", "actuator_servos", "vehicle_land_detected"):
        out.append(enc.subscribe(tp))
    pending = sorted(messages)
    dt = 1.0 / rate_hz
    for k in range(int(round(duration_s * rate_hz)) + 1):
        t = k * dt
        us = START_US + int(round(t * 1e6))
        while pending and pending[0][0] <= t:
            _, level, text = pending.pop(0)
            out.append(enc.logging(level, us, text))
        nav = [n for t0, n in modes if t0 <= t + 1e-9][-1]
        out.append(enc.data("vehicle_status", us, 0, 0, 2, 0, 0, nav, nav, 1, False, 2, 1, 1, False, False, True))
        m = [0.6 + 0.1 * math.sin(t + i) for i in range(3)] + [math.nan] * 9
        out.append(enc.data("actuator_motors", us, us, 0, m))
        out.append(enc.data("actuator_servos", us, us, [0.3 * math.sin(0.5 * t)] + [math.nan] * 7))
        out.append(enc.data("vehicle_land_detected", us, False, False, False, False, False, False))
    path.write_bytes(b"".join(out))
    return path
