"""What a PX4 user reads: Markdown tables whose cells and headers hold a ``|`` (``max |e|``, ``|tau|``) keep
their columns, the section numbers are a table, and attitude and rates are shown in degrees while the
numbers stay in SI (the tracking table's per-mode RMS in deg recombines to the section's RMS in rad)."""
from __future__ import annotations

import math
import re

import pytest

from harness.paths import REPO
from harness.synth_flight import hop, write_flight
from tricopter_gcs.analysis import render
from tricopter_gcs.analysis.report import ReportOptions, build_report

SHARED = REPO.parent / "shared" / "data" / "ulog"


def _cols(line: str) -> int:
    """Cells of a Markdown table row: split on the pipes that are not escaped."""
    return len(re.split(r"(?<!\\)\|", line.strip())) - 2


def _tables_consistent(md: str) -> int:
    """Every row of every table has as many cells as its header; returns the number of tables."""
    n = 0
    lines = md.splitlines()
    for i, ln in enumerate(lines):
        if ln.startswith("|---") or ln.startswith("|---|"):
            head = _cols(lines[i - 1])
            j = i + 1
            while j < len(lines) and lines[j].startswith("|"):
                assert _cols(lines[j]) == head, (lines[i - 1], lines[j])
                j += 1
            n += 1
    return n


def test_pipes_in_headers_and_cells_are_escaped():
    t = {"title": "x", "columns": ["name", "max |e|", "note"], "rows": [["a", 1.0, "|tau| < 0.05"], ["b|c", 2.0, "ok"]]}
    md = render._md_table(t)
    assert "max \\|e\\|" in md and "\\|tau\\| < 0.05" in md and "b\\|c" in md
    assert _tables_consistent(md) == 1


def test_fidelity_markdown_escapes_tau():
    from tricopter_gcs.plots import fidelity_markdown

    summaries = [{"gain_set": "paper", "claims": [{"claim": "|tau| within 0.05 N m", "paper": "yes",
                                                    "simulated": "max |tau| 0.04", "verdict": "holds"}]}]
    md = fidelity_markdown(summaries, {"paper": []})
    row = next(ln for ln in md.splitlines() if "tau" in ln and not ln.startswith("#"))
    assert _cols(row) == 4 and _tables_consistent(md) >= 1


def test_report_numbers_are_a_table(tmp_path):
    z, landed = hop()
    p = write_flight(tmp_path / "f.ulg", 10.0, z=z, landed=landed)
    rep = build_report(p, ReportOptions())
    md = render.markdown(rep)
    assert "| number | value |" in md and "| `duration_s` | 10 |" in md
    assert "`duration_s` = " not in md
    assert _tables_consistent(md) >= 3
    assert "<table class='numbers'><tr><th>number</th><th>value</th></tr>" in render.html(rep)


def test_attitude_and_rates_in_degrees_numbers_in_si():
    p = SHARED / "pyulog_sample_px4_events.ulg"
    if not p.is_file():
        pytest.skip(f"{p} not present (the shared real PX4 logs live in ../shared/data/ulog)")
    rep = build_report(p, ReportOptions())
    tr = rep["sections"]["tracking"]
    table = tr["tables"][0]
    assert "max \\|e\\|" in render.markdown(rep)
    units = {r[0]: r[6] for r in table["rows"]}
    assert units["attitude"] == "deg" and units["rates"] == "deg/s" and units["position"] == "m"
    for kind, axes, k in (("attitude", ("roll", "pitch", "yaw"), math.degrees(1.0)), ("rates", ("p", "q", "r"), math.degrees(1.0)),
                          ("position", ("north", "east", "down"), 1.0)):
        for ax in axes:
            rows = [r for r in table["rows"] if r[0] == kind and r[2] == ax]
            n = sum(r[3] for r in rows)
            pooled = math.sqrt(sum(r[3] * r[4] ** 2 for r in rows) / n)
            assert pooled == pytest.approx(tr["numbers"][f"{kind}_{ax}_rms"] * k, rel=1e-4), (kind, ax)
    fig = next(f for f in tr["figures"] if f["id"] == "track_attitude")
    assert fig["panels"][0]["ylabel"] == "roll [deg]"


def test_mode_names_are_written_on_the_time_plots():
    """The flight-mode spans carry PX4's mode names (on the top panel, where the name fits), not numbers."""
    import xml.etree.ElementTree as ET

    from tricopter_gcs.analysis.base import figure, series
    from tricopter_gcs.analysis.svg import figure_svg

    x = [0.0, 10.0, 20.0]
    spec = figure("f", "t", "t [s]", [{"ylabel": "a", "series": [series("a", x, [0, 1, 0])]},
                                      {"ylabel": "b", "series": [series("b", x, [0, 1, 0])]}],
                  spans=[(0.0, 9.0, "AUTO_LOITER"), (9.0, 9.1, "OFFBOARD"), (9.1, 20.0, "AUTO_LAND")])
    root = ET.fromstring(figure_svg(spec))
    names = [t.text for t in root.iter("{http://www.w3.org/2000/svg}text") if t.get("class") == "span"]
    assert names == ["AUTO_LOITER", "AUTO_LAND"]  # OFFBOARD's 0.1 s span is too narrow for its name
