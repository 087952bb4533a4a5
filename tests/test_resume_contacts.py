"""--resume is bit for bit in both contact modes and every obstacle shape, also
where contacts persist across the cut (issue #26, item 5).

Between two steps pymunk's engine keeps more than the bodies' positions and
velocities: its cached arbiters (the pairs that touched in the last few engine
steps) with their contacts' accumulated impulses (the next step is warm-started
from them) and states, the space's time stamp and last time step, and each
body's bias velocity (the solver's push out of an overlap, applied at the next
position update only).  A world rebuilt from the checkpoint's positions alone
lost all of it, so a resumed resolve-mode run left the uninterrupted one at the
first step after the cut wherever robots touched each other or an obstacle (the
report: scenarios/polygons.toml, 10 x 10, up to 3.7 d apart).  The checkpoint now
keeps it (``World.engine_state``, the ``engine/`` arrays) and the resumed world
gets it back (``World.restore_engine_state``).

The scenes: 4 x 4 robots at spacing 1 pushed by the target against an obstacle
the controller does not see (ko = 0), so that robots press on the obstacle and
on each other for most of the run (resolve mode, radius 0.45), or overlap their
neighbours while crossing the obstacle (detect mode, radius 0.55), for a circle,
a segment wall, a rounded polygon, a moving (kinematic) circle and a moving
polygon."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm.config import Scenario
from colswarm.controller import Controller
from colswarm.simulate import Simulation
from colswarm.world import ENGINE_KEYS, World, check_engine_state

#: Chipmunk's state of an arbiter whose pair did not touch in the last engine step
CACHED = 3

#: the obstacle of each scene; ko = 0: only the engine keeps robots out (resolve)
SHAPES: dict[str, dict] = {
    "circle": {"x": 3.0, "y": 0.3, "radius": 1.5},
    "segment": {"shape": "segment", "x": 3.0, "y": 0.0,
                "vertices": [[0.0, -4.0], [0.0, 4.0]], "radius": 0.25},
    "polygon": {"shape": "polygon", "x": 3.5, "y": 0.2,
                "vertices": [[-1.0, 0.0], [1.0, -3.0], [1.0, 3.0]], "radius": 0.25},
    "moving_circle": {"x": 3.0, "y": -3.0, "radius": 1.2, "velocity": [0.0, 0.04]},
    "moving_polygon": {"shape": "polygon", "x": 3.5, "y": -2.0, "velocity": [0.0, 0.03],
                       "vertices": [[2.0, 0.0], [-1.0, 1.732], [-1.0, -1.732]], "radius": 0.25},
}
MODES = ("resolve", "detect")
STEPS = 120


def scene(shape: str, mode: str, steps: int = STEPS) -> Scenario:
    return Scenario.from_dict({
        "name": f"contacts-{shape}",
        "formation": {"ranks": 4, "files": 4, "head_x": 0.0, "center_y": 0.0, "jitter": 0.05,
                      "seed": 7},
        # detect mode: robots wider than the spacing overlap their neighbours (the
        # engine holds nothing apart there)
        "robot": {"radius": 0.45 if mode == "resolve" else 0.55},
        "target": {"xg": 40.0},
        "obstacles": [{**SHAPES[shape], "ko": 0.0, "sigma_o": 1.5}],
        "run": {"steps": steps, "contacts": mode},
    }, "contacts")


def same_run(a, b) -> None:
    """Positions and metrics rows bit for bit."""
    assert a.status == b.status == "complete"
    assert a.frame_steps.tolist() == b.frame_steps.tolist()
    assert a.positions.tobytes() == b.positions.tobytes(), \
        f"positions differ by up to {np.abs(a.positions - b.positions).max():.3g} d"
    assert np.asarray(a.metrics).tobytes() == np.asarray(b.metrics).tobytes()


def checkpoints(sc: Scenario, every: int = 5):
    """The uninterrupted run (no checkpoints), the same run with a checkpoint
    every ``every`` steps, and those checkpoints' states by step."""
    plain = Simulation(sc).run(record_every=1)
    states: dict[int, dict] = {}
    with_cp = Simulation(sc).run(record_every=1, checkpoint_every=every,
                                 checkpoint=lambda s: states.__setitem__(int(s["k"]), dict(s)))
    return plain, with_cp, states


