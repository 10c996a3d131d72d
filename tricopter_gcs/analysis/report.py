"""The post-flight report as data: ``build_report(path, options)`` returns one JSON-able dict with every
section, number, table and figure (series); ``report_one`` is the picklable per-log unit of work (load,
analyse, write the HTML/Markdown/JSON files) and ``run_batch`` maps it over several logs through
``tricopter_gcs.parallel`` (a local process pool, or any mapper such as a Dask executor's).

Sections that do not apply say why (``available`` false and ``reason``); damage to the file is in
``sections.facts.damage``. Checks against the thresholds file give ``checks`` and ``failed``.
"""
from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from tricopter_gcs.analysis import flight, flight_data, identify, incidents, model_check, sensing, step_response, \
    vibration
from tricopter_gcs.analysis.ulog_loader import ULogData, load_ulog
from tricopter_gcs.errors import InputError, cut

__all__ = ["ReportOptions", "build_report", "analyse", "verdict", "report_one", "run_batch", "compare",
           "load_thresholds", "merged_frame", "fit_vehicle_toml", "ReportResult", "output_names"]


@dataclass(frozen=True)
class ReportOptions:
    vehicle: str | None = None  # vehicle TOML (None: the paper's)
    params: str | None = None  # the parameter file the user meant to fly
    thresholds: str | None = None
    mass_kg: float | None = None  # weighed mass, for kt from kt/m
    out: str | None = None  # folder for the files (None: no files)
    formats: tuple[str, ...] = ("html", "md", "json")
    csv: bool = False
    fit_vehicle: str | None = None
    #: the parser's time limit (s); -1: from the file size (ulog_loader.parse_time_limit_s); None: none
    parse_time_limit_s: float | None = -1.0


def load_thresholds(path: str | None = None) -> dict[str, dict[str, float]]:
    """The check limits: the built-in file, with a user's file laid over it. A user's file may set any of the
    built-in keys and nothing else (a misspelt key would otherwise be silently ignored); every value is a
    positive finite number."""
    import math

    from tricopter_gcs.model.schema import parse_toml

    text = resources.files("tricopter_gcs.analysis").joinpath("thresholds.toml").read_text("utf-8")
    doc = parse_toml(text, "built-in thresholds")
    if path is None:
        return doc
    from tricopter_gcs.io import read_text

    user = parse_toml(read_text(path), path)
    for sec, vals in user.items():
        if sec not in doc:
            raise InputError(f"{path}: unknown section [{cut(sec)[1:-1]}] (known: {', '.join(doc)})")
        if not isinstance(vals, dict):
            raise InputError(f"{path}: [{sec}] must be a table of numbers, got {cut(vals)}")
        for k, v in vals.items():
            if k not in doc[sec]:
                raise InputError(f"{path}: unknown key {cut(sec + '.' + k)} (known in [{sec}]: "
                                 f"{', '.join(doc[sec])})")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0 or not math.isfinite(v):
                raise InputError(f"{path}: {sec}.{k} = {cut(v)}: a positive number is needed")
            doc[sec][k] = float(v)
    return doc


def _meant_params(path: str) -> dict[str, float]:
    from tricopter_gcs.io import read_text
    from tricopter_gcs.px4.param_file import parse_param_text

    ps, _ = parse_param_text(read_text(path), source=path)
    return {k: p.value for k, p in ps.items()}


