"""Moving obstacles (obstacles.N.velocity): the potentials, the engine, the
contact counts, the run folder and the frames follow p_o + k v."""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.config import ScenarioError
from colswarm.metrics import COLUMNS
from colswarm.records import read_run, start_run, write_checkpoint, write_run
from colswarm.simulate import Simulation
from tests.helpers import small_scenario
from tests.test_resume import same_folders

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

# the obstacle comes down across the column's path (from y = -6 at 0.15 per step)
CROSSING = {"x": 4.0, "y": -6.0, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5,
            "velocity": [0.02, 0.15]}


def crossing(**sections):
    sections.setdefault("obstacles", [CROSSING])
    return small_scenario(**sections)


def test_velocity_is_validated_and_left_out_while_zero():
    assert "velocity" not in small_scenario().to_dict()["obstacles"][0]
    assert not small_scenario().moving
    sc = crossing()
    assert sc.moving and sc.to_dict()["obstacles"][0]["velocity"] == [0.02, 0.15]
    for bad, rule in (([0.0, float("nan")], r"obstacles\.0\.velocity\[1\]: must be a finite"),
                      ([1.0], r"obstacles\.0\.velocity: must be an array of 2"),
                      ("fast", r"obstacles\.0\.velocity: must be an array of 2"),
                      ([float("inf"), 0.0], r"obstacles\.0\.velocity\[0\]: must be a finite")):
        with pytest.raises(ScenarioError, match=rule):
            small_scenario(obstacles=[{**CROSSING, "velocity": bad}])


def test_uo_points_away_from_the_current_not_the_initial_position():
    """Pattern (a): the circular potential's gradient is along p_i - p_o, so each
    detecting robot's uo is parallel (and opposite in sign to the gradient) to
    its offset from where the obstacle is now."""
    sc = crossing(control={"pattern": "a"})
    sim = Simulation(sc)
    for _ in range(30):
        st = sim.step()
    po_now = sc.obstacle_positions([st.k])[0, 0]
    np.testing.assert_allclose(po_now, [4.0 + 0.6, -6.0 + 4.5])
    near = np.nonzero(np.hypot(*st.uo.T) > 1e-9)[0]
    assert len(near) > 5
    for i in near:
        off_now = st.positions[i] - po_now
        off_then = st.positions[i] - np.array([4.0, -6.0])
        uo = st.uo[i]
        cross_now = abs(uo[0] * off_now[1] - uo[1] * off_now[0]) / np.hypot(*uo) / np.hypot(*off_now)
        cross_then = abs(uo[0] * off_then[1] - uo[1] * off_then[0]) / np.hypot(*uo) / np.hypot(
            *off_then)
        assert cross_now < 1e-9 and uo @ off_now > 0
        assert cross_then > 1e-3
    sim.close()


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_contacts_with_a_moving_obstacle_equal_a_brute_force_count(mode):
    sc = crossing(run={"contacts": mode}, control={"pattern": "a"},
                  obstacles=[{**CROSSING, "x": -1.0, "ko": 5.0}])  # weak: the robots meet it
    r = Simulation(sc).run(steps=80, record_every=1)
    assert r.status == "complete"
    po = r.obstacle_positions
    assert po.shape == (81, 1, 2)
    d = np.hypot(*(r.positions - po[:, :1, :]).transpose(2, 0, 1))
    brute = (d < sc.robot.radius + 1.0).sum(axis=1)
    got = r.metrics[:, COLUMNS.index("contacts_robot_obstacle")]
    assert brute.max() > 0  # the obstacle met the swarm
    np.testing.assert_array_equal(got, brute)
    # the clearance is to the moving obstacle too
    clear = r.metrics[:, COLUMNS.index("min_obstacle_clearance")]
    np.testing.assert_allclose(clear, d.min(axis=1) - sc.robot.radius - 1.0, rtol=0, atol=1e-12)


