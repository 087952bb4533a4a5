"""Sweeps on Dask: same results as one by one (locally and through an existing
scheduler), resumable after a kill, reuse only of runs made from the same
inputs, a failing case reported without stopping the others, bad inputs refused
in one line before anything is created; the sweep files in scenarios/."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from colswarm.cli import main
from colswarm.config import ScenarioError
from colswarm.experiments import parallel
from colswarm.experiments import sweep as sweep_mod
from colswarm.experiments.parallel import Batch
from colswarm.experiments.sweep import load_sweep, run_sweep, run_sweep_case, write_results
from tests.helpers import ROOT, SMALL_SCENE, SWEEPS

BASE = """
[formation]
ranks = 6
files = 6
head_x = 0.0
center_y = 0.0
""" + SMALL_SCENE + """
[run]
steps = {steps}
"""


def write(tmp_path, sweep, steps=60):
    (tmp_path / "base.toml").write_text(BASE.format(steps=steps))
    path = tmp_path / "s.toml"
    path.write_text(sweep)
    return path


def results(out):
    with open(out / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def manifest(folder):
    return json.loads((folder / "manifest.json").read_text())


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A real Dask scheduler over TCP with one single-threaded worker (in this
    process, so that it starts in a second), writing a scheduler JSON file."""
    from distributed import LocalCluster

    file = tmp_path_factory.mktemp("scheduler") / "scheduler.json"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      dashboard_address=":0", scheduler_kwargs={"scheduler_file": str(file)},
                      silence_logs=40) as c:
        c.file = file
        yield c


SMALL = """
name = "small"
base = "base.toml"
patterns = ["a", "e"]
stability_every = 5
[axes]
"control.eps" = [0.05, 0.1]
"""


@pytest.mark.dask
def test_sweep_on_local_cluster_equals_one_by_one(tmp_path):
    path = write(tmp_path, SMALL)
    out = tmp_path / "out"
    s = run_sweep(path, out, workers=2, scheduler=None, progress=False)
    assert s["cases"] == 4 and s["ran"] == 4 and not s["failed"]
    assert s["ran_because"] == {"missing": 4} and s["reused"] == 0
    sweep = load_sweep(path)
    for case in sweep.cases:
        alone = tmp_path / "alone" / case.id
        res = run_sweep_case(case, str(alone), sweep.stability_every)
        assert res["status"] == "complete"
        for name in ("trajectory.npz", "metrics.csv", "stability.csv"):
            assert (alone / name).read_bytes() == (out / "cases" / case.id / name).read_bytes()
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].startswith("case,pattern,control.eps,steps_done")
    rows = results(out)
    assert len(rows) == 4 and all(r["status"] == "complete" for r in rows)
    assert all(r["reused"] == "no: no run there yet" for r in rows)
    # Batch's accounting, against what the cases themselves report: each case's
    # compute time holds its simulation's wall time (plus writing its folder), and
    # the batch lasted at least as long as its longest case and held at most
    # `workers` cases at a time
    walls = [float(r["wall_s"]) for r in rows]
    assert s["compute_s"] >= sum(walls) - 0.0005 * len(walls)  # wall_s is rounded to ms
    assert s["elapsed_s"] >= max(walls) - 0.0005
    assert s["workers"] == 2 and s["compute_s"] <= s["elapsed_s"] * 2
    assert s["overhead_s"] == pytest.approx(s["elapsed_s"] * 2 - s["compute_s"])
    # rerunning reuses every case (same inputs) and runs nothing
    s = run_sweep(path, out, workers=2, scheduler=None, progress=False)
    assert s["ran"] == 0 and s["reused"] == 4 and s["ran_because"] == {}
    assert [r["reused"] for r in results(out)] == ["yes"] * 4


