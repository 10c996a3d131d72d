"""The power switch of a ``sitl up --autopilot px4`` loop: a UDP channel on 127.0.0.1:25700+N over which
``tricopter-gcs sitl reboot --instance N`` asks the loop to power-cycle PX4 (where no loop answers, that
command reboots the instance's autopilot over MAVLink instead: the reference vehicle accepts it, as a
Pixhawk does).

Why a channel of its own: PX4 SITL answers MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with MAV_RESULT_DENIED (the
reboot branch of ``src/modules/commander/Commander.cpp`` is compiled only with CONFIG_BOARDCTL_RESET, which
the POSIX build lacks), so the only way to reboot it is to stop the process and start it again, which only
the process that started it can do.

Each request is one datagram (``reboot`` or ``status``). The loop answers with datagrams of one JSON object
each: ``{"progress": TEXT}`` while it works, then one final object with ``ok`` (true, and the loop's report)
or ``ok: false`` and ``error`` (``refused: true`` when nothing was changed).
"""
from __future__ import annotations

import json
import select
import socket
import time
from typing import Any, Callable

from tricopter_gcs.errors import InputError, LinkError

__all__ = ["SUPERVISOR_BASE_PORT", "supervisor_port", "Supervisor", "request", "NoLoopError"]

#: above every bridge control port (24600+N for reference instances up to 1000)
SUPERVISOR_BASE_PORT = 25700
MAX_DATAGRAM = 65000


class NoLoopError(LinkError):
    """Nothing answered on the instance's reboot channel: no ``sitl up --autopilot px4`` runs there."""


def supervisor_port(instance: int) -> int:
    return SUPERVISOR_BASE_PORT + instance


class Supervisor:
    """The loop's end: bound at start, polled between the loop's checks, answered in JSON datagrams."""

    def __init__(self, instance: int, host: str = "127.0.0.1") -> None:
        self.port = supervisor_port(instance)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, self.port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot open the loop's reboot channel udp {host}:{self.port} ({exc.strerror}): "
                            f"is another 'sitl up --instance {instance}' running?") from None

    def poll(self, timeout_s: float) -> tuple[str, Any] | None:
        """(command, sender) of the next request, or None after ``timeout_s``."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return None
        data, addr = self.sock.recvfrom(4096)
        return data.decode("utf-8", errors="replace").strip(), addr

    def send(self, addr: Any, obj: dict[str, Any]) -> None:
        data = json.dumps(obj, default=str).encode("utf-8")
        if len(data) > MAX_DATAGRAM:  # a report too large for one datagram: the verdict still arrives
            data = json.dumps({k: obj[k] for k in ("ok", "error", "refused") if k in obj}).encode("utf-8")
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass  # the requester went away; the loop goes on

    def close(self) -> None:
        self.sock.close()


def request(instance: int, command: str, timeout_s: float, on_progress: Callable[[str], None] = lambda _t: None,
            host: str = "127.0.0.1") -> dict[str, Any]:
    """Send ``command`` to the loop of ``instance`` and return its final answer; progress texts go to
    ``on_progress``. LinkError when no loop answers (within 3 s) or the final answer does not come within
    ``timeout_s``."""
    port = supervisor_port(instance)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(command.encode("utf-8"), (host, port))
        end = time.monotonic() + 3.0
        heard = False
        while True:
            left = end - time.monotonic()
            if left <= 0:
                if not heard:
                    raise NoLoopError(f"no 'sitl up --autopilot px4 --instance {instance}' answered on udp {host}:{port}")
                raise LinkError(f"the loop of instance {instance} gave no final answer within {timeout_s:g} s")
            r, _, _ = select.select([s], [], [], left)
            if not r:
                continue
            try:
                data, _ = s.recvfrom(MAX_DATAGRAM + 1024)
            except ConnectionRefusedError:
                raise NoLoopError(f"no 'sitl up --autopilot px4 --instance {instance}' listens on udp {host}:{port}") from None
            try:
                msg = json.loads(data.decode("utf-8"))
            except ValueError:
                raise LinkError(f"udp {host}:{port} answered something that is not the loop's JSON") from None
            if not heard:
                heard, end = True, time.monotonic() + timeout_s
            if "progress" in msg:
                on_progress(str(msg["progress"]))
                continue
            if not msg.get("ok"):
                err = str(msg.get("error", "failed"))
                raise (InputError if msg.get("refused") else LinkError)(err)
            return msg
