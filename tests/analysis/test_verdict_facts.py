"""The report's flight facts (`analysis.flight.facts`, through `build_report`) on small real ULog files
written in the test with the project's ULog encoder (`sitl_bridge.vehicle.ulog_writer`) and read back by
pyulog: logged messages of every level (plain and tagged), armed intervals (one closed, one open at the end
of the log), failsafe intervals, flight modes. The counts and intervals are asserted exactly against the
scenario the file was written from; tables round to 6 significant digits, and the scenario's times are
exact at that precision. One test compares with pyulog's own reading of two shared real PX4 logs (skips
without them)."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.vehicle.ulog_writer import ULogEncoder
from tricopter_gcs.analysis.flight import facts
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.analysis.ulog_loader import load_ulog

START_US = 2_000_000  # the header's start time; the tables give times from it

#: syslog levels as the report names them; the errors are the four most severe, the warnings level 4
NAMES = ["EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG"]
ERROR_NAMES = {"EMERGENCY", "ALERT", "CRITICAL", "ERROR"}

#: (level, t from the start [s], text), plain LOGGING messages ('L')
MESSAGES = [
    (6, 0.25, "info: logger started"), (4, 0.5, "warn: low battery"), (3, 0.75, "err: sensor timeout"),
    (7, 1.0, "debug: tick"), (0, 1.25, "emergency: motor failure"), (1, 1.5, "alert: gps lost"),
    (2, 1.75, "critical: ekf reset"), (3, 2.0, "err: baro stale"), (4, 2.25, "warn: wind"), (5, 2.5, "notice: rtl"),
    (6, 2.75, "info: landing"), (4, 3.0, "warn: geofence"), (2, 3.25, "critical: failsafe"), (6, 3.5, "info: landed"),
]
#: tagged LOGGING messages ('C', PX4 >= v1.13): (level, tag, t [s], text)
TAGGED = [(3, 7, 0.625, "tagged err"), (4, 7, 1.125, "tagged warn"), (4, 9, 2.125, "tagged warn 2"),
          (6, 9, 2.625, "tagged info")]

#: vehicle_status rows: (t [s], arming_state (2 = armed), nav_state, failsafe); repeated states on purpose
STATUS = [
    (0.0, 1, 0, False), (0.5, 1, 0, False), (1.0, 2, 2, False), (1.5, 2, 2, False), (2.5, 2, 2, True),
    (3.0, 2, 2, True), (3.25, 2, 5, False), (4.0, 1, 5, False), (5.0, 2, 2, False), (6.5, 2, 2, True),
    (7.0, 2, 2, True),
]
#: the same flight landed and disarmed at the end: every interval closed
STATUS_LANDED = STATUS[:-2] + [(6.5, 2, 2, True), (7.0, 2, 18, False), (7.75, 1, 18, False), (8.5, 1, 18, False)]


def _tagged(level: int, tag: int, t_us: int, text: str) -> bytes:
    """LOGGING_TAGGED ('C'): uint8 level ('0' + level), uint16 tag, uint64 timestamp, the text."""
    payload = struct.pack("<BHQ", ord("0") + level, tag, t_us) + text.encode()
    return struct.pack("<HB", len(payload), ord("C")) + payload


def _write(path: Path, status, messages=MESSAGES, tagged=TAGGED) -> Path:
    enc = ULogEncoder()
    b = enc.header(START_US, {"sys_name": "PX4", "ver_sw_release": 0x010F00FF},
                   [("MAV_TYPE", 2, True), ("SYS_AUTOSTART", 4001, True)])
    b += enc.subscribe("vehicle_status")
    events = [(t, 0, ("status", row)) for t, *row in status]
    events += [(t, 1, ("msg", (lvl, text))) for lvl, t, text in messages]
    events += [(t, 1, ("tag", (lvl, tag, text))) for lvl, tag, t, text in tagged]
    for t, _, (kind, x) in sorted(events, key=lambda e: (e[0], e[1])):
        us = START_US + int(round(t * 1e6))
        if kind == "status":
            arming, nav, fs = x
            b += enc.data("vehicle_status", us, 0, 0, arming, 0, 0, nav, nav, 1, fs, 2, 1, 1, False, False, True)
        elif kind == "msg":
            b += enc.logging(x[0], us, x[1])
        else:
            b += _tagged(x[0], x[1], us, x[2])
    assert max(t for t, *_ in status) >= max([m[1] for m in messages] + [m[2] for m in tagged] + [0.0])  # the last status ends the log
    path.write_bytes(b)
    return path


def _intervals(rows, which) -> list[tuple[float, float]]:
    """The scenario's intervals where ``which(row)`` holds (state held until the next row; open at the end)."""
    out, start = [], None
    for t, *row in rows:
        if which(row) and start is None:
            start = t
        elif not which(row) and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, rows[-1][0]))
    return out