def test_batch_overhead_from_known_numbers():
    b = Batch(client=None)
    b.compute_s, b.elapsed_s = 3.0, 2.0  # two workers for 2 s, computing 3 s of it
    assert b.overhead(2) == {"elapsed_s": 2.0, "compute_s": 3.0, "overhead_s": 1.0,
                             "overhead_fraction": 0.25}
    assert b.overhead(1)["overhead_s"] == 0.0  # never negative (one worker: no idle time)
    assert Batch(client=None).overhead(4)["overhead_fraction"] == 0.0  # nothing ran


EDITED = """
name = "edited"
base = "base.toml"
patterns = ["a", "e"]
[overrides]
"run.steps" = {steps}
"formation.jitter" = 0.05
[axes]
"control.eps" = [0.05, 0.1]
"""


@pytest.mark.dask
def test_rerun_after_editing_the_overrides_reruns_every_case(tmp_path, cluster, capsys):
    path = write(tmp_path, EDITED.format(steps=30))
    out = tmp_path / "out"
    s = run_sweep(path, out, None, cluster.scheduler_address, progress=False)
    assert s["ran"] == 4 and not s["failed"]
    # case ids ignore the overrides: the same folders, but made from other inputs now
    path.write_text(EDITED.format(steps=20))
    assert main(["sweep", str(path), "--out", str(out), "--scheduler",
                 cluster.scheduler_address, "--quiet"]) == 0
    assert "ran 4 (4 made from other inputs), reused 0," in capsys.readouterr().out
    s = json.loads((out / "sweep.json").read_text())
    assert s["ran"] == 4 and s["ran_because"] == {"made from other inputs": 4}
    for case in load_sweep(path).cases:
        folder = out / "cases" / case.id
        man = manifest(folder)
        assert man["steps"] == man["steps_requested"] == man["scenario"]["run"]["steps"] == 20
        assert man["run_key"] == case.key(None)
        assert len((folder / "metrics.csv").read_text().splitlines()) == 1 + 21  # k = 0..20
    rows = results(out)
    assert {r["steps_done"] for r in rows} == {"20"}
    assert all(r["reused"].startswith("no: it was made from other inputs") for r in rows)
    # and unchanged, everything is reused
    assert main(["sweep", str(path), "--out", str(out), "--scheduler",
                 cluster.scheduler_address, "--quiet"]) == 0
    assert "ran 0, reused 4 (same inputs)," in capsys.readouterr().out
    assert [r["reused"] for r in results(out)] == ["yes"] * 4


@pytest.mark.dask
def test_tampered_or_diverged_case_folders(tmp_path, cluster):
    path = write(tmp_path, 'name = "t"\nbase = "base.toml"\npatterns = ["a", "e", "c"]\n',
                 steps=20)
    out = tmp_path / "out"
    run_sweep(path, out, None, cluster.scheduler_address, progress=False)
    a, e, c = (out / "cases" / x for x in ("a", "e", "c"))
    for folder, change in ((a, {"run_key": "0" * 64}), (e, {"status": "diverged"}),
                           (c, {"status": "running"})):
        man = manifest(folder)
        (folder / "manifest.json").write_text(json.dumps({**man, **change}))
    s = run_sweep(path, out, None, cluster.scheduler_address, progress=False)
    # a: another content key, rerun; e: an ended run of the same inputs (a diverged
    # run would diverge again), reused; c: a run that did not end, rerun
    assert s["ran"] == 2 and s["reused"] == 1
    assert s["ran_because"] == {"made from other inputs": 1, "not ended": 1}
    rows = {r["case"]: r for r in results(out)}
    assert rows["e"]["reused"] == "yes" and rows["e"]["status"] == "diverged"
    assert rows["a"]["reused"].startswith("no: it was made from other inputs")
    assert rows["c"]["reused"] == "no: its run did not end (status 'running')"
    assert manifest(a)["run_key"] == load_sweep(path).cases[0].key(None)
    assert manifest(c)["status"] == "complete"


