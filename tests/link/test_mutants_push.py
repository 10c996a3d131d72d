"""Parts of `push` (tricopter_gcs/link/param_push.py) that the verdict tests did not pin, each a survivor
of the mutation run (docs/mutation-testing.md), against the parameter vehicle on loopback UDP:

- the report of a push that sends nothing (dry run, nothing to do): every field, not only the status;
- a value that does not fit the vehicle's type: the whole message, and not one PARAM_SET sent;
- names the vehicle does not have: re-read once more only when the link lost something (a clean link's
  quick answer is final; a lossy link's is not), counted in reads the vehicle received;
- the sets counted in the report are the sets the vehicle received;
- a parameter that needs a reboot: the vehicle is rebooted only when the push is asked to.
"""
from __future__ import annotations

import dataclasses

import pytest

from harness.param_vehicle import link_to, lossy, vehicle
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.errors import InputError
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_push import push
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32
DEFAULTS = default_px4_params()
FAST = ProtocolOptions(min_total_s=0.2, settle_s=0.2, set_attempts=5, read_attempts=5, rollback_attempts=6,
                       name_probe_attempts=5)
#: the lossy-link test's budget: with 30 % lost each way a set or read fails an attempt about half the time,
#: so 5 attempts fail a name in about 3 % of pushes (seen on a loaded machine, where retries reorder the
#: proxy's draws); 12 make it 0.03 %, and a request is given the default 1.5 s however starved the host is
LOSSY = dataclasses.replace(FAST, set_attempts=12, read_attempts=12, rollback_attempts=12, min_total_s=1.5)
#: a request waits 0.5 s for its answer: no retry of a present name on a loaded machine, so reads can be counted
COUNTED = ProtocolOptions(timeout_s=0.5, min_timeout_s=0.5, max_timeout_s=0.5, min_total_s=0.0, settle_s=0.1,
                          read_attempts=6, name_probe_attempts=6, quick_absent_attempts=2, quick_absent_s=0.0)


@pytest.mark.parametrize("mode", ["dry_run", "nothing_to_do"])
def test_a_push_that_sends_nothing_reports_nothing_done(mode):
    roll = DEFAULTS["MC_ROLL_P"]
    value = roll.value + 1.0 if mode == "dry_run" else roll.value
    desired = ParamSet([roll.with_value(value), PX4Param("NO_SUCH_PARAM", 1, I)])
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, dry_run=mode == "dry_run", opts=FAST)
        assert r.sets_of == {}
    assert rep.status == mode and rep.ok is True
    assert (rep.stages, rep.verified, rep.failed, rep.appeared) == ((), (), (), ())
    assert rep.unknown == ("NO_SUCH_PARAM",)
    assert (rep.rebooted, rep.verified_after_reboot, rep.rollback, rep.backup) == (False, None, None, None)
    assert (rep.n_sets_sent, rep.n_retries, dict(rep.mismatches)) == (0, 0, {})
    assert rep.warnings == (() if mode == "dry_run" else ("1 parameter(s) not on the vehicle",))
    assert [c.name for c in rep.plan.changes] == (["MC_ROLL_P"] if mode == "dry_run" else [])


def test_a_value_that_does_not_fit_the_vehicle_type_is_refused_before_any_set():
    desired = ParamSet([DEFAULTS["MC_ROLL_P"].with_value(7.0), PX4Param("CA_ROTOR_COUNT", 3.5, F),
                        PX4Param("SYS_AUTOSTART", 4001.25, F)])
    with vehicle() as r, link_to(r.url) as link:
        with pytest.raises(InputError) as exc:
            push(link, desired, opts=FAST)
        assert r.sets_of == {}
    assert str(exc.value) == ("2 value(s) do not fit the vehicle's parameter types, e.g. CA_ROTOR_COUNT = 3.5 "
                              "(REAL32 in the file, INT32 on the vehicle); nothing sent")


def test_an_absent_name_on_a_clean_link_is_not_read_again():
    """Ten present names, one absent: each present name answers its first read (a clean link, with enough
    answers to tell: MIN_CLEAN_ANSWERS), so the absent one gets only its quick reads (quick_absent_attempts = 2)
    in the plan, two more after the push (the stage probe), and the final read-back reads the ten:
    10 + 2 + 2 + 10 reads and no list. A re-read of the absent name after the plan (what a lossy link gets)
    would add name_probe_attempts = 6."""
    from tricopter_gcs.link.request_window import MIN_CLEAN_ANSWERS

    present = [n for n in DEFAULTS if n.startswith("MC_")][:10]
    assert len(present) == MIN_CLEAN_ANSWERS
    desired = ParamSet([*(DEFAULTS[n].with_value(DEFAULTS[n].value + 1.0) for n in present),
                        PX4Param("NO_SUCH_PARAM", 1, I)])
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, opts=COUNTED)
        assert rep.status == "done" and sorted(rep.verified) == sorted(present) and rep.unknown == ("NO_SUCH_PARAM",)
        assert r.received.get("PARAM_REQUEST_READ", 0) == 10 + 2 + 2 + 10
        assert r.received.get("PARAM_REQUEST_LIST", 0) == 0  # a clean link's quick answer: no re-list
        assert all(r.sets_of[n] == 1 for n in present) and "NO_SUCH_PARAM" not in r.sets_of


