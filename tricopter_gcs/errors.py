"""Exceptions that the CLI turns into a one-line message and an exit code."""
from __future__ import annotations

__all__ = ["InputError", "LinkError", "VerificationError", "cut", "MESSAGE_MAX", "MESSAGE_TAIL"]

#: the longest value a message quotes, and the longest one-line message the CLI prints (an overlong one loses
#: its middle, so that its end, where a restore command stands, is kept whole)
VALUE_MAX = 80
MESSAGE_MAX = 900
MESSAGE_TAIL = 500


def cut(value: object, limit: int = VALUE_MAX) -> str:
    """``repr(value)`` for a message, one line and at most ``limit`` characters (then ``...``), so that a
    20 MB value does not become a 20 MB error line. Strings are cut before ``repr`` to keep it cheap."""
    if isinstance(value, (str, bytes)) and len(value) > limit:
        text = repr(value[:limit])
    else:
        try:
            text = repr(value)
        except (ValueError, RecursionError):  # e.g. an int over Python's digit limit, a deeply nested list
            text = f"<{type(value).__name__}>"
    # a str's repr is one line already (its spaces are the value's: '  ' stays '  '); another object's may not be
    text = text.replace("\r", " ").replace("\n", " ")
    return text if len(text) <= limit else text[:limit] + "..."


class InputError(ValueError):
    """Bad user input (file, line, key, value). The CLI prints the message on one line and exits 2."""

    exit_code = 2


class LinkError(RuntimeError):
    """No vehicle, or the link was lost. The CLI exits 3."""

    exit_code = 3


class VerificationError(RuntimeError):
    """An operation on the vehicle could not be verified (and was rolled back). The CLI exits 1."""

    exit_code = 1
