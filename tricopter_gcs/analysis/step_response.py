"""The rate loop's step response estimated from the flight, by the method of PX4 Flight Review's PID analysis
(``app/plot_app/pid_analysis.py`` there, after Plasmatree's PID-Analyzer): per axis, the rate set-point
(``vehicle_rates_setpoint``) and the measured rate (``vehicle_angular_velocity``) on one uniform time grid,
cut into overlapping 1 s frames (16 per frame length), each Hann-windowed; in each frame the impulse
response is the Wiener deconvolution of the measured rate by the set-point (signal-to-noise 10 up to
25 Hz, falling off above as a Gaussian-smoothed edge), its running sum the frame's step response (0.5 s);
the frames whose set-point peaks between 20 and 500 deg/s are averaged by the mode of their histogram
(Flight Review's ``weighted_mode_avr``: a 2-D histogram of response against time, smoothed along the
response, the squared density as weights). Units as Flight Review (deg/s), so that its regularisation means
the same; the response itself is dimensionless (1 = the set-point).

Written here from the method (no code of Flight Review's). Pure numpy; no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FRAME_S", "RESPONSE_S", "CUTOFF_HZ", "SUPERPOSITION", "MIN_INPUT_DEG_S", "MAX_INPUT_DEG_S",
           "MAX_FRAMES", "RateStepResponse", "estimate", "step_metrics"]

FRAME_S = 1.0  # length of a frame (s)
RESPONSE_S = 0.5  # length of the step response (s)
CUTOFF_HZ = 25.0  # what counts as input; above it the deconvolution is regularised away
SUPERPOSITION = 16  # frames per frame length (their overlap)
MIN_INPUT_DEG_S = 20.0  # a frame whose set-point never reaches this is noise (Flight Review's "too low")
MAX_INPUT_DEG_S = 500.0  # Flight Review's "high input" threshold: such frames are averaged apart (not shown)
SNR = 10.0  # the Wiener filter's signal-to-noise ratio below the cut-off
#: at most this many frames are deconvolved (evenly spread): keeps a long log's cost bounded; a shorter
#: shift than Flight Review's only adds nearly identical frames
MAX_FRAMES = 3000
_VRANGE = (-1.5, 3.5)  # histogram range of the response (Flight Review's)
_VBINS = 1000
_SMOOTH_BINS = 7  # Gaussian smoothing of the histogram along the response (bins)


@dataclass
class RateStepResponse:
    """One axis' estimate: ``t`` (s from the step), ``step`` (the mode average), ``mean`` and ``std`` over the
    frames used, ``frames`` used of ``frames_total``."""

    axis: str
    t: np.ndarray
    step: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    frames: int
    frames_total: int
    rate_hz: float


def step_metrics(t: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Rise time (10-90 % of the final value), delay (to 50 %), overshoot (% of the final value), the final
    value (mean over the last 40 %) and the peak: Flight Review's metrics of a step response. NaN where the
    response never gets to the level (a final value under 0.1: no response)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    final = float(np.mean(y[t >= 0.6 * t[-1]]))
    out = {"final": final, "peak": float(np.max(y)), "rise_s": math.nan, "delay_s": math.nan,
           "overshoot_pct": math.nan}
    if final > 0.1:
        def cross(level: float) -> float:
            k = np.flatnonzero(y >= level * final)
            if not len(k):
                return math.nan
            i = int(k[0])
            if i == 0:
                return float(t[0])
            # linear interpolation between the samples either side of the crossing
            y0, y1 = y[i - 1], y[i]
            return float(t[i - 1] + (level * final - y0) / (y1 - y0) * (t[i] - t[i - 1]))

        out["rise_s"] = cross(0.9) - cross(0.1)
        out["delay_s"] = cross(0.5)
        out["overshoot_pct"] = max(0.0, (float(np.max(y)) - final) / final * 100.0)
    return out


def _snr(freq: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Signal-to-noise of the Wiener filter: SNR below the cut-off, ~0 above, the edge a step smoothed by a
    Gaussian of a sixth of the pass band's two-sided width (cutoff/3 in Hz), as Flight Review smooths it."""
    sigma = cutoff_hz / 3.0
    edge = np.array([0.5 * (1.0 + math.erf((f - cutoff_hz) / (sigma * math.sqrt(2.0)))) for f in freq])
    edge = (edge - edge.min()) / max(edge.max() - edge.min(), 1e-12)
    return SNR * (1.0 - edge + 1e-9)


