"""The reference vehicle process: PX4 SITL's interfaces around the paper's controller.

One single-threaded loop (PX4's lockstep semantics: nothing advances without sensor messages):

- toward the simulator: a TCP client of ``127.0.0.1:4560+instance`` exactly like PX4's
  ``simulator_mavlink``: HEARTBEAT (type 0, autopilot 12) and SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION,
  5000 us) on connect; the first :data:`BOOT_SENSOR_COUNT` HIL_SENSOR get no reply; then exactly one
  HIL_ACTUATOR_CONTROLS per HIL_SENSOR with the same ``time_usec``, ``flags`` = 1 (lockstep), ``mode`` 1 or
  129 (armed), all controls 0 while disarmed, motors 0-2 in [0, 1], tilt servo 3 in [-1, 1];
- toward ground tools: the two UDP links of :mod:`sitl_bridge.vehicle.gcs` with PX4's conventions
  (heartbeat, telemetry streams, commands with COMMAND_ACK, parameters through
  :class:`~sitl_bridge.vehicle.param_server.PX4ParamServer`, offboard set-points, the log protocol);
- a ULog file per armed flight under ``<rootfs>/log/<date>/<time>.ulg`` and the parameters in
  ``<rootfs>/parameters.params`` (saved atomically on change, loaded at start, like PX4's
  ``parameters.bson``).

The vehicle's clock is the IMU ``time_usec`` of HIL_SENSOR.
"""
from __future__ import annotations

import datetime as _dt
import logging
import math
import os
import select
import socket
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from sitl_bridge.plant import ActuatorMap, ActuatorMapConfig
from sitl_bridge.vehicle.battery import BUILDERS as _EXTRA_BUILDERS, SimBattery
from sitl_bridge.vehicle.commander import (
    MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, Commander, LandedState, MainMode, SubMode,
)
from sitl_bridge.vehicle.controller import IDLE_MOTOR_COMMAND, FlightController, gain_param_defaults
from sitl_bridge.vehicle.estimator import Estimator, EstimatorConfig, quat_from_euler
from sitl_bridge.vehicle.gcs import (
    API_BIND_BASE, API_REMOTE_BASE, GCS_BIND_BASE, GCS_REMOTE_BASE, MSG_IDS, GcsLink,
)
from sitl_bridge.vehicle.log_server import LogServer
from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import PX4ParamServer
from sitl_bridge.vehicle.ulog_writer import ULogEncoder
from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.io import load_gains, load_vehicle, write_text_atomic
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.link.param_wire import ParamCodec, param_value_raw
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.param_file import QgcHeader, format_qgc_params, parse_qgc_params
from tricopter_gcs.px4.params import PX4Param, ParamType

def _fast_table() -> dict[int, tuple[struct.Struct, Any]]:
    """msgid -> (payload Struct, namedtuple class with pymavlink's field names and ``get_type()``)."""
    from collections import namedtuple

    from tricopter_gcs.link.codec import mavlink2

    out = {}
    for name in ("HIL_SENSOR", "HIL_OPTICAL_FLOW"):
        cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message")
        base = namedtuple(f"Fast{cls.msgname.title().replace('_', '')}", cls.ordered_fieldnames)
        fast = type(base.__name__, (base,), {"__slots__": (), "get_type": (lambda self, _n=name: _n)})
        out[cls.id] = (struct.Struct(cls.unpacker.format), fast)
    return out


_FAST = _fast_table()

__all__ = ["VehicleConfig", "ReferenceVehicle", "vehicle_params", "BOOT_SENSOR_COUNT", "SIM_BASE_PORT",
           "PX4_SW_VERSION", "CAPABILITIES", "resolve_gains"]

log = logging.getLogger(__name__)

SIM_BASE_PORT = 4560
BOOT_SENSOR_COUNT = 14
PX4_SW_VERSION = 0x011000FF  # 1.16.0 official
# MAVLINK2 | PARAM_ENCODE_BYTEWISE | SET_POSITION_TARGET_LOCAL_NED | COMMAND_INT (no missions, no FTP)
CAPABILITIES = 8192 | 16 | 128 | 8
MAV_TYPE_TRICOPTER = 15
MAV_AUTOPILOT_PX4 = 12
MAV_SENSOR_ROTATION_PITCH_270 = 25
CONNECT_RETRY_S = 0.05
#: the ground links are read every this many lockstep steps (20 ms of vehicle time at 250 Hz)
LINK_POLL_STEPS = 5
#: DISTANCE_SENSOR / OPTICAL_FLOW_RAD are streamed only while the sensor sends (PX4 streams new samples only)
SENSOR_STALE_US = 200_000
PARAMS_FILE = "parameters.params"

# MAV_CMD handled by the link layer (the rest go to the commander)
CMD_GET_MESSAGE_INTERVAL = 510
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
CMD_REQUEST_PROTOCOL_VERSION = 519

# PX4 vehicle_status.nav_state values
_NAV_STATE = {
    (MainMode.MANUAL, SubMode.NONE): 0, (MainMode.ALTCTL, SubMode.NONE): 1, (MainMode.POSCTL, SubMode.NONE): 2,
    (MainMode.AUTO, SubMode.MISSION): 3, (MainMode.AUTO, SubMode.LOITER): 4, (MainMode.AUTO, SubMode.RTL): 5,
    (MainMode.ACRO, SubMode.NONE): 10, (MainMode.OFFBOARD, SubMode.NONE): 14, (MainMode.STABILIZED, SubMode.NONE): 15,
    (MainMode.AUTO, SubMode.TAKEOFF): 17, (MainMode.AUTO, SubMode.LAND): 18,
    # PX4 shows AUTO_READY as Hold (commander's main state AUTO_LOITER)
    (MainMode.AUTO, SubMode.READY): 4,
}
# PX4 v1.16 vehicle_status.msg: VEHICLE_TYPE_ROTARY_WING = 1 (FIXED_WING = 2), ARMING_STATE_DISARMED = 1,
# ARMING_STATE_ARMED = 2 (the real v1.16 logs in ../shared/data/ulog read the same)
VEHICLE_TYPE_ROTARY_WING = 1
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2

