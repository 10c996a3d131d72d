"""PX4Param, ParamSet, float32-aware diff and the pure upload plan."""
from __future__ import annotations

import pytest

from tricopter_gcs.px4.params import PX4Param, ParamSet, ParamType, diff, plan_upload, values_equal

I, F = ParamType.INT32, ParamType.REAL32


def test_param_normalises_and_validates():
    p = PX4Param("MC_ROLLRATE_P", 0.17, 9)
    assert p.type is F and p.value == 0.17000000178813934
    assert PX4Param("SYS_AUTOSTART", 14001.0, I).value == 14001
    for bad in [("", 1, I), ("A" * 17, 1, I), ("BAD NAME", 1, I), ("X", 1.5, I), ("X", 2**31, I),
                ("X", True, I), ("X", 1e39, F), ("X", "1", F)]:
        with pytest.raises(ValueError):
            PX4Param(*bad)
    with pytest.raises(ValueError):
        PX4Param("X", 1, 7)


def test_float32_aware_equality():
    assert values_equal(0.17, 0.17000000178813934, F)
    assert not values_equal(0.17, 0.1700001, F)
    assert values_equal(0.0, -0.0, F)
    assert not values_equal(16777216, 16777217, I)  # equal as float32, different as INT32


def test_paramset_rejects_duplicates_and_is_a_mapping():
    a = PX4Param("A", 1, I)
    with pytest.raises(ValueError, match="duplicate"):
        ParamSet([a, PX4Param("A", 2, I)])
    s = ParamSet([PX4Param("B", 1.0, F), a])
    assert [p.name for p in s.sorted()] == ["A", "B"] and len(s) == 2 and s["A"] is a


def test_diff_categories():
    a = ParamSet([PX4Param("SAME", 0.15, F), PX4Param("CHG", 1, I), PX4Param("TYPE", 16777217, I),
                  PX4Param("ONLY_A", 1, I)])
    b = ParamSet([PX4Param("SAME", 0.15000000596046448, F), PX4Param("CHG", 2, I), PX4Param("TYPE", 3.5, F),
                  PX4Param("ONLY_B", 1.0, F)])
    d = diff(a, b)
    assert [x[0].name for x in d.changed] == ["CHG"]
    assert [x[0].name for x in d.type_mismatch] == ["TYPE"]  # neither 3.5 -> INT32 nor 2^24+1 -> REAL32 is lossless
    assert [p.name for p in d.only_in_a] == ["ONLY_A"] and [p.name for p in d.only_in_b] == ["ONLY_B"]
    assert d.n_equal == 1 and not d.is_empty
    assert diff(a, a).is_empty


def test_plan_takes_the_type_from_the_vehicle():
    vehicle = ParamSet([PX4Param("CA_ROTOR_COUNT", 4, I), PX4Param("MC_ROLL_P", 6.5, F),
                        PX4Param("SYS_AUTOSTART", 10016, I), PX4Param("EKF2_OF_CTRL", 1, I)])
    desired = ParamSet([
        PX4Param("CA_ROTOR_COUNT", 3.0, F),  # file says REAL32 3.0: lossless -> INT32 3
        PX4Param("MC_ROLL_P", 7, I),  # file says INT32 7: lossless -> REAL32 7.0
        PX4Param("SYS_AUTOSTART", 14001, I),
        PX4Param("EKF2_OF_CTRL", 1, I),  # unchanged
        PX4Param("CA_ROTOR3_PX", 0.1, F),  # not on the vehicle (yet)
    ])
    plan = plan_upload(desired, vehicle, reboot_required={"SYS_AUTOSTART"})
    ch = {c.name: c for c in plan.changes}
    assert ch["CA_ROTOR_COUNT"].type is I and ch["CA_ROTOR_COUNT"].target == 3
    assert ch["MC_ROLL_P"].type is F and ch["MC_ROLL_P"].target == 7.0
    assert ch["SYS_AUTOSTART"].reboot_required and not ch["MC_ROLL_P"].reboot_required
    assert plan.unchanged == ("EKF2_OF_CTRL",)
    assert [p.name for p in plan.not_on_vehicle] == ["CA_ROTOR3_PX"]
    assert set(plan.converted) == {"CA_ROTOR_COUNT", "MC_ROLL_P"}
    assert plan.reboot_required == ("SYS_AUTOSTART",)
    assert plan.backup_set()["SYS_AUTOSTART"].value == 10016
    assert not plan.type_conflicts and not plan.is_noop


def test_plan_type_conflict_and_noop():
    vehicle = ParamSet([PX4Param("CA_ROTOR_COUNT", 4, I)])
    plan = plan_upload(ParamSet([PX4Param("CA_ROTOR_COUNT", 3.5, F)]), vehicle)
    assert len(plan.type_conflicts) == 1 and not plan.changes
    assert plan_upload(vehicle, vehicle).is_noop
