"""Test harness for loops started the way a user starts them: ``tricopter-gcs sitl up`` as a subprocess, for
either autopilot (``reference`` or a real ``px4`` SITL build), then ground tools over real UDP.

Not a test module. Real-PX4 tests skip with the reason where no PX4 build is present (``PX4_DIR``).
The loop instance comes from the caller, taken with :mod:`harness.instances`.
"""
from __future__ import annotations

import csv
import json
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from harness import process
from harness.paths import CLI, PX4_DIR, REPO  # noqa: F401
from harness.process import READY_TIMEOUT_S
from tricopter_gcs.link import commands as C
from tricopter_gcs.link.connection import open_link

HAVE_PX4 = (PX4_DIR / "bin" / "px4").is_file()
needs_px4 = pytest.mark.skipif(not HAVE_PX4, reason=f"no PX4 SITL build at {PX4_DIR} (set PX4_SITL_DIR)")
# real PX4 in lockstep: about 90 s idle for a module's slowest test, over 300 s (the suite's timeout) with
# four CPU-bound jobs beside it (measured 2026-12-17); still bounded
PX4_TIMEOUT = pytest.mark.timeout(900)

MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF = 21, 22
NAN = float("nan")


class SitlUp:
    """``tricopter-gcs sitl up --autopilot A --instance N --speed max --rootfs DIR [extra]`` until ready."""

    def __init__(self, tmp: Path, instance: int, autopilot: str = "px4", extra: list[str] | None = None,
                 speed: str = "max") -> None:
        self.instance, self.autopilot = instance, autopilot
        self.rootfs = tmp / f"{autopilot}-rootfs{instance}"
        self.err_path = tmp / f"sitl-up-{autopilot}-{instance}.err"
        cmd = CLI + ["sitl", "up", "--autopilot", autopilot, "--instance", str(instance), "--speed", speed,
                     "--rootfs", str(self.rootfs), "--json"] + (extra or [])
        if autopilot == "px4":
            cmd += ["--px4-dir", str(PX4_DIR)]
        self._err = open(self.err_path, "w")
        self.proc = process.start(cmd, cwd=tmp, stderr=self._err)
        self.summary: dict[str, Any] | None = None
        self.ready_line = ""

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> str:
        self.ready_line = process.wait_ready_line(self.proc, lambda: self.err_path.read_text(errors="replace"),
                                                  timeout_s)
        return self.ready_line

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{14550 + self.instance}"

    def stop(self) -> dict[str, Any]:
        if self.summary is not None:
            return self.summary
        out, _ = process.stop(self.proc, signal.SIGINT, 60.0)
        self._err.close()
        assert self.proc.returncode == 0, self.err_path.read_text()[-3000:]
        self.summary = json.loads(out)
        return self.summary

    def __enter__(self) -> "SitlUp":
        try:
            self.wait_ready()
        except BaseException:
            self.kill()
            raise
        return self

    def kill(self) -> None:
        process.stop(self.proc, signal.SIGINT, 30.0)
        self._err.close()

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is None:
            self.stop()
        else:
            self.kill()


def mavsdk_url_hears_the_vehicle(ready_line: str, timeout_s: float = 5.0) -> bool:
    """Whether MAVLink arrives where the 'sitl up: ready' line tells MAVSDK to listen (a UDP bind there)."""
    import re
    import socket

    m = re.search(r"MAVSDK udpin://127\.0\.0\.1:(\d+)", ready_line)
    assert m, ready_line
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", int(m.group(1))))
        s.settimeout(timeout_s)
        try:
            data, _ = s.recvfrom(65535)
        except socket.timeout:
            return False
    return data[:1] in (b"\xfd", b"\xfe")


def ground_truth(rootfs: Path) -> dict[str, list[float]]:
    files = sorted((rootfs / "groundtruth").glob("*.csv"))
    assert len(files) == 1, f"expected one ground-truth file in {rootfs / 'groundtruth'}: {files}"
    cols: dict[str, list[float]] = {}
    with open(files[0], newline="") as fh:
        r = csv.reader(fh)
        names = next(r)
        for n in names:
            cols[n] = []
        for row in r:
            for n, v in zip(names, row):
                cols[n].append(float(v))
    return cols


