"""The model's prediction of a logged flight: the specific force and angular acceleration that
``tricopter_gcs.model.dynamics.wrench`` gives for the logged actuators (:func:`predict`), on the rows and
intervals of a :class:`~tricopter_gcs.analysis.flight_data.FlightData`. Pure (no I/O).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from tricopter_gcs.analysis.flight_data import FlightData, interval_mean
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["predict", "gyroscopic_torque"]


@njit(cache=True)
def _wrench_rows(w, al, p):
    out = np.empty((w.shape[0], 6))
    for k in range(w.shape[0]):
        out[k] = wrench(w[k, 0], w[k, 1], w[k, 2], al[k], p)
    return out


def _inertia(v: TricopterParams) -> np.ndarray:
    """The principal moments of inertia (Jxx, Jyy, Jzz), kg m^2."""
    return np.array([v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2])


def gyroscopic_torque(gyro: np.ndarray, v: TricopterParams) -> np.ndarray:
    """-w x (J w) per row (n, 3), N m, for the measured body rates (a missing rate counts as 0)."""
    om = np.nan_to_num(gyro)
    return -np.cross(om, om * _inertia(v))


def predict(fd: FlightData, v: TricopterParams, alpha: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model specific force (n, 3) and angular acceleration (n, 3) from the logged actuators, averaged over
    each actuator interval like the measurements."""
    p = v.to_array()
    al = fd.alpha_cmd if alpha is None else alpha
    wr = _wrench_rows(np.ascontiguousarray(fd.w, dtype=np.float64), np.ascontiguousarray(al, dtype=np.float64), p)
    sf = wr[:, :3] / v.mass_kg
    dom = (wr[:, 3:] + gyroscopic_torque(fd.gyro, v)) / _inertia(v)
    return interval_mean(sf), interval_mean(dom)
