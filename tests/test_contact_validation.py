"""Contact validation (colswarm.metrics.ContactTally / ContactReport, issue 29):
robots inside obstacles per obstacle and over all, counted at every state.
The expected numbers are computed here from the positions by hand-written
numpy, never by the code under test."""

from __future__ import annotations

import numpy as np
import pytest

from colswarm import Simulation, load_run, write_run
from colswarm.config import Scenario
from colswarm.metrics import ContactReport, ContactTally
from colswarm.records import RunFolderError, read_run
from tests.helpers import small_scenario


def _scene(**run) -> Scenario:
    """Two circles side by side ahead of a 3 x 3 grid."""
    data = {
        "name": "contacts",
        "formation": {"ranks": 3, "files": 3, "head_x": 0.0, "center_y": 0.0},
        "target": {"xg": 60.0},
        "obstacles": [{"x": 10.0, "y": 0.0, "radius": 2.0, "ko": 450.0, "sigma_o": 1.5},
                      {"x": 10.0, "y": 6.0, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5}],
        "run": {"steps": 0, **run},
    }
    return Scenario.from_dict(data, "contacts")


def test_hand_placed_robots_are_counted_per_obstacle():
    sc = _scene()
    r = sc.robot.radius
    p = sc.graph.reference.copy()
    p[:] = [-50.0, 0.0]  # far from both
    p[:, 1] += np.arange(len(p)) * 3.0
    p[2] = [10.0 + 1.0, 0.0]  # centre inside obstacle 0 (1.0 of 2.0 from its centre)
    p[5] = [10.0 + 2.0 + r - 0.05, 0.0]  # edge inside obstacle 0 by 0.05 (r > 0.05), centre out
    p[7] = [10.0, 6.0 + 1.0 + r - 0.04]  # edge inside obstacle 1 by 0.04
    res = Simulation(sc, start_positions=p).run(steps=0, progress=False)
    rep = res.contacts
    o0, o1 = rep.rows
    assert (o0.inside_edge_robot_steps, o0.inside_centre_robot_steps) == (2, 1)
    assert (o0.inside_edge_robots, o0.inside_centre_robots) == (2, 1)
    assert o0.deepest_penetration == pytest.approx(2.0 + r - 1.0)
    assert (o0.deepest_step, o0.deepest_robot) == (0, 2)
    assert (o1.inside_edge_robot_steps, o1.inside_centre_robot_steps) == (1, 0)
    assert o1.deepest_penetration == pytest.approx(0.04)
    assert o1.deepest_robot == 7 and o1.shape == "circle"
    a = rep.any
    assert (a.inside_edge_robot_steps, a.inside_edge_robots, a.inside_edge_steps) == (3, 3, 1)
    assert a.deepest_penetration == pytest.approx(2.0 + r - 1.0) and a.deepest_robot == 2
    assert rep.deepest_obstacle() == "0" and a.states == 1


def _by_hand(positions: np.ndarray, sc: Scenario) -> dict[str, int | float]:
    """The contact measures from every state's positions (circles)."""
    r = sc.robot.radius
    po = np.array([[o.x, o.y] for o in sc.obstacles])
    R = np.array([o.radius for o in sc.obstacles])
    dist = np.linalg.norm(positions[:, :, None, :] - po[None, None], axis=-1)  # (K, N, c)
    edge = dist < r + R
    centre = dist < R
    return {"inside_edge_robot_steps": int(edge.any(axis=2).sum()),
            "inside_centre_robot_steps": int(centre.any(axis=2).sum()),
            "inside_edge_robots": int(edge.any(axis=(0, 2)).sum()),
            "inside_centre_robots": int(centre.any(axis=(0, 2)).sum()),
            "deepest_penetration": float(max(0.0, (r + R - dist).max())),
            "inside_steps": int(edge.any(axis=(1, 2)).sum())}


@pytest.mark.parametrize("plain", [False, True])
def test_a_run_counts_every_state_whatever_the_frame_stride(plain):
    # a weak obstacle (ko = 5) right ahead of the swarm: robots do go in
    sc = small_scenario(control={"pattern": "a"}, run={"steps": 60, "record_every": 1})
    sc = Scenario.from_dict({**sc.to_dict(), "obstacles": [
        {"x": 2.0, "y": 0.4, "radius": 1.0, "ko": 5.0, "sigma_o": 1.5}]}, "small")
    full = Simulation(sc, plain=plain).run(progress=False)
    want = _by_hand(full.positions, sc)
    assert want["inside_edge_robot_steps"] > 0 and want["inside_centre_robot_steps"] > 0
    assert full.contacts.measures() == pytest.approx(want, rel=0, abs=1e-12)
    assert full.contacts.any.deepest_penetration == pytest.approx(
        -np.nanmin(full.metrics["min_obstacle_clearance"]), abs=1e-12)
    sparse = Scenario.from_dict({**sc.to_dict(), "run": {**sc.to_dict()["run"], "record_every": 7}},
                                "small")
    strided = Simulation(sparse, plain=plain).run(progress=False)
    assert len(strided.frame_steps) < len(full.frame_steps)
    assert strided.contacts == full.contacts


def test_compiled_and_plain_tallies_agree_on_random_distances():
    rng = np.random.default_rng(3)
    R = np.array([1.0, 2.5, 0.5])
    tallies = [ContactTally(40, [None] * 3, 0.4, plain=p) for p in (False, True)]
    for k in range(30):
        dist = rng.uniform(-1.0, 4.0, (40, 3))
        for t in tallies:
            t(k, dist, R)
    a, b = (t.report() for t in tallies)
    assert a == b
    assert a.any.inside_edge_robot_steps > 0 and a.rows[2].inside_centre_robot_steps > 0


