"""A small MAVLink router: the one owner of a vehicle's one port, shared by every ground tool.

A Pixhawk has one USB port or one telemetry radio, and a serial port can be opened by one program only. The
router opens it (``serial:DEVICE:BAUD``, a ``/dev/...`` path, or a UDP URL of :mod:`tricopter_gcs.link.url`)
and relays between it and local UDP endpoints:

- every whole MAVLink frame read from the port goes to every endpoint, one frame per datagram;
- every frame an endpoint sends is written to the port whole, one frame after the other: the router's one
  thread is the port's only writer, so frames of two clients never interleave on the wire.

Endpoints (each is a UDP socket of the router that sends to a fixed address and writes back what it hears):

- :attr:`Router.mavsdk_url` (``udpin://127.0.0.1:P``): MAVSDK's connection URL (MAVSDK binds P);
- :attr:`Router.link_url` (``udpin:127.0.0.1:Q``): the parameter/log link (:func:`~tricopter_gcs.link.connection.open_link`);
- one per ``--forward udp:HOST:PORT`` (QGroundControl listens on 14550; a logger anywhere).

Frames are found by their header (MAVLink 1 and 2, signed or not) and checked by their CRC where the message
is in the common dialect; bytes that do not start a valid frame are dropped one at a time until one does (a
radio's noise). Frames of message ids unknown to the dialect are passed on unchecked, as mavlink-router does.

The router runs in a daemon thread (:meth:`Router.start`, :meth:`Router.stop`; a context manager). It never
prints; :meth:`Router.stats` gives the counts and the measured byte rates.
"""
from __future__ import annotations

import collections
import logging
import os
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.link.codec import mavlink2
from tricopter_gcs.link.connection import _Serial, _UdpIn, _UdpOut
from tricopter_gcs.link.url import parse_url

__all__ = ["Router", "FrameSplitter", "parse_forward", "free_udp_port", "link_byte_rate"]

log = logging.getLogger(__name__)

#: bytes queued for the port beyond which new frames from the endpoints are dropped (whole): two seconds of
#: a 57600-baud radio; a client that floods a slow link must not delay the others' commands for longer
MAX_PENDING_S = 2.0
MIN_PENDING_BYTES = 4096
#: the window over which :meth:`Router.stats` measures the byte rates
RATE_WINDOW_S = 5.0
_MAX_FRAME = 280  # MAVLink 2: 10 header + 255 payload + 2 CRC + 13 signature


def _greeting() -> bytes:
    """A GCS HEARTBEAT of the router's own (component 191, beside the tools' 190) for a udpout vehicle."""
    from tricopter_gcs.link.codec import MavCodec

    return MavCodec(255, 191).encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                                     system_status=4, mavlink_version=3)


