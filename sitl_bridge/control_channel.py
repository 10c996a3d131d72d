"""The bridge's UDP control channel (``sitl bridge --control-port``, ``tricopter-gcs sitl fault``).

Each datagram is one command: a fault spec (``motor_failed=3``, see
:func:`~sitl_bridge.bridge_config.parse_faults`, applied on top of the current faults), ``faults SPEC``
(the same), or ``status``. The reply is one JSON object: ``ok``, the faults and the vehicle's state, or
``ok: false`` and the error.
"""
from __future__ import annotations

import json
import select
import socket
import threading
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from sitl_bridge.bridge_config import parse_faults
from sitl_bridge.plant import flight_state, tilt_deg
from sitl_bridge.transport import close_quietly

if TYPE_CHECKING:
    from sitl_bridge.bridge import Bridge

__all__ = ["ControlChannel", "execute"]

#: longest blocking wait, so that a stop request is seen within this time
POLL_S = 0.1


def execute(bridge: "Bridge", text: str) -> dict[str, Any]:
    """Run one control command on ``bridge``; returns the reply object."""
    cmd = text.strip()
    try:
        if cmd not in ("status", ""):
            if cmd.startswith("faults"):
                cmd = cmd[len("faults"):].strip()
            bridge.set_faults(parse_faults(cmd, base=bridge.faults))
    except ValueError as exc:
        return {"ok": False, "error": str(exc)}
    st = bridge.stats()
    t = bridge.truth()
    return {"ok": True, "faults": asdict(bridge.faults), "sessions": st.sessions, "connected": st.connected,
            "steps": st.steps, "sim_time_s": round(st.sim_time_s, 6), "armed": st.armed, "landed": t.landed,
            "state": flight_state(t), "tilt_deg": round(tilt_deg(t.q_frd_to_ned), 2),
            "pos_ned_m": [round(float(v), 4) for v in t.pos_ned_m]}


class ControlChannel:
    """A UDP socket on ``host:port`` (0: any free port) whose datagrams are answered by ``bridge``, in a
    daemon thread (:meth:`start`, :meth:`stop`)."""

    def __init__(self, bridge: "Bridge", host: str, port: int) -> None:
        self.bridge = bridge
        self.host = host
        self.requested_port = port
        self.sock: socket.socket | None = None
        self.port: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> int:
        """Bind the socket (idempotent); returns the port. OSError when the port is taken."""
        if self.sock is None:
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                u.bind((self.host, self.requested_port))
            except OSError:
                u.close()
                raise
            self.sock = u
            self.port = u.getsockname()[1]
        return self.port  # type: ignore[return-value]

    def start(self) -> None:
        self.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, daemon=True, name="sitl-bridge-control")
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def close(self) -> None:
        close_quietly(self.sock)
        self.sock = None

    def _serve(self) -> None:
        u = self.sock
        assert u is not None
        while not self._stop.is_set():
            r, _, _ = select.select([u], [], [], POLL_S)
            if not r:
                continue
            try:
                data, addr = u.recvfrom(4096)
            except OSError:
                continue
            try:
                reply = execute(self.bridge, data.decode("utf-8", "replace"))
            except Exception as exc:  # never let a bad datagram end the channel
                reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            try:
                u.sendto(json.dumps(reply).encode(), addr)
            except OSError:
                pass
