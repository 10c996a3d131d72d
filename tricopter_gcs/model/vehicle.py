"""The one typed vehicle definition: every other part of the toolkit reads a :class:`TricopterParams`.

Frames: FRD body (x forward, y right, z down), NED world. SI units; names carry units.
Rotor numbering is the paper's (Fig. 1): rotor 1 front right (+y), rotor 2 front left (-y), rotor 3 rear on
the yaw-tilt servo. (PX4's CA_ROTOR0..2 are the same rotors in the same order.)
"""
from __future__ import annotations

from enum import IntEnum

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from tricopter_gcs.model.schema import Section

__all__ = ["TricopterParams", "LandingGear", "P", "N_PARAMS"]


class P(IntEnum):
    """Index layout of :meth:`TricopterParams.to_array` (used by the compiled kernels). Defined once here."""

    G = 0
    MASS = 1
    L = 2
    L1 = 3
    L2 = 4
    KT = 5
    KD = 6
    JXX = 7
    JYY = 8
    JZZ = 9
    OMEGA_MIN = 10
    OMEGA_MAX = 11
    TILT_MIN = 12
    TILT_MAX = 13
    MOTOR_TAU = 14
    SERVO_RATE = 15
    SERVO_TAU = 16


N_PARAMS = 17

#: defaults of a missing ``[landing_gear]`` (not in the paper; see :meth:`LandingGear.default_for`)
GEAR_DEPTH_PER_ARM = 0.6
GEAR_STATIC_DEFLECTION_M = 0.001
GEAR_FRICTION_STATIC = 0.7
GEAR_FRICTION_SLIDING = 0.5


