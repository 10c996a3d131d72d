"""The bridge's two byte pipes to the autopilot: an accepted TCP connection (SITL) and a serial port (HITL).

Both offer ``recv(timeout_s)`` (b"" when nothing came), ``send(data)``, ``close()`` and ``peer`` (for
messages), and raise :class:`Closed` when the autopilot is gone, which ends the session. The serial port
is the ground link's own (:class:`tricopter_gcs.link.connection._Serial`: one place opens a tty and words
its errors); the TCP side is a server socket, which the link (a TCP client) has no counterpart for.
"""
from __future__ import annotations

import select
import socket
import time

from tricopter_gcs.errors import LinkError
from tricopter_gcs.link import serial_port
from tricopter_gcs.link.connection import _Serial

__all__ = ["Closed", "TcpTransport", "SerialTransport", "close_quietly"]

#: how long a send may stay blocked before the autopilot counts as gone (it is not reading)
SEND_TIMEOUT_S = 2.0


def close_quietly(thing: socket.socket | _Serial | None) -> None:
    """Close a socket or port that may already be gone (closing is the last thing done with it)."""
    if thing is None:
        return
    try:
        thing.close()
    except OSError:
        pass


class Closed(Exception):
    """The autopilot went away (closed, unplugged, or stopped reading)."""


class TcpTransport:
    """An accepted connection from PX4's ``simulator_mavlink`` (a TCP client), non-blocking, no Nagle delay."""

    def __init__(self, conn: socket.socket, peer: str) -> None:
        self.sock = conn
        self.peer = peer
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)

    def recv(self, timeout_s: float) -> bytes:
        """Bytes available within ``timeout_s`` (b"" on timeout); raises Closed when the peer is gone."""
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
                raise Closed(str(exc)) from None
        except OSError as exc:
            raise Closed(str(exc)) from None
        if not data:
            raise Closed("connection closed by the autopilot")
        return data

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + SEND_TIMEOUT_S
        while view:
            try:
                n = self.sock.send(view)
                view = view[n:]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise Closed(f"send blocked for {SEND_TIMEOUT_S:g} s (autopilot not reading)") from None
                select.select([], [self.sock], [], 0.05)
            except OSError as exc:
                raise Closed(str(exc)) from None

    def close(self) -> None:
        close_quietly(self.sock)


class SerialTransport:
    """HITL: the link's raw serial port. Opening raises what the link raises (InputError for a baud rate
    the tty cannot take, LinkError when the device cannot be opened); afterwards its errors end the session.
    An end of file (a USB port unplugged: the tty hangs up) ends it too."""

    def __init__(self, device: str, baud: int) -> None:
        self.peer = device
        self.port = _Serial(device, baud)

    def recv(self, timeout_s: float) -> bytes:
        try:
            data = serial_port.read_some(self.port.fd, timeout_s)
        except OSError as exc:
            raise Closed(f"{self.port.where}: read failed (unplugged?): {exc.strerror}") from None
        if data is None:
            raise Closed(f"{self.port.where}: end of file (unplugged?)")
        return data

    def send(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except LinkError as exc:
            raise Closed(str(exc)) from None

    def close(self) -> None:
        close_quietly(self.port)
