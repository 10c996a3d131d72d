"""Load a ULog file into plain numpy arrays: the only module of the toolkit that imports pyulog.

``load_ulog(path)`` returns a :class:`ULogData`: ``topics[name]`` (``name`` or ``name_<multi_id>`` for
other instances) is a dict of numpy arrays keyed by pyulog's field names (arrays flattened as ``xyz[0]``)
plus ``t_s``, the timestamp in seconds (pyulog keeps microseconds). Parameters, info, logged messages and
the time span come along. Analysis code builds on this and never sees pyulog.
"""
from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tricopter_gcs.errors import InputError

__all__ = ["ULogData", "LoggedMessage", "load_ulog"]


@dataclass(frozen=True)
class LoggedMessage:
    t_s: float
    level: int
    text: str


@dataclass
class ULogData:
    path: Path
    topics: dict[str, dict[str, np.ndarray]]
    initial_parameters: dict[str, float | int]
    changed_parameters: list[tuple[float, str, float | int]]
    info: dict[str, object]
    messages: list[LoggedMessage] = field(default_factory=list)
    start_s: float = 0.0
    end_s: float = 0.0
    dropouts: int = 0
    #: total time lost in dropouts (s)
    dropout_s: float = 0.0
    #: pyulog found bytes it could not parse (it skips to the next sync or stops at the damage)
    corrupt: bool = False
    #: parameter defaults the log itself carries (ULog "Q" messages, PX4 >= v1.13), system defaults
    default_parameters: dict[str, float | int] = field(default_factory=dict)
    file_version: int = 0
    appended: bool = False
    file_size: int = 0
    #: what pyulog said while parsing (skipped bytes, unknown messages), one line each
    parser_notes: list[str] = field(default_factory=list)

    def topic(self, name: str) -> dict[str, np.ndarray]:
        try:
            return self.topics[name]
        except KeyError:
            raise InputError(f"{self.path}: no topic {name!r} in the log (has: {', '.join(sorted(self.topics))})") \
                from None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


def load_ulog(path: str | os.PathLike[str], topics: list[str] | None = None) -> ULogData:
    """Read ``path`` (optionally only ``topics``). InputError if the file is missing or not a ULog file."""
    from pyulog import ULog

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such ULog file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: empty file (0 bytes), not a ULog file")
    noise = io.StringIO()  # pyulog print()s what it skips; keep stdout clean (--json) and report it
    try:
        with contextlib.redirect_stdout(noise), contextlib.redirect_stderr(noise):
            u = ULog(str(p), topics)
    except Exception as exc:  # pyulog raises plain Exceptions (and others) for bad files
        raise InputError(f"{p}: not a readable ULog file ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") \
            from None
    out: dict[str, dict[str, np.ndarray]] = {}
    for d in u.data_list:
        if "timestamp" not in d.data or len(d.data["timestamp"]) == 0:
            continue
        key = d.name if d.multi_id == 0 else f"{d.name}_{d.multi_id}"
        arrays = {k: np.asarray(v) for k, v in d.data.items()}
        arrays["t_s"] = np.asarray(d.data["timestamp"], dtype=np.float64) * 1e-6
        out[key] = arrays
    msgs = [LoggedMessage(m.timestamp * 1e-6, _level(m.log_level), m.message) for m in u.logged_messages]
    for tagged in getattr(u, "logged_messages_tagged", {}).values():
        msgs.extend(LoggedMessage(m.timestamp * 1e-6, _level(m.log_level), m.message) for m in tagged)
    msgs.sort(key=lambda m: m.t_s)
    try:
        defaults = dict(u.get_default_parameters(0)) if u.has_default_parameters else {}
    except Exception:  # noqa: BLE001 - a damaged default-parameter block only loses the defaults
        defaults = {}
    return ULogData(
        path=p,
        topics=out,
        initial_parameters=dict(u.initial_parameters),
        changed_parameters=[(t * 1e-6, n, v) for t, n, v in u.changed_parameters],
        info=dict(u.msg_info_dict),
        messages=msgs,
        start_s=u.start_timestamp * 1e-6,
        end_s=u.last_timestamp * 1e-6,
        dropouts=len(u.dropouts),
        dropout_s=sum(d.duration for d in u.dropouts) * 1e-3,
        corrupt=bool(u.file_corruption),
        default_parameters=defaults,
        file_version=int(getattr(u, "_file_version", 0)),
        appended=bool(u.has_data_appended),
        file_size=p.stat().st_size,
        parser_notes=[ln.strip() for ln in noise.getvalue().splitlines() if ln.strip()][:50],
    )


def _level(v: object) -> int:
    if isinstance(v, int):
        return v - ord("0") if v >= ord("0") else v
    return int(v)  # type: ignore[arg-type]
