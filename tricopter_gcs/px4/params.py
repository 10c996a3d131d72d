"""Typed PX4 parameters, parameter sets, float32-aware comparison and the upload plan.

PX4 has exactly two parameter types on the wire: INT32 (MAV_PARAM_TYPE 6) and REAL32 (9). A REAL32 value is
stored here already rounded to float32, so equality of two :class:`PX4Param` objects is the equality PX4 sees.

Pure code: no I/O.
"""
from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, Iterable, Iterator, Mapping

__all__ = [
    "ParamType",
    "PX4Param",
    "ParamSet",
    "ParamDiff",
    "PlannedChange",
    "UploadPlan",
    "float32",
    "float32_bits",
    "values_equal",
    "diff",
    "plan_upload",
    "is_valid_param_name",
    "PARAM_NAME_MAX_LEN",
]

PARAM_NAME_MAX_LEN = 16  # MAVLink param_id is char[16]
_NAME_RE = re.compile(r"^[A-Za-z0-9_]{1,16}$")
_F32 = struct.Struct("<f")
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


class ParamType(IntEnum):
    """MAV_PARAM_TYPE codes PX4 uses for its parameters."""

    INT32 = 6
    REAL32 = 9

    @classmethod
    def from_code(cls, code: "ParamType | int | str") -> "ParamType":
        """``6``/``9``, a ParamType, or the names ``INT32``, ``REAL32``/``FLOAT`` (PX4 metadata spelling)."""
        if isinstance(code, ParamType):
            return code
        if isinstance(code, str):
            key = code.strip().upper()
            if key in ("INT32", "INT"):
                return cls.INT32
            if key in ("REAL32", "FLOAT", "FLOAT32"):
                return cls.REAL32
            raise ValueError(f"unknown parameter type {code!r} (PX4 uses INT32 or FLOAT)")
        if isinstance(code, bool) or not isinstance(code, int):
            raise ValueError(f"unknown parameter type {code!r}")
        try:
            return cls(code)
        except ValueError:
            raise ValueError(
                f"unknown MAV_PARAM_TYPE code {code} (PX4 uses 6 = INT32 or 9 = REAL32)"
            ) from None


def float32(x: float) -> float:
    """``x`` rounded to the nearest float32 (as a Python float). Raises OverflowError beyond float32 range."""
    return _F32.unpack(_F32.pack(x))[0]


def float32_bits(x: float) -> int:
    """The float32 bit pattern of ``x`` as an unsigned 32-bit integer."""
    return struct.unpack("<I", _F32.pack(x))[0]


#: PX4's PWM output driver parameters (pwm_out's module.yaml): a board with PWM outputs has them, a SITL build
#: does not. Known PX4 names, so not "unknown", but never settable on a vehicle without the driver.
HARDWARE_ONLY_RE = re.compile(r"PWM_(MAIN|AUX)_(MIN|MAX|DIS|FAIL|TIM)\d+$")
HARDWARE_ONLY_WHY = "hardware PWM output parameter this vehicle lacks (a SITL build has no PWM driver)"


def is_hardware_only(name: str) -> bool:
    """Whether ``name`` is a PWM output driver parameter that only a board with PWM outputs has."""
    return HARDWARE_ONLY_RE.match(name) is not None


def is_valid_param_name(name: str) -> bool:
    """PX4 parameter names: 1-16 characters of ``A-Z a-z 0-9 _`` (MAVLink ``param_id`` is char[16])."""
    return isinstance(name, str) and bool(_NAME_RE.match(name))


def values_equal(a: int | float, b: int | float, type: ParamType | int) -> bool:
    """Equality as PX4 stores the value: exact for INT32; for REAL32 equal after rounding both to float32
    (so 0.17 equals 0.17000000178813934; +0.0 equals -0.0; NaN equals a NaN of the same bits)."""
    t = ParamType.from_code(type)
    if t is ParamType.INT32:
        return int(a) == int(b)
    fa, fb = float32(float(a)), float32(float(b))
    if math.isnan(fa) or math.isnan(fb):
        return float32_bits(fa) == float32_bits(fb)
    return fa == fb


