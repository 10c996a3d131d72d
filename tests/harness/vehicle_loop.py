"""Test harness for the reference vehicle: the real bridge (in-process thread, for ground truth and fault
injection), the vehicle as a separate process (``tricopter-gcs sitl vehicle``, exactly as a user runs
it), and a MAVLink client over real UDP (``tricopter_gcs.link.connection.open_link``).

Not a test module (no ``test_`` prefix). The loop instance comes from the caller, taken with
:mod:`harness.instances` (fixtures ``loop_instance``, ``module_instance``), so ports never clash with other tests.

Clocks. The client is outside the lockstep, so on a loaded machine it can fall behind the simulation. The
harness therefore (1) waits for lockstep before it returns from ``__enter__`` (nothing is commanded while the
bridge free-wheels through the vehicle's boot), (2) measures time as the *vehicle* time carried by the
messages it has read (``time_boot_ms``), so waits and rate counts are exact whatever the load, and (3) while
it is inside one of its loops (:meth:`Loop.run_for`, :meth:`Loop.command`, :meth:`Loop.param_set`) holds
the bridge at most :data:`CLIENT_LEAD_S` of simulation time ahead of what the client has read: a starved
client slows the simulation instead of falling behind it, so a set-point stream keeps its rate in vehicle
time (COM_OF_LOSS_T) and a trajectory does not depend on the wall clock. A lockstep loss (the bridge's
actuator timeout) after the start fails the test (:meth:`Loop.check_lockstep`).
"""
from __future__ import annotations

import math
import signal
import time
from pathlib import Path
from typing import Any, Callable

from harness import process
from harness.paths import CLI
from sitl_bridge.bridge import Bridge, BridgeConfig
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.px4.modes import MAV_MODE_FLAG_SAFETY_ARMED, decode_custom_mode

VEHICLE_START_TIMEOUT_S = 60.0
COMMAND_TIMEOUT_S = 5.0

MAV_RESULT_ACCEPTED = 0
MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 3, 4, 6
SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 2, 3, 6
# SET_POSITION_TARGET_LOCAL_NED: position + yaw only
POS_YAW_MASK = 0b0000_1001_1111_1000


#: the bridge's actuator timeout here: in lockstep a vehicle starved of CPU (or loading its compiled kernels
#: on a busy machine) only slows the simulation; the bridge's default 2 s would free-wheel the plant on
#: stale commands after a 2 s stall, which a loaded machine can cause
ACTUATOR_TIMEOUT_S = 30.0
#: how far (s of simulation time) the bridge may run ahead of the vehicle time the client has read, while
#: the client is inside one of the harness's loops
CLIENT_LEAD_S = 0.1
HOLD_MAX_WALL_S = 0.05


