"""`tricopter-gcs params pull | diff | push`: PX4 parameters over MAVLink, verified and reversible.

Exit codes: 0 done, 1 verification failed (and rolled back), 2 bad input (or vehicle armed), 3 no vehicle
or link lost. Progress bars go to stderr, results to stdout (``--json``: one JSON object).
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import logging
import shlex
import signal
import sys
from pathlib import Path
from typing import Any, Callable

from tricopter_gcs.cli.main import add_json_option, emit_json
from tricopter_gcs.errors import InputError, LinkError, VerificationError
from tricopter_gcs.px4.params import HARDWARE_ONLY_WHY, is_hardware_only

__all__ = ["register", "run"]

log = logging.getLogger(__name__)

VEHICLE = "vehicle"


def _add_link_options(p: argparse.ArgumentParser) -> None:
    from tricopter_gcs.cli.urls import add_url_options
    from tricopter_gcs.link.url import DEFAULT_URL

    add_url_options(p, DEFAULT_URL, forward=True)
    p.add_argument("--target-system", type=int, default=None, metavar="ID",
                   help="vehicle system id (default: the first autopilot heard)")
    p.add_argument("--target-component", type=int, default=None, metavar="ID",
                   help="vehicle component id (default: the autopilot's)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (32 bytes or 64 hex characters)")
    p.add_argument("--heartbeat-timeout-s", type=float, default=5.0, metavar="S",
                   help="how long to wait for the vehicle's heartbeat (default 5)")
    p.add_argument("--link-timeout-s", type=float, default=5.0, metavar="S",
                   help="the link counts as lost after this long without any message (default 5)")
    add_json_option(p)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("params", help="pull, diff, push, show and set PX4 parameters over MAVLink",
                              description="PX4 parameters over MAVLink: pull to a QGC .params file, diff files "
                                          "or the vehicle, push a file as a verified, reversible transaction.")
    sub = p.add_subparsers(dest="params_command", metavar="ACTION", required=True)

    pp = sub.add_parser("pull", help="download every parameter to a QGC .params file")
    pp.add_argument("-o", "--output", default=None, metavar="FILE",
                    help="write the .params file here (default: stdout)")
    _add_link_options(pp)
    pp.set_defaults(func=run)

    pd = sub.add_parser("diff", help="compare two parameter sets (files or the word 'vehicle')")
    pd.add_argument("a", metavar="A", help="a .params / NSH file, or 'vehicle'")
    pd.add_argument("b", metavar="B", help="a .params / NSH file, or 'vehicle'")
    pd.add_argument("--changed-only", action="store_true",
                    help="list only names in both sides whose values differ, plus names only in the file (with "
                         "'vehicle' on one side; two files: names only in B), not the vehicle's other parameters")
    _add_link_options(pd)
    pd.set_defaults(func=run)

    pu = sub.add_parser("push", help="upload a parameter file: plan, backup, apply, verify, roll back on failure")
    pu.add_argument("file", metavar="FILE", help="QGC .params file or PX4 NSH script (param set NAME VALUE)")
    pu.add_argument("--dry-run", action="store_true", help="show the plan, change nothing")
    pu.add_argument("--force", action="store_true", help="push even while the vehicle is armed")
    pu.add_argument("--reboot", action="store_true",
                    help="reboot the vehicle when a changed parameter needs it, wait for it and verify again")
    pu.add_argument("--backup-dir", default=None, metavar="DIR",
                    help="where the backup .params file goes (default: beside FILE)")
    pu.add_argument("--skip-unknown", action="store_true",
                    help="push the rest when the file names parameters that are neither on the vehicle nor known "
                         "PX4 parameters (default: list them, send nothing, exit 1)")
    pu.add_argument("--rollback-timeout-s", type=float, default=30.0, metavar="S",
                    help="a rollback (after a failure, a lost link or Ctrl-C) keeps trying until the vehicle has "
                         "said nothing for this long (default 30)")
    _add_link_options(pu)
    pu.set_defaults(func=run)

    from tricopter_gcs.cli import params_verbs  # show, set

    params_verbs.register(sub, _add_link_options)


# --------------------------------------------------------------------------------------------------------


def _read_param_file(path: str):
    from tricopter_gcs.io import read_text
    from tricopter_gcs.px4.param_file import parse_param_text

    return parse_param_text(read_text(path), str(Path(path)))


def _open(args: argparse.Namespace):
    from tricopter_gcs.cli.urls import open_vehicle, resolve_url

    return open_vehicle(resolve_url(args), forwards=args.forward, signing_key_file=args.signing_key,
                        target_system=args.target_system, target_component=args.target_component,
                        heartbeat_timeout_s=args.heartbeat_timeout_s)


class _Bars:
    """tqdm bars on stderr, one per phase (shown only on a terminal)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.bars: dict[str, Any] = {}
        if enabled:  # imported here, before the link is busy: not inside the first progress call of a stream
            from tqdm import tqdm

            self._tqdm = tqdm

    def __call__(self, phase: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        bar = self.bars.get(phase)
        if bar is None:
            bar = self.bars[phase] = self._tqdm(total=total, desc=f"{phase:<8}", unit="param", file=sys.stderr,
                                                disable=None, leave=True)
        if total and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)  # redraws at most every tqdm mininterval

    def close(self) -> None:
        for b in self.bars.values():
            b.close()
        self.bars.clear()


