"""Parameter protocol over real loopback UDP against the PX4-semantics vehicle: pull, push, verify,
rollback, lossy links, quirks (duplicate echoes, type mismatch, unknown names), reboot and persistence."""
from __future__ import annotations

import time

import pytest

from harness.param_vehicle import link_to, lossy, snapshot_raw, vehicle
from sitl_bridge.param_vehicle import LossyUdpProxy
from sitl_bridge.vehicle.param_defaults import default_px4_params
from tricopter_gcs.errors import InputError
from tricopter_gcs.link.param_options import ProtocolOptions
from tricopter_gcs.link.param_pull import pull, read_params
from tricopter_gcs.link.param_push import VehicleArmedError, push
from tricopter_gcs.link.vehicle_info import vehicle_info
from tricopter_gcs.px4.param_codec import encode_bits
from tricopter_gcs.px4.param_file import format_qgc_params, parse_qgc_params
from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType

I, F = ParamType.INT32, ParamType.REAL32
DEFAULTS = default_px4_params()


def _hundred(offset: float = 1.0) -> ParamSet:
    """100 parameters to change: 80 REAL32 and 20 INT32 (all used with the default quad airframe)."""
    floats = [p for p in DEFAULTS.values() if p.type is F and not p.name.startswith("CA_")][:80]
    ints = [p for p in DEFAULTS.values() if p.type is I and not p.name.startswith(("CA_", "SYS_", "MAV_"))][:20]
    return ParamSet([p.with_value(p.value + offset) for p in floats] +
                    [p.with_value(p.value + int(offset) + 1) for p in ints])


def _assert_on_vehicle(r, desired: ParamSet) -> None:
    for n, p in desired.items():
        assert r.server.raw(n) == encode_bits(p.value, p.type), n  # bit for bit


def test_pull_is_complete_and_exact():
    with vehicle() as r, link_to(r.url) as link:
        info = vehicle_info(link)
        assert info.version_string == "1.16.0 official" and info.bytewise
        rep = pull(link)
        assert rep.params == r.server.params()  # every used parameter, values bit-exact
        assert rep.param_count == r.server.param_count == len(rep.params) >= 1000
        assert rep.hash_check == r.server.hash_check() and rep.n_rerequested == 0


def test_a_stalled_reader_still_takes_the_whole_list_stream():
    """A reader stalled for longer than the list's idle window (a loaded machine, or a progress bar that
    imports tqdm on its first call) finds the rest of the stream buffered: the stream is not over, and no
    parameter is re-requested. Before the fix a 0.3 s stall after the first PARAM_VALUE made the pull
    re-request 881 of PX4's 882 parameters."""
    stalls = []

    def progress(phase, done, total):
        if not stalls:
            stalls.append(done)
            time.sleep(1.0)  # > list_idle_s (0.3 s) while the vehicle keeps sending

    with vehicle() as r, link_to(r.url) as link:
        rep = pull(link, progress=progress)
        assert stalls == [1]
        assert rep.params == r.server.params()
        assert rep.n_from_list == rep.param_count and rep.n_rerequested == 0


def test_udp_links_ask_for_a_large_receive_buffer():
    import socket

    from tricopter_gcs.link.connection import UDP_RCVBUF_BYTES

    try:
        rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
    except OSError:
        pytest.skip("no /proc/sys/net/core/rmem_max to compare with")
    with vehicle() as r, link_to(r.url) as link:
        got = link._t.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    # Linux doubles the value asked for (bookkeeping) and caps the request at rmem_max
    assert got >= min(UDP_RCVBUF_BYTES, rmem_max)


