"""Sweeps on Dask: same results as one by one, resumable after a kill, a failing
case reported without stopping the others; the sweep files in scenarios/."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from colswarm.config import ScenarioError
from colswarm.sweep import load_sweep, run_sweep, run_sweep_case

from .conftest import ROOT, SWEEPS

BASE = """
[formation]
ranks = 6
files = 6
head_x = 0.0
center_y = 0.0
[target]
xg = 60.0
[[obstacles]]
x = 6.0
y = 0.4
radius = 1.0
ko = 450.0
sigma_o = 1.5
[run]
steps = {steps}
"""


def write(tmp_path, sweep, steps=60):
    (tmp_path / "base.toml").write_text(BASE.format(steps=steps))
    path = tmp_path / "s.toml"
    path.write_text(sweep)
    return path


SMALL = """
name = "small"
base = "base.toml"
patterns = ["a", "e"]
stability_every = 5
[axes]
"control.eps" = [0.05, 0.1]
"""


def test_sweep_on_local_cluster_equals_one_by_one(tmp_path):
    path = write(tmp_path, SMALL)
    out = tmp_path / "out"
    s = run_sweep(path, out, workers=2, scheduler=None, progress=False)
    assert s["cases"] == 4 and s["ran"] == 4 and not s["failed"]
    assert 0 <= s["overhead_fraction"] < 1
    sweep = load_sweep(path)
    for case in sweep.cases:
        alone = tmp_path / "alone" / case.id
        res = run_sweep_case(case, str(alone), sweep.stability_every)
        assert res["status"] == "complete"
        for name in ("trajectory.npz", "metrics.csv", "stability.csv"):
            assert (alone / name).read_bytes() == (out / "cases" / case.id / name).read_bytes()
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[0].startswith("case,pattern,control.eps,steps_done")
    assert len(rows) == 5 and all(r.endswith("complete,") for r in rows[1:])
    # rerunning skips every complete case
    s = run_sweep(path, out, workers=2, scheduler=None, progress=False)
    assert s["ran"] == 0 and s["skipped"] == 4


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
    import csv

    with open(tmp_path / "out" / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["complete", "complete", "complete", "failed"]
    assert rows[3]["message"].startswith("ScenarioError: obstacles.0.sigma_o")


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
    assert s["skipped"] == len(complete) >= 3
    assert s["ran"] == 20 - len(complete) and not s["failed"]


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
    from colswarm.sweep import _values

    assert _values("k", {"start": 1000, "stop": 1600, "step": 200}, "w") == [1000, 1200, 1400, 1600]
    assert _values("k", {"start": 0.0, "stop": 1.0, "num": 3}, "w") == [0.0, 0.5, 1.0]


def test_sweep_files_in_scenarios():
    names = {p.name for p in SWEEPS}
    assert {"table2_sweep.toml", "example_sweep.toml"} <= names
    t2 = load_sweep(ROOT / "scenarios" / "table2_sweep.toml")
    assert len(t2.cases) == 30 and t2.stability_every == 1
    ex = load_sweep(ROOT / "scenarios" / "example_sweep.toml")
    assert len(ex.cases) == 8
