"""The pymunk world: batch buffers, the engine against the integrator (8),
contact handling and contact counting."""

from __future__ import annotations

import numpy as np
import pytest
from pymunk import batch
from scipy.spatial.distance import cdist

from colswarm.config import Scenario
from colswarm.controller import Controller
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation, initial_positions
from colswarm.world import World
from tests.helpers import small_scenario


def make_world(mode="detect", n_obstacles=2):
    p = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), -1).reshape(-1, 2)
    po = np.array([[10.0, 0.0], [-10.0, 5.0]])[:n_obstacles]
    return World(p, 0.1, po, np.array([1.0, 2.0])[:n_obstacles], contacts=mode)


def test_velocity_buffer_is_sized_to_every_body_and_checked():
    w = make_world()
    buf = batch.Buffer()
    batch.get_space_bodies(w.space, batch.BodyFields.BODY_ID, buf)
    n_listed = len(np.frombuffer(buf.int_buf(), dtype=np.uintp))
    assert w.n_records == n_listed
    assert w.n_records >= w.n + len(w.obstacle_bodies)  # robots and obstacles' bodies
    # a short buffer (robots only) is refused instead of writing garbage
    with pytest.raises(ValueError, match="one record per body"):
        w._write_velocities(np.zeros((w.n, 2)))
    with pytest.raises(ValueError):
        w._write_velocities(np.zeros((w.n_records - 1, 2)))
    # a full-size buffer lands on the right bodies
    u = np.arange(2 * w.n, dtype=float).reshape(-1, 2) / 100
    w.step(u)
    for i, body in enumerate(w.robot_bodies):
        assert tuple(body.velocity) == pytest.approx(tuple(u[i]))
    for body in w.obstacle_bodies:
        assert tuple(body.position) in {(10.0, 0.0), (-10.0, 5.0)}  # static bodies untouched


def test_step_is_exact_integrator_without_contacts():
    w = make_world()
    p0 = w.positions()
    u = np.random.default_rng(0).normal(0, 0.1, p0.shape)
    assert np.array_equal(w.step(u), p0 + u)


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_detect_mode_equals_numpy_integrator(pattern, pipelined):
    """In detect mode the engine's trajectory is p[k+1] = p[k] + u[k] (8) to 1e-9
    over 300 steps, on a small grid that passes an obstacle (contacts included),
    with the engine step run in sequence or overlapped with the controller."""
    sc = small_scenario(control={"pattern": pattern}, run={"steps": 300, "record_every": 1})
    result = Simulation(sc, pipelined=pipelined).run()
    assert result.status == "complete", result.message
    ctrl = Controller(sc, sc.laws())
    p = initial_positions(sc)
    ref = [p]
    for _ in range(300):
        p = p + ctrl(p)[0].u
        ref.append(p)
    np.testing.assert_allclose(result.positions, np.array(ref), rtol=0, atol=1e-9)
    # the run did meet the obstacle: some robot detected it
    assert result.column("min_obstacle_clearance").min() < 3.0


def head_on(mode: str, substeps: int = 4):
    """One robot driven straight at an obstacle (no obstacle repulsion: ko = 0)."""
    sc = Scenario.from_dict({
        "formation": {"ranks": 1, "files": 1, "head_x": 0.0, "center_y": 0.0},
        "control": {"kg": 5.0}, "target": {"xg": 20.0},
        "obstacles": [{"x": 10.0, "y": 0.0, "radius": 1.0, "ko": 0.0, "sigma_o": 2.0}],
        "run": {"steps": 60, "contacts": mode, "substeps": substeps},
    })
    return Simulation(sc).run()


@pytest.mark.parametrize("substeps", [2, 4, 8])
def test_resolve_stops_robot_within_tolerance(substeps):
    r = head_on("resolve", substeps)
    x = r.positions[:, 0, 0]
    clearance = r.column("min_obstacle_clearance")
    # stated tolerance: one substep of motion, |u| / substeps, plus the slop
    u_max = r.column("step_max").max()
    tol = u_max / substeps + 1e-3 * 0.1
    assert clearance.min() >= -tol
    assert x[-1] < 10.0 - 1.0  # still in front of the obstacle
    assert r.column("contacts_robot_obstacle")[-1] == 1  # resting against it
    assert r.column("engine_correction_max").max() > 0.5  # the engine did hold it back


def test_detect_counts_contact_but_passes_through():
    r = head_on("detect")
    x = r.positions[:, 0, 0]
    assert x[-1] > 10.0 + 1.0 + 0.1  # passed through: the paper's ideal dynamics
    contacts = r.column("contacts_robot_obstacle")
    assert contacts.sum() >= 1
    # counted exactly at the states where the circles overlap
    assert np.array_equal(contacts > 0, r.column("min_obstacle_clearance") < 0)


