"""MAVLink log protocol server (PX4 ``mavlink_log_handler`` behaviour) over a directory of ULog files.

- LOG_REQUEST_LIST(start, end) -> one LOG_ENTRY per log in [start, end] (0xffff = last), ids 0-based in
  order of the files' names (``<root>/log/<date>/<time>.ulg``, oldest first); ``time_utc`` from the mtime.
  With no logs: one LOG_ENTRY with num_logs 0.
- LOG_REQUEST_DATA(id, ofs, count) -> LOG_DATA chunks of up to 90 bytes from ``ofs`` until ``count`` bytes
  or the end of the file; a chunk with count < 90 ends the file (a request at/after EOF gets one empty chunk).
  A new request replaces the one in progress (that is how a client re-requests missing chunks).
- LOG_REQUEST_END stops the transfer; LOG_ERASE deletes every log.

The server is polled: :meth:`handle` takes a parsed message and returns messages to send, and
:meth:`pump` returns the next burst of LOG_DATA (the caller sends them and calls it again).
Files still being written (``*.ulg.tmp``) are not listed.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["LogServer", "LOG_DATA_CHUNK", "list_logs"]

log = logging.getLogger(__name__)

LOG_DATA_CHUNK = 90
#: LOG_DATA messages per :meth:`LogServer.pump` call (bounded so a socket buffer never overflows)
BURST = 64

Out = tuple[str, dict[str, Any]]


def list_logs(log_root: Path) -> list[Path]:
    if not log_root.is_dir():
        return []
    return sorted(p for p in log_root.glob("*/*.ulg") if p.is_file())


@dataclass
class _Transfer:
    log_id: int
    path: Path
    ofs: int
    end: int
    fh: Any


class LogServer:
    def __init__(self, log_root: Path, burst: int = BURST) -> None:
        self.log_root = Path(log_root)
        self.burst = burst
        self._xfer: _Transfer | None = None
        self._list: list[Path] = []

    def close(self) -> None:
        self._stop()

    def _stop(self) -> None:
        if self._xfer is not None:
            self._xfer.fh.close()
            self._xfer = None

    @property
    def busy(self) -> bool:
        return self._xfer is not None

    def handle(self, msg: Any) -> list[Out]:
        t = msg.get_type()
        if t == "LOG_REQUEST_LIST":
            return self._entries(int(msg.start), int(msg.end))
        if t == "LOG_REQUEST_DATA":
            return self._request(int(msg.id), int(msg.ofs), int(msg.count))
        if t == "LOG_REQUEST_END":
            self._stop()
            return []
        if t == "LOG_ERASE":
            self._stop()
            for p in list_logs(self.log_root):
                try:
                    p.unlink()
                except OSError as exc:  # pragma: no cover - permissions
                    log.warning("cannot erase %s: %s", p, exc)
            for d in self.log_root.glob("*"):
                if d.is_dir() and not any(d.iterdir()):
                    d.rmdir()
            self._list = []
            return []
        return []

    def _entries(self, start: int, end: int) -> list[Out]:
        self._list = list_logs(self.log_root)
        n = len(self._list)
        if n == 0:
            return [("LOG_ENTRY", dict(id=0, num_logs=0, last_log_num=0, time_utc=0, size=0))]
        last = n - 1
        if end == 0xFFFF or end > last:
            end = last
        out = []
        for i in range(max(0, start), end + 1):
            p = self._list[i]
            st = p.stat()
            out.append(("LOG_ENTRY", dict(id=i, num_logs=n, last_log_num=last, time_utc=int(st.st_mtime),
                                          size=st.st_size)))
        return out

    def _request(self, log_id: int, ofs: int, count: int) -> list[Out]:
        self._stop()
        if not self._list:
            self._list = list_logs(self.log_root)
        if not 0 <= log_id < len(self._list):
            return []
        p = self._list[log_id]
        try:
            fh = open(p, "rb")
        except OSError:
            return []
        size = os.fstat(fh.fileno()).st_size
        end = min(size, ofs + count)
        self._xfer = _Transfer(log_id, p, ofs, max(end, ofs), fh)
        return []

    def pump(self) -> list[Out]:
        """Next burst of LOG_DATA for the transfer in progress (empty when idle)."""
        x = self._xfer
        if x is None:
            return []
        out: list[Out] = []
        for _ in range(self.burst):
            n = min(LOG_DATA_CHUNK, x.end - x.ofs) if x.end > x.ofs else 0
            x.fh.seek(x.ofs)
            data = x.fh.read(n) if n > 0 else b""
            out.append(("LOG_DATA", dict(id=x.log_id, ofs=x.ofs, count=len(data),
                                         data=list(data) + [0] * (LOG_DATA_CHUNK - len(data)))))
            x.ofs += len(data)
            if len(data) < LOG_DATA_CHUNK or x.ofs >= x.end:
                # the last chunk of the request; a full-size last chunk is followed by nothing (the
                # client knows the size from LOG_ENTRY), as PX4 does
                self._stop()
                break
        return out
