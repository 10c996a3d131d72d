"""Verdicts of `push` (tricopter_gcs/link/param_push.py): each status given where it must be and not
where it must not, with the names it lists, against the faulty parameter vehicle on loopback UDP."""
from __future__ import annotations

import math
from dataclasses import replace

from harness.param_vehicle import link_to, snapshot_raw, vehicle
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_push import push
from tricopter_gcs.px4.param_codec import encode_bits
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32
DEFAULTS = default_px4_params()
#: failures decided after fewer attempts and 0.2 s (not 1.5 s): short runs, same verdicts
FAST = ProtocolOptions(min_total_s=0.2, settle_s=0.2, set_attempts=5, read_attempts=5, rollback_attempts=6,
                       name_probe_attempts=5)
NAMES = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
REBOOT = {"SYS_AUTOSTART"}


def _three(offset: float = 1.0) -> ParamSet:
    return ParamSet(DEFAULTS[n].with_value(DEFAULTS[n].value + offset) for n in NAMES)


def _on_vehicle(r, desired) -> bool:
    return all(r.server.raw(n) == encode_bits(p.value, p.type) for n, p in desired.items())


# -- done ---------------------------------------------------------------------------------------------------
def test_done_when_every_set_is_verified():
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, opts=FAST)
        assert rep.status == "done" and rep.ok
        assert sorted(rep.verified) == sorted(NAMES) and rep.failed == () and rep.unknown == ()
        assert rep.rollback is None and rep.mismatches == {}
        assert _on_vehicle(r, desired)


def test_not_done_when_one_set_is_refused_with_the_px4_statustext():
    """PX4 answers a refused set with the unchanged value and STATUSTEXT '[pm] unknown param: NAME': the set
    fails at that answer (not after 8 retries), the others are rolled back, the vehicle is as before."""
    desired = _three()
    with vehicle(reject_sets=["MC_PITCH_P"]) as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rolled_back" and not rep.ok
        assert rep.failed == ("MC_PITCH_P",) and sorted(rep.verified) == ["MC_ROLL_P", "MC_YAW_P"]
        assert rep.mismatches["MC_PITCH_P"] == {"target": desired["MC_PITCH_P"].value,
                                               "vehicle": DEFAULTS["MC_PITCH_P"].value}
        # every touched name restored, the refused one too (its value never changed); none gone or failed
        assert sorted(rep.rollback.restored) == sorted(NAMES)
        assert rep.rollback.gone == () and rep.rollback.failed == () and rep.rollback.ok
        assert snapshot_raw(r) == before
        # the refusal was taken as the answer: one set in the push, one in the rollback (a client that ignores
        # the STATUSTEXT sends set_attempts = 8 before it gives up); <= 3 allows one retry on a loaded machine
        assert r.sets_of["MC_PITCH_P"] <= 3 and r.rejected["MC_PITCH_P"] == r.sets_of["MC_PITCH_P"]


def test_not_done_when_a_refusal_has_a_text_the_client_does_not_know():
    """Another STATUSTEXT (or none): the unchanged value in the echo is no verification; after its attempts and a
    re-read showing the old value the name fails."""
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        r.reject_sets("MC_YAW_P", text="MC_YAW_P: value out of range")
        r.reject_sets("MC_ROLL_P", text=None)
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rolled_back"
        assert sorted(rep.failed) == ["MC_ROLL_P", "MC_YAW_P"] and rep.verified == ("MC_PITCH_P",)
        assert sorted(rep.rollback.restored) == sorted(NAMES) and rep.rollback.failed == ()
        assert r.sets_of["MC_YAW_P"] >= FAST.set_attempts  # no known rejection text: retried
        # the re-read after the attempts shows the old value: that is what the report says the vehicle has
        for n in ("MC_ROLL_P", "MC_YAW_P"):
            assert rep.mismatches[n] == {"target": desired[n].value, "vehicle": DEFAULTS[n].value}
        assert snapshot_raw(r) == before


def test_not_done_when_a_verified_value_is_changed_after_its_echo():
    """A module of the vehicle rewrites MC_YAW_P right after echoing the push's set: the final read-back
    catches it, it is failed (not verified), and everything is rolled back."""
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_YAW_P", 0.125, after_sets=1)
        before = snapshot_raw(r)
        rep = push(link, _three(), opts=FAST)
        assert rep.status == "rolled_back" and rep.failed == ("MC_YAW_P",)
        assert sorted(rep.verified) == ["MC_PITCH_P", "MC_ROLL_P"]
        assert rep.mismatches["MC_YAW_P"]["vehicle"] == "changed after its echo"
        assert sorted(rep.rollback.restored) == sorted(NAMES) and rep.rollback.failed == ()
        assert snapshot_raw(r) == before


