"""The lockstep simulator server: the tricopter plant behind PX4's simulator protocol (SITL and HITL).

SITL: PX4's ``simulator_mavlink`` is a TCP *client* of port 4560 + instance; this bridge is the server.
HITL: a Pixhawk with SYS_HITL=1 exchanges the same HIL messages over its USB serial port.

Protocol, as PX4 does it (``SimulatorMavlink.cpp``; docs/px4-facts.md C):

1. On connect PX4 sends one HEARTBEAT (type 0, autopilot 12) and a COMMAND_LONG SET_MESSAGE_INTERVAL for
   HIL_STATE_QUATERNION (5000 us). Nothing in PX4 advances without HIL_SENSOR: its clock *is* the
   ``time_usec`` of the IMU with id 0.
2. PX4 does not answer the first ~14 HIL_SENSOR (boot). The bridge therefore *free-wheels*: it sends
   sensors paced by the wall clock (``period / speed``) with the plant advancing on the last commands
   (zero: on the ground) until the first HIL_ACTUATOR_CONTROLS arrives.
3. Lockstep: PX4 answers each HIL_SENSOR with exactly one HIL_ACTUATOR_CONTROLS carrying the same
   ``time_usec``. The bridge applies the controls, advances the plant by one sensor period and sends the
   sensors of the new time. A reply to an older sensor (sent while free-wheeling) only updates the
   commands and ends the free-wheeling: the step waits for the reply to the newest sensor (a busy
   autopilot that answers slower than the free-wheeling pace still gets lockstep).
4. If no HIL_ACTUATOR_CONTROLS comes for ``actuator_timeout_s`` the bridge logs "no HIL_ACTUATOR_CONTROLS
   for 2 s: ..." and free-wheels again (PX4 freezes without sensors; it resumes cleanly).
5. PX4 never reconnects: when the client goes away, the bridge resets the vehicle to the ground and
   accepts the next connection (the next PX4 process) without a restart.

Modes: ``speed=None`` runs lockstep as fast as both sides can; ``speed=1.0`` paces the sensors to the wall
clock (real time; ``speed=k`` is k times real time, to match ``PX4_SIM_SPEED_FACTOR``). HITL over a
serial port is always real time and not lockstep (PX4 stamps HITL data with its own clock); the bridge
sends a HEARTBEAT every second so that PX4 starts MAVLink on USB, and the ``flags`` field of
HIL_ACTUATOR_CONTROLS is PX4's motor-channel bitmask there.

The bridge is composed of: :mod:`~sitl_bridge.bridge_config` (options, faults), :mod:`~sitl_bridge.bridge_stats`
(counters), :mod:`~sitl_bridge.transport` (TCP and serial), :mod:`~sitl_bridge.session` (one connection: the
protocol above), :mod:`~sitl_bridge.truth_log` (the ground-truth CSV) and :mod:`~sitl_bridge.control_channel`
(fault specs over UDP at run time). Tests and fault scripts act at every step through :meth:`Bridge.on_step`.

Use from Python::

    bridge = Bridge(load_vehicle(), BridgeConfig(port=0))   # port 0: the OS picks one (tests)
    handle = bridge.run_in_thread()                          # listens before returning
    ... connect PX4 (or the reference vehicle) to handle.port ...
    bridge.set_faults(motor_failed=3)

    @bridge.on_step                                          # a fault script: runs before every step
    def fail_rear_motor(t_s, plant):
        if t_s >= 5.0 and bridge.faults.motor_failed is None:
            bridge.set_faults(motor_failed=3)

    handle.stop()
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from sitl_bridge import control_channel
from sitl_bridge.bridge_config import DEFAULT_PORT, BridgeConfig, FaultConfig, SpawnState, parse_faults
from sitl_bridge.bridge_stats import BridgeStats
from sitl_bridge.plant import Plant, PlantConfig, PlantState
from sitl_bridge.sensors import SensorSuite
from sitl_bridge.session import NO_ACTUATORS_HINT, POLL_S, Session
from sitl_bridge.transport import Closed, SerialTransport, TcpTransport, close_quietly
from tricopter_gcs.errors import LinkError
from tricopter_gcs.model.frames import quat_to_euler
from tricopter_gcs.model.vehicle import TricopterParams

# the configuration types are re-exported: a Bridge is built from them
__all__ = [
    "DEFAULT_PORT",
    "FaultConfig",
    "SpawnState",
    "BridgeConfig",
    "BridgeStats",
    "Bridge",
    "BridgeThread",
    "StepHook",
    "parse_faults",
    "NO_ACTUATORS_HINT",
]

log = logging.getLogger(__name__)

#: called before every simulation step with the simulation time (s) and the plant, not yet advanced
StepHook = Callable[[float, Plant], None]

_kernels_warm = False


def _warm_up_kernels(vehicle: TricopterParams, config: PlantConfig) -> None:
    """Step a throw-away plant once, on the ground, before the bridge listens (once a process): the first
    call of the compiled (numba) plant kernel compiles it or loads it from the cache, which on a fresh
    checkout takes longer than a client waits for the first lockstep step."""
    global _kernels_warm
    if _kernels_warm:
        return
    plant = Plant(vehicle, config)
    plant.step(0.004)
    plant.snapshot()
    quat_to_euler(plant.x[6:10])
    _kernels_warm = True


class Bridge:
    """The simulator server. One plant, one sensor suite, one autopilot connection at a time.

    Parameters
    ----------
    vehicle : TricopterParams
        The vehicle (``tricopter_gcs.io.load_vehicle(...)``).
    config : BridgeConfig
    """

    def __init__(self, vehicle: TricopterParams, config: BridgeConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = (config or BridgeConfig()).validate()
        c = self.config
        self.plant = Plant(vehicle, c.plant)
        _warm_up_kernels(vehicle, c.plant)
        self.sensors = SensorSuite(c.sensors, seed=c.seed)
        #: :data:`StepHook` callables run on the bridge thread before every step (see :meth:`on_step`)
        self.step_hooks: list[StepHook] = []
        self._lock = threading.Lock()
        self._stats = BridgeStats()
        self._faults = c.faults
        self._faults_dirty = True
        self._listener: socket.socket | None = None
        self._port: int | None = None
        self._control = control_channel.ControlChannel(self, c.host, c.control_port or 0)
        self._listening = threading.Event()
        self._session_started = threading.Event()
        self._truth_raw: tuple = ()
        self._store_truth()

    # ------------------------------------------------------------------ public API
    @property
    def port(self) -> int | None:
        """The TCP port actually listened on (after :meth:`listen`), or None."""
        return self._port

    def listen(self) -> int:
        """Bind and listen (idempotent). Returns the port. Raises OSError if the port is taken."""
        if self._listener is None:
            c = self.config
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((c.host, c.listen_port))
            except OSError:
                s.close()
                raise
            s.listen(1)
            s.setblocking(False)
            self._listener = s
            self._port = s.getsockname()[1]
            self._listening.set()
        return self._port  # type: ignore[return-value]

    def close(self) -> None:
        self._control.close()
        close_quietly(self._listener)
        self._listener = None

    def serve(self, stop_event: threading.Event | None = None) -> BridgeStats:
        """Serve sessions until ``stop_event`` is set, ``max_sessions`` are done or the accept timeout
        passes. Blocks; returns the final stats."""
        stop = stop_event or threading.Event()
        control = self.config.control_port is not None
        if control:
            self._control.start()
        try:
            if self.config.serial_device:
                self._serve_serial(stop)
            else:
                self._serve_tcp(stop)
        finally:
            if control:
                self._control.stop()
            self.close()
        return self.stats()

    def on_step(self, hook: StepHook) -> StepHook:
        """Call ``hook(t_s, plant)`` on the bridge thread before every simulation step (lockstep,
        free-wheeling and HITL), before the faults are applied: faults it sets act on that step. A hook may
        block (the simulation waits, the autopilot with it, in lockstep); an exception in it ends
        :meth:`serve`. Returns ``hook`` (usable as a decorator); remove it from :attr:`step_hooks`."""
        self.step_hooks.append(hook)
        return hook

    # ------------------------------------------------------------------ control channel
    @property
    def control_port(self) -> int | None:
        """The UDP port of the control channel (after :meth:`open_control`), or None."""
        return self._control.port

    def open_control(self) -> int:
        """Bind the control channel's UDP socket (idempotent); see :mod:`sitl_bridge.control_channel`."""
        return self._control.open()

    def control_command(self, text: str) -> dict[str, Any]:
        """Execute one control-channel command (also usable directly); returns the reply object."""
        return control_channel.execute(self, text)

    def run_in_thread(self, listen_timeout_s: float = 5.0) -> "BridgeThread":
        """Start :meth:`serve` in a daemon thread; returns once the bridge listens (TCP) or has started
        (serial)."""
        if not self.config.serial_device:
            self.listen()
        if self.config.control_port is not None:
            self.open_control()
        handle = BridgeThread(self)
        handle.start()
        if self.config.serial_device and not self._listening.wait(listen_timeout_s):
            raise TimeoutError(f"bridge did not start within {listen_timeout_s} s")
        return handle

    def set_faults(self, faults: FaultConfig | None = None, **changes: Any) -> FaultConfig:
        """Change the injected faults (thread-safe; takes effect at the next step). Either a whole
        :class:`FaultConfig` or field changes, e.g. ``set_faults(motor_failed=3)``."""
        with self._lock:
            new = (faults or self._faults)
            new = replace(new, **changes).validate()
            self._faults = new
            self._faults_dirty = True
        log.info("faults set: %s", new)
        return new

    @property
    def faults(self) -> FaultConfig:
        return self._faults

    def stats(self) -> BridgeStats:
        with self._lock:
            return self._stats.copy()

    def truth(self) -> PlantState:
        """The latest ground truth (thread-safe snapshot)."""
        t_s, v, landed, feet = self._truth_raw
        x, act, sf, acc = v[0:13], v[13:17], v[17:20], v[20:23]
        return PlantState(t_s=t_s, pos_ned_m=x[0:3].copy(), vel_ned_m_s=x[3:6].copy(), q_frd_to_ned=x[6:10].copy(),
                          rates_frd_rad_s=x[10:13].copy(), euler_rad=quat_to_euler(x[6:10]),
                          omega_rad_s=act[:3].copy(), alpha_rad=float(act[3]), specific_force_frd_m_s2=sf,
                          accel_ned_m_s2=acc, landed=landed, feet_in_contact=feet, foot_normal_forces_n=v[23:])

    def wait_session(self, timeout_s: float) -> bool:
        """Wait until an autopilot session has started."""
        return self._session_started.wait(timeout_s)

    # ------------------------------------------------------------------ internals
    def _warn(self, msg: str) -> None:
        log.warning(msg)
        with self._lock:
            self._stats.last_warning = msg
            self._stats.warnings.append(msg)
            if len(self._stats.warnings) > 100:
                del self._stats.warnings[:50]

    def _before_step(self) -> None:
        """The step hooks, then the faults (if changed): run by :meth:`Session.step` before the plant steps."""
        if self.step_hooks:
            plant = self.plant
            for hook in tuple(self.step_hooks):
                hook(plant.t_s, plant)
        self._apply_faults_if_changed()

    def _apply_faults_if_changed(self) -> None:
        if not self._faults_dirty:
            return
        with self._lock:
            f = self._faults
            self._faults_dirty = False
        self.sensors.flow_dropout = f.flow_dropout
        self.sensors.range_dropout = f.range_dropout
        self.sensors.noise_scale = f.noise_scale
        stuck = None
        if f.servo_stuck:
            if f.servo_stuck_deg is not None:
                stuck = math.radians(f.servo_stuck_deg)
            elif self.plant.servo_stuck_rad is not None:
                stuck = self.plant.servo_stuck_rad
            else:
                stuck = float(self.plant.act[3])
        self.plant.set_faults(motor_failed=f.motor_failed, servo_stuck_rad=stuck)

    def _serve_tcp(self, stop: threading.Event) -> None:
        c = self.config
        port = self.listen()
        log.info("sitl bridge listening on tcp %s:%d", c.host, port)
        started = time.monotonic()
        last_hint = started
        while not stop.is_set():
            if c.max_sessions is not None and self._stats.sessions >= c.max_sessions:
                return
            assert self._listener is not None
            r, _, _ = select.select([self._listener], [], [], POLL_S)
            now = time.monotonic()
            if not r:
                if c.accept_timeout_s is not None and now - started > c.accept_timeout_s:
                    self._warn(f"no autopilot connected to tcp {c.host}:{port} within {c.accept_timeout_s:g} s")
                    return
                if now - last_hint > 30.0:
                    log.info("still waiting for the autopilot on tcp %s:%d", c.host, port)
                    last_hint = now
                continue
            try:
                conn, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                continue
            transport = TcpTransport(conn, f"{addr[0]}:{addr[1]}")
            try:
                self._run_session(transport, stop, lockstep=True)
            finally:
                transport.close()
            started = time.monotonic()

    def _serve_serial(self, stop: threading.Event) -> None:
        c = self.config
        self._listening.set()
        started = time.monotonic()
        while not stop.is_set():
            if c.max_sessions is not None and self._stats.sessions >= c.max_sessions:
                return
            try:
                transport = SerialTransport(c.serial_device, c.baud)  # type: ignore[arg-type]
            except LinkError as exc:  # the device is not there (yet)
                if c.accept_timeout_s is not None and time.monotonic() - started > c.accept_timeout_s:
                    self._warn(str(exc))
                    return
                log.info("waiting for %s", exc)
                stop.wait(1.0)
                continue
            try:
                self._run_session(transport, stop, lockstep=False)
            finally:
                transport.close()
            started = time.monotonic()

    # ------------------------------------------------------------------ one session
    def _run_session(self, tr: TcpTransport | SerialTransport, stop: threading.Event, lockstep: bool) -> None:
        """Reset the vehicle to the spawn state, serve one connection (:class:`Session`), then reset it to
        the ground."""
        c = self.config
        sp = c.spawn
        self.plant.reset(pos_ned_m=sp.pos_ned_m, vel_ned_m_s=sp.vel_ned_m_s, euler_rad=sp.euler_rad,
                         rates_frd_rad_s=sp.rates_frd_rad_s, omega_rad_s=sp.omega_rad_s, alpha_rad=sp.alpha_rad)
        self.plant.servo_stuck_rad = None
        self.sensors.reset(seed=c.seed)
        self._faults_dirty = True
        self._apply_faults_if_changed()
        with self._lock:
            bad_before = self._stats.bad_frames
            self._stats.sessions += 1
            self._stats.lockstep_start_s = -1.0
            self._stats.connected = True
            self._stats.peer = tr.peer
            number = self._stats.sessions
        self._store_truth()
        self._session_started.set()
        log.info("session %d: autopilot connected (%s), vehicle reset to the ground", number, tr.peer)
        session = Session(self, tr, number, bad_before, hitl=not lockstep)
        try:
            session.run(stop)
        except Closed as exc:
            log.info("session %d ended: %s", number, exc)
        finally:
            path = session.close_log()
            if path is not None:
                with self._lock:
                    self._stats.log_files.append(path)
            self.plant.reset()
            with self._lock:
                self._stats.connected = False
                self._stats.armed = False
            self._store_truth()

    def _store_truth(self) -> None:
        p = self.plant
        raw = (p.t_s, np.concatenate((p.x, p.act, p.sf, p.acc, p.foot_normal_forces_n)), p.landed, p.feet_in_contact)
        self._truth_raw = raw  # one reference assignment: atomic for readers


class BridgeThread(threading.Thread):
    """A bridge serving in a daemon thread. ``stop()`` ends it (and closes the listening socket)."""

    def __init__(self, bridge: Bridge) -> None:
        super().__init__(name=f"sitl-bridge-{bridge.port}", daemon=True)
        self.bridge = bridge
        self.stop_event = threading.Event()
        self.result: BridgeStats | None = None
        self.error: BaseException | None = None

    @property
    def port(self) -> int | None:
        return self.bridge.port

    def run(self) -> None:
        try:
            self.result = self.bridge.serve(self.stop_event)
        except BaseException as exc:  # reported to the owner through .error
            self.error = exc
            log.exception("sitl bridge failed")

    def stop(self, timeout_s: float = 5.0) -> BridgeStats:
        self.stop_event.set()
        self.join(timeout_s)
        if self.is_alive():
            raise TimeoutError(f"sitl bridge thread did not stop within {timeout_s} s")
        return self.bridge.stats()
