"""The results bundle of a hover test: one folder per run, every file written atomically.

``plan.toml`` (the plan as flown), ``params.params`` (pulled before the flight), ``telemetry.csv`` (every
message as it arrived, autopilot time), ``events.jsonl`` (gates, segments, aborts, STATUSTEXT),
``flight.ulg`` (downloaded by the runner), ``results.json``, ``summary.md`` and the plots
``position.png``, ``height.png``, ``yaw.png``, ``actuators.png`` against the set-points.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from tricopter_gcs.flight.run_types import RunResult
from tricopter_gcs.io import write_text_atomic

__all__ = ["results_dict", "write_results", "TELEMETRY_COLUMNS"]

TELEMETRY_COLUMNS = (
    "t_s", "message", "x_m", "y_m", "height_m", "yaw_rel_rad", "n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "vd_m_s",
    "roll_rad", "pitch_rad", "yaw_rad", "yaw_rate_rad_s", "flow_quality", "range_m", "range_valid", "battery_pct",
    "voltage_v", "health", "estimator_flags", "armed", "main_mode", "sub_mode", "landed_state", "servo", "motor_max",
    *(f"servo{k}_raw" for k in range(1, 17)),
)


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def results_dict(r: RunResult, out_dir: Path | None = None) -> dict[str, Any]:
    passed = [c for c in r.criteria if c.passed]
    return _clean({
        "plan": r.plan.name, "plan_file": r.plan.source, "status": r.status, "exit_code": r.exit_code,
        "message": r.message, "setpoint_mode": r.setpoint_mode,
        "setpoint_mode_text": ("offboard position set-points for every segment" if r.setpoint_mode == "offboard" else
                               "PX4 Hold mode for holds, offboard position set-points for steps"),
        "time_base": "autopilot time (time_boot_ms of its messages), seconds",
        "vehicle": r.vehicle, "gates": r.gates, "parameter_differences": r.param_diff,
        "origin": r.origin, "t_armed_s": r.t_armed_s, "t_disarmed_s": r.t_disarmed_s,
        "segments": [s.to_dict() for s in r.segments], "criteria": [c.to_dict() for c in r.criteria],
        "n_criteria": len(r.criteria), "n_passed": len(passed), "figures": r.figures, "abort": r.abort,
        "landed_and_disarmed": r.landed_confirmed, "log": r.log, "wall_s": r.wall_s,
        "out_dir": None if out_dir is None else str(out_dir),
    })


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(d: dict[str, Any]) -> str:
    lines = [f"# Hover test `{d['plan']}`: {d['status']} (exit {d['exit_code']})", "", d["message"] or "", "",
             f"Set-points: {d['setpoint_mode_text']}. Times: {d['time_base']}.", ""]
    if d.get("abort"):
        a = d["abort"]
        lines += [f"**Aborted** at t = {_fmt(a.get('t_s'))} s in segment {a.get('segment')}: {a['text']} "
                  f"(action: {a.get('action')}); landed and disarmed: {d['landed_and_disarmed']}", ""]
    lines += ["## Gates", "", "| gate | verdict | detail |", "|---|---|---|"]
    for g in d["gates"]:
        lines.append(f"| {g['gate']} | {'pass' if g['passed'] else 'FAIL'} | {g['detail']} |")
    if d["criteria"]:
        lines += ["", "## Criteria", "", "| segment | criterion | value | threshold | verdict |", "|---|---|---|---|---|"]
        for c in d["criteria"]:
            lines.append(f"| {c['segment']} | {c['name']} | {_fmt(c['value'])} {c['unit']} | {c['op']} "
                         f"{_fmt(c['threshold'])} | {c['verdict']} |")
    if d["segments"]:
        lines += ["", "## Segments", "", "| segment | start s | end s | completed |", "|---|---|---|---|"]
        for s in d["segments"]:
            lines.append(f"| {s['segment']} | {_fmt(s['t_start_s'])} | {_fmt(s['t_end_s'])} | {s['completed']} |")
    if d.get("log"):
        lg = d["log"]
        lines += ["", f"Flight log: {lg.get('path', '-')} ({_fmt(lg.get('size_bytes'))} bytes, size verified "
                      f"{lg.get('size_verified')})" if lg.get("ok") else f"Flight log: not downloaded ({lg.get('detail')})"]
    return "\n".join(lines) + "\n"


def _telemetry_csv(r: RunResult) -> str:
    out = [",".join(TELEMETRY_COLUMNS)]
    for row in r.telemetry:
        cells = []
        for k in TELEMETRY_COLUMNS:
            v = row.get(k)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                cells.append("")
            elif isinstance(v, float):
                cells.append(f"{v:.7g}")
            else:
                cells.append(str(v))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def _plots(r: RunResult, s: Any, out: Path) -> list[str]:
    from tricopter_gcs.plots import _plt, _save  # the project's one matplotlib entry (Agg)

    if len(s.t_s) == 0:
        return []
    plt = _plt()
    sp = np.array(r.setpoints, float) if r.setpoints else np.zeros((0, 5))
    files = []

    def marks(ax: Any) -> None:
        for rec in r.segments:
            ax.axvline(rec.t_start_s, color="0.6", lw=0.6, ls=":")
        if r.abort and r.abort.get("t_s") is not None:
            ax.axvline(r.abort["t_s"], color="r", lw=1.0)

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, k, col, lab in ((axes[0], 1, s.x_m, "x north [m]"), (axes[1], 2, s.y_m, "y east [m]")):
        ax.plot(s.t_s, col, lw=1.2, label="estimate")
        if len(sp):
            ax.step(sp[:, 0], sp[:, k], where="post", color="k", lw=0.8, label="set-point")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        marks(ax)
    axes[0].legend()
    axes[-1].set_xlabel("autopilot time [s]")
    axes[0].set_title(f"{r.plan.name}: position in the take-off frame")
    files.append(_save(fig, out / "position.png").name)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(s.t_s, s.height_m, lw=1.2, label="estimate")
    if len(sp):
        ax.step(sp[:, 0], sp[:, 3], where="post", color="k", lw=0.8, label="set-point")
    ax.set_ylabel("height [m]")
    ax.set_xlabel("autopilot time [s]")
    ax.grid(True, alpha=0.3)
    marks(ax)
    ax.legend()
    files.append(_save(fig, out / "height.png").name)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(s.t_s, np.degrees(s.yaw_rad), lw=1.2, label="estimate")
    if len(sp):
        ax.step(sp[:, 0], np.degrees(sp[:, 4]), where="post", color="k", lw=0.8, label="set-point")
    ax.set_ylabel("yaw from take-off heading [deg]")
    ax.set_xlabel("autopilot time [s]")
    ax.grid(True, alpha=0.3)
    marks(ax)
    ax.legend()
    files.append(_save(fig, out / "yaw.png").name)

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(s.t_s, s.motor_max, lw=1.0, label="highest motor output")
    axes[0].set_ylabel("motor [0..1]")
    axes[1].plot(s.t_s, s.servo, lw=1.0, color="C2", label="tilt servo")
    axes[1].set_ylabel("tilt servo [-1..1]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend()
        marks(ax)
    axes[-1].set_xlabel("autopilot time [s]")
    files.append(_save(fig, out / "actuators.png").name)
    return files


def write_results(r: RunResult, series: Any, out_dir: str | Path, plots: bool = True) -> dict[str, Any]:
    """Write the bundle into ``out_dir`` (created); returns the results object (also in results.json)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = ["plan.toml"]
    write_text_atomic(out / "plan.toml", r.plan.text)
    if r.params_text is not None:
        write_text_atomic(out / "params.params", r.params_text)
        files.append("params.params")
    write_text_atomic(out / "telemetry.csv", _telemetry_csv(r))
    write_text_atomic(out / "events.jsonl", "".join(json.dumps(_clean(e)) + "\n" for e in r.events))
    files += ["telemetry.csv", "events.jsonl"]
    if r.log and r.log.get("ok"):
        files.append("flight.ulg")
    if plots and r.t_armed_s is not None:
        files += _plots(r, series, out)
    d = results_dict(r, out)
    d["files"] = files + ["results.json", "summary.md"]
    write_text_atomic(out / "summary.md", summary_markdown(d))
    write_text_atomic(out / "results.json", json.dumps(d, indent=2) + "\n")
    return d
