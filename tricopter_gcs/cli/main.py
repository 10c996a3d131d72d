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
import sys
from typing import Any, Sequence

from tricopter_gcs.errors import InputError, LinkError, VerificationError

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
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def build_parser() -> argparse.ArgumentParser:
    from tricopter_gcs import __version__

    parser = argparse.ArgumentParser(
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


class _ArgumentParserExit(Exception):
    pass


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    from tricopter_gcs.cli import kernels

    try:
        kernels.before(args)  # one line on stderr when numba starts compiling (a first run)
        return int(args.func(args) or 0)
    except InputError as exc:
        _one_line_error(exc)
        return InputError.exit_code
    except VerificationError as exc:
        _one_line_error(exc)
        return VerificationError.exit_code
    except LinkError as exc:
        _one_line_error(exc)
        return LinkError.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    except BrokenPipeError:  # output piped into `head` and closed early
        return 0
    finally:
        kernels.after(args)


def _one_line_error(exc: BaseException) -> None:
    msg = " ".join(str(exc).split())
    sys.stderr.write(f"tricopter-gcs: error: {msg}\n")


def entrypoint() -> None:
    sys.exit(main())
