"""Making figures never changes the caller's matplotlib state: its backend (a
notebook's inline one), its rcParams, its open figures.  (figures() used to
call matplotlib.use("Agg"), after which a notebook showed no figure.)"""

from __future__ import annotations

import numpy as np

from colswarm import Simulation
from tests.helpers import small_scenario


def test_figures_leave_the_backend_rcparams_and_open_figures_alone(tmp_path):
    import matplotlib
    import matplotlib.pyplot as plt

    from colswarm.experiments.sweep import _summary_plot
    from colswarm.viz.plots import PlotOptions, figures, plot_runs

    old = matplotlib.get_backend()
    try:
        matplotlib.use("svg")  # the caller's (a notebook's would be inline)
        mine = plt.figure()
        rc = dict(matplotlib.rcParams)
        sc = small_scenario(run={"steps": 20, "record_every": 5})
        runs = [Simulation(sc, pattern=p).run() for p in "ae"]
        figs = figures(runs)
        assert figs and all(f.canvas.get_renderer() is not None for f in figs.values())
        plot_runs(runs, tmp_path / "figs", PlotOptions())
        assert (tmp_path / "figs" / "fig7_vg.png").is_file()
        _summary_plot(tmp_path, [{"case": "a", "x": 1.0, "m": 2.0, "status": "complete"},
                                 {"case": "b", "x": 2.0, "m": 1.0, "status": "complete"}],
                      ["x"], "m")
        assert (tmp_path / "summary.png").is_file()
        assert matplotlib.get_backend() == "svg"
        assert plt.get_fignums() == [mine.number]
        assert dict(matplotlib.rcParams) == rc
        png = np.frombuffer(figs["fig7_vg"].canvas.buffer_rgba(), dtype=np.uint8)
        assert png.size > 0
    finally:
        plt.close("all")
        matplotlib.use(old)


def test_a_video_frame_leaves_the_callers_environment_alone(tmp_path):
    """Drawing a frame once set SDL_VIDEODRIVER, SDL_AUDIODRIVER and
    PYGAME_HIDE_SUPPORT_PROMPT in the caller's os.environ (a later pygame window
    of the caller's would have opened on the dummy driver)."""
    import os

    from colswarm import Simulation
    from tests.helpers import small_scenario

    keys = ("SDL_VIDEODRIVER", "SDL_AUDIODRIVER", "PYGAME_HIDE_SUPPORT_PROMPT")
    before = {k: os.environ.get(k) for k in keys}
    r = Simulation(small_scenario(run={"steps": 4})).run(progress=False)
    frame = r.show(size=(320, 176))
    assert frame.png()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {k: os.environ.get(k) for k in keys} == before
