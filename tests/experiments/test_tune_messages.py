"""`colswarm tune`'s summary and interruption lines say what happened: the
trials an earlier process left running are 'asked again' only when this run
asked them (else 'queued'); a study stopped by a signal marks its own trials
in flight as interrupted (not 'left running by a killed process') and says
how many finished trials it kept, counted from study.db (the count the rerun
finds), not from a trials.csv one trial older."""

from __future__ import annotations

import csv
import sqlite3
from pathlib import Path

import pytest

from colswarm.experiments import tune
from colswarm.experiments.tune import trials_line
from tests.helpers import ROOT

STUDY = f"""name = "tiny"
base = "{ROOT / 'scenarios' / 'stability.toml'}"
patterns = ["a"]
steps = 4
trials = 4
sampler = "random"
[overrides]
"formation.ranks" = 3
"formation.files" = 3
[params]
"control.kg" = {{low = 0.01, high = 0.1}}
[[objectives]]
metric = "head_x_end"
direction = "maximize"
"""


def _study(tmp_path: Path) -> Path:
    p = tmp_path / "t.toml"
    p.write_text(STUDY)
    return p


def test_recovered_trials_are_asked_again_only_when_asked():
    """Catches the rerun line '14 trials finished, all before (1 requested in
    all: none ran) ...; 1 trial(s) ... marked failed and asked again': none ran,
    so nothing was asked; and 'killed process' for what may have died."""
    s = {"finished": 14, "requested": 1, "finished_before": 14, "ran": 0,
         "interrupted_reasked": [13], "interrupted_asked": 0, "interrupted_queued": 1}
    line = trials_line(s) + tune.recovered_text(s)
    assert "none ran" in line and "asked again" not in line
    assert "queued for the next run" in line and "1 trial(s)" in line
    s.update(finished=16, requested=16, ran=2, interrupted_asked=1, interrupted_queued=0)
    line = trials_line(s) + tune.recovered_text(s)
    assert "(14 before, 2 now)" in line and "asked again" in line and "queued" not in line
    s.update(interrupted_reasked=[12, 13], interrupted_asked=1, interrupted_queued=1)
    text = tune.recovered_text(s)
    assert "2 trial(s)" in text and "1 asked again" in text and "1 queued" in text
    assert tune.recovered_text({"interrupted_reasked": []}) == ""


def _tiny_db_with(out: Path, finished: int, running: int) -> None:
    """out/study.db of the study `tiny` as a killed process leaves it: ``finished``
    complete trials and ``running`` RUNNING ones (made with Optuna directly)."""
    import optuna

    from colswarm.experiments.tune import STATUS, load_study, open_study
    from colswarm.records import OUTPUT_MARK

    out.mkdir()
    (out / OUTPUT_MARK).write_text('{"colswarm_output": "tune"}\n')  # as claim_batch marks it
    st = load_study(_study(out.parent))
    ostudy = open_study(st, out)
    for _ in range(finished):
        t = ostudy.ask({p.name: p.distribution() for p in st.params})
        t.set_user_attr(STATUS, "complete")
        ostudy.tell(t, [1.0])
    for _ in range(running):
        ostudy.ask({p.name: p.distribution() for p in st.params})
    assert len(ostudy.get_trials(states=(optuna.trial.TrialState.RUNNING,))) == running


@pytest.mark.slow
def test_a_rerun_that_runs_nothing_says_the_recovered_trial_is_queued(tmp_path):
    """A killed process left 1 trial running after 4 finished; rerun asking 3:
    nothing runs, so the trial's parameters are queued, not 'asked again'
    (was: the summary had no count of what was asked: KeyError here)."""
    out = tmp_path / "out"
    _tiny_db_with(out, finished=4, running=1)
    s = tune.run_tune(_study(tmp_path), out, trials=3, progress=False)
    assert (s["finished"], s["finished_before"], s["ran"]) == (4, 4, 0)
    assert len(s["interrupted_reasked"]) == 1
    assert (s["interrupted_asked"], s["interrupted_queued"]) == (0, 1)
    line = trials_line(s) + tune.recovered_text(s)
    assert "none ran" in line and "queued" in line and "asked again" not in line


def _csv_finished(out: Path) -> int:
    with open(out / "trials.csv", newline="") as fh:
        return sum(r["state"] not in ("RUNNING", "WAITING") and r["status"] != "interrupted"
                   for r in csv.DictReader(fh))


