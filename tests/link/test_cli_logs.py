"""`logs list` / `logs download` end to end: a scripted vehicle serves real ULog files through the reference
vehicle's log server (PX4's log protocol) on the ground port of a free instance; real MAVLink bytes."""
from __future__ import annotations

import json
import os

import pytest

from harness.log_vehicle import log_vehicle, put_log
from harness.paths import ULOG
from tricopter_gcs.cli.main import main

LOG = ULOG / "frrs_motor_failure.ulg"  # 621,491 bytes: 6,906 chunks


@pytest.fixture
def root(tmp_path):
    if not LOG.is_file():
        pytest.skip(f"{LOG} absent")
    r = tmp_path / "vehicle"
    put_log(r, "10_00_00.ulg", b"ULog\x01\x12\x35" + bytes(993))
    put_log(r, "11_00_00.ulg", LOG.read_bytes())
    return r


def test_list_then_download_the_latest(loop_instance, tmp_path, capsys, monkeypatch):
    if not LOG.is_file():
        pytest.skip(f"{LOG} absent")
    root = tmp_path / "vehicle"
    newest = put_log(root, "09_00_00.ulg", LOG.read_bytes())  # id 0, but the newest: PX4's ids are not in time order
    older = put_log(root, "10_00_00.ulg", b"ULog\x01\x12\x35" + bytes(993))
    os.utime(older, (1_800_000_000, 1_800_000_000))
    os.utime(newest, (1_800_003_600, 1_800_003_600))
    monkeypatch.chdir(tmp_path)
    with log_vehicle(14550 + loop_instance, root):
        assert main(["logs", "list", "--instance", str(loop_instance), "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert [(e["id"], e["size_bytes"], e["time_utc_s"]) for e in doc["logs"]] == [
            (0, LOG.stat().st_size, 1_800_003_600), (1, 1000, 1_800_000_000)]
        assert main(["logs", "download", "--latest", "--instance", str(loop_instance)]) == 0
    cap = capsys.readouterr()
    (out,) = tmp_path.glob("log-*.ulg")
    assert out.name == "log-0-20270115T090000Z.ulg"  # named after the log's own UTC time
    assert out.read_bytes() == LOG.read_bytes()
    assert cap.out.startswith(f"log 0: {LOG.stat().st_size:,} bytes in ") and "size verified" in cap.out
    assert cap.err.splitlines() == [f"downloading log 0 (0.6 MB) to {out.name}..."]  # not a terminal: one line


def test_a_drop_half_way_resumes_where_it_stopped(root, loop_instance, tmp_path, capsys):
    out = tmp_path / "flight.ulg"
    argv = ["logs", "download", "1", "--instance", str(loop_instance), "-o", str(out)]
    with log_vehicle(14550 + loop_instance, root, quiet_after=3000):  # the link drops after 3,000 chunks
        assert main(argv + ["--stall-timeout-s", "1"]) == 3
    err = capsys.readouterr().err.splitlines()[-1]
    assert "chunks still missing" in err and f"chunks kept in {out}.part" in err
    assert not out.exists() and (tmp_path / "flight.ulg.part").stat().st_size == LOG.stat().st_size
    with log_vehicle(14550 + loop_instance, root) as v:
        assert main(argv + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert out.read_bytes() == LOG.read_bytes()
    assert doc["resumed"] is True and doc["ulog"] is True
    # only the rest was asked for: the first request starts at a chunk the first attempt did not get
    ofs0 = v.requests[0][0]
    assert ofs0 % 90 == 0 and 2000 * 90 <= ofs0 <= 3016 * 90  # quiet after the burst of 16 that passes 3,000
    assert doc["chunks_received"] == 6906 - ofs0 // 90
    assert sorted(os.listdir(tmp_path)) == ["flight.ulg", "vehicle"]  # the partial files are gone


def test_no_resume_starts_from_the_first_byte(root, loop_instance, tmp_path, capsys):
    out = tmp_path / "flight.ulg"
    argv = ["logs", "download", "1", "--instance", str(loop_instance), "-o", str(out)]
    with log_vehicle(14550 + loop_instance, root, quiet_after=3000):
        assert main(argv + ["--stall-timeout-s", "1"]) == 3
    with log_vehicle(14550 + loop_instance, root) as v:
        assert main(argv + ["--no-resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["resumed"] is False and v.requests[0][0] == 0
    assert out.read_bytes() == LOG.read_bytes()


def test_an_unknown_id_is_bad_input(root, loop_instance, tmp_path, capsys):
    with log_vehicle(14550 + loop_instance, root):
        assert main(["logs", "download", "7", "--instance", str(loop_instance), "-o", str(tmp_path / "x.ulg")]) == 2
    assert capsys.readouterr().err.strip() == "tricopter-gcs: error: log 7: not on vehicle 1 (its logs: 0, 1)"
    assert not (tmp_path / "x.ulg").exists()
