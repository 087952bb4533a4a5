"""A run folder keeps the user's files, a full disk leaves its manifest saying
what happened, and the temporary files of killed writes are removed by the
next run into the folder, only when their process is gone (issue #26, item 3)."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from colswarm import records
from colswarm.cli import main
from colswarm.records import mark_failed, prepare_out_dir, remove_stale, start_run, write_run
from colswarm.simulate import Simulation
from tests.helpers import small_scenario

SCENARIO = "[formation]\nranks = 3\nfiles = 3\n[run]\nsteps = 6\nrecord_every = 2\n"


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _scenario(tmp_path: Path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO)
    return path


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def _full_disk(monkeypatch, after: str = "trajectory") -> dict:
    """From the write of ``after`` on (the trajectory, or the first manifest),
    every new file fails with ENOSPC, as on a disk that filled up: files in
    place can still be overwritten in their own blocks."""
    state = {"full": False}
    real_atomic, real_npz = records.atomic_write, records._write_npz

    def enospc(path: object) -> OSError:
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    def atomic_write(path, write, mode="wb"):
        if state["full"] or (after == "manifest" and Path(path).name == "manifest.json"):
            state["full"] = True
            raise enospc(path)
        return real_atomic(path, write, mode)

    def write_npz(fh, arrays):
        if after == "trajectory":
            state["full"] = True
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as fh.write: no name
        return real_npz(fh, arrays)

    monkeypatch.setattr(records, "atomic_write", atomic_write)
    monkeypatch.setattr(records, "_write_npz", write_npz)
    return state


def test_a_full_disk_mid_run_leaves_the_manifest_saying_failed(tmp_path, monkeypatch, capsys):
    """The disk fills up as the run writes its trajectory, and stays full: exit
    2 with a one-line error, and the manifest (rewritten in its own blocks,
    since no new file can be made) says "failed" with the reason, valid
    JSON, readable as the colswarm run it is.  Fails with the fault: the
    fallback of mark_failed was to pass, leaving "running"."""
    out = tmp_path / "r"
    _full_disk(monkeypatch)
    assert main(["run", str(_scenario(tmp_path)), "--quiet", "--no-checkpoint",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err
    assert f"{out}/trajectory.npz" in err  # which file (atomic_write names it)
    man = records.read_manifest(out)
    assert man is not None and man["status"] == "failed"
    assert "trajectory.npz: No space left on device" in man["message"]
    assert man["scenario"]["formation"]["ranks"] == 3  # the rest of it kept


def test_when_even_the_manifest_cannot_be_rewritten_stderr_says_so(tmp_path, monkeypatch, capsys):
    """No write at all succeeds (the manifest's in-place rewrite fails too):
    the manifest is left as it was, valid, and stderr says that it still says
    "running" and why.  Fails if the failure to record the failure is silent."""
    out = tmp_path / "r"
    _full_disk(monkeypatch)

    def no_write(path, man):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(records, "_overwrite_in_place", no_write)
    assert main(["run", str(_scenario(tmp_path)), "--quiet", "--no-checkpoint",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert 'still says "running"' in err and "No space left on device" in err
    assert _manifest(out)["status"] == "running"


def test_mark_failed_in_place_fits_the_old_size(tmp_path, monkeypatch):
    """The in-place rewrite keeps the file's size (padding, or a shortened
    message) and gives valid JSON.  Fails if a long message overflows the
    old file (a write past its end needs a new block) or the padding breaks
    the JSON."""
    sc = small_scenario()
    sim = Simulation(sc)
    start_run(tmp_path, sc, sim.laws, sim.contacts_mode)
    size = (tmp_path / "manifest.json").stat().st_size
    _full_disk(monkeypatch, after="manifest")
    long = "cannot write " + "/very/long/path" * 200 + ": No space left on device"
    assert mark_failed(tmp_path, long)
    man = _manifest(tmp_path)
    assert (tmp_path / "manifest.json").stat().st_size == size
    assert man["status"] == "failed" and man["message"].startswith("cannot write /very")
    assert man["message"].endswith("/very/long/path: No space left on device")  # its middle cut
    assert "..." in man["message"]
    assert mark_failed(tmp_path, "again") is False  # only a "running" manifest is rewritten


def test_start_run_on_a_full_disk_keeps_the_earlier_run(tmp_path, monkeypatch):
    """A run into a folder holding a complete run, on a disk too full for even
    its first manifest: the earlier run is left whole (its manifest, its
    trajectory and metrics).  Fails if start_run deletes the result files
    before it has written the manifest that says they are gone."""
    r = Simulation(small_scenario(run={"steps": 4})).run()
    out = write_run(r, tmp_path / "r")
    before = {n: (out / n).read_bytes() for n in ("manifest.json", "trajectory.npz",
                                                   "metrics.csv")}
    _full_disk(monkeypatch, after="manifest")
    sim = Simulation(r.scenario)
    with pytest.raises(OSError):
        start_run(out, r.scenario, sim.laws, sim.contacts_mode)
    assert {n: (out / n).read_bytes() for n in before} == before


def test_a_run_folder_keeps_the_users_files(tmp_path):
    """`colswarm run --out DIR` into a folder holding an earlier run and the
    user's own files, among them hidden .tmp files of the user's (not of
    colswarm's form, or of another host's): the run completes and every one
    of them is unchanged.  Fails with the fault: remove_stale deleted every
    .*.tmp in the folder."""
    out = tmp_path / "r"
    scenario = _scenario(tmp_path)
    assert main(["run", str(scenario), "--quiet", "--out", str(out)]) == 0
    host = records.host_tag()
    users = {"notes.txt": b"my notes", ".notes.tmp": b"vim swap", ".draft.a1b2c3d4.tmp": b"d",
             f".notes.txt.not-{host}.{_dead_pid()}.abc.tmp": b"mine", "metrics.xlsx": b"sheet",
             ".manifest.json.tmp": b"mine too"}
    for name, data in users.items():
        (out / name).write_bytes(data)
    assert main(["run", str(scenario), "--quiet", "--out", str(out)]) == 0
    assert _manifest(out)["status"] == "complete"
    for name, data in users.items():
        assert (out / name).read_bytes() == data, name


def test_stale_temporaries_of_dead_runs_removed_live_kept(tmp_path):
    """A killed run leaves .manifest.json.<host>.<pid>.<random>.tmp (and the
    others of its files): the next run into the folder removes those of a
    dead pid and keeps a live process's (a run writing into the folder:
    its files are its own).  A folder holding only a dead run's first
    manifest temporary is taken as a run folder, not refused as another
    program's.  Fails if temporaries are removed whatever their pid, or
    never."""
    host, dead = records.host_tag(), _dead_pid()
    out = tmp_path / "r"
    out.mkdir()
    first = out / f".manifest.json.{host}.{dead}.x1y2z3.tmp"
    first.write_text("{")
    prepare_out_dir(out, clean=False)  # not "not empty and holds no colswarm run"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stale = [first, out / f".trajectory.npz.{host}.{dead}.abcdefgh.tmp",
                 out / f".checkpoint.npz.{host}.{dead}.q.tmp",
                 out / f".summary.md.{host}.{dead}.q.tmp"]  # a batch's (tune's) own
        live = [out / f".metrics.csv.{host}.{sleeper.pid}.abc.tmp",
                out / f".manifest.json.{host}.{os.getpid()}.me.tmp",
                out / f".manifest.json.other-{host}.{dead}.abc.tmp"]  # another host's pid
        for f in stale + live:
            f.write_bytes(b"partial")
        assert sorted(remove_stale(out)) == sorted(stale)
        assert all(f.exists() for f in live) and not any(f.exists() for f in stale)
    finally:
        sleeper.kill()
        sleeper.wait()


def test_atomic_write_names_its_temporary_by_host_and_pid(tmp_path, monkeypatch):
    """atomic_write's temporary file is .NAME.<host>.<pid>.<random>.tmp, the form
    remove_stale removes by pid.  Fails if it goes back to mkstemp's bare
    .NAME.<random>.tmp, which no later run can tell from a live one's."""
    seen = []

    def write(fh):
        seen.extend(p.name for p in tmp_path.iterdir())
        fh.write(b"x")

    records.atomic_write(tmp_path / "a.csv", write)
    pattern = records.temp_pattern("a.csv")
    m = [pattern.fullmatch(n) for n in seen]
    assert len(m) == 1 and m[0] and m[0][1] == records.host_tag() and int(m[0][2]) == os.getpid()
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]
