"""`tricopter-gcs inertia`: moments of inertia from the geometry (Section 3.1) beside Table 1's CAD values."""
from __future__ import annotations

import argparse
import sys

from tricopter_gcs.cli.main import add_json_option, add_vehicle_option, emit_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inertia", help="estimate the inertia from the geometry and compare with Table 1",
                       description="Cuboid fuselage plus three cylindrical motors at the rotor positions (Fig. 2).")
    add_vehicle_option(p)
    add_json_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.io import load_vehicle
    from tricopter_gcs.model.inertia import estimate_inertia

    v = load_vehicle(args.vehicle)
    est = estimate_inertia(v)
    rows = est.comparison(v)
    if args.json:
        emit_json({"vehicle": v.name, "rows": rows, "modelled_mass_kg": est.modelled_mass_kg,
                   "vehicle_mass_kg": v.mass_kg})
        return 0
    w = sys.stdout.write
    w(f"{'axis':<6}{'estimate kg m^2':>18}{'Table 1 (CAD)':>16}{'difference':>12}\n")
    for r in rows:
        w(f"J{r['axis']:<5}{r['estimate_kg_m2']:>18.4e}{r['table1_cad_kg_m2']:>16.4e}"
          f"{100 * r['relative_difference']:>11.1f}%\n")
    w(f"modelled mass m0 + 3 m1 = {est.modelled_mass_kg:.3f} kg (vehicle: {v.mass_kg:.3f} kg); "
      "the CAD values stay the default for flight\n")
    return 0
