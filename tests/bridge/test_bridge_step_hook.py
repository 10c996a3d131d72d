"""The bridge's public per-step hook (:meth:`Bridge.on_step`): called once before every simulation step,
free-wheeling and lockstep alike, with the time and the plant; faults it sets act on that step."""
from __future__ import annotations

import pytest

from harness.bridge_standin import Px4StandIn, hover_spawn, running_bridge
from tricopter_gcs.model.allocation import hover_trim


def test_hook_sees_every_step_in_order(paper_vehicle):
    with running_bridge(paper_vehicle) as (bridge, h):
        seen: list[float] = []
        bridge.on_step(lambda t_s, plant: seen.append(t_s))
        px4 = Px4StandIn(h.port, boot_messages=14).connect()
        try:
            px4.run(until_sim_s=0.5)
        finally:
            px4.close()
        st = bridge.stats()
    steps = st.steps + st.freewheel_steps
    assert st.freewheel_steps >= 13 and st.steps > 50
    # the plant's time before each step: 0, 4 ms, 8 ms, ... (the first sensor goes out before any step)
    # (one more when the stand-in left during a step: its sensors found nobody, so it was not counted)
    assert len(seen) in (steps, steps + 1)
    assert seen == pytest.approx([0.004 * k for k in range(len(seen))], abs=1e-9)


def test_fault_script_hook_fails_a_motor_at_a_set_time(paper_vehicle):
    tr = hover_trim(paper_vehicle)
    fail_at_s = 0.2
    with running_bridge(paper_vehicle, spawn=hover_spawn(paper_vehicle, 3.0)) as (bridge, h):
        ctl = bridge.plant.actuator_map.controls_for(tr.omega_rad_s, tr.alpha_rad)
        rear = []

        @bridge.on_step
        def fail_rear_motor(t_s, plant):
            if t_s >= fail_at_s and bridge.faults.motor_failed is None:
                bridge.set_faults(motor_failed=3)
            rear.append((t_s, bridge.plant.motor_failed))

        px4 = Px4StandIn(h.port, controller=lambda t, s: ctl).connect()
        try:
            px4.run(until_sim_s=0.5)
        finally:
            px4.close()
    # the hooks run before the faults are applied: the fault the hook set acts on that same step, so the
    # next step's hook sees it in the plant
    t_set = min(t for t, _ in rear if t >= fail_at_s)
    t_seen = min(t for t, m in rear if m == 3)
    assert t_seen == pytest.approx(t_set + 0.004, abs=1e-9)
    assert all(m is None for t, m in rear if t < t_seen)
    assert bridge.truth().omega_rad_s[2] < 1.0
    bridge.step_hooks.remove(fail_rear_motor)
    assert not bridge.step_hooks