def test_the_resolve_engine_pushes_robots_off_a_moving_obstacle():
    sc = crossing(run={"contacts": "resolve"}, control={"pattern": "a"},
                  obstacles=[{**CROSSING, "x": -1.0, "ko": 0.0}])  # no potential: the engine alone
    r = Simulation(sc).run(steps=80, record_every=1)
    po = r.obstacle_positions
    d = np.hypot(*(r.positions - po[:, :1, :]).transpose(2, 0, 1))
    free = Simulation(crossing(control={"pattern": "a"},
                               obstacles=[{**CROSSING, "x": -1.0, "ko": 0.0}]))
    rf = free.run(steps=80, record_every=1)
    df = np.hypot(*(rf.positions - po[:, :1, :]).transpose(2, 0, 1))
    assert df.min() < 0.5  # without contacts a robot would pass near its centre
    assert d.min() > 1.0 + sc.robot.radius - 0.2  # held out to within a substep's motion


@pytest.mark.parametrize("pattern", ["c", "e"])
def test_moving_kernel_runs_follow_the_plain_numpy_runs(pattern):
    sc = crossing(control={"pattern": pattern}, noise={"sensing": 0.02, "seed": 1})
    a = Simulation(sc).run(steps=60, record_every=1)
    b = Simulation(sc, plain=True).run(steps=60, record_every=1)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.metrics[:, 6], b.metrics[:, 6])
    assert a.metrics[:, COLUMNS.index("near_obstacle")].max() > 0


def test_the_run_folder_records_obstacle_positions_only_when_one_moves(tmp_path):
    r = Simulation(crossing()).run(steps=20, record_every=5)
    write_run(r, tmp_path / "m")
    got = read_run(tmp_path / "m")
    np.testing.assert_array_equal(got["obstacles"][:, 0], [[4.0 + 0.02 * k, -6.0 + 0.15 * k]
                                                            for k in (0, 5, 10, 15, 20)])
    r2 = Simulation(small_scenario()).run(steps=20, record_every=5)
    write_run(r2, tmp_path / "s")
    assert "obstacles" not in read_run(tmp_path / "s")
    with np.load(tmp_path / "s" / "trajectory.npz") as z:
        assert z.files == ["positions", "steps"]


def test_moving_resume_equals_uninterrupted(tmp_path):
    from tests.test_resume import TOML

    path = tmp_path / "s.toml"
    text = TOML.format(m=6, pattern="e", steps=70, every=0)
    text = text.replace("sigma_o = 1.5\n", "sigma_o = 1.5\nvelocity = [-0.05, 0.02]\n", 1)
    path.write_text(text)
    ref = tmp_path / "ref"
    assert main(["run", str(path), "--quiet", "--out", str(ref), "--set",
                 "run.contacts='resolve'"]) == 0
    from colswarm.config import load_scenario

    sc = load_scenario(path).with_overrides({"run.contacts": "resolve"})
    assert sc.moving
    sim = Simulation(sc)
    out = tmp_path / "cut"
    out.mkdir()
    start_run(out, sc, sim.laws, sim.contacts_mode)
    meta = {"scenario": sc.to_dict(), "contacts": "resolve", "stability_every": None}
    calls = itertools.count()
    r = sim.run(checkpoint=lambda s: write_checkpoint(out, s, meta),
                stop=lambda: next(calls) >= 31)
    assert r.status == "interrupted"
    write_run(r, out)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    same_folders(ref, out)