def _opts(args: argparse.Namespace):
    from tricopter_gcs.link.param_options import ProtocolOptions

    if args.link_timeout_s <= 0:
        raise InputError(f"--link-timeout-s {args.link_timeout_s}: must be positive")
    rollback_s = getattr(args, "rollback_timeout_s", None)
    if rollback_s is not None and rollback_s <= 0:
        raise InputError(f"--rollback-timeout-s {rollback_s}: must be positive")
    if rollback_s is None:
        return ProtocolOptions(link_timeout_s=args.link_timeout_s)
    return ProtocolOptions(link_timeout_s=args.link_timeout_s, rollback_link_timeout_s=rollback_s)


def _header_for(info: Any):
    from tricopter_gcs.link.vehicle_info import vehicle_type_name
    from tricopter_gcs.px4.param_file import QgcHeader

    return QgcHeader(vehicle_id=info.system_id, component_id=info.component_id,
                     stack="PX4 Pro" if info.autopilot == 12 else f"autopilot {info.autopilot}",
                     vehicle_type=vehicle_type_name(info.vehicle_type), version=info.version_string or "unknown",
                     git_revision="unknown")


def _reboot_predicate(version: str | None) -> tuple[Callable[[str], bool], str | None,
                                                     Callable[[str], bool] | None]:
    """Which parameters need a reboot, and which names PX4 knows, from the project's PX4 metadata table
    (lazy import; without it no name is called unknown)."""
    try:
        from tricopter_gcs.px4.metadata import param_table_for
    except ImportError:
        return ((lambda _n: False), "PX4 metadata table unavailable: cannot tell which parameters need a reboot",
                None)
    table, note = param_table_for(version)
    return (lambda n: bool(n in table and table[n].reboot_required)), note, (lambda n: n in table)


def _fmt(v: Any) -> str:
    from tricopter_gcs.px4.param_file import format_float32

    return str(v) if isinstance(v, int) else format_float32(v)


def run(args: argparse.Namespace) -> int:
    cmd = args.params_command
    if cmd == "pull":
        return _pull(args)
    if cmd == "diff":
        return _diff(args)
    return _push(args)


