"""The paper's physical cascaded-PID gains as PX4 multicopter parameters, with every formula stated.

Plant side (PX4's units): the rate controller outputs a normalised torque c (vehicle_torque_setpoint); PX4's
allocation (``px4.allocation``) turns it into motor thrusts and a servo command, and the vehicle turns those
into a physical torque. ``G_axis`` [N m per unit c] is the slope of that chain at the hover trim, computed
through the project's implementation of PX4's allocation, the stated thrust and servo model
(``px4.airframe``) and the model's eq. (8) (central difference), so

    torque [N m] = G_axis * c.

Controller side: PX4's rate law is c = K (P e + I int(e) - D d(omega)/dt) (MC_*RATE_K scales P, I, D), its
attitude law is P-only (rate_sp = MC_*_P * attitude error), and its position law is P position -> PID
velocity -> acceleration (m/s^2) -> thrust (via MPC_THR_HOVER) and tilt (atan(a/g)).

Conversions (paper gains as in ``control.gains``: rate N m/(rad/s); attitude (rad/s)/rad; velocity
rad/(m/s); position x,y (m/s)/m; position z N/m):

* Attitude D folded into the rate loop (exact for the P and D paths): the paper's rate set-point
  kp_a e + ki_a int(e) - kd_a omega feeds u = kp_r (rate_sp - omega) + ki_r int(rate_sp - omega) - kd_r d omega;
  with ki_a dropped this equals PX4's law with MC_x_P = kp_a / (1 + kd_a), P = kp_r (1 + kd_a) / (K G),
  I = ki_r (1 + kd_a) / (K G), D = kd_r / (K G). Dropped: the attitude integral kp_r ki_a int(e) (PX4 has
  no attitude integrator; the rate integrator holds steady trims instead). Approximation, measured by
  ``sim.px4_structure``.
* K = 1 unless P would leave PX4's range; then K = P_raw / clamp(P_raw) (P, I, D divided by K).
* Velocity x/y: tilt theta ~ a/g, so MPC_XY_VEL_{P,I,D}_ACC = g * k (paper rad/(m/s) -> m/s^2 per m/s).
  PX4 has one x/y gain set: the mean of the x and y values is used (stated in the report).
* Position x/y: MPC_XY_P = mean(kp_x, kp_y) (both m/s per m).
* Altitude: the paper's PID from z error to force, u = kp e - kd v + ki int(e), equals PX4's
  a = Pv (Pp e - v) + Iv int(Pp e - v) (with int(-v) = e + const) when Pv = kd/m, Iv Pp = ki/m and
  Pv Pp + Iv = kp/m, i.e. kd Pp^2 - kp Pp + ki = 0: exact when kp^2 >= 4 kd ki (the larger root is
  taken), otherwise Pp = kp / (2 kd) (nearest) and the mismatch is reported.
* MPC_THR_HOVER = -Tz of the hover trim (the normalised collective thrust that holds the weight).
* MC_YAW_TQ_CUTOFF (v1.16+) = 0: the paper's loop has no torque low-pass, and with the tilt servo making the
  yaw torque PX4's 2 Hz default only adds lag inside the yaw loop (it diverges with MC_YAW_P 5.0 on PX4).
* Integrator limits: MC_RR/PR/YR_INT_LIM >= margin * |hover trim| of that axis in normalised torque
  (the yaw trim is the servo command that holds the tilt against the rotors' drag torque).

Every value is clamped into the PX4 version's range; a clamp is reported, never silent. Pure code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tricopter_gcs.control.gains import CascadeGains
from tricopter_gcs.model.dynamics import wrench
from tricopter_gcs.model.vehicle import TricopterParams
from tricopter_gcs.px4.airframe import OutputOptions, Px4HoverTrim, actuators_to_rotors
from tricopter_gcs.px4.allocation import PX4Mix, allocate
from tricopter_gcs.px4.metadata import ParamMeta, param_table

__all__ = ["ConversionRow", "GainConversion", "torque_gains", "convert_gains", "AXES_RPY"]

AXES_RPY = ("roll", "pitch", "yaw")
_RATE_NAMES = {"roll": "ROLLRATE", "pitch": "PITCHRATE", "yaw": "YAWRATE"}
_INT_LIM = {"roll": "MC_RR_INT_LIM", "pitch": "MC_PR_INT_LIM", "yaw": "MC_YR_INT_LIM"}


@dataclass(frozen=True)
class ConversionRow:
    """One generated parameter: value, formula with units, and whether PX4 holds the paper value exactly."""

    param: str
    value: float
    unit: str
    formula: str
    exact: bool = True
    note: str = ""


@dataclass(frozen=True)
class GainConversion:
    params: dict[str, float]
    rows: tuple[ConversionRow, ...]
    torque_gain_nm: dict[str, float]
    thrust_gain_n: float
    approximations: tuple[str, ...] = field(default=())


def torque_gains(v: TricopterParams, mix: PX4Mix, trim: Px4HoverTrim, delta: float = 1e-4):
    """G_axis (N m per unit normalised torque) for roll, pitch, yaw and G_T (N per unit normalised thrust)
    at the hover trim, by central differences through PX4's allocation and the model's eq. (8)."""
    p = v.to_array()
    geom = mix.geometry
    c0 = np.array(trim.control)

    def wr(c: np.ndarray) -> np.ndarray:
        sp = allocate(mix, c)
        return wrench(*actuators_to_rotors(sp, v, geom), p)

    g = {}
    for k, ax in enumerate(AXES_RPY):
        e = np.zeros(6)
        e[k] = delta
        g[ax] = float((wr(c0 + e)[3 + k] - wr(c0 - e)[3 + k]) / (2 * delta))
    e = np.zeros(6)
    e[5] = delta
    # thrust: -Fz per unit of -Tz
    gt = float((wr(c0 - e)[2] - wr(c0 + e)[2]) / (2 * delta)) * -1.0
    return g, abs(gt)


class _Builder:
    def __init__(self, table: dict[str, ParamMeta]):
        self.table = table
        self.params: dict[str, float] = {}
        self.rows: list[ConversionRow] = []

    def add(self, name: str, raw: float, unit: str, formula: str, exact: bool = True, note: str = "",
            digits: int = 5) -> float:
        meta = self.table[name]
        val = raw
        notes = [note] if note else []
        if meta.min is not None and val < meta.min:
            notes.append(f"PX4 minimum {meta.min}: {raw:.4g} clamped")
            val, exact = float(meta.min), False
        if meta.max is not None and val > meta.max:
            notes.append(f"PX4 maximum {meta.max}: {raw:.4g} clamped")
            val, exact = float(meta.max), False
        val = float(f"{float(val):.{digits}g}") if val != 0 else 0.0
        if meta.type == "INT32":
            val = int(round(val))
        self.params[name] = val
        self.rows.append(ConversionRow(name, val, unit, formula, exact, "; ".join(notes)))
        return val


def convert_gains(
    g: CascadeGains,
    v: TricopterParams,
    mix: PX4Mix,
    trim: Px4HoverTrim,
    version: str,
    opts: OutputOptions | None = None,
) -> GainConversion:
    """Convert a gain set to PX4 parameters for ``version`` (see the module docstring for every formula)."""
    opts = opts or OutputOptions()
    table = param_table(version)
    b = _Builder(table)
    gax, gt = torque_gains(v, mix, trim)
    grav = v.gravity_m_s2
    approx: list[str] = []

    # --- attitude + rate (per axis)
    for k, ax in enumerate(AXES_RPY):
        rate = g.pid("rate", ax)
        att = g.pid("attitude", ax)
        G = gax[ax]
        f = 1.0 + att.kd
        p_raw = rate.kp * f / G
        i_raw = rate.ki * f / G
        d_raw = rate.kd / G
        rn = _RATE_NAMES[ax]
        pm = table[f"MC_{rn}_P"]
        lo = pm.min if pm.min is not None else 0.0
        hi = pm.max if pm.max is not None else math.inf
        kk = 1.0
        if p_raw > hi:
            kk = p_raw / hi
        elif p_raw < lo and p_raw > 0:
            kk = p_raw / lo
        b.add(f"MC_{rn}_K", kk, "1", "K = P_raw / clamp(P_raw, P_min, P_max) (1 when P_raw is in range)")
        kk = b.params[f"MC_{rn}_K"]
        b.add(f"MC_{rn}_P", p_raw / kk, "norm/(rad/s)",
              f"kp_rate (1 + kd_att) / (K G_{ax}) = {rate.kp:g} * {f:g} / ({kk:g} * {G:.5g} N m)")
        b.add(f"MC_{rn}_I", i_raw / kk, "norm/rad",
              f"ki_rate (1 + kd_att) / (K G_{ax}) = {rate.ki:g} * {f:g} / ({kk:g} * {G:.5g} N m)")
        b.add(f"MC_{rn}_D", d_raw / kk, "norm/(rad/s^2)",
              f"kd_rate / (K G_{ax}) = {rate.kd:g} / ({kk:g} * {G:.5g} N m)")
        att_name = {"roll": "MC_ROLL_P", "pitch": "MC_PITCH_P", "yaw": "MC_YAW_P"}[ax]
        exact = att.ki == 0.0
        b.add(att_name, att.kp / f, "1/s", f"kp_att / (1 + kd_att) = {att.kp:g} / {f:g}", exact=exact,
              note="" if exact else f"attitude ki = {att.ki:g} (rad/s)/(rad s) dropped: PX4's attitude loop is P-only")
        if not exact:
            approx.append(f"{ax} attitude integral ki = {att.ki:g} dropped (PX4's attitude loop is P-only)")
        trim_c = trim.control[k]
        lim_name = _INT_LIM[ax]
        dflt = float(table[lim_name].default)
        need = opts.trim_margin * abs(trim_c)
        b.add(lim_name, max(dflt, math.ceil(need * 100) / 100), "norm",
              f"max(PX4 default {dflt:g}, {opts.trim_margin:g} * abs(hover {ax} trim {abs(trim_c):.4f}))", digits=3)

    if "MC_YAW_TQ_CUTOFF" in table:
        # v1.16's yaw-torque low-pass (default 2 Hz) is not in the paper's rate loop. It is meant for the torque
        # that spinning rotors up and down makes in a differential-thrust yaw; here the tilt servo makes the
        # yaw torque and the filter only adds lag inside the yaw loop (measurements: docs/px4-findings.md).
        b.add("MC_YAW_TQ_CUTOFF", 0.0, "Hz", "0 (off): the paper's rate loop has no torque filter; with tilt-servo "
              "yaw PX4's 2 Hz default only adds lag inside the yaw loop")

    # --- position / velocity
    vx, vy = g.pid("velocity", "x"), g.pid("velocity", "y")
    for term, name, unit in (("kp", "MPC_XY_VEL_P_ACC", "(m/s^2)/(m/s)"), ("ki", "MPC_XY_VEL_I_ACC", "(m/s^2)/m"),
                             ("kd", "MPC_XY_VEL_D_ACC", "(m/s^2)/(m/s^2)")):
        kx, ky = getattr(vx, term), getattr(vy, term)
        same = kx == ky
        b.add(name, grav * 0.5 * (kx + ky), unit,
              f"g * mean({term}_vx, {term}_vy) = {grav:g} * mean({kx:g}, {ky:g}) rad/(m/s)", exact=same,
              note="" if same else "PX4 has one x/y velocity gain set: mean of the paper's x and y")
    px, py = g.pid("position", "x"), g.pid("position", "y")
    b.add("MPC_XY_P", 0.5 * (px.kp + py.kp), "1/s", f"mean(kp_x, kp_y) = mean({px.kp:g}, {py.kp:g}) (m/s)/m",
          exact=(px.kp == py.kp and px.ki == px.kd == py.ki == py.kd == 0.0),
          note="" if px.kp == py.kp else "PX4 has one x/y position gain: mean of x and y")
    if px.ki or px.kd or py.ki or py.kd:
        approx.append("position x/y ki/kd dropped: PX4's position loop is P-only")

    z = g.pid("position", "z")
    m = v.mass_kg
    if z.kd <= 0.0:
        pp, disc = (z.kp / m) / 1.0, -1.0
        pv = 1.0
        iv = z.ki / (m * pp) if pp > 0 else 0.0
        z_exact = False
    else:
        disc = z.kp**2 - 4.0 * z.kd * z.ki
        pv = z.kd / m
        if disc >= 0.0:
            pp = (z.kp + math.sqrt(disc)) / (2.0 * z.kd)
            z_exact = True
        else:
            pp = z.kp / (2.0 * z.kd)
            z_exact = False
        iv = z.ki / (m * pp) if pp > 0 else 0.0
    b.add("MPC_Z_P", pp, "1/s", "root of kd Pp^2 - kp Pp + ki = 0 (larger): "
          f"kp={z.kp:g} N/m, ki={z.ki:g} N/(m s), kd={z.kd:g} N s/m", exact=z_exact,
          note="" if z_exact else "kp^2 < 4 kd ki: no exact PX4 equivalent, Pp = kp/(2 kd)")
    b.add("MPC_Z_VEL_P_ACC", pv, "(m/s^2)/(m/s)", f"kd / m = {z.kd:g} / {m:g} kg", exact=z_exact)
    b.add("MPC_Z_VEL_I_ACC", iv, "(m/s^2)/m", f"ki / (m Pp) = {z.ki:g} / ({m:g} * {pp:.4g})", exact=z_exact)
    b.add("MPC_Z_VEL_D_ACC", 0.0, "(m/s^2)/(m/s^2)", "0 (the paper's z loop has no acceleration feedback)")
    if not z_exact:
        approx.append("altitude PID has no exact PX4 position->velocity equivalent (kp^2 < 4 kd ki)")
    b.add("MPC_THR_HOVER", trim.thrust_hover, "norm",
          f"-Tz of the hover trim (weight {v.weight_n:.4g} N / G_T {gt:.4g} N per unit, at roll "
          f"{math.degrees(trim.roll_rad):.2f} deg)")
    if not g.weight_feedforward:
        approx.append("the gain set has no weight feed-forward; PX4 always uses MPC_THR_HOVER")

    # --- limits of the gain set
    b.add("MC_ROLLRATE_MAX", math.degrees(g.max_rate_rad_s), "deg/s", "max_rate_deg_s of the gain set", digits=4)
    b.add("MC_PITCHRATE_MAX", math.degrees(g.max_rate_rad_s), "deg/s", "max_rate_deg_s of the gain set", digits=4)
    b.add("MC_YAWRATE_MAX", math.degrees(g.max_yaw_rate_rad_s), "deg/s", "max_yaw_rate_deg_s of the gain set",
          digits=4)
    b.add("MPC_TILTMAX_AIR", math.degrees(g.max_tilt_rad), "deg", "max_tilt_deg of the gain set", digits=4)
    b.add("MPC_XY_VEL_MAX", g.max_speed_xy_m_s, "m/s", "max_speed_xy_m_s of the gain set", digits=3)
    b.add("MPC_Z_VEL_MAX_UP", g.max_speed_z_m_s, "m/s", "max_speed_z_m_s of the gain set", digits=3)
    b.add("MPC_Z_VEL_MAX_DN", g.max_speed_z_m_s, "m/s", "max_speed_z_m_s of the gain set", digits=3)

    for r in b.rows:
        if not r.exact and r.note and "clamped" in r.note:
            approx.append(f"{r.param}: {r.note}")
    return GainConversion(b.params, tuple(b.rows), gax, gt, tuple(dict.fromkeys(approx)))
