"""Download flight logs over the MAVLink log protocol (LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA /
LOG_DATA / LOG_REQUEST_END), as QGroundControl and MAVSDK do with PX4.

- :func:`list_logs` asks for the whole list and returns :class:`LogEntry` records (id, size, UTC time);
- :func:`download_log` asks for the file in windows of chunks, one LOG_REQUEST_DATA at a time (PX4 serves one
  request and a new one replaces it), each from the first missing chunk to the last missing one within the
  window, so the holes of a window are asked first. The next window goes out when the current one's last
  chunk arrives, or on silence: no chunk for ``chunk_timeout_s`` after the request, or once chunks flow for
  a few of their usual gaps (``chunk_timeout_s`` at most). The window grows
  while windows come whole (doubling until the first loss, then by an eighth) and halves on one with holes,
  as TCP's congestion window does: PX4 SITL writes a request's chunks as fast as its loop runs, since on
  Linux it cannot see a serial port's free space, and a radio's buffer drops what overflows; the window
  keeps that within the buffer, and on a fast link grows to :data:`MAX_WINDOW` chunks. Every 90-byte
  LOG_DATA chunk goes to its offset until every byte is there; the size is verified against LOG_ENTRY and
  the file written atomically (temp file + rename);
- with ``partial_path``, a download that fails (link lost, stalled, interrupted) leaves the chunks it has in
  that file and a later call for the same log (same id, size and time) asks only for the rest.

Every wait has a deadline; a vehicle that stops answering raises :class:`~tricopter_gcs.errors.LinkError`. A
download gives up when no new chunk has come for ``stall_timeout_s``, not after a fixed total time: a slow
link (a Pixhawk's USB, a telemetry radio, a loaded machine) still finishes, as in QGroundControl. Measured:
an 18.9 MB PX4 SITL log came at 56 kB/s on a loaded machine, and a 120 s total limit failed it half-way.
"""
from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from tricopter_gcs.errors import LinkError, VerificationError
from tricopter_gcs.io import write_bytes_atomic

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["LogEntry", "DownloadResult", "list_logs", "download_log", "erase_logs", "LOG_DATA_CHUNK"]

log = logging.getLogger(__name__)

LOG_DATA_CHUNK = 90
LIST_TIMEOUT_S = 3.0
CHUNK_TIMEOUT_S = 0.3
#: give up when no new chunk has arrived for this long (re-requests included)
STALL_TIMEOUT_S = 20.0
#: chunks the first LOG_REQUEST_DATA asks for (1.4 kB: fits a telemetry radio's buffer), and the most one asks
#: for once windows have grown (92 kB: a fast link's round trip costs under a few per cent of a window)
INITIAL_WINDOW = 16
MAX_WINDOW = 1024
#: a window is over when no chunk has come for this long plus this many times the usual gap between two
#: chunks (chunk_timeout_s at most)
MIN_SILENCE_S = 0.05
SILENCE_GAPS = 4.0


@dataclass(frozen=True)
class LogEntry:
    id: int
    size_bytes: int
    time_utc_s: int
    num_logs: int


@dataclass(frozen=True)
class DownloadResult:
    path: Path
    size_bytes: int
    requests: int
    chunks_received: int
    duplicate_chunks: int
    duration_s: float

    @property
    def rate_bytes_s(self) -> float:
        return self.size_bytes / self.duration_s if self.duration_s > 0 else float("inf")


def _targets(link: MavLink) -> dict[str, int]:
    return dict(target_system=link.target_system, target_component=link.target_component)


def list_logs(link: MavLink, timeout_s: float = LIST_TIMEOUT_S, retries: int = 3) -> list[LogEntry]:
    """All logs on the vehicle (empty list if it has none). LinkError if it never answers."""
    for attempt in range(retries):
        link.send("LOG_REQUEST_LIST", start=0, end=0xFFFF, **_targets(link))
        entries: dict[int, LogEntry] = {}
        expected: int | None = None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = link.recv(types={"LOG_ENTRY"}, timeout_s=max(0.0, min(0.5, deadline - time.monotonic())))
            if m is None:
                if expected is not None:
                    break  # some entries lost: ask again
                continue
            expected = int(m.num_logs)
            if expected == 0:
                return []
            entries[int(m.id)] = LogEntry(int(m.id), int(m.size), int(m.time_utc), int(m.num_logs))
            if len(entries) >= expected:
                return [entries[k] for k in sorted(entries)]
        log.debug("log list incomplete (attempt %d): %d of %s entries", attempt + 1, len(entries), expected)
    raise LinkError(f"{getattr(link, 'url', 'link')}: no complete LOG_ENTRY list within {retries} x {timeout_s:g} s")


