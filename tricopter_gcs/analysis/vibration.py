"""Vibration as PX4 users read it (Flight Review's vibration plots): gyro and accelerometer spectra above the
control band, a spectrogram over the flight, the spectral peaks set against the rotor frequencies, and PX4's
own vibration metrics (``vehicle_imu_status``) checked against Flight Review's bands. Pure (no I/O).

- ``spectra(d, v, limits)``: the section "vibration". The IMU data is the log's fastest source of each
  sensor: ``sensor_gyro`` / ``sensor_accel`` or their raw FIFO topics when logged faster than
  ``sensor_combined`` (SDLOG_PROFILE bits 8/9), else ``sensor_combined`` (what Flight Review's spectrogram
  uses). Hann windows of 256 samples (Flight Review's spectrogram window); the spectrum is the mean over the
  windows in the air (armed, not landed), its peaks are searched at and above ``control_band_hz``
  (thresholds.toml [vibration]; below it is the flight itself).
- ``metrics(d, limits)``: the section "vibration_metrics" and its checks: ``accel_vibration_metric``'s 95th
  percentile in the air against Flight Review's orange band (a warning) and red band (a failed check);
  ``gyro_vibration_metric`` reported without a limit (neither Flight Review nor PX4's docs give one).

Rotor frequencies come from ``actuator_motors`` and the vehicle file's rotor model (the command -> rotor speed
map of ``analysis.flight_data``: ``OutputMap.rotor_speed`` of the relative thrust), so only where the model
applies (the single-tilt tricopter)."""
from __future__ import annotations

import math

import numpy as np

from tricopter_gcs.analysis.heatmap import NO_DATA, TOP_LEVEL, encode_grid
from tricopter_gcs.analysis.base import airborne_at, armed_at, figure, finite, has, missing, section, series, table
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["spectra", "metrics", "imu_sources", "segment_psd", "find_peaks", "fold", "NPER"]

#: samples per window (Flight Review's spectrogram: Hann, 256 samples, 50 % overlap)
NPER = 256
#: at most this many windows enter the spectra (evenly spread; a 10-minute 250 Hz log has 1,170 half-overlapping
#: ones): two per spectrogram column, and the cost of the spectra bounded whatever the log's length
MAX_WINDOWS = 240
#: columns of the spectrogram (time bins)
COLUMNS = 120
AXES = "xyz"
#: a spectral maximum counts as a peak (and is set against the rotor lines) at this many times the median PSD
#: of the band: a mean over N windows of noise alone scatters by about 1/sqrt(N) (11 % for 84 windows), so a
#: noise-only spectrum (the reference vehicle's IMU) has no maximum near 3x its median
PEAK_OVER_FLOOR = 3.0


# ------------------------------------------------------------------------------------------ the IMU data
def _rate_hz(t: np.ndarray) -> float:
    dts = np.diff(np.asarray(t, dtype=float))
    dts = dts[dts > 0]
    return 1.0 / float(np.median(dts)) if len(dts) else math.nan


def _fifo(tp: dict) -> tuple[list[np.ndarray], np.ndarray] | None:
    """The samples of a sensor_gyro_fifo / sensor_accel_fifo topic, one by one: ([x, y, z] in SI, t [s]).
    Each message holds ``samples`` raw counts per axis (``x[0..31]``), the last at ``timestamp_sample``, ``dt``
    microseconds apart, SI value = count x ``scale`` (PX4 msg/SensorGyroFifo.msg; expanded as Flight Review's
    plotting.py add_virtual_fifo_topic_data does). None without those fields (older layouts)."""
    need = ["timestamp_sample", "dt", "scale", "samples"] + [f"{a}[{i}]" for a in "xyz" for i in range(32)]
    if any(k not in tp for k in need) or len(tp["samples"]) < 2:
        return None
    n_s = np.clip(np.asarray(tp["samples"], dtype=int), 0, 32)
    k = np.arange(32)
    valid = k[None, :] < n_s[:, None]
    t_last = np.asarray(tp["timestamp_sample"], dtype=float) * 1e-6
    t = (t_last[:, None] - (n_s[:, None] - 1 - k[None, :]) * np.asarray(tp["dt"], dtype=float)[:, None] * 1e-6)[valid]
    scale = np.asarray(tp["scale"], dtype=float)[:, None]
    axes = [(np.column_stack([tp[f"{a}[{i}]"] for i in range(32)]) * scale)[valid] for a in "xyz"]
    return axes, t


