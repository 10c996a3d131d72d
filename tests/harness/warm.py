"""Compile the numba kernels once, before the workers start: on a fresh checkout (CI) every process of the
first minutes (bridges, reference vehicles, reports, each a subprocess) would otherwise compile the same kernels
at once, minutes of CPU on a 2-core machine. With a warm cache this takes a few seconds (the imports)."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness.paths import env

#: what compiles each group of kernels: the model and closed loop (simulate), the PX4 allocation and the
#: PX4-structure check (generate), the bridge's plant and the reference vehicle's estimator and controller
_PLANT_AND_VEHICLE = """
from types import SimpleNamespace
from sitl_bridge.bridge import _warm_up_kernels
from sitl_bridge.plant import PlantConfig
from sitl_bridge.vehicle.app import ReferenceVehicle
from tricopter_gcs.io import load_gains, load_vehicle
v = load_vehicle("paper")
_warm_up_kernels(v, PlantConfig())
ReferenceVehicle._warm_up(SimpleNamespace(vehicle=v, gains=load_gains("tuned")))
"""


def warm_kernels() -> str:
    """Run the three warm-ups side by side; a line saying how long they took (a failure is left to the tests
    that use the same code, which then say why)."""
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="tricopter-warm-") as tmp:
        cli = [sys.executable, "-m", "tricopter_gcs.cli"]
        cmds = [cli + ["simulate", "--out", str(Path(tmp) / "sim"), "--json"],
                cli + ["generate", "--out", str(Path(tmp) / "gen")],
                [sys.executable, "-c", _PLANT_AND_VEHICLE]]
        procs = [subprocess.Popen(c, cwd=tmp, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for c in cmds]
        codes = [p.wait(timeout=600) for p in procs]
    return f"kernels warmed in {time.monotonic() - t0:.1f} s (exit codes {codes})"