def erase_logs(link: MavLink) -> None:
    link.send("LOG_ERASE", **_targets(link))


def _entry_key(entry: LogEntry) -> dict:
    return {"id": int(entry.id), "size_bytes": int(entry.size_bytes), "time_utc_s": int(entry.time_utc_s),
            "chunk": LOG_DATA_CHUNK}


def load_partial(partial_path: str | Path, entry: LogEntry) -> tuple[bytearray, bytearray] | None:
    """(bytes, have-flags per chunk) saved by a failed download of the same log, or None (no file, another
    log, or a file that does not add up)."""
    p = Path(partial_path)
    meta_p = p.with_name(p.name + ".json")
    try:
        meta = json.loads(meta_p.read_text())
        data = p.read_bytes()
    except (OSError, ValueError):
        return None
    size = int(entry.size_bytes)
    n_chunks = (size + LOG_DATA_CHUNK - 1) // LOG_DATA_CHUNK
    have = bytes.fromhex(meta.get("have_hex", "")) if isinstance(meta, dict) else b""
    if meta.get("entry") != _entry_key(entry) or len(data) != size or len(have) != n_chunks:
        return None
    return bytearray(data), bytearray(have)


def save_partial(partial_path: str | Path, entry: LogEntry, buf: bytes, have: bytes) -> None:
    p = Path(partial_path)
    write_bytes_atomic(p, bytes(buf))
    write_bytes_atomic(p.with_name(p.name + ".json"),
                       json.dumps({"entry": _entry_key(entry), "have_hex": bytes(have).hex()}).encode())


def remove_partial(partial_path: str | Path) -> None:
    p = Path(partial_path)
    for f in (p, p.with_name(p.name + ".json")):
        try:
            os.unlink(f)
        except FileNotFoundError:
            pass


def download_log(link: MavLink, entry: LogEntry, path: str | Path, *, timeout_s: float | None = None,
                 stall_timeout_s: float = STALL_TIMEOUT_S, chunk_timeout_s: float = CHUNK_TIMEOUT_S,
                 progress: Callable[[int, int], None] | None = None,
                 partial_path: str | Path | None = None) -> DownloadResult:
    """Download log ``entry`` to ``path`` (atomic). Raises LinkError when no new chunk comes for
    ``stall_timeout_s`` or, if given, after ``timeout_s`` in all; VerificationError if the bytes do not add
    up to the size the vehicle announced. ``progress(bytes_so_far, size)`` is called for every new chunk.
    ``partial_path``: resume from the chunks a failed download of the same log saved there, and save them
    there when this one fails (removed on success). ``chunks_received`` counts this call's chunks only."""
    size = int(entry.size_bytes)
    n_chunks = (size + LOG_DATA_CHUNK - 1) // LOG_DATA_CHUNK
    buf = bytearray(size)
    have = bytearray(n_chunks)
    resumed = load_partial(partial_path, entry) if partial_path is not None else None
    if resumed is not None:
        buf, have = resumed
        log.info("log %d: resuming with %d of %d chunks from %s", entry.id, sum(have), n_chunks, partial_path)
    missing = n_chunks - sum(have)
    n_have_bytes = [sum(min(LOG_DATA_CHUNK, size - k * LOG_DATA_CHUNK) for k in range(n_chunks) if have[k])]
    try:
        return _download(link, entry, path, size, n_chunks, buf, have, missing, n_have_bytes, timeout_s,
                         stall_timeout_s, chunk_timeout_s, progress, partial_path)
    except BaseException:
        if partial_path is not None and any(have):
            save_partial(partial_path, entry, buf, have)
        raise


