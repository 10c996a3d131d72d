"""`tricopter-gcs report LOG.ulg ...`: post-flight reports that compare the flight with the model (thin: the
analysis is ``tricopter_gcs.analysis.report``, the pages ``tricopter_gcs.analysis.render``)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tricopter_gcs.cli.main import add_json_option, emit_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report", help="post-flight ULog report: flight facts, tracking, actuators, sensing, model residuals, identification",
        description="One self-contained HTML page, the same as Markdown, and a JSON file per log (in --out DIR); "
        "several logs are analysed in parallel with an index page. Exit code 0: written; 1: written and a check "
        "failed (thresholds file); 2: unreadable input.")
    p.add_argument("logs", nargs="+", metavar="LOG.ulg")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML for the model sections (default: the paper's)")
    p.add_argument("--params", metavar="FILE", help="the parameter file you meant to fly (e.g. the generated one): "
                   "the report lists what the log has differently")
    p.add_argument("--out", metavar="DIR", default=".", help="folder for the report files (default: .)")
    p.add_argument("--thresholds", metavar="FILE", help="TOML of check limits (default: the built-in "
                   "tricopter_gcs/analysis/thresholds.toml)")
    p.add_argument("--mass-kg", type=float, help="the weighed mass: the thrust coefficient is fitted at this mass")
    p.add_argument("--fit-vehicle", metavar="OUT.toml", help="write a vehicle file with the fitted values (one log)")
    p.add_argument("--against", metavar="OTHER.ulg", help="compare with another log (one log)")
    p.add_argument("--csv", action="store_true", help="also write every topic on one 50 Hz time base as LOG.csv")
    p.add_argument("--workers", type=int, help="processes for several logs (default: the CPU count)")
    from tricopter_gcs.parallel import SCHEDULER_HELP

    p.add_argument("--scheduler", default=None, metavar="local:N|tcp://HOST:PORT",
                   help="several logs: " + SCHEDULER_HELP + " (the workers must see the log paths)")
    add_json_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.analysis import render
    from tricopter_gcs.analysis.report import ReportOptions, build_report, compare, report_one, run_batch
    from tricopter_gcs.errors import InputError
    from tricopter_gcs.io import write_text_atomic

    if args.mass_kg is not None and not args.mass_kg > 0:
        raise InputError(f"--mass-kg {args.mass_kg}: must be a positive mass in kg")
    if len(args.logs) > 1 and (args.fit_vehicle or args.against):
        raise InputError("--fit-vehicle and --against take one log")
    opts = ReportOptions(vehicle=args.vehicle, params=args.params, thresholds=args.thresholds, mass_kg=args.mass_kg,
                         out=args.out, csv=args.csv, fit_vehicle=args.fit_vehicle)
    # bad options fail before any log is read (exit 2, one line)
    from tricopter_gcs.analysis.report import load_thresholds
    from tricopter_gcs.io import load_vehicle

    load_thresholds(args.thresholds)
    load_vehicle(args.vehicle)
    if args.scheduler is not None:
        from tricopter_gcs.parallel import parse_scheduler

        parse_scheduler(args.scheduler)
    from tricopter_gcs.io import check_output_dir, check_output_file

    check_output_dir(args.out)
    if args.fit_vehicle:
        check_output_file(args.fit_vehicle, "--fit-vehicle")
    if len(args.logs) == 1:
        if args.against:
            rep = build_report(args.logs[0], opts)
            other = build_report(args.against, opts)
            from tricopter_gcs.analysis.report import output_names

            (stem, la), (_, lb) = output_names([args.logs[0], args.against])
            rep["comparison"] = compare(rep, other, labels=(la, lb))
            rep["label"] = la
            out = Path(args.out)
            files = {"json": str(write_text_atomic(out / f"{stem}.report.json", render.to_json(rep))),
                     "md": str(write_text_atomic(out / f"{stem}.md", render.markdown(rep))),
                     "html": str(write_text_atomic(out / f"{stem}.html", render.html(rep)))}
            code = 1 if rep["failed"] else 0
            if args.json:
                emit_json(rep)
            else:
                _print_one(args.logs[0], code, files, rep)
            return code
        r = report_one(args.logs[0], opts, keep_report=args.json)
        if not r.ok:
            raise InputError(r.error)
        if args.fit_vehicle:
            ident = r.summary.get("identifiable") or {}
            if "vehicle" not in r.files:
                sys.stderr.write(f"tricopter-gcs: no vehicle file written: nothing identifiable from {r.path} "
                                 "(see the Identification section)\n")
            elif ident.get("written"):
                sys.stderr.write(f"tricopter-gcs: {args.fit_vehicle}: fitted {', '.join(ident['written'])}\n")
            for w in ident.get("withheld", []):
                sys.stderr.write(f"tricopter-gcs: not written, the vehicle file's value kept: {w['name']}: {w['reason']}"
                                 + (f"; to identify it: {w['hint']}" if w["hint"] else "") + "\n")
        if args.json:
            emit_json(r.report)
        else:
            _print_one(r.path, r.exit_code, r.files, None, r.summary)
        return r.exit_code
    ran = None
    if args.scheduler is None:
        results = run_batch(args.logs, opts, workers=args.workers)
    else:  # the same per-log function, in chunks of one log, on a Dask cluster (tricopter_gcs.parallel)
        from tqdm import tqdm

        from tricopter_gcs.parallel import Executor, describe, parse_scheduler

        parse_scheduler(args.scheduler)  # a bad value: exit 2 before anything starts
        with Executor(args.scheduler) as ex, tqdm(total=len(args.logs), unit="log", file=sys.stderr,
                                                    disable=None) as bar:
            def mapper(fn, items):
                return ex.map_chunks(fn, items, 1, progress=bar.update).results

            results = run_batch(args.logs, opts, mapper=mapper)
            ran = ex.info()
        sys.stderr.write(describe(ran, "logs") + "\n")
    if args.json:
        emit_json({"logs": [{"path": r.path, "exit_code": r.exit_code, "error": r.error, "files": r.files,
                             "summary": r.summary} for r in results], "ran_on": ran})
    else:
        for r in results:
            if r.ok:
                _print_one(r.path, r.exit_code, r.files, None, r.summary)
            else:
                sys.stdout.write(f"{r.path}: unreadable: {r.error}\n")
        sys.stdout.write(f"index: {Path(args.out) / 'index.html'}\n")
    return max((r.exit_code for r in results), default=0)


def _print_one(path: str, code: int, files: dict, rep: dict | None, summary: dict | None = None) -> None:
    w = sys.stdout.write
    verdict = (rep or summary or {}).get("verdict") or ""
    w(f"{path}: {verdict}\n")
    for k, v in files.items():
        w(f"  {k}: {v}\n")
