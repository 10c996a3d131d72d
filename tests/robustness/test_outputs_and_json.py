"""Outputs: the atomic writer's file modes, the output checks before the work, JSON that is always JSON, and
report pages of corrupt logs (control bytes shown, not copied raw)."""
from __future__ import annotations

import contextlib
import html
import io
import json
import os
import re
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings

from harness.malformed import check_message, mutations, to_toml
from harness.paths import CLI, ULOG, env
from harness.robustness_cases import is_root
from tricopter_gcs.errors import InputError

ULOG_FILE = ULOG / "frrs_motor_failure.ulg"


# ------------------------------------------------------------------------------------- atomic writer modes
@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664), (0o000, 0o666)])
def test_new_file_gets_the_umask(tmp_path, mask, mode):
    from tricopter_gcs.io import write_bytes_atomic, write_text_atomic

    old = os.umask(mask)
    try:
        a = write_text_atomic(tmp_path / "a.txt", "x")
        b = write_bytes_atomic(tmp_path / "sub" / "b.bin", b"y")
    finally:
        os.umask(old)
    assert (a.stat().st_mode & 0o777, b.stat().st_mode & 0o777) == (mode, mode)
    assert a.read_text() == "x" and b.read_bytes() == b"y"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "sub"]  # no temporary file left


@pytest.mark.parametrize("mode", [0o640, 0o755, 0o600, 0o444])
def test_overwrite_keeps_the_mode(tmp_path, mode):
    from tricopter_gcs.io import write_text_atomic

    p = tmp_path / "f.params"
    p.write_text("old")
    os.chmod(p, mode)
    old = os.umask(0o022)
    try:
        write_text_atomic(p, "new")
    finally:
        os.umask(old)
    assert p.read_text() == "new" and p.stat().st_mode & 0o777 == mode


