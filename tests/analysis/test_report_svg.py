"""The report's figures as SVG (tricopter_gcs.analysis.svg): well-formed XML, one path per series with data,
points placed where the data says (checked by inverting the axis mapping from the drawn tick labels), NaN
gaps, steps, escaping, and round tick values."""
from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

from hypothesis import given, settings, strategies as st

from tricopter_gcs.analysis.base import figure, series
from tricopter_gcs.analysis.svg import figure_svg, nice_ticks, tick_labels

NS = {"s": "http://www.w3.org/2000/svg"}


def _points(d: str) -> list[list[tuple[float, float]]]:
    """The sub-paths of a path's data as lists of (x, y) points (M, L, H, V commands)."""
    subs: list[list[tuple[float, float]]] = []
    x = y = 0.0
    for cmd, args in re.findall(r"([MLHV])([^MLHV]*)", d):
        v = [float(a) for a in args.split()]
        if cmd == "M":
            x, y = v
            subs.append([(x, y)])
            continue
        if cmd == "L":
            x, y = v
        elif cmd == "H":
            x = v[0]
        else:
            y = v[0]
        subs[-1].append((x, y))
    return subs


def _axis_maps(root: ET.Element):
    """Pixel -> data maps from the drawn tick labels (a one-panel figure): x from the labels under the plot,
    y from those at the left edge."""
    texts = root.findall(".//s:text", NS)
    xt = [(float(t.get("x")), float(t.text)) for t in texts if t.get("class") == "xtick"]
    yt = [(float(t.get("y")) - 4, float(t.text)) for t in texts if t.get("class") == "ytick"]
    assert len(xt) >= 2 and len(yt) >= 2

    def fit(pairs):
        (p0, v0), (p1, v1) = pairs[0], pairs[-1]
        return lambda p: v0 + (p - p0) * (v1 - v0) / (p1 - p0)

    return fit(xt), fit(yt)


def test_a_series_is_drawn_where_its_data_is():
    x = [0.0, 1.0, 2.0, 3.0, 4.0]
    y = [0.0, 2.0, -1.0, 0.5, 3.0]
    svg = figure_svg(figure("f", "T", "t [s]", [{"ylabel": "y [m]", "series": [series("a", x, y)]}]))
    root = ET.fromstring(svg)
    paths = root.findall(".//s:path", NS)
    assert len(paths) == 1
    (pts,) = _points(paths[0].get("d"))
    fx, fy = _axis_maps(root)
    got = [(fx(px), fy(py)) for px, py in pts]
    # 0.1 px of rounding on an 800 x 140 px panel: better than 0.01 in these units
    for (gx, gy), ex, ey in zip(got, x, y):
        assert abs(gx - ex) < 0.01 and abs(gy - ey) < 0.01, (got, x, y)
    # and inside the panel's frame, with the extremes in its outer tenth (the axes are not padded away)
    (frame,) = [r for r in root.findall(".//s:rect", NS) if r.get("stroke") == "#444"]
    fx0, fy0 = float(frame.get("x")), float(frame.get("y"))
    fw, fh = float(frame.get("width")), float(frame.get("height"))
    assert all(fx0 <= px <= fx0 + fw and fy0 <= py <= fy0 + fh for px, py in pts)
    assert min(py for _, py in pts) < fy0 + 0.1 * fh and max(py for _, py in pts) > fy0 + 0.9 * fh


def test_a_wrong_mapping_would_be_seen():
    """Negative control for the inversion above: the y of another point does not match."""
    x, y = [0.0, 1.0, 2.0], [0.0, 1.0, 0.0]
    root = ET.fromstring(figure_svg(figure("f", "T", "t", [{"ylabel": "y", "series": [series("a", x, y)]}])))
    (pts,) = _points(root.find(".//s:path", NS).get("d"))
    fx, fy = _axis_maps(root)
    assert abs(fy(pts[1][1]) - 1.0) < 0.01 and abs(fy(pts[0][1]) - 1.0) > 0.9


