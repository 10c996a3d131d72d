"""The HTML report in a real browser: headless Chromium (Debian's package, `.ci/install-chromium`) opens the
page with every network request logged; every figure (an SVG image; a malformed one would not decode) decodes
(the DOM after load lists each <img> with its natural size), no request leaves the file (only data: URLs), and
a screenshot is kept as a test artifact (tests/artifacts/report-screenshot.png, git-ignored)."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tricopter_gcs.analysis import render
from tricopter_gcs.analysis.report import ReportOptions, build_report
from harness.paths import REPO, ULOG

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = REPO / "tests" / "artifacts"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--hide-scrollbars",
         # the browser's own clock query (clients2.google.com/time) is not the page's: switch it off
         "--disable-features=NetworkTimeServiceQuerying"]

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (run .ci/install-chromium)")

# After load, write each image's decoded size into the DOM, so --dump-dom shows whether it rendered.
PROBE = ("<script>window.addEventListener('load',function(){var o=[];document.querySelectorAll('img').forEach("
         "function(i){o.push(i.id+':'+i.naturalWidth+'x'+i.naturalHeight+':'+(i.complete?1:0));});"
         "var r=performance.getEntriesByType('resource').map(function(e){return e.name;}).filter(function(n){"
         "return n.indexOf('data:')!==0;});"
         "var p=document.createElement('pre');p.id='probe';p.textContent=o.join(';');document.body.appendChild(p);"
         "var q=document.createElement('pre');q.id='res';q.textContent=r.join(' ');document.body.appendChild(q);});"
         "</script>")


def _page_requests(netlog: Path) -> set[str]:
    """URLs the page's renderer requested (URL_REQUEST_START_JOB with a page initiator), minus file:/data:."""
    text = netlog.read_text(errors="replace").rstrip()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:  # the browser was stopped before closing the JSON
        doc = json.loads(text.rstrip(",") + "]}")
    out = set()
    for e in doc["events"]:
        p = e.get("params") or {}
        if "url" in p and "initiator" in p and p["initiator"] != "not an origin":
            if not (p["url"].startswith("file://") or p["url"].startswith("data:")):
                out.add(p["url"])
    return out


def _run(args: list[str], timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *FLAGS, *args], capture_output=True, text=True, timeout=timeout)


def test_the_request_check_sees_an_outside_request(tmp_path):
    """Negative control: a page with one https image is caught by the net-log check."""
    page = tmp_path / "leaky.html"
    page.write_text("<html><body><img src='https://example.invalid/x.png'></body></html>")
    netlog = tmp_path / "net.json"
    r = _run([f"--user-data-dir={tmp_path / 'p'}", f"--log-net-log={netlog}", "--virtual-time-budget=3000", "--dump-dom",
              page.as_uri()])
    assert r.returncode == 0
    assert _page_requests(netlog) == {"https://example.invalid/x.png"}


def test_the_decode_check_sees_a_malformed_svg(tmp_path):
    """Negative control: a figure whose SVG is not well-formed XML does not decode (natural size 0x0)."""
    import base64

    good = base64.b64encode(b"<svg xmlns='http://www.w3.org/2000/svg' width='300' height='100'/>").decode()
    bad = base64.b64encode(b"<svg xmlns='http://www.w3.org/2000/svg' width='300' height='100'><text>a & b</text></svg>").decode()
    page = tmp_path / "svg.html"
    page.write_text(f"<html><body><img id='good' src='data:image/svg+xml;base64,{good}'>"
                    f"<img id='bad' src='data:image/svg+xml;base64,{bad}'>{PROBE}</body></html>")
    r = _run([f"--user-data-dir={tmp_path / 'p'}", "--virtual-time-budget=3000", "--dump-dom", page.as_uri()])
    m = re.search(r"<pre id=\"probe\">([^<]*)</pre>", r.stdout)
    assert m, r.stdout[-2000:]
    sizes = {x.split(":")[0]: x.split(":")[1] for x in m.group(1).split(";") if x}
    assert sizes == {"good": "300x100", "bad": "0x0"}


def _page(tmp: Path) -> tuple[Path, int]:
    log = ULOG / "frrs_gps_interference.ulg"
    if not log.is_file():
        pytest.skip(f"{log} not present")
    rep = build_report(log, ReportOptions())
    page = render.html(rep)
    n = page.count("<img ")
    (tmp / "report.html").write_text(page)
    return tmp / "report.html", n


def test_page_is_self_contained_text():
    """No script, stylesheet link, font or URL other than data: in the generated page."""
    if not (ULOG / "roboto_test_v1.12.3_fmuv5.ulg").is_file():
        pytest.skip("shared logs not present")
    page = render.html(build_report(ULOG / "roboto_test_v1.12.3_fmuv5.ulg", ReportOptions()))
    assert "<script" not in page and "<link" not in page and "@font-face" not in page and "url(" not in page
    srcs = re.findall(r"src='([^']*)'", page)
    assert srcs and all(s.startswith("data:image/svg+xml;base64,") for s in srcs)
    assert not re.search(r"https?://", page)


def test_chromium_loads_every_figure_without_network(tmp_path):
    page, n_img = _page(tmp_path)
    assert n_img >= 5
    probed = tmp_path / "probed.html"
    probed.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    netlog = tmp_path / "net.json"
    r = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", f"--log-net-log={netlog}",
                        "--virtual-time-budget=5000", "--dump-dom", probed.as_uri()],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r"<pre id=\"probe\">([^<]*)</pre>", r.stdout)
    assert m, r.stdout[-2000:]
    imgs = [x.split(":") for x in m.group(1).split(";") if x]
    res = re.search(r"<pre id=\"res\">([^<]*)</pre>", r.stdout)
    assert res is not None and res.group(1).strip() == "", res  # the page fetched nothing but data: URLs
    assert len(imgs) == n_img
    for name, size, complete in imgs:
        w, h = (int(v) for v in size.split("x"))
        assert complete == "1" and w > 100 and h > 50, (name, size)
    # the network log: the page asked for nothing but its own file (the browser's own update/time queries,
    # initiator "not an origin", are not the page's)
    assert _page_requests(netlog) == set()
    # screenshot of the real page (no probe) as an artifact
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "report-screenshot.png"
    r = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile2'}", "--window-size=1200,2400",
                        f"--screenshot={shot}", page.as_uri()], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and shot.stat().st_size > 20_000, r.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
