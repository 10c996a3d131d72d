"""Vibration as PX4 users read it (tricopter_gcs.analysis.vibration), on logs written here with the project's
ULog encoder (sitl_bridge.vehicle.ulog_writer) and on the shared real logs:

- a sinusoid injected into the gyro (and the accelerometer) at a known frequency is the peak found (within
  one bin), above the control band, where a larger slow "flight" motion is the maximum of the whole spectrum;
- the peaks are set against the rotor frequencies from actuator_motors and the vehicle file, aliased into the
  sample rate's band when above its Nyquist frequency, each motor by its own command;
- the spectrogram holds the tone where and when it was, and its SVG image shows the same pixels;
- a faster sensor_gyro is used instead of sensor_combined;
- vehicle_imu_status.accel_vibration_metric: over Flight Review's red band fails the check, just under passes
  with a warning (orange band), under the orange band passes; samples on the ground do not count;
- the shared real logs: the metrics and the spectrum's peak recomputed here from the raw data."""
from __future__ import annotations

import base64
import math
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
import pytest

from harness.paths import ULOG
from sitl_bridge.vehicle.ulog_writer import PX4_FORMATS, ULogEncoder
from tricopter_gcs.analysis import vibration
from tricopter_gcs.analysis.heatmap import TOP_LEVEL, colour_map, decode_grid
from tricopter_gcs.analysis.report import ReportOptions, build_report, load_thresholds
from tricopter_gcs.analysis.svg import figure_svg
from tricopter_gcs.analysis.ulog_loader import load_ulog
from tricopter_gcs.io import load_vehicle

START_US = 1_000_000
FS = 250.0  # sensor_combined, as PX4 v1.16 SITL and the reference vehicle log it
#: PX4 v1.16 field names (msg/VehicleImuStatus.msg, msg/SensorGyro.msg), the fields the report reads
FORMATS = dict(PX4_FORMATS)
FORMATS["vehicle_imu_status"] = ("uint64_t timestamp;uint32_t accel_device_id;uint32_t gyro_device_id;"
                                 "uint32_t[3] accel_clipping;uint32_t[3] gyro_clipping;float accel_vibration_metric;"
                                 "float gyro_vibration_metric;float delta_angle_coning_metric;")
FORMATS["sensor_gyro"] = ("uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;float y;float z;"
                          "float temperature;uint32_t error_count;")
FORMATS["sensor_gyro_fifo"] = ("uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float dt;float scale;"
                               "uint8_t samples;int16_t[32] x;int16_t[32] y;int16_t[32] z;")
TRICOPTER = [("MAV_TYPE", 15, True), ("SYS_AUTOSTART", 14001, True), ("CA_AIRFRAME", 8, True),
             ("CA_ROTOR_COUNT", 3, True), ("CA_SV_TL_COUNT", 1, True)]
NAN12 = [float("nan")] * 12


def _zero(t):
    return np.zeros((3, len(t)))


