"""The flight's ULog, fetched after the landing over the parameter link (:mod:`tricopter_gcs.link`).

Before arming the runner notes the logs already on the vehicle (:func:`log_keys`); after the disarm
:func:`fetch_flight_log` waits for the new one to be listed and downloads it as ``flight.ulg``. A log is
known by its (time, size), not its id: PX4 numbers its logs in the order of its directory listing, so an
id can move to another log between two listings.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["LOG_APPEAR_TIMEOUT_S", "log_keys", "fetch_flight_log", "resume_command"]

#: wall seconds to wait after disarm for the flight's log to be listed (and its size to hold still)
LOG_APPEAR_TIMEOUT_S = 15.0
#: wall seconds between two listings
_LIST_PERIOD_S = 0.5
LogKey = tuple[int, int]   # (time_utc_s, size_bytes)


def log_keys(link: MavLink) -> set[LogKey]:
    """(time, size) of every log on the vehicle."""
    from tricopter_gcs.link.log_download import list_logs

    return {(e.time_utc_s, e.size_bytes) for e in list_logs(link)}


def resume_command(entry_id: int, path: Path) -> str:
    """The command that downloads the rest of a log whose download stopped (``logs download`` resumes from
    ``PATH.part``, the file this module keeps the received chunks in)."""
    return f"tricopter-gcs logs download {entry_id} -o {path} (with this test's --url or --instance)"


def fetch_flight_log(link_url: str, before: set[LogKey], out_dir: Path,
                     event: Callable[..., None], *, say: Callable[[str], None] | None = None,
                     progress: Callable[[int, int], None] | None = None,
                     stall_timeout_s: float | None = None) -> dict[str, Any]:
    """Download the log the flight wrote (one not in ``before``) to ``out_dir/flight.ulg``; the result's
    summary (``ok``, and the id, size and duration or the failure's ``detail``), also recorded as event
    ``log_download`` unless no new log appeared. Never raises: a failed download must not lose the results.

    ``say`` gets one line before the download (its size, and that Ctrl-C skips it); ``progress(bytes, size)``
    every new chunk. The chunks received are kept in ``flight.ulg.part`` when the download fails or is
    skipped with Ctrl-C (KeyboardInterrupt, after the landing: nothing is left to fly), and the summary says
    the ``logs download`` command that fetches only the rest."""
    from tricopter_gcs.link.connection import open_link
    from tricopter_gcs.link.log_download import STALL_TIMEOUT_S, download_log, list_logs, load_partial

    try:
        with open_link(link_url, heartbeat_timeout_s=10.0) as link:
            # the vehicle closes its log at disarm and lists it only once written: the newest new log, taken
            # when two listings in a row give it the same size (it is still growing otherwise)
            entry, last_size, deadline = None, -1, time.monotonic() + LOG_APPEAR_TIMEOUT_S
            while time.monotonic() < deadline:
                new = [e for e in list_logs(link) if (e.time_utc_s, e.size_bytes) not in before and e.size_bytes > 0]
                if new:
                    cand = max(new, key=lambda e: (e.time_utc_s, e.id))
                    if entry is not None and cand.time_utc_s == entry.time_utc_s and cand.size_bytes == last_size:
                        entry = cand
                        break
                    entry, last_size = cand, cand.size_bytes
                time.sleep(_LIST_PERIOD_S)
            if entry is None:
                return {"ok": False, "detail": f"no new log on the vehicle within {LOG_APPEAR_TIMEOUT_S:g} s "
                                               "after the flight"}
            path = Path(out_dir) / "flight.ulg"
            partial = path.with_name(path.name + ".part")
            if say is not None:
                say(f"downloading the flight log (id {entry.id}, {entry.size_bytes / 1000:.0f} kB); Ctrl-C skips "
                    f"it, and '{resume_command(entry.id, path)}' fetches it later")
            try:
                res = download_log(link, entry, path, progress=progress, partial_path=partial,
                                   stall_timeout_s=stall_timeout_s or STALL_TIMEOUT_S)
            except (Exception, KeyboardInterrupt) as exc:
                kept = load_partial(partial, entry)
                n = sum(kept[1]) if kept else 0
                why = "skipped (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else f"{type(exc).__name__}: {exc}"
                summary = {"ok": False, "id": entry.id, "skipped": isinstance(exc, KeyboardInterrupt),
                           "detail": f"{why}; {n} chunk(s) kept in {partial.name}: "
                                     f"'{resume_command(entry.id, path)}' fetches only the rest",
                           "partial": partial.name if kept else None}
            else:
                summary = {"ok": True, "id": entry.id, "size_bytes": res.size_bytes, "path": "flight.ulg",
                           "duration_s": res.duration_s, "size_verified": res.size_bytes == entry.size_bytes}
    except Exception as exc:  # a failed download must not lose the results
        summary = {"ok": False, "detail": f"{type(exc).__name__}: {exc}"}
    event("log_download", **summary)
    return summary
