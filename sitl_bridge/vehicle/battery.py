"""Battery and actuator-output telemetry of the reference vehicle (BATTERY_STATUS, SYS_STATUS battery
fields, SERVO_OUTPUT_RAW), so that a ground tool can watch the battery and the actuators as on PX4 SITL.

The battery follows PX4 SITL's ``battery_simulator`` and its parameters: while armed the charge falls
linearly by 100 % per SIM_BAT_DRAIN seconds of vehicle time, never below SIM_BAT_MIN_PCT; disarmed it
is full again; SIM_BAT_ENABLE 0 reports no battery. The voltage is BAT1_N_CELLS cells interpolated between
BAT1_V_EMPTY and BAT1_V_CHARGED. A test lowers SIM_BAT_DRAIN / SIM_BAT_MIN_PCT to get a low battery, the
same way it would on PX4 SITL.

SERVO_OUTPUT_RAW reports the outputs in PX4's PWM convention for the simulated outputs: motors
1000 + 1000 x command (0..1), servos 1500 + 500 x command (-1..1), 0 on unused channels.

Hooks in :mod:`sitl_bridge.vehicle.app`: ``self.battery = SimBattery()`` at boot, ``update()`` every step,
the SYS_STATUS battery fields and :data:`BUILDERS` for the two messages.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["SimBattery", "BUILDERS"]


@dataclass
class SimBattery:
    remaining: float = 1.0          # 0..1
    voltage_v: float = 0.0
    enabled: bool = True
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
        cells = int(param("BAT1_N_CELLS")) or 3  # 0 (PX4 default: unknown) -> 3S
        v_empty, v_full = float(param("BAT1_V_EMPTY")), float(param("BAT1_V_CHARGED"))
        self.voltage_v = cells * (v_empty + self.remaining * (v_full - v_empty))

    @property
    def pct(self) -> int:
        return int(round(self.remaining * 100)) if self.enabled else -1

    @property
    def millivolts(self) -> int:
        return int(round(self.voltage_v * 1000)) if self.enabled else 0


def _battery_status(veh: Any, _e: Any) -> dict[str, Any] | None:
    b = veh.battery
    if not b.enabled:
        return None
    mv = min(65534, b.millivolts)
    cells = min(10, int(veh.param("BAT1_N_CELLS")) or 3)
    volts = [mv // cells] * cells + [65535] * (10 - cells)
    return dict(id=0, battery_function=1, type=3, temperature=32767, voltages=volts[:10], current_battery=-1,
                current_consumed=-1, energy_consumed=-1, battery_remaining=b.pct, time_remaining=0,
                charge_state=1 if b.pct > 15 else 2, voltages_ext=[0, 0, 0, 0], mode=0, fault_bitmask=0)


def _servo_output_raw(veh: Any, _e: Any) -> dict[str, Any]:
    amap = veh.actuators.config
    raw = [0] * 16
    controls = getattr(veh, "_controls", None) or [0.0] * 16
    for ch in amap.motor_channels:
        raw[ch] = int(round(1000 + 1000 * float(controls[ch]))) if veh.commander.armed else 1000
    raw[amap.servo_channel] = int(round(1500 + 500 * float(controls[amap.servo_channel])))
    return dict(time_usec=veh.t_us & 0xFFFFFFFF, port=0, **{f"servo{k + 1}_raw": raw[k] for k in range(16)})


#: message name -> builder(vehicle, estimate) for ReferenceVehicle._build
BUILDERS: dict[str, Callable[[Any, Any], dict[str, Any] | None]] = {
    "BATTERY_STATUS": _battery_status, "SERVO_OUTPUT_RAW": _servo_output_raw,
}