def test_push_100_parameters_verified_bit_for_bit():
    desired = _hundred()
    backups = []
    with vehicle() as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, desired, backup=lambda s: backups.append(s) or "b")
        assert rep.status == "done" and sorted(rep.verified) == sorted(desired)
        assert not rep.failed and not rep.unknown and rep.rollback is None
        _assert_on_vehicle(r, desired)
        changed = {n for n, raw in snapshot_raw(r).items() if raw != before[n]}
        assert changed == set(desired)  # nothing else touched
        # the backup was taken first and holds the old values of exactly the touched parameters
        assert len(backups) == 1 and set(backups[0]) == set(desired)
        assert all(backups[0][n] == DEFAULTS[n] for n in desired)
        # pushing again: nothing to do
        again = push(link, desired)
        assert again.status == "nothing_to_do" and again.n_sets_sent == 0


@pytest.mark.parametrize("name, value", [
    ("SYS_AUTOSTART", 14001), ("CA_ROTOR_COUNT", 3), ("EKF2_OF_CTRL", 1), ("COM_FLTMODE1", -1),
    ("UXRCE_DDS_AG_IP", 2**31 - 1), ("SDLOG_UTC_OFFSET", -2**31),
    ("CBRK_IO_SAFETY", 2139095041),  # bit pattern of a signalling NaN float
])
def test_int32_values_that_float_encoding_would_corrupt_round_trip(name, value):
    with vehicle() as r, link_to(r.url) as link:
        assert DEFAULTS[name].type is I
        if r.server.value(name) == value:
            with r.lock:
                r.server.set_local(name, 0)
        rep = push(link, ParamSet([PX4Param(name, value, I)]))
        assert rep.status == "done" and rep.verified == (name,)
        assert r.server.value(name) == value and r.server.raw(name) == encode_bits(value, I)
        got, _ = read_params(link, [name])
        assert got[name].value == value
        assert pull(link).params[name].value == value


def test_type_comes_from_the_vehicle():
    # the file says REAL32 3.0 for the INT32 CA_ROTOR_COUNT: sent as INT32 3 (bytewise), not as float bits
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, ParamSet([PX4Param("CA_ROTOR_COUNT", 3.0, F), PX4Param("MC_ROLL_P", 7, I)]))
        assert rep.status == "done" and set(rep.plan.converted) == {"CA_ROTOR_COUNT", "MC_ROLL_P"}
        assert r.server.value("CA_ROTOR_COUNT") == 3 and r.server.value("MC_ROLL_P") == 7.0
        with pytest.raises(InputError, match="do not fit"):
            push(link, ParamSet([PX4Param("CA_ROTOR_COUNT", 3.5, F)]))
        assert r.server.value("CA_ROTOR_COUNT") == 3


def test_unknown_name_reported_not_retried_forever():
    opts = ProtocolOptions(name_probe_attempts=4, min_total_s=0.0)
    with vehicle() as r, link_to(r.url) as link:
        rep = push(link, ParamSet([PX4Param("NO_SUCH_PARAM", 1, I), PX4Param("MC_ROLL_P", 7.0, F)]), opts=opts)
        assert rep.status == "done" and rep.unknown == ("NO_SUCH_PARAM",) and rep.verified == ("MC_ROLL_P",)
        assert any("NO_SUCH_PARAM" in w for w in rep.warnings)
        reads = r.received.get("PARAM_REQUEST_READ", 0)
        assert reads <= 4 * opts.name_probe_attempts + 1  # bounded: plan read + re-read, then after apply
        assert r.received.get("PARAM_SET", 0) == 1  # never sent a set for the unknown name


def test_parameters_that_appear_later_are_pushed_after_a_relist():
    desired = ParamSet([PX4Param("CA_ROTOR_COUNT", 6, I), PX4Param("CA_ROTOR4_PX", -0.3, F),
                        PX4Param("CA_ROTOR5_PY", 0.4, F)])
    with vehicle() as r, link_to(r.url) as link:
        assert "CA_ROTOR5_PY" not in r.server.used_names()
        rep = push(link, desired, opts=ProtocolOptions(name_probe_attempts=3))
        assert rep.status == "done" and len(rep.stages) == 2
        assert rep.appeared == ("CA_ROTOR4_PX", "CA_ROTOR5_PY") and not rep.unknown
        _assert_on_vehicle(r, desired)


