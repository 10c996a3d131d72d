"""`tricopter-gcs simulate`: the paper's scenario (Section 5), figures, summary and fidelity table."""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

from tricopter_gcs.cli.main import add_json_option, add_vehicle_option, emit_json
from tricopter_gcs.parallel import SCHEDULER_HELP

DEFAULT_OUT = "sim-out"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the paper's hover scenario (40 s, hover at 0.45 m, 0.25 m step in x)",
        description="Closed-loop simulation of the nonlinear model under the cascaded PID. Writes the time series "
        "(CSV), figures like the paper's Figs. 6-8 (PNG), summary.json and fidelity.md into --out and prints where.",
    )
    add_vehicle_option(p)
    p.add_argument("--gains", default="paper", metavar="paper|tuned|FILE", help="gain set (default: paper)")
    p.add_argument("--compare", default=None, metavar="paper|tuned|FILE|none",
                   help="second gain set shown side by side (default: tuned when --gains is paper, else paper)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default: ./{DEFAULT_OUT})")
    p.add_argument("--duration", type=float, default=40.0, metavar="S", help="simulated time in s (default 40)")
    p.add_argument("--controller-rate", type=float, default=250.0, metavar="HZ", help="controller rate (default 250)")
    p.add_argument("--physics-rate", type=float, default=1000.0, metavar="HZ", help="physics rate (default 1000)")
    p.add_argument("--exact-tau-y", action="store_true",
                   help="allocate with the -kd w3^2 sin(alpha) term of tau_y that the paper's mixer neglects")
    p.add_argument("--monte-carlo", type=int, default=0, metavar="N",
                   help="run N randomised scenarios (mass +-10%%, inertia +-20%%, kt/kd +-10%%, initial attitude)")
    p.add_argument("--seed", type=int, default=0, help="random seed for --monte-carlo (default 0)")
    p.add_argument("--chunk", type=int, default=50, metavar="RUNS",
                   help="--monte-carlo runs per task (default 50); the results do not depend on it")
    p.add_argument("--scheduler", default=None, metavar="local:N|tcp://HOST:PORT",
                   help="--monte-carlo: " + SCHEDULER_HELP)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_json_option(p)
    p.set_defaults(func=run)