def _frames(x: np.ndarray, starts: np.ndarray, n: int) -> np.ndarray:
    idx = starts[:, None] + np.arange(n)[None, :]
    return x[idx]


def _mode_average(resp: np.ndarray) -> np.ndarray:
    """The most common response at each time: Flight Review's histogram mode (see the module text)."""
    lo, hi = _VRANGE
    nf, nt = resp.shape
    b = np.clip(((resp - lo) / (hi - lo) * _VBINS).astype(np.int64), 0, _VBINS - 1)
    inside = (resp >= lo) & (resp <= hi)
    cols = np.broadcast_to(np.arange(nt)[None, :], resp.shape)
    hist = np.bincount((cols[inside] * _VBINS + b[inside]).ravel(), minlength=nt * _VBINS).reshape(nt, _VBINS).astype(float)
    k = np.arange(-4 * _SMOOTH_BINS, 4 * _SMOOTH_BINS + 1)
    kern = np.exp(-0.5 * (k / _SMOOTH_BINS) ** 2)
    kern /= kern.sum()
    sm = np.array([np.convolve(h, kern, mode="same") for h in hist])
    peak = sm.max(axis=1, keepdims=True)
    sm = np.divide(sm, peak, out=np.zeros_like(sm), where=peak > 0)
    centres = lo + (np.arange(_VBINS) + 0.5) * (hi - lo) / _VBINS
    w = sm * sm
    tot = w.sum(axis=1)
    return np.divide(w @ centres, tot, out=np.zeros(nt), where=tot > 0)


def _prepare(t_sp: np.ndarray, t_meas: np.ndarray, use: np.ndarray | None) -> dict | None:
    """What the axes share: the uniform grid (the measured rate's median interval), the set-point's and the
    measurement's sample index at each grid point, and the grid points a frame may hold (``use``, and no
    logging gap of more than 3 intervals)."""
    t_meas = np.asarray(t_meas, dtype=float)
    t_sp = np.asarray(t_sp, dtype=float)
    if len(t_meas) < 10 or len(t_sp) < 10:
        return None
    dt = float(np.median(np.diff(t_meas)))
    if not dt > 0:
        return None
    grid = np.arange(t_meas[0], t_meas[-1], dt)
    if len(grid) < int(round(FRAME_S / dt)) + 1:
        return None
    ks = np.searchsorted(t_sp, grid, side="right") - 1
    km = np.clip(np.searchsorted(t_meas, grid, side="right") - 1, 0, len(t_meas) - 1)
    gap = np.append(np.diff(t_meas) > 3 * dt, False)
    ok = (ks >= 0) & ~(gap[km] & (grid > t_meas[km]))
    if use is not None:
        ok &= np.asarray(use, dtype=bool)[km]
    return {"dt": dt, "grid": grid, "ks": np.clip(ks, 0, None), "ok": ok, "t_meas": t_meas}


