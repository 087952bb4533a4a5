"""Bad input and hostile use of the command line: one-line errors (exit 2), no
data lost, nothing half-written, manifests that say how a run ended."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from colswarm.cli import main
from tests.helpers import ROOT, SMALL_SCENE

SCENARIO = """
name = "err"
[formation]
ranks = 5
files = 5
head_x = 0.0
center_y = 0.0
""" + SMALL_SCENE + """
[run]
steps = 20
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    return path


def one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def test_a_foreign_folder_with_a_manifest_is_never_overwritten(scenario, tmp_path, capsys):
    app = tmp_path / "webapp"
    app.mkdir()
    (app / "manifest.json").write_text('{"name": "my-app", "icons": []}')
    (app / "metrics.csv").write_text("a,b\n1,2\n")
    assert main(["run", str(scenario), "--out", str(app), "--quiet"]) == 2
    one_line_error(capsys, "holds no colswarm run")
    assert (app / "manifest.json").read_text() == '{"name": "my-app", "icons": []}'
    assert (app / "metrics.csv").read_text() == "a,b\n1,2\n"
    assert sorted(p.name for p in app.iterdir()) == ["manifest.json", "metrics.csv"]


def test_a_second_run_into_a_busy_folder_is_refused(scenario, tmp_path, capsys):
    from colswarm.records import FolderLock

    out = tmp_path / "busy"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    before = (out / "metrics.csv").read_bytes()
    with FolderLock(out):  # as another run would hold it
        assert main(["run", str(scenario), "--out", str(out), "--quiet", "--steps", "5"]) == 2
        one_line_error(capsys, "another colswarm run", f"pid {os.getpid()}")
    assert (out / "metrics.csv").read_bytes() == before
    # released: the folder can be used again, and no lock file is left behind
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--steps", "5"]) == 0
    assert not (out / ".colswarm.lock").exists()


@pytest.mark.subprocess
def test_a_lock_held_by_another_process_is_refused(scenario, tmp_path, capsys):
    out = tmp_path / "busy2"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", ("import sys, time; from colswarm.records import FolderLock; "
                                f"FolderLock({str(out)!r}).acquire(); print('locked', flush=True); "
                                "time.sleep(60)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
        one_line_error(capsys, f"pid {holder.pid}")
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the dead holder's lock: the next run takes the folder
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0


@pytest.mark.parametrize("override, field", [
    ("formation.head_x=-4e9", "formation.head_x"),
    ("formation.jitter=1e9", "formation.jitter"),
    ("formation.spacing=1e300", "formation.spacing"),
    ("obstacles.0.x=-4e9", "obstacles.0.x"),
    ("target.xg=1e12", "target.xg"),
    ("formation.center_y=9.99999e6", "formation.center_y"),  # within the bound, the files are not
])
def test_coordinates_the_engine_cannot_hold_are_refused(scenario, tmp_path, capsys, override,
                                                         field):
    out = tmp_path / "never"
    assert main(["run", str(scenario), "--set", override, "--set", "formation.files=100",
                 "--out", str(out), "--quiet"]) == 2
    one_line_error(capsys, field)
    assert not out.exists()


def test_a_runaway_swarm_stops_as_diverged_with_its_records(scenario, tmp_path, monkeypatch):
    from colswarm import config
    from colswarm.config import load_scenario
    from colswarm.simulate import Simulation

    # the head rank starts at x = 3.9 and heads for the target at 60 (about 0.06 per
    # step): with the bound lowered to 4.2 it crosses it after a few steps, which must
    # stop the run like a real runaway would, keeping the states up to the last one
    sc = load_scenario(scenario).with_overrides({"formation.head_x": 3.9})
    monkeypatch.setattr(config, "RUNAWAY_COORD", 4.2)
    assert sc.coord_limit == 4.2
    r = Simulation(sc).run()
    assert r.status == "diverged" and "runaway" in r.message
    k = int(r.message.split("step ")[1].split(":")[0])
    assert k > 2 and r.steps_done == k and len(r.metrics) == k + 1
    assert 4.1 < np.abs(r.positions[-1]).max() <= 4.2  # the last state kept is within it


