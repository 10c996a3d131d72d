"""The rollback's own decisions that no verdict test saw (the survivors of the mutation run on
`tricopter_gcs/link/param_rollback.py`, docs/mutation-testing.md), against the faulty parameter vehicle on
loopback UDP:

- a refused rollback set does not stop the rollback: every other touched parameter is still set back (the
  push stops at its first failure, the rollback must not);
- the progress callback hears the rollback as "rollback", one tick per parameter;
- a value that moves again after every re-set gets exactly three read-back rounds (three re-sets), then it
  is failed.
"""
from __future__ import annotations

from harness.param_vehicle import link_to, snapshot_raw, vehicle
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_push import push
from tricopter_gcs.px4.params import ParamSet, ParamType

F = ParamType.REAL32
DEFAULTS = default_px4_params()
#: one request in flight: the rollback's first (refused) name fails before any other is sent
ONE_AT_A_TIME = ProtocolOptions(window=1, min_total_s=0.2, settle_s=0.2, set_attempts=5, read_attempts=5,
                                rollback_attempts=6, name_probe_attempts=5)
#: no retry on a loaded machine (a retried set would be counted as a round): a request waits 1 s for its answer
PATIENT = ProtocolOptions(timeout_s=1.0, min_timeout_s=1.0, max_timeout_s=1.0, min_total_s=1.0, settle_s=0.2,
                          set_attempts=3, read_attempts=3, rollback_attempts=3, name_probe_attempts=3)
NAMES = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")


def _six() -> ParamSet:
    floats = [p for p in DEFAULTS.values() if p.type is F and not p.name.startswith("CA_")][:6]
    return ParamSet(p.with_value(p.value + 2.0) for p in floats)


def test_a_refused_rollback_set_does_not_stop_the_rollback():
    """The last name of the push is refused (the push stops there and rolls back, latest first); the one
    before it takes the push's set and refuses the rollback's, so it fails first in the rollback. One set
    in flight: were the rollback to stop at that failure, the four before it would never be set back."""
    desired = _six()
    with vehicle() as r, link_to(r.url) as link:
        order = [c.name for c in push(link, desired, dry_run=True, opts=ONE_AT_A_TIME).plan.changes]
        r.reject_sets(order[-1])
        # the push's set taken, the rollback's refused without a STATUSTEXT: it times out (a failure, where
        # PX4's "unknown param" text would make it "unknown", which never stops a window)
        r.reject_sets(order[-2], after_sets=1, text=None)
        before = snapshot_raw(r)
        rep = push(link, desired, opts=ONE_AT_A_TIME)
        assert [c.name for c in rep.plan.changes] == order
        assert rep.status == "rollback_failed" and rep.failed == (order[-1],)
        assert rep.rollback.failed == (order[-2],) and rep.rollback.gone == ()
        assert rep.rollback.restored == (order[-1], *reversed(order[:-2]))
        after = snapshot_raw(r)
        assert {n for n in before if after[n] != before[n]} == {order[-2]}
        assert all(r.sets_of[n] == 2 for n in order[:-2])  # each set, then set back


def test_progress_names_each_phase_with_one_tick_per_parameter():
    desired = _six()
    ticks: list[tuple[str, int, int]] = []
    with vehicle() as r, link_to(r.url) as link:
        refused = [c.name for c in push(link, desired, dry_run=True, opts=ONE_AT_A_TIME).plan.changes][-1]
        r.reject_sets(refused)
        rep = push(link, desired, opts=ONE_AT_A_TIME, progress=lambda what, done, total: ticks.append((what, done, total)))
        assert rep.status == "rolled_back"
    n = len(desired)
    assert ticks == ([("plan", k, n) for k in range(1, n + 1)] + [("push", k, n) for k in range(1, n + 1)]
                     + [("rollback", k, n) for k in range(1, n + 1)]
                     + [("rollback read-back", k, n) for k in range(1, n + 1)])  # every one restored: no check


def test_appeared_parameters_are_set_back_before_their_count_and_then_checked_gone():
    """CA_ROTOR5_PY refused (stage 2): the rollback sets the two appeared parameters back first, reads them
    back, then CA_ROTOR_COUNT, and checks by name that the two are gone: each phase heard by progress, in that
    order, with its own count."""
    from tricopter_gcs.px4.params import PX4Param

    I = ParamType.INT32
    desired = ParamSet([PX4Param("CA_ROTOR_COUNT", 6, I), PX4Param("CA_ROTOR4_PX", -0.3, F),
                        PX4Param("CA_ROTOR5_PY", 0.4, F)])
    ticks: list[tuple[str, int, int]] = []
    with vehicle(reject_sets=["CA_ROTOR5_PY"]) as r, link_to(r.url) as link:
        rep = push(link, desired, opts=ONE_AT_A_TIME, progress=lambda what, done, total: ticks.append((what, done, total)))
        assert rep.status == "rolled_back" and sorted(rep.rollback.gone) == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
    rb = [t for t in ticks if t[0].startswith("rollback")]
    assert rb == [("rollback", 1, 2), ("rollback", 2, 2), ("rollback read-back", 1, 2), ("rollback read-back", 2, 2),
                  ("rollback", 1, 1), ("rollback read-back", 1, 1),
                  ("rollback check", 1, 2), ("rollback check", 2, 2)], rb


