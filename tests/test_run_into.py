"""records.run_into, the one lifecycle of a run into its folder: a finished run
is reused only for the same content key, a checkpoint is resumed (only of the
same inputs) with the records of an uninterrupted run, a folder another
process holds is refused in one line, and a run that fails leaves nothing
half-written that could be taken for a finished run."""

from __future__ import annotations

import errno
import json
import os

import pytest

from colswarm import records
from colswarm.records import (
    FolderLock,
    OutputError,
    RunFolderError,
    read_run,
    reusable,
    run_into,
    run_key,
)
from tests.helpers import small_scenario

RESULTS = ("trajectory.npz", "metrics.csv")


def scenario(**run):
    return small_scenario(run={"steps": 12, "record_every": 2, **run})


def manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


def files(folder):
    return {name: (folder / name).read_bytes() for name in RESULTS}


def test_a_finished_run_is_reused_only_for_the_same_inputs(tmp_path):
    """The same inputs: reused, the folder not touched (its manifest keeps its
    bytes, timing included).  One input changed (the steps, the stability
    stride, a control gain): run again.  Fails if the reuse ignored the content
    key (a changed input reused the old records) or never reused."""
    out = tmp_path / "run"
    sc = scenario()
    first = run_into(out, sc)
    assert (first.reused, first.status, first.k, first.resumed_from) == (False, "complete", 12,
                                                                          None)
    assert manifest(out)["run_key"] == first.key == run_key(sc)
    before = (out / "manifest.json").read_bytes(), files(out)
    again = run_into(out, sc)
    assert again.reused and again.result is None and again.status == "complete"
    assert "same inputs" in again.why
    assert ((out / "manifest.json").read_bytes(), files(out)) == before
    changed = [({"sc": scenario(steps=10)}, 10),
               ({"sc": sc, "stability_every": 3}, 12),
               ({"sc": sc.with_overrides({"control.kg": sc.control.kg * 2})}, 12)]
    for kw, steps in changed:
        sc_k = kw.pop("sc")
        done = run_into(out, sc_k, **kw)
        assert not done.reused and "other inputs" in done.why, kw
        assert done.status == "complete" and manifest(out)["steps"] == steps
        assert manifest(out)["run_key"] == run_key(sc_k, stability_every=kw.get("stability_every"))
    forced = run_into(out, sc_k, stability_every=None, reuse=False)  # the last inputs again
    assert not forced.reused and forced.why == "asked to run again (reuse=False)"


def test_a_run_stopped_at_a_step_resumes_with_the_uninterrupted_records(tmp_path):
    """Stopped at step 5 (until), the folder holds a checkpoint and a manifest
    "running", no records; the next call continues from step 5 and its records
    are byte for byte those of a run straight through.  Fails if the run starts
    over instead of resuming (resumed_from), if the resumed state is not the
    one it stopped with (the bytes differ), or if the checkpoint is left
    behind a complete run."""
    sc = scenario()
    straight = run_into(tmp_path / "straight", sc, stability_every=2)
    cut = tmp_path / "cut"
    part = run_into(cut, sc, stability_every=2, until=5)
    assert (part.status, part.k, part.ended, int(part.state["k"])) == ("running", 5, False, 5)
    assert (cut / "checkpoint.npz").is_file() and manifest(cut)["status"] == "running"
    assert not any((cut / name).exists() for name in RESULTS)
    assert not reusable(cut, part.key)[0]
    same = run_into(cut, sc, stability_every=2, until=5)  # already there: nothing to run
    assert same.status == "running" and same.resumed_from == 5
    rest = run_into(cut, sc, stability_every=2)
    assert (rest.status, rest.resumed_from, rest.k) == ("complete", 5, 12)
    assert not (cut / "checkpoint.npz").exists()
    assert files(cut) == files(straight.folder)
    assert (cut / "stability.csv").read_bytes() == (straight.folder / "stability.csv").read_bytes()


def test_a_checkpoint_of_other_inputs_is_not_resumed(tmp_path):
    """A checkpoint made from other inputs (another control gain) is never
    continued: "auto" starts over (the records of a straight run of the new
    inputs), "required" refuses, naming the reason.  Fails if the checkpoint's
    content key is not compared (a resume from a state of other numbers)."""
    sc = scenario()
    other = sc.with_overrides({"control.kg": sc.control.kg * 2})
    out = tmp_path / "run"
    run_into(out, sc, until=5)
    with pytest.raises(RunFolderError, match="made from other inputs"):
        run_into(out, other, resume="required")
    assert manifest(out)["status"] == "running"  # the refusal wrote nothing
    done = run_into(out, other)
    assert (done.status, done.resumed_from) == ("complete", None)
    assert files(out) == files(run_into(tmp_path / "ref", other).folder)


