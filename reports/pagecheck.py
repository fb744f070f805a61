"""Checks a report page, as drawn, for text a reader cannot read.

:func:`page_problems` lays the figure out and measures every text it draws (titles, tick labels,
legends, annotations, free text) in display coordinates. A problem is text that leaves the page,
two texts that overlap, text of one panel running into another panel's plotting area, a line
drawn through text, a legend drawn over a curve, or text below :data:`MIN_POINTS`. The report
runs it on every page it writes and warns about each problem, so a layout that breaks on some
grid is named rather than printed.
"""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.legend import Legend
from matplotlib.path import Path
from matplotlib.text import Text
from matplotlib.transforms import Bbox

#: the smallest font size (pt) read comfortably on A4 at 100 %
MIN_POINTS = 6.0
#: how far (display pixels) two boxes may touch before they count as overlapping
SLACK = 1.0
#: the resolution the PDF backend lays a figure out at (a point per dot)
PDF_DPI = 72
#: text measured without hinting, as the PDF sets it (Agg's hinting moves glyph advances by
#: up to a tenth of a line's width at these sizes)
MEASURE = {"text.hinting": "no_hinting"}


def measured():
    """A context in which Agg measures text as the PDF backend sets it."""
    return matplotlib.rc_context(MEASURE)


def _drawn_tick_labels(ax) -> tuple[list[Text], set[int]]:
    """The tick labels ``ax`` draws (ticks inside the view interval, labels visible and not
    empty), and the ids of all its tick labels, drawn or not."""
    drawn, every = [], set()
    for axis in (ax.xaxis, ax.yaxis):
        lo, hi = sorted(axis.get_view_interval())
        eps = 1e-9 * max(1.0, abs(hi - lo))
        for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]:
            labels = (tick.label1, tick.label2)
            every.update(map(id, labels))
            loc = tick.get_loc()
            if loc is None or not lo - eps <= loc <= hi + eps:
                continue
            drawn += [t for t in labels if t.get_visible() and t.get_text().strip()]
    return drawn, every


def _texts(fig) -> list[Text]:
    """Every text the figure draws."""
    ticks, every_tick = [], set()
    for ax in fig.axes:
        drawn, every = _drawn_tick_labels(ax)
        ticks += drawn
        every_tick |= every
    found = []
    for t in fig.findobj(Text):
        if id(t) in every_tick or not t.get_text().strip() or not _shown(t):
            continue
        found.append(t)
    return found + ticks


def _shown(artist) -> bool:
    """The artist and the legend or axes holding it are visible."""
    if not artist.get_visible():
        return False
    if artist.axes is not None and not artist.axes.get_visible():
        return False
    return True


def _name(t: Text) -> str:
    text = " ".join(t.get_text().split())
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _overlap(a: Bbox, b: Bbox) -> bool:
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > SLACK
            and min(a.y1, b.y1) - max(a.y0, b.y0) > SLACK)


def _shrunk(box: Bbox) -> Bbox:
    return Bbox.from_extents(box.x0 + SLACK, box.y0 + SLACK, box.x1 - SLACK, box.y1 - SLACK)


def _lines(ax):
    """(display path, clip box or None, label) of every line drawn in ``ax`` (Line2D with a
    line style and each segment of a line collection), legends' own handles left out."""
    out = []
    for line in ax.lines:
        if not _shown(line) or line.get_linestyle() in ("None", "", " ") \
                or line.get_linewidth() <= 0:
            continue
        xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
        xy = xy[np.isfinite(xy).all(axis=1)]
        if len(xy) > 1:
            out.append((Path(xy), ax.bbox if line.get_clip_on() else None,
                        line.get_label()))
    for coll in ax.collections:
        if not isinstance(coll, LineCollection) or not _shown(coll):
            continue
        transform = coll.get_transform()
        for seg in coll.get_segments():
            xy = transform.transform(np.asarray(seg, dtype=float))
            if len(xy) > 1:
                out.append((Path(xy), ax.bbox if coll.get_clip_on() else None, "a rule"))
    return out


def _points(ax) -> list[np.ndarray]:
    """Display positions of every scatter point in ``ax``."""
    out = []
    for coll in ax.collections:
        if isinstance(coll, PathCollection) and _shown(coll) and len(coll.get_offsets()):
            out.append(coll.get_offset_transform().transform(coll.get_offsets()))
    return out