def test_an_absent_name_beside_too_few_answers_is_confirmed_by_the_list():
    """One present name answering is no evidence that the link is clean: the absent name is read again with the
    full attempts and then looked for in the whole list before it is called not on the vehicle (on a lossy
    link a real name whose answers were all lost was skipped this way, the push still saying done)."""
    desired = ParamSet([DEFAULTS["MC_ROLL_P"].with_value(7.0), PX4Param("NO_SUCH_PARAM", 1, I)])
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, opts=COUNTED)
        assert rep.status == "done" and rep.verified == ("MC_ROLL_P",) and rep.unknown == ("NO_SUCH_PARAM",)
        assert r.received.get("PARAM_REQUEST_LIST", 0) == 1
        assert r.sets_of == {"MC_ROLL_P": 1}


def test_an_absent_name_on_a_lossy_link_is_read_again_and_the_push_completes():
    names = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
    desired = ParamSet([*(DEFAULTS[n].with_value(DEFAULTS[n].value + 1.0) for n in names),
                        PX4Param("NO_SUCH_PARAM", 1, I)])
    # a small vehicle: the push re-lists it for the absent name (a lossy link), 30 % of datagrams lost each way
    small = ParamSet([DEFAULTS[n] for n in (*names, "CA_ROTOR_COUNT", "SYS_AUTOSTART", "MPC_XY_P", "MPC_Z_P")])
    with vehicle(params=small) as r, lossy(r.port, drop=0.3, seed=3) as px, link_to(px.url) as link:
        rep = push(link, desired, opts=LOSSY)
        assert rep.status == "done" and sorted(rep.verified) == sorted(names) and rep.unknown == ("NO_SUCH_PARAM",)
        assert "NO_SUCH_PARAM" not in r.sets_of
        assert all(r.server.value(n) == DEFAULTS[n].value + 1.0 for n in names)


def test_the_sets_counted_are_the_sets_the_vehicle_received():
    names = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
    desired = ParamSet(DEFAULTS[n].with_value(DEFAULTS[n].value + 1.0) for n in names)
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, desired, opts=FAST)
        assert rep.status == "done"
        assert rep.n_sets_sent == sum(r.sets_of.values()) >= 3  # loopback loses nothing: every set arrived
        assert rep.n_retries == rep.n_sets_sent - 3


@pytest.mark.parametrize("reboot", [False, True])
def test_a_reboot_only_when_asked_and_only_when_a_parameter_needs_it(tmp_path, reboot):
    """SYS_AUTOSTART needs a reboot: without reboot=True it is set and verified, the vehicle is not rebooted
    and the report lists it as needing one. With reboot=True but no such parameter: no reboot either."""
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    needs = {"SYS_AUTOSTART"}
    if reboot:
        desired = ParamSet([DEFAULTS["MC_ROLL_P"].with_value(7.0)])
    with vehicle(persist_path=tmp_path / "p.params") as r, link_to(r.url) as link:
        rep = push(link, desired, reboot=reboot, reboot_required=needs, opts=FAST)
        assert rep.status == "done" and r.reboots == 0
        assert (rep.rebooted, rep.verified_after_reboot) == (False, None)
        assert rep.reboot_required == (() if reboot else ("SYS_AUTOSTART",))
        assert sorted(rep.verified) == sorted(desired.keys())


def test_a_set_whose_answers_are_all_lost_is_verified_by_reading_it():
    """MC_PITCH_P's sets arrive but every answer to them is lost (the vehicle's fault lose_echoes, until a
    read asks for it by name): the push's set window gives up on it after its attempts, and the re-read then
    finds the value set, so it is verified, not failed (a push that called it failed would roll back a value
    the vehicle holds)."""
    desired = ParamSet(DEFAULTS[n].with_value(DEFAULTS[n].value + 1.0) for n in ("MC_ROLL_P", "MC_PITCH_P"))
    with vehicle() as r, link_to(r.url) as link:
        r.lose_echoes("MC_PITCH_P")
        rep = push(link, desired, opts=FAST)
        assert rep.status == "done" and sorted(rep.verified) == ["MC_PITCH_P", "MC_ROLL_P"], rep.status
        assert r.sets_of["MC_PITCH_P"] == FAST.set_attempts  # every attempt went out: none was answered
        assert r.server.value("MC_PITCH_P") == DEFAULTS["MC_PITCH_P"].value + 1.0