def geometric_counts(p, po, R, r):
    d = cdist(p, p)
    iu = np.triu_indices(len(p), 1)
    rr = int(np.sum(d[iu] < 2 * r))
    ro = int(np.sum(cdist(p, po) < r + R[None, :]))
    return rr, ro


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_engine_contact_counts_equal_geometric_counts(mode):
    """A crowded swarm (spacing 0.15 < 2r) pushed through an obstacle: at every
    state the engine's counts equal a brute-force count of overlapping circles."""
    sc = small_scenario(
        formation={"spacing": 0.15, "jitter": 0.03, "seed": 5, "head_x": 4.5},
        control={"pattern": "a", "kc": 0.5},
        obstacles=[{"x": 5.5, "y": 0.2, "radius": 0.5, "ko": 5.0, "sigma_o": 1.0}],
        run={"steps": 80, "record_every": 1, "contacts": mode},
    )
    r = Simulation(sc).run()
    po, R = np.array([[5.5, 0.2]]), np.array([0.5])
    counts = np.array([geometric_counts(p, po, R, 0.1) for p in r.positions])
    np.testing.assert_array_equal(r.column("contacts_robot_robot"), counts[:, 0])
    np.testing.assert_array_equal(r.column("contacts_robot_obstacle"), counts[:, 1])
    assert counts[:, 0].max() > 10 and counts[:, 1].max() > 0  # the test had contacts to count


def test_contact_free_run_reports_zero():
    sc = small_scenario(obstacles=[], run={"steps": 100})
    r = Simulation(sc).run()
    assert r.column("contacts_robot_robot").max() == 0
    assert r.column("contacts_robot_obstacle").max() == 0
    assert r.column("min_robot_distance").min() > 0.2


def test_initial_contacts_come_from_engine_queries():
    w = World(np.array([[0.0, 0.0], [0.15, 0.0], [5.0, 0.0]]), 0.1, np.array([[5.5, 0.0]]),
              np.array([0.5]))
    c = w.query_contacts()
    assert c.robot_robot.tolist() == [[0, 1]]
    assert c.robot_obstacle.tolist() == [[2, 0]]


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_pipelined_loop_gives_identical_records(mode):
    sc = small_scenario(formation={"jitter": 0.1, "spacing": 0.3},
                        run={"steps": 120, "record_every": 1, "contacts": mode})
    a = Simulation(sc, pipelined=True).run()
    b = Simulation(sc, pipelined=False).run()
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.metrics, b.metrics)
    if mode == "resolve":
        assert a.column("contacts_robot_robot").max() > 0  # some steps were mispredicted


def test_predict_is_exact_without_contacts():
    for substeps in (1, 3, 4):
        p = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0)), -1).reshape(-1, 2)
        w = World(p, 0.1, np.empty((0, 2)), np.empty(0), contacts="resolve", substeps=substeps)
        u = np.random.default_rng(substeps).normal(0, 0.1, p.shape)
        assert np.array_equal(w.step(u), w.predict(p, u))


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_contact_kernel_equals_numpy_filter(mode):
    """kernels.contact_pairs (the loop's path) gives exactly the pairs of the
    numpy filter World.contacts_plain, on a crowded swarm shaken near two
    obstacles."""
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2)
    p = 0.18 * g + 0.02 * rng.standard_normal(g.shape)
    po, R = np.array([[2.3, 1.0], [1.0, 2.4]]), np.array([0.4, 0.3])
    w = World(p, 0.1, po, R, contacts=mode, substeps=2)
    seen = np.zeros(2, dtype=int)
    for _ in range(40):
        q = w.step(rng.normal(0.0, 0.05, p.shape))
        a, b = w.contacts(q), w.contacts_plain(q)
        np.testing.assert_array_equal(a.robot_robot, b.robot_robot)
        np.testing.assert_array_equal(a.robot_obstacle, b.robot_obstacle)
        seen += a.counts
    assert seen[0] > 0 and seen[1] > 0  # there were contacts of both kinds to compare


SLOP = 1e-3 * 0.1  # README "The world": collision slop 1e-3 r, r = 0.1
HEAD_ON_SPEEDS = (0.0285, 0.1527, 0.1993, 0.2381)  # the worst found on a grid of speeds


