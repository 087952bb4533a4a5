"""The shape scenarios of the library (corridor: walls, polygons: convex
polygons): each header says what it shows, the geometry is what it says, and
each runs reduced to what it shows."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import load_scenario
from colswarm.metrics import COLUMNS
from colswarm.scene import shapes as shp
from colswarm.simulate import Simulation
from tests.helpers import ROOT

from .test_library import header

LIB = ROOT / "scenarios"


@pytest.mark.parametrize("name", ["corridor", "polygons"])
def test_each_shape_file_has_a_header_saying_what_it_shows(name):
    text = " ".join(header(LIB / f"{name}.toml"))
    assert "Beyond the paper" in text and "Shows" in text and "README" in text


def gap(sc, x):
    """The distance between the walls' surfaces (core distance <= R) across the
    corridor at x, on a fine line of y through the corridor's middle."""
    ys = np.linspace(100.0, 300.0, 20001)
    pts = np.stack([np.full_like(ys, x), ys], axis=1)
    s = np.min([shp.offsets_of(o, pts)[1] - o.radius for o in sc.obstacles], axis=0)
    blocked = ys[s <= 0]
    below, above = blocked[blocked < 199.5], blocked[blocked > 199.5]
    assert len(below) and len(above)  # walls on both sides
    return float(above.min() - below.max())


def test_corridor_narrows_and_pattern_a_keeps_the_column_inside():
    sc = load_scenario(LIB / "corridor.toml")
    assert len(sc.obstacles) == 2 and {o.shape for o in sc.obstacles} == {"polyline"}
    assert sc.n_robots == 10_000
    assert gap(sc, 250.0) == pytest.approx(50.0, abs=0.02)
    # in the funnel (slope 8 / 20): the centre lines 83 apart at x = 170, less R / cos
    assert gap(sc, 170.0) == pytest.approx(83.0 - 2 * 0.5 * np.hypot(1.0, 0.4), abs=0.02)
    assert gap(sc, 112.0) > 125.0
    small = sc.with_overrides({"formation.ranks": 10, "formation.files": 70})  # 70 > 50 wide
    r = Simulation(small, pattern="a").run(steps=800, record_every=100)
    assert r.status == "complete", r.message
    p = r.positions[-1]
    assert np.all(p[:, 0] > 215.0)  # all in the straight channel
    # inside it: between the walls' surfaces (y = 174.5 and 224.5), robot radius in
    assert p[:, 1].min() > 174.5 + 0.1 and p[:, 1].max() < 224.5 - 0.1
    assert r.metrics[:, COLUMNS.index("near_obstacle")].max() > 100


def test_polygons_field_is_convex_polygons_and_the_column_meets_them():
    sc = load_scenario(LIB / "polygons.toml")
    assert len(sc.obstacles) == 10 and {o.shape for o in sc.obstacles} == {"polygon"}
    assert sc.moving and [o.moving for o in sc.obstacles].count(True) == 1
    small = sc.with_overrides({"formation.ranks": 8, "formation.files": 8})
    r = Simulation(small, pattern="e").run(steps=600, record_every=50)
    assert r.status == "complete", r.message
    assert r.metrics[:, COLUMNS.index("ever_near")].max() > 0
    assert np.isfinite(r.metrics[:, COLUMNS.index("min_obstacle_clearance")]).all()
    p = r.positions[-1]
    through = p[:, 0] > 200.0
    assert through.sum() >= 16  # the files beside the slab got through the field
    # the rest is held in front of the slab's flat face (x = 159.75, y 190 .. 200), which
    # pushes straight back against the target's pull: a flat face stalls a robot where a
    # circle's would deflect it
    held = p[~through]
    assert len(held) and np.all((held[:, 0] > 150) & (held[:, 0] < 159.75 - 0.1)
                                & (held[:, 1] > 189) & (held[:, 1] < 201))
    assert r.metrics[-1, COLUMNS.index("stagnating")] > 0
