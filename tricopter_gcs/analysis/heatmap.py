"""A heat-map figure record (``kind: "heatmap"``, the vibration spectrogram) as one SVG document: per panel a
grid of values drawn as a PNG image inside the SVG (a data: URL, no network), axes with round ticks, a colour
bar and lines over the map (rotor frequencies). Pure string and byte work on numpy arrays, no I/O.

Why a PNG inside the SVG: a 120 x 129 spectrogram drawn as SVG rectangles is 15,000 elements (about 1 MB in
the page); as an 8-bit palette image it is about 10 kB and still zooms with the page (nearest-neighbour
pixels).

A panel record: ``z``, the grid as base64 of ``shape`` = [rows, columns] bytes, row-major (rows = y bins from
``y0`` upwards, columns = x bins from ``x0``; each byte 0-254 on the colour scale, 255 where there is no data:
one string, so that the report's JSON stays small and fast to write); ``x0``, ``x1``, ``y0``, ``y1`` (the
outer edges of the grid), ``zmin``/``zmax`` and ``zlabel`` (what 0 and 254 stand for), ``ylabel``, ``lines``
(series records drawn over the map) and ``hlines`` ([(y, label)], dashed across the panel)."""
from __future__ import annotations

import base64
import struct
import zlib
from html import escape
from typing import Any, Sequence

import numpy as np

__all__ = ["heatmap_svg", "png_indexed", "colour_map", "PALETTE", "encode_grid", "decode_grid", "TOP_LEVEL", "NO_DATA"]

WIDTH = 800
PANEL_H = 170
LEFT, RIGHT, TOP, BOTTOM, GAP, BAR_W = 70, 70, 34, 38, 16, 12
LINE_COLOURS = ("#ffffff", "#ff4040", "#ffa500", "#00e5ff")
#: matplotlib's viridis at 0, 1/8, ..., 1 (sRGB), linearly interpolated between
_VIRIDIS = np.array([(68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141), (39, 173, 129),
                     (92, 200, 99), (170, 220, 50), (253, 231, 37)], dtype=float)
NO_DATA_RGB = (225, 225, 225)
#: the colour scale's top byte; NO_DATA marks an empty cell
TOP_LEVEL, NO_DATA = 254, 255


def encode_grid(q: np.ndarray) -> str:
    """(rows, columns) integers 0-254 (255: no data) as the panel record's ``z`` string."""
    return base64.b64encode(np.ascontiguousarray(q, dtype=np.uint8).tobytes()).decode("ascii")


def decode_grid(z: str, shape: Sequence[int]) -> np.ndarray:
    """The panel record's ``z`` string as a (rows, columns) uint8 array."""
    return np.frombuffer(base64.b64decode(z), dtype=np.uint8).reshape(int(shape[0]), int(shape[1]))


def colour_map(q: np.ndarray) -> np.ndarray:
    """(h, w) bytes 0-254 (255: no data) -> (h, w, 3) uint8 RGB on the viridis scale."""
    q = np.asarray(q, dtype=np.uint8)
    pos = np.linspace(0.0, TOP_LEVEL, len(_VIRIDIS))
    lut = np.stack([np.interp(np.arange(256), pos, _VIRIDIS[:, c]) for c in range(3)], axis=-1)
    lut[NO_DATA] = NO_DATA_RGB
    return np.round(lut).astype(np.uint8)[q]


def png_indexed(idx: np.ndarray, palette: np.ndarray) -> bytes:
    """The bytes of an 8-bit palette PNG: ``idx`` (h, w) uint8 indices into ``palette`` (256, 3) uint8 RGB,
    row 0 at the top. One byte a pixel: a third of the RGB image to compress."""
    idx = np.ascontiguousarray(idx, dtype=np.uint8)
    h, w = idx.shape

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), idx], axis=1).tobytes()  # filter type 0 per row
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + chunk(b"PLTE", np.ascontiguousarray(palette, dtype=np.uint8).tobytes())
            + chunk(b"IDAT", zlib.compress(raw, 1)) + chunk(b"IEND", b""))


#: the 256 colours of the scale (byte -> RGB)
PALETTE = colour_map(np.arange(256, dtype=np.uint8))


def _data_url(idx: np.ndarray) -> str:
    return "data:image/png;base64," + base64.b64encode(png_indexed(idx, PALETTE)).decode("ascii")


