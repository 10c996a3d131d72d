"""Speed of the PX4-structure flight simulation and of a full `generate` (prints its figures).

Usage: python benchmarks/bench_px4_flight_sim.py
"""
from __future__ import annotations

import time

import numpy as np

from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.px4.airframe import ca_params, px4_hover_trim
from tricopter_gcs.px4.allocation import build_mix, geometry_from_params
from tricopter_gcs.px4.gain_conversion import convert_gains
from tricopter_gcs.px4.generate import generate
from tricopter_gcs.px4.metadata import param_table
from tricopter_gcs.sim.gain_check import check_generated
from tricopter_gcs.sim.px4_structure import flight_params, simulate_px4


def main() -> None:
    v = load_vehicle()
    g = load_gains("paper")
    mix = build_mix(geometry_from_params(ca_params(v)))
    trim = px4_hover_trim(v, mix)
    conv = convert_gains(g, v, mix, trim, "1.16")
    params = dict(ca_params(v), **conv.params)
    fp = flight_params(params, mix, {n: m.default for n, m in param_table("1.16").items()})
    x0 = np.zeros(12)
    x0[2] = -0.45
    t0 = time.perf_counter()
    simulate_px4(v, fp, (0.25, 0.0, -0.45, 0.0), 1.0, x0)
    t_first = time.perf_counter() - t0
    n = 5
    t0 = time.perf_counter()
    for _ in range(n):
        simulate_px4(v, fp, (0.25, 0.0, -0.45, 0.0), 60.0, x0)
    t_run = (time.perf_counter() - t0) / n
    print(f"first call (load/compile): {t_first:.2f} s")
    print(f"60 s of flight at 1 kHz physics / 250 Hz PX4 loops: {t_run * 1e3:.1f} ms "
          f"({60.0 / t_run:.0f}x real time)")
    t0 = time.perf_counter()
    generate(v, g, "1.16", check=check_generated)
    print(f"generate() with all checks (4 steps x 2 structures x 20 s, 30 s hover): "
          f"{time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
