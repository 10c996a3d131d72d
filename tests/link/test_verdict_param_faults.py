"""The test parameter vehicle's faults on the wire (sitl_bridge/param_vehicle.py): a refused set, a
parameter that goes silent (at once, after n value-changing sets, after a reboot), a value rewritten after its
echo, parameters silent after a reboot, parameters that appear or vanish at a reboot. Default: none of them."""
from __future__ import annotations

import math
import time

import pytest

from harness.param_vehicle import link_to, snapshot_raw, vehicle
from sitl_bridge.param_vehicle import PX4_REJECT_TEXT
from tricopter_gcs.link.commands import reboot_and_wait
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_pull import read_params
from tricopter_gcs.link.param_wire import param_id_str, param_value_raw
from tricopter_gcs.px4.param_codec import encode_bits
from tricopter_gcs.px4.params import PX4Param, ParamType
from tricopter_gcs.errors import LinkError

F = ParamType.REAL32
FAST = ProtocolOptions(min_total_s=0.2, read_attempts=4)


def _set(link, name, value, wait_s=0.15):
    """One PARAM_SET; every PARAM_VALUE of ``name`` (raw bytes) and STATUSTEXT seen within ``wait_s``."""
    link.send("PARAM_SET", target_system=1, target_component=1, param_id=name,
              param_value_raw=encode_bits(value, F), param_type=int(F))
    values, texts = [], []
    deadline = time.monotonic() + wait_s
    while (left := deadline - time.monotonic()) > 0:
        m = link.recv(types=("PARAM_VALUE", "STATUSTEXT"), timeout_s=left)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text if isinstance(m.text, str) else m.text.decode())
        elif param_id_str(m) == name:
            values.append(param_value_raw(m))
    return values, texts


def test_no_fault_by_default_set_echoed_twice_and_taken():
    with vehicle() as r, link_to(r.url) as link:
        values, texts = _set(link, "MC_ROLL_P", 7.0)
        assert values == [encode_bits(7.0, F)] * 2 and texts == []
        assert r.server.value("MC_ROLL_P") == 7.0 and not r.silenced and r.rejected == {}


def test_rejected_set_answers_the_unchanged_value_and_the_px4_statustext():
    with vehicle(reject_sets=["MC_ROLL_P"]) as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        values, texts = _set(link, "MC_ROLL_P", 7.0)
        assert values == [before["MC_ROLL_P"]] and texts == [PX4_REJECT_TEXT.format(name="MC_ROLL_P")]
        assert snapshot_raw(r) == before and r.rejected == {"MC_ROLL_P": 1}
        values, _ = _set(link, "MC_PITCH_P", 7.0)  # other names unaffected
        assert values == [encode_bits(7.0, F)] * 2
        r.reject_sets("MC_PITCH_P", text="custom {name} no", echo=False)
        values, texts = _set(link, "MC_PITCH_P", 8.0)
        assert values == [] and texts == ["custom MC_PITCH_P no"] and r.server.value("MC_PITCH_P") == 7.0
        r.clear_faults()
        assert _set(link, "MC_ROLL_P", 7.0)[0] == [encode_bits(7.0, F)] * 2


def test_reject_after_one_changing_set():
    with vehicle() as r, link_to(r.url) as link:
        r.reject_sets("MC_ROLL_P", after_sets=1)
        assert _set(link, "MC_ROLL_P", 7.0)[0] == [encode_bits(7.0, F)] * 2
        values, texts = _set(link, "MC_ROLL_P", 8.0)
        assert values == [encode_bits(7.0, F)] and len(texts) == 1 and r.server.value("MC_ROLL_P") == 7.0


def test_silent_parameter_answers_nothing_and_takes_no_set():
    with vehicle() as r, link_to(r.url) as link:
        old = r.server.raw("MC_ROLL_P")
        r.silence("MC_ROLL_P")
        assert _set(link, "MC_ROLL_P", 7.0) == ([], []) and r.server.raw("MC_ROLL_P") == old
        found, missing = read_params(link, ["MC_ROLL_P", "MC_PITCH_P"], FAST)
        assert set(found) == {"MC_PITCH_P"} and missing == ("MC_ROLL_P",)