def test_records_that_cannot_fit_in_memory_are_refused_before_anything(scenario, tmp_path,
                                                                        capsys, monkeypatch):
    from colswarm import simulate

    monkeypatch.setattr(simulate, "available_memory", lambda: 50_000_000)
    out, video = tmp_path / "a" / "b", tmp_path / "v" / "w" / "x.mp4"
    assert main(["run", str(scenario), "--steps", "10000000", "--out", str(out),
                 "--video", str(video), "--quiet"]) == 2
    one_line_error(capsys, "run.steps", "GiB")
    assert not (tmp_path / "a").exists() and not (tmp_path / "v").exists()
    # the estimate is of the right size: 10M steps of 25 robots, a frame every step
    need = simulate.memory_needed(
        __import__("colswarm.config", fromlist=["x"]).load_scenario(scenario).with_overrides(
            {"run.steps": 10_000_000}))
    assert 10_000_001 * 25 * 16 < need < 10_000_001 * 25 * 16 * 1.5


@pytest.mark.parametrize("args, needle", [
    (["--set", "obstacles.².ko=1"], "obstacles.²"),
    (["--every", "3"], "--stability"),
    (["--no-checkpoint", "--checkpoint-every", "5"], "--no-checkpoint"),
    (["--checkpoint-every", "-1"], "--checkpoint-every"),
    (["--stability", "--every", "0"], "--every"),
    (["--video", "x.avi"], "--video"),
    (["--fps", "10"], "--fps"),  # a video option without --video is not ignored silently
    (["--follow"], "--follow"),
])
def test_bad_flags_are_one_line_errors(scenario, tmp_path, capsys, args, needle):
    out = tmp_path / "never"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", *args]) == 2
    one_line_error(capsys, needle)
    assert not out.exists()


def test_an_unwritable_out_is_reported_as_such(scenario, capsys):
    assert main(["run", str(scenario), "--out", "/proc/colswarm-x", "--quiet"]) == 2
    err = one_line_error(capsys, "/proc/colswarm-x", "cannot be written")
    assert "GB free" not in err