def analyse(d: ULogData, options: ReportOptions = ReportOptions()) -> dict:
    """All sections of one loaded log."""
    from tricopter_gcs.io import load_vehicle

    t0 = time.perf_counter()
    v = load_vehicle(options.vehicle)
    thr = load_thresholds(options.thresholds)
    meant = _meant_params(options.params) if options.params else None
    secs: dict[str, dict] = {}
    from tricopter_gcs.analysis.base import as_flown, parameter_changes

    d = as_flown(d)  # every section reads the parameters the vehicle flew with
    secs["facts"] = _guard("facts", flight.facts, d)
    try:
        secs["incidents"], incident_checks = incidents.incidents(d, thr.get("crash"))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - damaged data: say so, go on
        secs["incidents"], incident_checks = _failed("incidents", "Crash and failsafe", exc), []
    secs["params"] = _guard("params", flight.parameters, d, meant, options.params or "")
    for name, fn in (("tracking", flight.tracking), ("actuators", flight.actuators), ("indoor", sensing.indoor)):
        secs[name] = _guard(name, fn, d)
    secs["vibration"] = _guard("vibration", vibration.spectra, d, v, thr["vibration"])
    secs["vibration_metrics"], vibration_checks = _guard_checks("vibration_metrics", "PX4 vibration metrics",
                                                                vibration.metrics, d, thr["vibration"])
    secs["rate_response"] = _guard("rate_response", step_response.rate_response_section, d, v)
    ok, why = flight_data.tricopter_applies(d)
    model: dict[str, Any] = {"applies": ok, "reason": why, "vehicle": v.name, "vehicle_source": v.source}
    in_flight = [c for c in parameter_changes(d) if c["when"] == "in flight"]
    if in_flight:
        model["parameters_changed_in_flight"] = [f"{c['name']} {c['old']} -> {c['new']} at {c['t_s'] - d.start_s:.2f} s"
                                                 for c in in_flight]
    fitted: dict = {}
    identifiable: dict = {"written": [], "withheld": []}
    if ok:
        try:
            fd = flight_data.prepare(d, v)
            model["actuator_motors_meaning"] = ("ESC command (reference vehicle)" if fd.esc_commands
                                                else "allocator thrust set-point (PX4)")
            model["output_map"] = {"servo_channel": fd.omap.servo_channel, "motor_channels": fd.omap.motor_channels,
                                   "thr_mdl_fac": fd.omap.thr_mdl_fac, "tilt_min_deg": fd.omap.tilt_min_deg,
                                   "tilt_max_deg": fd.omap.tilt_max_deg, "tilt_direction_deg": fd.omap.tilt_direction_deg,
                                   "defaulted": list(fd.omap.defaulted)}
            secs["hover"] = model_check.hover_section(fd, d, v)
            secs["residuals"], _ = model_check.residual_section(fd, v)
            ident = model_check.identification(fd, v, options.mass_kg, thr.get("identifiability"))
            identifiable = {"written": [x.name for x in ident.verdicts if x.written], "withheld": [
                {"name": x.name, "reason": x.reason, "hint": x.hint} for x in ident.verdicts if not x.written]}
            secs["ident"] = ident.section
            fitted = ident.fitted
            secs["servo"] = model_check.servo_sanity(ident, secs["hover"], v, thr.get("hover", {}).get("tilt_error_rad", 0.05))
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged log must still give the rest of the report
            secs["hover"] = _failed("hover", "Against the model", exc)
        secs["steps"] = _guard("steps", model_check.steps_section, d, v)
    else:
        for sid, title in (("hover", "Hover trim"), ("residuals", "Residuals"), ("ident", "Identification"),
                           ("servo", "Tail-servo sanity")):
            secs[sid] = {"id": sid, "title": title, "available": False, "reason": why, "numbers": {}, "tables": [],
                         "figures": [], "notes": []}
        secs["steps"] = _guard("steps", model_check.steps_section, d, v)
    checks = incident_checks + _checks(secs, thr, v, fitted) + vibration_checks
    return {
        "log": str(d.path), "name": d.path.name, "model": model, "sections": secs, "checks": checks,
        "failed": [c["name"] for c in checks if not c["passed"]], "fitted": {k: list(x) for k, x in fitted.items()},
        "identifiable": identifiable,
        "verdict": verdict(checks), "analysis_s": time.perf_counter() - t0,
    }


