"""Parameter file formats as text transforms: QGroundControl ``.params`` and PX4 NSH ``param set`` scripts.

* :func:`parse_qgc_params` / :func:`format_qgc_params`: the QGC tab format, 5 columns
  ``vehicle-id  component-id  NAME  value  MAV_PARAM_TYPE``. Both header variants are read (current QGC and the
  very old ``# MAV ID  COMPONENT ID  PARAM NAME  VALUE (FLOAT)``), CRLF or LF, with or without a UTF-8 BOM.
  Rows of other components (QGC writes e.g. component 2 and 3 rows for cameras/gimbals) are kept apart in
  :attr:`QgcHeader.other_components`; the main set is the autopilot component's.
* :func:`format_qgc_params` writes the current QGC header, rows sorted by name, INT32 as integers and REAL32
  as the shortest decimal that round-trips the float32, so files diff cleanly.
* :func:`parse_nsh` reads ``param set NAME VALUE`` and ``param set-default [-s] NAME VALUE`` lines. NSH has no
  type column: a value written as an integer is taken as INT32, anything else as REAL32; the upload plan
  converts losslessly to the vehicle's type (``plan_upload``).

Errors raise :class:`~tricopter_gcs.errors.InputError` naming the source and the line. Pure: str in, str out.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np

from tricopter_gcs.errors import InputError, cut
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType, float32, is_valid_param_name

__all__ = [
    "QgcHeader",
    "NshScript",
    "parse_qgc_params",
    "format_qgc_params",
    "format_float32",
    "parse_nsh",
    "parse_param_text",
    "AUTOPILOT_COMPONENT_ID",
]

AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1

_INT_RE = re.compile(r"^[+-]?\d+$")
_FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


@dataclass(frozen=True)
class QgcHeader:
    """What a QGC ``.params`` header says (fields None when absent) plus rows of other components."""

    vehicle_id: int = 1
    component_id: int = AUTOPILOT_COMPONENT_ID
    stack: str | None = None  # "PX4 Pro"
    vehicle_type: str | None = None  # "Multi-Rotor"
    version: str | None = None  # "1.16.0 official"
    git_revision: str | None = None
    other_components: Mapping[int, ParamSet] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "vehicle_id": self.vehicle_id,
            "component_id": self.component_id,
            "stack": self.stack,
            "vehicle_type": self.vehicle_type,
            "version": self.version,
            "git_revision": self.git_revision,
            "other_components": {str(k): len(v) for k, v in self.other_components.items()},
        }


def format_float32(x: float) -> str:
    """Shortest decimal that reads back as the same float32 (``0.15`` for float32(0.15), ``1.0`` for 1)."""
    f = np.float32(x)
    if not np.isfinite(f):
        raise ValueError(f"cannot write non-finite value {x!r} to a parameter file")
    a = abs(float(f))
    if a == 0.0 or 1e-5 <= a < 1e16:
        return np.format_float_positional(f, unique=True, trim="0")
    return np.format_float_scientific(f, unique=True, trim="0")


def _strip_text(text: str) -> str:
    if text.startswith("\ufeff"):
        text = text[1:]
    return text


def _parse_value(tok: str, t: ParamType, where: str, name: str) -> int | float:
    if t is ParamType.INT32:
        if not _INT_RE.match(tok):
            raise InputError(f"{where}: {name}: INT32 value {cut(tok)} is not an integer")
        # more than 12 digits is out of range anyway (and int() refuses over 4300 digits)
        v = int(tok) if len(tok) <= 12 else 2**63
        if not -(2**31) <= v <= 2**31 - 1:
            raise InputError(f"{where}: {name}: INT32 value {cut(tok)} outside [-2147483648, 2147483647]")
        return v
    if not _FLOAT_RE.match(tok):
        if tok.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            raise InputError(f"{where}: {name}: value {cut(tok)} is not a finite number")
        raise InputError(f"{where}: {name}: REAL32 value {cut(tok)} is not a number")
    v = float(tok)
    try:
        f = float32(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise InputError(f"{where}: {name}: REAL32 value {cut(tok)} outside the float32 range")
    return f


def parse_qgc_params(text: str, source: str = "<text>") -> tuple[ParamSet, QgcHeader]:
    """Parse a QGC ``.params`` file. Returns the autopilot component's parameters and the header.

    Rejected with the line number: a row without exactly 5 TAB-separated columns, a bad id, an invalid name,
    a type code other than 6/9, a value that does not parse for its type, NaN/inf, a duplicate name, rows of
    two different vehicle ids.
    """
    text = _strip_text(text)
    header: dict[str, str] = {}
    rows: dict[int, dict[str, tuple[PX4Param, int]]] = {}
    vehicle_ids: dict[int, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r\n")
        where = f"{source}:{lineno}"
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            m = re.match(r"^\s*#\s*(Stack|Vehicle|Version|Git Revision)\s*:\s*(.*?)\s*$", line)
            if m:
                header[m.group(1)] = m.group(2)
            m = re.match(r"^\s*#\s*Onboard parameters for [Vv]ehicle\s+(\d{1,3})\b", line)
            if m:
                header["vehicle_id"] = m.group(1)
            continue
        cols = line.rstrip(" ").split("\t")
        if len(cols) != 5:
            raise InputError(
                f"{where}: expected 5 TAB-separated columns (vehicle component name value type), got {len(cols)}"
            )
        sys_s, comp_s, name, val_s, type_s = (c.strip() for c in cols)
        try:
            if len(sys_s) > 6 or len(comp_s) > 6:
                raise ValueError
            sysid, compid = int(sys_s), int(comp_s)
        except ValueError:
            raise InputError(f"{where}: vehicle id {cut(sys_s)} and component id {cut(comp_s)} must be integers 0..255") from None
        if not (0 <= sysid <= 255 and 0 <= compid <= 255):
            raise InputError(f"{where}: vehicle id {sysid} / component id {compid} outside 0..255")
        if not is_valid_param_name(name):
            raise InputError(f"{where}: invalid parameter name {cut(name)} (1-16 characters A-Z a-z 0-9 _)")
        try:
            t = ParamType.from_code(int(type_s) if len(type_s) <= 6 else -1)
        except ValueError:
            raise InputError(
                f"{where}: {name}: unknown type code {cut(type_s)} (PX4 uses 6 = INT32 or 9 = REAL32)"
            ) from None
        value = _parse_value(val_s, t, where, name)
        vehicle_ids.setdefault(sysid, lineno)
        if len(vehicle_ids) > 1:
            first = next(iter(vehicle_ids))
            raise InputError(
                f"{where}: rows for vehicle {sysid} after rows for vehicle {first} (line {vehicle_ids[first]}); "
                "one file holds one vehicle"
            )
        comp_rows = rows.setdefault(compid, {})
        if name in comp_rows:
            raise InputError(f"{where}: duplicate parameter {name} (first on line {comp_rows[name][1]})")
        comp_rows[name] = (PX4Param(name, value, t), lineno)
    if not rows:
        raise InputError(f"{source}: no parameter rows")
    main_comp = AUTOPILOT_COMPONENT_ID if AUTOPILOT_COMPONENT_ID in rows else min(rows)
    params = ParamSet(p for p, _ in rows[main_comp].values())
    others = {c: ParamSet(p for p, _ in r.values()) for c, r in sorted(rows.items()) if c != main_comp}
    vid = next(iter(vehicle_ids)) if vehicle_ids else int(header.get("vehicle_id", 1))
    hdr = QgcHeader(
        vehicle_id=vid,
        component_id=main_comp,
        stack=header.get("Stack"),
        vehicle_type=header.get("Vehicle"),
        version=header.get("Version"),
        git_revision=header.get("Git Revision"),
        other_components=others,
    )
    return params, hdr


def _format_value(p: PX4Param) -> str:
    if p.type is ParamType.INT32:
        return str(int(p.value))
    if not math.isfinite(p.value):  # a vehicle may hold one; written as is (the reader rejects it on input)
        return "nan" if math.isnan(p.value) else ("inf" if p.value > 0 else "-inf")
    return format_float32(p.value)


def format_qgc_params(params: Mapping[str, PX4Param] | Iterable[PX4Param], header: QgcHeader | None = None) -> str:
    """QGC ``.params`` text: current QGC header, then rows sorted by (component, name), LF line ends."""
    h = header if header is not None else QgcHeader()
    if isinstance(params, Mapping):
        plist = list(params.values())
    else:
        plist = list(params)
    lines = [
        f"# Onboard parameters for Vehicle {h.vehicle_id}",
        "#",
        f"# Stack: {h.stack or 'PX4 Pro'}",
        f"# Vehicle: {h.vehicle_type or 'Multi-Rotor'}",
        f"# Version: {h.version or 'unknown'}",
        f"# Git Revision: {h.git_revision or 'unknown'}",
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    groups = [(h.component_id, plist)] + [(c, list(ps.values())) for c, ps in sorted(h.other_components.items())]
    for comp, ps in sorted(groups, key=lambda g: g[0]):
        seen: set[str] = set()
        for p in sorted(ps, key=lambda q: q.name):
            if p.name in seen:
                raise ValueError(f"duplicate parameter {p.name} for component {comp}")
            seen.add(p.name)
            lines.append(f"{h.vehicle_id}\t{comp}\t{p.name}\t{_format_value(p)}\t{int(p.type)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------------
# NSH


@dataclass(frozen=True)
class NshScript:
    """Parameters of an NSH script; ``defaults_only`` names came from ``param set-default``; ``ignored`` are
    line numbers of other shell commands (``. ${R}etc/init.d/rc.mc_defaults``, ``set VAR``...), skipped."""

    params: ParamSet
    defaults_only: frozenset[str]
    ignored: tuple[int, ...]


_NSH_RE = re.compile(r"^param\s+(set|set-default)\s+(.*)$")


def parse_nsh(text: str, source: str = "<text>") -> NshScript:
    """Parse ``param set NAME VALUE`` / ``param set-default [-s] NAME VALUE`` lines (comments ``#`` and other
    shell commands are skipped; a malformed ``param set`` line or a repeated name raises InputError)."""
    text = _strip_text(text)
    found: dict[str, tuple[PX4Param, int]] = {}
    defaults: set[str] = set()
    ignored: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        where = f"{source}:{lineno}"
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _NSH_RE.match(line)
        if not m:
            if re.match(r"^param(\s|$)", line):
                raise InputError(f"{where}: unsupported param command {cut(line)} (use 'param set NAME VALUE')")
            ignored.append(lineno)
            continue
        cmd, rest = m.group(1), m.group(2).split()
        if cmd == "set-default" and rest and rest[0] == "-s":
            rest = rest[1:]
        if cmd == "set" and len(rest) == 3 and rest[2] == "fail":
            rest = rest[:2]
        if len(rest) != 2:
            raise InputError(f"{where}: expected 'param {cmd} NAME VALUE', got {cut(line)}")
        name, tok = rest
        if not is_valid_param_name(name):
            raise InputError(f"{where}: invalid parameter name {cut(name)} (1-16 characters A-Z a-z 0-9 _)")
        t = ParamType.INT32 if _INT_RE.match(tok) else ParamType.REAL32
        value = _parse_value(tok, t, where, name)
        if name in found:
            raise InputError(f"{where}: duplicate parameter {name} (first on line {found[name][1]})")
        found[name] = (PX4Param(name, value, t), lineno)
        if cmd == "set-default":
            defaults.add(name)
    if not found:
        raise InputError(f"{source}: no 'param set' lines")
    return NshScript(ParamSet(p for p, _ in found.values()), frozenset(defaults), tuple(ignored))


def parse_param_text(text: str, source: str = "<text>") -> tuple[ParamSet, QgcHeader | None]:
    """Either format, told apart by content: TAB-separated rows are QGC, ``param set`` lines are NSH."""
    body = [ln for ln in _strip_text(text).splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if body and all(re.match(r"^\s*param(\s|$)", ln) or "\t" not in ln for ln in body) and any(
        re.match(r"^\s*param\s", ln) for ln in body
    ):
        return parse_nsh(text, source).params, None
    return parse_qgc_params(text, source)
