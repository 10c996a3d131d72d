"""The reference vehicle's simulator link: a TCP client of ``127.0.0.1:4560+instance``, as PX4's
``simulator_mavlink`` is.

On connect it sends HEARTBEAT (type 0, autopilot 12) and SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION,
5000 us); each step it answers with one HIL_ACTUATOR_CONTROLS (:meth:`SimLink.send_actuators`, ``flags``
lockstep, ``mode`` with the armed bit). The bit values and ids are :mod:`sitl_bridge.hil_codec`'s and
:mod:`tricopter_gcs.px4.modes`'; frames are encoded and decoded by the project's
:class:`~tricopter_gcs.link.codec.MavCodec`.

Received frames are dispatched in order: HIL_SENSOR of IMU 0 to ``on_sensor``, HIL_OPTICAL_FLOW to
``on_flow``, every other message to ``on_message``. HIL_SENSOR (250 Hz) and HIL_OPTICAL_FLOW take a fast
path: their payloads are unpacked with ``struct`` from pymavlink's own message layouts (trailing-zero
truncation undone), checking the frame's magic, length and id but not its CRC, since the link is a TCP
stream on loopback that already guarantees integrity and order; the full parser costs about ten times as
much a frame, a tenth of a lockstep step. HIL_STATE_QUATERNION (200 Hz; PX4 asks for it and only logs it) is
skipped unless :attr:`SimLink.ground_truth` is set. Everything else goes through ``MavCodec.parse``.
"""
from __future__ import annotations

import logging
import math
import socket
import struct
import time
from collections import namedtuple
from typing import Any, Callable, Sequence

import numpy as np

from sitl_bridge.hil_codec import FLAG_LOCKSTEP
from sitl_bridge.sensors import EARTH_RADIUS_M
from tricopter_gcs.errors import LinkError
from tricopter_gcs.link.codec import MavCodec, mavlink2, message_id
from tricopter_gcs.px4.modes import MAV_AUTOPILOT_PX4, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED

__all__ = ["SimLink", "SIM_BASE_PORT", "CMD_SET_MESSAGE_INTERVAL", "hil_state_ned"]

log = logging.getLogger(__name__)

SIM_BASE_PORT = 4560
CONNECT_RETRY_S = 0.05
CMD_SET_MESSAGE_INTERVAL = 511
#: the HIL_STATE_QUATERNION interval PX4 asks the simulator for (us)
GROUND_TRUTH_INTERVAL_US = 5000

HIL_SENSOR = message_id("HIL_SENSOR")
HIL_OPTICAL_FLOW = message_id("HIL_OPTICAL_FLOW")
HIL_STATE_QUATERNION = message_id("HIL_STATE_QUATERNION")
_MAVLINK2_MAGIC = 0xFD


def _fast_table() -> dict[int, tuple[struct.Struct, Any]]:
    """msgid -> (payload Struct, namedtuple class with pymavlink's field names and ``get_type()``)."""
    out = {}
    for name in ("HIL_SENSOR", "HIL_OPTICAL_FLOW"):
        cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message")
        base = namedtuple(f"Fast{cls.msgname.title().replace('_', '')}", cls.ordered_fieldnames)
        fast = type(base.__name__, (base,), {"__slots__": (), "get_type": (lambda self, _n=name: _n)})
        out[cls.id] = (struct.Struct(cls.unpacker.format), fast)
    return out


_FAST = _fast_table()

Handler = Callable[[Any], None]