def estimate(axis: str, t_sp: np.ndarray, sp_rad_s: np.ndarray, t_meas: np.ndarray, meas_rad_s: np.ndarray,
             use: np.ndarray | None = None, prep: dict | None = None) -> RateStepResponse | None:
    """The step response of one axis from the rate set-point (held between its samples) and the measured rate
    (interpolated), on the measured rate's median sample interval; ``use`` (on ``t_meas``) marks the samples a
    frame may contain (e.g. airborne); ``prep``: :func:`_prepare`'s result for these times, shared by the axes.
    None when no frame has enough input."""
    prep = prep or _prepare(t_sp, t_meas, use)
    if prep is None:
        return None
    dt, grid = prep["dt"], prep["grid"]
    meas = np.asarray(meas_rad_s, dtype=float)
    sp = np.asarray(sp_rad_s, dtype=float)
    n_frame = int(round(FRAME_S / dt))
    n_resp = int(round(RESPONSE_S / dt))
    y = np.interp(grid, prep["t_meas"], meas)
    u = sp[prep["ks"]]
    ok = prep["ok"] & np.isfinite(u) & np.isfinite(y)
    u = np.degrees(np.where(ok, u, 0.0))
    y = np.degrees(np.where(ok, y, 0.0))
    shift = max(1, n_frame // SUPERPOSITION)
    starts = np.arange(0, len(grid) - n_frame, shift)
    total = len(starts)
    if not total:
        return None
    bad = np.concatenate([[0], np.cumsum(~ok)])
    starts = starts[bad[starts + n_frame] - bad[starts] == 0]  # frames wholly inside the usable data
    peak_in = np.lib.stride_tricks.sliding_window_view(np.abs(u), n_frame)[starts].max(axis=1) if len(starts) \
        else np.zeros(0)
    starts = starts[(peak_in > MIN_INPUT_DEG_S) & (peak_in <= MAX_INPUT_DEG_S)]
    if not len(starts):
        return None
    if len(starts) > MAX_FRAMES:
        starts = starts[np.linspace(0, len(starts) - 1, MAX_FRAMES).astype(int)]
    win = np.hanning(n_frame)
    n_fft = 1 << int(math.ceil(math.log2(2 * n_frame)))  # zero padding: no wrap-around of the response
    fu = np.fft.rfft(_frames(u, starts, n_frame) * win, n_fft, axis=1)
    fy = np.fft.rfft(_frames(y, starts, n_frame) * win, n_fft, axis=1)
    freq = np.fft.rfftfreq(n_fft, dt)
    sn = _snr(freq, min(CUTOFF_HZ, 0.8 / (2 * dt)))
    h = np.fft.irfft(fy * np.conj(fu) / (fu * np.conj(fu) + 1.0 / sn), n_fft, axis=1)[:, :n_resp]
    resp = np.cumsum(h, axis=1)
    return RateStepResponse(axis, np.arange(n_resp) * dt, _mode_average(resp), resp.mean(axis=0), resp.std(axis=0),
                            len(starts), total, 1.0 / dt)


_AXES = (("roll", "roll", "xyz[0]"), ("pitch", "pitch", "xyz[1]"), ("yaw", "yaw", "xyz[2]"))


def rate_response_section(d, v=None) -> dict:
    """The report section: per axis the estimate (Flight Review's mode average, and the plain mean with its
    spread), its rise time, delay, overshoot and final value, while airborne (armed and not landed); beside it
    the model's rate step (:func:`model_rate_steps`) where the log is a PX4 tricopter and ``v`` is given."""
    from tricopter_gcs.analysis.base import airborne_at, finite, has, missing, section, series, table

    title = "Rate-loop step response (Flight Review's estimate)"
    if has(d, "vehicle_angular_velocity", "xyz[0]"):
        av, keys = d.topics["vehicle_angular_velocity"], ("xyz[0]", "xyz[1]", "xyz[2]")
    elif has(d, "sensor_combined", "gyro_rad[0]"):  # logs before vehicle_angular_velocity (PX4 < v1.11)
        av, keys = d.topics["sensor_combined"], ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]")
    else:
        av, keys = None, ()
    if av is None or not has(d, "vehicle_rates_setpoint", "roll", "pitch", "yaw"):
        return missing("rate_response", title, ["vehicle_rates_setpoint", "vehicle_angular_velocity"])
    s = section("rate_response", title)
    rs = d.topics["vehicle_rates_setpoint"]
    tm = np.asarray(av["timestamp_sample"], dtype=float) * 1e-6 if "timestamp_sample" in av else av["t_s"]
    order = np.argsort(tm, kind="stable")
    tm = tm[order]
    air = airborne_at(d, tm)
    prep = _prepare(rs["t_s"], tm, air)
    model = model_rate_steps(d, v) if v is not None else None
    rows, panels = [], []
    for (name, sp_key, _), m_key in zip(_AXES, keys):
        r = estimate(name, rs["t_s"], np.asarray(rs[sp_key], dtype=float), tm,
                     np.asarray(av[m_key], dtype=float)[order], air, prep)
        mm = step_metrics(*model[1][name]) if model else {}
        if mm:
            for k in ("rise_s", "delay_s", "overshoot_pct"):
                s["numbers"][f"{name}_model_{k}"] = finite(mm[k])
        model_cols = [mm.get("rise_s", math.nan) * 1e3, mm.get("overshoot_pct")] if mm else [None, None]
        if r is None:
            rows.append([name, 0, None, None, None, None] + model_cols)
            continue
        m = step_metrics(r.t, r.step)
        for k in ("rise_s", "delay_s", "overshoot_pct", "final"):
            s["numbers"][f"{name}_{k}"] = finite(m[k])
        s["numbers"][f"{name}_frames"] = r.frames
        rows.append([name, r.frames, m["rise_s"] * 1e3, m["delay_s"] * 1e3, m["overshoot_pct"], m["final"]] + model_cols)
        panels.append({"ylabel": f"{name} rate response", "series": [
            series("estimate (mode of the frames)", r.t * 1e3, r.step),
            series("mean of the frames", r.t * 1e3, r.mean, style="--"),
            series("mean +- std", np.concatenate([r.t, r.t[::-1]]) * 1e3,
                   np.concatenate([r.mean + r.std, (r.mean - r.std)[::-1]]), style=":"),
        ] + ([series("model", model[1][name][0] * 1e3, model[1][name][1], style="-.")] if model else [])})
    s["tables"].append(table("Rate-loop step response per axis (rise 10-90 %, delay to 50 %, overshoot and "
                             "final value of the estimate)",
                             ["axis", "frames", "rise [ms]", "delay [ms]", "overshoot [%]", "final", "model rise [ms]",
                              "model overshoot [%]"], rows))
    s["notes"].append(model[0] if model else "no model rate step for this log (needs a PX4 single-tilt tricopter's "
                      "MC_* and CA_* parameters; the reference vehicle flies the paper's cascade)")
    if not panels:
        s["available"] = False
        s["reason"] = (f"no {FRAME_S:g} s stretch in the air whose rate set-point reaches {MIN_INPUT_DEG_S:g} deg/s "
                       f"(and stays under {MAX_INPUT_DEG_S:g}): the flight has too little rate excitation to "
                       "estimate a response (stick inputs or steps on each axis)")
        return s
    from tricopter_gcs.analysis.base import figure

    s["figures"].append(figure("rate_response", "Rate-loop step response estimated from the flight (1 = the set-point)",
                               "t from the step [ms]", panels))
    s["notes"].append(f"PX4 Flight Review's method: Wiener deconvolution of the measured rate (vehicle_angular_velocity; "
                      f"sensor_combined's gyro in older logs) by the rate set-point (vehicle_rates_setpoint) over {FRAME_S:g} s Hann-windowed frames "
                      f"({SUPERPOSITION} per frame length), input up to {CUTOFF_HZ:g} Hz, frames whose set-point "
                      f"peaks between {MIN_INPUT_DEG_S:g} and {MAX_INPUT_DEG_S:g} deg/s averaged by their histogram's "
                      "mode. On a known first-order lag it reads the rise time about 18 % short and the final value "
                      "about 7 % low (docs/report-parity.md): compare logs with each other, not with a model's "
                      "exact step.")
    return s


