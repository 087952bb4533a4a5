"""Checkpoints and --resume: a resumed run's folder equals an uninterrupted
run's; SIGKILL at random moments leaves only loadable files behind."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.patterns import PATTERNS
from colswarm.records import load_checkpoint, read_run, start_run, write_checkpoint, write_run
from colswarm.simulate import Simulation
from tests.helpers import SMALL_SCENE, small_scenario

TOML = """
[formation]
ranks = {m}
files = {m}
head_x = 0.0
center_y = 0.0
jitter = 0.05
seed = 7
[control]
pattern = "{pattern}"
""" + SMALL_SCENE + """
[run]
steps = {steps}
record_every = 3
checkpoint_every = {every}
"""


def same_folders(a, b):
    for name in ("trajectory.npz", "metrics.csv", "stability.csv", "contacts.csv"):
        assert (a / name).exists() == (b / name).exists(), name
        if (a / name).exists():
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    ma.pop("timing"), mb.pop("timing")
    assert ma == mb
    assert not (a / "checkpoint.npz").exists() and not (b / "checkpoint.npz").exists()


def cut_and_resume(path, out, stop_at, every=4):
    """The run of scenario file ``path`` (stability every ``every`` steps)
    stopped cleanly after ``stop_at`` steps (as Ctrl-C does) into ``out``, its
    folder written as interrupted, then resumed with ``colswarm run --resume``;
    returns ``out``."""
    from colswarm.config import load_scenario

    sc = load_scenario(path)
    sim = Simulation(sc)
    out.mkdir()
    start_run(out, sc, sim.laws, sim.contacts_mode)
    meta = {"scenario": sc.to_dict(), "contacts": "detect", "stability_every": every}
    calls = itertools.count()
    r = sim.run(stability_every=every, checkpoint=lambda s: write_checkpoint(out, s, meta),
                stop=lambda: next(calls) >= stop_at)
    assert r.status == "interrupted" and r.steps_done == stop_at
    write_run(r, out)
    assert read_run(out)["manifest"]["status"] == "interrupted"
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    return out


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_resume_equals_uninterrupted(tmp_path, pattern):
    path = tmp_path / "s.toml"
    path.write_text(TOML.format(m=6, pattern=pattern, steps=80, every=0))
    ref = tmp_path / "ref"
    assert main(["run", str(path), "--quiet", "--out", str(ref), "--stability", "--every", "4"]) == 0
    same_folders(ref, cut_and_resume(path, tmp_path / "cut", 37))


def test_resume_refuses_what_it_cannot_do(tmp_path, capsys):
    assert main(["run", "--resume", str(tmp_path)]) == 2
    assert "no checkpoint.npz" in capsys.readouterr().err
    assert main(["run", "x.toml", "--resume", str(tmp_path)]) == 2
    assert main(["run"]) == 2


def test_checkpoints_every_k_steps(tmp_path):
    sc = small_scenario(run={"steps": 30})
    seen = []
    Simulation(sc).run(checkpoint=lambda s: seen.append(int(s["k"])), checkpoint_every=10)
    assert seen == [10, 20]


def files_load(folder):
    """Every file left in the folder is complete: it loads."""
    for p in folder.iterdir():
        if p.name.startswith(".") and p.name.endswith(".tmp"):
            continue  # a write cut short: never the file itself, removed at the next start
        if p.name == ".colswarm.lock":
            # a killed run leaves its lock file, but the kernel dropped the lock itself
            import fcntl

            with open(p) as fh:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises if still held
            continue
        if p.name == "manifest.json":
            json.loads(p.read_text())
        elif p.suffix == ".npz":
            if p.name == "checkpoint.npz":
                load_checkpoint(folder)
            else:
                with np.load(p) as z:
                    [z[k] for k in z.files]
        elif p.suffix == ".csv":
            lines = p.read_text().splitlines()
            assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines)
        else:
            raise AssertionError(f"unexpected file {p.name}")


@pytest.mark.integration
@pytest.mark.subprocess
def test_sigkill_at_random_moments(tmp_path):
    """20 SIGKILLs at random moments of a run and of its resumptions; after each,
    every file left loads; then --resume completes it to the uninterrupted run's
    folder.  A run that finishes before it is killed is started again."""
    import shutil

    rng = np.random.default_rng(11)
    path = tmp_path / "s.toml"
    path.write_text(TOML.format(m=10, pattern="e", steps=6000, every=100))
    ref = tmp_path / "ref"
    assert main(["run", str(path), "--quiet", "--out", str(ref)]) == 0
    out = tmp_path / "killed"
    kills, deadline = 0, time.monotonic() + 240
    while kills < 20 and time.monotonic() < deadline:
        if out.exists() and load_run_status(out) == "complete":
            shutil.rmtree(out)  # finished before the kill: start again
        if (out / "checkpoint.npz").exists():
            cmd = ["run", "--resume", str(out), "--quiet"]
        else:
            cmd = ["run", str(path), "--quiet", "--out", str(out)]
        before = manifest_stamp(out)
        proc = subprocess.Popen([sys.executable, "-m", "colswarm.cli", *cmd],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # a random moment of the run itself, timed from when it marked its folder
        # "running" (on a loaded machine the interpreter's start alone can outlast
        # a fixed delay), or now and then of its start-up
        if rng.uniform() < 0.8:
            start = time.monotonic()
            while (manifest_stamp(out) == before and proc.poll() is None
                   and time.monotonic() - start < 60):
                time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.9))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        if out.exists():
            files_load(out)
    assert kills >= 20
    if load_run_status(out) != "complete":
        if (out / "checkpoint.npz").exists():
            assert main(["run", "--resume", str(out), "--quiet"]) == 0
        else:
            assert main(["run", str(path), "--quiet", "--out", str(out)]) == 0
    same_folders(ref, out)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def manifest_stamp(folder):
    try:
        st = (folder / "manifest.json").stat()
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


def load_run_status(folder):
    """The manifest's status; None for a folder a kill left before its first
    manifest (it holds at most the run's lock file, and the next run takes it)."""
    if not (folder / "manifest.json").exists():
        assert not folder.exists() or {p.name for p in folder.iterdir()} <= {".colswarm.lock"}
        return None
    return json.loads((folder / "manifest.json").read_text())["status"]


def test_write_cut_short_leaves_a_run_folder(tmp_path, monkeypatch):
    """A kill between the files of write_run (as sweeps and reproduce write
    them) leaves a folder marked "running" that the next write accepts, not
    an unknown folder that it refuses."""
    from colswarm import records

    r = Simulation(small_scenario()).run(steps=5)
    real = records.atomic_write
    calls = []

    def dying(path, write, mode="wb"):
        calls.append(path.name)
        if path.name == "metrics.csv":
            raise KeyboardInterrupt  # killed after trajectory.npz was written
        real(path, write, mode)

    monkeypatch.setattr(records, "atomic_write", dying)
    out = tmp_path / "case"
    with pytest.raises(KeyboardInterrupt):
        write_run(r, out)
    assert calls[:2] == ["manifest.json", "trajectory.npz"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "running"
    monkeypatch.setattr(records, "atomic_write", real)
    write_run(r, out)  # accepted and completed
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert read_run(out)["positions"].shape == r.positions.shape
