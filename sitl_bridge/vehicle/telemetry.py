"""The reference vehicle's telemetry: the fields of each MAVLink message it streams or sends on request.

Each builder takes the vehicle and the current estimate and returns the message's fields (for
``GcsLink.send(name, **fields)``), or None when PX4 would not send it now (no position estimate, a stale
sensor, disarmed set-point, no battery). The values follow PX4 v1.16 SITL: HEARTBEAT with the
commander's modes, SYS_STATUS with PX4's sensor bits and the pre-arm health, the estimate as ATTITUDE /
LOCAL_POSITION_NED, the simulator's range and flow readings passed on while fresh, and
AUTOPILOT_VERSION with PX4's version and capabilities.

SERVO_OUTPUT_RAW reports the outputs in PX4's PWM convention for the simulated outputs: motors
1000 + 1000 x command (0..1), servos 1500 + 500 x command (-1..1), 0 on unused channels.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Iterable

from sitl_bridge.hil_codec import MAV_SENSOR_ROTATION_PITCH_270
from sitl_bridge.vehicle.gcs import GcsLink
from tricopter_gcs.px4.modes import (
    MAV_AUTOPILOT_PX4, SENSOR_ABS_PRESSURE, SENSOR_ACCEL, SENSOR_AHRS, SENSOR_ANGULAR_RATE_CONTROL,
    SENSOR_ATTITUDE_STABILIZATION, SENSOR_GYRO, SENSOR_LASER, SENSOR_MAG, SENSOR_MOTOR_OUTPUTS,
    SENSOR_OPTICAL_FLOW, SENSOR_PREARM, SENSOR_XY_POSITION_CONTROL, SENSOR_YAW_POSITION, SENSOR_Z_ALTITUDE_CONTROL,
)

if TYPE_CHECKING:
    from sitl_bridge.vehicle.app import ReferenceVehicle

__all__ = ["BUILDERS", "build", "send_due_streams", "PX4_SW_VERSION", "CAPABILITIES", "SENSOR_STALE_US"]

PX4_SW_VERSION = 0x011000FF  # 1.16.0 official
# MAVLINK2 | PARAM_ENCODE_BYTEWISE | SET_POSITION_TARGET_LOCAL_NED | COMMAND_INT (no missions, no FTP)
CAPABILITIES = 8192 | 16 | 128 | 8
#: DISTANCE_SENSOR / OPTICAL_FLOW_RAD are streamed only while the sensor sends (PX4 streams new samples only)
SENSOR_STALE_US = 200_000

#: the sensors PX4 SITL reports present, enabled and (unless failing) healthy
_SENSORS_PRESENT = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_ABS_PRESSURE | SENSOR_OPTICAL_FLOW | SENSOR_LASER
                    | SENSOR_ANGULAR_RATE_CONTROL | SENSOR_ATTITUDE_STABILIZATION | SENSOR_YAW_POSITION
                    | SENSOR_Z_ALTITUDE_CONTROL | SENSOR_XY_POSITION_CONTROL | SENSOR_MOTOR_OUTPUTS | SENSOR_AHRS
                    | SENSOR_PREARM)

Builder = Callable[["ReferenceVehicle", Any], "dict[str, Any] | None"]


def _heartbeat(veh: ReferenceVehicle, _e: Any) -> dict[str, Any]:
    c = veh.commander
    return dict(type=int(veh.param("MAV_TYPE")), autopilot=MAV_AUTOPILOT_PX4, base_mode=c.base_mode,
                custom_mode=c.custom_mode, system_status=4 if c.armed else 3, mavlink_version=3)


def _sys_status(veh: ReferenceVehicle, e: Any) -> dict[str, Any]:
    health = _SENSORS_PRESENT
    if not e.flow_healthy:
        health &= ~SENSOR_OPTICAL_FLOW
    if not e.range_healthy:
        health &= ~SENSOR_LASER
    if veh.commander.preflight_failures():
        health &= ~SENSOR_PREARM
    b = veh.battery
    return dict(onboard_control_sensors_present=_SENSORS_PRESENT, onboard_control_sensors_enabled=_SENSORS_PRESENT,
                onboard_control_sensors_health=health, load=100, voltage_battery=b.millivolts or 65535,
                current_battery=-1, battery_remaining=b.pct, drop_rate_comm=0, errors_comm=0, errors_count1=0,
                errors_count2=0, errors_count3=0, errors_count4=0)


def _extended_sys_state(veh: ReferenceVehicle, _e: Any) -> dict[str, Any]:
    return dict(vtol_state=0, landed_state=int(veh.commander.landed_state))


def _attitude(veh: ReferenceVehicle, e: Any) -> dict[str, Any]:
    r, p, y = e.euler_rad
    w = e.rates_frd_rad_s
    return dict(time_boot_ms=veh.time_boot_ms(), roll=r, pitch=p, yaw=y, rollspeed=w[0], pitchspeed=w[1],
                yawspeed=w[2])


def _attitude_quaternion(veh: ReferenceVehicle, e: Any) -> dict[str, Any]:
    q = e.q
    w = e.rates_frd_rad_s
    return dict(time_boot_ms=veh.time_boot_ms(), q1=q[0], q2=q[1], q3=q[2], q4=q[3], rollspeed=w[0],
                pitchspeed=w[1], yawspeed=w[2], repr_offset_q=[0.0, 0.0, 0.0, 0.0])


def _local_position_ned(veh: ReferenceVehicle, e: Any) -> dict[str, Any] | None:
    if not e.attitude_valid:
        return None
    p, v = e.pos_ned_m, e.vel_ned_m_s
    return dict(time_boot_ms=veh.time_boot_ms(), x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2])


def _position_target_local_ned(veh: ReferenceVehicle, _e: Any) -> dict[str, Any] | None:
    sp = veh.setpoint
    if sp is None or not sp.armed:
        return None
    return dict(time_boot_ms=veh.time_boot_ms(), coordinate_frame=1, type_mask=0b0000_1101_1111_1000,
                x=sp.pos_ned_m[0], y=sp.pos_ned_m[1], z=sp.pos_ned_m[2], vx=0, vy=0, vz=0, afx=0, afy=0, afz=0,
                yaw=sp.yaw_rad, yaw_rate=0)


def _distance_sensor(veh: ReferenceVehicle, _e: Any) -> dict[str, Any] | None:
    m = veh.last_range
    if m is None or veh.t_us - veh.t_range_rx_us > SENSOR_STALE_US:  # like PX4: only fresh readings
        return None
    return dict(time_boot_ms=veh.time_boot_ms(), min_distance=m.min_distance, max_distance=m.max_distance,
                current_distance=m.current_distance, type=m.type, id=0, orientation=MAV_SENSOR_ROTATION_PITCH_270,
                covariance=m.covariance, signal_quality=getattr(m, "signal_quality", 0))


def _optical_flow_rad(veh: ReferenceVehicle, e: Any) -> dict[str, Any] | None:
    m = veh.last_flow
    if m is None or veh.t_us - veh.t_flow_rx_us > SENSOR_STALE_US:
        return None
    return dict(time_usec=veh.t_us, sensor_id=0, integration_time_us=m.integration_time_us,
                integrated_x=m.integrated_x, integrated_y=m.integrated_y, integrated_xgyro=m.integrated_xgyro,
                integrated_ygyro=m.integrated_ygyro, integrated_zgyro=m.integrated_zgyro,
                temperature=m.temperature, quality=m.quality, time_delta_distance_us=0,
                distance=float(e.dist_bottom_m))


def _altitude(veh: ReferenceVehicle, e: Any) -> dict[str, Any]:
    z = float(e.pos_ned_m[2])
    return dict(time_usec=veh.t_us, altitude_monotonic=-z, altitude_amsl=-z, altitude_local=-z,
                altitude_relative=-z, altitude_terrain=float("nan"), bottom_clearance=-z)


def _autopilot_version(veh: ReferenceVehicle, _e: Any) -> dict[str, Any]:
    return dict(capabilities=CAPABILITIES, flight_sw_version=PX4_SW_VERSION, middleware_sw_version=PX4_SW_VERSION,
                os_sw_version=0, board_version=0, flight_custom_version=[0] * 8,
                middleware_custom_version=[0] * 8, os_custom_version=[0] * 8, vendor_id=0, product_id=0,
                uid=1000 + veh.cfg.instance, uid2=[0] * 18)


def _battery_status(veh: ReferenceVehicle, _e: Any) -> dict[str, Any] | None:
    b = veh.battery
    if not b.enabled:
        return None
    mv = min(65534, b.millivolts)
    cells = min(10, int(veh.param("BAT1_N_CELLS")) or 3)
    volts = [mv // cells] * cells + [65535] * (10 - cells)
    return dict(id=0, battery_function=1, type=3, temperature=32767, voltages=volts[:10], current_battery=-1,
                current_consumed=-1, energy_consumed=-1, battery_remaining=b.pct, time_remaining=0,
                charge_state=1 if b.pct > 15 else 2, voltages_ext=[0, 0, 0, 0], mode=0, fault_bitmask=0)


def _servo_output_raw(veh: ReferenceVehicle, _e: Any) -> dict[str, Any]:
    amap = veh.actuators.config
    raw = [0] * 16
    controls = veh.controls
    for ch in amap.motor_channels:
        raw[ch] = int(round(1000 + 1000 * float(controls[ch]))) if veh.commander.armed else 1000
    raw[amap.servo_channel] = int(round(1500 + 500 * float(controls[amap.servo_channel])))
    return dict(time_usec=veh.t_us & 0xFFFFFFFF, port=0, **{f"servo{k + 1}_raw": raw[k] for k in range(16)})


#: message name -> builder(vehicle, estimate)
BUILDERS: dict[str, Builder] = {
    "HEARTBEAT": _heartbeat, "SYS_STATUS": _sys_status, "EXTENDED_SYS_STATE": _extended_sys_state,
    "ATTITUDE": _attitude, "ATTITUDE_QUATERNION": _attitude_quaternion, "LOCAL_POSITION_NED": _local_position_ned,
    "POSITION_TARGET_LOCAL_NED": _position_target_local_ned, "DISTANCE_SENSOR": _distance_sensor,
    "OPTICAL_FLOW_RAD": _optical_flow_rad, "ALTITUDE": _altitude, "AUTOPILOT_VERSION": _autopilot_version,
    "BATTERY_STATUS": _battery_status, "SERVO_OUTPUT_RAW": _servo_output_raw,
}


def build(veh: ReferenceVehicle, name: str, e: Any) -> dict[str, Any] | None:
    """The fields of message ``name`` now, or None (not sent now, or a message this vehicle does not build)."""
    b = BUILDERS.get(name)
    return b(veh, e) if b is not None else None


def send_due_streams(veh: ReferenceVehicle, links: Iterable[GcsLink], e: Any) -> None:
    """Send every stream that is due on each link; a message due on both links is built once."""
    built: dict[str, Any] = {}
    for link in links:
        for name in link.due_streams(veh.t_us):
            fields = built[name] if name in built else built.setdefault(name, build(veh, name, e))
            if fields is not None:
                link.send(name, **fields)