@dataclass(frozen=True)
class LandingGear:
    """The feet the vehicle stands on (vehicle file ``[landing_gear]``; not in the paper).

    Each foot is a contact point at ``feet_frd_m`` (FRD, from the CG, z > 0 below it) with a normal
    spring-damper against the floor (``stiffness_n_per_m``, ``damping_n_s_per_m``, per foot; the floor only
    pushes) and Coulomb friction (``friction_static`` to start sliding, ``friction_sliding`` while sliding)."""

    feet_frd_m: tuple[tuple[float, float, float], ...]
    stiffness_n_per_m: float
    damping_n_s_per_m: float
    friction_static: float
    friction_sliding: float
    #: True when the values were derived from the geometry (no ``[landing_gear]`` in the file)
    derived: bool = field(default=False, compare=False)

    @property
    def n_feet(self) -> int:
        return len(self.feet_frd_m)

    def feet_array(self) -> np.ndarray:
        return np.array(self.feet_frd_m, dtype=float)

    @staticmethod
    def critical_damping_n_s_per_m(stiffness_n_per_m: float, n_feet: int, mass_kg: float) -> float:
        """Per-foot damping that makes the vertical bounce of the vehicle on all its feet critically damped:
        ``c_total = 2 sqrt(k_total m)`` with ``k_total = n k``, shared by the n feet."""
        return 2.0 * math.sqrt(n_feet * stiffness_n_per_m * mass_kg) / n_feet

    @classmethod
    def default_for(cls, arm_length_m: float, mass_kg: float, gravity_m_s2: float) -> "LandingGear":
        """The gear of a vehicle file without ``[landing_gear]``: one foot under each rotor hub
        ((l/2, +-l sin 60, d) and (-l, 0, d)), at depth ``d = 0.6 l`` below the CG (the CG tips over an edge
        of the foot triangle, whose inradius is l/2, at atan(0.5 / 0.6) = 39.8 deg); a stiffness giving
        1 mm of static deflection with the weight shared by the three feet; critical damping; friction
        0.7 static, 0.5 sliding (hard rubber feet on a floor)."""
        l = arm_length_m
        d = GEAR_DEPTH_PER_ARM * l
        l1, l2 = l * math.sin(math.pi / 3.0), l * math.cos(math.pi / 3.0)
        feet = ((l2, l1, d), (l2, -l1, d), (-l, 0.0, d))
        k = mass_kg * gravity_m_s2 / (3 * GEAR_STATIC_DEFLECTION_M)
        return cls(feet, k, cls.critical_damping_n_s_per_m(k, 3, mass_kg), GEAR_FRICTION_STATIC,
                   GEAR_FRICTION_SLIDING, derived=True)

    def tipping_angle_rad(self) -> float:
        """The smallest tilt (about an edge of the support polygon) at which the CG is above that edge:
        beyond it, the vehicle falls over (no thrust)."""
        return min(math.atan2(dist, depth) for dist, depth in self._edges())

    def _edges(self) -> list[tuple[float, float]]:
        # (horizontal distance from the CG to each edge of the convex hull of the feet, depth of that edge)
        f = self.feet_frd_m
        hull = _convex_hull([(x, y) for x, y, _ in f])
        out = []
        for i in range(len(hull)):
            (x1, y1), (x2, y2) = hull[i], hull[(i + 1) % len(hull)]
            ex, ey = x2 - x1, y2 - y1
            dist = (ex * (0.0 - y1) - ey * (0.0 - x1)) / math.hypot(ex, ey)  # > 0: CG left of the ccw edge
            z1 = next(z for x, y, z in f if (x, y) == (x1, y1))
            z2 = next(z for x, y, z in f if (x, y) == (x2, y2))
            out.append((dist, 0.5 * (z1 + z2)))
        return out

    @classmethod
    def from_section(cls, sec: "Section | None", source: str, arm_length_m: float, mass_kg: float,
                     gravity_m_s2: float) -> "LandingGear":
        base = cls.default_for(arm_length_m, mass_kg, gravity_m_s2)
        if sec is None:
            return base
        feet = sec.vectors("feet_frd_m", dim=3, min_count=3, max_count=4, default=[list(v) for v in base.feet_frd_m])
        for i, (_, _, z) in enumerate(feet):
            if not z > 0.0:
                raise_key(source, f"landing_gear.feet_frd_m[{i}]", list(feet[i]), "must be below the CG (z > 0, FRD)")
        n = len(feet)
        k_default = mass_kg * gravity_m_s2 / (n * GEAR_STATIC_DEFLECTION_M)
        k = sec.number("stiffness_n_per_m", positive=True, default=k_default)
        c = sec.number("damping_n_s_per_m", positive=True, default=cls.critical_damping_n_s_per_m(k, n, mass_kg))
        mu_s = sec.number("friction_static", nonnegative=True, default=GEAR_FRICTION_STATIC)
        mu_k = sec.number("friction_sliding", nonnegative=True, default=GEAR_FRICTION_SLIDING)
        sec.done()
        if mu_k > mu_s:
            raise_key(source, "landing_gear.friction_sliding", mu_k, f"must be <= friction_static ({mu_s})")
        gear = cls(tuple(feet), k, c, mu_s, mu_k)  # type: ignore[arg-type]
        hull = _convex_hull([(x, y) for x, y, _ in feet])
        if len(hull) != n:
            raise_key(source, "landing_gear.feet_frd_m", [list(v) for v in feet],
                      "must be the corners of a convex polygon (no foot inside the others or on a line)")
        if min(dist for dist, _ in gear._edges()) <= 0.0:
            raise_key(source, "landing_gear.feet_frd_m", [list(v) for v in feet],
                      "must surround the CG (x = y = 0): the vehicle could not stand on them")
        return gear


