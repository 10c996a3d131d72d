"""The shipped identification plan (``plans/identify.toml``) gives every step time to settle, so `hover-test`
on it can pass all its criteria, and excites every axis.

Each step leg is checked against the time the generated configuration's loop needs to bring the step into
the plan's settling band: a P loop of gain kp whose output is clipped at v_max (PX4's position loop:
MPC_XY_P, MPC_XY_VEL_MAX; MPC_Z_P, MPC_Z_VEL_MAX_UP/DN; the yaw loop: MC_YAW_P, MC_YAWRATE_MAX) runs at
v_max until the error is v_max / kp, then decays as exp(-kp t). The inner loops add to that: on the nominal
reference vehicle through `hover-test` the legs settled in up to 1.13 (x, y) and 1.27 (height) times that
estimate (docs/identification.md), so a leg needs FLOWN_MARGIN times the estimate. The 0.8 m legs of the
plan before (3 s each, estimate 4.8 s at 0.15 m/s) ended before the vehicle reached 90 % of them.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from harness.paths import REPO
from tricopter_gcs.flight.plan import load_plan, parse_plan
from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.px4.generate import generate

PLAN = REPO / "tricopter_gcs" / "plans" / "identify.toml"
#: flown settling time / the estimate's, with room: up to 1.13 (x, y), 1.27 (height), 0.83 (yaw)
FLOWN_MARGIN = 1.3


def settle_estimate_s(step: float, band: float, v_max: float, kp: float) -> float:
    """Time a P loop (gain kp, 1/s) clipped at v_max takes to bring an error of ``step`` inside +-band."""
    linear = v_max / kp                      # below this error the loop is not clipped
    t = max(abs(step) - linear, 0.0) / v_max
    return t + max(math.log(min(abs(step), linear) / band), 0.0) / kp


@pytest.fixture(scope="module")
def params() -> dict[str, float]:
    return generate(load_vehicle(), load_gains("tuned")).params


def _legs(plan, p: dict[str, float]) -> list[tuple[str, str, float, float, float]]:
    """(segment, axis, step, estimate_s, duration_s) of every stepped axis of every step segment."""
    loops = {"horizontal": (p["MPC_XY_VEL_MAX"], p["MPC_XY_P"]),
             "height": (min(p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]), p["MPC_Z_P"]),
             "yaw": (math.radians(p["MC_YAWRATE_MAX"]), p["MC_YAW_P"])}
    out = []
    for s in plan.segments:
        if s.type != "step":
            continue
        for axis, d in (("horizontal", math.hypot(s.dx_m, s.dy_m)), ("height", s.dz_m),
                        ("yaw", math.radians(s.dyaw_deg))):
            if abs(d) < 1e-9:
                continue
            band = max(s.criteria.settling_band * abs(d), 0.02)    # flight/metrics.py evaluate_segment's band
            out.append((s.label, axis, d, settle_estimate_s(d, band, *loops[axis]), s.duration_s))
    return out


def test_every_step_of_the_identification_plan_has_time_to_settle(params):
    plan = load_plan(PLAN)
    legs = _legs(plan, params)
    settling_s = {s.label: s.criteria.settling_s for s in plan.segments}
    late = [leg for leg in legs if FLOWN_MARGIN * leg[3] > min(leg[4], settling_s[leg[0]])]
    assert late == [], late
    assert len(legs) == 24   # x and y: 8 legs each, yaw 6, height 2


def test_the_plan_before_left_its_08m_legs_no_time(params):
    # negative control: the shipped plan with the 0.8 m legs of before (-0.8 m in 3 s, not -0.4, -0.4 m)
    text = PLAN.read_text()
    for ax in ("dx_m", "dy_m"):
        one = f'[[segment]]\ntype = "step"\n{ax} = -0.4\nduration_s = 3.5\n'
        assert text.count(one * 2) == 2, ax
        text = text.replace(one * 2, f'[[segment]]\ntype = "step"\n{ax} = -0.8\nduration_s = 3\n')
    late = [(label, d) for label, axis, d, est, dur in _legs(parse_plan(text, "old.toml"), params)
            if FLOWN_MARGIN * est > dur]
    assert [d for _, d in late] == [0.8] * 4, late   # hypot: the horizontal distance


def test_the_plan_excites_every_axis_both_ways_within_a_reasonable_time():
    plan = load_plan(PLAN)
    assert plan.nominal_duration_s() < 120.0
    track = [(0.0, 0.0, plan.segments[0].height_m, 0.0)] + plan.setpoint_track()[1:-1]
    for k, axis in enumerate(("x", "y", "height", "yaw")):
        moves = [b[k] - a[k] for a, b in zip(track, track[1:]) if abs(b[k] - a[k]) > 1e-9]
        ups, downs = sum(m > 0 for m in moves), sum(m < 0 for m in moves)
        assert ups >= 1 and downs >= 1, (axis, moves)
        if axis != "height":
            assert ups >= 2 and downs >= 2, (axis, moves)   # there and back, twice