@dataclass(frozen=True)
class PX4Param:
    """One PX4 parameter: ``name`` (<= 16 chars), ``value`` (int for INT32, float32-rounded float for REAL32)
    and ``type`` (:class:`ParamType`). Construction validates and normalises; invalid input raises ValueError."""

    name: str
    value: int | float
    type: ParamType

    def __post_init__(self) -> None:
        if not is_valid_param_name(self.name):
            raise ValueError(f"invalid PX4 parameter name {self.name!r} (1-16 characters A-Z a-z 0-9 _)")
        t = ParamType.from_code(self.type)
        object.__setattr__(self, "type", t)
        v = self.value
        if isinstance(v, bool):
            raise ValueError(f"{self.name}: boolean value {v!r}; use 0 or 1")
        if t is ParamType.INT32:
            if isinstance(v, float):
                if not v.is_integer():
                    raise ValueError(f"{self.name}: INT32 value {v!r} is not an integer")
                v = int(v)
            if not isinstance(v, int):
                raise ValueError(f"{self.name}: INT32 value must be an integer, got {type(v).__name__}")
            if not _INT32_MIN <= v <= _INT32_MAX:
                raise ValueError(f"{self.name}: INT32 value {v} outside [{_INT32_MIN}, {_INT32_MAX}]")
            object.__setattr__(self, "value", int(v))
        else:
            if not isinstance(v, (int, float)):
                raise ValueError(f"{self.name}: REAL32 value must be a number, got {type(v).__name__}")
            try:
                f = float32(float(v))
            except OverflowError:
                raise ValueError(f"{self.name}: REAL32 value {v!r} outside the float32 range") from None
            object.__setattr__(self, "value", f)

    def same_value(self, other: "PX4Param | int | float") -> bool:
        """Float32-aware equality of values (types must agree when ``other`` is a PX4Param)."""
        if isinstance(other, PX4Param):
            return other.type is self.type and values_equal(self.value, other.value, self.type)
        return values_equal(self.value, other, self.type)

    def with_value(self, value: int | float) -> "PX4Param":
        return PX4Param(self.name, value, self.type)

    def converted_to(self, type: ParamType | int) -> "PX4Param | None":
        """This value as type ``type`` when that is lossless (INT32 3 <-> REAL32 3.0), else None."""
        t = ParamType.from_code(type)
        if t is self.type:
            return self
        if t is ParamType.INT32:
            f = float(self.value)
            if math.isfinite(f) and f.is_integer() and _INT32_MIN <= f <= _INT32_MAX:
                return PX4Param(self.name, int(f), t)
            return None
        try:
            f = float32(float(self.value))
        except OverflowError:
            return None
        if f == self.value:
            return PX4Param(self.name, f, t)
        return None


class ParamSet(Mapping[str, PX4Param]):
    """An immutable mapping name -> :class:`PX4Param`. Duplicate names raise ValueError."""

    __slots__ = ("_d",)

    def __init__(self, params: Iterable[PX4Param] | Mapping[str, PX4Param] = ()) -> None:
        if isinstance(params, Mapping):
            params = params.values()
        d: dict[str, PX4Param] = {}
        for p in params:
            if not isinstance(p, PX4Param):
                raise TypeError(f"ParamSet holds PX4Param, got {type(p).__name__}")
            if p.name in d:
                raise ValueError(f"duplicate parameter {p.name}")
            d[p.name] = p
        self._d = d

    def __getitem__(self, name: str) -> PX4Param:
        return self._d[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"ParamSet({len(self._d)} params)"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ParamSet):
            return NotImplemented
        return self._d == other._d

    def __hash__(self) -> int:  # pragma: no cover - sets are rarely hashed
        return hash(frozenset(self._d.items()))

    def sorted(self) -> list[PX4Param]:
        """Parameters sorted by name (the order of QGC files)."""
        return [self._d[k] for k in sorted(self._d)]

    def updated(self, params: Iterable[PX4Param]) -> "ParamSet":
        """A new set with ``params`` added or replacing those of the same name."""
        d = dict(self._d)
        for p in params:
            d[p.name] = p
        return ParamSet(d.values())

    def subset(self, names: Iterable[str]) -> "ParamSet":
        return ParamSet(self._d[n] for n in names if n in self._d)

    def without(self, names: Iterable[str]) -> "ParamSet":
        drop = set(names)
        return ParamSet(p for n, p in self._d.items() if n not in drop)

    @classmethod
    def from_values(cls, values: Mapping[str, tuple[int | float, ParamType | int]]) -> "ParamSet":
        """Build from ``{name: (value, type)}``."""
        return cls(PX4Param(n, v, ParamType.from_code(t)) for n, (v, t) in values.items())


