"""Sensor models and HIL field encoding (pure): units, frames, PX4's flow sign, range limits, rates, seed."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl_bridge import hil_codec
from sitl_bridge.sensors import SensorConfig, SensorSuite, earth_field_ned_gauss, isa_pressure_pa
from tricopter_gcs.link.codec import MavCodec
from tricopter_gcs.model.frames import euler_to_quat, quat_to_rot_frd_to_ned

G = 9.8


def state(pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[0:3] = pos
    x[3:6] = vel
    x[6:10] = euler_to_quat(*euler)
    x[10:13] = rates
    return x


def run(suite, x, seconds, sf=(0.0, 0.0, -G), landed=False, t0_us=4000):
    r = quat_to_rot_frd_to_ned(x[6:10])
    frames = []
    n = int(round(seconds * 250))
    for k in range(n):
        frames.append(suite.sample(t0_us + 4000 * k, x, r, np.asarray(sf, dtype=float), landed))
    return frames


def quiet(**kw):
    return replace(SensorConfig(), accel_noise_m_s2=0.0, accel_bias_m_s2=0.0, gyro_noise_rad_s=0.0, gyro_bias_rad_s=0.0,
                   mag_noise_gauss=0.0, baro_alt_noise_m=0.0, baro_temp_noise_c=0.0, flow_noise_rad_s=0.0,
                   range_noise_m=0.0, **kw)


def test_rates_match_px4_expectations():
    frames = run(SensorSuite(SensorConfig(gps_enabled=True), seed=1), state(pos=(0, 0, -1)), 2.0)
    assert len(frames) == 500  # IMU 250 Hz: every call
    assert sum(f.mag is not None for f in frames) == pytest.approx(200, abs=1)
    assert sum(f.baro is not None for f in frames) == pytest.approx(100, abs=1)
    assert sum(f.flow is not None for f in frames) == pytest.approx(100, abs=1)
    assert sum(f.range is not None for f in frames) == pytest.approx(100, abs=1)
    assert sum(f.gps is not None for f in frames) == pytest.approx(20, abs=1)
    assert all(f.gps is None for f in run(SensorSuite(seed=1), state(), 1.0))  # GPS off by default


def test_imu_at_rest_and_noise_statistics():
    cfg = SensorConfig()
    frames = run(SensorSuite(cfg, seed=3), state(), 8.0)
    acc = np.array([f.imu.accel_frd_m_s2 for f in frames])
    gyr = np.array([f.imu.gyro_frd_rad_s for f in frames])
    assert acc[:, 2].mean() == pytest.approx(-G, abs=0.05)  # -g on z (specific force, FRD), plus a small bias
    assert acc[:, 2].std() == pytest.approx(cfg.accel_noise_m_s2, rel=0.1)
    assert gyr.std(axis=0) == pytest.approx([cfg.gyro_noise_rad_s] * 3, rel=0.1)
    # never two identical consecutive readings (PX4 flags stale sensors and refuses to arm)
    assert np.all(np.diff(acc[:, 2]) != 0.0)


def test_noise_scale_and_determinism():
    a = [f.imu.accel_frd_m_s2 for f in run(SensorSuite(seed=7), state(), 1.0)]
    b = [f.imu.accel_frd_m_s2 for f in run(SensorSuite(seed=7), state(), 1.0)]
    c = [f.imu.accel_frd_m_s2 for f in run(SensorSuite(seed=8), state(), 1.0)]
    assert a == b and a != c
    s = SensorSuite(seed=7)
    s.noise_scale = 4.0
    d = np.array([f.imu.accel_frd_m_s2 for f in run(s, state(), 4.0)])
    assert d[:, 0].std() == pytest.approx(4 * SensorConfig().accel_noise_m_s2, rel=0.12)


def test_magnetometer_field_inclination_declination():
    cfg = quiet()
    e = cfg.earth
    f = [fr.mag for fr in run(SensorSuite(cfg), state(euler=(0, 0, 0)), 0.1) if fr.mag][0]
    m = np.array(f.field_frd_gauss)
    assert np.linalg.norm(m) == pytest.approx(e.intensity_gauss, rel=1e-9)
    assert math.degrees(math.atan2(m[2], math.hypot(m[0], m[1]))) == pytest.approx(e.inclination_deg, abs=1e-9)
    assert math.degrees(math.atan2(m[1], m[0])) == pytest.approx(e.declination_deg, abs=1e-9)
    # yawed 90 deg right: north is now on the body's left (-y)
    f2 = [fr.mag for fr in run(SensorSuite(cfg), state(euler=(0, 0, math.pi / 2)), 0.1) if fr.mag][0]
    b = earth_field_ned_gauss(e)
    assert f2.field_frd_gauss[1] == pytest.approx(-b[0], abs=1e-12)


def test_barometer_isa():
    cfg = quiet()
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, rel=1e-4)  # ISA table
    b0 = [fr.baro for fr in run(SensorSuite(cfg), state(pos=(0, 0, 0)), 0.1) if fr.baro][0]
    b10 = [fr.baro for fr in run(SensorSuite(cfg), state(pos=(0, 0, -10)), 0.1) if fr.baro][0]
    assert b0.pressure_hpa == pytest.approx(isa_pressure_pa(cfg.home_alt_msl_m) / 100.0)
    assert (b0.pressure_hpa - b10.pressure_hpa) == pytest.approx(1.19, abs=0.02)  # ~0.12 hPa per m near sea level
    assert b0.temperature_c - b10.temperature_c == pytest.approx(0.065, abs=1e-9)
    assert b10.pressure_alt_m == pytest.approx(cfg.home_alt_msl_m + 10.0)


def _flows(x, seconds=0.5, cfg=None):
    fr = run(SensorSuite(cfg or quiet()), x, seconds)
    return [f.flow for f in fr if f.flow is not None]


def test_flow_sign_forward_is_plus_y_right_is_minus_x():
    h = 1.4
    d = h + SensorConfig().range_offset_m
    fwd = _flows(state(pos=(0, 0, -h), vel=(1.0, 0, 0)))
    f = fwd[-1]
    assert f.integration_time_us == 20000
    assert f.integrated_y_rad / 0.02 == pytest.approx(1.0 / d, rel=1e-9)  # forward -> +Y
    assert f.integrated_x_rad == pytest.approx(0.0, abs=1e-12)
    right = _flows(state(pos=(0, 0, -h), vel=(0, 0.5, 0)))[-1]
    assert right.integrated_x_rad / 0.02 == pytest.approx(-0.5 / d, rel=1e-9)  # right -> -X
    # yawed 90 deg: flying east is flying forward
    east = _flows(state(pos=(0, 0, -h), vel=(0, 1.0, 0), euler=(0, 0, math.pi / 2)))[-1]
    assert east.integrated_y_rad / 0.02 == pytest.approx(1.0 / d, rel=1e-9)
    assert all(fl.quality == 255 for fl in fwd)


def test_flow_pure_rotation_equals_integrated_gyro():
    f = _flows(state(pos=(0, 0, -1.0), rates=(0.3, -0.2, 0.1)))[-1]
    assert f.integrated_x_rad == pytest.approx(0.3 * 0.02, rel=1e-9)
    assert f.integrated_y_rad == pytest.approx(-0.2 * 0.02, rel=1e-9)
    assert f.integrated_gyro_rad == pytest.approx((0.006, -0.004, 0.002), rel=1e-9)


def test_flow_quality_zero_on_the_ground():
    flows = _flows(state(), 0.3)
    assert len(flows) >= 14  # the frames exist on the ground (50 Hz, 0.3 s): only their quality is 0
    assert all(f.quality == 0 for f in flows)


def test_range_finder_reads_distance_along_body_z_and_limits():
    cfg = quiet()
    rngs = [f.range for f in run(SensorSuite(cfg), state(pos=(0, 0, -2.0)), 0.2) if f.range]
    assert rngs[0].valid and rngs[0].distance_m == pytest.approx(2.0 + cfg.range_offset_m)
    tilted = [f.range for f in run(SensorSuite(cfg), state(pos=(0, 0, -2.0), euler=(0.3, 0, 0)), 0.1) if f.range][0]
    assert tilted.distance_m == pytest.approx((2.0 + cfg.range_offset_m) / math.cos(0.3))
    far = [f.range for f in run(SensorSuite(cfg), state(pos=(0, 0, -30.0)), 0.1) if f.range][0]
    assert not far.valid
    steep = [f.range for f in run(SensorSuite(cfg), state(pos=(0, 0, -1.0), euler=(1.2, 0, 0)), 0.1) if f.range][0]
    assert not steep.valid
    ground = [f.range for f in run(SensorSuite(cfg), state(), 0.1) if f.range][0]
    assert ground.valid and ground.distance_m == pytest.approx(cfg.range_offset_m)


def test_hil_sensor_fields_updated_bits_and_wire_units():
    frames = run(SensorSuite(SensorConfig(), seed=2), state(), 0.1)
    codec, rx = MavCodec(1, 51), MavCodec(1, 1)
    seen = set()
    for fr in frames:
        fields = hil_codec.hil_sensor_fields(fr)
        bits = fields["fields_updated"]
        assert bits & 0x3F == 0x3F
        assert (bits & 0x1C0) in (0, 0x1C0)
        assert (bits & 0x1A00) in (0, 0x1A00)
        assert bits & 0x400 == 0  # no differential pressure
        assert (fr.mag is not None) == bool(bits & 0x1C0) and (fr.baro is not None) == bool(bits & 0x1A00)
        seen.add(bits)
        msg = rx.parse(codec.encode("HIL_SENSOR", **fields))[0]
        assert 900.0 < msg.abs_pressure < 1100.0  # hPa
        assert 0.1 < math.sqrt(msg.xmag ** 2 + msg.ymag ** 2 + msg.zmag ** 2) < 1.0  # gauss
        assert msg.id == 0
    assert 0x3F in seen and 0x1FF in seen and (0x1FF | 0x1A00) in seen


def test_distance_sensor_fields():
    rng = [f.range for f in run(SensorSuite(quiet()), state(pos=(0, 0, -1.5)), 0.1) if f.range][0]
    f = hil_codec.distance_sensor_fields(1234567, rng)
    assert f["orientation"] == 25 and f["current_distance"] == 160 and f["min_distance"] == 5
    assert f["max_distance"] == 2500 and f["signal_quality"] == 100 and f["time_boot_ms"] == 1234
    bad = hil_codec.distance_sensor_fields(0, replace(rng, valid=False))
    assert bad["signal_quality"] == 1  # PX4: 1 -> quality 0 (invalid); 0 would mean "unknown"


def test_actuator_command_decoding_sitl_and_hitl():
    c = hil_codec.actuator_command({"time_usec": 8000, "controls": [0.5, float("nan")] + [0.0] * 14, "mode": 129,
                                    "flags": 1})
    assert c.armed and c.lockstep and c.motor_mask == 0 and c.controls[1] == 0.0 and c.time_us == 8000
    h = hil_codec.actuator_command({"time_usec": 1, "controls": [0.0] * 16, "mode": 32 | 1, "flags": 0b0111},
                                   hitl=True)
    assert not h.armed and not h.lockstep and h.motor_channels() == (0, 1, 2)
