"""Flight Review parity where users look: the one-screen summary first (verdict, duration, modes, max tilt,
failsafes, crash, checks), flight modes by name on the mode plot and the armed panel on a 0/1 axis, mode
changes and logged messages (STATUSTEXT) marked on the time plots where they happened, the legend off the
data, motors and the tilt servo in separate panels, and figures at the page's width in a real browser.
Logs: written in the test (harness.synth_setpoints) and the shared real frrs_ekf_failure.ulg."""
from __future__ import annotations

import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest

from harness.paths import ULOG
from harness.synth_setpoints import START_US, write_actuator_flight
from tricopter_gcs.analysis import render
from tricopter_gcs.analysis.report import ReportOptions, build_report
from tricopter_gcs.analysis.svg import figure_svg

NS = "{http://www.w3.org/2000/svg}"
MODES = [(0.0, 2), (4.0, 14), (9.0, 18)]  # POSCTL, OFFBOARD, AUTO_LAND
MESSAGES = [(6.0, 4, "test warning <motor> & more"), (7.5, 6, "Takeoff detected")]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    log = write_actuator_flight(tmp_path_factory.mktemp("act") / "act.ulg", 12.0, MODES, MESSAGES)
    return build_report(log, ReportOptions())


def _fig(rep: dict, sid: str, fid: str) -> dict:
    return next(f for f in rep["sections"][sid]["figures"] if f["id"] == fid)


def _xmap(root: ET.Element):
    """Pixel -> time from the x tick labels."""
    xt = [(float(t.get("x")), float(t.text)) for t in root.iter(NS + "text") if t.get("class") == "xtick"]
    (p0, v0), (p1, v1) = xt[0], xt[-1]
    return lambda p: v0 + (p - p0) * (v1 - v0) / (p1 - p0)


def _frames(root: ET.Element) -> list[tuple[float, float]]:
    """(top, bottom) of each panel's frame."""
    return [(float(r.get("y")), float(r.get("y")) + float(r.get("height")))
            for r in root.iter(NS + "rect") if r.get("stroke") == "#444"]


def test_summary_comes_first_in_the_order_users_read(rep):
    order = ["verdict", "duration", "flight modes", "max tilt", "failsafes", "crash", "checks", "vehicle", "PX4",
             "log", "model sections"]
    items = [r[0] for r in render.summary_rows(rep)]
    # this log has no attitude (no tilt): the rest in the same order
    assert items == [o for o in order if o != "max tilt"], items
    page = render.html(rep)
    after_h1 = page.split("</h1>", 1)[1]
    assert after_h1.startswith("<table class='summary'>")
    assert "<tr><th>flight modes</th><td>POSCTL -&gt; OFFBOARD -&gt; AUTO_LAND</td></tr>" in after_h1
    md = render.markdown(rep)
    assert md.index("**Summary**") < md.index("## Flight facts")
    assert "| flight modes | POSCTL -> OFFBOARD -> AUTO_LAND |" in md


@pytest.mark.skipif(not (ULOG / "frrs_ekf_failure.ulg").is_file(), reason=f"shared real logs not found at {ULOG}")
def test_summary_of_a_real_failsafe_and_attitude_failure():
    rep = build_report(ULOG / "frrs_ekf_failure.ulg", ReportOptions())
    rows = dict((k, v) for k, v in render.summary_rows(rep))
    assert list(rows)[:7] == ["verdict", "duration", "flight modes", "max tilt", "failsafes", "crash", "checks"]
    assert rows["verdict"].startswith("INCIDENT: PX4 failsafe at 68.14 s")
    assert rows["flight modes"] == "MANUAL -> POSCTL" and rows["max tilt"] == "112 deg (armed)"
    assert "at 68.14 s" in rows["failsafes"] and "FD_FAIL_R" in rows["crash"] and "at 68.15 s" in rows["crash"]
    # the attitude failure, the failsafe, and its vibration (471 accelerometer clippings: 19 m/s^2 > 9.81)
    assert rows["checks"].startswith("4 of 7 passed") and "accel vibration metric" in rows["checks"]
    md = render.markdown(rep)
    crash = next(ln for ln in md.splitlines() if ln.startswith("| crash |"))
    assert "\\|roll\\|" in crash and len(re.split(r"(?<!\\)\|", crash)) == 4  # the |roll| does not split the row


