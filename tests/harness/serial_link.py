"""A serial line at a given baud rate between two pseudo-terminals, for PX4's serial MAVLink instance.

A pty passes bytes as fast as they come; a radio at 57600 baud passes 5760 bytes/s. :class:`ThrottledLine`
makes two pty pairs: PX4 opens :attr:`px4_dev`, the ground side opens :attr:`gcs_dev`, and a forwarder thread
copies the masters' bytes across at no more than ``baud / 10`` bytes/s each way (8N1), in bursts of at most
10 ms of the line, through a transmit buffer of a flight controller's size (:data:`TX_BUFFER_BYTES`).
Not a test module.
"""
from __future__ import annotations

import collections
import os
import select
import threading
import time
import tty
from typing import Any

__all__ = ["ThrottledLine", "start_px4_serial"]

#: the most a side may send at once: 16 bytes (a UART's FIFO), or 10 ms of the line where that is more, since
#: the forwarder, a Python thread on a loaded machine, wakes about every millisecond at best (a cap of 16 bytes
#: a wake held a 921600-baud line to 8 kB/s and dropped 20,714 of PX4's frames in a minute, measured)
BURST_BYTES = 16
BURST_S = 0.01
#: a Pixhawk UART's transmit buffer (NuttX TELEM ports: a few kB). PX4 checks its free space before each
#: message and skips a message that would not fit; a pty would instead queue 60 kB and more (10 s at 57600)
#: behind a slow reader, which no flight controller does. So the forwarder takes each side's bytes at once,
#: keeps whole frames up to this many bytes and drops the frames beyond, as PX4 does
TX_BUFFER_BYTES = 3000


class ThrottledLine:
    def __init__(self, baud: int, tx_buffer_bytes: int | None = None) -> None:
        self.baud = baud
        self.rate_B_s = baud / 10.0
        # at least a tenth of a second of the line: a USB port's buffers hold more than a TELEM UART's
        self.tx_buffer_bytes = tx_buffer_bytes or max(TX_BUFFER_BYTES, int(self.rate_B_s * 0.1))
        self.burst_bytes = max(BURST_BYTES, self.rate_B_s * BURST_S)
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
        self.frames_dropped = {"px4_to_gcs": 0, "gcs_to_px4": 0}
        self._stop = threading.Event()
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        from tricopter_gcs.link.router import FrameSplitter

        # per direction: source fd, destination fd, name, allowance (bytes), queue of frames, bytes queued,
        # the frame on the wire (what is left of it), its splitter
        dirs = [dict(src=self._m_px4, dst=self._m_gcs, name="px4_to_gcs"),
                dict(src=self._m_gcs, dst=self._m_px4, name="gcs_to_px4")]
        for d in dirs:
            d.update(allow=0.0, q=collections.deque(), queued=0, cur=b"", split=FrameSplitter())
        last = time.monotonic()
        while not self._stop.is_set():
            r, _, _ = select.select([d["src"] for d in dirs], [], [], max(0.0005, min(0.005, 1.0 / self.rate_B_s)))
            now = time.monotonic()
            dt, last = now - last, now
            for d in dirs:
                if d["src"] in r:   # the sender's UART takes what fits its transmit buffer, whole frames
                    try:
                        data = os.read(d["src"], 65536)
                    except OSError:
                        data = b""
                    for f in d["split"].feed(data):
                        if d["queued"] + len(f) > self.tx_buffer_bytes:
                            self.frames_dropped[d["name"]] += 1
                            continue
                        d["q"].append(f)
                        d["queued"] += len(f)
                d["allow"] = min(self.burst_bytes, d["allow"] + dt * self.rate_B_s)
                while d["allow"] >= 1.0 and (d["cur"] or d["q"]):
                    if not d["cur"]:
                        d["cur"] = d["q"].popleft()
                        d["queued"] -= len(d["cur"])
                    chunk = d["cur"][:int(d["allow"])]
                    try:
                        n = os.write(d["dst"], chunk)
                    except BlockingIOError:
                        n = 0
                    except OSError:
                        n = len(chunk)   # nobody on that side: the bytes are lost, as on a radio
                    if n == 0:
                        break
                    d["allow"] -= n
                    self.bytes[d["name"]] += n
                    d["cur"] = d["cur"][n:]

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
