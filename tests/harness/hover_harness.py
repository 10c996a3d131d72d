"""Test harness for `tricopter-gcs hover-test`: the loop as a user starts it (`sitl up`, or `sitl bridge` with
its run-time control channel plus `sitl vehicle`), the hover test as a subprocess, a UDP proxy that can stop
forwarding, and the bridge's ground truth. Not a test module. The loop instance comes from the caller, taken
with :mod:`harness.instances` (fixture ``loop_instance``)."""
from __future__ import annotations

import csv
import json
import select
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from harness import process
from harness.process import READY_TIMEOUT_S
from harness.paths import CLI, DATA, GENERATED_PARAMS as PARAMS, PX4_DIR, REPO, env as _env  # noqa: F401
#: the reference loop's pace for hover tests (``--speed``), not ``max``. hover-test and MAVSDK are outside the
#: lockstep and stream offboard set-points at 20 Hz of *wall* time, while COM_OF_LOSS_T (1 s) counts *vehicle*
#: time: at ``--speed max`` (7.7x idle, 7.3x in a loaded run) a client or relay stalled for 0.13-0.14 s of
#: wall time tripped "Failsafe activated: offboard connection lost" (a loaded full run, 2026-12-22,
#: test_acceptance_plan_passes_and_agrees_with_ground_truth, 18 s into the hold). At 4x the same failsafe needs a
#: 0.25 s stall, and load only slows the loop further below 4x, which widens the margin (as in test_vehicle_mavsdk)
REFERENCE_SPEED = "4"


def wait_heartbeat(instance: int, timeout_s: float = 60.0) -> None:
    from tricopter_gcs.link.connection import open_link

    with open_link(f"udpout:127.0.0.1:{18570 + instance}", heartbeat_timeout_s=timeout_s):
        pass


class Loop:
    """Bridge + reference vehicle. ``control=True``: `sitl bridge --control-port` + `sitl vehicle` (run-time
    faults, wind); otherwise `sitl up`."""

    def __init__(self, tmp: Path, instance: int, *, control: bool = False, wind: str | None = None,
                 drag: float | None = None, faults: str = "", params: Path | None = PARAMS) -> None:
        self.instance = instance
        self.tmp = Path(tmp)
        self.rootfs = self.tmp / f"rootfs{instance}"
        self.control_port = 24600 + instance if control else None
        self.procs: list[subprocess.Popen] = []
        p = ["--px4-params", str(params)] if params else []
        if control:
            self.gt_path = self.tmp / f"groundtruth{instance}.csv"
            cmd = CLI + ["sitl", "bridge", "--instance", str(instance), "--speed", REFERENCE_SPEED, "--sessions", "1",
                         "--control-port", str(self.control_port), "--log", str(self.gt_path)] + p
            if wind:
                cmd += ["--wind", wind, "--drag", str(drag or 0.0)]
            if faults:
                cmd += ["--faults", faults]
            self.bridge = process.start(cmd, cwd=self.tmp)
            self.vehicle = process.start(CLI + ["sitl", "vehicle", "--instance", str(instance), "--rootfs",
                                                str(self.rootfs), "--connect-timeout-s", "30"] + p, cwd=self.tmp)
            self.procs = [self.vehicle, self.bridge]
        else:
            self.gt_path = None
            cmd = CLI + ["sitl", "up", "--instance", str(instance), "--speed", REFERENCE_SPEED, "--rootfs", str(self.rootfs)] + p
            if faults:
                cmd += ["--faults", faults]
            self.up = process.start(cmd, cwd=self.tmp)
            self.procs = [self.up]

    def __enter__(self) -> "Loop":
        try:
            wait_heartbeat(self.instance)
            self.proxy = PROXIES[self.instance] = DropProxy(self.instance)
            deadline = time.monotonic() + 10.0
            while self.proxy.forwarded[0] < 50 and time.monotonic() < deadline:  # the vehicle answers the proxy
                time.sleep(0.05)
            time.sleep(1.0)  # MAVSDK started within the first second of the relay missed the vehicle (seen, not understood)
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ------------------------------------------------------------------ run-time faults
    def control(self, text: str) -> dict[str, Any]:
        assert self.control_port is not None
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            u.sendto(text.encode(), ("127.0.0.1", self.control_port))
            end = time.monotonic() + 5.0
            while True:  # the reply comes from the control port; a stray datagram of another test is dropped
                r, _, _ = select.select([u], [], [], max(0.0, end - time.monotonic()))
                assert r, "no reply from the bridge's control channel"
                data, sender = u.recvfrom(65536)
                if sender[1] == self.control_port:
                    break
            reply = json.loads(data.decode())
        finally:
            u.close()
        assert reply.get("ok"), reply
        return reply

    def wait_airborne(self, then_sim_s: float, wall_timeout_s: float = 90.0) -> float:
        """Wait until the vehicle has been off the ground ``then_sim_s`` of simulated time; returns that time."""
        deadline = time.monotonic() + wall_timeout_s
        t_air = None
        while time.monotonic() < deadline:
            st = self.control("status")
            if not st["landed"]:
                t_air = st["sim_time_s"] if t_air is None else t_air
                if st["sim_time_s"] - t_air >= then_sim_s:
                    return st["sim_time_s"]
            time.sleep(0.05)
        raise TimeoutError("the vehicle did not take off")

    # ------------------------------------------------------------------ stop and ground truth
    def stop(self) -> None:
        proxy = PROXIES.pop(self.instance, None)
        if proxy is not None:
            proxy.close()
        for p in self.procs:
            if p.poll() is None:
                process.stop(p, signal.SIGTERM if p is getattr(self, "vehicle", None) else signal.SIGINT, 30.0)

    def ground_truth(self) -> dict[str, list[float]]:
        if self.gt_path is None:
            files = sorted((self.rootfs / "groundtruth").glob("*.csv"))
            assert len(files) == 1, files
            path = files[0]
        else:
            path = self.gt_path
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        return {k: [float(r[k]) for r in rows] for k in rows[0]}


