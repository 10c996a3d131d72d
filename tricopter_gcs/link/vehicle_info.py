"""Who the vehicle is: ids from its HEARTBEAT, firmware version and capabilities from AUTOPILOT_VERSION
(:func:`vehicle_info`), and the vehicle-type names of QGroundControl's .params header."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tricopter_gcs.link.protocol import MavLink

__all__ = ["VehicleInfo", "vehicle_info", "vehicle_type_name"]


@dataclass(frozen=True)
class VehicleInfo:
    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    flight_sw_version: int | None
    capabilities: int | None

    @property
    def version_string(self) -> str | None:
        """PX4's ``1.16.0 official`` form of flight_sw_version (None when unknown)."""
        v = self.flight_sw_version
        if v is None:
            return None
        kind = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}.get(v & 0xFF, "dev")
        return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF} {kind}"

    @property
    def px4_version(self) -> str | None:
        v = self.flight_sw_version
        return None if v is None else f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}"

    @property
    def bytewise(self) -> bool | None:
        return None if self.capabilities is None else bool(self.capabilities & 0x10)

    def to_dict(self) -> dict:
        return {"system_id": self.system_id, "component_id": self.component_id, "autopilot": self.autopilot,
                "vehicle_type": self.vehicle_type, "version": self.version_string,
                "capabilities": self.capabilities}


_VEHICLE_TYPE_NAMES = {1: "Fixed Wing", 2: "Multi-Rotor", 13: "Multi-Rotor", 14: "Multi-Rotor", 15: "Multi-Rotor",
                       4: "Helicopter", 19: "VTOL", 20: "VTOL", 21: "VTOL", 22: "VTOL", 10: "Rover", 12: "Boat"}


def vehicle_type_name(t: int) -> str:
    return _VEHICLE_TYPE_NAMES.get(int(t), "Generic")


def vehicle_info(link: MavLink, timeout_s: float = 1.5) -> VehicleInfo:
    """Ids from the heartbeat and version/capabilities from AUTOPILOT_VERSION (None fields if silent)."""
    av = link.request_autopilot_version(timeout_s=timeout_s)
    return VehicleInfo(link.target_system, link.target_component, link.autopilot, link.vehicle_type,
                       None if av is None else int(av.flight_sw_version),
                       None if av is None else int(av.capabilities))
