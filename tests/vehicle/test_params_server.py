"""The PX4-semantics parameter server (pure logic), driven with real MAVLink 2 frames."""
from __future__ import annotations

import struct

import pytest

from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import PX4ParamServer
from tricopter_gcs.link.param_wire import ParamCodec, param_value_raw
from tricopter_gcs.px4.param_codec import encode_bits
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32
GCS = ParamCodec(255, 190)
VEH = ParamCodec(1, 1)


def _msg(name, **fields):
    """Encode on the GCS side and parse on the vehicle side: a real pymavlink message from real bytes."""
    (m,) = VEH.parse(GCS.encode(name, **fields))
    return m


def _set(name, value, t):
    m = _msg("PARAM_SET", target_system=1, target_component=1, param_id=name,
             param_value_raw=encode_bits(value, t), param_type=int(t))
    return m, param_value_raw(m)


def _small():
    return ParamSet([PX4Param("CA_ROTOR_COUNT", 2, I), PX4Param("CA_ROTOR0_PX", 0.1, F),
                     PX4Param("CA_ROTOR1_PX", -0.1, F), PX4Param("CA_ROTOR2_PX", 0.0, F),
                     PX4Param("MC_ROLLRATE_P", 0.15, F), PX4Param("SYS_AUTOSTART", 10016, I)])


def _drain(s, until_s):
    return s.poll(until_s)


def test_default_set_is_large_and_typed():
    ps = default_px4_params()
    assert len(ps) >= 1000
    assert ps["SYS_AUTOSTART"].type is I and ps["MC_ROLLRATE_P"].type is F and ps["CA_ROTOR_COUNT"].value == 4
    s = PX4ParamServer(ps)
    assert "CA_ROTOR5_PX" not in s.used_names() and "CA_ROTOR3_PX" in s.used_names()


def test_list_starts_with_hash_check_then_used_params_in_index_order():
    s = PX4ParamServer(_small(), list_rate_hz=1000)
    out = s.handle(_msg("PARAM_REQUEST_LIST", target_system=1, target_component=1), 0.0)
    out += _drain(s, 1.0)
    first = out[0]
    assert first.fields["param_id"] == "_HASH_CHECK" and first.fields["param_type"] == 5
    assert first.fields["param_index"] == 65535
    assert struct.unpack("<I", first.fields["param_value_raw"])[0] == s.hash_check()
    rest = out[1:]
    assert [o.fields["param_index"] for o in rest] == list(range(5))  # CA_ROTOR2_PX unused (count 2)
    assert all(o.fields["param_count"] == 5 for o in rest)
    assert [o.fields["param_id"] for o in rest] == sorted(o.fields["param_id"] for o in rest)
    # bytewise INT32
    sa = next(o for o in rest if o.fields["param_id"] == "SYS_AUTOSTART")
    assert sa.fields["param_value_raw"] == bytes.fromhex("20270000") and sa.fields["param_type"] == 6


def test_second_list_request_restarts_without_hash():
    s = PX4ParamServer(_small(), list_rate_hz=100)
    out = s.handle(_msg("PARAM_REQUEST_LIST", target_system=1, target_component=1), 0.0)
    out += s.handle(_msg("PARAM_REQUEST_LIST", target_system=1, target_component=1), 0.005)
    out += _drain(s, 10.0)
    names = [o.fields["param_id"] for o in out]
    assert names.count("_HASH_CHECK") == 1 and names[0] == "_HASH_CHECK"
    assert len(names) == 1 + 5  # the first stream is abandoned, the second complete


def test_accepted_set_echo_plus_duplicate_10_to_20_ms_later():
    s = PX4ParamServer(_small())
    m, raw = _set("SYS_AUTOSTART", 14001, I)
    now = s.handle(m, 1.0, raw_value=raw)
    assert len(now) == 1 and now[0].fields["param_value_raw"] == encode_bits(14001, I)
    assert s.poll(1.0099) == []
    later = s.poll(1.0201)
    assert len(later) == 1 and later[0].fields == now[0].fields
    assert s.value("SYS_AUTOSTART") == 14001 and s.sets_accepted == 1


def test_type_mismatch_is_silently_ignored():
    s = PX4ParamServer(_small())
    m, raw = _set("SYS_AUTOSTART", 14001.0, F)  # REAL32 set of an INT32 parameter
    assert s.handle(m, 0.0, raw_value=raw) == [] and _drain(s, 1.0) == []
    assert s.value("SYS_AUTOSTART") == 10016


def test_unknown_set_gets_statustext_only_and_unknown_read_nothing():
    s = PX4ParamServer(_small())
    m, raw = _set("NO_SUCH", 1, I)
    out = s.handle(m, 0.0, raw_value=raw) + _drain(s, 1.0)
    assert [(o.name, o.fields["text"]) for o in out] == [("STATUSTEXT", b"[pm] unknown param: NO_SUCH")]
    r = _msg("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="NO_SUCH", param_index=-1)
    assert s.handle(r, 2.0) == [] and _drain(s, 3.0) == []


def test_read_by_index_and_out_of_range():
    s = PX4ParamServer(_small())
    out = s.handle(_msg("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="", param_index=1), 0)
    assert out[0].fields["param_id"] == "CA_ROTOR1_PX" and out[0].fields["param_index"] == 1
    out = s.handle(_msg("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="", param_index=99), 0)
    assert out[0].name == "STATUSTEXT" and out[0].fields["text"] == b"[pm] unknown param ID: 99"


def test_other_targets_ignored():
    s = PX4ParamServer(_small())
    assert s.handle(_msg("PARAM_REQUEST_LIST", target_system=2, target_component=1), 0.0) == []
    assert s.handle(_msg("PARAM_REQUEST_LIST", target_system=1, target_component=0), 0.0)  # component 0 = all


def test_parameters_appear_after_rotor_count_changes():
    s = PX4ParamServer(_small())
    m, raw = _set("CA_ROTOR2_PX", 0.5, F)
    assert [o.name for o in s.handle(m, 0.0, raw_value=raw)] == ["STATUSTEXT"]  # does not exist yet
    m, raw = _set("CA_ROTOR_COUNT", 3, I)
    out = s.handle(m, 0.0, raw_value=raw)
    assert out[0].fields["param_count"] == 6
    m, raw = _set("CA_ROTOR2_PX", 0.5, F)
    assert "CA_ROTOR2_PX" in [o.fields["param_id"] for o in s.handle(m, 1.0, raw_value=raw)]


def test_fault_switch_and_snapshot_persistence():
    changed = []
    s = PX4ParamServer(_small(), on_change=changed.append)
    s.stop_accepting_sets_after(1)
    for v in (0.2, 0.3):
        m, raw = _set("MC_ROLLRATE_P", v, F)
        s.handle(m, 0.0, raw_value=raw)
    assert s.value("MC_ROLLRATE_P") == pytest.approx(0.2) and s.sets_ignored == 1 and len(changed) == 1
    snap = s.snapshot()
    assert list(snap) == ["MC_ROLLRATE_P"]
    s2 = PX4ParamServer(_small())
    assert s2.load_snapshot(snap.updated([PX4Param("GONE", 1, I)])) == ["GONE"]
    assert s2.value("MC_ROLLRATE_P") == pytest.approx(0.2)


def test_signalling_nan_int32_stored_exactly():
    s = PX4ParamServer(_small())
    m, raw = _set("SYS_AUTOSTART", 2139095041, I)
    out = s.handle(m, 0.0, raw_value=raw)
    assert s.value("SYS_AUTOSTART") == 2139095041
    assert out[0].fields["param_value_raw"] == bytes.fromhex("0100807f")