def _crosses(path: Path, clip: Bbox | None, box: Bbox) -> bool:
    if clip is not None:
        box = Bbox.intersection(box, clip)
        if box is None or box.width <= 2 * SLACK or box.height <= 2 * SLACK:
            return False
    return path.intersects_bbox(_shrunk(box), filled=False)


def page_problems(fig, saved: bool = False) -> list[str]:
    """What a reader could not read on ``fig``, one line each (empty: nothing).

    :param saved: the figure was just saved as a PDF page: it is measured as it was set there
        (at the PDF's 72 dpi, where its legends were placed), without drawing it again.
    """
    dpi = fig.dpi
    with measured():
        try:
            if saved:
                fig.dpi = PDF_DPI
            return _problems(fig, saved)
        finally:
            fig.dpi = dpi


def _problems(fig, saved: bool) -> list[str]:
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)  # a canvas that measures text as the PDF backend does
    if not saved:
        fig.draw_without_rendering()  # runs the layout engine and places the ticks
    renderer = fig.canvas.get_renderer()
    texts = _texts(fig)
    boxes = [t.get_window_extent(renderer) for t in texts]
    page = fig.bbox
    problems = []
    for t, box in zip(texts, boxes):
        if box.x0 < page.x0 - SLACK or box.y0 < page.y0 - SLACK or box.x1 > page.x1 + SLACK \
                or box.y1 > page.y1 + SLACK:
            problems.append(f"{_name(t)} runs off the page")
        if t.get_fontsize() < MIN_POINTS - 1e-9:
            problems.append(f"{_name(t)} is set in {t.get_fontsize():g} pt, below "
                            f"{MIN_POINTS:g} pt")
    # two texts over each other
    ext = np.array([[b.x0, b.y0, b.x1, b.y1] for b in boxes]).reshape(-1, 4)
    wide = np.minimum(ext[:, None, 2], ext[None, :, 2]) - np.maximum(ext[:, None, 0],
                                                                     ext[None, :, 0])
    high = np.minimum(ext[:, None, 3], ext[None, :, 3]) - np.maximum(ext[:, None, 1],
                                                                     ext[None, :, 1])
    for i, j in zip(*np.nonzero(np.triu((wide > SLACK) & (high > SLACK), 1))):
        problems.append(f"{_name(texts[i])} overlaps {_name(texts[j])}")
    # a panel's text in another panel's plotting area
    for t, box in zip(texts, boxes):
        owner = t.axes
        for ax in fig.axes:
            if ax is not owner and ax.get_visible() and ax.axison and _overlap(box, ax.bbox):
                problems.append(f"{_name(t)} runs into another panel")
                break
    # lines through text, curves under a legend
    lines = [(ax, found) for ax in fig.axes if ax.get_visible() for found in _lines(ax)]
    legends = [leg for leg in fig.findobj(Legend) if _shown(leg)]
    # a legend's entries sit beside its handles by design; what it covers is checked below
    entries = {id(t) for leg in legends for t in [*leg.get_texts(), leg.get_title()]}
    for t, box in zip(texts, boxes):
        if id(t) in entries:
            continue
        for _, (path, clip, label) in lines:
            if _crosses(path, clip, box):
                problems.append(f"a line ({label}) is drawn through {_name(t)}")
                break
    for leg in legends:
        box = leg.get_window_extent(renderer)
        for ax, (path, clip, label) in lines:
            if _crosses(path, clip, box):
                problems.append(f"a legend ({_legend_name(leg)}) covers a line ({label})")
                break
        for points in (p for ax in fig.axes for p in _points(ax)):
            inside = ((points[:, 0] > box.x0) & (points[:, 0] < box.x1)
                      & (points[:, 1] > box.y0) & (points[:, 1] < box.y1))
            if inside.any():
                problems.append(f"a legend ({_legend_name(leg)}) covers "
                                f"{int(inside.sum())} plotted point(s)")
                break
    return problems


def _legend_name(leg: Legend) -> str:
    labels = [t.get_text() for t in leg.get_texts()]
    return ", ".join(labels[:2]) + (", ..." if len(labels) > 2 else "")


class LayoutWarning(UserWarning):
    """A report page has text a reader cannot read (:func:`page_problems`)."""