def warm(state: dict) -> int:
    """How many contacts of the state's cached arbiters carry an impulse (the next
    engine step is warm-started from it)."""
    return int((state["engine/contacts"][:, 7] > 0).sum())


def cut_with_contacts(plain, states: dict[int, dict], mode: str) -> int:
    """The checkpoint where the most persists: robots touch each other and the
    obstacle at the step before, at and after it, and (resolve) the most contacts
    carry a warm-start impulse."""
    rr, ro = plain.column("contacts_robot_robot"), plain.column("contacts_robot_obstacle")
    touching = [k for k in states if np.all(rr[k - 1:k + 2] > 0) and np.all(ro[k - 1:k + 2] > 0)]
    assert touching, "no checkpoint where contacts persist"
    return max(touching, key=lambda k: (warm(states[k]) if mode == "resolve" else 0,
                                        rr[k] + ro[k], -k))


@pytest.mark.parametrize("shape", list(SHAPES))
@pytest.mark.parametrize("mode", MODES)
def test_resume_with_persisting_contacts_is_bit_for_bit(mode, shape):
    """Bug: a resolve-mode run resumed from a checkpoint left the uninterrupted run
    at the first step after the cut (the engine's arbiters, warm-start impulses,
    time step and the robots' bias velocities were lost; for segments and
    polygons the resume was even refused: robots pressed on the obstacle by the
    collision slop failed the start-overlap check).  Also fails if taking a
    checkpoint changed the run (the bias velocities are read by a position
    update), or if the engine state were put into a detect-mode world wrongly."""
    sc = scene(shape, mode)
    plain, with_cp, states = checkpoints(sc)
    same_run(plain, with_cp)  # taking checkpoints changes nothing
    s = states[cut_with_contacts(plain, states, mode)]  # where contacts persist
    resumed = Simulation(sc, start_positions=s["p"]).run(record_every=1, resume=s)
    same_run(plain, resumed)
    if mode == "resolve":  # the engine carried impulses and bias velocities over the cut
        assert warm(s) > 0 and len(s["engine/bias_robots"]) > 0


def test_resume_where_the_engine_caches_pairs_that_just_separated():
    """Bug: every arbiter put back into the engine went on as one that touched in
    the last engine step (Chipmunk resets every arbiter it was given to "normal"),
    so a pair that had separated one or two engine steps before the cut and
    touches again right after it was warm-started (the original starts it as a
    first collision, from its cached impulse but without the warm start).  The
    cuts: every step whose engine state caches such a pair."""
    sc = scene("polygon", "resolve")
    plain, _, states = checkpoints(sc, every=1)
    cached = [k for k, s in sorted(states.items())
              if np.any((s["engine/arbiter_ints"][:, 1] == CACHED)
                        & (s["engine/arbiter_ints"][:, 0] > 0))]
    assert len(cached) >= 5, cached
    for k in cached:
        s = states[k]
        r = Simulation(sc, start_positions=s["p"]).run(steps=min(k + 5, STEPS), record_every=1,
                                                       resume=s)
        n = len(r.positions)
        assert r.positions.tobytes() == plain.positions[:n].tobytes(), f"cut at {k}"


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["circle", "moving_circle", "segment"])
def test_every_cut_of_a_resolve_run_resumes_bit_for_bit(shape):
    """Bug: as above, at any of the cuts (checkpoints every 5 steps: before the
    robots reach the obstacle, while they press on it and each other, and where
    the engine still caches pairs that separated one or two engine steps
    before)."""
    sc = scene(shape, "resolve")
    plain, _, states = checkpoints(sc, every=5)
    for k, s in sorted(states.items()):
        resumed = Simulation(sc, start_positions=s["p"]).run(record_every=1, resume=s)
        same_run(plain, resumed)


