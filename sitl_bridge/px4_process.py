"""A real PX4 SITL autopilot in the loop: find a PX4 build, run it, configure it, stop it.

``tricopter-gcs sitl up --autopilot px4`` uses this module: the bridge (``sitl bridge``, a child process)
plays the simulator on TCP 4560+N and PX4 itself (``bin/px4`` of a ``px4_sitl_default`` build, e.g.
``../shared/px4-sitl/v1.16.0``) is the autopilot. What PX4 does here was measured on v1.16.0
(``docs/px4-facts.md`` C and D):

- PX4 connects to the simulator as a TCP client and never reconnects: one bridge session per PX4 boot.
- PX4 ignores SIGTERM once it runs; it is stopped with SIGKILL on its process id (PX4 is started directly,
  so the child's pid is PX4's).
- Its GCS link binds UDP 18570+N and sends to 14550 for every instance, until the first ground station
  that talks to it: from then on it answers that address only, for the rest of the boot. So the loop
  claims the link once from UDP port 14550+N (:data:`gcs_port`): every later ground tool listens there
  (``udpin:127.0.0.1:14550+N``), for either autopilot. The API/offboard link (MAVSDK) binds 14580+N and
  sends to 14540+N, but for instances above 9 to 14549 for all of them (``etc/init.d-posix/px4-rc.mavlink``:
  ``[ "$px4_instance" -gt 9 ] && udp_offboard_port_remote=14549``); it too keeps the first partner it hears.
  So for N > 9 the loop claims it from 14540+N (:func:`claim_api_link`): MAVSDK is
  ``udpin://127.0.0.1:14540+N`` for every instance, as for the reference vehicle.
- Parameters persist in ``parameters.bson`` of the working folder; EKF2_HGT_REF, SYS_HAS_GPS and others
  take effect only after a reboot. So the configuration is applied in a first boot (a parameter push: the
  same transaction a user runs against a Pixhawk), PX4 is restarted, a second push proves that nothing is
  left to change, the EKF origin is set (no GPS indoors: no global position otherwise, and PX4 refuses to
  arm in Hold) and the loop waits until PX4's pre-arm checks pass.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from tricopter_gcs.errors import InputError, LinkError
from tricopter_gcs.link.commands import DEFAULT_ORIGIN

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["Px4Build", "find_px4_build", "Px4Process", "gcs_port", "api_port", "simulator_port",
           "gcs_claim_url", "gcs_url", "api_url", "claim_api_link", "wait_ready", "ReadyState", "DEFAULT_AIRFRAME",
           "DEFAULT_ORIGIN", "PX4_SITL_ENV", "read_parameters_bson", "unsaved", "wait_saved"]

DEFAULT_AIRFRAME = 10016  # none_iris: PX4 with the external (MAVLink) simulator, no Gazebo
PX4_SITL_ENV = "PX4_SITL_DIR"
# SYS_STATUS onboard_control_sensors_health bit that PX4 sets while its pre-arm checks pass
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
# ESTIMATOR_STATUS flags
ESTIMATOR_ATTITUDE, ESTIMATOR_POS_HORIZ_REL = 1, 8


def simulator_port(instance: int) -> int:
    return 4560 + instance


def gcs_port(instance: int) -> int:
    """The UDP port ground tools listen on for vehicle ``instance`` (both autopilots)."""
    return 14550 + instance


def api_port(instance: int) -> int:
    return 14540 + instance


def gcs_url(instance: int) -> str:
    return f"udpin:127.0.0.1:{gcs_port(instance)}"


def api_url(instance: int) -> str:
    return f"udpin://127.0.0.1:{api_port(instance)}"


def gcs_claim_url(instance: int) -> str:
    """Talk first to PX4's GCS port 18570+N from 14550+N, so that PX4 answers there for the whole boot."""
    return f"udpout:127.0.0.1:{18570 + instance}?local_port={gcs_port(instance)}"


