"""Ground-side MAVLink links of the reference vehicle, on PX4 SITL's UDP ports.

Two links, as PX4 SITL starts them (``px4-rc.mavlink``), for instance ``i``:
- GCS link: binds 127.0.0.1:18570+i, sends to 127.0.0.1:14550+i (a ground station listens there);
- API/offboard link ("onboard" mode): binds 127.0.0.1:14580+i, sends to 127.0.0.1:14540+i.
Like PX4, each link answers the address it last received from (so ``udpout`` clients that send to the
bound port work too). Streams are scheduled in vehicle time (the lockstep clock), so at ``--speed 10``
a 50 Hz stream arrives at 500 Hz of wall-clock time, as with PX4 SITL.
"""
from __future__ import annotations

import errno
import logging
import socket
from dataclasses import dataclass, field
from typing import Any, Callable

from tricopter_gcs.link.codec import MavCodec

__all__ = ["GcsLink", "GCS_BIND_BASE", "GCS_REMOTE_BASE", "API_BIND_BASE", "API_REMOTE_BASE",
           "DEFAULT_STREAMS_HZ", "MSG_IDS"]

log = logging.getLogger(__name__)

GCS_BIND_BASE = 18570
GCS_REMOTE_BASE = 14550
API_BIND_BASE = 14580
API_REMOTE_BASE = 14540

MSG_IDS = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32,
    "EXTENDED_SYS_STATE": 245, "DISTANCE_SENSOR": 132, "OPTICAL_FLOW_RAD": 106, "AUTOPILOT_VERSION": 148,
    "POSITION_TARGET_LOCAL_NED": 85, "ATTITUDE_TARGET": 83, "SERVO_OUTPUT_RAW": 36, "ALTITUDE": 141,
    "HOME_POSITION": 242, "BATTERY_STATUS": 147,
}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}

#: default stream rates (Hz of vehicle time); PX4 SITL's GCS link runs attitude/position at ~50 Hz
DEFAULT_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 50.0, "DISTANCE_SENSOR": 10.0, "OPTICAL_FLOW_RAD": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0, "ALTITUDE": 1.0, "SERVO_OUTPUT_RAW": 20.0, "BATTERY_STATUS": 1.0,
}


@dataclass
class _Stream:
    interval_us: int
    next_us: int = 0


@dataclass
class GcsLink:
    name: str
    bind_port: int
    remote_port: int
    codec: MavCodec
    host: str = "127.0.0.1"
    streams: dict[str, _Stream] = field(default_factory=dict)
    sock: socket.socket | None = None
    remote: tuple[str, int] | None = None
    sent: int = 0
    send_errors: int = 0

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            s.bind((self.host, self.bind_port))
        except OSError as exc:
            s.close()
            raise OSError(f"{self.name} link: cannot bind UDP {self.host}:{self.bind_port}: {exc}") from exc
        s.setblocking(False)
        self.sock = s
        self.remote = (self.host, self.remote_port)
        for n, hz in DEFAULT_STREAMS_HZ.items():
            self.streams[n] = _Stream(int(1e6 / hz))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def fileno(self) -> int:
        assert self.sock is not None
        return self.sock.fileno()

    def recv_all(self, max_datagrams: int = 64) -> list[Any]:
        out: list[Any] = []
        if self.sock is None:
            return out
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from an earlier send: nobody listens yet
            self.remote = addr
            out.extend(self.codec.parse(data))
        return out

    def send(self, name: str, **fields: Any) -> None:
        self.send_bytes(self.codec.encode(name, **fields))

    def send_bytes(self, frame: bytes) -> None:
        if self.sock is None or self.remote is None:
            return
        try:
            self.sock.sendto(frame, self.remote)
            self.sent += 1
        except OSError as exc:
            # nobody listening (ECONNREFUSED) or a full buffer: PX4 drops such packets too
            self.send_errors += 1
            if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS, errno.EWOULDBLOCK):
                log.debug("%s link send failed: %s", self.name, exc)

    def set_interval(self, msg_id: int, interval_us: int) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 disable, 0 default rate, >0 interval in us."""
        name = MSG_NAMES.get(msg_id)
        if name is None:
            return False
        if interval_us < 0:
            self.streams.pop(name, None)
        elif interval_us == 0:
            hz = DEFAULT_STREAMS_HZ.get(name)
            if hz is None:
                self.streams.pop(name, None)
            else:
                self.streams[name] = _Stream(int(1e6 / hz))
        else:
            self.streams[name] = _Stream(int(interval_us))
        return True

    def interval_us(self, msg_id: int) -> int:
        name = MSG_NAMES.get(msg_id)
        s = self.streams.get(name) if name else None
        return -1 if s is None else s.interval_us

    def due_streams(self, t_us: int) -> list[str]:
        out = []
        for n, s in self.streams.items():
            if t_us >= s.next_us:
                out.append(n)
                s.next_us = max(s.next_us + s.interval_us, t_us - s.interval_us + 1) if s.next_us else t_us + s.interval_us
        return out


def send_statustext(link: GcsLink, severity: int, text: str) -> None:
    link.send("STATUSTEXT", severity=severity, text=text[:50].encode(), id=0, chunk_seq=0)


Builder = Callable[[str], "dict[str, Any] | None"]
