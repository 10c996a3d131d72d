"""Fly a hover-test plan's set-point track on the reference vehicle (`sitl up --speed max`, a plant's vehicle
file with ``vehicle``) and return the flight's ULog: the shipped identification plan for the identification
tests and benchmark (not a test module). The flight of :func:`harness.report_flight.fly` (PX4 take-off to
0.8 m, offboard, land) with the plan's hold, step and goto segments as its set-point sequence: the
plan's positions from the take-off point, its heights as offsets from the 0.8 m hover. Unlike
`hover-test` there is no MAVSDK, gate or envelope: the flight is the plan's excitation and nothing else.
"""
from __future__ import annotations

from pathlib import Path

from harness.paths import REPO
from harness.report_flight import TAKEOFF_M, fly

#: the shipped identification plan
IDENTIFY_PLAN = REPO / "tricopter_gcs" / "plans" / "identify.toml"


def plan_sequence(plan_path: Path = IDENTIFY_PLAN) -> list[tuple[float, float, float, float, float]]:
    """(dx, dy, dz, dyaw, hold_s) per hold/step/goto segment of the plan, from the 0.8 m hover point (NED)."""
    from tricopter_gcs.flight.plan import load_plan

    plan = load_plan(plan_path)
    return [(x, y, TAKEOFF_M - h, yaw, seg.duration_s) for seg, (x, y, h, yaw) in zip(plan.segments, plan.setpoint_track())
            if seg.type not in ("takeoff", "land")]


def fly_plan(tmp: Path, instance: int, vehicle: Path | None = None, plan_path: Path = IDENTIFY_PLAN) -> Path:
    """The plan flown on `sitl up --vehicle VEHICLE`; the vehicle's ULog."""
    return fly(tmp, instance, vehicle=vehicle, seq=plan_sequence(plan_path))