def claim_api_link(instance: int, timeout_s: float = 30.0) -> bool:
    """Make PX4's API link (UDP 14580+N) send to 14540+N: greet it from that port until it answers there,
    then free the port for MAVSDK. Instances 0-9 send there already (returns False, nothing sent); above 9
    PX4 would send to 14549. Raises LinkError when the port is taken or PX4 does not answer."""
    import socket

    from tricopter_gcs.link.codec import MavCodec

    if instance <= 9:
        return False
    hello = MavCodec(255, 190).encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                                      system_status=4, mavlink_version=3)
    px4 = ("127.0.0.1", 14580 + instance)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", api_port(instance)))
        except OSError as exc:
            raise LinkError(f"cannot claim PX4's API link: UDP port {api_port(instance)} is in use ({exc})") from None
        s.settimeout(0.2)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                s.sendto(hello, px4)
                _, addr = s.recvfrom(4096)
                if addr[1] == px4[1]:
                    return True
            except (socket.timeout, ConnectionRefusedError):  # not started yet, or nothing within 0.2 s
                continue
    raise LinkError(f"PX4's API link (UDP {px4[1]}) did not answer on {api_port(instance)} within {timeout_s:g} s")


def read_parameters_bson(path: str | os.PathLike[str]) -> dict[str, int | float] | None:
    """The parameters PX4 SITL stored in ``parameters.bson`` (its default parameter file in the working folder):
    a BSON document of INT32 (0x10) and double (0x01, PX4's float32 widened) elements, one a parameter. None
    while the file is absent, short or not a whole document (PX4 may be writing it)."""
    import struct

    try:
        b = Path(path).read_bytes()
    except OSError:
        return None
    if len(b) < 5 or struct.unpack_from("<i", b, 0)[0] != len(b) or b[-1] != 0:
        return None
    out: dict[str, int | float] = {}
    i = 4
    try:
        while b[i] != 0:
            t = b[i]
            j = b.index(0, i + 1)
            name = b[i + 1:j].decode("ascii")
            i = j + 1
            if t == 0x10:
                out[name] = struct.unpack_from("<i", b, i)[0]
                i += 4
            elif t == 0x01:
                out[name] = struct.unpack_from("<d", b, i)[0]
                i += 8
            elif t == 0x08:  # BSON boolean (not used for parameters, skipped like PX4's decoder would read it)
                i += 1
            else:
                return None
    except (IndexError, ValueError, struct.error):
        return None
    return out


def unsaved(stored: dict[str, int | float] | None, expected: dict[str, int | float]) -> list[str]:
    """Names in ``expected`` whose value is not in ``stored`` (floats compared as float32, as PX4 holds them)."""
    import struct

    if stored is None:
        return sorted(expected)

    def f32(x: float) -> float:
        return struct.unpack("<f", struct.pack("<f", float(x)))[0]

    bad = []
    for n, v in expected.items():
        if n not in stored:
            bad.append(n)
        elif isinstance(v, float) or isinstance(stored[n], float):
            if f32(stored[n]) != f32(v):
                bad.append(n)
        elif int(stored[n]) != int(v):
            bad.append(n)
    return sorted(bad)


def wait_saved(path: str | os.PathLike[str], expected: dict[str, int | float], timeout_s: float = 30.0,
               poll_s: float = 0.1) -> list[str]:
    """Wait until PX4's ``parameters.bson`` holds every value in ``expected``; returns the names still missing
    (empty when saved). PX4 saves on its own ~0.3-2 s after a change (its autosave is rate-limited to one save
    in 2 s) and on MAV_CMD_PREFLIGHT_STORAGE; a SIGKILL before that write loses the changes."""
    deadline = time.monotonic() + timeout_s
    while True:
        missing = unsaved(read_parameters_bson(path), expected)
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(poll_s)


@dataclass(frozen=True)
class Px4Build:
    """A PX4 SITL build: ``bin/px4`` and ``etc/`` (PX4's ROMFS) as in ``build/px4_sitl_default``."""

    root: Path
    binary: Path
    etc: Path
    modules: tuple[str, ...]

    @property
    def label(self) -> str:
        return str(self.root)


