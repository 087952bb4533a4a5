"""The step-wise Simulation API: step/steps/state/set/result give exactly what
run gives, the state's terms are the controller's, and set() changes the laws
from the step it is called at, validated like --set and recorded."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colswarm.config import ScenarioError
from colswarm.controller import Controller
from colswarm.metrics import COLUMNS
from colswarm.records import write_run
from colswarm.simulate import Diverged, Simulation
from tests.helpers import small_scenario


@pytest.mark.parametrize("pattern,contacts", [("a", "detect"), ("e", "detect"),
                                              ("c", "resolve")])
def test_steps_equal_run(pattern, contacts):
    """Stepping one by one (reading every state on the way, which records each
    row before the next step instead of while the engine steps) gives the run's
    trajectory, metrics and stability rows bit for bit."""
    sc = small_scenario(run={"steps": 40, "record_every": 3, "contacts": contacts},
                        control={"pattern": pattern})
    ref = Simulation(sc).run(stability_every=4)
    with Simulation(sc, stability_every=4) as sim:
        states = [sim.state] + list(sim.steps(40))
        got = sim.result()
    assert [s.k for s in states] == list(range(41))
    assert np.array_equal(got.metrics, ref.metrics)
    assert np.array_equal(got.frame_steps, ref.frame_steps)
    assert np.array_equal(got.positions, ref.positions)
    assert np.array_equal(got.stability, ref.stability)
    for s in states:
        assert [s.metrics[c] for c in COLUMNS] == ref.metrics[s.k].tolist()
    assert np.array_equal(states[-1].positions, ref.positions[-1])


def test_state_terms_are_the_controllers():
    sc = small_scenario(control={"pattern": "e"})
    sim = Simulation(sc)
    for _ in sim.steps(12):
        pass
    s = sim.state
    control, _ = Controller(sc, sc.laws())(s.positions)
    for term in ("uf", "ug", "uc", "uo"):
        assert np.array_equal(getattr(s, term), getattr(control, term)), term
    # and the next step is p + u (detect mode: no contact resolved)
    u = s.u.copy()
    p = s.positions.copy()
    assert np.array_equal(sim.step().positions, sim.world.predict(p, u))
    assert s.contacts.counts == (s.metrics["contacts_robot_robot"],
                                 s.metrics["contacts_robot_obstacle"])
    sim.close()


def test_set_changes_the_laws_from_that_step(tmp_path):
    sc = small_scenario(control={"pattern": "a"}, run={"steps": 30})
    sim = Simulation(sc)
    list(sim.steps(10))
    p10 = sim.state.positions.copy()
    sim.set("control.pattern", "e")
    sim.set("obstacles.0.ko", 1000)
    assert sim.laws.pattern == "e" and sim.scenario.obstacles[0].ko == 1000
    new = sc.with_overrides({"control.pattern": "e", "obstacles.0.ko": 1000})
    control, _ = Controller(new, new.laws())(p10)
    old, _ = Controller(sc, sc.laws())(p10)
    assert not np.allclose(control.uo, old.uo)  # the change matters here
    assert np.array_equal(sim.state.uo, control.uo)
    p11 = sim.step().positions
    assert np.array_equal(p11, sim.world.predict(p10, control.u))
    # the row of step 10 was recorded under the old laws; the steps before agree with
    # an unchanged run
    ref = Simulation(sc).run(steps=11)
    r = sim.result()
    assert np.array_equal(r.metrics[:11], ref.metrics[:11])
    assert not np.array_equal(r.positions[-1], ref.positions[-1])
    assert r.changes == [{"step": 10, "key": "control.pattern", "value": "e"},
                         {"step": 10, "key": "obstacles.0.ko", "value": 1000}]
    write_run(r, tmp_path / "run")
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert m["changes"] == r.changes and m["pattern"] == "a"
    # a run without changes writes no such key
    write_run(ref, tmp_path / "ref")
    assert "changes" not in json.loads((tmp_path / "ref" / "manifest.json").read_text())
    sim.close()


@pytest.mark.parametrize("key,value,field", [
    ("control.pattern", "z", "control.pattern"),
    ("control.eps", 2.0, "control.eps"),
    ("control.nope", 1, "control.nope"),
    ("obstacles.3.ko", 1, "obstacles.3.ko"),
    ("obstacles.0.x", 1.0, "obstacles.0.x"),
    ("formation.ranks", 3, "formation.ranks"),
    ("run.contacts", "resolve", "run.contacts"),
])
def test_set_rejects_bad_fields(key, value, field):
    sim = Simulation(small_scenario())
    list(sim.steps(2))
    before = sim.state
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        sim.set(key, value)
    # nothing changed
    assert sim.scenario.control.pattern == "e" and sim.result().changes == []
    assert np.array_equal(sim.state.u, before.u)
    sim.close()


def test_set_rejects_degenerate_elliptic_widths():
    sim = Simulation(small_scenario(control={"pattern": "a"}))
    with pytest.raises(ScenarioError, match="obstacles.0.sigma_o"):
        sim.set("control.theta_s", 3.0)  # sigma_o + sigma_y < 0 with (25)... under (e)
        sim.set("control.pattern", "e")
    sim.close()


def test_step_diverges_with_the_runs_message():
    sc = small_scenario(run={"max_step": 0.05, "steps": 50})
    ref = Simulation(sc).run()
    assert ref.status == "diverged"
    sim = Simulation(sc)
    with pytest.raises(Diverged) as e:
        for _ in sim.steps(50):
            pass
    assert str(e.value) == ref.message
    with pytest.raises(Diverged):  # and it stays diverged
        sim.step()
    r = sim.result()
    assert r.status == "diverged" and np.array_equal(r.metrics, ref.metrics)
    sim.close()


def test_run_after_step_is_refused():
    sim = Simulation(small_scenario())
    sim.step()
    with pytest.raises(RuntimeError, match="already stepped"):
        sim.run()
    sim.close()


@pytest.mark.parametrize("where", ["controller", "frame", "predict", "engine"])
def test_interrupt_while_the_engine_thread_takes_the_row_keeps_it(monkeypatch, where):
    """The metrics row of state k is computed in the engine's thread while this
    one records state k's frame and evaluates the controller at k + 1; Ctrl-C
    anywhere there (or an error in the engine step after the row) still leaves
    row k in the result, equal to an uninterrupted run's, with its frame."""
    from colswarm import simulate
    from colswarm.world import World

    sc = small_scenario(run={"steps": 20, "record_every": 1})
    ref = Simulation(sc).run()
    advance = simulate._Stepper._advance

    def row_there(self):  # the row in the engine thread at every step
        self.row_in_engine = True
        return advance(self)

    monkeypatch.setattr(simulate._Stepper, "_advance", row_there)
    on_frame = None
    if where == "controller":
        real = simulate.control_at

        def control_at(ctrl, p, k, noise):
            if k == 6:
                raise KeyboardInterrupt
            return real(ctrl, p, k, noise)

        monkeypatch.setattr(simulate, "control_at", control_at)
    elif where == "frame":
        def on_frame(k, p):
            if k == 5:
                raise KeyboardInterrupt
    else:
        name = "predict" if where == "predict" else "step"
        real_w = getattr(World, name)
        calls = []

        def fail_6th(self, *a):
            calls.append(1)
            if len(calls) == 6:
                raise KeyboardInterrupt
            return real_w(self, *a)

        monkeypatch.setattr(World, name, fail_6th)
    got = Simulation(sc).run(on_frame=on_frame)
    assert got.status == "interrupted"
    assert got.message == "interrupted after step 5"
    assert len(got.metrics) == 6
    assert np.array_equal(got.metrics, ref.metrics[:6])
    assert got.frame_steps.tolist() == list(range(6))


