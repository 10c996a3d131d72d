"""The one start / wait-for-ready / stop ladder of every process the tests start (`sitl up`, `sitl bridge`,
`sitl vehicle`, `hover-test`, PX4 through `sitl up --autopilot px4`).

Stopping is a ladder: the first signal (SIGINT: a clean stop that writes the summary and renames the
ground truth; SIGTERM for processes that stop on it), then SIGTERM, then SIGKILL, each after its wait, so
that no process outlives its test whatever state it is in.
"""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from harness.paths import env as _env

__all__ = ["start", "wait_until", "wait_ready_line", "stop", "READY_MARK", "READY_TIMEOUT_S"]

#: the line `sitl up` prints on stderr when the loop is ready for ground tools
READY_MARK = "sitl up: ready"
#: how long `sitl up` may take to get ready (real PX4: boot, parameter push, restart, EKF origin); the
#: PX4 loops measured about 60 s idle, more beside other loops
READY_TIMEOUT_S = 240.0


def start(cmd: Sequence[str], *, cwd: Path | str | None = None, stdout: Any = subprocess.PIPE,
          stderr: Any = subprocess.PIPE, text: bool = True, **kw: Any) -> subprocess.Popen:
    """``cmd`` as a subprocess in ``cwd`` with this repository first on PYTHONPATH (:func:`harness.paths.env`)."""
    kw.setdefault("env", _env())
    return subprocess.Popen(list(cmd), cwd=None if cwd is None else str(cwd), stdout=stdout, stderr=stderr,
                            text=text, **kw)


def wait_until(cond: Callable[[], Any], *, proc: subprocess.Popen | None, timeout_s: float, what: str,
               output: Callable[[], str] = lambda: "", poll_s: float = 0.2) -> Any:
    """Poll ``cond`` until it returns something true (returned); AssertionError with ``output()`` when ``proc``
    exits first or ``timeout_s`` of wall time pass."""
    end = time.monotonic() + timeout_s
    while True:
        r = cond()
        if r:
            return r
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the process exited with {proc.returncode} first:\n{output()[-3000:]}")
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {timeout_s} s:\n{output()[-3000:]}")
        time.sleep(poll_s)


def wait_ready_line(proc: subprocess.Popen, text: Callable[[], str], timeout_s: float,
                    mark: str = READY_MARK) -> str:
    """The first line of ``text()`` (the process's stderr so far) that starts with ``mark``."""
    def line() -> str | None:
        for ln in text().splitlines():
            if ln.startswith(mark):
                return ln
        return None
    return wait_until(line, proc=proc, timeout_s=timeout_s, what=f"'{mark}'", output=text, poll_s=0.25)


def stop(proc: subprocess.Popen, first: int = signal.SIGINT, wait_s: float = 60.0, *, term_s: float = 20.0,
         kill_s: float = 10.0, read: bool = True) -> tuple[str, str]:
    """Stop ``proc``: ``first`` then wait ``wait_s``, SIGTERM then ``term_s``, SIGKILL then ``kill_s``; returns
    what it wrote on its pipes (``read=False``: only wait, for a process whose pipes another thread reads).
    A process that has exited already is only read."""
    ladder = [(first, wait_s)]
    if first != signal.SIGTERM:
        ladder.append((signal.SIGTERM, term_s))
    ladder.append((signal.SIGKILL, kill_s))
    for sig, wait in ladder:
        if proc.poll() is None:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
        try:
            if read:
                out, err = proc.communicate(timeout=wait)
                return out or "", err or ""
            proc.wait(timeout=wait)
            return "", ""
        except subprocess.TimeoutExpired:
            continue
    return "", ""