def _default_dirs() -> list[Path]:
    here = Path(__file__).resolve().parents[1]
    out = []
    for base in (Path.cwd(), here):
        for up in (base.parent, base):
            out.append(up / "shared" / "px4-sitl" / "v1.16.0")
    return out


def find_px4_build(explicit: str | os.PathLike[str] | None = None) -> Px4Build:
    """The PX4 build to run: ``explicit`` (``--px4-dir``), else ``$PX4_SITL_DIR``, else
    ``../shared/px4-sitl/v1.16.0`` beside the current folder or beside this checkout. InputError (exit 2)
    naming what is missing."""
    if explicit is not None:
        cands, what = [Path(explicit)], f"--px4-dir {explicit}"
    elif os.environ.get(PX4_SITL_ENV):
        cands, what = [Path(os.environ[PX4_SITL_ENV])], f"{PX4_SITL_ENV}={os.environ[PX4_SITL_ENV]}"
    else:
        cands = [d for d in _default_dirs() if d.is_dir()]
        what = "no --px4-dir, no $PX4_SITL_DIR and no ../shared/px4-sitl/v1.16.0"
        if not cands:
            raise InputError(f"no PX4 SITL build: {what} (give a PX4 build folder with bin/px4 and etc/, e.g. "
                             "PX4-Autopilot/build/px4_sitl_default)")
    root = cands[0].resolve()
    binary, etc = root / "bin" / "px4", root / "etc"
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise InputError(f"{what}: {binary} is not an executable PX4 binary")
    if not (etc / "init.d-posix" / "rcS").is_file():
        raise InputError(f"{what}: {etc / 'init.d-posix' / 'rcS'} is missing (not a PX4 SITL build)")
    mods_file = root / "modules.txt"
    if mods_file.is_file():
        modules = tuple(m.strip() for m in mods_file.read_text().split() if m.strip())
    else:  # a PX4 build folder has its px4-<module> links in bin/ already
        modules = tuple(sorted(p.name[4:] for p in (root / "bin").glob("px4-*") if p.name != "px4-alias.sh"))
    return Px4Build(root, binary, etc, modules)


