"""`tricopter-gcs params show NAME...` and `params set NAME VALUE...`: single parameters, as in MAVProxy.

``show`` reads the named parameters (``*`` and ``?`` match several: the whole list is pulled then);
``set`` goes through the same verified transaction as ``params push FILE`` (plan, backup file, apply, read
back, roll back on failure): the values are typed as the vehicle has them, and a name the vehicle lacks or a
value its type cannot hold is bad input before anything is sent.
"""
from __future__ import annotations

import argparse
import fnmatch
import sys
from pathlib import Path
from typing import Any, Callable

from tricopter_gcs.cli.main import emit_json
from tricopter_gcs.errors import InputError

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["register", "parse_assignments", "typed_value"]


def register(sub: Any, add_link_options: Callable[[argparse.ArgumentParser], None]) -> None:
    ps = sub.add_parser("show", help="print parameters by name (wildcards * and ? allowed)",
                        description="Print NAME VALUE TYPE of each named parameter of the vehicle. A name with * "
                                    "or ? matches every parameter it fits (the whole list is pulled for it).")
    ps.add_argument("names", metavar="NAME", nargs="+", help="parameter name, e.g. MC_ROLLRATE_P or 'MC_*'")
    add_link_options(ps)
    ps.set_defaults(func=run_show)

    pt = sub.add_parser("set", help="set parameters NAME VALUE ... (verified, with backup and rollback)",
                        description="Set one or more parameters through the same transaction as 'params push': "
                                    "the current values are backed up to a .params file, the new ones written and "
                                    "read back, and everything is rolled back if one does not verify.")
    pt.add_argument("pairs", metavar="NAME VALUE", nargs="+", help="parameter name and value, repeated")
    pt.add_argument("--dry-run", action="store_true", help="show the plan, change nothing")
    pt.add_argument("--force", action="store_true", help="set even while the vehicle is armed")
    pt.add_argument("--reboot", action="store_true",
                    help="reboot the vehicle when a changed parameter needs it, wait for it and verify again")
    pt.add_argument("--backup-dir", default=None, metavar="DIR",
                    help="where the backup .params file goes (default: the current folder)")
    add_link_options(pt)
    pt.set_defaults(func=run_set, json_command="params set")


def _fmt(v: Any) -> str:
    from tricopter_gcs.px4.param_file import format_float32

    return str(v) if isinstance(v, int) else format_float32(v)


# -- show ------------------------------------------------------------------------------------------------
def run_show(args: argparse.Namespace) -> int:
    from tricopter_gcs.cli.params import _open, _opts
    from tricopter_gcs.link.param_pull import pull, read_params
    from tricopter_gcs.px4.params import is_valid_param_name

    patterns = [n for n in args.names if any(c in n for c in "*?[")]
    exact = [n for n in args.names if n not in patterns]
    for n in exact:
        if not is_valid_param_name(n):
            raise InputError(f"{n!r}: not a PX4 parameter name (1-16 characters A-Z a-z 0-9 _)")
    opts = _opts(args)
    with _open(args) as link:
        found: dict[str, Any] = {}
        if patterns:
            listed = pull(link, opts).params
            for pat in patterns:
                for name in sorted(listed):
                    if fnmatch.fnmatchcase(name, pat.upper()) or fnmatch.fnmatchcase(name, pat):
                        found.setdefault(name, listed[name])
        if exact:
            got, _ = read_params(link, [n for n in exact if n not in found], opts, probe=True, what="show")
            found.update(got)
    missing = [n for n in exact if n not in found]
    empty = [p for p in patterns if not any(fnmatch.fnmatchcase(n, p.upper()) or fnmatch.fnmatchcase(n, p)
                                            for n in found)]
    order = [n for n in exact if n in found] + sorted(n for n in found if n not in exact)
    if args.json:
        emit_json({"command": "params show", "params": {n: {"value": found[n].value, "type": found[n].type.name}
                                                         for n in order},
                   "not_on_vehicle": missing, "no_match": empty})
    else:
        for n in order:
            sys.stdout.write(f"{n:<16} {_fmt(found[n].value):>14}  {found[n].type.name}\n")
    if missing or empty:
        what = [f"{n} is not on the vehicle" for n in missing] + [f"no parameter matches {p!r}" for p in empty]
        raise InputError("; ".join(what))
    return 0


# -- set -------------------------------------------------------------------------------------------------
def parse_assignments(pairs: list[str]) -> list[tuple[str, str]]:
    """NAME VALUE NAME VALUE ... -> [(NAME, VALUE text)]; InputError for an odd count, a bad name or a repeat."""
    from tricopter_gcs.px4.params import is_valid_param_name

    if len(pairs) % 2:
        raise InputError(f"params set: {len(pairs)} word(s); expected NAME VALUE pairs (the last name, "
                         f"{pairs[-1]!r}, has no value)")
    out: list[tuple[str, str]] = []
    for name, text in zip(pairs[::2], pairs[1::2]):
        if not is_valid_param_name(name):
            raise InputError(f"{name!r}: not a PX4 parameter name (1-16 characters A-Z a-z 0-9 _)")
        if any(name == n for n, _ in out):
            raise InputError(f"{name}: given twice")
        out.append((name, text))
    return out


def typed_value(name: str, text: str, ptype: Any) -> Any:
    """``text`` as a :class:`PX4Param` of the vehicle's type ``ptype``; InputError when it does not fit."""
    import math

    from tricopter_gcs.px4.params import ParamType, PX4Param

    try:
        v: int | float = int(text, 0) if ptype is ParamType.INT32 else float(text)
    except ValueError:
        want = "an integer" if ptype is ParamType.INT32 else "a number"
        raise InputError(f"{name} {text!r}: expected {want} ({ptype.name} on the vehicle)") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise InputError(f"{name} {text!r}: expected a finite number")
    try:
        return PX4Param(name, v, ptype)
    except ValueError as exc:
        raise InputError(f"{name} {text!r}: {exc}") from None


def run_set(args: argparse.Namespace) -> int:
    from tricopter_gcs.cli.params import _opts, push_transaction
    from tricopter_gcs.link.param_pull import read_params
    from tricopter_gcs.px4.params import ParamSet

    assignments = parse_assignments(args.pairs)  # bad input: exit 2 before connecting
    opts = _opts(args)

    def desired(link: MavLink) -> ParamSet:
        names = [n for n, _ in assignments]
        current, absent = read_params(link, names, opts, probe=True, what="types")
        if absent:
            raise InputError(f"not on the vehicle: {', '.join(absent)}; nothing sent")
        return ParamSet(typed_value(n, t, current[n].type) for n, t in assignments)

    backup_dir = Path(args.backup_dir) if args.backup_dir else Path.cwd()
    label = "command line (" + " ".join(args.pairs) + ")"
    return push_transaction(args, desired, label, None, backup_dir)
