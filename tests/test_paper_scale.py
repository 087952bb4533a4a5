"""Paper-scale runs (marked slow: `python -m pytest -m slow`)."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation

from .conftest import ROOT

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_convergence_fig7_vg_falls_to_its_minimum(pattern):
    """Fig. 7: with no obstacles and per-rank targets, Vg decreases to its
    minimum (0) for every pattern."""
    sc = load_scenario(ROOT / "scenarios" / "convergence.toml")
    r = Simulation(sc, pattern=pattern).run()
    assert r.status == "complete", r.message
    vg = r.column("Vg")
    assert vg[-1] < 1e-2 * vg[0]
    assert np.all(np.diff(vg) <= 1e-9 * vg[0])  # never increases


@pytest.mark.parametrize("pattern", [p for p in PATTERNS if p != "b"])
def test_trajectory_experiment_runs_at_full_scale(pattern):
    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml")
    r = Simulation(sc, pattern=pattern).run()
    assert r.status == "complete", r.message
    assert r.positions.shape == (751, 10000, 2) and np.isfinite(r.positions).all()
    # the swarm met the obstacles
    assert r.column("min_obstacle_clearance").min() < 1.0


def test_pattern_b_diverges_at_full_scale_and_keeps_its_records():
    """(b)'s weight d / |p_i - p_j| grows without bound as robots close in: at
    full scale its formation term blows up at step 101 (media/REPORT.md), and
    the run stops there with the records up to that step."""
    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml")
    r = Simulation(sc, pattern="b").run()
    assert r.status == "diverged"
    assert r.message.startswith("diverged at step 101: robot ") and "largest term uf" in r.message
    assert r.steps_done == 101 and len(r.metrics) == 102
    assert np.isfinite(r.positions).all() and r.frame_steps[-1] == 101
