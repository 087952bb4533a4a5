"""The claim metrics on synthetic trajectories with known answers, and the
reproduce command at small scale."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.controller import Controller
from colswarm.experiments.reproduce import oscillation_index, small
from colswarm.metrics import COLUMNS, STAGNATION_STEPS, MetricsRecorder
from colswarm.world import Contacts
from tests.helpers import ROOT, small_scenario

PLAIN = pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
NONE = Contacts(np.empty((0, 2), dtype=np.intp), np.empty((0, 2), dtype=np.intp))


def feed(sc, states, plain=False):
    """Rows of metrics.csv for a given sequence of states (N, 2)."""
    ctrl = Controller(sc, sc.laws(), plain=plain)
    rec = MetricsRecorder(ctrl, plain=plain)
    rows, prev = [], None
    for k, p in enumerate(states):
        _, geom = ctrl(p)
        u = None if prev is None else p - prev  # the engine followed u exactly
        rows.append(dict(zip(COLUMNS, rec(k, p, geom, NONE, u))))
        prev = p
    return rows


def grid_sc(**obstacle):
    obs = [dict({"x": 10.0, "y": 0.0, "radius": 1.0, "ko": 1.0, "sigma_o": 2.0}, **obstacle)]
    return small_scenario(formation={"ranks": 3, "files": 3, "head_x": 0.0, "center_y": 0.0},
                          obstacles=obs, control={"D": 50.0})


@PLAIN
def test_straight_line_has_zero_oscillation(plain):
    sc = grid_sc()
    q = sc.grid.reference
    rows = feed(sc, [q + [0.3 * k, 0.0] for k in range(30)], plain)
    assert all(r["near_obstacle"] == 9 for r in rows)
    assert all(r["oscillation_near"] == pytest.approx(0.0, abs=1e-12) for r in rows)
    assert rows[-1]["lateral_reversals"] == 0
    # a perfect grid: zero formation error
    assert all(r["formation_error_max"] == pytest.approx(0.0, abs=1e-12) for r in rows)


@PLAIN
def test_zig_zag_has_the_computed_values(plain):
    """Lateral steps +a, -a, +a, ... while moving forward: the second difference
    is |(-a) - (+a)| = 2a at every step from k = 2, and every step from k = 2 is
    a reversal."""
    sc = grid_sc()
    q = sc.grid.reference
    a = 0.1
    ys = np.concatenate([[0.0], np.cumsum([a if k % 2 == 0 else -a for k in range(20)])])
    rows = feed(sc, [q + [0.3 * k, y] for k, y in enumerate(ys)], plain)
    for r in rows[2:]:
        assert r["oscillation_near"] == pytest.approx(2 * a, rel=1e-12)
    assert rows[-1]["lateral_reversals"] == 9 * 19  # 9 robots, reversals at k = 2..20
    assert oscillation_index(np.array([1, 2, 1, 2, 1, 2, 1.0])) == pytest.approx(6.0)
    assert oscillation_index(np.array([1, 1.5, 2, 1.5, 1.0])) == pytest.approx(2.0)


@PLAIN
def test_grid_stopped_in_front_of_a_wall_stagnates(plain):
    sc = grid_sc(x=3.0, radius=1.0)
    q = sc.grid.reference
    states = [q + [min(0.3 * k, 1.0), 0.0] for k in range(STAGNATION_STEPS + 10)]
    rows = feed(sc, states, plain)
    # moving for 4 steps, then stalled: stagnating once 50 stalled steps have passed
    assert rows[STAGNATION_STEPS]["stagnating"] == 0
    assert rows[-1]["stagnating"] == 9
    # the same grid moving on does not stagnate
    rows = feed(sc, [q + [0.3 * k, 0.0] for k in range(STAGNATION_STEPS + 10)], plain)
    assert max(r["stagnating"] for r in rows) == 0


@PLAIN
def test_stall_in_front_of_a_wall_is_upstream_of_its_nearest_point(plain):
    """A slanted wall from (6, -3) (its reference point) to (-4, 3): a grid
    stopped on its upstream side stagnates; the same grid stopped past it (all
    robots' x below the reference x = 6, but downstream of the wall) does not:
    'behind' is the x of p - c(p) < 0, not x_i < x_o."""
    wall = {"shape": "segment", "x": 6.0, "y": -3.0, "vertices": [[0.0, 0.0], [-10.0, 6.0]],
            "radius": 0.1}
    sc = grid_sc(**wall)
    q = sc.grid.reference  # 3 x 3: x = 0, -1, -2; y = -1, 0, 1
    before = [q + [-3.0 + min(0.3 * k, 1.5), 0.0] for k in range(STAGNATION_STEPS + 10)]
    rows = feed(sc, before, plain)
    assert rows[-1]["near_obstacle"] == 9 and rows[-1]["stagnating"] == 9
    past = [q + [3.5 + min(0.3 * k, 2.0), 0.0] for k in range(STAGNATION_STEPS + 10)]
    assert float(np.max(past[-1][:, 0])) < 6.0  # x_i < x_o for every robot
    rows = feed(sc, past, plain)
    assert rows[-1]["near_obstacle"] == 9 and rows[-1]["stagnating"] == 0


def test_small_scale_places_obstacles_proportionally():
    from colswarm.config import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml")
    s = small(sc)
    assert s.n_robots == 400
    assert [o.x for o in s.obstacles] == [o.x for o in sc.obstacles]
    assert [o.y for o in s.obstacles] == pytest.approx([199.5 + 0.2 * (o.y - 199.5)
                                                        for o in sc.obstacles])


@pytest.mark.integration
@pytest.mark.dask
def test_reproduce_small_writes_every_section(tmp_path, capsys):
    from colswarm.cli import main

    out = tmp_path / "rep"
    assert main(["reproduce", "--scale", "small", "--out", str(out), "--quiet",
                 "--scenarios", str(ROOT / "scenarios")]) == 0
    text = (out / "REPORT.md").read_text()
    # the title names the scale and the parameters, and warns that small-scale verdicts
    # may differ from full-scale ones; no verdict is a bare "partly"
    lines = text.splitlines()
    assert lines[0] == "# colswarm reproduction report: small scale, defaults parameters"
    assert lines[2].startswith("> **Warning:** small scale")
    assert "partly" not in text and "does not hold" not in text
    for section in ("## Summary", "## 1. Convergence", "## 2. Oscillation",
                    "## 3. Formation recovery", "## 4. Stability", "## 5. Safety",
                    "## Figures and videos"):
        assert section in text
    summary = text.split("## Summary")[1].split("## 1.")[0]
    verdicts = {line.split("|")[1].strip(): line.split("|")[2].strip()
                for line in summary.splitlines() if line.startswith("| ") and "claim" not in line}
    assert len(verdicts) == 9
    # Fig. 7 in the paper's setting is the target term alone (the robots start in
    # formation): Vg[end] / Vg[0] = (1 - 2 alpha kg)^(2 K) = 0.999^5000 for every
    # pattern at K = 2500 steps, below 1 %: the verdict must be "holds", and the
    # report's ratios must be that number
    assert verdicts["Fig. 7: all patterns converge to the target"] == "holds"
    fig7 = text.split("## 1.")[1].split("**Verdict, Fig. 7")[0]
    ratios = [float(line.split("|")[5]) for line in fig7.splitlines()
              if line.startswith("| (")]
    assert ratios == pytest.approx([0.999 ** 5000] * 5, rel=2e-3)
    # at 400 steps no pattern recovers its formation (the tails pass the last obstacle
    # near step 250): the recovery sub-claims say they cannot be tested here
    recovery = text.split("## 3.")[1].split("## 4.")[0]
    assert recovery.count("| not testable at this scale: no pattern recovers") == 2
    # a first run into a fresh folder ran everything and reused nothing
    assert "reused 0; of Table 2 it ran 30 cells and reused 0" in text
    assert (out / "table2" / "table2.md").is_file()
    assert len(list((out / "videos").glob("*.mp4"))) == 5
    assert (out / "figures" / "stability" / "fig11_spectral_radius.png").is_file()
    assert "Wrote" in capsys.readouterr().out


# ------------------------------------------------------------------ --params
def tiny_scenarios(folder, params="[control]\nsigma_c = 0.3\neps = 0.12\n"):
    """The report's four scenarios at 4 x 4 robots and 20 steps (the paper's files
    otherwise), with a calibrated/params.toml of PARAMS, in FOLDER."""
    from colswarm.config import load_scenario
    from colswarm.experiments.reproduce import SCENARIOS
    from colswarm.experiments.tune import scenario_toml

    folder.mkdir(parents=True, exist_ok=True)
    for name in SCENARIOS:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml").with_overrides(
            {"formation.ranks": 4, "formation.files": 4, "run.steps": 20})
        (folder / f"{name}.toml").write_text(scenario_toml(sc, f"tiny {name}"))
    (folder / "calibrated").mkdir(exist_ok=True)
    (folder / "calibrated" / "params.toml").write_text(params)
    return folder


def test_calibrated_params_are_the_one_file_applied_to_every_scenario():
    """--params calibrated: every scenario of the report carries the values of
    scenarios/calibrated/params.toml (read here with tomllib, not through the
    code under test) and nothing else differs from the defaults' scenarios; the
    fit differs from the defaults, so no calibrated run has a default run's key."""
    import tomllib

    from colswarm.experiments.reproduce import case_key, params_file, plan, scenarios

    root = ROOT / "scenarios"
    fitted = tomllib.loads((root / "calibrated" / "params.toml").read_text())["control"]
    assert set(fitted) >= {"eps", "alpha", "sigma_c", "theta_s", "rho_reading"}
    cal = scenarios(root, "small", params_file("calibrated", root))
    dflt = scenarios(root, "small", params_file("defaults", root))
    assert cal.keys() == dflt.keys()
    for name in cal:
        c, d = cal[name].to_dict(), dflt[name].to_dict()
        for k, v in fitted.items():
            assert c["control"][k] == v, (name, k)
        assert c["control"]["sigma_c"] != d["control"]["sigma_c"]
        c["control"] = {k: v for k, v in c["control"].items() if k not in fitted}
        d["control"] = {k: v for k, v in d["control"].items() if k not in fitted}
        assert c == d, name
    keys_cal = {case_key(x) for x in plan(cal, ROOT / "x")}
    keys_dflt = {case_key(x) for x in plan(dflt, ROOT / "x")}
    assert len(keys_cal) == len(keys_dflt) == 30 and not keys_cal & keys_dflt