class SimLink:
    """The TCP connection to the simulator: :meth:`connect`, then :meth:`read` whenever the socket is
    readable, :meth:`send_actuators` once per HIL_SENSOR after boot, :meth:`close`."""

    def __init__(self, host: str, port: int, codec: MavCodec, on_sensor: Handler, on_flow: Handler,
                 on_message: Handler) -> None:
        self.host, self.port = host, port
        self.codec = codec
        self.on_sensor, self.on_flow, self.on_message = on_sensor, on_flow, on_message
        #: decode HIL_STATE_QUATERNION (the vehicle flies on ground truth); else its frames are skipped
        self.ground_truth = False
        self.sock: socket.socket | None = None
        self._rx = b""

    def connect(self, timeout_s: float | None, stopped: Callable[[], bool]) -> None:
        """Connect, retrying every CONNECT_RETRY_S until ``stopped()`` or ``timeout_s`` (None: forever, as
        PX4 does; then LinkError), and send the connect handshake."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        addr = (self.host, self.port)
        logged = False
        while not stopped():
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.connect(addr)
            except OSError:
                s.close()
                if not logged:
                    log.info("Waiting for simulator to accept connection on TCP port %d", self.port)
                    logged = True
                if deadline is not None and time.monotonic() > deadline:
                    raise LinkError(f"no simulator accepted a connection on TCP {addr[0]}:{addr[1]} within "
                                    f"{timeout_s} s")
                time.sleep(CONNECT_RETRY_S)
                continue
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.sock = s
            self._rx = b""
            log.info("Simulator connected on TCP port %d", self.port)
            self.send("HEARTBEAT", type=0, autopilot=MAV_AUTOPILOT_PX4, base_mode=0, custom_mode=0,
                      system_status=0, mavlink_version=3)
            self.send("COMMAND_LONG", target_system=0, target_component=0, command=CMD_SET_MESSAGE_INTERVAL,
                      confirmation=0, param1=HIL_STATE_QUATERNION, param2=GROUND_TRUTH_INTERVAL_US, param3=0,
                      param4=0, param5=0, param6=0, param7=0)
            return

    def read(self) -> bool:
        """Receive what the socket holds and dispatch it; False when the simulator disconnected."""
        assert self.sock is not None
        try:
            data = self.sock.recv(65536)
        except ConnectionError:
            data = b""
        if not data:
            return False
        self.receive(data)
        return True

    def receive(self, data: bytes) -> None:
        """Split the byte stream into MAVLink 2 frames and dispatch them in order (see the module docstring)."""
        buf = self._rx + data
        pending = bytearray()
        i, n = 0, len(buf)
        while i < n:
            if buf[i] != _MAVLINK2_MAGIC:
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
            if msgid == HIL_STATE_QUATERNION and not self.ground_truth:
                pass
            elif fast is not None and ln <= fast[0].size:
                if pending:
                    self._dispatch_bytes(bytes(pending))
                    pending = bytearray()
                payload = buf[i + 10:i + 10 + ln]
                if ln < fast[0].size:
                    payload = payload + bytes(fast[0].size - ln)
                self._dispatch(fast[1]._make(fast[0].unpack(payload)))
            else:
                pending += buf[i:i + flen]
            i += flen
        self._rx = buf[i:]
        if pending:
            self._dispatch_bytes(bytes(pending))

    def _dispatch_bytes(self, data: bytes) -> None:
        for m in self.codec.parse(data):
            self._dispatch(m)

    def _dispatch(self, m: Any) -> None:
        t = m.get_type()
        if t == "HIL_SENSOR":
            if getattr(m, "id", 0) == 0:
                self.on_sensor(m)
        elif t == "HIL_OPTICAL_FLOW":
            self.on_flow(m)
        else:
            self.on_message(m)

    def send(self, name: str, **fields: Any) -> None:
        assert self.sock is not None
        self.sock.sendall(self.codec.encode(name, **fields))

    def send_actuators(self, time_us: int, controls: Sequence[float], armed: bool) -> None:
        """The lockstep reply to the HIL_SENSOR of ``time_us``."""
        mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self.send("HIL_ACTUATOR_CONTROLS", time_usec=time_us, controls=controls, mode=mode, flags=FLAG_LOCKSTEP)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


def hil_state_ned(h: Any, home: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                       np.ndarray]:
    """(attitude q, position NED about ``home``, velocity NED m/s, FRD rates) of a HIL_STATE_QUATERNION;
    ``home`` is (lat deg, lon deg, alt m), the flat-earth inverse of ``sensors.ned_to_geodetic``."""
    lat, lon, alt = h.lat * 1e-7, h.lon * 1e-7, h.alt * 1e-3
    lat0, lon0, alt0 = home
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    ea = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    d = -(alt - alt0)
    return (np.array(h.attitude_quaternion, float), np.array([n, ea, d]),
            np.array([h.vx, h.vy, h.vz], float) * 0.01, np.array([h.rollspeed, h.pitchspeed, h.yawspeed], float))
