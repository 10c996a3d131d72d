"""`tricopter-gcs sitl ...`: the SITL/HITL bridge, its fault channel, the reference vehicle and the whole loop.

Every ``sitl`` sub-command is registered here: ``sitl bridge`` and ``sitl fault`` are defined in this
module, ``sitl vehicle`` and ``sitl up`` in :mod:`tricopter_gcs.cli.sitl_up`.
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
from typing import Any

from tricopter_gcs.cli import sitl_up
from tricopter_gcs.cli.main import add_json_option, add_vehicle_option, emit_json
from tricopter_gcs.errors import InputError, LinkError

__all__ = ["register", "run_bridge"]

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sitl",
        help="PX4 SITL/HITL simulator bridge for the tricopter",
        description="Simulate the tricopter for PX4 over its simulator protocol (SITL over TCP, HITL over serial).",
    )
    sitl_sub = p.add_subparsers(dest="sitl_command", metavar="SITL_COMMAND", required=True)
    _register_bridge(sitl_sub)
    _register_fault(sitl_sub)
    _register_reboot(sitl_sub)
    sitl_up.register_vehicle(sitl_sub)
    sitl_up.register_up(sitl_sub)


def _register_bridge(sitl_sub: Any) -> None:
    b = sitl_sub.add_parser(
        "bridge",
        help="run the lockstep simulator that PX4 SITL (or the reference vehicle) connects to",
        description=(
            "Listen on TCP port+instance (PX4 SITL connects as a client, like to Gazebo), or talk HIL over a "
            "serial port (HITL), and simulate the tricopter with its sensors. Runs until Ctrl-C "
            "(or --sessions). A ground-truth CSV per session is written with --log."
        ),
    )
    add_vehicle_option(b)
    b.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    b.add_argument("--port", type=int, default=4560, help="base TCP port (default 4560; 0 = any free port)")
    b.add_argument("--instance", type=int, default=0, help="PX4 instance N: listen on port + N (default 0)")
    pace = b.add_mutually_exclusive_group()
    pace.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    pace.add_argument("--speed", default="max", metavar="FACTOR|max",
                      help="times real time (match PX4_SIM_SPEED_FACTOR), or 'max' = lockstep as fast as "
                           "possible (default: max, for scripts and batch runs where nothing waits on the wall "
                           "clock; 'sitl up' defaults to 1, real time, because the ground tools and MAVSDK "
                           "it serves time out in wall-clock seconds)")
    b.add_argument("--serial", metavar="DEVICE", help="HITL: serial device of the Pixhawk (e.g. /dev/ttyACM0)")
    b.add_argument("--baud", type=int, default=921600, help="HITL serial baud rate (default 921600)")
    b.add_argument("--faults", default="", metavar="SPEC",
                   help="faults at start: comma list of flow_dropout, range_dropout, motor_failed=N, servo_stuck, "
                        "servo_stuck_deg=X, noise_scale=K")
    lg = b.add_mutually_exclusive_group()
    lg.add_argument("--log", metavar="FILE",
                    help="ground-truth CSV of each session (session k > 1: FILE_k; default: "
                         "sitl-groundtruth-<UTC time>.csv in --out)")
    lg.add_argument("--no-log", action="store_true", help="do not write a ground-truth log")
    b.add_argument("--out", metavar="DIR", default=None,
                   help="run folder for the ground-truth CSV when --log names no file (default: the current folder)")
    b.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    act = b.add_mutually_exclusive_group()
    act.add_argument("--px4-params", metavar="FILE",
                     help="take the channel map, tilt and THR_MDL_FAC from this PX4 parameter file (QGC .params "
                          "or 'param set' lines): the file you load into PX4")
    act.add_argument("--actuators", choices=("px4-14001", "toolkit"), default="px4-14001",
                     help="actuator preset: px4-14001 = PX4's stock tricopter (channels 0-2 motors, 3 servo, "
                          "tilt -45..45 deg towards 90, THR_MDL_FAC 0; default); toolkit = the values "
                          "'tricopter-gcs generate' writes for this vehicle")
    b.add_argument("--gps", action="store_true", help="also send HIL_GPS (off by default: indoor flight)")
    b.add_argument("--wind", default="0,0,0", metavar="N,E,D", help="steady wind in NED m/s (acts through --drag)")
    b.add_argument("--drag", type=float, default=0.0, metavar="N_PER_M_S", help="linear drag coefficient (N per m/s)")
    b.add_argument("--timeout-s", type=float, default=2.0,
                   help="warn when no HIL_ACTUATOR_CONTROLS arrives for this long (default 2)")
    b.add_argument("--sessions", type=int, default=None, help="exit after this many autopilot sessions")
    b.add_argument("--accept-timeout-s", type=float, default=None,
                   help="exit if no autopilot connects within this time (default: wait)")
    b.add_argument("--control-port", type=int, default=None, metavar="UDP_PORT",
                   help="open a UDP control channel on HOST:UDP_PORT for 'tricopter-gcs sitl fault' (default: off)")
    add_json_option(b)
    b.set_defaults(func=run_bridge)


def _register_fault(sitl_sub: Any) -> None:
    f = sitl_sub.add_parser(
        "fault",
        help="change the faults of a running bridge (its --control-port), or ask its status",
        description="Send a fault spec to a running 'sitl bridge --control-port PORT' and print its reply. "
                    "SPEC: comma list of flow_dropout[=false], range_dropout[=false], motor_failed=1..3|none, "
                    "servo_stuck[=false], servo_stuck_deg=X, noise_scale=K, none (clear all); or 'status'.",
    )
    f.add_argument("spec", metavar="SPEC", help="fault spec, or 'status'")
    f.add_argument("--control-port", type=int, required=True, metavar="UDP_PORT")
    f.add_argument("--host", default="127.0.0.1")
    f.add_argument("--timeout-s", type=float, default=2.0, help="wait this long for the reply (default 2)")
    add_json_option(f)
    f.set_defaults(func=run_fault)


def _register_reboot(sitl_sub: Any) -> None:
    r = sitl_sub.add_parser(
        "reboot",
        help="power-cycle the PX4 of a running 'sitl up --autopilot px4' (as unplugging a Pixhawk)",
        description="Ask the 'sitl up --autopilot px4' loop of --instance to restart PX4 and the bridge, keeping "
                    "PX4's stored parameters, and wait until PX4 is ready to arm again. PX4 SITL refuses a reboot "
                    "over MAVLink (its POSIX build has no board reset), so 'params push --reboot' cannot do it. "
                    "Where no PX4 loop runs on the instance (the reference vehicle), the autopilot is rebooted over "
                    "MAVLink on udpin:127.0.0.1:14550+N. "
                    "Refused, with nothing changed, while the vehicle is armed or while a ground tool listens on "
                    "the instance's UDP 14550+N. Flight logs of the boot before are kept.",
    )
    r.add_argument("--instance", type=int, default=0, help="the loop's instance N (default 0)")
    r.add_argument("--timeout-s", type=float, default=300.0,
                   help="wait this long for PX4 to be ready again (default 300)")
    add_json_option(r)
    r.set_defaults(func=run_reboot)


def run_reboot(args: argparse.Namespace) -> int:
    import time

    from sitl_bridge.supervisor import NoLoopError, request

    if not 0 <= args.instance <= 100:
        raise InputError(f"--instance {args.instance}: expected 0..100 for PX4")
    t0 = time.monotonic()

    def _progress(text: str) -> None:
        sys.stderr.write(f"sitl reboot: {text}\n")
        sys.stderr.flush()

    _progress(f"asking the loop of instance {args.instance} to power-cycle PX4")
    try:
        reply = request(args.instance, "reboot", args.timeout_s, _progress)
    except NoLoopError:
        return _reboot_over_mavlink(args, _progress, t0)
    rep = reply.get("report") or {}
    if getattr(args, "json", False):
        emit_json(rep)
    else:
        sys.stdout.write(f"sitl reboot: PX4 ready again (boot {rep.get('boots')}, pid {rep.get('px4_pid')}) after "
                         f"{time.monotonic() - t0:.1f} s; stored parameters checked "
                         f"({(rep.get('verify_push') or {}).get('status', '?')})\n")
    return 0


def _reboot_over_mavlink(args: argparse.Namespace, progress: Any, t0: float) -> int:
    """No PX4 loop on the instance: reboot its autopilot (the reference vehicle) with
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN on the ground link and wait for it to come back."""
    import time

    from sitl_bridge.px4_process import gcs_url
    from tricopter_gcs.link.commands import reboot_and_wait
    from tricopter_gcs.link.connection import open_link

    url = gcs_url(args.instance)
    progress(f"no PX4 loop there: rebooting the autopilot on {url} over MAVLink")
    link = open_link(url, heartbeat_timeout_s=min(10.0, args.timeout_s))
    try:
        back_s = reboot_and_wait(link)
    finally:
        link.close()
    if getattr(args, "json", False):
        emit_json({"instance": args.instance, "over": "mavlink", "url": url, "back_after_s": round(back_s, 2)})
    else:
        sys.stdout.write(f"sitl reboot: the autopilot on {url} rebooted over MAVLink and is back after "
                         f"{time.monotonic() - t0:.1f} s\n")
    return 0


def run_fault(args: argparse.Namespace) -> int:
    import json
    import select
    import socket

    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        u.sendto(args.spec.encode("utf-8"), (args.host, args.control_port))
        r, _, _ = select.select([u], [], [], args.timeout_s)
        if not r:
            raise LinkError(f"no reply from the bridge's control channel udp {args.host}:{args.control_port} within "
                            f"{args.timeout_s:g} s: is 'tricopter-gcs sitl bridge --control-port {args.control_port}' running?")
        data, _ = u.recvfrom(65536)
    except ConnectionRefusedError:
        raise LinkError(f"udp {args.host}:{args.control_port} refused: no bridge control channel there") from None
    finally:
        u.close()
    reply = json.loads(data.decode("utf-8"))
    if not reply.get("ok"):
        raise InputError(f"bridge refused {args.spec!r}: {reply.get('error')}")
    if getattr(args, "json", False):
        emit_json(reply)
    else:
        active = {k: v for k, v in reply["faults"].items() if v not in (False, None) and not (k == "noise_scale" and v == 1.0)}
        txt = ", ".join(f"{k}={v}" if v is not True else k for k, v in active.items()) or "none"
        sys.stdout.write(f"faults: {txt}; session {reply['sessions']} {'connected' if reply['connected'] else 'idle'}, "
                         f"{reply['sim_time_s']:.2f} s simulated, "
                         f"{reply.get('state') or ('landed' if reply['landed'] else 'flying')}"
                         + (f" (tilt {reply['tilt_deg']:.0f} deg)" if reply.get("state") == "upset" else "") + "\n")
    return 0


def _parse_speed(args: argparse.Namespace) -> float | None:
    return 1.0 if args.realtime else sitl_up.parse_speed(args.speed)


def _parse_vec3(text: str, opt: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"{opt} {text!r}: expected three numbers N,E,D") from None
    if len(parts) != 3 or not all(math.isfinite(x) for x in parts):
        raise InputError(f"{opt} {text!r}: expected three finite numbers N,E,D")
    return parts  # type: ignore[return-value]


def build_bridge_config(args: argparse.Namespace, vehicle: Any):
    """The BridgeConfig for parsed ``sitl bridge`` arguments (InputError on bad values)."""
    from dataclasses import replace

    from sitl_bridge.bridge_config import BridgeConfig, parse_faults
    from sitl_bridge.actuators import ActuatorMapConfig
    from sitl_bridge.plant import PlantConfig
    from sitl_bridge.sensors import SensorConfig
    from sitl_bridge.truth_log import default_log_path

    speed = _parse_speed(args)
    log_path = None if args.no_log else args.log
    if log_path is None and not args.no_log:
        log_path = str(default_log_path(args.out or "."))
    try:
        faults = parse_faults(args.faults or "")
    except ValueError as exc:
        raise InputError(f"--faults {args.faults!r}: {exc}") from None
    if args.px4_params:
        from tricopter_gcs.io import read_text
        from tricopter_gcs.px4.param_file import parse_param_text

        params, _ = parse_param_text(read_text(args.px4_params), source=args.px4_params)
        values = {name: p.value for name, p in params.items()}
        try:
            amap = ActuatorMapConfig.from_px4_params(values, prefix=("HIL_ACT", "PWM_MAIN") if args.serial else "PWM_MAIN")
        except ValueError as exc:
            raise InputError(f"{args.px4_params}: {exc}") from None
    elif args.actuators == "toolkit":
        amap = ActuatorMapConfig.for_toolkit_params(vehicle)
    else:
        amap = ActuatorMapConfig()
    if not (math.isfinite(args.drag) and args.drag >= 0):
        raise InputError(f"--drag {args.drag}: expected a number >= 0 (N per m/s)")
    if args.sessions is not None and args.sessions < 1:
        raise InputError(f"--sessions {args.sessions}: expected >= 1")
    plant = PlantConfig(actuators=amap, linear_drag_n_per_m_s=args.drag, wind_ned_m_s=_parse_vec3(args.wind, "--wind"))
    sensors = replace(SensorConfig(), gps_enabled=bool(args.gps))
    try:
        return BridgeConfig(
            host=args.host, port=args.port, instance=args.instance, speed=speed, serial_device=args.serial,
            baud=args.baud, actuator_timeout_s=args.timeout_s, max_sessions=args.sessions,
            accept_timeout_s=args.accept_timeout_s, seed=args.seed, log_path=log_path, faults=faults,
            plant=plant, sensors=sensors, control_port=args.control_port,
        ).validate()
    except ValueError as exc:
        raise InputError(str(exc)) from None


def run_bridge(args: argparse.Namespace) -> int:
    from sitl_bridge.bridge import Bridge
    from tricopter_gcs.io import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    config = build_bridge_config(args, vehicle)
    # session and lockstep lines (connected, first reply, disconnect) at the default verbosity, not only with -v
    logging.getLogger("sitl_bridge.bridge").setLevel(logging.INFO)
    bridge = Bridge(vehicle, config)
    amap = config.plant.actuators
    if not config.serial_device:
        try:
            port = bridge.listen()
        except OSError as exc:
            raise LinkError(f"cannot listen on tcp {config.host}:{config.listen_port}: {exc.strerror}") from None
        where = f"tcp {config.host}:{port}"
    else:
        where = f"serial {config.serial_device} at {config.baud} baud (HITL, real time)"
    if config.control_port is not None:
        try:
            cport = bridge.open_control()
        except OSError as exc:
            raise LinkError(f"cannot open the control channel udp {config.host}:{config.control_port}: {exc.strerror}") from None
        where += f" (control: udp {config.host}:{cport})"
    mode = "lockstep, as fast as possible" if config.speed is None else f"lockstep, {config.speed:g}x real time"
    sys.stderr.write(
        f"sitl bridge: {where}{'' if config.serial_device else ', ' + mode}; vehicle '{vehicle.name}'; motors on channels "
        f"{','.join(map(str, amap.motor_channels))}, tilt servo on channel {amap.servo_channel} "
        f"(tilt {amap.tilt_min_deg:g}..{amap.tilt_max_deg:g} deg towards {amap.tilt_direction_deg:g}); Ctrl-C to stop\n"
    )
    sys.stderr.flush()
    handle = bridge.run_in_thread()

    def _term(_signum, _frame):  # SIGTERM stops like Ctrl-C: the session ends and its log is renamed into place
        raise KeyboardInterrupt

    # SIGINT too, explicitly: a process started as a script's background job (`cmd &`) inherits SIGINT ignored,
    # and Python then installs no KeyboardInterrupt for it
    old_term, old_int = signal.signal(signal.SIGTERM, _term), signal.signal(signal.SIGINT, _term)
    try:
        while handle.is_alive():
            handle.join(0.5)
    except KeyboardInterrupt:
        sys.stderr.write("sitl bridge: stopping\n")
        handle.stop()
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    stats = bridge.stats()
    cost = stats.cost_summary()
    summary = {
        "sessions": stats.sessions,
        "steps": stats.steps,
        "freewheel_steps": stats.freewheel_steps,
        "sim_time_s": round(stats.sim_time_s, 6),
        "actuator_messages": stats.actuator_messages,
        "bad_frames": stats.bad_frames,
        "unknown_messages": stats.unknown_messages,
        "timeouts": stats.timeouts,
        "log_files": stats.log_files,
        "cost_us": {k: (round(v, 1) if isinstance(v, float) else v) for k, v in cost.items()},
        "last_warning": stats.last_warning,
    }
    if handle.error is not None:
        raise LinkError(f"sitl bridge failed: {handle.error}")
    if getattr(args, "json", False):
        emit_json(summary)
    else:
        c = summary["cost_us"]
        cost_txt = f", bridge cost {c['mean_us']:.0f} us/step (p99 {c['p99_us']:.0f})" if c.get("n") else ""
        sys.stdout.write(
            f"sitl bridge: {stats.sessions} session(s), {stats.steps} lockstep steps, {stats.sim_time_s:.2f} s simulated, "
            f"{stats.bad_frames} bad frames, {stats.unknown_messages} unknown messages, {stats.timeouts} timeouts"
            f"{cost_txt}\n"
        )
        for f in stats.log_files:
            sys.stdout.write(f"ground truth: {f}\n")
    if stats.sessions == 0 and config.accept_timeout_s is not None and stats.last_warning:
        # the accept time-out ran out (its warning says so); stopped by a signal before a session is no error
        sys.stderr.write(f"tricopter-gcs: error: {stats.last_warning}\n")
        return LinkError.exit_code
    return 0
