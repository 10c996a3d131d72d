"""Issue 9 (smaller findings): `params diff` compares a value written with another type the way `params push`
converts it (an NSH `param set EKF2_MAG_DECL -1` reads as INT32; PX4 has REAL32), and reports a real type
conflict only when no lossless conversion exists."""
from __future__ import annotations

from tricopter_gcs.px4.params import PX4Param, ParamType, diff, plan_upload

I, F = ParamType.INT32, ParamType.REAL32


def test_losslessly_convertible_types_compare_by_value_like_a_push():
    file = {"EKF2_MAG_DECL": PX4Param("EKF2_MAG_DECL", -1, I), "MPC_XY_P": PX4Param("MPC_XY_P", 2, I)}
    vehicle = {"EKF2_MAG_DECL": PX4Param("EKF2_MAG_DECL", -1.0, F), "MPC_XY_P": PX4Param("MPC_XY_P", 0.95, F)}
    d = diff(file, vehicle, vehicle_side="b")
    assert d.type_mismatch == () and set(d.converted) == {"EKF2_MAG_DECL", "MPC_XY_P"}
    assert d.n_equal == 1 and [a.name for a, _ in d.changed] == ["MPC_XY_P"]
    plan = plan_upload(file, vehicle)  # the push agrees: one change, one unchanged, no conflict
    assert [c.name for c in plan.changes] == ["MPC_XY_P"] and plan.unchanged == ("EKF2_MAG_DECL",)
    assert plan.type_conflicts == ()


def test_a_value_that_does_not_fit_the_vehicles_type_is_a_type_mismatch():
    file = {"SYS_AUTOSTART": PX4Param("SYS_AUTOSTART", 1.5, F)}
    vehicle = {"SYS_AUTOSTART": PX4Param("SYS_AUTOSTART", 10016, I)}
    d = diff(vehicle, file, vehicle_side="a")
    assert len(d.type_mismatch) == 1 and d.converted == () and d.n_equal == 0
    assert len(plan_upload(file, vehicle).type_conflicts) == 1  # the push refuses it too
