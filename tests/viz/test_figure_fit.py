"""Every figure of colswarm (plot, compare, sweep, tune) fits a paper at three
widths: the checker tests/viz/fit.py finds no text leaving the canvas, no two
texts overlapping and no size beyond 7.2 x 9 in.  First the checker itself,
on figures built to fail it and one built to pass."""

from __future__ import annotations

import numpy as np
import pytest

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


# ------------------------------------------------------------------ compare, sweep
WIDTHS = (3.5, 5.0, 7.2)


def _all_text(fig) -> str:
    from tests.viz.fit import texts

    return "\n".join(t.get_text() for t, _ in texts(fig))


def _compare_table(scenes, patterns, empty=("recovery_step", "oscillation_near")):
    """A compare table as compare.aggregate makes it, values made up here: the
    clearance has penetrations (-0.3 .. -1.3) beside clearances of 40."""
    from colswarm.experiments.compare import METRICS, NEAR

    table = {}
    for i, s in enumerate(scenes):
        for j, p in enumerate(patterns):
            st = {}
            for k, m in enumerate(METRICS):
                v = None if m in empty else (-0.3 - 0.25 * j if m == "min_clearance" and i == 0
                                             else 40.0 - j if m == "min_clearance"
                                             else (i + 1) * (j + 2) * (k + 1.0))
                st[m] = ({"mean": None, "std": None, "min": None, "max": None, "n": 0}
                         if v is None else
                         {"mean": v, "std": 0.1, "min": v - 0.2, "max": v + 0.2, "n": 3})
            st[NEAR] = {"mean": 5.0, "std": 0.0, "min": 5.0, "max": 5.0, "n": 3}
            table[(s, p)] = st
    return table


def _compare(scenes, patterns, seeds=(0, 1, 2)):
    from colswarm.experiments.compare import Compare, Scene

    return Compare(tuple(Scene(s, f"{s}.toml", True) for s in scenes), tuple(patterns),
                   seeds, (), ())


@pytest.mark.parametrize("scenes, width", [
    # one in the quick suite; a panel grid of 10 or more takes 3 to 5 s to check
    (("funnel_hex_walls",), 5.0),
    *(pytest.param(s, w, marks=pytest.mark.integration)
      for s in (("funnel_hex_walls",), ("left", "mid", "a_longer_scene")) for w in WIDTHS
      if (s, w) != (("funnel_hex_walls",), 5.0))])
def test_compare_png_fits_at_every_width(scenes, width):
    from colswarm.experiments.compare import compare_figure

    fig = compare_figure(_compare(scenes, "abcde"), _compare_table(scenes, "abcde"), width)
    assert problems(fig) == []
    assert fig.get_size_inches()[0] == pytest.approx(width)


def test_compare_png_panels_in_words_with_units_no_empty_panels_explained_bars():
    from colswarm.experiments.compare import METRICS, compare_figure

    scenes = ("left", "mid")
    fig = compare_figure(_compare(scenes, "ae"), _compare_table(scenes, "ae"))
    drawn = [ax for ax in fig.axes if ax.axison]
    assert len(drawn) <= len(METRICS) - 2 and all(ax.patches for ax in drawn)  # none empty
    titles = [ax.get_title() for ax in drawn]
    assert not any("recovery" in t.lower() or "oscillation" in t.lower() for t in titles)
    assert not any("_" in t for t in titles), titles  # words, not column names
    assert all(ax.get_ylabel() for ax in drawn)
    by_title = {ax.get_title().replace("\n", " "): ax for ax in drawn}
    assert "[d]" in by_title["Least robot-obstacle clearance (higher is better)"].get_ylabel()
    text = " ".join(_all_text(fig).split())
    assert "mean +- std over n seeds, n = 3" in text
    assert "No values (not drawn): oscillation near obstacles; step of recovery." in text
    # the penetrations (-0.3 .. -0.55) stay visible beside clearances of 40
    ax = by_title["Least robot-obstacle clearance (higher is better)"]
    lo, hi = ax.get_ylim()
    assert ax.get_yscale() == "symlog" and lo <= -0.55 and hi >= 40


def _sweep_rows(seeds: bool):
    rows = []
    for i, ko in enumerate((10.0, 100.0, 450.0)):
        for p in "ae":
            for s in (0, 1, 2) if seeds else (0,):
                rows.append({"case": f"{p}{i}{s}", "status": "complete", "pattern": p,
                             "control.ko": ko, "noise.seed": s,
                             "formation_error_mean_end_excess": ko / 100 + s * 0.5})
    return rows


@pytest.mark.parametrize("width", [3.5, *(pytest.param(w, marks=pytest.mark.integration)
                                           for w in WIDTHS if w != 3.5)])