# extra parameters this vehicle uses that the PX4 table may lack: (type, default)
_EXTRA: dict[str, tuple[ParamType, int | float]] = {
    "COM_OBL_RC_ACT": (ParamType.INT32, 0), "SYS_FAILURE_EN": (ParamType.INT32, 0),
    "EKF2_MAG_DECL": (ParamType.REAL32, 0.0), "EKF2_MIN_RNG": (ParamType.REAL32, 0.1),
    "EKF2_OF_QMIN_GND": (ParamType.INT32, 0), "EKF2_OF_QMIN": (ParamType.INT32, 1),
    "TRI_USE_GT": (ParamType.INT32, 0),
}


def resolve_gains(spec: str | None) -> CascadeGains:
    """``tuned`` (default), ``paper`` or a gain file."""
    return load_gains(spec or "tuned")


def vehicle_params(vehicle: TricopterParams, gains: CascadeGains) -> list[PX4Param]:
    """The vehicle's parameter table: PX4 v1.16 parameters with the tricopter airframe's values set as
    defaults (as airframe 14001's ``param set-default`` lines do) plus the ``TRI_*`` controller gains.

    One airframe default differs from PX4's own default on purpose: EKF2_NOAID_TOUT = 1 s (PX4: 5 s). The
    simulated vehicle has no drag, so 5 s of inertial dead reckoning after a flow loss lets a gyro-bias
    tilt error build up a velocity that nothing brakes; after 1 s the position is declared invalid and
    the land failsafe starts, as PX4 does after its timeout."""
    base = {p.name: p for p in default_px4_params("1.16").values()}
    for name, (t, v) in _EXTRA.items():
        base.setdefault(name, PX4Param(name, v, t))
    pos = vehicle.rotor_positions_frd_m()
    airframe: dict[str, int | float] = {
        "SYS_AUTOSTART": 14001, "MAV_TYPE": MAV_TYPE_TRICOPTER, "CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3,
        "CA_ROTOR2_TILT": 1, "CA_SV_TL_COUNT": 1, "CA_SV_TL0_MINA": -45.0, "CA_SV_TL0_MAXA": 45.0,
        "CA_SV_TL0_TD": 90.0, "CA_SV_TL0_CT": 1, "PWM_MAIN_FUNC1": 101, "PWM_MAIN_FUNC2": 102,
        "PWM_MAIN_FUNC3": 103, "PWM_MAIN_FUNC4": 201, "EKF2_GPS_CTRL": 0, "EKF2_OF_CTRL": 1, "EKF2_HGT_REF": 2,
        "EKF2_RNG_CTRL": 2, "EKF2_NOAID_TOUT": 1000000, "SYS_HAS_GPS": 0, "SYS_HAS_NUM_DIST": 1, "SYS_HAS_NUM_OF": 1, "COM_ARM_WO_GPS": 1,
    }
    for i in range(3):
        airframe[f"CA_ROTOR{i}_PX"] = float(pos[i, 0])
        airframe[f"CA_ROTOR{i}_PY"] = float(pos[i, 1])
    out = dict(base)
    for name, v in airframe.items():
        if name in out:
            out[name] = PX4Param(name, v, out[name].type)
        else:
            out[name] = PX4Param(name, v, ParamType.INT32 if isinstance(v, int) else ParamType.REAL32)
    for name, v in gain_param_defaults(gains).items():
        out[name] = PX4Param(name, v, ParamType.REAL32)
    return [out[n] for n in sorted(out)]


@dataclass
class VehicleConfig:
    instance: int = 0
    bridge_host: str = "127.0.0.1"
    bridge_port: int | None = None       # default 4560 + instance
    gains: str | None = None             # "tuned" (default), "paper" or a file
    vehicle: str | None = None           # vehicle TOML (default: the paper's)
    rootfs: Path | None = None           # parameters + logs (default ./vehicle_rootfs/<instance>)
    ground_truth: bool = False           # fly on HIL_STATE_QUATERNION instead of the estimator
    connect_timeout_s: float | None = None  # None: retry forever (PX4 does)
    system_id: int = 1
    component_id: int = 1
    gcs_bind_port: int | None = None     # defaults: PX4 SITL's ports + instance
    gcs_remote_port: int | None = None
    api_bind_port: int | None = None
    api_remote_port: int | None = None
    #: values set at every boot on top of the saved ones (like PX4's PX4_PARAM_<NAME> overrides), e.g. the
    #: generated px4_params/*.params, so the vehicle and a bridge started with the same file agree
    initial_params: Mapping[str, PX4Param] | None = None
    #: called once, when the pre-arm checks first pass (``sitl up`` prints its ready line)
    on_ready: Callable[[], None] | None = None

    def resolved_rootfs(self) -> Path:
        return Path(self.rootfs) if self.rootfs is not None else Path.cwd() / "vehicle_rootfs" / str(self.instance)


class _FlightLog:
    """One ULog file being written (``.ulg.tmp``, renamed to ``.ulg`` when the flight ends)."""

    def __init__(self, path: Path, enc: ULogEncoder) -> None:
        self.path = path
        self.tmp = path.with_suffix(".ulg.tmp")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.tmp, "wb", buffering=1 << 16)
        self.enc = enc
        self.n = 0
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