# -- nothing_to_do ------------------------------------------------------------------------------------------
def test_nothing_to_do_when_every_value_is_already_there():
    desired = ParamSet([DEFAULTS[n] for n in NAMES] + [PX4Param("NO_SUCH_PARAM", 1, I)])
    with vehicle() as r, link_to(r.url) as link:
        r.reject_sets(*NAMES)  # would refuse any set: none is sent
        rep = push(link, desired, opts=FAST)
        assert rep.status == "nothing_to_do" and rep.ok and rep.n_sets_sent == 0
        assert rep.verified == () and rep.failed == () and rep.unknown == ("NO_SUCH_PARAM",)
        assert sorted(rep.plan.unchanged) == sorted(NAMES)
        assert r.received.get("PARAM_SET", 0) == 0 and any("not on the vehicle" in w for w in rep.warnings)


def test_not_nothing_to_do_when_one_value_differs():
    desired = ParamSet([DEFAULTS["MC_ROLL_P"], DEFAULTS["MC_PITCH_P"], DEFAULTS["MC_YAW_P"].with_value(9.0)])
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, opts=FAST)
        assert rep.status == "done" and rep.verified == ("MC_YAW_P",)
        assert [c.name for c in rep.plan.changes] == ["MC_YAW_P"]
        assert set(r.sets_of) == {"MC_YAW_P"}  # only the changed name was set


# -- dry_run ------------------------------------------------------------------------------------------------
def test_dry_run_sends_no_set_even_to_a_faulty_armed_vehicle():
    backups = []
    with vehicle(reject_sets=list(NAMES)) as r, link_to(r.url) as link:
        r.server.armed = True
        before = snapshot_raw(r)
        rep = push(link, _three(), dry_run=True, backup=backups.append, opts=FAST)
        assert rep.status == "dry_run" and rep.ok and rep.rollback is None
        assert sorted(c.name for c in rep.plan.changes) == sorted(NAMES)
        assert rep.verified == () and rep.failed == () and rep.n_sets_sent == 0
        assert r.received.get("PARAM_SET", 0) == 0 and backups == [] and snapshot_raw(r) == before


def test_not_dry_run_without_the_flag():
    backups = []
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, _three(), dry_run=False, backup=lambda s: backups.append(s) or "b", opts=FAST)
        assert rep.status == "done" and rep.backup == "b" and len(backups) == 1
        assert set(backups[0]) == set(NAMES) and all(backups[0][n] == DEFAULTS[n] for n in NAMES)


# -- rolled_back / rollback_failed --------------------------------------------------------------------------
def test_rollback_failed_when_a_refused_rollback_leaves_a_changed_value():
    """MC_ROLL_P is taken by the push, then refused (the rollback's set): it stays at the pushed value."""
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        r.reject_sets("MC_ROLL_P", after_sets=1)
        r.reject_sets("MC_PITCH_P")
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rollback_failed" and not rep.ok and not rep.rollback.ok
        assert rep.failed == ("MC_PITCH_P",)
        assert rep.rollback.failed == ("MC_ROLL_P",) and "MC_ROLL_P" not in rep.rollback.restored
        assert sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"] and rep.rollback.gone == ()
        assert r.server.value("MC_ROLL_P") == desired["MC_ROLL_P"].value
        assert r.server.value("MC_YAW_P") == DEFAULTS["MC_YAW_P"].value


def test_rollback_failed_when_a_parameter_goes_silent_in_the_rollback():
    desired = _three()
    with vehicle() as r, link_to(r.url) as link:
        r.silence("MC_YAW_P", after_sets=1)  # takes the push's set, then says nothing more
        r.reject_sets("MC_PITCH_P")
        before = snapshot_raw(r)
        rep = push(link, desired, opts=FAST)
        assert rep.status == "rollback_failed"
        assert rep.failed == ("MC_PITCH_P",) and "MC_YAW_P" in rep.verified
        assert rep.rollback.failed == ("MC_YAW_P",) and rep.rollback.gone == ()  # it never appeared: not "gone"
        assert sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_ROLL_P"]
        after = snapshot_raw(r)
        assert {n for n in before if after[n] != before[n]} == {"MC_YAW_P"}


