"""Issue 9: the generated configuration carries what a Pixhawk with a PX4Flow and a Lidar-Lite needs indoors,
per PX4 version: no GPS, flow and range fusion, the height reference that works on that version, arming
without GPS, logging from arming. Values are checked against PX4's own metadata for the version (the
defaults they change) and against the reasons measured on PX4 v1.16.0 (tests/loop/test_px4_sitl_flight.py)."""
from __future__ import annotations

import pytest

from tricopter_gcs.io import load_gains, load_vehicle
from tricopter_gcs.px4.airframe import OutputOptions
from tricopter_gcs.px4.generate import generate
from tricopter_gcs.px4.indoor import indoor_flow_params
from tricopter_gcs.px4.metadata import param_table
from tricopter_gcs.px4.param_file import parse_param_text


@pytest.mark.parametrize("version", ["1.14", "1.15", "1.16"])
def test_each_version_gets_a_working_indoor_estimator(version):
    res = generate(load_vehicle(None), load_gains("tuned"), version)
    text = next(t for k, t in res.files.items() if k.endswith("-tuned.params"))
    params, _ = parse_param_text(text, "generated")
    table = param_table(version)
    got = {n: params[n].value for n in indoor_flow_params(version)}
    assert got["EKF2_GPS_CTRL"] == 0 and got["SYS_HAS_GPS"] == 0 and got["COM_ARM_WO_GPS"] == 1
    assert got["EKF2_OF_CTRL"] == 1 and got["EKF2_RNG_CTRL"] == 1 and got["SDLOG_MODE"] == 0
    assert abs(got["MIS_TAKEOFF_ALT"] - 0.45) < 1e-6
    # what PX4 would otherwise do: GPS fusion on (7), GPS height reference (1), flow off before v1.16
    assert table["EKF2_GPS_CTRL"].default == 7 and table["EKF2_HGT_REF"].default == 1
    assert table["EKF2_OF_CTRL"].default == (1 if version == "1.16" else 0)
    if version == "1.14":
        assert got["EKF2_HGT_REF"] == 2 and "EKF2_GND_EFF_DZ" not in got  # range reference, pre terrain state
    else:
        # v1.15+: baro reference (range reference never starts flow without GPS), no ground-effect dead zone,
        # a baro weight that ties the height: PX4's defaults 4 m and 3.5 m let it walk away (measured)
        assert got["EKF2_HGT_REF"] == 0 and got["EKF2_GND_EFF_DZ"] == 0.0 and got["EKF2_BARO_NOISE"] == pytest.approx(0.2)
        assert table["EKF2_GND_EFF_DZ"].default == 4.0 and table["EKF2_BARO_NOISE"].default == 3.5
    for n in got:  # every one is a real parameter of that version, with its type
        assert n in table and params[n].type.name.replace("REAL32", "FLOAT") == table[n].type
    assert "indoor flow" in text  # each value carries its reason in the file


def test_the_indoor_settings_can_be_left_out():
    res = generate(load_vehicle(None), load_gains("tuned"), "1.16", OutputOptions(indoor_flow=False))
    assert not set(indoor_flow_params("1.16")) & set(res.params)
