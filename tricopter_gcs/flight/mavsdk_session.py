"""The hover test's MAVSDK session: the connection, the telemetry feed and the commands, on the API link.

MAVSDK (the native ``mavsdk`` 4.x binding) commands the flight (Action: arm, take-off, hold, land, kill;
Offboard: position set-points) and delivers the telemetry. Telemetry is read through MAVSDK's MavlinkDirect
plugin rather than its Telemetry plugin because the hover test needs the autopilot's own timestamps
(``time_boot_ms``) on every sample, and the raw fields that Telemetry does not expose (OPTICAL_FLOW_RAD
quality, DISTANCE_SENSOR, SERVO_OUTPUT_RAW, SYS_STATUS health bits).

MAVSDK calls back on its own thread; the callback only queues the message. :meth:`MavsdkSession.pump`
decodes the queued messages on the caller's thread, feeds them to the :class:`~.telemetry.TelemetryTracker`
and hands each :class:`~.telemetry.Update` on. A refused command raises :class:`CommandRefused` (MAVSDK's
own error types stay in this module).
"""
from __future__ import annotations

import contextlib
import json
import logging
import queue
import time
from typing import Any, Callable, Iterator

from tricopter_gcs.errors import InputError
from tricopter_gcs.flight.link_budget import QUIET_ON_SLOW_LINKS, STREAMS, stream_bytes_per_s, stream_rates
from tricopter_gcs.flight.telemetry import TELEMETRY_MESSAGES, TelemetryTracker, Update
from tricopter_gcs.px4.modes import MAV_AUTOPILOT_PX4, MAV_CMD_SET_MESSAGE_INTERVAL

__all__ = ["MavsdkSession", "CommandRefused"]

log = logging.getLogger(__name__)

#: wall seconds to wait, once connected, for a heartbeat and a timestamped message
FIRST_TELEMETRY_WALL_S = 10.0
#: the autopilot's component id (MAV_COMP_ID_AUTOPILOT1)
_AUTOPILOT_COMPONENT = 1


class CommandRefused(Exception):
    """MAVSDK refused an Action or Offboard command; the text is MAVSDK's (result, origin, parameters)."""


@contextlib.contextmanager
def _refusals() -> Iterator[None]:
    from mavsdk.plugins.action import ActionError
    from mavsdk.plugins.offboard import OffboardError

    try:
        yield
    except (ActionError, OffboardError) as exc:
        raise CommandRefused(str(exc)) from None