def test_a_folder_another_process_holds_is_refused(tmp_path):
    """A folder whose lock is held (another run writing into it) is refused
    with OutputError naming the holder, and nothing is written there; once it
    is free the same call runs.  Fails if run_into writes without the lock."""
    out = tmp_path / "busy"
    out.mkdir()
    held = FolderLock(out).acquire()
    try:
        with pytest.raises(OutputError) as e:
            run_into(out, scenario())
        assert "another colswarm run is writing into it" in str(e.value)
        assert f"pid {os.getpid()}" in str(e.value) and "\n" not in str(e.value)
        assert sorted(p.name for p in out.iterdir()) == [records.LOCK]
    finally:
        held.release()
    assert run_into(out, scenario()).status == "complete"
    assert not (out / records.LOCK).exists()  # released


def test_a_run_that_fails_leaves_nothing_half_written(tmp_path, monkeypatch):
    """The disk fills up after trajectory.npz was written, over a folder that
    held a finished run of other inputs: the error goes on up, the manifest
    says "failed" and why, no temporary file is left, and the folder is
    neither readable as a run nor reusable (not the old run's numbers, not
    half of the new one's); the next call runs it again.  Fails if the failure
    is not recorded (the manifest says "running"), if the old records stay
    behind, or if a temporary file is left."""
    out = tmp_path / "run"
    run_into(out, scenario(steps=10))
    real = records.atomic_write

    def full(path, write, mode="wb"):
        if path.name == "metrics.csv":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, write, mode)

    monkeypatch.setattr(records, "atomic_write", full)
    sc = scenario()
    with pytest.raises(OSError, match="No space left"):
        run_into(out, sc)
    man = manifest(out)
    assert man["status"] == "failed"
    assert man["message"] == f"cannot write {out / 'metrics.csv'}: No space left on device"
    assert not (out / "metrics.csv").exists()
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    with pytest.raises(RunFolderError, match="metrics.csv missing: its run failed"):
        read_run(out)
    assert not reusable(out, run_key(sc))[0]
    monkeypatch.setattr(records, "atomic_write", real)
    again = run_into(out, sc)
    assert not again.reused and again.status == "complete" and read_run(out)


@pytest.mark.parametrize("error, status, message", [
    (KeyboardInterrupt, "interrupted", "interrupted at once (SIGINT)"),
    (RuntimeError("boom\nmore"), "failed", "failed: RuntimeError: boom"),
])
def test_an_exception_in_the_run_is_recorded_and_raised(tmp_path, error, status, message):
    """A second Ctrl-C (KeyboardInterrupt) or an error in a callback after the
    steps, before the records are written: the manifest says so in one line,
    the exception goes on up, the last checkpoint is kept (the message says
    how to continue) and the next call continues from it.  Fails if the
    exception is swallowed, or the manifest is left saying "running"."""
    out = tmp_path / "run"

    def fail(result):
        raise error

    with pytest.raises(error if isinstance(error, type) else type(error)):
        run_into(out, scenario(checkpoint_every=5), checkpoint=True, on_result=fail)
    man = manifest(out)
    assert man["status"] == status
    assert man["message"].startswith(message) and "`colswarm run --resume`" in man["message"]
    assert not any((out / name).exists() for name in RESULTS)
    k = int(records.load_checkpoint(out)[1]["k"])
    assert 0 < k <= 12
    assert run_into(out, scenario(checkpoint_every=5)).resumed_from == k


def test_reproduce_run_case_takes_a_run_that_ended_there_meanwhile(tmp_path):
    """reproduce's runs go through run_into: a case whose folder another
    process finished with the same inputs (after the report's reuse check) is
    taken as it is, and says so; its folder is not rewritten.  Fails if
    run_case runs over it (reused False, a new manifest)."""
    from colswarm.experiments.reproduce import run_case

    sc = scenario().to_dict()
    out = tmp_path / "runs" / "trajectory-e-detect"
    first = run_case("trajectory-e-detect", sc, None, str(out))
    assert (first["status"], first["reused"]) == ("complete", False)
    before = (out / "manifest.json").read_bytes()
    again = run_case("trajectory-e-detect", sc, None, str(out))
    assert (again["status"], again["reused"]) == ("complete", True)
    assert "same inputs" in again["why"] and (out / "manifest.json").read_bytes() == before
