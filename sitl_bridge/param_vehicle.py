"""A PX4 parameter vehicle for trying and testing ``params pull`` / ``push`` without PX4: PX4's parameter
protocol on loopback UDP with switchable faults, runnable (``python -m sitl_bridge.param_vehicle``), and a
lossy UDP proxy, for tests and benchmarks.

:class:`ParamResponder` puts a :class:`~sitl_bridge.vehicle.param_server.PX4ParamServer` behind a UDP socket
bound to 127.0.0.1 (port 0 = OS-assigned) in a thread. It replies to whoever sent to it last (PX4's
behaviour toward ``udpout`` clients) and, if ``gcs_port`` is given, also sends to 127.0.0.1:gcs_port from
the start (PX4's behaviour toward a ``udpin`` ground station). It sends HEARTBEAT (MAV_AUTOPILOT_PX4,
armed flag from the server), answers MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) with PX4 v1.16.0's version
and capabilities (PARAM_ENCODE_BYTEWISE), and MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN by going silent for
``reboot_s`` and coming back with the values it saved (``persist_path``, a QGC .params file written
atomically), as PX4 does with ``parameters.bson``.

Faults for tests (all off by default; constructor arguments, or the methods below at run time; they are
guarded by ``responder.lock`` and survive reboots):

* :meth:`ParamResponder.reject_sets` (``reject_sets=``): a PARAM_SET of the named parameters is refused: the
  value stays, the answer is a PARAM_VALUE with the unchanged value (PX4 v1.16 echoes the value it has) and a
  STATUSTEXT, by default ``[pm] unknown param: NAME``, the one rejection text PX4 sends and clients parse
  (``text=None``: no STATUSTEXT; ``echo=False``: no PARAM_VALUE; ``after_sets=n``: only once n sets that
  changed it were accepted).
* :meth:`ParamResponder.silence` (``silent_params=``): the vehicle goes silent on a parameter it had: no
  PARAM_VALUE for it at all (reads by name or index, sets, list streams), and its sets change nothing;
  ``after_sets=n``: only from the (n+1)-th set that would change its value (a retry of the same value does not
  count), e.g. after the push's set and the rollback's, so that a re-set fails (``immediately``: right after the
  n-th one's echo, so that a read-back gets nothing); ``after_reboot``: from the next
  reboot on (``silent_after_reboot=``).
* :meth:`ParamResponder.lose_echoes`: a set is applied but its answers are lost until the name is read.
* :meth:`ParamResponder.rewrite_after_sets`: a module of the vehicle changes the parameter to another value
  right after the n-th set that changed it was echoed (what a read-back after the settle time catches), once or
  after every n-th (``repeat``).
* ``params_after_boot_s``: after a reboot the heartbeat comes back after ``reboot_s`` but parameter messages
  are ignored for this long more (``math.inf``: for ever; PX4 sends parameters only once boot is complete).
  ``reboot_s=math.inf``: the vehicle never comes back at all (no heartbeat).
* ``appear_at_reboot`` / ``vanish_at_reboot``: parameters the firmware has only after (or no more after) the
  next reboot (a module started or stopped by a changed parameter).

:class:`LossyUdpProxy` sits between a client and a UDP server and drops, duplicates and reorders datagrams
in both directions with a seeded random generator.
"""
from __future__ import annotations

import heapq
import itertools
import logging
import random
import select
import socket
import threading
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import PX4ParamServer
from sitl_bridge.vehicle.relay import UdpProxy, run_for
from sitl_bridge.vehicle.telemetry import PX4_SW_VERSION as PX4_V1_16_0_SW_VERSION
from tricopter_gcs.errors import InputError
from tricopter_gcs.io import write_text_atomic
from tricopter_gcs.link.param_wire import ParamCodec, param_id_str, param_value_raw
from tricopter_gcs.px4.param_file import QgcHeader, format_qgc_params, parse_qgc_params
from tricopter_gcs.px4.modes import MAV_AUTOPILOT_PX4, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
from tricopter_gcs.px4.params import PX4Param

