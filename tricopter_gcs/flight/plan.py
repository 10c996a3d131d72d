"""Hover-test plans: a TOML file, validated completely before anything is sent to a vehicle (pure: the
caller passes the text; :func:`load_plan` reads the file through :func:`tricopter_gcs.io.read_text`).

A plan has four tables and a list of segments::

    [plan]       name, description, params_file (the configuration the vehicle must carry), setpoints
                 ("offboard": every segment flies offboard position set-points; "hold": holds fly in PX4's
                 own Hold mode, steps and gotos offboard), setpoint_rate_hz (autopilot time)
    [envelope]   the abort limits and the abort action
    [gates]      what is checked before arming
    [criteria]   default pass thresholds of every segment (a segment may override any of them)
    [[segment]]  takeoff (height_m; method "px4": PX4's own take-off, or "offboard": a set-point ramp at climb_m_s), hold (duration_s), step (dx_m, dy_m, dz_m, dyaw_deg: relative
                 to the previous set-point), goto (x_m, y_m, height_m, yaw_deg: in the take-off frame), land

Positions are in the local frame of the take-off point: x north, y east (PX4's NED axes, origin where the
vehicle armed), height up from the take-off point, yaw from the take-off heading. Every duration is autopilot
time (the timestamps of its messages). Every error names the file, the key and the value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from tricopter_gcs.errors import InputError, cut
from tricopter_gcs.model.schema import parse_toml
from tricopter_gcs.px4.indoor import PX4_POS_FS_DELAY_S, PX4FLOW_MIN_DISTANCE_M

__all__ = ["Plan", "Segment", "Envelope", "Gates", "Criteria", "parse_plan", "load_plan", "builtin_plan",
           "BUILTIN_PLANS", "SEGMENT_TYPES", "ABORT_ACTIONS", "SETPOINT_MODES"]

SEGMENT_TYPES = ("takeoff", "hold", "step", "goto", "land")
ABORT_ACTIONS = ("land", "hold_then_land", "disarm")
SETPOINT_MODES = ("offboard", "hold")
TAKEOFF_METHODS = ("px4", "offboard")
BUILTIN_PLANS = ("paper", "acceptance", "identify")


@dataclass(frozen=True)
class Envelope:
    """Abort limits, watched continuously (autopilot time, except the link-silence limit, see below)."""

    box_half_m: float = 1.0             # horizontal box (half side) around the take-off point
    max_height_m: float = 1.5
    min_height_m: float = 0.15          # checked after the take-off segment, until the land segment
    max_tilt_deg: float = 35.0
    max_speed_m_s: float = 1.5          # horizontal
    max_yaw_rate_deg_s: float = 90.0
    min_flow_quality: int = 50          # 0..255, checked while airborne above flow_min_height_m
    flow_min_height_m: float = 0.2      # below this the flow sensor reports quality 0 by design
    sensor_timeout_s: float = 0.5       # flow / range messages absent this long (autopilot time): lost
    #: wall-clock seconds without any message: when the link is silent no autopilot time arrives to measure
    #: the silence with, so this one limit is in wall time
    telemetry_timeout_s: float = 3.0
    min_battery_pct: float = 20.0
    max_time_s: float = 180.0           # from arming, autopilot time
    abort_action: str = "land"
    abort_hold_s: float = 2.0           # hold_then_land: hold this long first
    disarm_below_m: float = 0.3         # disarm: only below this height, land otherwise
    #: after an abort, give up confirming "landed and disarmed" after this long (wall time, as above)
    confirm_timeout_s: float = 60.0


@dataclass(frozen=True)
class Gates:
    min_battery_pct: float = 50.0
    sensor_window_s: float = 1.0        # flow, range, position must all have arrived within this (autopilot time)
    allow_param_diff: bool = False


@dataclass(frozen=True)
class Criteria:
    settle_s: float = 3.0               # hold: statistics start this long after the segment starts
    hold_rms_m: float = 0.05
    hold_max_m: float = 0.10
    height_rms_m: float = 0.04
    height_max_m: float = 0.08
    yaw_drift_rad_s: float = 0.02
    rise_s: float = 3.0                 # step: 10-90 % of the step
    overshoot_pct: float = 25.0
    settling_s: float = 6.0             # into the band below and staying there
    settling_band: float = 0.1          # fraction of the step (at least 0.02 m / 0.02 rad)
    servo_trim_max: float = 0.6         # |mean tilt-servo output| (normalised -1..1)
    servo_spread_max: float = 0.2       # its standard deviation during the hold
    motor_headroom_min: float = 0.1     # 1 - the highest motor output (normalised 0..1)


@dataclass(frozen=True)
class Segment:
    index: int
    type: str
    duration_s: float = 0.0
    height_m: float | None = None       # takeoff / goto
    climb_m_s: float = 0.3              # takeoff (offboard) / goto: set-point ramp speed
    method: str = "offboard"            # takeoff: "offboard" (set-point ramp) or "px4" (PX4's own take-off, Hold)
    x_m: float | None = None            # goto
    y_m: float | None = None
    yaw_deg: float | None = None
    dx_m: float = 0.0                   # step
    dy_m: float = 0.0
    dz_m: float = 0.0
    dyaw_deg: float = 0.0
    criteria: Criteria = field(default_factory=Criteria)

    @property
    def label(self) -> str:
        return f"{self.index + 1}:{self.type}"


@dataclass(frozen=True)
class Plan:
    name: str
    description: str
    source: str                         # file the plan came from
    text: str                           # the plan as flown (its TOML text)
    segments: tuple[Segment, ...]
    envelope: Envelope
    gates: Gates
    criteria: Criteria
    params_file: str | None = None      # resolved path, or None (no parameter gate)
    setpoints: str = "offboard"
    setpoint_rate_hz: float = 10.0
    warnings: tuple[str, ...] = ()      # what the plan may trip (flow_blind_warnings), said before the flight

    def setpoint_track(self) -> list[tuple[float, float, float, float]]:
        """(x, y, height, yaw_rad) target at the end of each segment, in the take-off frame."""
        out = []
        x = y = h = yaw = 0.0
        for s in self.segments:
            if s.type == "takeoff":
                h = float(s.height_m)
            elif s.type == "step":
                x, y, h, yaw = x + s.dx_m, y + s.dy_m, h + s.dz_m, yaw + math.radians(s.dyaw_deg)
            elif s.type == "goto":
                x = s.x_m if s.x_m is not None else x
                y = s.y_m if s.y_m is not None else y
                h = s.height_m if s.height_m is not None else h
                yaw = math.radians(s.yaw_deg) if s.yaw_deg is not None else yaw
            elif s.type == "land":
                h = 0.0
            out.append((x, y, h, yaw))
        return out

    def nominal_duration_s(self) -> float:
        """Autopilot time the segments take when every set-point is reached on time (no landing wait)."""
        total = 0.0
        h = 0.0
        for s, (_, _, h_end, _) in zip(self.segments, self.setpoint_track()):
            if s.type == "takeoff":
                total += abs(h_end - h) / s.climb_m_s
            total += s.duration_s
            h = h_end
        return total


# ------------------------------------------------------------------------------------------ validation
class _V:
    def __init__(self, source: str) -> None:
        self.source = source

    def err(self, key: str, value: Any, why: str) -> InputError:
        return InputError(f"{self.source}: {key if len(key) <= 80 else cut(key)} = {cut(value)}: {why}")

    def number(self, key: str, v: Any, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
               integer: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, v, "expected a number")
        if integer and not isinstance(v, int):
            raise self.err(key, v, "expected an integer")
        try:
            f = float(v)
        except OverflowError:  # an integer beyond any float
            raise self.err(key, v, "expected a finite number") from None
        if not math.isfinite(f):
            raise self.err(key, v, "expected a finite number")
        if lo is not None and (f < lo or (lo_open and f == lo)):
            raise self.err(key, v, f"expected {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and f > hi:
            raise self.err(key, v, f"expected <= {hi:g}")
        return int(v) if integer else f

    def table(self, key: str, v: Any) -> Mapping[str, Any]:
        if not isinstance(v, dict):
            raise self.err(key, v, "expected a table")
        return v

    def known(self, where: str, t: Mapping[str, Any], allowed: set[str]) -> None:
        for k in t:
            if k not in allowed:
                hint = _unit_hint(k, allowed)
                raise self.err(f"{where}.{k}" if where else k, t[k],
                               f"unknown key{hint} (known: {', '.join(sorted(allowed))})")


def _unit_hint(key: str, allowed: set[str]) -> str:
    """'height_cm' -> ' (wrong unit? this key is height_m)': a known key that is the unknown one without its
    last part, or starts with it. The first in sorted order when several do (the same hint on every run)."""
    stem = key.rsplit("_", 1)[0]
    for a in sorted(allowed):
        if a == stem or a.startswith(stem + "_"):
            return f" (wrong unit? this key is {a})"
    return ""


_LIMITS_ENVELOPE: dict[str, tuple[float | None, float | None, bool]] = {
    # key: (lo, hi, integer)
    "box_half_m": (0.05, 50.0, False), "max_height_m": (0.1, 100.0, False), "min_height_m": (0.0, 10.0, False),
    "max_tilt_deg": (1.0, 90.0, False), "max_speed_m_s": (0.05, 20.0, False),
    "max_yaw_rate_deg_s": (1.0, 1000.0, False), "min_flow_quality": (0, 255, True),
    "flow_min_height_m": (0.0, 10.0, False), "sensor_timeout_s": (0.01, 10.0, False),
    "telemetry_timeout_s": (0.1, 60.0, False), "min_battery_pct": (0.0, 100.0, False),
    "max_time_s": (1.0, 3600.0, False), "abort_hold_s": (0.0, 60.0, False), "disarm_below_m": (0.0, 5.0, False),
    "confirm_timeout_s": (1.0, 600.0, False),
}
_LIMITS_GATES = {"min_battery_pct": (0.0, 100.0, False), "sensor_window_s": (0.05, 30.0, False)}
_LIMITS_CRITERIA = {
    "settle_s": (0.0, 600.0, False), "hold_rms_m": (0.0, 10.0, False), "hold_max_m": (0.0, 10.0, False),
    "height_rms_m": (0.0, 10.0, False), "height_max_m": (0.0, 10.0, False), "yaw_drift_rad_s": (0.0, 10.0, False),
    "rise_s": (0.0, 600.0, False), "overshoot_pct": (0.0, 1000.0, False), "settling_s": (0.0, 600.0, False),
    "settling_band": (0.001, 1.0, False), "servo_trim_max": (0.0, 1.0, False),
    "servo_spread_max": (0.0, 2.0, False), "motor_headroom_min": (0.0, 1.0, False),
}
_SEGMENT_KEYS = {
    "takeoff": {"height_m", "climb_m_s", "duration_s", "method"},
    "hold": {"duration_s"},
    "step": {"dx_m", "dy_m", "dz_m", "dyaw_deg", "duration_s", "climb_m_s"},
    "goto": {"x_m", "y_m", "height_m", "yaw_deg", "duration_s", "climb_m_s"},
    "land": {"duration_s"},
}


def _fill(v: _V, where: str, t: Mapping[str, Any], cls: type, limits: Mapping[str, tuple], base: Any = None,
          extra_bool: tuple[str, ...] = (), extra_str: Mapping[str, tuple[str, ...]] | None = None) -> Any:
    extra_str = extra_str or {}
    v.known(where, t, set(limits) | set(extra_bool) | set(extra_str))
    kw: dict[str, Any] = {}
    for k, val in t.items():
        if k in extra_bool:
            if not isinstance(val, bool):
                raise v.err(f"{where}.{k}", val, "expected true or false")
            kw[k] = val
        elif k in extra_str:
            if val not in extra_str[k]:
                raise v.err(f"{where}.{k}", val, f"expected one of {', '.join(extra_str[k])}")
            kw[k] = val
        else:
            lo, hi, integer = limits[k]
            kw[k] = v.number(f"{where}.{k}", val, lo, hi, integer=integer)
    return replace(base, **kw) if base is not None else cls(**kw)


def parse_plan(text: str, source: str = "<plan>", base_dir: str | Path | None = None) -> Plan:
    """Validate a plan's TOML text; InputError naming ``source``, the key and the value on the first problem."""
    v = _V(source)
    doc = parse_toml(text, source)
    v.known("", doc, {"plan", "envelope", "gates", "criteria", "segment"})
    head = v.table("plan", doc.get("plan", {}))
    v.known("plan", head, {"name", "description", "params_file", "setpoints", "setpoint_rate_hz"})
    name = head.get("name", Path(source).stem)
    if not isinstance(name, str) or not name.strip():
        raise v.err("plan.name", name, "expected a non-empty string")
    desc = head.get("description", "")
    if not isinstance(desc, str):
        raise v.err("plan.description", desc, "expected a string")
    setpoints = head.get("setpoints", "offboard")
    if setpoints not in SETPOINT_MODES:
        raise v.err("plan.setpoints", setpoints, f"expected one of {', '.join(SETPOINT_MODES)}")
    rate = v.number("plan.setpoint_rate_hz", head.get("setpoint_rate_hz", 10.0), 1.0, 100.0)
    params_file = head.get("params_file")
    if params_file is not None:
        if not isinstance(params_file, str) or not params_file:
            raise v.err("plan.params_file", params_file, "expected a file name")
        p = Path(params_file)
        if not p.is_absolute() and base_dir is not None and (Path(base_dir) / p).exists():
            p = Path(base_dir) / p
        params_file = str(p)
    env = _fill(v, "envelope", v.table("envelope", doc.get("envelope", {})), Envelope, _LIMITS_ENVELOPE,
                extra_str={"abort_action": ABORT_ACTIONS})
    gates = _fill(v, "gates", v.table("gates", doc.get("gates", {})), Gates, _LIMITS_GATES,
                  extra_bool=("allow_param_diff",))
    crit = _fill(v, "criteria", v.table("criteria", doc.get("criteria", {})), Criteria, _LIMITS_CRITERIA)
    if env.min_height_m >= env.max_height_m:
        raise v.err("envelope.min_height_m", env.min_height_m, f"must be below envelope.max_height_m ({env.max_height_m:g})")
    raw_segs = doc.get("segment")
    if not isinstance(raw_segs, list) or not raw_segs:
        raise v.err("segment", raw_segs, "expected at least one [[segment]]")
    segs: list[Segment] = []
    for i, s in enumerate(raw_segs):
        where = f"segment[{i + 1}]"
        s = v.table(where, s)
        typ = s.get("type")
        if typ not in SEGMENT_TYPES:
            raise v.err(f"{where}.type", typ, f"expected one of {', '.join(SEGMENT_TYPES)}")
        body = {k: val for k, val in s.items() if k not in ("type", "criteria")}
        v.known(where, body, _SEGMENT_KEYS[typ])
        kw: dict[str, Any] = {}
        for k, val in body.items():
            if k in ("dx_m", "dy_m", "dz_m", "x_m", "y_m"):
                kw[k] = v.number(f"{where}.{k}", val, -50.0, 50.0)
            elif k in ("dyaw_deg", "yaw_deg"):
                kw[k] = v.number(f"{where}.{k}", val, -180.0, 180.0)
            elif k == "height_m":
                kw[k] = v.number(f"{where}.{k}", val, 0.0, 100.0, lo_open=True)
            elif k == "climb_m_s":
                kw[k] = v.number(f"{where}.{k}", val, 0.05, 3.0)
            elif k == "duration_s":
                kw[k] = v.number(f"{where}.{k}", val, 0.0, 3600.0)
            elif k == "method":
                if val not in TAKEOFF_METHODS:
                    raise v.err(f"{where}.{k}", val, f"expected one of {', '.join(TAKEOFF_METHODS)}")
                kw[k] = val
        if typ == "takeoff" and "height_m" not in kw:
            raise v.err(f"{where}.height_m", None, "a takeoff needs height_m")
        if typ in ("hold", "step", "goto") and kw.get("duration_s", 0.0) <= 0.0:
            raise v.err(f"{where}.duration_s", kw.get("duration_s"), f"a {typ} needs a duration_s > 0")
        seg_crit = crit
        if "criteria" in s:
            seg_crit = _fill(v, f"{where}.criteria", v.table(f"{where}.criteria", s["criteria"]), Criteria,
                             _LIMITS_CRITERIA, base=crit)
        segs.append(Segment(index=i, type=typ, criteria=seg_crit, **kw))
    # order: one take-off first, one land last, nothing flown before the take-off
    if segs[0].type != "takeoff":
        raise v.err("segment[1].type", segs[0].type, "the first segment must be a takeoff")
    if segs[-1].type != "land":
        raise v.err(f"segment[{len(segs)}].type", segs[-1].type, "the last segment must be a land")
    for s in segs[1:-1]:
        if s.type in ("takeoff", "land"):
            raise v.err(f"segment[{s.index + 1}].type", s.type, "takeoff only first, land only last")
    plan = Plan(name=name.strip(), description=desc, source=source, text=text, segments=tuple(segs), envelope=env,
                gates=gates, criteria=crit, params_file=params_file, setpoints=setpoints, setpoint_rate_hz=rate)
    # every set-point inside the envelope (with a margin: the box must hold the error as well)
    for s, (x, y, h, _yaw) in zip(plan.segments, plan.setpoint_track()):
        where = f"segment[{s.index + 1}]"
        if max(abs(x), abs(y)) > env.box_half_m * 0.8:
            raise v.err(f"{where} set-point x_m, y_m", (round(x, 4), round(y, 4)),
                        f"outside 80 % of the envelope box (envelope.box_half_m = {env.box_half_m:g})")
        if h > env.max_height_m * 0.9:  # (a land's set-point is 0 m: never above it)
            raise v.err(f"{where} set-point height_m", round(h, 4),
                        f"above 90 % of envelope.max_height_m ({env.max_height_m:g})")
        if s.type not in ("land",) and h < env.min_height_m + 0.05:
            raise v.err(f"{where} set-point height_m", round(h, 4),
                        f"below envelope.min_height_m + 0.05 m ({env.min_height_m + 0.05:g})")
    if plan.nominal_duration_s() > env.max_time_s:
        raise v.err("envelope.max_time_s", env.max_time_s,
                    f"shorter than the plan's nominal duration ({plan.nominal_duration_s():.1f} s)")
    return replace(plan, warnings=flow_blind_warnings(plan))


