"""Exceptions that the CLI turns into a one-line message and an exit code."""
from __future__ import annotations

__all__ = ["InputError", "LinkError", "VerificationError"]


class InputError(ValueError):
    """Bad user input (file, line, key, value). The CLI prints the message on one line and exits 2."""

    exit_code = 2


class LinkError(RuntimeError):
    """No vehicle, or the link was lost. The CLI exits 3."""

    exit_code = 3


class VerificationError(RuntimeError):
    """An operation on the vehicle could not be verified (and was rolled back). The CLI exits 1."""

    exit_code = 1
