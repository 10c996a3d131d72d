"""One cell of the push fault matrix: `tricopter-gcs params push` (a real subprocess) through the loopback relay
(:mod:`sitl_bridge.vehicle.relay`) to the parameter vehicle, with an interruption (SIGINT, SIGTERM or a link
cut) at a chosen moment, and the verdict: the vehicle's raw values are exactly its old or its new state, and
the exit code and last line say which.

Moments: ``plan`` (after the first PARAM_REQUEST_READ reached the vehicle, before any PARAM_SET), ``apply``
(after half the expected PARAM_SETs reached it), ``verify`` (after every expected set arrived and the final
read-back has begun: ``READS_INTO_VERIFY`` more reads arrived).
"""
from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.param_vehicle import snapshot_raw, vehicle
from harness.paths import CLI, GENERATED_PARAMS, env
from sitl_bridge.vehicle.relay import Relay

#: the sets a clean push of the generated file sends to the default parameter vehicle (two stages)
EXPECTED_SETS = 55
READS_INTO_VERIFY = 10
CUT_S = 10.0

_new_state: dict[str, bytes] | None = None


def new_state() -> dict[str, bytes]:
    """The parameter vehicle's raw values after a clean, direct push of the generated file (computed once)."""
    global _new_state
    if _new_state is None:
        import tempfile

        with vehicle() as r, tempfile.TemporaryDirectory() as d:
            p = subprocess.run([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", r.url, "--backup-dir", d],
                               capture_output=True, text=True, timeout=300, env=env())
            assert p.returncode == 0, p.stderr
            _new_state = snapshot_raw(r)
    return _new_state


@dataclass
class Cell:
    delay_ms: float = 0.0
    rate: float | None = None  # packets/s towards the vehicle
    loss: float = 0.0
    event: str | None = None  # "SIGINT", "SIGTERM", "cut"
    moment: str | None = None  # "plan", "apply", "verify"
    second_sigint_s: float | None = None  # a second Ctrl-C this long after the first
    extra_args: tuple[str, ...] = ()


@dataclass
class Outcome:
    cell: Cell
    returncode: int
    last_line: str
    state: str  # "old", "new" or "MIXED"
    seconds: float
    fired: bool  # the interruption happened (the push had not ended before its moment)
    stdout: str = ""
    stderr: str = ""
    relay: dict = field(default_factory=dict)
    backup: str | None = None

    @property
    def says(self) -> str:
        """What exit code and last line claim: "new", "old" or "unknown"."""
        if self.returncode == 0:
            return "new"
        line = self.last_line
        if "vehicle verified unchanged" in line or "the vehicle is unchanged" in line:
            return "old"
        return "unknown"


def _moment_reached(r, moment: str, base_reads: list[int]) -> bool:
    rx = r.received
    sets = rx.get("PARAM_SET", 0)
    reads = rx.get("PARAM_REQUEST_READ", 0)
    if moment == "plan":
        return reads >= 1
    if moment == "apply":
        return sets >= EXPECTED_SETS // 2
    if moment == "verify":
        if sets < EXPECTED_SETS:
            return False
        if not base_reads:
            base_reads.append(reads)
        return reads >= base_reads[0] + READS_INTO_VERIFY
    raise ValueError(moment)


def run_cell(cell: Cell, tmp: Path, timeout_s: float = 600.0, seed: int = 1, after=None) -> Outcome:
    """Run ``cell``; ``after(outcome, vehicle, relay, old_state)`` (optional) is called once the verdict is taken,
    with the vehicle and relay still up."""
    new = new_state()
    with vehicle() as r:
        old = snapshot_raw(r)
        with Relay(r.port, delay_s=cell.delay_ms / 1000, rate_up=cell.rate, loss=cell.loss, seed=seed) as rel:
            t0 = time.monotonic()
            p = subprocess.Popen([*CLI, "params", "push", str(GENERATED_PARAMS), "--url", rel.url,
                                  "--backup-dir", str(tmp), *cell.extra_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, env=env())
            fired = cell.event is None
            base: list[int] = []
            with contextlib.ExitStack() as stack:
                stack.callback(lambda: p.poll() is None and p.kill())
                while p.poll() is None and not fired:
                    if time.monotonic() - t0 > timeout_s:
                        break
                    if _moment_reached(r, cell.moment, base):
                        if cell.event == "cut":
                            rel.cut(CUT_S)
                        elif cell.event == "dead":  # the vehicle never answers again (until the relay closes)
                            rel.cut(1e9)
                        else:
                            p.send_signal(getattr(signal, cell.event))
                            if cell.second_sigint_s is not None:
                                time.sleep(cell.second_sigint_s)
                                p.send_signal(signal.SIGINT)
                        fired = True
                    time.sleep(0.002)
                out, err = p.communicate(timeout=timeout_s)
            seconds = time.monotonic() - t0
            stats = dict(rel.stats)
            time.sleep(0.05)
            now = snapshot_raw(r)
            state = "new" if now == new else "old" if now == old else "MIXED"
            lines = err.strip().splitlines() or out.strip().splitlines() or [""]
            last = lines[-1]
            backup = None
            if "backup " in last:
                backup = last.split("backup ")[1].split(" ")[0]
            o = Outcome(cell, p.returncode, last, state, seconds, fired, out, err, stats, backup)
            if after is not None:
                after(o, r, rel, old)
    return o
