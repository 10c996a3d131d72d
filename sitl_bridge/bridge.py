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

Use from Python::

    bridge = Bridge(load_vehicle(), BridgeConfig(port=0))   # port 0: the OS picks one (tests)
    handle = bridge.run_in_thread()                          # listens before returning
    ... connect PX4 (or the reference vehicle) to handle.port ...
    bridge.set_faults(motor_failed=3)
    handle.stop()
"""
from __future__ import annotations

import logging
import math
import os
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sitl_bridge import hil_codec
from sitl_bridge.plant import Plant, PlantConfig, PlantState, flight_state, tilt_deg
from sitl_bridge.sensors import SensorConfig, SensorSuite
from tricopter_gcs.link import serial_port
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.model.frames import quat_to_euler
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = [
    "DEFAULT_PORT",
    "FaultConfig",
    "SpawnState",
    "BridgeConfig",
    "BridgeStats",
    "Bridge",
    "BridgeThread",
    "parse_faults",
    "NO_ACTUATORS_HINT",
]

log = logging.getLogger(__name__)

DEFAULT_PORT = 4560
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_ID_HIL_STATE_QUATERNION = 115
#: the hint appended to the "no HIL_ACTUATOR_CONTROLS" warning
NO_ACTUATORS_HINT = "is PX4 running with PX4_SIMULATOR and this port?"
HITL_HINT = "is the Pixhawk running with SYS_HITL=1, and are its HIL_ACT_FUNCn outputs set?"
_POLL_S = 0.1  # longest blocking wait, so that a stop request is seen within this time
_MAX_COST_SAMPLES = 200_000

_CSV_COLUMNS = (
    "t_s,x_m,y_m,z_m,vn_m_s,ve_m_s,vd_m_s,qw,qx,qy,qz,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,"
    "w1_rad_s,w2_rad_s,w3_rad_s,alpha_rad,u_motor1,u_motor2,u_motor3,u_servo,"
    "{feet}feet_in_contact,armed,landed"
)


def _csv_columns(n_feet: int) -> str:
    """The ground-truth header: per foot ``foot<i>_normal_force_n`` (the step's mean normal force, N), then
    how many feet touch, armed, and landed (all feet in contact, at rest: ``PlantState.landed``)."""
    return _CSV_COLUMNS.format(feet="".join(f"foot{i + 1}_normal_force_n," for i in range(n_feet)))


def _csv_row_format(n_feet: int) -> str:
    return ",".join(["%.6f"] + ["%.6f"] * 20 + ["%.5f"] * 4 + ["%.4f"] * n_feet + ["%d", "%d", "%d"]) + "\n"


# ============================================================================================ config
@dataclass(frozen=True)
class FaultConfig:
    """Faults injected into the simulation (set at start or at run time with :meth:`Bridge.set_faults`).

    flow_dropout / range_dropout: the sensor sends nothing. motor_failed: rotor 1, 2 or 3 stops (its
    command is ignored). servo_stuck: the tilt stays where it is when the fault is set (or at
    ``servo_stuck_deg``, model tilt alpha). noise_scale multiplies every sensor noise."""

    flow_dropout: bool = False
    range_dropout: bool = False
    motor_failed: int | None = None
    servo_stuck: bool = False
    servo_stuck_deg: float | None = None
    noise_scale: float = 1.0

    def validate(self) -> "FaultConfig":
        if self.motor_failed is not None and self.motor_failed not in (1, 2, 3):
            raise ValueError(f"motor_failed must be rotor 1, 2 or 3, got {self.motor_failed!r}")
        if not (math.isfinite(self.noise_scale) and self.noise_scale >= 0.0):
            raise ValueError(f"noise_scale must be a finite number >= 0, got {self.noise_scale!r}")
        if self.servo_stuck_deg is not None and not math.isfinite(self.servo_stuck_deg):
            raise ValueError(f"servo_stuck_deg must be finite, got {self.servo_stuck_deg!r}")
        return self


def parse_faults(text: str, base: FaultConfig | None = None) -> FaultConfig:
    """Parse ``"flow_dropout,motor_failed=3,noise_scale=2,servo_stuck_deg=10"`` (comma separated; a bare
    name sets a flag; ``none`` clears everything). Raises ValueError naming the bad item."""
    f = base or FaultConfig()
    changes: dict[str, Any] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if item == "none":
            f, changes = FaultConfig(), {}
            continue
        key, sep, val = item.partition("=")
        key = key.strip()
        if key in ("flow_dropout", "range_dropout", "servo_stuck"):
            if not sep:
                changes[key] = True
            elif val.strip().lower() in ("1", "true", "yes", "on"):
                changes[key] = True
            elif val.strip().lower() in ("0", "false", "no", "off"):
                changes[key] = False
            else:
                raise ValueError(f"fault {key!r}: expected true/false, got {val!r}")
        elif key == "motor_failed":
            try:
                changes[key] = None if val.strip().lower() in ("", "none", "0") else int(val)
            except ValueError:
                raise ValueError(f"fault 'motor_failed': expected 1, 2 or 3, got {val!r}") from None
        elif key in ("noise_scale", "servo_stuck_deg"):
            try:
                changes[key] = float(val)
            except ValueError:
                raise ValueError(f"fault {key!r}: expected a number, got {val!r}") from None
            if key == "servo_stuck_deg":
                changes["servo_stuck"] = True
        else:
            raise ValueError(
                f"unknown fault {key!r} (known: flow_dropout, range_dropout, motor_failed=N, servo_stuck, "
                "servo_stuck_deg=X, noise_scale=K, none)"
            )
    return replace(f, **changes).validate()


@dataclass(frozen=True)
class SpawnState:
    """Where each session starts (default: at rest on the ground). Above the ground it starts airborne
    with these rates and rotor speeds (e.g. a hover trim, for tests)."""

    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rates_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    alpha_rad: float = 0.0


@dataclass(frozen=True)


class BridgeConfig:
    """Options of the bridge. ``port`` is the base port; the bridge listens on ``port + instance``
    (``port=0``: the OS picks a free port, see :attr:`Bridge.port`)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    instance: int = 0
    #: None = lockstep as fast as possible; a number = paced at that multiple of real time
    speed: float | None = None
    #: HITL: serial device (e.g. /dev/ttyACM0) instead of TCP; always real time
    serial_device: str | None = None
    baud: int = 921600
    sensor_period_us: int = 4000
    actuator_timeout_s: float = 2.0
    #: stop serving after this many sessions (None = serve forever)
    max_sessions: int | None = None
    #: stop waiting for an autopilot connection after this long (None = wait until stopped)
    accept_timeout_s: float | None = None
    seed: int = 0
    #: ground-truth CSV of every session (session k > 1 gets a ``_k`` suffix); None = no log
    log_path: str | None = None
    faults: FaultConfig = field(default_factory=FaultConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    spawn: SpawnState = field(default_factory=SpawnState)
    #: HIL_STATE_QUATERNION interval until the autopilot asks for another (0 = off)
    ground_truth_interval_us: int = 5000
    #: MAVLink ids the simulator sends with
    source_system: int = 1
    source_component: int = 51
    #: wall-clock pace of the free-wheeling phase, as a multiple of real time (None: same as ``speed``,
    #: real time when ``speed`` is None)
    freewheel_speed: float | None = None
    #: UDP port of the control channel on ``host`` (fault specs at run time); None = off, 0 = any free port
    control_port: int | None = None

    @property
    def listen_port(self) -> int:
        return 0 if self.port == 0 else self.port + self.instance

    def validate(self) -> "BridgeConfig":
        if not 0 <= self.port <= 65535 or not 0 <= self.instance <= 1000 or self.listen_port > 65535:
            raise ValueError(f"port {self.port} + instance {self.instance} is not a TCP port")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive factor (or None = as fast as possible), got {self.speed!r}")
        if not 500 <= self.sensor_period_us <= 100_000:
            raise ValueError(f"sensor_period_us must be in [500, 100000], got {self.sensor_period_us!r}")
        if not self.actuator_timeout_s > 0:
            raise ValueError(f"actuator_timeout_s must be > 0, got {self.actuator_timeout_s!r}")
        if self.control_port is not None and not 0 <= self.control_port <= 65535:
            raise ValueError(f"control_port must be a UDP port (0..65535), got {self.control_port!r}")
        if self.baud <= 0:
            raise ValueError(f"baud must be positive, got {self.baud!r}")
        self.faults.validate()
        self.plant.validate()
        self.sensors.validate()
        return self


@dataclass
class BridgeStats:
    """Counters of a bridge (a copy is returned by :meth:`Bridge.stats`)."""

    sessions: int = 0
    connected: bool = False
    peer: str = ""
    steps: int = 0
    freewheel_steps: int = 0
    sensor_messages: int = 0
    actuator_messages: int = 0
    stale_actuator_messages: int = 0
    bad_frames: int = 0
    unknown_messages: int = 0
    heartbeats_received: int = 0
    timeouts: int = 0
    #: simulation time (s) of the session's first lockstep step (end of the boot free-wheeling)
    lockstep_start_s: float = -1.0
    armed: bool = False
    sim_time_s: float = 0.0
    last_warning: str = ""
    warnings: list[str] = field(default_factory=list)
    log_files: list[str] = field(default_factory=list)
    #: wall time the bridge spent per lockstep step (parse, physics, sensors, encode, send, log), us
    cost_us: list[float] = field(default_factory=list, repr=False)
    #: the same in CPU time of the bridge thread (excludes waiting for a CPU on a busy machine), us
    cpu_cost_us: list[float] = field(default_factory=list, repr=False)

    def cost_summary(self) -> dict[str, float]:
        if not self.cost_us:
            return {"n": 0}
        a = np.asarray(self.cost_us)
        c = np.asarray(self.cpu_cost_us) if self.cpu_cost_us else np.zeros(1)
        return {"n": int(a.size), "mean_us": float(a.mean()), "p50_us": float(np.percentile(a, 50)),
                "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max()),
                "cpu_mean_us": float(c.mean()), "cpu_p50_us": float(np.percentile(c, 50)),
                "cpu_p99_us": float(np.percentile(c, 99))}


# ============================================================================================ transports
class _Closed(Exception):
    pass


class _TcpTransport:
    def __init__(self, conn: socket.socket, peer: str) -> None:
        self.sock = conn
        self.peer = peer
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)

    def recv(self, timeout_s: float) -> bytes:
        """Bytes available within ``timeout_s`` (b"" on timeout); raises _Closed when the peer is gone."""
        try:
            data = self.sock.recv(65536)
        except BlockingIOError:
            r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
            if not r:
                return b""
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return b""
            except OSError as exc:
                raise _Closed(str(exc)) from None
        except OSError as exc:
            raise _Closed(str(exc)) from None
        if not data:
            raise _Closed("connection closed by the autopilot")
        return data

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + 2.0
        while view:
            try:
                n = self.sock.send(view)
                view = view[n:]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise _Closed("send blocked for 2 s (autopilot not reading)") from None
                select.select([], [self.sock], [], 0.05)
            except OSError as exc:
                raise _Closed(str(exc)) from None

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class _SerialTransport:
    """A tty in raw mode (:mod:`tricopter_gcs.link.serial_port`, no pyserial)."""

    def __init__(self, device: str, baud: int) -> None:
        self.peer = device
        self.fd = serial_port.open_raw(device, baud)

    def recv(self, timeout_s: float) -> bytes:
        try:
            data = serial_port.read_some(self.fd, timeout_s)
        except OSError as exc:
            raise _Closed(f"{self.peer}: {exc.strerror}") from None
        if data is None:
            raise _Closed(f"{self.peer}: end of file")
        return data

    def send(self, data: bytes) -> None:
        try:
            serial_port.write_all(self.fd, data, 2.0)
        except TimeoutError:
            raise _Closed(f"{self.peer}: write blocked for 2 s") from None
        except OSError as exc:
            raise _Closed(f"{self.peer}: {exc.strerror}") from None

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


# ============================================================================================ log
class _GroundTruthLog:
    """CSV of the plant at every step, written to a temporary file and renamed into place on close."""

    def __init__(self, path: Path, n_feet: int = 3) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        self.fh = open(self.tmp, "w", encoding="utf-8", buffering=1 << 16)
        self.fh.write(_csv_columns(n_feet) + "\n")
        self._fmt = _csv_row_format(n_feet)

    def row(self, t_s: float, x: np.ndarray, act: np.ndarray, u: tuple[float, float, float, float],
            armed: bool, landed: bool, foot_forces_n: np.ndarray = (), feet_in_contact: int = 0) -> None:
        e = quat_to_euler(x[6:10])
        self.fh.write(self._fmt % (t_s, x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], e[0], e[1], e[2],
                                   x[10], x[11], x[12], act[0], act[1], act[2], act[3], u[0], u[1], u[2], u[3],
                                   *foot_forces_n, feet_in_contact, armed, landed))

    def close(self) -> None:
        try:
            self.fh.flush()
            os.fsync(self.fh.fileno())
            self.fh.close()
            os.replace(self.tmp, self.path)
            log.info("ground truth written to %s", self.path)
        except OSError as exc:
            log.error("cannot write the ground-truth log %s: %s", self.path, exc)


