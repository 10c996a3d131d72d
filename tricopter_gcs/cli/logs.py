"""`tricopter-gcs logs list | download`: the vehicle's flight logs over MAVLink (QGroundControl's Log Download).

``download`` fetches every chunk, re-requests the missing ones, checks the size against the vehicle's list
and writes the file atomically; a progress bar with the rate and time left runs on stderr. A download that
fails half-way (link lost, Ctrl-C) keeps what it has in ``FILE.part``: the same command again asks only for
the rest. Exit codes: 0 done, 1 the bytes did not add up, 2 bad input (no such log), 3 no vehicle or link
lost.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path
from typing import Any

from tricopter_gcs.cli.main import add_json_option, emit_json
from tricopter_gcs.errors import InputError, LinkError

__all__ = ["register", "run"]

ULOG_MAGIC = b"ULog\x01\x12\x35"


def _link_options(p: argparse.ArgumentParser) -> None:
    from tricopter_gcs.cli.urls import add_url_options
    from tricopter_gcs.link.url import DEFAULT_URL

    add_url_options(p, DEFAULT_URL, forward=True)
    p.add_argument("--heartbeat-timeout-s", type=float, default=5.0, metavar="S",
                   help="how long to wait for the vehicle's heartbeat (default 5)")
    add_json_option(p)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("logs", help="list and download the vehicle's flight logs",
                              description="The vehicle's flight logs over the MAVLink log protocol.")
    sub = p.add_subparsers(dest="logs_command", metavar="ACTION", required=True)
    pl = sub.add_parser("list", help="list the logs on the vehicle (id, size, UTC time)")
    _link_options(pl)
    pl.set_defaults(func=run)
    pd = sub.add_parser("download", help="download one log (verified; resumes after a drop)",
                        description="Download log ID (see 'logs list'), or the newest with --latest.")
    which = pd.add_mutually_exclusive_group(required=True)
    which.add_argument("id", metavar="ID", type=int, nargs="?", help="log id from 'logs list'")
    which.add_argument("--latest", action="store_true",
                       help="the newest log (latest time; PX4's ids are not in time order)")
    pd.add_argument("-o", "--output", default=None, metavar="FILE",
                    help="where the log goes (default ./log-<ID>-<UTC time of the log>.ulg)")
    pd.add_argument("--no-resume", action="store_true",
                    help="start again from the first byte even if FILE.part holds an earlier attempt")
    pd.add_argument("--stall-timeout-s", type=float, default=None, metavar="S",
                    help="give up when no new chunk has come for this long (default 20)")
    _link_options(pd)
    pd.set_defaults(func=run)


def _when(e: Any) -> str:
    if not e.time_utc_s:
        return "no time"
    return _dt.datetime.fromtimestamp(e.time_utc_s, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def _open(args: argparse.Namespace):
    from tricopter_gcs.cli.urls import open_vehicle, resolve_url

    if args.heartbeat_timeout_s <= 0:
        raise InputError(f"--heartbeat-timeout-s {args.heartbeat_timeout_s}: must be positive")
    return open_vehicle(resolve_url(args), forwards=args.forward, heartbeat_timeout_s=args.heartbeat_timeout_s)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.link.log_download import list_logs

    if args.logs_command == "download":
        if args.stall_timeout_s is not None and args.stall_timeout_s <= 0:
            raise InputError(f"--stall-timeout-s {args.stall_timeout_s}: must be positive")
        return _download(args)
    with _open(args) as link:
        entries = list_logs(link)
        sysid = link.target_system
    if args.json:
        emit_json({"command": "logs list", "vehicle": sysid,
                   "logs": [{"id": e.id, "size_bytes": e.size_bytes, "time_utc_s": e.time_utc_s} for e in entries]})
        return 0
    w = sys.stdout.write
    if not entries:
        w(f"vehicle {sysid}: no logs\n")
        return 0
    w(f"{'ID':>4}  {'SIZE':>12}  TIME\n")
    for e in entries:
        w(f"{e.id:>4}  {e.size_bytes:>12,}  {_when(e)}\n")
    w(f"{len(entries)} log(s) on vehicle {sysid}; download one with 'tricopter-gcs logs download ID'\n")
    return 0


def _download(args: argparse.Namespace) -> int:
    from tricopter_gcs.link.log_download import STALL_TIMEOUT_S, download_log, list_logs, load_partial, \
        remove_partial

    with _open(args) as link:
        entries = list_logs(link)
        if not entries:
            raise InputError(f"vehicle {link.target_system} has no logs")
        if args.latest:  # by time: PX4's ids follow its directory listing, not the order of the flights
            entry = max(entries, key=lambda e: (e.time_utc_s, e.id))
        else:
            by_id = {e.id: e for e in entries}
            if args.id not in by_id:
                ids = ", ".join(str(e.id) for e in entries[-8:])
                raise InputError(f"log {args.id}: not on vehicle {link.target_system} (its logs: {ids})")
            entry = by_id[args.id]
        stamp = (_dt.datetime.fromtimestamp(entry.time_utc_s, _dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
                 if entry.time_utc_s else "notime")
        out = Path(args.output) if args.output else Path(f"log-{entry.id}-{stamp}.ulg")
        if out.is_dir():
            raise InputError(f"-o {out}: is a folder; give a file name")
        partial = out.with_name(out.name + ".part")
        if args.no_resume:
            remove_partial(partial)
        resumed = load_partial(partial, entry) is not None
        bar = _bar(entry, out, resumed, quiet=args.json)
        try:
            res = download_log(link, entry, out, partial_path=partial, progress=bar,
                               stall_timeout_s=args.stall_timeout_s or STALL_TIMEOUT_S)
        except (LinkError, KeyboardInterrupt) as exc:
            bar.close()
            if not partial.exists():
                raise
            kept = load_partial(partial, entry)
            n = sum(kept[1]) if kept else 0
            why = str(exc) if isinstance(exc, LinkError) else "interrupted"
            raise LinkError(f"{why}; {n} chunks kept in {partial}: the same command again downloads only the "
                            "rest") from None
        finally:
            bar.close()
    head = out.read_bytes()[:len(ULOG_MAGIC)]
    is_ulog = head == ULOG_MAGIC
    if args.json:
        emit_json({"command": "logs download", "id": entry.id, "path": str(res.path), "size_bytes": res.size_bytes,
                   "duration_s": round(res.duration_s, 3), "rate_bytes_s": round(res.rate_bytes_s),
                   "resumed": resumed, "requests": res.requests, "chunks_received": res.chunks_received,
                   "ulog": is_ulog})
    else:
        sys.stdout.write(f"log {entry.id}: {res.size_bytes:,} bytes in {res.duration_s:.1f} s "
                         f"({res.rate_bytes_s / 1e3:.0f} kB/s{', resumed' if resumed else ''}), size verified "
                         f"-> {res.path}\n")
    if not is_ulog:
        sys.stderr.write(f"warning: {res.path} does not start with the ULog header\n")
    return 0


class _bar:
    """tqdm on stderr (bytes, rate, time left) on a terminal; one notice line otherwise."""

    def __init__(self, entry: Any, out: Path, resumed: bool, quiet: bool) -> None:
        self.tq = None
        if quiet:
            return
        verb = "resuming" if resumed else "downloading"
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.tq = tqdm(total=entry.size_bytes, unit="B", unit_scale=True, unit_divisor=1000,
                           desc=f"log {entry.id}", file=sys.stderr, leave=True)
        else:
            sys.stderr.write(f"{verb} log {entry.id} ({entry.size_bytes / 1e6:.1f} MB) to {out}...\n")
            sys.stderr.flush()

    def __call__(self, done: int, total: int) -> None:
        if self.tq is not None:
            self.tq.update(done - self.tq.n)

    def close(self) -> None:
        if self.tq is not None:
            self.tq.close()