# -- pull ------------------------------------------------------------------------------------------------
def _pull_vehicle(args: argparse.Namespace, also_names: Any = ()):
    """(vehicle info, pull report, parameters) of the vehicle at ``--url``, with a progress bar. PX4 lists only
    its active parameters; ``also_names`` missing from the list are read by name as well (the push's plan does
    the same), so that ``diff vehicle FILE`` and ``push --dry-run`` agree. The third item also holds those."""
    from tricopter_gcs.link.param_pull import pull, read_params
    from tricopter_gcs.link.vehicle_info import vehicle_info

    bars = _Bars()
    with _open(args) as link:
        info = vehicle_info(link)
        try:
            rep = pull(link, _opts(args), progress=bars)
        finally:
            bars.close()
        params = rep.params
        extra = [n for n in also_names if n not in rep.params]
        if extra:
            found, _ = read_params(link, extra, _opts(args), probe=True, what="unlisted names")
            params = params.updated(found.values())
    return info, rep, params


def _pull(args: argparse.Namespace) -> int:
    from tricopter_gcs.io import write_text_atomic
    from tricopter_gcs.px4.param_file import format_qgc_params

    if args.output:
        from tricopter_gcs.io import check_output_file

        check_output_file(args.output, "-o")  # before the download
    info, rep, _ = _pull_vehicle(args)
    text = format_qgc_params(rep.params, _header_for(info))
    if args.output:
        write_text_atomic(args.output, text)
    if args.json:
        out = {"command": "params pull", "vehicle": info.to_dict(), "pull": rep.to_dict(),
               "n_params": len(rep.params), "output": args.output}
        if not args.output:
            out["params"] = {p.name: {"value": p.value, "type": p.type.name} for p in rep.params.sorted()}
        emit_json(out)
    elif args.output:
        sys.stdout.write(f"{len(rep.params)} parameters from vehicle {info.system_id} "
                         f"(PX4 {info.version_string or 'unknown version'}) in {rep.duration_s:.2f} s "
                         f"({rep.n_rerequested} re-requested) -> {args.output}\n")
    else:
        sys.stdout.write(text)
    return 0


# -- diff ------------------------------------------------------------------------------------------------
def _diff(args: argparse.Namespace) -> int:
    from tricopter_gcs.px4.params import diff

    sides: dict[str, Any] = {}
    headers: dict[str, Any] = {}
    for key in ("a", "b"):
        spec = getattr(args, key)
        if spec != VEHICLE:
            sides[key], headers[key] = _read_param_file(spec)
    vehicle_hdr = None
    unlisted: list[str] = []
    if VEHICLE in (args.a, args.b):
        file_names = [n for s in sides.values() for n in s]
        info, rep, params = _pull_vehicle(args, also_names=file_names)
        unlisted = sorted(n for n in params if n not in rep.params)
        vehicle_hdr = _header_for(info)
        for key in ("a", "b"):
            if getattr(args, key) == VEHICLE:
                sides[key], headers[key] = params, vehicle_hdr
    d = diff(sides["a"], sides["b"], vehicle_side="a" if args.a == VEHICLE else "b" if args.b == VEHICLE else None)
    warnings = _header_warnings(args.a, args.b, sides, headers)
    if unlisted:
        warnings.append(f"{len(unlisted)} parameter(s) are not in the vehicle's list but answer by name (PX4 lists "
                        f"only active parameters; they become active with the file's values): {', '.join(unlisted[:8])}")
    if d.converted:
        warnings.append(f"{len(d.converted)} parameter(s) have another type in one side and were compared after a "
                        f"lossless conversion, as a push converts them: {', '.join(d.converted[:8])}")
    if getattr(args, "changed_only", False):
        d = _changed_only(d, args)
    for w in warnings:
        sys.stderr.write(f"warning: {w}\n")
    if args.json:
        emit_json({"command": "params diff", "a": args.a, "b": args.b, **d.to_dict(), "converted": list(d.converted),
                   "unlisted_read_by_name": unlisted, "warnings": warnings})
        return 0
    out = sys.stdout
    for pa, pb in d.changed:
        out.write(f"changed        {pa.name:<16} {_fmt(pa.value)} -> {_fmt(pb.value)}\n")
    for pa, pb in d.type_mismatch:
        out.write(f"type mismatch  {pa.name:<16} {pa.type.name} {_fmt(pa.value)} / {pb.type.name} {_fmt(pb.value)}\n")
    for p in d.only_in_a:
        out.write(f"only in A      {p.name:<16} {_fmt(p.value)}\n")
    for p in d.only_in_b:
        out.write(f"only in B      {p.name:<16} {_fmt(p.value)}\n")
    out.write(f"{len(d.changed)} changed, {len(d.only_in_a)} only in A ({args.a}), {len(d.only_in_b)} only in B "
              f"({args.b}), {len(d.type_mismatch)} type mismatch, {d.n_equal} equal\n")
    return 0


