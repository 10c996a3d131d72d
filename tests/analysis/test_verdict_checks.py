"""The report's pass/fail checks (`analysis.report._checks`) on hand-built sections: every check on both
sides of its limit and at the limit itself, with negative values where the check is on a magnitude, and
the rule that the angular-acceleration residuals are checked only when the actuators were logged at
>= 40 Hz.

`_checks(sections, thresholds, vehicle, fitted)` is pure: the sections are the dicts the model_check
functions return (only ``available`` and ``numbers`` are read), ``fitted`` maps a name to (value, sigma).
Boundaries use math.nextafter: the closest floats either side of the limit."""
from __future__ import annotations

import math

import pytest

from tricopter_gcs.analysis.report import _checks, load_thresholds

BUILTIN = load_thresholds()
#: every limit different (and exact in binary), so a check reading the wrong key is seen
CUSTOM = {
    "residuals": {"specific_force_rms_m_s2": 0.375, "angular_accel_rms_rad_s2": 4.5},
    "hover": {"tilt_error_rad": 0.03125, "thrust_error_rel": 0.0625, "motor_error": 0.09375},
    "identification": {"kt_over_m_error_rel": 0.125},
}

AXES = "xyz"


def _sections(rate_hz: float | None = 50.0, residuals: bool = True, hover: bool = True, **numbers: float) -> dict:
    """Residual and hover sections whose numbers all pass (zero) unless given in ``numbers``."""
    r = {f"{k}_{ax}_rms": 0.0 for k in ("sf", "dw") for ax in AXES}
    r["actuator_rate_hz"] = rate_hz
    h = {"alpha_error_rad": 0.0, "thrust_error_rel": 0.0, "motor_error_max": 0.0}
    for k, v in numbers.items():
        assert k in r or k in h, k
        (r if k in r else h)[k] = v
    return {"residuals": {"available": residuals, "numbers": r}, "hover": {"available": hover, "numbers": h}}


def _by_name(checks: list[dict]) -> dict[str, dict]:
    names = [c["name"] for c in checks]
    assert len(names) == len(set(names)), names
    return {c["name"]: c for c in checks}


# (check name, section number it reads, thresholds section, key, signed: the value can be negative)
SECTION_CHECKS = (
    [(f"residual specific force {ax} RMS", f"sf_{ax}_rms", "residuals", "specific_force_rms_m_s2", False) for ax in AXES]
    + [(f"residual angular acceleration {ax} RMS", f"dw_{ax}_rms", "residuals", "angular_accel_rms_rad_s2", False)
       for ax in AXES]
    + [("hover tilt error", "alpha_error_rad", "hover", "tilt_error_rad", True),
       ("hover thrust error", "thrust_error_rel", "hover", "thrust_error_rel", True),
       ("hover motor error", "motor_error_max", "hover", "motor_error", False)]
)
KT = "identified kt/m against the vehicle file"
ALL_NAMES = {c[0] for c in SECTION_CHECKS} | {KT}


def _values(limit: float, signed: bool) -> list[tuple[float, bool]]:
    """(value, expected pass): at the limit, the floats just inside and just outside, well inside/outside;
    the same negated for a signed quantity (the check is on |value|)."""
    vals = [(limit, True), (math.nextafter(limit, 0.0), True), (math.nextafter(limit, math.inf), False),
            (0.5 * limit, True), (2.0 * limit, False), (0.0, True)]
    if signed:
        vals += [(-v, ok) for v, ok in vals if v != 0.0]
    return vals


@pytest.mark.parametrize("thr_name,thr", [("builtin", BUILTIN), ("custom", CUSTOM)])
@pytest.mark.parametrize("name,number,sec,key,signed", SECTION_CHECKS, ids=[c[0] for c in SECTION_CHECKS])
def test_section_check_both_sides_and_at_the_limit(thr_name, thr, name, number, sec, key, signed):
    limit = thr[sec][key]
    for value, ok in _values(limit, signed):
        checks = _by_name(_checks(_sections(**{number: value}), thr, None, {}))
        c = checks[name]
        assert (c["value"], c["limit"], c["passed"]) == (value, limit, ok), (thr_name, name, value)
        # the other checks are at zero and pass: only this one can fail
        assert [n for n, x in checks.items() if not x["passed"]] == ([] if ok else [name])


def test_check_records_name_their_unit():
    checks = _by_name(_checks(_sections(), BUILTIN, None, {"kt_over_m_scale": (1.0, 0.01)}))
    assert set(checks) == ALL_NAMES
    units = {n: c["what"] for n, c in checks.items()}
    for ax in AXES:
        assert units[f"residual specific force {ax} RMS"] == "m/s^2"
        assert units[f"residual angular acceleration {ax} RMS"] == "rad/s^2"
    assert (units["hover tilt error"], units["hover thrust error"], units["hover motor error"], units[KT]) == (
        "rad", "relative", "thrust / max", "relative")
    assert all(c["passed"] for c in checks.values())


