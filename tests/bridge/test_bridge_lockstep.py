"""The bridge over a real TCP socket, driven by a stand-in that behaves like PX4's simulator_mavlink.

Physics is checked in what comes back: HIL_STATE_QUATERNION (ground truth), HIL_SENSOR, HIL_OPTICAL_FLOW,
DISTANCE_SENSOR.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness.bridge_standin import Px4StandIn, euler_of, hover_spawn, running_bridge
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.px4.allocation import YAW, build_mix, geometry_from_params

HOME_ALT_MM = 50_000  # SensorConfig.home_alt_msl_m


def trim_controls(bridge, scale=(1.0, 1.0, 1.0), alpha_offset=0.0):
    tr = hover_trim(bridge.vehicle)
    w = [s * wi for s, wi in zip(scale, tr.omega_rad_s)]
    return bridge.plant.actuator_map.controls_for(w, tr.alpha_rad + alpha_offset)


def fly_constant(port, ctl, until_sim_s):
    """Connect a PX4 stand-in that answers every sensor message with the controls ``ctl``; what it received."""
    px4 = Px4StandIn(port, controller=lambda t, s: ctl).connect()
    try:
        return px4.run(until_sim_s=until_sim_s)
    finally:
        px4.close()


def alt_m(state_msg):
    return (state_msg.alt - HOME_ALT_MM) / 1000.0


def test_protocol_freewheel_then_one_step_per_reply(paper_vehicle):
    with running_bridge(paper_vehicle) as (bridge, h):
        px4 = Px4StandIn(h.port, boot_messages=14).connect()
        try:
            rx = px4.run(until_sim_s=1.0)
        finally:
            px4.close()
        times = [m.time_usec for m in rx.sensors]
        assert times[0] == 4000
        assert np.all(np.diff(times) == 4000)  # one sensor period per step, monotonic
        # the boot messages went out without replies (free-wheeling); then strict lockstep
        st = bridge.stats()
        assert st.freewheel_steps >= 13
        assert st.steps == pytest.approx(len(times) - 1 - st.freewheel_steps, abs=1)
        # stale replies only to sensors the free-wheeling sent beyond the 14 unanswered boot ones (a busy
        # machine: the bridge sent the next before the first reply came back), none once in lockstep
        assert st.stale_actuator_messages <= st.freewheel_steps + 1 - 14
        assert st.heartbeats_received == 1
        # SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us) honoured: 200 Hz
        assert len(rx.states) == pytest.approx(200, abs=3)


def test_a_slow_autopilot_gets_lockstep_as_soon_as_it_answers(paper_vehicle):
    """The boot free-wheeling sends sensors faster than a busy autopilot answers them (here 1000 per wall
    second against 1 ms per reply and an unanswered boot): once it answers at all, the bridge must stop
    sending new sensors and wait for the reply to the newest. If it kept free-wheeling, the autopilot would
    fly on a growing backlog of old sensors while the plant ran ahead on stale commands (the cause of a
    take-off that climbed to 0.67 m instead of 0.45 m on a loaded machine)."""
    with running_bridge(paper_vehicle, freewheel_speed=4.0) as (bridge, h):
        px4 = Px4StandIn(h.port, boot_messages=14, reply_cost_s=0.001).connect()
        try:
            rx = px4.run(until_sim_s=1.5)
        finally:
            px4.close()
        st = bridge.stats()
        assert 0.0 < st.lockstep_start_s < 0.3, st.lockstep_start_s
        # each sensor period answered once: the autopilot's time is the plant's time
        times = [m.time_usec for m in rx.sensors]
        assert np.all(np.diff(times) == 4000)
        assert st.freewheel_steps < 0.3 / 0.004


def test_hover_thrust_holds_altitude(paper_vehicle):
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 1.0)) as (bridge, h):
        ctl = trim_controls(bridge)
        rx = fly_constant(h.port, ctl, 2.0)
    alts = [alt_m(s) for s in rx.states]
    assert alts[0] == pytest.approx(1.0, abs=1e-3)
    assert max(abs(a - 1.0) for a in alts) < 0.003  # the trim through the wire holds within 3 mm over 2 s
    assert all(abs(s.vz) <= 1 for s in rx.states)  # cm/s
    # and the accelerometer reads the thrust: |specific force| = g
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in rx.sensors[-100:]])
    assert np.linalg.norm(acc.mean(axis=0)) == pytest.approx(paper_vehicle.gravity_m_s2, abs=0.05)


@pytest.mark.parametrize("scale,sign", [(1.08, +1), (0.92, -1)])
def test_more_thrust_climbs_less_sinks(paper_vehicle, scale, sign):
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 1.0)) as (bridge, h):
        ctl = trim_controls(bridge, scale=(scale, scale, scale))
        rx = fly_constant(h.port, ctl, 0.6)
    assert sign * (alt_m(rx.states[-1]) - 1.0) > 0.05


def test_roll_command_rolls_right_way_in_frd(paper_vehicle):
    """More thrust on rotor 2 (front left, -y) than rotor 1 (front right): tau_x > 0, right wing down."""
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 2.0)) as (bridge, h):
        ctl = trim_controls(bridge, scale=(0.98, 1.02, 1.0))
        rx = fly_constant(h.port, ctl, 0.3)
    tr = hover_trim(paper_vehicle)
    assert rx.states[-1].rollspeed > 0.2
    assert euler_of(rx.states[-1])[0] > tr.roll_rad + 0.02
    assert rx.sensors[-1].xgyro > 0.2  # the gyro agrees (FRD)
    assert abs(rx.states[-1].yawspeed) < 0.2 * rx.states[-1].rollspeed


def test_tail_servo_yaws_the_way_px4_expects(paper_vehicle):
    """PX4's allocation for CA_SV_TL0 (MINA -45, MAXA 45, TD 90) maps a positive yaw demand to the servo
    through its mix column; sent through the bridge, that command must yaw the vehicle positively (FRD z,
    clockwise seen from above)."""
    ca = {"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3, "CA_ROTOR0_PX": 0.25, "CA_ROTOR0_PY": 0.433, "CA_ROTOR1_PX": 0.25,
          "CA_ROTOR1_PY": -0.43, "CA_ROTOR2_PX": -0.5, "CA_ROTOR2_TILT": 1, "CA_SV_TL_COUNT": 1, "CA_SV_TL0_CT": 1,
          "CA_SV_TL0_MINA": -45, "CA_SV_TL0_MAXA": 45, "CA_SV_TL0_TD": 90}
    servo_per_yaw = build_mix(geometry_from_params(ca)).mix[3, YAW]
    for c_yaw, sign in ((0.1, +1), (-0.1, -1)):
        with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 2.0)) as (bridge, h):
            ctl = trim_controls(bridge)
            ctl[3] += servo_per_yaw * c_yaw
            rx = fly_constant(h.port, ctl, 0.4)
        assert sign * rx.states[-1].yawspeed > 0.3
        assert sign * rx.sensors[-1].zgyro > 0.3


def test_flow_reports_motion_with_px4_sign(paper_vehicle):
    spawn = hover_spawn(paper_vehicle, 1.5, vel_ned_m_s=(1.0, 0.0, 0.0))
    with running_bridge(paper_vehicle, spawn=spawn) as (bridge, h):
        ctl = trim_controls(bridge)
        rx = fly_constant(h.port, ctl, 0.5)
    flows = [f for f in rx.flows if f.time_usec > 100_000]
    assert len(flows) >= 15
    d = 1.5 + bridge.config.sensors.range_offset_m
    for f in flows:
        assert f.integration_time_us == 20000 and f.quality == 255
        rate_y = (f.integrated_y - f.integrated_ygyro) / (f.integration_time_us * 1e-6)
        assert rate_y == pytest.approx(1.0 / d, rel=0.1)  # forward -> +Y (PX4 convention)
        assert abs(f.integrated_x - f.integrated_xgyro) < 0.2 * abs(f.integrated_y)
    assert math.isfinite(flows[-1].integrated_zgyro) and flows[-1].distance < 0  # PX4 uses DISTANCE_SENSOR


def test_range_finder_reads_height_above_ground(paper_vehicle):
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 1.5)) as (bridge, h):
        ctl = trim_controls(bridge)
        rx = fly_constant(h.port, ctl, 0.5)
    tr = hover_trim(paper_vehicle)
    expect_cm = 100 * (1.5 + bridge.config.sensors.range_offset_m) / math.cos(tr.roll_rad)
    assert len(rx.ranges) == pytest.approx(25, abs=1)  # 50 Hz
    for r in rx.ranges:
        assert r.orientation == 25 and r.signal_quality == 100
        assert abs(r.current_distance - expect_cm) <= 4  # 1 cm noise (sigma), cm resolution


def test_landed_means_at_rest_then_takeoff_and_land(paper_vehicle):
    def script(t, s):
        tr = hover_trim(paper_vehicle)
        if 0.5 <= t < 1.1:
            return amap.controls_for([1.25 * w for w in tr.omega_rad_s], tr.alpha_rad)
        return [0.0] * 16

    with running_bridge(paper_vehicle) as (bridge, h):
        amap = bridge.plant.actuator_map
        px4 = Px4StandIn(h.port, controller=script).connect()
        try:
            rx = px4.run(until_sim_s=4.0)
        finally:
            px4.close()
    pre = [s for s in rx.states if s.time_usec < 500_000]
    assert pre and all(s.alt == HOME_ALT_MM and s.lat == pre[0].lat and s.lon == pre[0].lon for s in pre)
    assert all(s.vx == s.vy == s.vz == 0 for s in pre)
    assert max(alt_m(s) for s in rx.states) > 0.1  # it flew
    post = [s for s in rx.states if s.time_usec > 3_000_000]
    assert post and all(s.alt == HOME_ALT_MM for s in post)  # landed: at rest on its feet
    # at rest (the feet's spring-damper leaves rates of order 1e-16 rad/s, not an exact zero)
    assert all(s.vx == s.vy == s.vz == 0 and max(abs(s.rollspeed), abs(s.pitchspeed), abs(s.yawspeed)) < 1e-9
               for s in post)
    assert len({(s.lat, s.lon) for s in post}) == 1  # no drift
    r, p, _ = euler_of(post[-1])
    assert abs(r) < 1e-6 and abs(p) < 1e-6
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in rx.sensors if m.time_usec > 3_000_000])
    assert acc[:, 2].mean() == pytest.approx(-paper_vehicle.gravity_m_s2, abs=0.05)
    assert rx.ranges[-1].current_distance == pytest.approx(10, abs=3)


def test_reconnect_after_disconnect_resets_to_ground(paper_vehicle):
    with running_bridge(paper_vehicle) as (bridge, h):
        amap = bridge.plant.actuator_map
        tr = hover_trim(paper_vehicle)
        up = amap.controls_for([1.3 * w for w in tr.omega_rad_s], tr.alpha_rad)
        px4 = Px4StandIn(h.port, controller=lambda t, s: up).connect()
        try:
            rx1 = px4.run(until_sim_s=0.8)
        finally:
            px4.close()
        assert alt_m(rx1.states[-1]) > 0.1
        # a new PX4 process connects: new session, vehicle back on the ground, time restarts
        px4b = Px4StandIn(h.port).connect()
        try:
            rx2 = px4b.run(until_sim_s=0.3)
        finally:
            px4b.close()
        assert rx2.sensors[0].time_usec == 4000
        assert all(s.alt == HOME_ALT_MM and s.vz == 0 for s in rx2.states)
        st = bridge.stats()
        assert st.sessions == 2


def test_malformed_and_unknown_messages_counted_and_ignored(paper_vehicle):
    with running_bridge(paper_vehicle) as (bridge, h):
        px4 = Px4StandIn(h.port).connect()
        try:
            px4.run(until_sim_s=0.2)
            good = px4.codec.encode("HIL_ACTUATOR_CONTROLS", time_usec=1, controls=[0.0] * 16, mode=1, flags=1)
            corrupt = bytearray(good)
            corrupt[20] ^= 0xFF  # payload byte: CRC mismatch
            # a valid message the bridge has no use for, a frame with a bad CRC, and noise
            px4.send("ATTITUDE", time_boot_ms=1, roll=0, pitch=0, yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0)
            px4.send_raw(bytes(corrupt))
            px4.send_raw(b"\x00\x13garbage\xfd\x01\x02 not mavlink at all\xfe\x05")
            rx = px4.run(until_sim_s=0.6)  # lockstep goes on
        finally:
            px4.close()
        st = bridge.stats()
    assert st.bad_frames >= 1
    assert st.unknown_messages >= 1
    assert np.all(np.diff([m.time_usec for m in rx.sensors]) == 4000)


def test_timeout_message_and_freewheel_recovery(paper_vehicle, caplog):
    with running_bridge(paper_vehicle, actuator_timeout_s=0.3) as (bridge, h):
        px4 = Px4StandIn(h.port).connect()
        try:
            px4.run(until_sim_s=0.2)
            before = bridge.stats()
            steps_before = before.steps
            px4.armed = True
            quiet_from = px4.sim_time_s()
            # PX4 stops answering (still reading): the bridge must warn and keep sending (free-wheel)
            px4.boot_messages = 10 ** 9
            px4.run(until_sim_s=quiet_from + 0.5, timeout_s=5.0)
            st = bridge.stats()
            assert st.timeouts >= 1
            assert "no HIL_ACTUATOR_CONTROLS for 0.3 s" in st.last_warning
            assert "is PX4 running with PX4_SIMULATOR and this port?" in st.last_warning
            assert any("no HIL_ACTUATOR_CONTROLS" in r.getMessage() for r in caplog.records)
            # no lockstep steps while it was silent (the replies in flight when it stopped aside), but
            # sensors kept coming, paced in real time (PX4 freezes without them)
            assert st.steps <= steps_before + 2
            assert st.freewheel_steps - before.freewheel_steps >= 100
            # answering again: lockstep resumes
            px4.boot_messages = 0
            px4.run(until_sim_s=px4.sim_time_s() + 0.4)
        finally:
            px4.close()
        assert bridge.stats().steps > steps_before + 50


def test_fault_injection_at_run_time(paper_vehicle):
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 3.0)) as (bridge, h):
        ctl = trim_controls(bridge)
        px4 = Px4StandIn(h.port, controller=lambda t, s: ctl).connect()
        try:
            px4.run(until_sim_s=0.2)
            n_flow, n_rng = len(px4.rx.flows), len(px4.rx.ranges)
            bridge.set_faults(flow_dropout=True, range_dropout=True)
            px4.run(until_sim_s=0.4)
            assert len(px4.rx.flows) <= n_flow + 1 and len(px4.rx.ranges) <= n_rng + 1
            bridge.set_faults(flow_dropout=False, range_dropout=False, motor_failed=3)
            rx = px4.run(until_sim_s=0.7)
        finally:
            px4.close()
    assert len(rx.flows) > n_flow + 5 and len(rx.ranges) > n_rng + 5  # back after the dropout
    last = rx.states[-1]
    assert last.vz > 50  # cm/s: falling without the rear rotor
    assert last.pitchspeed > 0.5  # and pitching nose-up
    assert bridge.truth().omega_rad_s[2] < 1.0


def test_servo_stuck_fault(paper_vehicle):
    tr = hover_trim(paper_vehicle)
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 3.0)) as (bridge, h):
        amap = bridge.plant.actuator_map
        swing = lambda t, s: amap.controls_for(tr.omega_rad_s, tr.alpha_rad + 0.3 * math.sin(20 * t))  # noqa: E731
        px4 = Px4StandIn(h.port, controller=swing).connect()
        try:
            bridge.set_faults(servo_stuck=True)
            px4.run(until_sim_s=0.1)
            a0 = bridge.truth().alpha_rad
            px4.run(until_sim_s=0.5)
            a1 = bridge.truth().alpha_rad
        finally:
            px4.close()
    assert a1 == pytest.approx(a0, abs=1e-12)


def test_noise_scale_fault(paper_vehicle):
    def zacc_std(scale):
        with running_bridge(paper_vehicle, seed=5) as (bridge, h):
            bridge.set_faults(noise_scale=scale)
            px4 = Px4StandIn(h.port).connect()
            try:
                rx = px4.run(until_sim_s=1.0)
            finally:
                px4.close()
        return float(np.std([m.zacc for m in rx.sensors]))

    s1, s3 = zacc_std(1.0), zacc_std(3.0)
    assert s3 / s1 == pytest.approx(3.0, rel=0.15)


def test_deterministic_with_a_seed(paper_vehicle):
    def flight(seed):
        def script(t, s):
            # nothing commanded during the boot window: how many sensors the bridge free-wheels before the
            # first reply depends on the machine's load, and a reply that comes late only takes effect a
            # step later; from the first lockstep step on, every step waits for its reply
            if t < 0.3:
                return [0.0] * 16
            tr = hover_trim(paper_vehicle)
            return amap.controls_for([1.2 * w for w in tr.omega_rad_s], tr.alpha_rad + 0.1 * math.sin(5 * t))

        with running_bridge(paper_vehicle, seed=seed) as (bridge, h):
            amap = bridge.plant.actuator_map
            px4 = Px4StandIn(h.port, controller=script).connect()
            try:
                rx = px4.run(until_sim_s=0.9)
            finally:
                px4.close()
            assert 0.0 < bridge.stats().lockstep_start_s < 0.3
        sens = [(m.time_usec, m.xacc, m.yacc, m.zacc, m.xgyro, m.zgyro, m.xmag, m.abs_pressure) for m in rx.sensors]
        states = [(s.time_usec, tuple(s.attitude_quaternion), s.alt, s.vz) for s in rx.states]
        return sens, states

    a, b, c = flight(11), flight(11), flight(12)
    assert a == b
    assert a[1] == c[1]  # same trajectory (noise does not act on the plant) ...
    assert a[0] != c[0]  # ... different sensor noise


def test_ground_truth_log(paper_vehicle, tmp_path):
    log = tmp_path / "gt" / "run.csv"
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 1.0), log_path=str(log)) as (bridge, h):
        ctl = trim_controls(bridge)
        for _ in range(2):
            px4 = Px4StandIn(h.port, controller=lambda t, s: ctl).connect()
            try:
                px4.run(until_sim_s=0.5)
            finally:
                px4.close()
            # the log of a session appears once the session is over
            for _ in range(100):
                if len(bridge.stats().log_files) == bridge.stats().sessions:
                    break
                import time
                time.sleep(0.02)
        st = bridge.stats()
    assert st.log_files == [str(log), str(tmp_path / "gt" / "run_2.csv")]
    lines = log.read_text().splitlines()
    head = lines[0].split(",")
    assert head[:4] == ["t_s", "x_m", "y_m", "z_m"] and "alpha_rad" in head and head[-1] == "landed"
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert len(rows) >= 120
    assert np.all(np.diff(rows[:, 0]) == pytest.approx(0.004))
    assert rows[:, 3] == pytest.approx(-1.0, abs=0.003)
    assert not list(tmp_path.glob("gt/.*tmp"))  # no temporary left behind


def test_gps_option_sends_hil_gps_in_px4_units(paper_vehicle):
    from dataclasses import replace

    from sitl_bridge.sensors import SensorConfig

    spawn = hover_spawn(paper_vehicle, 2.0, vel_ned_m_s=(0.0, 1.0, 0.0))
    with running_bridge(paper_vehicle, spawn=spawn, sensors=replace(SensorConfig(), gps_enabled=True)) as (bridge, h):
        ctl = trim_controls(bridge)
        rx = fly_constant(h.port, ctl, 1.0)
    sc = bridge.config.sensors
    assert len(rx.gps) == pytest.approx(10, abs=1)  # 10 Hz
    g = rx.gps[-1]
    assert g.fix_type == 3 and g.satellites_visible >= 6
    assert g.lat == pytest.approx(sc.home_lat_deg * 1e7, abs=100)  # degE7, within ~1 m
    assert g.lon == pytest.approx(sc.home_lon_deg * 1e7, abs=300)
    assert g.alt == pytest.approx((sc.home_alt_msl_m + 2.0) * 1000, abs=1500)  # mm MSL
    assert g.ve == pytest.approx(100, abs=5) and abs(g.vn) <= 5  # cm/s: flying east at 1 m/s
    assert g.cog == pytest.approx(9000, abs=500)  # cdeg
    assert 0 < g.eph < 200  # cm


def test_fault_spec_parsing_and_validation(paper_vehicle):
    from sitl_bridge.bridge import Bridge
    from sitl_bridge.bridge_config import BridgeConfig, FaultConfig, parse_faults

    f = parse_faults("flow_dropout, motor_failed=2,noise_scale=0.5,servo_stuck_deg=10")
    assert f == FaultConfig(flow_dropout=True, motor_failed=2, noise_scale=0.5, servo_stuck=True, servo_stuck_deg=10.0)
    assert parse_faults("none", base=f) == FaultConfig()
    for bad in ("motor_failed=4", "noise_scale=-1", "wobble", "flow_dropout=maybe"):
        with pytest.raises(ValueError):
            parse_faults(bad)
    b = Bridge(paper_vehicle, BridgeConfig(port=0))
    with pytest.raises(ValueError):
        b.set_faults(motor_failed=0)
    assert b.set_faults(range_dropout=True).range_dropout
