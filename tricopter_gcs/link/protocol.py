"""What the parameter, command and log code needs of a MAVLink connection: :class:`MavLink`, a typing
Protocol that :class:`tricopter_gcs.link.connection.Link` satisfies (and a test's stand-in may)."""
from __future__ import annotations

from typing import Any, Iterable, Protocol

from tricopter_gcs.link.param_wire import ParamCodec

__all__ = ["MavLink"]


class MavLink(Protocol):
    """A MAVLink 2 connection to one vehicle component: who it talks to, send by message name, receive by
    type with a time-out (None when nothing came), the monotonic time of the last frame from the vehicle."""

    url: str
    codec: ParamCodec
    target_system: int
    target_component: int
    autopilot: int
    vehicle_type: int
    last_rx_s: float
    rtt_s: float | None

    def send(self, name: str, **fields: Any) -> None: ...

    def recv(self, types: Iterable[str] | None = None, timeout_s: float = 1.0) -> Any: ...

    def close(self) -> None: ...
