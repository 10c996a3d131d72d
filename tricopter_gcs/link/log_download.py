"""Download flight logs over the MAVLink log protocol (LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA /
LOG_DATA / LOG_REQUEST_END), as QGroundControl and MAVSDK do with PX4.

- :func:`list_logs` asks for the whole list and returns :class:`LogEntry` records (id, size, UTC time);
- :func:`download_log` asks for the file in windows of chunks, one LOG_REQUEST_DATA at a time (PX4 serves one
  request and a new one replaces it), each from the first missing chunk to a missing one at most a window
  further, so the holes come first (a run of chunks already there inside is asked again when shorter than
  a round trip's worth). The next window goes out when the current one's last chunk arrives, or on
  silence: nothing for ``chunk_timeout_s`` after the request, or, once chunks flow, for a few of their
  usual gaps (``chunk_timeout_s`` at most). The window grows while windows come whole (doubling until the
  first overrun, then by an eighth) and shrinks to what came when a window's tail is lost (:class:`_Window`),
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
#: for once windows have grown (369 kB: on loopback UDP a window takes about 0.25 s, its round trip 2-3 ms)
INITIAL_WINDOW = 16
MAX_WINDOW = 4096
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
    """How many chunks one LOG_REQUEST_DATA asks for, adapted like TCP's congestion window: doubled after each
    window whose last chunk came, until the first overrun, then grown by an eighth (at least one chunk).

    An overrun: the chunks stopped before the window's last one (a vehicle that writes blindly into a full
    buffer loses the end of its burst; what came before it is what the line held), or its last chunk came
    with a quarter of the window missing (a buffer that drops as it drains). The window then becomes 7/8
    of what came, halving at most (a machine that stalls for the silence costs half a window, not all of
    it). A window of which nothing came (the request lost) is asked again at the same size, and holes
    before a last chunk that came are the link's random losses: they are asked again but do not shrink the
    window, which would hold a link that drops 10 % of its datagrams to a few chunks a round trip."""

    def __init__(self) -> None:
        self.size = INITIAL_WINDOW
        self.overrun_once = False

    def whole(self) -> None:
        self.size = min(MAX_WINDOW, self.size + (max(1, self.size // 8) if self.overrun_once else self.size))

    def overrun(self, came: int) -> None:
        """The window ended with only ``came`` of its chunks there (0: nothing came, the request lost)."""
        if came > 0:
            self.overrun_once = True
            self.size = max(1, came - came // 8, self.size // 2)


class _Transfer:
    """One download's state: the bytes so far, the request in progress and what came of it, the timing
    estimates that set the silence that ends a window and which already-received runs a request spans."""

    def __init__(self, link: MavLink, entry: LogEntry, size: int, buf: bytearray, have: bytearray,
                 missing: int) -> None:
        self.link, self.entry, self.size, self.buf, self.have = link, entry, size, buf, have
        self.n_chunks, self.missing = len(have), missing
        self.requests = self.received = self.dups = 0
        self.win = _Window()
        self.first = self.last = 0   # the request in progress: its first and last chunk
        self.came = 0                # chunks of it that came (new or not)
        self.top = -1                # the furthest of them
        self.t_request = 0.0
        self.gap_s = 0.0             # smoothed time between two chunks of a request
        self.rtt_s = 0.0             # smoothed time from a request to its first chunk

    def request(self) -> None:
        """The next window from the first missing chunk: up to ``win.size`` chunks ending at a missing one.
        A run of chunks already there inside it is asked again (duplicates) when it is shorter than a round
        trip's worth of chunks, which a separate request would cost; a longer one ends the window there."""
        have = self.have
        i = have.index(0)
        end = min(self.n_chunks, i + self.win.size)
        bridge = int(self.rtt_s / self.gap_s) if self.rtt_s > 0 and self.gap_s > 0 else self.win.size
        j, run = i, 0
        for k in range(i + 1, end):
            if not have[k]:
                j, run = k, 0
            else:
                run += 1
                if run > bridge:
                    break
        self.first, self.last, self.came, self.top = i, j, 0, i - 1
        self.requests += 1
        log.debug("log %d: chunks %d-%d (window %d, bridge %d)", self.entry.id, i, j, self.win.size, bridge)
        self.t_request = time.monotonic()
        ofs = i * LOG_DATA_CHUNK
        self.link.send("LOG_REQUEST_DATA", id=self.entry.id, ofs=ofs,
                       count=min(self.size, (j + 1) * LOG_DATA_CHUNK) - ofs, **_targets(self.link))

    def window_done(self, silent: bool) -> None:
        """The window's last chunk came (``silent`` False) or the chunks stopped: adapt, ask for the next."""
        if silent:
            self.win.overrun(self.top - self.first + 1)
        elif 4 * self.have[self.first:self.last + 1].count(0) > self.last - self.first + 1:
            self.win.overrun(self.came)
        else:
            self.win.whole()
        if self.missing > 0:
            self.request()

    def chunk(self, k: int, data: bytes, now: float) -> None:
        if self.first <= k <= self.last:
            if self.came == 0:
                self.rtt_s += (now - self.t_request - self.rtt_s) / 4.0
            self.came += 1
            self.top = max(self.top, k)
        if self.have[k]:
            self.dups += 1
            return
        ofs = k * LOG_DATA_CHUNK
        self.buf[ofs:ofs + len(data)] = data
        self.have[k] = 1
        self.missing -= 1
        self.received += 1


