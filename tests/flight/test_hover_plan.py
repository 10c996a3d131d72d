"""Plan files: validated completely before anything is sent; every error names the file, the key and the value
(exit 2 through the CLI, no traceback, nothing written)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from tricopter_gcs.errors import InputError
from tricopter_gcs.flight.envelope import VehicleState, check_envelope
from tricopter_gcs.flight.metrics import step_response
from tricopter_gcs.flight.plan import Envelope, load_plan, parse_plan

GOOD = """
[plan]
name = "t"
[envelope]
box_half_m = 1.0
max_time_s = 60
[[segment]]
type = "takeoff"
height_m = 0.5
[[segment]]
type = "hold"
duration_s = 5
[[segment]]
type = "step"
dx_m = 0.3
duration_s = 5
[[segment]]
type = "land"
"""


def test_shipped_plans_load():
    paper = load_plan("paper")
    assert [s.type for s in paper.segments] == ["takeoff", "hold", "step", "hold", "land"]
    assert paper.segments[0].height_m == 0.45 and paper.segments[2].dx_m == 0.25  # Section 5 of the paper
    acc = load_plan("acceptance")
    assert acc.segments[1].type == "hold" and acc.segments[1].duration_s == 60
    steps = [s for s in acc.segments if s.type == "step"]
    assert {k for s in steps for k in ("dx_m", "dy_m", "dz_m", "dyaw_deg") if getattr(s, k)} == \
        {"dx_m", "dy_m", "dz_m", "dyaw_deg"}


def test_good_plan_track_and_duration():
    p = parse_plan(GOOD, "g.toml")
    assert p.setpoint_track() == [(0, 0, 0.5, 0), (0, 0, 0.5, 0), (0.3, 0, 0.5, 0), (0.3, 0, 0.0, 0)]
    assert p.nominal_duration_s() == pytest.approx(0.5 / 0.3 + 10)


@pytest.mark.parametrize("edit, key, value", [
    (("height_m = 0.5", "height_cm = 50"), "segment[1].height_cm", "50"),                # wrong unit
    (("box_half_m = 1.0", "box_half_m = 1.0\nbox_m = 2"), "envelope.box_m", "2"),        # unknown key
    (("dx_m = 0.3", "dx_m = 0.9"), "segment[3] set-point x_m, y_m", "(0.9, 0.0)"),       # outside the box
    (("height_m = 0.5", "height_m = 5.0"), "segment[1] set-point height_m", "5.0"),      # above the envelope
    (("duration_s = 5\n[[segment]]\ntype = \"step\"", "duration_s = -1\n[[segment]]\ntype = \"step\""),
     "segment[2].duration_s", "-1"),
    (("type = \"hold\"", "type = \"hover\""), "segment[2].type", "'hover'"),
    (("max_time_s = 60", "max_time_s = 5"), "envelope.max_time_s", "5"),                 # shorter than the plan
    (("max_time_s = 60", "max_time_s = \"60\""), "envelope.max_time_s", "'60'"),
    (("name = \"t\"", "name = \"t\"\nsetpoints = \"manual\""), "plan.setpoints", "'manual'"),
])
def test_bad_plan_names_key_and_value(edit, key, value):
    with pytest.raises(InputError) as ei:
        parse_plan(GOOD.replace(*edit), "bad.toml")
    msg = str(ei.value)
    assert msg.startswith("bad.toml: ") and key in msg and value in msg, msg
    assert "\n" not in msg


def test_order_of_segments():
    with pytest.raises(InputError, match=r"segment\[1\]\.type = 'hold': the first segment must be a takeoff"):
        parse_plan(GOOD.replace('type = "takeoff"\nheight_m = 0.5', 'type = "hold"\nduration_s = 1'), "o.toml")


def test_cli_bad_plan_exits_2_before_any_link(tmp_path, loop_instance):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("height_m = 0.5", "height_cm = 50"))
    p = subprocess.run([sys.executable, "-m", "tricopter_gcs.cli", "hover-test", str(bad), "--instance", str(loop_instance),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "height_cm" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_envelope_limits():
    env = Envelope(box_half_m=0.5, max_time_s=10.0)
    s = VehicleState(t_s=5.0, t_armed_s=0.0, height_m=0.45, t_range_s=5.0, t_flow_s=5.0, t_position_s=5.0,
                     flow_quality=200, battery_pct=80.0)
    assert check_envelope(s, env, airborne=True, flow_checked=True) is None
    for change, reason in (({"x_m": 0.6}, "box"), ({"height_m": 2.0}, "max_height"), ({"height_m": 0.1}, "min_height"),
                           ({"roll_rad": 0.8}, "tilt"), ({"vn_m_s": 2.0}, "speed"), ({"yaw_rate_rad_s": 2.0}, "yaw_rate"),
                           ({"t_flow_s": 4.0}, "flow_lost"), ({"flow_quality": 10}, "flow_quality"),
                           ({"t_range_s": 4.0}, "range_lost"), ({"battery_pct": 10.0}, "battery"),
                           ({"t_s": 10.5, "t_range_s": 10.5, "t_flow_s": 10.5, "t_position_s": 10.5}, "time_limit")):
        s2 = VehicleState(**{**s.__dict__, **change})
        b = check_envelope(s2, env, airborne=True, flow_checked=True)
        assert b is not None and b.reason == reason, (change, b)
    # on the ground (before take-off) the minimum height and the sensors are not limits
    s3 = VehicleState(**{**s.__dict__, "height_m": 0.0, "t_flow_s": None})
    assert check_envelope(s3, env, airborne=False, flow_checked=False) is None


def test_step_response_figures():
    import numpy as np

    t = np.linspace(0, 10, 1001)
    y = 0.25 * (1 - np.exp(-t / 0.5))  # first order, tau 0.5 s: rise 10-90 % = tau ln 9
    r = step_response(t, y, 0.0, 0.25, band=0.025)
    assert r["rise_s"] == pytest.approx(0.5 * np.log(9), abs=0.02)
    assert r["overshoot_pct"] == 0.0
    assert r["settling_s"] == pytest.approx(0.5 * np.log(10), abs=0.02)  # into 10 %
    y2 = 0.25 * (1 - np.exp(-t) * np.cos(3 * t))
    tp = (np.pi - np.arctan(1 / 3)) / 3  # the first peak: d/dt = 0 where tan(3t) = -1/3
    assert step_response(t, y2, 0.0, 0.25, band=0.0025)["overshoot_pct"] == pytest.approx(
        -100 * np.exp(-tp) * np.cos(3 * tp), rel=0.01)