def _arr(v: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def heatmap_svg(spec: dict) -> str:
    """The SVG document (a string) of one heat-map figure record."""
    from tricopter_gcs.analysis.svg import document_head, nice_ticks, tick_labels

    panels = spec.get("panels") or []
    n = max(1, len(panels))
    height = TOP + n * PANEL_H + (n - 1) * GAP + BOTTOM
    pw = WIDTH - LEFT - RIGHT
    e = escape
    parts = document_head(height, spec.get("title", ""), WIDTH)
    xlo = min((float(p["x0"]) for p in panels), default=0.0)
    xhi = max((float(p["x1"]) for p in panels), default=1.0)
    if not xhi > xlo:
        xhi = xlo + 1.0
    xticks = nice_ticks(xlo, xhi, 6)

    def sx(x):
        return LEFT + (np.asarray(x, dtype=float) - xlo) / (xhi - xlo) * pw

    for k, p in enumerate(panels):
        top = TOP + k * (PANEL_H + GAP)
        y0, y1 = float(p["y0"]), float(p["y1"])
        if not y1 > y0:
            y1 = y0 + 1.0

        def sy(y, y0=y0, y1=y1, top=top):
            return top + PANEL_H - (np.asarray(y, dtype=float) - y0) / (y1 - y0) * PANEL_H

        parts.append("<g class='panel'>")
        try:
            z = decode_grid(p["z"], p["shape"])
        except (KeyError, TypeError, ValueError):
            z = np.full((1, 1), NO_DATA, dtype=np.uint8)
        if z.size == 0:
            z = np.full((1, 1), NO_DATA, dtype=np.uint8)
        ix0, ix1 = float(sx(p["x0"])), float(sx(p["x1"]))
        parts.append(f"<image class='heat' x='{ix0:.1f}' y='{top}' width='{max(ix1 - ix0, 0.0):.1f}' height='{PANEL_H}' "
                     f"preserveAspectRatio='none' style='image-rendering:pixelated' "
                     f"href='{_data_url(z[::-1])}'/>")
        for t in xticks:
            x = float(sx(t))
            parts.append(f"<line x1='{x:.1f}' y1='{top + PANEL_H}' x2='{x:.1f}' y2='{top + PANEL_H + 4}' stroke='#444'/>")
        yticks = nice_ticks(y0, y1, 4)
        for t, lab in zip(yticks, tick_labels(yticks)):
            y = float(sy(t))
            parts.append(f"<line x1='{LEFT - 4}' y1='{y:.1f}' x2='{LEFT}' y2='{y:.1f}' stroke='#444'/>"
                         f"<text class='ytick' x='{LEFT - 6}' y='{y + 4:.1f}' text-anchor='end' font-size='10'>{lab}</text>")
        for j, (yv, label) in enumerate(p.get("hlines") or []):
            y = float(sy(yv))
            if top <= y <= top + PANEL_H:
                parts.append(f"<line class='hline' x1='{LEFT}' y1='{y:.1f}' x2='{LEFT + pw}' y2='{y:.1f}' stroke='#fff' "
                             f"stroke-dasharray='4 3'><title>{e(str(label))}</title></line>"
                             f"<text x='{LEFT + 3}' y='{y - 3:.1f}' font-size='9' fill='#fff'>{e(str(label))}</text>")
        legend = []
        for i, s in enumerate(p.get("lines") or []):
            col = LINE_COLOURS[i % len(LINE_COLOURS)]
            px, py = sx(_arr(s["x"])), sy(_arr(s["y"]))
            ok = np.isfinite(px) & np.isfinite(py) & (py >= top) & (py <= top + PANEL_H)
            d, pen = [], False
            for x, y, good in zip(px.tolist(), py.tolist(), ok.tolist()):
                if not good:
                    pen = False
                    continue
                d.append(f"{'L' if pen else 'M'}{x:.1f} {y:.1f}")
                pen = True
            if d:
                parts.append(f"<path class='series' d='{''.join(d)}' fill='none' stroke='{col}' stroke-width='1.3' "
                             f"stroke-dasharray='5 3'><title>{e(s['label'])}</title></path>")
                legend.append((s["label"], col))
        for i, (lab, col) in enumerate(legend):
            ly = top + 12 + 12 * i
            parts.append(f"<rect x='{LEFT + pw - 190}' y='{ly - 9}' width='188' height='12' fill='#000' fill-opacity='0.45'/>"
                         f"<line x1='{LEFT + pw - 186}' y1='{ly - 3}' x2='{LEFT + pw - 168}' y2='{ly - 3}' stroke='{col}' "
                         f"stroke-width='1.5' stroke-dasharray='5 3'/><text x='{LEFT + pw - 164}' y='{ly}' font-size='9' "
                         f"fill='#fff'>{e(lab)}</text>")
        parts.append(f"<rect x='{LEFT}' y='{top}' width='{pw}' height='{PANEL_H}' fill='none' stroke='#444'/>")
        cy = top + PANEL_H / 2
        parts.append(f"<text x='14' y='{cy:.0f}' text-anchor='middle' font-size='10' "
                     f"transform='rotate(-90 14 {cy:.0f})'>{e(p.get('ylabel', ''))}</text>")
        # colour bar: 0-254 bottom to top, labelled in the panel's z unit
        bx = LEFT + pw + 8
        bar = np.arange(TOP_LEVEL, -1, -1, dtype=np.uint8)[:, None]
        parts.append(f"<image x='{bx}' y='{top}' width='{BAR_W}' height='{PANEL_H}' preserveAspectRatio='none' "
                     f"href='{_data_url(bar)}'/><rect x='{bx}' y='{top}' width='{BAR_W}' height='{PANEL_H}' fill='none' "
                     f"stroke='#444'/>")
        zmin, zmax = p.get("zmin"), p.get("zmax")
        if zmin is not None and zmax is not None and zmax > zmin:
            zt = nice_ticks(float(zmin), float(zmax), 4)
            for t, lab in zip(zt, tick_labels(zt)):
                y = top + PANEL_H - (t - zmin) / (zmax - zmin) * PANEL_H
                parts.append(f"<text class='ztick' x='{bx + BAR_W + 3}' y='{y + 3:.1f}' font-size='9'>{lab}</text>")
        parts.append(f"<text x='{bx + BAR_W / 2:.0f}' y='{top - 3}' text-anchor='middle' font-size='9'>"
                     f"{e(p.get('zlabel', ''))}</text>")
        parts.append("</g>")
    bottom = TOP + n * PANEL_H + (n - 1) * GAP
    for t, lab in zip(xticks, tick_labels(xticks)):
        parts.append(f"<text class='xtick' x='{float(sx(t)):.1f}' y='{bottom + 14}' text-anchor='middle' "
                     f"font-size='10'>{lab}</text>")
    parts.append(f"<text x='{LEFT + pw / 2:.0f}' y='{bottom + 32}' text-anchor='middle'>{e(spec.get('xlabel', ''))}</text>")
    parts.append("</svg>")
    return "".join(parts)