def _download(link: MavLink, entry: LogEntry, path: str | Path, size: int, n_chunks: int, buf: bytearray,
              have: bytearray, missing: int, n_have_bytes: list, timeout_s: float | None, stall_timeout_s: float,
              chunk_timeout_s: float, progress: Callable[[int, int], None] | None,
              partial_path: str | Path | None) -> DownloadResult:
    t0 = time.monotonic()
    deadline = t0 + timeout_s if timeout_s is not None else float("inf")
    last_new = t0
    x = _Transfer(link, entry, size, buf, have, missing)
    if progress is not None:
        progress(n_have_bytes[0], size)
    if x.missing > 0:
        x.request()
    last_rx = time.monotonic()
    first_of_request = True
    while x.missing > 0:
        now = time.monotonic()
        if now > deadline or now - last_new > stall_timeout_s:
            link.send("LOG_REQUEST_END", **_targets(link))
            why = (f"after {timeout_s:g} s" if now > deadline else
                   f"and no new chunk for {stall_timeout_s:g} s ({now - t0:.0f} s in all)")
            raise LinkError(f"log {entry.id}: {x.missing} of {n_chunks} chunks still missing {why}")
        # silence: the first chunk of a request may take chunk_timeout_s; between chunks a few of their gaps
        silence_s = chunk_timeout_s if first_of_request else \
            min(chunk_timeout_s, MIN_SILENCE_S + SILENCE_GAPS * x.gap_s)
        m = link.recv(types={"LOG_DATA"}, timeout_s=max(0.0, silence_s - (time.monotonic() - last_rx)))
        if m is None or int(m.id) != entry.id:
            if time.monotonic() - last_rx > silence_s:
                x.window_done(silent=True)
                last_rx = time.monotonic()
                first_of_request = True
            continue
        now = time.monotonic()
        if not first_of_request:
            x.gap_s += (now - last_rx - x.gap_s) / 8.0
        first_of_request = False
        last_rx = now
        ofs, count = int(m.ofs), int(m.count)
        if ofs % LOG_DATA_CHUNK or ofs + count > size or (count < LOG_DATA_CHUNK and ofs + count != size):
            if count == 0 and ofs >= size:
                continue
            raise VerificationError(f"log {entry.id}: LOG_DATA at offset {ofs} with {count} bytes does not fit a "
                                    f"{size}-byte log")
        k = ofs // LOG_DATA_CHUNK
        new = not have[k]
        x.chunk(k, bytes(m.data[:count]), now)
        if new:
            if progress is not None:
                n_have_bytes[0] += count
                progress(n_have_bytes[0], size)
            last_new = last_rx
        # the window's last chunk, once half the window has come: a late copy of it, answering an earlier
        # request, must not end a window whose chunks are still on their way
        if k == x.last and 2 * x.came >= x.last - x.first + 1:
            x.window_done(silent=False)
            last_rx = time.monotonic()
            first_of_request = True
    link.send("LOG_REQUEST_END", **_targets(link))
    if len(buf) != size:
        raise VerificationError(f"log {entry.id}: got {len(buf)} bytes, the vehicle announced {size}")
    out = write_bytes_atomic(path, bytes(buf))
    if partial_path is not None:
        remove_partial(partial_path)
    return DownloadResult(Path(out), size, x.requests, x.received, x.dups, time.monotonic() - t0)