# --------------------------------------------------------------------------------------------------------
# diff


@dataclass(frozen=True)
class ParamDiff:
    """Differences between set A and set B (names sorted)."""

    changed: tuple[tuple[PX4Param, PX4Param], ...]  # (in A, in B), same type, different value
    type_mismatch: tuple[tuple[PX4Param, PX4Param], ...]  # (in A, in B), different types
    only_in_a: tuple[PX4Param, ...]
    only_in_b: tuple[PX4Param, ...]
    n_equal: int
    #: names whose types differ but whose values convert losslessly (INT32 -1 vs REAL32 -1.0, as a push
    #: converts them to the vehicle's type); compared as converted and counted in changed / n_equal
    converted: tuple[str, ...] = ()

    @property
    def is_empty(self) -> bool:
        return not (self.changed or self.type_mismatch or self.only_in_a or self.only_in_b)

    def to_dict(self) -> dict:
        def pv(p: PX4Param) -> dict:
            return {"name": p.name, "value": p.value, "type": p.type.name}

        return {
            "changed": [{"name": a.name, "a": a.value, "b": b.value, "type": a.type.name} for a, b in self.changed],
            "type_mismatch": [
                {"name": a.name, "a": a.value, "a_type": a.type.name, "b": b.value, "b_type": b.type.name}
                for a, b in self.type_mismatch
            ],
            "only_in_a": [pv(p) for p in self.only_in_a],
            "only_in_b": [pv(p) for p in self.only_in_b],
            "n_equal": self.n_equal,
        }


def diff(a: Mapping[str, PX4Param], b: Mapping[str, PX4Param], vehicle_side: str | None = None) -> ParamDiff:
    """Compare two parameter sets with float32-aware equality. Pure.

    Values of different types are compared after a lossless conversion, as a push converts a file's value to
    the vehicle's type: ``vehicle_side`` "a" or "b" names the side that is the vehicle (only the other side is
    converted, so a REAL32 1.5 in a file against an INT32 on the vehicle stays a type mismatch, as the push
    refuses it); None (two files) accepts either direction."""
    changed, mismatch, only_a, only_b, converted = [], [], [], [], []
    n_equal = 0
    for name in sorted(set(a) | set(b)):
        pa, pb = a.get(name), b.get(name)
        if pb is None:
            only_a.append(pa)
        elif pa is None:
            only_b.append(pb)
        elif pa.type is not pb.type:
            # as a push converts the file's value to the vehicle's type: either direction, if lossless
            conv_a = pa.converted_to(pb.type) if vehicle_side != "a" else None
            conv_b = pb.converted_to(pa.type) if vehicle_side != "b" else None
            if conv_a is None and conv_b is None:
                mismatch.append((pa, pb))
                continue
            converted.append(name)
            if (conv_a is not None and conv_a.same_value(pb)) or (conv_b is not None and conv_b.same_value(pa)):
                n_equal += 1
            else:
                changed.append((pa, pb))
        elif pa.same_value(pb):
            n_equal += 1
        else:
            changed.append((pa, pb))
    return ParamDiff(tuple(changed), tuple(mismatch), tuple(only_a), tuple(only_b), n_equal, tuple(converted))


