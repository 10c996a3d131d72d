"""The tail-servo verdicts (`analysis.model_check.servo_sanity`): "reversed" and "mis-trimmed".

Two levels:
- the decision itself on hand-built inputs (the identification's fitted effectiveness (value, 1-sigma)
  and the hover section's tilt error), at the 3-sigma boundary and the tilt limit, both signs;
- the whole chain on hand-built flight data (`FlightData`, 50 Hz, the paper's vehicle): the yaw
  acceleration made by the model with the servo acting as the model says, reversed (tilt mirrored about
  the hover tilt), or with 3 % of the reversed effect only, plus noise; `identification` fits the
  effectiveness, `hover_section` measures the tilt error, `servo_sanity` gives the verdicts.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tricopter_gcs.analysis import model_check as mc
from tricopter_gcs.analysis.flight_data import FlightData, actuator_rate_hz
from tricopter_gcs.analysis.prediction import predict
from tricopter_gcs.analysis.report import load_thresholds
from tricopter_gcs.analysis.ulog_loader import ULogData
from tricopter_gcs.io import load_vehicle
from tricopter_gcs.model.allocation import hover_trim
from tricopter_gcs.px4.output_map import output_map_from_params

LIMIT = load_thresholds()["hover"]["tilt_error_rad"]  # the limit analyse() passes to servo_sanity
V = load_vehicle()
HT = hover_trim(V)
#: the project's PX4 parameters' tilt map (CA_SV_TL0_*: -90..90 deg, TD 270: PX4 tilt = the model's alpha)
OMAP = output_map_from_params({"CA_SV_TL0_MINA": -90.0, "CA_SV_TL0_MAXA": 90.0, "CA_SV_TL0_TD": 270.0,
                               "THR_MDL_FAC": 1.0})


def _ident(e: float | None, se: float = 0.05) -> mc.Identification:
    fitted = {} if e is None else {"servo_effectiveness": (e, se)}
    return mc.Identification({"numbers": {}}, fitted)


def _hover(da: float | None) -> dict:
    return {"numbers": {} if da is None else {"alpha_error_rad": da}}


def _verdict(s: dict) -> str:
    """The direction note (the first), one of three."""
    first = s["notes"][0]
    for word in ("REVERSED", "no clear yaw effect", "servo direction correct"):
        if word in first:
            return word
    raise AssertionError(first)


# ------------------------------------------------------------------------------------ the decision
@pytest.mark.parametrize("e,se,reversed_,verdict", [
    (-1.0, 0.05, True, "REVERSED"),                     # reversed, 20 sigma
    (1.0, 0.05, False, "servo direction correct"),      # nominal
    (-0.1, 0.05, False, "no clear yaw effect"),         # negative, 2 sigma: not enough
    (0.1, 0.05, False, "no clear yaw effect"),
    (-0.75, 0.25, False, "servo direction correct"),    # exactly 3 sigma (binary-exact): not beyond it
    (math.nextafter(-0.75, -1.0), 0.25, True, "REVERSED"),  # the float just beyond 3 sigma
    (math.nextafter(-0.75, 0.0), 0.25, False, "no clear yaw effect"),
    (0.75, 0.25, False, "servo direction correct"),
    (math.nextafter(0.75, 1.0), 0.25, False, "servo direction correct"),  # positive and significant: never reversed
    (-3.0, 0.0, True, "REVERSED"),
])
def test_reversed_verdict(e, se, reversed_, verdict):
    s = mc.servo_sanity(_ident(e, se), _hover(0.0), V, LIMIT)
    assert s["available"]
    assert s["numbers"]["reversed"] is reversed_
    assert _verdict(s) == verdict
    assert f"{e:+.2f} +- {se:.2f}" in s["notes"][0]


@pytest.mark.parametrize("da,mis", [
    (0.0, False), (LIMIT, False), (-LIMIT, False),                          # at the limit: within
    (math.nextafter(LIMIT, 0.0), False), (-math.nextafter(LIMIT, 0.0), False),
    (math.nextafter(LIMIT, 1.0), True), (-math.nextafter(LIMIT, 1.0), True),  # just beyond, either sign
    (0.2, True), (-0.2, True),
])
def test_mis_trim_verdict_either_sign(da, mis):
    s = mc.servo_sanity(_ident(1.0), _hover(da), V, LIMIT)
    assert s["numbers"]["mis_trimmed"] is mis
    assert s["numbers"]["reversed"] is False
    trim = s["notes"][1]
    assert trim.startswith("MIS-TRIMMED") is mis
    assert trim.startswith("trim within") is (not mis)
    assert f"limit {LIMIT:.3f} rad" in trim or not mis
    assert f"({da:+.3f} rad" in trim


def test_mis_trim_uses_the_limit_it_is_given():
    assert mc.servo_sanity(_ident(1.0), _hover(0.03), V, 0.025)["numbers"]["mis_trimmed"] is True
    assert mc.servo_sanity(_ident(1.0), _hover(-0.03), V, 0.025)["numbers"]["mis_trimmed"] is True
    assert mc.servo_sanity(_ident(1.0), _hover(-0.03), V, 0.04)["numbers"]["mis_trimmed"] is False


def test_no_hover_no_trim_verdict():
    s = mc.servo_sanity(_ident(-1.0), _hover(None), V, LIMIT)
    assert s["numbers"] == {"reversed": True, "mis_trimmed": False}
    assert len(s["notes"]) == 1


def test_no_fitted_effectiveness_no_verdicts():
    s = mc.servo_sanity(_ident(None), _hover(0.2), V, LIMIT)
    assert s["available"] is False and "no yaw excitation" in s["reason"]
    assert "reversed" not in s["numbers"] and "mis_trimmed" not in s["numbers"]


# ------------------------------------------------------------------------------------ the chain
RATE_HZ = 50.0
T_HOLD, T_END = 8.0, 38.0  # steady hover (constant tilt) up to T_HOLD, then tilt and motor excitation


def _flight(k: float, da: float = 0.0, rate_hz: float = RATE_HZ, noise: float = 2.0, seed: int = 1) -> FlightData:
    """Hand-built flight data: the tilt command is the hover tilt + ``da`` and, after T_HOLD, a two-tone
    excitation of 0.05 rad about 0.015 rad above it (so the median over all rows is not the
    hover's); the motors +-1 %. The measured angular acceleration is the model's with the tilt
    acting as hover + da + k (command - hover - da): k = 1 as the model says, -1 reversed; plus white noise
    (rad/s^2). Accelerometer: the model's specific force plus 0.05 m/s^2 noise. Gyro zero (no gyroscopic
    terms)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, T_END, 1.0 / rate_hz)
    n = len(t)
    on = t > T_HOLD
    exc = on * (0.015 + 0.03 * np.sin(2 * np.pi * 0.4 * t) + 0.02 * np.sin(2 * np.pi * 1.3 * t + 1.0))
    trim = HT.alpha_rad + da
    alpha = trim + exc
    mot = on[:, None] * 0.01 * np.column_stack([np.sin(2 * np.pi * 0.7 * t), np.sin(2 * np.pi * 0.9 * t + 2.0),
                                                 np.sin(2 * np.pi * 0.5 * t + 1.0)])
    w = np.array(HT.omega_rad_s)[None, :] * (1.0 + mot)
    s = np.array([OMAP.servo_command(a) for a in alpha])
    z = np.zeros((n, 3))
    air = np.ones(n, dtype=bool)
    fd = FlightData(t, w, w, s, alpha, (w / V.omega_max_rad_s) ** 2, z, z, z.copy(), air, ~on, OMAP, False, V)
    sf, _ = predict(fd, V)
    _, dom = predict(fd, V, alpha=trim + k * exc)
    fd.acc = sf + rng.normal(0.0, 0.05, (n, 3))
    fd.dgyro = dom + rng.normal(0.0, noise, (n, 3))
    return fd