@pytest.mark.parametrize("thr", [BUILTIN, CUSTOM], ids=["builtin", "custom"])
def test_kt_over_m_check_is_on_the_scale_minus_one(thr):
    """The value is the fitted scale minus 1 (1 = the vehicle file's kt/m): 1 + limit and 1 - limit are
    the two sides. The limit is a relative error; at 1 +- 0.08 exactly the subtraction's rounding decides
    (1.08 - 1.0 = 0.08000000000000007), so the built-in boundary is tested 1e-12 either side."""
    limit = thr["identification"]["kt_over_m_error_rel"]
    cases = [(1.0, True), (1.0 + limit - 1e-12, True), (1.0 + limit + 1e-12, False),
             (1.0 - limit + 1e-12, True), (1.0 - limit - 1e-12, False), (1.0 + 3 * limit, False),
             (1.0 - 3 * limit, False)]
    if limit == 0.125:  # exact in binary: the limit itself passes on both sides
        cases += [(1.125, True), (0.875, True)]
    for scale, ok in cases:
        c = _by_name(_checks(_sections(), thr, None, {"kt_over_m_scale": (scale, 0.01)}))[KT]
        assert c["passed"] is ok, (scale, c)
        assert c["value"] == scale - 1.0 and c["limit"] == limit


def test_no_kt_check_without_a_fit():
    assert KT not in _by_name(_checks(_sections(), BUILTIN, None, {"kt_n_per_rad2_s2": (1e-5, 1e-7)}))


@pytest.mark.parametrize("rate,angular", [
    (50.0, True), (250.0, True), (40.0, True), (math.nextafter(40.0, 0.0), False), (39.0, False), (10.0, False),
    (None, False),
])
def test_angular_residual_checks_only_at_40_hz_and_above(rate, angular):
    """At 50 Hz (PX4's default actuator logging with the high-rate profile, the reference vehicle) the three
    angular-acceleration residuals are checked; below 40 Hz they are averages over too long an interval and
    are not; the specific-force residuals are checked at every rate. A failing angular residual below 40 Hz
    must not fail the report."""
    lim = BUILTIN["residuals"]["angular_accel_rms_rad_s2"]
    checks = _by_name(_checks(_sections(rate, dw_x_rms=2 * lim, dw_y_rms=-2 * lim, dw_z_rms=lim + 1.0),
                              BUILTIN, None, {}))
    dw = {f"residual angular acceleration {ax} RMS" for ax in AXES}
    sf = {f"residual specific force {ax} RMS" for ax in AXES}
    assert sf <= set(checks)
    if angular:
        assert dw <= set(checks)
        assert {n for n, c in checks.items() if not c["passed"]} == dw
    else:
        assert not dw & set(checks)
        assert all(c["passed"] for c in checks.values())


def test_angular_residual_checks_absent_without_a_rate():
    secs = _sections()
    del secs["residuals"]["numbers"]["actuator_rate_hz"]
    names = set(_by_name(_checks(secs, BUILTIN, None, {})))
    assert not any(n.startswith("residual angular") for n in names)
    assert {f"residual specific force {ax} RMS" for ax in AXES} <= names


@pytest.mark.parametrize("bad", [None, math.nan, math.inf, -math.inf])
def test_a_missing_or_non_finite_number_is_not_checked(bad):
    """No number (the section could not compute it): no check, rather than a pass or a fail."""
    lim = BUILTIN["hover"]["tilt_error_rad"]
    checks = _by_name(_checks(_sections(alpha_error_rad=bad, sf_z_rms=bad, thrust_error_rel=2 * lim), BUILTIN, None,
                              {"kt_over_m_scale": (bad if bad is not None else math.nan, 0.01)}))
    assert set(checks) == ALL_NAMES - {"hover tilt error", "residual specific force z RMS", KT}
    assert [n for n, c in checks.items() if not c["passed"]] == ["hover thrust error"]


def test_unavailable_sections_give_no_checks():
    """A section that does not apply gives no checks, even with failing numbers left in it."""
    big = {n: 99.0 for n in ("sf_x_rms", "dw_y_rms", "alpha_error_rad", "thrust_error_rel", "motor_error_max")}
    assert _checks(_sections(residuals=False, hover=False, **big), BUILTIN, None, {}) == []
    only_hover = _by_name(_checks(_sections(residuals=False, **big), BUILTIN, None, {}))
    assert set(only_hover) == {"hover tilt error", "hover thrust error", "hover motor error"}
    assert not any(c["passed"] for c in only_hover.values())
    only_res = _by_name(_checks(_sections(hover=False, **big), BUILTIN, None, {}))
    assert set(only_res) == {c[0] for c in SECTION_CHECKS[:6]}
    assert {n for n, c in only_res.items() if not c["passed"]} == {"residual specific force x RMS",
                                                                   "residual angular acceleration y RMS"}
    assert _checks({}, BUILTIN, None, {}) == []