def test_the_folder_keeps_it_and_a_damaged_file_is_named(tmp_path):
    sc = small_scenario(run={"steps": 30})
    res = Simulation(sc).run(progress=False)
    folder = write_run(res, tmp_path / "run")
    assert load_run(folder).contacts == res.contacts
    assert read_run(folder)["contacts"] == res.contacts
    text = (folder / "contacts.csv").read_text()
    assert text.splitlines()[-1].startswith("any,")
    (folder / "contacts.csv").write_text(text.replace(",0,", ",x,", 1))
    with pytest.raises(RunFolderError, match="contacts.csv: unreadable"):
        load_run(folder)
    (folder / "contacts.csv").unlink()  # a folder from before contact validation
    assert load_run(folder).contacts is None


def test_report_round_trips_through_its_csv():
    t = ContactTally(5, [None], 0.5)
    t(0, np.array([[0.3], [9.0], [0.9], [9.0], [9.0]]), np.array([1.0]))
    rep = t.report()
    lines = rep.csv().splitlines()
    cols = {h: [ln.split(",")[i] for ln in lines[1:]] for i, h in enumerate(lines[0].split(","))}
    assert ContactReport.from_columns(cols) == rep
    assert rep.any.inside_edge_robot_steps == 2 and rep.any.inside_centre_robot_steps == 2


def test_the_run_summary_says_how_many_robot_steps_were_inside(tmp_path, capsys):
    from colswarm.cli import main
    from tests.helpers import SMALL_SCENE

    path = tmp_path / "s.toml"
    path.write_text("[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n"
                    "[control]\npattern = 'a'\n"
                    + SMALL_SCENE.replace("x = 6.0", "x = 2.0").replace("ko = 450.0", "ko = 5.0")
                    + "[run]\nsteps = 60\nrecord_every = 1\n")
    assert main(["run", str(path), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    run = read_run(tmp_path / "r")
    from colswarm.config import load_scenario

    want = _by_hand(run["positions"], load_scenario(path))
    assert want["inside_edge_robot_steps"] > 0
    assert (f"Contacts: {want['inside_edge_robot_steps']} robot-steps with a robot's edge inside "
            f"an obstacle ({want['inside_edge_robots']} robots, in {want['inside_steps']} of 61 "
            "steps)") in out
    assert "contacts.csv" in out


def test_a_folder_made_before_contact_validation_is_not_reused(tmp_path):
    from colswarm.records import run_into

    sc = small_scenario(run={"steps": 10})
    first = run_into(tmp_path / "r", sc)
    assert first.status == "complete" and (tmp_path / "r" / "contacts.csv").is_file()
    assert run_into(tmp_path / "r", sc).reused
    (tmp_path / "r" / "contacts.csv").unlink()  # as an older colswarm left it
    again = run_into(tmp_path / "r", sc)
    assert not again.reused and "contacts.csv is missing" in again.why
    assert read_run(tmp_path / "r")["contacts"] == first.result.contacts


def test_sweeps_and_tune_read_the_contact_measures_from_the_folder(tmp_path):
    from colswarm.experiments.sweep import RANKABLE, SUMMARY, summarise
    from colswarm.measures import CONTACT_MEASURES

    sc = small_scenario(control={"pattern": "a"}, run={"steps": 60, "record_every": 1})
    sc = Scenario.from_dict({**sc.to_dict(), "obstacles": [
        {"x": 2.0, "y": 0.4, "radius": 1.0, "ko": 5.0, "sigma_o": 1.5}]}, "small")
    res = Simulation(sc).run(progress=False)
    folder = write_run(res, tmp_path / "run")
    got = summarise(folder)
    want = _by_hand(res.positions, sc)
    assert set(CONTACT_MEASURES) <= set(SUMMARY) and "inside_edge_robot_steps" in RANKABLE
    assert {m: got[m] for m in CONTACT_MEASURES} == pytest.approx(want, rel=0, abs=1e-12)


def test_a_hand_edited_contacts_csv_is_refused_and_its_run_made_again(tmp_path):
    """The outsider's edits: the any row's robot-steps from 449 to 9 (below an
    obstacle's), a negative count; each is refused by name, and run_into does
    not reuse the folder but runs it again."""
    from colswarm.records import run_into

    sc = small_scenario(control={"pattern": "a"}, run={"steps": 40})
    sc = Scenario.from_dict({**sc.to_dict(), "obstacles": [
        {"x": 2.0, "y": 0.4, "radius": 1.0, "ko": 5.0, "sigma_o": 1.5}]}, "small")
    first = run_into(tmp_path / "r", sc)
    rep = first.result.contacts
    assert rep.any.inside_edge_robot_steps > 1
    path = tmp_path / "r" / "contacts.csv"
    good = path.read_text()
    lines = good.splitlines()
    for edit, why in ((lambda c: c[:2] + ["1"] + c[3:], "row any: "),
                      (lambda c: c[:4] + ["-3"] + c[5:], "negative")):
        cells = lines[-1].split(",")
        path.write_text("\n".join(lines[:-1] + [",".join(edit(cells))]) + "\n")
        with pytest.raises(RunFolderError, match=why):
            read_run(tmp_path / "r")
        again = run_into(tmp_path / "r", sc)
        assert not again.reused and path.read_text() == good
