"""`seeds = K` in a study: each run of a trial is made with K noise seeds and
every objective and constraint is the mean over them (with its std and n in
trials.csv and summary.md); the means are checked against runs of the same
scenarios made here with colswarm's Simulation, not with the tuner.  K = 1
leaves a study's fingerprint as it was; bad values are one-line errors."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from colswarm import Simulation
from colswarm.cli import main
from colswarm.config import Scenario
from colswarm.experiments.tune import Tuner, _sampler, load_study, run_trial_run, write_outputs
from tests.helpers import SMALL_SCENE

# a 4 x 4 grid with actuation noise before an obstacle (its clearance and the
# formation error both change with the noise seed)
BASE = """
[formation]
ranks = 4
files = 4
head_x = 0.0
center_y = 0.0
""" + SMALL_SCENE + """
[noise]
actuation = 0.05
seed = 3
[run]
steps = 12
"""

STUDY = """
name = "noisy"
base = "base.toml"
patterns = ["a"]
sampler = "random"
trials = 2
seed = 1
{seeds}
[params]
"control.kg" = {{low = 0.02, high = 0.2}}
[[objectives]]
metric = "formation_error_mean_end"
[[constraints]]
name = "clear"
metric = "min_obstacle_clearance"
ge = -100.0
"""


def _write(tmp_path: Path, seeds: str, base: str = BASE) -> Path:
    (tmp_path / "base.toml").write_text(base)
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(seeds=seeds))
    return path


def _run_inline(study, out: Path):
    """The study's trials through the Tuner, each run made in this process
    (no Dask) and the Optuna study in memory (SQLite's set-up takes seconds):
    the tuner's own ask/tell and averaging."""
    import optuna

    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        ostudy = optuna.create_study(directions=study.directions, sampler=_sampler(study, 0))
    finally:
        optuna.logging.set_verbosity(quiet)
    tuner = Tuner(study, out, ostudy, progress=False)
    queue: list = []
    for _ in range(study.trials):
        tuner.start(lambda number, u, args: queue.append((number, u, args)))
        while queue:
            number, u, args = queue.pop(0)
            tuner.on_result(number, u, run_trial_run(*args),
                            lambda number, u, args: queue.append((number, u, args)))
    write_outputs(study, ostudy, out, figures=False)
    return ostudy


def _direct(kg: float, noise_seed: int, steps: int | None = None) -> tuple[float, float]:
    """(formation error mean at the end, smallest obstacle clearance) of the base
    scenario at ``kg`` with ``noise_seed`` (``steps`` of it), by Simulation directly."""
    import tomllib

    data = tomllib.loads(BASE)
    data["control"] = {"kg": kg, "pattern": "a"}
    data["noise"]["seed"] = noise_seed
    r = Simulation(Scenario.from_dict(data, "direct")).run(steps=steps)
    return (float(r.metrics["formation_error_mean"][-1]),
            float(np.nanmin(r.metrics["min_obstacle_clearance"])))


def test_seeds_average_objectives_and_constraints_over_the_noise_seeds(tmp_path):
    """Catches: the seeds not reaching the runs (the two seeds' runs would be
    one), an objective of one seed instead of the mean, a constraint judged on
    one seed, no std / n in trials.csv and summary.md.  (Before seeds existed
    the study file's `seeds` was an unknown key.)"""
    study = load_study(_write(tmp_path, "seeds = 2"))
    assert study.seeds == 2
    out = tmp_path / "out"
    out.mkdir()
    ostudy = _run_inline(study, out)
    trials = ostudy.trials
    assert len(trials) == 2 and all(t.state.name == "COMPLETE" for t in trials)
    rows = list(csv.DictReader((out / "trials.csv").open()))
    for t, row in zip(trials, rows):
        kg = t.params["control.kg"]
        (e3, c3), (e4, c4) = _direct(kg, 3), _direct(kg, 4)
        assert e3 != e4 and c3 != c4  # the seed matters in this scene
        assert t.values[0] == pytest.approx((e3 + e4) / 2, rel=1e-12)
        assert float(row["formation_error_mean_end"]) == pytest.approx((e3 + e4) / 2, rel=1e-12)
        assert float(row["formation_error_mean_end:std"]) == pytest.approx(
            abs(e3 - e4) / np.sqrt(2), rel=1e-9)
        assert row["formation_error_mean_end:n"] == "2"
        assert float(row["constraint:clear"]) == pytest.approx((c3 + c4) / 2, rel=1e-12)
        assert t.user_attrs["constraints"][0] == pytest.approx(-100.0 - (c3 + c4) / 2)
        assert row["runs"] == f"trials/{t.number}/a.seed0;trials/{t.number}/a.seed1"
        for j in (0, 1):
            assert (out / "trials" / str(t.number) / f"a.seed{j}" / "metrics.csv").is_file()
    summary = (out / "summary.md").read_text()
    assert "with 2 seeds" in summary and "2 seeds)" in summary


def test_one_seed_keeps_the_fingerprint_and_the_runs(tmp_path):
    """seeds = 1 (given or not) is the study it was: the same fingerprint, one
    run per trial in its own folder; seeds = 2 is another study."""
    plain = load_study(_write(tmp_path, ""))
    one = load_study(_write(tmp_path, "seeds = 1"))
    two = load_study(_write(tmp_path, "seeds = 2"))
    assert plain.fingerprint == one.fingerprint != two.fingerprint
    units = plain.trial_units({"control.kg": 0.1}, 0)
    assert [(i, j) for i, j, _ in units] == [(0, None)] and plain.unit_name(0, None) == "a"
    assert [(j, sc.noise.seed) for _, j, sc in two.trial_units({"control.kg": 0.1}, 0)] == [
        (0, 3), (1, 4)]


@pytest.mark.parametrize("seeds, base, field", [
    ("seeds = 0", BASE, "seeds: must be"),
    ("seeds = 1.5", BASE, "seeds: must be"),
    ('seeds = "2"', BASE, "seeds: must be"),
    ("seeds = 2", BASE.replace("actuation = 0.05", "actuation = 0.0"),
     "seeds: 2 seeds of runs without noise"),
    ("seeds = 1001", BASE, "seeds:"),
])
def test_bad_seeds_are_one_line_errors(tmp_path, capsys, seeds, base, field):
    path = _write(tmp_path, seeds, base)
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.dask
def test_a_seeded_study_continues_where_it_stopped(tmp_path):
    """run_tune with seeds = 2, then the same study with one more trial: the
    database is continued (the same fingerprint), the earlier trials' runs are
    neither rerun nor rewritten, the new trial has both seeds' folders."""
    from distributed import LocalCluster

    from colswarm.experiments.tune import run_tune

    path = _write(tmp_path, "seeds = 2")
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, processes=False, dashboard_address=":0",
                      silence_logs=40) as cluster:
        first = run_tune(path, out, trials=2, scheduler=cluster.scheduler_address,
                         progress=False)
        stamps = {p: p.stat().st_mtime_ns for p in (out / "trials").glob("*/*/metrics.csv")}
        again = run_tune(path, out, trials=3, scheduler=cluster.scheduler_address,
                         progress=False)
    assert first["finished"] == 2 and first["states"] == {"complete": 2}
    assert again["finished_before"] == 2 and again["ran"] == 1 and again["finished"] == 3
    assert len(stamps) == 4
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert sorted(p.name for p in (out / "trials" / "2").iterdir()) == ["a.seed0", "a.seed1"]
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert [r["formation_error_mean_end:n"] for r in rows] == ["2", "2", "2"]