def test_silent_after_n_changing_sets_a_retry_does_not_count():
    with vehicle() as r, link_to(r.url) as link:
        r.silence("MC_ROLL_P", after_sets=2)
        assert len(_set(link, "MC_ROLL_P", 7.0)[0]) == 2
        assert len(_set(link, "MC_ROLL_P", 7.0)[0]) == 2  # same value again (a retry): not counted
        assert len(_set(link, "MC_ROLL_P", 6.0)[0]) == 2
        found, _ = read_params(link, ["MC_ROLL_P"], FAST)
        assert found["MC_ROLL_P"].value == 6.0  # still answers reads until the next changing set
        assert _set(link, "MC_ROLL_P", 5.0) == ([], []) and r.server.value("MC_ROLL_P") == 6.0
        assert r.silenced == {"MC_ROLL_P"}


def test_silent_right_after_the_nth_changing_set_was_echoed():
    with vehicle() as r, link_to(r.url) as link:
        r.silence("MC_ROLL_P", after_sets=1, immediately=True)
        assert _set(link, "MC_ROLL_P", 7.0)[0] == [encode_bits(7.0, F)]  # the echo, not the duplicate
        assert r.server.value("MC_ROLL_P") == 7.0 and r.silenced == {"MC_ROLL_P"}
        found, missing = read_params(link, ["MC_ROLL_P"], FAST)
        assert not found and missing == ("MC_ROLL_P",)


def test_rewrite_after_the_echo():
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=1)
        assert _set(link, "MC_ROLL_P", 7.0)[0] == [encode_bits(7.0, F)] * 2  # the echo says 7.0 ...
        assert r.server.value("MC_ROLL_P") == 3.25  # ... the vehicle has 3.25
        _set(link, "MC_ROLL_P", 7.0)
        assert r.server.value("MC_ROLL_P") == 7.0  # once
        r.rewrite_after_sets("MC_ROLL_P", 3.5, repeat=True)
        for v in (1.0, 2.0):
            _set(link, "MC_ROLL_P", v)
            assert r.server.value("MC_ROLL_P") == 3.5  # every time


def test_silent_after_reboot_and_params_after_boot():
    opts = ProtocolOptions(min_total_s=0.2, read_attempts=4)
    with vehicle(silent_after_reboot=["MC_ROLL_P"], params_after_boot_s=0.8) as r, link_to(r.url) as link:
        found, _ = read_params(link, ["MC_ROLL_P"], opts)
        assert "MC_ROLL_P" in found and not r.silenced
        reboot_and_wait(link, opts)
        assert r.reboots == 1 and r.silenced == {"MC_ROLL_P"}
        t0 = time.monotonic()
        found, missing = read_params(link, ["MC_PITCH_P"], opts)  # heartbeats are back, parameters not yet
        assert missing == ("MC_PITCH_P",) and time.monotonic() - t0 < 0.8
        time.sleep(0.8)
        found, missing = read_params(link, ["MC_PITCH_P", "MC_ROLL_P"], opts)
        assert set(found) == {"MC_PITCH_P"} and missing == ("MC_ROLL_P",)


def test_never_back_after_a_reboot():
    with vehicle(reboot_s=math.inf) as r, link_to(r.url) as link:
        with pytest.raises(LinkError, match="did not come back within 1 s"):
            reboot_and_wait(link, ProtocolOptions(reboot_timeout_s=1.0))


def test_appear_and_vanish_at_reboot():
    new = PX4Param("TRI_NEW_PARAM", 2.5, F)
    with vehicle(appear_at_reboot=[new], vanish_at_reboot=["MC_ROLL_P"]) as r, link_to(r.url) as link:
        found, _ = read_params(link, ["TRI_NEW_PARAM", "MC_ROLL_P"], FAST)
        assert set(found) == {"MC_ROLL_P"}
        reboot_and_wait(link)
        found, _ = read_params(link, ["TRI_NEW_PARAM", "MC_ROLL_P"], FAST)
        assert set(found) == {"TRI_NEW_PARAM"} and found["TRI_NEW_PARAM"].value == 2.5
        _, texts = _set(link, "MC_ROLL_P", 7.0)
        assert texts == ["[pm] unknown param: MC_ROLL_P"]
