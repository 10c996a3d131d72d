"""tricopter-gcs: a single-tilt tricopter from its physical model to a flying, logged, analysed PX4 vehicle.

Pipeline stages, one package each:
- ``tricopter_gcs.model``: vehicle definition, nonlinear model (eqs. 1-11), linearisation, allocation;
- ``tricopter_gcs.control``: the paper's cascaded PID (Section 4.3) and gain sets;
- ``tricopter_gcs.sim``: closed-loop simulation, the paper's scenario, fidelity claims, tuning, Monte Carlo;
- ``tricopter_gcs.px4``: PX4 knowledge as pure data transforms (parameters, allocation, mixers);
- ``tricopter_gcs.link``: MAVLink (the only user of pymavlink);
- ``tricopter_gcs.analysis``: ULog analysis (the only user of pyulog);
- ``sitl_bridge``: the HIL/SITL plant and the PX4-compatible reference vehicle (separate package).

Importing the package points numba's on-disk kernel cache at the user's cache folder (unless the user
set ``NUMBA_CACHE_DIR``): compiled kernels never go into the installed package, so a read-only install
works and an upgrade or an editable install over it leaves nothing behind.
"""
from __future__ import annotations

import os
import sys

__version__ = "0.1.0"

__all__ = ["__version__", "kernel_cache_dir"]


def kernel_cache_dir() -> str:
    """The folder for compiled numba kernels: ``$NUMBA_CACHE_DIR`` if set, else the platform's per-user
    cache folder (``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux, ``~/Library/Caches`` on macOS,
    ``%LOCALAPPDATA%`` on Windows) plus ``tricopter-gcs/numba-<python version>``."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return env
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.join(os.path.expanduser("~"), "AppData", "Local")
    elif sys.platform == "darwin":
        base = os.path.join(os.path.expanduser("~"), "Library", "Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "tricopter-gcs", f"numba-py{sys.version_info[0]}{sys.version_info[1]}")


# numba reads NUMBA_CACHE_DIR when it is first imported; every kernel module imports this package first
os.environ.setdefault("NUMBA_CACHE_DIR", kernel_cache_dir())
