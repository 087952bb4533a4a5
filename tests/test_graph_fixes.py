"""Formation graphs, the review's findings (issue #17): a formation file that
changed under a run (resume, read-back), formation files that gave tracebacks,
relative paths, the value of a shape field at its default in sweeps and plots."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.records import load_run
from colswarm.simulate import Simulation

from .test_graphs import FILE_SCENARIO, SQUARE, write_csv

SQUARE_EDGES = [(0, 1), (0, 2), (1, 3), (2, 3)]
MOVED = [(0.0, 0.0), (0.0, -1.5), (-1.0, 0.0), (-1.0, -1.0)]


def file_scenario(tmp_path, offsets=SQUARE, edges=SQUARE_EDGES, name="f.csv", steps=5):
    f = tmp_path / name
    write_csv(f, offsets, edges)
    s = tmp_path / "s.toml"
    s.write_text(FILE_SCENARIO.format(path=name).replace("steps = 5", f"steps = {steps}"))
    return s, f


def one_error_line(capsys):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


# ------------------------------------------------- 1: resume after a change
def test_resume_refuses_a_formation_file_changed_since_the_run_started(tmp_path, monkeypatch,
                                                                      capsys):
    """A run of a formation file stopped after its first checkpoints, the
    file changed, then --resume: refused (exit 2, one line naming
    formation.path), the folder left as it was (no hybrid 'complete' run made
    half of the old file, half of the new).  Unchanged, the resume runs."""
    s, f = file_scenario(tmp_path, steps=30)
    out = tmp_path / "run"
    run = Simulation.run

    def cut(self, *a, **kw):
        calls = itertools.count()
        kw["stop"] = lambda: next(calls) >= 12
        return run(self, *a, **kw)

    monkeypatch.setattr(Simulation, "run", cut)
    main(["run", str(s), "--out", str(out), "--checkpoint-every", "4", "--quiet"])
    monkeypatch.setattr(Simulation, "run", run)
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "interrupted" and (out / "checkpoint.npz").is_file()
    capsys.readouterr()
    write_csv(f, MOVED, SQUARE_EDGES)
    assert main(["run", "--resume", str(out), "--quiet"]) == 2
    err = one_error_line(capsys)
    assert "formation.path" in err and "changed since the run started" in err, err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    write_csv(f, SQUARE, SQUARE_EDGES)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert load_run(out).status == "complete"


# --------------------------------------------- 2: reading back a file's run
def test_a_finished_run_reads_back_the_formation_it_used(tmp_path):
    """A 4-robot run of a formation file; then the file is rewritten with 3
    or 6 robots, or deleted: load_run (plot, render, view) gives the run's own
    4-robot graph (kept in the folder's formation.npz), the scenario still
    naming the path, and the same content key as the run's manifest."""
    from colswarm.records import result_key
    from colswarm.viz.viewer import ReplaySource

    s, f = file_scenario(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet"]) == 0
    key = json.loads((out / "manifest.json").read_text())["run_key"]
    ref = load_run(out).scenario.graph.reference.copy()
    for rows in ([(0.0, 0.0), (0.0, -1.0), (-1.0, 0.0)],
                 SQUARE + [(-2.0, 0.0), (-2.0, -1.0)]):
        write_csv(f, rows, [(i, i + 1) for i in range(len(rows) - 1)])
        back = load_run(out)
        assert back.scenario.n_robots == 4 and back.scenario.formation.path == str(f.resolve())
        np.testing.assert_array_equal(back.scenario.graph.reference, ref)
        assert result_key(back) == key
        assert ReplaySource(out).scenario.n_robots == 4
    f.unlink()
    assert load_run(out).scenario.graph.links.tolist() == [list(e) for e in SQUARE_EDGES]
    assert main(["plot", str(out), "--out", str(tmp_path / "png")]) == 0


def test_an_older_run_folder_refuses_a_changed_formation_file(tmp_path, capsys):
    """A run folder without formation.npz (as written before it was kept):
    a file changed to another graph or another number of robots is refused,
    one line, not drawn with wrong counts (render's IndexError)."""
    from colswarm.records import RunFolderError

    s, f = file_scenario(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet"]) == 0
    (out / "formation.npz").unlink()
    assert load_run(out).scenario.n_robots == 4
    write_csv(f, MOVED, SQUARE_EDGES)
    with pytest.raises(RunFolderError, match="not the formation file the run used"):
        load_run(out)
    man = json.loads((out / "manifest.json").read_text())
    del man["formation_graph"]  # older still: only the count can be checked
    (out / "manifest.json").write_text(json.dumps(man))
    write_csv(f, SQUARE + [(-2.0, 0.0), (-2.0, -1.0)], SQUARE_EDGES + [(2, 4), (4, 5)])
    with pytest.raises(RunFolderError, match="6 robots but the run's trajectory.npz 4"):
        load_run(out)
    capsys.readouterr()
    assert main(["render", str(out), "-o", str(tmp_path / "a.png")]) == 2
    assert "6 robots" in one_error_line(capsys)


# ------------------------------------- 3, 4, 5, 9: formation files' messages
def _npz(f, offsets, edges):
    np.savez(f, offsets=np.asarray(offsets, dtype=float), edges=np.asarray(edges))


@pytest.mark.parametrize("make, needles", [
    # 3: the NPZ reader checks finiteness as the CSV reader does
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (np.nan, 1.0)], [(0, 1)]),
     ["formation.path", "robot 1 must be finite"]),
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (np.inf, 1.0)], [(0, 1)]),
     ["formation.path", "robot 1 must be finite"]),
    # 3: a far offset of a file names its path, not head_x
    (lambda f: write_csv(f, [(0.0, 0.0), (-2e7, 0.0)], [(0, 1)]),
     ["formation.path", "+-1e+07"]),
    # 4: an edge index beyond int64
    (lambda f: f.write_text(f"robot,0,0\nrobot,0,-1\nedge,0,{2**63}\n"),
     ["formation.path", "line 3", "does not exist"]),
    (lambda f: _npz(f.with_suffix(".npz"), [(0.0, 0.0), (0.0, -1.0)],
                    np.array([[0, 2**63 + 5]], dtype=np.uint64)),
     ["formation.path", "does not exist"]),
    # 5: a .npy array named .npz; 9: not a zip at all (not numpy's allow_pickle hint)
    (lambda f: np.save(f.with_suffix(".npz.npy"), np.zeros((2, 2))) or
     f.with_suffix(".npz.npy").rename(f.with_suffix(".npz")),
     ["formation.path", "not an NPZ (zip) archive", ".npy"]),
    (lambda f: f.with_suffix(".npz").write_text("robot,0,0\n"),
     ["formation.path", "not an NPZ (zip) archive"]),
    # 9: not a regular file
    (lambda f: f.with_suffix(".npz").symlink_to("/dev/zero"),
     ["formation.path", "not a regular file"]),
])
def test_formation_files_that_gave_tracebacks_are_one_line_errors(tmp_path, capsys, make,
                                                                  needles):
    f = tmp_path / "form.csv"
    make(f)
    name = "form.npz" if f.with_suffix(".npz").exists() or f.with_suffix(".npz").is_symlink() \
        else "form.csv"
    (tmp_path / "s.toml").write_text(FILE_SCENARIO.format(path=name))
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = one_error_line(capsys)
    for n in needles:
        assert n in err, err
    assert "allow_pickle" not in err
    assert not out.exists()


