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
import signal
import threading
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
    #: the parameters at boot when ``initial_parameters`` has been replaced by the values as flown
    #: (``analysis.base.as_flown``); empty otherwise
    boot_parameters: dict[str, float | int] = field(default_factory=dict)

    def topic(self, name: str) -> dict[str, np.ndarray]:
        try:
            return self.topics[name]
        except KeyError:
            raise InputError(f"{self.path}: no topic {name!r} in the log (has: {', '.join(sorted(self.topics))})") \
                from None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


class _ParseTimeout(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float | None):
    """Interrupt the parser after ``seconds`` (SIGALRM; only in the main thread, else no limit). pyulog can
    loop forever on some damaged files (a definition message whose size runs past the end of the file makes
    it seek back before the message and read it again)."""
    if not seconds or threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    armed = [True]

    def _raise(signum, frame):
        if armed[0]:
            raise _ParseTimeout()

    old = signal.signal(signal.SIGALRM, _raise)
    # the timer repeats every 0.5 s after the first expiry: an exception raised while the interpreter runs a
    # weakref or GC callback is printed and dropped ("Exception ignored in ... _ParseTimeout", seen once in a
    # loaded CI run's fuzz test), and a one-shot timer would then leave a looping parse running for ever
    signal.setitimer(signal.ITIMER_REAL, seconds, 0.5)
    try:
        yield
    finally:
        armed[0] = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _definitions_cut(p: Path) -> int | None:
    """Offset of the first definitions-section message that runs past the end of the file (None if none):
    pyulog seeks back before such a message and reads it again, forever."""
    size = p.stat().st_size
    with open(p, "rb") as fh:
        fh.seek(16)
        off = 16
        while off + 3 <= size:
            hdr = fh.read(3)
            msg_size, msg_type = hdr[0] | (hdr[1] << 8), hdr[2]
            if msg_type in (ord("A"), ord("L"), ord("C")):
                return off if off + 3 + msg_size > size else None
            if off + 3 + msg_size > size:
                return off
            off += 3 + msg_size
            fh.seek(off)
    return None


def parse_time_limit_s(size_bytes: int) -> float:
    """Generous: pyulog reads ~10 MB/s on a slow machine; at least 20 s."""
    return max(20.0, size_bytes / 1e6 * 10.0)


def load_ulog(path: str | os.PathLike[str], topics: list[str] | None = None,
              time_limit_s: float | None = -1.0) -> ULogData:
    """Read ``path`` (optionally only ``topics``). InputError if the file is missing, not a ULog file, or the
    parser does not finish within ``time_limit_s`` (default from the file size; None: no limit)."""
    from pyulog import ULog

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such ULog file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: empty file (0 bytes), not a ULog file")
    noise = io.StringIO()  # pyulog print()s what it skips; keep stdout clean (--json) and report it
    try:
        limit = parse_time_limit_s(p.stat().st_size) if time_limit_s == -1.0 else time_limit_s
        source: object = str(p)
        cut = _definitions_cut(p)
        if cut is not None:  # a definition runs past the end: give pyulog only the whole messages
            source = io.BytesIO(p.read_bytes()[:cut])
            noise.write(f"definitions section cut at byte {cut}: a message there runs past the end of the file\n")
        with contextlib.redirect_stdout(noise), contextlib.redirect_stderr(noise), _time_limit(limit):
            u = ULog(source, topics)
    except _ParseTimeout:
        raise InputError(f"{p}: damaged ULog file: the parser did not finish within {limit:.0f} s "
                         "(a message runs past the end of the file)") from None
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
    notes = [ln.strip() for ln in noise.getvalue().splitlines() if ln.strip()][:50]
    params, bad = _numeric(dict(u.initial_parameters))
    defaults, bad_d = _numeric(defaults)
    changed = [(t * 1e-6, n, v) for t, n, v in u.changed_parameters if _is_number(v)]
    if bad or bad_d or len(changed) != len(u.changed_parameters):
        notes.append(f"{len(bad) + len(bad_d)} parameters with non-numeric values dropped (damaged definitions): "
                     + ", ".join(repr(b) for b in (bad + bad_d)[:5]))
    return ULogData(
        path=p,
        topics=out,
        initial_parameters=params,
        changed_parameters=changed,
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
        parser_notes=notes,
    )


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numeric(d: dict) -> tuple[dict, list]:
    good = {k: v for k, v in d.items() if isinstance(k, str) and _is_number(v)}
    return good, [k for k in d if k not in good]


def _level(v: object) -> int:
    if isinstance(v, int):
        return v - ord("0") if v >= ord("0") else v
    return int(v)  # type: ignore[arg-type]