def verdict(checks: list[dict]) -> str:
    """One line: the incidents first (crash, attitude failure, failsafe, each with its time), then the other
    failed checks, or that every check passed."""
    failed = [c for c in checks if not c["passed"]]
    if not checks:
        return "no checks applied"
    if not failed:
        warned = [c["name"] for c in checks if c.get("warning")]
        return f"ok: all {len(checks)} checks passed" + (f" (warning: {', '.join(warned)})" if warned else "")
    inc = sorted((c for c in failed if c.get("incident")), key=lambda c: (c.get("t_s") is None, c.get("t_s") or 0.0))
    parts = [c["incident"] + (f" at {c['t_s']:.2f} s" if c.get("t_s") is not None else "") for c in inc]
    vib = [c for c in failed if not c.get("incident") and c.get("kind") == "vibration"]
    parts += [f"high vibration: {c['name']} {c['value']:.3g} {c['what']} > {c['limit']:g}" for c in vib]
    rest = [c["name"] for c in failed if not c.get("incident") and c.get("kind") != "vibration"]
    if rest:
        parts.append(f"{len(rest)} model check{'s' if len(rest) > 1 else ''} failed ({', '.join(rest)})")
    return ("INCIDENT: " if inc else "FAILED: ") + "; ".join(parts)


def _failed(sid: str, title: str, exc: BaseException) -> dict:
    return {"id": sid, "title": title, "available": False,
            "reason": f"analysis failed on this log's data: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}",
            "numbers": {}, "tables": [], "figures": [], "notes": []}


def _guard(sid: str, fn: Callable, *args: Any) -> dict:
    try:
        return fn(*args)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - damaged or unusual data: say so in the section, go on
        return _failed(sid, sid.capitalize(), exc)


def _guard_checks(sid: str, title: str, fn: Callable, *args: Any) -> tuple[dict, list[dict]]:
    """``fn(*args)`` -> (section, checks), as :func:`_guard`: a failure gives a section saying why, no checks."""
    try:
        return fn(*args)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - damaged data: say so, go on
        return _failed(sid, title, exc), []


def _checks(secs: dict, thr: dict, v, fitted: dict) -> list[dict]:
    out = []

    def add(name: str, value: float | None, limit: float, what: str) -> None:
        if value is None or not math.isfinite(value):
            return
        out.append({"name": name, "value": float(value), "limit": float(limit), "passed": abs(value) <= limit, "what": what})

    r = secs.get("residuals", {})
    if r.get("available"):
        n = r["numbers"]
        fast = (n.get("actuator_rate_hz") or 0) >= 40
        for ax in "xyz":
            add(f"residual specific force {ax} RMS", n.get(f"sf_{ax}_rms"), thr["residuals"]["specific_force_rms_m_s2"], "m/s^2")
            if fast:
                add(f"residual angular acceleration {ax} RMS", n.get(f"dw_{ax}_rms"), thr["residuals"]["angular_accel_rms_rad_s2"], "rad/s^2")
    h = secs.get("hover", {})
    if h.get("available"):
        n = h["numbers"]
        add("hover tilt error", n.get("alpha_error_rad"), thr["hover"]["tilt_error_rad"], "rad")
        add("hover thrust error", n.get("thrust_error_rel"), thr["hover"]["thrust_error_rel"], "relative")
        add("hover motor error", n.get("motor_error_max"), thr["hover"]["motor_error"], "thrust / max")
    if "kt_over_m_scale" in fitted:
        add("identified kt/m against the vehicle file", fitted["kt_over_m_scale"][0] - 1.0,
            thr["identification"]["kt_over_m_error_rel"], "relative")
    return out


def _with_data(d: ULogData) -> ULogData:
    """A log without one logged topic (cut to its header, or inside its definitions) has nothing to report:
    InputError (exit 2, nothing written) rather than a report that calls it complete."""
    if not d.topics:
        why = f" ({cut(d.parser_notes[0], 160)[1:-1]})" if d.parser_notes else ""
        raise InputError(f"{d.path}: empty log: {d.path.stat().st_size if d.path.exists() else 0} bytes and no "
                         f"logged data{why}")
    return d


