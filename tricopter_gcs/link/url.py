"""Connection URLs: :func:`parse_url` turns the ``--url`` string into an :class:`Endpoint` (InputError, naming
the URL, when it is not one).

``udpin:HOST:PORT``     listen (bind) on HOST:PORT; replies go to the address the vehicle sent from
``udpout:HOST:PORT``    send to HOST:PORT from an ephemeral port (PX4 replies to the sender)
``udpout:HOST:PORT?local_port=L``  the same from local UDP port L. PX4 keeps the FIRST sender of a boot as its
                        partner for good: a later client on another ephemeral port hears nothing. Sending first
                        from the port the ground tools then listen on (``udpin:...:L``) makes every later tool
                        work (``sitl up --autopilot px4`` does this)
``tcp:HOST:PORT``       TCP client
``serial:DEVICE[:BAUD]`` or a bare ``/dev/...`` path: a serial port (default 57600 baud)
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

from tricopter_gcs.errors import InputError, cut

__all__ = ["Endpoint", "parse_url", "DEFAULT_URL", "DEFAULT_BAUD"]

DEFAULT_URL = "udpin:0.0.0.0:14550"
DEFAULT_BAUD = 57600


@dataclass(frozen=True)
class Endpoint:
    kind: str  # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD
    local_port: int = 0  # udpout only: the local port to send from (0 = ephemeral)


def _device_and_baud(spec: str, url: str) -> tuple[str, str]:
    """``DEVICE[:BAUD]``: the text after the last colon is the baud when it is a number. Device paths may hold
    colons (/dev/serial/by-path/...-usb-0:1:1.0-port0): a path that exists is taken whole; otherwise a
    non-numeric tail is a bad baud rate (InputError), not a device to try to open."""
    dev, sep, baud = spec.rpartition(":")
    if not sep:
        return spec, ""
    if baud.isdigit() and len(baud) <= 8:
        return dev, baud
    if os.path.exists(spec) or "/" in baud:
        return spec, ""
    raise InputError(f"--url {cut(url)}: baud rate {cut(baud)} is not a number (serial:DEVICE[:BAUD])")


def parse_url(url: str) -> Endpoint:
    """Parse a connection string (see module doc). Raises InputError naming the URL."""
    u = url.strip()
    if u.startswith("/dev/"):
        dev, baud = _device_and_baud(u, url)
        return Endpoint("serial", device=dev, baud=_baud(baud, url))
    kind, sep, rest = u.partition(":")
    if not sep:
        raise InputError(f"--url {cut(url)}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                         "serial:DEVICE[:BAUD] or /dev/DEVICE")
    kind = kind.lower()
    if kind in ("udpin", "udpout", "tcp", "udp"):
        if rest.startswith("//"):
            rest = rest[2:]
        local_port = 0
        rest, qsep, query = rest.partition("?")
        if qsep:
            key, _, val = query.partition("=")
            if kind != "udpout" or key != "local_port" or not val.isdigit() or len(val) > 5 or not 0 < int(val) <= 65535:
                raise InputError(f"--url {cut(url)}: the only option is udpout:HOST:PORT?local_port=1..65535")
            local_port = int(val)
        host, sep, port_s = rest.rpartition(":")
        if not sep:
            raise InputError(f"--url {cut(url)}: missing :PORT")
        try:
            port = int(port_s) if len(port_s) <= 6 else -1
        except ValueError:
            raise InputError(f"--url {cut(url)}: port {cut(port_s)} is not a number") from None
        if not 0 <= port <= 65535:
            raise InputError(f"--url {cut(url)}: port {cut(port_s)} outside 0..65535")
        if host and (len(host) > 253 or not re.fullmatch(r"[A-Za-z0-9_.:\[\]-]+", host)
                     or any(len(label) > 63 for label in host.split("."))):
            raise InputError(f"--url {cut(url)}: host {cut(host)} is not a host name or address")
        return Endpoint("udpin" if kind == "udp" else kind, host=host or "0.0.0.0", port=port, local_port=local_port)
    if kind == "serial":
        if rest.startswith("//"):
            rest = rest[2:]
        dev, baud = _device_and_baud(rest, url)
        if not dev:
            raise InputError(f"--url {cut(url)}: missing serial device")
        return Endpoint("serial", device=dev, baud=_baud(baud, url))
    raise InputError(f"--url {cut(url)}: unknown connection type {cut(kind)} (udpin, udpout, tcp, serial)")


def _baud(s: str, url: str) -> int:
    if not s:
        return DEFAULT_BAUD
    try:
        return int(s)
    except ValueError:
        raise InputError(f"--url {cut(url)}: baud rate {cut(s)} is not a number") from None
