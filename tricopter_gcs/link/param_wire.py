"""Exact PARAM_SET / PARAM_VALUE frames: the 4 bytes of ``param_value`` travel unchanged.

pymavlink holds ``param_value`` as a Python float and packs it with ``struct.pack('<f', ...)``. A float32 whose
bits form a *signalling NaN* is quieted on the way through a double (0x7F800001 becomes 0x7FC00001), so an
INT32 parameter with such a value (2139095041..2143289343 or -8388607..-4194305, bytewise encoded) would
be corrupted. :class:`ParamCodec` therefore builds the payload of these two messages from raw bytes and reads
them back from the received frame's bytes. Everything else is plain :class:`~tricopter_gcs.link.codec.MavCodec`.
:func:`param_from_msg` turns a received PARAM_VALUE into a :class:`~tricopter_gcs.px4.params.PX4Param`.
"""
from __future__ import annotations

import struct
from typing import Any

from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.px4.param_codec import decode_bits
from tricopter_gcs.px4.params import PX4Param, ParamType

__all__ = ["ParamCodec", "param_value_raw", "param_id_str", "param_from_msg"]

_SET_TAIL = struct.Struct("<BB16sB")  # after param_value: target_system, target_component, param_id, param_type
_VALUE_TAIL = struct.Struct("<HH16sB")  # after param_value: param_count, param_index, param_id, param_type


def _id_bytes(name: str) -> bytes:
    b = name.encode("ascii")
    if len(b) > 16:
        raise ValueError(f"parameter name {name!r} longer than 16 characters")
    return b.ljust(16, b"\x00")


def param_id_str(msg: Any) -> str:
    """``param_id`` of a pymavlink PARAM_* message as str (NUL padding removed)."""
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


def param_value_raw(msg: Any) -> bytes:
    """The 4 bytes of ``param_value`` exactly as received (PARAM_VALUE and PARAM_SET carry it first in the
    payload). Falls back to packing the float field when the message has no frame bytes."""
    buf = None
    try:
        buf = msg.get_msgbuf()
    except Exception:  # a message built locally, never packed
        buf = None
    if buf:
        buf = bytes(buf)
        if buf[0] == 0xFD and len(buf) >= 10:
            mlen = buf[1]
            payload = buf[10 : 10 + mlen]
        elif buf[0] == 0xFE and len(buf) >= 6:
            mlen = buf[1]
            payload = buf[6 : 6 + mlen]
        else:
            payload = b""
        if payload or (buf[0] in (0xFD, 0xFE)):
            return payload[:4].ljust(4, b"\x00")
    return struct.pack("<f", float(msg.param_value))


def param_from_msg(m: Any) -> PX4Param | None:
    """The INT32 or REAL32 parameter a PARAM_VALUE carries (bit for bit), None for any other type or value."""
    t = int(m.param_type)
    if t not in (6, 9):
        return None
    name = param_id_str(m)
    try:
        return PX4Param(name, decode_bits(param_value_raw(m), t), ParamType(t))
    except ValueError:
        return None


class ParamCodec(MavCodec):
    """:class:`MavCodec` that packs ``param_value`` from raw
    bytes (every frame advances the sequence number): ``encode("PARAM_SET", ..., param_value_raw=b"...")`` / ``encode("PARAM_VALUE", ...)``."""

    def _next_seq(self) -> None:
        self._enc.seq = (self._enc.seq + 1) % 256

    def encode(self, name: str, **fields: Any) -> bytes:
        raw = fields.pop("param_value_raw", None)
        upper = name.upper()
        if raw is not None:
            raw = bytes(raw)
            if len(raw) != 4:
                raise ValueError("param_value_raw must be 4 bytes")
            if upper == "PARAM_SET":
                return self._encode_raw(
                    upper, raw,
                    _SET_TAIL.pack(int(fields["target_system"]), int(fields["target_component"]),
                                   _id_bytes(_as_str(fields["param_id"])), int(fields["param_type"])),
                    fields,
                )
            if upper == "PARAM_VALUE":
                return self._encode_raw(
                    upper, raw,
                    _VALUE_TAIL.pack(int(fields["param_count"]), int(fields["param_index"]) & 0xFFFF,
                                     _id_bytes(_as_str(fields["param_id"])), int(fields["param_type"])),
                    fields,
                )
            raise ValueError(f"param_value_raw is only for PARAM_SET / PARAM_VALUE, not {name}")
        for k in ("param_id",):
            if k in fields and isinstance(fields[k], str):
                fields[k] = fields[k].encode("ascii")
        return super().encode(name, **fields)  # the base class advances the sequence number

    def _encode_raw(self, name: str, raw: bytes, tail: bytes, fields: dict) -> bytes:
        f = dict(fields)
        f["param_value"] = 0.0
        f["param_id"] = _as_str(f["param_id"]).encode("ascii")
        msg = self.message(name, **f)
        out = msg._pack(self._enc, msg.crc_extra, raw + tail)
        self._next_seq()
        return out


def _as_str(x: Any) -> str:
    return x.decode("ascii") if isinstance(x, bytes) else str(x)
