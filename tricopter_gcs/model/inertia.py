"""Moments of inertia from the geometry of Section 3.1 and Fig. 2 (for vehicles without a CAD model).

Fuselage: a solid cuboid a x b x c of mass m0 centred on G. Motors: three solid cylinders (radius r, height h,
mass m1, axis along body z) centred at the rotor hubs G_oi (z offset 0), moved to G by the parallel-axis theorem.
The paper's Table 1 values come from a CAD model and stay the default for flight.
"""
from __future__ import annotations

from dataclasses import dataclass

from tricopter_gcs.model.vehicle import TricopterParams

__all__ = ["InertiaEstimate", "estimate_inertia"]


@dataclass(frozen=True)
class InertiaEstimate:
    jxx_kg_m2: float
    jyy_kg_m2: float
    jzz_kg_m2: float
    fuselage_kg_m2: tuple[float, float, float]
    motors_kg_m2: tuple[float, float, float]
    modelled_mass_kg: float

    def comparison(self, v: TricopterParams) -> list[dict]:
        rows = []
        for axis, est, cad in (("xx", self.jxx_kg_m2, v.jxx_kg_m2), ("yy", self.jyy_kg_m2, v.jyy_kg_m2),
                               ("zz", self.jzz_kg_m2, v.jzz_kg_m2)):
            rows.append({"axis": axis, "estimate_kg_m2": est, "table1_cad_kg_m2": cad,
                         "relative_difference": (est - cad) / cad})
        return rows


def estimate_inertia(v: TricopterParams) -> InertiaEstimate:
    a, b, c, m0 = v.fuselage_length_m, v.fuselage_width_m, v.fuselage_height_m, v.fuselage_mass_kg
    m1, r, h = v.motor_mass_kg, v.motor_radius_m, v.motor_height_m
    fx = m0 * (b * b + c * c) / 12.0
    fy = m0 * (a * a + c * c) / 12.0
    fz = m0 * (a * a + b * b) / 12.0
    own_axial = 0.5 * m1 * r * r
    own_trans = m1 * (3 * r * r + h * h) / 12.0
    mx = my = mz = 0.0
    for x, y, _z in v.rotor_positions_frd_m().tolist():
        mx += own_trans + m1 * y * y
        my += own_trans + m1 * x * x
        mz += own_axial + m1 * (x * x + y * y)
    return InertiaEstimate(fx + mx, fy + my, fz + mz, (fx, fy, fz), (mx, my, mz), m0 + 3 * m1)