def test_lossy_link_pull_and_push_100_all_verified():
    desired = _hundred(2.0)
    with vehicle() as r, lossy(r.port, drop=0.3, duplicate=0.05, reorder=0.05, seed=11) as px, \
            link_to(px.url) as link:
        rep = pull(link)
        assert rep.params == r.server.params() and rep.n_rerequested > 0
        pr = push(link, desired)
        assert pr.status == "done" and sorted(pr.verified) == sorted(desired)
        assert pr.n_retries > 0
        _assert_on_vehicle(r, desired)
        assert px.stats["dropped"] > 0.2 * (px.stats["up"] + px.stats["down"])
        assert px.stats["duplicated"] > 0 and px.stats["reordered"] > 0


def test_failure_half_way_rolls_back_exactly_to_the_backup(tmp_path):
    desired = _hundred(3.0)
    opts = ProtocolOptions(window=8, set_attempts=4, min_total_s=0.0)
    backup_file = tmp_path / "backup.params"

    def write_backup(s):
        backup_file.write_text(format_qgc_params(s))
        return backup_file

    with vehicle() as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        with r.lock:
            # 50 sets are accepted, then the vehicle ignores sets long enough that at least one parameter
            # fails, then accepts again (for the rollback). A set fails after set_attempts AND 10 first-attempt
            # timeouts; a retry's timeout is at most twice the first (or max_timeout_s), so 12 attempts span
            # more than 10 of them: 12 ignored sets for each of the window's requests (pigeonhole) make one fail
            # whatever the load does to the measured round trip (window x (attempts - 1) did not, at load 19)
            r.server.stop_accepting_sets_after(50, resume_after_ignored=opts.window * 12 + 1)
        rep = push(link, desired, backup=write_backup, opts=opts)
        assert rep.status == "rolled_back" and rep.failed
        # the vehicle had changed before the failure: at least the first 50 sets were accepted and read
        # back, and the rollback set each of them back to its backup value
        assert len(rep.verified) >= 50
        assert set(rep.verified) <= set(rep.rollback.restored)
        assert r.server.sets_accepted >= len(rep.verified) + len(rep.rollback.restored)
        assert rep.rollback.ok and not rep.rollback.failed
        assert snapshot_raw(r) == before  # the vehicle is exactly as before
        saved, _ = parse_qgc_params(backup_file.read_text(), str(backup_file))
        assert set(saved) == set(desired) and all(r.server.param(n) == p for n, p in saved.items())


def test_vehicle_that_stops_taking_new_parameters_is_rolled_back(tmp_path):
    desired = _hundred(5.0)
    with vehicle() as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        r.server.stop_accepting_sets_after(40, untouched_only=True)
        rep = push(link, desired)
        assert rep.status == "rolled_back" and rep.rollback.ok and len(rep.verified) >= 40
        assert snapshot_raw(r) == before


def test_permanent_fault_reports_rollback_failed():
    desired = _hundred(4.0)
    opts = ProtocolOptions(set_attempts=3, rollback_attempts=3, max_timeout_s=0.1, min_total_s=0.2)
    with vehicle() as r, link_to(r.url) as link:
        r.server.stop_accepting_sets_after(30)
        rep = push(link, desired, opts=opts)
        assert rep.status == "rollback_failed" and rep.rollback.failed
        assert all(r.server.param(n) != DEFAULTS[n] for n in rep.rollback.failed)


def test_refuses_while_armed_unless_forced():
    desired = ParamSet([PX4Param("MC_ROLL_P", 7.5, F)])
    with vehicle() as r:
        r.server.armed = True
        with link_to(r.url) as link:
            assert link.armed
            with pytest.raises(VehicleArmedError, match="armed"):
                push(link, desired)
            assert r.received.get("PARAM_SET", 0) == 0 and r.received.get("PARAM_REQUEST_READ", 0) == 0
            rep = push(link, desired, force=True)
            assert rep.status == "done" and r.server.value("MC_ROLL_P") == 7.5