def test_generated_files_follow_the_umask(tmp_path):
    """Through the command: generate's files (and so every writer of the CLI) get 0666 less the umask."""
    r = subprocess.run(["sh", "-c", 'umask 027 && exec "$@"', "sh", *CLI, "generate", "--no-sim", "--out",
                        str(tmp_path / "g")], env=env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    modes = {p.stat().st_mode & 0o777 for p in (tmp_path / "g").rglob("*") if p.is_file()}
    assert modes == {0o640}


# ----------------------------------------------------------------------------------- outputs checked first
def test_output_checks_refuse_a_file_in_place_of_a_folder(tmp_path):
    from tricopter_gcs.io import check_output_dir, check_output_file

    f = tmp_path / "f"
    f.write_text("x")
    for call in (lambda: check_output_dir(f), lambda: check_output_dir(f / "sub" / "deeper"),
                 lambda: check_output_file(f / "x.png", "--plot"), lambda: check_output_file(tmp_path, "-o")):
        with pytest.raises(InputError) as ei:
            call()
        check_message(str(ei.value), str(tmp_path))
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing
    assert check_output_file(f, "-o") == f  # an existing file may be replaced


@pytest.mark.skipif(is_root(), reason="root ignores folder permissions (the file-in-place cases run for root)")
def test_output_checks_refuse_a_read_only_folder(tmp_path):
    from tricopter_gcs.io import check_output_dir, check_output_file

    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        for call in (lambda: check_output_dir(ro / "out"), lambda: check_output_file(ro / "x.toml", "-o")):
            with pytest.raises(InputError, match="not writable"):
                call()
    finally:
        os.chmod(ro, 0o700)


# ------------------------------------------------------------------------------------------ JSON is JSON
def _strict(text: str):
    def bad(name):
        raise AssertionError(f"bare {name} in JSON output")

    return json.loads(text, parse_constant=bad)


def test_emit_json_never_prints_nan(capsys):
    import numpy as np

    from tricopter_gcs.cli.main import emit_json

    emit_json({"a": float("nan"), "b": [float("inf"), 1.5, np.float64("-inf"), np.float32(2.0)],
               "c": {"d": np.array([np.nan, 3.0])}, "e": (1, "x", None, True)})
    obj = _strict(capsys.readouterr().out)
    assert obj == {"a": None, "b": [None, 1.5, None, 2.0], "c": {"d": [None, 3.0]}, "e": [1, "x", None, True]}


def test_fit_thrust_json_is_json_on_absurd_speeds(tmp_path):
    csv = tmp_path / "t.csv"
    csv.write_text("speed_rad_s,thrust_n,torque_nm\n1e308,1,0.1\n2,2,0.2\n3,3,0.3\n4,4,0.4\n5,5,0.5\n")
    r = subprocess.run(CLI + ["fit-thrust", str(csv), "--json"], env=env(), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    obj = _strict(r.stdout)
    assert obj["exit_code"] == 2 and "line 2" in obj["error"] and "1e+308" in obj["error"]
    assert r.stderr.count("\n") == 1 and obj["error"] in r.stderr


# ------------------------------------------------------------------------- generate in-process, generated
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(m=mutations({"px4_output": {"motor_outputs": [1, 2, 3], "servo_output": 5, "trim_margin": 1.5,
                                   "indoor_flow": True, "servo_timer_group": 2}},
                   whole=frozenset({"servo_output", "servo_timer_group"})))
def test_generate_refuses_generated_bad_options_and_writes_nothing(m):
    import tempfile
    from pathlib import Path

    from tricopter_gcs.cli.main import main

    with tempfile.TemporaryDirectory() as tmp:
        opts = Path(tmp) / "o.toml"
        opts.write_text(to_toml(m.doc), encoding="utf-8")
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(["generate", "--no-sim", "--options", str(opts), "--out", f"{tmp}/gen", "--json"])
        assert rc == 2, err.getvalue()[:300]
        line = err.getvalue()
        assert line.count("\n") == 1 and line.startswith("tricopter-gcs: error: ")
        check_message(line.strip(), str(opts))
        assert _strict(out.getvalue()) == {"error": line.strip().removeprefix("tricopter-gcs: error: "),
                                           "exit_code": 2}
        assert sorted(p.name for p in Path(tmp).iterdir()) == ["o.toml"]


# ------------------------------------------------------------------------------- corrupt log report pages
def test_report_pages_show_control_bytes_escaped(tmp_path, shared_data):
    from tricopter_gcs.analysis.ulog_loader import load_ulog

    src = ULOG / "roboto_test_v1.12.3_fmuv5.ulg"  # a small log with logged messages
    d = load_ulog(src)
    raw = src.read_bytes()
    needle = next(m.text[-12:] for m in d.messages
                  if len(m.text) >= 16 and m.text.isascii() and raw.count(m.text[-12:].encode()) == 1)
    at = raw.index(needle.encode())
    # the same length, so the log's framing is intact: NUL, BEL, ESC and DEL inside a logged message
    bad = raw[:at + 2] + b"\x00\x07\x1b\x7f" + raw[at + 6:]
    log = tmp_path / "corrupt.ulg"
    log.write_bytes(bad)
    r = subprocess.run(CLI + ["report", str(log), "--out", str(tmp_path / "rep")], env=env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr
    for name in ("corrupt.md", "corrupt.html"):
        page = (tmp_path / "rep" / name).read_text("utf-8")
        assert not re.search("[\x00-\x08\x0b-\x1f\x7f]", page), name
        shown = needle[:2] + "\\x00\\x07\\x1b\\x7f" + needle[6:]
        assert (html.escape(shown) if name.endswith(".html") else shown) in page, name


def test_report_of_a_header_only_log_is_an_error(tmp_path, shared_data):
    log = tmp_path / "hdr.ulg"
    log.write_bytes(ULOG_FILE.read_bytes()[:16])
    r = subprocess.run(CLI + ["report", str(log), "--out", str(tmp_path / "rep"), "--json"], env=env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "empty log" in r.stderr and r.stderr.count("\n") == 1
    assert _strict(r.stdout)["exit_code"] == 2
    assert not (tmp_path / "rep").exists()
