"""A stand-in for PX4's simulator_mavlink on the simulator link (TCP client of the bridge), for tests.

It behaves as PX4 v1.16 was measured to behave (docs/px4-facts.md C): on connect one HEARTBEAT (type 0,
autopilot 12) and one COMMAND_LONG SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us); no reply to the
first ``boot_messages`` HIL_SENSOR; then exactly one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, with the
sensor's time_usec, flags = 1 (lockstep), mode 1 (129 when armed), controls all 0 when disarmed.
``reply_cost_s`` makes it a slow autopilot (a busy machine): each reply costs that much wall time.
What it sends is scripted: ``controller(t_s, state) -> 16 controls`` where ``state`` is the last
HIL_STATE_QUATERNION received (or None).
"""
from __future__ import annotations

import os
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from tricopter_gcs.link.codec import MavCodec

MAV_CMD_SET_MESSAGE_INTERVAL = 511


@dataclass
class Received:
    sensors: list = field(default_factory=list)
    flows: list = field(default_factory=list)
    ranges: list = field(default_factory=list)
    states: list = field(default_factory=list)
    gps: list = field(default_factory=list)
    heartbeats: list = field(default_factory=list)
    other: list = field(default_factory=list)
    replies_sent: int = 0


class Px4StandIn:
    def __init__(self, port: int, controller: Callable[[float, Any], list[float]] | None = None,
                 armed: bool = True, boot_messages: int = 14, host: str = "127.0.0.1",
                 reply_cost_s: float = 0.0) -> None:
        self.port = port
        self.reply_cost_s = reply_cost_s
        self.host = host
        self.controller = controller or (lambda t, s: [0.0] * 16)
        self.armed = armed
        self.boot_messages = boot_messages
        self.codec = MavCodec(source_system=1, source_component=1)
        self.sock: socket.socket | None = None
        self.rx = Received()
        self._n_sensor = 0
        self._buf = b""

    def connect(self, timeout_s: float = 5.0) -> "Px4StandIn":
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection((self.host, self.port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.01)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.send("HEARTBEAT", type=0, autopilot=12, base_mode=0, custom_mode=0, system_status=0, mavlink_version=3)
        self.send("COMMAND_LONG", target_system=0, target_component=0, command=MAV_CMD_SET_MESSAGE_INTERVAL,
                  confirmation=0, param1=115, param2=5000.0, param3=0, param4=0, param5=0, param6=0, param7=0)
        return self

    def send(self, name: str, **fields: Any) -> None:
        self.send_raw(self.codec.encode(name, **fields))

    def send_raw(self, data: bytes) -> None:
        assert self.sock is not None
        self.sock.setblocking(True)
        self.sock.sendall(data)
        self.sock.setblocking(False)

    def run(self, until_sim_s: float, timeout_s: float = 20.0, stop_when: Callable[["Px4StandIn"], bool] | None = None) -> Received:
        """Answer sensors until the sensor time reaches ``until_sim_s`` (or ``stop_when`` is true)."""
        assert self.sock is not None
        deadline = time.monotonic() + timeout_s
        while True:
            if time.monotonic() > deadline:
                raise TimeoutError(f"stand-in: sim time {self.sim_time_s():.3f} s did not reach {until_sim_s} s "
                                   f"within {timeout_s} s of wall time")
            r, _, _ = select.select([self.sock], [], [], 0.2)
            if not r:
                continue
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("bridge closed the connection")
            for m in self.codec.parse(data):
                self._handle(m)
                if self.sim_time_s() >= until_sim_s or (stop_when is not None and stop_when(self)):
                    return self.rx

    def sim_time_s(self) -> float:
        return self.rx.sensors[-1].time_usec * 1e-6 if self.rx.sensors else 0.0

    def last_state(self):
        return self.rx.states[-1] if self.rx.states else None

    def _handle(self, m) -> bool:
        kind = m.get_type()
        if kind == "HIL_SENSOR":
            self.rx.sensors.append(m)
            self._n_sensor += 1
            if self._n_sensor > self.boot_messages:
                t_s = m.time_usec * 1e-6
                ctl = list(self.controller(t_s, self.last_state())) if self.armed else [0.0] * 16
                ctl = (ctl + [0.0] * 16)[:16]
                if self.reply_cost_s > 0:
                    time.sleep(self.reply_cost_s)
                self.send("HIL_ACTUATOR_CONTROLS", time_usec=m.time_usec, controls=ctl,
                          mode=129 if self.armed else 1, flags=1)
                self.rx.replies_sent += 1
        elif kind == "HIL_OPTICAL_FLOW":
            self.rx.flows.append(m)
        elif kind == "DISTANCE_SENSOR":
            self.rx.ranges.append(m)
        elif kind == "HIL_STATE_QUATERNION":
            self.rx.states.append(m)
        elif kind == "HIL_GPS":
            self.rx.gps.append(m)
        elif kind == "HEARTBEAT":
            self.rx.heartbeats.append(m)
        else:
            self.rx.other.append(m)
        return False

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None


class SerialPx4StandIn(Px4StandIn):
    """The same, as a Pixhawk in HITL on the other end of a pseudo-terminal: no lockstep; answers at its
    own pace with flags = motor bitmask and mode HIL_ENABLED | armed."""

    def __init__(self, master_fd: int, motor_mask: int = 0b0111, **kw: Any) -> None:
        super().__init__(port=0, **kw)
        self.fd = master_fd
        self.motor_mask = motor_mask

    def send_raw(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]

    def run(self, until_sim_s: float, timeout_s: float = 20.0, stop_when=None) -> Received:
        deadline = time.monotonic() + timeout_s
        while self.sim_time_s() < until_sim_s:
            if time.monotonic() > deadline:
                raise TimeoutError(f"HITL stand-in: sim time {self.sim_time_s():.3f} s < {until_sim_s} s after {timeout_s} s")
            r, _, _ = select.select([self.fd], [], [], 0.2)
            if not r:
                continue
            data = os.read(self.fd, 65536)
            for m in self.codec.parse(data):
                self._handle(m)
            if stop_when is not None and stop_when(self):
                break
        return self.rx

    def _handle(self, m) -> bool:
        if m.get_type() == "HIL_SENSOR":
            self.rx.sensors.append(m)
            t_s = m.time_usec * 1e-6
            ctl = list(self.controller(t_s, self.last_state())) if self.armed else [0.0] * 16
            ctl = (ctl + [0.0] * 16)[:16]
            # PX4 HITL stamps with its own clock; the bridge must not care
            self.send("HIL_ACTUATOR_CONTROLS", time_usec=int(time.monotonic() * 1e6), controls=ctl,
                      mode=(128 if self.armed else 0) | 32 | 1, flags=self.motor_mask)
            self.rx.replies_sent += 1
            return False
        return super()._handle(m)


# ------------------------------------------------------------------------------------------- helpers
from contextlib import contextmanager  # noqa: E402


@contextmanager
def running_bridge(vehicle, **config):
    """A Bridge serving in a thread on an OS-assigned port (``config`` = BridgeConfig fields)."""
    from sitl_bridge.bridge import Bridge, BridgeConfig

    bridge = Bridge(vehicle, BridgeConfig(port=0, **config))
    handle = bridge.run_in_thread()
    try:
        yield bridge, handle
    finally:
        handle.stop()


def hover_spawn(vehicle, height_m: float = 1.0, vel_ned_m_s=(0.0, 0.0, 0.0)):
    """A SpawnState in the exact hover trim of the model (rotors and tilt at trim, trim roll)."""
    from sitl_bridge.bridge_config import SpawnState
    from tricopter_gcs.model.allocation import hover_trim

    tr = hover_trim(vehicle)
    return SpawnState(pos_ned_m=(0.0, 0.0, -height_m), vel_ned_m_s=tuple(vel_ned_m_s), euler_rad=(tr.roll_rad, 0.0, 0.0),
                      omega_rad_s=tr.omega_rad_s, alpha_rad=tr.alpha_rad)


def euler_of(state_msg):
    """(roll, pitch, yaw) rad of a HIL_STATE_QUATERNION."""
    import numpy as np

    from tricopter_gcs.model.frames import quat_to_euler

    return quat_to_euler(np.asarray(state_msg.attitude_quaternion, dtype=float))
