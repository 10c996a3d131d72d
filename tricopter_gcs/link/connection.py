"""One MAVLink 2 connection to one vehicle, chosen by a URL-like string.

>>> link = open_link("udpin:0.0.0.0:14550")          # doctest: +SKIP
>>> link.target_system, link.target_component         # from the vehicle's heartbeat
>>> link.send("PARAM_REQUEST_LIST", target_system=link.target_system, target_component=link.target_component)
>>> msg = link.recv(types={"PARAM_VALUE"}, timeout_s=1.0)   # None on timeout
>>> link.close()

The URL forms (``udpin``, ``udpout``, ``tcp``, ``serial``) are parsed by :mod:`tricopter_gcs.link.url`.

MAVLink 2 is selected explicitly (pymavlink's v2.0 dialect via :class:`~tricopter_gcs.link.codec.MavCodec`),
never through the ``MAVLINK20`` environment variable. While waiting for the vehicle and during every
:meth:`Link.recv`, a GCS HEARTBEAT goes out once per second so that ``udpout`` and serial vehicles learn
about us. pymavlink stays inside this package.
"""
from __future__ import annotations

import collections
import functools
import logging
import os
import select
import socket
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.link import serial_port
from tricopter_gcs.link.codec import message_id
from tricopter_gcs.link.param_wire import ParamCodec
from tricopter_gcs.link.url import DEFAULT_URL, parse_url
from tricopter_gcs.px4.modes import MAV_MODE_FLAG_SAFETY_ARMED

__all__ = ["Link", "open_link", "load_signing_key", "HEARTBEAT_TIMEOUT_S"]

log = logging.getLogger(__name__)

HEARTBEAT_TIMEOUT_S = 5.0
GCS_HEARTBEAT_PERIOD_S = 1.0
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6


def load_signing_key(path: str | os.PathLike[str]) -> bytes:
    """A MAVLink 2 signing key file: 32 raw bytes, or 64 hexadecimal characters (whitespace ignored)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read signing key: {exc.strerror}") from None
    if len(data) == 32:
        return data
    txt = data.decode("ascii", "replace").strip()
    if len(txt) == 64:
        try:
            return bytes.fromhex(txt)
        except ValueError:
            pass
    raise InputError(f"{p}: signing key must be 32 raw bytes or 64 hex characters, got {len(data)} bytes")


# --------------------------------------------------------------------------------------------------------
# transports: read(timeout_s) -> bytes, write(bytes), close()


#: receive buffer asked for on UDP links (the kernel caps it at net.core.rmem_max). The default 208 KiB holds
#: well under a second of PX4 SITL's GCS streams at --speed max: a reader that a loaded machine starves for
#: longer would lose datagrams, parameter replies among them
UDP_RCVBUF_BYTES = 4 << 20


def _udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    except OSError:  # refused: the default stays
        pass
    return sock


class _UdpIn:
    datagrams = True  # each read is one datagram of whole frames

    def __init__(self, host: str, port: int) -> None:
        self.sock = _udp_socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"udpin:{host}:{port}: cannot bind: {exc.strerror}") from None
        self.peer: tuple[str, int] | None = None
        self.last_addr: tuple[str, int] | None = None

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not r:
            return b""
        data, addr = self.sock.recvfrom(65535)
        self.last_addr = addr  # the Link replies to the address its target system sends from
        if self.peer is None:
            self.peer = addr
        return data

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
            except OSError as exc:
                raise LinkError(f"send to {self.peer[0]}:{self.peer[1]} failed: {exc.strerror}") from None

    def close(self) -> None:
        self.sock.close()


class _UdpOut(_UdpIn):
    def __init__(self, host: str, port: int, local_port: int = 0) -> None:
        self.sock = _udp_socket()
        if local_port:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", local_port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"udpout:{host}:{port}: cannot bind local port {local_port}: {exc.strerror}") from None
        try:
            self.peer = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"udpout:{host}:{port}: cannot resolve host: {exc}") from None
        self._fixed = self.peer

    def read(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not r:
            return b""
        try:
            data, _addr = self.sock.recvfrom(65535)
        except ConnectionRefusedError:
            return b""  # ICMP port unreachable from an earlier send: nobody listens (yet)
        return data

    def write(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self._fixed)
        except ConnectionRefusedError:
            pass
        except OSError as exc:
            raise LinkError(f"send to {self._fixed[0]}:{self._fixed[1]} failed: {exc.strerror}") from None


class _Tcp:
    def __init__(self, host: str, port: int, timeout_s: float) -> None:
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise LinkError(f"tcp:{host}:{port}: cannot connect: {exc.strerror or exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.where = f"tcp:{host}:{port}"

    def read(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not r:
            return b""
        try:
            data = self.sock.recv(65535)
        except OSError as exc:
            raise LinkError(f"{self.where}: connection lost: {exc.strerror}") from None
        if not data:
            raise LinkError(f"{self.where}: connection closed by the vehicle")
        return data

    def write(self, data: bytes) -> None:
        try:
            self.sock.sendall(data)
        except OSError as exc:
            raise LinkError(f"{self.where}: connection lost: {exc.strerror}") from None

    def close(self) -> None:
        self.sock.close()


class _Serial:
    """Raw termios serial port (:mod:`tricopter_gcs.link.serial_port`). USB CDC ports (a Pixhawk's
    /dev/ttyACM0) ignore the baud."""

    def __init__(self, device: str, baud: int) -> None:
        if baud not in serial_port.BAUDS:
            raise InputError(f"serial:{device}:{baud}: unsupported baud rate (use one of {sorted(serial_port.BAUDS)})")
        try:
            self.fd = serial_port.open_raw(device, baud)
        except OSError as exc:
            raise LinkError(f"serial:{device}: cannot open: {exc.strerror}") from None
        self.where = f"serial:{device}"

    def read(self, timeout_s: float) -> bytes:
        try:
            data = serial_port.read_some(self.fd, timeout_s, 4096)
        except OSError as exc:
            raise LinkError(f"{self.where}: read failed (unplugged?): {exc.strerror}") from None
        return data or b""

    def write(self, data: bytes) -> None:
        try:
            serial_port.write_all(self.fd, data, 1.0)
        except TimeoutError:
            raise LinkError(f"{self.where}: write blocked for 1 s") from None
        except OSError as exc:
            raise LinkError(f"{self.where}: write failed: {exc.strerror}") from None

    def close(self) -> None:
        os.close(self.fd)


# --------------------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _ids_of(names: frozenset[str]) -> frozenset[int] | None:
    """Message ids of ``names`` plus HEARTBEAT's; None (decode everything) if a name is not a message."""
    try:
        return frozenset({message_id(n) for n in names} | {message_id("HEARTBEAT")})
    except AttributeError:
        return None


