"""The reference vehicle's simulated battery (PX4 SITL's ``battery_simulator`` and its parameters).

While armed the charge falls linearly by 100 % per SIM_BAT_DRAIN seconds of vehicle time, never below
SIM_BAT_MIN_PCT; disarmed it is full again; SIM_BAT_ENABLE 0 reports no battery. The voltage is BAT1_N_CELLS
cells interpolated between BAT1_V_EMPTY and BAT1_V_CHARGED. A test lowers SIM_BAT_DRAIN / SIM_BAT_MIN_PCT to
get a low battery, the same way it would on PX4 SITL. The messages that report it (SYS_STATUS,
BATTERY_STATUS) are built in :mod:`sitl_bridge.vehicle.telemetry`; the flight log's ``battery_status`` in
:mod:`sitl_bridge.vehicle.flight_log`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["SimBattery"]


@dataclass
class SimBattery:
    remaining: float = 1.0          # 0..1
    voltage_v: float = 0.0
    enabled: bool = True
    cells: int = 3
    _t_s: float | None = None

    def update(self, t_s: float, armed: bool, param: Callable[[str], float]) -> None:
        self.enabled = int(param("SIM_BAT_ENABLE")) == 1
        dt = 0.0 if self._t_s is None else max(0.0, t_s - self._t_s)
        self._t_s = t_s
        floor = max(0.0, min(1.0, float(param("SIM_BAT_MIN_PCT")) / 100.0))
        if not armed:
            self.remaining = 1.0
        else:
            drain = max(1e-3, float(param("SIM_BAT_DRAIN")))
            self.remaining = max(floor, self.remaining - dt / drain)
        self.cells = cells = int(param("BAT1_N_CELLS")) or 3  # 0 (PX4 default: unknown) -> 3S
        v_empty, v_full = float(param("BAT1_V_EMPTY")), float(param("BAT1_V_CHARGED"))
        self.voltage_v = cells * (v_empty + self.remaining * (v_full - v_empty))

    def warning(self, param: Callable[[str], float]) -> int:
        """battery_status.warning as PX4 v1.16's Battery::determineWarning (src/lib/battery/battery.cpp) sets it
        from the charge: 3 EMERGENCY under BAT_EMERGEN_THR, 2 CRITICAL under BAT_CRIT_THR, 1 LOW under
        BAT_LOW_THR, else 0 NONE."""
        for level, name in ((3, "BAT_EMERGEN_THR"), (2, "BAT_CRIT_THR"), (1, "BAT_LOW_THR")):
            if self.remaining < float(param(name)):
                return level
        return 0

    @property
    def pct(self) -> int:
        return int(round(self.remaining * 100)) if self.enabled else -1

    @property
    def millivolts(self) -> int:
        return int(round(self.voltage_v * 1000)) if self.enabled else 0

