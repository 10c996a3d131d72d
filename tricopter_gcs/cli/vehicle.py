"""`tricopter-gcs vehicle show [paper]` and `vehicle check FILE`: the vehicle file to start from, and its check.

``show`` prints a built-in vehicle TOML exactly as shipped (with its comments: every key names its unit and
its source), to be redirected into a file and edited: ``tricopter-gcs vehicle show > my.toml``. ``check``
loads a vehicle file as every other command does and prints what follows from it (weight, hover thrust and
rotor speeds, thrust margin, tilt, roll, inertia, landing gear); a bad file is one line naming the file and
key, exit 2.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from tricopter_gcs.cli.main import add_json_option, emit_json
from tricopter_gcs.errors import InputError

__all__ = ["register", "run", "summary"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("vehicle", help="print the built-in vehicle file to start from; check a vehicle file",
                              description="The vehicle TOML every command takes with --vehicle.")
    sub = p.add_subparsers(dest="vehicle_command", metavar="ACTION", required=True)
    ps = sub.add_parser("show", help="print a built-in vehicle TOML (to edit: vehicle show > my.toml)")
    ps.add_argument("name", nargs="?", default="paper", metavar="NAME",
                    help="built-in vehicle (default and only one: paper)")
    ps.set_defaults(func=run)
    pc = sub.add_parser("check", help="validate a vehicle file and print what follows from it")
    pc.add_argument("file", metavar="FILE", help="vehicle TOML (or 'paper')")
    add_json_option(pc)
    pc.set_defaults(func=run)


def builtin_names() -> list[str]:
    from importlib import resources

    return sorted(p.name[:-5] for p in resources.files("tricopter_gcs").joinpath("vehicles").iterdir()
                  if p.name.endswith(".toml"))


def summary(v: Any) -> dict:
    """What follows from vehicle ``v``: the numbers a user checks a new vehicle file by. SI units."""
    from tricopter_gcs.model.allocation import hover_trim

    ht = hover_trim(v)
    t_max = v.rotor_thrust_max_n
    hover_frac = [t / t_max for t in ht.rotor_thrust_n]
    return {
        "name": v.name,
        "source": v.source,
        "mass_kg": v.mass_kg,
        "weight_n": v.weight_n,
        "arm_length_m": v.arm_length_m,
        "rotor_thrust_max_n": t_max,
        "thrust_to_weight": 3 * t_max / v.weight_n,
        "hover_rotor_thrust_n": list(ht.rotor_thrust_n),
        "hover_thrust_fraction": hover_frac,
        "hover_omega_rad_s": list(ht.omega_rad_s),
        "hover_tilt_deg": math.degrees(ht.alpha_rad),
        "hover_roll_deg": math.degrees(ht.roll_rad),
        "inertia_diag_kg_m2": [v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2],
        "tilt_range_deg": [math.degrees(v.tilt_min_rad), math.degrees(v.tilt_max_rad)],
        "landing_gear_feet": v.gear.n_feet,
        "tipping_angle_deg": math.degrees(v.gear.tipping_angle_rad()),
    }


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.io import builtin_path, load_vehicle

    if args.vehicle_command == "show":
        names = builtin_names()
        if args.name not in names:
            raise InputError(f"vehicle {args.name!r}: not built in (built in: {', '.join(names)}); "
                             "a file of your own is checked with 'tricopter-gcs vehicle check FILE'")
        sys.stdout.write(builtin_path("vehicles", args.name).read_text(encoding="utf-8"))
        return 0
    v = load_vehicle(args.file)
    s = summary(v)
    if args.json:
        emit_json({"command": "vehicle check", "ok": True, **s})
        return 0
    w = sys.stdout.write
    f3 = lambda xs, k=1.0, fmt=".3f": ", ".join(f"{x * k:{fmt}}" for x in xs)  # noqa: E731
    w(f"{s['source']}: ok, vehicle '{s['name']}'\n")
    w(f"  mass {s['mass_kg']:.3f} kg, weight {s['weight_n']:.3f} N, arm {s['arm_length_m']:.4f} m\n")
    w(f"  rotor thrust max {s['rotor_thrust_max_n']:.3f} N each, thrust/weight {s['thrust_to_weight']:.2f}\n")
    w(f"  hover: rotor thrust {f3(s['hover_rotor_thrust_n'])} N ({f3(s['hover_thrust_fraction'], 100, '.1f')} % "
      f"of max), speeds {f3(s['hover_omega_rad_s'], 1, '.0f')} rad/s\n")
    w(f"  hover: tail tilt {s['hover_tilt_deg']:+.2f} deg, roll {s['hover_roll_deg']:+.2f} deg "
      f"(tilt range {s['tilt_range_deg'][0]:g}..{s['tilt_range_deg'][1]:g} deg)\n")
    w(f"  inertia diag {f3(s['inertia_diag_kg_m2'], 1e3, '.3f')} g m^2; {s['landing_gear_feet']} feet, tips over at "
      f"{s['tipping_angle_deg']:.1f} deg\n")
    if max(s["hover_thrust_fraction"]) > 0.8:
        sys.stderr.write(f"warning: {s['source']}: hover needs {max(s['hover_thrust_fraction']) * 100:.0f} % of a "
                         "rotor's maximum thrust: little margin to climb or to control\n")
    return 0
