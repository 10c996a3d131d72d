"""Verdicts of the rollback (`rollback` in tricopter_gcs/link/param_rollback.py): each of its lists
(restored, gone, failed) given where it must be and not where it must not, against the faulty parameter
vehicle on loopback UDP. The push fails on purpose (a refused set) to make it roll back."""
from __future__ import annotations

import pytest

from harness.param_vehicle import link_to, snapshot_raw, vehicle
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_push import push
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32
DEFAULTS = default_px4_params()
FAST = ProtocolOptions(min_total_s=0.2, settle_s=0.2, set_attempts=5, read_attempts=5, rollback_attempts=6,
                       name_probe_attempts=5)
NAMES = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
REBOOT = {"SYS_AUTOSTART"}


def _three(offset: float = 1.0) -> ParamSet:
    return ParamSet(DEFAULTS[n].with_value(DEFAULTS[n].value + offset) for n in NAMES)


def _changed(before, r) -> set[str]:
    after = snapshot_raw(r)
    return {n for n in set(before) | set(after) if before.get(n) != after.get(n)}


# -- restored -----------------------------------------------------------------------------------------------
def test_restored_lists_every_touched_name_latest_first():
    floats = [p for p in DEFAULTS.values() if p.type is F and not p.name.startswith("CA_")][:20]
    desired = ParamSet(p.with_value(p.value + 2.0) for p in floats)
    refused = floats[7].name
    with vehicle(reject_sets=[refused]) as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rolled_back" and rep.failed == (refused,)
        touched = [c.name for c in rep.plan.changes]
        assert rep.rollback.restored == tuple(reversed(touched))
        assert rep.rollback.gone == () and rep.rollback.failed == ()
        assert snapshot_raw(r) == before


def test_moved_after_the_rollback_echo_set_again_and_then_restored():
    """A module rewrites MC_ROLL_P right after the rollback's echo: the read-back catches it, the re-set is
    verified, so it counts as restored (and the vehicle is as before)."""
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=2)  # the push's set, then the rollback's
        r.reject_sets("MC_PITCH_P")
        before = snapshot_raw(r)
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rolled_back" and rep.failed == ("MC_PITCH_P",)
        assert sorted(rep.rollback.restored) == sorted(NAMES) and rep.rollback.failed == ()
        assert snapshot_raw(r) == before


def test_a_failed_re_set_after_the_read_back_is_not_restored():
    """The read-back finds MC_ROLL_P moved (3.25 after the rollback's echo), the vehicle then goes silent on it:
    the re-set fails, so it is not restored but failed; the others are restored."""
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=2)
        r.silence("MC_ROLL_P", after_sets=2)  # answers the read-back, not the re-set
        r.reject_sets("MC_PITCH_P")
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_PITCH_P",)
        assert "MC_ROLL_P" not in rep.rollback.restored and rep.rollback.failed == ("MC_ROLL_P",)
        assert sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"] and rep.rollback.gone == ()
        assert _changed(before, r) == {"MC_ROLL_P"} and r.server.value("MC_ROLL_P") == 3.25


def test_a_refused_re_set_after_the_read_back_is_failed_and_not_sent_again():
    """The read-back finds MC_ROLL_P moved; its re-set is refused (the vehicle keeps 3.25 and says so): failed,
    and not set again in the later read-back rounds (one refusal)."""
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=2)
        r.reject_sets("MC_ROLL_P", after_sets=2)
        r.reject_sets("MC_PITCH_P")
        before = snapshot_raw(r)
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_PITCH_P",)
        assert rep.rollback.failed == ("MC_ROLL_P",) and sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"]
        assert r.rejected["MC_ROLL_P"] == 1
        assert _changed(before, r) == {"MC_ROLL_P"} and r.server.value("MC_ROLL_P") == 3.25


def test_a_value_moved_after_every_re_set_is_failed_after_the_read_back_rounds():
    """A module rewrites MC_ROLL_P after every set: each re-set is echoed, each read-back finds it moved
    again; after the last round it is failed, never restored."""
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=1, repeat=True)
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_ROLL_P",)
        assert rep.rollback.failed == ("MC_ROLL_P",) and "MC_ROLL_P" not in rep.rollback.restored
        assert sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"] and rep.rollback.gone == ()
        assert r.server.value("MC_ROLL_P") == 3.25


def test_a_parameter_silent_in_the_rollback_read_back_is_not_restored():
    """MC_ROLL_P echoes the rollback's set, then says nothing: the read-back cannot confirm it, so the
    rollback does not count it restored (nor gone: it never appeared)."""
    with vehicle() as r, link_to(r.url) as link:
        r.silence("MC_ROLL_P", after_sets=2, immediately=True)
        r.reject_sets("MC_PITCH_P")
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_PITCH_P",)
        assert rep.rollback.failed == ("MC_ROLL_P",) and rep.rollback.gone == ()
        assert sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"]


# -- gone ---------------------------------------------------------------------------------------------------
def _rotors() -> ParamSet:
    return ParamSet([PX4Param("CA_ROTOR_COUNT", 6, I), PX4Param("CA_ROTOR4_PX", -0.3, F),
                     PX4Param("CA_ROTOR5_PY", 0.4, F)])


