"""Test harness for the reference vehicle: the real bridge (in-process thread, for ground truth and fault
injection), the vehicle as a separate process (``tricopter-gcs sitl vehicle``, exactly as a user runs
it), and a MAVLink client over real UDP (``tricopter_gcs.link.connection.open_link``).

Not a test module (no ``test_`` prefix). Instances 70-89 only, so ports never clash with other tests.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

from sitl_bridge.bridge import Bridge, BridgeConfig
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.link.connection import open_link

REPO = Path(__file__).resolve().parents[1]
VEHICLE_START_TIMEOUT_S = 60.0
COMMAND_TIMEOUT_S = 5.0

MAV_RESULT_ACCEPTED = 0
MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 3, 4, 6
SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 2, 3, 6
# SET_POSITION_TARGET_LOCAL_NED: position + yaw only
POS_YAW_MASK = 0b0000_1001_1111_1000


def decode_mode(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class Loop:
    """Bridge + vehicle process + client. Use as a context manager."""

    def __init__(self, tmp: Path, instance: int, speed: float | None = None, seed: int = 0,
                 extra_args: list[str] | None = None, link_port_base: int = 14550, open_client: bool = True) -> None:
        assert 70 <= instance <= 89
        self.instance = instance
        self.rootfs = tmp / f"rootfs{instance}"
        self.bridge = Bridge(load_vehicle(), BridgeConfig(port=0, speed=speed, seed=seed))
        self.handle = self.bridge.run_in_thread()
        env = dict(os.environ)
        env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
        cmd = [sys.executable, "-m", "tricopter_gcs.cli", "sitl", "vehicle", "--instance", str(instance),
               "--bridge-port", str(self.handle.port), "--rootfs", str(self.rootfs), "--connect-timeout-s", "30"]
        self.proc = subprocess.Popen(cmd + (extra_args or []), cwd=str(tmp), env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.link: Any = None
        self.link_port = link_port_base + instance
        self.statustexts: list[str] = []
        self.last: dict[str, Any] = {}
        self.open_client = open_client

    def __enter__(self) -> "Loop":
        if not self.open_client:
            if not self.bridge.wait_session(VEHICLE_START_TIMEOUT_S):
                self.close()
                raise TimeoutError(f"the vehicle did not connect to the bridge within {VEHICLE_START_TIMEOUT_S} s")
            return self
        try:
            self.link = open_link(f"udpin:127.0.0.1:{self.link_port}", heartbeat_timeout_s=VEHICLE_START_TIMEOUT_S)
        except Exception:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> tuple[str, str]:
        out = err = ""
        if self.link is not None:
            self.link.close()
            self.link = None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                out, err = self.proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, err = self.proc.communicate(timeout=10)
        elif self.proc.stdout is not None:
            out, err = self.proc.communicate(timeout=10)
        self.handle.stop()
        self.stdout, self.stderr = out, err
        return out, err

    # ------------------------------------------------------------------ clock and messages
    def sim_s(self) -> float:
        return self.bridge.truth().t_s

    def pump(self, timeout_s: float = 0.02) -> None:
        m = self.link.recv(timeout_s=timeout_s)
        while m is not None:
            t = m.get_type()
            self.last[t] = m
            if t == "STATUSTEXT":
                txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
                self.statustexts.append(txt.rstrip("\x00"))
            m = self.link.recv(timeout_s=0.0)

    def run_for(self, sim_s: float, each: Callable[[], None] | None = None, wall_timeout_s: float = 120.0,
                every_sim_s: float = 0.05, until: Callable[[], bool] | None = None) -> bool:
        """Advance ``sim_s`` of simulation time, calling ``each`` every ``every_sim_s`` of sim time; returns
        True if ``until`` became true first."""
        t_end = self.sim_s() + sim_s
        wall_end = time.monotonic() + wall_timeout_s
        next_each = 0.0
        while self.sim_s() < t_end:
            if self.proc.poll() is not None:
                _, err = self.proc.communicate(timeout=10)
                raise RuntimeError(f"the vehicle process exited with {self.proc.returncode}: {err[-2000:]}")
            if time.monotonic() > wall_end:
                raise TimeoutError(f"simulation did not advance {sim_s} s within {wall_timeout_s} s of wall time "
                                   f"(vehicle alive: {self.proc.poll() is None})")
            now = self.sim_s()
            if each is not None and now >= next_each:
                each()
                next_each = now + every_sim_s
            self.pump(0.005)
            if until is not None and until():
                return True
        return False

    def heartbeat(self) -> Any:
        return self.last.get("HEARTBEAT") or self.link.last_heartbeat

    def mode(self) -> tuple[int, int]:
        return decode_mode(self.heartbeat().custom_mode)

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & 128)

    def command(self, cmd: int, *params: float, timeout_s: float = COMMAND_TIMEOUT_S) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send("COMMAND_LONG", target_system=1, target_component=1, command=cmd, confirmation=0,
                       **{f"param{i + 1}": float(p[i]) for i in range(7)})
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.link.recv(types={"COMMAND_ACK", "STATUSTEXT", "HEARTBEAT"}, timeout_s=0.2)
            if m is None:
                continue
            if m.get_type() != "COMMAND_ACK":
                self.last[m.get_type()] = m
                if m.get_type() == "STATUSTEXT":
                    self.statustexts.append(m.text if isinstance(m.text, str) else m.text.decode(errors="replace"))
                continue
            if m.command == cmd:
                return int(m.result)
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
        while time.monotonic() < deadline:
            m = self.link.recv(types={"PARAM_VALUE"}, timeout_s=0.2)
            pid = getattr(m, "param_id", b"") if m is not None else b""
            pid = pid.decode() if isinstance(pid, bytes) else pid
            if m is not None and pid.rstrip("\x00") == name:
                return m
        raise TimeoutError(f"no PARAM_VALUE echo for {name}")


def horizontal_error_m(pos, x: float, y: float) -> float:
    return math.hypot(pos[0] - x, pos[1] - y)