def write_log(path: Path, duration_s: float = 30.0, *, gyro=_zero, accel=None, air=(2.0, 28.0), motors=None,
              imu_metric=None, gyro_hr=None, fifo=None, gap=None, info=None) -> Path:
    """A tricopter log: vehicle_status / vehicle_land_detected (10 Hz; armed and airborne within ``air``),
    sensor_combined at FS with ``gyro(t)`` / ``accel(t)`` ((3, n) arrays), actuator_motors / actuator_servos
    at 50 Hz (``motors``: the three commands while airborne, 0 outside), vehicle_imu_status at 10 Hz
    (``imu_metric(t)`` -> (accel, gyro) metric), sensor_gyro at ``gyro_hr = (rate, fn)``."""
    enc = ULogEncoder(FORMATS)
    inf = {"sys_name": "PX4", "ver_sw_release": 0x01100000 | 0xFF, "ver_sw": "v1.16.0 test log"}
    inf.update(info or {})
    out = [enc.header(START_US, inf, TRICOPTER)]
    topics = ["vehicle_status", "vehicle_land_detected", "sensor_combined", "actuator_motors", "actuator_servos"]
    topics += ["vehicle_imu_status"] if imu_metric else []
    topics += ["sensor_gyro"] if gyro_hr else []
    topics += ["sensor_gyro_fifo"] if fifo else []
    for tp in topics:
        out.append(enc.subscribe(tp))
    msgs: list[tuple[int, int, bytes]] = []

    def in_air(t):
        return (t >= air[0]) & (t < air[1])

    t = np.arange(int(duration_s * 10)) / 10.0
    for tk in t:
        us = START_US + int(round(tk * 1e6))
        a = bool(in_air(tk))
        msgs.append((us, 0, enc.data("vehicle_status", us, 0, 0, 2 if a else 1, 0, 0, 2, 2, 1, False, 13, 1, 1,
                                     False, False, True)))
        msgs.append((us, 1, enc.data("vehicle_land_detected", us, False, not a, not a, not a, False, False)))
        if imu_metric:
            am, gm = imu_metric(tk)
            msgs.append((us, 2, enc.data("vehicle_imu_status", us, 7, 8, (0, 0, 0), (0, 0, 0), float(am), float(gm), 0.0)))
    t = np.arange(int(duration_s * FS)) / FS
    g = gyro(t)
    acc = accel(t) if accel else np.vstack([np.zeros((2, len(t))), np.full(len(t), -9.8)])
    for k, tk in enumerate(t):
        if gap and gap[0] <= tk < gap[1]:  # a logging dropout: no sensor_combined samples
            continue
        us = START_US + int(round(tk * 1e6))
        msgs.append((us, 3, enc.data("sensor_combined", us, tuple(g[:, k]), 4000, 0, tuple(acc[:, k]), 4000, 0, 0, 0, 0)))
    t = np.arange(int(duration_s * 50)) / 50.0
    for tk in t:
        us = START_US + int(round(tk * 1e6))
        u = list(motors) if motors is not None and in_air(tk) else [0.0, 0.0, 0.0]
        msgs.append((us, 4, enc.data("actuator_motors", us, us, 0, u + NAN12[3:])))
        msgs.append((us, 5, enc.data("actuator_servos", us, us, [0.0] + NAN12[:7])))
    if gyro_hr:
        rate, fn = gyro_hr
        t = np.arange(int(duration_s * rate)) / rate
        gh = fn(t)
        for k, tk in enumerate(t):
            us = START_US + int(round(tk * 1e6))
            msgs.append((us, 6, enc.data("sensor_gyro", us, us, 9, *map(float, gh[:, k]), 40.0, 0)))
    if fifo:  # (rate, samples per message, scale, fn): raw counts, the last sample at timestamp_sample
        rate, per, scale, fn = fifo
        t = np.arange(int(duration_s * rate)) / rate
        counts = np.round(fn(t) / scale).astype(int)
        for m in range(len(t) // per):
            k = slice(m * per, (m + 1) * per)
            us = START_US + int(round(t[k][-1] * 1e6))
            pad = [0] * (32 - per)
            msgs.append((us, 7, enc.data("sensor_gyro_fifo", us, us, 9, 1e6 / rate, scale, per,
                                         *[list(map(int, counts[a, k])) + pad for a in range(3)])))
    msgs.sort(key=lambda m: (m[0], m[1]))
    path.write_bytes(b"".join(out) + b"".join(m[2] for m in msgs))
    return path


def _flight_and_tone(f_tone: float, amp: float = 0.02, axis: int = 0, seed: int = 1):
    """Gyro: a slow 1 Hz "flight" motion of 0.5 rad/s on every axis (the whole spectrum's maximum), a tone of
    ``amp`` at ``f_tone`` on ``axis``, white noise of 2 mrad/s."""
    rng = np.random.default_rng(seed)

    def g(t):
        x = 0.5 * np.sin(2 * np.pi * 1.0 * t)[None, :] + 0.002 * rng.standard_normal((3, len(t)))
        x[axis] += amp * np.sin(2 * np.pi * f_tone * t + 0.3)
        return x
    return g


def _spectra(p: Path, limits: dict | None = None) -> dict:
    return vibration.spectra(load_ulog(p), load_vehicle(), {**load_thresholds()["vibration"], **(limits or {})})


def test_injected_gyro_and_accel_tones_are_the_peaks_above_the_band(tmp_path):
    f_g, f_a = 37.3, 62.1  # between bins (bins of 250/256 = 0.977 Hz)
    rng = np.random.default_rng(2)

    def acc(t):
        a = np.vstack([0.01 * rng.standard_normal((2, len(t))), -9.8 + 0.8 * np.sin(2 * np.pi * 0.5 * t)])
        a[2] += 0.3 * np.sin(2 * np.pi * f_a * t)
        return a
    p = write_log(tmp_path / "tone.ulg", gyro=_flight_and_tone(f_g), accel=acc)
    s = _spectra(p)
    n = s["numbers"]
    assert s["available"] and n["gyro_topic"] == "sensor_combined" == n["accel_topic"]
    assert n["control_band_hz"] == 5.0 and n["gyro_rate_hz"] == pytest.approx(FS, rel=1e-4)
    df = n["gyro_bin_hz"]
    assert df == pytest.approx(FS / 256, rel=1e-4)
    assert abs(n["gyro_x_peak_hz"] - f_g) <= df, n
    assert abs(n["accel_z_peak_hz"] - f_a) <= df, n
    assert n["gyro_windows"] == pytest.approx(2 * (26.0 - 256 / FS) * FS / 256, abs=2)  # windows wholly in the air
    peaks = next(t for t in s["tables"] if t["title"].startswith("Peaks of the x+y+z"))
    assert abs(peaks["rows"][0][1] - f_g) <= df and abs([r for r in peaks["rows"] if r[0] == "accel"][0][1] - f_a) <= df
    # the same log with the band moved below the flight motion: its 1 Hz is the peak (what the band removes)
    low = _spectra(p, {"control_band_hz": 0.5})["numbers"]
    assert abs(low["gyro_x_peak_hz"] - 1.0) <= df and abs(low["accel_z_peak_hz"] - 0.5) <= df


def test_peaks_are_set_against_each_rotor_aliased_above_nyquist(tmp_path):
    v = load_vehicle()
    rotor_hz = (160.0, 150.0, 140.0)  # above the 125 Hz Nyquist: seen at 90, 100, 110 Hz
    # PX4's actuator_motors is the allocator's relative thrust; the model's rotor speed is omega_max sqrt(u)
    u = [(2 * math.pi * f / v.omega_max_rad_s) ** 2 for f in rotor_hz]
    p = write_log(tmp_path / "rotors.ulg", gyro=_flight_and_tone(100.0, axis=1), motors=u)
    s = _spectra(p)
    rot = next(t for t in s["tables"] if t["title"].startswith("Rotor frequencies"))
    gyro_rows = [r for r in rot["rows"] if r[0] == "gyro"]
    assert [r[1] for r in gyro_rows] == ["rotor 1", "rotor 2", "rotor 3"]
    for r, f in zip(gyro_rows, rotor_hz):
        assert r[2] == pytest.approx(f, abs=0.01) and r[5] == pytest.approx(FS - f, abs=0.01)
        assert r[6] == pytest.approx(abs(FS - 2 * f), abs=0.01)  # 2x: 320 -> 70, 300 -> 50, 280 -> 30 Hz
    assert gyro_rows[1][7] == pytest.approx(100.0, abs=s["numbers"]["gyro_bin_hz"])
    assert gyro_rows[0][7] is None and gyro_rows[2][7] is None
    peaks = next(t for t in s["tables"] if t["title"].startswith("Peaks of the x+y+z"))
    assert peaks["rows"][0][4] == "1x rotor 2 (150.0 Hz, seen at 100.0 Hz)", peaks["rows"]
    gyro_peaks = [r for r in peaks["rows"] if r[0] == "gyro"]
    assert gyro_peaks[0][3] > 100 and all(r[4].startswith("not a peak") for r in gyro_peaks[1:] if r[3] < 3)
    assert any("no blade count" in x for x in s["notes"])
    # below Nyquist the rotor is seen where it is
    u90 = [(2 * math.pi * 90.0 / v.omega_max_rad_s) ** 2] * 3
    s90 = _spectra(write_log(tmp_path / "r90.ulg", gyro=_flight_and_tone(90.0), motors=u90))
    top = next(t for t in s90["tables"] if t["title"].startswith("Peaks of the x+y+z"))["rows"][0]
    assert top[4] == "1x rotor 1 (90.0 Hz)", top
    # noise alone (the reference vehicle's IMU has no rotor vibration): no maximum is called a rotor's peak
    noise = _spectra(write_log(tmp_path / "noise.ulg", motors=u,
                               gyro=lambda t: 0.002 * np.random.default_rng(5).standard_normal((3, len(t)))))
    rows = [r for r in next(t for t in noise["tables"] if t["title"].startswith("Peaks"))["rows"] if r[0] == "gyro"]
    assert len(rows) == 3 and all(r[4].startswith("not a peak") and r[3] < 3 for r in rows), rows


def test_spectrogram_holds_the_tone_where_and_when_it_was(tmp_path):
    f0 = 40.0

    def g(t):
        x = 0.001 * np.random.default_rng(3).standard_normal((3, len(t)))
        x[0] += np.where((t >= 10.0) & (t < 20.0), 0.05 * np.sin(2 * np.pi * f0 * t), 0.0)
        return x
    s = _spectra(write_log(tmp_path / "burst.ulg", gyro=g))
    fig = next(f for f in s["figures"] if f["id"] == "vibration_spectrogram")
    assert fig["kind"] == "heatmap"
    panel = fig["panels"][0]
    z = decode_grid(panel["z"], panel["shape"]).astype(int)
    nb, nc = z.shape
    # 30 s at 250 Hz: 57 half-overlapping windows of 256, one column each, none empty (the log has no gap)
    assert (nb, nc) == (129, min(vibration.COLUMNS, (int(30.0 * FS) - 256) // 128 + 1)) and z.max() <= TOP_LEVEL
    bin_hz = (panel["y1"] - panel["y0"]) / nb
    row = int((f0 - panel["y0"]) / bin_hz)
    col_t = panel["x0"] + (np.arange(nc) + 0.5) * (panel["x1"] - panel["x0"]) / nc
    during = (col_t > 11.5) & (col_t < 18.5)
    after = (col_t > 22.0) & (col_t < 27.0)
    assert z[row, during].min() >= 230 and z[row, after].max() < 100, (z[row, during], z[row, after])  # of 254
    assert z[row + 4, during].max() < 150  # 4 bins away the tone has gone (Hann: -31 dB at 2 bins)
    # the SVG shows the same: decode its PNG and compare pixels with the colour scale (row 0 is the top)
    svg = figure_svg(fig)
    root = ET.fromstring(svg)
    img = root.findall(".//{http://www.w3.org/2000/svg}image")[0]
    png = base64.b64decode(img.get("href").split(",", 1)[1])
    w, h = struct.unpack(">II", png[16:24])
    assert (w, h) == (nc, nb)
    assert png[24:26] == b"\x08\x03"  # 8-bit palette image
    plte = png[png.index(b"PLTE") + 4:png.index(b"PLTE") + 4 + 768]
    idat = png[png.index(b"IDAT") + 4:png.index(b"IEND") - 8]
    idx = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + w)[:, 1:]
    pix = np.frombuffer(plte, dtype=np.uint8).reshape(256, 3)[idx]
    assert np.array_equal(pix, colour_map(z[::-1]))
    j = int(np.flatnonzero(during)[0])
    assert tuple(pix[nb - 1 - row, j]) == tuple(colour_map(np.array([[z[row, j]]]))[0, 0])
    assert colour_map(np.array([[TOP_LEVEL, 0]]))[0].tolist() == [[253, 231, 37], [68, 1, 84]]  # viridis
    assert "http" not in svg.replace("http://www.w3.org/", "")  # no network


def test_a_logging_gap_leaves_its_windows_out_and_its_columns_empty(tmp_path):
    """sensor_combined missing from 12 to 14 s: the windows across the gap (their samples span more than 1.5x a
    window) are not in the spectrum and the spectrogram's columns there are empty (255, grey); the tone
    elsewhere is found as before."""
    p = write_log(tmp_path / "gap.ulg", gyro=_flight_and_tone(37.3), gap=(12.0, 14.0))
    s = _spectra(p)
    full = _spectra(write_log(tmp_path / "nogap.ulg", gyro=_flight_and_tone(37.3)))
    t = load_ulog(p).topics["sensor_combined"]["t_s"] - START_US * 1e-6
    n = len(t)
    starts = np.round(np.linspace(0, n - 256, (n - 256) // 128 + 1)).astype(int)
    across = int(np.sum((t[starts] < 12.0) & (t[starts + 255] >= 14.0)))
    assert across >= 1
    air = int(np.sum((t[starts] >= 2.0) & (t[starts + 255] < 28.0) & ~((t[starts] < 12.0) & (t[starts + 255] >= 14.0))))
    assert s["numbers"]["gyro_windows"] == air and air < full["numbers"]["gyro_windows"]
    assert abs(s["numbers"]["gyro_x_peak_hz"] - 37.3) <= s["numbers"]["gyro_bin_hz"]
    panel = next(f for f in s["figures"] if f["id"] == "vibration_spectrogram")["panels"][0]
    z = decode_grid(panel["z"], panel["shape"])
    col_t = panel["x0"] + (np.arange(z.shape[1]) + 0.5) * (panel["x1"] - panel["x0"]) / z.shape[1]
    empty = np.all(z == 255, axis=0)
    assert empty[(col_t > 12.3) & (col_t < 13.7)].all() and not empty[(col_t < 11.0) | (col_t > 15.0)].any()


def test_a_faster_sensor_gyro_is_used_and_a_slow_one_is_not(tmp_path):
    f_hr = 300.0  # above sensor_combined's Nyquist

    def hr(t):
        x = 0.001 * np.random.default_rng(4).standard_normal((3, len(t)))
        x[2] += 0.03 * np.sin(2 * np.pi * f_hr * t)
        return x
    s = _spectra(write_log(tmp_path / "hr.ulg", gyro=_flight_and_tone(37.3), gyro_hr=(1000.0, hr)))
    n = s["numbers"]
    assert n["gyro_topic"] == "sensor_gyro" and n["accel_topic"] == "sensor_combined"
    assert n["gyro_rate_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert abs(n["gyro_z_peak_hz"] - f_hr) <= n["gyro_bin_hz"]
    # PX4's logger profiles log sensor_gyro at 10 Hz (thermal calibration, sensor comparison): not used
    slow = _spectra(write_log(tmp_path / "slow.ulg", gyro=_flight_and_tone(37.3), gyro_hr=(10.0, hr)))["numbers"]
    assert slow["gyro_topic"] == "sensor_combined" and abs(slow["gyro_x_peak_hz"] - 37.3) <= slow["gyro_bin_hz"]


def test_the_raw_gyro_fifo_is_expanded_sample_by_sample(tmp_path):
    """SDLOG_PROFILE bit 8: sensor_gyro_fifo at 2 kHz, 16 counts a message; a 700 Hz tone (far above
    sensor_combined's Nyquist) is found within one bin, each message's samples placed before its
    timestamp_sample (reversed, the tone would smear into noise)."""
    f_hr = 700.0

    def raw(t):
        x = 0.002 * np.random.default_rng(6).standard_normal((3, len(t)))
        x[1] += 0.05 * np.sin(2 * np.pi * f_hr * t)
        return x
    s = _spectra(write_log(tmp_path / "fifo.ulg", gyro=_flight_and_tone(37.3), fifo=(2000.0, 16, 1e-4, raw)))
    n = s["numbers"]
    assert n["gyro_topic"] == "sensor_gyro_fifo" and n["gyro_rate_hz"] == pytest.approx(2000.0, rel=1e-3)
    assert abs(n["gyro_y_peak_hz"] - f_hr) <= n["gyro_bin_hz"], n
    assert n["gyro_y_rms_above_band"] == pytest.approx(0.05 / math.sqrt(2), rel=0.05)  # the tone's RMS, in rad/s


@pytest.mark.parametrize("factor, passed, warned", [(1.02, False, False), (0.98, True, True), (0.45, True, False)])
def test_accel_vibration_metric_against_flight_reviews_bands(tmp_path, factor, passed, warned):
    fail = load_thresholds()["vibration"]["accel_metric_fail_m_s2"]
    assert fail == 9.81 and load_thresholds()["vibration"]["accel_metric_warn_m_s2"] == 4.905

    def metric(t):  # in the air a ramp to factor x the limit at its 95th percentile; 30 m/s^2 on the ground
        if 2.0 <= t < 28.0:
            return factor * fail * (0.9 + 0.1 * (t - 2.0) / 26.0 / 0.95), 0.05
        return 30.0, 0.9
    p = write_log(tmp_path / "m.ulg", imu_metric=metric)
    rep = build_report(p, ReportOptions())
    c = next(c for c in rep["checks"] if c["name"].startswith("accel vibration metric"))
    air = np.array([metric(t)[0] for t in np.arange(300) / 10.0 if 2.0 <= t < 28.0])
    assert c["value"] == pytest.approx(np.percentile(air, 95), rel=1e-5)
    assert c["value"] == pytest.approx(factor * fail, rel=0.01)
    assert c["passed"] is passed and bool(c.get("warning")) is warned
    assert (c["name"] in rep["failed"]) is (not passed)
    if not passed:
        assert "high vibration: accel vibration metric" in rep["verdict"] and c["t_s"] is not None
    elif warned:
        assert rep["verdict"].endswith(f"(warning: {c['name']})") and "Flight Review's orange band" in c["detail"]
    m = rep["sections"]["vibration_metrics"]
    assert m["numbers"]["accel_vibration_band"] == ("red" if not passed else "orange" if warned else "green")
    assert m["tables"][0]["rows"][0][2] == "in the air"


def test_the_limit_is_read_from_the_thresholds_file(tmp_path):
    p = write_log(tmp_path / "m.ulg", imu_metric=lambda t: (12.0, 0.1))
    thr = tmp_path / "thr.toml"
    thr.write_text("[vibration]\naccel_metric_fail_m_s2 = 15.0\naccel_metric_warn_m_s2 = 11.0\n")
    rep = build_report(p, ReportOptions(thresholds=str(thr)))
    c = next(c for c in rep["checks"] if c["name"].startswith("accel vibration metric"))
    assert c["passed"] and c["limit"] == 15.0 and c.get("warning")
    assert not next(c for c in build_report(p, ReportOptions())["checks"] if c["name"].startswith("accel vib"))["passed"]


# ------------------------------------------------------------------------------------------ shared real logs
LOGS = sorted(ULOG.glob("*.ulg")) if ULOG.is_dir() else []
needs_logs = pytest.mark.skipif(not LOGS, reason=f"{ULOG} not present (shared real ULogs)")


def _zoh(t_src, v_src, t):
    i = np.searchsorted(t_src, t, side="right") - 1
    return np.where(i >= 0, np.asarray(v_src)[np.clip(i, 0, None)], np.nan)


@needs_logs
def test_metrics_of_every_shared_log_recomputed_from_pyulog():
    """Which shared logs have vehicle_imu_status (10 of 13); its p95 in the air (armed from vehicle_status,
    not landed from vehicle_land_detected), recomputed with pyulog directly, and the check's verdict."""
    from pyulog import ULog

    seen = {}
    for p in LOGS:
        u = ULog(str(p), ["vehicle_imu_status", "vehicle_status", "vehicle_land_detected"])
        imu = [x for x in u.data_list if x.name == "vehicle_imu_status" and len(x.data["timestamp"]) > 1]
        rep = build_report(p, ReportOptions())
        m = rep["sections"]["vibration_metrics"]
        if not imu:
            assert not m["available"] and "vehicle_imu_status" in m["reason"], p.name
            continue
        vs = next((x for x in u.data_list if x.name == "vehicle_status"), None)
        ld = next((x for x in u.data_list if x.name == "vehicle_land_detected"), None)
        p95s = []
        for x in imu:
            t = x.data["timestamp"].astype(float)
            if vs is None:
                sel = np.ones(len(t), dtype=bool)
            else:
                sel = _zoh(vs.data["timestamp"], vs.data["arming_state"], t) == 2
                if ld is not None:
                    sel &= _zoh(ld.data["timestamp"], ld.data["landed"], t) == 0
                if sel.sum() < 3:
                    sel = _zoh(vs.data["timestamp"], vs.data["arming_state"], t) == 2
                if sel.sum() < 3:
                    sel = np.ones(len(t), dtype=bool)
            p95s.append(np.percentile(x.data["accel_vibration_metric"][sel].astype(float), 95))
        c = next(c for c in rep["checks"] if c["name"].startswith("accel vibration metric"))
        assert c["value"] == pytest.approx(max(p95s), rel=1e-5), p.name
        assert c["passed"] is bool(max(p95s) <= 9.81) and bool(c.get("warning")) is bool(4.905 < max(p95s) <= 9.81)
        seen[p.name] = m["numbers"]["accel_vibration_band"]
    assert len(seen) == 10
    # the v1.15 brownout quad flew in Flight Review's red band on both IMUs (median 9.7 and 10.1 m/s^2)
    assert seen["frrs_battery_brownout.ulg"] == "red" and seen["auterion_quadrotor_local.ulg"] == "green"


@needs_logs
def test_every_shared_log_uses_sensor_combined_and_the_peak_is_above_the_band():
    """No shared log has a high-rate sensor_gyro (PX4's profiles log it at 10 Hz or not at all): the spectra
    are sensor_combined's. On the brownout flight the whole gyro-x spectrum peaks below 5 Hz (the flight) and
    the report's peak is the maximum of an independent Welch estimate over the airborne stretch at >= 5 Hz."""
    for p in LOGS:
        d = load_ulog(p)
        s = vibration.spectra(d, load_vehicle(), load_thresholds()["vibration"])
        if not s["available"]:
            continue
        assert s["numbers"]["gyro_topic"] == "sensor_combined", p.name
        hr = [k for k in d.topics if re.fullmatch(r"sensor_gyro(_\d+)?", k)]
        for k in hr:
            assert vibration._rate_hz(d.topics[k]["t_s"]) < s["numbers"]["gyro_rate_hz"], (p.name, k)
    d = load_ulog(ULOG / "frrs_battery_brownout.ulg")
    s = vibration.spectra(d, load_vehicle(), load_thresholds()["vibration"])
    sc = d.topics["sensor_combined"]
    t = sc["t_s"]
    vs, ld = d.topics["vehicle_status"], d.topics["vehicle_land_detected"]
    air = (_zoh(vs["t_s"], vs["arming_state"], t) == 2) & (_zoh(ld["t_s"], ld["landed"], t) == 0)
    fs = 1.0 / np.median(np.diff(t))
    x = np.asarray(sc["gyro_rad[0]"], dtype=float)[air]
    win = np.hanning(256)
    psd = np.mean([np.abs(np.fft.rfft((x[i:i + 256] - x[i:i + 256].mean()) * win)) ** 2
                   for i in range(0, len(x) - 255, 128)], axis=0)
    f = np.fft.rfftfreq(256, 1.0 / fs)
    assert f[np.argmax(psd)] < 5.0
    ref = f[f >= 5.0][np.argmax(psd[f >= 5.0])]
    assert abs(s["numbers"]["gyro_x_peak_hz"] - ref) <= fs / 256, (s["numbers"]["gyro_x_peak_hz"], ref)
