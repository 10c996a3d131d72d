"""The reference vehicle process: PX4 SITL's interfaces around the paper's controller.

One single-threaded loop (PX4's lockstep semantics: nothing advances without sensor messages):

- toward the simulator: :class:`~sitl_bridge.vehicle.sim_link.SimLink`, a TCP client of
  ``127.0.0.1:4560+instance`` like PX4's ``simulator_mavlink``; the first :data:`BOOT_SENSOR_COUNT`
  HIL_SENSOR get no reply; then exactly one HIL_ACTUATOR_CONTROLS per HIL_SENSOR with the same
  ``time_usec``, all controls 0 while disarmed, motors in [0, 1], the tilt servo in [-1, 1], on the
  channels of the output functions;
- toward ground tools: the two UDP links of :mod:`sitl_bridge.vehicle.gcs`, routed by
  :class:`~sitl_bridge.vehicle.gcs_router.GcsRouter` (parameters, commands, offboard set-points, the log
  protocol), with the streams of :mod:`sitl_bridge.vehicle.telemetry`;
- a ULog file per armed flight (:mod:`sitl_bridge.vehicle.flight_log`) and the parameters in
  ``<rootfs>/parameters.params`` (:mod:`sitl_bridge.vehicle.params`: saved atomically on change, loaded at
  start, like PX4's ``parameters.bson``).

This module is the step pipeline: each HIL_SENSOR feeds the estimator, steps the commander, the battery
and the controller, sends the actuator reply, logs, streams telemetry and polls the ground links. The
vehicle's clock is the IMU ``time_usec`` of HIL_SENSOR.
"""
from __future__ import annotations

import logging
import select
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from sitl_bridge.hil_codec import BARO_BITS, MAG_BITS, MAV_SENSOR_ROTATION_PITCH_270
from sitl_bridge.rootfs import default_rootfs
from sitl_bridge.vehicle.battery import SimBattery
from sitl_bridge.vehicle.commander import Commander, LandedState
from sitl_bridge.vehicle.controller import IDLE_MOTOR_COMMAND, FlightController
from sitl_bridge.vehicle.estimator import Estimator, EstimatorConfig
from sitl_bridge.vehicle.flight_log import FlightRecorder
from sitl_bridge.vehicle.gcs import API_BIND_BASE, API_REMOTE_BASE, GCS_BIND_BASE, GCS_REMOTE_BASE, GcsLink
from sitl_bridge.vehicle.gcs_router import GcsRouter
from sitl_bridge.vehicle.log_server import LogServer
from sitl_bridge.vehicle.params import (
    PARAMS_FILE, actuator_map_of, apply_estimator_params, boot_param_server, resolve_gains, save_params,
    vehicle_params,
)
from sitl_bridge.vehicle.sim_link import SIM_BASE_PORT, SimLink, hil_state_ned
from sitl_bridge.vehicle.telemetry import send_due_streams
from tricopter_gcs.constants import G0_M_S2
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.link.param_wire import ParamCodec
from tricopter_gcs.px4.params import PX4Param

__all__ = ["VehicleConfig", "ReferenceVehicle", "BOOT_SENSOR_COUNT"]

log = logging.getLogger(__name__)

BOOT_SENSOR_COUNT = 14
#: the ground links are read every this many lockstep steps (20 ms of vehicle time at 250 Hz)
LINK_POLL_STEPS = 5
#: the ready callback is tried every this many steps (10 Hz)
READY_CHECK_STEPS = 25
#: changed parameters are saved at most this often (vehicle time, disarmed only)
PARAMS_SAVE_INTERVAL_S = 0.3


@dataclass
class VehicleConfig:
    instance: int = 0
    bridge_host: str = "127.0.0.1"
    bridge_port: int | None = None       # default 4560 + instance
    gains: str | None = None             # "tuned" (default), "paper" or a file
    vehicle: str | None = None           # vehicle TOML (default: the paper's)
    rootfs: Path | None = None           # parameters + logs (default: sitl_bridge.rootfs.default_rootfs)
    ground_truth: bool = False           # fly on HIL_STATE_QUATERNION instead of the estimator
    connect_timeout_s: float | None = None  # None: retry forever (PX4 does)
    system_id: int = 1
    component_id: int = 1
    gcs_bind_port: int | None = None     # defaults: PX4 SITL's ports + instance
    gcs_remote_port: int | None = None
    api_bind_port: int | None = None
    api_remote_port: int | None = None
    #: values set when the vehicle starts, on top of the saved ones (a reboot keeps what is stored), e.g. the
    #: generated px4_params/*.params, so the vehicle and a bridge started with the same file agree
    initial_params: Mapping[str, PX4Param] | None = None
    #: called once, when the pre-arm checks first pass (``sitl up`` prints its ready line)
    on_ready: Callable[[], None] | None = None

    def resolved_rootfs(self) -> Path:
        """``rootfs``, or the reference vehicle's per-user default for this instance."""
        return Path(self.rootfs) if self.rootfs is not None else default_rootfs("reference", self.instance)