def test_a_run_that_fails_after_it_started_says_so(scenario, tmp_path, capsys, monkeypatch):
    from colswarm import records

    def full_disk(result, out):
        raise OSError(errno.ENOSPC, "No space left on device", str(out / "trajectory.npz"))

    monkeypatch.setattr(records, "write_run", full_disk)
    out = tmp_path / "full"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 2
    err = one_line_error(capsys, "trajectory.npz", "No space left")
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "failed" and "No space left" in man["message"]
    # no checkpoint was written (a 20-step run), so nothing points to --resume
    assert not (out / "checkpoint.npz").exists()
    assert "--resume" not in man["message"] and "--resume" not in err
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_render_and_plot_say_what_is_wrong_with_a_run_folder(scenario, tmp_path, capsys):
    from colswarm.records import start_run

    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    # killed before its records were written: a manifest "running" and nothing else
    killed = tmp_path / "killed"
    killed.mkdir()
    from colswarm.config import load_scenario

    sc = load_scenario(scenario)
    start_run(killed, sc, sc.laws(), "detect")
    for cmd in (["render", str(killed), "-o", str(tmp_path / "k.mp4")],
                ["plot", str(killed), "-o", str(tmp_path / "figs")]):
        assert main(cmd + ["--quiet"] if cmd[0] == "render" else cmd) == 2
        one_line_error(capsys, "still running, or was killed", "trajectory.npz")
    assert not (tmp_path / "k.mp4").exists()
    # truncated files
    for name in ("trajectory.npz", "manifest.json", "metrics.csv"):
        broken = tmp_path / f"broken-{name}"
        broken.mkdir()
        for f in out.iterdir():
            (broken / f.name).write_bytes(f.read_bytes())
        data = (broken / name).read_bytes()
        (broken / name).write_bytes(data[: len(data) // 2])
        assert main(["plot", str(broken), "-o", str(tmp_path / "figs2")]) == 2
        one_line_error(capsys, name)


def test_resume_from_an_empty_or_corrupt_checkpoint(scenario, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    for content in (b"", b"PK\x03\x04garbage", b"not a zip at all"):
        (out / "checkpoint.npz").write_bytes(content)
        assert main(["run", "--resume", str(out), "--quiet"]) == 2
        one_line_error(capsys, "checkpoint.npz", "cannot be resumed")


@pytest.mark.parametrize("args, needle", [
    (["bench", "--sizes", ","], "--sizes"),
    (["bench", "--sizes", "-4"], "--sizes"),
    (["bench", "--sizes", "10"], "square"),
    (["table2", "--workers", "0"], "--workers"),
    (["reproduce", "--workers", "0"], "--workers"),
])
def test_other_commands_refuse_bad_numbers(capsys, args, needle):
    assert main(args) == 2
    one_line_error(capsys, needle)


@pytest.mark.subprocess
def test_version_and_python_m(tmp_path):
    from colswarm.records import git_revision

    for cmd in ([sys.executable, "-m", "colswarm", "--version"],
                [sys.executable, "-m", "colswarm.cli", "--version"]):
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, check=False)
        assert proc.returncode == 0, proc.stderr
        from importlib.metadata import version

        assert proc.stdout.startswith(f"colswarm {version('colswarm')} (git ")
        rev = git_revision()
        if rev:
            assert rev in proc.stdout


@pytest.mark.subprocess
def test_a_terminal_that_cannot_print_unicode_still_gets_its_summary(tmp_path):
    path = tmp_path / "u.toml"
    path.write_text(SCENARIO.replace('name = "err"', 'name = "σ-Schwarm"'))
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    proc = subprocess.run([sys.executable, "-m", "colswarm", "run", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, env=env,
                          errors="replace", check=False)
    assert proc.returncode == 0, proc.stderr
    assert "\\u03c3-Schwarm" in proc.stdout  # escaped, not a UnicodeEncodeError


def test_manifests_record_the_pattern_and_mode_that_ran(tmp_path):
    """Simulation(sc, pattern=..., contacts=...) folds them into its scenario, so the
    manifest describes the run, and a run rebuilt from the manifest is the same run."""
    from colswarm.config import Scenario, load_scenario
    from colswarm.records import read_run, write_run
    from colswarm.simulate import Simulation

    sc = load_scenario(ROOT / "scenarios" / "stability.toml").resized(5, 5).with_overrides(
        {"run.steps": 30})
    assert sc.control.pattern == "e" and sc.run.contacts == "detect"
    r = Simulation(sc, pattern="c", contacts="resolve").run()
    man = read_run(write_run(r, tmp_path / "a"))["manifest"]
    assert man["scenario"]["control"]["pattern"] == "c" and man["pattern"] == "c"
    assert man["scenario"]["run"]["contacts"] == "resolve" and man["contacts"] == "resolve"
    again = Simulation(Scenario.from_dict(man["scenario"])).run()
    write_run(again, tmp_path / "b")
    assert (tmp_path / "a" / "metrics.csv").read_bytes() == \
        (tmp_path / "b" / "metrics.csv").read_bytes()
    # and the mode mattered: the detect run of the same pattern differs
    other = Simulation(sc, pattern="c").run()
    assert not np.array_equal(other.metrics, r.metrics)


def test_an_obstacle_too_large_for_the_engine_is_refused(scenario, tmp_path, capsys):
    # pymunk puts a static circle into every hash cell it covers: 1e6 hung Space.add
    assert main(["run", str(scenario), "--set", "obstacles.0.radius=1e6", "--out",
                 str(tmp_path / "o"), "--quiet"]) == 2
    one_line_error(capsys, "obstacles.0.radius", "engine cells")
    assert main(["run", str(scenario), "--set", "obstacles.0.radius=50", "--out",
                 str(tmp_path / "o"), "--quiet"]) == 0  # a large but sane obstacle runs


@pytest.mark.parametrize("damage", ["p_short", "p_nan", "k_negative", "k_huge", "frames_short",
                                    "contacts_out_of_range", "prev_u_short"])
def test_a_checkpoint_that_does_not_fit_its_scenario_is_refused(scenario, tmp_path, capsys,
                                                                 damage):
    """Arrays of the wrong shape reached the compiled kernels (a malloc abort)."""
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", "--steps", "30",
                 "--checkpoint-every", "10"]) == 0
    # the run completed and removed its checkpoint: write one as a run stopped at 10 would
    from colswarm.config import load_scenario
    from colswarm.records import write_checkpoint
    from colswarm.simulate import Simulation

    sc = load_scenario(scenario).with_overrides({"run.steps": 30, "run.checkpoint_every": 10})
    states = []
    Simulation(sc).run(checkpoint=states.append, checkpoint_every=10, stop=lambda: len(states) > 0)
    state = {k: np.array(v) for k, v in states[0].items()}
    meta = {"scenario": sc.to_dict(), "contacts": "detect", "stability_every": None}
    write_checkpoint(out, state, meta)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0  # intact: resumes
    write_checkpoint(out, state, meta)
    bad = dict(state)
    if damage == "p_short":
        bad["p"] = state["p"][:1]
    elif damage == "p_nan":
        bad["p"] = np.full_like(state["p"], np.nan)
    elif damage == "k_negative":
        bad["k"] = np.array(-5)
    elif damage == "k_huge":
        bad["k"] = np.array(10**12)
    elif damage == "frames_short":
        bad["frames"] = state["frames"][:, :3]
    elif damage == "contacts_out_of_range":
        bad["contacts_rr"] = np.array([[0, 10**6]])
    elif damage == "prev_u_short":
        bad["prev_u"] = state["prev_u"][:2]
    write_checkpoint(out, bad, meta)
    assert main(["run", "--resume", str(out), "--quiet"]) == 2
    one_line_error(capsys, "checkpoint.npz", "cannot be resumed")


def test_batch_commands_never_overwrite_a_foreign_folder_and_lock_theirs(tmp_path, capsys):
    from colswarm.records import FolderLock

    st = tmp_path / "st.toml"
    st.write_text("[formation]\nranks = 3\nfiles = 3\nhead_x = 0.0\ncenter_y = 0.0\n"
                  "[target]\nxg = 60.0\n[[obstacles]]\nx = 4.0\ny = 0.4\nradius = 1.0\n"
                  "ko = 6000.0\nsigma_o = 2.75\n[run]\nsteps = 3\n")
    other = tmp_path / "other"
    other.mkdir()
    (other / "manifest.json").write_text('{"program": "other"}')
    (other / "table2.md").write_text("precious")
    (other / "results.csv").write_text("precious")
    sweep = tmp_path / "sw.toml"
    sweep.write_text('base = "st.toml"\npatterns = ["a"]\n[axes]\n"control.eps" = [0.05]\n')
    for cmd in (["table2", "--scenario", str(st), "--out", str(other), "--workers", "1",
                 "--quiet"],
                ["sweep", str(sweep), "--out", str(other), "--workers", "1", "--quiet"]):
        assert main(cmd) == 2
        one_line_error(capsys, str(other), "choose another folder")
    assert (other / "table2.md").read_text() == "precious"
    assert (other / "results.csv").read_text() == "precious"
    # its own folder: reused; busy: refused, naming the holder
    out = tmp_path / "t2"
    args = ["table2", "--scenario", str(st), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(args) == 0
    capsys.readouterr()
    with FolderLock(out):
        assert main(args) == 2
        one_line_error(capsys, "another colswarm run", f"pid {os.getpid()}")
    assert main(args) == 0 and "reused 30 cells" in capsys.readouterr().out


def test_table2_that_cannot_fit_in_memory_is_refused(tmp_path, capsys, monkeypatch):
    from colswarm import simulate

    monkeypatch.setattr(simulate, "available_memory", lambda: 100_000_000)
    out = tmp_path / "t2"
    assert main(["table2", "--scenario", str(ROOT / "scenarios" / "stability.toml"), "--steps",
                 "10000000", "--out", str(out), "--quiet"]) == 2
    one_line_error(capsys, "--steps", "GiB")
    assert not out.exists()


@pytest.mark.parametrize("name, folder", [("../../escape", "_.._escape-e"),
                                          ("/abs/name", "_abs_name-e"), ("a/b", "a_b-e"),
                                          ("x\ny", "x_y-e"), ("\x00", "_-e")])
def test_a_scenario_name_cannot_choose_where_a_run_writes(tmp_path, monkeypatch, name, folder):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.replace('name = "err"', f"name = {json.dumps(name)}"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", str(path), "--quiet"]) == 0
    assert [p.name for p in (work / "runs").iterdir()] == [folder]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml", "work"]


@pytest.mark.parametrize("damage", ["metrics_header", "positions_nan", "no_frames",
                                    "robots_differ", "marker_true"])
def test_damaged_run_folders_are_one_line_errors_for_plot_and_render(scenario, tmp_path, capsys,
                                                                     damage):
    from colswarm.records import read_run

    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    run = read_run(out)
    if damage == "metrics_header":
        (out / "metrics.csv").write_text("ste")
    elif damage in ("positions_nan", "no_frames", "robots_differ"):
        pos, steps = run["positions"], run["steps"]
        if damage == "positions_nan":
            pos = np.full_like(pos, np.nan)
        elif damage == "no_frames":
            pos, steps = pos[:0], steps[:0]
        else:
            pos = pos[:, :7]
        np.savez(out / "trajectory.npz", positions=pos, steps=steps)
    else:
        man = json.loads((out / "manifest.json").read_text())
        (out / "manifest.json").write_text(json.dumps({**man, "colswarm_run": True}))
    figs = tmp_path / "figs"
    assert main(["plot", str(out), "-o", str(figs)]) == 2
    one_line_error(capsys)
    assert not figs.exists() or not list(figs.iterdir())
    assert main(["render", str(out), "-o", str(tmp_path / "x.png"), "--quiet"]) == 2
    one_line_error(capsys)
    assert not (tmp_path / "x.png").exists()


def test_render_options_that_do_not_apply_are_refused(scenario, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--quiet"]) == 0
    for args, needle in ((["-o", str(tmp_path / "v.mp4"), "--at", "3"], "--at"),
                         (["-o", str(tmp_path / "s.png"), "--fps", "10"], "--fps"),
                         (["-o", str(tmp_path / "s.png"), "--frame-stride", "2"], "--frame-stride")):
        assert main(["render", str(out), *args, "--quiet"]) == 2
        one_line_error(capsys, needle)
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob("*.png"))
    assert main(["render", str(out), "-o", str(tmp_path / "s.png"), "--at", "3", "--quiet"]) == 0


def test_resume_of_a_busy_folder_names_the_run_that_holds_it(scenario, tmp_path, capsys):
    from colswarm.config import load_scenario
    from colswarm.records import FolderLock, start_run

    out = tmp_path / "busy"
    out.mkdir()
    sc = load_scenario(scenario)
    start_run(out, sc, sc.laws(), "detect")  # a run that has not checkpointed yet
    with FolderLock(out):
        assert main(["run", "--resume", str(out), "--quiet"]) == 2
        one_line_error(capsys, "another colswarm run", f"pid {os.getpid()}")
    assert main(["run", "--resume", str(out), "--quiet"]) == 2  # not busy: no checkpoint
    one_line_error(capsys, "no checkpoint.npz")
    assert not (out / ".colswarm.lock").exists()
