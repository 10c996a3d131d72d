"""Issue 9: the stand-in must fail where PX4 fails. The same scripted checks run against real PX4 v1.16.0
SITL and against the reference vehicle, both started by `tricopter-gcs sitl up` with the generated
configuration; every observation must agree unless it is listed in KNOWN_DIFFERENCES with both values and
the reason. A new difference (or a listed one that went away) fails CI. Issue 26: the observations include
what `tricopter-gcs report` says about each side's log of the scripted flight (``report_*``)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from harness.instances import instance
from harness.px4_harness import (HAVE_PX4, PILOT_TYPES, PX4_DIR, PX4_TIMEOUT, NAN, Pilot, SitlUp, bridge_fault,
                         ground_truth, mavsdk_url_hears_the_vehicle)
from tricopter_gcs.analysis.report import build_report
from tricopter_gcs.link import commands as C
from tricopter_gcs.link.log_download import download_log, list_logs
from tricopter_gcs.link.param_pull import pull

pytestmark = [PX4_TIMEOUT, pytest.mark.skipif(not HAVE_PX4, reason=f"no PX4 SITL build at {PX4_DIR} (set PX4_SITL_DIR)"),
              pytest.mark.px4]

MAV_CMD_USER_1 = 31010
POS_YAW_MASK = 0b0000_1001_1111_1000
# names whose type both must agree on (a sample across the modules the toolkit configures)
TYPED_NAMES = ("SYS_AUTOSTART", "MAV_TYPE", "CA_AIRFRAME", "CA_ROTOR0_PX", "CA_SV_TL0_TD", "PWM_MAIN_FUNC5",
               "MC_ROLLRATE_P", "MC_YR_INT_LIM", "MPC_XY_VEL_MAX", "MPC_THR_HOVER", "EKF2_HGT_REF", "EKF2_OF_CTRL",
               "EKF2_RNG_CTRL", "EKF2_BARO_NOISE", "SDLOG_MODE", "MIS_TAKEOFF_ALT", "COM_DISARM_PRFLT", "THR_MDL_FAC")


def _reaction(p: Pilot, seconds: float) -> tuple[str, bool]:
    """(mode at the end, still armed) after ``seconds`` of vehicle time."""
    p.wait_s(seconds)
    return p.mode, p.armed


def _offboard_step(p: Pilot, dx: float, seconds: float) -> tuple[str, float]:
    """Stream a position set-point keyed on vehicle time (one per LOCAL_POSITION_NED, 50 Hz), switch to
    offboard, fly for ``seconds``; returns (the mode-change result, x moved by the estimate)."""
    lp = p.link.recv(types={"LOCAL_POSITION_NED"}, timeout_s=5)
    x0, y0, z0 = lp.x, lp.y, lp.z

    def send_sp():
        p.link.send("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=int(p.t * 1000), target_system=p.link.target_system,
                    target_component=p.link.target_component, coordinate_frame=1, type_mask=POS_YAW_MASK,
                    x=x0 + dx, y=y0, z=z0, vx=0, vy=0, vz=0, afx=0, afy=0, afz=0, yaw=NAN, yaw_rate=0)

    for _ in range(10):
        send_sp()
        p.wait_s(0.05)
    res = C.set_mode(p.link, "OFFBOARD", on_message=p.on)
    t_end = p.t + seconds
    x = x0
    while p.t < t_end:
        m = p.link.recv(types=PILOT_TYPES, timeout_s=1.0)
        if m is None:
            continue
        p.on(m)
        if m.get_type() == "LOCAL_POSITION_NED":
            x = m.x
            send_sp()
    return res.name, round(x - x0, 2)


def observe(tmp: Path, autopilot: str) -> dict:
    obs: dict = {}
    with instance() as inst, SitlUp(tmp, inst, autopilot, extra=["--control-port", str(24600 + inst)]) as up:
        cport = 24600 + inst
        # the API link where the ready line says (PX4 sends to 14549 for instances above 9 unless claimed)
        obs["mavsdk_url_hears_the_vehicle"] = mavsdk_url_hears_the_vehicle(up.ready_line)
        p = Pilot(up.url)
        try:
            rep = pull(p.link)
            obs["param_hash_check_present"] = rep.hash_check is not None
            obs["param_count"] = len(rep.params)
            obs["param_types"] = {n: rep.params[n].type.name for n in TYPED_NAMES if n in rep.params}
            obs["params_missing"] = sorted(n for n in TYPED_NAMES if n not in rep.params)
            obs["ack_unsupported_command"] = p.command("user1", MAV_CMD_USER_1).name
            obs["ack_disarm_when_disarmed"] = C.disarm(p.link, on_message=p.on).name
            for fault in ("flow_dropout", "range_dropout"):
                bridge_fault(cport, fault)
                p.wait_s(3.0)
                r = C.arm(p.link, on_message=p.on)
                obs[f"arm_with_{fault}"] = r.name
                if r.accepted:
                    C.disarm(p.link, force=True, on_message=p.on)
                bridge_fault(cport, "none")
                p.wait_s(3.0)
            # mode changes on the ground: what each autopilot accepts, and in what mode it then is
            for mode in ("OFFBOARD", "POSCTL"):
                obs[f"ack_{mode.lower()}_on_ground_no_setpoints_no_rc"] = C.set_mode(p.link, mode, on_message=p.on).name
                p.wait_s(1.0)
                obs[f"mode_after_{mode.lower()}_request"] = p.next_heartbeat_mode()
                r = C.arm(p.link, on_message=p.on)
                obs[f"arm_in_{mode.lower()}_request"] = r.name
                if r.accepted:
                    C.disarm(p.link, force=True, on_message=p.on)
                obs[f"ack_hold_after_{mode.lower()}"] = C.set_mode(p.link, "AUTO_LOITER", on_message=p.on).name
                p.wait_s(1.0)
            # flight 1: take-off, Hold, offboard step, back to Hold, range loss. The logs before it are counted
            # so that the flight's own log is compared: whether PX4 writes a log for an arming of a second or
            # less (the refusal checks above) depends on when its logger polls (measured 2 and 3 logs after the
            # same script), so those are not compared
            logs_before = len(list_logs(p.link))
            p.arm_when_possible()
            p.takeoff_into_hold()
            obs["ack_takeoff"] = p.f.acks["takeoff"]
            obs["mode_after_takeoff"] = p.mode
            p.wait_s(5.0)
            obs["ack_offboard_with_setpoints"], obs["offboard_x_moved_m"] = _offboard_step(p, 0.25, 6.0)
            obs["ack_hold"] = C.set_mode(p.link, "AUTO_LOITER", on_message=p.on).name
            p.wait_s(3.0)
            bridge_fault(cport, "range_dropout")
            obs["range_loss_in_flight"] = _reaction(p, 15.0)
            bridge_fault(cport, "none")
            if p.armed:  # PX4 held on baro height: back in Hold on flow and range, then lose the flow
                C.set_mode(p.link, "AUTO_LOITER", on_message=p.on)
                p.wait_s(5.0)
                bridge_fault(cport, "flow_dropout")
                obs["flow_loss_in_flight"] = _reaction(p, 15.0)
                bridge_fault(cport, "none")
            else:
                obs["flow_loss_in_flight"] = "not flown: landed after the range loss"
            if p.armed:
                p.command("land", 21, 0, 0, 0, NAN, NAN, NAN, NAN)
            p.pump_until(lambda: not p.armed, 60, "disarm after the flight")
            p.wait_s(2.0)
            # (a second arming after this landing: PX4 refused it for 40 s with "Resolve system health failures
            # first" once the plant had real ground contact; not compared here, see the issue notes)
            # logs: one per flight (logging from arming), the newest downloads whole
            entries = list_logs(p.link)
            obs["logs_from_the_flight"] = len(entries) - logs_before
            newest = max(entries, key=lambda e: (e.time_utc_s, e.id))
            # (PX4's id order is its directory listing: neither oldest- nor newest-first across runs, measured
            # [3, 2, 1, 0] and [1, 0, 2, 3] by time; so nothing is compared on it: pick by time_utc)
            log = tmp / "flight.ulg"
            res = download_log(p.link, newest, log)
            data = log.read_bytes()
            obs["log_download_whole_ulog"] = res.size_bytes == newest.size_bytes and data[:7] == b"ULog\x01\x12\x35"
        finally:
            p.close()
    # a kick: over 0.075 rad/s, three times the reference vehicle's 0.025-0.027 and half of PX4's least.
    # Measured on PX4: 0.37 rad/s with the 2 Hz yaw-torque filter, 0.148-0.214 rad/s since MC_YAW_TQ_CUTOFF 0
    # (0.148 failed the earlier 0.15 bound in a loaded full run)
    obs["yaw_kick_at_liftoff"] = liftoff_yaw_kick_rad_s(ground_truth(up.rootfs)) > 0.075
    obs.update(report_facts(log))
    return obs


def report_facts(log: Path) -> dict:
    """What `tricopter-gcs report` says about the flight's log (the library's build_report, as the CLI's
    report.json): the vehicle type, the mode names in order, the armed intervals, how the log ends, the
    failsafes while armed, completeness, the crash and failsafe checks and the overall result."""
    rep = build_report(log)
    facts = rep["sections"]["facts"]
    n = facts["numbers"]
    tables = {t["title"]: t["rows"] for t in facts["tables"]}
    inc = rep["sections"]["incidents"]["numbers"]
    print(f"{log}: {rep['verdict']}; damage {facts.get('damage')}")
    return {
        "report_vehicle_type": n.get("vehicle_type"),
        "report_modes": [row[0] for row in tables.get("Flight modes", [])],
        "report_armed_intervals": len(tables.get("Armed", [])),
        "report_ends_disarmed": not n.get("ends_armed"),
        "report_failsafes_while_armed": inc.get("px4_failsafes"),
        "report_any_failsafe_while_armed": bool(inc.get("px4_failsafes")),
        "report_complete": n.get("complete"),
        # the crash and failsafe checks (those with an incident field): name -> passed
        "report_incident_checks": {c["name"]: c["passed"] for c in rep["checks"] if "incident" in c},
        "report_result": rep["verdict"].split(":")[0],
        "report_failed_checks": sorted(rep["failed"]),
    }


def liftoff_yaw_kick_rad_s(gt: dict[str, list[float]]) -> float:
    """The largest true |yaw rate| in the 2 s after the first lift-off (1 cm above the start)."""
    z0 = gt["z_m"][0]
    i = next(k for k, z in enumerate(gt["z_m"]) if z < z0 - 0.01)
    t0 = gt["t_s"][i]
    peak = max(abs(r) for t, r in zip(gt["t_s"][i:], gt["r_rad_s"][i:]) if t <= t0 + 2.0)
    print(f"lift-off at {t0:.2f} s: peak |yaw rate| {peak:.3f} rad/s in the next 2 s")
    return peak


# key: (PX4 v1.16.0, reference vehicle, why). Measured; each entry is pinned: if either side changes, CI fails.
KNOWN_DIFFERENCES: dict[str, tuple[object, object, str]] = {
    "param_count": (882, 1193, "the reference vehicle serves every parameter of the toolkit's PX4 v1.16 tables and "
                               "its own TRI_* gains; PX4 SITL (airframe 10016 + the tricopter) lists its active ones"),
    "range_loss_in_flight": (("AUTO_LOITER", True), ("AUTO_LOITER", False),
                             "PX4 with the generated EKF2_HGT_REF 0 holds on the barometer when the range finder "
                             "stops; the reference estimator takes its height from the range finder and lands "
                             "on baro height (its failsafe, tests/vehicle/test_vehicle_faults.py)"),
    "yaw_kick_at_liftoff": (True, False,
                            "PX4's MC-tilt allocation leaves the rotors' drag out of yaw (the motors' yaw row is "
                            "zeroed when a tilt servo controls yaw), so on the ground its servo stands upright and "
                            "after lift-off its yaw-rate integrator must find the 0.27 rad hover tilt: peak true "
                            "yaw rate in this flight (Takeoff mode) 0.37 rad/s with PX4's 2 Hz yaw-torque filter, "
                            "0.148-0.214 rad/s with MC_YAW_TQ_CUTOFF 0; 1.1-1.2 rad/s (filter on) in hover-test's "
                            "offboard take-off, which its 60 deg/s envelope aborts (issue 10). The reference "
                            "vehicle allocates with the paper's eq. 13, which holds the drag torque: 0.025 rad/s"),
    "flow_loss_in_flight": (("AUTO_LOITER", False), "not flown: landed after the range loss",
                            "follows from the row above: the stand-in is on the ground by then (its own flow-loss "
                            "landing is tested in tests/vehicle/test_vehicle_faults.py); PX4 lands and disarms within 15 s"),
}


# key: (bound, why). Measurements, not categories: PX4 and the stand-in agree when they differ by no more than
# the bound. Exact equality of a rounded measurement fails by chance (CI on d02f926: 0.24 m against 0.25 m).
AGREE_WITHIN: dict[str, tuple[float, str]] = {
    "offboard_x_moved_m": (0.05, "both follow a 0.25 m offboard step and have settled by 6 s (PX4 0.24-0.25 m, "
                                 "the stand-in 0.25 m); a vehicle that did not follow it moves 0 m"),
}


def unexplained_differences(px4: dict, ref: dict) -> dict:
    """Observations on which the two disagree, beyond KNOWN_DIFFERENCES and the bounds of AGREE_WITHIN."""
    out = {}
    for key in sorted(px4):
        if key in KNOWN_DIFFERENCES:
            continue
        if key in AGREE_WITHIN:
            if abs(px4[key] - ref[key]) > AGREE_WITHIN[key][0]:
                out[key] = (px4[key], ref[key])
        elif px4[key] != ref[key]:
            out[key] = (px4[key], ref[key])
    return out


def test_the_comparison_catches_a_real_difference():
    """The comparison itself: a measurement inside its bound agrees, one outside it or a changed category fails."""
    base = {"offboard_x_moved_m": 0.25, "mode_after_takeoff": "AUTO_LOITER", "param_count": 882}
    assert unexplained_differences(base, {**base, "offboard_x_moved_m": 0.24, "param_count": 1193}) == {}
    assert unexplained_differences(base, {**base, "offboard_x_moved_m": 0.0}) == {"offboard_x_moved_m": (0.25, 0.0)}
    assert unexplained_differences(base, {**base, "offboard_x_moved_m": 0.31}) == {"offboard_x_moved_m": (0.25, 0.31)}
    assert unexplained_differences(base, {**base, "mode_after_takeoff": "AUTO_LAND"}) == {
        "mode_after_takeoff": ("AUTO_LOITER", "AUTO_LAND")}
    # the report's facts: a list of modes or a table of checks differs when any one entry does
    rep = {"report_modes": ["AUTO_LOITER", "DESCEND", "AUTO_LOITER"], "report_incident_checks": {"ends upright": True}}
    assert unexplained_differences(rep, {**rep, "report_modes": ["AUTO_LOITER", "AUTO_LAND", "AUTO_LOITER"]}) == {
        "report_modes": (rep["report_modes"], ["AUTO_LOITER", "AUTO_LAND", "AUTO_LOITER"])}
    more = {"ends upright": True, "battery measured while armed": True}
    assert unexplained_differences(rep, {**rep, "report_incident_checks": more}) == {
        "report_incident_checks": ({"ends upright": True}, more)}


@pytest.fixture(scope="module")
def observations(tmp_path_factory):
    return {a: observe(tmp_path_factory.mktemp(a), a) for a in ("px4", "reference")}


def test_the_reference_vehicle_behaves_like_px4(observations):
    px4, ref = observations["px4"], observations["reference"]
    print("PX4:", px4)
    print("reference:", ref)
    assert set(px4) == set(ref)
    for key in sorted(set(px4) & set(KNOWN_DIFFERENCES)):
        want_px4, want_ref, why = KNOWN_DIFFERENCES[key]
        assert (px4[key], ref[key]) == (want_px4, want_ref), f"known difference {key} changed ({why})"
    unexplained = unexplained_differences(px4, ref)
    assert not unexplained, f"differences not in KNOWN_DIFFERENCES (PX4, reference): {unexplained}"


def test_px4_itself_behaves_as_the_toolkit_documents(observations):
    """Facts about PX4 the toolkit relies on (docs/px4-facts.md), checked on PX4 itself."""
    px4 = observations["px4"]
    assert px4["param_hash_check_present"] and px4["params_missing"] == []
    assert px4["mavsdk_url_hears_the_vehicle"]
    assert px4["ack_unsupported_command"] == "UNSUPPORTED"
    assert px4["mode_after_takeoff"] == "AUTO_LOITER"
    assert px4["ack_offboard_with_setpoints"] == "ACCEPTED" and abs(px4["offboard_x_moved_m"] - 0.25) < 0.1
    assert px4["logs_from_the_flight"] == 1 and px4["log_download_whole_ulog"]


def _refusals(tmp: Path, autopilot: str) -> dict:
    """Arm at once after boot (estimator not ready), then again once the estimator has had 25 s, with no EKF
    origin set (`sitl up --no-wait`)."""
    obs: dict = {}
    tmp.mkdir(parents=True, exist_ok=True)
    with instance() as inst, SitlUp(tmp, inst, autopilot, extra=["--no-wait"]) as up:
        p = Pilot(up.url)
        try:
            r = C.arm(p.link, on_message=p.on)
            obs["arm_right_after_boot"] = r.name
            if r.accepted:
                C.disarm(p.link, force=True, on_message=p.on)
            print(f"{autopilot}: first arm at {p.t:.2f} s vehicle time: {r.name}")
            p.pump_until(lambda: p.t >= 25.0, 40, "25 s of vehicle time")
            r = C.arm(p.link, on_message=p.on)
            obs["arm_without_origin_after_25_s"] = r.name
            if r.accepted:
                C.disarm(p.link, force=True, on_message=p.on)
            # the user's command (one process, then gone): `tricopter-gcs origin`
            p.close()
            r_cli = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "origin", "--url", up.url, "--json"],
                                   capture_output=True, text=True, timeout=120)
            obs["origin_accepted"] = r_cli.returncode == 0 and json.loads(r_cli.stdout)["confirmed"]
            p = Pilot(up.url)
            p.wait_s(2.0)
            r = C.arm(p.link, on_message=p.on)
            obs["arm_after_origin"] = r.name
            if r.accepted:
                C.disarm(p.link, force=True, on_message=p.on)
        finally:
            p.close()
    return obs


REFUSAL_DIFFERENCES: dict[str, tuple[object, object, str]] = {
    "arm_right_after_boot": ("TEMPORARILY_REJECTED", "ACCEPTED",
                             "PX4 refuses until EKF2's pre-flight checks pass (its pre-arm bit came at 15.5 s of "
                             "vehicle time, measured); the stand-in's complementary filter is ready at once"),
    "arm_without_origin_after_25_s": ("TEMPORARILY_REJECTED", "ACCEPTED",
                                      "PX4 boots in Hold, which needs a global position: no GPS and no EKF origin "
                                      "means no arming; the reference vehicle has no global position at all and "
                                      "arms in Hold on its local position (sitl up and hover-test set the origin "
                                      "for both, so flights agree)"),
}


def test_arming_refusals_after_boot_agree(tmp_path):
    px4, ref = _refusals(tmp_path / "px4", "px4"), _refusals(tmp_path / "ref", "reference")
    print("PX4:", px4, "\nreference:", ref)
    assert px4["arm_right_after_boot"] != "ACCEPTED"  # PX4: estimator not ready
    assert px4["arm_after_origin"] == "ACCEPTED" and px4["origin_accepted"]
    unexplained = {}
    for key in sorted(px4):
        if key in REFUSAL_DIFFERENCES:
            want = REFUSAL_DIFFERENCES[key]
            assert (px4[key], ref[key]) == want[:2], f"known difference {key} changed ({want[2]})"
        elif px4[key] != ref[key]:
            unexplained[key] = (px4[key], ref[key])
    assert not unexplained, f"differences not in REFUSAL_DIFFERENCES (PX4, reference): {unexplained}"