def hover_test(tmp: Path, instance: int, plan: str | Path, *extra: str, mavsdk_url: str | None = None,
               wait: bool = True, timeout_s: float = 240.0) -> Any:
    out = Path(tmp) / f"results{instance}"
    # the reference vehicle answers whoever sent last (udpout to its GCS port); PX4 keeps the partner that
    # 'sitl up --autopilot px4' claimed for it (udpin on 14550+N)
    link = f"udpin:127.0.0.1:{14550 + instance}" if instance in PX4_INSTANCES else f"udpout:127.0.0.1:{18570 + instance}"
    cmd = CLI + ["hover-test", str(plan), "--instance", str(instance), "--params", str(PARAMS), "--out", str(out),
                 "--json", "--link-url", link, *extra]
    cmd += ["--mavsdk-url", mavsdk_url or PROXIES[instance].mavsdk_url]
    proc = process.start(cmd, cwd=tmp)
    proc.out_dir = out  # type: ignore[attr-defined]
    if not wait:
        return proc
    out_s, err_s = proc.communicate(timeout=timeout_s)
    return proc.returncode, out_s, err_s, out


def down_and_disarmed_in_truth(gt: dict[str, list[float]]) -> tuple[bool, bool]:
    """(disarmed and at rest on the floor, upright on its feet). Since the plant has real ground contact
    (issue 13) a crash is a crash: with its rear motor out a tricopter falls and may end on its back."""
    import math

    speed = math.sqrt(gt["vn_m_s"][-1] ** 2 + gt["ve_m_s"][-1] ** 2 + gt["vd_m_s"][-1] ** 2)
    rates = math.sqrt(gt["p_rad_s"][-1] ** 2 + gt["q_rad_s"][-1] ** 2 + gt["r_rad_s"][-1] ** 2)
    down = gt["armed"][-1] == 0 and speed < 0.02 and rates < 0.05 and gt["z_m"][-1] > -0.2
    return down, bool(gt["landed"][-1] == 1)