__all__ = ["ParamResponder", "LossyUdpProxy", "PX4_V1_16_0_SW_VERSION", "PX4_V1_16_0_CAPABILITIES",
           "PX4_REJECT_TEXT"]

log = logging.getLogger(__name__)

PX4_V1_16_0_CAPABILITIES = 0xE8FF  # measured; includes PARAM_ENCODE_BYTEWISE (0x10)
MAV_TYPE_QUADROTOR = 2
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_CMD_REQUEST_MESSAGE = 512
MSG_ID_AUTOPILOT_VERSION = 148
#: the STATUSTEXT PX4 sends for a PARAM_SET it cannot take (mavlink_parameters.cpp), the one clients parse
PX4_REJECT_TEXT = "[pm] unknown param: {name}"


class ParamResponder:
    """PX4 parameter vehicle on ``127.0.0.1:port`` in a background thread. Use as a context manager.

    ``server`` is the :class:`PX4ParamServer` (switch ``server.armed``, ``server.accept_sets``,
    ``server.stop_accepting_sets_after(n)`` from a test; guard with ``responder.lock``). A reboot makes a new
    server (its switches reset, as on PX4); the responder's own faults (module docstring) survive it.
    """

    def __init__(
        self,
        port: int = 0,
        params: Mapping[str, PX4Param] | None = None,
        *,
        gcs_port: int | None = None,
        system_id: int = 1,
        component_id: int = 1,
        persist_path: str | Path | None = None,
        heartbeat_period_s: float = 1.0,
        reboot_s: float = 0.5,
        list_rate_hz: float = 2000.0,
        vehicle_type: int = MAV_TYPE_QUADROTOR,
        signing_key: bytes | None = None,
        seed: int = 0,
        duplicate_delay_s: tuple[float, float] = (0.010, 0.020),
        reject_sets: Iterable[str] = (),
        silent_params: Iterable[str] = (),
        silent_after_reboot: Iterable[str] = (),
        params_after_boot_s: float = 0.0,
        appear_at_reboot: Iterable[PX4Param] = (),
        vanish_at_reboot: Iterable[str] = (),
    ) -> None:
        self._params = params if params is not None else default_px4_params()
        self._kw = dict(system_id=system_id, component_id=component_id, list_rate_hz=list_rate_hz, seed=seed,
                        duplicate_delay_s=duplicate_delay_s)
        self.persist_path = Path(persist_path) if persist_path is not None else None
        self.heartbeat_period_s = heartbeat_period_s
        self.reboot_s = reboot_s
        self.vehicle_type = vehicle_type
        self.lock = threading.RLock()
        self.codec = ParamCodec(source_system=system_id, source_component=component_id, signing_key=signing_key)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = ("127.0.0.1", gcs_port) if gcs_port else None
        self._dirty = False
        self._silent_until = 0.0
        self.reboots = 0
        self.received: dict[str, int] = {}
        # faults (see the module docstring)
        self._reject: dict[str, list] = {}  # name -> [text, echo, changing sets still taken]
        self._silence_left: dict[str, int] = {}  # name -> value-changing sets still taken before it goes silent
        self._silenced: set[str] = set()
        self._silence_now: set[str] = set()  # names of _silence_left silent right after their last taken set
        self._silence_at_reboot: set[str] = set(silent_after_reboot)
        self._rewrites: dict[str, list] = {}  # name -> [changing sets left, value]
        self._echoes_armed: set[str] = set()  # lose_echoes: from the next set of these on
        self._echoes_lost: set[str] = set()  # PARAM_VALUE of these not sent until a read asks for them by name
        self.params_after_boot_s = float(params_after_boot_s)
        self._params_until = 0.0
        self.appear_at_reboot: dict[str, PX4Param] = {p.name: p for p in appear_at_reboot}
        self.vanish_at_reboot: set[str] = set(vanish_at_reboot)
        self.sets_of: dict[str, int] = {}  # every PARAM_SET received, by name (faults included)
        self.reads_of: dict[str, int] = {}  # every PARAM_REQUEST_READ by name received (faults included)
        self.rejected: dict[str, int] = {}  # refused sets, by name
        self.server = self._boot()
        if reject_sets:
            self.reject_sets(*reject_sets)
        if silent_params:
            self.silence(*silent_params)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"param-responder-{self.port}", daemon=True)

    # -- lifecycle ---------------------------------------------------------------------------------
    def _boot(self) -> PX4ParamServer:
        server = PX4ParamServer(self._params, on_change=self._changed, **self._kw)
        if self.persist_path is not None and self.persist_path.exists():
            try:
                saved, _ = parse_qgc_params(self.persist_path.read_text("utf-8"), str(self.persist_path))
            except InputError as exc:
                log.warning("ignoring unreadable parameter store: %s", exc)
            else:
                server.load_snapshot(saved)
        return server

    def _changed(self, _p: PX4Param) -> None:
        self._dirty = True

    def _raw_or_none(self, name: str | None) -> bytes | None:
        if name is None:
            return None
        try:
            return self.server.raw(name)
        except KeyError:
            return None

    def save(self) -> None:
        """Write the changed parameters to ``persist_path`` atomically (no-op without a path)."""
        if self.persist_path is None:
            return
        with self.lock:
            snap = self.server.snapshot()
            self._dirty = False
        write_text_atomic(self.persist_path, format_qgc_params(snap, QgcHeader(version="1.16.0 official")))

    def go_silent(self, duration_s: float) -> None:
        """Stop answering and sending anything for ``duration_s`` (a lost link, from the client's view)."""
        self._silent_until = time.monotonic() + duration_s

    # -- faults ------------------------------------------------------------------------------------
    def reject_sets(self, *names: str, text: str | None = PX4_REJECT_TEXT, echo: bool = True,
                    after_sets: int = 0) -> None:
        """Refuse every PARAM_SET of ``names`` (value unchanged): answer with a PARAM_VALUE of the unchanged
        value (``echo``) and STATUSTEXT ``text`` (``{name}`` is replaced; None: no STATUSTEXT); with
        ``after_sets`` = n only once n sets that changed the value were accepted."""
        with self.lock:
            for n in names:
                self._reject[n] = [text, echo, int(after_sets)]

    def silence(self, *names: str, after_sets: int = 0, immediately: bool = False,
                after_reboot: bool = False) -> None:
        """Go silent on ``names`` (no PARAM_VALUE for them, their sets change nothing): now, from the
        (``after_sets``+1)-th set that would change the value (``immediately``: right after the ``after_sets``-th
        one was echoed; its delayed duplicate is not sent), or from the next reboot on."""
        with self.lock:
            for n in names:
                if after_reboot:
                    self._silence_at_reboot.add(n)
                elif after_sets <= 0:
                    self._silenced.add(n)
                else:
                    self._silence_left[n] = int(after_sets)
                    if immediately:
                        self._silence_now.add(n)

    def rewrite_after_sets(self, name: str, value: int | float, after_sets: int = 1, repeat: bool = False) -> None:
        """After the ``after_sets``-th accepted set that changes ``name`` (echo sent), the vehicle itself sets
        it to ``value`` (no message), once (``repeat``: again after every ``after_sets`` more)."""
        with self.lock:
            self._rewrites[name] = [int(after_sets), value, int(after_sets) if repeat else 0]

    def clear_faults(self) -> None:
        """Every parameter fault off (answers again, accepts sets again)."""
        with self.lock:
            self._reject.clear()
            self._silence_left.clear()
            self._silenced.clear()
            self._silence_now.clear()
            self._silence_at_reboot.clear()
            self._rewrites.clear()
            self.params_after_boot_s = 0.0
            self._params_until = 0.0

    @property
    def silenced(self) -> frozenset[str]:
        """The parameters the vehicle is silent on now."""
        return frozenset(self._silenced)

    def lose_echoes(self, *names: str) -> None:
        """From the next PARAM_SET of each of ``names`` on, the sets are applied but every PARAM_VALUE of the
        name is lost on the way back (each set's echo and duplicate, a list stream's) until a PARAM_REQUEST_READ
        asks for it: what a link that drops the answers does to a push, which must then read the value before
        it calls the set failed."""
        with self.lock:
            self._echoes_armed.update(names)

    def _set_fault(self, m: Any, now_s: float) -> bool:
        """Apply the set faults to a received PARAM_SET; True when it was consumed (not for the server)."""
        s = self.server
        if m.target_system != s.system_id or m.target_component not in (s.component_id, 0):
            return False
        name = param_id_str(m)
        self.sets_of[name] = self.sets_of.get(name, 0) + 1
        if name in self._silenced:
            return True
        if not s.is_used(name):
            return False  # unknown (or not used now): the server says so
        changes = int(m.param_type) == int(s.param(name).type) and bytes(param_value_raw(m)) != s.raw(name)
        if changes and self._silence_left.get(name) == 0:
            del self._silence_left[name]
            self._silenced.add(name)
            return True
        if name in self._reject and self._reject[name][2] <= 0:
            text, echo, _ = self._reject[name]
            self.rejected[name] = self.rejected.get(name, 0) + 1
            out = s.send_value(name, now_s) if echo else []
            if text is not None:
                out += s.send_statustext(text.format(name=name), now_s)
            for o in out:
                self._send(o.name, **o.fields)
            return True
        return False

    def _after_set(self, name: str, changed: bool) -> None:
        if not changed:
            return
        if name in self._silence_left:
            self._silence_left[name] = max(0, self._silence_left[name] - 1)
            if self._silence_left[name] == 0 and name in self._silence_now:
                del self._silence_left[name]
                self._silence_now.discard(name)
                self._silenced.add(name)
        if name in self._reject:
            self._reject[name][2] -= 1
        rw = self._rewrites.get(name)
        if rw is not None:
            rw[0] -= 1
            if rw[0] <= 0:
                if rw[2]:
                    rw[0] = rw[2]
                else:
                    del self._rewrites[name]
                self.server.set_local(name, rw[1])
                self._dirty = True

    def start(self) -> "ParamResponder":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self._dirty:
            self.save()
        self.sock.close()

    def __enter__(self) -> "ParamResponder":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def url(self) -> str:
        """Connection string for a client: ``udpout:127.0.0.1:<port>``."""
        return f"udpout:127.0.0.1:{self.port}"

    # -- loop --------------------------------------------------------------------------------------
    def _send(self, name: str, **fields: Any) -> None:
        if self.peer is None:
            return
        if name == "PARAM_VALUE" and self._silenced and fields.get("param_id") in self._silenced:
            return
        if name == "PARAM_VALUE" and self._echoes_lost and fields.get("param_id") in self._echoes_lost:
            return
        try:
            self.sock.sendto(self.codec.encode(name, **fields), self.peer)
        except OSError:
            pass  # nobody listening yet (ICMP unreachable): like PX4, keep going

    def _heartbeat(self) -> None:
        armed = self.server.armed
        self._send("HEARTBEAT", type=self.vehicle_type, autopilot=MAV_AUTOPILOT_PX4,
                   base_mode=29 | (128 if armed else 0), custom_mode=0x03040000,
                   system_status=4 if armed else 3, mavlink_version=3)

    def _command(self, m: Any) -> None:
        if m.target_system != self.server.system_id or m.target_component not in (self.server.component_id, 0):
            return
        cmd = int(m.command)
        if cmd == MAV_CMD_REQUEST_MESSAGE and int(m.param1) == MSG_ID_AUTOPILOT_VERSION or \
                cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send("COMMAND_ACK", command=cmd, result=0, progress=0, result_param2=0,
                       target_system=m.get_srcSystem(), target_component=m.get_srcComponent())
            self._send("AUTOPILOT_VERSION", capabilities=PX4_V1_16_0_CAPABILITIES,
                       flight_sw_version=PX4_V1_16_0_SW_VERSION, middleware_sw_version=PX4_V1_16_0_SW_VERSION,
                       os_sw_version=0, board_version=0, flight_custom_version=b"\x00" * 8,
                       middleware_custom_version=b"\x00" * 8, os_custom_version=b"\x00" * 8,
                       vendor_id=0, product_id=0, uid=0, uid2=b"\x00" * 18)
        elif cmd == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            ok = int(m.param1) == 1 and not self.server.armed
            self._send("COMMAND_ACK", command=cmd, result=0 if ok else 4, progress=0, result_param2=0,
                       target_system=m.get_srcSystem(), target_component=m.get_srcComponent())
            if ok:
                self._reboot()
        else:
            self._send("COMMAND_ACK", command=cmd, result=3, progress=0, result_param2=0,  # UNSUPPORTED
                       target_system=m.get_srcSystem(), target_component=m.get_srcComponent())

    def _reboot(self) -> None:
        self.save()
        self.reboots += 1
        self._silent_until = time.monotonic() + self.reboot_s
        self._params_until = self._silent_until + self.params_after_boot_s
        if self.appear_at_reboot or self.vanish_at_reboot:
            ps = {n: p for n, p in self._params.items() if n not in self.vanish_at_reboot}
            ps.update(self.appear_at_reboot)
            self._params = ps
            self.appear_at_reboot, self.vanish_at_reboot = {}, set()
        self._silenced |= self._silence_at_reboot
        self._silence_at_reboot = set()
        self.server = self._boot()

    def _run(self) -> None:
        next_hb = time.monotonic()
        t0 = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            silent = now < self._silent_until
            with self.lock:
                due = self.server.next_due_s()
            wait = 0.01
            if due is not None:
                wait = min(wait, max(0.0, due - (now - t0)))
            r, _, _ = select.select([self.sock], [], [], wait)
            now = time.monotonic()
            if r:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except OSError:
                    data, addr = b"", None
                if data and not silent:
                    self.peer = addr
                    with self.lock:
                        for m in self.codec.parse(data):
                            kind = m.get_type()
                            self.received[kind] = self.received.get(kind, 0) + 1
                            if kind == "COMMAND_LONG":
                                self._command(m)
                                continue
                            if kind.startswith("PARAM_") and now < self._params_until:
                                continue  # rebooted, but not booted far enough to serve parameters
                            if kind == "PARAM_SET" and param_id_str(m) in self._echoes_armed:
                                self._echoes_armed.discard(param_id_str(m))
                                self._echoes_lost.add(param_id_str(m))
                            if kind == "PARAM_SET" and self._set_fault(m, now - t0):
                                continue
                            if kind == "PARAM_REQUEST_READ" and m.param_index == -1:
                                read = param_id_str(m)
                                self.reads_of[read] = self.reads_of.get(read, 0) + 1
                                self._echoes_lost.discard(read)
                            raw = param_value_raw(m) if kind == "PARAM_SET" else None
                            name = param_id_str(m) if kind == "PARAM_SET" else None
                            old = self._raw_or_none(name)
                            for o in self.server.handle(m, now - t0, raw_value=raw):
                                self._send(o.name, **o.fields)
                            if name is not None:
                                self._after_set(name, old is not None and self._raw_or_none(name) != old)
            if time.monotonic() < self._silent_until:
                continue
            with self.lock:
                for o in self.server.poll(time.monotonic() - t0):
                    self._send(o.name, **o.fields)
                if time.monotonic() >= next_hb:
                    self._heartbeat()
                    next_hb = time.monotonic() + self.heartbeat_period_s
                dirty = self._dirty
            if dirty:
                self.save()


