"""The safety envelope of a hover test (pure): fed the vehicle's state in autopilot time, it returns the
first limit broken, with its value. The runner checks it on every message and aborts on the first one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from tricopter_gcs.flight.plan import Envelope

__all__ = ["VehicleState", "Breach", "check_envelope"]


@dataclass
class VehicleState:
    """What the runner knows, in the take-off frame (x north, y east, height up), SI units."""

    t_s: float = 0.0                      # autopilot time of the newest message
    t_armed_s: float | None = None
    x_m: float = 0.0
    y_m: float = 0.0
    height_m: float = 0.0
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    t_position_s: float | None = None     # newest LOCAL_POSITION_NED
    flow_quality: int | None = None
    t_flow_s: float | None = None         # newest optical-flow message
    range_valid: bool = False
    t_range_s: float | None = None        # newest valid range reading
    battery_pct: float | None = None
    position_valid: bool = True           # estimator (ESTIMATOR_STATUS where the vehicle sends it)


@dataclass(frozen=True)
class Breach:
    reason: str        # short key: box, max_height, min_height, tilt, speed, yaw_rate, flow_quality, flow_lost,
    #                    range_lost, position_invalid, battery, time_limit (telemetry and operator: the runner)
    value: float
    limit: float
    text: str


def check_envelope(s: VehicleState, env: Envelope, airborne: bool, flow_checked: bool) -> Breach | None:
    """The first broken limit, or None. ``airborne``: after take-off and before the land segment (the
    minimum height applies); ``flow_checked``: the flow sensor is expected to see the ground."""
    t = s.t_s
    if s.t_armed_s is not None and t - s.t_armed_s > env.max_time_s:
        return Breach("time_limit", t - s.t_armed_s, env.max_time_s,
                      f"plan time limit: {t - s.t_armed_s:.1f} s since arming > {env.max_time_s:g} s")
    d = max(abs(s.x_m), abs(s.y_m))
    if d > env.box_half_m:
        return Breach("box", d, env.box_half_m,
                      f"left the box: x {s.x_m:+.2f} m, y {s.y_m:+.2f} m (half side {env.box_half_m:g} m)")
    if s.height_m > env.max_height_m:
        return Breach("max_height", s.height_m, env.max_height_m,
                      f"height {s.height_m:.2f} m > {env.max_height_m:g} m")
    if airborne and s.height_m < env.min_height_m:
        return Breach("min_height", s.height_m, env.min_height_m,
                      f"height {s.height_m:.2f} m < {env.min_height_m:g} m")
    # the angle between body z and vertical; a product of two cosines stays in [-1, 1] (each factor does, and
    # rounding cannot carry a product of magnitude <= 1 past 1), so acos needs no clamp
    tilt = math.degrees(math.acos(math.cos(s.roll_rad) * math.cos(s.pitch_rad)))
    if tilt > env.max_tilt_deg:
        return Breach("tilt", tilt, env.max_tilt_deg, f"tilt {tilt:.1f} deg > {env.max_tilt_deg:g} deg")
    v = math.hypot(s.vn_m_s, s.ve_m_s)
    if v > env.max_speed_m_s:
        return Breach("speed", v, env.max_speed_m_s, f"horizontal speed {v:.2f} m/s > {env.max_speed_m_s:g} m/s")
    yr = math.degrees(abs(s.yaw_rate_rad_s))
    if yr > env.max_yaw_rate_deg_s:
        return Breach("yaw_rate", yr, env.max_yaw_rate_deg_s,
                      f"yaw rate {yr:.1f} deg/s > {env.max_yaw_rate_deg_s:g} deg/s")
    if airborne:
        if s.t_range_s is None or t - s.t_range_s > env.sensor_timeout_s:
            age = math.inf if s.t_range_s is None else t - s.t_range_s
            return Breach("range_lost", age, env.sensor_timeout_s,
                          f"range finder invalid or silent for {age:.2f} s (> {env.sensor_timeout_s:g} s)")
        if not s.position_valid:
            return Breach("position_invalid", 0.0, 1.0, "the estimator's local position is not valid")
    if flow_checked:
        if s.t_flow_s is None or t - s.t_flow_s > env.sensor_timeout_s:
            age = math.inf if s.t_flow_s is None else t - s.t_flow_s
            return Breach("flow_lost", age, env.sensor_timeout_s,
                          f"optical flow silent for {age:.2f} s (> {env.sensor_timeout_s:g} s)")
        if s.flow_quality is not None and s.flow_quality < env.min_flow_quality:
            return Breach("flow_quality", s.flow_quality, env.min_flow_quality,
                          f"optical-flow quality {s.flow_quality} < {env.min_flow_quality}")
    if s.t_position_s is not None and t - s.t_position_s > env.sensor_timeout_s and airborne:
        return Breach("position_invalid", t - s.t_position_s, env.sensor_timeout_s,
                      f"no local position for {t - s.t_position_s:.2f} s")
    if s.battery_pct is not None and s.battery_pct < env.min_battery_pct:
        return Breach("battery", s.battery_pct, env.min_battery_pct,
                      f"battery {s.battery_pct:.0f} % < {env.min_battery_pct:g} %")
    return None
