"""`colswarm tune`: a tiny study finds an optimum known in closed form; a study
killed with -9 is completed by the same command to the exact count with no
trial run twice and an intact database; a diverging trial is recorded and the
study goes on; runs stopped at pruning stages give the records of uninterrupted
runs; bad study files are one-line errors (exit 2) that create nothing;
best.toml is a scenario `colswarm run` runs; the example study in scenarios/."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from colswarm.cli import main
from colswarm.config import Scenario, ScenarioError, load_scenario
from colswarm.experiments.tune import finished, load_study, run_trial_run, run_tune
from colswarm.records import run_key
from tests.helpers import ROOT, small_scenario

# No obstacles, targets per rank (xg - a d) and a robot-robot Gaussian so narrow
# (sigma_c = 0.01: cutoff 0.53 < d) that no pair is within it: every robot then
# moves by u = -2 alpha kg (x - xg_i) with x - xg_i the same for all, so the
# formation is kept exactly and the head rank's mean x after K steps is
#   head_x_end(kg) = XG - XG (1 - 2 alpha kg)^K          (head_x = 0)
BASE = """
[formation]
ranks = 10
files = 10
head_x = 0.0
center_y = 0.0
[control]
sigma_c = 0.01
[target]
mode = "per_rank"
xg = 60.0
[run]
steps = {steps}
"""
XG, ALPHA, K = 60.0, 0.01, 20


def head_x_end(kg: float, steps: int = K) -> float:
    return XG - XG * (1 - 2 * ALPHA * kg) ** steps


KG_OPT = 2.0
TARGET = head_x_end(KG_OPT)


def write(tmp_path, study: str, steps: int = K):
    (tmp_path / "base.toml").write_text(BASE.format(steps=steps))
    path = tmp_path / "study.toml"
    path.write_text(study)
    return path


FIT = f"""
name = "fit"
base = "base.toml"
seed = 3
trials = 24
sampler = {{kind = "tpe", n_startup_trials = 6}}
[params]
"control.kg" = {{low = 0.0, high = 5.0}}
[[objectives]]
metric = "head_x_end"
target = {TARGET!r}
loss = "abs"
"""


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """Two single-threaded worker processes behind a TCP scheduler, shared by the
    tests that do not start their own cluster."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                      dashboard_address=None, silence_logs=40) as c:
        yield c.scheduler_address


def trials_db(out):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}")
    (name,) = [s.study_name for s in storage.get_all_studies()]
    return optuna.load_study(study_name=name, storage=storage)