#: a take-off may keep the flow sensor blind for at most this fraction of PX4's position-loss delay
FLOW_BLIND_FRACTION = 0.5


def flow_blind_warnings(plan: Plan) -> tuple[str, ...]:
    """Why an offboard take-off may trip PX4's estimator: climbing through the flow sensor's minimum distance
    (no flow fused) for longer than half PX4's position-loss delay, with the numbers; empty when it cannot."""
    first = plan.segments[0]
    if first.type != "takeoff" or first.method != "offboard":
        return ()
    blind_s = min(PX4FLOW_MIN_DISTANCE_M, float(first.height_m)) / first.climb_m_s
    limit_s = FLOW_BLIND_FRACTION * PX4_POS_FS_DELAY_S
    if blind_s < limit_s:
        return ()
    return (f"segment[1] takeoff: climb_m_s = {first.climb_m_s:g} keeps the flow sensor below its "
            f"{PX4FLOW_MIN_DISTANCE_M:g} m minimum distance for {blind_s:.2f} s, not under {limit_s:g} s (half PX4's "
            f"position-loss delay COM_POS_FS_DELAY, {PX4_POS_FS_DELAY_S:g} s by default): PX4 may call the position "
            f"lost and leave offboard; climb at more than {PX4FLOW_MIN_DISTANCE_M / limit_s:g} m/s (the built-in plans "
            "climb at 1.0)",)


def load_plan(spec: str | Path) -> Plan:
    """A plan file, or a built-in plan by name (``paper``, ``acceptance``, ``identify``)."""
    from tricopter_gcs.io import read_text

    p = Path(spec)
    if str(spec) in BUILTIN_PLANS and not p.exists():
        p = builtin_plan(str(spec))
    return parse_plan(read_text(p), source=str(p), base_dir=p.parent)


def builtin_plan(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("tricopter_gcs").joinpath("plans", f"{name}.toml")))


def criteria_fields() -> list[str]:
    return [f.name for f in fields(Criteria)]