def test_nan_breaks_the_line_and_steps_hold_the_value():
    x = [0.0, 1.0, 2.0, 3.0, 4.0]
    y = [1.0, 2.0, float("nan"), 3.0, 4.0]
    root = ET.fromstring(figure_svg(figure("f", "T", "t", [
        {"ylabel": "a", "series": [series("line", x, y)]},
        {"ylabel": "b", "series": [series("state", x, [0, 1, 1, 2, 2], style="steps")]}])))
    line, steps = root.findall(".//s:path", NS)
    subs = _points(line.get("d"))
    assert [len(s) for s in subs] == [2, 2]  # the NaN sample splits the line, nothing is drawn through it
    (st_pts,) = _points(steps.get("d"))
    # a step holds its value to the next sample: every second point repeats the previous y at the next x
    assert len(st_pts) == 1 + 2 * 4
    for k in range(1, len(st_pts), 2):
        assert st_pts[k][1] == st_pts[k - 1][1] and st_pts[k][0] > st_pts[k - 1][0]
        assert st_pts[k + 1][0] == st_pts[k][0]


def test_dashes_legend_spans_and_escaping():
    x = [0.0, 1.0, 2.0]
    spec = figure("f", "Tracking <roll> & pitch", "t [s]", [
        {"ylabel": "roll [rad]", "series": [series("measured", x, [0, 1, 0]), series("set-point <sp>", x, [0, 1, 1], style="--")]},
        {"ylabel": "empty", "series": [series("nothing", x, [float("nan")] * 3)]}], spans=[(0.0, 1.0, "POSCTL"), (1.0, 2.0, "OFFBOARD")])
    root = ET.fromstring(figure_svg(spec))  # well-formed despite < & > in labels
    paths = root.findall(".//s:path", NS)
    assert len(paths) == 2  # the all-NaN series draws nothing
    assert paths[0].get("stroke-dasharray") is None and paths[1].get("stroke-dasharray") == "6 3"
    texts = [t.text for t in root.findall(".//s:text", NS)]
    assert "Tracking <roll> & pitch" in texts and "set-point <sp>" in texts and "measured" in texts
    assert "no finite data" in texts
    shaded = [r for r in root.findall(".//s:rect", NS) if r.get("fill-opacity") == "0.07"]
    assert len(shaded) == 2 * 2  # two spans on each of two panels
    assert int(root.get("height")) > 2 * 140


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e6, 1e6, allow_nan=False), st.floats(1e-6, 1e6, allow_nan=False), st.integers(2, 8))
def test_nice_ticks_are_round_evenly_spaced_and_inside(lo, span, n):
    hi = lo + span
    if hi - lo <= 1e-9 * max(1.0, abs(lo)):  # below float resolution at this magnitude
        return
    t = nice_ticks(lo, hi, n)
    assert len(t) >= 1
    tol = 1e-6 * (hi - lo)
    assert all(lo - tol <= v <= hi + tol for v in t)
    if len(t) >= 2:
        step = t[1] - t[0]
        mant = step / 10 ** math.floor(math.log10(step))
        assert any(abs(mant - m) < 1e-6 for m in (1, 2, 2.5, 5, 10)), (t, mant)
        assert all(abs((b - a) - step) < 1e-6 * step for a, b in zip(t, t[1:]))
        assert step * n >= (hi - lo) * 0.999  # never more than about n + 1 ticks
    assert nice_ticks(0.0, 1.0, 4) == [0.0, 0.25, 0.5, 0.75, 1.0]


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e5, 1e5, allow_nan=False), st.floats(1e-3, 1e4, allow_nan=False))
def test_tick_labels_read_back_as_the_ticks_and_differ(lo, span):
    """A label parses back to its tick within a hundredth of the step, and neighbours never read alike (a narrow
    range far from zero, such as a barometric altitude of 488.30-488.42 m, is the case that breaks fixed digits)."""
    t = nice_ticks(lo, lo + span, 4)
    labels = tick_labels(t)
    assert len(set(labels)) == len(labels)
    if len(t) >= 2:
        step = t[1] - t[0]
        assert all(abs(float(lab) - v) <= 0.01 * step for lab, v in zip(labels, t)), (t, labels)


def test_tick_labels_of_a_narrow_range_far_from_zero():
    t = nice_ticks(488.30, 488.42, 4)
    assert tick_labels(t) == ["488.30", "488.35", "488.40"]  # step 0.05; 4 significant digits gave 488.4 twice
    assert tick_labels([0.0, 0.25, 0.5]) == ["0", "0.25", "0.50"]