class Link:
    """A MAVLink 2 connection to one vehicle component. Create it with :func:`open_link`.

    Attributes: ``target_system``, ``target_component`` (the vehicle), ``autopilot`` and ``vehicle_type``
    (from its HEARTBEAT), ``url``, ``codec`` (:class:`~tricopter_gcs.link.param_wire.ParamCodec`),
    ``last_heartbeat`` (message), ``last_rx_s`` (monotonic time of the last frame from the target).
    """

    def __init__(self, transport: Any, codec: ParamCodec, url: str) -> None:
        self._t = transport
        self.codec = codec
        self.url = url
        self.target_system = 0
        self.target_component = 0
        self.autopilot = 0
        self.vehicle_type = 0
        self.last_heartbeat: Any = None
        self.last_heartbeat_s = 0.0
        self.last_rx_s = time.monotonic()
        self._queue: collections.deque = collections.deque()
        self._next_hb_s = 0.0
        self._closed = False
        self.frames_sent = 0
        self.rtt_s: float | None = None  # smoothed request/answer round trip (set by the parameter protocol)
        self.on_close: list[Callable[[], None]] = []  # run after the transport closes (e.g. stop a router)

    # -- sending -------------------------------------------------------------------------------------
    def send(self, name: str, **fields: Any) -> None:
        """Send message ``name`` (e.g. ``"PARAM_SET"``); PARAM_SET / PARAM_VALUE accept ``param_value_raw``
        (4 bytes) instead of ``param_value`` for exact INT32 bits."""
        self.send_bytes(self.codec.encode(name, **fields))

    def send_bytes(self, frame: bytes) -> None:
        self._t.write(frame)
        self.frames_sent += 1

    def _heartbeat_tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb_s:
            self._next_hb_s = now + GCS_HEARTBEAT_PERIOD_S
            self.send("HEARTBEAT", type=MAV_TYPE_GCS, autopilot=MAV_AUTOPILOT_INVALID, base_mode=0,
                      custom_mode=0, system_status=4, mavlink_version=3)

    # -- receiving -----------------------------------------------------------------------------------
    def _pump(self, timeout_s: float, only: frozenset[int] | None = None) -> None:
        data = self._t.read(timeout_s)
        if data:
            addr = getattr(self._t, "last_addr", None)
            msgs = self.codec.parse(data, only, datagram=getattr(self._t, "datagrams", False))
            if self.target_system and self.target_system in self.codec.skipped_systems:
                self.last_rx_s = time.monotonic()  # heard from, though nothing of it was kept
            for m in msgs:
                # udpin with several vehicles on one port: send to the one that is the target
                if addr is not None:
                    m.link_addr = addr
                    if self.target_system and m.get_srcSystem() == self.target_system:
                        self._t.peer = addr
                self._queue.append(m)

    def _accept(self, m: Any) -> bool:
        """Book-keeping for every message; True if it comes from the target."""
        if self.target_system and m.get_srcSystem() != self.target_system:
            return False
        if self.target_component and m.get_srcComponent() != self.target_component and \
                m.get_type() in ("HEARTBEAT",):
            return False
        self.last_rx_s = time.monotonic()
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == self.target_component:
            self.last_heartbeat = m
            self.last_heartbeat_s = self.last_rx_s
        return True

    def recv(self, types: Iterable[str] | None = None, timeout_s: float = 1.0) -> Any:
        """Next message from the target system (of one of ``types`` if given), or None after ``timeout_s``.
        Messages of other types are consumed (book-keeping only)."""
        want = None if types is None else {t.upper() for t in ([types] if isinstance(types, str) else types)}
        # frames of other types are not decoded at all (HEARTBEAT always is: the book-keeping needs it)
        only = None if want is None else _ids_of(frozenset(want))
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            while self._queue:
                self._heartbeat_tick()  # also while a backlog is read: a busy reader must not go silent
                m = self._queue.popleft()
                if not self._accept(m):
                    continue
                if want is None or m.get_type() in want:
                    return m
            self._heartbeat_tick()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._pump(min(left, GCS_HEARTBEAT_PERIOD_S), only)

    @property
    def armed(self) -> bool:
        """True if the vehicle's last HEARTBEAT had MAV_MODE_FLAG_SAFETY_ARMED."""
        hb = self.last_heartbeat
        return bool(hb is not None and hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_heartbeat(self, timeout_s: float = HEARTBEAT_TIMEOUT_S, after_s: float | None = None) -> Any:
        """Wait for a HEARTBEAT from the target newer than ``after_s`` (monotonic); LinkError on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LinkError(f"{self.url}: no heartbeat from vehicle {self.target_system} within {timeout_s:g} s")
            m = self.recv(types={"HEARTBEAT"}, timeout_s=left)
            if m is not None and m.get_srcComponent() == self.target_component and \
                    (after_s is None or self.last_heartbeat_s > after_s):
                return m

    def request_autopilot_version(self, timeout_s: float = 1.5) -> Any:
        """AUTOPILOT_VERSION via MAV_CMD_REQUEST_MESSAGE (512, param1 = 148); None if the vehicle is silent."""
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                self.send("COMMAND_LONG", target_system=self.target_system,
                          target_component=self.target_component, command=512, confirmation=0,
                          param1=148, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0)
                next_send = time.monotonic() + 0.5
            m = self.recv(types={"AUTOPILOT_VERSION"}, timeout_s=min(0.1, max(0.0, deadline - time.monotonic())))
            if m is not None:
                return m
        return None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._t.close()
            for fn in self.on_close:
                fn()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def open_link(
    url: str = DEFAULT_URL,
    *,
    source_system: int = 255,
    source_component: int = 190,
    signing_key_file: str | os.PathLike[str] | None = None,
    target_system: int | None = None,
    target_component: int | None = None,
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    give_up: Callable[[], str | None] | None = None,
) -> Link:
    """Open ``url``, wait up to ``heartbeat_timeout_s`` for a vehicle HEARTBEAT and return the :class:`Link`.
    ``give_up`` is asked every 0.5 s of the wait: a reason (e.g. the vehicle's process has exited) ends it at
    once with a LinkError that says so.

    The target is the first heartbeat from an autopilot (autopilot field not MAV_AUTOPILOT_INVALID), or the
    given ``target_system`` / ``target_component``. Raises LinkError (exit 3) when no vehicle answers and
    InputError (exit 2) for a bad URL or key file.
    """
    ep = parse_url(url)
    key = load_signing_key(signing_key_file) if signing_key_file is not None else None
    codec = ParamCodec(source_system=source_system, source_component=source_component, signing_key=key)
    if ep.kind == "udpin":
        t: Any = _UdpIn(ep.host, ep.port)
    elif ep.kind == "udpout":
        t = _UdpOut(ep.host, ep.port, ep.local_port)
    elif ep.kind == "tcp":
        t = _Tcp(ep.host, ep.port, heartbeat_timeout_s)
    else:
        t = _Serial(ep.device, ep.baud)
    link = Link(t, codec, url)
    try:
        deadline = time.monotonic() + heartbeat_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                who = "" if target_system is None else f" {target_system}"
                raise LinkError(f"{url}: no heartbeat from vehicle{who} within {heartbeat_timeout_s:g} s")
            why = give_up() if give_up is not None else None
            if why:
                raise LinkError(f"{url}: stopped waiting for a heartbeat: {why}")
            m = link.recv(types={"HEARTBEAT"}, timeout_s=min(left, 0.5) if give_up is not None else left)
            if m is None:
                continue
            if target_system is not None and m.get_srcSystem() != target_system:
                continue
            if target_component is not None and m.get_srcComponent() != target_component:
                continue
            if target_component is None and m.autopilot == MAV_AUTOPILOT_INVALID:
                continue  # a GCS or companion, not the autopilot
            link.target_system = m.get_srcSystem()
            link.target_component = m.get_srcComponent()
            if getattr(m, "link_addr", None) is not None:
                link._t.peer = m.link_addr
            link.autopilot = m.autopilot
            link.vehicle_type = m.type
            link.last_heartbeat = m
            link.last_heartbeat_s = time.monotonic()
            link.last_rx_s = link.last_heartbeat_s
            log.info("%s: vehicle %d component %d (autopilot %d, type %d)", url, link.target_system,
                     link.target_component, m.autopilot, m.type)
            return link
    except BaseException:
        link.close()
        raise
