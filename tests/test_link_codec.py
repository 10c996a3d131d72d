"""MavCodec: real MAVLink 2 frames through pymavlink, sequence numbers, corrupt bytes counted."""
from __future__ import annotations

from tricopter_gcs.link.codec import MavCodec

HB = dict(type=15, autopilot=12, base_mode=29, custom_mode=0, system_status=3, mavlink_version=3)


def test_frames_are_mavlink2_with_advancing_sequence():
    enc = MavCodec(source_system=1, source_component=1)
    frames = [enc.encode("HEARTBEAT", **HB) for _ in range(300)]
    assert all(f[0] == 0xFD for f in frames)  # MAVLink 2 magic
    msgs = MavCodec().parse(b"".join(frames))
    assert [m.get_seq() for m in msgs] == [i % 256 for i in range(300)]
    assert msgs[0].get_srcSystem() == 1 and msgs[0].type == 15


def test_corrupt_bytes_are_counted_and_skipped():
    enc = MavCodec()
    good = enc.encode("HEARTBEAT", **HB)
    bad = bytearray(enc.encode("HEARTBEAT", **HB))
    bad[12] ^= 0xFF  # break the CRC
    dec = MavCodec()
    msgs = dec.parse(good + bytes(bad) + b"\x00garbage" + good)
    assert len(msgs) == 2 and dec.bad_frames >= 1


def test_partial_frames_wait_for_the_rest():
    frame = MavCodec().encode("HEARTBEAT", **HB)
    dec = MavCodec()
    assert dec.parse(frame[:7]) == []
    assert len(dec.parse(frame[7:])) == 1
