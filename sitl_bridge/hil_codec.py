"""Sensor/state dataclasses <-> MAVLink HIL message fields (pure; frames are built by ``MavCodec``).

The field dicts returned here are passed as ``MavCodec.encode(NAME, **fields)``. Units are the wire units
PX4's ``simulator_mavlink`` applies (checked against ``SimulatorMavlink.cpp``): HIL_SENSOR pressures in hPa
(PX4 multiplies by 100), magnetic field in gauss, temperature in degC; DISTANCE_SENSOR in cm (PX4 divides
by 100; covariance cm^2); HIL_GPS eph/epv in cm, velocities in cm/s, cog in cdeg; HIL_STATE_QUATERNION
lat/lon degE7, alt mm, velocities cm/s, accelerations mG.

HIL_SENSOR ``fields_updated``: PX4 tests whole groups, ``(fields & GROUP) == GROUP``: accel 0x7, gyro
0x38, mag 0x1C0, baro 0x1A00 (abs pressure 0x200 + pressure alt 0x800 + temperature 0x1000, all three;
the temperature is only taken with the baro group).

HIL_ACTUATOR_CONTROLS ``flags``: in SITL bit 0 is HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP; in HITL
(SYS_HITL=1, ``mavlink/streams/HIL_ACTUATOR_CONTROLS.hpp``) the field is a bitmask of the channels that
carry a motor function. ``mode`` bit 128 is MAV_MODE_FLAG_SAFETY_ARMED.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from sitl_bridge.sensors import FlowSample, GpsSample, RangeSample, SensorFrame, ned_to_geodetic
from tricopter_gcs.constants import G0_M_S2
from tricopter_gcs.px4.modes import MAV_MODE_FLAG_HIL_ENABLED as MODE_FLAG_HIL_ENABLED
from tricopter_gcs.px4.modes import MAV_MODE_FLAG_SAFETY_ARMED as MODE_FLAG_ARMED

__all__ = [
    "ACCEL_BITS",
    "GYRO_BITS",
    "MAG_BITS",
    "BARO_BITS",
    "MODE_FLAG_ARMED",
    "MODE_FLAG_HIL_ENABLED",
    "FLAG_LOCKSTEP",
    "MAV_SENSOR_ROTATION_PITCH_270",
    "MAV_DISTANCE_SENSOR_LASER",
    "ActuatorCommand",
    "hil_sensor_fields",
    "hil_optical_flow_fields",
    "distance_sensor_fields",
    "hil_gps_fields",
    "hil_state_quaternion_fields",
    "actuator_command",
    "heartbeat_fields",
]

ACCEL_BITS = 0x7
GYRO_BITS = 0x38
MAG_BITS = 0x1C0
BARO_BITS = 0x1A00  # ABS_PRESSURE 0x200 | PRESSURE_ALT 0x800 | TEMPERATURE 0x1000
FLAG_LOCKSTEP = 1
MAV_SENSOR_ROTATION_PITCH_270 = 25  # downward facing
MAV_DISTANCE_SENSOR_LASER = 0
G0_MG = 1000.0 / G0_M_S2  # mG per m/s^2

_I16 = 32767


def _i16(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return int(max(-_I16, min(_I16, round(v))))


def _u16(v: float) -> int:
    if not math.isfinite(v):
        return 65535
    return int(max(0, min(65535, round(v))))


def hil_sensor_fields(frame: SensorFrame, sensor_id: int = 0) -> dict[str, Any]:
    """HIL_SENSOR for one IMU time: accel and gyro always, mag and baro only when due (bits set)."""
    a = frame.imu.accel_frd_m_s2
    g = frame.imu.gyro_frd_rad_s
    bits = ACCEL_BITS | GYRO_BITS
    mag = frame.mag if frame.mag is not None else frame.last_mag
    baro = frame.baro if frame.baro is not None else frame.last_baro
    if frame.mag is not None:
        bits |= MAG_BITS
    if frame.baro is not None:
        bits |= BARO_BITS
    m = mag.field_frd_gauss
    return dict(
        time_usec=int(frame.time_us),
        xacc=a[0], yacc=a[1], zacc=a[2],
        xgyro=g[0], ygyro=g[1], zgyro=g[2],
        xmag=m[0], ymag=m[1], zmag=m[2],
        abs_pressure=baro.pressure_hpa,
        diff_pressure=0.0,
        pressure_alt=baro.pressure_alt_m,
        temperature=baro.temperature_c,
        fields_updated=bits,
        id=sensor_id,
    )


def hil_optical_flow_fields(time_us: int, flow: FlowSample, sensor_id: int = 0,
                            temperature_c: float = 20.0) -> dict[str, Any]:
    gx, gy, gz = flow.integrated_gyro_rad
    return dict(
        time_usec=int(time_us),
        sensor_id=sensor_id,
        integration_time_us=int(flow.integration_time_us),
        integrated_x=flow.integrated_x_rad,
        integrated_y=flow.integrated_y_rad,
        integrated_xgyro=gx,
        integrated_ygyro=gy,
        integrated_zgyro=gz,
        temperature=_i16(temperature_c * 100.0),  # cdegC
        quality=int(max(0, min(255, flow.quality))),
        time_delta_distance_us=0,
        distance=float(flow.distance_m),
    )


def distance_sensor_fields(time_us: int, rng: RangeSample, sensor_id: int = 0) -> dict[str, Any]:
    """DISTANCE_SENSOR, downward (orientation 25), laser, in cm. An out-of-range reading keeps its value
    but signal_quality 1 (PX4: 0 = invalid); a valid one has signal_quality 100."""
    cov_cm2 = (rng.noise_m * 100.0) ** 2
    return dict(
        time_boot_ms=int(time_us // 1000) & 0xFFFFFFFF,
        min_distance=_u16(rng.min_m * 100.0),
        max_distance=_u16(rng.max_m * 100.0),
        current_distance=_u16(max(0.0, rng.distance_m) * 100.0),
        type=MAV_DISTANCE_SENSOR_LASER,
        id=sensor_id,
        orientation=MAV_SENSOR_ROTATION_PITCH_270,
        covariance=int(max(0, min(254, round(cov_cm2)))),
        horizontal_fov=0.0,
        vertical_fov=0.0,
        quaternion=[0.0, 0.0, 0.0, 0.0],
        signal_quality=100 if rng.valid else 1,
    )


def hil_gps_fields(time_utc_us: int, gps: GpsSample, gps_id: int = 0) -> dict[str, Any]:
    vn, ve, vd = gps.vel_ned_m_s
    ground_speed = math.hypot(vn, ve)
    cog = 65535 if ground_speed < 0.1 else _u16((math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0)
    return dict(
        time_usec=int(time_utc_us),
        fix_type=int(gps.fix_type),
        lat=int(round(gps.lat_deg * 1e7)),
        lon=int(round(gps.lon_deg * 1e7)),
        alt=int(round(gps.alt_msl_m * 1000.0)),
        eph=_u16(gps.eph_m * 100.0),
        epv=_u16(gps.epv_m * 100.0),
        vel=_u16(ground_speed * 100.0),
        vn=_i16(vn * 100.0),
        ve=_i16(ve * 100.0),
        vd=_i16(vd * 100.0),
        cog=cog,
        satellites_visible=int(gps.satellites),
        id=gps_id,
        yaw=0,
    )


def hil_state_quaternion_fields(time_us: int, x: np.ndarray, specific_force_frd: np.ndarray,
                                home: tuple[float, float, float],
                                wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict[str, Any]:
    """Ground truth: attitude q_frd_to_ned [w, x, y, z], FRD rates, position as lat/lon/alt about ``home``
    (lat deg, lon deg, alt MSL m), NED velocity cm/s, airspeed cm/s, specific force (FRD) in mG."""
    lat, lon, alt = ned_to_geodetic(float(x[0]), float(x[1]), float(x[2]), home[0], home[1], home[2])
    va = math.sqrt(sum((float(x[3 + i]) - wind_ned_m_s[i]) ** 2 for i in range(3)))
    return dict(
        time_usec=int(time_us),
        attitude_quaternion=[float(x[6]), float(x[7]), float(x[8]), float(x[9])],
        rollspeed=float(x[10]),
        pitchspeed=float(x[11]),
        yawspeed=float(x[12]),
        lat=int(round(lat * 1e7)),
        lon=int(round(lon * 1e7)),
        alt=int(round(alt * 1000.0)),
        vx=_i16(float(x[3]) * 100.0),
        vy=_i16(float(x[4]) * 100.0),
        vz=_i16(float(x[5]) * 100.0),
        ind_airspeed=_u16(va * 100.0),
        true_airspeed=_u16(va * 100.0),
        xacc=_i16(float(specific_force_frd[0]) * G0_MG),
        yacc=_i16(float(specific_force_frd[1]) * G0_MG),
        zacc=_i16(float(specific_force_frd[2]) * G0_MG),
    )


@dataclass(frozen=True)
class ActuatorCommand:
    """A decoded HIL_ACTUATOR_CONTROLS."""

    time_us: int
    controls: tuple[float, ...]
    armed: bool
    lockstep: bool
    #: HITL only: channels that carry a motor function (bit i = channel i); 0 in SITL
    motor_mask: int
    mode: int
    flags: int

    def motor_channels(self) -> tuple[int, ...]:
        return tuple(i for i in range(16) if self.motor_mask & (1 << i))


def actuator_command(msg: Any, hitl: bool = False) -> ActuatorCommand:
    """Decode HIL_ACTUATOR_CONTROLS (a message object with attributes, or a mapping of its fields).

    SITL: ``flags`` bit 0 = lockstep. HITL: ``flags`` = motor channel bitmask (no lockstep). Non-finite
    controls (PX4 uses NaN for a stopped output) become 0."""
    get = msg.get if isinstance(msg, Mapping) else (lambda k, d=None: getattr(msg, k, d))
    raw = get("controls", None) or ()
    controls = tuple(raw[:16])
    if len(controls) < 16:
        controls = controls + (0.0,) * (16 - len(controls))
    try:
        finite = math.isfinite(math.fsum(controls))  # NaN/inf anywhere makes the sum non-finite
    except (TypeError, ValueError, OverflowError):
        finite = False
    if not finite:
        controls = tuple(float(c) if (c is not None and math.isfinite(float(c))) else 0.0 for c in controls)
    mode = int(get("mode", 0) or 0)
    flags = int(get("flags", 0) or 0)
    return ActuatorCommand(
        time_us=int(get("time_usec", 0) or 0),
        controls=controls,
        armed=bool(mode & MODE_FLAG_ARMED),
        lockstep=(not hitl) and bool(flags & FLAG_LOCKSTEP),
        motor_mask=(flags & 0xFFFF) if hitl else 0,
        mode=mode,
        flags=flags,
    )


def heartbeat_fields(mav_type: int = 6, autopilot: int = 8) -> dict[str, Any]:
    """HEARTBEAT of the simulator (default MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID): HITL needs one so PX4
    starts MAVLink on its USB port."""
    return dict(type=mav_type, autopilot=autopilot, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