class MavsdkSession:
    """One MAVSDK connection. ``on_update`` gets every tracker update; ``event(kind, **data)`` records what
    the session itself did (the stream rates asked for, a command that could not be sent)."""

    def __init__(self, tel: TelemetryTracker, on_update: Callable[[Update], None],
                 event: Callable[..., None]) -> None:
        self.tel = tel
        self._on_update = on_update
        self._event = event
        #: (message name, fields as JSON) as MAVSDK delivered them, and command acknowledgements
        self.inbox: "queue.Queue[tuple[str, str]]" = queue.Queue()
        self.last_rx_wall = time.monotonic()
        self.sysid: int | None = None
        self._mav: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._direct: Any = None

    # ------------------------------------------------------------------ connect and close
    def connect(self, url: str, timeout_s: float, baud: int | None) -> str | None:
        """Connect, subscribe to the telemetry, wait for it and ask for the streams at the rates the link
        carries (``baud``: a serial link's rate, None on a network). None when connected, else why not."""
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.offboard import Offboard

        self._mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        res = self._mav.add_any_connection(url)
        if int(res) != 0:
            raise InputError(f"--mavsdk-url {url!r}: MAVSDK cannot open it ({res.name})")
        self._system = self._mav.first_autopilot(timeout_s)
        if self._system is None:
            return f"no autopilot on {url} within {timeout_s:g} s"
        self._action = Action(self._system)
        self._offboard = Offboard(self._system)
        self._direct = MavlinkDirect(self._system)
        for name in TELEMETRY_MESSAGES:
            self._direct.subscribe_message(name, self._on_message)
        if not self.wait(lambda: self.tel.heartbeat is not None and self.tel.clock_ms is not None,
                         FIRST_TELEMETRY_WALL_S):
            return f"{url}: the autopilot sends no heartbeat or timestamped telemetry"
        self._request_streams(baud)
        return None

    def _request_streams(self, baud: int | None) -> None:
        """Ask for the streams the test reads (PX4's onboard link does not send all of them by default);
        a vehicle that already streams them just acknowledges."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        # rates the link can carry (flight/link_budget.py): full rates on a network link
        hz_of = stream_rates(baud)
        self._event("stream_rates", baud=baud, bytes_per_s=round(stream_bytes_per_s(hz_of)),
                    rates_hz={k: round(v, 2) for k, v in hz_of.items()})
        asks = [(STREAMS[n][0], int(1e6 / hz)) for n, hz in hz_of.items()]
        if hz_of != stream_rates(None):   # a slow link: PX4's other streams off, so the ones asked for fit
            asks += [(mid, -1) for mid in QUIET_ON_SLOW_LINKS]
        for mid, interval_us in asks:
            sysid = self.sysid or 1
            body = {"target_system": sysid, "target_component": _AUTOPILOT_COMPONENT,
                    "command": MAV_CMD_SET_MESSAGE_INTERVAL, "confirmation": 0,
                    "param1": float(mid), "param2": float(interval_us), "param3": 0.0, "param4": 0.0,
                    "param5": 0.0, "param6": 0.0, "param7": 0.0}
            try:
                self._direct.send_message(MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                                                         target_system_id=sysid,
                                                         target_component_id=_AUTOPILOT_COMPONENT,
                                                         fields_json=json.dumps(body)))
            except Exception as exc:  # best effort: the defaults may do
                log.info("SET_MESSAGE_INTERVAL %d: %s", mid, exc)

    def close(self) -> None:
        if self._mav is not None:
            try:
                self._mav.destroy()
            except Exception:  # pragma: no cover - teardown
                log.exception("MAVSDK teardown")
            self._mav = None

    # ------------------------------------------------------------------ telemetry
    def _on_message(self, msg: Any, _ud: Any) -> None:  # MAVSDK's thread: only queue it
        if (msg.message_name == "HEARTBEAT" and self.sysid is None
                and f'"autopilot":{MAV_AUTOPILOT_PX4}' in msg.fields_json.replace(" ", "")):
            self.sysid = int(msg.system_id)  # PX4 SITL instance N is system N+1
        self.inbox.put((msg.message_name, msg.fields_json))
        self.last_rx_wall = time.monotonic()  # here, not in pump: a blocking MAVSDK call is not a silent link

    def silent_s(self) -> float:
        """Wall seconds since the last message."""
        return time.monotonic() - self.last_rx_wall

    def pump(self, timeout_s: float) -> int:
        """Handle every queued message (waiting up to ``timeout_s`` wall for the first); returns the count."""
        n = 0
        try:
            item = self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            return 0
        while True:
            self._handle(*item)
            n += 1
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                break
        return n

    def _handle(self, name: str, fields_json: str) -> None:
        try:
            fields = json.loads(fields_json)
        except ValueError:
            return
        self._on_update(self.tel.update(name, fields))

    def wait(self, until: Callable[[], bool], wall_timeout_s: float, sim_timeout_s: float | None = None,
             check: Callable[[], None] | None = None) -> bool:
        """Pump messages until ``until()`` (calling ``check`` after each pump); False on a wall or
        autopilot-time timeout."""
        wall_end = time.monotonic() + wall_timeout_s
        t0 = self.tel.now
        while not until():
            if time.monotonic() > wall_end:
                return False
            self.pump(0.05)
            if check is not None:
                check()
            now = self.tel.now
            if sim_timeout_s is not None and t0 is not None and now is not None and now - t0 > sim_timeout_s:
                return False
        return True

    # ------------------------------------------------------------------ commands
    def arm(self) -> None:
        with _refusals():
            self._action.arm()

    def takeoff(self) -> None:
        with _refusals():
            self._action.takeoff()

    def hold(self) -> None:
        with _refusals():
            self._action.hold()

    def takeoff_altitude(self) -> float:
        with _refusals():
            return float(self._action.get_takeoff_altitude())

    def set_takeoff_altitude(self, height_m: float) -> None:
        with _refusals():
            self._action.set_takeoff_altitude(height_m)

    def start_offboard(self) -> None:
        with _refusals():
            self._offboard.start()

    def set_position_ned(self, n: float, e: float, d: float, yaw_deg: float) -> None:
        """An offboard position set-point (NED, m; yaw in degrees, NaN: no yaw set-point)."""
        from mavsdk.plugins.offboard import PositionNedYaw

        self._offboard.set_position_ned(PositionNedYaw(n, e, d, yaw_deg))

    def fire(self, command: str) -> None:
        """Send an Action command (``land``, ``disarm``, ``kill``) without blocking the telemetry loop (the
        link may be gone); its result arrives in the inbox."""
        def done(result: Any, _ud: Any) -> None:
            self.inbox.put(("__ack__", json.dumps({"command": command, "result": str(result)})))
        try:
            getattr(self._action, f"{command}_async")(done)
        except Exception as exc:
            self._event("command_error", command=command, detail=str(exc))