@pytest.mark.dask
def test_tiny_study_finds_the_closed_form_optimum_and_best_toml_runs(tmp_path, scheduler,
                                                                     capsys):
    """Catches: parameters not reaching the run (the value of each trial must be
    the closed form at its kg), values not told to the sampler (no convergence),
    a best.toml that is not the best trial's scenario, or one `run` refuses."""
    import matplotlib

    path = write(tmp_path, FIT)
    out = tmp_path / "out"
    def style():  # the rc settings but the backend (write_figures selects Agg)
        return {k: v for k, v in matplotlib.rcParams.items() if not k.startswith("backend")}

    before = style()
    assert main(["tune", str(path), "--out", str(out), "--scheduler", scheduler, "--quiet"]) == 0
    assert "24 of 24 trials finished (24 complete)" in capsys.readouterr().out
    # optuna's figures set the ggplot style: it must not leak into later figures
    assert style() == before
    study = trials_db(out)
    for t in study.trials:
        assert t.user_attrs["metrics"]["e"]["head_x_end"] == pytest.approx(
            head_x_end(t.params["control.kg"]), abs=1e-9)
        assert t.values[0] == pytest.approx(abs(head_x_end(t.params["control.kg"]) - TARGET),
                                            abs=1e-9)
    best = min(study.trials, key=lambda t: t.values[0])
    assert abs(best.params["control.kg"] - KG_OPT) < 0.15  # 3 % of the range
    # best.toml: the best trial's scenario, by content key, and `colswarm run` runs it
    sc = load_scenario(out / "best.toml")
    assert sc.control.kg == best.params["control.kg"]
    man = json.loads((out / "trials" / str(best.number) / "e" / "manifest.json").read_text())
    assert run_key(sc) == man["run_key"]
    assert main(["run", str(out / "best.toml"), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert (tmp_path / "b" / "metrics.csv").read_bytes() == (
        out / "trials" / str(best.number) / "e" / "metrics.csv").read_bytes()
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 25 and rows[0].startswith("number,state,status,head_x_end")
    assert (out / "figures" / "history.png").stat().st_size > 1000
    assert (out / "figures" / "slice.png").is_file()
    summary = (out / "summary.md").read_text()
    assert f"## Best: trial {best.number}" in summary and "importances.png not drawn" in summary


def in_flight(out) -> int:
    """Trials the database says are running (read while the study writes it)."""
    con = sqlite3.connect(f"file:{out / 'study.db'}?mode=ro", uri=True, timeout=5)
    try:
        return con.execute("SELECT COUNT(*) FROM trials WHERE state = 'RUNNING'").fetchone()[0]
    except sqlite3.Error:
        return 0
    finally:
        con.close()


@pytest.mark.integration
@pytest.mark.dask
@pytest.mark.subprocess
def test_killed_study_is_completed_to_the_exact_count(tmp_path, scheduler):
    """kill -9 with trials in flight, then the same command: the study reaches
    exactly the requested count; trials finished before the kill are kept (not
    rerun: their run folders untouched), the interrupted ones are FAIL and their
    parameters asked again; no duplicate numbers or parameters among the
    completed trials; the database passes SQLite's integrity check."""
    path = write(tmp_path, FIT.replace("trials = 24", "trials = 8").replace(
        'kind = "tpe", n_startup_trials = 6', 'kind = "random"'), steps=500)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "colswarm.cli", "tune", str(path), "--out", str(out),
           "--scheduler", scheduler, "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(cmd, start_new_session=True, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
        if (out / "trials.csv").exists():
            done = (out / "trials.csv").read_text().count(",COMPLETE,")
            if done >= 3 and in_flight(out):
                break
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 3 <= done < 8, "the study finished before it could be killed"
    before = trials_db(out)
    kept = {t.number: (t.params, t.values, t.datetime_complete) for t in before.trials
            if t.state.name == "COMPLETE"}
    running = {t.number: t.params for t in before.trials if t.state.name == "RUNNING"}
    assert running, "no trial was in flight at the kill"
    mtimes = {n: (out / "trials" / str(n) / "e" / "manifest.json").stat().st_mtime_ns
              for n in kept}
    s = run_tune(path, out, scheduler=scheduler, progress=False)
    assert s["finished"] == 8 and s["finished_before"] == len(kept)
    assert sorted(s["interrupted_reasked"]) == sorted(running)
    study = trials_db(out)
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert len(complete) == 8 == len(finished(study))
    for n, (params, values, when) in kept.items():
        t = study.trials[n]
        assert (t.params, t.values, t.datetime_complete) == (params, values, when)
        assert (out / "trials" / str(n) / "e" / "manifest.json").stat().st_mtime_ns == mtimes[n]
    numbers = [t.number for t in study.trials]
    assert len(set(numbers)) == len(numbers)
    kgs = [t.params["control.kg"] for t in complete]
    assert len(set(kgs)) == len(kgs)
    for n, params in running.items():
        assert study.trials[n].state.name == "FAIL"
        assert study.trials[n].user_attrs["colswarm_status"] == "interrupted"
        # asked again, and completed; a trial killed between Optuna's ask and its
        # first suggestion has no parameters to ask again (tune.recover skips it)
        if "control.kg" in params:
            assert params["control.kg"] in kgs
    con = sqlite3.connect(out / "study.db")
    assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    con.close()
    # once more: nothing to do, nothing rerun, the count is not exceeded
    again = run_tune(path, out, scheduler=scheduler, progress=False)
    assert again["ran"] == 0 and again["finished"] == 8
    assert len(trials_db(out).trials) == len(study.trials)


DIVERGE = """
name = "diverge"
base = "base.toml"
sampler = "grid"
trials = 3
{penalty}
[params]
"control.kg" = {{choices = [0.1, 1000.0, 2.0]}}
[[objectives]]
metric = "head_x_end"
direction = "maximize"
[[constraints]]
metric = "min_robot_distance"
ge = 0.5
"""


@pytest.mark.parametrize("penalty", ["", "penalty = [-1e9]"])
@pytest.mark.dask
def test_diverging_trial_is_recorded_and_the_study_goes_on(tmp_path, scheduler, penalty):
    """kg = 1000 makes |u| = 2 alpha kg XG = 1200 > run.max_step at step 0: that
    trial is recorded as diverged (FAIL, or COMPLETE with the penalty), with the
    run's message, and the other two grid points still run; the best trial is
    the largest head_x_end among the runs that completed (kg = 2)."""
    path = write(tmp_path, DIVERGE.format(penalty=penalty))
    out = tmp_path / "out"
    s = run_tune(path, out, scheduler=scheduler, progress=False)
    assert s["finished"] == 3 and s["states"] == {"complete": 2, "diverged": 1}
    study = trials_db(out)
    (bad,) = [t for t in study.trials if t.params["control.kg"] == 1000.0]
    assert bad.state.name == ("COMPLETE" if penalty else "FAIL")
    assert bad.user_attrs["colswarm_status"] == "diverged"
    assert "diverged at step 0" in bad.user_attrs["reason"]
    assert "exceeds run.max_step" in bad.user_attrs["reason"]
    if penalty:
        assert bad.values == [-1e9]
    best = study.trials[s["best"]]
    assert best.params["control.kg"] == 2.0
    assert best.user_attrs["constraints"][0] == pytest.approx(0.5 - 1.0, abs=1e-9)
    assert "## Failed or diverged trials" in (out / "summary.md").read_text()
    assert load_scenario(out / "best.toml").control.kg == 2.0


@pytest.mark.dask
def test_infeasible_trials_are_not_best(tmp_path, scheduler):
    """With a constraint that only one grid point meets (head_x_end <= 10), that
    one is best although the other has the better objective (the larger
    head_x_end)."""
    path = write(tmp_path, DIVERGE.format(penalty="").replace(
        "[0.1, 1000.0, 2.0]", "[0.1, 2.0]").replace("trials = 3", "trials = 2").replace(
        'metric = "min_robot_distance"\nge = 0.5', 'name = "slow"\nmetric = "head_x_end"\nle = 10.0'))
    out = tmp_path / "out"
    s = run_tune(path, out, scheduler=scheduler, progress=False)
    best = trials_db(out).trials[s["best"]]
    # kg = 2 reaches head_x_end 33.5 > 10 (infeasible); kg = 0.1 reaches 2.4
    assert best.params["control.kg"] == 0.1


def test_staged_runs_equal_uninterrupted_runs(tmp_path):
    """A run stopped at pruning stages (its state kept as checkpoint.npz) and
    continued gives the records of a run made in one go, bit for bit (detect
    mode), stability included; the stage measures are those of the steps run."""
    sc = small_scenario(run={"steps": 30})
    a, b = tmp_path / "a", tmp_path / "b"
    r1 = run_trial_run(sc.to_dict(), str(a), 3, 7)
    assert not r1["ended"] and r1["k"] == 7 and r1["measures"]["steps_done"] == 6
    r2 = run_trial_run(sc.to_dict(), str(a), 3, 19)
    assert not r2["ended"] and r2["k"] == 19
    r3 = run_trial_run(sc.to_dict(), str(a), 3, None)
    ref = run_trial_run(sc.to_dict(), str(b), 3, None)
    assert r3["ended"] and r3["status"] == "complete" and r3["measures"] == ref["measures"]
    for name in ("metrics.csv", "stability.csv", "trajectory.npz"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert not (a / "checkpoint.npz").exists()
    assert r1["measures"]["max_spectral_radius"] <= r3["measures"]["max_spectral_radius"]


def test_max_scope_trial_runs_give_the_same_maximum(tmp_path):
    """stability_scope = "max": a trial run's max_spectral_radius equals the one
    that solves every step (to 1e-6), from fewer solves, staged runs included
    (the best-so-far travels in the checkpoint); the scopes never share a
    content key, so a study never reads one scope's run as the other's."""
    from colswarm.config import load_scenario
    from colswarm.records import read_run, run_key

    sc = load_scenario(ROOT / "scenarios" / "stability.toml").with_overrides(
        {"formation.ranks": 8, "formation.files": 8, "run.steps": 240}, source="t")
    d = sc.to_dict()
    every = run_trial_run(d, str(tmp_path / "all"), 1, None)
    some = run_trial_run(d, str(tmp_path / "max"), 1, None, "max")
    run_trial_run(d, str(tmp_path / "staged"), 1, 150, "max")
    staged = run_trial_run(d, str(tmp_path / "staged"), 1, None, "max")
    rho = every["measures"]["max_spectral_radius"]
    assert rho > 1.5  # the obstacle was met
    assert some["measures"]["max_spectral_radius"] == pytest.approx(rho, rel=1e-6)
    assert staged["measures"] == some["measures"]
    assert len(read_run(tmp_path / "max")["stability"]["step"]) < \
        0.75 * len(read_run(tmp_path / "all")["stability"]["step"])
    man = read_run(tmp_path / "max")["manifest"]
    assert man["stability"]["scope"] == "max"
    assert man["stability"]["analysed_steps"] == 241
    assert man["stability"]["solved_steps"] == len(read_run(tmp_path / "max")["stability"]["step"])
    # a checkpoint of a max-scope trial run: `colswarm run --resume` continues it
    # in its scope, with the records of the uninterrupted run
    run_trial_run(d, str(tmp_path / "cli"), 1, 100, "max")
    assert main(["run", "--resume", str(tmp_path / "cli"), "--quiet"]) == 0
    for name in ("stability.csv", "metrics.csv"):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "max" / name).read_bytes()
    assert man["run_key"] == run_key(sc, stability_every=1, stability_scope="max") \
        != run_key(sc, stability_every=1)


@pytest.mark.dask
def test_pruned_trials_are_recorded(tmp_path, scheduler):
    """With a median pruner at steps 5 and 10, trials far from the target stop
    early as PRUNED (they count toward the total), with their intermediate
    values; the others complete."""
    path = write(tmp_path, FIT.replace("trials = 24", "trials = 10").replace(
        'kind = "tpe", n_startup_trials = 6', 'kind = "random"')
        + '[pruner]\nkind = "median"\nstages = [5, 10]\nn_startup_trials = 2\n')
    out = tmp_path / "out"
    s = run_tune(path, out, scheduler=scheduler, progress=False)
    assert s["finished"] == 10
    study = trials_db(out)
    pruned = [t for t in study.trials if t.state.name == "PRUNED"]
    assert pruned and s["states"]["pruned"] == len(pruned)
    for t in pruned:
        assert set(t.intermediate_values) <= {5, 10}
        assert t.intermediate_values  # the value it was pruned on
    for t in study.trials:
        if t.state.name == "COMPLETE":
            assert set(t.intermediate_values) == {5, 10}
    assert (out / "figures" / "intermediate.png").is_file()


@pytest.mark.dask
def test_other_study_in_the_same_folder_is_refused(tmp_path, scheduler, capsys):
    path = write(tmp_path, FIT.replace("trials = 24", "trials = 2"))
    out = tmp_path / "out"
    run_tune(path, out, scheduler=scheduler, progress=False)
    path.write_text(path.read_text().replace("high = 5.0", "high = 6.0"))
    assert main(["tune", str(path), "--out", str(out), "--scheduler", scheduler]) == 2
    err = capsys.readouterr().err
    assert "made from other inputs" in err and len(err.strip().splitlines()) == 1


PARAM = '"control.kg" = {low = 0.0, high = 5.0}'
BAD = [  # (where the text goes: top of the file, instead of the parameter, at the end)
    ("top", 'colour = 1', "colour: unknown key"),
    ("param", '"control.epz" = {low = 0.1, high = 0.2}', "control.epz"),
    ("param", '"control.eps" = {low = 0.2, high = 0.1}', "params.control.eps.low: must be < high"),
    ("param", '"control.eps" = {low = 0.1, high = 2.0}', "params.control.eps.high"),
    ("param", '"control.eps" = {low = 0.0, high = 0.5, log = true}', "params.control.eps.low"),
    ("param", '"formation.seed" = {low = 0.5, high = 3, int = true}',
     "params.formation.seed.low"),
    ("param", '"control.c0" = {choices = ["continuous", "other"]}',
     "params.control.c0.choices[1]"),
    ("param", '"control.eps" = {low = 0.1, high = 0.2, step = 1}', "params.control.eps.step"),
    ("end", '[[objectives]]\nmetric = "speed"', "objectives.1.metric"),
    ("end", '[[objectives]]\nmetric = "max_spectral_radius"',
     "objectives.1.metric: max_spectral_radius needs stability_every"),
    ("end", '[[objectives]]\nmetric = "Vg_end"\ndirection = "down"', "objectives.1.direction"),
    ("end", '[[objectives]]\nmetric = "Vg_end"\ntarget = {x = 1.0}', "objectives.1.target.x"),
    ("end", '[[constraints]]\nmetric = "Vg_end"', "constraints.0: give one bound"),
    ("top", 'sampler = "annealing"', "sampler"),
    ("top", 'stability_every = -1', "stability_every"),
    ("top", 'stability_every = 2\nstability_scope = "some"', "stability_scope: must be"),
    ("top", 'stability_scope = "max"', "stability_scope: \"max\" needs stability_every"),
    ("end", '[pruner]\nkind = "median"\nstages = [0, 10]', "pruner.stages"),
    ("end", '[pruner]\nkind = "hyperband"', "pruner.kind"),
    ("top", 'penalty = [1.0, 2.0]', "penalty"),
    ("top", 'steps = 0', "steps"),
    ("end", '[[enqueue]]\n"control.kg" = 7.0', "enqueue.0.control.kg: must be a number in [0, 5]"),
    ("end", '[[enqueue]]\n"control.eps" = 0.1', "enqueue.0.control.eps: not a parameter"),
    ("top", 'enqueue = 3', "enqueue: must be an array of tables"),
]


@pytest.mark.parametrize("where, text, field", BAD, ids=[b[2] for b in BAD])
def test_bad_study_files_are_one_line_errors_that_create_nothing(tmp_path, capsys, where, text,
                                                                 field):
    study = FIT
    if where == "top":
        study = study.replace('seed = 3', f'seed = 3\n{text}')
        if text.startswith("sampler"):
            study = study.replace('sampler = {kind = "tpe", n_startup_trials = 6}\n', "")
    elif where == "param":
        study = study.replace(PARAM, text)
    else:
        study += "\n" + text + "\n"
    assert study != FIT
    path = write(tmp_path, study)
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("colswarm: error: ")
    assert not out.exists()


def test_bad_study_file_basics(tmp_path):
    with pytest.raises(ScenarioError, match="no such study file"):
        load_study(tmp_path / "missing.toml")
    (tmp_path / "x.toml").write_text("base = [")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_study(tmp_path / "x.toml")
    path = write(tmp_path, FIT.replace('base = "base.toml"', 'base = "nope.toml"'))
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_study(path)
    path = write(tmp_path, FIT.replace('"control.kg" = {low = 0.0, high = 5.0}',
                                       '"control.kg" = {low = 0.0, high = 5.0}\n'
                                       '"control.eps" = {low = 0.01, high = 0.5}')
                 .replace('{kind = "tpe", n_startup_trials = 6}', '"grid"'))
    with pytest.raises(ScenarioError, match="params.control.kg: the grid sampler needs"):
        load_study(path)


def test_cases_name_runs_and_target_tables(tmp_path):
    """Several runs per trial: ids case/pattern, a target table over some of them,
    each run's scenario the base with the case's overrides."""
    path = write(tmp_path, """
name = "cases"
base = "base.toml"
patterns = ["a", "e"]
[cases.slow]
"control.eps" = 0.05
[cases.fast]
"control.eps" = 0.2
[params]
"control.kg" = {low = 0.0, high = 5.0}
[[objectives]]
metric = "head_x_end"
target = {"slow/a" = 30.0, "fast/e" = 40.0}
loss = "squared_log_ratio"
""")
    st = load_study(path)
    assert [r.id for r in st.runs] == ["slow/a", "slow/e", "fast/a", "fast/e"]
    assert Scenario.from_dict(st.runs[2].scenario).control.eps == 0.2
    assert Scenario.from_dict(st.runs[1].scenario).control.pattern == "e"
    o = st.objectives[0]
    import math

    v = o.value({"slow/a": {"head_x_end": 30.0 * math.e}, "fast/e": {"head_x_end": 40.0},
                 "slow/e": {"head_x_end": -1.0}})
    assert v == pytest.approx(0.5)  # (1^2 + 0^2) / 2; slow/e is not in the table


@pytest.mark.dask
def test_enqueued_points_are_the_first_trials_and_only_once(tmp_path, scheduler):
    """enqueue: the first trials run at the given parameters (the rest sampled);
    continuing the study does not enqueue them again."""
    path = write(tmp_path, FIT.replace("trials = 24", "trials = 3")
                 + '\n[[enqueue]]\n"control.kg" = 1.25\n[[enqueue]]\n"control.kg" = 4.5\n')
    out = tmp_path / "out"
    run_tune(path, out, scheduler=scheduler, progress=False)
    study = trials_db(out)
    kgs = [t.params["control.kg"] for t in sorted(study.trials, key=lambda t: t.number)]
    assert kgs[:2] == [1.25, 4.5] and len(kgs) == 3
    assert study.trials[0].values[0] == pytest.approx(abs(head_x_end(1.25) - TARGET), abs=1e-9)
    run_tune(path, out, trials=5, scheduler=scheduler, progress=False)
    kgs = [t.params["control.kg"] for t in trials_db(out).trials]
    assert len(kgs) == 5 and kgs.count(1.25) == 1 and kgs.count(4.5) == 1
    # the enqueued points are part of the study's inputs
    assert load_study(path).fingerprint != load_study(write(tmp_path, FIT)).fingerprint


def test_calibrate_table2_study_fits_the_paper_table():
    """scenarios/calibrate_table2.toml: the unknowns and the rho reading as
    parameters, the target table the paper's (a), (d), (e) cells in four of
    colswarm.experiments.table2's columns, (b), (c) constrained >= 5 (the proxy's bound), the
    clearance of every run of (a), (d), (e) constrained >= 0, and trial 0 the
    defaults of the stability scenario."""
    from colswarm.experiments.table2 import COLUMNS, PAPER
    from colswarm.laws.weights import RHO_READINGS

    st = load_study(ROOT / "scenarios" / "calibrate_table2.toml")
    params = {p.name: p for p in st.params}
    assert {"control.eps", "control.alpha", "control.sigma_c", "control.theta_s"} <= set(params)
    assert params["control.rho_reading"].choices == RHO_READINGS
    assert st.stability_every == 10
    runs = {r.id: Scenario.from_dict(r.scenario) for r in st.runs}
    base = load_scenario(ROOT / "scenarios" / "stability.toml")
    # the proxy's columns (ko = 1200, 1400 left to the confirmation)
    names = {"ko=1000": "ko1000", "ko=1600": "ko1600", "rho=5": "rho5", "rho=15": "rho15"}
    want = {}
    for j, (col, key, value) in enumerate(COLUMNS):
        if col not in names:
            continue
        for p in "ade":
            rid = f"{names[col]}/{p}"
            want[rid] = PAPER[p][j]
            sc = runs[rid]
            assert sc.control.pattern == p and sc.n_robots == 2500
            got = sc.obstacles[0].ko if key == "obstacles.0.ko" else sc.control.rho
            assert got == value
            other = sc.control.rho if key == "obstacles.0.ko" else sc.obstacles[0].ko
            assert other == (base.control.rho if key == "obstacles.0.ko" else base.obstacles[0].ko)
    (fit,) = st.objectives
    assert fit.target == want and fit.loss == "squared_log_ratio"
    bc, clear = st.constraints
    assert bc.ge == 5.0 and bc.reduce == "min" and {r[-1] for r in bc.runs} == {"b", "c"}
    # no robot centre inside the obstacle in any run of (a), (d), (e)
    assert clear.metric == "min_obstacle_clearance" and clear.reduce == "min"
    assert clear.ge == 0.0 and clear.le is None and set(clear.runs) == set(want)
    c = base.control
    assert st.enqueue[0] == {"control.eps": c.eps, "control.alpha": c.alpha,
                             "control.sigma_c": c.sigma_c, "control.theta_s": c.theta_s,
                             "control.rho_reading": c.rho_reading}


def test_calibrate_table2_bc_study_checks_b_c_in_every_column():
    """scenarios/calibrate_table2_bc.toml: (b), (c) in all six of Table 2's
    columns, every step with the max scope, >= 10 (the full table's bound: a
    maximum over the first 300 steps is at most the one over 1200); (a), (d), (e)
    the proxy of calibrate_table2.toml with its target table; trial 0 the first
    study's fit."""
    from colswarm.experiments.table2 import COLUMNS

    st = load_study(ROOT / "scenarios" / "calibrate_table2_bc.toml")
    first = load_study(ROOT / "scenarios" / "calibrate_table2.toml")
    runs = {r.id: r for r in st.runs}
    base = load_scenario(ROOT / "scenarios" / "stability.toml")
    (bc,) = st.constraints
    assert bc.ge == 10.0 and bc.reduce == "min" and bc.metric == "max_spectral_radius"
    cells = set()
    for rid in bc.runs:
        r = runs[rid]
        sc = Scenario.from_dict(r.scenario)
        assert (r.stability_every, r.stability_scope, sc.run.steps) == (1, "max", 300)
        assert sc.control.pattern in "bc" and sc.n_robots == 2500
        cells.add((sc.obstacles[0].ko, sc.control.rho, sc.control.pattern))
    assert cells == {(base.obstacles[0].ko if key == "control.rho" else value,
                      value if key == "control.rho" else base.control.rho, p)
                     for _, key, value in COLUMNS for p in "bc"}
    (fit,) = st.objectives
    assert fit.target == first.objectives[0].target and fit.loss == "squared_log_ratio"
    for rid in fit.target:
        r = runs[rid]
        assert (r.stability_every, r.stability_scope) == (10, "all")
        assert r.scenario == next(q for q in first.runs if q.id == rid).scenario
    # trial 0: the first study's best point (media/CALIBRATION.md): sigma_c = 0.5,
    # eps and theta_s at the stability scenario's defaults
    c = base.control
    assert st.enqueue[0] == {"control.sigma_c": 0.5, "control.eps": c.eps,
                             "control.theta_s": c.theta_s}


def test_tune_gains_example_validates():
    st = load_study(ROOT / "scenarios" / "tune_gains.toml")
    assert {p.name for p in st.params} >= {"obstacles.0.ko", "control.kx", "control.ky",
                                           "control.cs", "control.theta_s"}
    sc = Scenario.from_dict(st.runs[0].scenario)
    assert sc.n_robots == 2500 and sc.control.pattern == "e" and len(sc.obstacles) == 3
    assert [c.metric for c in st.constraints] == ["min_obstacle_clearance"]
    assert st.constraints[0].ge == 0.0


def test_second_tune_into_a_busy_folder_is_refused(tmp_path, capsys):
    """claim_output's lock: while one tune holds DIR another is refused (exit 2)
    before it opens or creates DIR/study.db."""
    from colswarm.records import claim_output

    path = write(tmp_path, FIT)
    out = tmp_path / "out"
    lock = claim_output(out, "tune")
    try:
        assert main(["tune", str(path), "--out", str(out), "--workers", "1"]) == 2
    finally:
        lock.release()
    assert "another colswarm run is writing into it" in capsys.readouterr().err
    assert not (out / "study.db").exists()


@pytest.mark.dask
def test_study_scope_reaches_the_trial_runs(tmp_path, scheduler):
    """stability_scope = "max" in a study file: the study says so, its
    fingerprint differs from the same study without it, and the trial's runs
    are made in that scope (their manifests say so)."""
    import json

    study = FIT.replace('seed = 3', 'seed = 3\nstability_every = 2') + \
        '[[constraints]]\nmetric = "max_spectral_radius"\nle = 1e9\n'
    plain = load_study(write(tmp_path, study))
    scoped_path = write(tmp_path, study.replace('seed = 3', 'seed = 3\nstability_scope = "max"'))
    scoped = load_study(scoped_path)
    assert (plain.stability_scope, scoped.stability_scope) == ("all", "max")
    assert plain.fingerprint != scoped.fingerprint
    out = tmp_path / "out"
    assert main(["tune", str(scoped_path), "--out", str(out), "--trials", "1", "--quiet",
                 "--scheduler", scheduler]) in (0, 1)
    mans = list((out / "trials").rglob("manifest.json"))
    assert mans
    for m in mans:
        assert json.loads(m.read_text())["stability"]["scope"] == "max"


CASES_STRIDE = """
name = "strides"
base = "base.toml"
patterns = ["a"]
seed = 3
trials = 1
sampler = "random"
[cases.plain]
"control.eps" = 0.1
[cases.bc]
patterns = ["b", "c"]
stability_every = 1
stability_scope = "max"
"run.steps" = 6
[params]
"control.kg" = {low = 0.0, high = 5.0}
[[objectives]]
metric = "head_x_end"
runs = ["plain/a"]
[[constraints]]
metric = "max_spectral_radius"
runs = ["bc/b", "bc/c"]
reduce = "min"
ge = 0.0
"""


@pytest.mark.dask
def test_a_case_sets_its_own_stability_stride_and_length(tmp_path, scheduler):
    """A case's stability_every / stability_scope / run.steps apply to its runs
    only: the other case's runs have no analysis and the study's length, and the
    trial's run folders say so; a study that writes the study-wide stride into
    each case has the fingerprint of the one that leaves it to the study."""
    import json

    path = write(tmp_path, CASES_STRIDE)
    st = load_study(path)
    strides = {r.id: (r.stability_every, r.stability_scope) for r in st.runs}
    assert strides == {"plain/a": (None, "all"), "bc/b": (1, "max"), "bc/c": (1, "max")}
    assert st.steps == 6
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--quiet",
                 "--scheduler", scheduler]) in (0, 1)
    mans = {m.parent.name: json.loads(m.read_text())
            for m in (out / "trials").rglob("manifest.json")}
    assert set(mans) == {"plain-a", "bc-b", "bc-c"}
    assert mans["plain-a"]["stability"] is None and mans["plain-a"]["steps"] == K
    for name in ("bc-b", "bc-c"):
        assert mans[name]["stability"]["scope"] == "max" and mans[name]["steps"] == 6
    db = trials_db(out)
    (t,) = db.trials
    assert t.user_attrs["metrics"]["bc/c"]["max_spectral_radius"] > 0
    # the study-wide stride written into every case: the same runs, the same keys
    wide = CASES_STRIDE.replace('seed = 3', 'seed = 3\nstability_every = 2')
    explicit = wide.replace('[cases.plain]', '[cases.plain]\nstability_every = 2')
    a, b = load_study(write(tmp_path, wide)), load_study(write(tmp_path, explicit))
    assert [r.stability_every for r in a.runs] == [2, 1, 1]
    assert a.fingerprint == b.fingerprint != st.fingerprint


