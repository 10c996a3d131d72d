"""`tricopter-gcs fit-thrust FILE.csv`: kt and kd from thrust-stand data (Section 3.2, Fig. 4)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tricopter_gcs.cli.main import add_json_option, emit_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit-thrust", help="fit kt and kd from thrust-stand CSV data",
                       description="Least-squares slopes through the origin of thrust and drag torque against "
                       "omega^2. CSV columns: speed_rad_s or speed_rpm, thrust_n, torque_nm.")
    p.add_argument("csv", metavar="FILE.csv")
    p.add_argument("--plot", metavar="FILE.png", help="write a plot like the paper's Fig. 4")
    add_json_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs.io import read_text
    from tricopter_gcs.model.thrust_fit import fit_thrust, parse_thrust_csv

    if args.plot:
        from tricopter_gcs.io import check_output_file

        check_output_file(args.plot, "--plot")
    path = Path(args.csv)
    fit = fit_thrust(parse_thrust_csv(read_text(path), str(path)))
    d = fit.to_dict()
    if args.plot:
        from tricopter_gcs import plots

        d["plot"] = str(plots.plot_thrust_fit(fit, Path(args.plot)))
    if args.json:
        emit_json(d)
        return 0
    w = sys.stdout.write
    w(f"kt = {fit.kt_n_per_rad2_s2:.6g} N/(rad/s)^2   R^2 = {fit.r2_thrust:.5f}   "
      f"rms residual {d['thrust_residual_rms_n']:.4g} N\n")
    w(f"kd = {fit.kd_nm_per_rad2_s2:.6g} N m/(rad/s)^2 R^2 = {fit.r2_torque:.5f}   "
      f"rms residual {d['torque_residual_rms_nm']:.4g} N m\n")
    w(f"{d['rows']} rows from {path}\n")
    if args.plot:
        w(f"wrote {d['plot']}\n")
    return 0
