"""PX4's modes and status as MAVLink and the ULog carry them (pure data): the one definition in the package.

- Custom modes: HEARTBEAT.custom_mode packs the main mode in byte 2 and the sub mode in byte 3
  (``src/modules/commander/px4_custom_mode.h``); the sub mode is set only for the AUTO main mode. Modes by
  name (QGroundControl's and MAVSDK's names) in :data:`MODES`.
- MAVLink ids of the vehicle PX4 is here: MAV_TYPE_TRICOPTER, MAV_AUTOPILOT_PX4 (MAV_AUTOPILOT_INVALID: a
  component that is no autopilot); the HEARTBEAT base_mode flags (MAV_MODE_FLAG), MAV_LANDED_STATE
  (EXTENDED_SYS_STATE), the downward range finder's orientation and the command that sets a stream's rate.
- vehicle_status (the uORB topic in the ULog): nav_state names (PX4 v1.10+) and the arming_state values.
- Status bits: SYS_STATUS onboard_control_sensors (MAV_SYS_STATUS_SENSOR) and ESTIMATOR_STATUS flags
  (ESTIMATOR_STATUS_FLAGS) that the toolkit reads or the reference vehicle sends.
"""
from __future__ import annotations

from enum import IntEnum

__all__ = [
    "MainMode", "SubMode", "MODES", "encode_custom_mode", "decode_custom_mode", "mode_name",
    "MAV_TYPE_TRICOPTER", "MAV_AUTOPILOT_PX4", "MAV_AUTOPILOT_INVALID", "MAV_TYPE_NAMES",
    "MAV_SENSOR_ROTATION_PITCH_270", "MAV_CMD_SET_MESSAGE_INTERVAL", "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN",
    "HASH_CHECK_NAME", "MAV_PARAM_TYPE_UINT32",
    "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED", "MAV_MODE_FLAG_AUTO_ENABLED", "MAV_MODE_FLAG_GUIDED_ENABLED",
    "MAV_MODE_FLAG_STABILIZE_ENABLED", "MAV_MODE_FLAG_HIL_ENABLED", "MAV_MODE_FLAG_MANUAL_INPUT_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED", "LandedState",
    "NAV_STATES", "nav_state_of", "ARMING_STATE_DISARMED", "ARMING_STATE_ARMED",
    "SENSOR_GYRO", "SENSOR_ACCEL", "SENSOR_MAG", "SENSOR_ABS_PRESSURE", "SENSOR_OPTICAL_FLOW", "SENSOR_LASER",
    "SENSOR_ANGULAR_RATE_CONTROL", "SENSOR_ATTITUDE_STABILIZATION", "SENSOR_YAW_POSITION",
    "SENSOR_Z_ALTITUDE_CONTROL", "SENSOR_XY_POSITION_CONTROL", "SENSOR_MOTOR_OUTPUTS", "SENSOR_AHRS",
    "SENSOR_PREARM", "EST_POS_HORIZ_REL", "EST_POS_VERT_ABS",
]


# ----------------------------------------------------------------------------- custom modes
class MainMode(IntEnum):
    """PX4_CUSTOM_MAIN_MODE (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class SubMode(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO (px4_custom_mode.h); NONE for every main mode but AUTO."""

    NONE = 0
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


#: (main, sub) of each mode by the name QGroundControl and MAVSDK give it (AUTO_LOITER is "Hold")
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (MainMode.MANUAL, SubMode.NONE), "ALTCTL": (MainMode.ALTCTL, SubMode.NONE),
    "POSCTL": (MainMode.POSCTL, SubMode.NONE),
    "AUTO_READY": (MainMode.AUTO, SubMode.READY), "AUTO_TAKEOFF": (MainMode.AUTO, SubMode.TAKEOFF),
    "AUTO_LOITER": (MainMode.AUTO, SubMode.LOITER), "AUTO_MISSION": (MainMode.AUTO, SubMode.MISSION),
    "AUTO_RTL": (MainMode.AUTO, SubMode.RTL), "AUTO_LAND": (MainMode.AUTO, SubMode.LAND),
    "ACRO": (MainMode.ACRO, SubMode.NONE), "OFFBOARD": (MainMode.OFFBOARD, SubMode.NONE),
    "STABILIZED": (MainMode.STABILIZED, SubMode.NONE),
}
_MODE_NAMES = {v: k for k, v in MODES.items()}


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT / SET_MODE custom_mode of a (main, sub) mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a HEARTBEAT custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(custom_mode: int) -> str:
    """The name of a custom_mode (a key of :data:`MODES`); an AUTO sub mode without a name falls back to the
    main mode's name, else ``main.sub``."""
    main, sub = decode_custom_mode(custom_mode)
    return _MODE_NAMES.get((main, sub)) or _MODE_NAMES.get((main, 0)) or f"{main}.{sub}"


