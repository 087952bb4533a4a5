"""`colswarm compare`: the claim metrics of each scene x pattern equal those of
separate `colswarm run`s of the same cases (computed here from their
metrics.csv), the seed spread equals numpy's over separately run seeds, the
verdict on the paper's ranking, reuse on a rerun and a rerun after --set, bad
input refused in one line with nothing written; and a sweep over a seed reports
the spread over it."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.experiments.compare import paper_ranking, parse_seeds, ranking, ranking_sentence
from colswarm.records import read_run
from tests.experiments import test_sweep
from tests.experiments.test_sweep import write
from tests.helpers import ROOT

#: a Dask scheduler with one worker in this process (starts in a second)
cluster = test_sweep.cluster

SCENE = """
name = "{name}"
[formation]
ranks = 10
files = 10
head_x = 0.0
center_y = 0.0
[target]
xg = 60.0
[[obstacles]]
x = 12.0
y = {y}
radius = 1.5
ko = 450.0
sigma_o = 1.5
[run]
steps = {steps}
{extra}
"""


def scene(tmp, name, y=0.4, steps=150, extra=""):
    path = tmp / f"{name}.toml"
    path.write_text(SCENE.format(name=name, y=y, steps=steps, extra=extra))
    return path


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def metrics(folder):
    """metrics.csv of a run folder as float columns."""
    r = rows(folder / "metrics.csv")
    return {k: np.array([float(x[k]) for x in r]) for k in r[0]}


def measured(run, free):
    """The claim metrics of a run from its metrics.csv and its obstacle-free run's,
    written out here from their definitions (README: Comparing scenes)."""
    m, f = metrics(run), metrics(free)
    near = m["near_obstacle"] > 0
    return {
        "reversals_per_robot": m["lateral_reversals"][-1] / m["ever_near"][-1],
        "oscillation_near": m["oscillation_near"][near].mean(),
        "formation_error_excess_end": m["formation_error_mean"][-1] - f["formation_error_mean"][-1],
        "stagnating_max": m["stagnating"].max(),
        "min_clearance": np.nanmin(m["min_obstacle_clearance"]),
        "robot_obstacle_contact_steps": (m["contacts_robot_obstacle"] > 0).sum(),
        "robot_robot_contact_steps": (m["contacts_robot_robot"] > 0).sum(),
    }


def separate(tmp, path, pattern, *sets):
    """`colswarm run` of one case and of the same case without obstacles."""
    out = tmp / f"sep-{path.stem}-{pattern}-{'-'.join(sets)}"
    extra = [a for s in sets for a in ("--set", s)]
    assert main(["run", str(path), "--pattern", pattern, "--out", str(out / "run"), "--quiet",
                 "--no-checkpoint", *extra]) == 0
    assert main(["run", str(path), "--pattern", pattern, "--out", str(out / "free"), "--quiet",
                 "--no-checkpoint", "--set", "obstacles=[]", *extra]) == 0
    return out / "run", out / "free"


@pytest.fixture(scope="module")
def compared(tmp_path_factory, cluster):
    tmp = tmp_path_factory.mktemp("cmp")
    scenes = [scene(tmp, "left", y=0.4), scene(tmp, "mid", y=0.0)]
    out = tmp / "out"
    assert main(["compare", *map(str, scenes), "--patterns", "a,e", "--out", str(out),
                 "--scheduler", str(cluster.file), "--quiet"]) == 0
    return tmp, scenes, out


@pytest.mark.dask
def test_compare_equals_separate_runs(compared):
    tmp, scenes, out = compared
    table = {(r["scene"], r["pattern"]): r for r in rows(out / "compare.csv")}
    assert len(table) == 4
    differ = 0
    for path in scenes:
        got_by_pattern = {}
        for p in "ae":
            run, free = separate(tmp, path, p)
            # the same run: compare's case folder holds the records `colswarm run` writes
            assert (out / "cases" / f"{path.stem}__{p}" / "metrics.csv").read_bytes() == \
                (run / "metrics.csv").read_bytes()
            want = measured(run, free)
            # the contact validation as the separate run's folder has it (its counts
            # are checked against the positions in tests/test_contact_validation.py)
            want.update(read_run(run)["contacts"].measures())
            row = table[(path.stem, p)]
            assert row["n"] == "1" and row["status"] == "complete"
            for k, v in want.items():
                assert float(row[k]) == pytest.approx(float(v), rel=1e-12, abs=1e-15), k
            got_by_pattern[p] = want
        differ += got_by_pattern["a"]["oscillation_near"] != \
            got_by_pattern["e"]["oscillation_near"]
    assert differ  # the patterns are told apart
    text = (out / "summary.md").read_text()
    assert "## `left`" in text and "## `mid`" in text and "![compare](compare.png)" in text
    assert (out / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # (d) is not compared: no claim can be judged
    assert "The paper's ranking cannot be judged on `mid`" in text


@pytest.mark.dask
def test_rerun_reuses_and_a_changed_set_reruns(compared, cluster, capsys):
    _, scenes, out = compared
    folders = sorted((out / "cases").glob("*/metrics.csv")) + \
        sorted((out / "twins").glob("*/metrics.csv"))
    assert len(folders) == 8
    before = {f: f.stat().st_mtime_ns for f in folders}
    args = ["compare", *map(str, scenes), "--patterns", "a,e", "--out", str(out),
            "--scheduler", str(cluster.file), "--quiet"]
    assert main(args) == 0
    s = json.loads((out / "compare.json").read_text())
    assert s["ran"] == 0 and s["reused"] == 4 and s["twins_ran"] == 0
    assert {f: f.stat().st_mtime_ns for f in folders} == before
    assert all(r["reused"] == "yes" for r in rows(out / "cases.csv"))
    old = {(r["scene"], r["pattern"]): r for r in rows(out / "compare.csv")}
    assert main(args + ["--set", "control.eps=0.05", "--steps", "120"]) == 0
    s = json.loads((out / "compare.json").read_text())
    assert s["ran"] == 4 and s["reused"] == 0 and s["twins_ran"] == 4
    assert all(r["reused"].startswith("no: it was made from other inputs")
               for r in rows(out / "cases.csv"))
    new = {(r["scene"], r["pattern"]): r for r in rows(out / "compare.csv")}
    assert any(new[k]["oscillation_near"] != old[k]["oscillation_near"] for k in new)
    # a run that a Ctrl-C cut short (its manifest says interrupted) is the only one rerun
    man = out / "cases" / "mid__e" / "manifest.json"
    m = json.loads(man.read_text())
    man.write_text(json.dumps({**m, "status": "interrupted"}))
    assert main(args + ["--set", "control.eps=0.05", "--steps", "120"]) == 0
    s = json.loads((out / "compare.json").read_text())
    assert s["ran"] == 1 and s["reused"] == 3 and s["twins_ran"] == 0
    assert {(r["scene"], r["pattern"]): r for r in rows(out / "compare.csv")} == new


@pytest.mark.dask
def test_seed_spread_equals_numpy_over_separate_runs(tmp_path, cluster):
    noisy = scene(tmp_path, "noisy", y=0.0, steps=100, extra="[noise]\nsensing = 0.02\n")
    plain = scene(tmp_path, "plain", y=0.0, steps=100)
    out = tmp_path / "out"
    assert main(["compare", str(noisy), str(plain), "--patterns", "e", "--seeds", "0,3,5",
                 "--out", str(out), "--scheduler", str(cluster.file), "--quiet"]) == 0
    table = {r["scene"]: r for r in rows(out / "compare.csv")}
    per_seed = [measured(*separate(tmp_path, noisy, "e", f"noise.seed={s}")) for s in (0, 3, 5)]
    r = table["noisy"]
    assert r["n"] == "3"
    for k in ("reversals_per_robot", "oscillation_near", "min_clearance"):
        v = np.array([float(m[k]) for m in per_seed])
        assert v.std() > 0, k  # the seeds make a difference
        assert float(r[f"{k}_mean"]) == pytest.approx(v.mean(), rel=1e-12)
        assert float(r[f"{k}_std"]) == pytest.approx(v.std(ddof=1), rel=1e-9)
        assert float(r[f"{k}_min"]) == pytest.approx(v.min(), rel=1e-12)
        assert float(r[f"{k}_max"]) == pytest.approx(v.max(), rel=1e-12)
        assert r[f"{k}_n"] == "3"
    # a scene without noise or jitter: a seed changes nothing, it runs once
    assert table["plain"]["n"] == "1" and table["plain"]["min_clearance_std"] == ""
    assert sorted(p.name for p in (out / "cases").iterdir()) == [
        "noisy__e__seed=0", "noisy__e__seed=3", "noisy__e__seed=5", "plain__e"]
    assert "a seed changes nothing" in (out / "summary.md").read_text()


def _means(**by_pattern):
    keys = ("reversals_per_robot", "formation_error_excess_end", "stagnating_max")
    return {p: dict(zip(keys, v)) for p, v in by_pattern.items()}


def test_paper_ranking_on_synthetic_metrics():
    # (d) oscillates less than (a), (c); (e) ends nearer its formation and stalls less
    good = _means(a=(5.0, 0.1, 0), c=(4.0, 0.2, 0), d=(1.0, 0.5, 7), e=(2.0, 0.01, 0))
    verdict, checks = paper_ranking(good)
    assert verdict == "holds" and [ok for _, ok, _ in checks] == [True, True, True]
    # (d) above (c) on oscillation: one claim fails
    partly = _means(a=(5.0, 0.1, 0), c=(0.5, 0.2, 0), d=(1.0, 0.5, 7), e=(2.0, 0.01, 0))
    assert paper_ranking(partly)[0] == "partly holds"
    assert [ok for _, ok, _ in paper_ranking(partly)[1]] == [False, True, True]
    bad = _means(a=(0.5, 0.1, 0), d=(1.0, 0.01, 0), e=(2.0, 0.5, 0))  # a tie counts as not
    assert paper_ranking(bad)[0] == "does not hold"
    assert paper_ranking(_means(a=(1, 1, 1), e=(1, 1, 1)))[0] == "cannot be judged"
    # only (d) and (e): the oscillation claim is not judged, the two others are
    verdict, checks = paper_ranking(_means(d=(1.0, 0.5, 3), e=(2.0, 0.1, 0)))
    assert verdict == "holds" and checks[0][1] is None
    text = ranking_sentence("s", _means(d=(1.0, 0.5, 3), e=(2.0, 0.1, 0)))
    assert text.startswith("The paper's ranking holds on `s`:") and "Not judged: (d) osc" in text
    # higher is better for clearance, lower for oscillation; missing values left out
    assert ranking({"a": 1.0, "d": 3.0, "e": None}, "min_clearance") == ["d", "a"]
    assert ranking({"a": 1.0, "d": 3.0, "e": 0.5}, "reversals_per_robot") == ["e", "a", "d"]


def test_claims_on_patterns_that_never_met_an_obstacle_or_tie_are_not_wins():
    """Catches: a scene without obstacles (or one the swarm never reached) judged
    "does not hold" from zeros, and float noise deciding a claim."""
    never = _means(a=(0.0, 0.0, 0), d=(0.0, 0.0, 0), e=(0.0, 0.0, 0))
    for m in never.values():
        m["robots_near"] = 0
    verdict, checks = paper_ranking(never)
    assert verdict == "cannot be judged"
    assert all(ok is None and "came within D" in why for _, ok, why in checks)
    # one pattern far from every obstacle: the claims that need it are not judged
    one = _means(a=(5.0, 0.1, 0), d=(1.0, 0.5, 7), e=(2.0, 0.01, 0))
    one["a"]["robots_near"] = 0
    assert [ok for _, ok, _ in paper_ranking(one)[1]] == [None, True, True]
    # (e) "nearer its formation" than (d) by 1.7e-8 of 1.4e-7: a tie, not a win
    noise = _means(a=(5.0, 0.1, 0), d=(1.0, -1.399e-07, 7), e=(2.0, -1.231e-07 - 1.7e-8, 0))
    assert [ok for _, ok, _ in paper_ranking(noise)[1]] == [True, False, True]
    assert [ok for _, ok, _ in paper_ranking(_means(
        a=(5.0, 0.1, 0), d=(1.0, 0.5, 7), e=(2.0, 0.4, 0)))[1]] == [True, True, True]


def test_the_same_scene_twice_and_a_bad_set_name_the_scene(tmp_path, capsys):
    """Catches: a scene run twice under two labels; a --set error that does not
    say which of several scenes it concerns."""
    good = scene(tmp_path, "good")
    out = tmp_path / "out"
    again = tmp_path / "sub" / ".." / "good.toml"
    (tmp_path / "sub").mkdir()
    assert main(["compare", str(good), str(again), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "given twice" in err and not out.exists()
    bare = tmp_path / "bare.toml"  # the same scene without its obstacle
    text = good.read_text()
    bare.write_text(text[:text.index("[[obstacles]]")] + text[text.index("[run]"):])
    assert main(["compare", str(bare), str(good), "--set", "obstacles.0.ko=5",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bare) in err and "obstacles.0" in err, err
    assert not out.exists()


def test_parse_seeds():
    assert parse_seeds("3") == (0, 1, 2)
    assert parse_seeds("4, 1,9") == (4, 1, 9)


@pytest.mark.parametrize("args, option", [
    (["--patterns", "a,x"], "--patterns a,x"),
    (["--patterns", "a,a"], "--patterns a,a"),
    (["--seeds", "0"], "--seeds 0"),
    (["--seeds", "1,1"], "--seeds 1,1"),
    (["--seeds", "-2"], "--seeds -2"),
    (["--seeds", "two"], "--seeds two"),
    (["--steps", "0"], "--steps 0"),
    (["--set", "control.eps=-1"], "control.eps"),
    (["--workers", "0"], "--workers"),
    ([], "SCENARIO"),  # no scenario at all
    (["MISSING"], "no such scenario file"),
    (["FOLDER"], "is a folder, not a scenario file"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, option):
    good = scene(tmp_path, "good")
    (tmp_path / "folder.toml").mkdir()
    files = [str(good)] if args and args[0] not in ("MISSING", "FOLDER") else []
    args = [str(tmp_path / "missing.toml") if a == "MISSING" else
            str(tmp_path / "folder.toml") if a == "FOLDER" else a for a in args]
    out = tmp_path / "out"
    assert main(["compare", *files, *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err, err
    assert not out.exists()


@pytest.mark.dask
def test_sweep_over_a_seed_reports_the_spread(tmp_path, cluster):
    from colswarm.experiments.sweep import run_sweep

    base = ('base = "base.toml"\npatterns = ["e"]\nseeds = [0, 1, 2]\n'
            '[overrides]\n"formation.jitter" = 0.05\n[axes]\n"control.eps" = [0.05, 0.1]\n')
    path = write(tmp_path, base, steps=30)
    out = tmp_path / "out"
    run_sweep(path, out, workers=None, scheduler=str(cluster.file), progress=False)
    res = rows(out / "results.csv")
    text = (out / "summary.md").read_text()
    assert "## Spread over `formation.seed`" in text
    lines = [line for line in text.split("## Spread over", 1)[1].splitlines()
             if line.startswith("| ") and "---" not in line]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head[0] == "control.eps"
    col = head.index("min_obstacle_clearance")
    for line in lines[1:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        v = np.array([float(r["min_obstacle_clearance"]) for r in res
                      if float(r["control.eps"]) == float(cells[0])])
        assert len(v) == 3 and v.std() > 0
        sd = v.std(ddof=1)
        places = 1 - int(np.floor(np.log10(sd)))  # the std to two significant digits
        assert places > 0  # (this scene's spread is below 10 d)
        assert cells[col] == f"{v.mean():.{places}f} ± {sd:.{places}f} (3)"
    # without a seed axis there is no such section
    path = write(tmp_path, base.replace("seeds = [0, 1, 2]\n", ""), steps=30)
    run_sweep(path, tmp_path / "out2", workers=None, scheduler=str(cluster.file),
              progress=False)
    assert "Spread over" not in (tmp_path / "out2" / "summary.md").read_text()
    assert "changes nothing here" not in text  # the jitter makes the seed count
    # a seed axis over a scene without jitter or noise: identical runs, said so
    path = write(tmp_path, base.replace('"formation.jitter" = 0.05\n', ""), steps=30)
    run_sweep(path, tmp_path / "out3", workers=None, scheduler=str(cluster.file),
              progress=False)
    text = (tmp_path / "out3" / "summary.md").read_text()
    assert "`formation.seed` changes nothing here: no case has an initial jitter" in text
    res = rows(tmp_path / "out3" / "results.csv")
    assert len({r["min_obstacle_clearance"] for r in res if r["control.eps"] == "0.05"}) == 1


def test_a_forest_scene_gets_a_twin_without_its_circles(tmp_path):
    from colswarm.config import Scenario
    from colswarm.experiments.compare import plan

    forest = ("[[forest]]\ncount = 2\nradius = [0.5, 1.0]\nregion = [8.0, 20.0, -5.0, 5.0]\n"
              "min_gap = 0.5\nseed = 1\nko = 450.0\nsigma_o = 1.5\n")
    path = scene(tmp_path, "trees", extra=forest)
    cmp = plan([path], ["e"])
    (case,), (twin,) = cmp.cases, cmp.twins
    assert case.twin == twin.id
    assert len(Scenario.from_dict(case.scenario).obstacles) == 3  # one listed, two placed
    assert Scenario.from_dict(twin.scenario).obstacles == ()
    assert {k: v for k, v in twin.scenario.items() if k not in ("obstacles", "forest")} == \
        {k: v for k, v in case.scenario.items() if k not in ("obstacles", "forest")}


def test_a_folder_of_other_files_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["compare", str(scene(tmp_path, "good")), "--patterns", "e",
                 "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds no colswarm compare output" in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_oscillation_below_the_noise_floor_is_not_ranked_nor_judged():
    """With noise whose lateral step alone crosses the reversal dead-band (the
    library's trajectory_noisy: actuation 0.01 d = the dead-band, sensing 0.05 d),
    the oscillation measures count the noise: the claim on them is not judged,
    and the paper scenes (no noise) are judged as before."""
    from colswarm import load_scenario
    from colswarm.measures import lateral_noise, noise_floor

    noisy = load_scenario(ROOT / "scenarios" / "trajectory_noisy.toml")
    assert abs(lateral_noise(noisy) - (0.01**2 + 8 * (0.1 * 0.05) ** 2) ** 0.5) < 1e-15
    why = noise_floor(noisy)
    assert why is not None and "1.7 x the reversal dead-band 0.01" in why
    assert noise_floor(load_scenario(ROOT / "scenarios" / "trajectory.toml")) is None
    quiet = noisy.with_overrides({"noise.actuation": 0.001, "noise.sensing": 0.005})
    assert noise_floor(quiet) is None  # a tenth of it: the laws' swerves dominate
    good = _means(a=(5.0, 0.1, 0), c=(4.0, 0.2, 0), d=(1.0, 0.5, 7), e=(2.0, 0.01, 0))
    verdict, checks = paper_ranking(good, why)
    assert verdict == "holds" and checks[0][1] is None and "below the noise floor" in checks[0][2]
    assert [ok for _, ok, _ in checks[1:]] == [True, True]
    assert "Not judged: (d) oscillates less than (a), (b), (c) (reversals_per_robot is below " \
           "the noise floor" in ranking_sentence("s", good, why)


def test_the_summary_of_a_noisy_scene_leaves_its_oscillation_unranked(tmp_path):
    from colswarm.experiments.compare import METRICS, NEAR, plan, write_summary

    cmp = plan([ROOT / "scenarios" / "trajectory_noisy.toml"], ["d", "e"])
    label = cmp.scenes[0].label
    table = {(label, p): {m: {"mean": v, "std": None, "n": 1, "min": v, "max": v}
                          for m, v in zip((*METRICS, NEAR), [1.0 + i for i in range(len(METRICS) + 1)])}
             for i, p in enumerate("de")}
    write_summary(tmp_path, cmp, table, {(label, p): "complete" for p in "de"}, False)
    text = (tmp_path / "summary.md").read_text()
    assert "- `reversals_per_robot`: not ranked, below the noise floor" in text
    assert "- `oscillation_near`: not ranked, below the noise floor" in text
    assert "- `stagnating_max`: (d)" in text  # the other measures are ranked


def _issue_means():
    """The issue's funnel: (e) had 2,388 robot-steps inside the walls against 40
    for (a), but the larger least clearance (-0.67 against -0.78)."""
    return {"a": {"inside_edge_robot_steps": 40, "deepest_penetration": 0.78,
                  "min_clearance": -0.78},
            "e": {"inside_edge_robot_steps": 2388, "deepest_penetration": 0.67,
                  "min_clearance": -0.67}}


def test_safety_ranks_by_robot_steps_inside_not_by_the_least_clearance():
    from colswarm.experiments.compare import safety_ranking, safety_sentence

    means = _issue_means()
    assert ranking({p: means[p]["min_clearance"] for p in means}, "min_clearance") == ["e", "a"]
    assert safety_ranking(means) == [["a"], ["e"]]
    text = safety_sentence(means)
    assert text.startswith("Safety, safest first")
    assert "(a) 40 robot-steps inside" in text and "min_clearance alone would rank (e)" in text
    # equal robot-steps: the shallower penetration is safer; all equal: a tie
    means["e"]["inside_edge_robot_steps"] = 40
    assert safety_ranking(means) == [["e"], ["a"]]
    means["e"].update(deepest_penetration=0.78, min_clearance=-0.78)
    assert safety_ranking(means) == [["a", "e"]]
    assert "(a) 40 robot-steps inside, deepest 0.78 = (e) 40" in safety_sentence(means)


def test_the_tables_carry_safety_a_rank_consistent_digits_and_latex(tmp_path):
    from colswarm.experiments.compare import (
        METRICS,
        NEAR,
        _write_compare_csv,
        latex_tables,
        plan,
        write_summary,
    )

    cmp = plan([ROOT / "scenarios" / "trajectory.toml"], ["a", "e"], seeds=(0, 1, 2))
    label = cmp.scenes[0].label
    means = _issue_means()
    table = {}
    for p in "ae":
        st = {m: {"mean": 1.0, "std": 0.5, "n": 3, "min": 0.5, "max": 1.5} for m in (*METRICS, NEAR)}
        for m, v in means[p].items():
            st[m] = {"mean": v, "std": 0.0, "n": 3, "min": v, "max": v}
        st["reversals_per_robot"] = {"mean": 169.9, "std": 1.087, "n": 3, "min": 169.0, "max": 171.0}
        table[(label, p)] = st
    status = {(label, p): "complete" for p in "ae"}
    _write_compare_csv(tmp_path, cmp, table, status)
    got = {r["pattern"]: r for r in rows(tmp_path / "compare.csv")}
    assert (got["a"]["safety_rank"], got["e"]["safety_rank"]) == ("1", "2")
    assert got["e"]["inside_edge_robot_steps_mean"] == "2388"
    write_summary(tmp_path, cmp, table, status, False)
    text = (tmp_path / "summary.md").read_text()
    assert "169.9 ± 1.1 (3)" in text and "1.087" not in text
    assert "min_clearance alone would rank (e) safest" in text
    tex = latex_tables(cmp, table)
    assert "\\begin{tabular}{lrr}" in tex and "(a) & (e)" in tex
    assert "Robot-steps inside obstacles (edge) (robot-steps) & 40 $\\pm$ 0 & 2388 $\\pm$ 0" in tex
    assert "169.9 $\\pm$ 1.1" in tex and "Deepest penetration [depth [d]]" not in tex and "\\_" not in tex.split("\\caption")[0]


def test_differences_no_physics_would_read_are_ties_not_verdicts():
    """The outsider's scene: (e) 9.707e-05 against (d) 9.293e-05 d of formation
    error left (recovered both) flipped the paper's ranking; 449 against 450
    robot-steps inside ranked safety; a gap inside the seeds' spread decided."""
    from colswarm.experiments.compare import NEAR, safety_ranking

    base = {"reversals_per_robot": 1.0, "stagnating_max": 0, NEAR: 5}
    means = {"d": {**base, "formation_error_excess_end": 9.293e-05},
             "e": {**base, "formation_error_excess_end": 9.707e-05}}
    _verdict, checks = paper_ranking(means)
    claim = next(c for c in checks if c[0].startswith("(e) recovers"))
    assert claim[1] is False and "a tie with (d)" in claim[2]
    means["e"]["formation_error_excess_end"] = 9.293e-05 - 0.02  # better by 2 % of d
    assert next(c for c in paper_ranking(means)[1] if c[0].startswith("(e) recovers"))[1]
    s = {"inside_edge_robot_steps": 449, "deepest_penetration": 0.8189, "min_clearance": -0.82}
    t = {"inside_edge_robot_steps": 450, "deepest_penetration": 0.82, "min_clearance": -0.82}
    assert safety_ranking({"e": s, "d": t}) == [["e", "d"]]
    # a difference the seeds' spread covers: a tie with stats, an order without
    u = {**t, "inside_edge_robot_steps": 470}
    stats = {"e": {"inside_edge_robot_steps": {"mean": 449, "std": 30.0, "n": 2}},
             "d": {"inside_edge_robot_steps": {"mean": 470, "std": 30.0, "n": 2}}}
    assert safety_ranking({"e": s, "d": u}) == [["e"], ["d"]]
    assert safety_ranking({"e": s, "d": u}, stats) == [["e", "d"]]


def test_a_panel_whose_values_are_all_zero_says_so_on_a_0_to_1_axis():
    from colswarm.experiments.compare import METRICS, NEAR, Compare, Scene, compare_figure

    table = {("s", p): {m: {"mean": 0.0 if m == "stagnating_max" else 1.0 + i, "std": None,
                            "n": 1, "min": 0.0, "max": 0.0} for m in (*METRICS, NEAR)}
             for i, p in enumerate("ae")}
    fig = compare_figure(Compare((Scene("s", "s.toml", False),), ("a", "e"), None, (), ()), table)
    axes = [ax for ax in fig.axes if ax.get_title().startswith("Robots stalled")]
    assert len(axes) == 1 and axes[0].get_ylim() == (0.0, 1.0)
    assert "0 for every pattern" in [t.get_text() for t in axes[0].texts]
