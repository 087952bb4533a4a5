"""Contact validation in `colswarm tune`: the measures of
colswarm.measures.CONTACT_MEASURES are metrics a study can minimise or bound;
a constraint "inside_edge_robot_steps <= 0" is judged from the robot-steps
inside the obstacle, counted here from every recorded state's positions (not
by the code under test)."""

from __future__ import annotations

import numpy as np

from colswarm import Simulation
from colswarm.config import Scenario
from colswarm.experiments.tune import METRICS, best_trial, load_study
from colswarm.measures import CONTACT_MEASURES
from tests.experiments.test_tune_seeds import _run_inline
from tests.helpers import SMALL_SCENE

# a 6 x 6 grid driven hard (kg = 2) at an obstacle just ahead: with ko = 1 the
# obstacle hardly pushes and robots run into it (detect mode resolves no
# contact); with ko = 20000 none does
BASE = """
[formation]
ranks = 6
files = 6
head_x = 0.0
center_y = 0.0
[control]
pattern = "a"
kg = 2.0
""" + SMALL_SCENE + """
[run]
steps = 30
"""

STUDY = """
name = "safe"
base = "base.toml"
sampler = "grid"
trials = 2
[params]
"obstacles.0.ko" = {choices = [1.0, 20000.0]}
[[objectives]]
metric = "deepest_penetration"
[[constraints]]
name = "never_inside"
metric = "inside_edge_robot_steps"
le = 0
"""


def _inside_robot_steps(ko: float) -> tuple[int, float]:
    """(robot-steps with a robot's disc over the obstacle, deepest overlap) at
    ``ko``, from the positions of every state of a run made with Simulation."""
    import tomllib

    data = tomllib.loads(BASE)
    data["obstacles"][0]["ko"] = ko
    data["run"]["record_every"] = 1
    sc = Scenario.from_dict(data, "direct")
    r = Simulation(sc).run()
    assert len(r.frame_steps) == sc.run.steps + 1  # every state
    o = sc.obstacles[0]
    p = r.positions
    clearance = np.hypot(p[..., 0] - o.x, p[..., 1] - o.y) - o.radius - sc.robot.radius
    return int((clearance < 0).sum()), float(max(0.0, -clearance.min()))


def test_contact_measures_are_tune_metrics():
    assert set(CONTACT_MEASURES) <= set(METRICS)


def test_a_constraint_on_robot_steps_inside_is_judged_from_the_contacts(tmp_path):
    """Catches: the contact measures missing from tune (the study file is
    refused: an unknown metric), a constraint judged on anything but the
    robot-steps inside, an infeasible trial called best."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text(STUDY)
    study = load_study(tmp_path / "study.toml")
    out = tmp_path / "out"
    out.mkdir()
    ostudy = _run_inline(study, out)
    by_ko = {t.params["obstacles.0.ko"]: t for t in ostudy.trials}
    inside, deepest = _inside_robot_steps(1.0)
    assert inside > 0
    soft = by_ko[1.0]
    assert soft.user_attrs["constraint_values"] == [inside]
    assert soft.user_attrs["constraints"] == [inside - 0.0]  # Optuna's violation: > 0
    assert abs(soft.values[0] - deepest) < 1e-9
    assert _inside_robot_steps(20000.0) == (0, 0.0)
    hard = by_ko[20000.0]
    assert hard.user_attrs["constraint_values"] == [0] and hard.values == [0.0]
    assert best_trial(study, ostudy).number == hard.number
    summary = (out / "summary.md").read_text()
    assert "Feasible (every constraint met): 1 of 2 completed trials." in summary
    assert "| constraint never_inside | 0, needs <= 0 (met) |" in summary
