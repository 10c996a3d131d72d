"""Render a report dict (``analysis.report``) as one self-contained HTML page (figures as SVG images in data:
URLs, ``analysis.svg``; inline CSS, no scripts, no fonts, no links out), as Markdown, and as JSON. Index pages for a batch."""
from __future__ import annotations

import base64
import html as _h
import json
import math
import re
from typing import Any

__all__ = ["to_json", "markdown", "html", "index_html", "index_markdown", "compare_markdown"]

#: control characters other than TAB and newline (C0, DEL, C1): a corrupt log's strings may hold any byte
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def _printable(text: str) -> str:
    """The page with every control character shown as ``\\xNN`` (a NUL in a log message must not reach
    the HTML or Markdown file raw: browsers and Markdown tools stop or misrender there)."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


ORDER = ("facts", "incidents", "params", "tracking", "actuators", "indoor", "vibration", "vibration_metrics", "hover", "residuals",
         "ident", "servo", "steps", "rate_response")


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def to_json(rep: dict) -> str:
    """Compact JSON (one line): the indented form needs Python's pure-Python encoder, 4x slower, and on a small
    log that alone would take a third of the parse time. ``jq .`` indents it."""
    return json.dumps(_clean(rep), default=_default, separators=(",", ":"), allow_nan=False) + "\n"


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.4g}"
        return f"{v:.4g}"
    return str(v)


def _sections(rep: dict) -> list[dict]:
    s = rep["sections"]
    return [s[k] for k in ORDER if k in s] + [v for k, v in s.items() if k not in ORDER]


def md_cell(v: Any) -> str:
    """A Markdown table cell: ``|`` escaped (``max |e|`` would split the column), newlines as spaces."""
    return _fmt(v).replace("|", "\\|").replace("\n", " ")


def _md_table(t: dict, max_rows: int = 60) -> str:
    max_rows = t.get("max_rows", max_rows)  # a table that must be read whole (every step) says so
    if not t["rows"]:
        return f"*{t['title']}: none*\n"
    out = [f"**{t['title']}**", "", "| " + " | ".join(md_cell(c) for c in t["columns"]) + " |",
           "|" + "---|" * len(t["columns"])]
    for r in t["rows"][:max_rows]:
        out.append("| " + " | ".join(md_cell(v) for v in r) + " |")
    if len(t["rows"]) > max_rows:
        out.append(f"\n*... {len(t['rows']) - max_rows} more rows in report.json*")
    return "\n".join(out) + "\n"


def _headline(rep: dict) -> list[str]:
    """The one-line flight summary (``- flight: modes ...; max tilt ...; touchdown ...; PX4 failsafe events
    ...``) under the verdict, or nothing when the log tells none of it."""
    inc = rep["sections"].get("incidents", {}).get("numbers", {})
    modes_t = next((t for t in rep["sections"]["facts"].get("tables", []) if t["title"] == "Flight modes"), None)
    summary = []
    if modes_t and modes_t["rows"]:
        names = [r[0] for r in modes_t["rows"]]
        summary.append("modes " + " -> ".join(names[:8]) + (" ..." if len(names) > 8 else ""))
    if inc.get("max_tilt_deg") is not None:
        summary.append(f"max tilt {inc['max_tilt_deg']:.0f} deg")
    if inc.get("touchdown_speed_m_s") is not None:
        summary.append(f"touchdown {inc['touchdown_speed_m_s']:.2f} m/s")
    if inc.get("px4_failsafes") is not None:
        summary.append(f"PX4 failsafe events {inc['px4_failsafes']}")
    return ["- flight: " + "; ".join(summary)] if summary else []


def summary_rows(rep: dict) -> list[list[str]]:
    """The one-screen summary (Flight Review's first screen): [item, value] rows, verdict first, then duration,
    modes, max tilt, failsafes, crash and checks, then vehicle, PX4, completeness and the model."""
    f = rep["sections"]["facts"]["numbers"]
    inc_sec = rep["sections"].get("incidents", {})
    inc = inc_sec.get("numbers", {})
    events = inc_sec.get("events") or []
    modes_t = next((t for t in rep["sections"]["facts"].get("tables", []) if t["title"] == "Flight modes"), None)
    rows = [["verdict", rep.get("verdict") or "no verdict"]]
    dur = f"{_fmt(f.get('duration_s'))} s"
    if f.get("armed_s") is not None:
        dur += f" (armed {_fmt(f.get('armed_s'))} s)"
    rows.append(["duration", dur])
    if modes_t and modes_t["rows"]:
        names = [str(r[0]) for r in modes_t["rows"]]
        rows.append(["flight modes", " -> ".join(names[:10]) + (f" ... ({len(names)} changes)" if len(names) > 10 else "")])
    if inc.get("max_tilt_deg") is not None:
        rows.append(["max tilt", f"{inc['max_tilt_deg']:.0f} deg (armed)"])

    def listed(kinds: tuple[str, ...]) -> str:
        ev = [e for e in events if e[1] in kinds]
        if not ev:
            return "none"
        return "; ".join(f"{e[2]} at {_fmt(e[0])} s" for e in ev[:3]) + (f" (+{len(ev) - 3} more)" if len(ev) > 3 else "")

    if inc_sec.get("available", False):
        rows.append(["failsafes", listed(("PX4 failsafe",))])
        rows.append(["crash", listed(("crash", "attitude failure"))])
    if rep["checks"]:
        rows.append(["checks", f"{len(rep['checks']) - len(rep['failed'])} of {len(rep['checks'])} passed"
                     + (" (failed: " + ", ".join(rep["failed"]) + ")" if rep["failed"] else "")])
    rows.append(["vehicle", f"airframe {f.get('airframe')}, {f.get('mav_type_name') or '?'} ({f.get('vehicle_type') or '?'}), "
                 f"ULog format v{f.get('ulog_format_version')}"])
    rows.append(["PX4", f"{f.get('px4_version') or '?'} ({f.get('git_hash') or '?'}), hardware {f.get('hardware') or '?'}"])
    dmg = rep["sections"]["facts"].get("damage") or []
    rows.append(["log", "complete" if not dmg else "; ".join(dmg)])
    rows.append(["model sections", "apply (vehicle " + rep["model"]["vehicle"] + ")" if rep["model"]["applies"]
                 else "do not apply: " + rep["model"]["reason"]])
    return rows


def title(rep: dict) -> str:
    """The report's first line: the log's name and the verdict (crash, failsafe and their times first)."""
    return f"Flight report: {rep.get('label') or rep['name']}: {rep.get('verdict') or 'no verdict'}"


def markdown(rep: dict) -> str:
    return _printable(_markdown(rep))


def _markdown(rep: dict) -> str:
    # the one-line flight summary under the verdict, then the summary table (which holds the other lines)
    out = [f"# {title(rep)}", ""] + _headline(rep) + [""]
    out.append(_md_table({"title": "Summary", "columns": ["item", "value"], "rows": summary_rows(rep)}))
    for s in _sections(rep):
        out.append(f"## {s['title']}")
        out.append("")
        if not s.get("available", True):
            out.append(f"*Not available: {s.get('reason', '')}*")
            out.append("")
            continue
        nums = {k: v for k, v in s.get("numbers", {}).items() if not isinstance(v, (list, dict))}
        if nums:
            out.append("| number | value |\n|---|---|\n" + "\n".join(f"| `{k}` | {md_cell(v)} |" for k, v in nums.items()))
            out.append("")
        for n in s.get("notes", []):
            out.append(f"- {n}")
        if s.get("notes"):
            out.append("")
        for t in s.get("tables", []):
            out.append(_md_table(t))
        for fg in s.get("figures", []):
            out.append(f"*Figure: {fg['title']} (in the HTML page; data in report.json)*")
            out.append("")
    if rep["checks"]:
        out.append("## Checks")
        out.append("")
        out.append(_md_table({"title": "Checks against the thresholds", "columns": CHECK_COLUMNS,
                              "rows": _check_rows(rep)}))
    if rep.get("comparison"):
        out.append(compare_markdown(rep["comparison"]))
    return "\n".join(out) + "\n"


CHECK_COLUMNS = ["check", "value", "limit", "unit", "passed", "t [s]", "detail"]


def _check_rows(rep: dict) -> list[list[Any]]:
    return [[c["name"], c["value"], c["limit"], c.get("what", ""), c["passed"], c.get("t_s"), c.get("detail", "")]
            for c in rep["checks"]]


CSS = """body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}
th{background:#f0f0f0}.na{color:#777;font-style:italic}.fail{color:#b00;font-weight:bold}.ok{color:#070}
img{max-width:100%;display:block;margin:.5em 0}img.figure{width:100%;height:auto}
table.summary{font-size:14px}table.summary th{width:9em}code{background:#f5f5f5}section{border-top:1px solid #ddd;margin-top:1em}"""


def _html_table(t: dict, max_rows: int = 80) -> str:
    e = _h.escape
    max_rows = t.get("max_rows", max_rows)
    rows = "".join("<tr>" + "".join(f"<td>{e(_fmt(v))}</td>" for v in r) + "</tr>" for r in t["rows"][:max_rows])
    more = f"<p class='na'>{len(t['rows']) - max_rows} more rows in report.json</p>" if len(t["rows"]) > max_rows else ""
    if not t["rows"]:
        return f"<p class='na'>{e(t['title'])}: none</p>"
    head = "".join(f"<th>{e(c)}</th>" for c in t["columns"])
    return f"<p><b>{e(t['title'])}</b></p><table><tr>{head}</tr>{rows}</table>{more}"


def html(rep: dict) -> str:
    return _printable(_html(rep))


def _html(rep: dict) -> str:
    from tricopter_gcs.analysis.svg import figure_svg

    e = _h.escape
    ok = not rep.get("failed")
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{e(title(rep))}</title>"
             f"<style>{CSS}</style></head><body><h1 class='{'ok' if ok else 'fail'}'>{e(title(rep))}</h1>",
             "<table class='summary'>"]
    parts += [f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in summary_rows(rep)]
    parts.append("</table>")
    for s in _sections(rep):
        parts.append(f"<section id='{e(s['id'])}'><h2>{e(s['title'])}</h2>")
        if not s.get("available", True):
            parts.append(f"<p class='na'>Not available: {e(s.get('reason', ''))}</p></section>")
            continue
        nums = {k: v for k, v in s.get("numbers", {}).items() if not isinstance(v, (list, dict))}
        if nums:
            parts.append("<table class='numbers'><tr><th>number</th><th>value</th></tr>"
                         + "".join(f"<tr><td><code>{e(k)}</code></td><td>{e(_fmt(v))}</td></tr>" for k, v in nums.items())
                         + "</table>")
        if s.get("notes"):
            parts.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in s["notes"]) + "</ul>")
        for t in s.get("tables", []):
            parts.append(_html_table(t))
        for fg in s.get("figures", []):
            svg = base64.b64encode(figure_svg(fg).encode("utf-8")).decode("ascii")
            parts.append(f"<img class='figure' id='fig-{e(fg['id'])}' alt='{e(fg['title'])}' src='data:image/svg+xml;base64,{svg}'>")
        parts.append("</section>")
    if rep["checks"]:
        rows = "".join(f"<tr><td>{e(c['name'])}</td><td>{e(_fmt(c['value']))}</td><td>{e(_fmt(c['limit']))}</td>"
                       f"<td>{e(c.get('what', ''))}</td>"
                       f"<td class='{'ok' if c['passed'] else 'fail'}'>{'FAIL' if not c['passed'] else 'warn' if c.get('warning') else 'pass'}</td>"
                       f"<td>{e(_fmt(c.get('t_s')))}</td><td>{e(c.get('detail', ''))}</td></tr>"
                       for c in rep["checks"])
        parts.append("<section id='checks'><h2>Checks</h2><table><tr><th>check</th><th>value</th><th>limit</th>"
                     f"<th>unit</th><th>result</th><th>t [s]</th><th>detail</th></tr>{rows}</table></section>")
    if rep.get("comparison"):
        c = rep["comparison"]
        parts.append(f"<section id='comparison'><h2>Against {e(c['b'])}</h2>")
        parts.append(_html_table({"title": f"Numbers differing by more than {c['rel_tol'] * 100:.0f} %",
                                  "columns": ["section", "number", c["a"], c["b"], "relative"], "rows": c["differences"]}))
        parts.append(_html_table({"title": "Non-default parameters that differ", "columns": ["name", c["a"], c["b"]],
                                  "rows": c["parameter_differences"]}))
        parts.append("</section>")
    parts.append("</body></html>\n")
    return "".join(parts)


