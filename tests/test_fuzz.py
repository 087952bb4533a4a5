"""Property-based fuzzing of scenario files: valid and invalid TOML documents
(wrong types, out-of-range values, unknown keys, empty or huge grids, NaN and
inf literals, obstacles over the formation) either fail with a one-line error
and exit code 2 - never a traceback - or run three steps to the outcome the
numpy reference predicts: diverged (with a message the records confirm) where
the reference integrator exceeds run.max_step, complete where it does not."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from colswarm.cli import main
from colswarm.config import Scenario
from colswarm.records import read_run
from tests import helpers

f = st.floats
VALID = {  # a valid value for each field (hostile ones are mixed in below)
    "formation": {"ranks": st.integers(1, 4), "files": st.integers(1, 4), "spacing": f(0.2, 2),
                  "head_x": f(-10, 10), "center_y": f(-10, 10), "jitter": f(0, 0.5),
                  "seed": st.integers(0, 10),
                  "shape": st.sampled_from(["grid", "grid", "wedge", "hex", "line"]),
                  "count": st.integers(1, 6), "half_angle": f(1, 90), "angle": f(0, 90)},
    "robot": {"radius": f(0.01, 0.3)},
    "control": {"pattern": st.sampled_from("abcde"),
                "weight": st.sampled_from(["pattern", "7", "19", "20", "21"]),
                "potential": st.sampled_from(["pattern", "circular", "angle", "elliptic"]),
                "eps": f(0.01, 0.9), "alpha": f(0.001, 0.1), "kg": f(0, 1), "kc": f(0, 10),
                "sigma_c": f(0.01, 1), "rho": f(0.5, 60), "sigma": f(0, 2), "D": f(0, 20),
                "kx": f(0, 0.2), "ky": f(0, 0.2), "cs": f(0.1, 3), "theta_s": f(0.1, 3.14),
                "c0": st.sampled_from(["continuous", "printed"]), "cutoff_tol": f(1e-15, 1e-6)},
    "target": {"mode": st.sampled_from(["common", "per_rank"]), "xg": f(-50, 50)},
    "run": {"steps": st.integers(0, 3), "record_every": st.integers(1, 3),
            "contacts": st.sampled_from(["detect", "resolve"]), "substeps": st.integers(1, 4),
            "max_step": st.one_of(f(0.1, 1e4), f(1e-3, 0.5))},  # small: divergence plausible
}
OBSTACLE = {"x": f(-5, 10), "y": f(-5, 5), "radius": f(0.1, 3), "ko": f(0, 1000),
            "sigma_o": f(0.1, 3)}
UNKNOWN = ["rankz", "colour", "gain", "shapes"]

numbers = st.one_of(
    st.integers(-3, 8),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-5, 5),
    st.sampled_from([0.0, 1e-300, 1e300, -0.0, math.pi / 3, 10_000_000]),
)
words = st.sampled_from(["a", "b", "c", "d", "e", "f", "7", "19", "20", "21", "pattern", "circular",
                         "angle", "elliptic", "common", "per_rank", "detect", "resolve",
                         "continuous", "printed", "", "x" * 50])
values = st.one_of(numbers, words, st.booleans(), st.lists(st.integers(0, 3), max_size=3))


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def field(draw, valid, hostile=True):
    """A valid value most of the time, else anything (wrong type, NaN, out of range)."""
    return draw(valid) if not hostile or draw(st.integers(0, 29)) else draw(values)


@st.composite
def scenario_text(draw, hostile=True):
    """A scenario file; ``hostile=False``: every key valid and present when
    drawn (so that most files run, and their outcome can be predicted)."""
    lines = []
    if draw(st.booleans()):
        name = draw(words) if not hostile or draw(st.integers(0, 9)) else draw(numbers)
        lines.append(f"name = {toml_value(name)}")
    for section, keys in VALID.items():
        if section != "formation" and not draw(st.booleans()):
            continue
        lines.append(f"[{section}]")
        chosen = draw(st.lists(st.sampled_from(list(keys)), unique=True, max_size=5))
        if section == "formation":  # keep the grid small unless the draw says otherwise
            chosen = ["ranks", "files"] + [k for k in chosen if k not in ("ranks", "files")]
        for key in chosen:
            if hostile and section == "formation" and key in ("ranks", "files") and draw(
                    st.integers(0, 19)) == 0:
                v = draw(st.sampled_from([0, -1, 10_000_000]))  # empty or huge grids
            else:
                v = field(draw, keys[key], hostile)
            lines.append(f"{key} = {toml_value(v)}")
        if hostile and draw(st.integers(0, 14)) == 0:
            lines.append(f"{draw(st.sampled_from(UNKNOWN))} = 1")
    for _ in range(draw(st.integers(0, 2))):
        lines.append("[[obstacles]]")
        for key, valid in OBSTACLE.items():
            if not hostile or draw(st.integers(0, 19)):  # now and then a required key is missing
                lines.append(f"{key} = {toml_value(field(draw, valid, hostile))}")
    if hostile and draw(st.integers(0, 19)) == 0:
        lines.append(draw(st.sampled_from(["[formation", "x = ", "= 3", "[[run]]\nsteps = 1"])))
    return "\n".join(lines) + "\n"


scenario_files = st.one_of(scenario_text(), scenario_text(hostile=False))


def expected_outcome(path, steps=3):
    """The outcome the file must have, from the numpy reference alone: (None,
    None, 0) for bad input (exit code 2 expected); else (scenario, k, far): k
    the step at which |u[k]| first exceeds run.max_step (or is not finite)
    along the reference integrator p[k + 1] = p[k] + u[k] (8), None if no step
    k < steps does; far the largest |coordinate| / engine cell the robots
    reach on the way.  In detect mode the engine is that integrator, so k is
    the run's divergence step; in resolve mode only k = 0 is certain (the
    engine moves the robots differently afterwards)."""
    from colswarm.config import ScenarioError, load_scenario
    from colswarm.controller import Controller
    from colswarm.simulate import initial_positions

    try:
        sc = load_scenario(path).with_overrides({"run.steps": steps})
        ctrl = Controller(sc, sc.laws(), plain=True)
    except ScenarioError:
        return None, None, 0.0
    cell = max(4.0 * sc.robot.radius, 1.5 * sc.formation.spacing)  # as Simulation sets it
    p = initial_positions(sc)
    far = float(np.abs(p).max()) / cell
    for k in range(steps):
        u = ctrl(p)[0].u
        norms = np.hypot(u[:, 0], u[:, 1])
        if not np.isfinite(norms).all() or norms.max() > sc.run.max_step:
            return sc, k, far
        p = p + u
        far = max(far, float(np.abs(p).max()) / cell)
    return sc, None, far


# pymunk's spatial hash loops over int cell indices: a robot 2^31 cells from
# the origin makes it spin for ever (test_far_from_the_origin_runs_or_is_rejected);
# colswarm refuses scenes beyond HASH_CELLS cells and stops a run (runaway) before
# a robot is stepped past them, which the reference integrator here does not model
from colswarm.config import HASH_CELLS as HASH_LIMIT


def check_fuzzed(tmp_path_factory, text):
    tmp = tmp_path_factory.mktemp("fuzz")
    path = tmp / "s.toml"
    path.write_text(text)
    sc, expected, far = expected_outcome(path)
    assume(not far > HASH_LIMIT)  # a known hang of the engine, tested on its own
    helpers.FUZZ_CASES[0] += 1
    # a few steps on a small grid: the file's own grid is kept when it is small
    import io
    from contextlib import redirect_stderr, redirect_stdout

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(["run", str(path), "--quiet", "--out", str(tmp / "run"), "--steps", "3"])
    msg = err.getvalue()
    if code == 2:
        assert msg.startswith("colswarm: error: ") and msg.count("\n") == 1, msg
        assert not (tmp / "run").exists()
        return
    assert code in (0, 1), (code, msg)
    assert sc is not None, msg  # the reference accepts what the command ran
    exact = sc.run.contacts == "detect" or expected == 0  # see expected_outcome
    run = read_run(tmp / "run")
    man, metrics = run["manifest"], run["metrics"]
    assert Scenario.from_dict(man["scenario"]) == sc  # it ran the file, with 3 steps
    if code == 1:
        assert man["status"] == "diverged" and msg == f"colswarm: {man['message']}\n", msg
        k = helpers.check_divergence(sc, man["message"], metrics, run["positions"],
                                      run["steps"])
        if exact:
            assert k == expected, (man["message"], expected)
    else:
        # complete: every step k < 3 passed the divergence check
        assert not exact or expected is None, f"the reference diverges at step {expected}"
        assert man["status"] == "complete" and msg == "", msg
        assert metrics["step"].tolist() == [0, 1, 2, 3]
        assert run["steps"][-1] == 3 and np.isfinite(run["positions"]).all()
        if sc.run.contacts == "detect":  # step_max is |u[k - 1]| exactly there
            assert np.all(metrics["step_max"][1:] <= sc.run.max_step)


SETTINGS = {"deadline": None,
            "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                      HealthCheck.filter_too_much]}


@settings(max_examples=120, **SETTINGS)
@given(text=scenario_files)
@pytest.mark.integration
def test_fuzzed_scenarios_run_or_fail_with_one_line(tmp_path_factory, text):
    """Bad input: one line, exit code 2, nothing written.  Otherwise a run
    folder whose status is justified: diverged only with a documented message
    that the records and the numpy reference confirm, at the step where the
    reference integrator first exceeds run.max_step (detect mode; resolve
    mode: when that is step 0), and complete only where the reference does not
    diverge, with every step within bounds."""
    check_fuzzed(tmp_path_factory, text)


@pytest.mark.slow
@settings(max_examples=1000, **SETTINGS)
@given(text=scenario_files)
def test_fuzzed_scenarios_many(tmp_path_factory, text):
    """The same with 1000 generated files."""
    check_fuzzed(tmp_path_factory, text)


@pytest.mark.parametrize("text", [
    "[formation]\nranks = 3\nfiles = 1\nhead_x = -1e10\n",  # beyond MAX_COORD
    # within MAX_COORD, but 6e9 hash cells of max(4 r, 1.5 d) = 1.5e-3 from the origin
    "[formation]\nranks = 3\nfiles = 1\nhead_x = -9e6\nspacing = 1e-3\n[robot]\nradius = 1e-4\n",
])
@pytest.mark.subprocess
def test_far_from_the_origin_runs_or_is_rejected(tmp_path, text):
    """A formation beyond the engine's hash range (far out, or with a tiny cell)
    is rejected with a one-line error naming the field, quickly (not a hang)."""
    import subprocess
    import sys

    path = tmp_path / "far.toml"
    path.write_text(text)
    try:
        proc = subprocess.run([sys.executable, "-m", "colswarm.cli", "run", str(path), "--quiet",
                               "--out", str(tmp_path / "run"), "--steps", "3"],
                              capture_output=True, text=True, timeout=20, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("colswarm run did not finish in 20 s")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("colswarm: error: ") and proc.stderr.count("\n") == 1
    assert "formation." in proc.stderr