def test_frames_draw_the_obstacle_where_it_is():
    from colswarm.config import Scenario
    from colswarm.viz.render import FrameRenderer, VideoOptions

    sc = Scenario.from_dict({
        "formation": {"ranks": 1, "files": 1, "head_x": 20.0, "center_y": 45.0},
        "obstacles": [{"x": 120.0, "y": 30.0, "radius": 5.0, "ko": 1.0, "sigma_o": 1.0,
                       "velocity": [-1.0, 0.5]}],
    })
    fr = FrameRenderer(sc, "x", VideoOptions(size=(1280, 720), trails=False),
                       (0.0, 160.0, 0.0, 90.0))
    fr.draw(0, np.array([[20.0, 45.0]]))
    img = fr.rgb()
    assert img[8 * 60, 8 * 120].tolist() == [115, 115, 115]
    fr.draw(40, np.array([[20.0, 45.0]]))  # the centre is at (80, 50) now
    img = fr.rgb()
    assert img[8 * 40, 8 * 80].tolist() == [115, 115, 115]
    assert img[8 * 60, 8 * 120].tolist() == [255, 255, 255]


def test_a_velocity_cannot_be_set_mid_run_and_runaway_obstacles_stop_the_run():
    sim = Simulation(crossing())
    with pytest.raises(ScenarioError, match="fixed once the world is built"):
        sim.set("obstacles.0.velocity", [0.0, 1.0])
    sim.close()
    far = crossing(obstacles=[{**CROSSING, "velocity": [1e6, 0.0]}])
    r = Simulation(far).run(steps=1000)  # the hash holds 2^29 cells of 1.5: about 8e8
    assert r.status == "diverged" and "obstacle 0 (moving) would leave" in r.message
    assert 780 < r.steps_done < 810


@pytest.mark.integration  # figures of a whole run
def test_figures_follow_the_moving_obstacle(tmp_path):
    from colswarm.viz.plots import obstacle_window

    sc = crossing(obstacles=[{**CROSSING, "x": -1.0, "velocity": [2.0, 0.15]}])
    r = Simulation(sc).run(steps=40, record_every=10)
    x0, x1, _, _ = obstacle_window(r)
    assert x0 < -1.0 and x1 > -1.0 + 80.0  # the whole path, not only the start
    from colswarm.cli import main as cli

    write_run(r, tmp_path / "run")
    assert cli(["plot", str(tmp_path / "run"), "--out", str(tmp_path / "fig")]) == 0
    assert (tmp_path / "fig" / "fig9_trajectories_zoom.png").stat().st_size > 1000


# ------------------------------------------------------------------ waypoint paths
PATH = {"x": 0.0, "y": 0.0, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5,
        "path": [[10.0, 0.0], [10.0, 10.0]], "speed": 1.0}