@pytest.mark.dask
def test_case_that_now_fails_keeps_no_results_from_other_inputs(tmp_path, cluster):
    text = 'name = "f"\nbase = "base.toml"\npatterns = ["e"]\n[overrides]\n"control.theta_s" = {}\n'
    path = write(tmp_path, text.format(1.0))
    out = tmp_path / "out"
    assert not run_sweep(path, out, None, cluster.scheduler_address, progress=False)["failed"]
    path.write_text(text.format(1.5707963))  # degenerate for pattern (e): the case fails
    s = run_sweep(path, out, None, cluster.scheduler_address, progress=False)
    assert s["failed"] == ["e"]
    assert not any((out / "cases" / "e" / n).exists()
                   for n in ("manifest.json", "trajectory.npz", "metrics.csv"))


def test_results_have_a_column_for_every_override_and_axis(tmp_path):
    path = write(tmp_path, """
base = "base.toml"
seeds = [4]
[overrides]
"run.steps" = 33
"obstacles.0.ko" = 500.0
[axes]
"control.eps" = [0.07, 0.1]
""")
    sweep = load_sweep(path)
    write_results(tmp_path, sweep, {c.id: {"status": "complete"} for c in sweep.cases})
    rows = results(tmp_path)
    assert list(rows[0])[:6] == ["case", "pattern", "run.steps", "obstacles.0.ko",
                                 "control.eps", "formation.seed"]
    # the value each case used (an axis that an override also sets is refused:
    # tests/experiments/test_batch_sweep.py)
    assert [(r["run.steps"], r["control.eps"], r["obstacles.0.ko"], r["formation.seed"])
            for r in rows] == [("33", "0.07", "500.0", "4"), ("33", "0.1", "500.0", "4")]


def test_case_count_is_capped_before_any_list_is_made(tmp_path, monkeypatch):
    # without the count first these would try to allocate terabytes
    for axis, text in [("control.eps", '{start = 0.0, stop = 1.0, num = 1000000000000}'),
                       ("run.steps", '{start = 1, stop = 1000000000000, step = 1}'),
                       ("control.eps", '{start = 0.0, stop = 1e308, step = 1e-308}')]:
        path = write(tmp_path, f'base = "base.toml"\n[axes]\n"{axis}" = {text}\n')
        with pytest.raises(ScenarioError, match=rf"axes\.{axis}: \d+ values make \d+ cases.*"
                                                r"limit of 100000 \(colswarm.experiments.sweep.MAX_CASES\)"):
            load_sweep(path)
    # the count is the product of the axes' lengths x patterns x seeds
    monkeypatch.setattr(sweep_mod, "MAX_CASES", 8)
    head = 'base = "base.toml"\npatterns = ["a", "e"]\nseeds = [0, 1]\n'
    path = write(tmp_path, head + '[axes]\n"control.eps" = [0.05, 0.1]\n')
    assert len(load_sweep(path).cases) == 8
    path = write(tmp_path, head + '[axes]\n"control.eps" = [0.05, 0.1]\n"control.kg" = [0.05]\n'
                 '"obstacles.0.ko" = [400.0, 500.0]\n')
    with pytest.raises(ScenarioError, match=r"axes\.control\.eps: 2 values make 16 cases"):
        load_sweep(path)
    path = write(tmp_path, head + '[[cases]]\n"control.eps" = 0.05\n[[cases]]\n'
                 '"control.eps" = 0.07\n[[cases]]\n"control.eps" = 0.1\n')
    with pytest.raises(ScenarioError, match=r": cases: 3 values make 12 cases"):
        load_sweep(path)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("what", ["binary", "folder", "unreadable", "bad key", "scheduler nonsense",
                                  "scheduler garbage file", "scheduler unreachable", "workers 0",
                                  "workers -1"])
