"""SIGINT and SIGTERM at any moment of a colswarm command: one line on stderr
saying it was interrupted (and what was kept), exit 130 / 143, no traceback,
no "leaked semaphore" warning, no process left behind, nothing half-written;
the caller's signal handlers are restored after main(); --workers beyond the
cores is capped with a warning line."""

from __future__ import annotations

import argparse
import csv
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from colswarm import cli
from colswarm.cli import main
from colswarm.experiments import parallel, table2
from tests.helpers import ROOT, SMALL_SCENE

psutil = pytest.importorskip("psutil")  # (a dependency of distributed)

RUN = """
name = "sig"
[formation]
ranks = 5
files = 4
head_x = 0.0
center_y = 0.0
[target]
xg = 40.0
[[obstacles]]
x = 5.0
y = 0.3
radius = 0.75
ko = 450.0
sigma_o = 1.5
[run]
steps = 1000000
record_every = 50
"""


def _env(cold: Path | None = None) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    if cold is not None:  # an empty numba cache: the run compiles (with the helper process)
        env["NUMBA_CACHE_DIR"] = str(cold)
    return env


def _signal_at(cmd: list[str], cwd: Path, sig: int, when, env: dict[str, str],
               timeout: float = 120) -> tuple[subprocess.Popen, str, list]:
    """Start ``cmd``, wait until ``when()`` (or a number of seconds), send ``sig`` to
    the process; its stderr and the processes it had started when signalled."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        if isinstance(when, (int, float)):
            time.sleep(when)
        else:
            deadline = time.monotonic() + timeout
            while not when() and time.monotonic() < deadline:
                assert proc.poll() is None, proc.communicate()[1]
                time.sleep(0.05)
        try:
            kids = psutil.Process(proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            kids = []
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc, err, kids


def _left(kids: list, grace: float = 5.0) -> list:
    deadline = time.monotonic() + grace
    while True:
        alive = [k for k in kids if k.is_running() and k.status() != psutil.STATUS_ZOMBIE]
        if not alive or time.monotonic() > deadline:
            return [" ".join(k.cmdline())[:100] for k in alive]
        time.sleep(0.1)


def _one_line(err: str, sig: int) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    name = signal.Signals(sig).name
    assert re.match(rf"colswarm: interrupted\b[^;]*\({name}\)", lines[0]), err
    assert "Traceback" not in err and "leaked" not in err and "Warning" not in err


# ------------------------------------------------------------------ fast


def test_main_restores_the_callers_signal_handlers(capsys):
    """main() installs its own SIGINT/SIGTERM handlers for the call only (the
    library never changes its caller's global state): fails if they stay."""
    def mine(signum, frame):
        pass

    old = {s: signal.signal(s, mine) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert main(["patterns"]) == 0
        assert signal.getsignal(signal.SIGINT) is mine
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    capsys.readouterr()


def test_a_signal_inside_main_is_one_line_and_its_exit_code(monkeypatch, capsys):
    """A SIGTERM while a command works ends main() with 143 and one line (no
    KeyboardInterrupt traceback, not 130): fails if the handler does not tell
    the signals apart or main lets the exception through."""
    def schema_markdown():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises here
        return "never"

    import colswarm.config

    monkeypatch.setattr(colswarm.config, "schema_markdown", schema_markdown)
    assert main(["schema"]) == 143
    err = capsys.readouterr().err
    assert err == "colswarm: interrupted (SIGTERM)\n"


def test_held_signals_defers_a_signal_to_the_end_of_the_block():
    """A signal while a cluster starts or closes is handed on after the block,
    to the handler of before: fails if it cuts the block or is lost."""
    got = []

    def handler(signum, frame):
        got.append(signum)

    old = signal.signal(signal.SIGINT, handler)
    try:
        with parallel.held_signals() as held:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            assert held == [signal.SIGINT] and got == []  # held, not handled yet
        time.sleep(0.1)
        assert got == [signal.SIGINT]
        assert signal.getsignal(signal.SIGINT) is handler
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("given", [10000, 10**12])
def test_workers_beyond_the_cores_are_capped_with_a_warning(capsys, given):
    """--workers 10000 started 10000 worker processes on 2 cores; fails if it is
    not capped at the cores with one warning line naming both numbers."""
    n = parallel.cores()
    assert cli._workers(argparse.Namespace(workers=given)) == n
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--workers {given}" in err and f"using {n}" in err
    assert cli._workers(argparse.Namespace(workers=1)) == 1
    assert cli._workers(argparse.Namespace(workers=None)) is None
    with pytest.raises(cli.UsageError, match="--workers: must be >= 1, not 0"):
        cli._workers(argparse.Namespace(workers=0))


def test_interrupted_table2_keeps_its_finished_cells(tmp_path, monkeypatch):
    """A signal during table2 kept none of its finished cells: now table2.csv
    holds them (atomically, no table2.md), the exception says so, and a rerun
    reuses them by content key.  Fails if the cells are lost or misread."""
    from colswarm import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "stability.toml").resized(3, 3)
    real, calls = table2.run_case, []

    def run_case(*a):
        calls.append(a)
        if len(calls) == 4:
            raise cli.Interrupted("SIGINT")
        return real(*a)

    monkeypatch.setattr(table2, "run_case", run_case)
    with pytest.raises(KeyboardInterrupt) as info:
        table2.run_table2(sc, tmp_path, 1, 2, 1, progress=False)
    assert "kept the 3 finished cells of 30" in info.value.kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table2.csv"]
    with open(tmp_path / "table2.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["pattern"], r["column"]) for r in rows] == [("a", "ko=1000"), ("a", "ko=1200"),
                                                           ("a", "ko=1400")]
    monkeypatch.setattr(table2, "run_case", real)
    _, counts = table2.run_table2(sc, tmp_path, 1, 2, 1, progress=False)
    assert counts == {"ran": 27, "reused": 3}


# ------------------------------------------------------------------ slow


@pytest.mark.slow
@pytest.mark.parametrize("sig, when, cold", [
    (signal.SIGINT, 0.3, False),   # the imports, the parser
    (signal.SIGTERM, 0.5, False),
    (signal.SIGTERM, 2.0, True),   # building the world, compiling (with the helper)
    (signal.SIGINT, 3.0, True),
])
def test_run_interrupted_early_is_one_line(tmp_path, sig, when, cold):
    """Ctrl-C in the first seconds of `colswarm run` printed a KeyboardInterrupt
    traceback, SIGTERM killed it without a line (exit -15); the compile helper
    must not outlive it."""
    path = tmp_path / "s.toml"
    path.write_text(RUN)
    out = tmp_path / "run"
    before = set(Path(tempfile.gettempdir()).glob("colswarm-compile-*"))
    proc, err, kids = _signal_at([sys.executable, "-m", "colswarm", "run", str(path), "--quiet",
                                  "--out", str(out)], tmp_path, sig, when,
                                 _env(tmp_path / "numba" if cold else None))
    assert proc.returncode == 128 + sig, err
    _one_line(err, sig)
    assert not _left(kids)
    assert set(Path(tempfile.gettempdir()).glob("colswarm-compile-*")) <= before
    if out.exists() and (out / "manifest.json").exists():  # the run had started
        assert '"status": "interrupted"' in (out / "manifest.json").read_text()


BASE = """
[formation]
ranks = 6
files = 6
head_x = 0.0
center_y = 0.0
""" + SMALL_SCENE + """
[run]
steps = 20000
"""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sweep_interrupted_mid_batch_closes_its_cluster(tmp_path, sig):
    """SIGTERM on a sweep ended with a resource_tracker "leaked semaphore"
    warning and no line; Ctrl-C printed Dask's CommClosedError tracebacks."""
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "s.toml").write_text('name = "sig"\nbase = "base.toml"\npatterns = ["a", "e"]\n')
    out = tmp_path / "out"

    def running():  # a case has started on a worker (its folder exists)
        return (out / "cases").is_dir() and any((out / "cases").iterdir())

    proc, err, kids = _signal_at([sys.executable, "-m", "colswarm", "sweep", "s.toml", "--out",
                                  str(out), "--workers", str(min(2, parallel.cores())), "--quiet"], tmp_path, sig,
                                 running, _env())
    assert proc.returncode == 128 + sig, err
    _one_line(err, sig)
    assert not _left(kids)
    assert not (out / ".colswarm.lock").exists()
    assert not [p for p in out.rglob(".*.tmp")]  # nothing half-written


