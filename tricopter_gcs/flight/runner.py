"""The hover-test runner: connect, judge the gates, fly, fetch the log, evaluate.

``HoverTest(plan, options).run()`` composes the rooms of a run: the MAVSDK session on the vehicle's API
link (:mod:`.mavsdk_session`) feeding the pure telemetry tracker (:mod:`.telemetry`), the gates before
arming (:mod:`.preflight`, verdicts in :mod:`.gates`), the flight with its aborts (:mod:`.sequence`), the
flight's ULog over the parameter link (:mod:`.log_fetch`) and the criteria (:mod:`.evaluate`). Every event
of the run goes through one recorder here, stamped with autopilot time.

The runner returns a :class:`RunResult`; it prints nothing (the CLI renders; ``progress`` gets a dict).
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from tricopter_gcs.flight import gates as G
from tricopter_gcs.flight.evaluate import evaluate, series
from tricopter_gcs.flight.link_budget import SENSOR_TIMEOUT_PERIODS, link_sensor_timeout_s
from tricopter_gcs.flight.gates import (EXIT_ABORTED, EXIT_FAIL, EXIT_INPUT, EXIT_NO_VEHICLE, EXIT_PASS,
                                        EXIT_UNCONFIRMED, Gate)
from tricopter_gcs.flight.log_fetch import LogKey, fetch_flight_log
from tricopter_gcs.flight.mavsdk_session import MavsdkSession
from tricopter_gcs.flight.metrics import Series
from tricopter_gcs.flight.plan import Plan
from tricopter_gcs.flight.preflight import run_gates
from tricopter_gcs.flight.run_types import RunOptions, RunResult
from tricopter_gcs.flight.sequence import Flight
from tricopter_gcs.flight.telemetry import Event, TelemetryTracker, Update

__all__ = ["RunOptions", "RunResult", "HoverTest", "EXIT_PASS", "EXIT_FAIL", "EXIT_INPUT", "EXIT_NO_VEHICLE",
           "EXIT_ABORTED", "EXIT_UNCONFIRMED"]

log = logging.getLogger(__name__)


class HoverTest:
    """``HoverTest(plan, options).run()`` -> :class:`RunResult`. :meth:`request_stop` (any thread, e.g. a
    signal handler) aborts the flight like an envelope breach."""

    def __init__(self, plan: Plan, options: RunOptions) -> None:
        # on a slow link the envelope's sensor timeout follows the rates the link carries (link_budget.py)
        self._plan_sensor_timeout_s = plan.envelope.sensor_timeout_s
        timeout_s = link_sensor_timeout_s(plan.envelope.sensor_timeout_s, options.link_baud)
        if timeout_s > plan.envelope.sensor_timeout_s:
            plan = replace(plan, envelope=replace(plan.envelope, sensor_timeout_s=timeout_s))
        self.plan = plan
        self.opt = options
        self.r = RunResult(plan=plan, setpoint_mode=plan.setpoints)
        self.tel = TelemetryTracker()
        self.session = MavsdkSession(self.tel, self._on_update, self._event)
        self.flight = Flight(plan, self.r, self.session, self._event, progress=options.progress)
        self._logs_before: set[LogKey] = set()

    def request_stop(self, reason: str = "operator") -> None:
        self.flight.stop_reason = reason

    def run(self) -> RunResult:
        t0 = time.monotonic()
        r, opt = self.r, self.opt
        try:
            why_not = self.session.connect(opt.mavsdk_url, opt.connect_timeout_s, opt.link_baud)
            if why_not is not None:
                r.exit_code, r.status, r.message = EXIT_NO_VEHICLE, "no_vehicle", why_not
                return r
            r.wall_s["connect"] = time.monotonic() - t0
            if self.plan.envelope.sensor_timeout_s != self._plan_sensor_timeout_s:
                t = self.plan.envelope.sensor_timeout_s
                self._event("sensor_timeout", plan_s=self._plan_sensor_timeout_s, link_s=round(t, 3),
                            baud=opt.link_baud)
                if opt.say is not None:
                    opt.say(f"at {opt.link_baud} baud the sensor streams are thinned to fit the link: the envelope "
                            f"calls flow, range or position lost after {t:.2f} s of silence (the plan's "
                            f"{self._plan_sensor_timeout_s:g} s would be under {SENSOR_TIMEOUT_PERIODS:g} of their "
                            "periods)")
            gates = self._gates()
            if not G.gates_passed(gates):
                r.exit_code, r.status = EXIT_FAIL, "gate_failed"
                r.message = G.failed_gates_message(gates)
                return r
            r.wall_s["gates"] = time.monotonic() - t0 - r.wall_s["connect"]
            t_fly = time.monotonic()
            self.flight.fly()
            r.wall_s["flight"] = time.monotonic() - t_fly
        finally:
            self.session.close()
        if r.t_armed_s is not None and opt.download_log and opt.link_url and r.landed_confirmed:
            t_log = time.monotonic()
            r.log = fetch_flight_log(opt.link_url, self._logs_before, Path(opt.out_dir), self._event, say=opt.say,
                                     progress=opt.log_progress)
            r.wall_s["log_download"] = time.monotonic() - t_log
        evaluate(r)
        r.wall_s["total_before_results"] = time.monotonic() - t0
        return r

    def _gates(self) -> list[Gate]:
        gates, self._logs_before = run_gates(self.plan, self.opt, self.r, self.session, self._event)
        return gates

    def series(self) -> Series:
        """The flight's position series (for the results' plots)."""
        return series(self.r.telemetry)

    # ------------------------------------------------------------------ the run's record
    def _event(self, kind: str, **data: Any) -> None:
        self._record(Event(kind, self.tel.now, data))

    def _record(self, e: Event) -> None:
        d = {"t_s": e.t_s, "kind": e.kind, **e.data}
        self.r.events.append(d)
        log.info("event %s", d)

    def _on_update(self, u: Update) -> None:
        """A message's events and telemetry row into the record (arming and disarming times with them)."""
        for e in u.events:
            if e.kind == "armed":
                self.r.t_armed_s = e.t_s
            elif e.kind == "disarmed":
                self.r.t_disarmed_s = e.t_s
            self._record(e)
        if u.row is not None:
            self.r.telemetry.append(u.row)
