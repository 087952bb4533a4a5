"""Paper-scale runs (marked slow: `python -m pytest -m slow`)."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.metrics import COLUMNS
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation
from tests.helpers import ROOT, check_divergence, result_metrics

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
    full scale the run diverges (the step at which it does depends on the last
    bits of the arithmetic: README) and stops there cleanly.  Whatever the
    step: the message names a robot and a term in the documented form, the
    records stop at that step, every recorded step before it was within
    run.max_step, and the numpy reference at the last state gives the robot,
    |u| and term the message names (helpers.check_divergence)."""
    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml")
    r = Simulation(sc, pattern="b").run()
    assert r.status == "diverged", r.message
    assert "robot " in r.message and "largest term" in r.message  # |u| over the bound, finite
    k = check_divergence(r.scenario, r.message, result_metrics(r), r.positions, r.frame_steps)
    assert 0 < k < sc.run.steps and r.steps_done == k and len(r.metrics) == k + 1
    assert np.isfinite(r.metrics[:, COLUMNS.index("step_max")]).all()
    assert r.positions.shape[1:] == (10000, 2)
    # the frames up to it are the usual schedule (every record_every-th step) plus the last
    every = sc.run.record_every
    assert r.frame_steps.tolist() == sorted(set(range(0, k + 1, every)) | {k})
