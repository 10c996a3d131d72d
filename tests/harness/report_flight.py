"""Fly a hover test through `tricopter-gcs sitl up` and return the flight's ULog (a helper for the report
tests and benchmark; not a test module).

The flight: arm, take off to 0.8 m, hold, then offboard position steps in x, y, z and yaw (each held, then
back), land, disarm. With ``repeat`` the step sequence is flown that many times (a long log). The log is
the vehicle's own file under ``<rootfs>/log/``.
"""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

from harness import process
from harness.paths import CLI, GENERATED_PARAMS as PARAMS
POS_YAW_MASK = 0b0000_1001_1111_1000
TAKEOFF_M = 0.8


def fly(tmp: Path, instance: int, *args, attempts: int = 2, **kw) -> Path:
    """:func:`fly_once`, again (fresh rootfs) when the vehicle did not leave the ground: on an overloaded
    machine the reference vehicle's lockstep loop sometimes stalls at start (reported to the lead)."""
    for k in range(attempts):
        try:
            return fly_once(tmp / f"try{k}", instance, *args, **kw)
        except RuntimeError as exc:
            if "did not take off" not in str(exc) or k == attempts - 1:
                raise
    raise AssertionError("unreachable")


def fly_once(tmp: Path, instance: int, vehicle: Path | None = None, repeat: int = 1, autopilot: str | None = None,
        steps: bool = True, hold_s: float = 4.0, wall_timeout_s: float = 600.0,
        seq: list[tuple[float, float, float, float, float]] | None = None) -> Path:
    """One flight; ``seq``: (dx, dy, dz, dyaw, hold_s) offsets from the hover point (NED, rad) flown instead
    of the x, y, z and yaw steps (harness.plan_flight makes one from a plan)."""
    from tricopter_gcs.link.commands import command_long
    from tricopter_gcs.link.connection import open_link

    tmp.mkdir(parents=True, exist_ok=True)
    rootfs = tmp / f"rf{instance}"
    cmd = CLI + ["sitl", "up", "--instance", str(instance), "--speed", "max", "--rootfs", str(rootfs),
                 "--px4-params", str(PARAMS), "--cpu", "none"]
    if autopilot:
        cmd += ["--autopilot", autopilot]
    if vehicle is not None:
        cmd += ["--vehicle", str(vehicle)]
    proc = process.start(cmd, cwd=tmp)
    wall_end = time.monotonic() + wall_timeout_s
    try:
        with open_link(f"udpin:127.0.0.1:{14550 + instance}", heartbeat_timeout_s=90) as link:
            state = {"t": 0.0}

            def pump() -> None:
                if proc.poll() is not None:
                    raise RuntimeError(f"sitl up exited with {proc.returncode}")
                m = link.recv(types={"ATTITUDE"}, timeout_s=30.0)
                if m is None:
                    raise RuntimeError(f"no ATTITUDE from instance {instance}")
                state["t"] = m.time_boot_ms * 1e-3
                if time.monotonic() > wall_end:
                    raise TimeoutError("flight took too long")

            def wait(dt: float, each=None) -> None:
                pump()
                t0 = state["t"]
                nxt = t0
                while state["t"] - t0 < dt:
                    if each is not None and state["t"] >= nxt:
                        each()
                        nxt = state["t"] + 0.1
                    pump()

            def command(c: int, *p: float) -> int:
                r = command_long(link, c, *p, timeout_s=30.0, retries=2)  # 3 sends, 10 s each
                if r.result is None:
                    raise RuntimeError(f"no COMMAND_ACK for {c}")
                return r.result

            def sp(x: float, y: float, z: float, yaw: float) -> None:
                link.send("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=1, target_component=1,
                          coordinate_frame=1, type_mask=POS_YAW_MASK, x=x, y=y, z=z, vx=0, vy=0, vz=0, afx=0,
                          afy=0, afz=0, yaw=yaw, yaw_rate=0)

            wait(3.0)
            for _ in range(20):
                if command(400, 1.0) == 0:
                    break
                wait(1.0)
            else:
                raise RuntimeError("arming refused")
            assert command(22, 0, 0, 0, math.nan, math.nan, math.nan, TAKEOFF_M) == 0
            wait(10.0)
            m = link.recv(types={"LOCAL_POSITION_NED"}, timeout_s=5.0)
            if m is None or m.z > -0.6 * TAKEOFF_M:
                raise RuntimeError(f"did not take off: LOCAL_POSITION_NED {m}")
            if steps:
                x0, y0 = (m.x, m.y) if m is not None else (0.0, 0.0)
                att = link.recv(types={"ATTITUDE"}, timeout_s=5.0)
                yaw0 = att.yaw if att is not None else 0.0
                z0 = -TAKEOFF_M
                hold = [x0, y0, z0, yaw0]
                wait(0.5, each=lambda: sp(*hold))
                assert command(176, 1, 6, 0) == 0  # offboard
                if seq is None:
                    seq = [(0.5, 0, 0, 0, hold_s), (0, 0, 0, 0, hold_s), (0, 0.5, 0, 0, hold_s), (0, 0, 0, 0, hold_s),
                           (0, 0, -0.4, 0, hold_s), (0, 0, 0, 0, hold_s), (0, 0, 0, 0.6, hold_s), (0, 0, 0, 0, hold_s)]
                for _ in range(repeat):
                    for dx, dy, dz, dyaw, seg_s in seq:
                        target = (x0 + dx, y0 + dy, z0 + dz, yaw0 + dyaw)
                        wait(seg_s, each=lambda target=target: sp(*target))
            else:
                wait(hold_s * repeat)
            command(21)  # land
            t_land = time.monotonic()
            while time.monotonic() - t_land < 120:
                hb = link.recv(types={"HEARTBEAT"}, timeout_s=2.0)
                if hb is not None and hb.type != 6 and not hb.base_mode & 128:
                    break
            wait(1.0)
    except Exception as exc:
        out, err = _stop(proc)
        raise RuntimeError(f"flight on instance {instance} failed: {exc}; sitl up said: {err[-3000:]}") from exc
    out, err = _stop(proc)
    logs = sorted(rootfs.glob("log/**/*.ulg"), key=lambda p: p.stat().st_mtime)
    if not logs:
        raise RuntimeError(f"no ULog under {rootfs}/log: {err[-2000:]}")
    return logs[-1]


def _stop(proc: subprocess.Popen) -> tuple[str, str]:
    """SIGINT, then SIGTERM, then SIGKILL (each after a wait): never leave the loop running."""
    return process.stop(proc, signal.SIGINT, 60.0, term_s=20.0, kill_s=10.0)


if __name__ == "__main__":  # (cd tests && python -m harness.report_flight OUTDIR [REPEAT] [VEHICLE])
    import shutil

    from harness.instances import take_instance

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    veh = Path(sys.argv[3]) if len(sys.argv) > 3 else None
    inst = take_instance()
    log = fly(out, inst, vehicle=veh, repeat=int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    dst = out / f"flight{inst}.ulg"
    shutil.copy(log, dst)
    print(dst)
