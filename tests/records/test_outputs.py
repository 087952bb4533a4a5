"""No colswarm command writes over a file it did not create (issue #26, item 3):
figures, stills, videos and the viewer's screenshots and recordings, and the
outputs ledger (records.OUTPUTS) that says which files colswarm wrote."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from colswarm import records
from colswarm.cli import main
from colswarm.records import OUTPUTS, OutputError, output_problem, write_output, write_run
from colswarm.simulate import Simulation
from colswarm.viz.plots import PlotError, PlotOptions, plot_runs
from tests.helpers import small_scenario

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

FOREIGN = b"\x89PNG\r\n\x1a\n the thesis' own figure, not colswarm's"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    sc = small_scenario(run={"steps": 8, "record_every": 2})
    return write_run(Simulation(sc).run(), tmp_path_factory.mktemp("outputs") / "run")


def _shot_viewer(folder: Path, k: int) -> SimpleNamespace:
    """What Viewer.screenshot reads of a viewer, without a window (no display here)."""
    from colswarm.viz.render import _pygame

    pg = _pygame()
    screen = pg.Surface((32, 32), depth=32)
    screen.fill((10, 200, 30))
    return SimpleNamespace(pg=pg, screen=screen, shots=folder, source=SimpleNamespace(k=k),
                           note="", writer=None, size=(64, 48), recording_path=None)


# ---------------------------------------------------------------- plot


@pytest.fixture
def quick_figures(monkeypatch):
    """plot_runs with one-line figures under the real names (drawing the
    paper's figures takes seconds; writing them is what is tested here)."""
    from colswarm.viz import plots

    def figures(runs, options=None):
        plt = plots._plt()
        out = {}
        for i, name in enumerate(n for n in plots.TITLES if n != "fig11_spectral_radius"):
            fig, ax = plt.subplots(figsize=(1, 1))
            ax.plot([0, 1], [0, i])
            out[name] = fig
        return out

    monkeypatch.setattr(plots, "figures", figures)


def test_plot_refuses_a_foreign_figure_and_writes_nothing(run_dir, tmp_path, capsys):
    """`colswarm plot RUN -o DIR` into a folder holding another program's
    fig7_vg.png: exit 2, one line naming the file and what to do; the file is
    unchanged byte for byte and no other figure is written (nothing
    half-done).  Fails if plot_runs savefigs over whatever is there (the
    fault: the thesis' figure silently replaced)."""
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "fig7_vg.png").write_bytes(FOREIGN)
    (out / "chapter1.tex").write_text("\\section{Intro}\n")
    assert main(["plot", str(run_dir), "-o", str(out), "--dpi", "20"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("colswarm: error: -o ")
    assert "fig7_vg.png" in err and "did not write it" in err and "another -o folder" in err
    assert (out / "fig7_vg.png").read_bytes() == FOREIGN
    assert sorted(p.name for p in out.iterdir()) == ["chapter1.tex", "fig7_vg.png"]


def test_plot_replaces_its_own_figures_but_not_a_user_edit(run_dir, tmp_path, quick_figures):
    """A second plot into the same folder replaces the figures the first wrote
    (the ledger has them with the same content); a figure the user changed
    since is refused, kept as the user left it.  Fails if the ledger is not
    written (the second plot refused), or consulted by name only (the
    edited figure replaced)."""
    out = tmp_path / "figs"
    opt = PlotOptions(dpi=20, format="svg")
    first = plot_runs([run_dir], out, opt)
    assert len(first) == 6 and all(p.is_file() for p in first)
    ledger = json.loads((out / OUTPUTS).read_text())
    assert ledger["colswarm_outputs"] == 1 and sorted(ledger["files"]) == sorted(
        p.name for p in first)
    assert plot_runs([run_dir], out, opt) == first  # its own: replaced
    edited = out / "fig8_trajectories.svg"
    mine = edited.read_bytes() + b"<!-- my annotation -->\n"
    edited.write_bytes(mine)
    with pytest.raises(PlotError, match=r"fig8_trajectories\.svg: exists and was changed since"):
        plot_runs([run_dir], out, opt)
    assert edited.read_bytes() == mine


def test_plot_removes_stale_temporaries_of_dead_writers_only(run_dir, tmp_path, quick_figures):
    """A plot killed while writing fig7_vg.png leaves .fig7_vg.png.<host>.<pid>.<random>.tmp;
    the next plot into the folder removes it when that pid is dead, and keeps
    a live process's and a user's own .tmp file.  Fails if stale temporaries
    pile up (nothing removes them) or a live writer's file is taken."""
    out = tmp_path / "figs"
    out.mkdir()
    host = records.host_tag()
    dead, live = _dead_pid(), os.getpid()
    stale = out / f".fig7_vg.png.{host}.{dead}.k1ll3d_9.tmp"
    running = out / f".fig7_vg.png.{host}.{live}.abcdefgh.tmp"
    users = out / ".fig7_vg.png.tmp"
    for f in (stale, running, users):
        f.write_bytes(b"partial")
    plot_runs([run_dir], out, PlotOptions(dpi=20))
    assert not stale.exists()
    assert running.read_bytes() == b"partial" and users.read_bytes() == b"partial"


# ---------------------------------------------------------------- render


def test_render_refuses_foreign_still_and_video(run_dir, tmp_path, capsys):
    """`colswarm render RUN -o FILE` (a still .png or a video .mp4) where a file
    colswarm did not write is: exit 2 naming it, unchanged.  Fails if
    render_still's atomic_write or the video's rename replace it."""
    for name in ("frame.png", "movie.mp4"):
        target = tmp_path / name
        target.write_bytes(FOREIGN)
        assert main(["render", str(run_dir), "-o", str(target), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(target) in err and "did not write it" in err
        assert target.read_bytes() == FOREIGN
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_render_still_replaces_its_own_still(run_dir, tmp_path, capsys):
    """A still rendered twice to the same name: the second replaces the first
    (it is in the ledger); edited by the user, it is refused.  Fails if every
    existing file is refused (no ledger), or none."""
    target = tmp_path / "frame.png"
    assert main(["render", str(run_dir), "-o", str(target), "--video-size", "64x48"]) == 0
    assert main(["render", str(run_dir), "-o", str(target), "--video-size", "64x48",
                 "--at", "2"]) == 0
    target.write_bytes(target.read_bytes() + b"x")
    edited = target.read_bytes()
    capsys.readouterr()
    assert main(["render", str(run_dir), "-o", str(target), "--video-size", "64x48"]) == 2
    assert "was changed since colswarm wrote it" in capsys.readouterr().err
    assert target.read_bytes() == edited


def test_run_video_over_a_foreign_file_is_refused_before_the_run(tmp_path, capsys):
    """`colswarm run --video FILE.mp4` where another program's FILE.mp4 is: exit 2
    before the run (no run folder), the file unchanged.  Fails if check_video_path
    only checks the folder."""
    scenario = tmp_path / "s.toml"
    scenario.write_text("[formation]\nranks = 2\nfiles = 2\n[run]\nsteps = 2\n")
    video = tmp_path / "talk.mp4"
    video.write_bytes(FOREIGN)
    assert main(["run", str(scenario), "--quiet", "--out", str(tmp_path / "r"), "--video",
                 str(video), "--video-size", "64x48"]) == 2
    assert "talk.mp4: exists and colswarm did not write it" in capsys.readouterr().err
    assert video.read_bytes() == FOREIGN and not (tmp_path / "r").exists()


def test_video_finished_after_a_foreign_file_appeared_takes_a_new_name(tmp_path):
    """A file another program made at the video's name while it was encoded is
    not written over: the video takes NAME-2.mp4 (no work lost).  Fails if
    VideoWriter.close renames onto the name regardless."""
    from colswarm.viz.render import VideoWriter, mp4_complete

    w = VideoWriter(tmp_path / "v.mp4", (64, 48), 10)
    w.write(bytes(64 * 48 * 4))
    (tmp_path / "v.mp4").write_bytes(FOREIGN)
    assert w.close() == tmp_path / "v-2.mp4"
    assert (tmp_path / "v.mp4").read_bytes() == FOREIGN
    assert mp4_complete(tmp_path / "v-2.mp4")


# ---------------------------------------------------------------- viewer


def test_screenshots_never_overwrite(tmp_path):
    """Two screenshots at the same step (two views, two runs, the same folder)
    and a foreign file with the first one's name: three different files, the
    foreign one unchanged.  Fails with screenshots named by the step only
    (each replaced the last)."""
    from colswarm.viz.viewer import Viewer

    foreign = tmp_path / "colswarm-view-000030.png"
    foreign.write_bytes(FOREIGN)
    a = Viewer.screenshot(_shot_viewer(tmp_path, 30))  # type: ignore[arg-type]
    b = Viewer.screenshot(_shot_viewer(tmp_path, 30))  # type: ignore[arg-type]
    c = Viewer.screenshot(_shot_viewer(tmp_path, 31))  # type: ignore[arg-type]
    assert [p.name for p in (a, b, c)] == ["colswarm-view-000030-2.png",
                                           "colswarm-view-000030-3.png",
                                           "colswarm-view-000031.png"]
    assert foreign.read_bytes() == FOREIGN
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in (a, b, c))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_screenshot_removes_killed_screenshots_temporaries(tmp_path):
    """A screenshot or recording killed mid-write (any step, any second) leaves
    its temporary file; the next screenshot into the folder removes those of
    dead processes, never a live one's or a file of another name.  Fails if
    only the temporaries of the new screenshot's own name are looked at."""
    from colswarm.viz.viewer import Viewer

    host, dead = records.host_tag(), _dead_pid()
    stale = [tmp_path / f".colswarm-view-000007.png.{host}.{dead}.abc.tmp",
             tmp_path / f".colswarm-view-20261219-120000.{host}.{dead}.x_1.tmp.mp4"]
    kept = [tmp_path / f".colswarm-view-000008.png.{host}.{os.getpid()}.abc.tmp",
            tmp_path / f".thesis.png.{host}.{dead}.abc.tmp"]
    for f in stale + kept:
        f.write_bytes(b"partial")
    v = _shot_viewer(tmp_path, 3)
    Viewer.screenshot(v)  # type: ignore[arg-type]
    Viewer.toggle_recording(v)  # type: ignore[arg-type]
    assert v.writer is not None
    v.writer.abort()
    assert not any(f.exists() for f in stale) and all(f.exists() for f in kept)


def test_screenshot_to_a_given_foreign_path_is_refused(tmp_path):
    """Viewer.screenshot(path) where another program's file is: OutputError,
    the file unchanged.  Fails if it atomic_writes over it."""
    from colswarm.viz.viewer import Viewer

    target = tmp_path / "shot.png"
    target.write_bytes(FOREIGN)
    with pytest.raises(OutputError, match="did not write it"):
        Viewer.screenshot(_shot_viewer(tmp_path, 3), target)  # type: ignore[arg-type]
    assert target.read_bytes() == FOREIGN


def test_recordings_in_the_same_second_never_overwrite(tmp_path, monkeypatch):
    """The viewer's recordings are named by the second they start: one started
    in the same second as another file of that name goes to NAME-2.mp4.  Fails
    if the second recording replaces the first."""
    from colswarm.viz.viewer import Viewer

    monkeypatch.setattr(time, "strftime", lambda fmt, *a: "20261219-120000")
    foreign = tmp_path / "colswarm-view-20261219-120000.mp4"
    foreign.write_bytes(FOREIGN)
    v = _shot_viewer(tmp_path, 0)
    Viewer.toggle_recording(v)  # type: ignore[arg-type]
    assert v.writer is not None, v.note
    v.writer.write(bytes(64 * 48 * 4))
    out = Viewer.toggle_recording(v)  # type: ignore[arg-type]
    assert out == tmp_path / "colswarm-view-20261219-120000-2.mp4" and out.stat().st_size > 0
    assert foreign.read_bytes() == FOREIGN


# ---------------------------------------------------------------- ledger


def test_links_folders_and_a_foreign_ledger_are_refused(tmp_path):
    """A link at the output's name (it would replace the user's link), a
    folder, and a file named like the ledger that is not one: each refused,
    nothing changed.  Fails if output_problem only looks at regular files."""
    thesis = tmp_path / "thesis.png"
    thesis.write_bytes(FOREIGN)
    (tmp_path / "link.png").symlink_to(thesis)
    (tmp_path / "dir.png").mkdir()
    assert "is a link" in output_problem(tmp_path / "link.png")
    assert "is a folder" in output_problem(tmp_path / "dir.png")
    with pytest.raises(OutputError, match="is a link"):
        write_output(tmp_path / "link.png", lambda fh: fh.write(b"new"))
    assert thesis.read_bytes() == FOREIGN and (tmp_path / "link.png").is_symlink()
    other = tmp_path / "other"
    other.mkdir()
    (other / OUTPUTS).write_text('{"my": "settings"}')
    with pytest.raises(OutputError, match="not a colswarm outputs ledger"):
        write_output(other / "a.png", lambda fh: fh.write(b"new"))
    assert (other / OUTPUTS).read_text() == '{"my": "settings"}'
    assert not (other / "a.png").exists()


def test_a_new_name_is_taken_without_a_race(tmp_path, monkeypatch):
    """A file made at the name between the check and the rename (another
    program) is not replaced: place_output links the new file, which fails
    on an existing name.  Fails if it renames (os.replace) onto a name it
    found free."""
    target = tmp_path / "a.png"
    real = records.output_problem

    def late(path, *a, **kw):  # the check passes, then the other program writes
        problem = real(path, *a, **kw)
        if Path(path) == target and not target.exists():
            target.write_bytes(FOREIGN)
        return problem

    monkeypatch.setattr(records, "output_problem", late)
    with pytest.raises(OutputError):
        write_output(target, lambda fh: fh.write(b"ours"))
    assert target.read_bytes() == FOREIGN
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def _dead_pid() -> int:
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid
