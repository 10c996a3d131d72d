"""A serial line at a given baud rate between two pseudo-terminals, for PX4's serial MAVLink instance.

A pty passes bytes as fast as they come; a radio at 57600 baud passes 5760 bytes/s. :class:`ThrottledLine`
makes two pty pairs: PX4 opens :attr:`px4_dev`, the ground side opens :attr:`gcs_dev`, and a forwarder thread
copies the masters' bytes across at no more than ``baud / 10`` bytes/s each way (8N1), with a burst of 16
bytes (a UART's FIFO). Bytes that do not fit wait in the kernel's pty buffers, as they wait in a radio's.
Not a test module.
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty
from typing import Any

__all__ = ["ThrottledLine", "start_px4_serial"]

BURST_BYTES = 16


class ThrottledLine:
    def __init__(self, baud: int) -> None:
        self.baud = baud
        self.rate_B_s = baud / 10.0
        self._fds: list[int] = []
        ends = []
        for _ in range(2):
            m, s = os.openpty()
            os.set_blocking(m, False)   # a side nobody reads must not block the forwarder
            tty.setraw(s)   # raw before anyone opens it: no echo, no line discipline (the slave stays open here
            self._fds += [m, s]   # so that the master never reads EIO between users)
            ends.append((m, os.ttyname(s)))
        (self._m_px4, self.px4_dev), (self._m_gcs, self.gcs_dev) = ends
        self.bytes = {"px4_to_gcs": 0, "gcs_to_px4": 0}
        self._stop = threading.Event()
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        dirs = [[self._m_px4, self._m_gcs, "px4_to_gcs", 0.0, b""], [self._m_gcs, self._m_px4, "gcs_to_px4", 0.0, b""]]
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt, last = now - last, now
            rlist = []
            for d in dirs:
                d[3] = min(BURST_BYTES, d[3] + dt * self.rate_B_s)
                if not d[4] and d[3] >= 1.0:
                    rlist.append(d[0])
            wlist = [d[1] for d in dirs if d[4]]
            # wake for the next byte's allowance at the latest
            r, w, _ = select.select(rlist, wlist, [], max(0.0005, min(0.01, 1.0 / self.rate_B_s)))
            for d in dirs:
                if d[0] in r:
                    try:
                        data = os.read(d[0], int(d[3]))
                    except OSError:
                        data = b""
                    d[3] -= len(data)
                    self.bytes[d[2]] += len(data)
                    d[4] = data
                if d[4] and (d[1] in w or d[0] in r):
                    try:
                        n = os.write(d[1], d[4])
                    except BlockingIOError:
                        n = 0
                    except OSError:
                        n = len(d[4])   # nobody on that side: the bytes are lost, as on a radio
                    d[4] = d[4][n:]

    def close(self) -> None:
        self._stop.set()
        self.t.join(2.0)
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "ThrottledLine":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def start_px4_serial(rootfs, instance: int, device: str, baud: int, mode: str = "config") -> str:
    """``bin/px4-mavlink --instance N start -d DEVICE -b BAUD -m MODE`` in a running PX4's rootfs; its output."""
    import subprocess

    p = subprocess.run([str(rootfs / "bin" / "px4-mavlink"), "--instance", str(instance), "start", "-d", device,
                        "-b", str(baud), "-m", mode], cwd=rootfs, capture_output=True, text=True, timeout=30)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    return out