@pytest.mark.slow
def test_an_interrupted_study_counts_what_the_rerun_finds(tmp_path, monkeypatch):
    """A signal arriving after a trial was told but before trials.csv was
    rewritten: the interruption said one finished trial fewer than study.db
    held (13 kept, the rerun found 14), and the trial in flight stayed RUNNING,
    so the rerun called it 'left running by a killed process'.  Now the kept
    text counts study.db, trials.csv agrees, the trial in flight is marked
    interrupted by the interrupted process itself, and the rerun recovers none."""
    import optuna
    from distributed import LocalCluster

    real = tune.Tuner.on_result

    def on_result(self, number, i, res, submit):
        real(self, number, i, res, submit)
        if tune.finished(self.ostudy) and self.live:  # told one, another in flight
            raise KeyboardInterrupt

    monkeypatch.setattr(tune.Tuner, "on_result", on_result)
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, processes=False, dashboard_address=":0",
                      silence_logs=40) as cluster, pytest.raises(KeyboardInterrupt) as info:
        tune.run_tune(_study(tmp_path), out, scheduler=cluster.scheduler_address,
                      progress=False)
    monkeypatch.setattr(tune.Tuner, "on_result", real)
    storage = optuna.storages.RDBStorage(f"sqlite:///{out / 'study.db'}")
    trials = optuna.load_study(study_name="tiny", storage=storage).trials
    n = sum(t.state.name == "COMPLETE" for t in trials)
    assert n >= 1
    assert not [t for t in trials if t.state.name == "RUNNING"]
    stopped = [t for t in trials if t.user_attrs.get("colswarm_status") == "interrupted"]
    assert stopped and all("interrupted (SIGINT)" in t.user_attrs["reason"] for t in stopped)
    kept = getattr(info.value, "kept", None)
    assert kept is not None and f"the study's {n} finished trial(s) are kept" in kept, kept
    assert f"the {len(stopped)} trial(s) it was running were marked interrupted" in kept
    assert _csv_finished(out) == n
    con = sqlite3.connect(out / "study.db")
    assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    con.close()
    s = tune.run_tune(_study(tmp_path), out, trials=n, progress=False)
    assert s["finished"] == s["finished_before"] == n and s["interrupted_reasked"] == []
    assert tune.recovered_text(s) == ""


def test_the_summary_says_how_many_trials_are_feasible_and_shows_constraints_by_bound(tmp_path):
    """A constraint is shown as its measure and its bound ("-0.3455, needs >= 0.5
    (not met)"), not as Optuna's violation "(<= 0 met) 0.8455"; the summary counts
    the feasible trials; values to a few significant digits."""
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    from colswarm.experiments.tune import (
        STATUS,
        _constraint_text,
        best_trial,
        load_study,
        summary_md,
    )
    from tests.experiments.test_tune import DIVERGE, write

    study = load_study(write(tmp_path, DIVERGE.format(penalty="")))
    (con,) = study.constraints
    assert _constraint_text(con, 0.5 - (-0.34552)) == "-0.3455, needs >= 0.5 (not met)"
    assert _constraint_text(con, 0.5 - 0.75) == "0.75, needs >= 0.5 (met)"
    assert _constraint_text(con, 1e300) == "no value (a run without it), not met"
    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        ostudy = optuna.create_study(directions=study.directions)
    finally:
        optuna.logging.set_verbosity(quiet)
    dist = {"control.kg": FloatDistribution(0.01, 2000.0)}
    for kg, value, viol in ((0.1, 10.123456789, 0.2), (2.0, 12.0, 0.3), (1000.0, 11.0, -0.1)):
        ostudy.add_trial(create_trial(values=[value], params={"control.kg": kg},
                                      distributions=dist,
                                      user_attrs={STATUS: "complete", "constraints": [viol]}))
    best = best_trial(study, ostudy)
    text = summary_md(study, ostudy, best, [], [])
    assert "Feasible (every constraint met): 1 of 3 completed trials." in text
    assert f"## Best: trial {best.number}" in text and best.params["control.kg"] == 1000.0
    assert "| constraint min_robot_distance | 0.6, needs >= 0.5 (met) |" in text
    assert "(<= 0 met)" not in text and "| `control.kg` | 1000 |" in text