def test_the_summary_says_which_trials_the_seeds_do_not_tell_apart(tmp_path):
    """With seeds, the best trial's first objective is compared with the other
    feasible trials' within two standard errors of the difference (std / sqrt(n)
    of each, over the seeds): 1.05 +- 0.05 is not told apart from 1.0 +- 0.05,
    2.0 is; without seeds there is no such line."""
    import optuna
    from optuna.trial import create_trial

    from colswarm.experiments.tune import STATUS, best_trial, summary_md

    study = load_study(_write(tmp_path, "seeds = 4"))
    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        ostudy = optuna.create_study(directions=study.directions)
    finally:
        optuna.logging.set_verbosity(quiet)
    dist = {"control.kg": study.params[0].distribution()}
    for kg, value, viol in ((0.1, 1.0, -1.0), (0.15, 1.05, -1.0), (0.2, 2.0, -1.0),
                            (0.05, 0.5, 1.0)):  # the last is better but infeasible
        ostudy.add_trial(create_trial(
            values=[value], params={"control.kg": kg}, distributions=dist,
            user_attrs={STATUS: "complete", "constraints": [viol],
                        "spread": {"objectives": [[0.1, 4]], "constraints": [[0.0, 4]]}}))
    best = best_trial(study, ostudy)
    assert best.values == [1.0]
    text = summary_md(study, ostudy, best, [], [])
    assert ("1 of the 2 other feasible trials have a formation_error_mean_end within two "
            "standard errors of the best's (over 4 seeds; e.g. trial 1, 1.05)") in text
    assert "| formation_error_mean_end | 1 (std 0.1, 4 seeds) |" in text
    plain = load_study(_write(tmp_path, ""))
    assert "standard errors" not in summary_md(plain, ostudy, best, [], [])