@dataclass
class Flight:
    """What a scripted flight saw, in vehicle time (s)."""

    texts: list[tuple[float, str]] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)
    t_armed: float | None = None
    t_hold_start: float | None = None
    t_land_cmd: float | None = None
    t_disarmed: float | None = None
    acks: dict[str, str] = field(default_factory=dict)
    est_z: list[tuple[float, float]] = field(default_factory=list)
    est_yaw: list[tuple[float, float]] = field(default_factory=list)


#: what a Pilot reads; the link steps over everything else undecoded. A pilot that decoded all of PX4 SITL's
#: telemetry at lockstep speed (about 2,750 messages/s) fell behind it beside four CPU-bound jobs in its own
#: session: its offboard set-points, keyed on the LOCAL_POSITION_NED it had read, came late (a four-job run
#: on 20017da: the 0.25 m offboard step moved -0.05 m, then PX4 landed on the range loss)
PILOT_TYPES = frozenset({"HEARTBEAT", "STATUSTEXT", "LOCAL_POSITION_NED", "ATTITUDE"})


class Pilot:
    """Flies with the toolkit's link: waits are in vehicle time (message timestamps)."""

    def __init__(self, url: str) -> None:
        self.link = open_link(url, heartbeat_timeout_s=30)
        self.f = Flight()
        self.t = 0.0
        self.armed = False
        self.mode = ""
        self.heartbeats = 0  # from the autopilot, counted so that a reader can wait for a fresh one

    def close(self) -> None:
        self.link.close()

    def on(self, m: Any) -> None:
        t = C.vehicle_time_s(m)
        if t is not None:
            self.t = max(self.t, t)
        typ = m.get_type()
        if typ == "STATUSTEXT":
            txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.f.texts.append((self.t, txt.rstrip("\x00")))
        elif typ == "HEARTBEAT" and m.get_srcComponent() == self.link.target_component:
            self.heartbeats += 1
            armed = bool(m.base_mode & 128)
            mode = C.px4_mode_name(m.custom_mode)
            if mode != self.mode:
                self.f.modes.append((self.t, mode))
                self.mode = mode
            if armed and not self.armed:
                self.f.t_armed = self.t
            if self.armed and not armed:
                self.f.t_disarmed = self.t
            self.armed = armed
        elif typ == "LOCAL_POSITION_NED":
            self.f.est_z.append((self.t, m.z))
        elif typ == "ATTITUDE":
            self.f.est_yaw.append((self.t, m.yaw))

    def pump_until(self, cond, timeout_vehicle_s: float, what: str) -> None:
        t0 = None  # from the first message read here: commands run elsewhere do not advance self.t
        wall_end = time.monotonic() + 60 + 10 * timeout_vehicle_s
        while not cond():
            m = self.link.recv(types=PILOT_TYPES, timeout_s=1.0)
            if m is not None:
                self.on(m)
                if t0 is None and C.vehicle_time_s(m) is not None:
                    t0 = self.t
            if (t0 is not None and self.t - t0 > timeout_vehicle_s) or time.monotonic() > wall_end:
                raise AssertionError(f"{what}: not within {timeout_vehicle_s} s vehicle time (from {t0}, now "
                                     f"{self.t:.1f} s, wall {time.monotonic() - wall_end:+.0f} s past the guard); "
                                     f"modes {self.f.modes[-6:]}, texts {self.f.texts[-8:]}")

    def next_heartbeat_mode(self, timeout_vehicle_s: float = 3.0) -> str:
        """The mode in the next HEARTBEAT from the autopilot, not the last one seen. PX4 v1.16.0 sent its 1 Hz
        heartbeat 0.988-0.992 s of vehicle time after it acked a mode change (measured 4 of 4, idle), so a 1 s
        wait followed by ``self.mode`` read the mode from before the change whenever load delayed that
        heartbeat by about 10 ms (a loaded full run, 2026-12-22: 'AUTO_LOITER' while PX4 was in OFFBOARD)."""
        n = self.heartbeats
        self.pump_until(lambda: self.heartbeats > n, timeout_vehicle_s, "the next heartbeat")
        return self.mode

    def wait_s(self, dt: float) -> None:
        m = None
        while m is None or C.vehicle_time_s(m) is None:  # the vehicle's time now, not when this pilot last looked
            m = self.link.recv(types=PILOT_TYPES, timeout_s=1.0)
            if m is not None:
                self.on(m)
        t_end = self.t + dt
        self.pump_until(lambda: self.t >= t_end, dt + 5, f"wait {dt} s")

    def command(self, name: str, cmd: int, *p: float) -> C.CommandResult:
        r = C.command_long(self.link, cmd, *p, on_message=self.on)
        self.f.acks[name] = r.name
        return r

    def arm_when_possible(self, timeout_vehicle_s: float = 40.0) -> None:
        t0 = self.t
        if self.mode not in ("AUTO_LOITER", ""):  # e.g. still in Land after the last flight: PX4 arms in Hold
            C.set_mode(self.link, "AUTO_LOITER", on_message=self.on)
            self.wait_s(1.0)
        while True:
            r = C.arm(self.link, on_message=self.on)
            self.f.acks["arm"] = r.name
            if r.accepted:
                self.pump_until(lambda: self.armed, 5, "armed heartbeat")
                return
            assert self.t - t0 < timeout_vehicle_s, f"arming refused for {timeout_vehicle_s} s: {self.f.texts[-5:]}"
            self.wait_s(1.0)

    def takeoff_into_hold(self) -> None:
        """MAV_CMD_NAV_TAKEOFF, then wait for PX4's Takeoff mode and after it Hold: PX4 switches from Takeoff
        to Hold when it reaches MIS_TAKEOFF_ALT. Hold alone is not enough: PX4 arms in Hold, and the
        heartbeats read right after the command's ACK can still say Hold from before the take-off (CI failed
        on that once: the 'hold' began at the lift-off and the test judged the climb)."""
        n_modes = len(self.f.modes)
        r = self.command("takeoff", MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert r.accepted, f"takeoff {r.name}: {self.f.texts[-5:]}"

        def in_hold_after_takeoff() -> bool:
            seen = [m for _, m in self.f.modes[n_modes:]]
            return "AUTO_TAKEOFF" in seen and self.mode == "AUTO_LOITER"
        self.pump_until(in_hold_after_takeoff, 30, "take-off done (Takeoff, then Hold)")
        self.f.t_hold_start = self.t

    def takeoff_hold_land(self, hold_s: float) -> Flight:
        self.arm_when_possible()
        self.takeoff_into_hold()
        self.wait_s(hold_s)
        self.f.t_land_cmd = self.t
        r = self.command("land", MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert r.accepted, f"land {r.name}"
        self.pump_until(lambda: not self.armed, 60, "disarmed after landing")
        return self.f


def window(gt: dict[str, list[float]], t0: float, t1: float, col: str) -> list[float]:
    return [v for t, v in zip(gt["t_s"], gt[col]) if t0 <= t <= t1]


def yaw_rate_fit(t: list[float], yaw: list[float]) -> float:
    """Least-squares slope of the unwrapped yaw (rad/s)."""
    import numpy as np

    y = np.unwrap(np.asarray(yaw))
    return float(np.polyfit(np.asarray(t), y, 1)[0])


def touchdown(gt: dict[str, list[float]], t_after: float, height_m: float = 0.01) -> int:
    """Index of the first ground-truth sample after ``t_after`` with the CG within ``height_m`` of its
    on-the-ground height (the first sample's height)."""
    z0 = gt["z_m"][0]
    for i, (t, z) in enumerate(zip(gt["t_s"], gt["z_m"])):
        if t > t_after and z - z0 > -height_m:
            return i
    raise AssertionError("no touchdown in the ground truth")


def deg(x: float) -> float:
    return math.degrees(x)


def bridge_fault(port: int, spec: str, timeout_s: float = 5.0) -> dict:
    """Send a fault spec to the bridge's control channel (what `tricopter-gcs sitl fault` does)."""
    import socket

    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        u.settimeout(timeout_s)
        u.sendto(spec.encode(), ("127.0.0.1", port))
        data, _ = u.recvfrom(65536)
    finally:
        u.close()
    reply = json.loads(data.decode())
    assert reply.get("ok"), reply
    return reply
