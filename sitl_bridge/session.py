"""One autopilot session of the bridge: the free-wheeling boot, lockstep, the actuator timeout, and HITL.

The protocol is described in :mod:`sitl_bridge.bridge`. Every simulation step, whichever phase it is in,
goes through :meth:`Session.step`: the bridge's per-step hooks and faults, one plant step, the sensors of
the new time to the autopilot, and one ground-truth row.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any

from sitl_bridge import hil_codec
from sitl_bridge.truth_log import GroundTruthLog, session_log_path
from tricopter_gcs.link.codec import MavCodec

if TYPE_CHECKING:
    from sitl_bridge.bridge import Bridge

__all__ = ["Session", "NO_ACTUATORS_HINT", "HITL_HINT"]

# the bridge's one logger: the CLI shows its INFO lines
log = logging.getLogger("sitl_bridge.bridge")

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_ID_HIL_STATE_QUATERNION = 115
#: the hint appended to the "no HIL_ACTUATOR_CONTROLS" warning
NO_ACTUATORS_HINT = "is PX4 running with PX4_SIMULATOR and this port?"
HITL_HINT = "is the Pixhawk running with SYS_HITL=1, and are its HIL_ACT_FUNCn outputs set?"
#: longest blocking wait, so that a stop request is seen within this time
POLL_S = 0.1
#: a paced loop that falls this far behind the wall clock (a busy machine) restarts its pace instead of bursting
MAX_LAG_S = 0.5


class Session:
    """The state of one connection: simulation time, the autopilot's last commands, the ground-truth
    interval and the session's CSV. ``bridge`` owns the plant, the sensors and the counters."""

    def __init__(self, bridge: "Bridge", tr: Any, number: int, bad_frames_before: int, hitl: bool) -> None:
        c = bridge.config
        self.bridge = bridge
        self.tr = tr
        self.number = number
        self.hitl = hitl
        self.codec = MavCodec(source_system=c.source_system, source_component=c.source_component)
        self.bad_frames_before = bad_frames_before  # the count covers every session, not only this one
        self.period_us = c.sensor_period_us
        self.dt_s = self.period_us * 1e-6
        self.t_us = self.period_us
        self.latest_sent = -1
        self.controls: tuple[float, ...] = (0.0,) * 16
        self.armed = False
        self.gt_interval_us = c.ground_truth_interval_us
        self.next_gt_us = 0
        self.next_hb_wall = 0.0
        self.utc0_us = int(time.time() * 1e6)
        self.last_act_wall = time.monotonic()
        self.warned = False  # the actuator timeout has been reported (until the autopilot answers again)
        self.freewheel = True
        self.motor_mask_checked = False
        self.gt_log = (GroundTruthLog(session_log_path(c.log_path, number), bridge.plant.n_feet)
                       if c.log_path else None)

    # ------------------------------------------------------------------ the loop
    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set; raises :class:`sitl_bridge.transport.Closed` when the autopilot goes away."""
        c = self.bridge.config
        st = self.bridge._stats
        fw_speed = c.freewheel_speed or c.speed or 1.0
        pace_speed = 1.0 if self.hitl else c.speed
        wall0 = time.monotonic()
        self.last_act_wall = wall0
        # first sensor message right away: PX4 blocks its boot until it gets one
        self.send_sensors()
        self.latest_sent = self.t_us
        next_wall = time.monotonic() + self.dt_s / (pace_speed if self.hitl else fw_speed)
        while not stop.is_set():
            now = time.monotonic()
            wait = max(0.0, min(next_wall - now, POLL_S)) if self.freewheel or self.hitl else POLL_S
            data = self.tr.recv(wait)
            t_rx = time.perf_counter()
            t_rx_cpu = time.thread_time()
            got_reply = self.receive(data) if data else False
            now = time.monotonic()
            if self.hitl:  # real time, no lockstep
                self._check_timeout(now)
                if now >= next_wall:
                    self.step()
                    st.steps += 1
                    next_wall = _next_wall(next_wall + self.dt_s, now)
                continue
            if got_reply:
                if st.lockstep_start_s < 0:
                    st.lockstep_start_s = self.t_us * 1e-6
                    log.info("session %d: first HIL_ACTUATOR_CONTROLS at t=%.3f s: lockstep", self.number,
                             self.t_us * 1e-6)
                self.freewheel = False
                if pace_speed:
                    # the sensors of time t_us + period go out at wall0 + t_us / speed
                    delay = wall0 + self.t_us * 1e-6 / pace_speed - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                self.step()
                st.steps += 1
                st.record_cost((time.perf_counter() - t_rx) * 1e6, (time.thread_time() - t_rx_cpu) * 1e6)
                continue
            if not self.freewheel and now - self.last_act_wall > c.actuator_timeout_s:
                self._report_timeout()
                self.freewheel = True
                next_wall = now
            if self.freewheel and now >= next_wall:
                self._check_timeout(now)
                self.step()
                st.freewheel_steps += 1
                next_wall = _next_wall(next_wall + self.dt_s / fw_speed, now)

    def step(self) -> None:
        """One simulation step: the bridge's hooks and faults, the plant, the sensors out, the CSV row."""
        self.bridge._before_step()
        self.bridge.plant.step(self.dt_s)
        self.t_us += self.period_us
        self.send_sensors()
        self.latest_sent = self.t_us
        if self.gt_log is not None:
            self._log_row()

    # ------------------------------------------------------------------ from the autopilot
    def receive(self, data: bytes) -> bool:
        """Handle the messages in ``data``; True when one is the reply to the newest sensor message."""
        b = self.bridge
        st = b._stats
        got_reply = False
        for msg in self.codec.parse(data):
            kind = msg.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                cmd = hil_codec.actuator_command(msg, hitl=self.hitl)
                if self.hitl and cmd.motor_mask and not self.motor_mask_checked:
                    self.motor_mask_checked = True
                    self._check_motor_mask(cmd)
                self.controls = cmd.controls
                self.armed = cmd.armed
                b.plant.set_controls(cmd.controls)
                st.actuator_messages += 1
                self.last_act_wall = time.monotonic()
                self.warned = False
                # the autopilot answers: stop free-wheeling (sending newer sensors than it has answered
                # would make it fly on a backlog of old sensors while the plant ran ahead on stale
                # commands); the step waits for the reply to the newest sensor
                self.freewheel = False
                if self.hitl:
                    continue  # PX4 stamps HITL replies with its own clock: none is stale
                if cmd.time_us == 0 or cmd.time_us >= self.latest_sent:
                    got_reply = True
                else:
                    st.stale_actuator_messages += 1
            elif kind == "HEARTBEAT":
                st.heartbeats_received += 1
            elif kind == "COMMAND_LONG":
                self._handle_command(msg)
            else:
                st.unknown_messages += 1
        st.bad_frames = self.bad_frames_before + self.codec.bad_frames
        return got_reply

    def _handle_command(self, msg: Any) -> None:
        if int(msg.command) == MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) == MSG_ID_HIL_STATE_QUATERNION:
            iv = float(msg.param2)
            if iv < 0:
                self.gt_interval_us = 0
            elif iv == 0:
                self.gt_interval_us = self.bridge.config.ground_truth_interval_us or 5000
            else:
                self.gt_interval_us = int(iv)
            log.info("HIL_STATE_QUATERNION interval set to %d us", self.gt_interval_us)
        else:
            self.bridge._stats.unknown_messages += 1

    def _check_motor_mask(self, cmd: hil_codec.ActuatorCommand) -> None:
        # HITL: flags = bitmask of the channels PX4 drives with a motor function (HIL_ACT_FUNCn)
        px4_motors = set(cmd.motor_channels())
        ours = set(self.bridge.plant.actuator_map.config.motor_channels)
        if px4_motors != ours:
            self.bridge._warn(f"PX4 reports motors on channels {sorted(px4_motors)} (HIL_ACTUATOR_CONTROLS.flags), "
                              f"but the bridge maps motors to channels {sorted(ours)}: check HIL_ACT_FUNCn or use "
                              "--px4-params")

    def _check_timeout(self, now: float) -> None:
        """Report the actuator timeout once while the autopilot stays silent."""
        if not self.warned and now - self.last_act_wall > self.bridge.config.actuator_timeout_s:
            self._report_timeout()

    def _report_timeout(self) -> None:
        b = self.bridge
        c = b.config
        b._stats.timeouts += 1
        where = f"on {self.tr.peer}" if c.serial_device else f"on tcp port {b.port}"
        hint = HITL_HINT if c.serial_device else NO_ACTUATORS_HINT
        b._warn(f"no HIL_ACTUATOR_CONTROLS for {c.actuator_timeout_s:g} s {where} (session {self.number}, "
                f"sim time {self.t_us * 1e-6:.3f} s): {hint}")
        self.warned = True

    # ------------------------------------------------------------------ to the autopilot, to the CSV
    def send_sensors(self) -> None:
        """The sensors of the current time (and, when due, ground truth and the HITL heartbeat)."""
        b = self.bridge
        plant = b.plant
        codec = self.codec
        t_us = self.t_us
        x = plant.x
        frame = b.sensors.sample(t_us, x, plant.rotation_frd_to_ned, plant.sf, plant.landed)
        out = [codec.encode("HIL_SENSOR", **hil_codec.hil_sensor_fields(frame))]
        if frame.flow is not None:
            out.append(codec.encode("HIL_OPTICAL_FLOW", **hil_codec.hil_optical_flow_fields(t_us, frame.flow)))
        if frame.range is not None:
            out.append(codec.encode("DISTANCE_SENSOR", **hil_codec.distance_sensor_fields(t_us, frame.range)))
        if frame.gps is not None:
            out.append(codec.encode("HIL_GPS", **hil_codec.hil_gps_fields(self.utc0_us + t_us, frame.gps)))
        if self.gt_interval_us > 0 and t_us >= self.next_gt_us:
            sc = b.config.sensors
            out.append(codec.encode("HIL_STATE_QUATERNION", **hil_codec.hil_state_quaternion_fields(
                t_us, x, plant.sf, (sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_msl_m), b.config.plant.wind_ned_m_s)))
            self.next_gt_us = max(self.next_gt_us + self.gt_interval_us, t_us - self.gt_interval_us // 2)
        if self.hitl:
            now = time.monotonic()
            if now >= self.next_hb_wall:
                out.append(codec.encode("HEARTBEAT", **hil_codec.heartbeat_fields()))
                self.next_hb_wall = now + 1.0
        self.tr.send(b"".join(out))
        st = b._stats
        st.sensor_messages += 1
        st.sim_time_s = t_us * 1e-6
        st.armed = self.armed
        b._store_truth()

    def _log_row(self) -> None:
        p = self.bridge.plant
        amap = p.actuator_map.config
        ctl = self.controls
        u = (ctl[amap.motor_channels[0]], ctl[amap.motor_channels[1]], ctl[amap.motor_channels[2]], ctl[amap.servo_channel])
        self.gt_log.row(p.t_s, p.x, p.act, u, self.armed, p.landed, p.foot_normal_forces_n, p.feet_in_contact)

    def close_log(self) -> str | None:
        """Rename the session's CSV into place; returns its path (None without a log)."""
        if self.gt_log is None:
            return None
        self.gt_log.close()
        return str(self.gt_log.path)


def _next_wall(next_wall: float, now: float) -> float:
    """The next paced step's wall time, restarted at ``now`` when the loop fell :data:`MAX_LAG_S` behind."""
    return now if next_wall < now - MAX_LAG_S else next_wall
