"""Strict reading of nested TOML mappings: unknown keys, missing keys and bad values are errors.

Pure: takes a mapping (already parsed) and the name of its source for messages.
"""
from __future__ import annotations

import math
import tomllib
from typing import Any, Mapping

from tricopter_gcs.errors import InputError, cut

__all__ = ["Section", "parse_toml"]


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse a TOML document; every failure is one InputError line naming ``source`` (and the line where
    tomllib says). Beside syntax errors tomllib raises RecursionError on deeply nested arrays or tables and
    ValueError on an integer of more than Python's 4300-digit limit; both are bad input, not crashes."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: invalid TOML: {cut(str(exc), 200)[1:-1]}") from None
    except RecursionError:
        raise InputError(f"{source}: invalid TOML: nested too deeply") from None
    except ValueError:  # int() over Python's digit limit
        line = _line_of_long_number(text)
        where = f" line {line}:" if line else ""
        raise InputError(f"{source}:{where} invalid TOML: an integer of more than 4000 digits") from None


def _line_of_long_number(text: str) -> int | None:
    import re

    m = re.search(r"[0-9_]{4000,}", text)
    return text.count("\n", 0, m.start()) + 1 if m else None


def _finite_float(v: int | float) -> float:
    """``float(v)``, or inf for an integer beyond the float range (float() raises OverflowError there)."""
    try:
        return float(v)
    except OverflowError:
        return math.inf


class Section:
    """One table of a TOML document, read key by key; ``done()`` rejects any key not read."""

    def __init__(self, data: Mapping[str, Any], source: str, path: str = "") -> None:
        if not isinstance(data, Mapping):
            raise InputError(f"{source}: [{path if len(path) <= 80 else cut(path)}] must be a table, got {cut(data)}")
        self._data = data
        self._source = source
        self._path = path
        self._seen: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    def raw(self, key: str) -> Any:
        """The value as parsed (marked as read); the caller types it."""
        self._seen.add(key)
        return self._data[key]

    def section(self, key: str, optional: bool = False) -> "Section | None":
        if key not in self._data:
            if optional:
                self._seen.add(key)
                return None
            raise InputError(f"{self._source}: missing table [{self._key(key)}]")
        self._seen.add(key)
        return Section(self._data[key], self._source, self._key(key))

    def number(
        self,
        key: str,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        default: float | None = None,
        lo: float | None = None,
        hi: float | None = None,
    ) -> float:
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return float(default)
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a number, got {cut(v)}")
        v = _finite_float(v)
        if not math.isfinite(v):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be finite, got {cut(v)}")
        if positive and v <= 0.0:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be > 0, got {cut(v)}")
        if nonnegative and v < 0.0:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be >= 0, got {cut(v)}")
        if lo is not None and v < lo:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be >= {lo}, got {cut(v)}")
        if hi is not None and v > hi:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be <= {hi}, got {cut(v)}")
        return v

    def vectors(self, key: str, *, dim: int = 3, min_count: int = 1, max_count: int | None = None,
                default: list | None = None) -> list[tuple[float, ...]]:
        """A list of ``dim``-vectors of finite numbers, e.g. ``[[0.1, 0.2, 0.3], [...]]``."""
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return [tuple(float(c) for c in v) for v in default]
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if not isinstance(v, list):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a list of {dim}-vectors, got {cut(v)}")
        if len(v) < min_count or (max_count is not None and len(v) > max_count):
            span = f"{min_count}" if max_count == min_count else f"{min_count} to {max_count}" if max_count else f"at least {min_count}"
            raise InputError(f"{self._source}: key '{self._key(key)}' must hold {span} vectors, got {len(v)}")
        out = []
        for i, item in enumerate(v):
            ok = isinstance(item, list) and len(item) == dim and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(_finite_float(c)) for c in item)
            if not ok:
                raise InputError(f"{self._source}: key '{self._key(key)}[{i}]' must be {dim} finite numbers, got {cut(item)}")
            out.append(tuple(float(c) for c in item))
        return out

    def integer(self, key: str, *, default: int | None = None, lo: int | None = None,
                hi: int | None = None) -> int:
        """A whole number (a float such as 1.9 is refused, not truncated; true/false are not numbers)."""
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return int(default)
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        return self._int(self._key(key), self._data[key], lo, hi)

    def _int(self, name: str, v: Any, lo: int | None, hi: int | None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise InputError(f"{self._source}: key '{name}' must be a whole number, got {cut(v)}")
        if lo is not None and v < lo:
            raise InputError(f"{self._source}: key '{name}' must be >= {lo}, got {cut(v)}")
        if hi is not None and v > hi:
            raise InputError(f"{self._source}: key '{name}' must be <= {hi}, got {cut(v)}")
        return v

    def integers(self, key: str, *, count: int, default: tuple[int, ...] | None = None, lo: int | None = None,
                 hi: int | None = None) -> tuple[int, ...]:
        """A list of exactly ``count`` whole numbers."""
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return tuple(default)
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if not isinstance(v, list) or len(v) != count:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a list of {count} whole numbers, "
                             f"got {cut(v)}")
        return tuple(self._int(f"{self._key(key)}[{i}]", x, lo, hi) for i, x in enumerate(v))

    def text(self, key: str, default: str | None = None) -> str:
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return default
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if not isinstance(v, str):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a string, got {cut(v)}")
        return v

    def boolean(self, key: str, default: bool | None = None) -> bool:
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return default
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if not isinstance(v, bool):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be true or false, got {cut(v)}")
        return v

    def done(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise InputError(f"{self._source}: unknown key {cut(self._key(unknown[0]))}")
