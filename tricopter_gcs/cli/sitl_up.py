"""`tricopter-gcs sitl vehicle` and `tricopter-gcs sitl up`: the reference vehicle alone, or the whole loop
(the bridge as a child process plus the reference vehicle or a real PX4 SITL build).

Registered with the other ``sitl`` sub-commands by :mod:`tricopter_gcs.cli.sitl`; the vehicle and the loops
come from ``sitl_bridge`` (imported when a command runs, as the CLI composes the library and the bridge).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tricopter_gcs.cli.main import emit_json
from tricopter_gcs.errors import InputError, LinkError

__all__ = ["register_vehicle", "register_up", "run_vehicle", "run_up", "parse_speed"]

BRIDGE_EXIT_TIMEOUT_S = 10.0
#: how long the reference vehicle waits for its bridge to listen: the bridge compiles the plant's kernels before
#: it listens, which with a cold kernel cache (the first run after an install) takes tens of seconds on a
#: loaded machine
BRIDGE_START_TIMEOUT_S = 180.0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--instance", type=int, default=0,
                   help="instance N: simulator TCP 4560+N, GCS UDP 18570+N -> 14550+N, API UDP 14580+N -> 14540+N")
    p.add_argument("--gains", default="tuned", metavar="paper|tuned|FILE",
                   help="gain set whose values are the TRI_* parameter defaults (default tuned)")
    p.add_argument("--vehicle", default="paper", metavar="FILE", help="vehicle TOML (default: the paper's)")
    p.add_argument("--rootfs", metavar="DIR",
                   help="working directory for the saved parameters, log/ and groundtruth/ (default: per user, "
                        "$XDG_STATE_HOME/tricopter-gcs/reference-rootfs/<instance>, px4-rootfs with --autopilot px4; "
                        "XDG_STATE_HOME defaults to ~/.local/state)")
    p.add_argument("--ground-truth", action="store_true",
                   help="debugging: fly on the simulator's HIL_STATE_QUATERNION instead of the estimator")
    p.add_argument("--px4-params", metavar="FILE",
                   help="PX4 parameters (.params or NSH) applied at the start over the saved ones (a reboot keeps what is "
                        "stored), e.g. the generated "
                        "px4_params/*.params; sitl up also starts the bridge with the same output mapping")
    p.add_argument("--json", action="store_true",
                   help="at the end, print one JSON object (steps, simulated time, flight logs) on stdout")


def register_vehicle(sitl_sub: Any) -> None:
    v = sitl_sub.add_parser(
        "vehicle", help="run the PX4-compatible reference vehicle against a running bridge",
        description="The paper's controller as a PX4 SITL stand-in: connects to the simulator on TCP "
                    "4560+instance (like PX4's simulator_mavlink) and serves PX4's UDP ports. Ctrl-C to stop.")
    _common(v)
    v.add_argument("--bridge-host", default="127.0.0.1", help="simulator host (default 127.0.0.1)")
    v.add_argument("--bridge-port", type=int, default=None, help="simulator TCP port (default 4560 + instance)")
    v.add_argument("--connect-timeout-s", type=float, default=None,
                   help="give up if no simulator accepts within this time (default: retry forever, as PX4)")
    v.set_defaults(func=run_vehicle)


def register_up(sitl_sub: Any) -> None:
    u = sitl_sub.add_parser(
        "up", help="start the whole loop: bridge plus autopilot (reference vehicle or real PX4 SITL), until interrupted",
        description="Start the lockstep bridge (a child process) and an autopilot: the reference vehicle "
                    "(default), or a real PX4 SITL build (--autopilot px4), which is configured with the generated "
                    "files (or --px4-params) and the indoor flow estimator, restarted, given an EKF origin and "
                    "left ready to arm. One line 'sitl up: ready ...' on stderr says when. Real time by default; "
                    "--speed runs it faster. Ground tools: udpin:127.0.0.1:14550+instance; MAVSDK: "
                    "udpin://127.0.0.1:14540+instance.")
    _common(u)
    u.add_argument("--autopilot", choices=("reference", "px4"), default="reference",
                   help="reference = the toolkit's PX4 stand-in (default); px4 = a real PX4 SITL build")
    u.add_argument("--px4-dir", metavar="DIR", default=None,
                   help="PX4 SITL build folder with bin/px4 and etc/ (default: $PX4_SITL_DIR, else "
                        "../shared/px4-sitl/v1.16.0 when present)")
    u.add_argument("--control-port", type=int, default=None, metavar="UDP_PORT",
                   help="open the bridge's run-time fault channel (see 'sitl fault')")
    u.add_argument("--no-wait", action="store_true",
                   help="PX4: configure and restart, but set no EKF origin and do not wait for the pre-arm checks "
                        "(the ready line comes at once; for testing arming refusals)")
    u.add_argument("--speed", default="1", metavar="FACTOR|max",
                   help="times real time, or 'max' = lockstep as fast as possible (default 1: real time, "
                        "because ground tools, MAVSDK and a person at the keyboard wait in wall-clock seconds; "
                        "'sitl bridge' alone defaults to max, for scripts)")
    u.add_argument("--seed", type=int, default=0, help="sensor noise seed of the bridge (default 0)")
    u.add_argument("--faults", default="", metavar="SPEC", help="bridge faults at start (see sitl bridge --help)")
    u.add_argument("--cpu", default="auto", metavar="auto|none|N",
                   help="run bridge and vehicle on one CPU: in lockstep they take turns, and one core saves the "
                        "cross-core wake-ups (auto: the last CPU, with --speed max only; none: no pinning)")
    u.set_defaults(func=run_up)


def _config(args: argparse.Namespace, bridge_port: int | None = None):
    from sitl_bridge.vehicle.app import VehicleConfig

    if not 0 <= args.instance <= 1000:
        raise InputError(f"--instance {args.instance}: expected 0..1000")
    initial = None
    if args.px4_params:
        from tricopter_gcs.io import read_text
        from tricopter_gcs.px4.param_file import parse_param_text

        initial, _ = parse_param_text(read_text(args.px4_params), source=args.px4_params)
    return VehicleConfig(
        instance=args.instance, bridge_host=getattr(args, "bridge_host", "127.0.0.1"),
        bridge_port=bridge_port if bridge_port is not None else getattr(args, "bridge_port", None),
        gains=args.gains, vehicle=None if args.vehicle == "paper" else args.vehicle,
        rootfs=Path(args.rootfs) if args.rootfs else None, ground_truth=bool(args.ground_truth),
        connect_timeout_s=getattr(args, "connect_timeout_s", None), initial_params=initial,
    )


def _serve(cfg: Any, as_json: bool = False) -> int:
    from sitl_bridge.vehicle.app import ReferenceVehicle

    veh = ReferenceVehicle(cfg)

    def _term(_sig: int, _frm: Any) -> None:
        veh.stop()

    # SIGINT as well as SIGTERM, explicitly: started as a script's background job (`sitl up &`) a process
    # inherits SIGINT ignored and Python installs no KeyboardInterrupt, so Ctrl-C would not stop it
    old, old_int = signal.signal(signal.SIGTERM, _term), signal.signal(signal.SIGINT, _term)
    try:
        try:
            veh.open()
        except OSError as exc:
            raise LinkError(str(exc)) from None
        g, a = veh.links
        sys.stderr.write(
            f"sitl vehicle: instance {cfg.instance}, simulator tcp {cfg.bridge_host}:{veh.sim_port}; GCS udp "
            f"{g.bind_port} -> {g.remote_port}, API udp {a.bind_port} -> {a.remote_port}; gains "
            f"'{veh.gains.name}'; rootfs {veh.rootfs}; Ctrl-C to stop\n")
        sys.stderr.flush()
        try:
            veh.run()
        except KeyboardInterrupt:
            pass
    finally:
        veh.close()
        signal.signal(signal.SIGTERM, old)
        signal.signal(signal.SIGINT, old_int)
    if as_json:
        emit_json({"instance": cfg.instance, "steps": veh.steps, "sim_time_s": veh.t_us * 1e-6,
                   "rootfs": str(veh.rootfs), "flight_logs": [str(p) for p in veh.completed_logs]})
        return 0
    sys.stdout.write(f"sitl vehicle: {veh.steps} lockstep steps, {veh.t_us * 1e-6:.2f} s simulated, "
                     f"{len(veh.completed_logs)} flight log(s)\n")
    for p in veh.completed_logs:
        sys.stdout.write(f"flight log: {p}\n")
    return 0


def run_vehicle(args: argparse.Namespace) -> int:
    return _serve(_config(args), as_json=args.json)


def parse_speed(text: str) -> float | None:
    """A ``--speed`` value: a positive factor of real time, or None for 'max' (lockstep as fast as possible)."""
    s = str(text).strip().lower()
    if s in ("max", "inf", "fast"):
        return None
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"--speed {text!r}: expected a positive factor or 'max'") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"--speed {text!r}: expected a positive factor or 'max'")
    return v


def _speed_arg(text: str) -> str:
    """``--speed`` as the bridge's and PX4's command lines take it ('max' or the factor)."""
    v = parse_speed(text)
    return "max" if v is None else repr(v)


def _pin_cpu(spec: str, speed: str) -> int | None:
    """Pin this process (and so the bridge it starts) to one CPU; returns it, or None when not pinned."""
    s = str(spec).strip().lower()
    if s == "none" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if s == "auto":
        if speed != "max" or len(cpus) < 2:
            return None
        cpu = cpus[-1]
    else:
        try:
            cpu = int(s)
        except ValueError:
            raise InputError(f"--cpu {spec!r}: expected auto, none or a CPU number") from None
        if cpu not in cpus:
            raise InputError(f"--cpu {cpu}: not one of this process's CPUs {cpus}")
    os.sched_setaffinity(0, {cpu})
    return cpu


def run_up(args: argparse.Namespace) -> int:
    speed = _speed_arg(args.speed)
    if args.autopilot == "px4":
        return _run_up_px4(args, speed)
    _pin_cpu(args.cpu, speed)
    cmd = [sys.executable, "-m", "tricopter_gcs.cli", "sitl", "bridge", "--instance", str(args.instance),
           "--speed", speed, "--seed", str(args.seed), "--vehicle", args.vehicle, "--sessions", "1"]
    if args.faults:
        cmd += ["--faults", args.faults]
    if args.control_port is not None:
        cmd += ["--control-port", str(args.control_port)]
    cfg = _config(args)  # reads --px4-params first: a bad file stops here, before the bridge starts
    if args.px4_params:
        cmd += ["--px4-params", args.px4_params]
    # the bridge's ground truth goes beside the vehicle's own logs, not into the current folder
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    cmd += ["--log", str(cfg.resolved_rootfs() / "groundtruth" / f"{stamp}.csv")]
    # the bridge reports on stderr: stdout carries only the vehicle's result (one JSON object with --json)
    bridge = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=sys.stderr, start_new_session=True)
    cfg.connect_timeout_s = BRIDGE_START_TIMEOUT_S
    cfg.on_ready = lambda: _say_ready(args.instance, "reference")
    if args.no_wait:
        _say_ready(args.instance, "reference", " (not waiting for the pre-arm checks)")
        cfg.on_ready = None
    try:
        if bridge.poll() is not None:
            raise LinkError(f"the bridge exited at start (exit code {bridge.returncode})")
        return _serve(cfg, as_json=args.json)
    finally:
        # the vehicle has closed its simulator socket: the bridge (--sessions 1) ends its session, renames its
        # ground-truth log into place and exits by itself; only then is it asked, and at last forced, to stop
        try:
            bridge.wait(timeout=BRIDGE_EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            bridge.send_signal(signal.SIGINT)
            try:
                bridge.wait(timeout=BRIDGE_EXIT_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                bridge.kill()
                bridge.wait(timeout=5.0)


def _say_ready(instance: int, autopilot: str, extra: str = "") -> None:
    from sitl_bridge.px4_process import api_url, gcs_url

    sys.stderr.write(f"sitl up: ready: {autopilot} autopilot, instance {instance}; ground tools --url "
                     f"{gcs_url(instance)} (or --instance {instance}); MAVSDK {api_url(instance)}{extra}\n")
    sys.stderr.flush()


def _ready_words(rep: dict[str, Any]) -> str:
    return (f"; PX4 pid {rep.get('px4_pid')}, ready at {rep.get('ready_vehicle_time_s')} s vehicle time, "
            f"{rep.get('start_wall_s')} s wall")


def _serve_request(loop: Any, supervisor: Any, instance: int, command: str, addr: Any) -> None:
    """One request on the loop's reboot channel (sitl_bridge.supervisor): ``status`` or ``reboot``."""
    if command == "status":
        supervisor.send(addr, {"ok": True, "report": loop.report})
        return
    if command != "reboot":
        supervisor.send(addr, {"ok": False, "refused": True, "error": f"unknown request {command[:40]!r}: "
                                                                       "expected reboot or status"})
        return
    said = loop.say

    def _say(text: str) -> None:
        said(text)
        supervisor.send(addr, {"progress": text})

    loop.say = _say
    try:
        rep = loop.reboot()
    except InputError as exc:  # refused before anything was stopped
        _say(str(exc))
        supervisor.send(addr, {"ok": False, "refused": True, "error": str(exc)})
        return
    except LinkError as exc:
        supervisor.send(addr, {"ok": False, "error": str(exc)})
        raise
    finally:
        loop.say = said
    _say_ready(instance, f"PX4 {rep.get('px4_version', '')}".strip(),
               f" (reboot {rep.get('reboots')})" + _ready_words(rep))
    supervisor.send(addr, {"ok": True, "report": rep})


