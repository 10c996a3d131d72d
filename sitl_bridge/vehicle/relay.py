"""A UDP relay on loopback that makes a link slow, narrow, lossy or cut, for the push fault matrix.

:class:`Relay` listens on 127.0.0.1:``port`` (0 = OS-assigned) for a client and forwards to
127.0.0.1:``server_port`` from 127.0.0.1:``back_port`` (0 = OS-assigned); datagrams from the server go back
to the client's last address. Per direction:

* ``delay_s``: every datagram is held this long (a long link, not a slow one);
* ``rate_up`` / ``rate_down``: at most this many datagrams per second leave in that direction; the rest wait
  in a FIFO (a narrow link: queueing delay grows while the sender sends faster than the rate). None: no cap;
* ``loss``: this fraction of the datagrams is dropped (seeded random generator);
* :meth:`cut` (N s): everything in both directions is dropped for N s, queued datagrams too.

``up`` is client -> server (towards the vehicle), ``down`` server -> client. The order of datagrams is kept.
``stats`` counts what went where. Run ``python -m sitl_bridge.vehicle.relay --help`` for a stand-alone relay.
"""
from __future__ import annotations

import collections
import random
import select
import socket
import threading
import time
from typing import Any

__all__ = ["Relay"]


class _Lane:
    """One direction: a FIFO of (earliest send time, datagram) drained at ``rate`` per second."""

    def __init__(self, delay_s: float, rate: float | None) -> None:
        self.delay_s = delay_s
        self.rate = rate
        self.q: collections.deque[tuple[float, bytes]] = collections.deque()
        self.next_free = 0.0  # monotonic time the rate lets the next datagram go

    def due(self, now: float) -> float | None:
        if not self.q:
            return None
        return max(self.q[0][0], self.next_free if self.rate else 0.0)

    def pop_ready(self, now: float) -> list[bytes]:
        out = []
        while self.q:
            t = self.due(now)
            if t is None or t > now:
                break
            _, data = self.q.popleft()
            out.append(data)
            if self.rate:
                self.next_free = max(self.next_free, now) + 1.0 / self.rate
        return out


class UdpProxy:
    """The common part of the loopback test proxies: a front socket the client talks to (``port``, 0: a free
    one), a back socket towards 127.0.0.1:``server_port``, a thread running ``_run``; a context manager."""

    def __init__(self, server_port: int, port: int = 0, back_port: int = 0, name: str = "proxy") -> None:
        self.server = ("127.0.0.1", server_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", port))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if back_port:  # e.g. PX4's ground-station port 14550+N, which PX4 SITL answers to
            self.back.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.back.bind(("127.0.0.1", back_port))
        self.client: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{name}-{self.port}", daemon=True)

    def _run(self) -> None:  # pragma: no cover - each proxy has its own
        raise NotImplementedError

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def start(self):
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.front.close()
        self.back.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()


class Relay(UdpProxy):
    """Loopback UDP relay with delay, rate cap, loss and cuts (see the module doc). A context manager."""

    def __init__(self, server_port: int, *, delay_s: float = 0.0, rate_up: float | None = None,
                 rate_down: float | None = None, loss: float = 0.0, seed: int = 1, port: int = 0,
                 back_port: int = 0) -> None:
        super().__init__(server_port, port, back_port, name="relay")
        self.loss = float(loss)
        self._rng = random.Random(seed)
        self.up = _Lane(delay_s, rate_up)
        self.down = _Lane(delay_s, rate_down)
        self.stats = {"up": 0, "down": 0, "lost": 0, "cut": 0, "max_queue_up": 0, "max_queue_down": 0}
        self._cut_until = 0.0
        self.up_ids: dict[int, int] = {}  # MAVLink 2 message id -> datagrams from the client (before faults)
        self._lock = threading.Lock()

    def cut(self, duration_s: float) -> None:
        """Drop everything, both ways, for ``duration_s`` from now (queued datagrams too)."""
        with self._lock:
            self._cut_until = time.monotonic() + duration_s
            self.stats["cut"] += len(self.up.q) + len(self.down.q)
            self.up.q.clear()
            self.down.q.clear()

    @property
    def is_cut(self) -> bool:
        return time.monotonic() < self._cut_until

    def _take(self, lane: _Lane, key: str, data: bytes, now: float) -> None:
        if key == "up" and len(data) >= 10 and data[0] == 0xFD:  # MAVLink 2: count message ids going up
            mid = data[7] | data[8] << 8 | data[9] << 16
            self.up_ids[mid] = self.up_ids.get(mid, 0) + 1
        if now < self._cut_until:
            self.stats["cut"] += 1
            return
        if self.loss and self._rng.random() < self.loss:
            self.stats["lost"] += 1
            return
        lane.q.append((now + lane.delay_s, data))
        self.stats[f"max_queue_{key}"] = max(self.stats[f"max_queue_{key}"], len(lane.q))

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                dues = [t for t in (self.up.due(now), self.down.due(now)) if t is not None]
            timeout = 0.01 if not dues else max(0.0, min(0.01, min(dues) - now))
            r, _, _ = select.select([self.front, self.back], [], [], timeout)
            now = time.monotonic()
            with self._lock:
                for s in r:
                    try:
                        data, addr = s.recvfrom(65535)
                    except OSError:
                        continue
                    if s is self.front:
                        self.client = addr
                        self._take(self.up, "up", data, now)
                    elif self.client is not None:
                        self._take(self.down, "down", data, now)
                for lane, sock, key in ((self.up, self.back, "up"), (self.down, self.front, "down")):
                    dest = self.server if lane is self.up else self.client
                    for data in lane.pop_ready(now):
                        if dest is None:
                            continue
                        self.stats[key] += 1
                        try:
                            sock.sendto(data, dest)
                        except OSError:
                            pass


def run_for(duration_s: float) -> None:
    """Block for ``duration_s`` seconds (0 or less: until Ctrl-C) while a stand-alone proxy's thread works."""
    try:
        t_end = time.monotonic() + duration_s if duration_s > 0 else None
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl_bridge.vehicle.relay SERVER_PORT``: a relay on 127.0.0.1 in front of a UDP vehicle."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sitl_bridge.vehicle.relay", description=main.__doc__)
    ap.add_argument("server_port", type=int)
    ap.add_argument("--port", type=int, default=0, help="port to listen on (default: OS-assigned, printed)")
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--rate-up", type=float, default=None, help="datagrams/s towards the vehicle")
    ap.add_argument("--rate-down", type=float, default=None, help="datagrams/s from the vehicle")
    ap.add_argument("--loss", type=float, default=0.0, help="fraction dropped in each direction")
    ap.add_argument("--duration-s", type=float, default=0.0, help="exit after this long (0: until Ctrl-C)")
    a = ap.parse_args(argv)
    with Relay(a.server_port, delay_s=a.delay_ms / 1000, rate_up=a.rate_up, rate_down=a.rate_down,
               loss=a.loss, port=a.port) as r:
        print(f"relay {r.url} -> 127.0.0.1:{a.server_port}", flush=True)
        run_for(a.duration_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