def test_a_measure_is_taken_per_seed_then_averaged():
    """reduce and target losses apply to each seed's runs, then the mean over
    the seeds; a measure over runs the seeds do not change is their one value
    (n = 1); a seed without a value leaves the measure without one."""
    from colswarm.experiments.tune import Measure

    per_seed = [{"x": {"m": 1.0}, "y": {"m": 5.0}}, {"x": {"m": 7.0}, "y": {"m": 5.0}},
                {"x": {"m": 4.0}, "y": {"m": 5.0}}]
    worst = Measure("w", "m", ("x", "y"), "max")
    mean, std, n = worst.over_seeds(per_seed, {"x"})
    assert (mean, n) == (pytest.approx((5.0 + 7.0 + 5.0) / 3), 3)
    assert std == pytest.approx(np.std([5.0, 7.0, 5.0], ddof=1))
    assert Measure("y", "m", ("y",)).over_seeds(per_seed, {"x"}) == (5.0, None, 1)
    fit = Measure("f", "m", ("x",), target={"x": 2.0}, loss="abs")
    assert fit.over_seeds(per_seed, {"x"})[0] == pytest.approx((1.0 + 5.0 + 2.0) / 3)
    per_seed[1]["x"] = {}
    assert worst.over_seeds(per_seed, {"x"}) == (None, None, 0)


def test_tune_noisy_example_validates():
    """scenarios/tune_noisy.toml, the worked example of seeds and contact
    measures: 3 seeds of trajectory_noisy's noise (noise.seed 1, 2, 3), two
    objectives, the formation at the large obstacle."""
    from tests.helpers import ROOT

    study = load_study(ROOT / "scenarios" / "tune_noisy.toml")
    assert study.seeds == 3 and [o.metric for o in study.objectives] == [
        "inside_edge_robot_steps", "formation_error_mean_end"]
    units = study.trial_units({p.name: p.low for p in study.params}, 0)
    assert [(j, sc.noise.seed) for _, j, sc in units] == [(0, 1), (1, 2), (2, 3)]
    sc = units[0][2]
    assert sc.n_robots == 144 and sc.obstacles[2].x == 140.0
    assert sc.formation.center_y - 5.5 < sc.obstacles[2].y < sc.formation.center_y + 5.5


def test_a_pruner_sees_the_mean_over_the_seeds(tmp_path):
    """At a stage the first objective reported to the pruner is the mean over
    the seeds of the records so far (a stage at step 5 holds the states to 4,
    as test_tune's staged runs show), not one seed's."""
    path = _write(tmp_path, "seeds = 2")
    path.write_text(path.read_text().replace(
        "[[constraints]]", '[pruner]\nkind = "median"\nstages = [5]\n[[constraints]]'))
    study = load_study(path)
    out = tmp_path / "out"
    out.mkdir()
    for t in _run_inline(study, out).trials:
        kg = t.params["control.kg"]
        want = [_direct(kg, seed, steps=4)[0] for seed in (3, 4)]
        assert want[0] != want[1]
        assert t.intermediate_values[5] == pytest.approx(np.mean(want), rel=1e-12)
