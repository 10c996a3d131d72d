"""The cascaded PID, the paper scenario, the Section 5 claims and the tuning procedure."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tricopter_gcs.control.cascade import C, cascade_step, new_controller_state
from tricopter_gcs.control.gains import PID, L
from tricopter_gcs.control.loops import analyse_gains
from tricopter_gcs.io import builtin_path, load_gains
from tricopter_gcs.model.allocation import control_limits, mixer_inverse
from tricopter_gcs.sim.claims import evaluate_claims, meets_or_beats
from tricopter_gcs.sim.scenario import PAPER_SCENARIO, Scenario, simulate
from tricopter_gcs.sim.tune import tune


def _step(v, gains, meas, sp, st):
    return cascade_step(meas, sp, gains.gains_array(), gains.limits_array(), control_limits(v), st, 0.004,
                        v.to_array(), mixer_inverse(v))


def test_derivative_acts_on_measurement_no_kick(paper_vehicle, paper_gains):
    # only the z loop's D term: a set-point step must not produce a derivative kick
    g = paper_gains
    for k in list(g.loops):
        g = g.with_loop(*k.split("."), PID(0.0, 0.0, 0.0))
    g = g.with_loop("position", "z", PID(0.0, 0.0, 4.25))
    st = new_controller_state()
    meas = np.zeros(12)
    _step(paper_vehicle, g, meas, np.array([0, 0, 0.0, 0]), st)
    out = _step(paper_vehicle, g, meas, np.array([0, 0, -0.45, 0]), st)
    assert out[C.U_Z] == pytest.approx(-paper_vehicle.weight_n, abs=1e-12)
    meas2 = meas.copy()
    meas2[2] = -0.004  # moving up by 1 m/s over one 4 ms period -> D opposes the motion (pushes down, +u_z)
    out = _step(paper_vehicle, g, meas2, np.array([0, 0, -0.45, 0]), st)
    assert out[C.U_Z] == pytest.approx(-paper_vehicle.weight_n + 4.25 * 1.0, rel=1e-9)


def test_integrator_does_not_wind_up_while_saturated(paper_vehicle, paper_gains):
    st = new_controller_state()
    meas = np.zeros(12)
    sp = np.array([0.0, 0.0, -100.0, 0.0])  # huge altitude error: u_z saturates at its limit
    for _ in range(2000):
        out = _step(paper_vehicle, paper_gains, meas, sp, st)
    lo = control_limits(paper_vehicle)[0, 0]
    assert out[C.U_Z] == pytest.approx(lo)
    integ_saturated = st[0, L.POS_Z]
    for _ in range(2000):
        _step(paper_vehicle, paper_gains, meas, sp, st)
    assert st[0, L.POS_Z] == integ_saturated  # frozen, not growing


def test_paper_gains_y_chain_is_unstable_by_eigenvalues(paper_vehicle, paper_gains):
    reps = {(r.axis, r.level): r for r in analyse_gains(paper_vehicle, paper_gains)}
    assert reps[("roll/y", "rate+attitude")].stable
    bad = reps[("roll/y", "rate+attitude+velocity")]
    assert not bad.stable and bad.max_real > 1.0  # a growing oscillation of about 9.8 rad/s
    assert any(abs(abs(e.imag) - 9.78) < 0.1 for e in bad.eigenvalues)
    assert reps[("pitch/x", "rate+attitude+velocity+position")].stable
    z = reps[("z", "position")]
    assert z.stable and z.max_real == pytest.approx(-0.418, abs=0.01)  # 4/0.418 = 9.6 s: the paper's ~10 s


def test_paper_gains_do_not_reproduce_section5_in_the_nonlinear_model(paper_vehicle, paper_gains):
    r = simulate(paper_vehicle, paper_gains)
    assert r.ok  # bounded: a limit cycle, not a divergence
    y = r.col("y_m")[r.t_s > 20]
    assert np.ptp(y) > 0.5  # the roll/y limit cycle
    v = {c.claim: c.verdict for c in evaluate_claims(r)}
    assert v["x settles at the desired position (2 % band)"] == "not reproduced"
    assert v["control torques within +-0.05 N m"] == "not reproduced"


def test_tuned_gains_meet_or_beat_every_claim(paper_vehicle):
    tuned = load_gains("tuned")
    r = simulate(paper_vehicle, tuned)
    claims = evaluate_claims(r)
    assert meets_or_beats(claims), [c.to_dict() for c in claims if c.verdict == "not reproduced"]
    st = r.settling_times_s()
    assert st["x"] <= 5.0 and st["z"] <= 10.0 and st["attitude"] <= 6.0
    assert r.max_abs_torque_nm() <= 0.05
    h = r.hover()
    assert h["alpha_rad"] == pytest.approx(0.2709, abs=0.002)
    assert h["u_z_n"] == pytest.approx(-7.212, abs=0.01)
    assert all(rep.stable for rep in analyse_gains(paper_vehicle, tuned))


def test_hover_holds_altitude_from_hover_start(paper_vehicle):
    sc = replace(PAPER_SCENARIO, duration_s=10.0, target_ned_m=(0.0, 0.0, -0.45),
                 initial_state=(0.0, 0.0, -0.45) + (0.0,) * 9)
    r = simulate(paper_vehicle, load_gains("tuned"), sc)
    assert np.max(np.abs(r.col("z_m") + 0.45)) < 0.01
    # from a level start the tail rotor's F_y pushes the vehicle sideways until the velocity integrator has
    # built the trim roll (~0.09 rad): a bounded excursion that returns
    assert np.max(np.abs(r.col("x_m"))) < 0.02 and np.max(np.abs(r.col("y_m"))) < 0.15
    assert abs(r.col("y_m")[-1]) < 0.01 and abs(r.col("roll_rad")[-1] - 0.0908) < 0.005


def test_committed_tuned_gains_are_what_tune_produces(paper_vehicle, paper_gains):
    from tricopter_gcs.cli.tune import header

    res = tune(paper_vehicle, paper_gains)
    committed = builtin_path("gains", "tuned").read_text()
    assert res.gains.to_toml(header("paper", "paper")) == committed, "regenerate: tricopter-gcs tune -o tricopter_gcs/gains/tuned.toml"


def test_gain_file_round_trip_and_missing_loop(tmp_path, paper_gains):
    from tricopter_gcs.errors import InputError

    p = tmp_path / "g.toml"
    p.write_text(paper_gains.to_toml())
    assert load_gains(str(p)) == paper_gains
    p.write_text(paper_gains.to_toml().replace("yaw = { kp = 0.093, ki = 0.139, kd = 0.0 }\n", ""))
    with pytest.raises(InputError, match="no rate loop for axis 'yaw'"):
        load_gains(str(p))


def test_scenario_rejects_incompatible_rates():
    with pytest.raises(ValueError):
        Scenario(controller_rate_hz=300.0)


def test_monte_carlo_is_deterministic_and_reports_spread(paper_vehicle):
    from tricopter_gcs.sim.monte_carlo import monte_carlo

    tuned = load_gains("tuned")
    a = monte_carlo(paper_vehicle, tuned, 8, seed=3)
    b = monte_carlo(paper_vehicle, tuned, 8, seed=3)
    assert np.array_equal(a.settling_time_s["x"], b.settling_time_s["x"], equal_nan=True)
    s = a.summary()
    assert s["runs"] == 8 and s["diverged"] == 0
    xs = a.settling_time_s["x"]
    assert np.all(np.isfinite(xs)) and np.ptp(xs) > 0  # randomised vehicles settle at different times
    c = monte_carlo(paper_vehicle, tuned, 8, seed=4)
    assert not np.array_equal(a.settling_time_s["x"], c.settling_time_s["x"])
