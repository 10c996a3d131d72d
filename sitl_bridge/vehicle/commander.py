"""Commander of the reference vehicle: arming, modes, take-off, landing, failsafes (pure: no I/O).

PX4 conventions (v1.16): custom modes, base_mode flags and landed states as :mod:`tricopter_gcs.px4.modes`
defines them; COMMAND_ACK results; STATUSTEXT texts in PX4's style. Where this
stand-in differs from PX4 it says so here:
- without GPS PX4 refuses AUTO_LOITER (Hold needs a global position); this vehicle holds its local
  (optical-flow) position in AUTO_LOITER, so a take-off can end in Hold as on a GPS vehicle;
- POSCTL without an RC holds position (no stick input exists);
- NAV_TAKEOFF param7 is read as an altitude above home (home is at 0 m AMSL); NaN means MIS_TAKEOFF_ALT.

Times are vehicle (simulation) seconds. The caller feeds :meth:`step` once per control period with the
current estimate and reads :class:`Setpoint`; commands return a MAV_RESULT; :meth:`pop_statustexts`
returns the (severity, text) messages to send.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sitl_bridge.vehicle.estimator import Estimate
from tricopter_gcs.px4.modes import (
    MAV_MODE_FLAG_AUTO_ENABLED, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, MAV_MODE_FLAG_STABILIZE_ENABLED, LandedState,
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, MainMode, SubMode,
)
from tricopter_gcs.px4.modes import encode_custom_mode as custom_mode_of

__all__ = [
    "MainMode", "SubMode", "Commander", "Setpoint", "custom_mode_of",
    "MAV_RESULT_ACCEPTED", "MAV_RESULT_TEMPORARILY_REJECTED", "MAV_RESULT_DENIED", "MAV_RESULT_UNSUPPORTED",
    "MAV_RESULT_FAILED", "LandedState", "FORCE_MAGIC",
]

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

#: COMPONENT_ARM_DISARM param2 / PREFLIGHT_REBOOT param6 value that forces the action
FORCE_MAGIC = 21196

SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 1, 2, 3, 4, 5, 6


def _i(v: float) -> int:
    """A command parameter as an integer (NaN, which MAVSDK sends for unused parameters, is 0)."""
    return int(round(v)) if math.isfinite(v) else 0


# commands (MAV_CMD)
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_PREFLIGHT_REBOOT_SHUTDOWN = MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
CMD_COMPONENT_ARM_DISARM = 400
CMD_INJECT_FAILURE = 420
FAILURE_UNIT_SENSOR_OPTICAL_FLOW = 5
FAILURE_UNIT_SENSOR_DISTANCE_SENSOR = 7
FAILURE_TYPE_OK = 0
FAILURE_TYPE_OFF = 1

#: heights (m above ground) of the land detector
IN_AIR_HEIGHT_M = 0.10
LANDED_HEIGHT_M = 0.06
LANDED_SPEED_M_S = 0.15
LANDED_TIME_S = 0.3
#: take-off set-point: slows down to TAKEOFF_APPROACH_PER_S x the remaining height near the target
TAKEOFF_APPROACH_PER_S = 2.0
TAKEOFF_MIN_SPEED_M_S = 0.1


@dataclass
class Setpoint:
    """What the flight controller should do this period."""

    run_controller: bool = False       # False: motors off (disarmed) or at idle (armed, on the ground)
    armed: bool = False
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    freeze_integrators: bool = True
    reset_controller: bool = False      # True on the first period of a flight


@dataclass
class _Offboard:
    t_s: float = -1e9
    pos_ned_m: np.ndarray | None = None
    vel_ned_m_s: np.ndarray | None = None
    yaw_rad: float | None = None


class Commander:
    """PX4-like commander state machine. ``param`` returns the current value of a parameter by name."""

    def __init__(self, param: Callable[[str], float]) -> None:
        self.param = param
        self.armed = False
        self.main_mode = MainMode.AUTO
        self.sub_mode = SubMode.LOITER
        self.landed_state = LandedState.ON_GROUND
        self.t_s = 0.0
        self.flight_number = 0
        self._texts: list[tuple[int, str]] = []
        self._t_armed = 0.0
        self._t_landed_candidate: float | None = None
        self._t_landed = 0.0
        self._taken_off = False
        self._hold_pos = np.zeros(3)
        self._hold_yaw = 0.0
        self._target_alt_m = 0.0
        self._sp_z = 0.0
        self._offboard = _Offboard()
        self._new_flight = False
        self.reboot_requested = False
        self.flow_failure_injected = False
        self.range_failure_injected = False
        self._est: Estimate | None = None
        self.failsafe_reason = ""
        #: landing without a horizontal position: PX4's Descend (nav_state DESCEND, heartbeat AUTO/LAND)
        self.descending = False

    # ------------------------------------------------------------------ read-outs
    @property
    def custom_mode(self) -> int:
        sub = self.sub_mode if self.main_mode == MainMode.AUTO else SubMode.NONE
        return custom_mode_of(self.main_mode, sub)

    @property
    def base_mode(self) -> int:
        b = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.main_mode in (MainMode.AUTO, MainMode.OFFBOARD):
            b |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        elif self.main_mode == MainMode.POSCTL:
            b |= MAV_MODE_FLAG_GUIDED_ENABLED | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            b |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            b |= MAV_MODE_FLAG_SAFETY_ARMED
        return b

    @property
    def mode_name(self) -> str:
        if self.main_mode == MainMode.AUTO:
            return f"AUTO_{self.sub_mode.name}"
        return self.main_mode.name

    def pop_statustexts(self) -> list[tuple[int, str]]:
        t, self._texts = self._texts, []
        return t

    def _say(self, severity: int, text: str) -> None:
        self._texts.append((severity, text))

    # ------------------------------------------------------------------ commands
    def command(self, cmd: int, p: list[float]) -> int:
        """Handle one COMMAND_LONG/COMMAND_INT (params p[0..6]); returns the MAV_RESULT."""
        if cmd == CMD_COMPONENT_ARM_DISARM:
            force = _i(p[1]) == FORCE_MAGIC
            return self.arm(force) if _i(p[0]) == 1 else self.disarm(force)
        if cmd == CMD_NAV_TAKEOFF:
            return self.takeoff(p[6])
        if cmd == CMD_NAV_LAND:
            return self.set_mode(MainMode.AUTO, SubMode.LAND)
        if cmd == CMD_DO_SET_MODE:
            if not (_i(p[0]) & 1):
                return MAV_RESULT_UNSUPPORTED
            return self.set_mode(_i(p[1]), _i(p[2]))
        if cmd == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if _i(p[0]) not in (1, 3):
                return MAV_RESULT_UNSUPPORTED
            if self.armed and _i(p[5]) != 20190226:
                self._say(SEV_CRITICAL, "Reboot denied: vehicle is armed")
                return MAV_RESULT_DENIED
            self.reboot_requested = True
            return MAV_RESULT_ACCEPTED
        if cmd == CMD_INJECT_FAILURE:
            if int(self.param("SYS_FAILURE_EN")) != 1:
                self._say(SEV_CRITICAL, "Failure injection disabled (SYS_FAILURE_EN)")
                return MAV_RESULT_DENIED
            unit, ftype = _i(p[0]), _i(p[1])
            if ftype not in (FAILURE_TYPE_OK, FAILURE_TYPE_OFF):
                return MAV_RESULT_UNSUPPORTED
            if unit == FAILURE_UNIT_SENSOR_OPTICAL_FLOW:
                self.flow_failure_injected = ftype == FAILURE_TYPE_OFF
            elif unit == FAILURE_UNIT_SENSOR_DISTANCE_SENSOR:
                self.range_failure_injected = ftype == FAILURE_TYPE_OFF
            else:
                return MAV_RESULT_UNSUPPORTED
            self._say(SEV_WARNING, f"Failure injected: unit {unit} type {ftype}")
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def preflight_failures(self) -> list[str]:
        e = self._est
        out = []
        if e is None or not e.attitude_valid:
            out.append("attitude estimate not valid")
            return out
        if not e.range_healthy:
            out.append("distance sensor not healthy")
        if not e.flow_healthy:
            out.append("optical flow not healthy")
        return out

    def arm(self, force: bool = False) -> int:
        """PX4 v1.16.0's answers, measured against the real SITL (tests/test_px4_differential.py): with no
        SYS_HAS_NUM_OF / SYS_HAS_NUM_DIST requirement it arms without optical flow or range finder; it refuses
        with TEMPORARILY_REJECTED and "Resolve system health failures first" when the current mode cannot run
        (POSCTL with no manual control, OFFBOARD with no set-points) or the attitude is not estimated."""
        if self.armed:
            return MAV_RESULT_ACCEPTED
        if not force:
            e = self._est
            fails = [] if e is not None and e.attitude_valid else ["attitude estimate not valid"]
            if self.main_mode == MainMode.POSCTL:
                fails.append("no manual control input (Position mode needs RC)")
            if self.main_mode == MainMode.OFFBOARD and not self._offboard_available():
                fails.append("no offboard signal")
            if fails:
                for f in fails:
                    self._say(SEV_CRITICAL, f"Preflight Fail: {f}")
                self._say(SEV_CRITICAL, "Arming denied: Resolve system health failures first")
                return MAV_RESULT_TEMPORARILY_REJECTED
            if self.main_mode == MainMode.AUTO and self.sub_mode == SubMode.LAND:
                self._say(SEV_CRITICAL, "Arming denied: not in a manual or autonomous mode that can arm")
                return MAV_RESULT_DENIED
        self.armed = True
        self._t_armed = self.t_s
        self._taken_off = False
        self.landed_state = LandedState.ON_GROUND
        self.flight_number += 1
        self._new_flight = True
        self._set_hold_here()
        self._say(SEV_INFO, "Armed by external command")
        return MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False, reason: str = "external command") -> int:
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not force and self.landed_state in (LandedState.IN_AIR, LandedState.LANDING, LandedState.TAKEOFF) \
                and self._taken_off:
            self._say(SEV_CRITICAL, "Disarming denied: not landed")
            return MAV_RESULT_DENIED
        self.armed = False
        self.landed_state = LandedState.ON_GROUND
        self.failsafe_reason = ""  # PX4 clears vehicle_status.failsafe with the flight (and on reboot)
        self.descending = False
        self._say(SEV_INFO, f"Disarmed by {reason}")
        if self.main_mode == MainMode.AUTO and self.sub_mode in (SubMode.LAND, SubMode.TAKEOFF):
            self.main_mode, self.sub_mode = MainMode.AUTO, SubMode.LOITER
        return MAV_RESULT_ACCEPTED

    def takeoff(self, alt_param: float) -> int:
        if not self.armed:
            self._say(SEV_CRITICAL, "Takeoff denied: disarmed")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if self.preflight_failures():
            self._say(SEV_CRITICAL, "Takeoff denied: no valid local position")
            return MAV_RESULT_DENIED
        alt = float(alt_param)
        if not math.isfinite(alt) or alt <= 0.0:
            alt = float(self.param("MIS_TAKEOFF_ALT"))
        self._target_alt_m = alt
        e = self._est
        self._hold_pos = e.pos_ned_m.copy() if e is not None else np.zeros(3)
        self._hold_yaw = e.euler_rad[2] if e is not None else 0.0
        self._sp_z = min(self._hold_pos[2], 0.0) if self.landed_state == LandedState.ON_GROUND else self._hold_pos[2]
        self.main_mode, self.sub_mode = MainMode.AUTO, SubMode.TAKEOFF
        self.descending = False
        if self.landed_state == LandedState.ON_GROUND:
            self.landed_state = LandedState.TAKEOFF
        self._say(SEV_INFO, f"Takeoff to {alt:.2f} m above home")
        return MAV_RESULT_ACCEPTED

    def set_mode(self, main: int, sub: int = 0) -> int:
        try:
            main_m = MainMode(main)
        except ValueError:
            return MAV_RESULT_UNSUPPORTED
        if main_m == MainMode.AUTO:
            try:
                sub_m = SubMode(sub)
            except ValueError:
                return MAV_RESULT_UNSUPPORTED
            if sub_m == SubMode.TAKEOFF:
                return self.takeoff(float("nan"))
            if sub_m not in (SubMode.LOITER, SubMode.LAND):
                self._say(SEV_CRITICAL, f"Mode AUTO_{sub_m.name} not available on this vehicle")
                return MAV_RESULT_UNSUPPORTED
        elif main_m in (MainMode.POSCTL, MainMode.OFFBOARD):
            sub_m = SubMode.NONE
        else:
            self._say(SEV_CRITICAL, f"Mode {main_m.name} not available (no RC input)")
            return MAV_RESULT_DENIED
        if main_m == MainMode.OFFBOARD and not self._offboard_available() and self.armed:
            # disarmed, PX4 v1.16.0 accepts Offboard without set-points (and then refuses to arm): measured
            self._say(SEV_CRITICAL, "Switching to Offboard is currently not possible")
            return MAV_RESULT_TEMPORARILY_REJECTED
        needs_pos = main_m in (MainMode.POSCTL, MainMode.OFFBOARD) or sub_m == SubMode.LOITER
        if needs_pos and self.armed and self._taken_off and self._est is not None and not self._est.xy_valid:
            self._say(SEV_CRITICAL, "Mode change denied: no local position estimate")
            return MAV_RESULT_DENIED
        prev = (self.main_mode, self.sub_mode)
        self.main_mode, self.sub_mode = main_m, sub_m
        self.descending = False
        if (main_m, sub_m) != prev:
            if main_m in (MainMode.POSCTL,) or (main_m == MainMode.AUTO and sub_m == SubMode.LOITER):
                self._set_hold_here()
            if main_m == MainMode.AUTO and sub_m == SubMode.LAND:
                self._set_hold_here()
                self._sp_z = self._hold_pos[2]
        return MAV_RESULT_ACCEPTED

    def offboard_setpoint(self, type_mask: int, frame: int, pos: tuple[float, float, float],
                          vel: tuple[float, float, float], yaw: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (frame 1 MAV_FRAME_LOCAL_NED only)."""
        if frame not in (1,):
            return
        o = self._offboard
        o.t_s = self.t_s
        pos_ignored = (type_mask & 0b111) == 0b111
        vel_ignored = (type_mask & 0b111000) == 0b111000
        o.pos_ned_m = None if pos_ignored else np.array(pos, float)
        o.vel_ned_m_s = None if vel_ignored else np.array(vel, float)
        o.yaw_rad = None if (type_mask & 1024) else float(yaw)

    def _offboard_available(self) -> bool:
        o = self._offboard
        return (o.pos_ned_m is not None or o.vel_ned_m_s is not None) and \
            (self.t_s - o.t_s) <= float(self.param("COM_OF_LOSS_T"))

    def _set_hold_here(self) -> None:
        e = self._est
        if e is not None:
            self._hold_pos = e.pos_ned_m.copy()
            self._hold_yaw = e.euler_rad[2]
            self._sp_z = self._hold_pos[2]

    # ------------------------------------------------------------------ periodic update
    def step(self, t_s: float, est: Estimate) -> Setpoint:
        dt = max(0.0, t_s - self.t_s)
        self.t_s = t_s
        self._est = est
        sp = Setpoint(armed=self.armed)
        if not self.armed:
            return sp
        h = -est.pos_ned_m[2]
        # ---- auto-disarm when armed and never taken off (COM_DISARM_PRFLT)
        if not self._taken_off and self.landed_state == LandedState.ON_GROUND:
            tmo = float(self.param("COM_DISARM_PRFLT"))
            if tmo > 0 and t_s - self._t_armed > tmo:
                self.disarm(force=True, reason="auto preflight disarming")
                return Setpoint()
        # ---- land detector
        self._land_detector(t_s, est, h)
        self.after_landing(t_s)
        if not self.armed:
            return Setpoint()
        # ---- failsafes
        if self._taken_off and self.landed_state == LandedState.IN_AIR:
            if not est.xy_valid and not (self.main_mode == MainMode.AUTO and self.sub_mode == SubMode.LAND):
                self.failsafe_reason = "no local position"
                self._say(SEV_CRITICAL, "Failsafe activated: optical flow lost, no local position: descending")
                self.set_mode(MainMode.AUTO, SubMode.LAND)
                # PX4's Land needs a local position: its failsafe falls back to Descend
                self.descending = True
            if self.main_mode == MainMode.OFFBOARD and not self._offboard_available():
                self._offboard_lost()
        # ---- set-point per mode
        pos = self._hold_pos.copy()
        yaw = self._hold_yaw
        if self.main_mode == MainMode.AUTO and self.sub_mode == SubMode.TAKEOFF:
            target = -self._target_alt_m
            # climb at MPC_TKO_SPEED, slowing down on the last part (PX4's take-off follows a smooth
            # trajectory rather than a ramp that stops dead at the target)
            remaining = self._sp_z - target
            v_up = min(float(self.param("MPC_TKO_SPEED")), max(TAKEOFF_MIN_SPEED_M_S, TAKEOFF_APPROACH_PER_S * remaining))
            self._sp_z = max(target, self._sp_z - v_up * dt)
            pos[2] = self._sp_z
            if abs(est.pos_ned_m[2] - target) < 0.05 and self._sp_z == target:
                self._say(SEV_INFO, "Takeoff detected" if not self._taken_off else "Takeoff complete")
                self.main_mode, self.sub_mode = MainMode.AUTO, SubMode.LOITER
                self._hold_pos[2] = target
        elif self.main_mode == MainMode.AUTO and self.sub_mode == SubMode.LAND:
            self._sp_z += float(self.param("MPC_LAND_SPEED")) * dt
            self._sp_z = min(self._sp_z, est.pos_ned_m[2] + 0.5)  # do not wind far below the ground
            if not est.xy_valid:
                self._hold_pos[0:2] = est.pos_ned_m[0:2]
            pos = self._hold_pos.copy()
            pos[2] = self._sp_z
            if self.landed_state == LandedState.IN_AIR:
                self.landed_state = LandedState.LANDING
        elif self.main_mode == MainMode.OFFBOARD:
            o = self._offboard
            if o.pos_ned_m is not None:
                pos = o.pos_ned_m.copy()
            elif o.vel_ned_m_s is not None:
                self._hold_pos = self._hold_pos + o.vel_ned_m_s * dt
                pos = self._hold_pos.copy()
            if o.yaw_rad is not None and math.isfinite(o.yaw_rad):
                yaw = o.yaw_rad
            self._hold_pos, self._hold_yaw = pos.copy(), yaw
        sp.pos_ned_m = pos
        sp.yaw_rad = yaw
        flying_mode = self.landed_state != LandedState.ON_GROUND or \
            (self.main_mode == MainMode.OFFBOARD and pos[2] < est.pos_ned_m[2] - 0.05)
        if self.main_mode == MainMode.OFFBOARD and self.landed_state == LandedState.ON_GROUND and flying_mode:
            self.landed_state = LandedState.TAKEOFF
        sp.run_controller = flying_mode
        # integrators frozen on the ground (PX4 does) and during the take-off climb: the position PID has no
        # velocity feed-forward, so the climb's tracking error would wind the z integrator into an overshoot
        sp.freeze_integrators = (self.landed_state in (LandedState.ON_GROUND, LandedState.TAKEOFF) and
                                 h < IN_AIR_HEIGHT_M) or (self.main_mode == MainMode.AUTO and
                                                          self.sub_mode == SubMode.TAKEOFF)
        sp.reset_controller = self._new_flight
        self._new_flight = False
        return sp

    def _offboard_lost(self) -> None:
        act = int(self.param("COM_OBL_RC_ACT"))
        self.failsafe_reason = "offboard connection lost"
        self._say(SEV_CRITICAL, "Failsafe activated: offboard connection lost")
        # 0 Position, 1 Altitude, 2 Manual, 3 RTL, 4 Land, 5 Hold, 6 Terminate, 7 Disarm
        if act in (0, 1, 2):
            self.set_mode(MainMode.POSCTL)
        elif act == 5:
            self.set_mode(MainMode.AUTO, SubMode.LOITER)
        elif act == 7 or act == 6:
            self.disarm(force=True, reason="offboard-loss failsafe")
        else:  # 3 RTL (no home return without global position) and 4 Land
            self.set_mode(MainMode.AUTO, SubMode.LAND)

    def _land_detector(self, t_s: float, est: Estimate, h: float) -> None:
        if self.landed_state in (LandedState.ON_GROUND, LandedState.TAKEOFF):
            if h > IN_AIR_HEIGHT_M and (self.landed_state == LandedState.TAKEOFF or self._controller_flying()):
                self.landed_state = LandedState.IN_AIR
                self._taken_off = True
            return
        # in air or landing
        descending_mode = self.main_mode == MainMode.AUTO and self.sub_mode == SubMode.LAND
        if h < LANDED_HEIGHT_M and abs(est.vel_ned_m_s[2]) < LANDED_SPEED_M_S and (
                descending_mode or self._hold_pos[2] > -LANDED_HEIGHT_M):
            if self._t_landed_candidate is None:
                self._t_landed_candidate = t_s
            elif t_s - self._t_landed_candidate > LANDED_TIME_S:
                self.landed_state = LandedState.ON_GROUND
                self._t_landed = t_s
                self._say(SEV_INFO, "Landing detected")
                self._t_landed_candidate = None
        else:
            self._t_landed_candidate = None
        if self.landed_state == LandedState.ON_GROUND and self._taken_off:
            pass

    def _controller_flying(self) -> bool:
        return self.main_mode == MainMode.OFFBOARD

    def after_landing(self, t_s: float) -> None:
        """Auto-disarm COM_DISARM_LAND seconds after a detected landing (called by the runtime)."""
        if self.armed and self._taken_off and self.landed_state == LandedState.ON_GROUND:
            tmo = float(self.param("COM_DISARM_LAND"))
            if tmo >= 0 and t_s - self._t_landed >= tmo:
                self.disarm(force=True, reason="auto disarm after landing")
