"""`tricopter-gcs`: one command with subcommands. Thin: parse, call the library, format, exit code.

Each subcommand lives in its own module of this package and exposes ``register(subparsers)``, which adds
its parser and sets ``func=run`` where ``run(args) -> int``. Exit codes: 0 done, 1 verification failed
(rolled back), 2 bad input, 3 no vehicle or link lost.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import logging
import math
import sys
from typing import Any, NoReturn, Sequence

from tricopter_gcs.errors import MESSAGE_MAX, MESSAGE_TAIL, InputError, LinkError, VerificationError

__all__ = ["build_parser", "main", "entrypoint", "add_vehicle_option", "add_json_option", "emit_json"]

#: subcommand modules, in the order ``--help`` lists them
COMMAND_MODULES = (
    "simulate",
    "tune",
    "inertia",
    "fit_thrust",
    "vehicle",
    "generate",
    "params",
    "logs",
    "origin",
    "sitl",
    "hover_test",
    "report",
)


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicle",
        default="paper",
        metavar="FILE",
        help="vehicle TOML file (default: the paper's tricopter, built in)",
    )


def add_json_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one machine-readable JSON object on stdout")


def emit_json(obj: Any) -> None:
    """One JSON object on stdout. Always valid JSON: a NaN or infinity (no value, e.g. R^2 of a constant)
    becomes null, and ``allow_nan=False`` guarantees that no bare ``NaN``/``Infinity`` is ever printed."""
    global _json_written
    sys.stdout.write(json.dumps(_finite(obj), indent=2, sort_keys=False, default=_json_default,
                                allow_nan=False) + "\n")
    _json_written = True


#: a command has printed its JSON object (a failed push prints its report, then exits 1 through an error):
#: the error is then not printed as a second object, so stdout stays one JSON document
_json_written = False


def _finite(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if o is None or isinstance(o, (str, int)):
        return o
    try:
        return _finite(_json_default(o))
    except TypeError:
        return o  # json.dumps reports it (its default= raises the same TypeError)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def build_parser() -> argparse.ArgumentParser:
    from tricopter_gcs import __version__

    parser = _Parser(
        prog="tricopter-gcs",
        description="Single-tilt tricopter toolkit for PX4: model, simulation, PX4 configuration, "
        "MAVLink parameters, SITL/HITL bridge.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(f"tricopter_gcs.cli.{name}") is None:
            continue  # a subcommand module not (yet) in this tree
        importlib.import_module(f"tricopter_gcs.cli.{name}").register(sub)
    return parser


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (``tricopter-gcs: error: ...``, exit 2) and, with
    ``--json`` on the command line, also as a JSON object on stdout."""

    def error(self, message: str) -> NoReturn:
        where = self.prog.removeprefix("tricopter-gcs").strip()
        _error_out(f"{where + ': ' if where else ''}{message} (see --help)", 2, "--json" in _ARGV)
        sys.exit(2)


#: the argv of the running main() (argparse errors need to know whether --json was given)
_ARGV: list[str] = []


def main(argv: Sequence[str] | None = None) -> int:
    global _json_written
    _json_written = False  # main runs more than once in one process (tests, scripts)
    _ARGV[:] = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    as_json = bool(getattr(args, "json", False))
    from tricopter_gcs.cli import kernels

    try:
        kernels.before(args)  # one line on stderr when numba starts compiling (a first run)
        return int(args.func(args) or 0)
    except (InputError, VerificationError, LinkError) as exc:
        return _error_out(str(exc), exc.exit_code, as_json)
    except KeyboardInterrupt:
        return _error_out("interrupted", 130, as_json, prefix="")
    except BrokenPipeError:  # output piped into `head` and closed early
        return 0
    finally:
        kernels.after(args)


def _error_out(message: str, code: int, as_json: bool, prefix: str = "tricopter-gcs: error: ") -> int:
    """The one error line on stderr (whitespace folded; over MESSAGE_MAX characters its middle is cut) and, with --json, the
    same as ``{"error": ..., "exit_code": ...}`` on stdout, so that a JSON reader always gets an object."""
    msg = " ".join(message.split())
    if len(msg) > MESSAGE_MAX:
        msg = msg[:MESSAGE_MAX - MESSAGE_TAIL] + " ... " + msg[-MESSAGE_TAIL:]
    sys.stderr.write(f"{prefix}{msg}\n")
    if as_json and not _json_written:
        try:
            sys.stdout.write(json.dumps({"error": msg, "exit_code": code}) + "\n")
            sys.stdout.flush()
        except (BrokenPipeError, ValueError):  # stdout closed
            pass
    return code


def entrypoint() -> None:
    sys.exit(main())
