"""Against the model (tricopter flights): the report's sections that compare a flight log with the model:
hover trim (:func:`hover_section`), residuals of the model's specific force and angular acceleration
(:func:`residual_section`), the least-squares identification (:func:`identification`), the tail-servo verdict
(:func:`servo_sanity`) and the step responses (:func:`steps_section`). Each returns a section dict (see
``base``); the numbers come from ``flight_data`` (the log on one time base), ``prediction`` (the model's
specific force and angular acceleration), ``identify`` (the fits) and ``steps`` (step responses).

The model is ``tricopter_gcs.model`` (vehicle file, ``dynamics.wrench``, ``allocation.hover_trim``). No I/O but the reference
vehicle's gain set that ``steps`` loads for its model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tricopter_gcs.analysis import steps
from tricopter_gcs.analysis.base import figure, finite, has, resample, rms, section, series, table
from tricopter_gcs.analysis.flight_data import ANGULAR_MIN_RATE_HZ, FlightData, actuator_rate_hz
from tricopter_gcs.analysis.identify import Verdict, fit_parameters, identifiability
from tricopter_gcs.analysis.prediction import predict
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["hover_section", "residual_section", "Identification", "identification", "servo_sanity", "steps_section"]


def hover_section(fd: FlightData, d: ULogData, v: TricopterParams) -> dict:
    s = section("hover", "Hover trim: measured against the model's hover solution")
    ht = hover_trim(v)
    if fd.hover.sum() < 25:
        s["available"] = False
        s["reason"] = (f"only {int(fd.hover.sum())} steady in-air samples (|rates| < 0.15 rad/s, |v| < 0.15 m/s): "
                       "the log has no hover of at least 0.5 s")
        return s
    h = fd.hover
    tmax = v.kt_n_per_rad2_s2 * v.omega_max_rad_s ** 2
    model_frac = [f / tmax for f in ht.rotor_thrust_n]
    meas_frac = [float(np.median(fd.thrust_frac[h, i])) for i in range(3)]
    alpha_meas = float(np.median(fd.alpha_cmd[h]))
    s_meas = float(np.median(fd.s[h]))
    s_model = fd.omap.servo_command(ht.alpha_rad)
    thrust_meas = sum(meas_frac) * tmax
    rows = [[f"motor {i + 1} thrust / max", meas_frac[i], model_frac[i], meas_frac[i] - model_frac[i]] for i in range(3)]
    rows.append(["tilt alpha [rad]", alpha_meas, ht.alpha_rad, alpha_meas - ht.alpha_rad])
    rows.append(["servo command [-1, 1]", s_meas, s_model, s_meas - s_model])
    rows.append(["total thrust [N] (from the outputs, vehicle file's kt)", thrust_meas, sum(ht.rotor_thrust_n),
                 thrust_meas - sum(ht.rotor_thrust_n)])
    n = s["numbers"]
    n.update({"samples": int(h.sum()), "alpha_meas_rad": finite(alpha_meas), "alpha_model_rad": finite(ht.alpha_rad),
              "alpha_error_rad": finite(alpha_meas - ht.alpha_rad),
              "thrust_error_rel": finite(thrust_meas / sum(ht.rotor_thrust_n) - 1.0),
              "motor_error_max": finite(max(abs(a - b) for a, b in zip(meas_frac, model_frac)))})
    # PX4's normalised hover thrust (collective thrust / CA thrust scale) against the model's
    try:
        from tricopter_gcs.px4.airframe import px4_hover_trim

        trim = px4_hover_trim(v)
        n["thrust_hover_model"] = finite(trim.thrust_hover)
    except Exception as exc:  # noqa: BLE001 - a vehicle file whose hover is beyond its actuators
        trim = None
        s["notes"].append(f"model hover thrust in PX4 units not available: {exc}")
    if has(d, "vehicle_thrust_setpoint", "xyz[2]"):
        ts = d.topics["vehicle_thrust_setpoint"]
        th = -resample(ts["t_s"], ts["xyz[2]"], fd.t)
        n["thrust_setpoint_hover"] = finite(float(np.nanmedian(th[h])))
        rows.append(["PX4 collective thrust set-point (hover)", n["thrust_setpoint_hover"], n.get("thrust_hover_model"), None])
    if has(d, "hover_thrust_estimate", "hover_thrust"):
        he = d.topics["hover_thrust_estimate"]
        val = np.asarray(he["hover_thrust"], dtype=float)
        if "valid" in he and np.any(np.asarray(he["valid"]).astype(bool)):
            val = val[np.asarray(he["valid"]).astype(bool)]
        n["hover_thrust_estimate"] = finite(float(val[-1]))
        rows.append(["PX4 hover_thrust_estimate (last valid)", n["hover_thrust_estimate"], n.get("thrust_hover_model"), None])
    else:
        s["notes"].append("no hover_thrust_estimate topic (PX4's hover-thrust estimator runs in altitude modes, PX4 >= v1.12)")
    if "MPC_THR_HOVER" in d.initial_parameters:
        rows.append(["MPC_THR_HOVER (parameter)", float(d.initial_parameters["MPC_THR_HOVER"]), n.get("thrust_hover_model"), None])
    for r in rows:
        if r[3] is None and r[1] is not None and r[2] is not None:
            r[3] = r[1] - r[2]
    s["tables"].append(table(f"Hover trim over {int(h.sum())} steady samples (medians)", ["quantity", "measured", "model", "difference"], rows))
    return s


def residual_section(fd: FlightData, v: TricopterParams) -> tuple[dict, dict]:
    s = section("residuals", "Residuals: measured minus model (specific force, angular acceleration)")
    m = fd.air
    if m.sum() < 50:
        s["available"] = False
        s["reason"] = f"only {int(m.sum())} in-air samples (armed, not landed, all motors above 5 % thrust)"
        return s, {}
    sf, dom = predict(fd, v)
    r_sf = fd.acc - sf
    r_dom = fd.dgyro - dom
    rows = []
    numbers = s["numbers"]
    for name, r, meas, unit in (("specific force", r_sf, fd.acc, "m/s^2"), ("angular acceleration", r_dom, fd.dgyro, "rad/s^2")):
        for i, ax in enumerate("xyz"):
            e = r[m, i]
            rows.append([name, ax, rms(e), float(np.nanmean(e)), rms(meas[m, i]), unit])
            key = "sf" if name == "specific force" else "dw"
            numbers[f"{key}_{ax}_rms"] = finite(rms(e))
            numbers[f"{key}_{ax}_mean"] = finite(float(np.nanmean(e)))
    numbers["samples"] = int(m.sum())
    rate = actuator_rate_hz(fd)
    numbers["actuator_rate_hz"] = finite(rate)
    if rate < ANGULAR_MIN_RATE_HZ:
        s["notes"].append(f"actuator_motors logged at {rate:.0f} Hz: angular-acceleration residuals are averages over "
                          f"{1000 / rate:.0f} ms and not checked (needs >= 40 Hz)")
    s["tables"].append(table(f"Residual statistics over {int(m.sum())} in-air samples",
                             ["quantity", "axis", "RMS residual", "mean residual", "RMS measured", "unit"], rows))
    tt = fd.t - fd.t[0]
    ma = np.where(m, 1.0, np.nan)
    s["figures"].append(figure("residuals_sf", "Specific force: accelerometer against the model", "t [s] (from the first actuator sample)", [
        {"ylabel": f"f_{ax} [m/s^2]", "series": [series("accelerometer", tt, fd.acc[:, i] * ma), series("model", tt, sf[:, i] * ma, style="--")]}
        for i, ax in enumerate("xyz")]))
    s["figures"].append(figure("residuals_dw", "Angular acceleration: differentiated gyro against the model", "t [s] (from the first actuator sample)", [
        {"ylabel": f"dw_{ax}/dt [rad/s^2]", "series": [series("d gyro / dt", tt, fd.dgyro[:, i] * ma), series("model", tt, dom[:, i] * ma, style="--")]}
        for i, ax in enumerate("xyz")]))
    return s, {"sf": sf, "dom": dom}


@dataclass
class Identification:
    """The identification section and the values it fitted (what :func:`servo_sanity` and ``--fit-vehicle`` use)."""

    section: dict
    fitted: dict[str, tuple[float, float]]  # name -> (value, 1-sigma)
    verdicts: list[Verdict] = field(default_factory=list)  # what --fit-vehicle writes (identify.identifiability)


def identification(fd: FlightData, v: TricopterParams, mass_kg: float | None = None,
                   limits: dict[str, float] | None = None) -> Identification:
    """The fit and (with ``limits``, the thresholds' [identifiability] table) what --fit-vehicle may write."""
    s = section("ident", "Identification: least-squares fit of the parameters that matter for control")
    fit = fit_parameters(fd, v, mass_kg)
    s["numbers"]["actuator_rate_hz"] = finite(fit.rate_hz)
    s["notes"].extend(fit.notes)
    if fit.reason:
        s["available"] = False
        s["reason"] = fit.reason
        return Identification(s, {})
    for k, (val, sd) in fit.fitted.items():
        s["numbers"][k] = finite(val)
        s["numbers"][k + "_sigma"] = finite(sd)
    for k, sd in fit.sigma_statistical.items():
        s["numbers"][k + "_sigma_statistical"] = finite(sd)
    for k, e in fit.excitation.items():
        s["numbers"]["excitation_" + k] = finite(e)
    s["numbers"]["samples"] = fit.samples
    s["tables"].append(table(f"Fitted values over {fit.samples} in-air samples (1-sigma: block jackknife, or the "
                             "white-noise formula corrected for correlated residuals where larger, with the "
                             "estimator's model-error floor in quadrature)",
                             ["parameter", "fitted", "vehicle file", "1-sigma", "unit", "note"], fit.rows))
    s["notes"].append("An accelerometer sees force / mass: the log gives kt/m. kt is stated at the vehicle file's mass "
                      "(or the mass given with --mass-kg); the mass at the file's kt is the other reading of the same number.")
    verdicts = identifiability(fit, limits) if limits is not None else []
    if verdicts:
        s["tables"].append(table("Identifiability: what --fit-vehicle writes (excitation of the axis and 1-sigma / value "
                                 "against the thresholds' [identifiability] limits)",
                                 ["parameter", "written", "excitation", "needed", "unit", "1-sigma / value", "limit",
                                  "reason withheld", "flight that would identify it"],
                                 [[x.name, "yes" if x.written else "no", x.excitation, x.excitation_min, x.unit,
                                   x.sigma_rel, x.sigma_max_rel, x.reason, x.hint] for x in verdicts]))
        s["numbers"]["fit_vehicle_writes"] = [x.name for x in verdicts if x.written]
        s["numbers"]["fit_vehicle_withholds"] = [x.name for x in verdicts if not x.written]
    return Identification(s, fit.fitted, verdicts)


def servo_sanity(ident: Identification, hover: dict, v: TricopterParams, max_alpha_err_rad: float) -> dict:
    s = section("servo", "Tail-servo sanity")
    eff = ident.fitted.get("servo_effectiveness")
    verdict = []
    if eff is None:
        s["available"] = False
        s["reason"] = "no yaw excitation or no identification (see Identification)"
        return s
    e, se = eff
    if e < 0 and abs(e) > 3 * se:
        verdict.append(f"REVERSED: yaw acceleration follows the servo command with the opposite sign (effectiveness {e:+.2f} +- {se:.2f})")
    elif abs(e) < 3 * se:
        verdict.append(f"the servo shows no clear yaw effect (effectiveness {e:+.2f} +- {se:.2f})")
    else:
        verdict.append(f"servo direction correct (effectiveness {e:+.2f} +- {se:.2f})")
    da = hover.get("numbers", {}).get("alpha_error_rad")
    if da is not None:
        if abs(da) > max_alpha_err_rad:
            verdict.append(f"MIS-TRIMMED: hover tilt differs from the model's by {math.degrees(da):+.1f} deg "
                           f"({da:+.3f} rad; limit {max_alpha_err_rad:.3f} rad)")
        else:
            verdict.append(f"trim within {max_alpha_err_rad:.3f} rad of the model's hover tilt ({da:+.3f} rad)")
    s["numbers"]["reversed"] = bool(e < 0 and abs(e) > 3 * se)
    s["numbers"]["mis_trimmed"] = bool(da is not None and abs(da) > max_alpha_err_rad)
    s["notes"].extend(verdict)
    return s



def steps_section(d: ULogData, v: TricopterParams) -> dict:
    s = section("steps", "Step responses (set-point steps the flight made) against the model")
    found = steps.find_steps(d)
    if not found:
        s["available"] = False
        s["reason"] = (f"no set-point step of at least {steps.MIN_POSITION_STEP_M:g} m (position) or "
                       f"{steps.MIN_YAW_STEP_RAD:g} rad (yaw) held for {steps.HOLD_S:g} s: "
                       "the excitation is too small to measure a step response (fly offboard/position steps)")
        return s
    sim = steps.step_model(d, v)
    hold = steps.HOLD_S
    rows = []
    panels = []
    for st in found:
        meas = steps.flight_metrics(st)
        mod = sim(st.axis, st.step, hold, st.ramp_s) if sim is not None else None
        rows.append([st.name, st.t0 - d.start_s, st.ramp_s, meas.rise_s, meas.overshoot_pct, meas.settling_s,
                     mod.rise_s if mod else None, mod.overshoot_pct if mod else None, mod.settling_s if mod else None])
        if len(panels) >= 6:
            continue
        panels.append({"ylabel": f"{st.name} (normalised)", "series": [series("flight", st.t, (st.y - st.y0) / st.step)]
                       + ([series("model", *sim.curve(st.axis, st.step, hold, st.ramp_s), style="--")] if sim else [])})
    s["tables"].append(table("Step responses (rise 10-90 %, overshoot % of the step, 5 % settling)",
                             ["step", "at [s]", "set-point ramp [s]", "rise [s]", "overshoot [%]", "settling [s]", "model rise [s]", "model overshoot [%]", "model settling [s]"], rows))
    s["tables"][-1]["max_rows"] = 2000  # every step on the page, not the first 60/80
    s["numbers"]["steps"] = len(found)
    if any(st.ramp_s > 0 for st in found):
        s["notes"].append("a set-point ramp > 0: the set-point moved to its new value over that time (PX4's slew "
                          "limits); rise and settling are timed from its first move, the model's response to the "
                          "same ramp (its step response averaged over the ramp) likewise")
    s["figures"].append(figure("steps", "Step responses, normalised (0 = start, 1 = set-point)", "t from the step [s]", panels[:6]))
    if sim is None:
        s["notes"].append("model prediction not available for this controller (needs the reference vehicle's gain set or PX4's MC_*/MPC_* parameters)")
    else:
        s["notes"].append(sim.label)
    return s
