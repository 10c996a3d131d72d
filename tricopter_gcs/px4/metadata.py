"""The PX4 parameter table the project keeps for each PX4 version it targets (names, types, ranges).

The tables live as package data in ``tricopter_gcs/px4/tables/params-v<version>.json``. They cover every
parameter the toolkit generates and every parameter a tricopter configuration sets (control allocation,
output functions, rate/attitude/position controllers, EKF2 flow and range aiding, commander arming,
land detector, system). They are not a full copy of PX4's ~1800 parameters.

Source of the values (see ``source`` and ``notes`` inside each JSON file):

* v1.16: PX4's published parameter metadata of release v1.16.0 (``parameters.json`` that PX4's build
  generates from each module's ``module.yaml`` / ``*_params.c``; the same data as the parameter reference
  page of docs.px4.io), for the selected names. Hardware-only output parameters (``PWM_MAIN_MIN/MAX/DIS/
  FAIL/TIMn``), absent from a SITL build's metadata, are written from ``src/drivers/pwm_out/module.yaml``.
* v1.14 and v1.15: the v1.16 entries with the differences found in PX4's source history applied (for
  example ``EKF2_OF_CTRL`` defaults to 0 before v1.16, ``MC_YAW_TQ_CUTOFF`` only exists from v1.16).

``tests/test_px4_metadata.py`` checks the v1.16 table against PX4's own metadata file where that is present.

Pure code: the only "I/O" is reading the module's own package data through :mod:`importlib.resources`,
done in :func:`_load_table` alone.
"""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Iterable, Literal, Mapping

from tricopter_gcs.errors import InputError, cut

__all__ = [
    "SUPPORTED_PX4_VERSIONS",
    "ParamMeta",
    "param_table",
    "check_params",
    "check_param",
    "normalise_version",
    "table_source",
]

#: PX4 releases the project targets (major.minor). "1.16.0", "v1.16" and "1.16" all name the 1.16 table.
SUPPORTED_PX4_VERSIONS: tuple[str, ...] = ("1.14", "1.15", "1.16")


@dataclass(frozen=True)
class ParamMeta:
    """One PX4 parameter as the table describes it.

    ``default``, ``min`` and ``max`` are in the parameter's own unit (``unit``, PX4's spelling, e.g. "deg",
    "m", "norm", "" for none). ``min``/``max`` are ``None`` when PX4 gives no bound.
    """

    name: str
    type: Literal["INT32", "FLOAT"]
    default: float | int
    min: float | int | None
    max: float | int | None
    unit: str
    reboot_required: bool
    description: str
    #: allowed values of an enumeration parameter (None: any value in [min, max])
    values: tuple[int, ...] | None = None

    def check(self, value: float | int) -> None:
        """Raise :class:`InputError` naming this parameter and ``value`` if the value does not fit."""
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, (int, float)):
            raise InputError(f"parameter {self.name} = {cut(value)}: not a number")
        if isinstance(value, int) and not -(2**63) <= value < 2**63:  # beyond any PX4 type (and float())
            raise InputError(f"parameter {self.name} = {cut(value)}: out of range")
        if self.type == "INT32":
            if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
                raise InputError(f"parameter {self.name} = {cut(value)}: INT32 parameter needs an integer value")
            value = int(value)
            if not -(2**31) <= value < 2**31:
                raise InputError(f"parameter {self.name} = {cut(value)}: outside the INT32 range")
        elif not math.isfinite(float(value)):
            raise InputError(f"parameter {self.name} = {cut(value)}: not a finite number")
        # PX4 stores floats in 32 bits: compare with a relative slack of float32 precision
        lo, hi = self.min, self.max
        tol = 0.0 if self.type == "INT32" else 1e-6 * max(1.0, abs(float(value)))
        if lo is not None and value < lo - tol:
            raise InputError(
                f"parameter {self.name} = {cut(value)}: below PX4's minimum {lo}{_u(self.unit)}"
            )
        if hi is not None and value > hi + tol:
            raise InputError(
                f"parameter {self.name} = {cut(value)}: above PX4's maximum {hi}{_u(self.unit)}"
            )
        if self.values is not None and lo is None and hi is None and int(value) not in self.values:
            raise InputError(
                f"parameter {self.name} = {cut(value)}: not one of PX4's values {list(self.values)}"
            )


