"""Batches keep every report: five logs all named flight.ulg (hover-test names every log so) from five
folders give five pages named after their folders, an index whose rows link each to its own page, and
`--against` columns named by the paths. The logs are written in the test with the project's ULog encoder
(harness.synth_flight), each with its own duration so that a page can be told from another."""
from __future__ import annotations

import json
import re
import subprocess

import pytest

from harness.paths import CLI, env
from harness.synth_flight import hop, write_flight
from tricopter_gcs.analysis.report import output_names

FOLDERS = ["A", "B", "C", "D", "E"]


def _five(tmp_path):
    paths = []
    for k, name in enumerate(FOLDERS):
        (tmp_path / "runs" / name).mkdir(parents=True)
        z, landed = hop(t_end=10.0 + k)
        paths.append(write_flight(tmp_path / "runs" / name / "flight.ulg", 10.0 + k, z=z, landed=landed))
    return paths


def test_output_names_are_unique_and_minimal():
    assert output_names(["x/a.ulg", "y/b.ulg"]) == [("a", "a.ulg"), ("b", "b.ulg")]
    assert output_names(["r/A/flight.ulg", "r/B/flight.ulg"]) == [("A-flight", "A/flight.ulg"), ("B-flight", "B/flight.ulg")]
    # two levels where one does not tell them apart
    assert output_names(["1/A/f.ulg", "2/A/f.ulg", "B/f.ulg"]) == [
        ("1-A-f", "1/A/f.ulg"), ("2-A-f", "2/A/f.ulg"), ("B-f", "B/f.ulg")]
    # the same path twice: numbered, never overwritten
    (s1, _), (s2, l2) = output_names(["/q/f.ulg", "/q/f.ulg"])
    assert s1 != s2 and s2.endswith("-2") and l2.endswith("(2)")


def test_five_flight_ulg_from_five_folders_keep_five_reports(tmp_path):
    paths = _five(tmp_path)
    out = tmp_path / "out"
    r = subprocess.run(CLI + ["report", *map(str, paths), "--out", str(out), "--workers", "2", "--json"],
                       capture_output=True, text=True, env=env(), timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    logs = json.loads(r.stdout)["logs"]
    htmls = [x["files"]["html"] for x in logs]
    assert [h.rsplit("/", 1)[-1] for h in htmls] == [f"{n}-flight.html" for n in FOLDERS]
    assert sorted(p.name for p in out.glob("*.html")) == sorted([f"{n}-flight.html" for n in FOLDERS] + ["index.html"])
    # each page is its own log's: its title names the folder, its duration is that log's
    for k, (name, h) in enumerate(zip(FOLDERS, htmls)):
        page = open(h).read()
        assert f"<title>Flight report: {name}/flight.ulg: " in page
        rep = json.loads((out / f"{name}-flight.report.json").read_text())
        assert rep["log"] == str(paths[k]) and rep["sections"]["facts"]["numbers"]["duration_s"] == pytest.approx(10.0 + k)
    # the index: one row per log, each linking to its own page under its own label
    idx = (out / "index.html").read_text()
    links = re.findall(r"<a href='([^']+)'>([^<]+)</a>", idx)
    assert links == [(f"{n}-flight.html", f"{n}/flight.ulg") for n in FOLDERS]
    md = (out / "index.md").read_text()
    assert all(f"| {n}/flight.ulg |" in md for n in FOLDERS)


def test_against_columns_are_named_by_their_paths(tmp_path):
    five = _five(tmp_path)
    a, b = five[0], five[4]  # 10 s and 14 s: the durations differ by 29 %, beyond the 10 % tolerance
    out = tmp_path / "cmp"
    r = subprocess.run(CLI + ["report", str(a), "--against", str(b), "--out", str(out)], capture_output=True,
                       text=True, env=env(), timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    md = (out / "A-flight.md").read_text()
    assert "## Against E/flight.ulg" in md
    assert "| section | number | A/flight.ulg | E/flight.ulg | relative |" in md
    assert re.search(r"\| facts \| duration_s \| 10 \| 14 \|", md), md
    assert md.splitlines()[0].startswith("# Flight report: A/flight.ulg: ")
    assert "A/flight.ulg" in (out / "A-flight.html").read_text()