class Px4Process:
    """One PX4 boot: ``bin/px4 -d ETC -w ROOTFS -i N`` with ROOTFS as its working folder (parameters.bson,
    log/, dataman). ``ROOTFS/bin`` receives links to the build's binary and its module commands (PX4 finds
    ``px4-<module>`` beside its binary); the build itself is only read. Output goes to ``console_log``."""

    def __init__(self, build: Px4Build, rootfs: Path, instance: int, *, airframe: int = DEFAULT_AIRFRAME,
                 speed_factor: float | None = None, console_log: Path | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.build, self.rootfs, self.instance = build, Path(rootfs), instance
        self.airframe, self.speed_factor = airframe, speed_factor
        self.console_log = Path(console_log) if console_log else self.rootfs / "px4-console.log"
        self.extra_env = dict(env or {})
        self.proc: subprocess.Popen | None = None
        self._log_fh: Any = None

    def _link_bin(self) -> Path:
        b = self.rootfs / "bin"
        b.mkdir(parents=True, exist_ok=True)
        links = {"px4": self.build.binary}
        alias = self.build.binary.parent / "px4-alias.sh"
        if alias.exists():
            links["px4-alias.sh"] = alias
        for m in self.build.modules:
            links[f"px4-{m}"] = Path("px4")
        for name, target in links.items():
            p = b / name
            if p.is_symlink() or p.exists():
                if os.readlink(p) == str(target):
                    continue
                p.unlink()
            os.symlink(target, p)
        return b / "px4"

    def start(self) -> None:
        exe = self._link_bin()
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env["PX4_SYS_AUTOSTART"] = str(self.airframe)
        env["PX4_SIM_HOSTNAME"] = "localhost"
        if self.speed_factor is not None:
            env["PX4_SIM_SPEED_FACTOR"] = repr(self.speed_factor)
        env.update(self.extra_env)
        self.console_log.parent.mkdir(parents=True, exist_ok=True)
        self._log_fh = open(self.console_log, "ab")
        self.proc = subprocess.Popen([str(exe), "-d", str(self.build.etc), "-w", str(self.rootfs), "-i",
                                      str(self.instance)], cwd=self.rootfs, env=env, stdin=subprocess.DEVNULL,
                                     stdout=self._log_fh, stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def console_tail(self, n: int = 8) -> str:
        try:
            lines = [ln for ln in self.console_log.read_text(errors="replace").splitlines() if "poll timeout" not in ln]
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def stop(self) -> None:
        """SIGKILL by pid (PX4 ignores SIGTERM once running), then reap it."""
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.kill(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not ignored
                pass
        if self._log_fh is not None:
            self._log_fh.close()
            self._log_fh = None


@dataclass
class ReadyState:
    prearm_ok: bool = False
    estimator_flags: int = 0
    origin_set: bool = False
    vehicle_time_s: float = 0.0
    texts: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        # On the ground the flow sensor sees nothing (below its minimum distance): EKF2 sits in constant-position
        # mode until take-off and PX4 arms all the same (measured). So: PX4's own pre-arm verdict, an attitude
        # and a relative horizontal position (held constant on the ground).
        need = ESTIMATOR_ATTITUDE | ESTIMATOR_POS_HORIZ_REL
        return self.prearm_ok and (self.estimator_flags & need) == need

    def missing(self) -> str:
        out = []
        if not self.prearm_ok:
            out.append("pre-arm checks failing")
        f = self.estimator_flags
        for bit, name in ((ESTIMATOR_ATTITUDE, "attitude"), (ESTIMATOR_POS_HORIZ_REL, "relative horizontal position")):
            if not f & bit:
                out.append(f"no {name} estimate")
        return ", ".join(out) or "nothing"


def wait_ready(link: MavLink, timeout_vehicle_s: float = 90.0, wall_timeout_s: float = 300.0,
               on_text: Callable[[str], None] | None = None) -> ReadyState:
    """Read SYS_STATUS and ESTIMATOR_STATUS until PX4's pre-arm checks pass and EKF2 has a relative horizontal
    position from flow aiding (not constant-position mode). Timeouts in vehicle time (and a wall guard)."""
    from tricopter_gcs.link.commands import vehicle_time_s

    st = ReadyState()
    t0: float | None = None
    wall_end = time.monotonic() + wall_timeout_s
    good_since: float | None = None
    while time.monotonic() < wall_end:
        m = link.recv(types={"SYS_STATUS", "ESTIMATOR_STATUS", "STATUSTEXT", "ATTITUDE"}, timeout_s=1.0)
        if m is None:
            continue
        typ = m.get_type()
        t = vehicle_time_s(m)
        if t is not None:
            st.vehicle_time_s = t
            t0 = t if t0 is None else t0
        if typ == "SYS_STATUS":
            st.prearm_ok = bool(m.onboard_control_sensors_health & MAV_SYS_STATUS_PREARM_CHECK)
        elif typ == "ESTIMATOR_STATUS":
            st.estimator_flags = int(m.flags)
        elif typ == "STATUSTEXT":
            txt = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            st.texts.append(txt.rstrip("\x00"))
            if on_text is not None:
                on_text(st.texts[-1])
        if st.ready:
            good_since = st.vehicle_time_s if good_since is None else good_since
            if st.vehicle_time_s - good_since >= 1.0:  # held for a second of vehicle time
                return st
        else:
            good_since = None
        if t0 is not None and st.vehicle_time_s - t0 > timeout_vehicle_s:
            break
    raise LinkError(f"PX4 not ready to arm after {st.vehicle_time_s:.1f} s of vehicle time: {st.missing()}")
