"""A figure record of the log report (``analysis.base.figure``) as one SVG document: stacked panels sharing
the x axis, a line (or steps) per series, dashed styles, shaded spans (flight modes), ticks, grid, labels and
a legend. Pure string work on numpy arrays, no I/O.

Why not matplotlib here: the page embeds every figure, and matplotlib's artist machinery costs about 0.1 s a
figure however few points it draws, many times the parse of a short log. These figures are plain line plots of at most 800 points a series; SVG draws them exactly, stays
sharp when zoomed and costs milliseconds. The simulation and hover-test plots (``tricopter_gcs.plots``,
``flight.results``) stay matplotlib PNGs."""
from __future__ import annotations

import math
from html import escape
from typing import Any, Sequence

import numpy as np

__all__ = ["figure_svg", "nice_ticks", "tick_labels"]

WIDTH = 800
PANEL_H = 140
LEFT, RIGHT, TOP, BOTTOM, GAP = 70, 12, 34, 38, 10
LEGEND_H = 14  # the strip above a panel of several series that holds its legend (off the data)
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f")
DASH = {"--": "6 3", ":": "1.5 2.5", "-.": "6 2 1.5 2"}


def nice_ticks(lo: float, hi: float, n: int = 4) -> list[float]:
    """About ``n`` round tick values (1, 2, 2.5, 5 x 10^k steps) covering [lo, hi]; lo < hi, both finite."""
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    ticks = []
    k = 0
    while first + k * step <= hi + 1e-9 * step:
        ticks.append(round(first + k * step, 12))
        k += 1
    return ticks


def tick_labels(ticks: list[float]) -> list[str]:
    """Labels with as many decimals as the step needs, so neighbours never read alike (488.3 and 488.35, not
    488.3 and 488.4 as a fixed number of significant digits gives)."""
    if not ticks:
        return []
    step = ticks[1] - ticks[0] if len(ticks) > 1 else abs(ticks[0]) or 1.0
    big = max(abs(t) for t in ticks)
    if big >= 1e6 or step < 1e-4:
        return [f"{t:.6g}" for t in ticks]
    dec = max(0, -math.floor(math.log10(step) + 1e-9))
    if round(step / 10.0 ** math.floor(math.log10(step) + 1e-9), 6) == 2.5:
        dec += 1
    out = [f"{t:.{dec}f}" for t in ticks]
    return ["0" if float(x) == 0 else x for x in out]