@pytest.mark.parametrize("end, steps, want", [
    ("stop", [0, 5, 15, 20, 100], [[0, 0], [5, 0], [10, 5], [10, 10], [10, 10]]),
    ("reverse", [15, 25, 40, 45], [[10, 5], [10, 5], [0, 0], [5, 0]]),
    ("loop", [20 + 200 ** 0.5, 20 + 200 ** 0.5 + 5], [[0, 0], [5, 0]]),
])
def test_a_path_obstacle_moves_along_its_waypoints_at_its_speed(end, steps, want):
    sc = small_scenario(obstacles=[{**PATH, "path_end": end}])
    assert sc.moving
    np.testing.assert_allclose(sc.obstacle_positions(steps)[:, 0], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("over, rule", [
    ({"path": [[1.0, float("nan")]]}, r"obstacles\.0\.path\[0\]\[1\]: must be a finite"),
    ({"path": [[1.0, 2.0], [1.0, 2.0]]}, r"obstacles\.0\.path\[1\]: the same point"),
    ({"path": [[0.0, 0.0]]}, r"obstacles\.0\.path\[0\]: the same point"),
    ({"path": []}, r"obstacles\.0\.path: must be an array of 1 to"),
    ({"speed": 0.0}, r"obstacles\.0\.speed: must be > 0"),
    ({"velocity": [1.0, 0.0]}, r"obstacles\.0\.path: give the obstacle a velocity or a path"),
    ({"path_end": "bounce"}, r"obstacles\.0\.path_end: must be one of"),
    ({"path": [[1.0, 2.0, 3.0]]}, r"obstacles\.0\.path\[0\]: must be an array of 2"),
])
def test_bad_paths_are_one_line_naming_the_field(over, rule):
    with pytest.raises(ScenarioError, match=rule):
        small_scenario(obstacles=[{**PATH, **over}])
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.speed: there is no path"):
        small_scenario(obstacles=[{**CROSSING, "speed": 1.0}])


@pytest.mark.parametrize("mode", ["detect", "resolve"])
def test_a_path_obstacle_drives_the_potential_the_engine_and_the_contacts(mode):
    # down through the column's head ranks, then back across them (reverse)
    obstacle = {"x": -1.0, "y": -6.0, "radius": 1.0, "ko": 5.0, "sigma_o": 1.5,
                "path": [[-1.0, 6.0], [-3.0, 6.0]], "speed": 0.2, "path_end": "reverse"}
    sc = small_scenario(obstacles=[obstacle], control={"pattern": "a"}, run={"contacts": mode})
    r = Simulation(sc).run(steps=90, record_every=1)
    assert r.status == "complete"
    po = r.obstacle_positions
    np.testing.assert_allclose(po[30, 0], [-1.0, 0.0], atol=1e-12)
    d = np.hypot(*(r.positions - po[:, :1, :]).transpose(2, 0, 1))
    brute = (d < sc.robot.radius + 1.0).sum(axis=1)
    got = r.metrics[:, COLUMNS.index("contacts_robot_obstacle")]
    assert brute.max() > 0
    np.testing.assert_array_equal(got, brute)
    if mode == "detect":  # uo along the offset from the current centre
        sim = Simulation(sc)
        for _ in range(30):
            st = sim.step()
        now = sc.obstacle_positions([30])[0, 0]
        i = int(np.argmax(np.hypot(*st.uo.T)))
        off = st.positions[i] - now
        assert abs(st.uo[i, 0] * off[1] - st.uo[i, 1] * off[0]) < 1e-9 * np.hypot(*off) * \
            np.hypot(*st.uo[i]) and st.uo[i] @ off > 0
        sim.close()


def test_a_wall_too_fast_for_the_substeps_is_refused_in_resolve_mode():
    """A wall (R = 0.1) moving 2 d per step in 4 substeps jumps 0.5 per substep,
    more than robot.radius + R = 0.2: the engine carried it through the whole
    column (found by a hostile review).  Refused in resolve mode, naming the field;
    16 substeps (0.125 each) push the robots along instead; detect mode is free."""
    wall = {"shape": "segment", "x": 8.0, "y": 0.0, "vertices": [[0.0, -5.0], [0.0, 5.0]],
            "radius": 0.1, "ko": 0.0, "sigma_o": 1.5, "velocity": [-2.0, 0.0]}
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.velocity: in resolve mode an "
                       r"obstacle must move less than robot\.radius \+ radius = 0\.2 per engine"
                       r" substep.*above 10$"):
        small_scenario(obstacles=[wall], run={"contacts": "resolve", "steps": 12})
    small_scenario(obstacles=[wall], run={"contacts": "detect", "steps": 12})
    path = {**wall, "velocity": [0.0, 0.0], "path": [[-20.0, 0.0]], "speed": 2.0}
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.speed: in resolve mode"):
        small_scenario(obstacles=[path], run={"contacts": "resolve", "steps": 12})
    sc = small_scenario(obstacles=[wall], run={"contacts": "resolve", "steps": 12,
                                               "substeps": 16})
    r = Simulation(sc).run(steps=12, record_every=1)
    wall_x = r.obstacle_positions[:, 0, 0]
    # every robot stays ahead of (at smaller x than) the wall's far face, pushed along
    assert np.all(r.positions[-1, :, 0] < wall_x[-1] - 0.1)
    assert r.positions[-1, :, 0].max() < r.positions[0, :, 0].min()