def test_a_checkpoint_file_keeps_the_engine_state(tmp_path):
    """Bug: the engine arrays lost in checkpoint.npz (dtypes, shapes) would make a
    CLI resume inexact where the in-memory state is exact."""
    from colswarm.records import load_checkpoint, write_checkpoint

    sc = scene("polygon", "resolve")
    plain, _, states = checkpoints(sc)
    s = states[cut_with_contacts(plain, states, "resolve")]
    write_checkpoint(tmp_path, s, {"scenario": sc.to_dict(), "contacts": "resolve",
                                   "stability_every": None})
    _, loaded = load_checkpoint(tmp_path)
    for key in ENGINE_KEYS:
        a, b = s["engine/" + key], loaded["engine/" + key]
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), key
    same_run(plain, Simulation(sc, start_positions=loaded["p"]).run(record_every=1,
                                                                   resume=loaded))


# ------------------------------------------------------------------ the world
def world_of(sc: Scenario, p: np.ndarray) -> tuple[World, Controller]:
    """A World as Simulation builds it, at positions p (no start-overlap check)."""
    ctrl = Controller(sc, sc.laws())
    world = World(p, sc.robot.radius, ctrl.po, ctrl.R, contacts=sc.run.contacts,
                  substeps=sc.run.substeps, cell=sc.engine_cell,
                  obstacle_motion=(lambda k: sc.obstacle_positions([k])[0]) if sc.moving
                  else None,
                  moving=[i for i, o in enumerate(sc.obstacles) if o.moving], cores=ctrl.cores)
    return world, ctrl


def drive(world: World, ctrl: Controller, k0: int, k1: int, read_every: int = 0) -> list:
    """Step the world from step k0 to k1 by the controller's u; read its engine
    state every ``read_every`` steps (0: never); the positions after each step."""
    out = []
    p = world.positions()
    for k in range(k0, k1):
        if read_every and k % read_every == 0:
            world.engine_state()
        ctrl.move_obstacles(k)
        control, _ = ctrl(p)
        p = world.step(control.u)
        out.append(p.tobytes())
    return out


@pytest.mark.parametrize("shape", ["segment", "moving_polygon"])
def test_world_engine_state_round_trip(shape):
    """Bug: World.engine_state / restore_engine_state missing something the next
    steps need (a fresh world restored at the cut leaves the original), or
    reading it changing the world it was read from; the state read back from the
    restored world must be the state restored."""
    sc = scene(shape, "resolve")
    p0 = Simulation(sc).p0
    ref, ctrl = world_of(sc, p0)
    whole = drive(ref, ctrl, 0, 100)
    read, ctrl = world_of(sc, p0)
    assert drive(read, ctrl, 0, 100, read_every=3) == whole  # reading changes nothing
    a, ctrl = world_of(sc, p0)
    drive(a, ctrl, 0, 70)
    state = a.engine_state()
    assert warm({"engine/contacts": state["contacts"]}) > 0
    b, ctrl_b = world_of(sc, a.positions())
    b.set_step(70)
    b.restore_engine_state(state)
    again = b.engine_state()
    for key in ENGINE_KEYS:
        assert state[key].tobytes() == again[key].tobytes(), key
    assert drive(b, ctrl_b, 70, 100) == whole[70:]
    with pytest.raises(ValueError, match="stepped already"):
        b.restore_engine_state(state)


