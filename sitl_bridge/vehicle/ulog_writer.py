"""ULog encoder, written by hand from the ULog file-format specification (pure: bytes out, no I/O).

https://docs.px4.io/main/en/dev_log/ulog_file_format.html: a 16-byte header (magic ``ULog`` 0x01 0x12 0x35,
version 1, uint64 start time in us), then the definitions section (FLAG_BITS 'B' first, FORMAT 'F',
INFO 'I', PARAMETER 'P'), then the data section (ADD_LOGGED_MSG 'A', DATA 'D', LOGGING 'L',
PARAMETER 'P' for changes). Every message has a 3-byte header: uint16 payload size, uint8 type.
All integers little-endian; message payloads are packed without padding (the format strings say exactly
what is there, as PX4's own ``_padding`` fields do).

Topic layouts with PX4's uORB names and field names are in :data:`PX4_FORMATS`; each begins with
``uint64_t timestamp`` as the spec requires.
"""
from __future__ import annotations

import struct
from typing import Iterable, Mapping, Sequence

__all__ = ["ULogEncoder", "PX4_FORMATS", "ULOG_MAGIC", "topic_fields"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
ULOG_VERSION = 1

_STRUCT = {
    "int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
    "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c",
}

#: message formats (PX4 v1.16 uORB topic names and field names; subset of fields where noted)
PX4_FORMATS: dict[str, str] = {
    "vehicle_attitude": "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;"
                        "uint8_t quat_reset_counter;",
    "vehicle_attitude_setpoint": "uint64_t timestamp;float roll_body;float pitch_body;float yaw_body;"
                                 "float yaw_sp_move_rate;float[4] q_d;float[3] thrust_body;bool reset_integral;",
    "vehicle_rates_setpoint": "uint64_t timestamp;float roll;float pitch;float yaw;float[3] thrust_body;"
                              "bool reset_integral;",
    "vehicle_angular_velocity": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;"
                                "float[3] xyz_derivative;",
    "vehicle_local_position": "uint64_t timestamp;uint64_t timestamp_sample;bool xy_valid;bool z_valid;"
                              "bool v_xy_valid;bool v_z_valid;float x;float y;float z;float vx;float vy;"
                              "float vz;float ax;float ay;float az;float heading;float dist_bottom;"
                              "bool dist_bottom_valid;float eph;float epv;float evh;float evv;"
                              "bool dead_reckoning;float vxy_max;float vz_max;float hagl_min;float hagl_max;",
    "vehicle_local_position_setpoint": "uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;"
                                       "float[3] acceleration;float[3] thrust;float yaw;float yawspeed;",
    "vehicle_torque_setpoint": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;",
    "vehicle_thrust_setpoint": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;",
    "actuator_motors": "uint64_t timestamp;uint64_t timestamp_sample;uint16_t reversible_flags;float[12] control;",
    "actuator_servos": "uint64_t timestamp;uint64_t timestamp_sample;float[8] control;",
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
                       "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
                       "uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;uint8_t gyro_clipping;"
                       "uint8_t accel_calibration_count;uint8_t gyro_calibration_count;",
    "vehicle_optical_flow": "uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float[2] pixel_flow;"
                            "float[3] delta_angle;float distance_m;uint32_t integration_timespan_us;"
                            "uint8_t quality;float max_flow_rate;float min_ground_distance;"
                            "float max_ground_distance;",
    "distance_sensor": "uint64_t timestamp;uint32_t device_id;float min_distance;float max_distance;"
                       "float current_distance;float variance;int8_t signal_quality;uint8_t type;float h_fov;"
                       "float v_fov;float[4] q;uint8_t orientation;",
    "vehicle_status": "uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;uint8_t arming_state;"
                      "uint8_t latest_arming_reason;uint8_t latest_disarming_reason;uint8_t nav_state;"
                      "uint8_t nav_state_user_intention;uint8_t vehicle_type;bool failsafe;uint8_t system_type;"
                      "uint8_t system_id;uint8_t component_id;bool is_vtol;bool rc_signal_lost;"
                      "bool pre_flight_checks_pass;",
    "vehicle_land_detected": "uint64_t timestamp;bool freefall;bool ground_contact;bool maybe_landed;bool landed;"
                             "bool in_ground_effect;bool in_descend;",
    # subset of battery_status.msg's fields
    "battery_status": "uint64_t timestamp;float voltage_v;float current_a;float remaining;bool connected;"
                      "uint8_t cell_count;uint8_t warning;",
    # the paper controller's internals (not a PX4 topic)
    "tricopter_cascade": "uint64_t timestamp;float u_z_n;float u_phi_nm;float u_theta_nm;float u_psi_nm;"
                         "float[3] omega_sp_rad_s;float alpha_sp_rad;bool saturated;float roll_sp_rad;"
                         "float pitch_sp_rad;float yaw_sp_rad;float p_sp_rad_s;float q_sp_rad_s;float r_sp_rad_s;"
                         "float vx_sp_m_s;float vy_sp_m_s;float[11] integrator;bool integrators_frozen;",
}


def topic_fields(fmt: str) -> list[tuple[str, str, int]]:
    """[(type, name, array_len or 0)] of a format body ``"type name;type[n] name;..."``."""
    out = []
    for f in fmt.strip(";").split(";"):
        typ, name = f.split(" ")
        n = 0
        if "[" in typ:
            typ, rest = typ.split("[")
            n = int(rest.rstrip("]"))
        if typ not in _STRUCT:
            raise ValueError(f"unsupported ULog field type {typ!r}")
        out.append((typ, name, n))
    return out


def _msg(msg_type: bytes, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError("ULog message payload larger than 65535 bytes")
    return struct.pack("<HB", len(payload), msg_type[0]) + payload


def _kv(key: str, value: bytes) -> bytes:
    k = key.encode()
    if len(k) > 255:
        raise ValueError("ULog key too long")
    return struct.pack("<B", len(k)) + k + value


class ULogEncoder:
    """Produces the bytes of one ULog file, piece by piece.

    ``header(...)`` gives the header plus the definitions section; ``subscribe(topic)`` the ADD_LOGGED_MSG
    of a topic (call once per topic before its first data); ``data(topic, *values)`` one DATA message whose
    values follow the topic's fields in order (arrays as sequences); ``logging(level, t_us, text)`` a
    logged string; ``param_change(name, value, is_int)`` a parameter change in the data section.
    """

    def __init__(self, formats: Mapping[str, str] | None = None) -> None:
        self.formats = dict(PX4_FORMATS if formats is None else formats)
        self._structs: dict[str, struct.Struct] = {}
        self._arrays: dict[str, list[int]] = {}
        for name, fmt in self.formats.items():
            codes = "<"
            arr = []
            for typ, _, n in topic_fields(fmt):
                codes += (str(n) if n else "") + _STRUCT[typ]
                arr.append(n)
            self._structs[name] = struct.Struct(codes)
            self._arrays[name] = arr
        self._msg_ids: dict[str, int] = {}
        #: topic -> (payload Struct, array lengths or None when the topic has no array field, 5-byte prefix)
        self._fast: dict[str, tuple[struct.Struct, list[int] | None, bytes]] = {}

    def header(self, start_us: int, info: Mapping[str, str | int | float],
               params: Iterable[tuple[str, int | float, bool]]) -> bytes:
        """File header and definitions. ``info`` values: str -> ``char[n]``, int -> ``int32_t``,
        float -> ``float``; ``params``: (name, value, is_int)."""
        out = [ULOG_MAGIC, bytes([ULOG_VERSION]), struct.pack("<Q", int(start_us))]
        out.append(_msg(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0)))
        for name, fmt in self.formats.items():
            out.append(_msg(b"F", f"{name}:{fmt}".encode()))
        for key, val in info.items():
            out.append(_msg(b"I", self._info_kv(key, val)))
        for name, val, is_int in params:
            out.append(_msg(b"P", self._param_kv(name, val, is_int)))
        return b"".join(out)

    @staticmethod
    def _info_kv(key: str, val: str | int | float) -> bytes:
        if isinstance(val, str):
            b = val.encode()
            return _kv(f"char[{len(b)}] {key}", b)
        if isinstance(val, bool) or isinstance(val, int):
            return _kv(f"int32_t {key}", struct.pack("<i", int(val)))
        return _kv(f"float {key}", struct.pack("<f", float(val)))

    @staticmethod
    def _param_kv(name: str, val: int | float, is_int: bool) -> bytes:
        if is_int:
            return _kv(f"int32_t {name}", struct.pack("<i", int(val)))
        return _kv(f"float {name}", struct.pack("<f", float(val)))

    def subscribe(self, topic: str, multi_id: int = 0) -> bytes:
        if topic not in self.formats:
            raise KeyError(f"no ULog format for topic {topic!r}")
        msg_id = len(self._msg_ids)
        self._msg_ids[topic] = msg_id
        st = self._structs[topic]
        arrays = self._arrays[topic]
        self._fast[topic] = (st, arrays if any(arrays) else None,
                             struct.pack("<HBH", 2 + st.size, ord("D"), msg_id))
        return _msg(b"A", struct.pack("<BH", multi_id, msg_id) + topic.encode())

    def is_subscribed(self, topic: str) -> bool:
        return topic in self._msg_ids

    def data(self, topic: str, *values: object) -> bytes:
        st, arrays, prefix = self._fast[topic]
        try:
            if arrays is None:
                return prefix + st.pack(*values)
            if len(values) != len(arrays):
                raise ValueError(f"{topic}: {len(arrays)} fields, got {len(values)} values")
            flat: list[object] = []
            for n, v in zip(arrays, values):
                if n:
                    seq = list(v)  # type: ignore[call-overload]
                    if len(seq) != n:
                        raise ValueError(f"{topic}: array field needs {n} values, got {len(seq)}")
                    flat.extend(seq)
                else:
                    flat.append(v)
            return prefix + st.pack(*flat)
        except struct.error as exc:
            raise ValueError(f"{topic}: {exc}") from None

    @staticmethod
    def logging(level: int, t_us: int, text: str) -> bytes:
        """LOGGING message; ``level`` is a syslog level 0 (emerg) .. 7 (debug), stored as ASCII '0'+level."""
        return _msg(b"L", struct.pack("<BQ", ord("0") + int(level), int(t_us)) + text.encode())

    def param_change(self, name: str, value: int | float, is_int: bool) -> bytes:
        return _msg(b"P", self._param_kv(name, value, is_int))

    @staticmethod
    def field_names(fmt: str) -> Sequence[str]:
        return [n for _, n, _ in topic_fields(fmt)]
