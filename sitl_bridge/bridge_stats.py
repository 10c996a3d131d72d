"""The bridge's counters: sessions, steps, messages, warnings, log files and the cost of each lockstep step."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["BridgeStats", "MAX_COST_SAMPLES"]

#: step costs kept per bridge (later steps are not recorded: a long run does not grow without bound)
MAX_COST_SAMPLES = 200_000


@dataclass
class BridgeStats:
    """Counters of a bridge (a copy is returned by :meth:`Bridge.stats`)."""

    sessions: int = 0
    connected: bool = False
    peer: str = ""
    steps: int = 0
    freewheel_steps: int = 0
    sensor_messages: int = 0
    actuator_messages: int = 0
    stale_actuator_messages: int = 0
    bad_frames: int = 0
    unknown_messages: int = 0
    heartbeats_received: int = 0
    timeouts: int = 0
    #: simulation time (s) of the session's first lockstep step (end of the boot free-wheeling)
    lockstep_start_s: float = -1.0
    armed: bool = False
    sim_time_s: float = 0.0
    last_warning: str = ""
    warnings: list[str] = field(default_factory=list)
    log_files: list[str] = field(default_factory=list)
    #: wall time the bridge spent per lockstep step (parse, physics, sensors, encode, send, log), us
    cost_us: list[float] = field(default_factory=list, repr=False)
    #: the same in CPU time of the bridge thread (excludes waiting for a CPU on a busy machine), us
    cpu_cost_us: list[float] = field(default_factory=list, repr=False)

    def copy(self) -> "BridgeStats":
        """A copy whose lists are the stats' own (the bridge thread goes on appending to the originals)."""
        return replace(self, warnings=list(self.warnings), log_files=list(self.log_files),
                       cost_us=list(self.cost_us), cpu_cost_us=list(self.cpu_cost_us))

    def record_cost(self, wall_us: float, cpu_us: float) -> None:
        """Keep the cost of one lockstep step (the first :data:`MAX_COST_SAMPLES` steps)."""
        if len(self.cost_us) < MAX_COST_SAMPLES:
            self.cost_us.append(wall_us)
            self.cpu_cost_us.append(cpu_us)

    def cost_summary(self) -> dict[str, float]:
        if not self.cost_us:
            return {"n": 0}
        a = np.asarray(self.cost_us)
        c = np.asarray(self.cpu_cost_us) if self.cpu_cost_us else np.zeros(1)
        return {"n": int(a.size), "mean_us": float(a.mean()), "p50_us": float(np.percentile(a, 50)),
                "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max()),
                "cpu_mean_us": float(c.mean()), "cpu_p50_us": float(np.percentile(c, 50)),
                "cpu_p99_us": float(np.percentile(c, 99))}