def link_byte_rate(baud: int) -> float:
    """Bytes per second a serial line at ``baud`` carries: 8N1 framing is 10 bits a byte."""
    return baud / 10.0


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nothing is bound to now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def parse_forward(spec: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` (or ``udpout:HOST:PORT``) -> (HOST, PORT). InputError naming the value otherwise."""
    kind, sep, rest = spec.strip().partition(":")
    host, sep2, port_s = rest.rpartition(":")
    if not sep or not sep2 or kind.lower() not in ("udp", "udpout") or not host or not port_s.isdigit() \
            or not 0 < int(port_s) <= 65535:
        raise InputError(f"--forward {spec!r}: expected udp:HOST:PORT (PORT 1..65535)")
    try:
        return socket.gethostbyname(host), int(port_s)
    except OSError as exc:
        raise InputError(f"--forward {spec!r}: cannot resolve {host!r}: {exc}") from None


class FrameSplitter:
    """Splits a byte stream into whole MAVLink frames. :meth:`feed` returns the frames completed by the new
    bytes; a partial frame waits for the next call. Bad bytes are counted in :attr:`bad_bytes`."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_bytes = 0
        self.frames = 0
        self.unchecked = 0   # frames of message ids the dialect does not know (passed on without a CRC check)

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._buf
        buf += data
        out: list[bytes] = []
        i, n = 0, len(buf)
        while i < n:
            stx = buf[i]
            if stx == 0xFD:
                if n - i < 10:
                    break
                plen, incompat = buf[i + 1], buf[i + 2]
                if incompat & ~0x01:  # only the signing flag is defined
                    i += 1
                    self.bad_bytes += 1
                    continue
                end = i + 12 + plen + (13 if incompat & 0x01 else 0)
                msgid = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
                crc_end = i + 10 + plen
            elif stx == 0xFE:
                if n - i < 6:
                    break
                plen = buf[i + 1]
                end = i + 8 + plen
                msgid = buf[i + 5]
                crc_end = i + 6 + plen
            else:
                i += 1
                self.bad_bytes += 1
                continue
            if end > n:
                # a frame still arriving, or a noise byte that looks like a start with a long length: a whole
                # checked frame further on says it was noise (else a stray 0xFE would hold back up to 260 bytes)
                j = self._next_checked_frame(buf, i + 1, n)
                if j is None:
                    break
                self.bad_bytes += j - i
                i = j
                continue
            if not self._crc_ok(buf, i, crc_end, msgid):
                i += 1   # not a frame after all: look for the next start byte inside it
                self.bad_bytes += 1
                continue
            out.append(bytes(buf[i:end]))
            self.frames += 1
            i = end
        del buf[:i]
        if len(buf) > 4 * _MAX_FRAME:  # cannot happen with whole frames; bounds memory on garbage anyway
            self.bad_bytes += len(buf) - _MAX_FRAME
            del buf[:-_MAX_FRAME]
        return out

    def _next_checked_frame(self, buf: bytearray, j: int, n: int) -> int | None:
        """Index of the first complete frame of a known message with a good CRC in ``buf[j:n]``, or None."""
        while j < n - 7:
            stx = buf[j]
            if stx == 0xFD and n - j >= 10 and not buf[j + 2] & ~0x01:
                plen = buf[j + 1]
                end = j + 12 + plen + (13 if buf[j + 2] & 0x01 else 0)
                msgid, crc_end = buf[j + 7] | buf[j + 8] << 8 | buf[j + 9] << 16, j + 10 + plen
            elif stx == 0xFE:
                plen = buf[j + 1]
                end, msgid, crc_end = j + 8 + plen, buf[j + 5], j + 6 + plen
            else:
                j += 1
                continue
            if end <= n and msgid in mavlink2.mavlink_map and self._crc_ok(buf, j, crc_end, msgid, count=False):
                return j
            j += 1
        return None

    def _crc_ok(self, buf: bytearray, i: int, crc_end: int, msgid: int, count: bool = True) -> bool:
        entry = mavlink2.mavlink_map.get(msgid)
        if entry is None:
            self.unchecked += count
            return True
        crc = mavlink2.x25crc(bytes(buf[i + 1:crc_end]))
        crc.accumulate(bytes([entry.crc_extra]))
        return crc.crc == (buf[crc_end] | buf[crc_end + 1] << 8)


@dataclass
class _Endpoint:
    name: str
    dest: tuple[str, int]
    sock: socket.socket
    splitter: FrameSplitter = field(default_factory=FrameSplitter)
    frames_to: int = 0      # frames from the vehicle sent to this endpoint
    frames_from: int = 0    # frames from this endpoint queued for the vehicle
    send_errors: int = 0    # nobody listening (yet): ICMP port unreachable
    heard: bool = False


class _SerialPort(_Serial):
    """The link's serial port (opened the same way), read and written without blocking by the router."""

    def __init__(self, device: str, baud: int) -> None:
        super().__init__(device, baud)
        self.stream = True

    def fileno(self) -> int:
        return self.fd

    def read(self) -> bytes:
        try:
            data = os.read(self.fd, 65536)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise LinkError(f"{self.where}: read failed (unplugged?): {exc.strerror}") from None
        if not data:
            raise LinkError(f"{self.where}: end of file (unplugged?)")
        return data

    def write(self, data: bytes | memoryview) -> int:
        try:
            return os.write(self.fd, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise LinkError(f"{self.where}: write failed: {exc.strerror}") from None

    def close(self) -> None:
        os.close(self.fd)


class _UdpPort:
    """The vehicle's port as UDP (a telemetry bridge on Wi-Fi, or SITL): one datagram per frame written."""

    def __init__(self, url: str) -> None:
        ep = parse_url(url)
        self.t = _UdpIn(ep.host, ep.port) if ep.kind == "udpin" else _UdpOut(ep.host, ep.port, ep.local_port)
        self.where = url
        self.stream = False
        #: a udpout vehicle (PX4's 18570+N, a Wi-Fi bridge) sends only to a ground station it has heard
        self.greet = ep.kind == "udpout"

    def fileno(self) -> int:
        return self.t.sock.fileno()

    def read(self) -> bytes:
        return self.t.read(0.0)

    def write(self, data: bytes | memoryview) -> int:
        self.t.write(bytes(data))
        return len(data)

    def close(self) -> None:
        self.t.close()


class Router:
    """Owner of the vehicle's port ``url`` and its local endpoints (see the module doc).

    ``mavsdk`` / ``link``: make the MAVSDK and the parameter/log endpoints; ``forwards``: ``udp:HOST:PORT``
    specs. Bad URLs or forward specs raise InputError, a port that cannot be opened LinkError, both before any
    thread starts."""

    def __init__(self, url: str, *, forwards: Sequence[str] = (), mavsdk: bool = True, link: bool = True) -> None:
        ep = parse_url(url)
        if ep.kind == "tcp":
            raise InputError(f"--url {url!r}: the router takes a serial port or a UDP URL, not tcp")
        fwd = [parse_forward(f) for f in forwards]
        self.url = url
        self.baud: int | None = ep.baud if ep.kind == "serial" else None
        self._port: Any = _SerialPort(ep.device, ep.baud) if ep.kind == "serial" else _UdpPort(url)
        self.endpoints: list[_Endpoint] = []
        self.mavsdk_url: str | None = None
        self.link_url: str | None = None
        try:
            if mavsdk:
                p = free_udp_port()
                self._add("mavsdk", ("127.0.0.1", p))
                self.mavsdk_url = f"udpin://127.0.0.1:{p}"
            if link:
                q = free_udp_port()
                self._add("link", ("127.0.0.1", q))
                self.link_url = f"udpin:127.0.0.1:{q}"
            for host, port in fwd:
                self._add(f"forward {host}:{port}", (host, port))
        except OSError as exc:
            self._close_all()
            raise LinkError(f"router: cannot open a local UDP endpoint: {exc.strerror}") from None
        self._from_vehicle = FrameSplitter()
        self._out: collections.deque[bytes] = collections.deque()
        self._out_bytes = 0
        self._cur: memoryview | None = None
        rate = link_byte_rate(self.baud) if self.baud else 1e6
        self.max_pending_bytes = max(MIN_PENDING_BYTES, int(rate * MAX_PENDING_S))
        self.bytes_from_vehicle = 0
        self.bytes_to_vehicle = 0
        self.frames_from_vehicle = 0
        self.frames_to_vehicle = 0
        self.frames_dropped = 0
        self._rx_log: collections.deque[tuple[float, int]] = collections.deque()
        self._tx_log: collections.deque[tuple[float, int]] = collections.deque()
        self.error: str | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None
        self.t_start = time.monotonic()

    def _add(self, name: str, dest: tuple[str, int]) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1" if dest[0].startswith("127.") else "0.0.0.0", 0))
        s.setblocking(False)
        self.endpoints.append(_Endpoint(name, dest, s))

    # ------------------------------------------------------------------ life
    def start(self) -> "Router":
        self._thread = threading.Thread(target=self._run, name=f"router {self.url}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (frames still queued for the port are written first, for up to ``timeout_s``) and
        close the port and the endpoints."""
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout_s + 1.0)
            self._thread = None
        self._close_all()

    def _close_all(self) -> None:
        for e in self.endpoints:
            e.sock.close()
        try:
            self._port.close()
        except OSError:
            pass
        for fd in (getattr(self, "_wake_r", None), getattr(self, "_wake_w", None)):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._wake_r = self._wake_w = None  # type: ignore[assignment]

    def __enter__(self) -> "Router":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        port = self._port
        by_fd = {e.sock.fileno(): e for e in self.endpoints}
        rlist = [port.fileno(), self._wake_r, *by_fd]
        drain_until: float | None = None
        greet = getattr(port, "greet", False)
        t_greet = 0.0
        try:
            while True:
                if greet and not self.bytes_from_vehicle and time.monotonic() - t_greet >= 1.0:
                    t_greet = time.monotonic()
                    port.write(_greeting())
                if self._stop.is_set():
                    if drain_until is None:
                        drain_until = time.monotonic() + 1.0
                    if not self._out and self._cur is None or time.monotonic() > drain_until:
                        return
                wlist = [port.fileno()] if (self._out or self._cur is not None) else []
                r, w, _ = select.select(rlist, wlist, [], 0.2)
                now = time.monotonic()
                for fd in r:
                    if fd == port.fileno():
                        self._from_port(now)
                    elif fd == self._wake_r:
                        os.read(self._wake_r, 64)
                    else:
                        self._from_endpoint(by_fd[fd])
                if w:
                    self._to_port(now)
        except LinkError as exc:
            self.error = str(exc)
            log.warning("router stopped: %s", exc)
        except Exception as exc:  # pragma: no cover - a bug; keep the reason for the caller
            self.error = f"{type(exc).__name__}: {exc}"
            log.exception("router")

    def _from_port(self, now: float) -> None:
        data = self._port.read()
        if not data:
            return
        self.bytes_from_vehicle += len(data)
        self._rx_log.append((now, len(data)))
        for f in self._from_vehicle.feed(data):
            self.frames_from_vehicle += 1
            for e in self.endpoints:
                try:
                    e.sock.sendto(f, e.dest)
                    e.frames_to += 1
                except OSError:  # nobody listens there (yet), or its buffer is full: that client's loss
                    e.send_errors += 1

    def _from_endpoint(self, e: _Endpoint) -> None:
        while True:
            try:
                data, _addr = e.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable of an earlier send
                e.send_errors += 1
                return
            e.heard = True
            for f in e.splitter.feed(data):
                e.frames_from += 1
                if self._out_bytes + len(f) > self.max_pending_bytes:
                    self.frames_dropped += 1
                    continue
                self._out.append(f)
                self._out_bytes += len(f)

    def _to_port(self, now: float) -> None:
        """Write queued frames while the port takes them; a frame the port took in part is finished before
        the next one starts."""
        port = self._port
        while True:
            if self._cur is None:
                if not self._out:
                    return
                f = self._out.popleft()
                self._out_bytes -= len(f)
                self._cur = memoryview(f)
                self.frames_to_vehicle += 1
            n = port.write(self._cur)
            if n:
                self.bytes_to_vehicle += n
                self._tx_log.append((now, n))
            self._cur = self._cur[n:] if n < len(self._cur) else None
            if self._cur is not None:
                return  # the port is full: the rest of this frame when it is writable again

    # ------------------------------------------------------------------ figures
    @staticmethod
    def _rate(entries: collections.deque, now: float, t0: float) -> float:
        while entries and entries[0][0] < now - RATE_WINDOW_S:
            entries.popleft()
        span = min(RATE_WINDOW_S, now - t0)
        return sum(n for _, n in entries) / span if span > 0.05 else 0.0

    def stats(self) -> dict[str, Any]:
        now = time.monotonic()
        return {
            "url": self.url, "baud": self.baud,
            "link_limit_B_s": link_byte_rate(self.baud) if self.baud else None,
            "bytes_from_vehicle": self.bytes_from_vehicle, "bytes_to_vehicle": self.bytes_to_vehicle,
            "frames_from_vehicle": self.frames_from_vehicle, "frames_to_vehicle": self.frames_to_vehicle,
            "frames_dropped": self.frames_dropped, "bad_bytes": self._from_vehicle.bad_bytes,
            "rx_B_s": round(self._rate(self._rx_log, now, self.t_start), 1),
            "tx_B_s": round(self._rate(self._tx_log, now, self.t_start), 1),
            "endpoints": [{"name": e.name, "dest": f"{e.dest[0]}:{e.dest[1]}", "frames_to": e.frames_to,
                           "frames_from": e.frames_from} for e in self.endpoints],
            "error": self.error,
        }


def needs_router(url: str | None, forwards: Iterable[str] = ()) -> bool:
    """Whether a command given ``url`` should open it through a :class:`Router`: a serial port (one owner
    only), or any port with ``--forward`` listeners."""
    if url is None or url == "none":
        return False
    return parse_url(url).kind == "serial" or bool(list(forwards))


def open_routed_link(url: str, forwards: Sequence[str] = (), **kw: Any) -> Any:
    """:func:`~tricopter_gcs.link.connection.open_link` on ``url``, through a :class:`Router` when
    :func:`needs_router` says so (a serial port, or ``forwards`` given): the router is the port's owner, the
    link talks to its link endpoint, and closing the link stops the router. Same errors as ``open_link``."""
    from tricopter_gcs.link.connection import open_link

    if not needs_router(url, forwards):
        return open_link(url, **kw)
    r = Router(url, forwards=forwards, mavsdk=False, link=True).start()
    give_up = kw.pop("give_up", None)

    def why() -> str | None:
        return (f"the router on {url} stopped: {r.error}" if r.error else None) or (give_up() if give_up else None)

    try:
        link = open_link(r.link_url, give_up=why, **kw)
    except BaseException as exc:
        r.stop()
        if isinstance(exc, LinkError):
            raise LinkError(str(exc).replace(str(r.link_url), url)) from None
        raise
    link.url = url
    link.router = r
    link.on_close.append(r.stop)
    return link