class LossyUdpProxy(UdpProxy):
    """UDP proxy 127.0.0.1:``port`` <-> 127.0.0.1:``server_port`` that drops ``drop`` of the datagrams in
    each direction, sends ``duplicate`` of them twice and delays ``reorder`` of them by up to
    ``reorder_delay_s`` so later ones overtake them. Seeded: the same seed gives the same decisions."""

    def __init__(self, server_port: int, *, drop: float = 0.3, duplicate: float = 0.05, reorder: float = 0.05,
                 reorder_delay_s: float = 0.02, seed: int = 1, port: int = 0) -> None:
        super().__init__(server_port, port, name="lossy-proxy")
        self.drop, self.duplicate, self.reorder, self.reorder_delay_s = drop, duplicate, reorder, reorder_delay_s
        self._rng = random.Random(seed)
        self.stats = {"up": 0, "down": 0, "dropped": 0, "duplicated": 0, "reordered": 0}
        self._held: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._n = itertools.count()

    def _forward(self, sock: socket.socket, dest: tuple[str, int], data: bytes) -> None:
        rng = self._rng
        if rng.random() < self.drop:
            self.stats["dropped"] += 1
            return
        copies = 2 if rng.random() < self.duplicate else 1
        if copies == 2:
            self.stats["duplicated"] += 1
        for _ in range(copies):
            if rng.random() < self.reorder:
                self.stats["reordered"] += 1
                heapq.heappush(self._held, (time.monotonic() + rng.uniform(0.001, self.reorder_delay_s),
                                            next(self._n), sock, dest, data))
            else:
                try:
                    sock.sendto(data, dest)
                except OSError:
                    pass

    def _run(self) -> None:
        while not self._stop.is_set():
            timeout = 0.01
            if self._held:
                timeout = max(0.0, min(timeout, self._held[0][0] - time.monotonic()))
            r, _, _ = select.select([self.front, self.back], [], [], timeout)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                    self.stats["up"] += 1
                    self._forward(self.back, self.server, data)
                elif self.client is not None:
                    self.stats["down"] += 1
                    self._forward(self.front, self.client, data)
            now = time.monotonic()
            while self._held and self._held[0][0] <= now:
                _, _, sock, dest, data = heapq.heappop(self._held)
                try:
                    sock.sendto(data, dest)
                except OSError:
                    pass


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl_bridge.param_vehicle``: a stand-alone PX4 parameter vehicle on loopback, bound
    to 127.0.0.1:18570 and sending to 127.0.0.1:14550 like PX4 SITL (try ``tricopter-gcs params pull``)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sitl_bridge.param_vehicle", description=main.__doc__)
    ap.add_argument("--port", type=int, default=18570, help="UDP port to bind on 127.0.0.1 (default 18570)")
    ap.add_argument("--gcs-port", type=int, default=14550, help="send to 127.0.0.1:PORT from the start (14550)")
    ap.add_argument("--persist", default=None, metavar="FILE", help="keep changed values in this .params file")
    ap.add_argument("--armed", action="store_true", help="report armed in the heartbeat")
    ap.add_argument("--duration-s", type=float, default=0.0, help="exit after this long (0: until Ctrl-C)")
    a = ap.parse_args(argv)
    with ParamResponder(a.port, gcs_port=a.gcs_port, persist_path=a.persist) as r:
        r.server.armed = a.armed
        print(f"PX4 parameter vehicle: {r.server.param_count} parameters on 127.0.0.1:{r.port}, "
              f"sending to 127.0.0.1:{a.gcs_port}", flush=True)
        run_for(a.duration_s)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