def damage(state: dict, how: str) -> dict:
    bad = dict(state)
    if how == "drop":
        del bad["contacts"]
    elif how == "pairs_out_of_range":
        bad["arbiter_shapes"] = state["arbiter_shapes"] + 1000
    elif how == "pair_twice":
        bad["arbiter_shapes"] = np.repeat(state["arbiter_shapes"][:1], len(state["arbiter_shapes"]),
                                          axis=0)
    elif how == "count":
        ints = state["arbiter_ints"].copy()
        ints[0, 0] = 3
        bad["arbiter_ints"] = ints
    elif how == "state":
        ints = state["arbiter_ints"].copy()
        ints[0, 1] = 9
        bad["arbiter_ints"] = ints
    elif how == "contacts_short":
        bad["contacts"] = state["contacts"][:-1]
    elif how == "nan":
        c = state["contacts"].copy()
        c[0, 7] = np.nan
        bad["contacts"] = c
    elif how == "stamp":
        bad["stamp"] = np.array(2 ** 40)
    elif how == "dt":
        bad["dt"] = np.array(-1.0)
    elif how == "bias_robot":
        bad["bias_robots"] = state["bias_robots"] + 10 ** 6
    elif how == "float_pairs":
        bad["arbiter_shapes"] = state["arbiter_shapes"].astype(float)
    elif how == "scalar_pairs":
        bad["arbiter_shapes"] = np.array(3)
    return bad


DAMAGE = ["drop", "pairs_out_of_range", "pair_twice", "count", "state", "contacts_short", "nan",
          "stamp", "dt", "bias_robot", "float_pairs", "scalar_pairs"]


@pytest.mark.parametrize("how", DAMAGE)
def test_a_damaged_engine_state_is_refused_in_one_line(how):
    """Bug: a damaged checkpoint's engine arrays reaching Chipmunk (an index past
    the shapes, a contact count past the contacts: memory read or written out of
    bounds) instead of a one-line error naming the array."""
    sc = scene("polygon", "resolve")
    a, ctrl = world_of(sc, Simulation(sc).p0)
    drive(a, ctrl, 0, 70)
    state = a.engine_state()
    assert len(state["arbiter_shapes"]) > 1 and len(state["bias_robots"]) > 0
    b, _ = world_of(sc, a.positions())
    with pytest.raises(ValueError) as e:
        b.restore_engine_state(damage(state, how))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("resume: ") and "engine/" in msg, msg
    b.restore_engine_state(state)  # refused before anything changed: the good one goes in
    assert b.engine_state()["bias"].tobytes() == state["bias"].tobytes()


def test_detect_worlds_refuse_bias_velocities():
    """Bug: a resolve state's bias velocities put into a detect-mode world (whose
    robots the engine never pushes) would move its robots at the next step."""
    sc = scene("polygon", "resolve")
    a, ctrl = world_of(sc, Simulation(sc).p0)
    drive(a, ctrl, 0, 70)
    state = a.engine_state()
    with pytest.raises(ValueError, match="only a 'resolve' world"):
        check_engine_state(state, sc.n_robots, 1, "detect")


def test_a_resolve_state_without_the_engine_arrays_is_refused():
    """Bug: a resolve-mode checkpoint without the engine arrays (an older colswarm's)
    resumed silently inexact."""
    sc = scene("circle", "resolve")
    _, _, states = checkpoints(sc)
    s = {k: v for k, v in states[60].items() if not k.startswith("engine/")}
    with pytest.raises(ValueError, match="no engine/ arrays") as e:
        Simulation(sc, start_positions=s["p"]).run(record_every=1, resume=s)
    assert "\n" not in str(e.value)
    # detect mode needs none (the engine resolves nothing): an old state resumes exactly
    sc = scene("circle", "detect")
    plain, _, states = checkpoints(sc)
    s = {k: v for k, v in states[60].items() if not k.startswith("engine/")}
    same_run(plain, Simulation(sc, start_positions=s["p"]).run(record_every=1, resume=s))


