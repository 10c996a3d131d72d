"""The reference vehicle's flight logs: one ULog file per armed flight, as PX4's logger writes them.

The file is ``<rootfs>/log/<date>/<time>.ulg`` (UTC; ``_1``, ``_2``... when taken), written as
``.ulg.tmp`` and renamed when the flight ends, so a log download never sees a partial file. It holds the
header (PX4 version, the gain set, every parameter), then per lockstep step (250 Hz) sensor_combined and
every 5th step (50 Hz, PX4's default 20 ms interval) the estimate, set-points, actuator outputs and the
cascade's internals; vehicle_status / vehicle_land_detected at 10 Hz and at once on every change of arming,
mode, failsafe or land state (PX4 publishes vehicle_status on every change, so a log never misses a disarm
or a mode switch between two periodic samples); battery_status at 5 Hz; the flow and range readings as they arrive, parameter
changes and the STATUSTEXT lines. Enum values are PX4 v1.16's (:mod:`tricopter_gcs.px4.modes`).
"""
from __future__ import annotations

import datetime as _dt
import logging
import os
from pathlib import Path
from typing import Any, Sequence

from sitl_bridge.hil_codec import MAV_SENSOR_ROTATION_PITCH_270
from sitl_bridge.vehicle.commander import Commander, LandedState
from sitl_bridge.vehicle.telemetry import PX4_SW_VERSION
from sitl_bridge.vehicle.ulog_writer import ULogEncoder
from tricopter_gcs.model.frames import euler_to_quat
from tricopter_gcs.px4.modes import (
    ARMING_STATE_ARMED, ARMING_STATE_DISARMED, MAV_TYPE_TRICOPTER, NAV_STATES, MainMode, SubMode, nav_state_of,
)
from tricopter_gcs.px4.params import PX4Param, ParamType

__all__ = ["FlightLog", "FlightRecorder", "nav_state"]

log = logging.getLogger(__name__)

# PX4 vehicle_status.msg v1.16: VEHICLE_TYPE_ROTARY_WING = 1 (FIXED_WING = 2)
VEHICLE_TYPE_ROTARY_WING = 1
NAV_STATE_DESCEND = next(k for k, v in NAV_STATES.items() if v == "DESCEND")
#: lockstep steps between two samples of the 50 Hz topics, of vehicle_status (10 Hz) and of battery_status
#: (5 Hz: PX4 v1.16.0 SITL's log has it every 0.2 s, measured)
_FAST_EVERY, _STATUS_EVERY, _BATTERY_EVERY = 5, 25, 50


def nav_state(c: Commander) -> int:
    """vehicle_status.nav_state of the commander's mode: DESCEND for a landing without a horizontal position
    (PX4 v1.16 commander/failsafe/framework.cpp falls back from Land to Descend when AUTO_LAND cannot run; its
    heartbeat shows Descend as AUTO/LAND, commander/px4_custom_mode.h)."""
    if c.descending and c.main_mode == MainMode.AUTO and c.sub_mode == SubMode.LAND:
        return NAV_STATE_DESCEND
    return nav_state_of(c.main_mode, c.sub_mode if c.main_mode == MainMode.AUTO else SubMode.NONE)


def _status_key(c: Commander) -> tuple:
    """What a change of logs vehicle_status at once: armed, nav_state, failsafe, land state."""
    return (c.armed, nav_state(c), bool(c.failsafe_reason), c.landed_state)


class FlightLog:
    """One ULog file being written (``.ulg.tmp``, renamed to ``.ulg`` when the flight ends)."""

    def __init__(self, path: Path, enc: ULogEncoder) -> None:
        self.path = path
        self.tmp = path.with_suffix(".ulg.tmp")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.tmp, "wb", buffering=1 << 16)
        self.enc = enc
        #: the (armed, nav_state, failsafe, land state) last written to vehicle_status
        self.status_key: tuple | None = None

    def write(self, b: bytes) -> None:
        self.fh.write(b)

    def close(self) -> Path:
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()
        os.replace(self.tmp, self.path)
        return self.path