def test_modes_by_name_and_armed_on_a_0_1_axis(rep):
    root = ET.fromstring(figure_svg(_fig(rep, "facts", "modes")))
    ticks = [t.text for t in root.iter(NS + "text") if t.get("class") == "ytick"]
    # nav_state 2, 14 and 18 by name (never the numbers); armed / disarmed, not 0.9 ... 1.1
    assert ticks == ["POSCTL", "OFFBOARD", "AUTO_LAND", "disarmed", "armed"]


def test_mode_changes_and_messages_are_marked_where_they_happened(rep):
    for sid, fid in (("facts", "modes"), ("actuators", "actuators")):
        root = ET.fromstring(figure_svg(_fig(rep, sid, fid)))
        fx = _xmap(root)
        marks = {}
        for ln in root.iter(NS + "line"):
            if ln.get("class") == "marker":
                marks.setdefault(ln.find(NS + "title").text, set()).add(round(fx(float(ln.get("x1"))), 2))
        n_panels = len(_frames(root))
        assert set(marks) == {"mode OFFBOARD", "mode AUTO_LAND", "WARNING: test warning <motor> & more",
                              "INFO: Takeoff detected"}, (fid, marks)
        # on every panel, at the time of the event (one logged sample, 0.02 s)
        for title, t in (("mode OFFBOARD", 4.0), ("mode AUTO_LAND", 9.0),
                         ("WARNING: test warning <motor> & more", 6.0), ("INFO: Takeoff detected", 7.5)):
            (x,) = marks[title]
            assert abs(x - t) <= 0.03, (fid, title, x)
        lines = [ln for ln in root.iter(NS + "line") if ln.get("class") == "marker"]
        assert len(lines) == 4 * n_panels


def test_motors_and_servo_in_separate_panels_legend_off_the_data(rep):
    fig = _fig(rep, "actuators", "actuators")
    assert [[s["label"] for s in p["series"]] for p in fig["panels"]] == [["motor 1", "motor 2", "motor 3"], ["servo 1"]]
    root = ET.fromstring(figure_svg(fig))
    frames = _frames(root)
    legend = [t for t in root.iter(NS + "text") if t.get("class") == "legend"]
    assert [t.text for t in legend] == ["motor 1", "motor 2", "motor 3"]
    top, _ = frames[0]
    assert all(float(t.get("y")) < top for t in legend)  # above the panel's frame, not over its data
    prev_bottom = 0.0
    for top, bottom in frames:  # panels do not overlap
        assert top > prev_bottom
        prev_bottom = bottom


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (run .ci/install-chromium)")
def test_figures_are_as_wide_as_the_page_in_a_browser(rep, tmp_path):
    probe = ("<script>window.addEventListener('load',function(){var w=document.querySelector('h2')"
             ".getBoundingClientRect().width;var o=[];document.querySelectorAll('img.figure').forEach(function(i){"
             "o.push(Math.round(i.getBoundingClientRect().width));});var p=document.createElement('pre');p.id='w';"
             "p.textContent=Math.round(w)+':'+o.join(',');document.body.appendChild(p);});</script>")
    page = tmp_path / "r.html"
    page.write_text(render.html(rep).replace("</body>", probe + "</body>"))
    out = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1400,900",
                          "--virtual-time-budget=5000", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=180).stdout
    m = re.search(r"<pre id=\"w\">(\d+):([\d,]+)</pre>", out)
    assert m, out[-2000:]
    content = int(m.group(1))
    widths = [int(x) for x in m.group(2).split(",")]
    assert content > 1000 and len(widths) >= 2
    assert all(abs(w - content) <= 2 for w in widths), (content, widths)  # the SVG's 800 px scaled to the page


def test_a_table_that_must_be_read_whole_is_shown_whole():
    """The step table carries max_rows (every step of a long flight on the page, 144 on the 10-minute reference
    log); other tables keep the page short (60 rows in Markdown, 80 in HTML, the rest in report.json)."""
    from tricopter_gcs.analysis.render import _html_table, _md_table

    rows = [[f"x +0.{i:03d} m", float(i)] for i in range(150)]
    whole = {"title": "Step responses", "columns": ["step", "at [s]"], "rows": rows, "max_rows": 2000}
    short = {"title": "other", "columns": ["a", "b"], "rows": rows}
    assert _html_table(whole).count("<tr>") == 151 and _md_table(whole).count("\n| x +0.") == 150
    assert _html_table(short).count("<tr>") == 81 and "70 more rows in report.json" in _html_table(short)
    assert _md_table(short).count("\n| x +0.") == 60