def _u(unit: str) -> str:
    return f" {unit}" if unit else ""


def normalise_version(version: str) -> str:
    """``"v1.16.0"`` / ``"1.16.2"`` / ``"1.16"`` -> ``"1.16"``; :class:`InputError` for a version not kept."""
    v = str(version).strip().lower()
    if v.startswith("v"):
        v = v[1:]
    parts = v.split(".")
    key = ".".join(parts[:2]) if len(parts) >= 2 else v
    if key not in SUPPORTED_PX4_VERSIONS or not all(p.isdigit() for p in parts):
        raise InputError(
            f"PX4 version {version!r} is not supported; known versions: {', '.join(SUPPORTED_PX4_VERSIONS)}"
        )
    return key


@functools.lru_cache(maxsize=None)
def _load_table(key: str) -> tuple[dict[str, ParamMeta], str]:
    text = resources.files("tricopter_gcs.px4").joinpath("tables", f"params-v{key}.json").read_text("utf-8")
    doc = json.loads(text)
    table: dict[str, ParamMeta] = {}
    for name, e in doc["parameters"].items():
        table[name] = ParamMeta(
            name=name,
            type=e["type"],
            default=e["default"],
            min=e.get("min"),
            max=e.get("max"),
            unit=e.get("unit", ""),
            reboot_required=bool(e.get("reboot_required", False)),
            description=e.get("description", ""),
            values=tuple(sorted(int(k) for k in e["values"])) if e.get("values") else None,
        )
    return table, str(doc.get("source", ""))


def param_table(version: str) -> dict[str, ParamMeta]:
    """The parameter table for a PX4 version (a fresh dict; the entries are frozen)."""
    return dict(_load_table(normalise_version(version))[0])


def param_table_for(version: str | None) -> tuple[dict[str, ParamMeta], str | None]:
    """(the parameter table of a vehicle's PX4 version, a note): v1.16's table, with a note saying so, when the
    project has none for the version the vehicle reports."""
    try:
        return param_table(version or "1.16"), None
    except Exception:
        return param_table("1.16"), f"no PX4 metadata for version {version}; reboot flags from the v1.16 table"


def table_source(version: str) -> str:
    """Where the table of ``version`` was written from (one line)."""
    return _load_table(normalise_version(version))[1]


def check_param(name: str, value: float | int, version: str) -> ParamMeta:
    """Check one value; return its metadata. :class:`InputError` names the parameter and the value."""
    table = _load_table(normalise_version(version))[0]
    meta = table.get(name)
    if meta is None:
        raise InputError(f"parameter {cut(name, 40)[1:-1]} = {cut(value)}: unknown in PX4 v{normalise_version(version)}")
    meta.check(value)
    return meta


def check_params(
    params: Mapping[str, float | int] | Iterable[object],
    version: str,
) -> None:
    """Check names, types and ranges of a parameter set against the table of ``version``.

    ``params`` is a mapping name -> value, or an iterable of objects with ``.name`` and ``.value``
    (for example :class:`tricopter_gcs.px4.params.PX4Param`). Objects with a ``.type`` whose name differs
    from the table's type (INT32 vs FLOAT/REAL32) are rejected too. The first problem raises
    :class:`InputError` naming the parameter and the value.
    """
    if isinstance(params, Mapping):
        items = [(str(k), v, None) for k, v in params.items()]
    else:
        items = []
        for p in params:
            items.append((str(getattr(p, "name")), getattr(p, "value"), getattr(p, "type", None)))
    for name, value, ptype in items:
        meta = check_param(name, value, version)
        if ptype is not None:
            tname = str(getattr(ptype, "name", ptype)).upper()
            want = {"INT32": ("INT32",), "FLOAT": ("FLOAT", "REAL32")}[meta.type]
            if tname not in want:
                raise InputError(
                    f"parameter {name} = {cut(value)}: type {tname} but PX4 v{normalise_version(version)} "
                    f"has {meta.type}"
                )
