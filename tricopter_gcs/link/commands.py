"""Vehicle commands over a :class:`~tricopter_gcs.link.connection.Link`: COMMAND_LONG with its
acknowledgement, PX4 modes, arming, the EKF origin, storing parameters, a reboot, and the vehicle's own clock.

PX4 facts used here (``docs/px4-facts.md`` D and E, PX4 ``src/modules/commander``):
- PX4's custom modes (main and sub mode) are defined in :mod:`tricopter_gcs.px4.modes`; MAVSDK and
  QGroundControl switch modes with MAV_CMD_DO_SET_MODE (176) param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
  param2 = main mode, param3 = sub mode.
- Without GPS, PX4 has no global position until it is given an origin: Hold (AUTO_LOITER, the mode it boots
  in) requires one for a multicopter (``ModeUtil/mode_requirements.cpp``), so arming is refused with
  "Resolve system health failures first". SET_GPS_GLOBAL_ORIGIN sets EKF2's origin; from then on the local
  position also gives a global one.
- Time: every telemetry message carries the vehicle's boot time (``time_boot_ms`` or ``time_usec``); in
  lockstep SITL it is the simulator's time. :func:`vehicle_time_s` reads it, so waits can be in vehicle time
  (:func:`set_global_origin` times out in vehicle time).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

from tricopter_gcs.errors import LinkError
from tricopter_gcs.link.param_options import DEFAULT_OPTIONS, ProtocolOptions
from tricopter_gcs.px4.modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
from tricopter_gcs.px4.modes import MODES as PX4_MODES
from tricopter_gcs.px4.modes import decode_custom_mode as decode_px4_mode
from tricopter_gcs.px4.modes import mode_name as px4_mode_name

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = [
    "MAV_RESULT", "CommandResult", "command_long", "set_mode", "arm", "disarm", "set_global_origin",
    "decode_px4_mode", "px4_mode_name", "vehicle_time_s", "PX4_MODES", "DEFAULT_ORIGIN",
    "wait_position_settled", "SETTLED_EPH_M", "store_parameters", "MAV_CMD_PREFLIGHT_STORAGE", "reboot_and_wait",
]

#: where the EKF origin goes when there is no GPS (lat deg, lon deg, alt m AMSL): the paper's lab, the
#: University of Manchester, whose Earth field the bridge's magnetometer models (declination -1 deg,
#: ``sitl_bridge.sensors.EarthField``). PX4 takes the declination at the origin from its world magnetic model
#: (EKF2_DECL_TYPE bit 0), so an origin elsewhere turns its heading off the true one (docs/reference.md)
DEFAULT_ORIGIN = (53.4669, -2.2339, 50.0)
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_PREFLIGHT_STORAGE = 245  # param1 1: write the parameters to persistent storage
from tricopter_gcs.px4.modes import MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN  # noqa: E402 - re-exported
REBOOT_SILENCE_S = 0.3  # no message at all for this long after the ACK: the vehicle is rebooting
MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
              5: "IN_PROGRESS", 6: "CANCELLED"}


@dataclass(frozen=True)
class CommandResult:
    command: int
    result: int | None  # MAV_RESULT, None when no COMMAND_ACK arrived
    vehicle_time_s: float | None

    @property
    def accepted(self) -> bool:
        return self.result == 0

    @property
    def name(self) -> str:
        return "NO_ACK" if self.result is None else MAV_RESULT.get(self.result, str(self.result))


def vehicle_time_s(m: Any) -> float | None:
    """The vehicle's boot time carried by message ``m`` (s), or None if it carries none."""
    t = getattr(m, "time_boot_ms", None)
    if t is not None:
        return t * 1e-3
    t = getattr(m, "time_usec", None)
    if t is not None and t < 10**14:  # boot time, not UNIX time
        return t * 1e-6
    return None


def command_long(link: MavLink, command: int, *params: float, timeout_s: float = 3.0, retries: int = 2,
                 on_message: Callable[[Any], None] | None = None) -> CommandResult:
    """Send COMMAND_LONG and wait for its COMMAND_ACK (re-sent with ``confirmation`` + 1 up to ``retries``
    times, as MAVLink's command protocol says). Messages seen meanwhile go to ``on_message``."""
    p = list(params) + [0.0] * (7 - len(params))
    last_t: float | None = None
    for confirmation in range(retries + 1):
        link.send("COMMAND_LONG", target_system=link.target_system, target_component=link.target_component,
                  command=command, confirmation=confirmation, param1=p[0], param2=p[1], param3=p[2],
                  param4=p[3], param5=p[4], param6=p[5], param7=p[6])
        deadline = time.monotonic() + timeout_s / (retries + 1)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            m = link.recv(timeout_s=left)
            if m is None:
                continue
            t = vehicle_time_s(m)
            if t is not None:
                last_t = t
            if on_message is not None:
                on_message(m)
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                if m.result == 5:  # IN_PROGRESS: the final answer follows
                    continue
                return CommandResult(command, int(m.result), last_t)
    return CommandResult(command, None, last_t)


def store_parameters(link: MavLink, **kw: Any) -> CommandResult:
    """MAV_CMD_PREFLIGHT_STORAGE, param1 1 (write parameters to storage), as QGroundControl sends it.

    PX4 v1.16 acknowledges it before the write: Commander answers ACCEPTED and hands the save to its worker
    thread (``src/modules/commander/Commander.cpp``, ``WorkerThread::Request::ParamSaveDefault``), so an ACK
    says the save was started, not that it is on disk."""
    return command_long(link, MAV_CMD_PREFLIGHT_STORAGE, 1.0, **kw)


