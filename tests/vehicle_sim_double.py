"""A minimal stand-in for the issue-3 lockstep simulator (for the vehicle tests until/besides the real
bridge): TCP server speaking PX4's simulator protocol, built from the bridge's own pure parts
(:mod:`sitl_bridge.plant`, :mod:`sitl_bridge.sensors`, :mod:`sitl_bridge.hil_codec`).

Lockstep as Gazebo-classic does it: sensors go out freely until the first HIL_ACTUATOR_CONTROLS arrives;
from then on each step waits for the reply with the same time_usec.
"""
from __future__ import annotations

import select
import socket
import threading
import time

import numpy as np

from sitl_bridge import hil_codec
from sitl_bridge.plant import Plant
from sitl_bridge.sensors import SensorSuite
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.link.codec import MavCodec

DT_US = 4000
REPLY_TIMEOUT_S = 5.0


class SimDouble:
    def __init__(self, port: int = 0, speed: float | None = None, seed: int = 1) -> None:
        self.vehicle = load_vehicle()
        self.plant = Plant(self.vehicle)
        self.sensors = SensorSuite(seed=seed)
        self.codec = MavCodec(1, 51)
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", port))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.speed = speed
        self.t_us = 0
        self.truth: list[tuple[float, np.ndarray]] = []
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.replies = 0
        self.home = (53.4668, -2.2339, 50.0)
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "SimDouble":
        self.thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=10)
        self.srv.close()

    def _run(self) -> None:
        try:
            self.srv.settimeout(30.0)
            conn, _ = self.srv.accept()
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with conn:
                self._loop(conn)
        except BaseException as exc:  # noqa: BLE001
            self.error = exc

    def _loop(self, conn: socket.socket) -> None:
        got_first = False
        t_wall0 = time.monotonic()
        while not self._stop.is_set():
            self.t_us += DT_US
            p = self.plant
            fr = self.sensors.sample(self.t_us, p.x, p.rotation_frd_to_ned, p.sf, landed=p.landed)
            out = [self.codec.encode("HIL_SENSOR", **hil_codec.hil_sensor_fields(fr))]
            if fr.flow is not None:
                out.append(self.codec.encode("HIL_OPTICAL_FLOW", **hil_codec.hil_optical_flow_fields(self.t_us, fr.flow)))
            if fr.range is not None:
                out.append(self.codec.encode("DISTANCE_SENSOR", **hil_codec.distance_sensor_fields(self.t_us, fr.range)))
            if self.t_us % 20000 == 0:
                out.append(self.codec.encode("HIL_STATE_QUATERNION", **hil_codec.hil_state_quaternion_fields(
                    self.t_us, p.x, p.sf, self.home)))
            conn.sendall(b"".join(out))
            if self.t_us % 20000 == 0:
                self.truth.append((self.t_us * 1e-6, p.x.copy()))
            if got_first:
                deadline = time.monotonic() + REPLY_TIMEOUT_S
                while True:
                    msg = self._recv(conn, deadline)
                    if msg is None:
                        if self._stop.is_set():
                            return
                        raise TimeoutError(f"no HIL_ACTUATOR_CONTROLS for t={self.t_us}")
                    if msg.time_usec == self.t_us:
                        break
            else:
                msg = self._recv(conn, time.monotonic() + 0.002)
                if msg is not None:
                    got_first = True
            if msg is not None:
                self.replies += 1
                p.set_controls(hil_codec.actuator_command(msg).controls)
            p.step(DT_US * 1e-6)
            if self.speed:
                lag = self.t_us * 1e-6 / self.speed - (time.monotonic() - t_wall0)
                if lag > 0:
                    time.sleep(lag)

    _pending: list = []

    def _recv(self, conn: socket.socket, deadline: float):
        while True:
            for i, m in enumerate(self._pending):
                if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                    del self._pending[: i + 1]
                    return m
            self._pending = []
            left = deadline - time.monotonic()
            if left <= 0 or self._stop.is_set():
                return None
            r, _, _ = select.select([conn], [], [], min(left, 0.1))
            if r:
                data = conn.recv(65536)
                if not data:
                    return None
                self._pending = self.codec.parse(data)
