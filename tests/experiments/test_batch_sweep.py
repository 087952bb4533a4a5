"""Sweeps and comparisons lose nothing and read their files safely (issue #26,
items 3-4, the batch side): a user's file in a case folder, the temporary files
of a killed sweep, the rewrite of results.csv after every case, an axis that an
override also sets, damaged and pathological sweep files, the Python API's
numpy scalars, Ctrl-C during a batch.  Fast: no Dask cluster (run_cases is
driven with a stand-in client where it needs one)."""

from __future__ import annotations

import json
import os
import re
import time
from contextlib import contextmanager

import numpy as np
import pytest

from colswarm.config import ScenarioError
from colswarm.experiments import compare as compare_mod
from colswarm.experiments import parallel
from colswarm.experiments import sweep as sweep_mod
from colswarm.experiments.sweep import load_sweep, run_sweep_case
from colswarm.records import LOCK, claim_output, reusable
from tests.helpers import ROOT

STABILITY = ROOT / "scenarios" / "stability.toml"
TINY = f'''
base = "{STABILITY}"
patterns = ["a", "e"]
[overrides]
"formation.ranks" = 3
"formation.files" = 3
"run.steps" = 4
[axes]
"obstacles.0.ko" = [1000.0, 2000.0]
'''


def sweep_file(tmp_path, text=TINY, name="s.toml"):
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


# ------------------------------------------------------------ user files
def test_a_user_file_in_a_case_folder_is_kept_and_the_case_refused_until_it_is_moved(tmp_path):
    """Bug: run_sweep_case cleared the folder (manifest, results) and then
    write_run refused it for the user's file: the case's results were lost and
    the case failed on every rerun.  Now nothing is removed, the message names
    the folder and the file, and once the file is gone the case runs."""
    sw = load_sweep(sweep_file(tmp_path))
    case = sw.cases[0]
    folder = tmp_path / "out" / "cases" / case.id
    first = run_sweep_case(case, str(folder), None)
    assert first["status"] == "complete"
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    (folder / "notes.txt").write_text("my notes\n")
    res = run_sweep_case(case, str(folder), 5)  # other inputs: would be run again
    assert res["status"] == "failed"
    assert str(folder) in res["message"] and "notes.txt" in res["message"]
    assert "\n" not in res["message"]
    # nothing of colswarm's was removed, and the user's file is untouched
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "notes.txt"} == before
    assert (folder / "notes.txt").read_text() == "my notes\n"
    # the same refusal on every rerun, and still nothing removed
    assert run_sweep_case(case, str(folder), 5)["status"] == "failed"
    assert (folder / "manifest.json").is_file()
    (folder / "notes.txt").unlink()
    again = run_sweep_case(case, str(folder), 5)
    assert again["status"] == "complete", again
    assert reusable(folder, case.key(5))[0]


def test_a_case_path_that_is_a_file_is_refused_and_kept(tmp_path):
    """Bug: a file where the case's folder goes failed with a bare NotADirectoryError."""
    sw = load_sweep(sweep_file(tmp_path))
    path = tmp_path / "case"
    path.write_text("not a folder")
    res = run_sweep_case(sw.cases[0], str(path), None)
    assert res["status"] == "failed" and "is not a folder" in res["message"]
    assert path.read_text() == "not a folder"


def test_foreign_file_knows_colswarms_own_files(tmp_path):
    """Bug (would make the check refuse every folder, or none): only the files a
    run writes (records.write_run, checkpoints, the lock, temporary files of
    those, the writable probe) are colswarm's."""
    assert sweep_mod.foreign_file(tmp_path / "missing") is None
    for name in ("manifest.json", "trajectory.npz", "metrics.csv", "stability.csv",
                 "formation.npz", "checkpoint.npz", LOCK, ".metrics.csv.ab12cd34.tmp",
                 ".manifest.json.host.123.ab12cd34.tmp", ".probe.x1y2"):
        (tmp_path / name).write_text("")
    assert sweep_mod.foreign_file(tmp_path) is None
    (tmp_path / ".notes.tmp").write_text("")  # a user's temporary file is not ours
    assert sweep_mod.foreign_file(tmp_path) == ".notes.tmp"
    (tmp_path / ".notes.tmp").unlink()
    (tmp_path / "plots").mkdir()
    assert sweep_mod.foreign_file(tmp_path) == "plots"