def test_dry_run_touches_nothing():
    backups = []
    with vehicle() as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        rep = push(link, _hundred(), dry_run=True, backup=backups.append)
        assert rep.status == "dry_run" and len(rep.plan.changes) == 100
        assert r.received.get("PARAM_SET", 0) == 0 and not backups and snapshot_raw(r) == before


def test_reboot_required_reboot_wait_and_verify_with_persistence(tmp_path):
    store = tmp_path / "parameters.params"
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I), PX4Param("MC_ROLL_P", 6.0, F)])
    with vehicle(persist_path=store) as r, link_to(r.url) as link:
        rep = push(link, desired, reboot=True, reboot_required={"SYS_AUTOSTART"})
        assert rep.status == "done" and rep.reboot_required == ("SYS_AUTOSTART",)
        assert rep.rebooted and rep.verified_after_reboot is True and r.reboots == 1
        assert r.server.value("SYS_AUTOSTART") == 14001
    # a fresh vehicle process on the same store keeps the values (PX4's parameters.bson)
    with vehicle(persist_path=store) as r2, link_to(r2.url) as link:
        got, _ = read_params(link, ["SYS_AUTOSTART", "MC_ROLL_P"])
        assert got["SYS_AUTOSTART"].value == 14001 and got["MC_ROLL_P"].value == 6.0


def test_reboot_without_persistence_fails_verification_and_rolls_back():
    desired = ParamSet([PX4Param("SYS_AUTOSTART", 14001, I)])
    with vehicle() as r, link_to(r.url) as link:  # this vehicle forgets everything on reboot
        rep = push(link, desired, reboot=True, reboot_required={"SYS_AUTOSTART"})
        assert rep.status == "rolled_back" and rep.verified_after_reboot is False
        assert r.server.value("SYS_AUTOSTART") == 10016


def test_late_duplicate_of_an_older_value_is_not_an_answer():
    # PX4 sends a duplicate PARAM_VALUE after each accepted set; here it comes 150-200 ms later, i.e. during the
    # next push of the same parameter: "the next PARAM_VALUE" would be the old value
    with vehicle(duplicate_delay_s=(0.15, 0.2)) as r, link_to(r.url) as link:
        first = push(link, ParamSet([PX4Param("MC_ROLL_P", 7.0, F)]))
        second = push(link, ParamSet([PX4Param("MC_ROLL_P", 8.0, F)]))
        assert first.status == second.status == "done"
        assert r.server.value("MC_ROLL_P") == 8.0
        got, _ = read_params(link, ["MC_ROLL_P"])
        assert got["MC_ROLL_P"].value == 8.0



def test_value_changed_after_its_echo_is_caught_and_rolled_back():
    """A set that lands after its echo (a delayed duplicate of an older PARAM_SET, or another GCS) changes a
    parameter the push had verified: the final read-back after the settle time catches it."""
    import threading
    import time

    desired = _hundred(9.0)
    victim = next(n for n in sorted(desired) if desired[n].type is F)
    with vehicle() as r, link_to(r.url) as link:
        before = snapshot_raw(r)
        stop = threading.Event()

        def meddle():
            while not stop.is_set():
                with r.lock:
                    if r.server.raw(victim) == encode_bits(desired[victim].value, desired[victim].type):
                        r.server.set_local(victim, DEFAULTS[victim].value + 0.5)
                        return
                time.sleep(0.002)

        t = threading.Thread(target=meddle, daemon=True)
        t.start()
        try:
            rep = push(link, desired)
        finally:
            stop.set()
            t.join(2.0)
        assert rep.status == "rolled_back" and victim in rep.failed
        assert rep.rollback.ok and snapshot_raw(r) == before


