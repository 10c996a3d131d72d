"""The reference vehicle's ground side: what arrives on its two UDP links goes where PX4 sends it.

- PARAM_* to the parameter server (:class:`~sitl_bridge.vehicle.param_server.PX4ParamServer`), whose
  replies and delayed echoes go out on both links;
- COMMAND_LONG / COMMAND_INT: the message-interval and message-request commands are answered here (from
  the link's streams and :mod:`sitl_bridge.vehicle.telemetry`), the others go to the commander; every
  command is acknowledged with COMMAND_ACK;
- SET_POSITION_TARGET_LOCAL_NED and SET_MODE to the commander; SET_GPS_GLOBAL_ORIGIN is answered with
  GPS_GLOBAL_ORIGIN;
- the log protocol to the :class:`~sitl_bridge.vehicle.log_server.LogServer` (LOG_ERASE refused while armed).

Messages not addressed to this vehicle (``target_system`` / ``target_component`` neither ours nor 0) are
dropped, as PX4 does.
"""
from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

from sitl_bridge.vehicle.commander import MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED
from sitl_bridge.vehicle.gcs import MSG_IDS, MSG_NAMES, GcsLink, send_statustext
from sitl_bridge.vehicle.log_server import LogServer
from sitl_bridge.vehicle.sim_link import CMD_SET_MESSAGE_INTERVAL
from sitl_bridge.vehicle.telemetry import build
from tricopter_gcs.link.param_wire import param_value_raw
from tricopter_gcs.px4.modes import decode_custom_mode

if TYPE_CHECKING:
    from sitl_bridge.vehicle.app import ReferenceVehicle

__all__ = ["GcsRouter"]

log = logging.getLogger(__name__)

# MAV_CMD answered by the router itself (the rest go to the commander)
CMD_GET_MESSAGE_INTERVAL = 510
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
_AUTOPILOT_VERSION = MSG_IDS["AUTOPILOT_VERSION"]
#: a request for HIGHRES_IMU is refused (DENIED); one for another message the vehicle does not build is UNSUPPORTED
_HIGHRES_IMU = 105
_LOG_MESSAGES = ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE")


class GcsRouter:
    """Routes the vehicle's ground-link traffic; :meth:`service` once per link poll."""

    def __init__(self, veh: ReferenceVehicle, logs: LogServer) -> None:
        self.veh = veh
        self.logs = logs
        #: the link that asked for logs last: LOG_DATA bursts go there
        self._log_link: GcsLink | None = None

    # ------------------------------------------------------------------ polling
    def service(self) -> None:
        """Handle everything the links have received, then send the parameter server's due messages."""
        veh = self.veh
        for link in veh.links:
            for m in link.recv_all():
                try:
                    self.handle(link, m)
                except Exception:  # a malformed request must never stop the vehicle
                    log.exception("error handling %s from the %s link", m.get_type(), link.name)
        for o in veh.param_server.poll(veh.t_us * 1e-6):
            self.param_out(o)

    def pump_logs(self) -> None:
        """The next burst of a log download in progress."""
        if self.logs.busy and self._log_link is not None:
            for name, f in self.logs.pump():
                self._log_link.send(name, **f)

    # ------------------------------------------------------------------ sending
    def param_out(self, o: Any) -> None:
        for link in self.veh.links:
            link.send(o.name, **dict(o.fields))

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on both links, also into the flight log."""
        veh = self.veh
        for link in veh.links:
            send_statustext(link, severity, text)
        if veh.recorder.flight is not None:
            veh.recorder.log_text(severity, veh.t_us, text)
        log.info("STATUSTEXT %d %s", severity, text)

    def _ack(self, link: GcsLink, m: Any, result: int) -> None:
        link.send("COMMAND_ACK", command=int(m.command), result=result, progress=0, result_param2=0,
                  target_system=m.get_srcSystem(), target_component=m.get_srcComponent())

    # ------------------------------------------------------------------ receiving
    def _for_us(self, m: Any) -> bool:
        cfg = self.veh.cfg
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, cfg.system_id) and tc in (0, cfg.component_id)

    def handle(self, link: GcsLink, m: Any) -> None:
        veh = self.veh
        t = m.get_type()
        if t in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            raw = param_value_raw(m) if t == "PARAM_SET" else None
            for o in veh.param_server.handle(m, veh.t_us * 1e-6, raw_value=raw):
                self.param_out(o)
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(m):
                return
            if t == "COMMAND_LONG":
                p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
            else:
                p = [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z]
            self._command(link, m, int(m.command), [float(v) for v in p])
            return
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(m):
                veh.commander.offboard_setpoint(int(m.type_mask), int(m.coordinate_frame), (m.x, m.y, m.z),
                                                (m.vx, m.vy, m.vz), float(m.yaw))
            return
        if t == "SET_GPS_GLOBAL_ORIGIN":
            # PX4's EKF2 takes the origin and answers with GPS_GLOBAL_ORIGIN; the stand-in has no global
            # position, so it only answers (the origin changes nothing it does: a pinned known difference)
            if int(m.target_system) == veh.cfg.system_id:
                veh.origin = (int(m.latitude), int(m.longitude), int(m.altitude))
                link.send("GPS_GLOBAL_ORIGIN", latitude=veh.origin[0], longitude=veh.origin[1],
                          altitude=veh.origin[2], time_usec=veh.t_us)
            return
        if t == "SET_MODE":
            if int(m.target_system) == veh.cfg.system_id:
                main, sub = decode_custom_mode(m.custom_mode)
                veh.commander.set_mode(main, sub)
            return
        if t in _LOG_MESSAGES:
            if not self._for_us(m):
                return
            if t == "LOG_ERASE" and veh.commander.armed:
                return
            self._log_link = link
            for name, f in self.logs.handle(m):
                link.send(name, **f)
            return

    def _command(self, link: GcsLink, m: Any, cmd: int, p: list[float]) -> None:
        veh = self.veh
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            ok = math.isfinite(p[0]) and math.isfinite(p[1]) and link.set_interval(int(p[0]), int(p[1]))
            self._ack(link, m, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED)
            return
        if cmd == CMD_GET_MESSAGE_INTERVAL:
            self._ack(link, m, MAV_RESULT_ACCEPTED)
            mid = int(p[0]) if math.isfinite(p[0]) else 0
            link.send("MESSAGE_INTERVAL", message_id=mid, interval_us=link.interval_us(mid))
            return
        if cmd in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = _AUTOPILOT_VERSION if cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES else \
                (int(p[0]) if math.isfinite(p[0]) else -1)
            name = MSG_NAMES.get(msg_id)
            fields = build(veh, name, veh.estimate()) if name else None
            if fields is None:
                self._ack(link, m, MAV_RESULT_UNSUPPORTED if msg_id != _HIGHRES_IMU else MAV_RESULT_DENIED)
                return
            self._ack(link, m, MAV_RESULT_ACCEPTED)
            link.send(name, **fields)
            return
        result = veh.commander.command(cmd, p)
        # a log per arming, even when disarmed again before the next step (PX4 with SDLOG_MODE 0 does)
        veh.follow_arming()
        self._ack(link, m, result)
        for sev, text in veh.commander.pop_statustexts():
            self.statustext(sev, text)
