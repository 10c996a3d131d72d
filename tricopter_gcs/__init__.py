"""tricopter-gcs: a single-tilt tricopter from its physical model to a flying, logged, analysed PX4 vehicle.

Pipeline stages, one package each:
- ``tricopter_gcs.model``: vehicle definition, nonlinear model (eqs. 1-11), linearisation, allocation;
- ``tricopter_gcs.control``: the paper's cascaded PID (Section 4.3) and gain sets;
- ``tricopter_gcs.sim``: closed-loop simulation, the paper's scenario, fidelity claims, tuning, Monte Carlo;
- ``tricopter_gcs.px4``: PX4 knowledge as pure data transforms (parameters, allocation, mixers);
- ``tricopter_gcs.link``: MAVLink (the only user of pymavlink);
- ``tricopter_gcs.analysis``: ULog analysis (the only user of pyulog);
- ``sitl_bridge``: the HIL/SITL plant and the PX4-compatible reference vehicle (separate package).
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