def _run_up_px4(args: argparse.Namespace, speed: str) -> int:
    """The real-PX4 loop (sitl_bridge.px4_loop): start, say ready, serve until SIGINT/SIGTERM or a death;
    between, power-cycle PX4 when ``sitl reboot`` asks (sitl_bridge.supervisor)."""
    from sitl_bridge.px4_process import find_px4_build
    from sitl_bridge.px4_loop import Px4Loop, Px4LoopConfig
    from sitl_bridge.supervisor import Supervisor

    if not 0 <= args.instance <= 100:
        raise InputError(f"--instance {args.instance}: expected 0..100 for PX4")
    if args.px4_params:
        from tricopter_gcs.io import read_text
        from tricopter_gcs.px4.param_file import parse_param_text

        parse_param_text(read_text(args.px4_params), source=args.px4_params)  # bad file: exit 2 before PX4 starts
    if args.ground_truth:
        raise InputError("--ground-truth is a reference-vehicle option (PX4 flies on its own estimator)")
    build = find_px4_build(args.px4_dir)
    from sitl_bridge.rootfs import default_rootfs

    rootfs = Path(args.rootfs) if args.rootfs else default_rootfs("px4", args.instance)
    sys.stderr.write(f"sitl up: PX4 rootfs {rootfs}\n")
    loop = Px4Loop(Px4LoopConfig(build=build, rootfs=rootfs, instance=args.instance, speed=speed,
                                 vehicle=args.vehicle, gains=args.gains, px4_params=args.px4_params, seed=args.seed,
                                 faults=args.faults, control_port=args.control_port, wait_ready=not args.no_wait),
                   say=lambda s: (sys.stderr.write(f"sitl up: {s}\n"), sys.stderr.flush()))
    stop = {"now": False}

    def _term(_sig: int, _frm: Any) -> None:
        stop["now"] = True
        raise KeyboardInterrupt

    supervisor = Supervisor(args.instance)  # before PX4 boots: a second loop on this instance stops here
    old_int, old_term = signal.signal(signal.SIGINT, _term), signal.signal(signal.SIGTERM, _term)
    try:
        try:
            rep = loop.start()
            _say_ready(args.instance, f"PX4 {rep.get('px4_version', '')}".strip(), _ready_words(rep))
            while loop.alive():
                req = supervisor.poll(0.2)
                if req is not None:
                    _serve_request(loop, supervisor, args.instance, *req)
            if not stop["now"]:
                raise LinkError("PX4 or the bridge exited unexpectedly; PX4's console: "
                                f"{loop.px4.console_log if loop.px4 else '?'}")
        except KeyboardInterrupt:
            pass
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        supervisor.close()
        rep = loop.stop()
    if args.json:
        emit_json(rep)
    else:
        sys.stdout.write(f"sitl up: PX4 stopped after {rep.get('sim_time_s') or 0:.1f} s simulated; "
                         f"{len(rep['flight_logs'])} flight log(s), ground truth {', '.join(rep['ground_truth']) or 'none'}\n")
    return 0