def _changed_only(d: Any, args: argparse.Namespace) -> Any:
    """``d`` without the names only the vehicle has (or, for two files, only A has): what a push of the file
    would change or add. The equal count stays."""
    from dataclasses import replace

    keep_a = args.b == VEHICLE  # A is the file when B is the vehicle
    return replace(d, only_in_a=d.only_in_a if keep_a else (), only_in_b=() if keep_a else d.only_in_b)


def _header_warnings(a: str, b: str, sides: dict, headers: dict) -> list[str]:
    out = []
    ha, hb = headers.get("a"), headers.get("b")
    if ha is not None and hb is not None:
        if ha.vehicle_id != hb.vehicle_id:
            out.append(f"{a} is for vehicle {ha.vehicle_id}, {b} for vehicle {hb.vehicle_id}")
        if ha.vehicle_type and hb.vehicle_type and ha.vehicle_type != hb.vehicle_type:
            out.append(f"{a} is for a {ha.vehicle_type}, {b} for a {hb.vehicle_type}")
    sa, sb = sides["a"].get("SYS_AUTOSTART"), sides["b"].get("SYS_AUTOSTART")
    if sa is not None and sb is not None and sa.value != sb.value:
        out.append(f"different airframes: SYS_AUTOSTART {sa.value} in {a}, {sb.value} in {b}")
    return out


# -- push ------------------------------------------------------------------------------------------------
def _push(args: argparse.Namespace) -> int:
    desired, file_hdr = _read_param_file(args.file)  # bad input: exit 2 before anything is sent
    backup_dir = Path(args.backup_dir) if args.backup_dir else Path(args.file).resolve().parent
    return push_transaction(args, lambda _link: desired, args.file, file_hdr, backup_dir)


def push_transaction(args: argparse.Namespace, make_desired: Callable[[Any], Any], label: str, file_hdr: Any,
                     backup_dir: Path) -> int:
    """The verified push of ``make_desired(link)`` (a ParamSet, built on the open link): backup, apply, verify,
    roll back on failure, SIGINT/SIGTERM included. ``params push FILE`` and ``params set NAME VALUE`` both go
    through here."""
    signals: list[str] = []
    with _catch_signals(signals):
        try:
            return _push_signals(args, signals, make_desired, label, file_hdr, backup_dir)
        except _Stopped as exc:
            sys.stderr.write(f"tricopter-gcs: error: {' '.join(str(exc).split())}\n")
            return exc.exit_code


