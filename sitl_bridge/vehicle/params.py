"""The reference vehicle's parameters: the table it boots with, its file, and what the values set.

- :func:`vehicle_params`: PX4 v1.16's parameters with airframe 14001's values (from
  :mod:`tricopter_gcs.px4.airframe`, the one definition) as defaults, set up for indoor flight, plus the
  ``TRI_*`` controller gains;
- :func:`boot_param_server`: the parameter server at boot, with the saved ``<rootfs>/parameters.params``
  and the start-up values applied over the table (like PX4's ``parameters.bson`` and its
  ``PX4_PARAM_<NAME>`` overrides); :func:`save_params` writes the file atomically;
- :func:`apply_estimator_params` and :func:`actuator_map_of`: what the values mean to the estimator and
  to the output mapping.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Callable, Mapping

from sitl_bridge.actuators import ActuatorMap, ActuatorMapConfig
from sitl_bridge.vehicle.controller import gain_param_defaults
from sitl_bridge.vehicle.estimator import EstimatorConfig
from sitl_bridge.vehicle.param_defaults import default_px4_params
from sitl_bridge.vehicle.param_server import PX4ParamServer
from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.errors import InputError
from tricopter_gcs.io import load_gains, write_text_atomic
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.airframe import airframe_14001_params
from tricopter_gcs.px4.param_file import QgcHeader, format_qgc_params, parse_qgc_params
from tricopter_gcs.px4.params import PX4Param, ParamType

__all__ = ["PARAMS_FILE", "vehicle_params", "resolve_gains", "boot_param_server", "save_params",
           "apply_estimator_params", "actuator_map_of"]

log = logging.getLogger(__name__)

PARAMS_FILE = "parameters.params"

# extra parameters this vehicle uses that the PX4 table may lack: (type, default)
_EXTRA: dict[str, tuple[ParamType, int | float]] = {
    "COM_OBL_RC_ACT": (ParamType.INT32, 0), "SYS_FAILURE_EN": (ParamType.INT32, 0),
    "EKF2_MAG_DECL": (ParamType.REAL32, 0.0), "EKF2_MIN_RNG": (ParamType.REAL32, 0.1),
    "EKF2_OF_QMIN_GND": (ParamType.INT32, 0), "EKF2_OF_QMIN": (ParamType.INT32, 1),
    "TRI_USE_GT": (ParamType.INT32, 0),
}

#: the parameters PX4 derives its output mapping from (output functions, tilt servo, thrust model)
_OUTPUT_PARAMS = tuple(f"PWM_MAIN_FUNC{n}" for n in range(1, 17)) + ("CA_SV_TL0_MINA", "CA_SV_TL0_MAXA",
                                                                      "CA_SV_TL0_TD", "THR_MDL_FAC")


def resolve_gains(spec: str | None) -> CascadeGains:
    """``tuned`` (default), ``paper`` or a gain file."""
    return load_gains(spec or "tuned")


def vehicle_params(vehicle: TricopterParams, gains: CascadeGains) -> list[PX4Param]:
    """The vehicle's parameter table: PX4 v1.16 parameters with the tricopter airframe's values set as
    defaults (as airframe 14001's ``param set-default`` lines do) plus the ``TRI_*`` controller gains.

    One airframe default differs from PX4's own default on purpose: EKF2_NOAID_TOUT = 1 s (PX4: 5 s). The
    simulated vehicle has no drag, so 5 s of inertial dead reckoning after a flow loss lets a gyro-bias
    tilt error build up a velocity that nothing brakes; after 1 s the position is declared invalid and
    the land failsafe starts, as PX4 does after its timeout."""
    base = {p.name: p for p in default_px4_params("1.16").values()}
    for name, (t, v) in _EXTRA.items():
        base.setdefault(name, PX4Param(name, v, t))
    # PX4's airframe 14001 with this vehicle's rotor positions, set up for indoor flight (flow and range, no GPS)
    airframe: dict[str, int | float] = {
        **airframe_14001_params(vehicle), "EKF2_GPS_CTRL": 0, "EKF2_OF_CTRL": 1, "EKF2_HGT_REF": 2,
        "EKF2_RNG_CTRL": 2, "EKF2_NOAID_TOUT": 1000000, "SYS_HAS_GPS": 0, "SYS_HAS_NUM_DIST": 1, "SYS_HAS_NUM_OF": 1,
        "COM_ARM_WO_GPS": 1,
    }
    out = dict(base)
    for name, v in airframe.items():
        if name in out:
            out[name] = PX4Param(name, v, out[name].type)
        else:
            out[name] = PX4Param(name, v, ParamType.INT32 if isinstance(v, int) else ParamType.REAL32)
    for name, v in gain_param_defaults(gains).items():
        out[name] = PX4Param(name, v, ParamType.REAL32)
    return [out[n] for n in sorted(out)]


def boot_param_server(table: list[PX4Param], saved_path: Path, initial: Mapping[str, PX4Param] | None,
                      system_id: int, component_id: int,
                      on_change: Callable[[PX4Param], None]) -> PX4ParamServer:
    """The parameter server at boot: ``table``, then the values saved in ``saved_path`` (when it exists and
    reads), then ``initial`` (the start-up values; None at a reboot). Values of unknown names or another type are skipped with a
    warning, like an unreadable file."""
    server = PX4ParamServer(table, system_id=system_id, component_id=component_id, on_change=on_change)
    if saved_path.exists():
        try:
            saved, _ = parse_qgc_params(saved_path.read_text("utf-8"), str(saved_path))
            skipped = server.load_snapshot(saved)
            if skipped:
                log.warning("saved parameters not applied (unknown or other type): %s", ", ".join(skipped))
        except InputError as exc:
            log.warning("ignoring unreadable parameter file: %s", exc)
    if initial:
        skipped = server.load_snapshot(initial)
        if skipped:
            log.warning("start-up parameters not applied (unknown or other type): %s", ", ".join(skipped))
    return server


def save_params(server: PX4ParamServer, path: Path) -> None:
    """The server's values as a QGC parameter file, written atomically."""
    write_text_atomic(path, format_qgc_params(server.snapshot(), QgcHeader(version="1.16.0 official")))


def apply_estimator_params(cfg: EstimatorConfig, server: PX4ParamServer) -> None:
    """The EKF2_* / SENS_FLOW_MAXR values into the estimator's settings (PX4's defaults for unused ones)."""
    p = server.value
    used = server.used_names()
    cfg.mag_decl_rad = math.radians(float(p("EKF2_MAG_DECL")))
    cfg.flow_min_quality = int(p("EKF2_OF_QMIN"))
    cfg.flow_max_rate_rad_s = float(p("SENS_FLOW_MAXR")) if "SENS_FLOW_MAXR" in used else 8.0
    cfg.range_ground_m = float(p("EKF2_MIN_RNG"))
    cfg.noaid_timeout_s = float(p("EKF2_NOAID_TOUT")) * 1e-6 if "EKF2_NOAID_TOUT" in used else 5.0


def actuator_map_of(vehicle: TricopterParams, server: PX4ParamServer) -> ActuatorMap:
    """The output mapping as PX4 derives it from its parameters; the bridge builds the same
    :class:`ActuatorMapConfig` from the same values (its ``--px4-params``)."""
    used = set(server.used_names())
    values = {n: float(server.value(n)) for n in _OUTPUT_PARAMS if n in used}
    values.setdefault("THR_MDL_FAC", 0.0)
    return ActuatorMap(vehicle, ActuatorMapConfig.from_px4_params(values))
