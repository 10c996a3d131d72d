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

__all__ = ["TricopterParams", "P", "N_PARAMS"]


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
        )


def raise_key(source: str, key: str, value: object, why: str) -> None:
    from tricopter_gcs.errors import InputError

    raise InputError(f"{source}: key '{key}' = {value!r} {why}")
