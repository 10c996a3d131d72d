"""A flown hover test judged: the position series from its telemetry, each completed segment's criteria
(:mod:`.metrics`) and the run's verdict (:func:`.gates.run_verdict`). Pure: it reads and fills a
:class:`~.run_types.RunResult`."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.metrics import Series, evaluate_segment
from tricopter_gcs.flight.run_types import RunResult

__all__ = ["series", "evaluate"]


def series(telemetry: Sequence[Mapping[str, Any]]) -> Series:
    """The take-off-frame position, yaw (unwrapped) and actuators at every LOCAL_POSITION_NED row."""
    rows = [row for row in telemetry if row["message"] == "LOCAL_POSITION_NED" and "x_m" in row]
    g = lambda k: np.array([row.get(k, np.nan) for row in rows], float)  # noqa: E731
    yaw = g("yaw_rel_rad")
    if len(yaw):
        yaw = np.unwrap(yaw)
    return Series(g("t_s"), g("x_m"), g("y_m"), g("height_m"), yaw, g("servo"), g("motor_max"))


def evaluate(r: RunResult) -> None:
    """Fill ``r.criteria`` and ``r.figures`` of an armed flight; a completed one gets its verdict."""
    if r.t_armed_s is None:
        return
    s = series(r.telemetry)
    for rec in r.segments:
        if not rec.completed or rec.t_end_s is None:
            continue
        crit, figs = evaluate_segment(rec, s)
        r.criteria += crit
        r.figures[rec.segment.label] = figs
    if r.t_disarmed_s is not None:
        r.figures["flight_s"] = r.t_disarmed_s - r.t_armed_s
    if r.status == "completed":
        r.exit_code, r.status, r.message = G.run_verdict(r.criteria)