def _convex_hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Counter-clockwise (x right-handed with y) convex hull, collinear points dropped (monotone chain)."""
    pts = sorted(set(points))
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for q in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 1e-15:
            lower.pop()
        lower.append(q)
    upper: list = []
    for q in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 1e-15:
            upper.pop()
        upper.append(q)
    return lower[:-1] + upper[:-1]


@dataclass(frozen=True)
class TricopterParams:
    """Physical parameters of a single-tilt tricopter (paper Table 1 plus what a flight needs)."""

    name: str
    gravity_m_s2: float
    mass_kg: float
    arm_length_m: float
    kt_n_per_rad2_s2: float
    kd_nm_per_rad2_s2: float
    omega_max_rad_s: float
    omega_min_rad_s: float
    jxx_kg_m2: float
    jyy_kg_m2: float
    jzz_kg_m2: float
    jxy_kg_m2: float
    jxz_kg_m2: float
    jyz_kg_m2: float
    fuselage_length_m: float
    fuselage_width_m: float
    fuselage_height_m: float
    fuselage_mass_kg: float
    motor_mass_kg: float
    motor_radius_m: float
    motor_height_m: float
    tilt_min_rad: float
    tilt_max_rad: float
    motor_time_constant_s: float
    servo_rate_max_rad_s: float
    servo_time_constant_s: float
    source: str = field(default="", compare=False)
    #: the feet (``[landing_gear]``); None = :meth:`LandingGear.default_for` this geometry (see :attr:`gear`)
    landing_gear: LandingGear | None = None

    @property
    def gear(self) -> LandingGear:
        """The landing gear: the file's, or the one derived from the geometry."""
        if self.landing_gear is not None:
            return self.landing_gear
        return LandingGear.default_for(self.arm_length_m, self.mass_kg, self.gravity_m_s2)

    # ----------------------------------------------------------------- derived geometry
    @property
    def l1_m(self) -> float:
        """Lateral distance of rotors 1/2 from G: l sin(pi/3) (paper Section 2.2)."""
        return self.arm_length_m * math.sin(math.pi / 3.0)

    @property
    def l2_m(self) -> float:
        """Longitudinal distance of rotors 1/2 from G: l cos(pi/3)."""
        return self.arm_length_m * math.cos(math.pi / 3.0)

    def rotor_positions_frd_m(self) -> np.ndarray:
        """(3, 3) rotor hub positions in FRD metres, rows = rotors 1, 2, 3 (G_o1, G_o2, G_o3)."""
        l, l1, l2 = self.arm_length_m, self.l1_m, self.l2_m
        return np.array([[l2, l1, 0.0], [l2, -l1, 0.0], [-l, 0.0, 0.0]])

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def rotor_thrust_max_n(self) -> float:
        return self.kt_n_per_rad2_s2 * self.omega_max_rad_s**2

    def inertia_kg_m2(self, with_products: bool = False) -> np.ndarray:
        """Inertia matrix about G in FRD. The paper neglects the products (J = diag), the default here."""
        j = np.diag([self.jxx_kg_m2, self.jyy_kg_m2, self.jzz_kg_m2])
        if with_products:
            j[0, 1] = j[1, 0] = -self.jxy_kg_m2
            j[0, 2] = j[2, 0] = -self.jxz_kg_m2
            j[1, 2] = j[2, 1] = -self.jyz_kg_m2
        return j

    def to_array(self) -> np.ndarray:
        a = np.zeros(N_PARAMS)
        a[P.G] = self.gravity_m_s2
        a[P.MASS] = self.mass_kg
        a[P.L] = self.arm_length_m
        a[P.L1] = self.l1_m
        a[P.L2] = self.l2_m
        a[P.KT] = self.kt_n_per_rad2_s2
        a[P.KD] = self.kd_nm_per_rad2_s2
        a[P.JXX] = self.jxx_kg_m2
        a[P.JYY] = self.jyy_kg_m2
        a[P.JZZ] = self.jzz_kg_m2
        a[P.OMEGA_MIN] = self.omega_min_rad_s
        a[P.OMEGA_MAX] = self.omega_max_rad_s
        a[P.TILT_MIN] = self.tilt_min_rad
        a[P.TILT_MAX] = self.tilt_max_rad
        a[P.MOTOR_TAU] = self.motor_time_constant_s
        a[P.SERVO_RATE] = self.servo_rate_max_rad_s
        a[P.SERVO_TAU] = self.servo_time_constant_s
        return a

    def scaled(self, **factors: float) -> "TricopterParams":
        """A copy with fields multiplied by factors, e.g. ``scaled(mass_kg=1.1)`` (Monte-Carlo runs)."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})

    # ----------------------------------------------------------------- loading
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<vehicle>") -> "TricopterParams":
        """Validate a parsed vehicle TOML document. Unknown, missing, non-finite or non-positive values are
        :class:`~tricopter_gcs.errors.InputError` naming the file and key."""
        root = Section(data, source)
        veh = root.section("vehicle")
        name = veh.text("name")
        veh.text("description", default="")
        veh.text("reference", default="")
        veh.done()

        env = root.section("environment")
        g = env.number("gravity_m_s2", positive=True)
        env.done()

        body = root.section("body")
        mass = body.number("mass_kg", positive=True)
        arm = body.number("arm_length_m", positive=True)
        a = body.number("fuselage_length_m", positive=True)
        b = body.number("fuselage_width_m", positive=True)
        c = body.number("fuselage_height_m", positive=True)
        m0 = body.number("fuselage_mass_kg", positive=True)
        m1 = body.number("motor_mass_kg", positive=True)
        r = body.number("motor_radius_m", positive=True)
        h = body.number("motor_height_m", positive=True)
        body.done()

        inertia = root.section("inertia")
        jxx = inertia.number("jxx_kg_m2", positive=True)
        jyy = inertia.number("jyy_kg_m2", positive=True)
        jzz = inertia.number("jzz_kg_m2", positive=True)
        jxy = inertia.number("jxy_kg_m2", default=0.0)
        jxz = inertia.number("jxz_kg_m2", default=0.0)
        jyz = inertia.number("jyz_kg_m2", default=0.0)
        inertia.done()

        rotor = root.section("rotor")
        kt = rotor.number("thrust_coeff_n_per_rad2_s2", positive=True)
        kd = rotor.number("drag_coeff_nm_per_rad2_s2", positive=True)
        wmax = rotor.number("omega_max_rad_s", positive=True)
        wmin = rotor.number("omega_min_rad_s", nonnegative=True, default=0.0)
        tau_m = rotor.number("motor_time_constant_s", positive=True)
        rotor.done()
        if wmin >= wmax:
            raise_key(source, "rotor.omega_min_rad_s", wmin, f"must be < omega_max_rad_s ({wmax})")

        servo = root.section("tilt_servo")
        tmin = servo.number("tilt_min_deg", lo=-90.0, hi=0.0)
        tmax = servo.number("tilt_max_deg", positive=True, hi=90.0)
        srate = servo.number("rate_max_deg_s", positive=True)
        stau = servo.number("time_constant_s", positive=True)
        servo.done()
        gear = LandingGear.from_section(root.section("landing_gear", optional=True), source, arm, mass, g)
        root.done()

        if not (jxx + jyy >= jzz and jyy + jzz >= jxx and jxx + jzz >= jyy):
            raise_key(source, "inertia", (jxx, jyy, jzz), "violates the triangle inequality of a rigid body")

        return cls(
            name=name,
            gravity_m_s2=g,
            mass_kg=mass,
            arm_length_m=arm,
            kt_n_per_rad2_s2=kt,
            kd_nm_per_rad2_s2=kd,
            omega_max_rad_s=wmax,
            omega_min_rad_s=wmin,
            jxx_kg_m2=jxx,
            jyy_kg_m2=jyy,
            jzz_kg_m2=jzz,
            jxy_kg_m2=jxy,
            jxz_kg_m2=jxz,
            jyz_kg_m2=jyz,
            fuselage_length_m=a,
            fuselage_width_m=b,
            fuselage_height_m=c,
            fuselage_mass_kg=m0,
            motor_mass_kg=m1,
            motor_radius_m=r,
            motor_height_m=h,
            tilt_min_rad=math.radians(tmin),
            tilt_max_rad=math.radians(tmax),
            motor_time_constant_s=tau_m,
            servo_rate_max_rad_s=math.radians(srate),
            servo_time_constant_s=stau,
            source=source,
            landing_gear=gear,
        )


def raise_key(source: str, key: str, value: object, why: str) -> None:
    from tricopter_gcs.errors import InputError, cut

    raise InputError(f"{source}: key '{key}' = {cut(value)} {why}")