# ----------------------------------------------------------------------------- MAVLink ids and flags
MAV_TYPE_TRICOPTER = 15
MAV_AUTOPILOT_PX4 = 12
#: HEARTBEAT.autopilot of a component that is not an autopilot (a ground station, a camera, MAVSDK itself)
MAV_AUTOPILOT_INVALID = 8
#: MAV_TYPE names for the report (the types a PX4 log may carry in its MAV_TYPE parameter)
MAV_TYPE_NAMES = {1: "fixed wing", 2: "quadrotor", 13: "hexarotor", 14: "octorotor", 15: "tricopter",
                  19: "VTOL tailsitter duo", 20: "VTOL tailsitter quad", 21: "VTOL tiltrotor", 22: "VTOL fixed rotor",
                  4: "helicopter", 10: "ground rover", 12: "submarine"}

#: HEARTBEAT base_mode bits (MAV_MODE_FLAG)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_HIL_ENABLED = 32
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128


#: DISTANCE_SENSOR.orientation of a downward-facing range finder
MAV_SENSOR_ROTATION_PITCH_270 = 25
#: COMMAND_LONG: param1 a message id, param2 its interval in us (-1: stop it)
MAV_CMD_SET_MESSAGE_INTERVAL = 511
#: COMMAND_LONG: param1 1 reboots the autopilot
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
#: PX4's parameter-list pseudo-parameter: its value (a UINT32) hashes the whole set, so that a ground station
#: with the same hash cached can stop the stream
HASH_CHECK_NAME = "_HASH_CHECK"
MAV_PARAM_TYPE_UINT32 = 5


class LandedState(IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


# ----------------------------------------------------------------------------- vehicle_status (uORB)
#: vehicle_status.nav_state (PX4 v1.10+)
NAV_STATES = {
    0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL", 6: "AUTO_RCRECOVER",
    7: "AUTO_RTGS", 8: "AUTO_LANDENGFAIL", 9: "AUTO_LANDGPSFAIL", 10: "ACRO", 11: "UNUSED", 12: "DESCEND",
    13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 16: "RATTITUDE", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF",
}
# the nav_state of each custom mode: the same name, but STABILIZED, which vehicle_status calls STAB
_NAV_STATE_OF_MODE = {MODES[name]: n for n, name in NAV_STATES.items() if name in MODES}
_NAV_STATE_OF_MODE[MODES["STABILIZED"]] = 15
# AUTO_READY (the sub mode PX4 reports before a mode is chosen) is shown as Hold (commander's AUTO_LOITER)
_NAV_STATE_OF_MODE[MODES["AUTO_READY"]] = 4
#: vehicle_status.arming_state
ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2


def nav_state_of(main: int, sub: int = 0) -> int:
    """vehicle_status.nav_state of a custom mode (0, MANUAL, for a mode without one)."""
    return _NAV_STATE_OF_MODE.get((int(main), int(sub) if int(main) == MainMode.AUTO else 0), 0)


# ----------------------------------------------------------------------------- status bits
#: SYS_STATUS onboard_control_sensors_* bits (MAV_SYS_STATUS_SENSOR)
SENSOR_GYRO = 1
SENSOR_ACCEL = 2
SENSOR_MAG = 4
SENSOR_ABS_PRESSURE = 8
SENSOR_OPTICAL_FLOW = 64
SENSOR_LASER = 256
SENSOR_ANGULAR_RATE_CONTROL = 1024
SENSOR_ATTITUDE_STABILIZATION = 2048
SENSOR_YAW_POSITION = 4096
SENSOR_Z_ALTITUDE_CONTROL = 8192
SENSOR_XY_POSITION_CONTROL = 16384
SENSOR_MOTOR_OUTPUTS = 32768
SENSOR_AHRS = 2097152
SENSOR_PREARM = 268435456
#: ESTIMATOR_STATUS flags (ESTIMATOR_STATUS_FLAGS): horizontal position relative (flow), vertical absolute
EST_POS_HORIZ_REL = 8
EST_POS_VERT_ABS = 32
