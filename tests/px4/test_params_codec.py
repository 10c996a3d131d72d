"""The one parameter codec: bytewise INT32 in the float field, REAL32 as float32, both directions."""
from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tricopter_gcs.px4.param_codec import (
    C_CAST, INT32_MAX, INT32_MIN, decode_bits, decode_value, encode_bits, encode_value, is_signalling_nan_bits,
)
from tricopter_gcs.px4.params import ParamType

I, F = ParamType.INT32, ParamType.REAL32


@pytest.mark.parametrize("value, hex_bytes", [
    (14001, "b1360000"),  # SYS_AUTOSTART of the PX4 tricopter airframe
    (10016, "20270000"),  # measured on PX4 v1.16.0 SITL: bytes 20 27 00 00
    (3, "03000000"), (1, "01000000"), (0, "00000000"),
    (-1, "ffffffff"), (INT32_MAX, "ffffff7f"), (INT32_MIN, "00000080"),
])
def test_int32_bytewise_bits(value, hex_bytes):
    assert encode_bits(value, I).hex() == hex_bytes
    assert decode_bits(bytes.fromhex(hex_bytes), I) == value


def test_measured_px4_float_field_of_sys_autostart():
    # PX4 v1.16.0 SITL sends SYS_AUTOSTART 10016 with the float field 1.4035e-41
    f = encode_value(10016, I)
    assert f == pytest.approx(1.4035e-41, rel=1e-4)
    assert decode_value(f, I) == 10016


@pytest.mark.parametrize("value", [14001, 3, 1, 0, -1, INT32_MAX, INT32_MIN, 2139095040, 2143289344, -4194304])
def test_int32_float_level_round_trip(value):
    assert not is_signalling_nan_bits(value)
    assert decode_value(encode_value(value, I), I) == value


def test_float_encoding_would_corrupt_an_int32():
    # the classic bug: INT32 3 sent as the float 3.0 is stored by PX4 as 1077936128
    assert decode_bits(struct.pack("<f", 3.0), I) == 1077936128
    assert encode_value(3, I) != 3.0


@pytest.mark.parametrize("value", [2139095041, 2143289343, -8388607, -4194305])
def test_signalling_nan_patterns_are_identified_and_exact_as_bits(value):
    assert is_signalling_nan_bits(value)
    b = encode_bits(value, I)
    f = struct.unpack("<f", b)[0]
    assert math.isnan(f)
    assert decode_bits(b, I) == value  # exact through raw bytes
    # a Python double quiets the NaN: the float path alters such a value (why the link packs raw bytes)
    assert struct.pack("<f", f) != b
    assert decode_value(f, I) != value


@given(st.integers(min_value=INT32_MIN, max_value=INT32_MAX))
def test_int32_bits_round_trip_all(v):
    assert decode_bits(encode_bits(v, I), I) == v
    if not is_signalling_nan_bits(v):
        assert decode_value(encode_value(v, I), I) == v


@given(st.floats(width=32, allow_nan=False))
def test_real32_round_trip(x):
    assert decode_value(encode_value(x, F), F) == x
    assert decode_bits(encode_bits(x, F), F) == x


def test_real32_rounds_to_float32():
    assert encode_value(0.17, F) == 0.17000000178813934  # measured echo of MC_ROLLRATE_P 0.17 on PX4


def test_truncated_payload_is_zero_padded():
    # MAVLink 2 strips trailing zero bytes: value 1 arrives as b"\x01"
    assert decode_bits(b"\x01", I) == 1
    assert decode_bits(b"", F) == 0.0


def test_c_cast_variant():
    assert encode_value(3, I, C_CAST) == 3.0
    assert decode_value(3.0, I, C_CAST) == 3
    with pytest.raises(ValueError):
        decode_value(3.5, I, C_CAST)


@pytest.mark.parametrize("bad", [2**31, INT32_MIN - 1, 1.5, True])
def test_int32_rejects_out_of_range_and_non_integers(bad):
    with pytest.raises((ValueError, TypeError)):
        encode_bits(bad, I)


def test_unknown_type_rejected():
    with pytest.raises(ValueError, match="MAV_PARAM_TYPE"):
        encode_bits(1, 7)
