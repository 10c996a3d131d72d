"""The bridge's configuration: the faults it injects (and their text form, ``motor_failed=3,...``), where
each session starts, and every option of :class:`~sitl_bridge.bridge.Bridge`. Plain data, validated."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from sitl_bridge.plant import PlantConfig
from sitl_bridge.sensors import SensorConfig

__all__ = ["DEFAULT_PORT", "FaultConfig", "parse_faults", "SpawnState", "BridgeConfig", "config_summary"]

DEFAULT_PORT = 4560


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


def config_summary(config: BridgeConfig) -> dict[str, Any]:
    """The config as plain data (for ``--json`` output)."""
    return asdict(config)