def test_an_open_ended_stepper_grows_its_clocks():
    """Stepping past the first allocation (64 steps) without reading states
    (the row in the engine thread): the per-step clocks grow with the run."""
    sim = Simulation(small_scenario(run={"steps": 100}))
    st = sim._live()
    for _ in range(80):
        st.row_in_engine = True
        st.advance()
    assert st.k == 80 and st.n_rows == 80
    assert len(st.step_wall.a) >= 81 and (st.step_wall.a[:80] > 0).all()
    sim.close()


def test_interrupt_before_the_first_row_says_so(monkeypatch):
    """Ctrl-C before state 0 is recorded (a first run still compiling): the
    message names no step that never ran ("after step -1" before)."""
    from colswarm.metrics import MetricsRecorder

    sc = small_scenario(formation={"ranks": 3, "files": 3}, run={"steps": 5})

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(MetricsRecorder, "__call__", interrupted)
    got = Simulation(sc).run()
    assert got.status == "interrupted"
    assert got.message == "interrupted before step 0"
    assert len(got.metrics) == 0


def test_the_progress_bars_rate_starts_after_the_first_evaluation(monkeypatch):
    """The first evaluation waits for the kernels' compilation (14 s on a
    machine's first run): the bar's clock, which its rate and ETA come from,
    starts after it (it showed "1/1500 [00:14<6:01:33, 14.47s/step]")."""
    import time

    from colswarm import simulate
    from tests.helpers import small_scenario

    real, bars, ready = simulate._Stepper.begin, [], []

    def slow(self):
        first = self.control is None  # begin() evaluates once; later calls return at once
        real(self)
        if first:
            time.sleep(0.5)  # as a compilation would
            ready.append(time.time())

    def tqdm(*a, **kw):
        bars.append(simulate_tqdm(*a, **kw))
        return bars[-1]

    simulate_tqdm = simulate.tqdm
    monkeypatch.setattr(simulate._Stepper, "begin", slow)
    monkeypatch.setattr(simulate, "tqdm", tqdm)
    simulate.Simulation(small_scenario()).run(steps=20, progress=True)
    (bar,) = bars
    assert bar.start_t >= ready[0] and bar.n == 20 and bar.initial == 0