def model_rate_steps(d, v, dt: float = 0.001, ctrl_every: int = 4) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]] | None:
    """The model's rate-loop step per axis: PX4's rate controller (sim.px4_structure's: P on the error, I, D on
    the filtered gyro derivative, the yaw torque low-pass; gains K x P/I/D) with the log's MC_* parameters,
    every ``ctrl_every`` physics steps, on the vehicle file's plant linearised at hover (PX4's allocation of
    the log's CA_* geometry, each actuator behind its lag: the motors' time constant, the tilt servo's).
    None for a log without PX4's parameters or geometry (the reference vehicle's paper cascade has no PX4
    rate loop)."""
    from tricopter_gcs.analysis.flight_data import REFERENCE_VEHICLE_SW

    params = d.initial_parameters
    if REFERENCE_VEHICLE_SW in str(d.info.get("ver_sw", "")) or not all(
            k in params for k in ("MC_ROLLRATE_P", "CA_ROTOR_COUNT", "CA_SV_TL_COUNT")):
        return None
    try:
        from tricopter_gcs.model.dynamics import wrench
        from tricopter_gcs.model.vehicle import P
        from tricopter_gcs.px4.allocation import build_mix, geometry_from_params, thrust_to_motor_command
        from tricopter_gcs.px4.metadata import param_table
        from tricopter_gcs.sim import px4_structure as ps

        mix = build_mix(geometry_from_params(params))
        fp = ps.flight_params(dict(params), mix, {k: m.default for k, m in param_table("1.16").items()})
    except Exception:  # noqa: BLE001 - a geometry the PX4 model does not cover
        return None
    if fp.mix.shape[0] != 4:  # three motors and one tilt servo
        return None
    p = v.to_array()
    k = fp.k

    def torques(act: np.ndarray) -> np.ndarray:
        w = [thrust_to_motor_command(float(np.clip(act[j], 0.0, 1.0)), k[ps.K_THR_MDL]) * p[P.OMEGA_MAX] for j in range(3)]
        alpha = fp.tilt_min_rad + (fp.tilt_max_rad - fp.tilt_min_rad) * (float(np.clip(act[3], -1.0, 1.0)) + 1.0) / 2.0
        return np.asarray(wrench(w[0], w[1], w[2], alpha, p))

    # hover: the collective thrust set-point whose thrust carries the weight
    lo, hi = -1.0, 0.0
    for _ in range(50):
        c5 = 0.5 * (lo + hi)
        if -torques(fp.offsets + fp.mix[:, 5] * c5)[2] > v.mass_kg * p[P.G]:
            lo = c5
        else:
            hi = c5
    act0 = fp.offsets + fp.mix[:, 5] * c5
    eps = 1e-4
    dw = np.column_stack([(torques(act0 + eps * e) - torques(act0 - eps * e))[3:6] / (2 * eps) for e in np.eye(4)])
    lags = np.array([p[P.MOTOR_TAU]] * 3 + [p[P.SERVO_TAU]])
    inertia = (p[P.JXX], p[P.JYY], p[P.JZZ])
    dtc = dt * ctrl_every
    a_g = dtc / (dtc + 1.0 / (2.0 * math.pi * k[ps.K_DGYRO_HZ])) if k[ps.K_DGYRO_HZ] > 0 else 1.0
    a_y = dtc / (dtc + 1.0 / (2.0 * math.pi * k[ps.K_YAW_TQ_HZ])) if k[ps.K_YAW_TQ_HZ] > 0 else 1.0
    gains = ((k[ps.K_RP], k[ps.K_RI], k[ps.K_RD]), (k[ps.K_PP], k[ps.K_PI], k[ps.K_PD]), (k[ps.K_YP], k[ps.K_YI], k[ps.K_YD]))
    n = int(round(RESPONSE_S / dt))
    out = {}
    for j, name in enumerate(("roll", "pitch", "yaw")):
        kp, ki, kd = gains[j]
        gain_i = dw[j] * fp.mix[:, j]  # physical torque per normalised torque, through each actuator
        act = np.zeros(4)  # each actuator's lagged share
        rate = prev = acc = integ = tau_f = tau = 0.0
        ys = np.empty(n)
        for i in range(n):
            if i % ctrl_every == 0:
                if i:
                    acc += a_g * ((rate - prev) / dtc - acc)
                prev = rate
                err = 1.0 - rate
                tau = kp * err + integ - kd * acc
                if j == 2:
                    tau_f += a_y * (tau - tau_f)
                    tau = tau_f
                integ += ki * err * dtc
            act += dt / lags * (tau - act)
            rate += dt * float(gain_i @ act) / inertia[j]
            ys[i] = rate
        out[name] = (np.arange(1, n + 1) * dt, ys)
    return ("model: PX4's rate controller (MC_* parameters of the log) on the vehicle file's plant linearised at "
            "hover, motor and tilt-servo lags, PX4's allocation of the log's geometry", out)
