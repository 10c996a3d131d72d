"""MAVSDK's own log lines, kept out of the terminal: collected for the results folder (``mavsdk.log``) and
passed to Python's logging (logger ``mavsdk``, shown with ``-v``) instead of MAVSDK's default printing on
stderr with terminal colour codes, which also lands in files and between JSON output."""
from __future__ import annotations

import contextlib
import logging
import re
import threading
import time
from typing import Iterator

__all__ = ["capture", "LEVELS"]

log = logging.getLogger("mavsdk")

#: MAVSDK level name -> Python logging level
LEVELS = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARN": logging.WARNING, "ERROR": logging.ERROR}
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@contextlib.contextmanager
def capture() -> Iterator[list[str]]:
    """While open, MAVSDK's log lines go into the yielded list (``HH:MM:SS LEVEL message (file:line)``, no
    colour codes) and to the ``mavsdk`` logger; MAVSDK prints nothing itself. A MAVSDK without the log
    callback leaves its default output alone."""
    lines: list[str] = []
    lock = threading.Lock()
    try:
        from mavsdk.logging import log_subscribe, log_unsubscribe
    except ImportError:
        yield lines
        return

    def on_log(level, message: str, file: str | None, line: int) -> bool:
        text = _ANSI.sub("", message or "").rstrip()
        where = f" ({file}:{line})" if file else ""
        stamp = time.strftime("%H:%M:%S")
        with lock:
            lines.append(f"{stamp} {level.name:<5} {text}{where}")
        log.log(LEVELS.get(level.name, logging.INFO), "%s%s", text, where)
        return True  # handled: no default printing

    log_subscribe(on_log)
    try:
        yield lines
    finally:
        try:
            log_unsubscribe()
        except Exception:  # pragma: no cover - library shutting down
            pass