def truth_frame(gt: dict, res: dict):
    """Ground truth in the take-off frame, on the autopilot's clock (aligned at the arming instant)."""
    import numpy as np

    t = np.array(gt["t_s"])
    armed = np.array(gt["armed"])
    i0 = int(np.flatnonzero(armed > 0)[0])
    off = t[i0] - res["t_armed_s"]
    x = np.array(gt["x_m"]) - gt["x_m"][i0]
    y = np.array(gt["y_m"]) - gt["y_m"][i0]
    h = -(np.array(gt["z_m"]) - gt["z_m"][i0])
    yaw = np.unwrap(np.array(gt["yaw_rad"])) - gt["yaw_rad"][i0]
    return t - off, x, y, h, yaw


def check_acceptance_truth(d: dict, tt, x, y, h, yaw) -> None:
    """The acceptance plan's figures in the ground truth (take-off frame, autopilot clock): 0.6 m after the
    60 s hold, true steps 0.3/0.3/0.2 m +- 3 cm and 20 deg +- 2 deg, back within 0.1 m of the take-off point."""
    import math

    import numpy as np

    segs = d["segments"]
    assert [s["segment"] for s in segs][1] == "2:hold"
    assert abs((segs[1]["t_end_s"] - segs[1]["t_start_s"]) - 60.0) < 0.1

    def mean_end(i, arr):  # the last 2 s of segment i
        s = segs[i]
        k = (tt >= s["t_end_s"] - 2.0) & (tt <= s["t_end_s"])
        return float(np.mean(arr[k]))

    assert abs(mean_end(1, h) - 0.6) < 0.03
    assert abs(mean_end(2, x) - mean_end(1, x) - 0.3) < 0.03
    assert abs(mean_end(3, y) - mean_end(2, y) - 0.3) < 0.03
    assert abs(mean_end(4, h) - mean_end(3, h) - 0.2) < 0.03
    assert abs(np.degrees(mean_end(5, yaw) - mean_end(4, yaw)) - 20.0) < 2.0
    # back to the take-off point by the estimate: the truth is within the flow odometry's drift (about 5 cm
    # after 100 s measured), not at a random place
    assert math.hypot(mean_end(6, x), mean_end(6, y)) < 0.1


def landed_and_disarmed_in_truth(gt: dict[str, list[float]]) -> bool:
    ok = gt["armed"][-1] == 0 and gt["landed"][-1] == 1
    if not ok:
        last = {k: v[-1] for k, v in gt.items()}
        print("ground truth at the end:", {k: round(v, 3) for k, v in last.items()})
    return ok


#: the API-link proxy of each running loop (instance -> DropProxy)
PROXIES: dict[int, "DropProxy"] = {}
#: the instances a :class:`Px4Loop` runs on now (real PX4: hover-test listens on the GCS port instead)
PX4_INSTANCES: set[int] = set()


