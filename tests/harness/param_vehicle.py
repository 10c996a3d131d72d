"""Helpers for the parameter tests: a PX4-semantics parameter vehicle on loopback UDP (OS-assigned ports)."""
from __future__ import annotations

import contextlib
from typing import Iterator

from sitl_bridge.param_vehicle import LossyUdpProxy, ParamResponder
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.link.param_options import ProtocolOptions

#: fast heartbeats so that connecting and reboot detection take tens of milliseconds
HB_S = 0.05


@contextlib.contextmanager
def vehicle(**kw) -> Iterator[ParamResponder]:
    kw.setdefault("heartbeat_period_s", HB_S)
    kw.setdefault("reboot_s", 0.4)
    r = ParamResponder(**kw).start()
    try:
        yield r
    finally:
        r.close()


@contextlib.contextmanager
def link_to(url: str, **kw):
    kw.setdefault("heartbeat_timeout_s", 5.0)
    link = open_link(url, **kw)
    try:
        yield link
    finally:
        link.close()


@contextlib.contextmanager
def lossy(port: int, **kw) -> Iterator[LossyUdpProxy]:
    p = LossyUdpProxy(port, **kw).start()
    try:
        yield p
    finally:
        p.close()


def snapshot_raw(r: ParamResponder) -> dict[str, bytes]:
    """Every parameter's raw 4 bytes (used or not): 'exactly as before' means these are equal."""
    with r.lock:
        s = r.server
        return {n: s.raw(n) for n in s.params(used_only=False)}


OPTS = ProtocolOptions()
