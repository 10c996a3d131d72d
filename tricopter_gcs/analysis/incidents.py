"""Crash and failsafe verdicts: did the flight end on its feet, touch down softly, stay inside PX4's
attitude-failure limits, and run without a PX4 failsafe? Each is a check with the time it happened. Pure.

- **Ends upright**: the tilt (angle between the body z axis and the vertical, from ``vehicle_attitude``)
  over the last 0.5 s of the log, against ``[crash] end_tilt_deg``; above 120 deg the vehicle is inverted,
  above the limit tipped over.
- **Touchdown speed**: the largest estimated downward speed (``vehicle_local_position.vz``, only where
  ``v_z_valid``) in the second before each ground contact, against ``[crash] touchdown_speed_m_s``.
  Contacts: the land detector's onsets of ``ground_contact``/``maybe_landed``/``landed`` after it had
  cleared them, and the final touchdown by height (the first time after the last climb above the height
  the log ends at, plus 0.3 m, that the vehicle is within 0.1 m of it).
- **Attitude failure**: PX4's failure detector (v1.16 ``FailureDetector::updateAttitudeStatus``) flags
  roll when ``|roll| > FD_FAIL_R`` (deg; Euler roll of the attitude quaternion) for ``FD_FAIL_R_TTRI`` s,
  and the same for pitch with ``FD_FAIL_P``/``FD_FAIL_P_TTRI``; 0 disables it. The values come from the
  log's parameters in effect at each sample (PX4 defaults 60 deg and 0.3 s when the log has none); the
  check looks at armed samples, where PX4's attitude control runs.
- **PX4 failsafe**: onsets of ``vehicle_status.failsafe``, of the failure detector's flags
  (``failure_detector_status``, or the older ``vehicle_status.failure_detector_status`` bits), of
  ``nav_state`` TERMINATION, of a battery warning CRITICAL or worse, and PX4's "Failsafe activated" /
  "Failsafe enabled" messages, while armed (``vehicle_status.arming_state``).
- **Battery measured**: a ``battery_status`` that reads no battery (``connected`` false and under 1 V) for
  every armed sample means PX4's battery failsafes could not act.
"""
from __future__ import annotations

import math
import re
from typing import Any, Mapping

import numpy as np

from tricopter_gcs.analysis.base import armed_at, euler_from_q, has, param_at, quat_array, section, table
from tricopter_gcs.analysis.ulog_loader import ULogData

__all__ = ["incidents", "DEFAULT_LIMITS", "tilt_deg"]

#: PX4 v1.16 defaults (failure_detector_params.c) and the report's own crash limits
DEFAULT_LIMITS = {"end_tilt_deg": 60.0, "touchdown_speed_m_s": 1.5}
PX4_FD_DEFAULTS = {"FD_FAIL_R": 60.0, "FD_FAIL_P": 60.0, "FD_FAIL_R_TTRI": 0.3, "FD_FAIL_P_TTRI": 0.3}
#: failure_detector_status flags (PX4 >= v1.13) and the older vehicle_status.failure_detector_status bits
FD_FLAGS = {"fd_roll": "roll", "fd_pitch": "pitch", "fd_alt": "altitude loss", "fd_ext": "external trigger",
            "fd_arm_escs": "ESCs not armed", "fd_battery": "battery", "fd_imbalanced_prop": "imbalanced propeller",
            "fd_motor": "motor failure"}
FD_BITS = {0: "roll", 1: "pitch", 2: "altitude loss", 3: "external trigger", 4: "ESCs not armed", 5: "battery",
           6: "imbalanced propeller", 7: "motor failure"}
NAV_TERMINATION = 13
_FAILSAFE_TEXT = re.compile(r"failsafe (activated|enabled)", re.IGNORECASE)
END_WINDOW_S = 0.5
CONTACT_WINDOW_S = 1.0