def test_bad_inputs_are_one_line_errors_that_create_nothing(tmp_path, monkeypatch, capsys, what):
    path = write(tmp_path, SMALL)
    out = tmp_path / "out"
    extra: list[str] = []
    expect = {"binary": "not a text (UTF-8) file", "folder": "is a folder, not a sweep file",
              "unreadable": "cannot be read (Permission denied)",
              "bad key": "colour: unknown key",
              "scheduler nonsense": "--scheduler nonsense: not a scheduler address",
              "scheduler garbage file": "not a scheduler JSON file",
              "scheduler unreachable": "the scheduler could not be reached",
              "workers 0": "--workers: must be >= 1, not 0",
              "workers -1": "--workers: must be >= 1, not -1"}[what]
    if what == "binary":
        path.write_bytes(b"name = \"x\"\n\xff\xfe\x00\x01")
    elif what == "folder":
        path = tmp_path
    elif what == "unreadable":
        # chmod 000 does not stop root: make the read itself fail as it would
        real = type(path).read_bytes

        def read_bytes(self):
            if self == path:
                raise PermissionError(13, "Permission denied", str(self))
            return real(self)

        monkeypatch.setattr(type(path), "read_bytes", read_bytes)
    elif what == "bad key":
        path.write_text("colour = 1\n" + SMALL)
    elif what == "scheduler nonsense":
        extra = ["--scheduler", "nonsense"]
    elif what == "scheduler garbage file":
        (tmp_path / "scheduler.json").write_bytes(b"garbage{\x00")
        extra = ["--scheduler", str(tmp_path / "scheduler.json")]
    elif what == "scheduler unreachable":
        monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
        extra = ["--scheduler", f"tcp://127.0.0.1:{_closed_port()}"]
    else:
        extra = [f"--workers={what.split()[1]}"]
    assert main(["sweep", str(path), "--out", str(out), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("colswarm: error: ") and expect in err, err
    assert "cannot write" not in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("scheduler", ["nonsense", "garbage.json"])
@pytest.mark.subprocess
def test_bad_scheduler_leaves_no_traceback_at_exit(tmp_path, scheduler):
    # a distributed.Client whose start failed printed a traceback from its
    # finaliser at exit, after colswarm's one-line error
    path = write(tmp_path, SMALL)
    (tmp_path / "garbage.json").write_text("garbage{")
    proc = subprocess.run([sys.executable, "-m", "colswarm.cli", "sweep", str(path), "--out",
                           str(tmp_path / "out"), "--scheduler", scheduler], check=False, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("colswarm: error: --scheduler ")
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """SMALL run by the CLI on its own LocalCluster: the reference for the runs
    through an existing scheduler."""
    tmp = tmp_path_factory.mktemp("local")
    path = write(tmp, SMALL)
    assert main(["sweep", str(path), "--out", str(tmp / "out"), "--workers", "1", "--quiet"]) == 0
    return path, tmp / "out"


@pytest.mark.parametrize("via", ["address", "scheduler file"])
@pytest.mark.dask
def test_sweep_through_an_existing_scheduler_equals_a_local_run(tmp_path, cluster, local_run, via):
    path, local = local_run
    out = tmp_path / "out"
    worker = cluster.workers[0]
    before = worker.state.executed_count
    target = cluster.scheduler_address if via == "address" else str(cluster.file)
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", target, "--quiet"]) == 0
    # the cases and their no-obstacle twins ran on that cluster's worker
    assert worker.state.executed_count - before == 4 + len(load_sweep(path).twins) == 8
    assert [r["status"] for r in results(out)] == ["complete"] * 4
    for case in load_sweep(path).cases:
        for name in ("trajectory.npz", "metrics.csv", "stability.csv"):
            assert ((out / "cases" / case.id / name).read_bytes()
                    == (local / "cases" / case.id / name).read_bytes())


@pytest.mark.dask
def test_failing_case_is_reported_and_the_others_go_on(tmp_path):
    path = write(tmp_path, """
name = "fails"
base = "base.toml"
patterns = ["a", "e"]
[axes]
"control.theta_s" = [1.0, 1.5707963]
""")
    s = run_sweep(path, tmp_path / "out", workers=2, scheduler=None, progress=False)
    # theta_s = pi/2 makes (25) degenerate for sigma_o = 1.5: only pattern (e) fails
    assert s["failed"] == ["e__control.theta_s=1.5707963"]
    rows = results(tmp_path / "out")
    assert [r["status"] for r in rows] == ["complete", "complete", "complete", "failed"]
    assert rows[3]["message"].startswith("ScenarioError: obstacles.0.sigma_o")


@pytest.mark.integration
@pytest.mark.dask
@pytest.mark.subprocess
def test_killed_sweep_reruns_only_missing_cases(tmp_path):
    path = write(tmp_path, """
name = "long"
base = "base.toml"
patterns = ["a", "b", "c", "d", "e"]
[axes]
"control.eps" = [0.05, 0.07, 0.09, 0.1]
""", steps=6000)  # ~0.5 s a case: the kill comes while most are still to run
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "colswarm.cli", "sweep", str(path), "--out",
                             str(out), "--workers", "2", "--quiet"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        if (out / "results.csv").exists():
            done = len((out / "results.csv").read_text().splitlines()) - 1
            if done >= 3:
                break
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 3 <= done < 20, "the sweep finished before it could be killed"
    complete = [p.name for p in (out / "cases").iterdir() if (p / "manifest.json").exists()
                and '"complete"' in (p / "manifest.json").read_text()]
    s = run_sweep(path, out, workers=2, scheduler=None, progress=False)
    assert s["reused"] == len(complete) >= 3
    assert s["ran"] == 20 - len(complete) and not s["failed"], [
        (r["case"], r["status"], r.get("message")) for r in results(out)
        if r["status"] != "complete"]


def test_bad_sweep_files(tmp_path):
    for text, msg in [
        ('base = "base.toml"\ncolour = 1\n', "colour: unknown key"),
        ('base = "base.toml"\npatterns = ["x"]\n', "patterns"),
        ('base = "base.toml"\n[axes]\n"control.epz" = [1]\n', "control.epz: unknown key"),
        ('base = "base.toml"\n[axes]\n"control.eps" = []\n', "empty list"),
        ('base = "base.toml"\n[axes]\n"control.eps" = {start = 1}\n', "a range is"),
        ('base = "base.toml"\n[axes]\n"control.eps" = [2.0]\n', "control.eps: must be"),
        ('base = "missing.toml"\n', "no such scenario file"),
    ]:
        path = write(tmp_path, text)
        with pytest.raises(ScenarioError, match=msg):
            load_sweep(path)


def test_ranges():
    from colswarm.experiments.sweep import _values

    assert _values("k", {"start": 1000, "stop": 1600, "step": 200}, "w") == [1000, 1200, 1400, 1600]
    assert _values("k", {"start": 0.0, "stop": 1.0, "num": 3}, "w") == [0.0, 0.5, 1.0]


def test_sweep_files_in_scenarios():
    names = {p.name for p in SWEEPS}
    assert {"table2_sweep.toml", "example_sweep.toml"} <= names
    t2 = load_sweep(ROOT / "scenarios" / "table2_sweep.toml")
    assert len(t2.cases) == 30 and t2.stability_every == 1
    ex = load_sweep(ROOT / "scenarios" / "example_sweep.toml")
    assert len(ex.cases) == 8


@pytest.mark.dask
def test_local_workers_run_one_thread_and_no_compile_helper(monkeypatch):
    """The local workers inherit one BLAS thread each and no compile helper
    process (they already use every core), also after a restart; this
    process's environment is given back as it was."""
    import os

    from colswarm.experiments.parallel import WORKER_ENV, dask_client

    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("COLSWARM_COMPILE_PROCESS", raising=False)
    def env(keys):
        return {k: os.environ.get(k) for k in keys}

    with dask_client(workers=1) as client:
        seen = client.submit(env, sorted(WORKER_ENV), pure=False).result()
        assert os.environ["OMP_NUM_THREADS"] == "7"  # given back once the workers started
        assert "COLSWARM_COMPILE_PROCESS" not in os.environ
        client.restart()  # a worker the nanny starts again keeps them
        again = client.submit(env, sorted(WORKER_ENV), pure=False).result()
    assert seen == WORKER_ENV and again == WORKER_ENV
    assert seen["COLSWARM_COMPILE_PROCESS"] == "0" and seen["OPENBLAS_NUM_THREADS"] == "1"