def build_report(path: str | os.PathLike[str], options: ReportOptions = ReportOptions()) -> dict:
    """Load and analyse one log (InputError when the file cannot be read at all)."""
    t0 = time.perf_counter()
    d = _with_data(load_ulog(path, time_limit_s=options.parse_time_limit_s))
    t_load = time.perf_counter() - t0
    rep = analyse(d, options)
    rep["load_s"] = t_load
    return rep


# ------------------------------------------------------------------------------ merged CSV (pandas)
def merged_frame(d: ULogData, rate_hz: float = 50.0, topics: Iterable[str] | None = None):
    """Every numeric field of ``topics`` (default: all) on one time base (``rate_hz``, linear interpolation
    within each topic's span, NaN outside): a pandas DataFrame with ``t_s`` from the log start."""
    import pandas as pd

    from tricopter_gcs.analysis.base import resample

    t = np.arange(d.start_s, d.end_s, 1.0 / rate_hz)
    cols: dict[str, np.ndarray] = {"t_s": t - d.start_s}
    for name in sorted(topics or d.topics):
        tp = d.topics.get(name)
        if tp is None or len(tp["t_s"]) < 2:
            continue
        for k, arr in tp.items():
            if k in ("t_s", "timestamp") or not np.issubdtype(np.asarray(arr).dtype, np.number):
                continue
            cols[f"{name}.{k}"] = resample(tp["t_s"], np.asarray(arr, dtype=float), t)
    return pd.DataFrame(cols)


# ------------------------------------------------------------------------------ fitted vehicle file
_KEYS = {  # vehicle field -> TOML key (section.key)
    "kt_n_per_rad2_s2": ("rotor", "thrust_coeff_n_per_rad2_s2"),
    "mass_kg": ("body", "mass_kg"),
    "jxx_kg_m2": ("inertia", "jxx_kg_m2"),
    "jyy_kg_m2": ("inertia", "jyy_kg_m2"),
    "jzz_kg_m2": ("inertia", "jzz_kg_m2"),
    "servo_time_constant_s": ("tilt_servo", "time_constant_s"),
}


