"""One line on stderr when a command starts compiling numba kernels, so that a first run does not look hung.

The model, the plant and the analysis are numba kernels cached on disk (``tricopter_gcs.kernel_cache_dir``).
The first command that uses them after an install or an upgrade compiles them: tens of seconds without
output. numba announces every compilation that misses its cache with a ``numba:compile`` event (a kernel
loaded from the cache raises none), so the line comes exactly when something is compiled, once per
process, and never on a run that compiles nothing (bad input included).
"""
from __future__ import annotations

import sys
import threading
from typing import Any

__all__ = ["NOTICES", "notice_text", "before", "after"]

#: command -> what it compiles and roughly how long that takes once (idle 2-core machine; longer when busy)
NOTICES = {
    "generate": "the model's and PX4 allocation's kernels once (~40 s)",
    "simulate": "the model's kernels once (~40 s)",
    "tune": "the model's kernels once (~40 s)",
    "report": "the analysis kernels once (~10 s)",
    "sitl": "the simulation's kernels once (~40 s)",
}


def _command(args: Any) -> str | None:
    c = getattr(args, "command", None)
    if c == "sitl" and getattr(args, "sitl_command", None) not in ("bridge", "vehicle", "up"):
        return None
    return c if c in NOTICES else None


def notice_text(command: str) -> str:
    return f"compiling {NOTICES[command]}; later runs reuse them...\n"


def _notice(text: str, stream: Any) -> Any:
    """A numba event listener (numba wants its own base class) that writes ``text`` at the first compilation."""
    from numba.core import event

    class Notice(event.Listener):
        def __init__(self) -> None:
            self.said = False
            self._lock = threading.Lock()

        def on_start(self, ev: Any) -> None:
            with self._lock:
                if self.said:
                    return
                self.said = True
            stream.write(text)
            stream.flush()

        def on_end(self, ev: Any) -> None:
            pass

    return Notice()


_active: list[Any] = []


def before(args: Any, stream: Any = None) -> None:
    """Listen for numba compilations while the command runs (commands that have kernels only)."""
    command = _command(args)
    if command is None:
        return
    from numba.core import event

    n = _notice(notice_text(command), stream if stream is not None else sys.stderr)
    event.register("numba:compile", n)
    _active.append(n)


def after(args: Any = None, rc: int = 0) -> None:
    """Stop listening (called however the command ended)."""
    if not _active:
        return
    from numba.core import event

    while _active:
        event.unregister("numba:compile", _active.pop())
