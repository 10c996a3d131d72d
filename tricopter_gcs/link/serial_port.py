"""A raw serial port with os.open and termios (no pyserial): the one implementation behind the ground link
(``serial:/dev/ttyACM0:57600``) and the HITL bridge. Plain OS errors come out; callers map them to their own
error types."""
from __future__ import annotations

import errno
import os
import select
import time

__all__ = ["BAUDS", "open_raw", "read_some", "write_all"]

BAUDS = {9600: "B9600", 19200: "B19200", 38400: "B38400", 57600: "B57600", 115200: "B115200",
         230400: "B230400", 460800: "B460800", 500000: "B500000", 576000: "B576000", 921600: "B921600", 1000000: "B1000000",
         1500000: "B1500000", 2000000: "B2000000", 3000000: "B3000000"}


def open_raw(device: str, baud: int) -> int:
    """Open ``device`` non-blocking in raw mode at ``baud``. ValueError for an unsupported baud rate, OSError
    when it cannot be opened. A pty or an adapter without line settings keeps its defaults (raw bytes flow)."""
    import termios
    import tty

    name = BAUDS.get(int(baud))
    if name is None or not hasattr(termios, name):
        raise ValueError(f"unsupported baud rate {baud} (use one of {', '.join(map(str, sorted(BAUDS)))})")
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, name)
        attrs[4] = attrs[5] = speed  # ispeed, ospeed (USB CDC ports such as a Pixhawk's ignore them)
        attrs[2] |= termios.CLOCAL | termios.CREAD
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error:
        pass
    return fd


def read_some(fd: int, timeout_s: float, size: int = 65536) -> bytes | None:
    """Up to ``size`` bytes within ``timeout_s``: ``b""`` when nothing came, ``None`` at end of file."""
    r, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
    if not r:
        return b""
    try:
        data = os.read(fd, size)
    except BlockingIOError:
        return b""
    return data if data else None


def write_all(fd: int, data: bytes, timeout_s: float) -> None:
    """Write every byte; TimeoutError when the port stays blocked for ``timeout_s``."""
    view = memoryview(data)
    deadline = time.monotonic() + timeout_s
    while view:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"write blocked for {timeout_s:g} s") from None
            select.select([], [fd], [], 0.05)
        except InterruptedError:
            continue
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                continue
            raise
