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
from tests.experiments.test_reproduce_verdicts import synthetic_run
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
