"""Property-based fuzzing of the public Python API (issue #26, item 2): random
argument values, types and shapes thrown at every entry point of
colswarm.simulate.Simulation (the constructor, run, step, steps, state, set,
result, close, run's resume=) on a 3 x 3 scenario of a few steps.  Each call
either works or raises ValueError or TypeError (ScenarioError is a ValueError);
a step may also end in Diverged, and run() after stepping says so
and any call after run() say so (RuntimeError, documented).  Never another exception, never a crash: the fuzz
runs in a subprocess under Python's fault handler, so that a segfault or a
heap abort (what a short array written past by a compiled kernel gave) fails
the test with the trace instead of killing the test session.

Fails if any entry point lets an argument through to pymunk or a kernel that
then raises a raw error (IndexError, KeyError, AttributeError, ...) or
corrupts memory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.helpers import ROOT, small_scenario

INNER = "COLSWARM_API_FUZZ_INNER"
inner = pytest.mark.skipif(os.environ.get(INNER) != "1",
                           reason="run by test_api_fuzz_under_the_fault_handler in a subprocess")
pytestmark = pytest.mark.slow
FUZZ = settings(max_examples=int(os.environ.get("COLSWARM_API_FUZZ_EXAMPLES", "200")),
                deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])


@pytest.mark.skipif(os.environ.get(INNER) == "1", reason="the subprocess itself")
def test_api_fuzz_under_the_fault_handler():
    """The fuzz tests below, in a fresh interpreter with -X faulthandler: a
    crash there is a failure here, with its trace."""
    env = {**os.environ, INNER: "1"}
    proc = subprocess.run(
        [sys.executable, "-X", "faulthandler", "-m", "pytest", "-q", "-x", "-p",
         "no:cacheprovider", "-m", "slow", "-k", "inner_fuzz", str(Path(__file__).resolve())],
        check=False, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1500)
    out = proc.stdout + proc.stderr
    assert "Fatal Python error" not in out, out[-6000:]
    assert proc.returncode == 0, out[-6000:]
    assert " passed" in out and " skipped" not in out.splitlines()[-1], out[-2000:]


# ------------------------------------------------------------------ strategies
N = 9  # robots of the scenario


def scenario():
    return small_scenario(formation={"ranks": 3, "files": 3}, run={"steps": 4})


def _noop(*args: object) -> None:
    return None


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 8), st.sampled_from([-(10**12), 10**8, 2**63]),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-3, 3),
    st.builds(np.int64, st.integers(-3, 8)), st.builds(np.int32, st.integers(-3, 8)),
    st.builds(np.float32, st.floats(-3, 3, width=32)), st.builds(np.float64, st.floats()),
    st.builds(np.bool_, st.booleans()),
    st.sampled_from(["", "a", "e", "all", "max", "detect", "resolve", "3", "nan", "pi/3",
                     "x" * 300]),
    st.just(b"bytes"), st.just(1 + 2j), st.just(object()), st.just(_noop),
    st.just(lambda: None), st.just(print))
arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128,
                           np.dtype("U3")]),
    shape=st.one_of(st.just((N, 2)), hnp.array_shapes(min_dims=0, max_dims=3, max_side=12)))
anything = st.one_of(scalars, arrays,
                     st.lists(scalars, max_size=4), st.tuples(scalars, scalars),
                     st.dictionaries(st.text(max_size=5), scalars, max_size=3))


@st.composite
def positions(draw):
    """Start positions: the right shape with bad values, a wrong shape, a wrong
    type, or nearly right (lists, other dtypes)."""
    p0 = small_p0()
    kind = draw(st.sampled_from(["good", "noisy", "nan", "shape", "list", "any", "object"]))
    if kind == "good":
        return p0.copy()
    if kind == "noisy":
        return p0 + draw(hnp.arrays(np.float64, (N, 2), elements=st.floats(-1, 1)))
    if kind == "nan":
        p = p0.copy()
        p[draw(st.integers(0, N - 1)), draw(st.integers(0, 1))] = draw(
            st.sampled_from([np.nan, np.inf, -np.inf, 1e300]))
        return p
    if kind == "shape":
        rows = draw(st.integers(0, 2 * N))
        return np.zeros((rows, draw(st.integers(0, 4))))
    if kind == "list":
        return p0.tolist()[: draw(st.integers(0, N))]
    if kind == "object":
        p = p0.astype(object)
        p[0, 0] = draw(scalars)
        return p
    return draw(anything)


_P0: list[np.ndarray] = []


def small_p0() -> np.ndarray:
    if not _P0:
        from colswarm.simulate import initial_positions

        _P0.append(initial_positions(scenario()))
    return _P0[0]


def either(valid: st.SearchStrategy) -> st.SearchStrategy:
    """A valid value half the time, anything the other half."""
    return st.one_of(valid, anything)


CONSTRUCTOR = {
    "pattern": either(st.sampled_from([None, "a", "b", "c", "d", "e"])),
    "contacts": either(st.sampled_from([None, "detect", "resolve"])),
    "pipelined": either(st.booleans()),
    "plain": either(st.booleans()),
    "stability_every": either(st.one_of(st.none(), st.integers(1, 3))),
    "start_positions": positions(),
}
# a Simulation that builds (the step-by-step fuzz is about the calls after it)
CONSTRUCTOR_VALID = {
    "pattern": st.sampled_from([None, "a", "c", "e"]),
    "contacts": st.sampled_from([None, "detect", "resolve"]),
    "pipelined": st.booleans(),
    "stability_every": st.one_of(st.none(), st.integers(1, 3)),
}
# steps only from small values or garbage (a valid huge count would just run long)
COUNTS = st.one_of(st.integers(-3, 6), st.sampled_from([10**8, 2**70]),
                   scalars.filter(lambda v: not (isinstance(v, (int, np.integer))
                                                 and 8 < int(v) <= 10**7)))
RUN = {
    "steps": st.one_of(st.none(), COUNTS),
    "record_every": either(st.one_of(st.none(), st.integers(1, 3))),
    "progress": either(st.just(False)),
    "on_frame": either(st.just(_noop)),
    "stability_every": either(st.one_of(st.none(), st.integers(1, 3))),
    "stability_scope": either(st.sampled_from(["all", "max"])),
    "checkpoint": either(st.just(_noop)),
    "checkpoint_every": either(st.one_of(st.none(), st.integers(1, 3))),
    "checkpoint_seconds": either(st.one_of(st.none(), st.floats(0.001, 100))),
    "stop": either(st.just(lambda: False)),
}
KEYS = st.one_of(
    st.sampled_from(["control.eps", "control.pattern", "control.alpha", "control.theta_s",
                     "control.rho", "control.kc", "obstacles.0.ko", "obstacles.0.sigma_o",
                     "run.max_step", "noise.actuation", "noise.sensing", "noise.seed",
                     "target.xg", "formation.ranks", "robot.radius", "run.contacts",
                     "obstacles.0.x", "obstacles.3.ko", "nonsense", "", ".", "control.",
                     "control.eps.x"]),
    anything)


def allowed(e: BaseException, op: str) -> bool:
    from colswarm.simulate import Diverged

    if isinstance(e, (ValueError, TypeError)):
        return True
    if isinstance(e, Diverged):  # a step too large for run.max_step, or the noise's
        return op in ("step", "steps", "run-step")
    # documented: run() after stepping, anything but close() after run()
    return type(e) is RuntimeError and "already" in str(e)


def attempt(op: str, call) -> object:
    try:
        out = call()
        event(f"{op}: worked")  # (--hypothesis-show-statistics: how often each way)
        return out
    except BaseException as e:  # noqa: BLE001 - judged here
        event(f"{op}: {type(e).__name__}")
        assert allowed(e, op), f"{op}: {type(e).__name__}: {e}"
        if isinstance(e, (ValueError, TypeError)):
            assert "\n" not in str(e) and str(e), f"{op}: not one line: {e!r}"
        return e


def build(kwargs: dict):
    from colswarm.simulate import Simulation

    return attempt("Simulation", lambda: Simulation(scenario(), **kwargs))


# ---------------------------------------------------------------------- fuzz
@inner
@FUZZ
@given(st.fixed_dictionaries({}, optional=CONSTRUCTOR), st.fixed_dictionaries({}, optional=RUN))
def test_inner_fuzz_constructor_and_run(ctor, run):
    from colswarm.simulate import RunResult, Simulation

    sim = build(ctor)
    if not isinstance(sim, Simulation):
        return
    r = attempt("run", lambda: sim.run(**run))
    if isinstance(r, RunResult):
        assert r.status in ("complete", "diverged", "interrupted")
        assert r.positions.shape[1:] == (N, 2) and len(r.metrics) == r.steps_done + 1
    attempt("close", sim.close)


OPS = st.lists(st.one_of(
    st.tuples(st.just("step")), st.tuples(st.just("steps"), COUNTS),
    st.tuples(st.just("state")), st.tuples(st.just("result")), st.tuples(st.just("close")),
    st.tuples(st.just("set"), KEYS, anything),
    st.tuples(st.just("set"), KEYS, either(st.floats(0.01, 0.5))),
    st.tuples(st.just("set"), st.sampled_from(["control.eps", "control.alpha", "obstacles.0.ko",
                                               "run.max_step", "noise.actuation"]),
              st.one_of(st.floats(0.01, 0.5), st.builds(np.float32, st.floats(0.01, 0.5)))),
    st.tuples(st.just("run"), st.fixed_dictionaries({}, optional=RUN))), max_size=8)


def call(sim, op: str, args: list) -> object:
    """One call of the step-by-step interface (steps: the iterator consumed)."""
    from colswarm.simulate import State

    if op == "step":
        out = sim.step()
        assert isinstance(out, State)
        return out
    if op == "steps":
        return list(sim.steps(args[0]))
    if op == "state":
        return sim.state
    if op == "result":
        return sim.result()
    if op == "close":
        return sim.close()
    if op == "set":
        return sim.set(args[0], args[1])
    return sim.run(**args[0])


@inner
@FUZZ
@given(st.fixed_dictionaries({}, optional=CONSTRUCTOR_VALID), OPS)
def test_inner_fuzz_step_by_step(ctor, ops):
    from colswarm.simulate import Simulation

    sim = build(ctor)
    if not isinstance(sim, Simulation):
        return
    for op, *args in ops:
        attempt(op, lambda op=op, args=args: call(sim, op, args))
    attempt("close", sim.close)


_STATE: list[dict] = []


def checkpoint_state() -> dict:
    if not _STATE:
        from colswarm.simulate import Simulation

        states: list[dict] = []
        Simulation(scenario()).run(steps=10, stability_every=2, checkpoint=states.append,
                                   checkpoint_every=3, stop=lambda: len(states) > 0)
        _STATE.append({k: np.array(v) for k, v in states[0].items()})
    return _STATE[0]


@st.composite
def resume_states(draw):
    """A checkpoint's state, damaged: keys dropped, values replaced by anything,
    arrays reshaped, grown, shrunk, made non-finite or out of range; or not a
    dict at all."""
    if draw(st.integers(0, 9)) == 0:
        return draw(anything)
    state = dict(checkpoint_state())
    keys = sorted(state)
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.sampled_from(keys))
        how = draw(st.sampled_from(["drop", "any", "shrink", "grow", "nan", "big", "negate",
                                    "transpose", "dtype"]))
        v = np.asarray(state.get(key, 0))
        if how == "drop":
            state.pop(key, None)
        elif how == "any":
            state[key] = draw(anything)
        elif how == "shrink" and v.ndim:
            state[key] = v[: max(len(v) - draw(st.integers(1, 3)), 0)]
        elif how == "grow" and v.ndim:
            state[key] = np.concatenate([v, v[:1]]) if len(v) else np.zeros((1, *v.shape[1:]))
        elif how == "nan" and v.dtype.kind == "f" and v.size:
            v = v.copy()
            v.flat[draw(st.integers(0, v.size - 1))] = np.nan
            state[key] = v
        elif how == "big" and v.dtype.kind in "iuf" and v.size:
            wide = v.astype(np.float64 if v.dtype.kind == "f" else np.int64)
            state[key] = wide + draw(st.sampled_from([1, 10**6, -(10**6), 2**40]))
        elif how == "negate" and v.dtype.kind in "if":
            state[key] = -v - 1
        elif how == "transpose":
            state[key] = v.T
        elif how == "dtype" and v.dtype.kind in "biuf":
            state[key] = v.astype(draw(st.sampled_from([np.float32, np.int8, np.bool_,
                                                        np.complex64, np.uint64])))
    return state


@inner
@FUZZ
@given(resume_states(), st.sampled_from([None, 2]), st.sampled_from(["all", "max"]),
       st.sampled_from([10, 12, 3]), st.booleans())
def test_inner_fuzz_resume(state, every, scope, steps, own_start):
    from colswarm.simulate import RunResult, Simulation

    p = checkpoint_state()["p"]
    if own_start and isinstance(state, dict) and "p" in state:
        p = state["p"]  # as the documentation says: start at the state's positions
    sim = build({"start_positions": p})
    if not isinstance(sim, Simulation):
        return
    r = attempt("run-step", lambda: sim.run(steps=steps, resume=state, stability_every=every,
                                            stability_scope=scope if every else "all"))
    if isinstance(r, RunResult):
        assert r.positions.shape[1:] == (N, 2) and len(r.metrics) == r.steps_done + 1
        assert np.isfinite(r.positions).all() or r.status == "diverged"
