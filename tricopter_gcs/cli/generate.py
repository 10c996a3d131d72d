"""`tricopter-gcs generate`: the PX4 configuration (parameters, control allocation, legacy mixer) of a vehicle.

Everything is computed and validated in memory (``tricopter_gcs.px4.generate``, with the simulation check
``tricopter_gcs.sim.gain_check`` unless --no-sim) before the first file is written, so a failure writes nothing. Files go to ``DIR/mixer/`` and ``DIR/px4_params/``.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shlex
import sys
from pathlib import Path

from tricopter_gcs.errors import InputError

__all__ = ["register", "run"]


#: the published gains' closed velocity loop has eigenvalues +2.17 +- 9.78j on the roll/y chain (SI units,
#: linearised; the nonlinear model shows the same 1.6 Hz limit cycle): see docs/paper-fidelity.md
PAPER_GAINS_WARNING = (
    "WARNING: --gains paper: the paper's published gains (Tables 2-5) are UNSTABLE on the roll/y chain "
    "(a 1.6 Hz growing oscillation in the model): do not fly them. The default, --gains tuned, flies.\n")


def register(sub: argparse._SubParsersAction) -> None:
    from tricopter_gcs.cli.main import add_json_option, add_vehicle_option

    p = sub.add_parser(
        "generate",
        help="generate PX4 parameter, airframe and mixer files from the model",
        description="Generate the PX4 configuration of the vehicle: control allocation (CA_*), output "
        "functions, the gain set converted to PX4's parameters (with formulas), QGC .params, NSH script, "
        "airframe file and the legacy mixer. Nothing is written unless everything validates.",
    )
    add_vehicle_option(p)
    p.add_argument("--gains", default="tuned", metavar="tuned|paper|FILE",
                   help="gain set (default: tuned, the set that flies; 'paper' is the published Tables 2-5, "
                        "unstable on the roll/y chain: kept to reproduce the paper)")
    p.add_argument("--px4", default="1.16", metavar="VERSION", help="PX4 version: 1.14, 1.15 or 1.16 (default 1.16)")
    p.add_argument("--options", default=None, metavar="FILE",
                   help="TOML file with a [px4_output] table (outputs, PWM limits, servo timer; see docs)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (mixer/ and px4_params/ go inside)")
    p.add_argument("--no-sim", action="store_true", help="skip the step-response and hover-trim simulations")
    add_json_option(p)
    p.set_defaults(func=run)


def _input_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None


def _resolve_path(kind: str, spec: str) -> Path:
    from tricopter_gcs.io import builtin_path

    if os.sep not in spec and not spec.endswith(".toml") and builtin_path(kind, spec).is_file():
        return builtin_path(kind, spec)
    return Path(spec)


def run(args: argparse.Namespace) -> int:
    from tricopter_gcs import __version__
    from tricopter_gcs.io import check_output_dir, load_gains, load_vehicle, read_toml, write_text_atomic
    from tricopter_gcs.px4.airframe import OutputOptions, options_from_mapping
    from tricopter_gcs.px4.generate import Provenance, generate
    from tricopter_gcs.px4.metadata import normalise_version
    from tricopter_gcs.sim.gain_check import check_generated

    version = normalise_version(args.px4)  # fail early on an unknown version
    check_output_dir(args.out)  # before the simulations
    if args.gains == "paper":
        sys.stderr.write(PAPER_GAINS_WARNING)
    vehicle = load_vehicle(args.vehicle)
    gains = load_gains(args.gains)
    opts = OutputOptions()
    opt_bytes = b""
    if args.options:
        opts = options_from_mapping(read_toml(args.options), source=str(args.options))
        opt_bytes = _input_bytes(Path(args.options))

    veh_bytes = _input_bytes(_resolve_path("vehicles", args.vehicle))
    gain_bytes = _input_bytes(_resolve_path("gains", args.gains))
    ver_b = version.encode()
    mixer_hash = hashlib.sha256(veh_bytes + b"\0" + opt_bytes + b"\0" + ver_b).hexdigest()
    full_hash = hashlib.sha256(veh_bytes + b"\0" + gain_bytes + b"\0" + opt_bytes + b"\0" + ver_b).hexdigest()
    base = ["tricopter-gcs", "generate", "--vehicle", args.vehicle]
    opt_part = ["--options", args.options] if args.options else []
    prov = Provenance(
        command=shlex.join(base + ["--gains", args.gains, "--px4", version] + opt_part),
        tool_version=__version__,
        input_sha256=full_hash,
        mixer_command=shlex.join(base + ["--px4", version] + opt_part) + " (mixer files: vehicle and outputs only)",
        mixer_input_sha256=mixer_hash,
    )
    result = generate(vehicle, gains, version, opts, prov, check=None if args.no_sim else check_generated)

    out = Path(args.out)
    # the output subfolders (a file named mixer/ in --out) are refused before the first file is written
    for rel in sorted({str(Path(r).parent) for r in result.files}):
        check_output_dir(out / rel)
    written = []
    for rel, text in result.files.items():
        try:
            written.append(str(write_text_atomic(out / rel, text)))
        except OSError as exc:
            raise InputError(f"{out / rel}: cannot write: {exc.strerror} ({len(written)} files written before)") from None

    if args.json:
        from tricopter_gcs.cli.main import emit_json

        emit_json({"out": str(out), "written": written, **result.summary})
    else:
        s = result.summary
        ht = s["hover_trim"]
        lines = [
            f"PX4 v{s['px4_version']} configuration for {s['vehicle']} with gains '{s['gains']}': "
            f"{s['n_params']} parameters",
            f"hover: tilt {ht['alpha_rad']:.4f} rad, motors {', '.join(f'{m:.4f}' for m in ht['motor_command'])}, "
            f"servo {ht['servo_command']:+.4f}, MPC_THR_HOVER {ht['thrust_hover']:.4f}",
            "G [N m per unit]: " + ", ".join(f"{k} {v:.4f}" for k, v in s["torque_gain_nm"].items()),
        ]
        for a in s["approximations"]:
            lines.append(f"approximation: {a}")
        hv = s["simulation"].get("hover") if s["simulation"] else None
        if hv:
            lines.append(f"hover hold in PX4's structure: yaw integrator {hv['yaw_integrator']:+.4f} of limit "
                         f"{hv['yaw_int_limit']:g}, {'settled' if hv['settled'] else 'NOT settled'}")
        lines += [f"wrote {w}" for w in written]
        sys.stdout.write("\n".join(lines) + "\n")
    return 0