def robot_pair_head_on(substeps, speed, steps=40, mode="resolve"):
    """Two robots driven at each other at ``speed`` each (no controller), a
    hair off the same line: their centre distance after every step and the
    engine's robot-robot contact count of each state."""
    w = World(np.array([[0.0, 0.0], [2.0, 0.013]]), 0.1, np.empty((0, 2)), np.empty(0),
              contacts=mode, substeps=substeps)
    u = np.array([[speed, 0.0], [-speed, 0.0]])
    dist, counts = [], []
    for _ in range(steps):
        p = w.step(u)
        dist.append(float(np.hypot(*(p[0] - p[1]))))
        counts.append(w.contacts(p).counts[0])
    return np.array(dist), np.array(counts)


@pytest.mark.parametrize("substeps", [1, 2, 4, 8])
def test_resolve_robot_pair_head_on_within_one_substep_of_closing_motion(substeps):
    """Two robots driven head-on into each other in resolve mode (the same
    pair in detect mode passes through: centres within 0.02): they sink into
    each other by at most one substep of their closing motion,
    |u_i - u_j| / substeps, plus the slop, and the engine counts a contact
    exactly at the states where the circles overlap."""
    for speed in HEAD_ON_SPEEDS:
        dist, counts = robot_pair_head_on(substeps, speed)
        closing = 2 * speed
        assert dist.min() >= 0.2 - (closing / substeps + SLOP), (speed, dist.min())
        assert counts.sum() > 0  # they met
        np.testing.assert_array_equal(counts, (dist < 0.2).astype(int))  # brute force
    free, _ = robot_pair_head_on(substeps, 0.05, mode="detect")
    assert free.min() < 0.02


def pile_up(substeps):
    """A 5 x 5 swarm (gaps of 0.05 between robots) driven by its target into a
    large obstacle straight ahead (ko = 0: nothing repels them but the
    engine): the robots behind push those in front against it."""
    sc = Scenario.from_dict({
        "formation": {"ranks": 5, "files": 5, "spacing": 0.25, "head_x": 0.0, "center_y": 0.0,
                      "jitter": 0.01, "seed": 2},
        "control": {"pattern": "a", "kg": 0.3, "kc": 0.5},
        "target": {"xg": 20.0},
        "obstacles": [{"x": 4.5, "y": 0.0, "radius": 3.0, "ko": 0.0, "sigma_o": 1.0}],
        "run": {"steps": 100, "record_every": 1, "contacts": "resolve", "substeps": substeps},
    })
    return sc, Simulation(sc).run()


def check_pile_up(substeps):
    sc, r = pile_up(substeps)
    assert r.status == "complete", r.message
    P = r.positions
    ctrl = Controller(sc, sc.laws())
    u_max = np.array([np.hypot(*ctrl(p)[0].u.T).max() for p in P])  # commanded at each state
    clearance = np.hypot(P[..., 0] - 4.5, P[..., 1]) - 0.1 - 3.0  # (frames, N), brute force
    # after step k the overlap is at most one substep of the largest commanded |u[k]|
    tol = u_max[:-1] / substeps + SLOP
    worst = -clearance[1:].min(axis=1)
    assert np.all(worst <= tol), (worst / tol).max()
    np.testing.assert_allclose(r.column("min_obstacle_clearance"), clearance.min(axis=1),
                               rtol=0, atol=1e-12)
    counts = np.array([geometric_counts(p, np.array([[4.5, 0.0]]), np.array([3.0]), 0.1)
                       for p in P])
    np.testing.assert_array_equal(r.column("contacts_robot_robot"), counts[:, 0])
    np.testing.assert_array_equal(r.column("contacts_robot_obstacle"), counts[:, 1])
    # it was a pile-up: many robots against the obstacle and each other, held
    # back by the engine, and the swarm still in front of the obstacle
    assert counts[:, 1].max() >= 10 and counts[:, 0].max() >= 10
    assert r.column("engine_correction_max").max() > 0.05
    assert P[-1, :, 0].max() < 4.5


@pytest.mark.parametrize("substeps", [2, 4, 8])
def test_resolve_pile_up_against_an_obstacle(substeps):
    """No robot of a pile-up sinks into the obstacle by more than the stated
    tolerance (one substep of the largest commanded |u| plus the slop) at any
    step, and the engine's contact counts equal a brute-force count."""
    check_pile_up(substeps)


@pytest.mark.xfail(strict=True, reason=(
    "with run.substeps = 1 the pile-up's front robots sink into the obstacle by "
    "1.035 times the stated tolerance |u| / substeps + slop"))
def test_resolve_pile_up_against_an_obstacle_one_substep():
    check_pile_up(1)
