"""The real-PX4 loop behind ``tricopter-gcs sitl up --autopilot px4``: bridge + PX4 SITL, configured from
the generated files with the toolkit's own parameter push, left ready to arm on flow and range.

Sequence (why: :mod:`sitl_bridge.px4_process`): boot 1 (bridge without a log) -> push the configuration ->
store it (MAV_CMD_PREFLIGHT_STORAGE) and wait until ``parameters.bson`` holds it -> stop PX4 -> boot 2
(bridge with the ground-truth log) -> push again, which must find nothing to change: a value that had to be
set again means PX4 booted without it (boot-time parameters such as EKF2_HGT_REF would then be PX4's), so
it is stored and PX4 restarted once more, up to :data:`MAX_FLIGHT_BOOTS`, and failing that the start fails
-> set the EKF origin -> wait for PX4's pre-arm checks. Returns data; the CLI prints.

:meth:`Px4Loop.reboot` power-cycles PX4 later (``sitl reboot``, through :mod:`sitl_bridge.supervisor`): read
and store every parameter -> stop PX4 and the bridge -> the same flight boot, checked against what was read.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from sitl_bridge.px4_process import (DEFAULT_ORIGIN, Px4Build, Px4Process, api_url, claim_api_link,
                                     gcs_claim_url, gcs_port, gcs_url, simulator_port, wait_ready, wait_saved)
from tricopter_gcs.errors import InputError, LinkError

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["Px4LoopConfig", "Px4Loop", "default_configuration"]

BRIDGE_START_TIMEOUT_S = 60.0
HEARTBEAT_TIMEOUT_S = 120.0  # wall: PX4's boot on a loaded 2-core machine
#: flight boots tried before the start fails when PX4 comes up without its stored configuration
MAX_FLIGHT_BOOTS = 3
STORE_QUIET_S = 1.0  # wall: parameters.bson unchanged this long after the store command
SAVE_TIMEOUT_S = 10.0  # wall: PX4 writes parameters.bson within ~2 s of the last change (autosave) or the command


@dataclass
class Px4LoopConfig:
    build: Px4Build
    rootfs: Path
    instance: int = 0
    speed: str = "1"  # "max" or a factor, as for the bridge
    vehicle: str = "paper"
    gains: str = "tuned"
    px4_params: str | None = None  # a PX4 parameter file; default: generated for the vehicle and gains
    seed: int = 0
    faults: str = ""
    control_port: int | None = None
    bridge_extra: list[str] = field(default_factory=list)
    origin: tuple[float, float, float] = DEFAULT_ORIGIN
    wait_ready: bool = True  # False: no EKF origin, no wait for the pre-arm checks (tests of arming refusals)


def default_configuration(vehicle_spec: str, gains_spec: str, version: str) -> tuple[str, str]:
    """(file name, text) of the QGC .params file ``tricopter-gcs generate`` writes for this vehicle, gain set
    and PX4 version (frame, allocation, outputs, gains, indoor flow estimator)."""
    from tricopter_gcs.io import load_gains, load_vehicle
    from tricopter_gcs.px4.generate import Provenance, generate
    from tricopter_gcs import __version__

    v, g = load_vehicle(None if vehicle_spec == "paper" else vehicle_spec), load_gains(gains_spec)
    prov = Provenance(command=f"tricopter-gcs sitl up --autopilot px4 --vehicle {vehicle_spec} --gains {gains_spec}",
                      tool_version=__version__)
    res = generate(v, g, version, provenance=prov)
    name = next(k for k in res.files if k.startswith("px4_params/") and k.endswith(".params"))
    return Path(name).name, res.files[name]


class Px4Loop:
    def __init__(self, cfg: Px4LoopConfig, say: Callable[[str], None] = lambda _s: None) -> None:
        self.cfg = cfg
        self.say = say
        self.rootfs = Path(cfg.rootfs).resolve()
        self.px4: Px4Process | None = None
        self.bridge: subprocess.Popen | None = None
        self.config_file: Path | None = None
        self._heard_px4 = False
        self.report: dict[str, Any] = {"instance": cfg.instance, "autopilot": "px4", "px4_dir": cfg.build.label,
                                       "rootfs": str(self.rootfs), "boots": 0}
        self.ground_truth: Path | None = None
        self.bridge_summary: dict[str, Any] = {}

    # -------------------------------------------------------------------- processes
    def _speed_factor(self) -> float | None:
        return None if self.cfg.speed == "max" else float(self.cfg.speed)

    def _start_bridge(self, log: Path | None) -> None:
        cfg = self.cfg
        cmd = [sys.executable, "-m", "tricopter_gcs.cli", "sitl", "bridge", "--instance", str(cfg.instance),
               "--speed", cfg.speed, "--seed", str(cfg.seed), "--vehicle", cfg.vehicle, "--sessions", "1",
               "--accept-timeout-s", str(BRIDGE_START_TIMEOUT_S), "--json"]
        if self.config_file is not None:
            cmd += ["--px4-params", str(self.config_file)]
        if cfg.faults:
            cmd += ["--faults", cfg.faults]
        if cfg.control_port is not None and log is not None:
            cmd += ["--control-port", str(cfg.control_port)]
        cmd += ["--log", str(log)] if log is not None else ["--no-log"]
        cmd += cfg.bridge_extra
        self.bridge = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=sys.stderr,
                                       text=True, start_new_session=True)
        # the bridge prints its banner once it listens; PX4 retries its connection until then anyway
        time.sleep(0.2)
        if self.bridge.poll() is not None:
            raise LinkError(f"the bridge exited at start (exit code {self.bridge.returncode}); is TCP port "
                            f"{simulator_port(cfg.instance)} in use?")

    def _stop_bridge(self) -> dict[str, Any]:
        b, self.bridge = self.bridge, None
        if b is None:
            return {}
        # PX4 gone: the bridge's one session ends and it exits by itself; a bridge that never had a session
        # (PX4 stopped before it connected) waits for one, so it is stopped at once
        had_session = self._heard_px4
        try:
            out, _ = b.communicate(timeout=10 if had_session else 0.5)
        except subprocess.TimeoutExpired:
            b.send_signal(signal.SIGINT)
            try:
                out, _ = b.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                b.kill()
                out, _ = b.communicate(timeout=5)
        try:
            return json.loads(out) if out and out.strip() else {}
        except ValueError:
            return {}

    def _boot(self, log: Path | None) -> Any:
        from tricopter_gcs.link.connection import open_link

        self._start_bridge(log)
        self._heard_px4 = False  # PX4's heartbeat comes only after it has connected to the bridge
        self.px4 = Px4Process(self.cfg.build, self.rootfs, self.cfg.instance, speed_factor=self._speed_factor())
        self.px4.start()
        self.report["boots"] += 1
        self.report["px4_pid"] = self.px4.pid
        try:
            link = open_link(gcs_claim_url(self.cfg.instance), heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S,
                             give_up=self._exited)
        except LinkError as exc:
            tail = self.px4.console_tail() if self.px4 else ""
            why = self._exited()
            if why and why.startswith("the bridge") and self.bridge is not None and self.bridge.returncode == 2:
                raise InputError(why) from None  # the bridge refused its input (it printed the line itself)
            raise LinkError((f"{why} while PX4 booted" if why else
                             f"PX4 (instance {self.cfg.instance}) sent no heartbeat within {HEARTBEAT_TIMEOUT_S:g} s")
                            + (f"; its console ends with:\n{tail}" if tail else "")) from exc
        self._heard_px4 = True
        try:
            claim_api_link(self.cfg.instance)
        except LinkError:
            link.close()
            raise
        return link

    def _exited(self) -> str | None:
        """Why the start cannot go on: the bridge or PX4 has exited (None while both run)."""
        # PX4 first: when PX4 dies the bridge's session ends and the bridge exits too
        if self.px4 is not None and self.px4.proc is not None and self.px4.proc.poll() is not None:
            return f"PX4 exited (exit code {self.px4.proc.returncode})"
        if self.bridge is not None and self.bridge.poll() is not None:
            return f"the bridge exited (exit code {self.bridge.returncode})"
        return None

    def _halt_px4(self) -> None:
        if self.px4 is not None:
            self.px4.stop()

    # -------------------------------------------------------------------- configuration
    def _push(self, link: MavLink, desired: Any, what: str) -> Any:
        from tricopter_gcs.link.param_push import push
        from tricopter_gcs.px4.metadata import param_table

        table = param_table(self.report.get("px4_version") or "1.16")
        rep = push(link, desired, reboot_required=lambda n: bool(n in table and table[n].reboot_required))
        self.report[what] = {"status": rep.status, "sets": rep.n_sets_sent, "verified": len(rep.verified),
                             "not_on_vehicle": list(rep.unknown), "duration_s": round(rep.duration_s, 3),
                             "reboot_required": list(rep.reboot_required)}
        if rep.status not in ("done", "nothing_to_do"):
            raise LinkError(f"{what}: parameter push ended '{rep.status}' (failed: {', '.join(rep.failed)})")
        return rep

    def _desired(self, link: MavLink) -> Any:
        from tricopter_gcs.io import read_text, write_text_atomic
        from tricopter_gcs.link.vehicle_info import vehicle_info
        from tricopter_gcs.px4.param_file import parse_param_text

        info = vehicle_info(link)
        ver = info.px4_version or "1.16"
        self.report["px4_version"] = ver
        self.report["px4_version_string"] = info.version_string
        if self.cfg.px4_params:
            text, src = read_text(self.cfg.px4_params), self.cfg.px4_params
        else:
            major_minor = ".".join(ver.split(".")[:2])
            try:
                name, text = default_configuration(self.cfg.vehicle, self.cfg.gains, major_minor)
            except InputError as exc:
                raise InputError(f"PX4 {ver}: {exc}") from None
            src = str(self.rootfs / name)
        self.config_file = write_text_atomic(self.rootfs / "tricopter-gcs-applied.params", text)
        self.report["configuration"] = src
        desired, _ = parse_param_text(text, src)
        return desired

    # -------------------------------------------------------------------- the whole start
    def _store(self, link: MavLink, desired: Any, names: Any, what: str) -> None:
        """Ask PX4 to store its parameters and wait until ``parameters.bson`` holds ``names`` at their desired
        values, so that the SIGKILL that stops this boot cannot lose them."""
        from tricopter_gcs.link.commands import store_parameters

        res = store_parameters(link, timeout_s=6.0)
        expected = {n: desired[n].value for n in names if n in desired}
        missing = wait_saved(self.rootfs / "parameters.bson", expected, timeout_s=SAVE_TIMEOUT_S)
        self.report.setdefault("stores", []).append(
            {"after": what, "ack": res.result, "checked": len(expected), "missing": missing})
        if missing:  # the restart's verify push decides: a value PX4 lost is stored again and PX4 restarted
            self.report.setdefault("warnings", []).append(
                f"after {SAVE_TIMEOUT_S:g} s {self.rootfs / 'parameters.bson'} still lacked {len(missing)} value(s) "
                f"({', '.join(missing[:8])}; MAV_CMD_PREFLIGHT_STORAGE result {res.result})")

    def _store_settled(self, link: MavLink) -> None:
        """Store PX4's parameters and wait until ``parameters.bson`` has not changed for STORE_QUIET_S (at
        most SAVE_TIMEOUT_S): the values the airframe script sets at each boot are in no file, so there is no
        list of names to wait for; the boot after checks every value instead."""
        from tricopter_gcs.link.commands import store_parameters

        res = store_parameters(link, timeout_s=6.0)
        bson = self.rootfs / "parameters.bson"
        end, last, quiet_since = time.monotonic() + SAVE_TIMEOUT_S, None, time.monotonic()
        while time.monotonic() < end:
            try:
                st = bson.stat()
                sig = (st.st_mtime_ns, st.st_size)
            except OSError:
                sig = None
            if sig != last:
                last, quiet_since = sig, time.monotonic()
            elif time.monotonic() - quiet_since >= STORE_QUIET_S:
                break
            time.sleep(0.1)
        self.report.setdefault("stores", []).append({"after": "reboot", "ack": res.result})

    def start(self) -> dict[str, Any]:
        """Boot, configure, store, reboot, verify (reboot again if PX4 lost it), set the origin, wait until PX4
        may arm. Returns the report. A link lost because PX4 or the bridge exited says so first."""
        try:
            return self._start()
        except LinkError as exc:
            why = self._exited()
            if why is None or str(exc).startswith(why):
                raise
            raise LinkError(f"{why} during start-up: {exc}") from None

    def _start(self) -> dict[str, Any]:
        self.rootfs.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        logs_before = set(self._logs())
        # boot 1: configure
        self.say(f"booting PX4 (instance {self.cfg.instance}) to configure it")
        link = self._boot(None)
        try:
            desired = self._desired(link)
            rep = self._push(link, desired, "configure_push")
            self._store(link, desired, rep.verified, "configure_push")
        finally:
            link.close()
            self._halt_px4()
            self._stop_bridge()
        # the configuration boot's own log (PX4 SITL logs from boot until SDLOG_MODE 0 applies) is no flight
        link = self._flight_boot(desired, logs_before, "restarting PX4 with its saved configuration")
        return self._make_ready(link, t0)

    def _flight_boot(self, desired: Any, logs_before: set[Path], first_words: str) -> Any:
        """Boot PX4 (and again, up to MAX_FLIGHT_BOOTS, while it comes up without a stored value of
        ``desired``: set it, store it, restart) and return the link of the boot that had everything. Logs
        that appeared since ``logs_before`` (the boots that had to be redone) are removed."""
        redone: list[list[str]] = []
        for flight_boot in range(1, MAX_FLIGHT_BOOTS + 1):
            for p in self._new_logs(logs_before):
                p.unlink()
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            self.ground_truth = self.rootfs / "groundtruth" / f"{stamp}-{self.report['boots'] + 1}.csv"
            self.say(first_words if flight_boot == 1 else
                     f"PX4 booted without {len(redone[-1])} stored value(s) ({', '.join(redone[-1][:4])}); "
                     f"stored again, restarting it (flight boot {flight_boot} of {MAX_FLIGHT_BOOTS})")
            link = self._boot(self.ground_truth)
            try:
                rep = self._push(link, desired, "verify_push")
                if rep.status == "nothing_to_do":
                    return link
                redone.append(sorted(rep.verified))
                self.report["reboots_for_lost_configuration"] = redone
                if flight_boot == MAX_FLIGHT_BOOTS:
                    raise LinkError(f"PX4 came up without its stored configuration in {MAX_FLIGHT_BOOTS} boots: "
                                    f"{len(redone[-1])} value(s) had to be set again after the last "
                                    f"({', '.join(redone[-1][:8])}); {self.rootfs / 'parameters.bson'} is not "
                                    "being kept")
                self._store(link, desired, rep.verified, f"verify_push {flight_boot}")
            except BaseException:
                link.close()
                self._halt_px4()
                self._stop_bridge()
                raise
            link.close()
            self._halt_px4()
            self._stop_bridge()
            if self.ground_truth.exists():
                self.ground_truth.unlink()
        raise AssertionError("unreachable")  # pragma: no cover - the last boot returns or raises

    def _make_ready(self, link: Any, t0: float) -> dict[str, Any]:
        """EKF origin, then PX4's pre-arm checks (unless the loop was started with ``wait_ready`` False);
        closes ``link``."""
        from tricopter_gcs.link.commands import set_global_origin, wait_position_settled

        try:
            if not self.cfg.wait_ready:
                self.report["origin"] = None
                return self._finish(t0)
            # not inside EKF2's first fake-position fusion (see wait_position_settled: the origin there leaves
            # a 14 m horizontal uncertainty that keeps the pre-arm checks failing)
            eph = wait_position_settled(link)
            self.report["eph_before_origin_m"] = None if eph is None else round(eph, 4)
            if eph is None:
                self.report.setdefault("warnings", []).append(
                    "EKF2's horizontal position accuracy did not settle below 1 m within 30 s before the origin")
            if not set_global_origin(link, *self.cfg.origin, timeout_s=60.0):
                raise LinkError("PX4 did not confirm the EKF origin within 60 s of vehicle time (no GPS_GLOBAL_ORIGIN reply)")
            self.report["origin"] = list(self.cfg.origin)
            st = wait_ready(link)
            self.report["ready_vehicle_time_s"] = round(st.vehicle_time_s, 2)
            self.report["estimator_flags_at_ready"] = st.estimator_flags
        finally:
            link.close()
        return self._finish(t0)

    # -------------------------------------------------------------------- power cycle
    def reboot(self) -> dict[str, Any]:
        """Power-cycle PX4 as unplugging a Pixhawk would (PX4 SITL refuses MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        its reboot branch needs CONFIG_BOARDCTL_RESET, which the POSIX build lacks). Refused, with nothing
        changed, while the vehicle is armed or while a ground tool holds UDP 14550+N (the new boot's ground
        link is claimed from there). Otherwise: read every parameter, store them (acknowledged
        MAV_CMD_PREFLIGHT_STORAGE, then ``parameters.bson`` unchanged for a second), stop PX4 and the bridge, boot
        both again (the plant at rest on the ground), check that PX4 came up with the stored values (set,
        store and restart again if not, as at the start), set the EKF origin and wait for the pre-arm checks.
        Flight logs of the boot before are kept. Returns the report (``reboots`` counts these)."""
        import socket

        from tricopter_gcs.link.param_pull import pull
        from tricopter_gcs.px4.modes import MAV_MODE_FLAG_SAFETY_ARMED

        t0 = time.monotonic()
        port = gcs_port(self.cfg.instance)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                raise InputError(f"reboot refused: UDP port {port} is in use (a ground tool listening on "
                                 f"{gcs_url(self.cfg.instance)}); close it for the reboot, nothing was changed") from None
        link = self._open(gcs_claim_url(self.cfg.instance))
        try:
            hb = link.recv(types=("HEARTBEAT",), timeout_s=5.0)
            if hb is not None and int(hb.base_mode) & MAV_MODE_FLAG_SAFETY_ARMED:
                raise InputError("reboot refused: the vehicle is armed (land and disarm first); nothing was changed")
            self.say("reading PX4's parameters to check them after the reboot")
            pulled = pull(link).params
            self._store_settled(link)
        finally:
            link.close()
        logs_before = set(self._logs())
        self.say("stopping PX4 (power off)")
        self._halt_px4()
        self.bridge_summary = self._stop_bridge()
        link = self._flight_boot(pulled, logs_before, "booting PX4 again on its stored parameters")
        self.report["reboots"] = self.report.get("reboots", 0) + 1
        return self._make_ready(link, t0)

    def _open(self, url: str) -> Any:
        from tricopter_gcs.link.connection import open_link

        return open_link(url, heartbeat_timeout_s=10.0, give_up=self._exited)

    def _finish(self, t0: float) -> dict[str, Any]:
        self.report["start_wall_s"] = round(time.monotonic() - t0, 2)
        self.report["gcs_url"] = gcs_url(self.cfg.instance)
        self.report["mavsdk_url"] = api_url(self.cfg.instance)
        return self.report

    def _logs(self) -> list[Path]:
        d = self.rootfs / "log"
        return sorted(d.rglob("*.ulg")) if d.is_dir() else []

    def _new_logs(self, before: set[Path]) -> list[Path]:
        return [p for p in self._logs() if p not in before]

    def alive(self) -> bool:
        return bool(self.px4 and self.px4.alive() and self.bridge and self.bridge.poll() is None)

    def stop(self) -> dict[str, Any]:
        self._halt_px4()
        self.bridge_summary = self._stop_bridge()
        logs = [str(p) for p in self._logs()]
        gt = sorted(str(p) for p in (self.rootfs / "groundtruth").glob("*.csv"))
        self.report.update(steps=self.bridge_summary.get("steps"), sim_time_s=self.bridge_summary.get("sim_time_s"),
                           flight_logs=logs, ground_truth=gt, bridge=self.bridge_summary)
        return self.report