@pytest.mark.parametrize("params, rule", [
    ("nonsense", "'defaults', 'calibrated' or a parameter file"),
    ("missing.toml", "no parameter file"),
    ("[control]\nsigma_c = -1.0\n", "control.sigma_c"),
    ("[control]\nno_such = 1.0\n", "no_such"),
    ("[control]\nsigma_c = \"wide\"\n", "control.sigma_c"),
    ("[run]\nsteps = 3\n", "one [control] table"),
    ("[control]\n", "sets no parameter"),
    ("[control]\nsigma_c = [0.1, 0.2]\n", "control.sigma_c: must be a single value"),
])
@pytest.mark.parametrize("command", ["reproduce", "table2"])
def test_bad_params_exit_2_naming_the_rule_and_write_nothing(tmp_path, capsys, params, rule,
                                                              command):
    from colswarm.cli import main

    scen = tiny_scenarios(tmp_path / "s")
    if params not in ("nonsense", "missing.toml"):
        (tmp_path / "bad.toml").write_text(params)
        params = str(tmp_path / "bad.toml")
    out = tmp_path / "out"
    where = (["--scenarios", str(scen)] if command == "reproduce"
             else ["--scenario", str(scen / "stability.toml")])
    assert main([command, *where, "--out", str(out), "--params", params, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert rule in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.integration
def test_reproduce_params_calibrated_runs_carry_the_values(tmp_path, capsys):
    """Every run of `reproduce --params calibrated` (and every Table 2 cell) was
    made from the parameter file's values: its manifest's scenario holds them,
    the report says so; a defaults report into the same folder reuses none of
    those runs (content keys), and its runs carry the files' own values."""
    import csv
    import json

    from colswarm.cli import main
    from colswarm.experiments.reproduce import plan, scenarios
    from colswarm.experiments.table2 import case_key, cases

    scen = tiny_scenarios(tmp_path / "s")
    out = tmp_path / "rep"
    argv = ["reproduce", "--scale", "full", "--scenarios", str(scen), "--out", str(out),
            "--quiet", "--no-videos", "--workers", "1"]
    assert main([*argv, "--params", "calibrated"]) == 0
    assert "Parameters: **calibrated**" in capsys.readouterr().out
    text = (out / "REPORT.md").read_text()
    assert "`control.sigma_c` = 0.3" in text and "`control.eps` = 0.12" in text
    names = [c[0] for c in plan(scenarios(scen, "full"), out)]
    assert len(names) == 30
    for name in names:
        sc = json.loads((out / "runs" / name / "manifest.json").read_text())["scenario"]
        assert (sc["control"]["sigma_c"], sc["control"]["eps"]) == (0.3, 0.12), name
    stab = scenarios(scen, "full", scen / "calibrated" / "params.toml")["stability"]
    assert stab.control.sigma_c == 0.3
    with open(out / "table2" / "table2.csv", newline="") as fh:
        keys = {r["run_key"] for r in csv.DictReader(fh)}
    assert keys == {case_key(stab, c, None, 1) for c in cases()}
    # the defaults into the same folder: nothing of the calibrated report is reused
    assert main([*argv, "--params", "defaults"]) == 0
    assert "Parameters: **defaults**" in capsys.readouterr().out
    text = (out / "REPORT.md").read_text()
    assert "ran 30 of 30 runs and reused 0; of Table 2 it ran 30 cells and reused 0" in text
    for name in names:
        sc = json.loads((out / "runs" / name / "manifest.json").read_text())["scenario"]
        assert (sc["control"]["sigma_c"], sc["control"]["eps"]) == (0.1, 0.1), name


def test_table2_params_calibrated_uses_the_values(tmp_path, capsys):
    """`colswarm table2 --params calibrated` runs the cells of the scenario with
    the parameter file's values (the content keys of that scenario, and none of
    the defaults')."""
    import csv

    from colswarm.cli import main
    from colswarm.config import load_scenario
    from colswarm.experiments.table2 import case_key, cases

    scen = tiny_scenarios(tmp_path / "s")
    base = load_scenario(scen / "stability.toml")
    tables = {}
    for params in ("calibrated", "defaults"):
        out = tmp_path / params
        assert main(["table2", "--scenario", str(scen / "stability.toml"), "--out", str(out),
                     "--params", params, "--quiet", "--workers", "1"]) == 0
        with open(out / "table2.csv", newline="") as fh:
            tables[params] = {r["run_key"]: float(r["max_spectral_radius"])
                              for r in csv.DictReader(fh)}
        note = (out / "table2.md").read_text().split("\n\n")[-1]
        assert note.startswith(f"Parameters: **{params}**"), note
        assert ("`control.sigma_c` = 0.3" in note) == (params == "calibrated")
    cal = base.with_overrides({"control.sigma_c": 0.3, "control.eps": 0.12})
    assert set(tables["calibrated"]) == {case_key(cal, c, None, 1) for c in cases()}
    assert set(tables["defaults"]) == {case_key(base, c, None, 1) for c in cases()}


@pytest.mark.integration
def test_reproduce_seeds_2_reports_the_mean_of_the_two_runs(tmp_path, capsys):
    """`reproduce --seeds 2`: every run twice, from starts jittered by 0.01 d with
    formation.seed 0 and 1 (their manifests say so), each measure the mean ±
    sample std of the two runs' (here the formation error at the end, read from
    the two runs' metrics.csv), n = 2, every sub-claim with the seeds it held
    in; the same command again reuses all 60 runs and 60 Table 2 cells."""
    import csv
    import json
    import statistics

    from colswarm.cli import main

    scen = tiny_scenarios(tmp_path / "s")
    out = tmp_path / "rep"
    argv = ["reproduce", "--scale", "full", "--scenarios", str(scen), "--out", str(out),
            "--quiet", "--no-videos", "--workers", "1", "--seeds", "2"]
    assert main(argv) == 0
    text = (out / "REPORT.md").read_text()
    assert text.splitlines()[0] == ("# colswarm reproduction report: full scale, defaults "
                                    "parameters, 2 seeds (jittered starts)")
    ends = []
    for seed in (0, 1):
        run = out / "runs" / f"seed-{seed}" / "trajectory-a-detect"
        formation = json.loads((run / "manifest.json").read_text())["scenario"]["formation"]
        assert (formation["seed"], formation["jitter"]) == (seed, 0.01)
        with open(run / "metrics.csv", newline="") as fh:
            ends.append(float(list(csv.DictReader(fh))[-1]["formation_error_mean"]))
        assert (out / "table2" / f"seed-{seed}" / "table2.csv").is_file()
    assert ends[0] != ends[1]  # the seeds' starts differ
    mean, std = statistics.mean(ends), statistics.stdev(ends)
    recovery = text.split("## 3.")[1].split("**Verdict")[0]
    row = next(line for line in recovery.splitlines() if line.startswith("| (a) |"))
    assert row.split(" | ")[4] == f"{mean:.3g} ± {std:.2g} (n = 2)"
    subs = [line for line in text.splitlines()
            if line.startswith("| (") and ("holds in" in line or "fails" in line)]
    assert subs and all(" of 2 seeds" in line for line in subs)
    capsys.readouterr()
    assert main(argv) == 0
    text = (out / "REPORT.md").read_text()
    assert "ran 0 of 60 runs and reused 60; of Table 2 it ran 0 cells and reused 60" in text