class PacedBridge(Bridge):
    """The real bridge, which before each step (its :meth:`~Bridge.on_step` hook) waits while its time is
    past :attr:`hold_until_s` (a callable giving a simulation time, or None: no hold). The hold paces the
    simulation to the test client only; the bridge's protocol towards the vehicle is unchanged."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.hold_until_s: Callable[[], float] | None = None
        self.held_steps = 0
        self.hold_overruns = 0
        self.on_step(self._hold)

    def _hold(self, t_s: float, plant: Any) -> None:
        hold = self.hold_until_s
        if hold is not None and t_s > hold():
            self.held_steps += 1
            # never more than HOLD_MAX_WALL_S per step: a client that reads nothing timestamped (or a
            # vehicle that sends nothing) slows the loop to that pace instead of stopping it
            give_up = time.monotonic() + HOLD_MAX_WALL_S
            while self.hold_until_s is not None and t_s > self.hold_until_s():
                if time.monotonic() > give_up:
                    self.hold_overruns += 1
                    break
                time.sleep(0.0002)


class Loop:
    """Bridge + vehicle process + client. Use as a context manager."""

    def __init__(self, tmp: Path, instance: int, speed: float | None = None, seed: int = 0,
                 extra_args: list[str] | None = None, link_port_base: int = 14550, open_client: bool = True,
                 actuator_timeout_s: float = ACTUATOR_TIMEOUT_S) -> None:
        self.instance = instance
        self.rootfs = tmp / f"rootfs{instance}"
        self.bridge = PacedBridge(load_vehicle(), BridgeConfig(port=0, speed=speed, seed=seed,
                                                                actuator_timeout_s=actuator_timeout_s))
        self.handle = self.bridge.run_in_thread()
        cmd = CLI + ["sitl", "vehicle", "--instance", str(instance), "--bridge-port", str(self.handle.port),
                     "--rootfs", str(self.rootfs), "--connect-timeout-s", "30"]
        self.proc = process.start(cmd + (extra_args or []), cwd=tmp)
        self.link: Any = None
        self.link_port = link_port_base + instance
        self.statustexts: list[str] = []
        self.last: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.open_client = open_client
        self._boot_offset_s: float | None = None  # bridge time - vehicle boot time (min over messages)
        self._last_boot_s = -1.0
        self._vehicle_s = -1.0
        self.allowed_timeouts = 0  # actuator timeouts the test expects (a reboot: 14 unanswered sensors)
        self.on_message: Callable[[Any], None] | None = None  # sees every message the harness reads

    def __enter__(self) -> "Loop":
        try:
            if self.open_client:
                self.link = open_link(f"udpin:127.0.0.1:{self.link_port}",
                                      heartbeat_timeout_s=VEHICLE_START_TIMEOUT_S)
            self.wait_lockstep()
        except Exception:
            self.close()
            raise
        return self

    def wait_lockstep(self, timeout_s: float = VEHICLE_START_TIMEOUT_S) -> None:
        """Until the vehicle answers the newest sensor (lockstep) and, with a client, its telemetry shows
        the vehicle time."""
        deadline = time.monotonic() + timeout_s
        while self.bridge.stats().lockstep_start_s < 0 or (self.link is not None and self._vehicle_s < 0):
            if self.proc.poll() is not None:
                _, err = self.proc.communicate(timeout=10)
                raise RuntimeError(f"the vehicle process exited with {self.proc.returncode}: {err[-2000:]}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no lockstep with the vehicle within {timeout_s} s")
            if self.link is not None:
                self.pump(0.02)
            else:
                time.sleep(0.02)

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> tuple[str, str]:
        self.bridge.hold_until_s = None
        out = err = ""
        if self.link is not None:
            self.link.close()
            self.link = None
        if self.proc.poll() is None:
            out, err = process.stop(self.proc, signal.SIGTERM, 20.0)
        elif self.proc.stdout is not None:
            out, err = self.proc.communicate(timeout=10)
        self.handle.stop()
        self.stdout, self.stderr = out, err
        return out, err

    # ------------------------------------------------------------------ clock and messages
    def sim_s(self) -> float:
        """The vehicle's time (in the bridge's simulation seconds) as far as the client has read its
        messages; the bridge's own time before the first timestamped message (and without a client)."""
        if self.link is None or self._vehicle_s < 0:
            return self.bridge.truth().t_s
        return self._vehicle_s

    def check_lockstep(self) -> None:
        st = self.bridge.stats()
        if st.timeouts > self.allowed_timeouts:
            raise AssertionError(f"the loop left lockstep ({st.timeouts} actuator timeouts: {st.last_warning}): "
                                 "the trajectory after it depends on the wall clock")

    def _hold(self, on: bool) -> None:
        self.bridge.hold_until_s = (lambda: self.sim_s() + CLIENT_LEAD_S) if on else None

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        self.last[t] = m
        self.counts[t] = self.counts.get(t, 0) + 1
        if t == "STATUSTEXT":
            txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.statustexts.append(txt.rstrip("\x00"))
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None:
            boot_s = tb * 1e-3
            off = self.bridge.truth().t_s - boot_s  # >= the true offset: the bridge is never behind
            if self._boot_offset_s is None or boot_s < self._last_boot_s - 0.5:  # first message, or a reboot
                self._boot_offset_s = off
                self._vehicle_s = boot_s + off
            else:
                self._boot_offset_s = min(self._boot_offset_s, off)
                self._vehicle_s = max(self._vehicle_s, boot_s + self._boot_offset_s)
            self._last_boot_s = boot_s
        if self.on_message is not None:
            self.on_message(m)

    def pump(self, timeout_s: float = 0.02) -> None:
        m = self.link.recv(timeout_s=timeout_s)
        while m is not None:
            self._handle(m)
            m = self.link.recv(timeout_s=0.0)

    def run_for(self, sim_s: float, each: Callable[[], None] | None = None, wall_timeout_s: float = 240.0,
                every_sim_s: float = 0.05, until: Callable[[], bool] | None = None) -> bool:
        """Advance ``sim_s`` of vehicle time, calling ``each`` every ``every_sim_s`` of it (from the first
        message on); returns True if ``until`` became true first. Messages are taken one at a time, so the
        end and ``until`` are judged at the exact message where they happen."""
        t_end = self.sim_s() + sim_s
        wall_end = time.monotonic() + wall_timeout_s
        next_each = -1.0
        next_check = 0.0
        self._hold(True)
        try:
            while True:
                now = self.sim_s()
                if each is not None and now >= next_each:
                    each()
                    next_each = now + every_sim_s
                if until is not None and until():
                    self.check_lockstep()
                    return True
                if now >= t_end:
                    self.check_lockstep()
                    return False
                if self.proc.poll() is not None:
                    _, err = self.proc.communicate(timeout=10)
                    raise RuntimeError(f"the vehicle process exited with {self.proc.returncode}: {err[-2000:]}")
                if time.monotonic() > wall_end:
                    raise TimeoutError(f"simulation did not advance {sim_s} s within {wall_timeout_s} s of wall "
                                       f"time (vehicle alive: {self.proc.poll() is None})")
                if time.monotonic() > next_check:  # (stats() copies the bridge's cost samples: not too often)
                    self.check_lockstep()
                    next_check = time.monotonic() + 0.5
                m = self.link.recv(timeout_s=0.02)
                if m is not None:
                    self._handle(m)
        finally:
            self._hold(False)

    def heartbeat(self) -> Any:
        return self.last.get("HEARTBEAT") or self.link.last_heartbeat

    def mode(self) -> tuple[int, int]:
        return decode_custom_mode(self.heartbeat().custom_mode)

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def command(self, cmd: int, *params: float, timeout_s: float = COMMAND_TIMEOUT_S,
                each: Callable[[], None] | None = None, every_sim_s: float = 0.05) -> int:
        """COMMAND_LONG and its COMMAND_ACK result; ``each`` (a set-point stream) keeps running every
        ``every_sim_s`` of vehicle time while the acknowledgement is awaited."""
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send("COMMAND_LONG", target_system=1, target_component=1, command=cmd, confirmation=0,
                       **{f"param{i + 1}": float(p[i]) for i in range(7)})
        deadline = time.monotonic() + timeout_s
        next_each = self.sim_s() + every_sim_s
        self._hold(True)
        try:
            while time.monotonic() < deadline:
                m = self.link.recv(timeout_s=0.02)
                if each is not None and self.sim_s() >= next_each:
                    each()
                    next_each = self.sim_s() + every_sim_s
                if m is None:
                    continue
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return int(m.result)
                self._handle(m)
        finally:
            self._hold(False)
        raise TimeoutError(f"no COMMAND_ACK for command {cmd} within {timeout_s} s")

    def setpoint(self, x: float, y: float, z: float, yaw: float = 0.0) -> None:
        self.link.send("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=1, target_component=1,
                       coordinate_frame=1, type_mask=POS_YAW_MASK, x=x, y=y, z=z, vx=0, vy=0, vz=0, afx=0, afy=0,
                       afz=0, yaw=yaw, yaw_rate=0)

    def param_set(self, name: str, value: float, ptype: int) -> Any:
        import struct

        raw = struct.pack("<i", int(value)) if ptype == 6 else struct.pack("<f", float(value))
        self.link.send("PARAM_SET", target_system=1, target_component=1, param_id=name, param_value_raw=raw,
                       param_type=ptype)
        deadline = time.monotonic() + COMMAND_TIMEOUT_S
        self._hold(True)
        try:
            while time.monotonic() < deadline:
                m = self.link.recv(timeout_s=0.02)
                if m is None:
                    continue
                if m.get_type() == "PARAM_VALUE":
                    pid = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
                    if pid.rstrip("\x00") == name:
                        return m
                self._handle(m)
        finally:
            self._hold(False)
        raise TimeoutError(f"no PARAM_VALUE echo for {name}")


def horizontal_error_m(pos, x: float, y: float) -> float:
    return math.hypot(pos[0] - x, pos[1] - y)