def _new_log_path(log_root: Path) -> Path:
    now = _dt.datetime.now(_dt.timezone.utc)
    d = log_root / now.strftime("%Y-%m-%d")
    base = now.strftime("%H_%M_%S")
    path = d / f"{base}.ulg"
    k = 1
    while path.exists() or path.with_suffix(".ulg.tmp").exists():
        path = d / f"{base}_{k}.ulg"
        k += 1
    return path


class FlightRecorder:
    """The vehicle's logger: :meth:`start` on arming, the ``log_*`` records while :attr:`flight` is open,
    :meth:`end` on disarming; :attr:`completed` lists the closed logs."""

    def __init__(self, rootfs: Path, instance: int, system_id: int, component_id: int) -> None:
        self.rootfs = rootfs
        self.log_root = rootfs / "log"
        self.instance = instance
        self.system_id, self.component_id = system_id, component_id
        self.flight: FlightLog | None = None
        self.completed: list[Path] = []
        self._step = 0

    def start(self, t_us: int, gain_set: str, params: Sequence[PX4Param]) -> None:
        path = _new_log_path(self.log_root)
        enc = ULogEncoder()
        fl = FlightLog(path, enc)
        info = {
            "sys_name": "PX4", "ver_hw": "SITL_TRICOPTER_REFERENCE", "ver_sw": "tricopter-gcs reference vehicle",
            "ver_sw_release": PX4_SW_VERSION, "sys_os_name": "Linux", "sys_mcu": "sitl_bridge.vehicle",
            "sys_uuid": f"tricopter-sitl-{self.instance}", "time_ref_utc": 0, "gain_set": gain_set,
        }
        fl.write(enc.header(t_us, info, [(p.name, p.value, p.type == ParamType.INT32) for p in params]))
        for topic in enc.formats:
            fl.write(enc.subscribe(topic))
        self.flight = fl
        self._step = 0
        fl.write(enc.logging(6, t_us, f"[logger] {path.relative_to(self.rootfs)}"))

    def end(self, t_us: int, c: Commander) -> None:
        """Close the open log (if any) after a last vehicle_status sample: the state it ends in."""
        if self.flight is None:
            return
        self.log_status(t_us, c)
        fl, self.flight = self.flight, None
        path = fl.close()
        self.completed.append(path)
        log.info("flight log %s (%d bytes)", path, path.stat().st_size)

    def log_step(self, t_us: int, m: Any, e: Any, sp: Any, out: Any, motor_cmd: Sequence[float], servo_cmd: float,
                 cascade_state: float, c: Commander) -> None:
        """One lockstep step: ``m`` the HIL_SENSOR, ``e`` the estimate, ``sp`` the commander's set-point,
        ``out`` the controller's output, the motor and servo commands sent."""
        fl = self.flight
        enc = fl.enc
        t = t_us
        k = self._step
        self._step += 1
        w = fl.write
        raw = out.raw
        w(enc.data("sensor_combined", t, (m.xgyro, m.ygyro, m.zgyro), 4000, 0, (m.xacc, m.yacc, m.zacc), 4000,
                   0, 0, 0, 0))
        if k % _FAST_EVERY == 0:
            w(enc.data("vehicle_angular_velocity", t, t, e.rates_frd_rad_s, e.rates_derivative_rad_s2))
            w(enc.data("vehicle_rates_setpoint", t, raw[12], raw[13], raw[14], out.thrust_norm_frd, False))
            w(enc.data("vehicle_torque_setpoint", t, t, out.torque_norm_frd))
            w(enc.data("vehicle_thrust_setpoint", t, t, out.thrust_norm_frd))
            motors = [float(v) for v in motor_cmd] + [float("nan")] * 9
            if not c.armed:
                motors[:3] = [float("nan")] * 3
            w(enc.data("actuator_motors", t, t, 0, motors))
            w(enc.data("actuator_servos", t, t, [float(servo_cmd)] + [float("nan")] * 7))
            w(enc.data("tricopter_cascade", t, raw[0], raw[1], raw[2], raw[3], raw[4:7], raw[7], bool(raw[8] > 0.5),
                       raw[9], raw[10], raw[11], raw[12], raw[13], raw[14], raw[15], raw[16], cascade_state,
                       bool(sp.freeze_integrators)))
            w(enc.data("vehicle_attitude", t, t, e.q, (0.0, 0.0, 0.0, 0.0), 0))
            qd = euler_to_quat(raw[9], raw[10], raw[11])
            w(enc.data("vehicle_attitude_setpoint", t, raw[9], raw[10], raw[11], 0.0, qd, out.thrust_norm_frd, False))
            p, v, a = e.pos_ned_m, e.vel_ned_m_s, e.acc_ned_m_s2
            w(enc.data("vehicle_local_position", t, t, e.xy_valid, e.z_valid, e.xy_valid, e.z_valid, p[0], p[1],
                       p[2], v[0], v[1], v[2], a[0], a[1], a[2], e.euler_rad[2], -p[2], e.range_healthy, 0.1, 0.05,
                       0.1, 0.05, not e.flow_healthy, 0.15 if e.flow_healthy else float("nan"), 1.0, 0.08, 5.0))
            w(enc.data("vehicle_local_position_setpoint", t, sp.pos_ned_m[0], sp.pos_ned_m[1], sp.pos_ned_m[2],
                       raw[15], raw[16], float("nan"), (float("nan"),) * 3, out.thrust_norm_frd, sp.yaw_rad, 0.0))
        if k % _STATUS_EVERY == 0 or _status_key(c) != fl.status_key:
            self.log_status(t_us, c)

    def log_status(self, t_us: int, c: Commander) -> None:
        """vehicle_status and vehicle_land_detected now, with PX4 v1.16's enum values."""
        fl = self.flight
        enc = fl.enc
        t = t_us
        ls = c.landed_state
        nav = nav_state(c)
        fl.write(enc.data("vehicle_status", t, int(c._t_armed * 1e6) if c.armed else 0, 0,
                          ARMING_STATE_ARMED if c.armed else ARMING_STATE_DISARMED, 0, 0, nav, nav,
                          VEHICLE_TYPE_ROTARY_WING, bool(c.failsafe_reason), MAV_TYPE_TRICOPTER, self.system_id,
                          self.component_id, False, True, not c.preflight_failures()))
        fl.write(enc.data("vehicle_land_detected", t, False, ls == LandedState.ON_GROUND, ls == LandedState.ON_GROUND,
                          ls == LandedState.ON_GROUND, False, ls == LandedState.LANDING))
        fl.status_key = _status_key(c)

    def log_battery(self, t_us: int, voltage_v: float, remaining: float, cells: int, warning: int) -> None:
        """battery_status every _BATTERY_EVERY steps (call after :meth:`log_step`); current not measured (-1),
        as PX4 SITL's battery simulator logs it."""
        if (self._step - 1) % _BATTERY_EVERY == 0:
            self.flight.write(self.flight.enc.data("battery_status", t_us, voltage_v, -1.0, remaining, True, cells,
                                                   warning))

    def log_flow(self, t_us: int, m: Any) -> None:
        fl = self.flight
        t = t_us
        fl.write(fl.enc.data("vehicle_optical_flow", t, t, 0, (m.integrated_x, m.integrated_y),
                             (m.integrated_xgyro, m.integrated_ygyro, m.integrated_zgyro),
                             float(m.distance), int(m.integration_time_us), int(m.quality), 8.0, 0.08, 5.0))

    def log_range(self, t_us: int, m: Any) -> None:
        fl = self.flight
        t = t_us
        q = int(getattr(m, "signal_quality", 0))
        fl.write(fl.enc.data("distance_sensor", t, 0, m.min_distance * 0.01, m.max_distance * 0.01,
                             m.current_distance * 0.01, (m.covariance * 1e-4) if m.covariance != 255 else 0.0,
                             -1 if q == 0 else q, int(m.type), 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                             MAV_SENSOR_ROTATION_PITCH_270))

    def log_param_change(self, prm: PX4Param) -> None:
        fl = self.flight
        fl.write(fl.enc.param_change(prm.name, prm.value, prm.type == ParamType.INT32))

    def log_text(self, severity: int, t_us: int, text: str) -> None:
        fl = self.flight
        fl.write(fl.enc.logging(severity, t_us, text))