@pytest.mark.parametrize("params", [["control.ko"], ["control.ko", "pattern"],
                                    ["control.ko", "pattern", "noise.seed"], ["pattern"],
                                    ["pattern", "noise.seed"]])
def test_sweep_summary_png_fits_at_every_width(width, params):
    from colswarm.experiments.sweep import summary_figure

    rows = _sweep_rows("noise.seed" in params)
    if params == ["control.ko"]:
        rows = [r for r in rows if r["pattern"] == "a"]
    if params == ["pattern"]:
        rows = [r for r in rows if r["control.ko"] == 10.0]
    fig = summary_figure(rows, params, "formation_error_mean_end_excess", width, unit="d")
    assert problems(fig) == []


def test_sweep_summary_png_seed_bands_one_entry_per_line():
    from matplotlib.collections import PolyCollection

    from colswarm.experiments.sweep import summary_figure

    fig = summary_figure(_sweep_rows(True), ["control.ko", "pattern", "noise.seed"],
                         "formation_error_mean_end_excess", unit="d")
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")] \
        == ["pattern = a", "pattern = e"]  # the seeds are no lines of their own
    mean_a = ax.get_lines()[0].get_ydata()
    assert np.allclose(mean_a, [0.1 + 0.5, 1.0 + 0.5, 4.5 + 0.5])  # mean of s * 0.5, s = 0..2
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2
    assert "[d]" in ax.get_ylabel()
    assert "band from their min to their max" in " ".join(_all_text(fig).split())


def test_checker_skips_the_axes_of_an_axis_turned_off():
    fig, (_, a2) = Figures.subplots(1, 2, figsize=(3.5, 2.0), layout="constrained")
    a2.set_xticks(np.linspace(0, 1, 12), [f"{v:.6f}" for v in np.linspace(0, 1, 12)])
    a2.axis("off")
    assert problems(fig) == []
    a2.axis("on")
    assert problems(fig)


# ------------------------------------------------------------------ colswarm plot
def _runs(kind: str):
    """Tiny runs (tests/helpers.small_scenario, a 6 x 6 grid before an obstacle)."""
    from colswarm.simulate import Simulation
    from tests.helpers import small_scenario

    if kind == "two":  # two patterns and gains, with stability records (Fig. 11)
        return [Simulation(small_scenario(run={"steps": 150, "record_every": 3}).with_overrides(
            {"obstacles.0.ko": ko}), pattern=p).run(stability_every=15)
            for p, ko in (("a", 450.0), ("e", 10.0))]
    if kind == "long_caption":  # what they share is a long caption (clipped before)
        return [Simulation(small_scenario(name="trajectory", run={"steps": 60, "record_every": 3})
                           .with_overrides({"obstacles.0.ko": ko}), pattern="e").run()
                for ko in (450.0, 1000.0)]
    if kind == "five_free":  # five patterns without obstacles: Fig. 7's curves coincide
        sc = small_scenario(obstacles=[], run={"steps": 60, "record_every": 3})
        return [Simulation(sc, pattern=p).run() for p in "abcde"]
    if kind == "hex_seeds":  # a hex formation, three jitter seeds of each of two patterns
        return [Simulation(small_scenario(formation={"shape": "hex", "jitter": 0.1, "seed": s},
                                          run={"steps": 80, "record_every": 4}), pattern=p).run()
                for p in "ae" for s in (0, 1, 2)]
    assert kind == "moving"
    sc = small_scenario(run={"steps": 80, "record_every": 4}).with_overrides(
        {"obstacles.0.velocity": [0.0, 0.05]})
    return [Simulation(sc, pattern=p).run() for p in "ae"]


_FIGS: dict = {}


def _figures(kind: str, width: float) -> dict:
    from colswarm.viz.plots import PlotOptions, figures

    if (kind, width) not in _FIGS:
        if kind not in _FIGS:
            _FIGS[kind] = _runs(kind)
        _FIGS[(kind, width)] = figures(_FIGS[kind], PlotOptions(width=width))
    return _FIGS[(kind, width)]


NAMES = ("fig7_vg", "fig8_trajectories", "fig9_trajectories_zoom", "fig10_head_x",
         "fig11_spectral_radius", "formation_error", "clearance")
SLOW_SETS = ("five_free", "hex_seeds", "moving")


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("kind, width", [
    # the quick suite: two runs at a column's width (7 checks); every other set
    # and width with -m integration (CI)
    ("two", 3.5),
    *(pytest.param(k, w, marks=pytest.mark.integration)
      for k in ("two", "long_caption", *SLOW_SETS) for w in WIDTHS
      if (k, w) != ("two", 3.5))])
def test_plot_figures_fit_at_every_width(kind, width, name):
    figs = _figures(kind, width)
    if name not in figs:
        assert name == "fig11_spectral_radius" and kind != "two"
        return
    fig = figs[name]
    assert fig.get_size_inches()[0] == pytest.approx(width)
    assert problems(fig) == []