def compare_markdown(c: dict) -> str:
    return ("## Against " + c["b"] + "\n\n"
            + _md_table({"title": f"Numbers differing by more than {c['rel_tol'] * 100:.0f} %",
                         "columns": ["section", "number", c["a"], c["b"], "relative"], "rows": c["differences"]})
            + "\n" + _md_table({"title": "Non-default parameters that differ", "columns": ["name", c["a"], c["b"]],
                                "rows": c["parameter_differences"]}))


_COLS = ["log", "result", "PX4", "airframe", "vehicle", "duration [s]", "complete", "tricopter", "sf_z RMS [m/s^2]",
         "kt/m scale", "failed checks"]


def _index_rows(results: list) -> list[list[Any]]:
    rows = []
    for r in results:
        s = r.summary
        label = s.get("label") or r.path.rsplit("/", 1)[-1]
        if not r.ok:
            rows.append([label, f"unreadable: {r.error}"] + [None] * (len(_COLS) - 2))
            continue
        rows.append([label, s.get("verdict") or ("check failed" if r.exit_code == 1 else "ok"), s["px4_version"], s["airframe"], s["vehicle"],
                     s["duration_s"], s["complete"], s["tricopter"], s["sf_z_rms"], s["kt_over_m"], ", ".join(s["failed"]) or "-"])
    return rows


def index_markdown(results: list) -> str:
    return _printable("# Flight reports\n\n" + _md_table({"title": f"{len(results)} logs", "columns": _COLS, "rows": _index_rows(results)}, 10000))


def index_html(results: list) -> str:
    e = _h.escape
    body = []
    for r, row in zip(results, _index_rows(results)):
        cells = "".join(f"<td>{e(_fmt(v))}</td>" for v in row[1:])
        name = e(str(row[0]))
        link = f"<a href='{e(r.files['html'].rsplit('/', 1)[-1])}'>{name}</a>" if r.files.get("html") else name
        body.append(f"<tr><td>{link}</td>{cells}</tr>")
    head = "".join(f"<th>{e(c)}</th>" for c in _COLS)
    return _printable(f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>Flight reports</title>"
                      f"<style>{CSS}</style></head><body><h1>Flight reports ({len(results)} logs)</h1><table><tr>{head}"
                      f"</tr>{''.join(body)}</table></body></html>\n")