class _DropFirstRequests(LossyUdpProxy):
    """Loses, on the way to the vehicle, the first ``n`` datagrams that name each of ``drops`` (name -> n), and
    nothing else: a loss pattern chosen, not drawn."""

    def __init__(self, server_port: int, drops: dict[str, int]) -> None:
        super().__init__(server_port, drop=0.0, duplicate=0.0, reorder=0.0)
        self.left = {n.encode("ascii"): k for n, k in drops.items()}

    def _forward(self, sock, dest, data) -> None:
        if sock is self.back:
            for name, k in self.left.items():
                if k and name in data:
                    self.left[name] = k - 1
                    return
        super()._forward(sock, dest, data)


def test_answers_that_needed_a_resend_mark_the_link_lossy_even_before_its_round_trip_is_known():
    """CI found a present name taken as absent at 30 % loss: resends sent before the first round trip was
    measured did not count as losses, so the window still looked clean when a name whose three quick reads were
    all lost was left. Two names lose their first request (answered after one resend, overtaken by later
    names' answers) and a third loses three: the link is lossy, and the third gets its full reads."""
    present = [p.name for p in list(DEFAULTS.values())[:14]]
    late, unlucky = present[2:4], present[6]
    drops = {late[0]: 1, late[1]: 1, unlucky: ProtocolOptions().quick_absent_attempts}
    with vehicle() as r:
        px = _DropFirstRequests(r.port, drops).start()
        try:
            with link_to(px.url) as link:
                st: dict = {}
                found, missing = read_params(link, present + ["NO_SUCH_P0"], probe=True, stats=st)
        finally:
            px.close()
    assert not any(px.left.values())  # every planned loss happened
    assert not st["clean"]
    assert set(found) == set(present) and missing == ("NO_SUCH_P0",)


def test_absent_names_cost_three_reads_on_a_clean_link_and_full_retries_on_a_lossy_one():
    """Issue 9 (push speed): PX4 SITL lacks 13 names of the generated file. On a link that lost nothing, a name
    is taken as absent after ProtocolOptions.quick_absent_attempts reads spanning quick_absent_s; on a lossy link every absent name gets
    the full name_probe_attempts, so a lost reply is never mistaken for an absent parameter."""
    present = [p.name for p in list(DEFAULTS.values())[:20]]
    absent = [f"NO_SUCH_P{i}" for i in range(5)]
    opts = ProtocolOptions()
    with vehicle() as r, link_to(r.url) as link:
        n0 = link.frames_sent
        st: dict = {}
        t0 = time.monotonic()
        found, missing = read_params(link, present + absent, probe=True, stats=st)
        sent = link.frames_sent - n0
        heartbeats = int(time.monotonic() - t0) + 2  # the link sends a GCS heartbeat each second
        assert set(found) == set(present) and set(missing) == set(absent) and st["clean"]
        # 20 reads + at least 3 per absent name, spanning quick_absent_s (4 measured: 30+45+68 ms < 0.15 s), far
        # from name_probe_attempts = 10 each; plus the GCS heartbeats
        q = opts.quick_absent_attempts
        assert 20 + 5 * q <= sent <= 20 + 5 * (q + 2) + heartbeats < 20 + 5 * opts.name_probe_attempts
        n0 = link.frames_sent
        found, missing = read_params(link, present + absent)  # not a probe: full retries
        assert link.frames_sent - n0 >= 20 + 5 * opts.read_attempts
    # 30 % loss each way leaves 51 % of round trips unanswered: 10 reads miss a present name with p = 0.12 %
    # (2.4 % a run over 20 names, seen in CI); 24 reads miss one with p < 1e-7, so the budget is the test's
    many = 24
    with vehicle() as r, lossy(r.port, drop=0.3, seed=5) as px, link_to(px.url) as link:
        n0 = link.frames_sent
        st = {}
        found, missing = read_params(link, present + absent, attempts=many, probe=True, stats=st)
        assert set(found) == set(present) and set(missing) == set(absent) and not st["clean"]
        assert link.frames_sent - n0 >= 20 + 5 * many
