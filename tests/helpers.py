"""What the tests share (imported as ``from tests.helpers import ...``): the
repository's root, the scenario and sweep files, small scenarios built in code
(no files needed), the forms of a divergence message and their check.
tests/conftest.py holds only pytest's fixtures and hooks."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from colswarm.config import Scenario

ROOT = Path(__file__).resolve().parents[1]
#: pandas is an optional extra (colswarm[data]): the examples of to_dataframe need it
HAVE_PANDAS = importlib.util.find_spec("pandas") is not None


def needs_pandas(examples: str) -> bool:
    """Whether doctest examples call to_dataframe (and so cannot run without pandas)."""
    return "to_dataframe(" in examples
# scenario files; sweep and study files (colswarm tune) name a base scenario
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if "sweep" not in p.name
                   and not re.search(r'(?m)^base\s*=', p.read_text()))
SWEEPS = sorted((ROOT / "scenarios").glob("*sweep*.toml"))
FUZZ_CASES = [0]  # scenario documents tried by the scenario fuzzing (conftest reports it)


#: the target and the obstacle of small_scenario as scenario-file text, for the
#: tests that write scenario files (each adds its own [formation] and [run])
SMALL_SCENE = """
[target]
xg = 60.0
[[obstacles]]
x = 6.0
y = 0.4
radius = 1.0
ko = 450.0
sigma_o = 1.5
"""

def small_scenario(**sections: dict) -> Scenario:
    """A 6 x 6 grid heading +x at an obstacle placed just ahead of it (off the
    centre line, so detection, angles and the elliptic widths all vary), the
    other parameters those of Table 1."""
    data: dict = {
        "name": "small",
        "formation": {"ranks": 6, "files": 6, "head_x": 0.0, "center_y": 0.0},
        "target": {"xg": 60.0},
        "obstacles": [{"x": 6.0, "y": 0.4, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5}],
        "run": {"steps": 20},
    }
    for key, value in sections.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    return Scenario.from_dict(data, "small")


# the forms of a divergence message (colswarm.simulate.step_problem and the loop)
DIVERGED = re.compile(
    r"diverged at step (?P<step>\d+): (?:"
    r"robot (?P<robot>\d+) \((?:rank (?P<rank>\d+), file (?P<file>\d+)"
    r"|(?P<shape>wedge|hex|line|file), (?P<hops>\d+) hops from a leader)\): (?:"
    r"\|u\| = (?P<norm>\S+) exceeds run\.max_step = (?P<bound>\S+) "
    r"\(largest term (?P<term>u[fgco]), \|(?P=term)\| = (?P<term_norm>\S+)\)"
    r"|u is not finite \((?P<bad>u[fgco]) = \[.*\]\))"
    r"|the engine returned non-finite positions)")


def check_divergence(sc: Scenario, message: str, metrics: dict, positions: np.ndarray,
                     frame_steps: np.ndarray) -> int:
    """A diverged run's records justify its message: the message has a
    documented form; the records stop at its step k (metrics rows 0..k, the
    last frame the state of step k, all finite); every recorded step before
    it was within run.max_step (detect mode: step_max is |u| exactly); and
    the numpy reference controller, evaluated afresh at the last frame, gives
    the robot, the |u|, the bound and the term the message names.  Returns k."""
    from colswarm.controller import Controller

    m = DIVERGED.fullmatch(message)
    assert m is not None, message
    k = int(m["step"])
    assert metrics["step"].tolist() == list(range(k + 1)), message
    assert frame_steps[-1] == k and np.isfinite(positions).all()
    bound = sc.run.max_step
    if sc.run.contacts == "detect":
        assert np.all(metrics["step_max"][1:] <= bound), message
    u_terms, _ = Controller(sc, sc.laws(), plain=True)(positions[-1])
    u = u_terms.u
    norms = np.hypot(u[:, 0], u[:, 1])
    if m["robot"] is None:  # the engine's positions, not u, went non-finite
        assert np.isfinite(norms).all() and norms.max() <= bound, message
        return k
    i = int(m["robot"])
    assert i < sc.n_robots
    if sc.formation.shape == "grid":
        assert divmod(i, sc.formation.files) == (int(m["rank"]), int(m["file"]))
    else:
        assert (m["shape"], int(m["hops"])) == (sc.formation.shape, sc.graph.rank[i])
    if m["bad"] is not None:
        assert not np.isfinite(getattr(u_terms, m["bad"])[i]).all(), message
        return k
    assert float(m["bound"]) == pytest.approx(bound, rel=1e-5)
    assert np.isfinite(norms).all(), message  # else the message would say "not finite"
    assert norms[i] == pytest.approx(float(m["norm"]), rel=1e-3) and norms[i] > bound, message
    assert norms[i] >= norms.max() * (1 - 1e-9), message  # the robot with the largest step
    term = {t: float(np.hypot(*getattr(u_terms, t)[i])) for t in u_terms.TERMS}
    assert term[m["term"]] == pytest.approx(float(m["term_norm"]), rel=1e-3), message
    assert term[m["term"]] >= max(term.values()) * (1 - 1e-9), message
    return k


def result_metrics(r) -> dict:
    """A RunResult's metrics as {column: values}, like records.read_run's."""
    from colswarm.metrics import COLUMNS

    return {name: r.metrics[:, i] for i, name in enumerate(COLUMNS)}