def test_a_fifo_and_a_huge_file_are_refused_before_reading(tmp_path, monkeypatch):
    """A FIFO (which would block the read for ever) and a file above the size
    limit are refused from their stat, not read."""
    import os

    from colswarm.scene import formation

    os.mkfifo(tmp_path / "f.csv")
    with pytest.raises(formation.FormationError, match="not a regular file"):
        formation.read_formation_file(tmp_path / "f.csv")
    write_csv(tmp_path / "g.csv", SQUARE, SQUARE_EDGES)
    monkeypatch.setattr(formation, "MAX_FILE_BYTES", 20)
    with pytest.raises(formation.FormationError, match="more than a formation file may hold"):
        formation.read_formation_file(tmp_path / "g.csv")


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    """A UTF-8 CSV saved by a spreadsheet starts with a BOM: the same formation."""
    from colswarm.scene.formation import read_formation_file

    write_csv(tmp_path / "a.csv", SQUARE, SQUARE_EDGES)
    (tmp_path / "b.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "a.csv").read_bytes())
    for got, want in zip(read_formation_file(tmp_path / "b.csv"),
                         read_formation_file(tmp_path / "a.csv")):
        np.testing.assert_array_equal(got, want)


# -------------------------------------------------- 6: relative paths
def test_a_relative_formation_path_resolves_from_the_file_that_set_it(tmp_path, monkeypatch):
    """scenario file: its folder; --set / with_overrides: the current folder;
    from_dict(data, source): source's folder (or base); a sweep case: the
    sweep file's folder.  Always held (and recorded) absolute, so that plot,
    render and load_run work from any folder."""
    from colswarm.config import Scenario
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "forms").mkdir()
    (tmp_path / "elsewhere").mkdir()
    s, f = file_scenario(tmp_path / "forms", name="f.csv")
    want = str(f.resolve())
    monkeypatch.chdir(tmp_path / "elsewhere")
    data = {"formation": {"shape": "file", "path": "f.csv", "head_x": 0.0, "center_y": 0.0},
            "target": {"xg": 60.0}}
    assert Scenario.from_dict(data, str(s)).formation.path == want
    assert Scenario.from_dict(data, base=tmp_path / "forms").formation.path == want
    grid = Scenario.from_dict({"target": {"xg": 60.0}, "formation": {"head_x": 0.0,
                                                                     "center_y": 0.0}})
    monkeypatch.chdir(tmp_path / "forms")
    sc = grid.with_overrides({"formation.shape": "file", "formation.path": "f.csv"})
    assert sc.formation.path == want
    out = tmp_path / "run"
    assert main(["run", "s.toml", "--set", 'formation.path="./f.csv"', "--out", str(out),
                 "--quiet"]) == 0
    assert json.loads((out / "manifest.json").read_text())["scenario"]["formation"]["path"] \
        == want
    sweep = tmp_path / "forms" / "sw.toml"
    sweep.write_text('base = "s.toml"\n[axes]\n"formation.path" = ["f.csv", "g.csv"]\n')
    write_csv(tmp_path / "forms" / "g.csv", MOVED, SQUARE_EDGES)
    monkeypatch.chdir(tmp_path / "elsewhere")
    cases = load_sweep(sweep).cases
    assert [c.scenario["formation"]["path"] for c in cases] == [want, str(
        (tmp_path / "forms" / "g.csv").resolve())]
    monkeypatch.chdir(tmp_path)
    assert load_run(out).scenario.formation.path == want


