"""Damaged logs: every 5 % prefix, corrupted bytes, a zero-length file, and 1,000 seeded mutations of real
logs. The report is written for what can be read (the damage stated in the facts section) or the input is
refused with exit code 2 and one line; never a traceback."""
from __future__ import annotations

import random
from pathlib import Path

import pytest

from tricopter_gcs.analysis.report import ReportOptions, report_one
from tricopter_gcs.analysis.ulog_loader import load_ulog
from harness.paths import ULOG

needs_logs = pytest.mark.skipif(not ULOG.is_dir(), reason=f"{ULOG} not present (shared real ULogs)")


def _check(r, path: Path) -> None:
    """A result is either a report or a one-line refusal (exit 2) naming the file."""
    if r.ok:
        assert r.exit_code in (0, 1)
        assert r.summary["name"] == path.name
    else:
        assert r.exit_code == 2 and str(path) in r.error and "\n" not in r.error


@needs_logs
@pytest.mark.parametrize("name", ["roboto_test_v1.12.3_fmuv5.ulg", "frrs_motor_failure.ulg"])
def test_every_5_percent_prefix(tmp_path, name):
    src = (ULOG / name).read_bytes()
    full = load_ulog(ULOG / name)
    durations = []
    for pct in range(5, 100, 5):
        p = tmp_path / f"{pct}.ulg"
        p.write_bytes(src[: len(src) * pct // 100])
        r = report_one(str(p), ReportOptions(), keep_report=True)
        _check(r, p)
        if r.ok:
            f = r.report["sections"]["facts"]["numbers"]
            durations.append(f["duration_s"])
            assert f["duration_s"] <= full.duration_s + 1e-6
    assert len(durations) >= 15  # the valid part is reported
    assert durations == sorted(durations)  # a longer prefix never reports less


@needs_logs
def test_truncated_flight_is_flagged_incomplete(tmp_path):
    """frrs_motor_failure is armed for most of its length: a 60 % prefix ends while armed."""
    src = (ULOG / "frrs_gps_interference.ulg").read_bytes()
    p = tmp_path / "cut.ulg"
    p.write_bytes(src[: len(src) * 60 // 100])
    r = report_one(str(p), ReportOptions(), keep_report=True)
    facts = r.report["sections"]["facts"]
    assert not facts["numbers"]["complete"]
    assert any("ends while armed" in x for x in facts["damage"])
    whole = report_one(str(ULOG / "frrs_gps_interference.ulg"), ReportOptions(), keep_report=True)
    assert not any("ends while armed" in x for x in whole.report["sections"]["facts"]["damage"])


@needs_logs
def test_corrupted_bytes_are_stated(tmp_path):
    src = bytearray((ULOG / "pyulog_sample_px4_events.ulg").read_bytes())
    rnd = random.Random(7)
    mid = len(src) // 2
    for k in range(mid, mid + 4000):
        src[k] = rnd.randrange(256)
    p = tmp_path / "corrupt.ulg"
    p.write_bytes(bytes(src))
    r = report_one(str(p), ReportOptions(), keep_report=True)
    assert r.ok
    facts = r.report["sections"]["facts"]
    assert facts["numbers"]["corrupt"] is True and not facts["numbers"]["complete"]
    assert any("corrupt" in x for x in facts["damage"])
    # the data after the damage is still there (pyulog resynchronises): most of the duration remains
    assert facts["numbers"]["duration_s"] > 0.9 * load_ulog(ULOG / "pyulog_sample_px4_events.ulg").duration_s


def test_zero_length_file_is_refused(tmp_path):
    p = tmp_path / "zero.ulg"
    p.write_bytes(b"")
    r = report_one(str(p), ReportOptions())
    assert not r.ok and r.exit_code == 2 and "empty file" in r.error


def _mutate(b: bytes, rnd: random.Random) -> bytes:
    a = bytearray(b)
    for _ in range(rnd.randint(1, 4)):
        op = rnd.randrange(7)
        i = rnd.randrange(len(a)) if a else 0
        n = rnd.randint(1, 512)
        if op == 0 and a:  # flip bits
            for _ in range(rnd.randint(1, 16)):
                k = rnd.randrange(len(a))
                a[k] ^= 1 << rnd.randrange(8)
        elif op == 1:  # overwrite with random bytes
            a[i:i + n] = bytes(rnd.randrange(256) for _ in range(min(n, len(a) - i)))
        elif op == 2:  # delete
            del a[i:i + n]
        elif op == 3:  # insert random bytes
            a[i:i] = bytes(rnd.randrange(256) for _ in range(n))
        elif op == 4 and a:  # duplicate a range
            j = rnd.randrange(len(a))
            a[i:i] = a[j:j + n]
        elif op == 5:  # truncate
            del a[i:]
        else:  # a header/definition byte (message sizes and types live there)
            if len(a) > 16:
                k = rnd.randrange(min(len(a), 4096))
                a[k] = rnd.choice([0, 0xFF, rnd.randrange(256)])
    return bytes(a)


@needs_logs
@pytest.mark.slow
def test_fuzz_1000_seeded_mutations_no_traceback(tmp_path):
    """Small real bases (prefixes of two logs with definitions and data) keep each case ~30 ms. pyulog
    loops forever on some damaged files: the loader's time limit (0.25 s here) turns that into a refusal."""
    bases = [(ULOG / "frrs_gps_interference.ulg").read_bytes()[:60_000],
             (ULOG / "frrs_motor_failure.ulg").read_bytes()[:100_000]]
    rnd = random.Random(20261217)
    outcomes = {"report": 0, "refused": 0}
    p = tmp_path / "fuzz.ulg"
    opts = ReportOptions(parse_time_limit_s=0.25)  # a 100 kB base parses in ~20 ms; an endless loop is cut
    for case in range(1000):
        data = _mutate(bases[case % 2], rnd)
        p.write_bytes(data)
        r = report_one(str(p), opts)  # any exception other than InputError fails the test here
        _check(r, p)
        outcomes["report" if r.ok else "refused"] += 1
        if not r.ok:
            assert r.error.startswith((f"{p}: empty log", f"{p}: damaged ULog", f"{p}: not a readable ULog")), r.error
    # a damaged definitions section leaves no logged data: that log is refused as empty (exit 2), never reported
    # "complete"; measured on these seeds: 285 of 1000 reported, the rest refused with one of the reasons above
    assert outcomes["report"] > 200
    assert outcomes["refused"] > 0


def test_the_parse_time_limit_fires_again_when_its_first_exception_is_dropped():
    """Python drops an exception raised inside a weakref or GC callback ("Exception ignored in ..."): a loaded
    CI run's fuzz test printed that for the loader's _ParseTimeout. A one-shot timer then never fires again
    and an endless parse runs on. Here the body drops the first timeout itself and must see a second one."""
    import time

    from tricopter_gcs.analysis.ulog_loader import _ParseTimeout, _time_limit

    seen = []
    t0 = time.monotonic()
    with pytest.raises(_ParseTimeout):
        with _time_limit(0.1):
            while time.monotonic() - t0 < 5.0:  # the "endless" parse, bounded so the old timer fails, not hangs
                try:
                    time.sleep(0.01)
                except _ParseTimeout:
                    if seen:
                        raise
                    seen.append(time.monotonic() - t0)  # the first is dropped, as in a callback
    assert len(seen) == 1 and 0.09 < seen[0] < 0.5, seen
    assert time.monotonic() - t0 < 1.5  # the repeat came 0.5 s after the first
