"""PX4's ground-side MAVLink conventions of the reference vehicle over real UDP (GCS port): HEARTBEAT,
AUTOPILOT_VERSION via REQUEST_MESSAGE, telemetry streams at their rates in vehicle time (counted on the messages' own timestamps),
SET_MESSAGE_INTERVAL, the parameter list (``_HASH_CHECK`` first, used count and indices, TRI_* gains),
bytewise INT32, an unknown parameter's STATUSTEXT, EXTENDED_SYS_STATE landed state."""
from __future__ import annotations

import struct

import pytest

from harness.vehicle_loop import Loop


@pytest.fixture(scope="module")
def lp(tmp_path_factory, module_instance):
    with Loop(tmp_path_factory.mktemp("mavlink"), module_instance) as loop:
        loop.run_for(2.0)
        yield loop


def _count(lp: Loop, sim_s: float) -> dict[str, int]:
    """Messages per type over ``sim_s`` of vehicle time (judged on the timestamps the messages carry)."""
    lp.run_for(0.3)  # catch up first: what queued while nobody read may have overflowed the socket
    before = dict(lp.counts)
    lp.run_for(sim_s)
    return {k: v - before.get(k, 0) for k, v in lp.counts.items()}


def test_heartbeat_and_autopilot_version(lp):
    hb = lp.heartbeat()
    assert (hb.type, hb.autopilot, hb.custom_mode) == (15, 12, 0x03040000)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    av = lp.link.request_autopilot_version(timeout_s=5.0)
    assert av is not None
    assert av.flight_sw_version == 0x011000FF
    for bit in (8192, 16, 128, 8):  # MAVLINK2, PARAM_ENCODE_BYTEWISE, SET_POSITION_TARGET_LOCAL_NED, COMMAND_INT
        assert av.capabilities & bit
    assert not av.capabilities & 131072  # not C_CAST


def test_streams_and_set_message_interval(lp):
    c = _count(lp, 2.0)
    for name, lo, hi in (("HEARTBEAT", 1, 3), ("SYS_STATUS", 1, 3), ("EXTENDED_SYS_STATE", 1, 3),
                         ("ATTITUDE", 98, 102), ("ATTITUDE_QUATERNION", 98, 102), ("LOCAL_POSITION_NED", 98, 102),
                         ("DISTANCE_SENSOR", 19, 21), ("OPTICAL_FLOW_RAD", 19, 21)):
        assert lo <= c.get(name, 0) <= hi, (name, c.get(name))
    assert lp.command(511, 30, 100_000) == 0  # ATTITUDE at 10 Hz
    c = _count(lp, 2.0)
    assert 19 <= c.get("ATTITUDE", 0) <= 21
    assert lp.command(511, 30, 0) == 0  # back to the default rate
    c = _count(lp, 1.0)
    assert 48 <= c.get("ATTITUDE", 0) <= 52


def test_landed_state_on_ground(lp):
    m = lp.link.recv(types={"EXTENDED_SYS_STATE"}, timeout_s=5.0)
    assert m is not None and m.landed_state == 1  # ON_GROUND


def test_param_list_hash_first_and_complete(lp):
    lp.run_for(0.3)  # read what queued since the last test
    lp.link.send("PARAM_REQUEST_LIST", target_system=1, target_component=1)
    first = lp.link.recv(types={"PARAM_VALUE"}, timeout_s=5.0)
    pid = first.param_id.decode() if isinstance(first.param_id, bytes) else first.param_id
    assert pid.rstrip("\x00") == "_HASH_CHECK" and first.param_type == 5 and first.param_index == 65535
    count = first.param_count
    seen: dict[str, tuple[int, int, float]] = {}
    while len(seen) < count:
        m = lp.link.recv(types={"PARAM_VALUE"}, timeout_s=5.0)
        assert m is not None, f"list stalled at {len(seen)} of {count}"
        name = (m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id).rstrip("\x00")
        seen[name] = (m.param_index, m.param_type, m.param_value)
    assert sorted(i for i, _, _ in seen.values()) == list(range(count))
    assert count > 300
    for gain in ("TRI_RR_P", "TRI_AR_P", "TRI_VX_P", "TRI_PZ_D", "TRI_MAX_TILT"):
        assert seen[gain][1] == 9
    idx, ptype, val = seen["SYS_AUTOSTART"]
    assert ptype == 6 and struct.unpack("<i", struct.pack("<f", val))[0] == 14001
    assert struct.unpack("<i", struct.pack("<f", seen["MAV_TYPE"][2]))[0] == 15
    assert seen["CA_SV_TL0_MAXA"][2] == pytest.approx(45.0)


def test_unknown_parameter_gets_statustext_and_no_echo(lp):
    # read what queued up since the last test (the simulation runs on between tests: an unread socket
    # overflows and drops datagrams), then start clean
    lp.run_for(0.5)
    lp.statustexts.clear()
    lp.link.send("PARAM_SET", target_system=1, target_component=1, param_id="NO_SUCH_PARAM",
                 param_value_raw=struct.pack("<f", 1.0), param_type=9)
    echoes = []
    lp.on_message = lambda m: echoes.append(m) if m.get_type() == "PARAM_VALUE" and "NO_SUCH" in str(m.param_id) \
        else None
    try:
        lp.run_for(1.0)
    finally:
        lp.on_message = None
    got_echo = bool(echoes)
    assert not got_echo
    assert any("unknown param: NO_SUCH_PARAM" in t for t in lp.statustexts), lp.statustexts