class _Window:
    """The request window, in chunks, adapted like TCP's congestion window: doubled after each window that
    came whole until the first loss, then grown by an eighth (at least one chunk); halved after a window
    with holes or silence. It bounds how many chunks one LOG_REQUEST_DATA asks for, so that a vehicle that
    sends blindly (PX4 SITL cannot see a serial port's free space) never overruns the line's buffer by more
    than one window's worth, while a fast link soon asks for :data:`MAX_WINDOW` chunks at a time."""

    def __init__(self) -> None:
        self.size = INITIAL_WINDOW
        self.lost_once = False

    def whole(self) -> None:
        grow = max(1, self.size // 8) if self.lost_once else self.size
        self.size = min(MAX_WINDOW, self.size + grow)

    def holes(self) -> None:
        self.lost_once = True
        self.size = max(1, self.size // 2)


def _download(link: MavLink, entry: LogEntry, path: str | Path, size: int, n_chunks: int, buf: bytearray,
              have: bytearray, missing: int, n_have_bytes: list, timeout_s: float | None, stall_timeout_s: float,
              chunk_timeout_s: float, progress: Callable[[int, int], None] | None,
              partial_path: str | Path | None) -> DownloadResult:
    requests = 0
    received = 0
    dups = 0
    t0 = time.monotonic()
    deadline = t0 + timeout_s if timeout_s is not None else float("inf")
    last_new = t0
    win = _Window()
    cur = [0, 0]   # the request in progress: its first and last chunk
    gap_s = [0.0]   # smoothed time between two chunks of one request

    def next_window() -> None:
        """Ask for the window from the first missing chunk: up to ``win.size`` chunks, ending at the last
        missing one among them (the holes of a window come first; chunks already there in between come as
        duplicates, fewer than a request per hole would cost)."""
        nonlocal requests
        i = have.index(0)
        j = min(n_chunks, i + win.size) - 1
        while j > i and have[j]:
            j -= 1
        cur[0], cur[1] = i, j
        requests += 1
        ofs = i * LOG_DATA_CHUNK
        link.send("LOG_REQUEST_DATA", id=entry.id, ofs=ofs, count=min(size, (j + 1) * LOG_DATA_CHUNK) - ofs,
                  **_targets(link))

    def window_done() -> None:
        """The window's last chunk came (or silence ended it): adapt the window, ask for the next one."""
        if any(have[k] == 0 for k in range(cur[0], cur[1] + 1)):
            win.holes()
        else:
            win.whole()
        if missing > 0:
            next_window()

    if progress is not None:
        progress(n_have_bytes[0], size)
    if missing > 0:
        next_window()
    last_rx = time.monotonic()
    first_of_request = True
    while missing > 0:
        now = time.monotonic()
        if now > deadline or now - last_new > stall_timeout_s:
            link.send("LOG_REQUEST_END", **_targets(link))
            why = (f"after {timeout_s:g} s" if now > deadline else
                   f"and no new chunk for {stall_timeout_s:g} s ({now - t0:.0f} s in all)")
            raise LinkError(f"log {entry.id}: {missing} of {n_chunks} chunks still missing {why}")
        # silence: the first chunk of a request may take chunk_timeout_s; between chunks a few of their gaps
        silence_s = chunk_timeout_s if first_of_request else \
            min(chunk_timeout_s, MIN_SILENCE_S + SILENCE_GAPS * gap_s[0])
        m = link.recv(types={"LOG_DATA"}, timeout_s=max(0.0, silence_s - (time.monotonic() - last_rx)))
        if m is None or int(m.id) != entry.id:
            if time.monotonic() - last_rx > silence_s:
                window_done()
                last_rx = time.monotonic()
                first_of_request = True
            continue
        now = time.monotonic()
        if not first_of_request:
            gap_s[0] += (now - last_rx - gap_s[0]) / 8.0
        first_of_request = False
        last_rx = now
        ofs, count = int(m.ofs), int(m.count)
        if ofs % LOG_DATA_CHUNK or ofs + count > size or (count < LOG_DATA_CHUNK and ofs + count != size):
            if count == 0 and ofs >= size:
                continue
            raise VerificationError(f"log {entry.id}: LOG_DATA at offset {ofs} with {count} bytes does not fit a "
                                    f"{size}-byte log")
        k = ofs // LOG_DATA_CHUNK
        if have[k]:
            dups += 1
        else:
            buf[ofs:ofs + count] = bytes(m.data[:count])
            have[k] = 1
            missing -= 1
            received += 1
            if progress is not None:
                n_have_bytes[0] += count
                progress(n_have_bytes[0], size)
            last_new = last_rx
        if k == cur[1]:   # the window's last chunk
            window_done()
            last_rx = time.monotonic()
            first_of_request = True
    link.send("LOG_REQUEST_END", **_targets(link))
    if len(buf) != size:
        raise VerificationError(f"log {entry.id}: got {len(buf)} bytes, the vehicle announced {size}")
    out = write_bytes_atomic(path, bytes(buf))
    if partial_path is not None:
        remove_partial(partial_path)
    return DownloadResult(Path(out), size, requests, received, dups, time.monotonic() - t0)
