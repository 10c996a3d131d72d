"""Every number, table and figure of the report's flight facts (`analysis.flight.facts`), asserted whole on a
small real ULog written here with the project's encoder and read back by the loader (pyulog): the software
and hardware the log names, the airframe and vehicle type, the armed time, the modes, the failsafes, the
messages, and the completeness verdict with each kind of damage. Variants of the same log (another vehicle
type, no MAV_TYPE, damage the parser reported) are the loaded `ULogData` with one field replaced, the way the
loader would have filled it. Written against the survivors of the mutation run (docs/mutation-testing.md);
tests/analysis/test_verdict_facts.py has the message levels and the intervals."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.vehicle.ulog_writer import ULogEncoder
from tricopter_gcs.analysis.flight import facts
from tricopter_gcs.analysis.ulog_loader import LoggedMessage, load_ulog

START_US = 3_000_000
#: vehicle_status rows: (t from the start [s], arming_state (2 armed), nav_state, vehicle_type, failsafe).
#: The vehicle type changes at the last row (the report takes the last), modes 4 -> 2 -> 18.
STATUS = [(0.0, 1, 4, 2, False), (0.5, 2, 4, 2, False), (1.0, 2, 2, 2, True), (1.5, 2, 2, 2, False),
          (2.0, 1, 18, 2, False), (2.5, 1, 18, 1, False)]
MESSAGES = [(6, 0.25, "info: ready"), (3, 0.75, "err: baro"), (4, 1.25, "warn: wind"), (2, 1.75, "crit: ekf")]
INFO = {"sys_name": "PX4", "ver_hw": "PX4_SITL", "ver_sw": "8c6c9b5ab1e0fe4d", "ver_sw_release": 0x011000FF}
PARAMS = [("MAV_TYPE", 15, True), ("SYS_AUTOSTART", 14001, True)]
#: vehicle_status as an older PX4 logs it: is_rotary_wing, no vehicle_type
OLD_STATUS = "uint64_t timestamp;uint8_t arming_state;uint8_t nav_state;bool is_rotary_wing;bool failsafe;"


def _write(path: Path, status=STATUS, messages=MESSAGES, info=INFO, params=PARAMS) -> Path:
    enc = ULogEncoder()
    b = enc.header(START_US, info, params)
    b += enc.subscribe("vehicle_status")
    events = sorted([(t, 0, row) for t, *row in status] + [(t, 1, (lv, text)) for lv, t, text in messages],
                    key=lambda e: (e[0], e[1]))
    for t, kind, x in events:
        us = START_US + int(round(t * 1e6))
        if kind == 0:
            arming, nav, vtype, fs = x
            b += enc.data("vehicle_status", us, 0, 0, arming, 0, 0, nav, nav, vtype, fs, 2, 1, 1, False, False, True)
        else:
            b += enc.logging(x[0], us, x[1])
    path.write_bytes(b)
    return path


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("facts") / "tri.ulg")


def _tables(sec: dict) -> dict[str, dict]:
    return {t["title"]: t for t in sec["tables"]}


def test_every_fact_of_a_landed_flight(log):
    d = load_ulog(log)
    s = facts(d)
    assert (s["id"], s["title"], s["available"], s["reason"]) == ("facts", "Flight facts", True, "")
    assert s["numbers"] == {
        "px4_version": "v1.16.0", "git_hash": "8c6c9b5ab1e0fe4d", "hardware": "PX4_SITL", "sys_name": "PX4",
        "airframe": 14001, "mav_type": 15, "mav_type_name": "tricopter", "vehicle_type": "rotary wing",
        "duration_s": 2.5, "ulog_format_version": 1, "file_bytes": log.stat().st_size, "topics": 1,
        "appended_data": False,
        "armed_s": 1.5, "failsafes": 1,
        "messages": 4, "errors": 2, "warnings": 1,
        "dropouts": 0, "dropout_s": 0.0, "corrupt": False, "ends_armed": False, "complete": True,
    }
    assert s["damage"] == [] and s["notes"] == []
    t = _tables(s)
    assert list(t) == ["Armed", "Flight modes", "Failsafes", "Logged messages (most severe first)"]
    assert (t["Armed"]["columns"], t["Armed"]["rows"]) == (["from [s]", "to [s]", "duration [s]"], [[0.5, 2.0, 1.5]])
    assert t["Flight modes"]["columns"] == ["mode", "from [s]", "duration [s]"]
    assert t["Flight modes"]["rows"] == [["AUTO_LOITER", 0.0, 1.0], ["POSCTL", 1.0, 1.0], ["AUTO_LAND", 2.0, 0.5]]
    assert (t["Failsafes"]["columns"], t["Failsafes"]["rows"]) == (["from [s]", "to [s]"], [[1.0, 1.5]])
    msgs = t["Logged messages (most severe first)"]
    assert msgs["columns"] == ["t [s]", "level", "text"]
    assert msgs["rows"] == [[1.75, "CRITICAL", "crit: ekf"], [0.75, "ERROR", "err: baro"],
                            [1.25, "WARNING", "warn: wind"], [0.25, "INFO", "info: ready"]]


def test_the_modes_figure(log):
    fig, = facts(load_ulog(log))["figures"]
    assert (fig["id"], fig["title"], fig["xlabel"], fig["kind"]) == ("modes", "Flight modes and arming", "t [s]", "line")
    assert fig["spans"] == [(0.0, 1.0, "AUTO_LOITER"), (1.0, 2.0, "POSCTL"), (2.0, 2.5, "AUTO_LAND")]
    nav, armed = fig["panels"]
    assert (nav["ylabel"], armed["ylabel"]) == ("nav_state", "armed")
    (sn,), (sa,) = nav["series"], armed["series"]
    times = [r[0] for r in STATUS]
    assert sn == {"label": "nav_state", "x": times, "y": [float(r[2]) for r in STATUS], "style": "steps"}
    assert sa == {"label": "armed", "x": times, "y": [1.0 if r[1] == 2 else 0.0 for r in STATUS], "style": "steps"}


def test_a_log_ending_armed_is_not_complete(tmp_path):
    p = _write(tmp_path / "armed.ulg", status=STATUS[:-1] + [(2.5, 2, 18, 1, False)])
    s = facts(load_ulog(p))
    assert s["damage"] == ["the log ends while armed (truncated, power loss or logging stopped early)"]
    n = s["numbers"]
    assert (n["ends_armed"], n["complete"], n["armed_s"]) == (True, False, 1.5)  # the last interval opens at the end: 0 s
    assert _tables(s)["Armed"]["rows"] == [[0.5, 2.0, 1.5], [2.5, 2.5, 0.0]]


def test_damage_the_parser_reported_in_order(log):
    d = load_ulog(log)
    notes = [f"note {k}" for k in range(7)]
    s = facts(dataclasses.replace(d, corrupt=True, parser_notes=notes, dropouts=3, dropout_s=0.25))
    assert s["damage"] == ["the parser met corrupt bytes and skipped or stopped at them", *notes[:5],
                           "3 logger dropouts, 0.250 s of data lost"]
    n = s["numbers"]
    assert (n["corrupt"], n["dropouts"], n["dropout_s"], n["complete"], n["ends_armed"]) == (True, 3, 0.25, False, False)
    for one in (dict(corrupt=True), dict(parser_notes=["skipped 12 bytes"]), dict(dropouts=1, dropout_s=0.01)):
        assert facts(dataclasses.replace(d, **one))["numbers"]["complete"] is False, one


@pytest.mark.parametrize("vtype,name", [(1, "rotary wing"), (2, "fixed wing"), (3, "rover"), (4, "airship"), (7, 7)])
def test_vehicle_type_named_from_the_last_status(log, vtype, name):
    d = load_ulog(log)
    vs = dict(d.topics["vehicle_status"])
    vs["vehicle_type"] = np.array([9] * (len(STATUS) - 1) + [vtype], dtype=np.uint8)
    assert facts(dataclasses.replace(d, topics={**d.topics, "vehicle_status": vs}))["numbers"]["vehicle_type"] == name


@pytest.mark.parametrize("rotary,name", [([0, 0, 0, 0, 0, 1], "rotary wing"), ([1, 1, 1, 1, 1, 0], "fixed wing")])
def test_vehicle_type_from_is_rotary_wing_in_older_logs(tmp_path, rotary, name):
    enc = ULogEncoder(formats={"vehicle_status": OLD_STATUS})
    b = enc.header(START_US, INFO, PARAMS) + enc.subscribe("vehicle_status")
    for (t, arming, nav, _, fs), rw in zip(STATUS, rotary):
        b += enc.data("vehicle_status", START_US + int(round(t * 1e6)), arming, nav, bool(rw), fs)
    p = tmp_path / "old.ulg"
    p.write_bytes(b)
    n = facts(load_ulog(p))["numbers"]
    assert (n["vehicle_type"], n["armed_s"], n["failsafes"]) == (name, 1.5, 1)


@pytest.mark.parametrize("params,airframe,mav,mav_name", [
    ([("MAV_TYPE", 2, True), ("SYS_AUTOSTART", 4001, True)], 4001, 2, "quadrotor"),
    ([("MAV_TYPE", 99, True)], None, 99, "MAV_TYPE 99"),
    ([("SYS_AUTOSTART", 14002, True)], 14002, None, None),
    ([], None, None, None),
])
def test_airframe_and_mav_type_as_the_parameters_say(tmp_path, params, airframe, mav, mav_name):
    n = facts(load_ulog(_write(tmp_path / "p.ulg", params=params)))["numbers"]
    assert (n["airframe"], n["mav_type"], n["mav_type_name"]) == (airframe, mav, mav_name)


@pytest.mark.parametrize("info,version,git,hw,name", [
    ({"ver_sw_release": 0x010F02C0, "ver_sw": "abc"}, "v1.15.2 rc", "abc", None, None),
    ({"ver_sw_release": 0}, None, None, None, None),
    ({}, None, None, None, None),
])
def test_software_and_hardware_as_the_log_says(tmp_path, info, version, git, hw, name):
    n = facts(load_ulog(_write(tmp_path / "i.ulg", info=info)))["numbers"]
    assert (n["px4_version"], n["git_hash"], n["hardware"], n["sys_name"]) == (version, git, hw, name)


def test_without_vehicle_status_the_flight_is_unknown_not_empty(log):
    d = load_ulog(log)
    s = facts(dataclasses.replace(d, topics={}))
    assert s["notes"] == ["no vehicle_status: arming, modes and failsafes are unknown"]
    n = s["numbers"]
    assert "armed_s" not in n and "failsafes" not in n and n["vehicle_type"] is None and n["topics"] == 0
    assert n["ends_armed"] is False and n["complete"] is True
    assert [t["title"] for t in s["tables"]] == ["Logged messages (most severe first)"] and s["figures"] == []


def test_status_without_arming_or_failsafe_fields(log):
    d = load_ulog(log)
    vs = {k: v for k, v in d.topics["vehicle_status"].items() if k not in ("arming_state", "failsafe")}
    s = facts(dataclasses.replace(d, topics={**d.topics, "vehicle_status": vs}))
    n = s["numbers"]
    assert "armed_s" not in n and "failsafes" not in n and n["ends_armed"] is False
    assert [t["title"] for t in s["tables"]] == ["Flight modes", "Logged messages (most severe first)"]
    armed = s["figures"][0]["panels"][1]["series"][0]
    assert armed["y"] == [0.0] * len(STATUS)


def test_no_failsafe_no_failsafe_table(tmp_path):
    p = _write(tmp_path / "nofs.ulg", status=[(t, a, nav, vt, False) for t, a, nav, vt, _ in STATUS])
    s = facts(load_ulog(p))
    assert s["numbers"]["failsafes"] == 0 and "Failsafes" not in _tables(s)


def test_the_messages_table_keeps_the_200_most_severe(log):
    d = load_ulog(log)
    msgs = [LoggedMessage(d.start_s + 0.01 * k, 6, f"info {k}") for k in range(200)]
    msgs.append(LoggedMessage(d.start_s + 2.4, 3, "the error"))
    s = facts(dataclasses.replace(d, messages=msgs))
    rows = _tables(s)["Logged messages (most severe first)"]["rows"]
    assert len(rows) == 200 and rows[0] == [2.4, "ERROR", "the error"] and rows[-1] == [1.98, "INFO", "info 198"]
    assert (s["numbers"]["messages"], s["numbers"]["errors"], s["numbers"]["warnings"]) == (201, 1, 0)


def test_status_without_a_vehicle_type_field_gives_no_type(log):
    """Neither vehicle_type nor is_rotary_wing logged: the type is unknown (None), the rest as before."""
    d = load_ulog(log)
    vs = {k: v for k, v in d.topics["vehicle_status"].items() if k != "vehicle_type"}
    n = facts(dataclasses.replace(d, topics={**d.topics, "vehicle_status": vs}))["numbers"]
    assert n["vehicle_type"] is None and (n["armed_s"], n["failsafes"]) == (1.5, 1)


def test_status_without_nav_state_is_no_status(log):
    """A vehicle_status without nav_state cannot give modes: the section says the flight is unknown."""
    d = load_ulog(log)
    vs = {k: v for k, v in d.topics["vehicle_status"].items() if k != "nav_state"}
    s = facts(dataclasses.replace(d, topics={**d.topics, "vehicle_status": vs}))
    assert s["notes"] == ["no vehicle_status: arming, modes and failsafes are unknown"]
    assert "armed_s" not in s["numbers"] and s["figures"] == []


def test_a_level_outside_syslog_is_shown_as_its_number(log):
    """A logged level the syslog names do not cover (a damaged or foreign log: '9') is listed by its number,
    and is neither an error nor a warning."""
    d = load_ulog(log)
    s = facts(dataclasses.replace(d, messages=[LoggedMessage(d.start_s + 0.5, 9, "odd level")]))
    assert _tables(s)["Logged messages (most severe first)"]["rows"] == [[0.5, "9", "odd level"]]
    assert (s["numbers"]["messages"], s["numbers"]["errors"], s["numbers"]["warnings"]) == (1, 0, 0)
