"""Scripted hover tests through MAVSDK: plans (:mod:`.plan`), the safety envelope (:mod:`.envelope`), pass
criteria (:mod:`.metrics`), the runner (:mod:`.runner`, composing :mod:`.mavsdk_session`, :mod:`.telemetry`,
:mod:`.preflight` and :mod:`.gates`, :mod:`.sequence`, :mod:`.log_fetch`, :mod:`.evaluate`) and the results
bundle (:mod:`.results`)."""
from tricopter_gcs.flight.plan import Plan, builtin_plan, load_plan, parse_plan
from tricopter_gcs.flight.run_types import RunOptions, RunResult
from tricopter_gcs.flight.runner import HoverTest
from tricopter_gcs.flight.results import results_dict, write_results

__all__ = ["Plan", "load_plan", "parse_plan", "builtin_plan", "HoverTest", "RunOptions", "RunResult",
           "results_dict", "write_results"]
