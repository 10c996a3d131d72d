"""The project's PX4 parameter tables: interface, version differences, and a check against PX4's metadata."""
from __future__ import annotations

import json

import pytest

from tricopter_gcs.errors import InputError
from tricopter_gcs.px4.metadata import (
    SUPPORTED_PX4_VERSIONS,
    ParamMeta,
    check_params,
    normalise_version,
    param_table,
)

REQUIRED = [
    "CA_AIRFRAME", "CA_ROTOR_COUNT", "CA_ROTOR0_PX", "CA_ROTOR2_TILT", "CA_ROTOR0_CT", "CA_ROTOR0_KM",
    "CA_SV_TL_COUNT", "CA_SV_TL0_MINA", "CA_SV_TL0_MAXA", "CA_SV_TL0_TD", "CA_SV_TL0_CT", "CA_METHOD",
    "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_ROLLRATE_K", "MC_RR_INT_LIM", "MC_PR_INT_LIM",
    "MC_YR_INT_LIM", "MC_YAWRATE_P", "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MPC_XY_P", "MPC_Z_P",
    "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC",
    "MPC_Z_VEL_D_ACC", "MPC_THR_HOVER", "THR_MDL_FAC", "MAV_TYPE", "SYS_AUTOSTART", "SYS_HITL",
    "EKF2_OF_CTRL", "EKF2_RNG_CTRL", "EKF2_HGT_REF", "EKF2_GPS_CTRL", "SENS_FLOW_ROT", "COM_ARM_WO_GPS",
    "COM_DISARM_PRFLT", "MIS_TAKEOFF_ALT", "LNDMC_Z_VEL_MAX", "PWM_MAIN_FUNC1", "PWM_MAIN_MIN1",
    "PWM_MAIN_MAX4", "PWM_MAIN_DIS4", "PWM_MAIN_TIM0",
]


@pytest.mark.parametrize("version", SUPPORTED_PX4_VERSIONS)
def test_table_covers_generated_names(version):
    t = param_table(version)
    missing = [n for n in REQUIRED if n not in t]
    assert not missing
    assert all(isinstance(m, ParamMeta) and m.type in ("INT32", "FLOAT") for m in t.values())
    for m in t.values():  # every default lies in its own range
        m.check(m.default)


def test_version_differences():
    assert param_table("1.14")["EKF2_OF_CTRL"].default == 0
    assert param_table("1.15")["EKF2_OF_CTRL"].default == 0
    assert param_table("1.16")["EKF2_OF_CTRL"].default == 1
    assert "MC_YAW_TQ_CUTOFF" in param_table("1.16")
    assert "MC_YAW_TQ_CUTOFF" not in param_table("1.15")
    with pytest.raises(InputError, match="MC_YAW_TQ_CUTOFF"):
        check_params({"MC_YAW_TQ_CUTOFF": 2.0}, "1.14")


def test_version_names():
    assert normalise_version("v1.16.0") == "1.16"
    assert normalise_version("1.15") == "1.15"
    for bad in ("1.13", "2.0", "v1.x", ""):
        with pytest.raises(InputError, match="not supported"):
            param_table(bad)


def test_check_params_errors_name_parameter_and_value():
    check_params({"MC_ROLLRATE_P": 0.2, "CA_AIRFRAME": 8, "CA_SV_TL0_MINA": -90.0}, "1.16")
    with pytest.raises(InputError, match=r"MC_ROLLRATE_P = 0\.9.*maximum 0\.5"):
        check_params({"MC_ROLLRATE_P": 0.9}, "1.16")
    with pytest.raises(InputError, match=r"CA_ROTOR0_KM = -2.*minimum"):
        check_params({"CA_ROTOR0_KM": -2.0}, "1.16")
    with pytest.raises(InputError, match=r"NOT_A_PARAM = 1.*unknown"):
        check_params({"NOT_A_PARAM": 1}, "1.16")
    with pytest.raises(InputError, match=r"CA_AIRFRAME = 8\.5.*integer"):
        check_params({"CA_AIRFRAME": 8.5}, "1.16")
    with pytest.raises(InputError, match=r"PWM_MAIN_MIN1 = 700"):
        check_params({"PWM_MAIN_MIN1": 700}, "1.16")


def test_v116_table_matches_px4_metadata(shared_data):
    """Types, defaults, min/max and reboot flags of the 1.16 table equal PX4's own generated metadata."""
    doc = json.loads((shared_data / "px4-metadata" / "parameters-v1.16.0.json").read_text())
    px4 = {p["name"]: p for p in doc["parameters"]}
    ours = param_table("1.16")
    compared = 0
    for name, m in ours.items():
        p = px4.get(name)
        if p is None:
            assert name.startswith(("PWM_MAIN_DIS", "PWM_MAIN_MIN", "PWM_MAIN_MAX", "PWM_MAIN_TIM")), name
            continue
        compared += 1
        assert m.type == {"Int32": "INT32", "Float": "FLOAT"}[p["type"]], name
        assert m.default == pytest.approx(p["default"]), name
        assert m.min == p.get("min"), name
        assert m.max == p.get("max"), name
        assert m.reboot_required == bool(p.get("rebootRequired", False)), name
    assert compared > 250


def test_enumerations_and_older_versions():
    check_params({"CA_AIRFRAME": 8, "EKF2_MAG_TYPE": 6}, "1.16")
    with pytest.raises(InputError, match=r"CA_SV_TL0_CT = 7: not one of PX4's values"):
        check_params({"CA_SV_TL0_CT": 7}, "1.16")
    with pytest.raises(InputError, match="EKF2_MAG_TYPE = 6"):
        check_params({"EKF2_MAG_TYPE": 6}, "1.14")  # "Init" is new in v1.15
    with pytest.raises(InputError, match="COM_ARM_WO_GPS = 2"):
        check_params({"COM_ARM_WO_GPS": 2}, "1.15")
    check_params({"COM_ARM_WO_GPS": 2}, "1.16")
    with pytest.raises(InputError, match="SENS_FLOW_SCALE"):
        check_params({"SENS_FLOW_SCALE": 1.0}, "1.15")
