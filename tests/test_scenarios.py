"""Every scenario file loads, holds the paper's parameters, and runs a few
steps at a reduced size (like VMAS's smoke test over every scenario)."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation

from .conftest import SCENARIOS


def test_the_papers_experiments_are_all_there():
    names = {p.stem for p in SCENARIOS}
    assert {"trajectory", "stability", "convergence"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_scenario_runs_reduced(path, pattern):
    sc = load_scenario(path).resized(6, 5)
    r = Simulation(sc, pattern=pattern).run(steps=5)
    assert r.status == "complete", r.message
    assert r.positions.shape[1:] == (30, 2) and np.isfinite(r.positions).all()


def test_table1_parameters():
    tr = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("trajectory")])
    assert tr.n_robots == 10000 and len(tr.obstacles) == 3
    assert [(o.x, o.y, o.radius, o.ko, o.sigma_o) for o in tr.obstacles] == [
        (105, 179, 0.75, 450, 1.5), (115, 220, 1.25, 2000, 1.5), (140, 190, 2.5, 6000, 2.75)]
    c = tr.control
    assert (c.sigma, c.rho, c.D, c.kg, c.kc, c.kx, c.ky, c.cs) == (0.8, 50, 10, 0.05, 5, 0.05,
                                                                   0.05, 1.5)
    st = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("stability")])
    assert st.n_robots == 2500 and [(o.x, o.y, o.radius, o.ko) for o in st.obstacles] == [
        (140, 190, 2.5, 6000)]
    cv = load_scenario(SCENARIOS[[p.stem for p in SCENARIOS].index("convergence")])
    assert cv.target.mode == "per_rank" and not cv.obstacles
