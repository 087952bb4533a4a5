"""Results are reused only when the inputs that made them are the same (by
content, never by name); the reproduction's verdicts on synthetic metrics with
known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colswarm.config import Scenario
from colswarm.records import reusable, run_key, write_run
from colswarm.simulate import Simulation
from tests.helpers import small_scenario


def test_the_content_key_follows_what_decides_the_records():
    sc = small_scenario()
    k = run_key(sc)
    assert k == run_key(Scenario.from_dict(sc.to_dict()))
    # labels and checkpointing do not change the records
    assert run_key(sc.with_overrides({"run.checkpoint_every": 7})) == k
    assert run_key(Scenario.from_dict({**sc.to_dict(), "name": "other",
                                       "description": "x"})) == k
    # every input that does changes the key
    for over in ({"control.pattern": "a"}, {"run.contacts": "resolve"}, {"run.steps": 21},
                 {"run.record_every": 2}, {"obstacles.0.ko": 451.0}, {"formation.seed": 1},
                 {"control.eps": 0.1 + 1e-15}, {"control.rho_reading": "all-weights"},
                 {"control.rho_reading": "sensing"}):
        assert run_key(sc.with_overrides(over)) != k, over
    assert run_key(sc, stability_every=1) != k
    assert run_key(sc, steps=21) == run_key(sc.with_overrides({"run.steps": 21}))


def test_the_default_rho_reading_keeps_the_keys_of_older_runs():
    """control.rho_reading came later; at its default the key is computed
    without it, as before, so the run folders made before stay reusable."""
    import hashlib
    import json

    from colswarm.records import NUMERICS_VERSION, _own_version

    sc = small_scenario()
    data = sc.to_dict()
    del data["name"], data["description"]
    del data["control"]["rho_reading"]
    del data["run"]["checkpoint_every"]
    payload = {"scenario": data, "stability_every": None, "numerics": NUMERICS_VERSION,
               "colswarm": _own_version()}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    assert run_key(sc) == hashlib.sha256(text.encode()).hexdigest()


def test_reusable_only_for_an_ended_run_of_the_same_inputs(tmp_path):
    sc = small_scenario()
    folder = write_run(Simulation(sc).run(), tmp_path / "run")
    key = run_key(sc)
    assert reusable(folder, key)[0]
    ok, why = reusable(folder, run_key(sc.with_overrides({"run.steps": 10})))
    assert not ok and "other inputs" in why
    ok, why = reusable(tmp_path / "none", key)
    assert not ok and "no run" in why
    man = json.loads((folder / "manifest.json").read_text())
    for status in ("running", "interrupted", "failed"):
        (folder / "manifest.json").write_text(json.dumps({**man, "status": status}))
        ok, why = reusable(folder, key)
        assert not ok and status in why
    (folder / "manifest.json").write_text(json.dumps({**man, "status": "diverged"}))
    assert reusable(folder, key)[0]  # deterministic: it would diverge again
    (folder / "manifest.json").write_text(json.dumps(man))
    (folder / "metrics.csv").unlink()
    assert not reusable(folder, key)[0]


def test_table2_reuses_cells_by_content_key(tmp_path):
    from colswarm.experiments.table2 import run_table2

    sc = Scenario.from_dict({
        "formation": {"ranks": 4, "files": 4, "head_x": 0.0, "center_y": 0.0},
        "target": {"xg": 60.0},
        "obstacles": [{"x": 4.0, "y": 0.4, "radius": 1.0, "ko": 6000.0, "sigma_o": 2.75}],
        "run": {"steps": 6}})
    out = tmp_path / "t2"
    md, counts = run_table2(sc, out, 1, None, 2, progress=False)
    assert counts == {"ran": 30, "reused": 0}
    first = (out / "table2.csv").read_text()
    md2, counts = run_table2(sc, out, 1, None, 2, progress=False)
    assert counts == {"ran": 0, "reused": 30} and md2 == md
    assert (out / "table2.csv").read_text() == first  # the same cells, rewritten as they were
    # other steps: every cell is recomputed, and the values are those of 8 steps
    _, counts = run_table2(sc, out, 1, 8, 2, progress=False)
    assert counts == {"ran": 30, "reused": 0}
    # one edited key: only that cell is recomputed
    lines = (out / "table2.csv").read_text().splitlines()
    lines[3] = lines[3][:-4] + "beef"
    (out / "table2.csv").write_text("\n".join(lines) + "\n")
    _, counts = run_table2(sc, out, 1, 8, 2, progress=False)
    assert counts == {"ran": 1, "reused": 29}
    # the other scope (every analysed step solved) made other records: no reuse,
    # and the same maxima
    import csv

    def cells():
        with open(out / "table2.csv", newline="") as fh:
            return {(r["pattern"], r["column"]): r for r in csv.DictReader(fh)}

    some = cells()
    _, counts = run_table2(sc, out, 1, 8, 2, progress=False, scope="all")
    assert counts == {"ran": 30, "reused": 0}
    every = cells()
    for k, r in every.items():
        assert float(some[k]["max_spectral_radius"]) == pytest.approx(
            float(r["max_spectral_radius"]), rel=1e-6)
        assert int(r["solved_steps"]) == int(r["analysed_steps"]) == 5  # steps 0, 2, .., 8
        assert int(some[k]["analysed_steps"]) == 5


# ------------------------------------------------------------- verdicts
P = "abcde"


def synthetic_run(n=50, status="complete", **cols):
    """A run dict like read_run's, with every metric column; ``cols`` override."""
    steps = np.arange(n, dtype=float)
    m = {"step": steps, "formation_error_mean": np.full(n, 0.1),
         "formation_error_max": np.full(n, 0.2), "min_robot_distance": np.full(n, 0.9),
         "min_obstacle_clearance": np.full(n, 1.0), "contacts_robot_robot": np.zeros(n),
         "contacts_robot_obstacle": np.zeros(n), "Vg": 100.0 * 0.9 ** steps,
         "head_x_mean": steps, "step_max": np.full(n, 0.1),
         "engine_correction_max": np.zeros(n), "engine_corrections": np.zeros(n),
         "x_min": np.linspace(0.0, 200.0, n),  # the tail passes the last obstacle
         "near_obstacle": np.zeros(n),
         "oscillation_near": np.zeros(n), "lateral_reversals": np.zeros(n),
         "ever_near": np.full(n, 10.0), "stagnating": np.zeros(n)}
    m.update({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    return {"metrics": m, "manifest": {"status": status, "steps": n - 1},
            "positions": np.zeros((2, 3, 2)), "steps": np.array([0, n - 1])}


def synthetic_report(tmp_path, reversals, vg_up=(), rho_max=None, rho_wiggle=(), t2_best="e",
                     fe_end=None, stagnating=()):
    from colswarm.config import load_scenario
    from colswarm.experiments.reproduce import report
    from tests.helpers import ROOT

    scs = {n: load_scenario(ROOT / "scenarios" / f"{n}.toml") for n in
           ("trajectory", "stability", "convergence", "convergence_perturbed")}
    runs = {}
    rho_max = rho_max or {"a": 2.0, "b": 50.0, "c": 30.0, "d": 1.8, "e": 1.5}
    for p in P:
        n = 50
        near = np.zeros(n)
        near[10:30] = 5
        fe = np.full(n, 0.1)
        if fe_end and p in fe_end:
            fe[-1] = fe_end[p]
        runs[f"trajectory-{p}-detect"] = synthetic_run(
            lateral_reversals=np.full(n, 10.0 * reversals[p]), near_obstacle=near,
            oscillation_near=np.full(n, 0.01 * reversals[p]), formation_error_mean=fe,
            stagnating=np.full(n, 3.0 if p in stagnating else 0.0))
        runs[f"trajectory-{p}-resolve"] = synthetic_run()
        runs[f"trajectory-{p}-free"] = synthetic_run()
        vg = 100.0 * 0.8 ** np.arange(n)
        if p in vg_up:
            vg[20] = vg[19] * 1.5  # Vg rises once
        runs[f"convergence-{p}"] = synthetic_run(Vg=vg)
        runs[f"convergence_perturbed-{p}"] = synthetic_run(
            Vg=vg, formation_error_mean=np.geomspace(0.3, 0.001, n))
        series = np.linspace(1.0, rho_max[p], 40)
        if p in rho_wiggle:
            series = 1.0 + (rho_max[p] - 1.0) * (np.arange(40) % 2)
        runs[f"stability-{p}"] = {**synthetic_run(), "stability": {
            "step": np.arange(40.0), "spectral_radius": series}}
    cols = ["ko=1000", "rho=5"]
    t2 = {(p, c): (1.0 if p == "e" else 2.0) for p in P for c in cols}
    if t2_best != "e":
        t2[(t2_best, "ko=1000")] = 0.5  # beats (e) in one column
    text = report(tmp_path, scs, runs, "(table)\n", t2, [], [], "synthetic", 1.0)
    summary = text.split("## Summary")[1].split("## 1.")[0]
    return {line.split("|")[1].strip(): line.split("|")[2].strip()
            for line in summary.splitlines() if line.startswith("| ") and "claim" not in line}


# (the report's verdicts on synthetic runs: tests/experiments/test_reproduce_verdicts.py)


@pytest.mark.parametrize("ratio, verdict", [(0.5, "does not hold"), (0.01, "holds")])
def test_perturbed_convergence_needs_the_formation_to_recover(tmp_path, ratio, verdict):
    from colswarm.experiments.reproduce import CONVERGED_FORMATION, convergence_measures

    n = 40
    run = synthetic_run(n, Vg=100 * 0.8 ** np.arange(n),
                        formation_error_mean=np.linspace(0.3, 0.3 * ratio, n))
    c = convergence_measures(run)
    assert c["fe_ratio"] == pytest.approx(ratio)
    assert (c["fe_ratio"] <= CONVERGED_FORMATION) == (verdict == "holds")
