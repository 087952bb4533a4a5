"""The public Python API refuses bad arguments at once, in one line, before
anything reaches pymunk or a compiled kernel (issue #26, item 2): start
positions, run()/steps()/set() arguments, resume states, re-entrant calls from
run()'s callbacks, pickling; independent Simulations in several threads; the
divergence message with noise.  Each test says which bug makes it fail."""

from __future__ import annotations

import copy
import gc
import pickle
import threading

import numpy as np
import pytest

from colswarm.config import ScenarioError
from colswarm.simulate import RunResult, Simulation
from tests.helpers import small_scenario


def tiny(**sections: dict):
    return small_scenario(formation={"ranks": 3, "files": 3}, **sections)


@pytest.fixture(scope="module")
def sc():
    return tiny()


def one_line(e: pytest.ExceptionInfo, *words: str) -> None:
    msg = str(e.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg


# ------------------------------------------------------------ start positions
@pytest.mark.parametrize("shape", [(5, 2), (12, 2), (9, 3), (18,), (9, 2, 1), (0, 2), (9,)])
def test_start_positions_of_the_wrong_shape_are_refused_before_the_kernels(sc, shape):
    """Bug: a (5, 2) array reached the grid's formation kernel, which wrote 9 rows
    into it (heap corruption: `free(): invalid size` or a segfault at the next
    collection); the ValueError came later, from another kernel."""
    with pytest.raises(ValueError) as e:
        Simulation(sc, start_positions=np.zeros(shape))
    one_line(e, "start_positions", "(9, 2)", str(shape))
    gc.collect()  # a half-built object or a corrupted heap would crash here
    assert Simulation(sc).run(steps=2).status == "complete"


@pytest.mark.parametrize("value, error", [
    (np.full((9, 2), np.nan), ValueError), (np.full((9, 2), np.inf), ValueError),
    (np.full((9, 2), 1e300), ValueError), (np.zeros((9, 2), dtype=bool), TypeError),
    (np.zeros((9, 2), dtype=complex), TypeError), (np.array([["a", "b"]] * 9), TypeError),
    ("positions", TypeError), ({"p": 1}, TypeError), (3.0, ValueError),
    ([[0.0, 1.0], [2.0]], TypeError)])
def test_start_positions_must_be_finite_real_numbers(sc, value, error):
    """Bug: NaN positions were accepted (the KD-tree failed at the first step),
    strings and ragged lists gave numpy's or pymunk's raw errors."""
    with pytest.raises(error) as e:
        Simulation(sc, start_positions=value)
    one_line(e, "start_positions")


def test_start_positions_are_copied_and_converted(sc):
    """Bug: the caller's array was kept (changing it changed the Simulation's p0)
    and float32 or list input went to the engine as it was."""
    p = Simulation(sc).p0.astype(np.float32)
    sim = Simulation(sc, start_positions=p)
    p[:] = 1e6
    assert sim.p0.dtype == np.float64 and sim.p0.flags.c_contiguous
    assert np.abs(sim.p0).max() < 1e3
    as_list = Simulation(sc, start_positions=Simulation(sc).p0.tolist())
    assert as_list.run(steps=2).status == "complete"


# ------------------------------------------------------------------- threads
def test_independent_simulations_in_six_threads():
    """Bug: kernels/background.py listed the compile thread before starting it:
    another thread's wait() joined it first ("cannot join thread before it is
    started", about a third of the runs)."""
    sc = tiny()
    errors: list[str] = []

    def go() -> None:
        try:
            assert Simulation(sc).run(steps=2).status == "complete"
        except Exception as e:  # noqa: BLE001 - collected, asserted below
            errors.append(repr(e))

    for _ in range(4):
        threads = [threading.Thread(target=go) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert errors == []


def test_compile_in_background_and_wait_from_many_threads():
    """Bug: as above, at the level of kernels.background itself."""
    from colswarm.kernels import background

    errors: list[str] = []

    def go() -> None:
        try:
            for _ in range(20):
                background.compile_in_background([])
                background.wait()
        except Exception as e:  # noqa: BLE001
            errors.append(repr(e))

    threads = [threading.Thread(target=go) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


# ---------------------------------------------------------------- re-entrancy
REENTRANT = {
    "set": lambda sim: sim.set("control.eps", 0.05),
    "step": lambda sim: sim.step(),
    "steps": lambda sim: sim.steps(1),
    "state": lambda sim: sim.state,
    "result": lambda sim: sim.result(),
    "close": lambda sim: sim.close(),
    "run": lambda sim: sim.run(steps=1),
}


@pytest.mark.parametrize("call", sorted(REENTRANT))
@pytest.mark.parametrize("where", ["on_frame", "stop", "checkpoint"])
def test_calls_from_inside_run_raise_at_once(sc, call, where):
    """Bug: set() inside on_frame was accepted (sim.scenario showed the new value,
    the run ignored it, changes stayed empty); step() inside it stepped the
    world under the run and corrupted its records."""
    sim = Simulation(sc)
    seen: list[str] = []

    def callback(*args: object) -> bool:
        try:
            REENTRANT[call](sim)
        except RuntimeError as e:
            seen.append(str(e))
        return False

    kwargs: dict = {where: callback}
    if where == "checkpoint":
        kwargs["checkpoint_every"] = 1
    r = sim.run(steps=3, **kwargs)
    assert seen and all(f"Simulation.{call} cannot be called from inside run()" in m
                        and "\n" not in m for m in seen), seen
    assert r.status == "complete" and r.changes == [] and sim.scenario == sc
    assert r.metrics["step"].tolist() == [0.0, 1.0, 2.0, 3.0]
    ref = Simulation(sc).run(steps=3)
    assert np.array_equal(r.positions, ref.positions)
    assert np.array_equal(np.asarray(r.metrics), np.asarray(ref.metrics))


@pytest.mark.parametrize("call", ["step", "steps", "state", "result", "set", "run"])
def test_a_simulation_that_ran_is_not_stepped_again(sc, call):
    """Bug: a second run() (or step()/state after run()) started from the world's
    last state as if it were k = 0, silently."""
    sim = Simulation(sc)
    sim.run(steps=2)
    with pytest.raises(RuntimeError) as e:
        REENTRANT[call](sim)
    one_line(e, "already ran")
    sim.close()  # closing stays possible


# --------------------------------------------------------------- run arguments
@pytest.mark.parametrize("kwargs, error, words", [
    ({"steps": -1}, ValueError, "steps"), ({"steps": True}, TypeError, "steps"),
    ({"steps": 2.0}, TypeError, "steps"), ({"steps": "3"}, TypeError, "steps"),
    ({"steps": 10**9}, ValueError, "steps"),
    ({"record_every": 0}, ValueError, "record_every"),
    ({"record_every": -2}, ValueError, "record_every"),
    ({"record_every": 1.5}, TypeError, "record_every"),
    ({"stability_every": 0}, ValueError, "stability_every"),
    ({"stability_every": -1}, ValueError, "stability_every"),
    ({"stability_every": False}, TypeError, "stability_every"),
    ({"stability_scope": "most"}, ValueError, "stability_scope"),
    ({"stability_scope": None}, ValueError, "stability_scope"),
    ({"checkpoint_every": 0}, ValueError, "checkpoint_every"),
    ({"checkpoint_seconds": float("nan")}, ValueError, "checkpoint_seconds"),
    ({"checkpoint_seconds": 0}, ValueError, "checkpoint_seconds"),
    ({"checkpoint_seconds": "1"}, TypeError, "checkpoint_seconds"),
    ({"on_frame": 3}, TypeError, "on_frame"), ({"stop": "no"}, TypeError, "stop"),
    ({"checkpoint": []}, TypeError, "checkpoint"), ({"progress": "yes"}, TypeError, "progress"),
])
def test_run_checks_its_arguments(sc, kwargs, error, words):
    """Bug: negative steps, zero strides (taken as the default) and wrong types
    were accepted or failed deep inside the loop with raw errors."""
    sim = Simulation(sc)
    with pytest.raises(error) as e:
        sim.run(**kwargs)
    one_line(e, "run: ", words)
    assert sim.run(steps=1).status == "complete"  # nothing was started by the refusal


def test_run_takes_numpy_integers(sc):
    """Bug: numpy integers were refused or mistaken (np.int64 steps, strides)."""
    r = Simulation(sc).run(steps=np.int64(4), record_every=np.int32(2),
                           stability_every=np.int64(2), checkpoint_seconds=np.float32(30.0))
    assert r.steps_done == 4 and r.frame_steps.tolist() == [0, 2, 4]
    assert r.stability is not None and len(r.stability) == 3


def test_steps_checks_its_count_at_the_call(sc):
    """Bug: steps(-1) or steps("3") was a generator that failed (or did nothing)
    only when iterated."""
    sim = Simulation(sc)
    with pytest.raises(ValueError):
        sim.steps(-1)
    with pytest.raises(TypeError):
        sim.steps("3")
    with pytest.raises(TypeError):
        sim.steps(True)
    assert [st.k for st in sim.steps(np.int64(2))] == [1, 2]
    sim.close()


@pytest.mark.parametrize("kwargs, error", [
    ({"pattern": 3}, TypeError), ({"contacts": ["detect"]}, TypeError),
    ({"pattern": "z"}, ScenarioError), ({"pipelined": "no"}, TypeError),
    ({"plain": 1}, TypeError), ({"stability_every": 0}, ValueError),
    ({"stability_every": 2.5}, TypeError)])
def test_the_constructor_checks_its_arguments(sc, kwargs, error):
    """Bug: wrong types reached the scenario's validators or the stepper raw."""
    with pytest.raises(error) as e:
        Simulation(sc, **kwargs)
    one_line(e)


def test_the_constructor_wants_a_scenario():
    with pytest.raises(TypeError) as e:
        Simulation({"formation": {}})  # type: ignore[arg-type]
    one_line(e, "Scenario")


# ------------------------------------------------------------------------ set
@pytest.mark.parametrize("key", [None, 3, b"control.eps", ("control", "eps")])
def test_set_wants_a_string_key(sc, key):
    """Bug: set(None, ...) gave AttributeError: 'NoneType' object has no attribute
    'startswith'."""
    sim = Simulation(sc)
    with pytest.raises(TypeError) as e:
        sim.set(key, 0.05)  # type: ignore[arg-type]
    one_line(e, "set: key")
    sim.close()


def test_set_takes_numpy_scalars(sc):
    """Bug: np.float32 / np.int64 values were refused by the scenario's validators."""
    sim = Simulation(sc)
    sim.set("control.eps", np.float32(0.05))
    sim.set("obstacles.0.ko", np.int64(300))
    sim.set("control.pattern", np.str_("e"))
    st = sim.step()
    assert st.k == 1
    assert sim.scenario.control.eps == pytest.approx(0.05) and sim.scenario.control.pattern == "e"
    changes = sim.result().changes
    assert [c["key"] for c in changes] == ["control.eps", "obstacles.0.ko", "control.pattern"]
    assert all(type(c["value"]) in (float, int, str) for c in changes)  # JSON-able in manifests
    sim.close()


def test_set_refuses_bad_values_in_one_line(sc):
    sim = Simulation(sc)
    with pytest.raises(ScenarioError) as e:
        sim.set("control.eps", float("nan"))
    one_line(e, "control.eps")
    with pytest.raises(ScenarioError):
        sim.set("control.eps", True)
    sim.close()


# --------------------------------------------------------------------- resume
@pytest.fixture(scope="module")
def checkpoint(sc):
    states: list[dict] = []
    Simulation(sc).run(steps=10, checkpoint=states.append, checkpoint_every=4,
                       stop=lambda: len(states) > 0)
    return {k: np.array(v) for k, v in states[0].items()}


def damaged(state: dict, how: str) -> object:
    bad = dict(state)
    if how == "list":
        return list(state.items())
    if how == "string":
        return "checkpoint.npz"
    if how == "no_rows":
        del bad["rows"]
    elif how == "no_prev_u":
        del bad["prev_u"]
    elif how == "k_negative":
        bad["k"] = np.array(-1)
    elif how == "k_huge":
        bad["k"] = np.array(10**12)
    elif how == "k_float":
        bad["k"] = np.array(4.5)
    elif how == "k_vector":
        bad["k"] = np.array([4, 4])
    elif how == "rows_columns":
        bad["rows"] = state["rows"][:, :3]
    elif how == "frames_short":
        bad["frames"] = state["frames"][:, :3]
    elif how == "recorded_beyond":
        bad["recorded"] = state["recorded"] + 100
    elif how == "prev_u_short":
        bad["prev_u"] = state["prev_u"][:2]
    elif how == "prev_u_nan":
        bad["prev_u"] = np.full_like(state["prev_u"], np.nan)
    elif how == "contacts_out_of_range":
        bad["contacts_rr"] = np.array([[0, 10**6]])
    elif how == "contacts_obstacle_out_of_range":
        bad["contacts_ro"] = np.array([[0, 5]])
    elif how == "lat_sign_short":
        bad["metrics/lat_sign"] = state["metrics/lat_sign"][:2]
    elif how == "strings":
        bad["rows"] = np.array("rows")
    elif how == "objects":
        bad["part_times"] = object()
    elif how == "solver":
        bad["solver/bottom"] = np.array(False)
    elif how == "part_times_nan":
        bad["part_times"] = np.full_like(state["part_times"], np.nan)
    elif how == "step_wall_negative":
        bad["step_wall"] = -np.ones_like(state["step_wall"])
    elif how == "stab_rows_nan_step":
        bad["stab_rows"] = np.array([[np.nan, 1.0, 1.0, 1.0, 3.0]])
    elif how == "stab_rows_beyond_k":
        bad["stab_rows"] = np.array([[10.0**6, 1.0, 1.0, 1.0, 3.0]])
    return bad


RESUME_DAMAGE = ["list", "string", "no_rows", "no_prev_u", "k_negative", "k_huge", "k_float",
                 "k_vector", "rows_columns", "frames_short", "recorded_beyond", "prev_u_short",
                 "prev_u_nan", "contacts_out_of_range", "contacts_obstacle_out_of_range",
                 "lat_sign_short", "strings", "objects", "solver",
                 # (hostile test: NaN timings and stability rows were taken as they were)
                 "part_times_nan", "step_wall_negative", "stab_rows_nan_step",
                 "stab_rows_beyond_k"]


@pytest.mark.parametrize("how", RESUME_DAMAGE)
def test_a_garbage_resume_state_is_refused_before_anything_changes(sc, checkpoint, how):
    """Bug: a resume state of the wrong type, with missing keys or wrong shapes,
    gave KeyError/IndexError or reached the kernels (reads past the arrays)."""
    sim = Simulation(sc, start_positions=checkpoint["p"])
    with pytest.raises((TypeError, ValueError)) as e:
        sim.run(steps=10, resume=damaged(checkpoint, how))
    one_line(e, "resume")
    assert type(e.value) in (TypeError, ValueError)
    # the refusal changed nothing: the same Simulation resumes the good state
    r = sim.run(steps=10, resume=checkpoint)
    ref = Simulation(sc).run(steps=10)
    assert r.status == "complete"
    assert np.array_equal(np.asarray(r.metrics)[:, 1:], np.asarray(ref.metrics)[:, 1:])


def test_a_resume_state_of_another_scenario_is_refused(sc, checkpoint):
    """Bug: a state made by another scenario with the same robots and start (here
    another eps) was resumed as if it were this one's."""
    other = sc.with_overrides({"control.eps": 0.05})
    sim = Simulation(other, start_positions=checkpoint["p"])
    with pytest.raises(ValueError) as e:
        sim.run(steps=10, resume=checkpoint)
    one_line(e, "resume", "another scenario")
    # more steps, another stride: the same scenario's state still resumes
    r = Simulation(sc, start_positions=checkpoint["p"]).run(steps=12, record_every=2,
                                                            resume=checkpoint)
    assert r.status == "complete" and r.steps_done == 12


def test_a_resume_state_with_the_analysis_needs_it(sc):
    """Bug: a state made with stability_every resumed without it (its rows lost)."""
    states: list[dict] = []
    Simulation(sc).run(steps=10, stability_every=2, checkpoint=states.append,
                       checkpoint_every=4, stop=lambda: len(states) > 0)
    state = states[0]
    with pytest.raises(ValueError) as e:
        Simulation(sc, start_positions=state["p"]).run(steps=10, resume=state)
    one_line(e, "resume", "stability")
    with pytest.raises(ValueError) as e:
        Simulation(sc, start_positions=state["p"]).run(steps=10, resume=state,
                                                       stability_every=2, stability_scope="max")
    one_line(e, "stability_scope")
    r = Simulation(sc, start_positions=state["p"]).run(steps=10, resume=state, stability_every=2)
    assert r.status == "complete" and r.stability is not None


# -------------------------------------------------------------------- pickling
def test_a_simulation_is_not_pickled_and_says_what_to_pickle(sc):
    """Bug: pickling a Simulation failed deep in pymunk or the thread pool, with
    no word of what to do instead."""
    sim = Simulation(sc)
    for dump in (pickle.dumps, copy.deepcopy, copy.copy):
        with pytest.raises(TypeError) as e:
            dump(sim)
        one_line(e, "Simulation cannot be pickled", "scenario")
    assert pickle.loads(pickle.dumps(sim.scenario)) == sc


def test_a_run_result_pickles(sc):
    """Bug (guarded): RunResult (with its Table columns, stability rows and
    scenario) must round-trip through pickle (Dask and multiprocessing send it)."""
    r = Simulation(sc).run(steps=4, stability_every=2)
    back = pickle.loads(pickle.dumps(r))
    assert isinstance(back, RunResult) and back.scenario == r.scenario
    assert np.array_equal(back.positions, r.positions)
    assert back.metrics.columns == r.metrics.columns
    assert np.array_equal(back.column("Vg"), r.column("Vg"))
    assert np.array_equal(back.column("spectral_radius"), r.column("spectral_radius"))
    assert back.status == r.status and back.changes == r.changes


# ----------------------------------------------------------- the noise message
def test_a_divergence_caused_by_actuation_noise_names_the_noise():
    """Bug: with noise.actuation the message blamed the largest term of u (ug)
    although u without its noise was within run.max_step."""
    quiet = tiny(run={"max_step": 2.0})
    assert Simulation(quiet).run(steps=3).status == "complete"  # no noise: no divergence
    noisy = tiny(run={"max_step": 2.0}, noise={"actuation": 5.0, "seed": 1})
    r = Simulation(noisy).run(steps=3)
    assert r.status == "diverged"
    assert "actuation noise" in r.message and "noise.actuation = 5" in r.message, r.message
    assert "largest term ug" not in r.message, r.message
    with pytest.raises(RuntimeError) as e:  # Diverged, from step() too
        Simulation(noisy).step()
    assert "actuation noise" in str(e.value)


def test_the_divergence_message_weighs_the_noise():
    """Bug: step_problem knew only the four terms of u: the actuation noise was
    never named (the largest term was blamed) and the sensing noise was not said."""
    from colswarm.controller import Control
    from colswarm.simulate import step_problem

    sim = Simulation(tiny(noise={"sensing": 0.5, "actuation": 0.1, "seed": 1}))
    noise, ctrl = sim.scenario.noise, sim.controller
    z = np.zeros((9, 2))
    big = z.copy()
    big[4] = [3.0, 0.0]
    small = z.copy()
    small[4] = [0.5, 0.0]
    # uf over the bound by itself, sensed: named, with the sensing noise
    msg = step_problem(7, Control(big, small, z, z), big + small, 1.0, ctrl, None, noise)
    assert msg is not None and "largest term uf" in msg and "noise.sensing = 0.5" in msg, msg
    # ug within the bound, the noise takes it over: the noise is the cause
    eta = z.copy()
    eta[4] = [0.0, 2.0]
    u = small + eta
    msg = step_problem(7, Control(z, small, z, z), u, 1.0, ctrl, eta, noise)
    assert msg is not None and "caused by eta, the actuation noise of noise.actuation = 0.1" \
        in msg and "largest term ug" not in msg, msg
    # both over: the larger is named, the noise said
    msg = step_problem(7, Control(z, big, z, z), big + small, 1.0, ctrl, small, noise)
    assert msg is not None and "largest term ug" in msg and "|eta| = 0.5" in msg, msg
    assert "noise.sensing" not in msg  # ug is taken at the true positions
    # no noise: the message of before, word for word
    plain = step_problem(7, Control(z, big, z, z), big, 1.0, ctrl)
    assert plain == ("diverged at step 7: robot 4 (rank 1, file 1): |u| = 3 exceeds "
                     "run.max_step = 1 (largest term ug, |ug| = 3)")
    sim.close()


COLD_THREADS = """
import sys, threading
sys.path.insert(0, {root!r})
import numpy as np
from tests.helpers import small_scenario
from colswarm.simulate import Simulation
sc = small_scenario(formation={{"ranks": 3, "files": 3}})
out, errors = [], []
def go():
    try:
        out.append(Simulation(sc).run(steps=3))
    except BaseException as e:
        errors.append(repr(e))
threads = [threading.Thread(target=go) for _ in range(4)]
for t in threads:
    t.start()
for t in threads:
    t.join()
assert not errors, errors
assert len(out) == 4 and all(r.status == "complete" for r in out)
assert all(np.array_equal(r.positions, out[0].positions) for r in out)
print("ok")
"""


@pytest.mark.slow
def test_simulations_in_threads_compile_the_kernels_together(tmp_path):
    """On a cold numba cache (a fresh NUMBA_CACHE_DIR), four threads build and
    run Simulations at once: each starts its own compile thread (and helper
    process) for the same kernels; numba's compiler lock must serialise them,
    and all four runs give the same records.  Fails on the compile registry
    race (joined before started) or a compilation that is not thread-safe."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = COLD_THREADS.format(root=str(Path(__file__).resolve().parents[1]))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run([sys.executable, "-X", "faulthandler", "-c", code], env=env,
                          capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-4000:]
