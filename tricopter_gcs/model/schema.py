"""Strict reading of nested TOML mappings: unknown keys, missing keys and bad values are errors.

Pure: takes a mapping (already parsed) and the name of its source for messages.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from tricopter_gcs.errors import InputError

__all__ = ["Section"]


class Section:
    """One table of a TOML document, read key by key; ``done()`` rejects any key not read."""

    def __init__(self, data: Mapping[str, Any], source: str, path: str = "") -> None:
        if not isinstance(data, Mapping):
            raise InputError(f"{source}: [{path}] must be a table, got {type(data).__name__}")
        self._data = data
        self._source = source
        self._path = path
        self._seen: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def has(self, key: str) -> bool:
        return key in self._data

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
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be finite, got {v!r}")
        if positive and v <= 0.0:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be > 0, got {v!r}")
        if nonnegative and v < 0.0:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be >= 0, got {v!r}")
        if lo is not None and v < lo:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise InputError(f"{self._source}: key '{self._key(key)}' must be <= {hi}, got {v!r}")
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
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a list of {dim}-vectors, got {v!r}")
        if len(v) < min_count or (max_count is not None and len(v) > max_count):
            span = f"{min_count}" if max_count == min_count else f"{min_count} to {max_count}" if max_count else f"at least {min_count}"
            raise InputError(f"{self._source}: key '{self._key(key)}' must hold {span} vectors, got {len(v)}")
        out = []
        for i, item in enumerate(v):
            ok = isinstance(item, list) and len(item) == dim and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(float(c)) for c in item)
            if not ok:
                raise InputError(f"{self._source}: key '{self._key(key)}[{i}]' must be {dim} finite numbers, got {item!r}")
            out.append(tuple(float(c) for c in item))
        return out

    def text(self, key: str, default: str | None = None) -> str:
        if key not in self._data:
            if default is not None:
                self._seen.add(key)
                return default
            raise InputError(f"{self._source}: missing key '{self._key(key)}'")
        self._seen.add(key)
        v = self._data[key]
        if not isinstance(v, str):
            raise InputError(f"{self._source}: key '{self._key(key)}' must be a string, got {v!r}")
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
            raise InputError(f"{self._source}: key '{self._key(key)}' must be true or false, got {v!r}")
        return v

    def done(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise InputError(f"{self._source}: unknown key '{self._key(unknown[0])}'")
