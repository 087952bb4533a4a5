"""Every figure of colswarm (plot, compare, sweep, tune) fits a paper at three
widths: the checker tests/viz/fit.py finds no text leaving the canvas, no two
texts overlapping and no size beyond 7.2 x 9 in.  First the checker itself,
on figures built to fail it and one built to pass."""

from __future__ import annotations

import numpy as np

from colswarm.viz.plots import Figures
from tests.viz.fit import problems


def _fig(w: float = 3.5, h: float = 2.5):
    fig, ax = Figures.subplots(figsize=(w, h), layout="constrained")
    return fig, ax


def test_checker_passes_a_figure_built_to_fit():
    fig, ax = _fig()
    ax.plot([0, 1, 2], [1, 3, 2], label="a curve")
    ax.plot([0, 1, 2], [2, 1, 3], label="another")
    ax.set_xlabel("step k")
    ax.set_ylabel("x [d]")
    ax.set_title("A title")
    ax.legend(loc="upper left", fontsize=6)
    fig.suptitle("Figure title")
    assert problems(fig) == []


def test_checker_finds_overlapping_texts():
    fig, ax = _fig()
    ax.plot([0, 1], [0, 1])
    fig.text(0.5, 0.5, "first text here")
    fig.text(0.52, 0.51, "second text")
    found = problems(fig)
    assert any("'first text here' overlaps 'second text'" in p for p in found), found


def test_checker_finds_text_leaving_the_canvas_both_edges():
    fig, ax = _fig()
    ax.plot([0, 1], [0, 1])
    fig.text(0.5, 0.02, "a caption much too long for a column-wide figure, " * 3,
             ha="center")
    found = problems(fig)
    assert any("leaves the canvas" in p and "a caption" in p for p in found), found


def test_checker_finds_tick_labels_that_touch():
    fig, ax = _fig(2.0, 2.0)
    ax.plot([0, 1e6], [0, 1])
    ax.set_xticks(np.linspace(0, 1e6, 12), [f"{v:.0f}" for v in np.linspace(0, 1e6, 12)])
    found = problems(fig)
    assert any(p.startswith("tick labels") for p in found), found
    # ticks beyond the limits are not drawn, so do not count
    fig2, ax2 = _fig()
    ax2.plot([0, 1], [0, 1])
    ax2.set_xticks([0, 0.5, 1, 5, 5.01])
    ax2.set_xlim(0, 1)
    assert problems(fig2) == []


def test_checker_finds_a_legend_over_a_title_and_the_size_rule():
    fig, ax = _fig(8.0, 9.5)
    ax.plot([0, 1], [0, 1], label="x")
    ax.set_title("hidden title")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 1.04), fontsize=14)
    found = problems(fig)
    assert any(p.startswith("figure 8 x 9.5 in") for p in found), found
    assert any("covers 'hidden title'" in p for p in found), found


def test_checker_ignores_invisible_and_empty_texts():
    fig, ax = _fig()
    ax.plot([0, 1], [0, 1])
    t = fig.text(0.5, 0.5, "one")
    fig.text(0.5, 0.5, "two").set_visible(False)
    fig.text(0.5, 0.5, "  ")
    assert problems(fig) == [] and t.get_visible()
