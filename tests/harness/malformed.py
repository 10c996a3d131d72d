"""Malformed input for the robustness tests: TOML documents written from mappings, mutations of a valid
document that make it invalid (wrong type, unknown key, absurd size, deep nesting, non-finite), and the check
that an error is one bounded line naming its source.

A mutation always makes the document invalid for a typed reader: a string where a number or true/false is
wanted, a non-integral float where a whole number is, a number where text is, a table or list in place of a
scalar, an unknown key, a 5,000-digit integer, an array nested 3,000 deep, NaN or infinity in place of a number.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from hypothesis import strategies as st

__all__ = ["Raw", "to_toml", "leaf_paths", "Mutation", "mutations", "check_message", "MESSAGE_BOUND",
           "HUGE_INT", "DEEP_ARRAY"]

#: the longest error line accepted (errors.cut keeps each quoted value to 80 characters)
MESSAGE_BOUND = 400
HUGE_INT = "9" * 5000
DEEP_ARRAY = "[" * 3000 + "]" * 3000


@dataclass(frozen=True)
class Raw:
    """A value written into the TOML text verbatim (a 5,000-digit integer, a nested array)."""

    text: str


def _key(k: str) -> str:
    bare = k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k)
    return k if bare else _value(k)


def _value(v: Any) -> str:
    if isinstance(v, Raw):
        return v.text
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        # JSON escapes quotes, backslashes and control characters as TOML does; DEL must be escaped in TOML
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v).__name__)


def to_toml(doc: dict[str, Any]) -> str:
    """TOML text of ``doc``: top-level scalars, then one ``[table]`` per dict (its dicts inline) and
    ``[[array]]`` entries for lists of dicts."""
    out = [f"{_key(k)} = {_value(v)}" for k, v in doc.items()
           if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for k, v in doc.items():
        if isinstance(v, dict):
            out.append(f"[{_key(k)}]")
            out += [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                out.append(f"[[{_key(k)}]]")
                out += [f"{_key(a)} = {_value(b)}" for a, b in item.items()]
    return "\n".join(out) + "\n"


def leaf_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a scalar or list-of-scalars value (dict keys and list indexes)."""
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in leaf_paths(v, prefix + (k,))]
    if isinstance(doc, list) and doc and all(isinstance(x, dict) for x in doc):
        return [p for i, v in enumerate(doc) for p in leaf_paths(v, prefix + (i,))]
    return [prefix]


def table_paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(doc, dict):
        out.append(prefix)
        for k, v in doc.items():
            out += table_paths(v, prefix + (k,))
    elif isinstance(doc, list) and doc and all(isinstance(x, dict) for x in doc):
        for i, v in enumerate(doc):
            out += table_paths(v, prefix + (i,))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> Any:
    """A deep copy of ``doc`` with ``path`` set to ``value``."""
    if not path:
        return value
    if isinstance(doc, dict):
        new = dict(doc)
    else:
        new = list(doc)
    new[path[0]] = _set(doc[path[0]], path[1:], value)
    return new


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "str"
    return "other"


_text = st.text(min_size=0, max_size=30).map(lambda s: "x" + s)  # never "none" (a valid timer group)
_long_text = st.integers(100_000, 300_000).map(lambda n: "y" * n)


def _wrong_for(v: Any, whole: bool) -> st.SearchStrategy:
    """Values of a type ``v``'s reader refuses (``whole``: the key takes whole numbers only)."""
    k = _kind(v)
    if k == "bool":
        return st.one_of(_text, st.integers(-3, 3), st.floats(allow_nan=False), st.just([True]))
    if k in ("int", "float"):
        wrong = [_text, _long_text, st.booleans(), st.just([1, 2]), st.just({"a": 1}),
                 st.just(Raw(HUGE_INT)), st.just(Raw(DEEP_ARRAY)), st.sampled_from([math.nan, math.inf, -math.inf])]
        if k == "int" and whole:
            wrong.append(st.integers(-100, 100).map(lambda i: i + 0.5))
        return st.one_of(*wrong)
    if k == "str":
        return st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(), st.just(["a"]), st.just({"a": 1}),
                         st.just(Raw(DEEP_ARRAY)))
    # a list (vectors, channels): a scalar, a list of strings, a deep array
    return st.one_of(st.integers(-5, 5), _text, st.just(["a", "b", "c"]), st.just(Raw(DEEP_ARRAY)))


def _names(last: str | int) -> tuple[str, ...]:
    """How a message may name the last path element: a key, or an array entry counted from 0 or from 1."""
    return (f"[{last}]", f"[{last + 1}]") if isinstance(last, int) else (str(last),)


@dataclass(frozen=True)
class Mutation:
    doc: dict
    what: str
    #: a name the error must contain (the key, or "line"/"TOML" for errors found while parsing)
    names: tuple[str, ...]


@st.composite
def mutations(draw, base: dict, *, whole: frozenset[str] = frozenset(), skip: frozenset[str] = frozenset()
              ) -> Mutation:
    """One invalid variant of the valid document ``base``. ``whole``: the keys that take whole numbers only
    (they also get non-integral floats; any other number key may hold a float). ``skip``: keys left alone."""
    kind = draw(st.sampled_from(["wrong_type", "unknown_key", "table_to_scalar"]))
    if kind == "wrong_type":
        path = draw(st.sampled_from([p for p in leaf_paths(base) if p and str(p[-1]) not in skip]))
        bad = draw(_wrong_for(_get(base, path), str(path[-1]) in whole))
        names = ("line", "TOML") if isinstance(bad, Raw) else _names(path[-1]) + ("TOML",)
        return Mutation(_set(base, path, bad), f"{'.'.join(map(str, path))} = {str(bad)[:40]!r}", names)
    if kind == "unknown_key":
        path = draw(st.sampled_from(table_paths(base)))
        name = draw(st.one_of(st.from_regex(r"[a-z_]{1,20}", fullmatch=True), st.just("k" * 5000)))
        tbl = _get(base, path)
        if name in tbl:
            name = name + "_zz"
        value = draw(st.one_of(st.integers(), _text, st.booleans()))
        return Mutation(_set(base, path, {**tbl, name: value}), f"unknown key {name[:40]!r} in {path}",
                        (name[:40],))
    # a whole table replaced by a scalar
    tables = [p for p in table_paths(base) if p]
    path = draw(st.sampled_from(tables))
    bad = draw(st.one_of(st.integers(), _text))
    return Mutation(_set(base, path, bad), f"table {path} = {str(bad)[:40]!r}", _names(path[-1]))


def check_message(msg: str, source: str, names: tuple[str, ...] = ()) -> None:
    """One line, bounded, naming ``source`` and (when given) one of ``names``."""
    assert "\n" not in msg, msg[:300]
    assert len(msg) <= MESSAGE_BOUND, f"{len(msg)} characters: {msg[:300]}"
    assert source in msg, msg
    if names:
        assert any(n in msg for n in names), f"none of {names} in {msg!r}"
    assert "Traceback" not in msg
