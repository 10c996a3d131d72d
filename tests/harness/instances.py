"""Free loop instances for tests that run in parallel (pytest-xdist workers, or two suites on one machine).

A loop instance N fixes a set of loopback ports (PX4 SITL's scheme, kept by the reference vehicle too): the
simulator's TCP 4560+N, the ground link UDP 14550+N (claimed from PX4's 18570+N), the API link UDP 14540+N
(PX4 binds 14580+N), the bridge's control channel UDP 24600+N, the PX4 loop's reboot channel UDP 25700+N. The ranges overlap between instances
(14540+N of instance 64 is 14550+N of instance 54), so instances are not taken by number but port by port:
:func:`take_instance` locks one file per port (``flock``, released by the kernel when the process ends, so
a crashed worker frees its ports) and checks that each port can be bound now. PX4 also keeps
``px4_lock-N`` in the temporary folder; that name is locked too.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["instance_ports", "take_instance", "release_instance", "instance", "LOCK_DIR"]

LOCK_DIR = Path(tempfile.gettempdir()) / "tricopter-gcs-test-ports"
#: instances handed out: 20-100 (0-19 are left to a user's own `sitl up` on the same machine; 100 is the
#: highest instance `sitl up --autopilot px4` accepts)
FIRST, LAST = 20, 100

_held: dict[int, list[int]] = {}  # instance -> open lock file descriptors
#: how many instances this process has taken (conftest checks that a test which takes one is marked ``loop``)
taken = 0


def instance_ports(n: int) -> dict[str, tuple[str, int]]:
    """(protocol, port) of every loopback port that loop instance ``n`` uses."""
    return {"simulator": ("tcp", 4560 + n), "api": ("udp", 14540 + n), "gcs": ("udp", 14550 + n),
            "px4_gcs": ("udp", 18570 + n), "px4_api": ("udp", 14580 + n), "control": ("udp", 24600 + n),
            "supervisor": ("udp", 25700 + n)}


def _bindable(proto: str, port: int) -> bool:
    kind = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, kind) as s:
        if proto == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _lock(name: str) -> int | None:
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    fd = os.open(LOCK_DIR / name, os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def take_instance() -> int:
    """An instance none of whose ports another holder has locked and none of which is bound now; held until
    :func:`release_instance` or the end of the process. RuntimeError when the whole range is taken."""
    start = FIRST + (os.getpid() * 7) % (LAST - FIRST + 1)  # workers start apart: fewer lock collisions
    for k in range(LAST - FIRST + 1):
        n = FIRST + (start - FIRST + k) % (LAST - FIRST + 1)
        fds: list[int] = []
        ok = True
        names = [f"{proto}-{port}" for proto, port in instance_ports(n).values()] + [f"px4-{n}"]
        for name in names:
            fd = _lock(name)
            if fd is None:
                ok = False
                break
            fds.append(fd)
        if ok and all(_bindable(proto, port) for proto, port in instance_ports(n).values()):
            global taken
            _held[n] = fds
            taken += 1
            return n
        for fd in fds:
            os.close(fd)
    raise RuntimeError(f"no free loop instance in {FIRST}-{LAST} (locks in {LOCK_DIR})")


def release_instance(n: int) -> None:
    for fd in _held.pop(n, []):
        os.close(fd)


@contextlib.contextmanager
def instance() -> Iterator[int]:
    """``with instance() as n:`` a free instance for the block."""
    n = take_instance()
    try:
        yield n
    finally:
        release_instance(n)