# ------------------------------------------------------------ stale temporaries
def test_stale_temporaries_of_a_killed_batch_are_removed_at_the_next_start(tmp_path):
    """Bug: a kill -9 during a rewrite of results.csv left .results.csv.*.tmp,
    and no complete rerun removed it.  A user's own .tmp file stays."""
    out = tmp_path / "out"
    out.mkdir()
    stale = [out / ".results.csv.k3j4h5g6.tmp", out / ".summary.md.host.99999.abcdefgh.tmp",
             out / ".sweep.json.zz11yy22.tmp"]
    for p in stale:
        p.write_text("half")
        os.utime(p, (time.time() - 60, time.time() - 60))
    mine = out / ".notes.tmp"
    mine.write_text("user")
    (out / ".colswarm-output").write_text(json.dumps({"colswarm_output": "sweep"}))
    lock = claim_output(out, "sweep")
    try:
        removed = sweep_mod.remove_stale_outputs(out)
    finally:
        lock.release()
    assert sorted(removed) == sorted(stale)
    assert not any(p.exists() for p in stale) and mine.read_text() == "user"


def test_run_cases_removes_the_stale_temporaries(tmp_path):
    """Bug: run_cases never looked for them (the same, through the batch machinery)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / ".colswarm-output").write_text(json.dumps({"colswarm_output": "sweep"}))
    stale = out / ".results.csv.k3j4h5g6.tmp"
    stale.write_text("half")
    os.utime(stale, (time.time() - 60, time.time() - 60))
    sweep_mod.run_cases((), (), out, "sweep", None, 1, None, progress=False)
    assert not stale.exists()


# ------------------------------------------------------------ the batch loop
class FakeClient:
    def scheduler_info(self):
        return {"workers": {"w": {}}}


@contextmanager
def fake_client(workers=None, scheduler=None):
    yield FakeClient()


def fake_batch(results, interrupt_after=None):
    """A parallel.Batch whose run yields ``results(args)`` without Dask, raising
    KeyboardInterrupt after ``interrupt_after`` results (as Ctrl-C would)."""

    class FakeBatch:
        def __init__(self, client):
            pass

        def run(self, fn, args, progress=True, desc=""):
            for i, a in enumerate(args):
                if interrupt_after is not None and i == interrupt_after:
                    raise KeyboardInterrupt
                yield i, results(a)

        def overhead(self, workers):
            return {}

    return FakeBatch


def done(args):
    return {"status": "complete", "message": "", "formation_error_mean_end": 0.5}


def test_results_are_rewritten_a_bounded_number_of_times(tmp_path, monkeypatch):
    """Bug: results.csv was rewritten (every row, fsynced) after every finished
    case: quadratic in the cases (2,000 cases: 87 s of 100 s in writes)."""
    monkeypatch.setattr(parallel, "dask_client", fake_client)
    monkeypatch.setattr(parallel, "Batch", fake_batch(done))
    cases = tuple(sweep_mod.SweepCase(f"c{i}", "a", {}, {}) for i in range(3000))
    monkeypatch.setattr(sweep_mod.SweepCase, "key", lambda self, every: "k")
    calls = []
    b = sweep_mod.run_cases(cases, (), tmp_path / "out", "sweep", None, 1, None, False,
                            written=lambda rows, twins: calls.append(len(rows)))
    assert len(b.rows) == 3000
    assert len(calls) <= 5 and calls[-1] == 3000  # the last write has every case


def test_ctrl_c_keeps_the_finished_cases_results(tmp_path, monkeypatch):
    """Bug (with writes throttled, or any interruption): the rows of the cases
    that finished must be in results.csv, and KeyboardInterrupt goes on up
    (not swallowed, not turned into another error)."""
    monkeypatch.setattr(parallel, "dask_client", fake_client)
    monkeypatch.setattr(parallel, "Batch", fake_batch(done, interrupt_after=3))
    sw = load_sweep(sweep_file(tmp_path))
    monkeypatch.setattr(sweep_mod, "WRITE_EVERY_S", 1e9, raising=False)  # no write while running
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        sweep_mod.run_sweep(sw, out, 1, None, progress=False, twins=False)
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 3
    assert not list(out.glob(".*.tmp"))
    assert not (out / LOCK).exists()  # the lock released


def test_a_reusable_folder_with_damaged_records_is_run_again(tmp_path, monkeypatch):
    """Bug: a folder whose manifest says complete with the right key but whose
    metrics.csv is damaged crashed the whole sweep (summarise raised)."""
    sw = load_sweep(sweep_file(tmp_path))
    case = sw.cases[0]
    out = tmp_path / "out"
    folder = out / "cases" / case.id
    assert run_sweep_case(case, str(folder), None)["status"] == "complete"
    (out / ".colswarm-output").write_text(json.dumps({"colswarm_output": "sweep"}))
    (folder / "metrics.csv").write_bytes(b"\x00\xff garbage")
    monkeypatch.setattr(parallel, "dask_client", fake_client)
    monkeypatch.setattr(parallel, "Batch", fake_batch(done))
    b = sweep_mod.run_cases((case,), (), out, "sweep", None, 1, None, False)
    assert [c.id for c, *_ in b.todo] == [case.id]
    assert "cannot be read" in b.why[str(folder)]


# ------------------------------------------------------------ the sweep file
CONFLICTS = [
    ('[overrides]\n"control.eps" = 0.1\n[axes]\n"control.eps" = [0.2, 0.3]\n',
     r"axes\.control\.eps: also set by overrides"),
    ('[overrides]\n"obstacles.0.ko" = 10.0\n[axes]\n"obstacles.00.ko" = [1.0, 2.0]\n',
     r"axes\.obstacles\.00\.ko: also set by overrides"),
    ('[axes]\n"obstacles.0.ko" = [1.0]\n"obstacles.00.ko" = [3.0]\n',
     r"axes\.obstacles\.00\.ko: the same field as axes\.obstacles\.0\.ko"),
    ('[axes]\n"control.pattern" = ["b", "c"]\n', r"axes\.control\.pattern: also set by patterns"),
    ('[overrides]\n"control.pattern" = "b"\n', r"overrides\.control\.pattern: also set by patterns"),
    ('[[cases]]\n"control.pattern" = "b"\n', r"cases\[0\]\.control\.pattern: also set by patterns"),
    ('seeds = [1, 2]\n[axes]\n"formation.seed" = [3]\n', r"axes\.formation\.seed: also set by seeds"),
    ('seeds = [1, 2]\n[overrides]\n"formation.seed" = 3\n',
     r"overrides\.formation\.seed: also set by seeds"),
]


@pytest.mark.parametrize("text,error", CONFLICTS)
def test_a_field_set_in_two_places_is_refused_naming_it(tmp_path, text, error):
    """Bug: an axis (or the patterns, or the seeds) silently won over an
    override of the same field; two spellings of one field silently shared it."""
    path = sweep_file(tmp_path, f'base = "{STABILITY}"\n' + text)
    with pytest.raises(ScenarioError, match=error) as e:
        load_sweep(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_a_listed_case_may_still_replace_an_override(tmp_path):
    """Documented: an override is each listed case's default (would fail if the
    conflict check also refused listed cases)."""
    sw = load_sweep(sweep_file(tmp_path, f'base = "{STABILITY}"\n[overrides]\n'
                               '"obstacles.0.ko" = 10.0\n[[cases]]\n"obstacles.0.ko" = 20.0\n'
                               '[[cases]]\n"control.eps" = 0.2\n'))
    assert [c.scenario["obstacles"][0]["ko"] for c in sw.cases] == [20.0, 10.0]


B = f'base = "{STABILITY}"\n'
BAD = {
    "non-UTF-8": (b"\xff\xfe" + B.encode(), "not a text"),
    "binary": (bytes(range(256)), "not a text"),
    "empty": (b"", "base: missing (must be the name of a scenario file (a string))"),
    "name a number": (B + "name = 3\n", "name: must be a string"),
    "description a table": (B + "description = {a = 1}\n", "description: must be a string"),
    "patterns of tables": (B + "patterns = [{a = 1}]\n", "patterns[0]: must be one of 'a'"),
    "patterns of arrays": (B + 'patterns = [["a"]]\n', "patterns[0]: must be one of 'a'"),
    "a pattern twice": (B + 'patterns = ["a", "a"]\n', "patterns: 'a' is given twice"),
    "a seed twice": (B + "seeds = [1, 1]\n", "seeds: 1 is given twice"),
    "a huge seed": (B + f"seeds = [1, {10**20}]\n", "seeds[1]: must be an integer >= 0, got integer"),
    "huge stride": (B + f"stability_every = {10**24}\n", "stability_every: must be an integer"),
    "range of 10**12": (B + '[axes]\n"control.eps" = {start = 0, stop = 1, num = 1000000000000}\n',
                        "axes.control.eps: 1000000000000 values"),
    "range of huge ints": (B + f'[axes]\n"run.steps" = {{start = 1, stop = {10**400}, '
                           f'step = {10**399}}}\n', "axes.run.steps.stop: an integer of"),
    "NaN start": (B + '[axes]\n"control.eps" = {start = nan, stop = 1, num = 3}\n',
                  "axes.control.eps.start: must be a finite number"),
    "NaN value": (B + '[axes]\n"control.eps" = [nan]\n', "control.eps"),
    "axis of tables": (B + '[axes]\n"control.eps" = [{a = 1}, {b = 2}]\n', "control.eps"),
    "axis of arrays of tables": (B + '[axes]\n"control.eps" = [[{a = 1}]]\n', "control.eps"),
    "axes not a table": (B + "axes = [1]\n", "axes: must be a table"),
    "cases of numbers": (B + "cases = [1, 2]\n", "cases[0]: must be a table, got integer 1"),
    "no cases": (B + "cases = []\n", "cases: must be a non-empty array of tables, got array []"),
    "overrides an array": (B + "overrides = [1]\n", "overrides: must be a table"),
    "base with a NUL": (b'base = "a\\u0000b"\n', "base: must be the name of a scenario file"),
    "a blank base": (b'base = " "\n', "base: must be the name of a scenario file (a string), got ' '"),
    "deeply nested": (B + "x = " + "[" * 3000 + "]" * 3000 + "\n", ""),
}


@pytest.mark.parametrize("what", list(BAD))
def test_damaged_or_pathological_sweep_files_are_one_line_errors(tmp_path, what):
    """Bug: several of these raised TypeError (unhashable patterns),
    OverflowError (a range of integers beyond a float), or were accepted
    (a number as name, a pattern twice counted as 'two cases have the same
    parameters', a stride of 10**24)."""
    text, expect = BAD[what]
    path = sweep_file(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_sweep(path)
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 600, msg
    assert expect in msg and (str(path) in msg or what == "base with a NUL"), msg


def test_a_long_case_id_is_shortened_in_messages(tmp_path):
    """Bug: a case's id (every parameter) went whole into a one-line error."""
    path = sweep_file(tmp_path, B + '[axes]\n"control.eps" = ["' + "x" * 5000 + '"]\n')
    with pytest.raises(ScenarioError) as e:
        load_sweep(path)
    assert "..." in str(e.value) and "x" * 200 not in str(e.value).split(": control.eps")[0]


def test_valid_sweeps_keep_their_cases_ids_and_content_keys():
    """Bug (of a careless fix): the shipped sweeps must give the same case ids
    and keys, or reruns would stop reusing old results (the keys are those of
    colswarm.records.run_key on each case's scenario)."""
    from colswarm.config import Scenario
    from colswarm.records import run_key

    sw = load_sweep(ROOT / "scenarios" / "example_sweep.toml")
    assert [c.id for c in sw.cases][:2] == ["a__control.eps=0.05__formation.seed=0",
                                            "e__control.eps=0.05__formation.seed=0"]
    assert len(sw.cases) == 8
    for c in sw.cases[:2]:
        assert c.key(None) == run_key(Scenario.from_dict(c.scenario))


# ------------------------------------------------------------ compare's plan
def scene(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(STABILITY.read_text().replace("[formation]", "[formation]\njitter = 0.05", 1))
    return path


def test_plan_takes_numpy_seeds_as_integers(tmp_path):
    """Bug: numpy integers from the Python API went into the scenario (and its
    JSON) as they were."""
    path = scene(tmp_path)
    a = compare_mod.plan([path], ["a"], seeds=np.arange(2))
    b = compare_mod.plan([path], ["a"], seeds=[0, 1])
    assert a.cases == b.cases and all(type(s) is int for s in a.seeds)


@pytest.mark.parametrize("kwargs,error", [
    ({"seeds": [1, 1]}, "--seeds: 1 is given twice"),
    ({"seeds": [0, -1]}, "--seeds[1]: must be an integer >= 0, got -1"),
    ({"seeds": [0.5]}, "--seeds[0]: must be an integer >= 0, got number 0.5"),
    ({"seeds": [True]}, "--seeds[0]: must be an integer >= 0, got boolean True"),
    ({"seeds": []}, "--seeds: must be a non-empty array of distinct values"),
    ({"seeds": range(10**12)}, "--seeds: more than 100000 seeds"),
    ({"patterns": ["z"]}, "--patterns[0]: must be one of 'a', 'b', 'c', 'd', 'e', 'own', got 'z'"),
    ({"patterns": ["a", "a"]}, "--patterns: 'a' is given twice"),
    ({"patterns": "ab"}, "--patterns: must be"),
    ({"overrides": {"control.pattern": "b"}}, "--set control.pattern"),
    ({"seeds": [0], "overrides": {"formation.seed": 3}}, "--set formation.seed"),
    ({"seeds": range(30_000), "patterns": list("abcde")}, "above the limit of 100000"),
])
def test_plan_refuses_bad_arguments_in_one_line(tmp_path, kwargs, error):
    """Bug: plan (the Python API) took duplicate or negative seeds, unknown or
    repeated patterns, and any number of cases."""
    kw = {"patterns": ["a"], **kwargs}
    with pytest.raises(compare_mod.CompareError, match=re.escape(error)):
        compare_mod.plan([scene(tmp_path)], kw.pop("patterns"), **kw)


def test_plan_refuses_a_bare_path(tmp_path):
    """Bug: a str was taken as a list of one-letter paths."""
    with pytest.raises(compare_mod.CompareError, match="a list of scenario files"):
        compare_mod.plan(str(scene(tmp_path)), ["a"])


def test_ctrl_c_during_a_compare_lists_the_finished_runs(tmp_path, monkeypatch):
    """Bug: compare wrote cases.csv only after the whole batch: a Ctrl-C left no
    record of the runs that finished (their folders stay, and a rerun reuses
    them), and KeyboardInterrupt must go on up."""
    monkeypatch.setattr(parallel, "dask_client", fake_client)
    monkeypatch.setattr(parallel, "Batch", fake_batch(
        lambda a: {"status": "failed", "message": "stand-in"}, interrupt_after=2))
    cmp = compare_mod.plan([scene(tmp_path)], ["a", "d", "e"])
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        compare_mod.run_compare(cmp, out, 1, None, progress=False)
    lines = (out / "cases.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 and lines[0].startswith("case,scene,pattern")


@pytest.mark.slow
def test_a_user_file_through_a_real_sweep_and_its_reruns(tmp_path):
    """The first fault end to end on a Dask cluster: a rerun with other
    overrides keeps the case with the user's file (results and file), fails
    it naming both, runs the others; once the file is gone the rerun runs it."""
    import csv

    from distributed import LocalCluster

    path = sweep_file(tmp_path)
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0", silence_logs=40) as cluster:
        addr = cluster.scheduler_address
        first = sweep_mod.run_sweep(path, out, None, addr, progress=False)
        assert first["failed"] == []
        folder = out / "cases" / "a__obstacles.0.ko=1000.0"
        (folder / "notes.txt").write_text("keep me")
        kept = (folder / "metrics.csv").read_bytes()
        path.write_text(TINY.replace('"run.steps" = 4', '"run.steps" = 5'))
        second = sweep_mod.run_sweep(path, out, None, addr, progress=False)
        assert second["failed"] == [folder.name]
        with open(out / "results.csv", newline="") as fh:
            row = next(r for r in csv.DictReader(fh) if r["case"] == folder.name)
        assert "notes.txt" in row["message"] and str(folder) in row["message"]
        assert (folder / "metrics.csv").read_bytes() == kept
        assert (folder / "notes.txt").read_text() == "keep me"
        (folder / "notes.txt").unlink()
        third = sweep_mod.run_sweep(path, out, None, addr, progress=False)
        assert third["failed"] == [] and third["ran"] == 1


def test_an_axis_also_set_by_a_table_in_the_overrides_is_refused(tmp_path):
    """``control = {eps = 0.1}`` in [overrides] sets control.eps (a table merges
    into the table it names), so an axis over control.eps is refused as the
    dotted override is; so is a listed case's table over a seed field.  Fails
    if only dotted keys are checked: the axis silently won over the table."""
    (tmp_path / "base.toml").write_text((ROOT / "scenarios" / "trajectory.toml").read_text())
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "base.toml"\npatterns = ["a"]\n[overrides]\ncontrol = {eps = 0.1}\n'
                     '"formation.ranks" = 3\n"formation.files" = 3\n[axes]\n'
                     '"control.eps" = [0.05, 0.1]\n')
    with pytest.raises(ScenarioError, match=r"axes\.control\.eps: also set by overrides\.control\.eps"):
        load_sweep(sweep)
    sweep.write_text('base = "base.toml"\npatterns = ["a"]\nseeds = [1, 2]\n[overrides]\n'
                     '"formation.ranks" = 3\n"formation.files" = 3\n[[cases]]\n'
                     'formation = {seed = 4}\n')
    with pytest.raises(ScenarioError, match=r"cases\[0\]\.formation\.seed: also set by seeds"):
        load_sweep(sweep)
