"""CI flight of the reference vehicle from a separate MAVLink client over real UDP, in lockstep, faster than
real time: arm, take off to 0.45 m, hold 10 s within +-0.1 m on flow and range only (the vehicle flies on
its estimator; the check uses the bridge's ground truth), step 0.25 m in x (offboard), land, disarm; then
download the flight's ULog over MAVLink and check it is byte-identical to the file on disk and readable."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from harness.vehicle_loop import (
    MAIN_AUTO, MAIN_OFFBOARD, MAV_RESULT_ACCEPTED, SUB_LOITER, Loop,
)
from sitl_bridge.param_vehicle import LossyUdpProxy
from tricopter_gcs.analysis.ulog_loader import load_ulog
from tricopter_gcs.link.connection import open_link
from tricopter_gcs.link.log_download import download_log, list_logs

TAKEOFF_ALT_M = 0.45
HOLD_S = 10.0
STEP_X_M = 0.25
TOL_M = 0.1


@pytest.fixture(scope="module")
def flight(tmp_path_factory, module_instance):
    tmp = tmp_path_factory.mktemp("vehicle_flight")
    rec: dict = {"hold": [], "step": [], "tmp": tmp}
    wall0 = time.monotonic()
    with Loop(tmp, module_instance, speed=None) as lp:
        hb = lp.heartbeat()
        rec["heartbeat"] = (hb.type, hb.autopilot)
        lp.run_for(2.0)
        rec["arm"] = lp.command(400, 1)
        rec["takeoff"] = lp.command(22, 0, 0, 0, math.nan, 0, 0, TAKEOFF_ALT_M)
        rec["reached_loiter"] = lp.run_for(15.0, until=lambda: lp.mode() == (MAIN_AUTO, SUB_LOITER))
        lp.run_for(2.0)  # settle after the climb
        t_hold0 = lp.sim_s()

        def sample_hold():
            rec["hold"].append(lp.bridge.truth().pos_ned_m.copy())

        lp.run_for(HOLD_S, each=sample_hold, every_sim_s=0.1)
        rec["hold_duration_s"] = lp.sim_s() - t_hold0
        lpn = lp.last["LOCAL_POSITION_NED"]
        x0, y0, z0 = lpn.x, lpn.y, -TAKEOFF_ALT_M
        truth0 = lp.bridge.truth().pos_ned_m.copy()
        rec["truth_before_step"] = truth0
        # offboard: stream the set-point first (PX4 needs the signal before the switch), then switch
        send = lambda: lp.setpoint(x0 + STEP_X_M, y0, z0)  # noqa: E731
        lp.run_for(0.5, each=send)
        rec["offboard"] = lp.command(176, 1, MAIN_OFFBOARD, 0, each=send)
        rec["offboard_mode"] = None

        def step_sample():
            send()
            rec["step"].append(lp.bridge.truth().pos_ned_m.copy())

        lp.run_for(8.0, each=step_sample)
        rec["offboard_mode"] = lp.mode()
        rec["land"] = lp.command(21)
        rec["disarmed"] = lp.run_for(20.0, until=lambda: not lp.armed())
        rec["final_truth"] = lp.bridge.truth()
        rec["sim_s"] = lp.sim_s()
        rec["wall_s"] = time.monotonic() - wall0
        lp.run_for(0.5)
        entries = list_logs(lp.link)
        rec["entries"] = entries
        rec["download"] = download_log(lp.link, entries[-1], tmp / "downloaded.ulg", timeout_s=90)
        # again over the API link through a proxy that drops 10 % of the datagrams (both ways),
        # duplicates and reorders some: the client must re-request what is missing
        with LossyUdpProxy(14580 + module_instance, drop=0.1, duplicate=0.05, reorder=0.05, seed=3) as px:
            lossy = open_link(px.url, heartbeat_timeout_s=10)
            try:
                rec["lossy_download"] = download_log(lossy, entries[-1], tmp / "lossy.ulg", timeout_s=90,
                                                     chunk_timeout_s=0.05)
            finally:
                lossy.close()
            rec["lossy_stats"] = dict(px.stats)
        rec["statustexts"] = list(lp.statustexts)
        rec["bridge_stats"] = lp.bridge.stats()
    rec["disk_logs"] = sorted((lp.rootfs / "log").glob("*/*.ulg"))
    rec["stdout"] = lp.stdout
    return rec


def test_vehicle_is_a_px4_tricopter(flight):
    assert flight["heartbeat"] == (15, 12)


def test_arm_takeoff_commands_accepted(flight):
    assert flight["arm"] == MAV_RESULT_ACCEPTED
    assert flight["takeoff"] == MAV_RESULT_ACCEPTED
    assert flight["reached_loiter"], "take-off never completed into AUTO_LOITER"


def test_hold_10s_within_10cm_on_flow_and_range(flight):
    hold = np.array(flight["hold"])
    assert flight["hold_duration_s"] >= HOLD_S - 0.01
    assert len(hold) >= 70  # sampled every 0.1 s of sim time (at the granularity of the client loop)
    # the vehicle took off from the origin and holds its (estimated) take-off point at 0.45 m
    print(f"hold: max |z + 0.45| {np.max(np.abs(hold[:, 2] + TAKEOFF_ALT_M)):.3f} m, max horizontal "
          f"{np.max(np.hypot(hold[:, 0], hold[:, 1])):.3f} m over {flight['hold_duration_s']:.1f} s")
    assert np.all(np.abs(hold[:, 2] + TAKEOFF_ALT_M) < TOL_M), f"height error max {np.max(np.abs(hold[:, 2] + 0.45))}"
    assert np.all(np.abs(hold[:, 0]) < TOL_M) and np.all(np.abs(hold[:, 1]) < TOL_M), \
        f"horizontal error max {np.max(np.hypot(hold[:, 0], hold[:, 1]))}"
    # it is really hovering, not sitting still on the ground
    assert np.ptp(hold[:, 2]) > 1e-4


def test_offboard_step_of_25cm_in_x(flight):
    assert flight["offboard"] == MAV_RESULT_ACCEPTED
    assert flight["offboard_mode"] == (MAIN_OFFBOARD, 0)
    step = np.array(flight["step"])
    x_start = flight["truth_before_step"][0]
    final = step[-20:]  # last second
    assert np.all(np.abs(final[:, 0] - (x_start + STEP_X_M)) < 0.05), f"x after step: {final[:, 0]}"
    assert np.all(np.abs(step[:, 2] + TAKEOFF_ALT_M) < TOL_M)
    assert np.max(np.abs(step[:, 1] - flight["truth_before_step"][1])) < TOL_M


def test_land_and_disarm(flight):
    assert flight["land"] == MAV_RESULT_ACCEPTED
    assert flight["disarmed"], "vehicle did not disarm after landing"
    t = flight["final_truth"]
    assert t.landed and abs(t.pos_ned_m[2]) < 1e-5  # on its feet at ground height (10 um; a foot deflects 1 mm)


def test_lockstep_throughout(flight):
    """Every step of the flight was lockstep (no actuator timeout, no free-wheeling after the boot), so the
    trajectory does not depend on the machine's load. How much faster than real time it ran is a figure of
    the machine (printed here; measured by benchmarks/bench_loop.py), not something a unit test can assert
    on a shared machine."""
    st = flight["bridge_stats"]
    print(f"flight: {flight['sim_s']:.1f} s simulated in {flight['wall_s']:.1f} s of wall time")
    assert st.timeouts == 0, st.last_warning
    # free-wheeling only before the first reply (the vehicle's boot, longer on a loaded machine): every
    # free-wheel step lies before lockstep began, none after it
    assert st.lockstep_start_s > 0
    assert st.freewheel_steps == pytest.approx(st.lockstep_start_s / 0.004, abs=2)
    assert st.steps > flight["sim_s"] / 0.004 - st.freewheel_steps - 2


def test_log_download_byte_identical_and_readable(flight):
    disk = flight["disk_logs"]
    assert len(disk) == 1, disk
    entries = flight["entries"]
    assert len(entries) == 1 and entries[0].size_bytes == disk[0].stat().st_size
    res = flight["download"]
    assert res.path.read_bytes() == disk[0].read_bytes()
    ul = load_ulog(res.path)
    for topic in ("vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
                  "vehicle_angular_velocity", "vehicle_local_position", "vehicle_local_position_setpoint",
                  "vehicle_torque_setpoint", "vehicle_thrust_setpoint", "actuator_motors", "actuator_servos",
                  "sensor_combined", "vehicle_optical_flow", "distance_sensor", "vehicle_status", "tricopter_cascade"):
        assert topic in ul.topics, topic
        assert len(ul.topics[topic]["t_s"]) > 5
    lp = ul.topic("vehicle_local_position")
    assert np.min(lp["z"]) < -0.4 and np.min(lp["z"]) > -0.6
    assert "TRI_RR_P" in ul.initial_parameters and "CA_SV_TL0_MAXA" in ul.initial_parameters
    assert ul.initial_parameters["SYS_AUTOSTART"] == 14001
    motors = ul.topic("actuator_motors")
    assert np.nanmax(motors["control[0]"]) > 0.3
    assert any("Takeoff" in m.text for m in ul.messages)


def test_log_download_survives_a_lossy_link(flight):
    res = flight["lossy_download"]
    stats = flight["lossy_stats"]
    assert stats["dropped"] > 100, stats
    assert res.requests > 1  # missing chunks were re-requested
    assert res.path.read_bytes() == flight["disk_logs"][0].read_bytes()
    print(f"lossy download: {res.size_bytes} bytes, {res.requests} requests, {res.duplicate_chunks} duplicates, "
          f"{res.duration_s:.2f} s ({res.rate_bytes_s / 1e3:.0f} kB/s); clean: "
          f"{flight['download'].duration_s:.2f} s ({flight['download'].rate_bytes_s / 1e3:.0f} kB/s)")


def test_bridge_sees_a_well_behaved_px4(flight):
    """Toward the simulator the vehicle behaves as PX4 SITL: one HIL_ACTUATOR_CONTROLS per HIL_SENSOR after
    boot, nothing the bridge cannot parse, never a lockstep timeout."""
    st = flight["bridge_stats"]
    assert st.sessions == 1 and st.timeouts == 0 and st.bad_frames == 0 and st.unknown_messages == 0
    assert st.steps > 30.0 / 0.004  # the whole flight (over 30 s simulated), one step per reply
    assert st.steps + st.freewheel_steps == pytest.approx(st.sim_time_s / 0.004, abs=2)
    # the first 14 HIL_SENSOR (boot) get no reply, every later one exactly one (the last may be in flight)
    assert 0 <= (st.sensor_messages - 14) - st.actuator_messages <= 1, (st.sensor_messages, st.actuator_messages)