@pytest.mark.parametrize("how", ["damaged", "missing"])
def test_the_cli_refuses_a_bad_engine_state_in_one_line(tmp_path, capsys, how):
    """Bug: colswarm run --resume of a checkpoint whose engine arrays are damaged
    (or missing, in resolve mode) got past the checkpoint's checks and ended in
    a traceback from the run (or resumed inexactly) instead of exit 2 with one
    line naming the file and the array, before anything was written."""
    from colswarm.cli import main
    from colswarm.records import write_checkpoint

    sc = scene("polygon", "resolve")
    plain, _, states = checkpoints(sc)
    s = dict(states[cut_with_contacts(plain, states, "resolve")])
    if how == "damaged":
        s["engine/arbiter_shapes"] = s["engine/arbiter_shapes"] + 1000
    else:
        s = {k: v for k, v in s.items() if not k.startswith("engine/")}
    write_checkpoint(tmp_path, s, {"scenario": sc.to_dict(), "contacts": "resolve",
                                   "stability_every": None})
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", "--resume", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("colswarm: error: ") and "engine/" in err \
        and "checkpoint.npz" in err and "cannot be resumed" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_start_positions_inside_a_shape_are_still_refused_for_a_fresh_run():
    """Bug: the start-overlap check (resolve mode, segments and polygons) skipped
    for a run that starts (not resumes) from given positions."""
    from colswarm.config import ScenarioError

    sc = scene("segment", "resolve")
    p = Simulation(sc).p0.copy()
    p[0] = (3.0, 0.0)  # on the wall
    with pytest.raises(ScenarioError, match="no robot may start overlapping"):
        Simulation(sc, start_positions=p).run()
    with pytest.raises(ScenarioError, match="no robot may start overlapping"):
        Simulation(sc, start_positions=p).step()


# ---------------------------------------------------------------- the report
@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
def test_polygons_scenario_resumed_by_the_cli_is_bit_for_bit(tmp_path, mode):
    """Bug (the report): scenarios/polygons.toml at 10 x 10 robots, 600 steps,
    --contacts resolve, checkpoint every 40 steps, stopped after the first
    checkpoint (at a step where robots touch), then colswarm run --resume: its
    trajectory.npz left the uninterrupted run's from the cut on."""
    import itertools
    import tomllib

    from colswarm.cli import main
    from colswarm.config import load_scenario
    from colswarm.records import read_run, start_run, write_checkpoint, write_run
    from tests.helpers import ROOT

    from .test_resume import same_folders

    path = ROOT / "scenarios" / "polygons.toml"
    data = tomllib.loads(path.read_text())
    f = data["formation"]
    sets = {"formation.ranks": 10, "formation.files": 10, "run.steps": 600,
            "run.checkpoint_every": 40, "run.contacts": mode}
    for i, o in enumerate(data["obstacles"]):  # the obstacles' y scaled to the 10 files
        sets[f"obstacles.{i}.y"] = f["center_y"] + 10 / f["files"] * (o["y"] - f["center_y"])
    args = [a for key, v in sets.items() for a in ("--set", f"{key}={v!r}".replace("'", ""))]
    ref = tmp_path / "ref"
    assert main(["run", str(path), "--quiet", "--out", str(ref), *args]) == 0
    sc = load_scenario(path).with_overrides(sets, source="test")
    # the cut: the first step after the first checkpoint where robots touch each
    # other (as a SIGTERM there would stop it)
    rows = read_run(ref)["metrics"]
    touching = np.nonzero(np.asarray(rows["contacts_robot_robot"]) > 0)[0]
    stop_at = int(touching[touching > 40][0])
    out = tmp_path / "cut"
    out.mkdir()
    sim = Simulation(sc)
    start_run(out, sc, sim.laws, sim.contacts_mode)
    meta = {"scenario": sc.to_dict(), "contacts": mode, "stability_every": None}
    calls = itertools.count()
    r = sim.run(checkpoint=lambda s: write_checkpoint(out, s, meta), checkpoint_every=40,
                stop=lambda: next(calls) >= stop_at)
    assert r.status == "interrupted" and r.steps_done == stop_at
    write_run(r, out)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    same_folders(ref, out)