# ------------------------------------- 7: shape fields at their defaults
def test_sweeps_show_the_value_a_case_used_at_a_fields_default(tmp_path):
    """A sweep over formation.half_angle [30, 45, 60] of a wedge and one over
    formation.shape [wedge, grid]: results.csv / summary.md take the value of
    each case (45, grid), not a blank (to_dict leaves defaults out)."""
    from colswarm.experiments.sweep import _dotted, load_sweep

    base = tmp_path / "w.toml"
    base.write_text('[formation]\nshape = "wedge"\nranks = 4\nhead_x = 0.0\ncenter_y = 0.0\n'
                    '[target]\nxg = 60.0\n[run]\nsteps = 3\n')
    (tmp_path / "a.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                     '[axes]\n"formation.half_angle" = [30.0, 45.0, 60.0]\n')
    sw = load_sweep(tmp_path / "a.toml")
    assert [_dotted(c.scenario, "formation.half_angle") for c in sw.cases] == [30.0, 45.0, 60.0]
    (tmp_path / "b.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                     '[axes]\n"formation.shape" = ["wedge", "grid"]\n')
    sw = load_sweep(tmp_path / "b.toml")
    assert [_dotted(c.scenario, "formation.shape") for c in sw.cases] == ["wedge", "grid"]
    assert _dotted(sw.cases[0].scenario, "noise.seed") == 0          # an optional section
    assert _dotted(sw.cases[0].scenario, "obstacles.3.ko") == ""     # no such obstacle


def test_plot_labels_give_the_value_a_run_used_and_skip_fields_its_shape_ignores():
    """plot --overlay of wedges at 30 and 45 degrees: 'half_angle = 45', not
    None; a wedge against a grid: the shape, without the grid's files for the
    wedge."""
    from colswarm.viz.plots import run_labels

    from .test_graphs import shape_scenario

    runs = [Simulation(shape_scenario("wedge", ranks=4, half_angle=h)).run(steps=2)
            for h in (30.0, 45.0)]
    labels = run_labels(runs)
    assert labels[1].endswith("formation.half_angle = 45"), labels
    grid = Simulation(shape_scenario("grid", ranks=3, files=3)).run(steps=2)
    labels = run_labels([grid, runs[0]])
    assert "formation.shape = grid" in labels[0] and "formation.shape = wedge" in labels[1]
    assert "files" not in labels[1] and "half_angle" not in labels[0], labels


# ---------------------------------------- 10, 11, 12: fields and degenerate shapes
WEDGE_FILE = ('[formation]\nshape = "wedge"\nranks = 4\nhead_x = 0.0\ncenter_y = 0.0\n{extra}'
              '[target]\nxg = 60.0\n[run]\nsteps = 3\n')


@pytest.mark.parametrize("how", ["file", "set-default", "set-other"])
def test_a_field_the_shape_ignores_is_refused_when_given(tmp_path, capsys, how):
    """formation.files given for a wedge (in the file at its default, or by
    --set) is refused, one line naming it; it was ignored, yet changed the
    content key."""
    s = tmp_path / "w.toml"
    s.write_text(WEDGE_FILE.format(extra="files = 100\n" if how == "file" else ""))
    extra = [] if how == "file" else ["--set", "formation.files=" +
                                      ("100" if how == "set-default" else "3")]
    out = tmp_path / "run"
    assert main(["run", str(s), "--out", str(out), "--quiet", *extra]) == 2
    err = one_error_line(capsys)
    assert "formation.files: only for shape 'grid' or 'hex', but shape is 'wedge'" in err, err
    assert not out.exists()


def test_a_sweep_case_that_is_not_a_scenario_is_named(tmp_path):
    """A base wedge with half_angle = 30 swept over formation.shape [wedge,
    grid]: the error names the grid case (the whole sweep is refused)."""
    from colswarm.config import ScenarioError
    from colswarm.experiments.sweep import load_sweep

    (tmp_path / "w.toml").write_text(WEDGE_FILE.format(extra="half_angle = 30.0\n"))
    (tmp_path / "sw.toml").write_text('base = "w.toml"\npatterns = ["e"]\n'
                                      '[axes]\n"formation.shape" = ["wedge", "grid"]\n')
    with pytest.raises(ScenarioError, match=r"case e__formation.shape=_grid_: "
                                            r"formation.half_angle: only for shape 'wedge'"):
        load_sweep(tmp_path / "sw.toml")


@pytest.mark.parametrize("field, value", [("half_angle", "pi/3"), ("angle", "PI / 4")])
def test_degree_fields_refuse_expressions_of_pi(field, value):
    """half_angle and angle are degrees: "pi/3" (1.047 degrees) is refused,
    saying degrees; a plain expression of degrees still works."""
    from colswarm.config import ScenarioError
    from tests.helpers import small_scenario

    shape, extra = ("wedge", {"ranks": 4}) if field == "half_angle" else ("line", {"count": 4})
    sc = small_scenario(formation={"shape": shape, **extra})
    with pytest.raises(ScenarioError, match=rf"formation.{field}: must be a finite number of "
                                            r"degrees .*pi is for radians"):
        sc.with_overrides({f"formation.{field}": value})
    assert getattr(sc.with_overrides({f"formation.{field}": "120/2"}).formation, field) == 60.0


@pytest.mark.parametrize("formation, needles", [
    ({"shape": "line", "count": 1}, ["formation.count", ">= 2"]),
    ({"shape": "wedge", "ranks": 1}, ["formation.ranks", "has no edge"]),
    ({"shape": "hex", "ranks": 1, "files": 1}, ["formation.files", "has no edge"]),
    ({"shape": "line", "count": 2_000_000}, ["formation.count: count must be <= 1000000"]),
    ({"shape": "wedge", "ranks": 600_000}, ["formation.ranks: 2 ranks - 1 must be <= 1000000"]),
])
def test_degenerate_and_huge_shapes_name_their_field(formation, needles):
    """One robot without an edge (as a formation file of one robot is
    refused), and too many robots: the field, not 'formation:'."""
    from colswarm.config import Scenario, ScenarioError

    data = {"formation": {"head_x": 0.0, "center_y": 0.0, **formation}, "target": {"xg": 60.0}}
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict(data)
    for n in needles:
        assert n in str(e.value), str(e.value)


def test_a_run_too_big_for_memory_is_refused_before_the_world_is_built(tmp_path, monkeypatch,
                                                                        capsys):
    """The memory check needs only the scenario: it comes before Simulation
    (which took 105-113 s to build 1e6 robots before the refusal)."""
    from colswarm import simulate

    monkeypatch.setattr(simulate, "available_memory", lambda: 1000)

    def no_world(*a, **kw):
        raise AssertionError("the world was built before the memory check")

    monkeypatch.setattr(simulate.Simulation, "__init__", no_world)
    s = tmp_path / "w.toml"
    s.write_text(WEDGE_FILE.format(extra=""))
    assert main(["run", str(s), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    assert "run.steps: the run would keep about" in one_error_line(capsys)


# ------------------------------------------------- 8: plots of two shapes
def test_plots_of_two_shapes_keep_their_axes_and_say_leaders(tmp_path):
    """A hex against a wedge: long labels wrapped (no 'constrained_layout
    not applied' warning, axes not squashed), Fig. 10 about the leaders
    rather than a grid's head rank / rank 0; a grid keeps the paper's words."""
    import warnings

    from colswarm.viz.plots import figures

    from .test_graphs import shape_scenario

    runs = [Simulation(shape_scenario("hex", ranks=3, files=3, jitter=0.01)).run(steps=3),
            Simulation(shape_scenario("wedge", ranks=30, half_angle=50.0)).run(steps=4)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figs = figures(runs)
        for name, fig in figs.items():
            fig.savefig(tmp_path / f"{name}.png", dpi=60)
    fig10 = figs["fig10_head_x"]
    assert fig10._suptitle.get_text() == "Position of the leaders"
    assert {ax.get_ylabel() for ax in fig10.axes} == {"x of the leaders [d]"}
    grid = Simulation(shape_scenario("grid", ranks=3, files=3)).run(steps=2)
    fig10 = figures([grid])["fig10_head_x"]
    assert fig10._suptitle.get_text() == "Position of the head rank"
    assert fig10.axes[0].get_ylabel() == "x of rank 0 [d]"
