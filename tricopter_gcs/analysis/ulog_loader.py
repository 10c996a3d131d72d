"""Load a ULog file into plain numpy arrays: the only module of the toolkit that imports pyulog.

``load_ulog(path)`` returns a :class:`ULogData`: ``topics[name]`` (``name`` or ``name_<multi_id>`` for
other instances) is a dict of numpy arrays keyed by pyulog's field names (arrays flattened as ``xyz[0]``)
plus ``t_s``, the timestamp in seconds (pyulog keeps microseconds). Parameters, info, logged messages and
the time span come along. Analysis code builds on this and never sees pyulog.
"""
from __future__ import annotations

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
    try:
        u = ULog(str(p), topics)
    except Exception as exc:  # pyulog raises plain Exceptions for bad files
        raise InputError(f"{p}: not a readable ULog file ({exc})") from None
    out: dict[str, dict[str, np.ndarray]] = {}
    for d in u.data_list:
        key = d.name if d.multi_id == 0 else f"{d.name}_{d.multi_id}"
        arrays = {k: np.asarray(v) for k, v in d.data.items()}
        arrays["t_s"] = np.asarray(d.data["timestamp"], dtype=np.float64) * 1e-6
        out[key] = arrays
    msgs = [LoggedMessage(m.timestamp * 1e-6, _level(m.log_level), m.message) for m in u.logged_messages]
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
    )


def _level(v: object) -> int:
    if isinstance(v, int):
        return v - ord("0") if v >= ord("0") else v
    return int(v)  # type: ignore[arg-type]