def test_appeared_parameters_gone_again_when_the_rollback_restores_their_count():
    """CA_ROTOR4_PX / CA_ROTOR5_PY appear after CA_ROTOR_COUNT 6 (stage 2); CA_ROTOR5_PY is refused, the rollback
    sets CA_ROTOR_COUNT back to 4 and both vanish again: gone, as before the push."""
    with vehicle(reject_sets=["CA_ROTOR5_PY"]) as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, _rotors(), opts=FAST)
        assert rep.status == "rolled_back" and rep.failed == ("CA_ROTOR5_PY",)
        assert rep.appeared == ("CA_ROTOR4_PX", "CA_ROTOR5_PY") and len(rep.stages) == 2
        assert sorted(rep.rollback.gone) == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
        assert rep.rollback.restored == ("CA_ROTOR_COUNT",) and rep.rollback.failed == ()
        assert snapshot_raw(r) == before and "CA_ROTOR4_PX" not in r.server.used_names()


def test_an_appeared_parameter_not_set_back_is_not_hidden_and_not_called_gone():
    """The fault matrix's MIXED cell, made exact: CA_ROTOR5_PY is refused (a rollback), and the vehicle goes
    silent on CA_ROTOR4_PX after the push's set (its rollback set changes nothing). Restoring CA_ROTOR_COUNT
    would hide CA_ROTOR4_PX with the pushed -0.3 kept: a rollback that did so and called it "gone" claimed an
    unchanged vehicle (measured: CA_SV_TL0_TD left at 270 behind "vehicle verified unchanged"). The count is
    left, and both are reported not restored."""
    with vehicle(reject_sets=["CA_ROTOR5_PY"]) as r, link_to(r.url) as link:
        r.silence("CA_ROTOR4_PX", after_sets=1)
        rep = push(link, _rotors(), opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("CA_ROTOR5_PY",)
        assert rep.rollback.gone == ()
        assert "CA_ROTOR4_PX" in rep.rollback.failed and "CA_ROTOR_COUNT" in rep.rollback.failed
        assert r.server.value("CA_ROTOR4_PX") == pytest.approx(-0.3, abs=1e-7)  # float32: not set back
        assert "CA_ROTOR4_PX" in r.server.used_names()  # and still listed, not hidden


def test_appeared_parameters_gone_after_a_reboot_that_forgot_everything():
    desired = _rotors().updated([PX4Param("SYS_AUTOSTART", 14001, I)])
    with vehicle() as r, link_to(r.url) as link:  # no persistence: the reboot restores every default
        rep = push(link, desired, reboot=True, reboot_required=REBOOT, opts=FAST)
        assert rep.status == "rolled_back" and rep.verified_after_reboot is False
        assert rep.appeared == ("CA_ROTOR4_PX", "CA_ROTOR5_PY")
        assert sorted(rep.rollback.gone) == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
        assert sorted(rep.rollback.restored) == ["CA_ROTOR_COUNT", "SYS_AUTOSTART"] and rep.rollback.failed == ()


def test_a_parameter_that_had_not_appeared_and_vanishes_is_failed_not_gone(tmp_path):
    """MC_ROLL_P was on the vehicle before the push and is gone after the reboot: the vehicle is not as
    before, so it is failed, never gone."""
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    with vehicle(persist_path=tmp_path / "p.params", vanish_at_reboot=["MC_ROLL_P"]) as r, \
            link_to(r.url) as link:
        rep = push(link, desired, reboot=True, reboot_required=REBOOT, opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_ROLL_P",) and rep.appeared == ()
        assert rep.rollback.gone == () and rep.rollback.failed == ("MC_ROLL_P",)
        assert rep.rollback.restored == ("SYS_AUTOSTART",)


def test_a_parameter_silent_in_the_rollback_is_failed_not_gone():
    with vehicle() as r, link_to(r.url) as link:
        r.silence("MC_YAW_P", after_sets=1)
        r.reject_sets("MC_PITCH_P")
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rollback_failed" and rep.rollback.gone == ()
        assert rep.rollback.failed == ("MC_YAW_P",)


# -- failed -------------------------------------------------------------------------------------------------
def test_failed_lists_the_name_whose_rollback_was_refused_and_only_it():
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        r.reject_sets("MC_YAW_P", after_sets=1)  # the push's set taken, the rollback's refused
        r.reject_sets("MC_ROLL_P")
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_ROLL_P",)
        assert rep.rollback.failed == ("MC_YAW_P",) and sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_ROLL_P"]
        assert _changed(before, r) == {"MC_YAW_P"}


def test_a_refused_name_whose_value_never_changed_is_not_failed():
    """Refused in the push and in the rollback: its value is the backup's, so it is restored, not failed."""
    with vehicle(reject_sets=["MC_ROLL_P", "MC_YAW_P"]) as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rolled_back" and sorted(rep.failed) == ["MC_ROLL_P", "MC_YAW_P"]
        assert rep.rollback.failed == () and sorted(rep.rollback.restored) == sorted(NAMES)
        assert snapshot_raw(r) == before