class DropProxy:
    """UDP proxy on the vehicle's API link, relaying between it and MAVSDK (udpin on a free port). It binds
    the API link's own port 14540+N: `sitl up --autopilot px4` claims PX4's link from there (PX4 keeps its
    first partner for the whole boot), and the reference vehicle sends there. It greets the vehicle from it too.
    (14540+N is also the GCS port of instance N-10: :mod:`harness.instances` locks ports, not numbers.)
    :meth:`drop` stops forwarding both ways for a while (a telemetry loss)."""

    def __init__(self, instance: int) -> None:
        from tricopter_gcs.link.codec import MavCodec

        self.vehicle_addr = ("127.0.0.1", 14580 + instance)
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.a.bind(("127.0.0.1", 14540 + instance))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        self.mavsdk_port = probe.getsockname()[1]
        probe.close()
        self.mavsdk_url = f"udpin://127.0.0.1:{self.mavsdk_port}"
        self.mavsdk_addr = ("127.0.0.1", self.mavsdk_port)
        self._hello = MavCodec(255, 191).encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                                                system_status=4, mavlink_version=3)
        self._drop_until = 0.0
        self._stop = False
        self.dropped = 0
        self.forwarded = [0, 0]   # vehicle -> MAVSDK, MAVSDK -> vehicle
        self._heard = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def drop(self, wall_s: float) -> None:
        self._drop_until = time.monotonic() + wall_s

    def _run(self) -> None:
        t_hello = 0.0
        while not self._stop:
            if not self._heard and time.monotonic() - t_hello > 0.2:
                try:
                    self.a.sendto(self._hello, self.vehicle_addr)
                except OSError:  # an ICMP error of an earlier datagram: the vehicle is not up yet
                    pass
                t_hello = time.monotonic()
            r, _, _ = select.select([self.a, self.b], [], [], 0.1)
            for s in r:
                try:
                    data, _ = s.recvfrom(65536)
                except OSError:  # ICMP port unreachable of an earlier datagram
                    continue
                if s is self.a:
                    self._heard = True
                if time.monotonic() < self._drop_until:
                    self.dropped += 1
                    continue
                try:
                    if s is self.a:
                        self.b.sendto(data, self.mavsdk_addr)
                        self.forwarded[0] += 1
                    else:
                        self.a.sendto(data, self.vehicle_addr)
                        self.forwarded[1] += 1
                except OSError:  # MAVSDK not listening yet
                    pass

    def close(self) -> None:
        self._stop = True
        self.t.join(2.0)
        self.a.close()
        self.b.close()


def px4_skip_reason() -> str | None:
    """Why the real-PX4 tests cannot run here, or None."""
    if not (PX4_DIR / "bin" / "px4").exists():
        return f"no PX4 SITL build at {PX4_DIR}"
    h = subprocess.run(CLI + ["sitl", "up", "--help"], capture_output=True, text=True, env=_env(), timeout=60)
    if "--autopilot" not in h.stdout:
        return "this tree's 'sitl up' has no --autopilot px4 yet"
    return None


class Px4Loop(Loop):
    """`sitl up --autopilot px4` (real PX4 v1.16.0 SITL + the bridge), with the bridge's control channel;
    waits for its 'sitl up: ready' line.

    PX4 runs in real time here (--speed 1), as on hardware. At --speed max on the loaded 2-core machine (twice,
    2026-12-17, once with no other PX4 running) MAVSDK and the link could not keep up with PX4's ~10x message
    rate: PX4 took the arm command 97 s of its time after it was sent, disarmed itself 11 s later
    (COM_DISARM_PRFLT) before the take-off command arrived, and the log download lost 30,619 of 47,788
    chunks. At --speed 1 the same four tests flew."""

    def __init__(self, tmp: Path, instance: int) -> None:  # noqa: D401 - not calling Loop.__init__
        self.instance = instance
        PX4_INSTANCES.add(instance)
        self.tmp = Path(tmp)
        self.rootfs = self.tmp / f"px4root{instance}"
        self.control_port = 24600 + instance
        self.gt_path = None
        self.stderr_lines: list[str] = []
        cmd = CLI + ["sitl", "up", "--autopilot", "px4", "--instance", str(instance), "--speed", "1", "--rootfs",
                     str(self.rootfs), "--px4-params", str(PARAMS), "--control-port", str(self.control_port)]
        self.up = process.start(cmd, cwd=self.tmp, stdout=subprocess.DEVNULL)
        self.procs = [self.up]
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.up.stderr:
            self.stderr_lines.append(line)

    def __enter__(self) -> "Px4Loop":
        try:
            process.wait_ready_line(self.up, lambda: "".join(self.stderr_lines), READY_TIMEOUT_S)
        except AssertionError as exc:
            self.stop()
            raise RuntimeError(f"PX4 did not get ready: {exc}") from None
        self.proxy = PROXIES[self.instance] = DropProxy(self.instance)
        deadline = time.monotonic() + 20.0
        while self.proxy.forwarded[0] < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        return self

    def stop(self) -> None:
        proxy = PROXIES.pop(self.instance, None)
        if proxy is not None:
            proxy.close()
        PX4_INSTANCES.discard(self.instance)
        if self.up.poll() is None:
            process.stop(self.up, signal.SIGTERM, 60.0, read=False)