def imu_sources(d: ULogData) -> dict[str, tuple[str, list[np.ndarray], np.ndarray, float] | None]:
    """For "gyro" and "accel": (topic, [x, y, z] samples, time [s], sample rate [Hz]) of the fastest logged
    source: sensor_combined, or an instance of sensor_gyro / sensor_accel or of their raw FIFO topics
    (sensor_gyro_fifo / sensor_accel_fifo) if logged faster (on a tie sensor_combined, the selected IMU PX4
    flies on); None when none is logged."""
    out: dict[str, tuple[str, list[np.ndarray], np.ndarray, float] | None] = {}
    comb_t = comb_fs = None
    if "sensor_combined" in d.topics:
        comb_t = np.asarray(d.topics["sensor_combined"]["t_s"], dtype=float)
        comb_fs = _rate_hz(comb_t)
    for kind, comb in (("gyro", "gyro_rad"), ("accel", "accelerometer_m_s2")):
        best = None
        if has(d, "sensor_combined", f"{comb}[0]", f"{comb}[1]", f"{comb}[2]"):
            sc = d.topics["sensor_combined"]
            best = ("sensor_combined", [sc[f"{comb}[{i}]"] for i in range(3)], comb_t, comb_fs)
        for base in (f"sensor_{kind}", f"sensor_{kind}_fifo"):
            for name in sorted(k for k in d.topics if k == base or (k.startswith(base + "_") and k[len(base) + 1:].isdigit())):
                tp = d.topics[name]
                if base.endswith("_fifo"):
                    got = _fifo(tp)
                    if got is None:
                        continue
                    axes, t = got
                elif has(d, name, "x", "y", "z"):
                    axes = [tp["x"], tp["y"], tp["z"]]
                    t = np.asarray(tp["timestamp_sample"], dtype=float) * 1e-6 if "timestamp_sample" in tp else tp["t_s"]
                else:
                    continue
                fs = _rate_hz(t)
                if best is None or (math.isfinite(fs) and fs > 1.05 * best[3]):
                    best = (name, axes, t, fs)
        out[kind] = best
    return out