def _chain(fd: FlightData) -> tuple[mc.Identification, dict, dict]:
    d = ULogData(path=Path("synthetic.ulg"), topics={}, initial_parameters={}, changed_parameters=[], info={})
    ident = mc.identification(fd, V)
    hover = mc.hover_section(fd, d, V)
    return ident, hover, mc.servo_sanity(ident, hover, V, LIMIT)


def test_chain_nominal_servo_is_not_reversed():
    ident, hover, s = _chain(_flight(1.0))
    e, se = ident.fitted["servo_effectiveness"]
    assert e == pytest.approx(1.0, abs=0.05) and e > 10 * se
    assert s["numbers"] == {"reversed": False, "mis_trimmed": False}
    assert _verdict(s) == "servo direction correct"


def test_chain_reversed_servo_is_reversed():
    ident, hover, s = _chain(_flight(-1.0))
    e, se = ident.fitted["servo_effectiveness"]
    assert e == pytest.approx(-1.0, abs=0.05) and -e > 10 * se  # clearly beyond 3 sigma
    assert s["numbers"]["reversed"] is True and s["numbers"]["mis_trimmed"] is False
    assert _verdict(s) == "REVERSED"


def test_chain_negative_but_insignificant_is_not_reversed():
    """3 % of the reversed effect in the noise: the fit is negative, between 1 and 3 sigma (2.6 with this
    seed): no verdict of reversal."""
    ident, hover, s = _chain(_flight(-0.03))
    e, se = ident.fitted["servo_effectiveness"]
    assert e < 0 and se < -e < 3 * se, (e, se)
    assert s["numbers"]["reversed"] is False
    assert _verdict(s) == "no clear yaw effect"


@pytest.mark.parametrize("da,mis", [(0.06, True), (-0.06, True), (0.045, False), (-0.045, False)])
def test_chain_mis_trim_either_sign(da, mis):
    """The hover tilt is held ``da`` off the model's hover tilt: the hover section measures it, and beyond
    the limit (0.05 rad) the servo is mis-trimmed whichever way it is off."""
    ident, hover, s = _chain(_flight(1.0, da=da))
    assert hover["available"]
    assert hover["numbers"]["alpha_error_rad"] == pytest.approx(da, abs=1e-9)
    assert s["numbers"]["mis_trimmed"] is mis
    assert s["numbers"]["reversed"] is False
    assert s["notes"][1].startswith("MIS-TRIMMED") is mis


def test_chain_angular_fits_and_servo_verdict_need_40_hz():
    """At 25 Hz the angular fits (servo effectiveness among them) are shown but not used: no servo verdict.
    At 50 Hz the same flight gives one."""
    slow = mc.identification(_flight(-1.0, rate_hz=25.0), V)
    assert actuator_rate_hz(_flight(-1.0, rate_hz=25.0)) == pytest.approx(25.0)
    for k in ("servo_effectiveness", "jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "servo_lag_s", "yaw_torque_bias_nm"):
        assert k not in slow.fitted
    assert "kt_over_m_scale" in slow.fitted
    assert any("not identified (actuators at 25 Hz)" in x for x in slow.section["notes"])
    s = mc.servo_sanity(slow, _hover(0.2), V, LIMIT)
    assert s["available"] is False
    fast = mc.identification(_flight(-1.0, rate_hz=RATE_HZ), V)
    assert {"servo_effectiveness", "jxx_kg_m2", "jyy_kg_m2", "servo_lag_s"} <= set(fast.fitted)
    assert not any("not identified" in x for x in fast.section["notes"])