def _push_signals(args: argparse.Namespace, signals: list[str], make_desired: Callable[[Any], Any], label: str,
                  file_hdr: Any, backup_dir: Path) -> int:
    from dataclasses import replace

    from tricopter_gcs.io import write_text_atomic
    from tricopter_gcs.link.param_options import Interrupted
    from tricopter_gcs.link.param_push import push
    from tricopter_gcs.link.vehicle_info import vehicle_info
    from tricopter_gcs.px4.param_file import format_qgc_params

    warnings: list[str] = []
    if file_hdr is not None and file_hdr.other_components:
        comps = ", ".join(str(c) for c in file_hdr.other_components)
        warnings.append(f"{label}: rows for component(s) {comps} are not pushed (autopilot component only)")
    bars = _Bars()
    with _open(args) as link:
        info = vehicle_info(link)
        desired = make_desired(link)
        if file_hdr is not None and file_hdr.vehicle_id != info.system_id:
            warnings.append(f"{label} was written for vehicle {file_hdr.vehicle_id}; connected to vehicle "
                            f"{info.system_id}")
        reboot_pred, note, known = _reboot_predicate(info.px4_version)
        if note:
            warnings.append(note)
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        backup_path = backup_dir / f"params-backup-vehicle{info.system_id}-{stamp}.params"
        header = _header_for(info)

        written: list[str] = []

        def write_backup(values: Any) -> str:
            write_text_atomic(backup_path, format_qgc_params(values, header))
            written.append(str(backup_path))
            return str(backup_path)

        try:
            rep = push(link, desired, backup=write_backup, force=args.force, dry_run=args.dry_run,
                       reboot=args.reboot, reboot_required=reboot_pred,
                       opts=replace(_opts(args), cancel=lambda: tuple(signals)), progress=bars,
                       known_name=known, skip_unknown=getattr(args, "skip_unknown", False))
        except Interrupted as exc:
            raise _Stopped(_signal_exit(exc.reason), f"interrupted ({exc.reason}) before any parameter was "
                                                     "set: the vehicle is unchanged") from None
        except LinkError as exc:
            if not written:
                raise LinkError(f"{exc}; no parameter was set: the vehicle is unchanged") from None
            raise LinkError(f"{exc}; the vehicle may be partly changed: restore it with "
                            f"{_restore_command(written[-1], args)}") from None
        finally:
            bars.close()
    warnings.extend(rep.warnings)
    for w in warnings:
        sys.stderr.write(f"warning: {w}\n")
    if args.json:
        emit_json({"command": getattr(args, "json_command", "params push"), "file": label, "vehicle": info.to_dict(),
                   **rep.to_dict(), "warnings": warnings})
    else:
        _print_push(rep, args)
    _verdict(rep, args)
    return 0


def _verdict(rep: Any, args: argparse.Namespace) -> None:
    """The last line and exit code of a push that did not end "done": raises unless it did."""
    if rep.status not in ("rolled_back", "rollback_failed", "rollback_abandoned"):
        return
    if rep.interrupted:
        cause = f"interrupted ({rep.interrupted}) during {rep.interrupted_phase}"
    elif rep.link_lost:
        cause = f"{rep.link_lost} (during {rep.interrupted_phase})"
    else:
        cause = f"verification failed for {', '.join(rep.failed[:8])}"
    restore = _restore_command(rep.backup, args)
    if rep.status == "rolled_back":
        msg = f"{cause}; rolled back to the backup {rep.backup} (vehicle verified unchanged)"
    elif rep.status == "rollback_abandoned":
        msg = (f"{cause}; ROLLBACK ABANDONED ({rep.rollback_stopped}): the vehicle may be partly changed; "
               f"restore it with {restore}")
    else:
        why = f" ({rep.rollback_stopped})" if rep.rollback_stopped else ""
        differs = "may differ" if rep.rollback_stopped else "differs"
        msg = (f"{cause} and the ROLLBACK FAILED for {', '.join(rep.rollback.failed[:8])}{why}: the vehicle "
               f"{differs} from the backup {rep.backup}; restore it with {restore}")
    if rep.interrupted:
        raise _Stopped(_signal_exit(rep.interrupted), msg)
    if rep.link_lost and rep.status != "rolled_back":
        raise LinkError(msg)
    raise VerificationError(msg)


class _Stopped(RuntimeError):
    """A push stopped by a signal: its one-line verdict and the signal's exit code (128 + signal number)."""

    def __init__(self, exit_code: int, msg: str) -> None:
        super().__init__(msg)
        self.exit_code = exit_code


