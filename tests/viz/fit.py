"""Whether a matplotlib Figure fits a paper: ``problems(fig)`` draws it and, from
the drawn artists, lists in words every text that leaves the canvas, every two
texts that overlap, and a size beyond a journal page (7.2 in wide, 9 in tall).

The texts are those the renderer draws: titles (and the left/right ones),
axis labels, the tick labels of the ticks inside the axis' limits (the others
are not drawn), offset texts ("1e6"), texts and annotations, legends' entries
and titles, the figure's texts (suptitle, supxlabel, fig.text), in axes,
colour bars, subfigures; an invisible artist hides everything in it; empty
(or blank) strings are no text.  Extents are ``get_window_extent`` with the
figure's renderer, after drawing it (``fig.draw_without_rendering()``: the
layout engine runs, the texts are measured, no pixels are made).

Two texts overlap when their boxes share an area; two tick labels of the same
axis overlap already when they touch (a gap under ``TICK_GAP`` pixels along
the axis), because neighbouring numbers that touch read as one.  A legend's
frame counts as one more box, against the texts outside it (a legend over a
title or over tick labels hides them).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: the largest figure, inches (a journal's page: 7.2 in wide, 9 in tall)
MAX_WIDTH = 7.2
MAX_HEIGHT = 9.0
#: the resolutions problems() draws at: a screen's, matplotlib's default, a print's
DPIS = (72.0, 100.0, 300.0)
#: the least gap, pixels, between two tick labels of one axis
TICK_GAP = 2.0
#: tolerance, pixels, for a text at the canvas' edge and for boxes that share an edge
EPS = 0.5


def _texts(artist: Any, out: list, group: str | None, legend: Any) -> None:
    """Collect (text, group, legend) of the visible, drawn texts under ``artist``:
    ``group`` names the axis a tick label belongs to (None otherwise),
    ``legend`` the legend a text is in (None otherwise)."""
    from matplotlib.axis import Axis
    from matplotlib.legend import Legend
    from matplotlib.text import Text

    if not artist.get_visible():
        return
    if isinstance(artist, Legend):
        legend = artist
    if isinstance(artist, Text):
        if artist.get_text().strip():
            out.append((artist, group, legend))
        return
    if isinstance(artist, Axis):
        # only the ticks the axis draws (those inside its limits): the others
        # keep stale positions and are never shown
        for child in (artist.label, artist.offsetText):
            _texts(child, out, None, legend)
        for tick in artist._update_ticks():
            for lab in (tick.label1, tick.label2):
                _texts(lab, out, f"{type(artist).__name__} {id(artist)}", legend)
        return
    from matplotlib.axes import Axes
    from matplotlib.spines import Spine

    for child in artist.get_children():
        if isinstance(artist, Axes) and not artist.axison and isinstance(child, (Axis, Spine)):
            continue  # ax.axis("off"): its axes are not drawn
        _texts(child, out, group, legend)


def _name(t: Any) -> str:
    s = t.get_text().replace("\n", " ")
    return repr(s if len(s) <= 60 else s[:57] + "...")


def _layout(fig: Any) -> Any:
    """Draw ``fig`` as its canvas would, its layout engine included, without
    making pixels (Figure.draw_without_rendering: the same text metrics, a
    third less time); return the renderer that measured it."""
    fig.draw_without_rendering()
    return fig._get_renderer()


def texts(fig: Any) -> list[tuple[Any, Any]]:
    """The drawn texts of ``fig`` with their extents (pixels): [(Text, Bbox)]."""
    renderer = _layout(fig)
    found: list = []
    _texts(fig, found, None, None)
    return [(t, t.get_window_extent(renderer)) for t, _, _ in found]


def problems(fig: Any, dpis: Sequence[float] = DPIS) -> list[str]:
    """What keeps ``fig`` out of a paper, in words (an empty list: nothing).

    Reports a size over MAX_WIDTH x MAX_HEIGHT inches, then draws the figure
    at each resolution of ``dpis`` (text is hinted to pixels, so its extent in
    inches changes with the resolution by several per cent: a caption that
    fits at 100 dpi can be clipped at 72 or 300) and reports each text whose
    extent leaves the canvas and each pair of texts that overlap (tick labels
    of one axis: that touch), once, with the resolutions where it happens; the
    figure's own dpi is restored.  See the module."""
    out: list[str] = []
    w, h = fig.get_size_inches()
    if w > MAX_WIDTH + 1e-9 or h > MAX_HEIGHT + 1e-9:
        out.append(f"figure {w:.3g} x {h:.3g} in: more than {MAX_WIDTH:g} x {MAX_HEIGHT:g} in")
    where: dict[str, list[str]] = {}
    own = fig.dpi
    try:
        for dpi in dpis:
            fig.set_dpi(dpi)
            for p in _problems_at(fig):
                where.setdefault(p, []).append(f"{dpi:g}")
    finally:
        fig.set_dpi(own)
    return out + [f"{p} (at {', '.join(d)} dpi)" for p, d in where.items()]


def _problems_at(fig: Any) -> list[str]:
    """problems() at the figure's present dpi (without its size rule)."""
    out: list[str] = []
    renderer = _layout(fig)
    found: list = []
    _texts(fig, found, None, None)
    boxes = [(t, g, leg, t.get_window_extent(renderer)) for t, g, leg in found]
    W, H = fig.bbox.width, fig.bbox.height
    for t, _, _, b in boxes:
        if b.x0 < -EPS or b.y0 < -EPS or b.x1 > W + EPS or b.y1 > H + EPS:
            side = [n for n, bad in (("left", b.x0 < -EPS), ("right", b.x1 > W + EPS),
                                     ("bottom", b.y0 < -EPS), ("top", b.y1 > H + EPS)) if bad]
            out.append(f"{_name(t)} leaves the canvas at the {' and '.join(side)}")
    for i, (t1, g1, l1, b1) in enumerate(boxes):
        for t2, g2, l2, b2 in boxes[i + 1:]:
            dx = min(b1.x1, b2.x1) - max(b1.x0, b2.x0)  # > 0: the spans share a part
            dy = min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
            if g1 is not None and g1 == g2:  # tick labels of one axis: touching is too close
                if dx > -TICK_GAP and dy > -TICK_GAP:
                    out.append(f"tick labels {_name(t1)} and {_name(t2)} touch or overlap")
                continue
            if dx > EPS and dy > EPS:
                out.append(f"{_name(t1)} overlaps {_name(t2)}")
    # a legend's frame against the texts outside it
    legends = {id(leg): leg for _, _, leg, _ in boxes if leg is not None}
    for leg in legends.values():
        lb = leg.get_window_extent(renderer)
        for t, _, l2, b in boxes:
            if l2 is leg:
                continue
            if min(lb.x1, b.x1) - max(lb.x0, b.x0) > EPS and \
                    min(lb.y1, b.y1) - max(lb.y0, b.y0) > EPS:
                first = next((x.get_text() for x in leg.get_texts()), "")
                out.append(f"the legend ({first[:30]!r}, ...) covers {_name(t)}")
    return out