def fit_vehicle_toml(vehicle_spec: str | None, fitted: dict[str, tuple[float, float]], mass_kg: float | None,
                     log_name: str, identifiable: dict | None = None) -> str:
    """The vehicle file's text with the fitted values substituted (comments kept), checked by parsing it.
    With ``identifiable`` (the report's: written names, withheld with reason and hint) only the written ones
    are substituted and the withheld are listed in the header."""
    import tomllib

    from tricopter_gcs.io import _resolve, load_vehicle, read_text
    from tricopter_gcs.model.vehicle import TricopterParams

    v = load_vehicle(vehicle_spec)
    write = None if identifiable is None else set(identifiable["written"])
    newv = identify.fitted_vehicle(v, fitted, mass_kg, write)
    text = read_text(_resolve("vehicles", vehicle_spec, "paper"))
    section = ""
    out = [f"# Fitted from flight log {log_name} by `tricopter-gcs report --fit-vehicle` (kt at mass {newv.mass_kg:.4g} kg)"]
    for w in (identifiable or {}).get("withheld", []):
        out.append(f"# not fitted, the file's value kept: {w['name']}: {w['reason']}" + (f"; to identify it: {w['hint']}" if w["hint"] else ""))
    targets = {sk: f for f, sk in _KEYS.items()}
    for line in text.splitlines():
        m = re.match(r"^\s*\[([^\]]+)\]", line)
        if m:
            section = m.group(1).strip()
        km = re.match(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#\n]+?)(\s*#.*)?$", line)
        if km and (section, km.group(2)) in targets:
            f = targets[(section, km.group(2))]
            old, new = getattr(v, f), getattr(newv, f)
            if f == "servo_time_constant_s":
                new_s = f"{new:.4g}"
            else:
                new_s = f"{new:.6g}"
            if old != new:
                line = f"{km.group(1)}{km.group(2)}{km.group(3)}{new_s}  # fitted (was {km.group(4).strip()})"
        out.append(line)
    doc = "\n".join(out) + "\n"
    TricopterParams.from_mapping(tomllib.loads(doc), source="<fitted vehicle>")
    return doc


# ------------------------------------------------------------------------------ one log, many logs
@dataclass
class ReportResult:
    path: str
    ok: bool
    exit_code: int  # 0 written, 1 written and a check failed, 2 unreadable
    error: str = ""
    files: dict[str, str] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    report: dict | None = None


def _summary(rep: dict) -> dict:
    f = rep["sections"]["facts"]["numbers"]
    r = rep["sections"].get("residuals", {}).get("numbers", {})
    return {
        "name": rep["name"], "px4_version": f.get("px4_version"), "airframe": f.get("airframe"),
        "vehicle": f.get("mav_type_name"), "duration_s": f.get("duration_s"), "complete": f.get("complete"),
        "tricopter": rep["model"]["applies"], "failed": rep["failed"], "verdict": rep.get("verdict", ""),
        "sf_z_rms": r.get("sf_z_rms"), "kt_over_m": (rep["fitted"].get("kt_over_m_scale") or [None])[0],
        "not_applicable": [s["id"] for s in rep["sections"].values() if not s.get("available")],
        "identifiable": rep.get("identifiable"),
    }


def output_names(paths: list[str]) -> list[tuple[str, str]]:
    """(file stem, label) per path, unique over ``paths``: the log's stem when that is unique, else prefixed by
    as many parent folders as tell the paths apart (``A/flight.ulg``, ``B/flight.ulg`` -> ``A-flight``,
    ``B-flight``; labels ``A/flight.ulg``, ``B/flight.ulg``), and a ``-2``, ``-3`` suffix for a path given twice."""
    parts = [tuple(x for x in Path(os.path.normpath(os.path.abspath(p))).parts if x != os.sep) for p in paths]
    depth = [1] * len(paths)

    def key(i: int) -> tuple[str, ...]:
        return parts[i][-depth[i]:]

    while True:
        groups: dict[tuple[str, ...], list[int]] = {}
        for i in range(len(paths)):
            groups.setdefault(key(i), []).append(i)
        grow = [i for g in groups.values() if len(g) > 1 for i in g if depth[i] < len(parts[i])]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    out: list[tuple[str, str]] = []
    seen: dict[str, int] = {}
    for i in range(len(paths)):
        k = key(i)
        stem = "-".join([*k[:-1], Path(k[-1]).stem]).lstrip(os.sep) or "log"
        stem = re.sub(r"[^A-Za-z0-9._+-]+", "_", stem)
        label = "/".join(k).lstrip("/")
        seen[stem] = seen.get(stem, 0) + 1
        if seen[stem] > 1:
            stem, label = f"{stem}-{seen[stem]}", f"{label} ({seen[stem]})"
        out.append((stem, label))
    return out


def report_one(path: str, options: ReportOptions = ReportOptions(), keep_report: bool = False,
               stem: str | None = None, label: str | None = None) -> ReportResult:
    """Load, analyse and (with ``options.out``) write one log's report as ``stem`` (default the log's file stem;
    :func:`output_names` makes them unique in a batch). Top-level and picklable: the unit of work of
    :func:`run_batch` and of any other scheduler."""
    from tricopter_gcs.analysis import render
    from tricopter_gcs.io import write_text_atomic

    try:
        d = _with_data(load_ulog(path, time_limit_s=options.parse_time_limit_s))
        rep = analyse(d, options)
        if label:
            rep["label"] = label
        files: dict[str, str] = {}
        if options.out:
            out = Path(options.out)
            stem = stem or Path(path).stem
            if "json" in options.formats:
                files["json"] = str(write_text_atomic(out / f"{stem}.report.json", render.to_json(rep)))
            if "md" in options.formats:
                files["md"] = str(write_text_atomic(out / f"{stem}.md", render.markdown(rep)))
            if "html" in options.formats:
                files["html"] = str(write_text_atomic(out / f"{stem}.html", render.html(rep)))
            if options.csv:
                files["csv"] = str(write_text_atomic(out / f"{stem}.csv", merged_frame(d).to_csv(index=False, float_format="%.6g")))
            if options.fit_vehicle and rep["fitted"] and (rep["identifiable"]["written"] or options.mass_kg is not None):
                files["vehicle"] = str(write_text_atomic(options.fit_vehicle, fit_vehicle_toml(
                    options.vehicle, {k: tuple(v) for k, v in rep["fitted"].items()}, options.mass_kg, Path(path).name,
                    rep["identifiable"])))
        code = 1 if rep["failed"] else 0
        summ = _summary(rep)
        summ["label"] = label or Path(path).name
        return ReportResult(str(path), True, code, "", files, summ, rep if keep_report else None)
    except InputError as exc:
        return ReportResult(str(path), False, 2, " ".join(str(exc).split()), summary={"label": label or Path(path).name})


def _one(args: tuple) -> ReportResult:
    path, options, *names = args
    return report_one(path, options, False, *names)


def run_batch(paths: list[str], options: ReportOptions, workers: int | None = None,
              mapper: Callable[[Callable, list], list] | None = None) -> list[ReportResult]:
    """One report per log (in parallel through ``mapper``, default ``parallel.map_processes`` with ``workers``
    processes), plus an index page comparing them in ``options.out``."""
    from tricopter_gcs.analysis import render
    from tricopter_gcs.io import write_text_atomic
    from tricopter_gcs.parallel import map_processes

    names = output_names([str(p) for p in paths])
    items = [(str(p), options, stem, label) for p, (stem, label) in zip(paths, names)]
    results = (mapper or (lambda f, xs: map_processes(f, xs, workers)))(_one, items)
    if options.out:
        write_text_atomic(Path(options.out) / "index.html", render.index_html(results))
        write_text_atomic(Path(options.out) / "index.md", render.index_markdown(results))
    return results


# ------------------------------------------------------------------------------ two logs
def compare(a: dict, b: dict, rel_tol: float = 0.1, labels: tuple[str, str] | None = None) -> dict:
    """Numbers of two reports side by side; differences beyond ``rel_tol`` listed. The columns are named by
    ``labels`` (default the logs' file names, told apart by their folders when they are the same)."""
    rows = []
    for sid, sa in a["sections"].items():
        sb = b["sections"].get(sid, {})
        for k, va in sa.get("numbers", {}).items():
            vb = sb.get("numbers", {}).get(k)
            if isinstance(va, bool) or isinstance(vb, bool):
                if va != vb:
                    rows.append([sid, k, va, vb, None])
                continue
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
                scale = max(abs(va), abs(vb), 1e-9)
                rel = (vb - va) / scale
                if abs(rel) > rel_tol:
                    rows.append([sid, k, va, vb, rel])
            elif va != vb and (va is not None or vb is not None) and not isinstance(va, (list, dict)):
                rows.append([sid, k, va, vb, None])
    pa = {r[0]: r[1] for t in a["sections"]["params"]["tables"][:1] for r in t["rows"]}
    pb = {r[0]: r[1] for t in b["sections"]["params"]["tables"][:1] for r in t["rows"]}
    prm = [[k, pa.get(k), pb.get(k)] for k in sorted(set(pa) | set(pb)) if pa.get(k) != pb.get(k)]
    if labels is None:
        (_, la), (_, lb) = output_names([a["log"], b["log"]])
        labels = (la, lb)
    return {"a": labels[0], "b": labels[1], "rel_tol": rel_tol, "differences": rows, "parameter_differences": prm}
