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


def _mix(sysid: int = 1) -> tuple[bytes, int]:
    """PX4-like traffic in one datagram: HEARTBEAT, telemetry, LOG_DATA, a MAVLink 1 frame; (bytes, telemetry frames)."""
    enc = MavCodec(source_system=sysid, source_component=1)
    frames = [enc.encode("HEARTBEAT", **HB)]
    n_other = 0
    for k in range(3):
        frames.append(enc.encode("ATTITUDE", time_boot_ms=k, roll=0.1, pitch=0.2, yaw=0.3, rollspeed=0, pitchspeed=0,
                                 yawspeed=0))
        frames.append(enc.encode("LOG_DATA", id=0, ofs=90 * k, count=90, data=[(k + i) % 256 for i in range(90)]))
        frames.append(enc.encode("LOCAL_POSITION_NED", time_boot_ms=k, x=1, y=2, z=-0.45, vx=0, vy=0, vz=0))
        n_other += 2
    from pymavlink.dialects.v10 import common as mavlink1
    v1 = mavlink1.MAVLink(None, srcSystem=sysid, srcComponent=1)
    frames.append(v1.system_time_encode(1, 2).pack(v1))  # MAVLink 1, id 2: stepped over as well
    return b"".join(frames), n_other + 1


def test_frames_of_unwanted_ids_are_stepped_over_and_the_rest_decode_the_same():
    from tricopter_gcs.link.codec import message_id
    data, n_other = _mix(sysid=7)
    full = [m for m in MavCodec().parse(data)]
    dec = MavCodec()
    kept = dec.parse(data, only=frozenset({message_id("LOG_DATA"), message_id("HEARTBEAT")}))
    assert [m.get_type() for m in kept] == ["HEARTBEAT", "LOG_DATA", "LOG_DATA", "LOG_DATA"]
    want = [m for m in full if m.get_type() in ("HEARTBEAT", "LOG_DATA")]
    assert [(m.get_type(), m.to_dict()) for m in kept] == [(m.get_type(), m.to_dict()) for m in want]
    assert dec.frames_skipped == n_other == 7 and dec.skipped_systems == {7} and dec.bad_frames == 0
    assert len(full) == 11  # and the full parse still sees everything


def test_stepping_over_keeps_partial_and_corrupt_frames_for_the_parser():
    from tricopter_gcs.link.codec import message_id
    only = frozenset({message_id("LOG_DATA"), message_id("HEARTBEAT")})
    data, _ = _mix()
    dec = MavCodec()
    cut = len(data) - 30  # the MAVLink 1 frame's tail and a bit more go in the next datagram
    first = dec.parse(data[:cut], only)
    second = dec.parse(data[cut:], only)  # the parser holds a partial frame: this call decodes in full
    assert [m.get_type() for m in first + second].count("LOG_DATA") == 3
    bad = bytearray(MavCodec().encode("LOG_DATA", id=0, ofs=0, count=90, data=[1] * 90))
    bad[-1] ^= 0xFF  # a wanted frame with a broken CRC is still checked, and refused
    dec2 = MavCodec()
    assert dec2.parse(bytes(bad), only) == [] and dec2.bad_frames >= 1
