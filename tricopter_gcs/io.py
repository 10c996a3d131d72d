"""File edge of the library: reading vehicle/gain files and writing outputs atomically.

Pure modules take and return text or mappings; this module does the reading and writing.
"""
from __future__ import annotations

import os
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from tricopter_gcs.errors import InputError

__all__ = [
    "read_text",
    "read_toml",
    "write_text_atomic",
    "write_bytes_atomic",
    "builtin_path",
    "load_vehicle",
    "load_gains",
    "PAPER_VEHICLE",
]

PAPER_VEHICLE = "paper"


def builtin_path(kind: str, name: str) -> Path:
    """Path of a file shipped as package data (``kind`` is ``vehicles`` or ``gains``)."""
    return Path(str(resources.files("tricopter_gcs").joinpath(kind, f"{name}.toml")))


def read_text(path: str | os.PathLike[str]) -> str:
    """A UTF-8 text file (a leading byte-order mark is dropped); one-line InputError when it cannot be read."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a folder, not a file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    from tricopter_gcs.model.schema import parse_toml

    p = Path(path)
    return parse_toml(read_text(p), str(p))


def _resolve(kind: str, spec: str | os.PathLike[str] | None, default: str) -> Path:
    if spec is None:
        spec = default
    s = str(spec)
    if os.sep not in s and not s.endswith(".toml") and builtin_path(kind, s).is_file():
        return builtin_path(kind, s)
    return Path(s)


def load_vehicle(spec: str | os.PathLike[str] | None = None):
    """Load a vehicle: ``None`` or ``"paper"`` is the built-in paper tricopter, anything else a TOML path."""
    from tricopter_gcs.model.vehicle import TricopterParams

    path = _resolve("vehicles", spec, PAPER_VEHICLE)
    return TricopterParams.from_mapping(read_toml(path), source=str(path))


def load_gains(spec: str | os.PathLike[str] | None = None):
    """Load a gain set: ``paper`` (Tables 2-5), ``tuned`` (from ``tricopter-gcs tune``) or a TOML path."""
    from tricopter_gcs.control.gains import CascadeGains

    path = _resolve("gains", spec, "paper")
    return CascadeGains.from_mapping(read_toml(path), source=str(path))


def _atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to a temporary file and rename it into place."""
    p = Path(path)
    _atomic(p, text.encode("utf-8"))
    return p


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    p = Path(path)
    _atomic(p, data)
    return p


def as_mapping(x: Mapping[str, Any]) -> dict[str, Any]:
    return dict(x)
