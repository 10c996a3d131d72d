"""Whether the tricopter analysis applies to a log (`analysis.flight_data.tricopter_applies`): the three ways a
log says "single-tilt tricopter" (MAV_TYPE 15, airframe 14001/14002, the control-allocation parameters), each
on both sides; the parameter defaults when a key is absent; the topics the analysis needs, each missing on its
own; and the exact reason given for a log it refuses (the report prints it as the section's reason).

The input is a `ULogData` as the loader returns it, built in the test (the function reads only its initial
parameters and which topics and fields it has). Written against the survivors of the mutation run
(docs/mutation-testing.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tricopter_gcs.analysis.flight_data import tricopter_applies
from tricopter_gcs.analysis.ulog_loader import ULogData

NEEDS = ("; needs MAV_TYPE 15, airframe 14001/14002 or CA_AIRFRAME 8 with 3 rotors and a tilt servo)")
TOPICS_HINT = (" not in the log (PX4 >= v1.13 logs actuator_motors and actuator_servos with the default "
               "SDLOG_PROFILE)")

#: every topic and field the analysis reads, two samples each (fewer than two is "not logged")
ALL_TOPICS = {
    "actuator_motors": ("control[0]",),
    "actuator_servos": ("control[0]",),
    "sensor_combined": ("accelerometer_m_s2[0]", "gyro_rad[0]"),
    "vehicle_angular_velocity": ("xyz[0]",),
}


def _log(params: dict, topics: dict[str, tuple[str, ...]] | None = None) -> ULogData:
    topics = ALL_TOPICS if topics is None else topics
    t = np.array([1.0, 1.02])
    tables = {name: {"t_s": t, **{f: np.zeros(2) for f in fields}} for name, fields in topics.items()}
    return ULogData(path=Path("tri.ulg"), topics=tables, initial_parameters=dict(params), changed_parameters=[],
                    info={}, start_s=1.0, end_s=1.02)


def _without(topic: str, field: str | None = None) -> dict[str, tuple[str, ...]]:
    """ALL_TOPICS without one topic (field None) or without one field of it."""
    out = dict(ALL_TOPICS)
    if field is None:
        del out[topic]
    else:
        out[topic] = tuple(f for f in out[topic] if f != field)
    return out


@pytest.mark.parametrize("params,tri", [
    ({"MAV_TYPE": 15}, True), ({"MAV_TYPE": 15.0}, True),  # a float in the log (ULog stores some as REAL32)
    ({"MAV_TYPE": 14}, False), ({"MAV_TYPE": 16}, False), ({"MAV_TYPE": 2}, False),
    ({"SYS_AUTOSTART": 14001}, True), ({"SYS_AUTOSTART": 14002}, True),
    ({"SYS_AUTOSTART": 14000}, False), ({"SYS_AUTOSTART": 14003}, False), ({"SYS_AUTOSTART": 4001}, False),
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 1}, True),
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 2}, True),
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 0}, False),
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3}, False),  # no tilt-servo count: 0 servos, not 1
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 2, "CA_SV_TL_COUNT": 1}, False),
    ({"CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 4, "CA_SV_TL_COUNT": 1}, False),
    ({"CA_AIRFRAME": 8, "CA_SV_TL_COUNT": 1}, False),
    ({"CA_AIRFRAME": 7, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 1}, False),
    ({"CA_AIRFRAME": 9, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 1}, False),
    ({"CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 1}, False),  # no airframe: not 8
    # one sign is enough, whatever the others say
    ({"MAV_TYPE": 2, "SYS_AUTOSTART": 14001}, True),
    ({"MAV_TYPE": 15, "SYS_AUTOSTART": 4001, "CA_AIRFRAME": 0, "CA_ROTOR_COUNT": 4}, True),
    ({"MAV_TYPE": 2, "SYS_AUTOSTART": 4001, "CA_AIRFRAME": 8, "CA_ROTOR_COUNT": 3, "CA_SV_TL_COUNT": 1}, True),
])
def test_each_sign_of_a_tricopter_on_both_sides(params, tri):
    ok, why = tricopter_applies(_log(params))
    assert ok is tri, (params, why)
    if tri:
        assert why == ""
    else:
        assert why.startswith("not a single-tilt tricopter (") and why.endswith(NEEDS), why


@pytest.mark.parametrize("params,listed", [
    ({}, "no MAV_TYPE/SYS_AUTOSTART/CA_* parameters"),
    ({"MAV_TYPE": 2}, "MAV_TYPE 2"),
    ({"SYS_AUTOSTART": 4001}, "airframe 4001"),
    ({"CA_ROTOR_COUNT": 4}, "CA_ROTOR_COUNT 4"),
    ({"CA_SV_TL_COUNT": 0}, "CA_SV_TL_COUNT 0"),
    ({"CA_AIRFRAME": 0}, "no MAV_TYPE/SYS_AUTOSTART/CA_* parameters"),  # the airframe type is not listed
    ({"MAV_TYPE": 2.0, "SYS_AUTOSTART": 4001.0, "CA_ROTOR_COUNT": 4.0, "CA_SV_TL_COUNT": 0.0, "CA_AIRFRAME": 0},
     "MAV_TYPE 2, airframe 4001, CA_ROTOR_COUNT 4, CA_SV_TL_COUNT 0"),
])
def test_the_refusal_names_what_the_log_says_it_is(params, listed):
    ok, why = tricopter_applies(_log(params))
    assert ok is False
    assert why == "not a single-tilt tricopter (" + listed + NEEDS


@pytest.mark.parametrize("topics,missing", [
    (_without("actuator_motors"), "actuator_motors"),
    (_without("actuator_motors", "control[0]"), "actuator_motors"),
    (_without("actuator_servos"), "actuator_servos"),
    (_without("actuator_servos", "control[0]"), "actuator_servos"),
    (_without("sensor_combined", "accelerometer_m_s2[0]"), "sensor_combined"),
    # the angular rate comes from vehicle_angular_velocity or, without it, the gyro in sensor_combined
    ({k: v for k, v in _without("vehicle_angular_velocity").items() if k != "sensor_combined"}
     | {"sensor_combined": ("accelerometer_m_s2[0]",)}, "vehicle_angular_velocity"),
    # vehicle_angular_velocity logged without its xyz field does not count either
    ({k: v for k, v in ALL_TOPICS.items() if k != "sensor_combined"}
     | {"sensor_combined": ("accelerometer_m_s2[0]",), "vehicle_angular_velocity": ("timestamp_sample",)},
     "vehicle_angular_velocity"),
    ({}, "actuator_motors, actuator_servos, sensor_combined, vehicle_angular_velocity"),
])
def test_a_tricopter_log_without_a_needed_topic_names_it(topics, missing):
    ok, why = tricopter_applies(_log({"MAV_TYPE": 15}, topics))
    assert ok is False
    assert why == "a tricopter, but " + missing + TOPICS_HINT


@pytest.mark.parametrize("topics", [
    ALL_TOPICS,
    _without("vehicle_angular_velocity"),  # the gyro of sensor_combined is enough
    _without("sensor_combined", "gyro_rad[0]"),  # vehicle_angular_velocity is enough
])
def test_either_angular_rate_source_is_enough(topics):
    assert tricopter_applies(_log({"SYS_AUTOSTART": 14001}, topics)) == (True, "")


def test_a_topic_with_one_sample_is_not_logged():
    d = _log({"MAV_TYPE": 15})
    d.topics["actuator_servos"] = {k: v[:1] for k, v in d.topics["actuator_servos"].items()}
    assert tricopter_applies(d) == (False, "a tricopter, but actuator_servos" + TOPICS_HINT)
