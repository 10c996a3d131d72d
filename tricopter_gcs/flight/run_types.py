"""What a hover test is given (:class:`RunOptions`) and what it returns (:class:`RunResult`: the record
of the run that the results bundle, :mod:`.results`, writes)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from tricopter_gcs.flight.gates import EXIT_FAIL
from tricopter_gcs.flight.metrics import Criterion, SegmentRecord
from tricopter_gcs.flight.plan import Plan

__all__ = ["RunOptions", "RunResult", "CONNECT_TIMEOUT_S"]

#: wall seconds to wait for an autopilot on the API link
CONNECT_TIMEOUT_S = 30.0


@dataclass
class RunOptions:
    mavsdk_url: str                       # e.g. udpin://127.0.0.1:14540 (the API link)
    link_url: str | None = None           # e.g. udpout:127.0.0.1:18570 (parameters, logs); None: neither
    out_dir: Path = Path("hover-results")
    params_file: str | None = None        # overrides the plan's params_file
    #: the configuration to compare with when no file is named: (label, QGC .params text), e.g. what
    #: `generate` makes for the vehicle in memory
    params_text: tuple[str, str] | None = None
    allow_diff: bool = False
    yes: bool = False
    simulation: bool | None = None        # None: decided from the URLs (loopback = simulation)
    confirm: Callable[[str], str] | None = None   # asks the operator (returns the typed text)
    progress: Callable[[dict], None] | None = None
    download_log: bool = True
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    link_baud: int | None = None          # the vehicle's serial baud rate (None: a network link)
    link_stats: Callable[[], dict] | None = None   # the router's figures (link/router.py), when there is one
    say: Callable[[str], None] | None = None       # one line for the operator (what the test waits for)
    log_progress: Callable[[int, int], None] | None = None   # (bytes, size) of the flight log's download


@dataclass
class RunResult:
    plan: Plan
    exit_code: int = EXIT_FAIL
    status: str = ""                      # passed, failed, gate_failed, aborted, unconfirmed, no_vehicle
    message: str = ""
    setpoint_mode: str = ""
    vehicle: dict[str, Any] = field(default_factory=dict)
    gates: list[dict[str, Any]] = field(default_factory=list)
    segments: list[SegmentRecord] = field(default_factory=list)
    criteria: list[Criterion] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    abort: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    telemetry: list[dict[str, Any]] = field(default_factory=list)
    setpoints: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, x, y, h, yaw
    params_text: str | None = None
    param_diff: list[dict[str, Any]] = field(default_factory=list)
    log: dict[str, Any] | None = None
    origin: dict[str, float] | None = None
    landed_confirmed: bool | None = None
    t_armed_s: float | None = None
    t_disarmed_s: float | None = None
    wall_s: dict[str, float] = field(default_factory=dict)