def _scenario(args):
    from tricopter_gcs.errors import InputError
    from tricopter_gcs.sim.scenario import PAPER_SCENARIO

    for name in ("duration", "controller_rate", "physics_rate"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {v!r}")
    try:
        return replace(PAPER_SCENARIO, duration_s=args.duration, controller_rate_hz=args.controller_rate,
                       physics_rate_hz=args.physics_rate, exact_tau_y=args.exact_tau_y)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.errors import InputError
    from tricopter_gcs.io import check_output_dir, load_gains, load_vehicle
    from tricopter_gcs.parallel import parse_scheduler

    parse_scheduler(args.scheduler)
    check_output_dir(args.out)
    vehicle = load_vehicle(args.vehicle)
    gains = load_gains(args.gains)
    scenario = _scenario(args)
    if args.monte_carlo:
        return _run_monte_carlo(args, vehicle, gains, scenario)
    if args.scheduler is not None:
        raise InputError("--scheduler applies to --monte-carlo only (a single scenario runs in milliseconds)")

    from tricopter_gcs.control.loops import analyse_gains
    from tricopter_gcs.sim.claims import evaluate_claims
    from tricopter_gcs.sim.scenario import hover_reference, simulate

    compare = args.compare
    if compare is None:
        compare = "tuned" if args.gains == "paper" else "paper"
    sets = [gains] + ([] if compare == "none" else [load_gains(compare)])
    results = [simulate(vehicle, g, scenario) for g in sets]
    summaries = []
    for r in results:
        s = r.summary()
        s["claims"] = [c.to_dict() for c in evaluate_claims(r)]
        s["linear_loops"] = [lr.to_dict() for lr in analyse_gains(vehicle, r.gains)]
        summaries.append(s)
    main = dict(summaries[0])
    main["hover_model"] = hover_reference(vehicle)
    main["comparison"] = summaries[1:]
    out = Path(args.out)
    files = _write_outputs(out, results, summaries, main, figures=not args.no_figures)
    main["output_dir"] = str(out.resolve())
    main["files"] = files
    if args.json:
        emit_json(_clean(main))
    else:
        _print_text(main, summaries)
        sys.stdout.write(f"wrote {len(files)} files to {out.resolve()}\n")
    return 0


def _write_outputs(out: Path, results, summaries, main, figures: bool) -> list[str]:
    from tricopter_gcs import plots
    from tricopter_gcs.io import write_text_atomic

    files = []
    for r in results:
        files.append(str(plots.write_timeseries_csv(r, out / f"timeseries_{_safe(r.gains.name)}.csv")))
    if figures:
        files.append(str(plots.plot_position(results, out / "fig6_position.png")))
        files.append(str(plots.plot_attitude(results, out / "fig7_attitude.png")))
        files.append(str(plots.plot_inputs(results, out / "fig8_inputs.png")))
    md = plots.fidelity_markdown(summaries, {s["gain_set"]: s["linear_loops"] for s in summaries})
    files.append(str(write_text_atomic(out / "fidelity.md", md)))
    files.append(str(write_text_atomic(out / "summary.json", json.dumps(_clean(main), indent=2) + "\n")))
    return files


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _clean(o):
    """JSON has no NaN: a value that does not exist (a loop that never settles) becomes null."""
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return _clean(o.item())
    except ImportError:  # pragma: no cover
        pass
    return o


def _print_text(main: dict, summaries: list[dict]) -> None:
    w = sys.stdout.write
    names = [s["gain_set"] for s in summaries]
    w(f"vehicle {main['vehicle']}: {main['duration_s']:g} s simulated at {main['physics_rate_hz']:g} Hz physics, "
      f"{main['controller_rate_hz']:g} Hz control\n")
    for s in summaries:
        w(f"  {s['gain_set']}: {s['status']}, {s['wall_time_s'] * 1e3:.1f} ms wall, "
          f"{s['real_time_factor']:.0f}x real time\n")
    for i, c in enumerate(summaries[0]["claims"]):
        w(f"\n{c['claim']} (paper: {c['paper']})\n")
        for s, n in zip(summaries, names):
            w(f"    {n:<8} {s['claims'][i]['verdict']:<15} {s['claims'][i]['simulated']}\n")
    for s in summaries:
        bad = [f"{lr['axis']} ({lr['loops_closed']})" for lr in s["linear_loops"] if not lr["stable"]]
        w(f"\nlinearised loops, {s['gain_set']}: " + ("all stable" if not bad else "UNSTABLE: " + "; ".join(bad)))
    w("\n")


def _run_monte_carlo(args, vehicle, gains, scenario) -> int:
    from tqdm import tqdm

    from tricopter_gcs.errors import InputError
    from tricopter_gcs.io import write_text_atomic
    from tricopter_gcs.parallel import Executor, describe
    from tricopter_gcs.sim.monte_carlo import monte_carlo

    if args.monte_carlo < 1:
        raise InputError(f"--monte-carlo must be a positive number of runs, got {args.monte_carlo}")
    if args.chunk < 1:
        raise InputError(f"--chunk must be a positive number of runs, got {args.chunk}")
    with Executor(args.scheduler) as ex, tqdm(total=args.monte_carlo, desc="monte carlo", unit="run",
                                              file=sys.stderr, disable=None) as bar:
        res = monte_carlo(vehicle, gains, args.monte_carlo, seed=args.seed, scenario=scenario, chunk=args.chunk,
                          progress=bar.update, map_chunks=None if args.scheduler is None else ex.map_chunks)
        ran = ex.info()
    s = res.summary()
    s["gain_set"] = gains.name
    if args.scheduler is not None:
        s["ran_on"] = ran
    out = Path(args.out)
    path = write_text_atomic(out / f"monte_carlo_{_safe(gains.name)}.json", json.dumps(_clean(s), indent=2) + "\n")
    s["output_file"] = str(path.resolve())
    if args.json:
        emit_json(_clean(s))
        return 0
    w = sys.stdout.write
    w(f"{s['runs']} runs ({gains.name} gains, seed {s['seed']}) in {s['wall_time_s']:.1f} s; "
      f"{s['diverged']} diverged\n")
    if args.scheduler is not None:
        w(describe(ran, "runs") + "\n")
    w(f"{'settling':<10}{'settled':>8}{'p05 s':>8}{'p50 s':>8}{'p95 s':>8}{'max s':>8}\n")
    for k, v in s["settling_time_s"].items():
        w(f"{k:<10}{v['settled']:>8}{v['p05']:>8.2f}{v['p50']:>8.2f}{v['p95']:>8.2f}{v['max']:>8.2f}\n")
    w(f"wrote {path.resolve()}\n")
    return 0