def segment_psd(t: np.ndarray, xs: list[np.ndarray], fs: float, nper: int = NPER,
                max_windows: int = MAX_WINDOWS) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """One-sided PSD of each Hann window for each signal: (f [Hz], t_mid [s] of the windows, psd (n_signals,
    n_windows, n_bins), ok (n_windows,): the window has no logging gap and no non-finite sample). Windows
    overlap by half, evenly thinned to at most ``max_windows``. Each signal's mean over its windows is removed
    (not each window's: that would differ only in the two lowest bins, below any control band, and cost a
    pass over every window). None when there are fewer than ``nper`` samples."""
    n = len(t)
    if n < nper or not fs > 0:
        return None
    n_full = (n - nper) // (nper // 2) + 1
    starts = np.round(np.linspace(0, n - nper, min(n_full, max_windows))).astype(int)
    win = np.hanning(nper)
    scale = 1.0 / (fs * float(np.sum(win ** 2)))
    ok = t[starts + nper - 1] - t[starts] <= 1.5 * (nper - 1) / fs  # no logging dropout inside the window
    # the windows' samples only (a long log's windows are a fraction of it), as float64
    x = np.stack([np.lib.stride_tricks.sliding_window_view(np.asarray(v), nper)[starts] for v in xs]).astype(float)
    fin = np.isfinite(x)
    if fin.all():
        x -= x.mean(axis=(1, 2), keepdims=True)
    else:
        good = fin.all(axis=(0, 2))
        ok &= good
        x -= x[:, good].mean(axis=(1, 2), keepdims=True) if good.any() else 0.0
        x[~fin] = 0.0
    x *= win
    p = np.fft.rfft(x, axis=2)
    p = (p.real ** 2 + p.imag ** 2) * scale
    p[:, :, 1:-1] *= 2.0
    return np.fft.rfftfreq(nper, 1.0 / fs), t[starts + nper // 2], p, ok


def find_peaks(f: np.ndarray, p: np.ndarray, f_min: float, n: int = 3, sep_bins: int = 5) -> list[int]:
    """Indices of up to ``n`` local maxima of ``p`` at f >= f_min, strongest first, at least ``sep_bins``
    apart (the strongest bin of the band when it has no local maximum)."""
    band = np.flatnonzero(f >= f_min)
    band = band[(band > 0) & (band < len(p) - 1)]
    if len(band) == 0:
        return []
    loc = band[(p[band] >= p[band - 1]) & (p[band] >= p[band + 1]) & (p[band] > 0)]
    if len(loc) == 0:
        return [int(band[np.argmax(p[band])])]
    picked: list[int] = []
    for k in loc[np.argsort(-p[loc], kind="stable")]:
        if all(abs(int(k) - j) >= sep_bins for j in picked):
            picked.append(int(k))
        if len(picked) == n:
            break
    return picked


def fold(f_hz: np.ndarray | float, fs: float) -> np.ndarray:
    """Where a frequency appears in data sampled at ``fs`` (aliased into 0..fs/2)."""
    r = np.mod(np.asarray(f_hz, dtype=float), fs)
    return np.minimum(r, fs - r)


# ------------------------------------------------------------------------------------------ rotor frequencies
def rotor_hz(d: ULogData, v: TricopterParams) -> tuple[np.ndarray, np.ndarray, np.ndarray] | str:
    """(t [s], rotor frequency [rev/s] (n, 3), airborne (n,)) from actuator_motors and the vehicle file, or why
    not. The command -> rotor speed map is the model's (analysis.flight_data.prepare): the reference vehicle
    logs the ESC command (relative thrust through THR_MDL_FAC), PX4 the allocator's thrust set-point; rotor
    speed = omega_max sqrt(relative thrust)."""
    from tricopter_gcs.analysis.flight_data import REFERENCE_VEHICLE_SW, tricopter_applies
    from tricopter_gcs.px4.output_map import output_map_from_params

    ok, why = tricopter_applies(d)
    if not ok:
        return ("the rotor frequencies need the vehicle file's rotor model, which describes the single-tilt "
                f"tricopter; {why}")
    am = d.topics["actuator_motors"]
    t = np.asarray(am["t_s"], dtype=float)
    step = max(1, len(t) // 4000)  # the line over the spectrogram and medians need no more
    t = t[::step]
    u = np.column_stack([np.nan_to_num(np.asarray(am[f"control[{i}]"], dtype=float)[::step], nan=0.0) for i in range(3)])
    omap = output_map_from_params(d.initial_parameters)
    frac = omap.esc_to_thrust(u) if REFERENCE_VEHICLE_SW in str(d.info.get("ver_sw", "")) else np.clip(u, 0.0, 1.0)
    w = omap.rotor_speed(frac, v.omega_max_rad_s, v.omega_min_rad_s)
    return t, w / (2.0 * math.pi), airborne_at(d, t) & np.all(frac > 0.05, axis=1)


# ------------------------------------------------------------------------------------------ the sections
def _window_mask(d: ULogData, t_mid: np.ndarray, half_s: float, ok: np.ndarray) -> tuple[np.ndarray, str]:
    """Windows wholly in the air (both ends airborne), else armed, else all; and which it is."""
    if not has(d, "vehicle_status", "arming_state"):
        return ok, "whole log (no vehicle_status)"
    for name, fn in (("in the air (armed, not landed)", airborne_at), ("armed", armed_at)):
        m = ok & fn(d, t_mid - half_s) & fn(d, t_mid + half_s)
        if m.sum() >= 4:
            return m, name
    return ok, "whole log (fewer than 4 windows in the air or armed)"


def spectra(d: ULogData, v: TricopterParams | None, limits: dict) -> dict:
    """``limits``: the [vibration] table of thresholds.toml (``control_band_hz`` is read here)."""
    band = float(limits["control_band_hz"])
    src = imu_sources(d)
    if src["gyro"] is None and src["accel"] is None:
        return missing("vibration", "Vibration spectra", ["sensor_combined"], "nor sensor_gyro / sensor_accel")
    s = section("vibration", f"Vibration: gyro and accelerometer spectra above the control band (>= {band:g} Hz)")
    nums = s["numbers"]
    nums["control_band_hz"] = band
    rotors = rotor_hz(d, v) if v is not None else "no vehicle file given"
    if isinstance(rotors, str):
        s["notes"].append(f"rotor frequencies not shown: {rotors}")
    else:
        s["notes"].append("the vehicle file gives no blade count: the blade-pass frequency (blades x rotor "
                          "frequency) is not computed; the 2x rotor line is where a two-blade propeller's would be")
    rows, peak_rows, rot_rows, psd_panels, heat_panels = [], [], [], [], []
    psd_of: dict[str, dict] = {}
    for kind, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        if src[kind] is None:
            s["notes"].append(f"no {kind} data (sensor_combined / sensor_{kind}): no {kind} spectrum")
            continue
        topic, _, t, fs = src[kind]
        if topic not in psd_of:  # gyro and accel of sensor_combined: one pass over its windows
            both = [k for k in ("gyro", "accel") if src[k] is not None and src[k][0] == topic]
            res = segment_psd(t, [x for k in both for x in src[k][1]], fs)
            for j, k in enumerate(both):
                psd_of.setdefault(topic, {})[k] = None if res is None else (res[0], res[1], res[2][3 * j:3 * j + 3], res[3])
        res = psd_of[topic][kind]
        nums[f"{kind}_topic"] = topic
        nums[f"{kind}_rate_hz"] = finite(fs)
        nums[f"{kind}_nyquist_hz"] = finite(fs / 2)
        if res is None:
            s["notes"].append(f"{topic}: fewer than {NPER} samples, no {kind} spectrum")
            continue
        f, t_mid, p, ok = res
        df = float(f[1] - f[0])
        nums[f"{kind}_bin_hz"] = finite(df)
        m, which = _window_mask(d, t_mid, 0.5 * NPER / fs, ok)
        nums[f"{kind}_windows"] = int(m.sum())
        s["notes"].append(f"{kind}: {topic} at {fs:.0f} Hz (Nyquist {fs / 2:.0f} Hz, bins of {df:.2f} Hz), "
                          f"{int(m.sum())} windows of {NPER} samples, {which}")
        if fs < 100:
            s["notes"].append(f"{topic} logged at {fs:.0f} Hz: spectra only up to {fs / 2:.0f} Hz"
                              + (f", below the control band ({band:g} Hz): no peaks" if fs / 2 <= band else "")
                              + " (for the rotor frequencies log the raw IMU: SDLOG_PROFILE bit 8 gyro FIFO, "
                              "bit 9 accel FIFO)")
        if not m.any():
            s["notes"].append(f"{topic}: no window without a logging gap: no {kind} spectrum")
            continue
        mean = p[:, m, :].mean(axis=1)  # (3, bins)
        inb = f >= band
        ser = []
        for i, ax in enumerate(AXES):
            pk = find_peaks(f, mean[i], band, 1)
            rms_band = float(np.sqrt(np.sum(mean[i, inb]) * df))
            if pk:
                k = pk[0]
                rows.append([kind, ax, float(f[k]), float(mean[i, k]), rms_band, unit])
                nums[f"{kind}_{ax}_peak_hz"] = finite(float(f[k]))
            nums[f"{kind}_{ax}_rms_above_band"] = finite(rms_band)
            ser.append(series(ax, f, np.log10(np.maximum(mean[i], 1e-14))))
        total = mean.sum(axis=0)
        lo, hi = float(np.log10(max(total[inb].min(initial=np.inf), 1e-14))), float(np.log10(max(total.max(), 1e-14)))
        ser.append(series(f"band edge {band:g} Hz", [band, band], [lo - 1.0, hi], style="--"))
        psd_panels.append({"ylabel": f"{kind}: log10 PSD", "series": ser})
        rot = None if isinstance(rotors, str) else _rotor_rows(rotors, fs)
        floor = float(np.median(total[inb])) if inb.any() else 0.0  # the band's noise floor
        for k in find_peaks(f, total, band, 3):
            ratio = float(total[k] / floor) if floor > 0 else (math.inf if total[k] > 0 else 0.0)
            near = (_near(float(f[k]), rot, max(2.0 * df, 1.0)) if ratio >= PEAK_OVER_FLOOR
                    else f"not a peak: under {PEAK_OVER_FLOOR:g}x the band's median")
            peak_rows.append([kind, float(f[k]), float(total[k]), ratio, near])
        if rot is not None:
            for r in rot["rows"]:
                near = [float(f[j]) for j in find_peaks(f, total, band, 5)
                        if abs(f[j] - r[4]) <= r[6] + 2 * df and total[j] >= PEAK_OVER_FLOOR * floor]
                rot_rows.append([kind] + r[:6] + [near[0] if near else None])
        heat_panels.append(_heat_panel(kind, fs, f, t_mid - d.start_s, p.sum(axis=0), ok, band, d,
                                       None if isinstance(rotors, str) else rotors))
    rates = [nums[f"{k}_rate_hz"] for k in ("gyro", "accel") if nums.get(f"{k}_rate_hz")]
    if rates:  # the slower source's (both are sensor_combined's unless the IMU is logged at a high rate)
        nums["sample_rate_hz"], nums["nyquist_hz"] = min(rates), finite(min(rates) / 2)
    s["tables"].append(table(f"Strongest peak per axis at >= {band:g} Hz (spectrum in the air)",
                             ["sensor", "axis", "peak [Hz]", "PSD at peak", "RMS at >= band", "unit"], rows))
    s["tables"].append(table(f"Peaks of the x+y+z spectrum at >= {band:g} Hz, against the rotor lines",
                             ["sensor", "peak [Hz]", "PSD (x+y+z)", "x band median", "nearest rotor line"], peak_rows))
    if rot_rows:
        s["tables"].append(table("Rotor frequencies in the air (actuator_motors and the vehicle file's rotor model)",
                                 ["sensor", "rotor", "median [rev/s = Hz]", "5 % [Hz]", "95 % [Hz]",
                                  "seen at [Hz] (aliased)", "2x seen at [Hz]", "peak within the spread [Hz]"],
                                 rot_rows))
        first = rot_rows[0]
        nums["rotor_hz_median"] = finite(float(np.median([r[2] for r in rot_rows if r[0] == first[0]])))
    if psd_panels:
        s["figures"].append(figure("vibration", "Gyro [(rad/s)^2/Hz] and accelerometer [(m/s^2)^2/Hz] spectra, "
                                   "mean over the windows in the air", "frequency [Hz]", psd_panels))
    if heat_panels:
        s["figures"].append(figure("vibration_spectrogram", "Spectrogram over the flight (x+y+z PSD, dB; colour "
                                   f"scale over >= {band:g} Hz)", "t [s]", heat_panels, kind="heatmap"))
    return s


def _rotor_rows(rotors: tuple[np.ndarray, np.ndarray, np.ndarray], fs: float) -> dict | None:
    """Per rotor: [name, median, p5, p95, aliased median, aliased 2x, tolerance] in the air."""
    t, hz, air = rotors
    if air.sum() < 3:
        return None
    rows = []
    for i, (med, p5, p95) in enumerate(np.percentile(hz[air], [50, 5, 95], axis=0).T.tolist()):
        rows.append([f"rotor {i + 1}", med, p5, p95, float(fold(med, fs)), float(fold(2 * med, fs)), 0.5 * (p95 - p5)])
    return {"rows": rows, "fs": fs}


def _near(f_peak: float, rot: dict | None, tol_hz: float) -> str:
    """The rotor line (1x or 2x, aliased) nearest to a peak, if within its spread plus ``tol_hz``."""
    if rot is None:
        return "-"
    best = None
    for name, med, _, _, a1, a2, spread in rot["rows"]:
        for mult, fa in ((1, a1), (2, a2)):
            dist = abs(f_peak - fa)
            if dist <= spread * mult + tol_hz and (best is None or dist < best[0]):
                alias = "" if abs(fa - mult * med) < 1e-6 else f", seen at {fa:.1f} Hz"
                best = (dist, f"{mult}x {name} ({mult * med:.1f} Hz{alias})")
    return best[1] if best else "none within the rotor spread"


def _heat_panel(kind: str, fs: float, f: np.ndarray, t_mid: np.ndarray, p: np.ndarray, ok: np.ndarray, band: float,
                d: ULogData, rotors) -> dict:
    """The spectrogram panel: windows averaged into COLUMNS time bins, 10 log10 PSD quantised to 0-254 over
    the range of the bins at >= band (the flight's own low frequencies saturate the scale); at most COLUMNS
    columns, none narrower than the spacing of the windows (an empty column is a logging gap)."""
    hop = float(np.median(np.diff(t_mid))) if len(t_mid) > 1 else 1.0
    t0, t1 = float(t_mid[0]) - hop / 2, float(t_mid[-1]) + hop / 2
    ncol = int(min(COLUMNS, max(1, round((t1 - t0) / max(hop, 1e-9)))))  # none narrower than the windows' spacing
    edges = np.linspace(t0, t1, ncol + 1)
    col = np.clip(np.searchsorted(edges, t_mid, side="right") - 1, 0, ncol - 1)
    acc = np.zeros((ncol, p.shape[1]))
    cnt = np.zeros(ncol)
    c_ok = col[ok]  # non-decreasing: the windows are in time order
    if len(c_ok):
        first = np.flatnonzero(np.r_[True, np.diff(c_ok) > 0])
        acc[c_ok[first]] = np.add.reduceat(p[ok], first, axis=0)
        cnt[c_ok[first]] = np.diff(np.r_[first, len(c_ok)])
    with np.errstate(divide="ignore", invalid="ignore"):
        db = 10.0 * np.log10(np.maximum(acc / cnt[:, None], 1e-20))
    db[cnt == 0] = np.nan
    inb = f >= band
    ref = db[:, inb] if inb.any() else db
    fin = ref[np.isfinite(ref)]
    zmin, zmax = (float(np.percentile(fin, 2)), float(fin.max())) if len(fin) else (0.0, 1.0)
    if not zmax > zmin:
        zmax = zmin + 1.0
    q = np.where(np.isfinite(db), np.clip(np.round(TOP_LEVEL * (db - zmin) / (zmax - zmin)), 0, TOP_LEVEL), NO_DATA)
    lines = []
    if rotors is not None:  # the mean rotor frequency in the air over each column's time span
        tr, hz, air = rotors
        c = np.searchsorted(edges, tr[air] - d.start_s, side="right") - 1
        inside = (c >= 0) & (c < ncol)
        n_c = np.bincount(c[inside], minlength=ncol)
        with np.errstate(invalid="ignore"):
            mean = np.bincount(c[inside], weights=hz[air].mean(axis=1)[inside], minlength=ncol) / n_c
        mean[n_c == 0] = np.nan
        mid = 0.5 * (edges[:-1] + edges[1:])
        for k, name in ((1, "rotor frequency (mean of 3)"), (2, "2x rotor frequency")):
            lines.append(series(name + (" aliased" if k * np.nanmax(mean, initial=0) > fs / 2 else ""), mid,
                                fold(k * mean, fs)))
    df = float(f[1] - f[0])
    return {"ylabel": f"{kind} frequency [Hz]", "x0": t0, "x1": t1, "y0": float(f[0]) - df / 2,
            "y1": float(f[-1]) + df / 2, "z": encode_grid(q.T), "shape": [int(q.shape[1]), int(q.shape[0])],
            "zmin": round(zmin, 2), "zmax": round(zmax, 2), "zlabel": "dB", "lines": lines,
            "hlines": [[band, f"{band:g} Hz"]]}


def metrics(d: ULogData, limits: dict) -> tuple[dict, list[dict]]:
    """PX4's vibration metrics per vehicle_imu_status instance, and the accelerometer check (``limits``: the
    [vibration] table of thresholds.toml)."""
    warn, fail = float(limits["accel_metric_warn_m_s2"]), float(limits["accel_metric_fail_m_s2"])
    names = sorted((k for k in d.topics if k == "vehicle_imu_status" or
                    (k.startswith("vehicle_imu_status_") and k.rsplit("_", 1)[1].isdigit())),
                   key=lambda k: 0 if k == "vehicle_imu_status" else int(k.rsplit("_", 1)[1]))
    names = [k for k in names if has(d, k, "accel_vibration_metric")]
    if not names:
        return missing("vibration_metrics", "PX4 vibration metrics (vehicle_imu_status)", ["vehicle_imu_status"],
                       "PX4 >= v1.12 logs it with the default SDLOG_PROFILE"), []
    s = section("vibration_metrics", "PX4 vibration metrics (vehicle_imu_status)")
    rows, acc_ser, gyr_ser = [], [], []
    worst = None  # (p95, instance, t of the first sample over the fail limit)
    for k in names:
        tp = d.topics[k]
        t = np.asarray(tp["t_s"], dtype=float)
        inst = 0 if k == "vehicle_imu_status" else int(k.rsplit("_", 1)[1])
        sel, which = airborne_at(d, t), "in the air"
        if not has(d, "vehicle_status", "arming_state"):
            sel, which = np.ones(len(t), dtype=bool), "whole log (no vehicle_status)"
        if sel.sum() < 3:
            sel, which = armed_at(d, t), "armed"
        if sel.sum() < 3:
            sel, which = np.ones(len(t), dtype=bool), "whole log"
        a = np.asarray(tp["accel_vibration_metric"], dtype=float)
        g = np.asarray(tp["gyro_vibration_metric"], dtype=float) if "gyro_vibration_metric" in tp else np.full(len(t), np.nan)
        av, gv = a[sel & np.isfinite(a)], g[sel & np.isfinite(g)]
        st = [float(np.median(av)), float(np.percentile(av, 95)), float(av.max())] if len(av) else [None] * 3
        sg = [float(np.median(gv)), float(np.percentile(gv, 95)), float(gv.max())] if len(gv) else [None] * 3
        clip = None
        if all(f"accel_clipping[{i}]" in tp for i in range(3)):
            c = np.sum([np.asarray(tp[f"accel_clipping[{i}]"], dtype=float) for i in range(3)], axis=0)
            clip = float(c[-1] - c[0]) if len(c) else None
        dev = int(np.asarray(tp["accel_device_id"])[0]) if "accel_device_id" in tp else None
        rows.append([inst, dev, which] + st + sg + [clip])
        acc_ser.append(series(f"accel {inst}", t - d.start_s, a))
        gyr_ser.append(series(f"gyro {inst}", t - d.start_s, g))
        if st[1] is not None and (worst is None or st[1] > worst[0]):
            over = np.flatnonzero(sel & (a > fail))
            worst = (st[1], inst, float(t[over[0]] - d.start_s) if len(over) else None, st[2], sg[1])
    t_all = [x for sr in acc_ser for x in sr["x"] if x is not None]
    x0, x1 = (min(t_all), max(t_all)) if t_all else (0.0, 1.0)
    acc_ser.append(series(f"orange band {warn:g}", [x0, x1], [warn, warn], style="--"))
    acc_ser.append(series(f"red band {fail:g}", [x0, x1], [fail, fail], style="--"))
    s["tables"].append(table("Vibration metrics per IMU (PX4 sensors/vehicle_imu: filtered norm of the change between "
                             "successive samples)",
                             ["instance", "accel device id", "samples", "accel median [m/s^2]", "accel 95 % [m/s^2]",
                              "accel max [m/s^2]", "gyro median [rad/s]", "gyro 95 % [rad/s]", "gyro max [rad/s]",
                              "accel clipping (count in the log)"], rows))
    s["figures"].append(figure("vibration_metrics", "PX4 vibration metrics (vehicle_imu_status)", "t [s]",
                               [{"ylabel": "accel vibration [m/s^2]", "series": acc_ser},
                                {"ylabel": "gyro vibration [rad/s]", "series": gyr_ser}]))
    s["notes"].append(f"accelerometer: Flight Review's bands green < {warn:g}, orange {warn:g}-{fail:g}, red > {fail:g} "
                      "m/s^2; the check takes the 95th percentile in the air of the worst IMU (orange: a warning, "
                      "red: a failed check)")
    s["notes"].append("gyro: no limit (neither Flight Review nor PX4's docs give one; PX4's land detector counts "
                      "0.02 rad/s as moving: an at-rest test, not a flight limit)")
    checks: list[dict] = []
    if worst is not None:
        p95, inst, t_over, amax, g95 = worst
        s["numbers"].update({"accel_vibration_p95_m_s2": finite(p95), "accel_vibration_max_m_s2": finite(amax),
                             "gyro_vibration_p95_rad_s": finite(g95) if g95 is not None else None,
                             "worst_imu_instance": inst})
        c = {"name": "accel vibration metric (95 % in the air)", "value": float(p95), "limit": fail,
             "passed": bool(p95 <= fail), "what": "m/s^2", "kind": "vibration", "t_s": t_over if p95 > fail else None,
             "detail": f"vehicle_imu_status instance {inst}; Flight Review red band > {fail:g} m/s^2"}
        if warn < p95 <= fail:
            c["warning"] = f"in Flight Review's orange band ({warn:g}-{fail:g} m/s^2)"
            c["detail"] += f"; warning: {c['warning']}"
        checks.append(c)
        s["numbers"]["accel_vibration_band"] = ("red" if p95 > fail else "orange" if p95 > warn else "green")
    return s, checks