class ReferenceVehicle:
    """Create, then :meth:`run` (blocks until :meth:`stop` or the simulator disconnects)."""

    def __init__(self, config: VehicleConfig | None = None) -> None:
        self.cfg = c = config or VehicleConfig()
        self.vehicle = load_vehicle(c.vehicle)
        self.gains = resolve_gains(c.gains)
        self.rootfs = c.resolved_rootfs()
        self.rootfs.mkdir(parents=True, exist_ok=True)
        self.log_root = self.rootfs / "log"
        self.params_path = self.rootfs / PARAMS_FILE
        i = c.instance
        self.sim_port = c.bridge_port if c.bridge_port is not None else SIM_BASE_PORT + i
        self.sim_codec = MavCodec(c.system_id, c.component_id)
        self.links = [
            GcsLink("gcs", c.gcs_bind_port or GCS_BIND_BASE + i, c.gcs_remote_port or GCS_REMOTE_BASE + i,
                    ParamCodec(c.system_id, c.component_id)),
            GcsLink("api", c.api_bind_port or API_BIND_BASE + i, c.api_remote_port or API_REMOTE_BASE + i,
                    ParamCodec(c.system_id, c.component_id)),
        ]
        self.logs = LogServer(self.log_root)
        self._log_link: GcsLink | None = None
        self._stop = False
        self.sim_sock: socket.socket | None = None
        self.completed_logs: list[Path] = []
        self.origin: tuple[int, int, int] | None = None  # SET_GPS_GLOBAL_ORIGIN (lat, lon degE7, alt mm)
        self.on_step: Callable[["ReferenceVehicle"], None] | None = None
        self._boot()

    # ------------------------------------------------------------------ boot / reboot
    def _boot(self) -> None:
        self.param_server = PX4ParamServer(vehicle_params(self.vehicle, self.gains), system_id=self.cfg.system_id,
                                           component_id=self.cfg.component_id, on_change=self._param_changed)
        if self.params_path.exists():
            try:
                saved, _ = parse_qgc_params(self.params_path.read_text("utf-8"), str(self.params_path))
                skipped = self.param_server.load_snapshot(saved)
                if skipped:
                    log.warning("saved parameters not applied (unknown or other type): %s", ", ".join(skipped))
            except InputError as exc:
                log.warning("ignoring unreadable parameter file: %s", exc)
        if self.cfg.initial_params:
            skipped = self.param_server.load_snapshot(self.cfg.initial_params)
            if skipped:
                log.warning("start-up parameters not applied (unknown or other type): %s", ", ".join(skipped))
        self._params_dirty = False
        self._t_params_save = 0.0
        self.param = self.param_server.value
        self.estimator = Estimator(EstimatorConfig())
        self.commander = Commander(self.param)
        self.battery = SimBattery()
        self.fc = FlightController(self.vehicle, self.gains)
        self._apply_params()
        self._warm_up()
        self.n_sensor = 0
        self.t_us = 0
        self._t0_us: int | None = None
        self._last_imu_us: int | None = None
        self._hil_state: Any = None
        self._gt_home: tuple[float, float, float] | None = None
        self._last_flow: Any = None
        self._last_range: Any = None
        self._t_flow_rx_us = self._t_range_rx_us = 0
        self._last_sensor: Any = None
        self._out = None
        self._motor_cmd, self._servo_cmd = [0.0, 0.0, 0.0], 0.0
        self._sp = None
        self._flight: _FlightLog | None = None
        self._log_counter = 0
        self._ulog_subscribed: set[str] = set()
        self.steps = 0
        self.actuator_replies = 0

    def _apply_params(self) -> None:
        p = self.param
        self.fc.set_gains(p)
        ec = self.estimator.cfg
        ec.mag_decl_rad = math.radians(float(p("EKF2_MAG_DECL")))
        ec.flow_min_quality = int(p("EKF2_OF_QMIN"))
        ec.flow_max_rate_rad_s = float(p("SENS_FLOW_MAXR")) if "SENS_FLOW_MAXR" in self.param_server.used_names() else 8.0
        ec.range_ground_m = float(p("EKF2_MIN_RNG"))
        ec.noaid_timeout_s = float(p("EKF2_NOAID_TOUT")) * 1e-6 if "EKF2_NOAID_TOUT" in self.param_server.used_names() \
            else 5.0
        # the output mapping as PX4 derives it from its parameters (output functions, tilt servo, thrust model):
        # the bridge builds the same ActuatorMapConfig from the same values (its --px4-params)
        used = set(self.param_server.used_names())
        names = [f"PWM_MAIN_FUNC{n}" for n in range(1, 17)] + ["CA_SV_TL0_MINA", "CA_SV_TL0_MAXA", "CA_SV_TL0_TD",
                                                                "THR_MDL_FAC"]
        values = {n: float(p(n)) for n in names if n in used}
        values.setdefault("THR_MDL_FAC", 0.0)
        self.actuators = ActuatorMap(self.vehicle, ActuatorMapConfig.from_px4_params(values))
        self.cfg_ground_truth = self.cfg.ground_truth or int(p("TRI_USE_GT")) == 1

    def _warm_up(self) -> None:
        """Run the estimator and the controller once on throw-away instances, before the simulator is
        connected: the first call of each compiled (numba) kernel loads it from the cache, which costs a
        few tenths of a CPU second, and on a busy machine several seconds of wall time. Paid at the first
        take-off instead, that stall outlasted the bridge's actuator timeout (2 s), which then free-wheeled
        the plant on stale commands in the middle of the climb."""
        est = Estimator(EstimatorConfig())
        for k in (1, 2):
            est.imu(0.004 * k, np.array([0.0, 0.0, -9.81]), np.zeros(3))
        fc = FlightController(self.vehicle, self.gains)
        fc.reset()
        fc.update(est.est.meas12(), np.zeros(3), 0.0, 0.004, True)

    def _param_changed(self, prm: PX4Param) -> None:
        self._params_dirty = True
        try:
            self._apply_params()
        except (ValueError, KeyError) as exc:
            log.warning("parameter %s not applied: %s", prm.name, exc)
        if self._flight is not None:
            self._flight.write(self._flight.enc.param_change(prm.name, prm.value, prm.type == ParamType.INT32))

    def save_params(self) -> None:
        snap = self.param_server.snapshot()
        write_text_atomic(self.params_path, format_qgc_params(snap, QgcHeader(version="1.16.0 official")))
        self._params_dirty = False

    def _reboot(self) -> None:
        log.info("rebooting")
        self._end_flight_log()
        if self._params_dirty:
            self.save_params()
        self._boot()

    # ------------------------------------------------------------------ sockets
    def open(self) -> None:
        for l in self.links:
            l.open()

    def connect_simulator(self) -> None:
        deadline = None if self.cfg.connect_timeout_s is None else time.monotonic() + self.cfg.connect_timeout_s
        addr = (self.cfg.bridge_host, self.sim_port)
        logged = False
        while not self._stop:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.connect(addr)
            except OSError:
                s.close()
                if not logged:
                    log.info("Waiting for simulator to accept connection on TCP port %d", self.sim_port)
                    logged = True
                if deadline is not None and time.monotonic() > deadline:
                    raise LinkError(f"no simulator accepted a connection on TCP {addr[0]}:{addr[1]} within "
                                    f"{self.cfg.connect_timeout_s} s")
                time.sleep(CONNECT_RETRY_S)
                continue
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.sim_sock = s
            self._sim_rx = b""
            log.info("Simulator connected on TCP port %d", self.sim_port)
            self._sim_send("HEARTBEAT", type=0, autopilot=MAV_AUTOPILOT_PX4, base_mode=0, custom_mode=0,
                           system_status=0, mavlink_version=3)
            self._sim_send("COMMAND_LONG", target_system=0, target_component=0, command=CMD_SET_MESSAGE_INTERVAL,
                           confirmation=0, param1=115, param2=5000, param3=0, param4=0, param5=0, param6=0,
                           param7=0)
            return

    def _sim_receive(self, data: bytes) -> None:
        """Split the simulator's byte stream into MAVLink 2 frames and dispatch them in order.

        HIL_SENSOR (250 Hz) and HIL_OPTICAL_FLOW are decoded here with ``struct`` from pymavlink's own
        message layouts (trailing-zero truncation undone); this fast path checks the frame's magic, length
        and id but not its CRC: the simulator link is a TCP stream on loopback, which already guarantees
        integrity and order. HIL_STATE_QUATERNION (200 Hz; PX4 asks for it and only logs it) is skipped
        unless the vehicle flies on ground truth. Every other frame goes through :class:`MavCodec`."""
        buf = self._sim_rx + data
        pending = bytearray()
        i, n = 0, len(buf)
        while i < n:
            if buf[i] != 0xFD:
                pending += buf[i:]
                i = n
                break
            if i + 10 > n:
                break
            ln = buf[i + 1]
            flen = 12 + ln + (13 if buf[i + 2] & 1 else 0)
            if i + flen > n:
                break
            msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            fast = _FAST.get(msgid)
            if msgid == 115 and not self.cfg_ground_truth:
                pass
            elif fast is not None and ln <= fast[0].size:
                if pending:
                    self._sim_dispatch_bytes(bytes(pending))
                    pending = bytearray()
                payload = buf[i + 10:i + 10 + ln]
                if ln < fast[0].size:
                    payload = payload + bytes(fast[0].size - ln)
                msg = fast[1]._make(fast[0].unpack(payload))
                if msgid == 107:
                    if msg.id == 0:
                        self._sensor(msg)
                else:
                    self._flow_message(msg)
            else:
                pending += buf[i:i + flen]
            i += flen
        self._sim_rx = buf[i:]
        if pending:
            self._sim_dispatch_bytes(bytes(pending))

    def _sim_dispatch_bytes(self, data: bytes) -> None:
        for m in self.sim_codec.parse(data):
            self._sim_message(m)

    def _sim_send(self, name: str, **fields: Any) -> None:
        assert self.sim_sock is not None
        self.sim_sock.sendall(self.sim_codec.encode(name, **fields))

    def close(self) -> None:
        self._end_flight_log()
        if self._params_dirty:
            self.save_params()
        self.logs.close()
        for l in self.links:
            l.close()
        if self.sim_sock is not None:
            self.sim_sock.close()
            self.sim_sock = None

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ main loop
    def run(self, max_wall_s: float | None = None) -> None:
        """Open the links, connect to the simulator and serve until :meth:`stop`, a simulator disconnect
        or ``max_wall_s``."""
        if self.links[0].sock is None:
            self.open()
        if self.sim_sock is None:
            self.connect_simulator()
        if self.sim_sock is None:
            return
        t_end = None if max_wall_s is None else time.monotonic() + max_wall_s
        socks = [self.sim_sock] + [l.sock for l in self.links]
        while not self._stop:
            if t_end is not None and time.monotonic() > t_end:
                break
            timeout = 0.0 if self.logs.busy else 0.05
            r, _, _ = select.select(socks, [], [], timeout)
            if self.sim_sock in r:
                try:
                    data = self.sim_sock.recv(65536)
                except ConnectionError:
                    data = b""
                if not data:
                    log.warning("simulator disconnected")
                    break
                self._sim_receive(data)
            else:
                self._service_links()
            if self.logs.busy and self._log_link is not None:
                for name, f in self.logs.pump():
                    self._log_link.send(name, **f)

    def _service_links(self) -> None:
        for l in self.links:
            for m in l.recv_all():
                try:
                    self._gcs_message(l, m)
                except Exception:  # a malformed request must never stop the vehicle
                    log.exception("error handling %s from the %s link", m.get_type(), l.name)
        now_s = self.t_us * 1e-6
        for o in self.param_server.poll(now_s):
            self._param_out(o)

    # ------------------------------------------------------------------ simulator side
    def _sim_message(self, m: Any) -> None:
        t = m.get_type()
        if t == "HIL_SENSOR":
            if getattr(m, "id", 0) != 0:
                return
            self._sensor(m)
        elif t == "HIL_OPTICAL_FLOW":
            self._flow_message(m)
        elif t == "DISTANCE_SENSOR":
            if int(m.orientation) != MAV_SENSOR_ROTATION_PITCH_270:
                return
            self._last_range = m
            self._t_range_rx_us = self.t_us
            if self.commander.range_failure_injected:
                return
            d = m.current_distance * 0.01
            self.estimator.range(self.t_us * 1e-6, d, m.min_distance * 0.01, m.max_distance * 0.01,
                                 valid=int(getattr(m, "signal_quality", 0)) != 1)
            if self._flight is not None:
                self._log_range(m)
        elif t == "HIL_STATE_QUATERNION":
            self._hil_state = m

    def _flow_message(self, m: Any) -> None:
        self._last_flow = m
        self._t_flow_rx_us = self.t_us
        if self.commander.flow_failure_injected:
            return
        e = self.estimator
        e.cfg.flow_min_quality = int(self.param("EKF2_OF_QMIN_GND")) if self._on_ground() \
            else int(self.param("EKF2_OF_QMIN"))
        gx, gy = float(m.integrated_xgyro), float(m.integrated_ygyro)
        e.flow(self.t_us * 1e-6, m.integration_time_us * 1e-6, (m.integrated_x, m.integrated_y),
               (gx, gy), int(m.quality), float(m.distance) if m.distance >= 0 else None)
        if self._flight is not None:
            self._log_flow(m)

    def _on_ground(self) -> bool:
        return self.commander.landed_state == LandedState.ON_GROUND or not self.commander.armed

    def _sensor(self, m: Any) -> None:
        self.n_sensor += 1
        t_us = int(m.time_usec)
        if self._t0_us is None:
            self._t0_us = t_us
        self.t_us = t_us
        t_s = t_us * 1e-6
        est = self.estimator
        fu = int(m.fields_updated)
        self._last_sensor = m
        if (fu & 0x1C0) == 0x1C0:
            est.mag(t_s, (m.xmag, m.ymag, m.zmag))
        if (fu & 0x1A00) == 0x1A00:
            est.baro(t_s, float(m.pressure_alt))
        est.range_fault_injected = self.commander.range_failure_injected
        est.flow_fault_injected = self.commander.flow_failure_injected
        est.on_ground = self._on_ground()
        est.imu(t_s, (m.xacc, m.yacc, m.zacc), (m.xgyro, m.ygyro, m.zgyro))
        if self.cfg_ground_truth and self._hil_state is not None:
            self._apply_ground_truth(t_s)
        if self.n_sensor <= BOOT_SENSOR_COUNT:
            self._service_links()
            return  # booting: no reply, like PX4
        dt = 0.004 if self._last_imu_us is None else max(1e-4, (t_us - self._last_imu_us) * 1e-6)
        self._last_imu_us = t_us
        was_armed = self.commander.armed
        e = self._estimate()
        if self.cfg.on_ready is not None and self.steps % 25 == 0 and not self.commander.preflight_failures():
            cb, self.cfg.on_ready = self.cfg.on_ready, None
            cb()
        sp = self.commander.step(t_s, e)
        self.battery.update(t_s, self.commander.armed, self.param)
        if sp.reset_controller:
            self.fc.reset()
        if sp.run_controller:
            out = self.fc.update(e.meas12(), sp.pos_ned_m, sp.yaw_rad, dt, sp.freeze_integrators)
        else:
            out = self.fc.idle(self.commander.armed)
        self._out, self._sp = out, sp
        motor_cmd = [0.0, 0.0, 0.0]
        servo_cmd = 0.0
        if self.commander.armed:
            if out.running:
                w = out.raw[4:7]
                motor_cmd = [self.actuators.motor_command(float(w[k])) for k in range(3)]
                servo_cmd = self.actuators.servo_command(float(out.raw[7]))
            else:
                motor_cmd = [IDLE_MOTOR_COMMAND] * 3
        # channel order = the output functions (PWM_MAIN_FUNCn), as PX4's pwm_out_sim fills controls[]
        amap = self.actuators.config
        controls = [0.0] * 16
        for k, ch in enumerate(amap.motor_channels):
            controls[ch] = motor_cmd[k]
        controls[amap.servo_channel] = servo_cmd
        self._controls = controls
        self._motor_cmd, self._servo_cmd = motor_cmd, servo_cmd
        mode = 1 | (128 if self.commander.armed else 0)
        self._sim_send("HIL_ACTUATOR_CONTROLS", time_usec=t_us, controls=controls, mode=mode, flags=1)
        self.actuator_replies += 1
        self.steps += 1
        # flight log per armed flight
        if self.commander.armed and self._flight is None:
            self._start_flight_log()
        if self._flight is not None:
            self._log_step(e, sp, out, controls)
        if was_armed and not self.commander.armed:
            self._end_flight_log()
        for sev, text in self.commander.pop_statustexts():
            self._statustext(sev, text)
        self.param_server.armed = self.commander.armed
        self._telemetry(e)
        if self.steps % LINK_POLL_STEPS == 0:
            self._service_links()
        if self._params_dirty and not self.commander.armed and t_s - self._t_params_save > 0.3:
            self._t_params_save = t_s
            self.save_params()
        if self.commander.reboot_requested:
            self._reboot()
        if self.on_step is not None:
            self.on_step(self)

    def _estimate(self):
        """The current estimate (z = 0 with the vehicle standing on the ground, EKF2_MIN_RNG)."""
        return self.estimator.est

    def _apply_ground_truth(self, t_s: float) -> None:
        h = self._hil_state
        lat, lon, alt = h.lat * 1e-7, h.lon * 1e-7, h.alt * 1e-3
        if self._gt_home is None:
            self._gt_home = (lat, lon, alt)
        lat0, lon0, alt0 = self._gt_home
        r = 6371000.0
        n = math.radians(lat - lat0) * r
        ea = math.radians(lon - lon0) * r * math.cos(math.radians(lat0))
        d = -(alt - alt0)
        self.estimator.set_ground_truth(t_s, np.array(h.attitude_quaternion, float), np.array([n, ea, d]),
                                        np.array([h.vx, h.vy, h.vz], float) * 0.01,
                                        np.array([h.rollspeed, h.pitchspeed, h.yawspeed], float))

    # ------------------------------------------------------------------ ground side
    def _time_boot_ms(self) -> int:
        return int((self.t_us - (self._t0_us or 0)) / 1000) & 0xFFFFFFFF

    def _statustext(self, severity: int, text: str) -> None:
        for l in self.links:
            l.send("STATUSTEXT", severity=severity, text=text[:50].encode(), id=0, chunk_seq=0)
        if self._flight is not None:
            self._flight.write(self._flight.enc.logging(severity, self.t_us, text))
        log.info("STATUSTEXT %d %s", severity, text)

    def _param_out(self, o: Any) -> None:
        for l in self.links:
            l.send(o.name, **dict(o.fields))

    def _ack(self, link: GcsLink, m: Any, result: int) -> None:
        link.send("COMMAND_ACK", command=int(m.command), result=result, progress=0, result_param2=0,
                  target_system=m.get_srcSystem(), target_component=m.get_srcComponent())

    def _for_us(self, m: Any) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, self.cfg.system_id) and tc in (0, self.cfg.component_id)

    def _gcs_message(self, link: GcsLink, m: Any) -> None:
        t = m.get_type()
        if t in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            raw = param_value_raw(m) if t == "PARAM_SET" else None
            for o in self.param_server.handle(m, self.t_us * 1e-6, raw_value=raw):
                self._param_out(o)
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(m):
                return
            if t == "COMMAND_LONG":
                p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
            else:
                p = [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z]
            self._command(link, m, int(m.command), [float(v) for v in p])
            return
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(m):
                self.commander.offboard_setpoint(int(m.type_mask), int(m.coordinate_frame), (m.x, m.y, m.z),
                                                 (m.vx, m.vy, m.vz), float(m.yaw))
            return
        if t == "SET_GPS_GLOBAL_ORIGIN":
            # PX4's EKF2 takes the origin and answers with GPS_GLOBAL_ORIGIN; the stand-in has no global
            # position, so it only answers (the origin changes nothing it does: a pinned known difference)
            if int(m.target_system) == self.cfg.system_id:
                self.origin = (int(m.latitude), int(m.longitude), int(m.altitude))
                link.send("GPS_GLOBAL_ORIGIN", latitude=self.origin[0], longitude=self.origin[1],
                          altitude=self.origin[2], time_usec=self.t_us)
            return
        if t == "SET_MODE":
            if int(m.target_system) == self.cfg.system_id:
                main, sub = (int(m.custom_mode) >> 16) & 0xFF, (int(m.custom_mode) >> 24) & 0xFF
                self.commander.set_mode(main, sub)
            return
        if t in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"):
            if not self._for_us(m):
                return
            if t == "LOG_ERASE" and self.commander.armed:
                return
            self._log_link = link
            for name, f in self.logs.handle(m):
                link.send(name, **f)
            return

    def _command(self, link: GcsLink, m: Any, cmd: int, p: list[float]) -> None:
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            ok = math.isfinite(p[0]) and math.isfinite(p[1]) and link.set_interval(int(p[0]), int(p[1]))
            self._ack(link, m, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED)
            return
        if cmd == CMD_GET_MESSAGE_INTERVAL:
            self._ack(link, m, MAV_RESULT_ACCEPTED)
            mid = int(p[0]) if math.isfinite(p[0]) else 0
            link.send("MESSAGE_INTERVAL", message_id=mid, interval_us=link.interval_us(mid))
            return
        if cmd in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = MSG_IDS["AUTOPILOT_VERSION"] if cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES else \
                (int(p[0]) if math.isfinite(p[0]) else -1)
            name = {v: k for k, v in MSG_IDS.items()}.get(msg_id)
            fields = self._build(name, self._estimate()) if name else None
            if fields is None:
                self._ack(link, m, MAV_RESULT_UNSUPPORTED if msg_id != 105 else MAV_RESULT_DENIED)
                return
            self._ack(link, m, MAV_RESULT_ACCEPTED)
            link.send(name, **fields)
            return
        result = self.commander.command(cmd, p)
        # a log per arming, even when disarmed again before the next step (PX4 with SDLOG_MODE 0 does)
        if self.commander.armed and self._flight is None:
            self._start_flight_log()
        elif not self.commander.armed and self._flight is not None:
            self._end_flight_log()
        self._ack(link, m, result)
        for sev, text in self.commander.pop_statustexts():
            self._statustext(sev, text)

    def _telemetry(self, e: Any) -> None:
        built: dict[str, Any] = {}
        for l in self.links:
            for name in l.due_streams(self.t_us):
                fields = built[name] if name in built else built.setdefault(name, self._build(name, e))
                if fields is not None:
                    l.send(name, **fields)

    def _build(self, name: str, e: Any) -> dict[str, Any] | None:
        if name in _EXTRA_BUILDERS:
            return _EXTRA_BUILDERS[name](self, e)
        c = self.commander
        tb = self._time_boot_ms()
        if name == "HEARTBEAT":
            return dict(type=int(self.param("MAV_TYPE")), autopilot=MAV_AUTOPILOT_PX4, base_mode=c.base_mode,
                        custom_mode=c.custom_mode, system_status=4 if c.armed else 3, mavlink_version=3)
        if name == "SYS_STATUS":
            # gyro, accel, mag, abs pressure, optical flow, laser (range), rate/attitude/yaw/z/xy control,
            # motor outputs, AHRS, prearm check
            present = 1 | 2 | 4 | 8 | 64 | 256 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | 2097152 | 268435456
            health = present
            if not e.flow_healthy:
                health &= ~64
            if not e.range_healthy:
                health &= ~256
            if c.preflight_failures():
                health &= ~268435456
            return dict(onboard_control_sensors_present=present, onboard_control_sensors_enabled=present,
                        onboard_control_sensors_health=health, load=100, voltage_battery=self.battery.millivolts or 65535,
                        current_battery=-1, battery_remaining=self.battery.pct, drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                        errors_count3=0, errors_count4=0)
        if name == "EXTENDED_SYS_STATE":
            return dict(vtol_state=0, landed_state=int(c.landed_state))
        if name == "ATTITUDE":
            r, p, y = e.euler_rad
            w = e.rates_frd_rad_s
            return dict(time_boot_ms=tb, roll=r, pitch=p, yaw=y, rollspeed=w[0], pitchspeed=w[1], yawspeed=w[2])
        if name == "ATTITUDE_QUATERNION":
            q = e.q
            w = e.rates_frd_rad_s
            return dict(time_boot_ms=tb, q1=q[0], q2=q[1], q3=q[2], q4=q[3], rollspeed=w[0], pitchspeed=w[1],
                        yawspeed=w[2], repr_offset_q=[0.0, 0.0, 0.0, 0.0])
        if name == "LOCAL_POSITION_NED":
            if not e.attitude_valid:
                return None
            p, v = e.pos_ned_m, e.vel_ned_m_s
            return dict(time_boot_ms=tb, x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2])
        if name == "POSITION_TARGET_LOCAL_NED":
            sp = self._sp
            if sp is None or not sp.armed:
                return None
            return dict(time_boot_ms=tb, coordinate_frame=1, type_mask=0b0000_1101_1111_1000, x=sp.pos_ned_m[0],
                        y=sp.pos_ned_m[1], z=sp.pos_ned_m[2], vx=0, vy=0, vz=0, afx=0, afy=0, afz=0, yaw=sp.yaw_rad,
                        yaw_rate=0)
        if name == "DISTANCE_SENSOR":
            m = self._last_range
            if m is None or self.t_us - self._t_range_rx_us > SENSOR_STALE_US:  # like PX4: only fresh readings
                return None
            return dict(time_boot_ms=tb, min_distance=m.min_distance, max_distance=m.max_distance,
                        current_distance=m.current_distance, type=m.type, id=0,
                        orientation=MAV_SENSOR_ROTATION_PITCH_270, covariance=m.covariance,
                        signal_quality=getattr(m, "signal_quality", 0))
        if name == "OPTICAL_FLOW_RAD":
            m = self._last_flow
            if m is None or self.t_us - self._t_flow_rx_us > SENSOR_STALE_US:
                return None
            return dict(time_usec=self.t_us, sensor_id=0, integration_time_us=m.integration_time_us,
                        integrated_x=m.integrated_x, integrated_y=m.integrated_y, integrated_xgyro=m.integrated_xgyro,
                        integrated_ygyro=m.integrated_ygyro, integrated_zgyro=m.integrated_zgyro,
                        temperature=m.temperature, quality=m.quality, time_delta_distance_us=0,
                        distance=float(e.dist_bottom_m))
        if name == "ALTITUDE":
            z = float(e.pos_ned_m[2])
            return dict(time_usec=self.t_us, altitude_monotonic=-z, altitude_amsl=-z, altitude_local=-z,
                        altitude_relative=-z, altitude_terrain=float("nan"), bottom_clearance=-z)
        if name == "AUTOPILOT_VERSION":
            return dict(capabilities=CAPABILITIES, flight_sw_version=PX4_SW_VERSION, middleware_sw_version=PX4_SW_VERSION,
                        os_sw_version=0, board_version=0, flight_custom_version=[0] * 8,
                        middleware_custom_version=[0] * 8, os_custom_version=[0] * 8, vendor_id=0, product_id=0,
                        uid=1000 + self.cfg.instance, uid2=[0] * 18)
        return None

    # ------------------------------------------------------------------ ULog
    def _start_flight_log(self) -> None:
        now = _dt.datetime.now(_dt.timezone.utc)
        d = self.log_root / now.strftime("%Y-%m-%d")
        base = now.strftime("%H_%M_%S")
        path = d / f"{base}.ulg"
        k = 1
        while path.exists() or path.with_suffix(".ulg.tmp").exists():
            path = d / f"{base}_{k}.ulg"
            k += 1
        enc = ULogEncoder()
        fl = _FlightLog(path, enc)
        info = {
            "sys_name": "PX4", "ver_hw": "SITL_TRICOPTER_REFERENCE", "ver_sw": "tricopter-gcs reference vehicle",
            "ver_sw_release": PX4_SW_VERSION, "sys_os_name": "Linux", "sys_mcu": "sitl_bridge.vehicle",
            "sys_uuid": f"tricopter-sitl-{self.cfg.instance}", "time_ref_utc": 0,
            "gain_set": self.gains.name,
        }
        params = [(p.name, p.value, p.type == ParamType.INT32) for p in self.param_server.params().values()]
        fl.write(enc.header(self.t_us, info, params))
        for topic in enc.formats:
            fl.write(enc.subscribe(topic))
        self._flight = fl
        self._log_counter = 0
        fl.write(enc.logging(6, self.t_us, f"[logger] {path.relative_to(self.rootfs)}"))

    def _end_flight_log(self) -> None:
        if self._flight is None:
            return
        fl = self._flight
        self._log_status()  # the state the log ends in (disarmed after a landing), as PX4's last sample
        self._flight = None
        path = fl.close()
        self.completed_logs.append(path)
        log.info("flight log %s (%d bytes)", path, path.stat().st_size)

    def _log_step(self, e: Any, sp: Any, out: Any, controls: list[float]) -> None:
        fl = self._flight
        enc = fl.enc
        t = self.t_us
        k = self._log_counter
        self._log_counter += 1
        w = fl.write
        m = self._last_sensor
        raw = out.raw
        # 250 Hz: sensor_combined; 50 Hz (PX4's default 20 ms interval) everything else
        w(enc.data("sensor_combined", t, (m.xgyro, m.ygyro, m.zgyro), 4000, 0, (m.xacc, m.yacc, m.zacc), 4000,
                   0, 0, 0, 0))
        if k % 5 == 0:
            w(enc.data("vehicle_angular_velocity", t, t, e.rates_frd_rad_s, e.rates_derivative_rad_s2))
            w(enc.data("vehicle_rates_setpoint", t, raw[12], raw[13], raw[14], out.thrust_norm_frd, False))
            w(enc.data("vehicle_torque_setpoint", t, t, out.torque_norm_frd))
            w(enc.data("vehicle_thrust_setpoint", t, t, out.thrust_norm_frd))
            motors = [float(c) for c in self._motor_cmd] + [float("nan")] * 9
            if not self.commander.armed:
                motors[:3] = [float("nan")] * 3
            w(enc.data("actuator_motors", t, t, 0, motors))
            w(enc.data("actuator_servos", t, t, [float(self._servo_cmd)] + [float("nan")] * 7))
            w(enc.data("tricopter_cascade", t, raw[0], raw[1], raw[2], raw[3], raw[4:7], raw[7], bool(raw[8] > 0.5),
                       raw[9], raw[10], raw[11], raw[12], raw[13], raw[14], raw[15], raw[16], self.fc.st[0],
                       bool(sp.freeze_integrators)))
            w(enc.data("vehicle_attitude", t, t, e.q, (0.0, 0.0, 0.0, 0.0), 0))
            qd = quat_from_euler(raw[9], raw[10], raw[11])
            w(enc.data("vehicle_attitude_setpoint", t, raw[9], raw[10], raw[11], 0.0, qd, out.thrust_norm_frd, False))
            p, v, a = e.pos_ned_m, e.vel_ned_m_s, e.acc_ned_m_s2
            w(enc.data("vehicle_local_position", t, t, e.xy_valid, e.z_valid, e.xy_valid, e.z_valid, p[0], p[1],
                       p[2], v[0], v[1], v[2], a[0], a[1], a[2], e.euler_rad[2], -p[2], e.range_healthy, 0.1, 0.05,
                       0.1, 0.05, not e.flow_healthy, 0.15 if e.flow_healthy else float("nan"), 1.0, 0.08, 5.0))
            w(enc.data("vehicle_local_position_setpoint", t, sp.pos_ned_m[0], sp.pos_ned_m[1], sp.pos_ned_m[2],
                       raw[15], raw[16], float("nan"), (float("nan"),) * 3, out.thrust_norm_frd, sp.yaw_rad, 0.0))
        # 10 Hz, and at once when arming, mode, failsafe or land state change (PX4 publishes vehicle_status on
        # every change, so a log never misses a disarm or a mode switch between two periodic samples)
        if k % 25 == 0 or self._status_key() != fl.status_key:
            self._log_status()

    def _status_key(self) -> tuple:
        c = self.commander
        return (c.armed, self._nav_state(), bool(c.failsafe_reason), c.landed_state)

    def _nav_state(self) -> int:
        c = self.commander
        return _NAV_STATE.get((c.main_mode, c.sub_mode if c.main_mode == MainMode.AUTO else SubMode.NONE), 0)

    def _log_status(self) -> None:
        """vehicle_status and vehicle_land_detected now, with PX4 v1.16's enum values."""
        fl = self._flight
        enc = fl.enc
        t = self.t_us
        c = self.commander
        ls = c.landed_state
        nav = self._nav_state()
        fl.write(enc.data("vehicle_status", t, int(c._t_armed * 1e6) if c.armed else 0, 0,
                          ARMING_STATE_ARMED if c.armed else ARMING_STATE_DISARMED, 0, 0, nav, nav,
                          VEHICLE_TYPE_ROTARY_WING, bool(c.failsafe_reason), MAV_TYPE_TRICOPTER, self.cfg.system_id,
                          self.cfg.component_id, False, True, not c.preflight_failures()))
        fl.write(enc.data("vehicle_land_detected", t, False, ls == LandedState.ON_GROUND, ls == LandedState.ON_GROUND,
                          ls == LandedState.ON_GROUND, False, ls == LandedState.LANDING))
        fl.status_key = self._status_key()

    def _log_flow(self, m: Any) -> None:
        fl = self._flight
        t = self.t_us
        fl.write(fl.enc.data("vehicle_optical_flow", t, t, 0, (m.integrated_x, m.integrated_y),
                             (m.integrated_xgyro, m.integrated_ygyro, m.integrated_zgyro),
                             float(m.distance), int(m.integration_time_us), int(m.quality), 8.0, 0.08, 5.0))

    def _log_range(self, m: Any) -> None:
        fl = self._flight
        t = self.t_us
        fl.write(fl.enc.data("distance_sensor", t, 0, m.min_distance * 0.01, m.max_distance * 0.01,
                             m.current_distance * 0.01, (m.covariance * 1e-4) if m.covariance != 255 else 0.0,
                             int(getattr(m, "signal_quality", 0)) - 1 if getattr(m, "signal_quality", 0) == 0 else
                             int(getattr(m, "signal_quality", 0)), int(m.type), 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                             MAV_SENSOR_ROTATION_PITCH_270))