class ReferenceVehicle:
    """Create, then :meth:`run` (blocks until :meth:`stop` or the simulator disconnects)."""

    def __init__(self, config: VehicleConfig | None = None) -> None:
        self.cfg = c = config or VehicleConfig()
        self.vehicle = load_vehicle(c.vehicle)
        self.gains = resolve_gains(c.gains)
        self.rootfs = c.resolved_rootfs()
        self.rootfs.mkdir(parents=True, exist_ok=True)
        self.params_path = self.rootfs / PARAMS_FILE
        i = c.instance
        self.sim = SimLink(c.bridge_host, c.bridge_port if c.bridge_port is not None else SIM_BASE_PORT + i,
                           MavCodec(c.system_id, c.component_id), on_sensor=self._sensor, on_flow=self._flow,
                           on_message=self._sim_message)
        self.links = [
            GcsLink("gcs", c.gcs_bind_port or GCS_BIND_BASE + i, c.gcs_remote_port or GCS_REMOTE_BASE + i,
                    ParamCodec(c.system_id, c.component_id)),
            GcsLink("api", c.api_bind_port or API_BIND_BASE + i, c.api_remote_port or API_REMOTE_BASE + i,
                    ParamCodec(c.system_id, c.component_id)),
        ]
        self.recorder = FlightRecorder(self.rootfs, i, c.system_id, c.component_id)
        self.router = GcsRouter(self, LogServer(self.recorder.log_root))
        self._stop = False
        self.origin: tuple[int, int, int] | None = None  # SET_GPS_GLOBAL_ORIGIN (lat, lon degE7, alt mm)
        #: the 16 HIL_ACTUATOR_CONTROLS values last sent (channel order = the output functions)
        self.controls: list[float] = [0.0] * 16
        self.on_step: Callable[["ReferenceVehicle"], None] | None = None
        self._boot()

    @property
    def sim_port(self) -> int:
        return self.sim.port

    @property
    def completed_logs(self) -> list[Path]:
        return self.recorder.completed

    # ------------------------------------------------------------------ boot / reboot
    def _boot(self, first: bool = True) -> None:
        # the start-up values go in at the first boot only: a reboot comes up on what was stored, as PX4 does
        # in `sitl up --autopilot px4` (configured once, then its parameters.bson) and on a Pixhawk
        self.param_server = boot_param_server(vehicle_params(self.vehicle, self.gains), self.params_path,
                                              self.cfg.initial_params if first else None, self.cfg.system_id,
                                              self.cfg.component_id, on_change=self._param_changed)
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
        #: the simulator's last flow and range messages and when they came (vehicle time), for telemetry
        self.last_flow: Any = None
        self.last_range: Any = None
        self.t_flow_rx_us = self.t_range_rx_us = 0
        self._last_sensor: Any = None
        self._motor_cmd, self._servo_cmd = [0.0, 0.0, 0.0], 0.0
        #: the commander's last set-point
        self.setpoint: Any = None
        self.steps = 0
        self.actuator_replies = 0

    def _apply_params(self) -> None:
        self.fc.set_gains(self.param)
        apply_estimator_params(self.estimator.cfg, self.param_server)
        self.actuators = actuator_map_of(self.vehicle, self.param_server)
        self.sim.ground_truth = self.cfg.ground_truth or int(self.param("TRI_USE_GT")) == 1

    def _warm_up(self) -> None:
        """Run the estimator and the controller once on throw-away instances, before the simulator is
        connected: the first call of each compiled (numba) kernel loads it from the cache, which on a busy
        machine can take longer than the bridge's actuator timeout if it is paid at the first take-off."""
        est = Estimator(EstimatorConfig())
        for k in (1, 2):
            est.imu(0.004 * k, np.array([0.0, 0.0, -G0_M_S2]), np.zeros(3))
        fc = FlightController(self.vehicle, self.gains)
        fc.reset()
        fc.update(est.est.meas12(), np.zeros(3), 0.0, 0.004, True)

    def _param_changed(self, prm: PX4Param) -> None:
        self._params_dirty = True
        try:
            self._apply_params()
        except (ValueError, KeyError) as exc:
            log.warning("parameter %s not applied: %s", prm.name, exc)
        if self.recorder.flight is not None:
            self.recorder.log_param_change(prm)

    def save_params(self) -> None:
        save_params(self.param_server, self.params_path)
        self._params_dirty = False

    def _reboot(self) -> None:
        log.info("rebooting")
        self.end_flight_log()
        if self._params_dirty:
            self.save_params()
        self._boot(first=False)

    # ------------------------------------------------------------------ flight logs
    def start_flight_log(self) -> None:
        self.recorder.start(self.t_us, self.gains.name, list(self.param_server.params().values()))

    def end_flight_log(self) -> None:
        self.recorder.end(self.t_us, self.commander)

    def follow_arming(self) -> None:
        """A log opens on arming and closes on disarming."""
        if self.commander.armed and self.recorder.flight is None:
            self.start_flight_log()
        elif not self.commander.armed and self.recorder.flight is not None:
            self.end_flight_log()

    # ------------------------------------------------------------------ sockets
    def open(self) -> None:
        for l in self.links:
            l.open()

    def connect_simulator(self) -> None:
        self.sim.connect(self.cfg.connect_timeout_s, stopped=lambda: self._stop)

    def close(self) -> None:
        self.end_flight_log()
        if self._params_dirty:
            self.save_params()
        self.router.logs.close()
        for l in self.links:
            l.close()
        self.sim.close()

    def stop(self) -> None:
        self._stop = True

    # ------------------------------------------------------------------ main loop
    def run(self, max_wall_s: float | None = None) -> None:
        """Open the links, connect to the simulator and serve until :meth:`stop`, a simulator disconnect
        or ``max_wall_s``."""
        if self.links[0].sock is None:
            self.open()
        if self.sim.sock is None:
            self.connect_simulator()
        if self.sim.sock is None:
            return
        t_end = None if max_wall_s is None else time.monotonic() + max_wall_s
        logs = self.router.logs
        socks = [self.sim.sock] + [l.sock for l in self.links]
        while not self._stop:
            if t_end is not None and time.monotonic() > t_end:
                break
            timeout = 0.0 if logs.busy else 0.05
            r, _, _ = select.select(socks, [], [], timeout)
            if self.sim.sock in r:
                if not self.sim.read():
                    log.warning("simulator disconnected")
                    break
            else:
                self.router.service()
            self.router.pump_logs()

    # ------------------------------------------------------------------ simulator side
    def _sim_message(self, m: Any) -> None:
        t = m.get_type()
        if t == "DISTANCE_SENSOR":
            if int(m.orientation) != MAV_SENSOR_ROTATION_PITCH_270:
                return
            self.last_range = m
            self.t_range_rx_us = self.t_us
            if self.commander.range_failure_injected:
                return
            d = m.current_distance * 0.01
            self.estimator.range(self.t_us * 1e-6, d, m.min_distance * 0.01, m.max_distance * 0.01,
                                 valid=int(getattr(m, "signal_quality", 0)) != 1)
            if self.recorder.flight is not None:
                self.recorder.log_range(self.t_us, m)
        elif t == "HIL_STATE_QUATERNION":
            self._hil_state = m

    def _flow(self, m: Any) -> None:
        self.last_flow = m
        self.t_flow_rx_us = self.t_us
        if self.commander.flow_failure_injected:
            return
        e = self.estimator
        e.cfg.flow_min_quality = int(self.param("EKF2_OF_QMIN_GND")) if self._on_ground() \
            else int(self.param("EKF2_OF_QMIN"))
        gx, gy = float(m.integrated_xgyro), float(m.integrated_ygyro)
        e.flow(self.t_us * 1e-6, m.integration_time_us * 1e-6, (m.integrated_x, m.integrated_y),
               (gx, gy), int(m.quality), float(m.distance) if m.distance >= 0 else None)
        if self.recorder.flight is not None:
            self.recorder.log_flow(self.t_us, m)

    def _on_ground(self) -> bool:
        return self.commander.landed_state == LandedState.ON_GROUND or not self.commander.armed

    def _sensor(self, m: Any) -> None:
        """One lockstep step, on the HIL_SENSOR of IMU 0."""
        self.n_sensor += 1
        t_us = int(m.time_usec)
        if self._t0_us is None:
            self._t0_us = t_us
        self.t_us = t_us
        t_s = t_us * 1e-6
        est = self.estimator
        fu = int(m.fields_updated)
        self._last_sensor = m
        if (fu & MAG_BITS) == MAG_BITS:
            est.mag(t_s, (m.xmag, m.ymag, m.zmag))
        if (fu & BARO_BITS) == BARO_BITS:
            est.baro(t_s, float(m.pressure_alt))
        est.range_fault_injected = self.commander.range_failure_injected
        est.flow_fault_injected = self.commander.flow_failure_injected
        est.on_ground = self._on_ground()
        est.imu(t_s, (m.xacc, m.yacc, m.zacc), (m.xgyro, m.ygyro, m.zgyro))
        if self.sim.ground_truth and self._hil_state is not None:
            self._apply_ground_truth(t_s)
        if self.n_sensor <= BOOT_SENSOR_COUNT:
            self.router.service()
            return  # booting: no reply, like PX4
        dt = 0.004 if self._last_imu_us is None else max(1e-4, (t_us - self._last_imu_us) * 1e-6)
        self._last_imu_us = t_us
        was_armed = self.commander.armed
        e = self.estimate()
        if self.cfg.on_ready is not None and self.steps % READY_CHECK_STEPS == 0 \
                and not self.commander.preflight_failures():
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
        self.setpoint = sp
        motor_cmd, servo_cmd = self._actuator_commands(out)
        # channel order = the output functions (PWM_MAIN_FUNCn), as PX4's pwm_out_sim fills controls[]
        amap = self.actuators.config
        controls = [0.0] * 16
        for k, ch in enumerate(amap.motor_channels):
            controls[ch] = motor_cmd[k]
        controls[amap.servo_channel] = servo_cmd
        self.controls = controls
        self._motor_cmd, self._servo_cmd = motor_cmd, servo_cmd
        self.sim.send_actuators(t_us, controls, self.commander.armed)
        self.actuator_replies += 1
        self.steps += 1
        self._log_step(was_armed, e, sp, out)
        for sev, text in self.commander.pop_statustexts():
            self.router.statustext(sev, text)
        self.param_server.armed = self.commander.armed
        send_due_streams(self, self.links, e)
        if self.steps % LINK_POLL_STEPS == 0:
            self.router.service()
        if self._params_dirty and not self.commander.armed and t_s - self._t_params_save > PARAMS_SAVE_INTERVAL_S:
            self._t_params_save = t_s
            self.save_params()
        if self.commander.reboot_requested:
            self._reboot()
        if self.on_step is not None:
            self.on_step(self)

    def _actuator_commands(self, out: Any) -> tuple[list[float], float]:
        """(motor commands [0, 1], servo command [-1, 1]) of the controller's output: 0 while disarmed, idle
        while armed with the controller not running."""
        if not self.commander.armed:
            return [0.0, 0.0, 0.0], 0.0
        if not out.running:
            return [IDLE_MOTOR_COMMAND] * 3, 0.0
        w = out.raw[4:7]
        return ([self.actuators.motor_command(float(w[k])) for k in range(3)],
                self.actuators.servo_command(float(out.raw[7])))

    def _log_step(self, was_armed: bool, e: Any, sp: Any, out: Any) -> None:
        """The flight log per armed flight: opened on arming, this step's records, closed on disarming."""
        rec = self.recorder
        if self.commander.armed and rec.flight is None:
            self.start_flight_log()
        if rec.flight is not None:
            rec.log_step(self.t_us, self._last_sensor, e, sp, out, self._motor_cmd, self._servo_cmd, self.fc.st[0],
                         self.commander)
            b = self.battery
            if b.enabled:  # as PX4 SITL: no battery simulator, no battery_status
                rec.log_battery(self.t_us, b.voltage_v, b.remaining, b.cells, b.warning(self.param))
        if was_armed and not self.commander.armed:
            self.end_flight_log()

    def estimate(self) -> Any:
        """The current estimate (z = 0 with the vehicle standing on the ground, EKF2_MIN_RNG)."""
        return self.estimator.est

    def _apply_ground_truth(self, t_s: float) -> None:
        h = self._hil_state
        if self._gt_home is None:
            self._gt_home = (h.lat * 1e-7, h.lon * 1e-7, h.alt * 1e-3)
        self.estimator.set_ground_truth(t_s, *hil_state_ned(h, self._gt_home))

    def time_boot_ms(self) -> int:
        return int((self.t_us - (self._t0_us or 0)) / 1000) & 0xFFFFFFFF
