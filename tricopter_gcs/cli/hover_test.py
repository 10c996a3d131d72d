"""`tricopter-gcs hover-test PLAN`: a scripted hover test with gates, a safety envelope and a results folder.

Thin: parse, build the library's runner, render. Exit codes: 0 every criterion passed; 1 a gate or a
criterion failed; 2 bad plan or input; 3 no vehicle; 4 aborted by the envelope and landed; 5 aborted and
the vehicle's state could not be confirmed.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from tricopter_gcs.cli.main import add_json_option, add_vehicle_option, emit_json

__all__ = ["register", "run"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "hover-test", help="fly a scripted hover test (gates, safety envelope, results folder)",
        description="Fly PLAN (a TOML file, or the built-in 'paper' / 'acceptance' / 'identify') through MAVSDK: check the "
                    "gates, arm, fly its segments under the safety envelope, land, download the flight log and "
                    "write the results folder.")
    p.add_argument("plan", metavar="PLAN", help="plan file, or 'paper' / 'acceptance' / 'identify' (built in)")
    p.add_argument("--instance", type=int, default=0,
                   help="SITL instance N: MAVSDK on udpin://127.0.0.1:14540+N, parameters and logs on "
                        "udpin:127.0.0.1:14550+N, as 'sitl up' says when ready (default 0)")
    p.add_argument("--url", default=None, metavar="URL",
                   help="the vehicle's one port for both links, e.g. serial:/dev/ttyACM0:921600 (USB) or "
                        "serial:/dev/ttyUSB0:57600 (radio), or a UDP URL: opened once by the router in this "
                        "process, which gives MAVSDK and the parameter/log link each a local endpoint")
    p.add_argument("--forward", action="append", default=[], metavar="udp:HOST:PORT",
                   help="with --url: relay the vehicle's link to this UDP address too (QGroundControl on "
                        "udp:127.0.0.1:14550, a logger); repeatable")
    p.add_argument("--mavsdk-url", default=None, help="MAVSDK connection (overrides --instance), e.g. "
                   "serial:///dev/ttyACM0:921600 or udpin://0.0.0.0:14540")
    p.add_argument("--link-url", default=None, help="parameter/log link (overrides --instance), e.g. "
                   "udpout:192.168.0.10:14555; 'none' skips the parameter gate and the log download")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="configuration file the vehicle must carry (overrides the plan's params_file; without "
                        "either, the configuration 'generate' makes for --vehicle and --gains)")
    add_vehicle_option(p)
    p.add_argument("--gains", default="tuned", metavar="tuned|paper|FILE",
                   help="gain set of the configuration compared with when no file is named (default: tuned, "
                        "as 'generate')")
    p.add_argument("--allow-diff", action="store_true", help="fly even if the vehicle's parameters differ")
    p.add_argument("--yes", action="store_true", help="no typed confirmation on a real vehicle")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="results folder (default ./hover-results/<plan>-<UTC time>)")
    p.add_argument("--no-log", action="store_true", help="do not download the flight log")
    p.add_argument("--no-plots", action="store_true", help="do not draw the plots")
    p.add_argument("--connect-timeout-s", type=float, default=30.0, help="wait this long for the vehicle")
    add_json_option(p)
    p.set_defaults(func=run)


def _baud_of(mavsdk_url: str) -> int | None:
    """The baud rate of a MAVSDK serial URL (serial:///dev/ttyACM0:57600), None for a network URL."""
    if not mavsdk_url.startswith("serial:"):
        return None
    tail = mavsdk_url.rsplit(":", 1)[-1]
    return int(tail) if tail.isdigit() else None


def generated_params(v: Any, g: Any, vehicle: str, gains: str) -> tuple[str, str]:
    """(label, QGC .params text) of the configuration ``generate`` makes for the vehicle ``v`` and gain set
    ``g`` (named ``vehicle`` and ``gains`` on the command line), in memory (no simulation, nothing written):
    what a vehicle configured from them carries."""
    from tricopter_gcs.px4.generate import generate

    files = generate(v, g).files
    rel = next(k for k in files if k.startswith("px4_params/") and k.endswith(".params"))
    return f"the configuration 'generate --vehicle {vehicle} --gains {gains}' makes ({Path(rel).name})", files[rel]


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.errors import InputError
    from tricopter_gcs.flight import HoverTest, RunOptions, load_plan, write_results

    plan = load_plan(args.plan)
    for w in plan.warnings:
        sys.stderr.write(f"hover-test: warning: {w}\n")
    if args.params is not None:
        from tricopter_gcs.io import read_text

        read_text(args.params)  # a missing file is bad input before anything is sent
    elif plan.params_file is not None and not Path(plan.params_file).exists():
        raise InputError(f"{plan.source}: plan.params_file = {plan.params_file!r}: file not found "
                         "(give --params FILE)")
    from tricopter_gcs.cli.urls import api_url, gcs_url

    n = args.instance
    link_url = args.link_url or gcs_url(n)
    if link_url == "none":
        link_url = None
    out = Path(args.out) if args.out else Path("hover-results") / f"{plan.name}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
    from tricopter_gcs.io import check_output_dir

    check_output_dir(out)  # before the flight, not after it
    params_text = None
    if args.params is None and plan.params_file is None:
        from tricopter_gcs.io import load_gains, load_vehicle

        v, g = load_vehicle(args.vehicle), load_gains(args.gains)   # bad input before the notice
        sys.stderr.write(f"hover-test: no configuration file named: comparing the vehicle with what 'generate "
                         f"--vehicle {args.vehicle} --gains {args.gains}' makes\n")
        sys.stderr.flush()
        params_text = generated_params(v, g, args.vehicle, args.gains)
    live = sys.stderr.isatty() and not args.json

    def progress(d: dict) -> None:
        sys.stderr.write(f"\r{d['segment']:<12} t {d['t_s'] or 0:7.2f} s  x {d['x_m']:+.2f} y {d['y_m']:+.2f} "
                         f"h {d['height_m']:.2f} m  err {d['err_h_m']:.3f} / {d['err_z_m']:+.3f} m ")
        sys.stderr.flush()

    def confirm(prompt: str) -> str | None:
        if not sys.stdin.isatty():
            return None
        sys.stderr.write(prompt)
        sys.stderr.flush()
        return sys.stdin.readline()

    mavsdk_url = args.mavsdk_url or api_url(n)
    router, sim = None, None
    if args.url is not None:
        if args.mavsdk_url or args.link_url not in (None, "none"):
            raise InputError("--url gives both links: leave out --mavsdk-url and --link-url")
        from tricopter_gcs.link.url import parse_url
        from tricopter_gcs.link.router import Router

        kind = parse_url(args.url).kind
        router = Router(args.url, forwards=args.forward)
        mavsdk_url, link_url = router.mavsdk_url, (router.link_url if args.link_url != "none" else None)
        # the local endpoints are loopback: whether this is a simulation depends on the vehicle's port
        sim = kind != "serial" and ("127.0.0.1" in args.url or "localhost" in args.url)
    elif args.forward:
        raise InputError("--forward needs --url (the vehicle's port, opened through the router)")
    opts = RunOptions(mavsdk_url=mavsdk_url, link_url=link_url,
                      out_dir=out, params_file=args.params, params_text=params_text, allow_diff=args.allow_diff, yes=args.yes,
                      confirm=confirm, progress=progress if live else None, download_log=not args.no_log,
                      connect_timeout_s=args.connect_timeout_s, simulation=sim,
                      link_baud=router.baud if router is not None else _baud_of(mavsdk_url),
                      link_stats=router.stats if router is not None else None,
                      say=lambda line: (sys.stderr.write(f"\nhover-test: {line}\n" if live else f"hover-test: {line}\n"),
                                        sys.stderr.flush()),
                      log_progress=_LogBar() if live else None)
    from tricopter_gcs.flight.mavsdk_log import capture

    test = HoverTest(plan, opts)
    old = {sig: signal.signal(sig, lambda s, _f: test.request_stop(signal.Signals(s).name))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    sys.stderr.write(f"hover-test: connecting to the autopilot on {opts.mavsdk_url} (up to "
                     f"{args.connect_timeout_s:g} s)...\n")
    sys.stderr.flush()
    # MAVSDK's own log lines go into the results folder (and to stderr only with -v), not raw onto stderr
    with capture() as mavsdk_lines:
        try:
            if router is not None:
                router.start()
            r = test.run()
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
            if router is not None:
                router.stop()
                r_stats = router.stats()
    if router is not None:
        r.figures["link"] = r_stats
    if mavsdk_lines:
        from tricopter_gcs.io import write_text_atomic

        write_text_atomic(out / "mavsdk.log", "\n".join(mavsdk_lines) + "\n")
    if live:
        sys.stderr.write("\n")
    d = write_results(r, test.series(), out, plots=not args.no_plots)
    if args.json:
        emit_json(d)
    else:
        w = sys.stdout.write
        for g in d["gates"]:
            verdict = "skip" if g.get("skipped") else "pass" if g["passed"] else "FAIL"
            w(f"gate {g['gate']:<15} {verdict}  {g['detail']}\n")
        for c in d["criteria"]:
            v = "-" if c["value"] is None else f"{c['value']:.4g}"
            w(f"{c['segment']:<10} {c['name']:<22} {v:>9} {c['unit']:<5} {c['op']} {c['threshold']:<7g} "
              f"{c['verdict']}\n")
        if d["abort"]:
            w(f"ABORT ({d['abort']['reason']}): {d['abort']['text']}\n")
        w(f"{d['status']}: {d['message']}\nresults: {out}\n")
    if r.exit_code == 5:
        sys.stderr.write(f"tricopter-gcs: WARNING: {r.message}\n")
    return r.exit_code


class _LogBar:
    """The flight log's download as a tqdm bar on stderr (bytes, rate, time left), made at its first chunk."""

    def __init__(self) -> None:
        self.tq = None

    def __call__(self, done: int, total: int) -> None:
        if self.tq is None:
            from tqdm import tqdm

            self.tq = tqdm(total=total, unit="B", unit_scale=True, unit_divisor=1000, desc="flight log",
                           file=sys.stderr, leave=True)
        self.tq.update(done - self.tq.n)
        if done >= total:
            self.tq.close()