def test_an_interrupted_batch_names_only_the_folders_that_hold_runs(tmp_path):
    """The kept-line of an interrupted sweep or compare names cases/ and twins/
    only where they hold runs (hostile test: '(cases/, twins/)' with
    --no-twins) and says '1 finished run is' for one (was '1 finished runs are')."""
    import json

    from colswarm.cli import _batch_kept

    (tmp_path / "twins").mkdir()
    for i in range(2):
        (tmp_path / "cases" / f"c{i}").mkdir(parents=True)
        status = "complete" if i == 0 else "running"
        (tmp_path / "cases" / f"c{i}" / "manifest.json").write_text(json.dumps({"status": status}))
    line = _batch_kept(tmp_path, "runs")
    assert line.startswith("1 finished run is kept in") and "(cases/)" in line
    assert "twins" not in line and "reuses it" in line
    (tmp_path / "cases" / "c1" / "manifest.json").write_text(json.dumps({"status": "complete"}))
    assert _batch_kept(tmp_path, "runs").startswith("2 finished runs are kept in")


def test_an_ended_compile_threads_reused_ident_is_not_waited_for():
    """entry() waits for the compile threads of kernels.background to end; a
    listed thread that has ended may have its ident reused by another thread
    (tqdm's monitor): that one is not a compile thread (its stack is not in
    background.py), so nothing is waited for (it was: 120 s after every run)."""
    import threading
    import types

    from colswarm.cli import _compiling_threads
    from colswarm.kernels import background

    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    other.start()
    try:
        stale = types.SimpleNamespace(ident=other.ident)  # an ended thread, its ident reused
        fake = types.SimpleNamespace(__file__=background.__file__, _threads=[stale])
        assert _compiling_threads(fake) == set()
        # a thread whose stack is in the module's code is waited for
        here = types.SimpleNamespace(__file__=__file__, _threads=[stale])
        assert _compiling_threads(here) == set()  # release.wait runs in threading.py
        me = types.SimpleNamespace(ident=threading.get_ident())
        assert _compiling_threads(types.SimpleNamespace(__file__=__file__, _threads=[me])) == {
            threading.get_ident()}
    finally:
        release.set()
        other.join()