def tilt_deg(q: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and the vertical (deg) of (n, 4) scalar-first quaternions."""
    q = np.asarray(q, dtype=float)
    n2 = np.sum(q * q, axis=1)
    c33 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / np.where(n2 > 0, n2, np.nan)
    return np.degrees(np.arccos(np.clip(c33, -1.0, 1.0)))


def _onsets(t: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """Times where ``flag`` becomes true (the first sample counts when it is already true)."""
    f = np.asarray(flag).astype(bool)
    if not len(f):
        return np.array([])
    idx = np.flatnonzero(f & ~np.concatenate([[False], f[:-1]]))
    return np.asarray(t)[idx]


def _check(name: str, value: float | None, limit: float, passed: bool, what: str, t_s: float | None,
           incident: str, unit: str) -> dict:
    return {"name": name, "value": None if value is None or not math.isfinite(value) else float(value),
            "limit": float(limit), "passed": bool(passed), "what": unit, "t_s": t_s, "incident": incident,
            "detail": what}


def incidents(d: ULogData, limits: Mapping[str, float] | None = None) -> tuple[dict, list[dict]]:
    """(section, checks): the crash and failsafe checks of one log; times in the checks are from the log start."""
    lim = dict(DEFAULT_LIMITS)
    lim.update(limits or {})
    s = section("incidents", "Crash and failsafe")
    checks: list[dict] = []
    events: list[list[Any]] = []
    n = s["numbers"]
    t0 = d.start_s

    # ---- attitude: final tilt and PX4's attitude-failure detector
    if has(d, "vehicle_attitude", "q[0]"):
        va = d.topics["vehicle_attitude"]
        ta = np.asarray(va["t_s"], dtype=float)
        q = quat_array(d, "vehicle_attitude")
        tilt = tilt_deg(q)
        armed = armed_at(d, ta)
        n["max_tilt_deg"] = _f(np.nanmax(np.where(armed, tilt, np.nan))) if armed.any() else None
        end = ta >= ta[-1] - END_WINDOW_S
        end_tilt = float(np.nanmedian(tilt[end]))
        n["end_tilt_deg"] = _f(end_tilt)
        limit = float(lim["end_tilt_deg"])
        # a log that never armed is a bench session: a vehicle held on its side there did not tip over
        upset = end_tilt > limit and bool(armed.any())
        t_upset = None
        if upset:
            below = np.flatnonzero(~(tilt > limit))
            i0 = below[-1] + 1 if len(below) else 0
            t_upset = float(ta[min(i0, len(ta) - 1)] - t0)
            kind = "inverted" if end_tilt > 120.0 else "tipped over"
            events.append([t_upset, "crash", f"{kind}: tilt {end_tilt:.0f} deg from here to the end of the log"])
        else:
            kind = ""
        checks.append(_check("ends upright", end_tilt, limit, not upset,
                             f"ends {kind} (tilt {end_tilt:.0f} deg)" if upset else f"ends with tilt {end_tilt:.0f} deg",
                             t_upset, f"ends {kind}" if upset else "", "deg tilt over the last 0.5 s"))
        e = euler_from_q(q)
        for axis, i, pname in (("roll", 0, "FD_FAIL_R"), ("pitch", 1, "FD_FAIL_P")):
            ang = np.degrees(np.abs(e[:, i]))
            fail = param_at(d, pname, ta, PX4_FD_DEFAULTS[pname])
            ttri = param_at(d, pname + "_TTRI", ta, PX4_FD_DEFAULTS[pname + "_TTRI"])
            if not armed.any():
                continue
            n[f"max_{axis}_deg"] = _f(np.nanmax(np.where(armed, ang, np.nan)))
            if not np.any(fail > 0):
                s["notes"].append(f"{pname} = 0: PX4's {axis} failure check is off, and so is this one")
                continue
            over = armed & (fail > 0) & (ang > fail)
            trig, longest = _hysteresis(ta, over, ttri)
            lim_now = float(fail[-1])
            if trig is not None:
                k = int(np.searchsorted(ta, trig))
                events.append([trig - t0, "attitude failure",
                               f"|{axis}| {ang[min(k, len(ang) - 1)]:.0f} deg above {pname} {fail[min(k, len(fail) - 1)]:.0f} deg "
                               f"for {ttri[min(k, len(ttri) - 1)]:.2f} s ({pname}_TTRI)"])
            peak = float(np.nanmax(np.where(armed, ang, np.nan))) if armed.any() else math.nan
            checks.append(_check(f"{axis} within {pname} (PX4 attitude failure)", peak, lim_now, trig is None,
                                 (f"|{axis}| above {pname} for {longest:.2f} s" if longest > 0 else f"|{axis}| at most {peak:.0f} deg"),
                                 None if trig is None else trig - t0,
                                 f"attitude failure ({axis})" if trig is not None else "", "deg, armed"))
    else:
        s["notes"].append("no vehicle_attitude: the final attitude and PX4's attitude-failure limits are not checked")

    # ---- touchdown speed
    td = _touchdowns(d)
    if td is not None:
        contacts, speeds = td
        limit = float(lim["touchdown_speed_m_s"])
        if contacts:
            k = int(np.argmax(speeds))
            v, tc = speeds[k], contacts[k]
            n["touchdown_speed_m_s"] = _f(v)
            n["touchdowns"] = len(contacts)
            hard = v > limit
            if hard:
                events.append([tc - t0, "crash", f"hit the ground at {v:.1f} m/s (limit {limit:g} m/s)"])
            checks.append(_check("touchdown speed", v, limit, not hard, f"{v:.2f} m/s down at ground contact",
                                 tc - t0, f"hit the ground at {v:.1f} m/s" if hard else "", "m/s down"))
        else:
            s["notes"].append("no ground contact after a flight in the log: touchdown speed not checked")
    else:
        s["notes"].append("no vehicle_local_position with a valid vertical speed: touchdown speed not checked")

    # ---- PX4 failsafes
    fs = _failsafes(d)
    for tf, what in fs:
        events.append([tf - t0, "PX4 failsafe", what])
    if has(d, "vehicle_status"):
        first = min(fs)[0] - t0 if fs else None
        n["px4_failsafes"] = len(fs)
        checks.append(_check("no PX4 failsafe", float(len(fs)), 0.0, not fs,
                             "; ".join(f"{w} at {tf - t0:.2f} s" for tf, w in sorted(fs)[:5]) or "none",
                             first, "PX4 failsafe" if fs else "", "failsafe events"))
    # ---- battery monitor
    if has(d, "battery_status", "voltage_v"):
        b = d.topics["battery_status"]
        tb = np.asarray(b["t_s"], dtype=float)
        arm = armed_at(d, tb)
        if arm.any():
            volts = np.asarray(b["voltage_v"], dtype=float)[arm]
            conn = np.asarray(b["connected"]).astype(bool)[arm] if "connected" in b else np.ones(arm.sum(), dtype=bool)
            blind = bool(np.all(~conn & (np.nan_to_num(volts) < 1.0)))
            vmax = float(np.nanmax(volts)) if np.isfinite(volts).any() else math.nan
            n["battery_v_max_armed"] = _f(vmax)
            if blind:
                events.append([float(tb[arm][0] - t0), "battery",
                               f"battery monitor read no battery while armed (connected = false, at most {vmax:.2f} V)"])
            checks.append(_check("battery measured while armed", vmax, 1.0, not blind,
                                 "no battery measured: PX4's low-battery failsafes could not act" if blind else "measured",
                                 float(tb[arm][0] - t0) if blind else None,
                                 "battery not measured" if blind else "", "V (most while armed)"))
    events.sort(key=lambda r: r[0])
    s["tables"].append(table("Incidents (time from the log start)", ["t [s]", "kind", "what"], events))
    s["events"] = events
    return s, checks


def _f(x: float) -> float | None:
    x = float(x)
    return float(f"{x:.6g}") if math.isfinite(x) else None


def _hysteresis(t: np.ndarray, over: np.ndarray, ttri: np.ndarray) -> tuple[float | None, float]:
    """(time the condition had held for ``ttri`` (first such), longest run in s) of a sampled condition. A run
    lasts from its first sample to the first sample after it (or its last sample at the end of the log)."""
    o = np.asarray(over, dtype=bool)
    if not o.any():
        return None, 0.0
    edges = np.diff(np.concatenate([[0], o.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)  # index of the first sample after the run (len(t) at the end)
    t_end = np.where(ends < len(t), t[np.minimum(ends, len(t) - 1)], t[ends - 1])
    runs = t_end - t[starts]
    hit = np.flatnonzero(runs >= ttri[starts])
    trig = float(t[starts[hit[0]]] + ttri[starts[hit[0]]]) if len(hit) else None
    return trig, float(runs.max())


def _touchdowns(d: ULogData) -> tuple[list[float], list[float]] | None:
    """(contact times, largest downward speed in the second before each) or None without a usable estimate."""
    if not has(d, "vehicle_local_position", "z", "vz"):
        return None
    lp = d.topics["vehicle_local_position"]
    t = np.asarray(lp["t_s"], dtype=float)
    z = np.asarray(lp["z"], dtype=float)
    vz = np.asarray(lp["vz"], dtype=float)
    ok = np.isfinite(vz) & np.isfinite(z)
    if "v_z_valid" in lp:
        ok &= np.asarray(lp["v_z_valid"]).astype(bool)
    if "z_valid" in lp:
        ok &= np.asarray(lp["z_valid"]).astype(bool)
    if ok.sum() < 2:
        return None
    contacts: list[float] = []
    if has(d, "vehicle_land_detected", "landed"):
        ld = d.topics["vehicle_land_detected"]
        tl = np.asarray(ld["t_s"], dtype=float)
        g = np.asarray(ld["landed"]).astype(bool)
        for k in ("maybe_landed", "ground_contact"):
            if k in ld:
                g = g | np.asarray(ld[k]).astype(bool)
        was_air = np.concatenate([[False], np.cumsum(~g)[:-1] > 0])
        contacts += [float(x) for x in _onsets(tl, g & was_air) if x > tl[0]]
    tz, zz = t[ok], z[ok]
    z_end = float(np.median(zz[tz >= tz[-1] - END_WINDOW_S]))
    high = np.flatnonzero(zz < z_end - 0.3)
    if len(high):
        after = np.flatnonzero((np.arange(len(zz)) > high[-1]) & (zz > z_end - 0.1))
        if len(after):
            contacts.append(float(tz[after[0]]))
    contacts = sorted(set(contacts))
    speeds = []
    keep = []
    for tc in contacts:
        w = ok & (t >= tc - CONTACT_WINDOW_S) & (t <= tc)
        if w.any():
            keep.append(tc)
            speeds.append(float(np.max(vz[w])))
    return keep, speeds


def _failsafes(d: ULogData) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    if has(d, "vehicle_status"):
        vs = d.topics["vehicle_status"]
        tv = np.asarray(vs["t_s"], dtype=float)
        if "failsafe" in vs:
            out += [(float(x), "vehicle_status.failsafe set") for x in _onsets(tv, vs["failsafe"])]
        if "nav_state" in vs:
            out += [(float(x), "flight termination (nav_state TERMINATION)")
                    for x in _onsets(tv, np.asarray(vs["nav_state"]) == NAV_TERMINATION)]
        if "failure_detector_status" in vs and not has(d, "failure_detector_status"):
            bits = np.asarray(vs["failure_detector_status"]).astype(int)
            for b, what in FD_BITS.items():
                out += [(float(x), f"failure detector: {what}") for x in _onsets(tv, (bits >> b) & 1)]
    if has(d, "failure_detector_status"):
        fd = d.topics["failure_detector_status"]
        tf = np.asarray(fd["t_s"], dtype=float)
        for k, what in FD_FLAGS.items():
            if k in fd:
                out += [(float(x), f"failure detector: {what}") for x in _onsets(tf, fd[k])]
    if has(d, "battery_status", "warning"):
        b = d.topics["battery_status"]
        w = np.asarray(b["warning"]).astype(int)
        names = {2: "CRITICAL", 3: "EMERGENCY", 4: "FAILED"}
        out += [(float(x), f"battery warning {names.get(int(w[np.searchsorted(b['t_s'], x)]), '>= CRITICAL')}")
                for x in _onsets(np.asarray(b["t_s"], dtype=float), (w >= 2) & (w <= 4))]
    for m in d.messages:
        if m.level <= 4 and _FAILSAFE_TEXT.search(m.text):
            out.append((float(m.t_s), f"PX4 said {m.text.strip()!r}"))
    if not out:
        return out
    # while armed only: a warning on the bench before arming is a pre-flight check, not an in-flight failsafe
    armed = armed_at(d, np.array([t for t, _ in out]))
    return sorted(x for x, a in zip(out, armed) if a)
