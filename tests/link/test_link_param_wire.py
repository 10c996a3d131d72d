"""Exact PARAM_SET / PARAM_VALUE bytes through pymavlink: the signalling-NaN hazard and its fix."""
from __future__ import annotations

import struct

import pytest

from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.link.param_wire import ParamCodec, param_id_str, param_value_raw
from tricopter_gcs.px4.param_codec import decode_bits, encode_bits, encode_value, is_signalling_nan_bits
from tricopter_gcs.px4.params import ParamType

I = ParamType.INT32
VALUES = [14001, 3, 1, 0, -1, 2**31 - 1, -2**31, 2139095041, 2143289343, -8388607, -4194305, 2143289344]


@pytest.mark.parametrize("value", VALUES)
@pytest.mark.parametrize("kind", ["PARAM_SET", "PARAM_VALUE"])
def test_raw_bytes_survive_pymavlink_packing(kind, value):
    fields = dict(param_id="SYS_AUTOSTART", param_type=6)
    if kind == "PARAM_SET":
        fields.update(target_system=1, target_component=1)
    else:
        fields.update(param_count=888, param_index=65535)
    frame = ParamCodec(1, 1).encode(kind, param_value_raw=encode_bits(value, I), **fields)
    assert frame[0] == 0xFD
    (m,) = ParamCodec(255, 190).parse(frame)
    assert m.get_type() == kind and param_id_str(m) == "SYS_AUTOSTART"
    assert decode_bits(param_value_raw(m), I) == value


@pytest.mark.parametrize("value", [v for v in VALUES if is_signalling_nan_bits(v)])
def test_plain_float_path_corrupts_signalling_nan_ints(value):
    # what a pymavlink user gets by passing the bytewise-encoded float: the bits change on packing
    frame = MavCodec().encode("PARAM_SET", target_system=1, target_component=1, param_id=b"X",
                              param_value=encode_value(value, I), param_type=6)
    (m,) = MavCodec().parse(frame)
    assert decode_bits(param_value_raw(m), I) != value
    assert decode_bits(struct.pack("<f", m.param_value), I) != value


def test_names_of_16_characters_and_signing():
    key = bytes(range(32))
    frame = ParamCodec(1, 1, signing_key=key).encode("PARAM_VALUE", param_id="ABCDEFGHIJKLMNOP",
                                                      param_value_raw=b"\x01\x00\x80\x7f", param_type=6,
                                                      param_count=1, param_index=0)
    (m,) = ParamCodec(2, 1, signing_key=key).parse(frame)
    assert param_id_str(m) == "ABCDEFGHIJKLMNOP" and param_value_raw(m) == b"\x01\x00\x80\x7f"
    assert ParamCodec(2, 1, signing_key=bytes(32)).parse(frame) == []  # bad signature: dropped


def test_sequence_numbers_advance():
    c = ParamCodec(1, 1)
    d = ParamCodec(2, 1)
    seqs = [d.parse(c.encode("HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3,
                              mavlink_version=3))[0].get_seq() for _ in range(3)]
    assert seqs == [0, 1, 2]
