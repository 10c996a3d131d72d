"""The indoor-sensing section of every PX4 multicopter log: optical flow, range finder, the estimator's test
ratios, drift in hold. Takes a :class:`ULogData` and returns a section dict (see ``base``). Vibration is in
``analysis.vibration``."""
from __future__ import annotations

import math

import numpy as np

from tricopter_gcs.analysis.base import armed_at, field, figure, finite, has, missing, mode_at, section, series, table
from tricopter_gcs.analysis.flight import intervals
from tricopter_gcs.analysis.ulog_loader import ULogData

__all__ = ["indoor"]


def indoor(d: ULogData) -> dict:
    s = section("indoor", "Indoor sensing: optical flow, range finder, estimator checks, drift in hold")
    panels = []
    flow = next((k for k in ("vehicle_optical_flow", "optical_flow", "sensor_optical_flow") if has(d, k)), None)
    if flow is not None:
        f = d.topics[flow]
        tf = f["t_s"] - d.start_s
        if "pixel_flow[0]" in f:
            dtint = np.asarray(f.get("integration_timespan_us", np.full(len(tf), 20000)), dtype=float) * 1e-6
            dtint[dtint <= 0] = np.nan
            fx, fy = field(d, flow, "pixel_flow[0]") / dtint, field(d, flow, "pixel_flow[1]") / dtint
        else:
            dtint = np.asarray(f.get("integration_timespan", np.full(len(tf), 20000)), dtype=float) * 1e-6
            dtint[dtint <= 0] = np.nan
            fx = np.asarray(f.get("pixel_flow_x_integral", np.zeros(len(tf))), dtype=float) / dtint
            fy = np.asarray(f.get("pixel_flow_y_integral", np.zeros(len(tf))), dtype=float) / dtint
        panels.append({"ylabel": "flow rate [rad/s]", "series": [series("x", tf, fx), series("y", tf, fy)]})
        if "quality" in f:
            q = np.asarray(f["quality"], dtype=float)
            panels.append({"ylabel": "flow quality [0-255]", "series": [series("quality", tf, q)]})
            s["numbers"]["flow_quality_mean"] = finite(float(np.mean(q)))
            s["numbers"]["flow_quality_low_fraction"] = finite(float(np.mean(q < 50)))
        s["numbers"]["flow_topic"] = flow
        s["numbers"]["flow_rate_hz"] = finite(len(tf) / max(tf[-1] - tf[0], 1e-9))
    else:
        s["notes"].append("no optical-flow topic (vehicle_optical_flow / optical_flow): no flow sensor or not logged")
    if has(d, "distance_sensor", "current_distance"):
        ds = d.topics["distance_sensor"]
        r = field(d, "distance_sensor", "current_distance")
        panels.append({"ylabel": "range [m]", "series": [series("distance_sensor", ds["t_s"] - d.start_s, r)]})
        s["numbers"]["range_min_m"] = finite(float(np.nanmin(r)))
        s["numbers"]["range_max_m"] = finite(float(np.nanmax(r)))
        if "signal_quality" in ds:
            s["numbers"]["range_quality_mean"] = finite(float(np.mean(np.asarray(ds["signal_quality"], dtype=float))))
    else:
        s["notes"].append("no distance_sensor: no range finder or not logged")
    # estimator checks
    ratios = []
    if has(d, "estimator_aid_src_optical_flow", "test_ratio[0]"):
        a = d.topics["estimator_aid_src_optical_flow"]
        for i in range(2):
            ratios.append(series(f"flow test ratio {'xy'[i]}", a["t_s"] - d.start_s, field(d, "estimator_aid_src_optical_flow", f"test_ratio[{i}]")))
    if has(d, "estimator_status", "hagl_test_ratio"):
        e = d.topics["estimator_status"]
        ratios.append(series("HAGL test ratio", e["t_s"] - d.start_s, field(d, "estimator_status", "hagl_test_ratio")))
        if "pos_test_ratio" in e:
            ratios.append(series("position test ratio", e["t_s"] - d.start_s, field(d, "estimator_status", "pos_test_ratio")))
    if ratios:
        panels.append({"ylabel": "test ratio (>1 rejected)", "series": ratios})
        for sr in ratios:
            y = np.array([v for v in sr["y"] if v is not None])
            if len(y):
                s["numbers"][sr["label"].replace(" ", "_") + "_max"] = finite(float(np.max(y)))
    else:
        s["notes"].append("no estimator test ratios (estimator_aid_src_optical_flow / estimator_status.hagl_test_ratio)")
    # drift in hold (AUTO_LOITER / POSCTL with no set-point change)
    if has(d, "vehicle_local_position", "x", "y") and has(d, "vehicle_status", "nav_state"):
        lp = d.topics["vehicle_local_position"]
        t = lp["t_s"]
        modes = mode_at(d, t)
        hold = np.isin(modes, ["AUTO_LOITER", "POSCTL"]) & armed_at(d, t)
        segs = intervals(t, hold, d.end_s)
        rows = []
        for a, b in segs:
            m = (t >= a) & (t <= b)
            if m.sum() < 10 or b - a < 2.0:
                continue
            x, y = np.asarray(lp["x"], dtype=float)[m], np.asarray(lp["y"], dtype=float)[m]
            drift = math.hypot(x[-1] - x[0], y[-1] - y[0])
            spread = float(np.max(np.hypot(x - x.mean(), y - y.mean())))
            rows.append([a - d.start_s, b - a, drift, drift / (b - a), spread])
        if rows:
            s["tables"].append(table("Position drift in hold (estimator's position; AUTO_LOITER/POSCTL)",
                                     ["from [s]", "duration [s]", "drift [m]", "drift rate [m/s]", "max spread [m]"], rows))
            s["numbers"]["hold_drift_rate_m_s_max"] = finite(max(r[3] for r in rows))
    if panels:
        s["figures"].append(figure("indoor", "Optical flow, range and estimator checks", "t [s]", panels))
    if flow is None and not has(d, "distance_sensor"):
        s["available"] = False
        s["reason"] = ("no optical-flow and no distance_sensor topic in the log; logged with an optical-flow sensor "
                       "(SENS_FLOW_*) and a range finder (downward distance sensor), default logger profile")
    return s