def _table(sec: dict, title: str) -> list[list]:
    found = [t for t in sec["tables"] if t["title"].startswith(title)]
    assert len(found) == 1, [t["title"] for t in sec["tables"]]
    return found[0]["rows"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("facts")
    return {"armed_end": _write(tmp / "armed_end.ulg", STATUS), "landed": _write(tmp / "landed.ulg", STATUS_LANDED)}


def test_the_file_reads_back_as_written(logs):
    """The scenario arrives through pyulog unchanged (so the tests below test the report, not the writer)."""
    d = load_ulog(logs["armed_end"])
    assert d.start_s == START_US * 1e-6 and d.end_s == pytest.approx(START_US * 1e-6 + STATUS[-1][0], abs=1e-9)
    assert sorted((m.level, round(m.t_s - d.start_s, 6), m.text) for m in d.messages) == sorted(
        [(lvl, t, text) for lvl, t, text in MESSAGES] + [(lvl, t, text) for lvl, _, t, text in TAGGED])
    np.testing.assert_array_equal(d.topics["vehicle_status"]["arming_state"], [r[1] for r in STATUS])


@pytest.mark.parametrize("name", ["armed_end", "landed"])
def test_errors_and_warnings_counted_by_level(logs, name):
    f = build_report(logs[name], ReportOptions())["sections"]["facts"]
    n = f["numbers"]
    levels = [m[0] for m in MESSAGES] + [m[0] for m in TAGGED]
    assert n["messages"] == len(levels) == 18
    assert n["errors"] == sum(NAMES[lv] in ERROR_NAMES for lv in levels) == 7
    assert n["warnings"] == sum(NAMES[lv] == "WARNING" for lv in levels) == 5
    # the messages table: most severe first, then by time, each with its level's name and time from the start
    rows = _table(f, "Logged messages")
    everything = [(lv, t, text) for lv, t, text in MESSAGES] + [(lv, t, text) for lv, _, t, text in TAGGED]
    assert rows == [[t, NAMES[lv], text] for lv, t, text in sorted(everything, key=lambda m: (m[0], m[1]))]


def test_one_message_of_each_level(tmp_path):
    """Each level alone: exactly levels 0-3 count as an error, exactly level 4 as a warning."""
    for lv in range(8):
        p = _write(tmp_path / f"l{lv}.ulg", STATUS_LANDED, messages=[(lv, 1.0, f"level {lv}")], tagged=[])
        n = facts(load_ulog(p))["numbers"]
        assert (n["messages"], n["errors"], n["warnings"]) == (1, int(lv <= 3), int(lv == 4)), lv
        assert _table(facts(load_ulog(p)), "Logged messages") == [[1.0, NAMES[lv], f"level {lv}"]]
    p = _write(tmp_path / "none.ulg", STATUS_LANDED, messages=[], tagged=[])
    n = facts(load_ulog(p))["numbers"]
    assert (n["messages"], n["errors"], n["warnings"]) == (0, 0, 0)


@pytest.mark.parametrize("name,status", [("armed_end", STATUS), ("landed", STATUS_LANDED)])
def test_armed_intervals(logs, name, status):
    f = build_report(logs[name], ReportOptions())["sections"]["facts"]
    armed = _intervals(status, lambda r: r[0] == 2)
    assert armed == ([(1.0, 4.0), (5.0, 7.0)] if name == "armed_end" else [(1.0, 4.0), (5.0, 7.75)])
    assert _table(f, "Armed") == [[a, b, b - a] for a, b in armed]
    assert f["numbers"]["armed_s"] == sum(b - a for a, b in armed)
    ends_armed = name == "armed_end"
    assert f["numbers"]["ends_armed"] is ends_armed
    assert f["numbers"]["complete"] is (not ends_armed)
    assert any("ends while armed" in x for x in f["damage"]) is ends_armed
    assert f["numbers"]["duration_s"] == status[-1][0]


@pytest.mark.parametrize("name,status", [("armed_end", STATUS), ("landed", STATUS_LANDED)])
def test_failsafe_intervals(logs, name, status):
    f = build_report(logs[name], ReportOptions())["sections"]["facts"]
    fs = _intervals(status, lambda r: r[2])
    assert fs == [(2.5, 3.25), (6.5, 7.0)]  # armed_end: the second one open until the end of the log (7.0 s)
    assert f["numbers"]["failsafes"] == len(fs) == 2
    assert _table(f, "Failsafes") == [[a, b] for a, b in fs]


def test_no_failsafe_no_failsafe_table(tmp_path):
    calm = [(t, arm, nav, False) for t, arm, nav, _ in STATUS_LANDED]
    f = facts(load_ulog(_write(tmp_path / "calm.ulg", calm)))
    assert f["numbers"]["failsafes"] == 0
    assert not [t for t in f["tables"] if t["title"] == "Failsafes"]
    assert _table(f, "Armed") == [[1.0, 4.0, 3.0], [5.0, 7.75, 2.75]]


def test_flight_modes(logs):
    f = facts(load_ulog(logs["landed"]))
    assert _table(f, "Flight modes") == [["MANUAL", 0.0, 1.0], ["POSCTL", 1.0, 2.25], ["AUTO_RTL", 3.25, 1.75],
                                         ["POSCTL", 5.0, 2.0], ["AUTO_LAND", 7.0, 1.5]]


# ------------------------------------------------------------------------------------ shared real logs
def _raw_intervals(t_us: np.ndarray, flag: np.ndarray, end_us: int) -> list[tuple[float, float]]:
    rows = [(float(t), bool(f)) for t, f in zip(t_us, flag)]
    out, start = [], None
    for t, f in rows:
        if f and start is None:
            start = t
        elif not f and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, float(end_us)))
    return out