def reboot_and_wait(link: MavLink, opts: ProtocolOptions = DEFAULT_OPTIONS) -> float:
    """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN(1); wait for the ACK, the heartbeat to stop and to come back (within
    ``opts.reboot_timeout_s``). Returns the seconds until the vehicle was back. LinkError on timeout or a
    refused reboot."""
    t0 = time.monotonic()
    ack = command_long(link, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0, timeout_s=2.5, retries=4)
    if ack.result is None:
        raise LinkError(f"{link.url}: no answer to the reboot command")
    if not ack.accepted:
        hint = ("; PX4 SITL refuses every reboot over MAVLink (no board reset in its POSIX build): "
                "'tricopter-gcs sitl reboot --instance N' power-cycles a 'sitl up --autopilot px4' loop"
                if MAV_RESULT.get(ack.result) == "DENIED" else "")
        raise LinkError(f"{link.url}: vehicle refused to reboot (MAV_RESULT {ack.result}){hint}")
    # the vehicle goes silent (nothing at all for REBOOT_SILENCE_S), then heartbeats come back
    went_down = False
    deadline = t0 + opts.reboot_timeout_s
    while time.monotonic() < deadline:
        m = link.recv(types=("HEARTBEAT",), timeout_s=0.05)
        now = time.monotonic()
        if not went_down:
            went_down = now - link.last_rx_s >= REBOOT_SILENCE_S
        elif m is not None and m.get_srcComponent() == link.target_component:
            return now - t0
    what = "come back" if went_down else "go down"
    raise LinkError(f"{link.url}: vehicle did not {what} within {opts.reboot_timeout_s:g} s after the reboot command")


def set_mode(link: MavLink, mode: str, **kw: Any) -> CommandResult:
    """Switch PX4 to ``mode`` (a key of :data:`PX4_MODES`)."""
    try:
        main, sub = PX4_MODES[mode.upper()]
    except KeyError:
        raise ValueError(f"unknown PX4 mode {mode!r}; expected one of {', '.join(PX4_MODES)}") from None
    return command_long(link, MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(main), int(sub), **kw)


def arm(link: MavLink, force: bool = False, **kw: Any) -> CommandResult:
    return command_long(link, MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0 if force else 0.0, **kw)


def disarm(link: MavLink, force: bool = False, **kw: Any) -> CommandResult:
    return command_long(link, MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0, **kw)


#: EKF2's horizontal position accuracy (ESTIMATOR_STATUS.pos_horiz_accuracy, m) below which the origin is sent
SETTLED_EPH_M = 1.0


def wait_position_settled(link: MavLink, max_eph_m: float = SETTLED_EPH_M, hold_s: float = 0.5,
                          timeout_s: float = 30.0, wall_timeout_s: float | None = None) -> float | None:
    """Wait until the vehicle's ESTIMATOR_STATUS reports a horizontal position accuracy below ``max_eph_m``
    for ``hold_s`` of vehicle time; returns that accuracy (m), or None after ``timeout_s`` of vehicle time.

    Why: an origin that reaches EKF2 while its first fake-position fix is still converging can leave the
    horizontal accuracy at its initial 14 m for good (on the ground flow measures velocity only), so commander
    calls the local position invalid (eph > COM_POS_FS_EPH) and the pre-arm checks never pass; the
    measurements are in docs/px4-findings.md."""
    wall_end = time.monotonic() + (wall_timeout_s if wall_timeout_s is not None else 30.0 + 5 * timeout_s)
    t0: float | None = None
    good_since: float | None = None
    while time.monotonic() < wall_end:
        m = link.recv(types={"ESTIMATOR_STATUS"}, timeout_s=1.0)
        if m is None:
            continue
        t = vehicle_time_s(m)
        if t is None:
            continue
        t0 = t if t0 is None else t0
        eph = float(m.pos_horiz_accuracy)
        if eph == eph and 0.0 < eph < max_eph_m:
            good_since = t if good_since is None else good_since
            if t - good_since >= hold_s:
                return eph
        else:
            good_since = None
        if t - t0 > timeout_s:
            return None
    return None


def set_global_origin(link: MavLink, lat_deg: float, lon_deg: float, alt_m: float, timeout_s: float = 60.0,
                      wall_timeout_s: float | None = None) -> bool:
    """Send SET_GPS_GLOBAL_ORIGIN (every 0.5 s of vehicle time) until the vehicle reports GPS_GLOBAL_ORIGIN
    with it (PX4 answers once EKF2 has taken the origin, which needs an initialised filter); True when it did
    within ``timeout_s`` of VEHICLE time (wall-clock guard: 30 s + 5 x that)."""
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"origin {lat_deg}, {lon_deg}: latitude must be in [-90, 90], longitude in [-180, 180]")
    wall_end = time.monotonic() + (wall_timeout_s if wall_timeout_s is not None else 30.0 + 5 * timeout_s)
    lat, lon, alt = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), int(round(alt_m * 1000))
    t0: float | None = None
    t_sent: float | None = None
    t_now = 0.0
    while time.monotonic() < wall_end:
        if t_sent is None or t_now - t_sent >= 0.5:
            link.send("SET_GPS_GLOBAL_ORIGIN", target_system=link.target_system, latitude=lat, longitude=lon,
                      altitude=alt, time_usec=0)
            t_sent = t_now
        m = link.recv(timeout_s=0.5)
        if m is None:
            t_sent = None  # nothing heard: resend
            continue
        t = vehicle_time_s(m)
        if t is not None:
            t_now = t
            t0 = t if t0 is None else t0
            if t_sent is not None and t_sent > t_now:
                t_sent = t_now
        if m.get_type() == "GPS_GLOBAL_ORIGIN" and abs(m.latitude - lat) <= 1 and abs(m.longitude - lon) <= 1:
            return True
        if t0 is not None and t_now - t0 > timeout_s:
            return False
    return False
