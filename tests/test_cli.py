"""End to end through the command line: run folders, determinism, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from colswarm.cli import main
from colswarm.metrics import COLUMNS
from colswarm.records import read_run

SMALL = """
name = "tiny"
[formation]
ranks = 5
files = 4
head_x = 0.0
center_y = 0.0
jitter = 0.05
seed = 3
[target]
xg = 40.0
[[obstacles]]
x = 5.0
y = 0.3
radius = 0.75
ko = 450.0
sigma_o = 1.5
[run]
steps = 40
record_every = 3
"""


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SMALL)
    return path


def run_cli(*args):
    return main([str(a) for a in args])


def test_run_writes_a_complete_run_folder(scenario_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli("run", scenario_file, "--pattern", "d", "--out", out) == 0
    summary = capsys.readouterr().out
    assert "pattern (d) proposed 1" in summary and "40 of 40 steps" in summary
    run = read_run(out)
    assert run["positions"].shape == (15, 20, 2)  # steps 0, 3, ..., 39 and the last, 40
    assert run["positions"].dtype == np.float64
    assert run["steps"].tolist() == list(range(0, 40, 3)) + [40]
    assert list(run["metrics"]) == list(COLUMNS)
    assert run["metrics"]["step"].tolist() == list(range(41))
    man = run["manifest"]
    assert man["status"] == "complete" and man["pattern"] == "d"
    assert man["laws"] == {"weight": "21", "potential": "angle",
                           "description": "weights (21), obstacle potential (22) with w from (24)"}
    assert man["scenario"]["control"]["pattern"] == "d"
    assert man["scenario"]["formation"]["jitter"] == 0.05
    assert {"numpy", "pymunk", "scipy", "python"} <= set(man["versions"])
    assert man["timing"]["steps_per_s"] > 0
    # frames are the states of those steps: the head rank's mean x matches metrics.csv
    head = run["positions"][:, :4, 0].mean(axis=1)
    np.testing.assert_allclose(head, run["metrics"]["head_x_mean"][run["steps"]], rtol=1e-15)


def test_same_scenario_gives_identical_files(scenario_file, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert run_cli("run", scenario_file, "--quiet", "--out", out) == 0
    assert (a / "trajectory.npz").read_bytes() == (b / "trajectory.npz").read_bytes()
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    ma.pop("timing"), mb.pop("timing")
    assert ma == mb


def test_overrides_and_flags(scenario_file, tmp_path):
    out = tmp_path / "o"
    assert run_cli("run", scenario_file, "--quiet", "--out", out, "--steps", "7", "--contacts",
                   "resolve", "--record-every", "7", "--set", "control.eps=0.05",
                   "--set", "obstacles.0.ko=100") == 0
    man = read_run(out)["manifest"]
    assert man["steps"] == 7 and man["contacts"] == "resolve"
    assert man["scenario"]["control"]["eps"] == 0.05
    assert man["scenario"]["obstacles"][0]["ko"] == 100.0
    with zipfile.ZipFile(out / "trajectory.npz") as z:
        assert sorted(z.namelist()) == ["positions.npy", "steps.npy"]


BAD = [
    ("[formation]\nrankz = 3\n", "formation.rankz: unknown key"),
    ("[control]\neps = \"big\"\n", "control.eps: must be a finite number"),
    ("[robot]\nradius = -0.1\n", "robot.radius: must be a finite number > 0"),
    ("[formation]\nranks = 0\n", "formation.ranks: must be an integer >= 1"),
    ("[formation]\nfiles = 2.5\n", "formation.files: must be an integer"),
    ("[control]\nalpha = nan\n", "control.alpha"),
    ("[control]\nkc = -1\n", "control.kc: must be a finite number >= 0"),
    ("[control]\npattern = \"f\"\n", "control.pattern: must be one of"),
    ("[run]\ncontacts = \"bounce\"\n", "run.contacts"),
    ("[control]\nrho_reading = \"weights\"\n",
     "control.rho_reading: must be one of 'paper-7-20', 'all-weights', 'sensing'"),
    ("[control]\nrho_reading = 7\n", "control.rho_reading: must be one of"),
    ("[[obstacles]]\nx = 1\ny = 2\nradius = 1\nko = 5\n", "obstacles.0.sigma_o: missing"),
    ("colour = 3\n", "colour: unknown key"),
    ("[formation\n", "not valid TOML"),
    (("[control]\ntheta_s = 1.5707963\n[[obstacles]]\nx = 1\ny = 2\nradius = 0.75\nko = 5\n"
      "sigma_o = 1.5\n"), "obstacles.0.sigma_o: with the elliptic potential"),
]


@pytest.mark.parametrize("text, field", BAD)
def test_bad_scenario_exits_2_with_the_field(tmp_path, capsys, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "never"
    assert run_cli("run", path, "--out", out, "--steps", "2") == 2
    err = capsys.readouterr().err
    assert field in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()  # nothing half-written


def test_degenerate_elliptic_parameters_are_fine_for_other_patterns(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[formation]\nranks = 2\nfiles = 2\n[control]\ntheta_s = 1.5707963\n"
                    "[[obstacles]]\nx = 1\ny = 2\nradius = 0.75\nko = 5\nsigma_o = 1.5\n")
    assert run_cli("run", path, "--pattern", "a", "--steps", "2", "--quiet",
                   "--out", tmp_path / "o") == 0


def test_bad_override_and_paths(scenario_file, tmp_path, capsys):
    assert run_cli("run", scenario_file, "--set", "control.nope=1", "--out", tmp_path / "x") == 2
    assert "control.nope: unknown key" in capsys.readouterr().err
    assert run_cli("run", scenario_file, "--set", "obstacles.4.ko=1") == 2
    assert "obstacles.4.ko" in capsys.readouterr().err
    assert run_cli("run", tmp_path / "missing.toml") == 2
    assert "no such scenario file" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert run_cli("run", scenario_file, "--out", afile) == 2
    assert "not a folder" in capsys.readouterr().err
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("x")
    assert run_cli("run", scenario_file, "--out", busy) == 2
    assert "holds no colswarm run" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["thesis.tex"]


def test_divergence_stops_and_keeps_records(scenario_file, tmp_path, capsys):
    out = tmp_path / "div"
    code = run_cli("run", scenario_file, "--quiet", "--out", out, "--set", "run.max_step=0.01")
    assert code == 1
    err = capsys.readouterr().err
    assert "diverged at step 0: robot" in err and "(rank " in err and "largest term u" in err
    run = read_run(out)
    assert run["manifest"]["status"] == "diverged"
    assert run["metrics"]["step"].tolist() == [0]
    assert run["steps"].tolist() == [0]


@pytest.mark.subprocess
def test_help_is_complete():
    for args in (["--help"], ["run", "--help"], ["bench", "--help"]):
        proc = subprocess.run([sys.executable, "-m", "colswarm.cli", *args], capture_output=True,
                              text=True, check=False)
        assert proc.returncode == 0
    text = subprocess.run([sys.executable, "-m", "colswarm.cli", "run", "--help"],
                          capture_output=True, text=True, check=False).stdout
    for flag in ("--pattern", "--steps", "--contacts", "--record-every", "--out", "--set"):
        assert flag in text


def test_schema_lists_every_field(capsys):
    """`colswarm schema` lists exactly the fields of the scenario's section
    dataclasses (found from Scenario's own fields, so a section or field left
    out of the schema fails), with each field's default.  (The documentation's
    schema page is generated from the same table at build time.)"""
    import dataclasses
    import re
    import typing

    from colswarm import config

    expected = {}
    hints = typing.get_type_hints(config.Scenario)
    for f in dataclasses.fields(config.Scenario):
        kind = hints[f.name]
        if typing.get_origin(kind) is tuple:  # obstacles: tuple[ObstacleConfig, ...]
            kind, prefix = typing.get_args(kind)[0], f"{f.name}.N"
        else:
            prefix = f.name
        if dataclasses.is_dataclass(kind):
            for g in dataclasses.fields(kind):
                expected[f"{prefix}.{g.name}"] = ("required" if g.default is dataclasses.MISSING
                                                  else repr(g.default))
    assert len(expected) > 30 and "run.checkpoint_every" in expected

    def table(text):
        rows = [ln for ln in text.splitlines() if re.match(r"\| `[A-Za-z0-9_.]+` \|", ln)]
        return {ln.split("`")[1]: [c.strip() for c in ln.split("|")[1:-1]] for ln in rows}

    assert run_cli("schema") == 0
    printed = table(capsys.readouterr().out)
    assert set(printed) == set(expected)
    for name, default in expected.items():
        assert printed[name][2] == default, name


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
@pytest.mark.subprocess
def test_signal_stops_cleanly_and_keeps_records(tmp_path, sig, code):
    """A signal during a run stops it: the records so far are written, the
    manifest says interrupted, and the exit code tells which signal."""
    import signal
    import time

    path = tmp_path / "long.toml"
    path.write_text(SMALL.replace("steps = 40", "steps = 1000000").replace("ranks = 5", "ranks = 30")
                    .replace("files = 4", "files = 30"))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "colswarm.cli", "run", str(path), "--quiet",
                             "--out", str(out), "--checkpoint-every", "50"],
                            stderr=subprocess.PIPE, text=True)
    # signal once the run is well under way (its first checkpoint is written at
    # step 50), not after a fixed time that a loaded machine may not honour
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.npz").exists() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.05)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    run = read_run(out)
    man = run["manifest"]
    assert man["status"] == "interrupted" and sig in man["message"]
    n = len(run["metrics"]["step"])
    assert n > 1 and man["steps"] == n - 1
    assert run["steps"][-1] == n - 1  # the last state reached is kept as a frame
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_not_enough_disk_space_is_refused_before_the_run(scenario_file, tmp_path, capsys,
                                                         monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    out = tmp_path / "full"
    assert run_cli("run", scenario_file, "--out", out) == 2
    assert "GB free on its disk" in capsys.readouterr().err
    assert not out.exists()


def test_bench_prints_the_split_ratios_and_the_reference(capsys):
    """The bench's table (not its timings: those are checked by running it)."""
    assert run_cli("bench", "--sizes", "100,400", "--steps", "5", "--no-render",
                   "--no-stability", "--no-view", "--reference", "--rounds", "2") == 0
    out = capsys.readouterr().out
    assert "each case the least of 2 alternated rounds" in out
    head = [line for line in out.splitlines() if line.split()[:3] == ["N", "params", "steps/s"]]
    assert head and all(p + "_ms" in head[0] for p in ("controller", "engine", "contacts",
                                                       "metrics"))
    assert "calibrated: control.eps = 0.1, control.alpha = 0.01, control.sigma_c = 0.55" in out
    rows = [line.split() for line in out.splitlines()
            if line.split()[:2] in (["100", "defaults"], ["400", "defaults"],
                                    ["100", "calibrated"], ["400", "calibrated"])]
    assert len(rows) == 6  # each size at each set, and the reference at the defaults
    assert out.count("plain numpy reference: the kernels are") == 2
    for name in ("defaults", "calibrated"):
        assert f"{name}: time per step at N = 400 is" in out
    pair = [line for line in out.splitlines() if "pair term (17):" in line]
    assert len(pair) == 4 and all("ns per pair" in line and "/ floor" in line for line in pair)
    assert "within the cutoff 1.66" in pair[0] and "within the cutoff 3.9" in pair[1]
    assert out.count("calibrated  / defaults: controller") == 2
    assert run_cli("bench", "--rounds", "0", "--no-render") == 2
    assert "--rounds: must be >= 1" in capsys.readouterr().err