@pytest.mark.parametrize("name", ["frrs_ekf_failure.ulg", "auterion_quadrotor_local.ulg"])
def test_shared_logs_against_pyulog(shared_data, name):
    """Two real PX4 logs with errors, warnings and armed flights: the report's counts and intervals are what
    pyulog itself reads (levels as PX4 writes them, ASCII '0' + level)."""
    from pyulog import ULog

    path = shared_data / "ulog" / name
    u = ULog(str(path))
    raw = [m.log_level for m in u.logged_messages] + [m.log_level for v in u.logged_messages_tagged.values() for m in v]
    assert all(ord("0") <= lv <= ord("7") for lv in raw)
    errors = sum(lv <= ord("3") for lv in raw)
    warnings = sum(lv == ord("4") for lv in raw)
    assert errors >= 1 and warnings >= 2  # the logs were chosen for it
    vs = next(d for d in u.data_list if d.name == "vehicle_status" and d.multi_id == 0).data
    armed = _raw_intervals(vs["timestamp"], vs["arming_state"] == 2, u.last_timestamp)
    fs = _raw_intervals(vs["timestamp"], vs["failsafe"].astype(bool), u.last_timestamp)
    assert armed

    f = build_report(path, ReportOptions())["sections"]["facts"]
    n = f["numbers"]
    assert (n["messages"], n["errors"], n["warnings"]) == (len(raw), errors, warnings)
    start = u.start_timestamp
    rows = _table(f, "Armed")
    assert len(rows) == len(armed)
    for (a, b), row in zip(armed, rows):
        assert row == pytest.approx([(a - start) * 1e-6, (b - start) * 1e-6, (b - a) * 1e-6], rel=1e-5, abs=1e-5)
    assert n["failsafes"] == len(fs)
