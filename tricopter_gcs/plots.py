"""The PNG plots and the result files of ``simulate`` and ``fit-thrust``: the paper's figures 4 and 6-8, the
time-series CSV and the fidelity table (Markdown) from their result dataclasses. The project's one matplotlib
entry (``_plt``, ``_save``: lazily imported, non-interactive Agg backend), also for the hover-test plots."""
from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from tricopter_gcs.io import write_bytes_atomic, write_text_atomic

__all__ = ["write_timeseries_csv", "plot_position", "plot_attitude", "plot_inputs", "plot_thrust_fit",
           "fidelity_markdown", "figure_png"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def write_timeseries_csv(result, path: Path) -> Path:
    cols = result.columns
    lines = [",".join(cols)]
    for row in result.data:
        lines.append(",".join(f"{x:.9g}" for x in row))
    return write_text_atomic(path, "\n".join(lines) + "\n")


def _styles(i: int) -> dict:
    return [{"lw": 1.6}, {"lw": 1.2, "ls": "--"}, {"lw": 1.0, "ls": ":"}][i % 3]


def _result_rows(results: Sequence, rows: Sequence[tuple[str, float, str]], title: str):
    """One panel per (column, sign, y label), stacked, each with every result (a line style per gain set)."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 7), sharex=True)
    for i, r in enumerate(results):
        for ax, (col, sign, label) in zip(axes, rows):
            ax.plot(r.t_s, sign * r.col(col), label=r.gains.name, **_styles(i))
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    axes[0].legend(title="gain set")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig, axes


def plot_position(results: Sequence, path: Path) -> Path:
    """Fig. 6 equivalent: x, y and altitude (-z) for each result."""
    fig, axes = _result_rows(results, (("x_m", 1, "x [m]"), ("y_m", 1, "y [m]"), ("z_m", -1, "altitude -z [m]")),
                             "Position in the inertial (NED) frame (cf. paper Fig. 6)")
    sc = results[0].scenario
    axes[0].axhline(sc.target_ned_m[0], color="k", lw=0.6, alpha=0.5)
    axes[2].axhline(-sc.target_ned_m[2], color="k", lw=0.6, alpha=0.5)
    return _save(fig, path)


def plot_attitude(results: Sequence, path: Path) -> Path:
    """Fig. 7 equivalent: roll, pitch, yaw."""
    fig, _ = _result_rows(results, [(c, 1, c.replace("_rad", " [rad]")) for c in ("roll_rad", "pitch_rad", "yaw_rad")],
                          "Attitude (cf. paper Fig. 7)")
    return _save(fig, path)


def plot_inputs(results: Sequence, path: Path) -> Path:
    """Fig. 8 equivalent: u_z, torques, rotor speeds and tilt."""
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    ax = axes.ravel()
    for i, r in enumerate(results):
        st = _styles(i)
        ax[0].plot(r.t_s, r.col("fz_n"), label=f"{r.gains.name}", **st)
        for j, c in enumerate(("tau_x_nm", "tau_y_nm", "tau_z_nm")):
            ax[1 + j].plot(r.t_s, r.col(c), label=r.gains.name, **st)
        for k in (1, 2, 3):
            ax[4].plot(r.t_s, r.col(f"omega{k}_rad_s"), label=f"{r.gains.name} w{k}", **st)
        ax[5].plot(r.t_s, r.col("alpha_rad"), label=r.gains.name, **st)
    for a, lab in zip(ax, ("F_z = u_z [N]", "tau_x [N m]", "tau_y [N m]", "tau_z [N m]", "rotor speed [rad/s]",
                           "tilt alpha [rad]")):
        a.set_ylabel(lab)
        a.grid(True, alpha=0.3)
    for a in ax[1:4]:
        a.axhline(0.05, color="r", lw=0.6, alpha=0.5)
        a.axhline(-0.05, color="r", lw=0.6, alpha=0.5)
    ax[0].axhline(-results[0].vehicle.weight_n, color="k", lw=0.6, alpha=0.5)
    ax[4].axhline(results[0].vehicle.omega_max_rad_s, color="r", lw=0.6, alpha=0.5)
    ax[0].legend(fontsize=7)
    ax[4].legend(fontsize=6, ncol=2)
    for a in ax[4:]:
        a.set_xlabel("t [s]")
    fig.suptitle("Control inputs and rotor speeds (cf. paper Fig. 8; red: +-0.05 N m and omega_max)")
    return _save(fig, path)


def plot_thrust_fit(fit, path: Path) -> Path:
    """Fig. 4 equivalent: thrust and drag torque against omega^2 with the fitted lines."""
    plt = _plt()
    d = fit.data
    w2 = d.speed_rad_s**2
    xs = np.linspace(0, float(np.max(w2)) * 1.05, 50)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    axes[0].plot(w2, d.thrust_n, "o", ms=4, label="data")
    axes[0].plot(xs, fit.kt_n_per_rad2_s2 * xs, "-", label=f"kt = {fit.kt_n_per_rad2_s2:.4g}, R^2 = {fit.r2_thrust:.4f}")
    axes[0].set_xlabel("omega^2 [rad^2/s^2]")
    axes[0].set_ylabel("thrust [N]")
    axes[1].plot(w2, d.torque_nm, "o", ms=4, label="data")
    axes[1].plot(xs, fit.kd_nm_per_rad2_s2 * xs, "-", label=f"kd = {fit.kd_nm_per_rad2_s2:.4g}, R^2 = {fit.r2_torque:.4f}")
    axes[1].set_xlabel("omega^2 [rad^2/s^2]")
    axes[1].set_ylabel("drag torque [N m]")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend()
    fig.suptitle("Thrust and drag-torque constants (cf. paper Fig. 4)")
    return _save(fig, path)


def _fmt(x) -> str:
    if isinstance(x, float):
        return "n/a" if math.isnan(x) else f"{x:.4g}"
    return str(x)


def _md_cell(x) -> str:
    """A Markdown table cell: ``|`` escaped (a claim about ``|tau|`` would split the row), newlines as spaces."""
    return _fmt(x).replace("|", "\\|").replace("\n", " ")


def fidelity_markdown(summaries: Sequence[dict], loop_reports: dict[str, list]) -> str:
    """The fidelity table (every Section 5 claim beside each gain set's simulated value) and the eigenvalues."""
    names = [s["gain_set"] for s in summaries]
    lines = ["# Fidelity to the paper's Section 5", "",
             "| claim | paper | " + " | ".join(f"{_md_cell(n)}: simulated | {_md_cell(n)}: verdict" for n in names) + " |",
             "|---|---|" + "---|---|" * len(names)]
    for i, c in enumerate(summaries[0]["claims"]):
        row = [c["claim"], c["paper"]]
        for s in summaries:
            ci = s["claims"][i]
            row += [ci["simulated"], ci["verdict"]]
        lines.append("| " + " | ".join(_md_cell(x) for x in row) + " |")
    lines += ["", "## Closed-loop eigenvalues of each linearised loop (eq. 12), loops closed from the inside out", ""]
    for name, reps in loop_reports.items():
        lines += [f"### gain set `{name}`", "", "| axis | loops closed | stable | max Re [1/s] | min damping |",
                  "|---|---|---|---|---|"]
        for r in reps:
            lines.append(f"| {r['axis']} | {r['loops_closed']} | {'yes' if r['stable'] else 'NO'} | "
                         f"{r['max_real_part_1_s']:.3f} | {r['min_damping_ratio']:.3f} |")
        lines.append("")
    return "\n".join(lines) + "\n"