# ============================================================================================ bridge
_kernels_warm = False


def _warm_up_kernels(vehicle: TricopterParams, config: PlantConfig) -> None:
    """Step a throw-away plant once, on the ground, before the bridge listens (once a process): the first
    call of the compiled (numba) plant kernel compiles it, or loads it from the cache. A fresh checkout
    has no cache, and the compile took 46 s of wall time beside four CPU-bound jobs (2 cores). Paid at
    the first lockstep step instead, that stall outlasted the 20 s a client (tests/bridge_standin.py) gives
    the first half-second of simulated time."""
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
        self._lock = threading.Lock()
        self._stats = BridgeStats()
        self._faults = c.faults
        self._faults_dirty = True
        self._listener: socket.socket | None = None
        self._port: int | None = None
        self._control: socket.socket | None = None
        self._control_port: int | None = None
        self._listening = threading.Event()
        self._session_started = threading.Event()
        self._truth_raw: tuple = ()
        self._store_truth()
        self._controls: tuple[float, ...] = (0.0,) * 16
        self._armed = False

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
        if self._control is not None:
            try:
                self._control.close()
            except OSError:
                pass
            self._control = None
        if self._listener is not None:
            try:
                self._listener.close()
            except OSError:
                pass
            self._listener = None

    def serve(self, stop_event: threading.Event | None = None) -> BridgeStats:
        """Serve sessions until ``stop_event`` is set, ``max_sessions`` are done or the accept timeout
        passes. Blocks; returns the final stats."""
        stop = stop_event or threading.Event()
        control_stop = threading.Event()
        control = None
        if self.config.control_port is not None:
            self.open_control()
            control = threading.Thread(target=self._control_loop, args=(control_stop,), daemon=True,
                                       name="sitl-bridge-control")
            control.start()
        try:
            if self.config.serial_device:
                self._serve_serial(stop)
            else:
                self._serve_tcp(stop)
        finally:
            control_stop.set()
            if control is not None:
                control.join(2.0)
            self.close()
        return self.stats()

    # ------------------------------------------------------------------ control channel
    @property
    def control_port(self) -> int | None:
        """The UDP port of the control channel (after :meth:`open_control`), or None."""
        return self._control_port

    def open_control(self) -> int:
        """Bind the control channel's UDP socket (idempotent). Each datagram is a command:
        a fault spec (``motor_failed=3``, see :func:`parse_faults`, applied on top of the current faults),
        ``faults SPEC`` (the same), or ``status``; the reply is one JSON object."""
        if self._control is None:
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                u.bind((self.config.host, self.config.control_port or 0))
            except OSError:
                u.close()
                raise
            self._control = u
            self._control_port = u.getsockname()[1]
        return self._control_port  # type: ignore[return-value]

    def control_command(self, text: str) -> dict[str, Any]:
        """Execute one control-channel command (also usable directly); returns the reply object."""
        cmd = text.strip()
        try:
            if cmd in ("status", ""):
                pass
            else:
                if cmd.startswith("faults"):
                    cmd = cmd[len("faults"):].strip()
                self.set_faults(parse_faults(cmd, base=self._faults))
        except ValueError as exc:
            return {"ok": False, "error": str(exc)}
        st = self.stats()
        t = self.truth()
        return {"ok": True, "faults": asdict(self._faults), "sessions": st.sessions, "connected": st.connected,
                "steps": st.steps, "sim_time_s": round(st.sim_time_s, 6), "armed": st.armed, "landed": t.landed,
                "state": flight_state(t), "tilt_deg": round(tilt_deg(t.q_frd_to_ned), 2),
                "pos_ned_m": [round(float(v), 4) for v in t.pos_ned_m]}

    def _control_loop(self, stop: threading.Event) -> None:
        import json

        u = self._control
        assert u is not None
        while not stop.is_set():
            r, _, _ = select.select([u], [], [], _POLL_S)
            if not r:
                continue
            try:
                data, addr = u.recvfrom(4096)
            except OSError:
                continue
            try:
                reply = self.control_command(data.decode("utf-8", "replace"))
            except Exception as exc:  # never let a bad datagram end the channel
                reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            try:
                u.sendto(json.dumps(reply).encode(), addr)
            except OSError:
                pass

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
            s = replace(self._stats, warnings=list(self._stats.warnings), log_files=list(self._stats.log_files),
                        cost_us=list(self._stats.cost_us), cpu_cost_us=list(self._stats.cpu_cost_us))
        return s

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
            r, _, _ = select.select([self._listener], [], [], _POLL_S)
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
            transport = _TcpTransport(conn, f"{addr[0]}:{addr[1]}")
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
                transport = _SerialTransport(c.serial_device, c.baud)  # type: ignore[arg-type]
            except OSError as exc:
                if c.accept_timeout_s is not None and time.monotonic() - started > c.accept_timeout_s:
                    self._warn(f"cannot open {c.serial_device}: {exc.strerror}")
                    return
                log.info("waiting for %s: %s", c.serial_device, exc.strerror)
                stop.wait(1.0)
                continue
            try:
                self._run_session(transport, stop, lockstep=False)
            finally:
                transport.close()
            started = time.monotonic()

    # ------------------------------------------------------------------ one session
    def _run_session(self, tr, stop: threading.Event, lockstep: bool) -> None:
        c = self.config
        hitl = not lockstep
        sp = c.spawn
        self.plant.reset(pos_ned_m=sp.pos_ned_m, vel_ned_m_s=sp.vel_ned_m_s, euler_rad=sp.euler_rad,
                         rates_frd_rad_s=sp.rates_frd_rad_s, omega_rad_s=sp.omega_rad_s, alpha_rad=sp.alpha_rad)
        self.plant.servo_stuck_rad = None
        self.sensors.reset(seed=c.seed)
        self._faults_dirty = True
        self._apply_faults_if_changed()
        codec = MavCodec(source_system=c.source_system, source_component=c.source_component)
        with self._lock:
            bad_before = self._stats.bad_frames  # the count covers every session, not only the latest
            self._stats.sessions += 1
            self._stats.lockstep_start_s = -1.0
            self._stats.connected = True
            self._stats.peer = tr.peer
            session = self._stats.sessions
        self._store_truth()
        self._session_started.set()
        log.info("session %d: autopilot connected (%s), vehicle reset to the ground", session, tr.peer)
        gt_log = None
        if c.log_path:
            p = Path(c.log_path)
            if session > 1:
                p = p.with_name(f"{p.stem}_{session}{p.suffix}")
            gt_log = _GroundTruthLog(p, self.plant.n_feet)
        period_us = c.sensor_period_us
        dt_s = period_us * 1e-6
        self._controls = (0.0,) * 16
        self._armed = False
        self._gt_interval_us = c.ground_truth_interval_us
        self._next_gt_us = 0
        self._next_hb_wall = 0.0
        self._utc0_us = int(time.time() * 1e6)
        t_us = period_us
        latest_sent = -1
        fw_speed = c.freewheel_speed or c.speed or 1.0
        pace_speed = 1.0 if hitl else c.speed
        wall0 = time.monotonic()
        last_act_wall = wall0
        warned = False
        freewheel = True
        ready = False
        next_wall = wall0
        mask_checked = False
        try:
            # first sensor message right away: PX4 blocks its boot until it gets one
            self._send_sensors(tr, codec, t_us, hitl)
            latest_sent = t_us
            next_wall = time.monotonic() + dt_s / (pace_speed if hitl else fw_speed)
            while not stop.is_set():
                now = time.monotonic()
                if freewheel or hitl:
                    wait = max(0.0, min(next_wall - now, _POLL_S))
                else:
                    wait = _POLL_S
                data = tr.recv(wait)
                t_rx = time.perf_counter()
                t_rx_cpu = time.thread_time()
                got_reply = False
                if data:
                    for msg in codec.parse(data):
                        kind = msg.get_type()
                        if kind == "HIL_ACTUATOR_CONTROLS":
                            cmd = hil_codec.actuator_command(msg, hitl=hitl)
                            if hitl and cmd.motor_mask and not mask_checked:
                                mask_checked = True
                                self._check_motor_mask(cmd)
                            self._controls = cmd.controls
                            self._armed = cmd.armed
                            self.plant.set_controls(cmd.controls)
                            self._stats.actuator_messages += 1
                            last_act_wall = time.monotonic()
                            warned = False
                            # the autopilot answers: stop free-wheeling (sending newer sensors than it has
                            # answered would make it fly on a backlog of old sensors while the plant ran
                            # ahead on stale commands); the step waits for the reply to the newest sensor
                            freewheel = False
                            if cmd.time_us == 0 or cmd.time_us >= latest_sent:
                                got_reply = True
                            else:
                                self._stats.stale_actuator_messages += 1
                        elif kind == "HEARTBEAT":
                            self._stats.heartbeats_received += 1
                        elif kind == "COMMAND_LONG":
                            self._handle_command(msg)
                        else:
                            self._stats.unknown_messages += 1
                    self._stats.bad_frames = bad_before + codec.bad_frames
                now = time.monotonic()
                if lockstep:
                    if got_reply:
                        if self._stats.lockstep_start_s < 0:
                            self._stats.lockstep_start_s = t_us * 1e-6
                            log.info("session %d: first HIL_ACTUATOR_CONTROLS at t=%.3f s: lockstep", session, t_us * 1e-6)
                        freewheel = False
                        ready = True
                    if ready:
                        if pace_speed:
                            # the sensors of time t_us + period go out at wall0 + t_us / speed
                            target = wall0 + t_us * 1e-6 / pace_speed
                            delay = target - time.monotonic()
                            if delay > 0:
                                time.sleep(delay)
                        self._apply_faults_if_changed()
                        self.plant.step(dt_s)
                        t_us += period_us
                        self._send_sensors(tr, codec, t_us, hitl)
                        latest_sent = t_us
                        ready = False
                        self._stats.steps += 1
                        if gt_log is not None:
                            self._log_row(gt_log)
                        cost = (time.perf_counter() - t_rx) * 1e6
                        if len(self._stats.cost_us) < _MAX_COST_SAMPLES:
                            self._stats.cost_us.append(cost)
                            self._stats.cpu_cost_us.append((time.thread_time() - t_rx_cpu) * 1e6)
                        continue
                    if not freewheel and now - last_act_wall > c.actuator_timeout_s:
                        self._timeout(tr, c, session, t_us)
                        warned = True
                        freewheel = True
                        next_wall = now
                    if freewheel and now >= next_wall:
                        if not warned and now - last_act_wall > c.actuator_timeout_s:
                            self._timeout(tr, c, session, t_us)
                            warned = True
                        self._apply_faults_if_changed()
                        self.plant.step(dt_s)
                        t_us += period_us
                        self._send_sensors(tr, codec, t_us, hitl)
                        latest_sent = t_us
                        self._stats.freewheel_steps += 1
                        if gt_log is not None:
                            self._log_row(gt_log)
                        next_wall += dt_s / fw_speed
                        if next_wall < now - 0.5:
                            next_wall = now  # fell far behind (machine busy): do not burst
                else:  # HITL: real time, no lockstep
                    if not warned and now - last_act_wall > c.actuator_timeout_s:
                        self._timeout(tr, c, session, t_us)
                        warned = True
                    if now >= next_wall:
                        self._apply_faults_if_changed()
                        self.plant.step(dt_s)
                        t_us += period_us
                        self._send_sensors(tr, codec, t_us, hitl)
                        self._stats.steps += 1
                        if gt_log is not None:
                            self._log_row(gt_log)
                        next_wall += dt_s
                        if next_wall < now - 0.5:
                            next_wall = now
        except _Closed as exc:
            log.info("session %d ended: %s", session, exc)
        finally:
            if gt_log is not None:
                gt_log.close()
                with self._lock:
                    self._stats.log_files.append(str(gt_log.path))
            self.plant.reset()
            with self._lock:
                self._stats.connected = False
                self._stats.armed = False
            self._store_truth()

    def _timeout(self, tr, c: BridgeConfig, session: int, t_us: int) -> None:
        self._stats.timeouts += 1
        where = f"on {tr.peer}" if c.serial_device else f"on tcp port {self._port}"
        hint = HITL_HINT if c.serial_device else NO_ACTUATORS_HINT
        self._warn(f"no HIL_ACTUATOR_CONTROLS for {c.actuator_timeout_s:g} s {where} (session {session}, "
                   f"sim time {t_us * 1e-6:.3f} s): {hint}")

    def _check_motor_mask(self, cmd: hil_codec.ActuatorCommand) -> None:
        # HITL: flags = bitmask of the channels PX4 drives with a motor function (HIL_ACT_FUNCn)
        px4_motors = set(cmd.motor_channels())
        ours = set(self.plant.actuator_map.config.motor_channels)
        if px4_motors != ours:
            self._warn(f"PX4 reports motors on channels {sorted(px4_motors)} (HIL_ACTUATOR_CONTROLS.flags), but the "
                       f"bridge maps motors to channels {sorted(ours)}: check HIL_ACT_FUNCn or use --px4-params")

    def _handle_command(self, msg: Any) -> None:
        if int(msg.command) == MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) == MSG_ID_HIL_STATE_QUATERNION:
            iv = float(msg.param2)
            if iv < 0:
                self._gt_interval_us = 0
            elif iv == 0:
                self._gt_interval_us = self.config.ground_truth_interval_us or 5000
            else:
                self._gt_interval_us = int(iv)
            log.info("HIL_STATE_QUATERNION interval set to %d us", self._gt_interval_us)
        else:
            self._stats.unknown_messages += 1

    def _send_sensors(self, tr, codec: MavCodec, t_us: int, hitl: bool) -> None:
        plant = self.plant
        x = plant.x
        r = plant.rotation_frd_to_ned
        frame = self.sensors.sample(t_us, x, r, plant.sf, plant.landed)
        out = [codec.encode("HIL_SENSOR", **hil_codec.hil_sensor_fields(frame))]
        if frame.flow is not None:
            out.append(codec.encode("HIL_OPTICAL_FLOW", **hil_codec.hil_optical_flow_fields(t_us, frame.flow)))
        if frame.range is not None:
            out.append(codec.encode("DISTANCE_SENSOR", **hil_codec.distance_sensor_fields(t_us, frame.range)))
        if frame.gps is not None:
            out.append(codec.encode("HIL_GPS", **hil_codec.hil_gps_fields(self._utc0_us + t_us, frame.gps)))
        if self._gt_interval_us > 0 and t_us >= self._next_gt_us:
            sc = self.config.sensors
            out.append(codec.encode("HIL_STATE_QUATERNION", **hil_codec.hil_state_quaternion_fields(
                t_us, x, plant.sf, (sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_msl_m),
                self.config.plant.wind_ned_m_s)))
            self._next_gt_us = max(self._next_gt_us + self._gt_interval_us, t_us - self._gt_interval_us // 2)
        if hitl:
            now = time.monotonic()
            if now >= self._next_hb_wall:
                out.append(codec.encode("HEARTBEAT", **hil_codec.heartbeat_fields()))
                self._next_hb_wall = now + 1.0
        tr.send(b"".join(out))
        self._stats.sensor_messages += 1
        self._stats.sim_time_s = t_us * 1e-6
        self._stats.armed = self._armed
        self._store_truth()

    def _store_truth(self) -> None:
        p = self.plant
        raw = (p.t_s, np.concatenate((p.x, p.act, p.sf, p.acc, p.foot_normal_forces_n)), p.landed, p.feet_in_contact)
        self._truth_raw = raw  # one reference assignment: atomic for readers

    def _log_row(self, gt_log: _GroundTruthLog) -> None:
        amap = self.plant.actuator_map.config
        ctl = self._controls
        u = (ctl[amap.motor_channels[0]], ctl[amap.motor_channels[1]], ctl[amap.motor_channels[2]], ctl[amap.servo_channel])
        p = self.plant
        gt_log.row(p.t_s, p.x, p.act, u, self._armed, p.landed, p.foot_normal_forces_n, p.feet_in_contact)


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


def config_summary(config: BridgeConfig) -> dict[str, Any]:
    """The config as plain data (for ``--json`` output)."""
    return asdict(config)