def test_a_value_moved_after_every_re_set_gets_three_read_back_rounds():
    """A module rewrites MC_ROLL_P after every set. Its sets: the push's (moved after its echo: the final
    read-back sees it and rolls back), the rollback's, then one re-set per read-back round, three rounds;
    the fourth read-back finds it moved again and it is failed."""
    desired = ParamSet(DEFAULTS[n].with_value(DEFAULTS[n].value + 1.0) for n in NAMES)
    with vehicle() as r, link_to(r.url) as link:
        r.rewrite_after_sets("MC_ROLL_P", 3.25, after_sets=1, repeat=True)
        rep = push(link, desired, opts=PATIENT)
        assert rep.status == "rollback_failed" and rep.failed == ("MC_ROLL_P",)
        assert rep.rollback.failed == ("MC_ROLL_P",) and sorted(rep.rollback.restored) == ["MC_PITCH_P", "MC_YAW_P"]
        assert r.sets_of["MC_ROLL_P"] == 1 + 1 + 3
        assert r.sets_of["MC_PITCH_P"] == r.sets_of["MC_YAW_P"] == 2  # the push's and the rollback's


def _rotor_push(opts: ProtocolOptions, **faults):
    """CA_ROTOR_COUNT 4 -> 6 makes CA_ROTOR4_PX and CA_ROTOR5_PY appear; CA_ROTOR5_PY is refused, so the push
    rolls back with two appeared parameters."""
    from tricopter_gcs.px4.params import PX4Param

    desired = ParamSet([PX4Param("CA_ROTOR_COUNT", 6, ParamType.INT32), PX4Param("CA_ROTOR4_PX", -0.3, F),
                        PX4Param("CA_ROTOR5_PY", 0.4, F)])
    return desired, vehicle(reject_sets=["CA_ROTOR5_PY"], **faults)


def test_an_appeared_parameter_not_set_back_leaves_its_count_and_names_what_was_restored():
    """The rollback's first phase (the appeared parameters, before their count): CA_ROTOR4_PX takes the push's
    set and ignores the rollback's. The round stops there: CA_ROTOR_COUNT is not set back (restoring it would
    hide CA_ROTOR4_PX at its pushed value), the report lists what was restored (a tuple, possibly empty) and
    fails the rest."""
    desired, v = _rotor_push(ONE_AT_A_TIME)
    with v as r, link_to(r.url) as link:
        r.reject_sets("CA_ROTOR4_PX", after_sets=1, text=None, echo=False)
        rep = push(link, desired, opts=ONE_AT_A_TIME)
        assert rep.status == "rollback_failed" and rep.failed == ("CA_ROTOR5_PY",)
        rb = rep.rollback
        assert isinstance(rb.restored, tuple) and rb.restored == ("CA_ROTOR5_PY",)
        assert rb.gone == () and sorted(rb.failed) == ["CA_ROTOR4_PX", "CA_ROTOR_COUNT"]
        assert rb.to_dict()["restored"] == ["CA_ROTOR5_PY"] and not rb.ok
        assert r.server.param("CA_ROTOR_COUNT").value == 6 and r.server.param("CA_ROTOR4_PX").same_value(desired["CA_ROTOR4_PX"])
        assert r.sets_of["CA_ROTOR_COUNT"] == 1  # the push's set only


def test_the_rollback_check_reads_a_gone_name_with_the_probe_attempts_not_the_read_attempts():
    """The appeared parameters, hidden again by their count, answer no read: the check takes them as gone after
    name_probe_attempts reads (they may not exist), not after read_attempts. Timeouts that grow from a short
    first one (backoff 2, no floor of total time) make the count of reads follow the attempts."""
    opts = ProtocolOptions(window=1, timeout_s=0.05, min_timeout_s=0.05, max_timeout_s=5.0, backoff=2.0,
                           min_total_s=0.0, settle_s=0.2, set_attempts=5, read_attempts=9, rollback_attempts=6,
                           name_probe_attempts=3)
    desired, v = _rotor_push(opts)
    at_check: dict[str, int] = {}

    def progress(what, done, total):  # the reads so far, as of the last tick before the check
        if what != "rollback check":
            at_check.clear()
            at_check.update(r.reads_of)

    with v as r, link_to(r.url) as link:
        rep = push(link, desired, opts=opts, progress=progress)
        assert rep.status == "rolled_back" and sorted(rep.rollback.gone) == ["CA_ROTOR4_PX", "CA_ROTOR5_PY"]
        reads = {n: r.reads_of.get(n, 0) - at_check.get(n, 0) for n in ("CA_ROTOR4_PX", "CA_ROTOR5_PY")}
    # at least the probe's 3, and well under the read's 9 (10 first-attempt timeouts may add one)
    assert all(3 <= k <= 5 for k in reads.values()), reads
