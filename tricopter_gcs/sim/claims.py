"""The quantitative claims of the paper's Section 5, each beside the simulated value with a verdict.

Verdicts: ``reproduced`` (within the stated tolerance of the paper's figure, or the bound holds),
``better`` (a settling time shorter than the paper's), ``not reproduced``.
"about N s" settling claims are reproduced within +-30 % of N and "better" below 0.7 N.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from tricopter_gcs.sim.scenario import SimResult

__all__ = ["Claim", "evaluate_claims", "meets_or_beats", "ABOUT_TOLERANCE"]

ABOUT_TOLERANCE = 0.30


@dataclass(frozen=True)
class Claim:
    claim: str
    paper: str
    simulated: str
    verdict: str
    value: float

    def to_dict(self) -> dict:
        return {"claim": self.claim, "paper": self.paper, "simulated": self.simulated, "verdict": self.verdict}


def _about(name: str, paper_s: float, sim_s: float) -> Claim:
    if math.isnan(sim_s):
        return Claim(name, f"about {paper_s:g} s", "never settles within the run", "not reproduced", sim_s)
    if sim_s < (1 - ABOUT_TOLERANCE) * paper_s:
        v = "better"
    elif sim_s <= (1 + ABOUT_TOLERANCE) * paper_s:
        v = "reproduced"
    else:
        v = "not reproduced"
    return Claim(name, f"about {paper_s:g} s", f"{sim_s:.2f} s", v, sim_s)


def _near(name: str, paper: float, sim: float, unit: str, rel: float) -> Claim:
    ok = math.isfinite(sim) and abs(sim - paper) <= rel * abs(paper)
    return Claim(name, f"~{paper:g} {unit}", f"{sim:.4g} {unit}", "reproduced" if ok else "not reproduced", sim)


def evaluate_claims(r: SimResult) -> list[Claim]:
    st = r.settling_times_s()
    h = r.hover()
    v = r.vehicle
    out = [
        _about("x settles at the desired position (2 % band)", 5.0, st["x"]),
        _about("altitude settles (2 % band)", 10.0, st["z"]),
        Claim(
            "attitude stabilised (within 0.01 rad of its final value)",
            "within 6 s",
            "never settles" if math.isnan(st["attitude"]) else f"{st['attitude']:.2f} s",
            "reproduced" if (math.isfinite(st["attitude"]) and st["attitude"] <= 6.0) else "not reproduced",
            st["attitude"],
        ),
    ]
    steady = r.ok and math.isfinite(st["attitude"]) and math.isfinite(st["z"])
    tmax = r.max_abs_torque_nm()
    out.append(Claim("control torques within +-0.05 N m", "|tau| <= 0.05 N m", f"max |tau| = {tmax:.4f} N m",
                     "reproduced" if tmax <= 0.05 else "not reproduced", tmax))
    wmax = r.max_omega_rad_s()
    out.append(Claim("rotor speeds within omega_max", f"<= {v.omega_max_rad_s:g} rad/s", f"max {wmax:.1f} rad/s",
                     "reproduced" if wmax <= v.omega_max_rad_s else "not reproduced", wmax))
    w1, w2, w3 = h["omega_rad_s"]
    ok = r.ok and w3 > w1 and w3 > w2 and abs(w1 - w2) <= 0.01 * max(w1, w2)
    out.append(Claim("omega3 > omega1 ~ omega2 in steady hover", "omega3 > omega1 ~ omega2",
                     f"{w1:.1f}, {w2:.1f}, {w3:.1f} rad/s", "reproduced" if ok else "not reproduced", w3 - max(w1, w2)))
    out.append(_near("steady-hover tilt alpha", 0.27, h["alpha_rad"], "rad", 0.05))
    thr = [h["rotor_thrust_n"][0], h["rotor_thrust_n"][1], h["rotor3_vertical_thrust_n"]]
    ok = all(math.isfinite(t) and abs(t - 2.4) <= 0.05 * 2.4 for t in thr)
    out.append(Claim("kt w1^2 ~ kt w2^2 ~ kt w3^2 cos(alpha) ~ 2.4 N", "~2.4 N each",
                     ", ".join(f"{t:.3f}" for t in thr) + " N", "reproduced" if ok else "not reproduced",
                     max(abs(t - 2.4) for t in thr)))
    out.append(_near("u_z in hover", -7.2422, h["u_z_n"], "N", 0.01))
    if not steady:
        # no steady hover exists in this run: the hover claims cannot be confirmed by a time average
        for i in range(5, len(out)):
            c = out[i]
            out[i] = Claim(c.claim, c.paper, f"no steady hover (mean of the last 5 s: {c.simulated})",
                           "not reproduced", c.value)
    return out


def meets_or_beats(claims: list[Claim]) -> bool:
    return all(c.verdict in ("reproduced", "better") for c in claims)