def test_plot_width_option_is_checked():
    from colswarm.viz.plots import PlotError, PlotOptions

    for bad in (2.0, 7.5, float("nan")):
        with pytest.raises(PlotError, match=r"--width .*: inches from 2.5 to 7.2"):
            PlotOptions(width=bad)


def test_fig7_coinciding_curves_are_one_line_saying_so_and_its_log_axis_has_ticks():
    figs = _figures("five_free", 3.5)
    ax = figs["fig7_vg"].axes[0]
    legend = [" ".join(t.get_text().split()) for t in figs["fig7_vg"].legends[0].get_texts()]
    drawn = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
    # the data decide: curves within 0.01 % of each other are one line
    vg = [r.metrics["Vg"] for r in _FIGS["five_free"]]
    same = [[j for j in range(5) if np.allclose(vg[i], vg[j], rtol=1e-4, atol=0)]
            for i in range(5)]
    groups = {tuple(s) for s in same}
    assert len(drawn) == len(legend) == len(groups)
    for g in groups:
        if len(g) > 1:
            assert any(f"{len(g)} curves that coincide" in t for t in legend), legend
    # a log axis spanning less than a decade gets at least three labelled ticks
    lo, hi = ax.get_ylim()
    labels = [t for t, loc in zip(ax.get_yticklabels(), ax.get_yticks()) if lo <= loc <= hi
              and t.get_text()]
    assert len(labels) >= 3, [t.get_text() for t in labels]


def test_fig10_has_a_legend_entry_per_curve_and_seed_bands():
    from matplotlib.collections import PolyCollection

    figs = _figures("hex_seeds", 3.5)
    fig10 = figs["fig10_head_x"]
    assert len(fig10.axes) == 2  # a panel per pattern, its three seeds together
    for ax in fig10.axes:
        curves = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
        assert len(curves) == 1  # one curve (the mean over rank 0), not one per robot
        assert any(isinstance(c, PolyCollection) for c in ax.collections)  # its band
    legend = [t.get_text() for t in fig10.legends[0].get_texts()]
    assert legend == ["mean over the leaders and seeds", "min to max over the leaders and seeds",
                      "target xg = 60"]
    fe = figs["formation_error"]
    labels = [" ".join(t.get_text().split()) for t in fe.legends[0].get_texts()]
    assert labels == ["(a) conventional, 3 seeds", "(e) proposed 1 + 2, 3 seeds",
                      "mean over the hex formation's links", "max over the hex formation's links"]
    bands = [c for c in fe.axes[0].collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2
    # the band is the seeds' min to max, the line their mean
    mean_line = fe.axes[0].get_lines()[0]
    runs = _FIGS["hex_seeds"][:3]
    fe_a = np.stack([r.metrics["formation_error_mean"] for r in runs])
    assert np.allclose(mean_line.get_ydata(), fe_a.mean(axis=0))


def test_clearance_axis_shows_penetrations_beside_large_clearances():
    import copy

    from colswarm.viz.plots import figures

    runs = [copy.deepcopy(r) for r in _runs("two")]
    for r in runs:  # far from the obstacle at first (40 d), as in the paper's scenes
        c = r.metrics["min_obstacle_clearance"]
        c[:20] = 40.0
        assert r.metrics["min_obstacle_clearance"][0] == 40.0
    low = min(float(r.metrics["min_obstacle_clearance"].min()) for r in runs)
    assert -1.3 < low < -0.3
    ax = figures(runs)["clearance"].axes[0]
    lo, hi = ax.get_ylim()
    assert ax.get_yscale() == "symlog" and hi >= 40 and lo <= low
    # the penetration takes a visible part of the axis: linear within 1 d of 0
    to_px = ax.transData.transform
    span = to_px((0, hi))[1] - to_px((0, lo))[1]
    assert (to_px((0, 0))[1] - to_px((0, low))[1]) / span > 0.1


# ------------------------------------------------------------------ colswarm tune
@pytest.mark.parametrize("width", [3.5, *(pytest.param(w, marks=pytest.mark.integration)
                                          for w in (5.0, 7.2))])
def test_tune_figures_fit_at_every_width(tmp_path, width):
    """tune's figures (their own tests: tests/experiments/test_tune_figures.py,
    whose made-up trials this takes) at the three widths."""
    from colswarm.experiments.tune import load_study, tune_figures
    from tests.experiments.test_tune_figures import STUDY, _trials

    path = tmp_path / "s.toml"
    path.write_text(STUDY)
    study = load_study(path)
    figs, _ = tune_figures(study, _trials(study, 20), width=width)
    assert {"history.png", "slice.png", "importances.png"} <= set(figs)
    for name, fig in figs.items():
        assert problems(fig) == [], name
