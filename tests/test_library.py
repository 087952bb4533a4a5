"""The scenario library beyond the paper (forest, crossing, trajectory_noisy):
each loads, shows what its header says, and runs reduced."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.metrics import COLUMNS
from colswarm.simulate import Simulation
from tests.helpers import ROOT

LIB = ROOT / "scenarios"


def header(path):
    lines = path.read_text().splitlines()
    return [ln for ln in lines[: next(i for i, ln in enumerate(lines) if not ln.startswith("#"))]]


@pytest.mark.parametrize("name", ["forest", "crossing", "trajectory_noisy"])
def test_each_library_file_has_a_header_saying_what_it_shows(name):
    text = " ".join(header(LIB / f"{name}.toml"))
    assert "Beyond the paper" in text and "Shows" in text


def test_forest_places_its_circles_and_the_column_meets_them():
    sc = load_scenario(LIB / "forest.toml")
    assert len(sc.obstacles) == 40 and sc.n_generated == 40 and not sc.moving
    assert sc.obstacles == load_scenario(LIB / "forest.toml").obstacles
    small = sc.with_overrides({"formation.ranks": 8, "formation.files": 8})
    r = Simulation(small, pattern="e").run(steps=150, record_every=10)
    assert r.status == "complete"
    assert r.metrics[:, COLUMNS.index("ever_near")].max() > 0  # the forest was reached


def test_crossing_obstacle_cuts_through_the_column_path():
    sc = load_scenario(LIB / "crossing.toml")
    assert sc.moving and sc.obstacles[0].velocity == (0.0, 0.25)
    po = sc.obstacle_positions([0, 230])[:, 0]
    f = sc.formation
    lo, hi = f.center_y - (f.files - 1) / 2, f.center_y + (f.files - 1) / 2
    assert po[0, 1] < lo < po[1, 1] < hi  # below the column, then inside its band
    small = sc.with_overrides({"formation.ranks": 8, "formation.files": 8})
    r = Simulation(small, pattern="a").run(steps=260, record_every=20)
    assert r.status == "complete"
    assert r.metrics[:, COLUMNS.index("near_obstacle")].max() > 0
    np.testing.assert_array_equal(r.obstacle_positions[-1, 0], [160.0, 140.0 + 0.25 * 260])


def test_noisy_trajectory_is_the_paper_scenario_plus_noise():
    noisy = load_scenario(LIB / "trajectory_noisy.toml")
    paper = load_scenario(LIB / "trajectory.toml")
    assert (noisy.noise.sensing, noisy.noise.actuation, noisy.noise.seed) == (0.05, 0.01, 1)
    a, b = noisy.to_dict(), paper.to_dict()
    for d in (a, b):
        d.pop("name"), d.pop("description"), d.pop("noise", None)
    assert a == b
    small = noisy.resized(10, 10)
    r1 = Simulation(small).run(steps=30)
    r2 = Simulation(small).run(steps=30)
    r0 = Simulation(paper.resized(10, 10)).run(steps=30)
    np.testing.assert_array_equal(r1.positions, r2.positions)
    assert not np.array_equal(r1.positions, r0.positions)