# -- reboot ----------------------------------------------------------------------------------------------
def _reboot_push(r, link, desired, **kw):
    return push(link, desired, reboot=True, reboot_required=REBOOT, opts=kw.pop("opts", FAST), **kw)


def test_done_and_verified_after_a_reboot_whose_parameters_come_late(tmp_path):
    """Heartbeats are back after the reboot, parameters 0.5 s later: the verification's reads retry and wait."""
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    with vehicle(persist_path=tmp_path / "p.params", params_after_boot_s=0.5) as r, link_to(r.url) as link:
        rep = _reboot_push(r, link, desired, opts=ProtocolOptions(settle_s=0.2))
        assert rep.status == "done" and rep.rebooted and rep.verified_after_reboot is True and r.reboots == 1
        assert sorted(rep.verified) == ["MC_ROLL_P", "SYS_AUTOSTART"] and rep.failed == ()
        assert _on_vehicle(r, desired)


def test_a_parameter_silent_after_the_reboot_is_not_verified(tmp_path):
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    with vehicle(persist_path=tmp_path / "p.params", silent_after_reboot=["MC_ROLL_P"]) as r, \
            link_to(r.url) as link:
        rep = _reboot_push(r, link, desired)
        assert rep.rebooted and rep.verified_after_reboot is False
        assert rep.status == "rollback_failed" and rep.failed == ("MC_ROLL_P",)
        assert rep.mismatches["MC_ROLL_P"] == {"target": 7.0, "vehicle": None}
        assert rep.rollback.restored == ("SYS_AUTOSTART",) and rep.rollback.failed == ("MC_ROLL_P",)
        assert r.server.value("SYS_AUTOSTART") == DEFAULTS["SYS_AUTOSTART"].value


def test_nothing_verified_when_no_parameter_answers_after_the_reboot(tmp_path):
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    with vehicle(persist_path=tmp_path / "p.params", params_after_boot_s=math.inf) as r, link_to(r.url) as link:
        rep = _reboot_push(r, link, desired)
        assert rep.rebooted and rep.verified_after_reboot is False and rep.status == "rollback_failed"
        assert sorted(rep.failed) == ["MC_ROLL_P", "SYS_AUTOSTART"]
        assert rep.rollback.restored == () and rep.rollback.gone == ()
        assert sorted(rep.rollback.failed) == ["MC_ROLL_P", "SYS_AUTOSTART"]


def test_a_vehicle_that_never_comes_back_is_a_lost_link_and_a_failed_rollback(tmp_path):
    """The set was verified, the reboot never ends: the push rolls back, and the rollback, finding the vehicle
    silent for rollback_link_timeout_s, fails with the link error as its reason (not a verification verdict)."""
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I)])
    with vehicle(reboot_s=math.inf) as r, link_to(r.url) as link:
        rep = _reboot_push(r, link, desired, opts=replace(FAST, reboot_timeout_s=1.0, rollback_link_timeout_s=1.0))
        assert rep.status == "rollback_failed" and rep.failed == () and rep.interrupted_phase == "verify"
        assert "did not come back within 1 s" in rep.link_lost and "link lost during" in rep.rollback_stopped
        assert rep.rollback.failed == ("SYS_AUTOSTART",) and r.reboots == 1


def test_a_parameter_that_appears_only_after_the_reboot_is_reported_not_set(tmp_path):
    """TRI_LATE is not on the vehicle at the push; it exists after the reboot. The push does not set it and says
    so: unknown (not on the vehicle when planned), not 'appeared' (that is for names pushed in a later stage)."""
    late = PX4Param("TRI_LATE", 1.0, F)
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), late.with_value(2.0)])
    with vehicle(persist_path=tmp_path / "p.params", appear_at_reboot=[late]) as r, link_to(r.url) as link:
        rep = _reboot_push(r, link, desired, opts=replace(FAST, name_probe_attempts=4))
        assert rep.status == "done" and rep.verified == ("SYS_AUTOSTART",) and rep.verified_after_reboot is True
        assert rep.unknown == ("TRI_LATE",) and rep.appeared == ()
        assert any("TRI_LATE" in w and "not set" in w for w in rep.warnings)
        assert r.server.value("TRI_LATE") == 1.0
