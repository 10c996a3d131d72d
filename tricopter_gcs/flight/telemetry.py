"""The vehicle as the hover test sees it through its telemetry (pure: no I/O, no clock but the autopilot's).

:class:`TelemetryTracker` takes each MAVLink message as MAVSDK's MavlinkDirect decodes it (its name and its
fields), keeps the vehicle's state (a :class:`VehicleState` in the take-off frame, arming, mode, landed state,
the status the gates judge) and returns an :class:`Update`: the events the message caused (the state found at
connection, arming, disarming, mode and landed-state changes, STATUSTEXT) and the telemetry row the results
keep. A message that changes nothing returns no event.

Autopilot time is the newest ``time_boot_ms`` of ATTITUDE, LOCAL_POSITION_NED and DISTANCE_SENSOR (the
messages that carry it); a message before the first of them is dropped, having no time to be filed under.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from tricopter_gcs.flight.envelope import VehicleState
from tricopter_gcs.flight.link_budget import Arrivals
from tricopter_gcs.px4.modes import (EST_POS_HORIZ_REL, MAV_AUTOPILOT_INVALID, MAV_MODE_FLAG_SAFETY_ARMED,
                                     MAV_SENSOR_ROTATION_PITCH_270, decode_custom_mode)

__all__ = ["TELEMETRY_MESSAGES", "Event", "Update", "TelemetryTracker", "wrap_angle", "takeoff_origin"]

#: the messages the tracker reads (the hover test subscribes to these)
TELEMETRY_MESSAGES = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED",
                      "OPTICAL_FLOW_RAD", "DISTANCE_SENSOR", "BATTERY_STATUS", "ESTIMATOR_STATUS", "STATUSTEXT",
                      "SERVO_OUTPUT_RAW")
#: the messages whose time_boot_ms is the autopilot's clock
_CLOCK_MESSAGES = ("ATTITUDE", "LOCAL_POSITION_NED", "DISTANCE_SENSOR")
#: DISTANCE_SENSOR.signal_quality of a reading the sensor itself calls invalid (0 is "unknown")
_SIGNAL_INVALID = 1
#: the origin is the mean of this many of the newest positions, looked for among this many newest rows
_ORIGIN_POSITIONS, _ORIGIN_ROWS = 10, 400


def wrap_angle(a: float) -> float:
    """``a`` in [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


#: MAVLink STATUSTEXT.text holds 50 characters; PX4 sends a longer text in chunks of this length
STATUSTEXT_CHUNK = 50


@dataclass(frozen=True)
class Event:
    """Something that happened, at autopilot time ``t_s`` (None before the first timestamped message)."""

    kind: str
    t_s: float | None
    data: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class Update:
    """What one message changed: its events, and its telemetry row (None: nothing to record)."""

    events: list[Event] = field(default_factory=list)
    row: dict[str, Any] | None = None


def takeoff_origin(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float, float]:
    """(north, east, down) where the vehicle stands: the mean of its newest LOCAL_POSITION_NED rows (0, 0, 0
    without one)."""
    last = [row for row in rows[-_ORIGIN_ROWS:] if row["message"] == "LOCAL_POSITION_NED"][-_ORIGIN_POSITIONS:]
    if not last:
        return 0.0, 0.0, 0.0
    n, e, d = (float(np.mean([row[k] for row in last])) for k in ("n_m", "e_m", "d_m"))
    return n, e, d


class TelemetryTracker:
    """``update(name, fields)`` per message, in arrival order; the state is read from the attributes."""

    def __init__(self) -> None:
        self.s = VehicleState()
        self.clock_ms: int | None = None
        self.armed = False
        self.mode: tuple[int, int] = (0, 0)              # (main, sub) custom mode
        self.landed_state = 0
        self.heartbeat: dict[str, Any] | None = None     # the autopilot's newest HEARTBEAT fields
        self.sys_status: dict[str, Any] | None = None
        self.est_flags: int | None = None
        self.origin: tuple[float, float, float, float] | None = None   # take-off frame: n, e, d, yaw
        self.yaw = 0.0
        self.servo_raw: list[int] | None = None
        self.arrivals = Arrivals()
        #: the outputs of the motors (motor order) and of the tilt servo (every output with function Servo 1)
        self.motor_channels: list[int] = [1, 2, 3]
        self.servo_channels: list[int] = [4]
        self._decoders: dict[str, Callable[[Mapping[str, Any], float, list[Event]], dict[str, Any] | None]] = {
            "HEARTBEAT": self._heartbeat, "EXTENDED_SYS_STATE": self._extended_sys_state,
            "SYS_STATUS": self._sys_status, "BATTERY_STATUS": self._battery_status, "ATTITUDE": self._attitude,
            "LOCAL_POSITION_NED": self._local_position, "OPTICAL_FLOW_RAD": self._optical_flow,
            "DISTANCE_SENSOR": self._distance_sensor, "ESTIMATOR_STATUS": self._estimator_status,
            "SERVO_OUTPUT_RAW": self._servo_output_raw, "STATUSTEXT": self._statustext,
        }

    @property
    def now(self) -> float | None:
        """Autopilot time of the newest timestamped message, seconds."""
        return None if self.clock_ms is None else self.clock_ms * 1e-3

    def set_origin(self, n: float, e: float, d: float, yaw: float) -> None:
        """The take-off frame: positions count from (n, e, d), yaw offsets from ``yaw``; the vehicle is at 0."""
        self.origin = (n, e, d, yaw)
        self.s.x_m = self.s.y_m = self.s.height_m = 0.0

    def update(self, name: str, f: Mapping[str, Any]) -> Update:
        """Take one message (``f``: its fields by MAVLink name)."""
        tb = f.get("time_boot_ms")
        if isinstance(tb, int) and name in _CLOCK_MESSAGES and (self.clock_ms is None or tb >= self.clock_ms):
            self.clock_ms = tb
        if self.clock_ms is None:
            return Update()
        t = self.clock_ms * 1e-3
        self.arrivals.add(name, t)
        self.s.t_s = t
        decode = self._decoders.get(name)
        events: list[Event] = []
        row = decode(f, t, events) if decode is not None else None
        if row is not None:
            row["t_s"] = t
            row["message"] = name
        return Update(events, row)

    # ------------------------------------------------------------------ one decoder per message
    def _heartbeat(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any] | None:
        if int(f.get("autopilot", 0)) == MAV_AUTOPILOT_INVALID:   # another component, not the autopilot
            return None
        first = self.heartbeat is None
        self.heartbeat = dict(f)
        armed = bool(int(f["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED)
        mode = decode_custom_mode(int(f["custom_mode"]))
        if first:  # the state found at connection, not a transition
            events.append(Event("vehicle_state", t, {"armed": armed, "main_mode": mode[0], "sub_mode": mode[1]}))
            self.armed, self.mode = armed, mode
        if armed != self.armed:
            events.append(Event("armed" if armed else "disarmed", t))
            if armed:
                self.s.t_armed_s = t
        if mode != self.mode:
            events.append(Event("mode", t, {"main_mode": mode[0], "sub_mode": mode[1]}))
        self.armed, self.mode = armed, mode
        return {"armed": int(armed), "main_mode": mode[0], "sub_mode": mode[1]}

    def _extended_sys_state(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        ls = int(f.get("landed_state", 0))
        if ls != self.landed_state:
            events.append(Event("landed_state", t, {"landed_state": ls}))
        self.landed_state = ls
        return {"landed_state": ls}

    def _battery(self, f: Mapping[str, Any]) -> int:
        b = int(f.get("battery_remaining", -1))
        if b >= 0:
            self.s.battery_pct = float(b)
        return b

    def _sys_status(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        self.sys_status = dict(f)
        return {"battery_pct": self._battery(f), "voltage_v": int(f.get("voltage_battery", 0)) * 1e-3,
                "health": int(f.get("onboard_control_sensors_health", 0))}

    def _battery_status(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        return {"battery_pct": self._battery(f)}

    def _attitude(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        s = self.s
        s.roll_rad, s.pitch_rad = float(f["roll"]), float(f["pitch"])
        s.yaw_rate_rad_s = float(f["yawspeed"])
        self.yaw = float(f["yaw"])
        return {"roll_rad": s.roll_rad, "pitch_rad": s.pitch_rad, "yaw_rad": self.yaw,
                "yaw_rate_rad_s": s.yaw_rate_rad_s}

    def _local_position(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        s, o = self.s, self.origin
        n, e, d = float(f["x"]), float(f["y"]), float(f["z"])
        s.vn_m_s, s.ve_m_s = float(f["vx"]), float(f["vy"])
        s.t_position_s = t
        row: dict[str, Any] = {"n_m": n, "e_m": e, "d_m": d, "vn_m_s": s.vn_m_s, "ve_m_s": s.ve_m_s,
                               "vd_m_s": float(f["vz"])}
        if o is not None:
            s.x_m, s.y_m, s.height_m = n - o[0], e - o[1], -(d - o[2])
            row.update({"x_m": s.x_m, "y_m": s.y_m, "height_m": s.height_m, "yaw_rel_rad": wrap_angle(self.yaw - o[3])})
        if self.servo_raw is not None:
            row["servo"] = self._servo_norm()
            row["motor_max"] = self._motor_max()
        return row

    def _optical_flow(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        self.s.flow_quality = int(f.get("quality", 0))
        self.s.t_flow_s = t
        return {"flow_quality": self.s.flow_quality}

    def _distance_sensor(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any] | None:
        if int(f.get("orientation", MAV_SENSOR_ROTATION_PITCH_270)) != MAV_SENSOR_ROTATION_PITCH_270:
            return None   # not the downward range finder
        dist = int(f["current_distance"])
        valid = (int(f["min_distance"]) <= dist <= int(f["max_distance"])
                 and int(f.get("signal_quality", 0)) != _SIGNAL_INVALID)
        self.s.range_valid = valid
        if valid:
            self.s.t_range_s = t
        return {"range_m": dist * 0.01, "range_valid": int(valid)}

    def _estimator_status(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any]:
        self.est_flags = int(f.get("flags", 0))
        self.s.position_valid = bool(self.est_flags & EST_POS_HORIZ_REL)
        return {"estimator_flags": self.est_flags}

    def _servo_output_raw(self, f: Mapping[str, Any], t: float, events: list[Event]) -> dict[str, Any] | None:
        if int(f.get("port", 0)) != 0:   # outputs 1-16 only
            return None
        raw = [int(f.get(f"servo{k}_raw", 0)) for k in range(1, 17)]
        self.servo_raw = raw
        return {f"servo{k}_raw": raw[k - 1] for k in range(1, 17) if raw[k - 1]}

    def _statustext(self, f: Mapping[str, Any], t: float, events: list[Event]) -> None:
        text = str(f.get("text", "")).rstrip("\x00")
        events.append(Event("statustext", t, {"severity": int(f.get("severity", 6)), "text": text}))
        return None

    # ------------------------------------------------------------------ actuators, normalised
    def _servo_norm(self) -> float:
        """The tilt servo in [-1, 1]: the first Servo-1 output that carries a value (a configuration may
        assign the function twice)."""
        for ch in self.servo_channels:
            raw = self.servo_raw[ch - 1] if self.servo_raw else 0
            if raw:
                return (raw - 1500) / 500.0
        return float("nan")

    def _motor_max(self) -> float:
        """The highest motor output in [0, 1] (NaN while a motor output reads 0)."""
        if not self.servo_raw:
            return float("nan")
        vals = [self.servo_raw[c - 1] for c in self.motor_channels]
        if not all(vals):
            return float("nan")
        return (max(vals) - 1000) / 1000.0


#: MAV_SEVERITY_WARNING: PX4's STATUSTEXTs at this severity or worse say why it refused or left something
WARNING_SEVERITY = 4


def px4_says(events: Iterable[Mapping[str, Any]], since_s: float, max_severity: int = WARNING_SEVERITY) -> list[str]:
    """PX4's own words since ``since_s`` (autopilot time): the STATUSTEXTs of the events at ``max_severity`` or
    worse, in order, each once. PX4 splits a long text into 50-character chunks (``Arming denied: Resolve system
    health failures firs`` + ``t``): a chunk that follows a full one is joined to it."""
    texts: list[str] = []
    full = False
    for e in events:
        if e.get("kind") != "statustext" or e.get("t_s") is None or e["t_s"] < since_s:
            continue
        if int(e.get("severity", 6)) > max_severity:
            full = False
            continue
        text = str(e.get("text", "")).strip()
        if full and texts:
            texts[-1] += text
        elif text:
            texts.append(text)
        full = len(str(e.get("text", ""))) >= STATUSTEXT_CHUNK
    return list(dict.fromkeys(texts))
