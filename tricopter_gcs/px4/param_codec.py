"""The one codec between PX4 parameter values and the MAVLink ``param_value`` float field.

PX4 encodes parameters *bytewise* (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the four bytes of an
INT32 are copied unchanged into the float field of PARAM_VALUE / PARAM_SET. A REAL32 is sent as itself.
ArduPilot uses the C cast instead (``(float)int_value``); that form is offered as ``encoding="c_cast"``.

Two levels are provided:

* :func:`encode_bits` / :func:`decode_bits` work on the 4 little-endian bytes that travel on the wire. They are
  exact for every INT32 value.
* :func:`encode_value` / :func:`decode_value` work on a Python float, which is what pymavlink's message
  fields hold. They are exact too **except** for INT32 values whose bit pattern is a *signalling* NaN float
  (exponent all ones, top mantissa bit clear, mantissa not zero: 0x7F800001..0x7FBFFFFF and
  0xFF800001..0xFFBFFFFF, i.e. 2139095041..2143289343 and -8388607..-4194305). Converting such a float32 to a
  Python double quiets it (sets mantissa bit 22), so the value changes (measured with CPython 3.11 on x86-64:
  0x7F800001 comes back as 0x7FC00001). :func:`is_signalling_nan_bits` tells which values are affected; the
  link layer therefore packs and unpacks the raw bytes (see ``tricopter_gcs.link.param_wire``).

Pure code: no I/O.
"""
from __future__ import annotations

import math
import struct

from tricopter_gcs.px4.params import ParamType

__all__ = [
    "BYTEWISE",
    "C_CAST",
    "encode_bits",
    "decode_bits",
    "encode_value",
    "decode_value",
    "is_signalling_nan_bits",
    "INT32_MIN",
    "INT32_MAX",
]

BYTEWISE = "bytewise"
C_CAST = "c_cast"
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

_I32 = struct.Struct("<i")
_F32 = struct.Struct("<f")


def _check_encoding(encoding: str) -> None:
    if encoding not in (BYTEWISE, C_CAST):
        raise ValueError(f"unknown parameter encoding {encoding!r} (use {BYTEWISE!r} or {C_CAST!r})")


def _check_int32(value: int | float) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"INT32 value must be an int, got {type(value).__name__}")
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"INT32 value {value!r} is not an integer")
        value = int(value)
    if not INT32_MIN <= value <= INT32_MAX:
        raise ValueError(f"INT32 value {value} outside [{INT32_MIN}, {INT32_MAX}]")
    return value


def encode_bits(value: int | float, type: ParamType | int, encoding: str = BYTEWISE) -> bytes:
    """The 4 little-endian bytes of the ``param_value`` field for ``value`` of parameter type ``type``."""
    _check_encoding(encoding)
    t = ParamType.from_code(type)
    if t is ParamType.INT32:
        v = _check_int32(value)
        if encoding == BYTEWISE:
            return _I32.pack(v)
        return _F32.pack(float(v))  # C cast: nearest float32 (exact up to 2**24)
    return _F32.pack(float(value))


def decode_bits(raw: bytes, type: ParamType | int, encoding: str = BYTEWISE) -> int | float:
    """Parameter value from the 4 bytes of a ``param_value`` field (shorter input is zero-padded, as a
    MAVLink 2 payload with trailing zeros stripped would be)."""
    _check_encoding(encoding)
    if len(raw) > 4:
        raise ValueError(f"param_value has 4 bytes, got {len(raw)}")
    raw = bytes(raw).ljust(4, b"\x00")
    t = ParamType.from_code(type)
    if t is ParamType.INT32:
        if encoding == BYTEWISE:
            return _I32.unpack(raw)[0]
        f = _F32.unpack(raw)[0]
        if not math.isfinite(f) or not f.is_integer():
            raise ValueError(f"C-cast INT32 value {f!r} is not an integer")
        return int(f)
    return _F32.unpack(raw)[0]


def encode_value(value: int | float, type: ParamType | int, encoding: str = BYTEWISE) -> float:
    """The float to put in ``param_value`` (pymavlink field). Exact unless :func:`is_signalling_nan_bits`."""
    return _F32.unpack(encode_bits(value, type, encoding))[0]


def decode_value(param_value: float, type: ParamType | int, encoding: str = BYTEWISE) -> int | float:
    """Parameter value from the ``param_value`` float (pymavlink field). Exact unless the sender's bytes were
    a signalling NaN, which the float already lost; decode the raw bytes with :func:`decode_bits` then."""
    return decode_bits(_F32.pack(param_value), type, encoding)


def is_signalling_nan_bits(value: int) -> bool:
    """True when the INT32 ``value`` read as float32 bits is a signalling NaN (altered by a Python float)."""
    u = _check_int32(value) & 0xFFFFFFFF
    return (u & 0x7F800000) == 0x7F800000 and (u & 0x00400000) == 0 and (u & 0x003FFFFF) != 0