# --------------------------------------------------------------------------------------------------------
# upload plan


@dataclass(frozen=True)
class PlannedChange:
    """One parameter to set: the vehicle's type, its current value and the target value (of that type)."""

    name: str
    type: ParamType
    current: int | float
    target: int | float
    reboot_required: bool = False

    @property
    def target_param(self) -> PX4Param:
        return PX4Param(self.name, self.target, self.type)

    @property
    def current_param(self) -> PX4Param:
        return PX4Param(self.name, self.current, self.type)


@dataclass(frozen=True)
class UploadPlan:
    """What a push would do. ``changes`` are sets in file order sorted by name; ``not_on_vehicle`` are
    desired parameters the vehicle does not (yet) have: they may appear after others change (CA_* after
    CA_ROTOR_COUNT) and are retried after a re-list; ``type_conflicts`` are (desired, vehicle) pairs whose value
    cannot be represented in the vehicle's type; ``converted`` lists names whose file type differed from the
    vehicle's but whose value converts losslessly (the vehicle's type is used)."""

    changes: tuple[PlannedChange, ...]
    unchanged: tuple[str, ...]
    not_on_vehicle: tuple[PX4Param, ...]
    type_conflicts: tuple[tuple[PX4Param, PX4Param], ...]
    converted: tuple[str, ...] = ()

    @property
    def is_noop(self) -> bool:
        return not self.changes and not self.not_on_vehicle

    @property
    def reboot_required(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.changes if c.reboot_required)

    def backup_set(self) -> ParamSet:
        """The vehicle's current values of every parameter the plan touches."""
        return ParamSet(c.current_param for c in self.changes)

    def target_set(self) -> ParamSet:
        return ParamSet(c.target_param for c in self.changes)

    def to_dict(self) -> dict:
        return {
            "changes": [
                {"name": c.name, "type": c.type.name, "current": c.current, "target": c.target,
                 "reboot_required": c.reboot_required}
                for c in self.changes
            ],
            "n_unchanged": len(self.unchanged),
            "not_on_vehicle": [{"name": p.name, "value": p.value, "type": p.type.name} for p in self.not_on_vehicle],
            "type_conflicts": [
                {"name": d.name, "file_value": d.value, "file_type": d.type.name, "vehicle_type": v.type.name}
                for d, v in self.type_conflicts
            ],
            "converted": list(self.converted),
            "reboot_required": list(self.reboot_required),
        }


def plan_upload(
    desired: Mapping[str, PX4Param],
    current: Mapping[str, PX4Param],
    reboot_required: Callable[[str], bool] | Iterable[str] = (),
) -> UploadPlan:
    """Plan a push of ``desired`` onto a vehicle whose parameters are ``current``. Pure.

    The type of each change is the vehicle's (PX4 silently ignores a PARAM_SET of the wrong type).
    ``reboot_required`` is a predicate or a collection of names (from PX4's metadata) that need a reboot.
    """
    if callable(reboot_required):
        needs_reboot = reboot_required
    else:
        names = frozenset(reboot_required)
        needs_reboot = names.__contains__
    changes, unchanged, missing, conflicts, converted = [], [], [], [], []
    for name in sorted(desired):
        want = desired[name]
        have = current.get(name)
        if have is None:
            missing.append(want)
            continue
        if want.type is not have.type:
            conv = want.converted_to(have.type)
            if conv is None:
                conflicts.append((want, have))
                continue
            converted.append(name)
            want = conv
        if have.same_value(want):
            unchanged.append(name)
        else:
            changes.append(PlannedChange(name, have.type, have.value, want.value, bool(needs_reboot(name))))
    return UploadPlan(tuple(changes), tuple(unchanged), tuple(missing), tuple(conflicts), tuple(converted))