def _signal_exit(name: str) -> int:
    try:
        return 128 + int(signal.Signals[name])
    except KeyError:
        return 130


def _restore_command(backup: Any, args: argparse.Namespace) -> str:
    """The exact command that pushes the backup back over the same link."""
    from tricopter_gcs.link.url import DEFAULT_URL

    from tricopter_gcs.cli.urls import resolve_url

    url = getattr(args, "url", None) or (resolve_url(args) if hasattr(args, "_default_url") else DEFAULT_URL)
    cmd = ["tricopter-gcs", "params", "push", str(backup), "--url", url]
    for opt, key in (("--target-system", "target_system"), ("--target-component", "target_component"),
                     ("--signing-key", "signing_key")):
        if getattr(args, key, None) is not None:
            cmd += [opt, str(getattr(args, key))]
    return "'" + " ".join(shlex.quote(c) for c in cmd) + "'"


@contextlib.contextmanager
def _catch_signals(signals: list[str]):
    """SIGINT and SIGTERM append their name to ``signals`` instead of stopping the process: the push checks
    the list while it waits and rolls back (see ``ProtocolOptions.cancel``)."""
    def handler(signum: int, _frame: Any) -> None:
        name = signal.Signals(signum).name
        signals.append(name)
        sys.stderr.write(f"\n{name}: stopping the push (a rollback follows; another Ctrl-C abandons it)\n"
                         if len(signals) == 1 else f"\n{name} again: abandoning the rollback\n")

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)




def _print_push(rep: Any, args: argparse.Namespace) -> None:
    out = sys.stdout
    plan = rep.plan
    if rep.status in ("dry_run", "nothing_to_do") or args.dry_run:
        for c in plan.changes:
            flag = "  (reboot)" if c.reboot_required else ""
            out.write(f"set   {c.name:<16} {_fmt(c.current)} -> {_fmt(c.target)}{flag}\n")
        for p in plan.not_on_vehicle:
            why = HARDWARE_ONLY_WHY if is_hardware_only(p.name) else "not on the vehicle (may appear after other changes)"
            out.write(f"skip  {p.name:<16} {why}\n")
    if rep.status == "dry_run":
        out.write(f"dry run: {len(plan.changes)} to change, {len(plan.unchanged)} already equal, "
                  f"{len(plan.not_on_vehicle)} not on the vehicle; nothing sent\n")
        return
    if rep.status == "nothing_to_do":
        out.write(f"nothing to do: {len(plan.unchanged)} parameters already equal\n")
        return
    if rep.status == "done":
        out.write(f"pushed and verified {len(rep.verified)} parameters in {rep.duration_s:.2f} s "
                  f"({rep.n_sets_sent} sets, {rep.n_retries} retries, {len(rep.stages)} stage(s)); "
                  f"backup: {rep.backup}\n")
        if rep.appeared:
            out.write(f"appeared after earlier changes and pushed: {', '.join(rep.appeared)}\n")
        hw = [n for n in rep.unknown if is_hardware_only(n)]
        other = [n for n in rep.unknown if not is_hardware_only(n)]
        if hw:
            out.write(f"{HARDWARE_ONLY_WHY}, not set: {', '.join(hw)}\n")
        if other:
            out.write(f"not on the vehicle, not set: {', '.join(other)}\n")
        if rep.reboot_required:
            if rep.rebooted:
                out.write(f"rebooted; {len(rep.reboot_required)} reboot parameter(s) verified after the reboot\n")
            else:
                out.write(f"reboot required for: {', '.join(rep.reboot_required)} (use --reboot, or reboot the "
                          "vehicle)\n")
        return
    for n, mm in rep.mismatches.items():
        out.write(f"FAILED {n:<16} target {mm['target']} vehicle {mm['vehicle']}\n")
    rb = rep.rollback
    if rb is not None:
        out.write(f"rollback: {len(rb.restored)} restored, {len(rb.gone)} gone again, {len(rb.failed)} failed\n")
