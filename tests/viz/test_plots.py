"""colswarm plot: labels, options, layout (text inside the canvas, no
overlapping labels: tests/viz/fit.py, which tests/viz/test_figure_fit.py
tests and runs at three widths) and an image comparison against a reference
that was looked at (see REFERENCE below)."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.records import write_run
from colswarm.simulate import Simulation
from colswarm.viz.plots import PlotError, PlotOptions, differing, figures, plot_runs, run_labels
from tests.helpers import ROOT, small_scenario
from tests.viz.fit import problems

DATA = ROOT / "tests" / "data"
#: Fig. 9 of the two runs of ``two_runs`` at 60 dpi, made by this code and looked
#: at before it was committed: the two panels side by side (7.16 x 3.73 in; they
#: were stacked, 10.9 in tall, beyond a page), the obstacle (6, 0.4), R = 1, an
#: outline with a light fill drawn over both panels' black paths; panel (e) at
#: ko = 10 shows paths crossing the disk and red crosses at the positions inside
#: it, its title (on two lines) counting them; panel (a) at ko = 450 none; axes
#: "x [d]" under each, "y [d]" at the left, the caption "scenario 'small', 36
#: robots, 150 steps, detect contacts" at the bottom.
REFERENCE = DATA / "fig9_two_runs.png"


@pytest.fixture(scope="module")
def two_runs():
    runs = []
    for pattern, ko in (("a", 450.0), ("e", 10.0)):
        sc = small_scenario(run={"steps": 150, "record_every": 3})
        sc = sc.with_overrides({"obstacles.0.ko": ko})
        runs.append(Simulation(sc, pattern=pattern).run(stability_every=15))
    return runs


# (the default figures' fit is in the quick suite as tests/viz/test_figure_fit.py)
@pytest.mark.parametrize("overlay, paper", [pytest.param(False, False, marks=pytest.mark.integration),
                                            pytest.param(True, True, marks=pytest.mark.integration)])
def test_figures_have_no_overlapping_or_clipped_text(two_runs, overlay, paper):
    import matplotlib.pyplot as plt

    figs = figures(two_runs, PlotOptions(overlay=overlay, paper_titles=paper, dpi=100))
    assert set(figs) == {"fig7_vg", "fig8_trajectories", "fig9_trajectories_zoom",
                         "fig10_head_x", "fig11_spectral_radius", "formation_error",
                         "clearance"}
    try:
        for name, fig in figs.items():
            assert problems(fig) == [], name
            if paper and name.startswith("fig"):
                assert fig.get_suptitle().startswith(f"Fig. {name[3:].split('_')[0]}:"), name
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_labels_name_the_parameters_that_differ_and_axes_their_units(two_runs):
    import matplotlib.pyplot as plt

    assert differing(two_runs) == ["control.pattern", "ko"]
    assert run_labels(two_runs) == ["(a) conventional, ko = 450", "(e) proposed 1 + 2, ko = 10"]
    assert run_labels(two_runs, ["A", "B"]) == ["A", "B"]
    with pytest.raises(PlotError, match="--labels: 1 labels for 2 runs"):
        run_labels(two_runs, ["A"])
    figs = figures(two_runs)
    try:
        fe = figs["formation_error"]
        legend = [t.get_text() for t in fe.legends[0].get_texts()]
        assert legend == ["(a) conventional, ko = 450", "(e) proposed 1 + 2, ko = 10",
                          "mean over the grid formation's links",
                          "max over the grid formation's links"]
        ax = fe.axes[0]
        # one colour per run, its mean solid and its max dashed
        lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
        assert [ln.get_linestyle() for ln in lines] == ["-", "--", "-", "--"]
        assert lines[0].get_color() == lines[1].get_color() != lines[2].get_color()
        assert ax.get_xlabel() == "step k" and ax.get_ylabel().endswith("[d]")
        # the clearance has its own axis with a zero line
        top = figs["clearance"].axes[0]
        assert any(np.all(np.asarray(ln.get_ydata()) == 0) for ln in top.get_lines())
        assert figs["fig9_trajectories_zoom"].axes[-1].get_xlabel() == "x [d]"
        # the caption: what the runs share
        assert "scenario 'small', 36 robots, 150 steps, detect contacts" in \
            fe.legends[0].get_title().get_text()
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_robots_inside_an_obstacle_are_marked(two_runs):
    import matplotlib.pyplot as plt

    a, e = two_runs
    assert a.penetration().centres_inside == 0 < e.penetration().centres_inside
    figs = figures(two_runs)
    try:
        ax_a, ax_e = figs["fig9_trajectories_zoom"].axes
        assert "inside an obstacle" not in ax_a.get_title()
        n = int((np.hypot(e.positions[..., 0] - 6.0, e.positions[..., 1] - 0.4) < 1.0).sum())
        assert ax_e.get_title().replace("\n", " ").endswith(
            f"{n} recorded positions inside an obstacle (red)")
        crosses = [ln for ln in ax_e.get_lines() if ln.get_marker() == "x"]
        assert len(crosses) == 1 and len(crosses[0].get_xdata()) == n
        # the obstacle is an outline over the paths, its fill translucent
        (disk,) = ax_e.patches
        assert disk.get_zorder() > ax_e.collections[0].get_zorder()
        assert disk.get_facecolor()[3] < 0.5 and disk.get_edgecolor()[3] == 1
    finally:
        for fig in figs.values():
            plt.close(fig)


@pytest.mark.integration  # every format and option of colswarm plot, end to end (7 s)
def test_plot_options_formats_and_errors(two_runs, tmp_path, capsys):
    dirs = [write_run(r, tmp_path / f"r{i}") for i, r in enumerate(two_runs)]
    args = ["plot", *map(str, dirs), "-o", str(tmp_path / "f")]
    assert main(args + ["--format", "svg", "--labels", "A,B", "--overlay", "--paper-titles",
                        "--window", "0,12,-4,4"]) == 0
    svg = (tmp_path / "f" / "fig9_trajectories_zoom.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and ">A<" not in svg  # text is drawn as paths
    assert main(args + ["--format", "pdf", "--dpi", "50"]) == 0
    assert (tmp_path / "f" / "clearance.pdf").read_bytes().startswith(b"%PDF")
    assert main(args + ["--dpi", "50"]) == 0
    from tests.viz.test_render import read_png

    assert read_png(tmp_path / "f" / "clearance.png").shape[1] == 175  # 3.5 in x 50 dpi
    capsys.readouterr()
    for bad, msg in ((["--window", "1,2,3"], "--window 1,2,3: four numbers"),
                     (["--window", "5,1,0,1"], "--window 5,1,0,1: needs finite XMIN < XMAX"),
                     (["--labels", "A"], "--labels: 1 labels for 2 runs"),
                     (["--dpi", "5"], "--dpi 5: an integer from 20 to 2400")):
        assert main(args + bad) == 2, bad
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err


def test_fig9_matches_the_reference_image(two_runs, tmp_path):
    """Compared with matplotlib's own image comparison (RMS of the pixel
    differences).  The reference was looked at (REFERENCE); a filled, opaque
    obstacle (the old drawing, hiding the paths) differs by far more than the
    tolerance, which is checked too."""
    from matplotlib.patches import Circle
    from matplotlib.testing.compare import compare_images

    from colswarm.viz import plots

    out = plot_runs(two_runs, tmp_path / "now", PlotOptions(dpi=60))
    new = tmp_path / "now" / "fig9_trajectories_zoom.png"
    assert new in out
    assert compare_images(str(REFERENCE), str(new), tol=3) is None

    def filled(ax, r):
        for o in r.scenario.obstacles:
            ax.add_patch(Circle((o.x, o.y), o.radius, color="0.55", zorder=4))

    old = plots._obstacles
    plots._obstacles = filled
    try:
        plot_runs(two_runs, tmp_path / "filled", PlotOptions(dpi=60))
    finally:
        plots._obstacles = old
    assert compare_images(str(REFERENCE), str(tmp_path / "filled" / "fig9_trajectories_zoom.png"),
                          tol=3) is not None


def test_coinciding_curves_share_one_legend_entry_saying_what_they_share():
    from colswarm.viz.plots import _joined_labels

    labels = ["(a) conventional, formation.jitter = 0, xg = 400",
              "(e) proposed 1 + 2, formation.jitter = 0, xg =\n400"]  # as wrapped
    assert _joined_labels(labels) == ("(a) conventional; (e) proposed 1 + 2 (each "
                                      "formation.jitter = 0, xg = 400)")
    assert _joined_labels(["(a) x, xg = 1", "(b) y, xg = 2"]) == "(a) x, xg = 1; (b) y, xg = 2"


def test_a_run_that_stopped_early_is_labelled_by_why_not_by_its_steps():
    from colswarm import Simulation
    from colswarm.viz.plots import run_labels
    from tests.helpers import small_scenario

    a = Simulation(small_scenario(run={"steps": 6})).run(progress=False)
    b = Simulation(small_scenario(run={"steps": 6}), pattern="e").run(progress=False)
    b.status, b.steps_done = "diverged", 3  # as a run that stopped at step 3
    labels = run_labels([a, b])
    assert "steps" not in labels[0] and labels[1].endswith("diverged at step 3")
    c = Simulation(small_scenario(run={"steps": 4})).run(progress=False)  # asked for fewer
    assert run_labels([a, c])[1].endswith("run.steps = 4")


def test_a_figure_of_an_earlier_plot_that_these_runs_do_not_make_is_removed(tmp_path):
    """The outsider plotted a run with stability records, then one without, into
    one folder: the first's fig11 stayed beside the second's figures."""
    from colswarm import Simulation, write_run
    from colswarm.viz.plots import PlotOptions, plot_runs
    from tests.helpers import small_scenario

    sc = small_scenario(run={"steps": 6})
    with_stab = write_run(Simulation(sc).run(stability_every=2, progress=False), tmp_path / "s")
    without = write_run(Simulation(sc).run(progress=False), tmp_path / "n")
    out, quick = tmp_path / "figs", PlotOptions(dpi=30)
    assert (out / "fig11_spectral_radius.png") in plot_runs([with_stab], out, quick)
    mine = out / "notes.png"
    mine.write_bytes(b"a user's own file")
    made = plot_runs([without], out, quick)
    assert not (out / "fig11_spectral_radius.png").exists()
    assert sorted(p.name for p in out.glob("*.png")) == sorted([p.name for p in made]
                                                               + ["notes.png"])