def _range(values: list[np.ndarray]) -> tuple[float, float] | None:
    finite = [a[np.isfinite(a)] for a in values]
    finite = [a for a in finite if a.size]
    if not finite:
        return None
    lo = float(min(a.min() for a in finite))
    hi = float(max(a.max() for a in finite))
    if hi - lo <= 1e-12 * max(1.0, abs(lo)):
        pad = 0.5 if lo == 0 else 0.1 * abs(lo)
        return lo - pad, hi + pad
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def _arr(v: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def _path(px: np.ndarray, py: np.ndarray, steps: bool) -> str:
    """SVG path data through the points, broken where a coordinate is not finite; ``steps``: hold each value
    until the next sample (PX4 state topics)."""
    ok = np.isfinite(px) & np.isfinite(py)
    out: list[str] = []
    pen = False
    for x, y, good in zip(px.tolist(), py.tolist(), ok.tolist()):
        if not good:
            pen = False
            continue
        if not pen:
            out.append(f"M{x:.1f} {y:.1f}")
            pen = True
        elif steps:
            out.append(f"H{x:.1f}V{y:.1f}")
        else:
            out.append(f"L{x:.1f} {y:.1f}")
    return "".join(out)


def document_head(height: float, title: str, width: int = WIDTH) -> list[str]:
    """The opening of a figure's SVG document: root element, white background, the title."""
    return [f"<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' "
            f"viewBox='0 0 {width} {height}' font-family='sans-serif' font-size='11'>",
            f"<rect width='{width}' height='{height}' fill='#fff'/>",
            f"<text x='{width / 2:.0f}' y='18' text-anchor='middle' font-size='13'>{escape(title)}</text>"]


def figure_svg(spec: dict) -> str:
    """The SVG document (a string) of one figure record."""
    if spec.get("kind") == "heatmap":  # the vibration spectrogram (analysis.heatmap)
        from tricopter_gcs.analysis.heatmap import heatmap_svg

        return heatmap_svg(spec)
    panels = spec.get("panels") or []
    n = max(1, len(panels))
    strips = [LEGEND_H if len(p.get("series", [])) > 1 else 0 for p in panels] or [0]
    tops = [TOP + sum(strips[:k + 1]) + k * (PANEL_H + GAP) for k in range(n)]
    height = tops[-1] + PANEL_H + BOTTOM
    pw = WIDTH - LEFT - RIGHT
    e = escape
    parts = document_head(height, spec.get("title", ""))
    series_xy = [[(_arr(s["x"]), _arr(s["y"])) for s in p.get("series", [])] for p in panels]
    spans = spec.get("spans") or []
    xr = _range([x for p in series_xy for x, _ in p] + [np.array([a for a, _, _ in spans] + [b for _, b, _ in spans], dtype=float)])
    xlo, xhi = xr if xr is not None else (0.0, 1.0)
    xticks = nice_ticks(xlo, xhi, 6)

    def sx(x: np.ndarray | float):
        return LEFT + (np.asarray(x, dtype=float) - xlo) / (xhi - xlo) * pw

    markers = [(float(t), str(lab)) for t, lab in (spec.get("markers") or []) if xlo <= float(t) <= xhi]
    for k, panel in enumerate(panels):
        top = tops[k]
        parts.append("<g class='panel'>")
        yr = tuple(panel["ylim"]) if panel.get("ylim") else _range([y for _, y in series_xy[k]])
        for j, (a, b, label) in enumerate(spans):
            x0, x1 = float(sx(a)), float(sx(b))
            parts.append(f"<rect x='{x0:.1f}' y='{top}' width='{max(x1 - x0, 0.0):.1f}' height='{PANEL_H}' "
                         f"fill='{COLOURS[j % len(COLOURS)]}' fill-opacity='0.07'/>")
            if k == 0 and label and x1 - x0 >= 6.5 * len(str(label)):  # the mode's name where it fits
                parts.append(f"<text class='span' x='{x0 + 2:.1f}' y='{top + 10}' font-size='9' fill='#555'>{e(str(label))}</text>")
        for t in xticks:
            x = float(sx(t))
            parts.append(f"<line x1='{x:.1f}' y1='{top}' x2='{x:.1f}' y2='{top + PANEL_H}' stroke='#ddd'/>")
        if yr is None:
            parts.append(f"<text x='{LEFT + pw / 2:.0f}' y='{top + PANEL_H / 2:.0f}' text-anchor='middle' "
                         f"fill='#777'>no finite data</text>")
        else:
            ylo, yhi = yr

            def sy(y: np.ndarray | float, ylo=ylo, yhi=yhi, top=top):
                return top + PANEL_H - (np.asarray(y, dtype=float) - ylo) / (yhi - ylo) * PANEL_H

            named = panel.get("yticks")  # [(value, label)]: a state's names (flight modes, armed) at its values
            yticks = [float(v) for v, _ in named] if named else nice_ticks(ylo, yhi, 4)
            ylabels = [e(str(lab)) for _, lab in named] if named else tick_labels(yticks)
            last_y = math.inf
            for t, lab in zip(yticks, ylabels):
                y = float(sy(t))
                if named and abs(y - last_y) < 10:  # names too close to read apart: the span labels carry them
                    continue
                last_y = y
                size = "8" if named else "10"
                parts.append(f"<line x1='{LEFT}' y1='{y:.1f}' x2='{LEFT + pw}' y2='{y:.1f}' stroke='#ddd'/>"
                             f"<text class='ytick' x='{LEFT - 4}' y='{y + 4:.1f}' text-anchor='end' font-size='{size}'>{lab}</text>")
            for i, (s, (x, y)) in enumerate(zip(panel.get("series", []), series_xy[k])):
                style = s.get("style", "-")
                d = _path(sx(x), sy(y), style == "steps")
                dash = f" stroke-dasharray='{DASH[style]}'" if style in DASH else ""
                if d:
                    parts.append(f"<path class='series' d='{d}' fill='none' stroke='{COLOURS[i % len(COLOURS)]}' "
                                 f"stroke-width='1.2'{dash}><title>{e(s['label'])}</title></path>")
        for t, lab in markers:  # events (mode changes, logged messages): a thin line with the text as tooltip
            x = float(sx(t))
            parts.append(f"<line class='marker' x1='{x:.1f}' y1='{top}' x2='{x:.1f}' y2='{top + PANEL_H}' stroke='#b35900' "
                         f"stroke-width='0.8' stroke-dasharray='2 2'><title>{e(lab)}</title></line>")
        parts.append(f"<rect x='{LEFT}' y='{top}' width='{pw}' height='{PANEL_H}' fill='none' stroke='#444'/>")
        ylab = e(panel.get("ylabel", ""))
        cy = top + PANEL_H / 2
        parts.append(f"<text x='14' y='{cy:.0f}' text-anchor='middle' font-size='10' "
                     f"transform='rotate(-90 14 {cy:.0f})'>{ylab}</text>")
        labels = [s["label"] for s in panel.get("series", [])]
        if len(labels) > 1:  # in the strip above the panel, left to right, off the data
            lx, ly = float(LEFT), top - 4
            for i, lab in enumerate(labels):
                style = panel["series"][i].get("style", "-")
                dash = f" stroke-dasharray='{DASH[style]}'" if style in DASH else ""
                w = 26 + 5.6 * len(lab)
                if lx + w > LEFT + pw:
                    break
                parts.append(f"<line x1='{lx:.1f}' y1='{ly - 3}' x2='{lx + 20:.1f}' y2='{ly - 3}' "
                             f"stroke='{COLOURS[i % len(COLOURS)]}' stroke-width='1.5'{dash}/>"
                             f"<text class='legend' x='{lx + 23:.1f}' y='{ly}' font-size='10'>{e(lab)}</text>")
                lx += w + 8
        parts.append("</g>")
    bottom = tops[-1] + PANEL_H
    for t, lab in zip(xticks, tick_labels(xticks)):
        x = float(sx(t))
        parts.append(f"<text class='xtick' x='{x:.1f}' y='{bottom + 14}' text-anchor='middle' font-size='10'>{lab}</text>")
    parts.append(f"<text x='{LEFT + pw / 2:.0f}' y='{bottom + 32}' text-anchor='middle'>{e(spec.get('xlabel', ''))}</text>")
    parts.append("</svg>")
    return "".join(parts)
