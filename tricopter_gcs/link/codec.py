"""MAVLink 2 framing without a transport: encode messages to bytes and parse bytes to messages.

The one place that builds MAVLink frames (the connection layer and the bridge/vehicle sockets use it).
MAVLink 2 is selected explicitly by using pymavlink's v2.0 ``common`` dialect module, never through the
``MAVLINK20`` environment variable. pymavlink computes the frame CRC with ``fastcrc`` when it is installed (a
dependency of this project: it cuts the cost of every frame in the lockstep loop by about a quarter). Messages returned by :meth:`MavCodec.parse` are pymavlink message
objects: callers read their attributes and ``get_type()``, nothing else.
"""
from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["MavCodec", "mavlink2", "enum_value", "message_id", "BAD_DATA"]

BAD_DATA = "BAD_DATA"
_CLASSES: dict[str, type] = {}


def enum_value(name: str) -> int:
    """Numeric value of a MAVLink enum entry or constant of the common dialect (e.g. ``MAV_TYPE_TRICOPTER``)."""
    return int(getattr(mavlink2, name))


class MavCodec:
    """Stateful MAVLink 2 encoder (sequence numbers, optional signing) and robust parser."""

    def __init__(self, source_system: int = 255, source_component: int = 190, signing_key: bytes | None = None,
                 link_id: int = 0) -> None:
        self._enc = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._dec = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._dec.robust_parsing = True
        self.bad_frames = 0
        self.messages_parsed = 0
        self.frames_skipped = 0
        self.skipped_systems: set[int] = set()
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("MAVLink 2 signing key must be 32 bytes")
            self._enc.signing.secret_key = signing_key
            self._enc.signing.link_id = link_id
            self._enc.signing.sign_outgoing = True
            import time

            self._enc.signing.timestamp = int((time.time() - 1420070400) * 100000)
            self._dec.signing.secret_key = signing_key
            self._dec.signing.link_id = link_id

    @property
    def source_system(self) -> int:
        return self._enc.srcSystem

    @property
    def source_component(self) -> int:
        return self._enc.srcComponent

    def message(self, name: str, **fields: Any):
        cls = _CLASSES.get(name)
        if cls is None:
            cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message", None)
            if cls is None:
                raise KeyError(f"unknown MAVLink message {name!r}")
            _CLASSES[name] = cls
        return cls(**fields)

    def encode(self, name: str, **fields: Any) -> bytes:
        """Bytes of one MAVLink 2 frame of message ``name`` (e.g. ``"HIL_SENSOR"``) with the given fields.
        Each call advances the frame sequence number, as MAVLink's send does."""
        data = self.message(name, **fields).pack(self._enc)
        self._enc.seq = (self._enc.seq + 1) % 256
        return data

    def parse(self, data: bytes, only: frozenset[int] | None = None, datagram: bool = False) -> list[Any]:
        """All complete messages in ``data`` (partial frames are kept for the next call). Corrupt frames are
        counted in :attr:`bad_frames` and dropped; unknown message ids are dropped too.

        ``datagram``: ``data`` is one UDP datagram, which holds whole frames only: nothing of an earlier one is
        kept, and a partial frame left at its end is junk (a bad frame), not the start of the next datagram
        (else one truncated junk datagram swallows the vehicle's next heartbeat).

        ``only``: the message ids the caller keeps. Whole frames of other ids are stepped over from their
        headers, not decoded (no CRC, no message object): 0.5 us a frame instead of 11 us
        (``benchmarks/bench_link_recv.py``), which is what lets a starved reader keep up with PX4 SITL's
        telemetry at lockstep speed. They are counted in :attr:`frames_skipped`, their senders' system ids kept in
        :attr:`skipped_systems` (for "last heard" book-keeping). Anything the walk cannot frame (a partial
        frame, another start byte) goes to the full parser as it is."""
        self.skipped_systems = set()
        if datagram and self._dec.buf_len():
            self._reset()
        if only is not None and not self._dec.buf_len():
            data = self._step_over(data, only)
        out = []
        try:
            msgs = self._dec.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed frames even with robust parsing
            self.bad_frames += 1
            self._reset()
            return out
        if datagram and self._dec.buf_len():
            self.bad_frames += 1
            self._reset()
        for m in msgs:
            if m.get_type() == BAD_DATA or m.get_type() == "UNKNOWN" or m.get_type().startswith("UNKNOWN"):
                self.bad_frames += 1
                continue
            self.messages_parsed += 1
            out.append(m)
        return out

    def _reset(self) -> None:
        """Drop whatever partial frame the parser holds."""
        d = self._dec
        d.buf = bytearray()
        d.buf_index = 0
        d.expected_length = mavlink2.HEADER_LEN_V1 + 2
        d.have_prefix_error = False

    def _step_over(self, data: bytes, only: frozenset[int]) -> bytes:
        kept = bytearray()
        i, n = 0, len(data)
        while i < n:
            stx = data[i]
            if stx == 0xFD and i + 10 <= n:  # MAVLink 2: len, incompat, compat, seq, sys, comp, id (3 bytes)
                end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
                msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            elif stx == 0xFE and i + 6 <= n:  # MAVLink 1: len, seq, sys, comp, id
                end = i + 8 + data[i + 1]
                msgid = data[i + 5]
            else:
                break
            if end > n:
                break
            if msgid in only:
                kept += data[i:end]
            else:
                self.frames_skipped += 1
                self.skipped_systems.add(data[i + 5] if stx == 0xFD else data[i + 3])
            i = end
        if i < n:
            kept += data[i:]
        return bytes(kept)


def message_id(name: str) -> int:
    """The MAVLink message id of ``name`` (e.g. ``"LOG_DATA"`` -> 120)."""
    return int(getattr(mavlink2, f"MAVLINK_MSG_ID_{name.upper()}"))


def float_bits_of_int32(v: int) -> float:
    """PX4's bytewise encoding of an INT32 value in a MAVLink float field (see tricopter_gcs.px4.param_codec)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]
