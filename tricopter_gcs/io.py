"""File edge of the library: reading vehicle/gain files and writing outputs atomically.

Pure modules take and return text or mappings; this module does the reading and writing.
"""
from __future__ import annotations

import os
import stat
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
    "check_output_dir",
    "check_output_file",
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


def check_output_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Before any work: ``path`` is, or can be created as, a folder this process may write into. The nearest
    existing ancestor must be a folder (a file in its place is refused) and writable; InputError otherwise."""
    out = Path(path)
    for parent in [out, *out.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{option} {out}: {parent} exists and is not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"{option} {out}: {parent} is not writable")
            return out
    return out


def check_output_file(path: str | os.PathLike[str], option: str = "-o") -> Path:
    """Before any work: ``path`` can be written as a file (its folder as in :func:`check_output_dir`; an
    existing folder of that name, or an existing file that may not be replaced, is refused)."""
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{option} {out}: is a folder, not a file")
    if out.exists() and not os.access(out, os.W_OK):
        raise InputError(f"{option} {out}: is not writable")
    parent = out.parent
    for anc in [parent, *parent.parents]:
        if anc.exists():
            if not anc.is_dir():
                raise InputError(f"{option} {out}: {anc} exists and is not a folder")
            if not os.access(anc, os.W_OK | os.X_OK):
                raise InputError(f"{option} {out}: {anc} is not writable")
            break
    return out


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


def _umask() -> int:
    """The process's umask, read without changing it where Linux shows it (/proc/self/status, Linux >= 4.7);
    elsewhere set and restored at once."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_file_mode(path: Path) -> int:
    """The mode the written file gets: an existing file keeps its mode; a new one gets what open() would give
    (0666 less the umask). mkstemp alone would make every file 0600."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, mode)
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
