"""The flight of a hover test: arming, the plan's segments as offboard position set-points (or PX4's own
take-off and Hold), the in-flight check on every pass, and the abort and landing.

:class:`Flight` flies through a :class:`~.mavsdk_session.MavsdkSession` and reads the vehicle from its
tracker. Every time is autopilot time, except two limits that cannot be: the link's silence (no message, no
autopilot time) and the wait to confirm the landing after an abort; both are wall-clock limits of the ground
side (the plan's ``telemetry_timeout_s`` and ``confirm_timeout_s``).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.envelope import Breach
from tricopter_gcs.flight.gates import EXIT_ABORTED, EXIT_FAIL, EXIT_PASS, EXIT_UNCONFIRMED
from tricopter_gcs.flight.mavsdk_session import CommandRefused, MavsdkSession
from tricopter_gcs.flight.metrics import SegmentRecord
from tricopter_gcs.flight.plan import Plan, Segment
from tricopter_gcs.flight.run_types import RunResult
from tricopter_gcs.flight.telemetry import px4_says, takeoff_origin, wrap_angle
from tricopter_gcs.px4.modes import LandedState, MainMode, SubMode

__all__ = ["Flight", "Stop", "segment_target", "SETPOINT_TIMEOUT_S"]

SetPoint = tuple[float, float, float, float]   # x, y, height, yaw in the take-off frame

HOLD = (MainMode.AUTO, SubMode.LOITER)
LAND = (MainMode.AUTO, SubMode.LAND)
#: a take-off, step or goto that has not reached its set-point this long after its ramp: abort
SETPOINT_TIMEOUT_S = 15.0
#: the take-off is reached within this height
TAKEOFF_REACHED_M = 0.05
#: autopilot seconds of offboard set-points before asking for offboard
OFFBOARD_PRESTREAM_S = 0.3
#: wall seconds between two repeats of a command that has not taken effect
COMMAND_RETRY_WALL_S = 1.0
#: autopilot seconds on the ground, still armed, before the vehicle is disarmed (when COM_DISARM_LAND does not)
DISARM_ON_GROUND_S = 4.0
#: an abort quotes PX4's warnings of this many seconds before it (autopilot time), read for this long (wall)
PX4_WORDS_WINDOW_S = 3.0
PX4_WORDS_WAIT_S = 0.3
#: pump period of the flight loops, wall seconds
_PUMP_S = 0.05


class Stop(Exception):
    """Ends the flight: ``args[0]`` is the :class:`Breach`."""


def segment_target(seg: Segment, sp: SetPoint) -> SetPoint:
    """The set-point a segment flies to from the set-point ``sp``."""
    x, y, h, yaw = sp
    if seg.type == "takeoff":
        return x, y, float(seg.height_m), yaw
    if seg.type == "step":
        return x + seg.dx_m, y + seg.dy_m, h + seg.dz_m, yaw + math.radians(seg.dyaw_deg)
    if seg.type == "goto":
        return (seg.x_m if seg.x_m is not None else x, seg.y_m if seg.y_m is not None else y,
                seg.height_m if seg.height_m is not None else h,
                math.radians(seg.yaw_deg) if seg.yaw_deg is not None else yaw)
    return x, y, h, yaw


class Flight:
    """``fly()`` arms, flies the plan's segments and lands, or aborts and lands; the outcome goes into ``r``
    (exit code, status, message, segments, abort, set-points). ``stop_reason`` (set from any thread) aborts
    the flight like an envelope breach."""

    def __init__(self, plan: Plan, r: RunResult, session: MavsdkSession, event: Callable[..., None],
                 progress: Callable[[dict], None] | None = None) -> None:
        self.plan = plan
        self.r = r
        self.session = session
        self.tel = session.tel
        self._event = event
        self._progress_cb = progress
        self.stop_reason: str | None = None
        self.sp: SetPoint = (0.0, 0.0, 0.0, 0.0)
        self._t_last_sp: float | None = None
        # no yaw set-point during the take-off (NaN: the autopilot holds its heading, as PX4's own take-off
        # does); the heading at its end is the plan's yaw reference. PX4's MC-tilt allocation leaves rotor drag
        # out of yaw, so the vehicle turns at lift-off until the yaw-rate integrator finds the hover tilt:
        # holding the arming heading through that makes the yaw loop ring
        self._yaw_free = True
        self.segment_label = "gates"
        self.offboard_started = False
        self._takeoff_alt_before: float | None = None

    # ------------------------------------------------------------------ the loop's pieces
    def _progress(self, seg: str) -> None:
        if self._progress_cb is None:
            return
        s, sp = self.tel.s, self.sp
        self._progress_cb({"segment": seg, "t_s": self.tel.now, "x_m": s.x_m, "y_m": s.y_m, "height_m": s.height_m,
                           "err_h_m": math.hypot(s.x_m - sp[0], s.y_m - sp[1]), "err_z_m": s.height_m - sp[2]})

    def _send_setpoint(self, force: bool = False) -> None:
        """The set-point ``sp`` to the vehicle, at the plan's rate (``force``: now)."""
        now = self.tel.now or 0.0
        if not force and self._t_last_sp is not None and now - self._t_last_sp < 1.0 / self.plan.setpoint_rate_hz:
            return
        o = self.tel.origin
        x, y, h, yaw = self.sp
        # NaN: no yaw set-point, the autopilot holds its heading (PX4 and the reference vehicle)
        yaw_abs = math.nan if self._yaw_free else wrap_angle(o[3] + yaw)
        self.session.set_position_ned(o[0] + x, o[1] + y, o[2] - h, math.degrees(yaw_abs))
        self._t_last_sp = now
        self.r.setpoints.append((now, x, y, h, yaw))

    def check(self, phase: str) -> None:
        """The operator's stop, the link's silence, the envelope, the vehicle's failsafe, a disarm
        (:func:`.gates.in_flight_breach`); raises :class:`Stop` on the first."""
        b = G.in_flight_breach(phase, self.tel, self.plan.envelope, self.plan.setpoints, self.session.silent_s(),
                               self.offboard_started, self.r.t_armed_s, self.stop_reason)
        if b is not None:
            raise Stop(b)

    def _wait(self, until: Callable[[], bool], wall_timeout_s: float, sim_timeout_s: float | None = None,
              check: Callable[[], None] | None = None) -> bool:
        return self.session.wait(until, wall_timeout_s, sim_timeout_s, check)

    # ------------------------------------------------------------------ the flight
    def fly(self) -> None:
        r = self.r
        try:
            self._arm_and_start()
            for seg in self.plan.segments:
                self._run_segment(seg)
            r.exit_code, r.status = EXIT_PASS, "completed"
        except Stop as stop:
            b = stop.args[0]
            b = self._with_px4_words(b)
            r.abort = {"reason": b.reason, "text": b.text, "value": b.value, "limit": b.limit, "t_s": self.tel.now,
                       "segment": self.segment_label, "action": self.plan.envelope.abort_action}
            self._event("abort", **r.abort)
            if r.t_armed_s is None and not self.tel.armed:
                r.exit_code, r.status = EXIT_FAIL, "failed"
                r.message = b.text
                return
            self._abort(b)

    def _with_px4_words(self, b: Breach) -> Breach:
        """The breach with what PX4 said about it: its warnings of the last seconds (a refusal's STATUSTEXT
        arrives beside the command's ACK, so the queue is read for a moment first)."""
        self.session.pump(PX4_WORDS_WAIT_S)
        now = self.tel.now
        said = px4_says(self.r.events, (now if now is not None else 0.0) - PX4_WORDS_WINDOW_S) if now is not None else []
        if not said:
            return b
        return replace(b, text=b.text + "; PX4: " + "; ".join(f"'{t}'" for t in said))

    def _px4_takeoff_first(self) -> bool:
        first = self.plan.segments[0]
        return first.type == "takeoff" and first.method == "px4"

    def _arm_and_start(self) -> None:
        tel = self.tel
        # the take-off frame: where the vehicle stands when it arms
        n, e, d = takeoff_origin(self.r.telemetry)
        yaw = tel.yaw
        tel.set_origin(n, e, d, yaw)
        self.r.origin = {"n_m": n, "e_m": e, "d_m": d, "yaw_rad": yaw, "t_s": tel.now}
        self.segment_label = "arming"
        self.sp = (0.0, 0.0, 0.0, 0.0)
        self._send_setpoint(force=True)
        if self._px4_takeoff_first():
            # PX4's take-off climbs to MIS_TAKEOFF_ALT (MAVSDK writes it); the value found is put back after
            try:
                self._takeoff_alt_before = self.session.takeoff_altitude()
                self.session.set_takeoff_altitude(float(self.plan.segments[0].height_m))
            except CommandRefused as exc:
                raise Stop(Breach("takeoff_refused", 0.0, 0.0, f"cannot set MIS_TAKEOFF_ALT: {exc}")) from None
        self._event("arm_command")
        try:
            self.session.arm()
        except CommandRefused as exc:
            raise Stop(Breach("arm_refused", 0.0, 0.0, f"arming refused: {exc}")) from None
        if not self._wait(lambda: tel.armed, 5.0, check=lambda: self.check("arming")):
            raise Stop(Breach("arm_refused", 0.0, 0.0, "the vehicle did not report armed"))
        if self._px4_takeoff_first():
            return  # PX4 takes off by itself; offboard starts in Hold at the take-off height
        self._start_offboard()

    def _start_offboard(self) -> None:
        # a stream of set-points first (PX4 and the reference vehicle refuse offboard without one)
        t0 = self.tel.now or 0.0
        self._send_setpoint(force=True)
        self._wait(lambda: (self.tel.now or 0.0) - t0 >= OFFBOARD_PRESTREAM_S, 2.0, check=self._send_setpoint)
        try:
            self.session.start_offboard()
        except CommandRefused as exc:
            raise Stop(Breach("offboard_refused", 0.0, 0.0, f"offboard refused: {exc}")) from None
        # PX4 reports the mode change with its next heartbeat (1 Hz): wait for it before judging the mode
        if not self._wait(lambda: self.tel.mode[0] == MainMode.OFFBOARD, 5.0, sim_timeout_s=2.5,
                          check=self._send_setpoint):
            raise Stop(Breach("offboard_refused", 0.0, 0.0, "the vehicle did not switch to offboard"))
        self.offboard_started = True

    def _end_segment(self, rec: SegmentRecord, completed: bool = True) -> None:
        rec.t_end_s = self.tel.now
        rec.completed = completed
        self._event("segment_end", segment=rec.segment.label)

    def _run_segment(self, seg: Segment) -> None:
        r, tel = self.r, self.tel
        self.segment_label = seg.label
        rec = SegmentRecord(segment=seg, t_start_s=tel.now or 0.0, sp_start=self.sp)
        r.segments.append(rec)
        self._event("segment_start", segment=seg.label, type=seg.type)
        t0 = rec.t_start_s
        if seg.type != "takeoff" and self._yaw_free:
            self._capture_heading()
        if seg.type == "land":
            x, y, _, yaw = self.sp
            self._land_and_confirm(reason=None)
            rec.sp_end = (x, y, 0.0, yaw)
            self._end_segment(rec, bool(r.landed_confirmed))
            if not r.landed_confirmed:
                raise Stop(Breach("landing_unconfirmed", 0.0, 0.0, "landing and disarm could not be confirmed"))
            return
        target = segment_target(seg, self.sp)
        rec.sp_end = target
        if seg.type == "takeoff" and seg.method == "px4":
            self._px4_takeoff(seg, target)
            self._end_segment(rec)
            return
        use_hold = seg.type == "hold" and self.plan.setpoints == "hold"
        if use_hold:
            try:
                self.session.hold()
            except CommandRefused as exc:
                raise Stop(Breach("hold_refused", 0.0, 0.0, f"Hold mode refused: {exc}")) from None
            self._event("px4_hold")
            self._wait(lambda: tel.mode == HOLD, 5.0, sim_timeout_s=2.5)
        elif self.plan.setpoints == "hold" and tel.mode[0] != MainMode.OFFBOARD:
            self._send_setpoint(force=True)
            self.session.start_offboard()
            self._wait(lambda: tel.mode[0] == MainMode.OFFBOARD, 5.0, sim_timeout_s=2.5)
        ramp = seg.type in ("takeoff", "goto")
        ramp_s = math.dist(self.sp[:3], target[:3]) / seg.climb_m_s if ramp else 0.0
        start = self.sp
        if not ramp:
            self.sp = target
            if not use_hold:
                self._send_setpoint(force=True)
        while True:
            self.session.pump(_PUMP_S)
            el = (tel.now or t0) - t0
            if ramp:
                a = min(1.0, el / ramp_s) if ramp_s > 0 else 1.0
                self.sp = tuple(start[k] + a * (target[k] - start[k]) for k in range(4))  # type: ignore[assignment]
            if not use_hold:
                self._send_setpoint()
            self.check(seg.type)   # the phase: takeoff, hold, step or goto
            self._progress(seg.label)
            if seg.type == "takeoff":
                if el >= ramp_s and abs(tel.s.height_m - target[2]) < TAKEOFF_REACHED_M and el >= ramp_s + seg.duration_s:
                    break
                if el > ramp_s + SETPOINT_TIMEOUT_S:
                    raise Stop(Breach("setpoint_not_reached", tel.s.height_m, target[2],
                                      f"take-off height {target[2]:g} m not reached {SETPOINT_TIMEOUT_S:g} s after the climb"))
            elif el >= ramp_s + seg.duration_s:
                break
        self._end_segment(rec)

    def _capture_heading(self) -> None:
        """End of the take-off: the heading now is the plan's yaw reference (yaw offsets count from it)."""
        tel, o = self.tel, self.tel.origin
        self._yaw_free = False
        if o is not None:
            tel.origin = (o[0], o[1], o[2], tel.yaw)
            self.r.origin["yaw_rad"] = tel.yaw
            self._event("heading_captured", yaw_rad=round(tel.yaw, 4), turned_rad=round(wrap_angle(tel.yaw - o[3]), 4))

    def _px4_takeoff(self, seg: Segment, target: SetPoint) -> None:
        """PX4's own take-off (MAV_CMD_NAV_TAKEOFF through MAVSDK) to Hold at the height, then the plan's
        set-point mode: PX4 spools the motors up and handles its integrators on the ground itself."""
        tel = self.tel
        try:
            self.session.takeoff()
        except CommandRefused as exc:
            raise Stop(Breach("takeoff_refused", 0.0, 0.0, f"take-off refused: {exc}")) from None
        t0 = tel.now or 0.0
        t_reached: float | None = None
        while True:
            self.session.pump(_PUMP_S)
            self.check("takeoff")
            self._progress(seg.label)
            now = tel.now or t0
            # PX4 may hold a little off MIS_TAKEOFF_ALT (it can fall back to its default take-off altitude): its
            # Hold within 0.1 m of the height is the take-off reached; the next segment's set-point is the plan's
            at = abs(tel.s.height_m - target[2]) < 2 * TAKEOFF_REACHED_M and tel.mode == HOLD
            if at and t_reached is None:
                t_reached = now
            if t_reached is not None and now - t_reached >= seg.duration_s:
                break
            if now - t0 > target[2] / 0.1 + SETPOINT_TIMEOUT_S:
                raise Stop(Breach("setpoint_not_reached", tel.s.height_m, target[2],
                                  f"PX4's take-off did not reach {target[2]:g} m in Hold"))
        self.sp = target
        self._capture_heading()
        if self.plan.setpoints == "offboard" or self.plan.segments[1].type != "hold":
            self._start_offboard()

    # ------------------------------------------------------------------ abort and landing
    def _landed_and_disarmed(self) -> bool:
        return (not self.tel.armed and self.tel.landed_state in (LandedState.ON_GROUND, LandedState.UNDEFINED)
                and self.r.t_armed_s is not None)

    def _land_and_confirm(self, reason: str | None) -> None:
        """Command a landing (repeated until the vehicle is in Land or on the ground) and wait until it is
        landed and disarmed. Wall-clock bounded by envelope.confirm_timeout_s."""
        tel, env = self.tel, self.plan.envelope
        self.segment_label = "land" if reason is None else "abort"
        wall_end = time.monotonic() + env.confirm_timeout_s
        t_cmd = -1e9
        t_on_ground: float | None = None
        self._event("land_command")
        while not self._landed_and_disarmed():
            if time.monotonic() > wall_end:
                break
            if tel.mode != LAND and tel.armed and time.monotonic() - t_cmd > COMMAND_RETRY_WALL_S:
                self.session.fire("land")
                t_cmd = time.monotonic()
            self.session.pump(_PUMP_S)
            # a vehicle on the ground that does not disarm by itself (COM_DISARM_LAND) is disarmed
            if tel.armed and tel.landed_state == LandedState.ON_GROUND:
                now = tel.now or 0.0
                t_on_ground = now if t_on_ground is None else t_on_ground
                if now - t_on_ground > DISARM_ON_GROUND_S and time.monotonic() - t_cmd > COMMAND_RETRY_WALL_S:
                    self.session.fire("disarm")
                    t_cmd = time.monotonic()
            else:
                t_on_ground = None
            if self.stop_reason is not None and reason is None:
                reason = self.stop_reason  # Ctrl-C during the landing: keep landing
                self._event("operator_stop_during_land")
        ok = self._landed_and_disarmed() and self.session.silent_s() < env.telemetry_timeout_s
        self.r.landed_confirmed = ok
        if ok and self._takeoff_alt_before is not None:
            try:
                self.session.set_takeoff_altitude(self._takeoff_alt_before)
                self._event("takeoff_altitude_restored", value_m=self._takeoff_alt_before)
                self._takeoff_alt_before = None
            except Exception as exc:  # the flight is over; say so and go on
                self._event("command_error", command="set_takeoff_altitude", detail=str(exc))
        self._event("landed_and_disarmed" if ok else "landing_unconfirmed")

    def _abort(self, b: Breach) -> None:
        env, r, tel = self.plan.envelope, self.r, self.tel
        act = env.abort_action
        try:
            if act == "disarm" and tel.s.height_m < env.disarm_below_m:
                self._event("abort_action", action="kill", height_m=tel.s.height_m)
                self.session.fire("kill")
            elif act == "hold_then_land" and b.reason not in ("telemetry_lost",):
                self._event("abort_action", action="hold", hold_s=env.abort_hold_s)
                try:
                    self.session.hold()
                except CommandRefused as exc:
                    self._event("command_error", command="hold", detail=str(exc))
                t_h = tel.now or 0.0
                self._wait(lambda: (tel.now or 0.0) - t_h >= env.abort_hold_s, env.confirm_timeout_s)
            else:
                self._event("abort_action", action="land")
        finally:
            self._land_and_confirm(reason=b.reason)
        if r.landed_confirmed:
            r.exit_code, r.status = EXIT_ABORTED, "aborted"
            r.message = f"aborted: {b.text}; the vehicle is landed and disarmed"
        else:
            r.exit_code, r.status = EXIT_UNCONFIRMED, "unconfirmed"
            r.message = (f"aborted: {b.text}; THE VEHICLE'S STATE COULD NOT BE CONFIRMED (armed "
                         f"{tel.armed}, landed state {tel.landed_state}, last message "
                         f"{self.session.silent_s():.1f} s ago): check it before approaching")