def test_first_run_says_it_is_compiling(scenario_file, tmp_path, capsys, monkeypatch):
    """A run whose kernels are still being compiled (a cold numba cache) says so
    before its progress bar sits at 0 %; a warm one and --quiet say nothing."""
    from colswarm.controller import Controller

    assert run_cli("run", scenario_file, "--steps", "2", "--out", tmp_path / "warm") == 0
    assert "compiling" not in capsys.readouterr().err  # this process has them all
    init = Controller.__init__

    def cold(self, *a, **k):
        init(self, *a, **k)
        self.cold_kernels = 4

    monkeypatch.setattr(Controller, "__init__", cold)
    assert run_cli("run", scenario_file, "--steps", "2", "--out", tmp_path / "cold") == 0
    err = capsys.readouterr().err
    assert "colswarm: compiling 4 kernels of the step loop (the first run here" in err
    assert run_cli("run", scenario_file, "--steps", "2", "--quiet", "--out", tmp_path / "q") == 0
    assert "compiling" not in capsys.readouterr().err


def test_plot_width_sets_every_figure_and_bad_widths_exit_2(tmp_path, capsys):
    from PIL import Image

    from colswarm import Simulation, write_run
    from tests.helpers import small_scenario

    run = write_run(Simulation(small_scenario(run={"steps": 10})).run(progress=False),
                    tmp_path / "run")
    assert main(["plot", str(run), "-o", str(tmp_path / "f"), "--width", "3.5", "--dpi", "20"]) == 0
    pngs = sorted((tmp_path / "f").glob("*.png"))
    assert pngs and all(Image.open(p).size[0] == 70 for p in pngs)
    assert main(["plot", str(run), "-o", str(tmp_path / "g"), "--width", "9"]) == 2
    assert "--width 9" in capsys.readouterr().err