@pytest.mark.parametrize("text, field", [
    ('stability_every = "x"', "cases.bc.stability_every: must be an integer >= 0, got string"),
    ('stability_every = 0', "cases.bc.stability_scope: \"max\" needs stability_every >= 1"),
    ('stability_scope = "every"', "cases.bc.stability_scope: must be one of 'all', 'max', got"),
])
def test_bad_case_strides_are_one_line_errors(tmp_path, text, field):
    study = CASES_STRIDE.replace('stability_every = 1\nstability_scope = "max"\n', text + "\n"
                                 + ('stability_scope = "max"\n' if "every =" in text else ""))
    with pytest.raises(ScenarioError, match=field.replace('"', '.')):
        load_study(write(tmp_path, study))
    # max_spectral_radius over a run the case does not analyse names that run
    bare = CASES_STRIDE.replace('runs = ["bc/b", "bc/c"]', 'runs = ["bc/b", "plain/a"]')
    with pytest.raises(ScenarioError, match=r"constraints.0.metric: max_spectral_radius needs "
                                            r"stability_every >= 1 \(not analysed: plain/a\)"):
        load_study(write(tmp_path, bare))


@pytest.mark.dask
def test_progress_bar_says_when_the_best_is_infeasible(tmp_path, scheduler, capsys):
    """No trial meets the constraint: the bar's best is the least violating one
    and says it is infeasible (it read as a feasible best before)."""
    path = write(tmp_path, FIT.replace("trials = 24", "trials = 1")
                 + '\n[[constraints]]\nname = "never"\nmetric = "head_x_end"\nle = -1.0\n')
    run_tune(path, tmp_path / "out", scheduler=scheduler, progress=True)
    err = capsys.readouterr().err
    assert "(trial 0, infeasible)" in err, err[-500:]
