"""[[forest]]: circles placed deterministically at load, validated, recorded as
the generator (not the circles) in the scenario's dict."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm.config import Scenario, ScenarioError
from colswarm.scene.forest import FOREST_TRIES
from colswarm.simulate import Simulation
from tests.helpers import small_scenario

FOREST = {"count": 25, "radius": [0.4, 1.2], "region": [4.0, 40.0, -12.0, 12.0], "min_gap": 0.8,
          "seed": 3, "ko": 450.0, "sigma_o": 1.5}


def forest(**over):
    return small_scenario(forest=[{**FOREST, **over}])


def test_the_circles_are_inside_the_region_apart_and_in_their_radius_range():
    sc = forest()
    explicit, trees = sc.obstacles[:1], sc.obstacles[1:]
    assert len(trees) == 25 and sc.n_generated == 25
    x0, x1, y0, y1 = FOREST["region"]
    for o in trees:
        assert 0.4 <= o.radius <= 1.2 and (o.ko, o.sigma_o) == (450.0, 1.5)
        assert x0 <= o.x - o.radius and o.x + o.radius <= x1
        assert y0 <= o.y - o.radius and o.y + o.radius <= y1
    allc = list(explicit) + list(trees)
    for i, a in enumerate(allc):
        for b in allc[i + 1:]:
            assert math.hypot(a.x - b.x, a.y - b.y) >= a.radius + b.radius + 0.8 - 1e-12
    radii = np.array([o.radius for o in trees])
    assert radii.std() > 0.1  # drawn, not one value


def test_placement_is_deterministic_per_seed_and_round_trips():
    a, b, c = forest(), forest(), forest(seed=4)
    assert a.obstacles == b.obstacles and a.obstacles != c.obstacles
    d = a.to_dict()
    assert len(d["obstacles"]) == 1 and d["forest"] == [FOREST]
    assert Scenario.from_dict(d) == a
    # an override of the shared gain reaches every circle, the explicit one keeps its own
    e = a.with_overrides({"forest.0.ko": 100.0})
    assert [o.ko for o in e.obstacles] == [450.0] + [100.0] * 25
    assert [(o.x, o.y) for o in e.obstacles] == [(o.x, o.y) for o in a.obstacles]


@pytest.mark.parametrize("over, field, rule", [
    ({"count": 4000}, "forest.0.count", "need at least"),
    ({"count": 150}, "forest.0.count", f"in {FOREST_TRIES} random tries"),
    ({"radius": [1.5, 1.0]}, "forest.0.radius", "lo <= hi"),
    ({"radius": [1.0]}, "forest.0.radius", "an array of 2"),
    ({"radius": [0.0, 1.0]}, "forest.0.radius[0]", "> 0"),
    ({"region": [5.0, 4.0, 0.0, 9.0]}, "forest.0.region", "xmin < xmax"),
    ({"region": [0.0, 2.0, 0.0, 9.0]}, "forest.0.region", "does not fit"),
    ({"region": [0.0, 9.0, 0.0, float("inf")]}, "forest.0.region[3]", "finite"),
    ({"min_gap": -1.0}, "forest.0.min_gap", ">= 0"),
    ({"count": 0}, "forest.0.count", ">= 1"),
    ({"seed": 1.0}, "forest.0.seed", "integer"),
    ({"bogus": 1}, "forest.0.bogus", "unknown key"),
])
def test_impossible_or_bad_forests_are_one_line_naming_the_field(over, field, rule):
    with pytest.raises(ScenarioError) as e:
        forest(**over)
    msg = str(e.value)
    assert f"{field}:" in msg and rule in msg and "\n" not in msg


def test_missing_keys_and_a_degenerate_gain_name_the_forest():
    data = {**FOREST}
    del data["ko"]
    with pytest.raises(ScenarioError, match=r"forest\.0\.ko: missing"):
        small_scenario(forest=[data])
    sc = forest(sigma_o=0.01)
    with pytest.raises(ScenarioError, match=r"^forest\.0\.sigma_o \(its circle \d+\): with the "
                                            "elliptic"):
        sc.check_model("e")


def test_a_forest_run_feels_its_circles():
    sc = forest(region=[3.0, 12.0, -4.0, 4.0], count=6, min_gap=0.5)
    sim = Simulation(sc)
    st = sim.state
    for _ in range(30):
        st = sim.step()
    assert st.metrics["near_obstacle"] > 0 and np.abs(st.uo).max() > 0
    assert sim.controller.po.shape == (7, 2)
    with pytest.raises(ScenarioError, match="fixed once the world is built"):
        sim.set("forest.0.seed", 9)
    sim.set("forest.0.ko", 900.0)
    sim.close()
