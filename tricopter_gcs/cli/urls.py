"""`--url` / `--instance N` for every command that talks to a vehicle.

A SITL loop started with ``tricopter-gcs sitl up --instance N`` (reference vehicle or real PX4) serves ground
tools on UDP 14550+N and MAVSDK on UDP 14540+N of the loopback interface, PX4's own numbering. ``--instance N``
stands for those URLs; ``--url`` names any other link (a Pixhawk's USB, a telemetry radio, a network
address). Without either, the command listens on every interface on 14550, where a vehicle or QGroundControl
forwarding sends by default.
"""
from __future__ import annotations

import argparse
from typing import Any

from tricopter_gcs.errors import InputError

__all__ = ["GCS_PORT_BASE", "API_PORT_BASE", "MAX_INSTANCE", "gcs_url", "api_url", "add_url_options",
           "resolve_url", "check_instance"]

GCS_PORT_BASE = 14550
API_PORT_BASE = 14540
MAX_INSTANCE = 1000


def check_instance(n: int) -> int:
    if not 0 <= n <= MAX_INSTANCE:
        raise InputError(f"--instance {n}: expected 0..{MAX_INSTANCE}")
    return n


def gcs_url(instance: int) -> str:
    """The parameter / log / command link of SITL instance N, as `sitl up` prints it when ready."""
    return f"udpin:127.0.0.1:{GCS_PORT_BASE + check_instance(instance)}"


def api_url(instance: int) -> str:
    """The MAVSDK link of SITL instance N."""
    return f"udpin://127.0.0.1:{API_PORT_BASE + check_instance(instance)}"


def add_url_options(p: argparse.ArgumentParser, default_url: str, forward: bool = False) -> None:
    """``--url URL`` or ``--instance N`` (one of them; neither: ``default_url``); with ``forward``, also the
    repeatable ``--forward udp:HOST:PORT`` of the router (link/router.py)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--url", default=None,
                   help=f"vehicle connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                        f"serial:DEVICE[:BAUD] or /dev/DEVICE (default {default_url})")
    g.add_argument("--instance", type=int, default=None, metavar="N",
                   help=f"the SITL loop 'sitl up --instance N' started: --url udpin:127.0.0.1:{GCS_PORT_BASE}+N")
    p.set_defaults(_default_url=default_url)
    if forward:
        p.add_argument("--forward", action="append", default=[], metavar="udp:HOST:PORT",
                       help="also relay the vehicle's link to this UDP address (QGroundControl, a logger); "
                            "repeatable. A serial port is always opened through the router (link/router.py)")


def resolve_url(args: Any) -> str:
    """The URL the parsed options name (``--url``, else ``--instance``, else the default)."""
    url = getattr(args, "url", None)
    if url:
        return url
    n = getattr(args, "instance", None)
    if n is not None:
        return gcs_url(n)
    return getattr(args, "_default_url")


#: the notice comes when the first heartbeat has not arrived after this long (PX4 sends one a second)
NOTICE_AFTER_S = 1.0


def heartbeat_notice(url: str, timeout_s: float, stream: Any = None, after_s: float = NOTICE_AFTER_S):
    """A ``give_up`` callback for :func:`tricopter_gcs.link.connection.open_link` that never gives up but
    writes one line on ``stream`` (stderr) once the wait has lasted ``after_s``: a silent wait of up to
    ``timeout_s`` would look like a hang."""
    import sys
    import time

    t0 = time.monotonic()
    said = [False]
    out = stream if stream is not None else sys.stderr

    def check() -> None:
        if not said[0] and time.monotonic() - t0 >= after_s:
            said[0] = True
            out.write(f"waiting for a heartbeat on {url} (up to {timeout_s:g} s)...\n")
            out.flush()
        return None

    return check


def open_vehicle(url: str, heartbeat_timeout_s: float = 5.0, forwards: Any = (), **kw: Any):
    """:func:`open_link` with the waiting notice on stderr, through the router when the port is serial or
    ``forwards`` are given (:func:`tricopter_gcs.link.router.open_routed_link`)."""
    from tricopter_gcs.link.router import open_routed_link

    return open_routed_link(url, forwards, heartbeat_timeout_s=heartbeat_timeout_s,
                            give_up=heartbeat_notice(url, heartbeat_timeout_s), **kw)
