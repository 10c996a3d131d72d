"""Junk datagrams for the "connecting survives junk" tests (issue 27): random bytes, truncated and oversized
MAVLink 2 frames, frames whose length byte lies, and bare MAVLink 2 start bytes, sent from a thread."""
from __future__ import annotations

import random
import socket
import threading
import time

from tricopter_gcs.link.param_wire import ParamCodec


def junk_datagrams(rng: random.Random) -> list[bytes]:
    """One of each kind (a heartbeat from system 1 as the model frame, so that the junk looks like the vehicle)."""
    hb = ParamCodec(source_system=1, source_component=1).encode(
        "HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=0, system_status=3, mavlink_version=3)
    wrong_len = bytearray(hb)
    wrong_len[1] = rng.choice([0, 1, 255, len(hb) - 12 + rng.randint(1, 9)])
    return [
        rng.randbytes(rng.randint(1, 300)),  # random bytes
        hb[:rng.randint(1, len(hb) - 1)],  # truncated frame
        hb + rng.randbytes(rng.randint(300, 1400)),  # oversized (frame + garbage)
        b"\xfd" * rng.randint(1, 600),  # start bytes only
        bytes(wrong_len),  # the length byte lies
        b"\xfd" + bytes([255]) + rng.randbytes(300),  # a 255-byte "payload" of noise
    ]


class JunkSender:
    """Sends junk datagrams to 127.0.0.1:``port`` for ``duration_s`` (as fast as ``rate_hz``) from a thread."""

    def __init__(self, port: int, duration_s: float = 3.0, rate_hz: float = 2000.0, seed: int = 1) -> None:
        self.port, self.duration_s, self.rate_hz = port, duration_s, rate_hz
        self.rng = random.Random(seed)
        self.sent = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        end = time.monotonic() + self.duration_s
        while time.monotonic() < end:
            for d in junk_datagrams(self.rng):
                try:
                    self.sock.sendto(d, ("127.0.0.1", self.port))
                    self.sent += 1
                except OSError:
                    pass
                time.sleep(1.0 / self.rate_hz)

    def __enter__(self) -> "JunkSender":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._thread.join(timeout=self.duration_s + 5)
        self.sock.close()
