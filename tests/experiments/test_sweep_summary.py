"""What a sweep reports: each case's end formation error relative to the same
case without obstacles (one no-obstacle twin per distinct configuration),
OUT/summary.md ranking the cases by a chosen metric with a plot over the axes,
and `colswarm plot` of case folders labelled by their swept values."""

from __future__ import annotations

import csv
import json

import pytest

from colswarm.cli import main
from colswarm.experiments.sweep import load_sweep, ranked, run_sweep
from colswarm.records import load_run
from colswarm.viz.plots import run_labels
from tests.experiments.test_sweep import write

SWEEP = """
name = "twins"
base = "base.toml"
patterns = ["a", "e"]
[axes]
"obstacles.0.ko" = [300.0, 600.0]
"control.eps" = [0.05, 0.1]
"""


def _rows(out):
    with open(out / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_one_twin_per_distinct_configuration_without_obstacles(tmp_path):
    s = load_sweep(write(tmp_path, SWEEP))
    assert len(s.cases) == 8 and len(s.twins) == 4  # ko does not matter without obstacles
    assert all(t.scenario["obstacles"] == [] for t in s.twins)
    by_id = {t.id: t for t in s.twins}
    for c in s.cases:
        t = by_id[c.twin]
        assert {**c.scenario, "obstacles": []} == t.scenario
    # a case that has no obstacles is its own reference
    s = load_sweep(write(tmp_path, 'base = "base.toml"\n[overrides]\n"obstacles" = []\n'
                        '[axes]\n"control.eps" = [0.05, 0.1]\n'))
    assert s.twins == () and all(c.twin == "" for c in s.cases)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sw")
    path = write(tmp, SWEEP, steps=40)
    out = tmp / "out"
    s = run_sweep(path, out, workers=1, scheduler=None, progress=False)
    return path, out, s


@pytest.mark.dask
def test_results_relative_to_the_twin(swept):
    path, out, s = swept
    assert s["twins"] == 4 and s["twins_ran"] == 4 and not s["failed"]
    sweep = load_sweep(path)
    twin_of = {c.id: c.twin for c in sweep.cases}
    rows = _rows(out)
    assert len(rows) == 8
    for r in rows:
        twin = json.loads((out / "twins" / twin_of[r["case"]] / "manifest.json").read_text())
        assert twin["scenario"]["obstacles"] == []
        with open(out / "twins" / twin_of[r["case"]] / "metrics.csv", newline="") as fh:
            ref = float(list(csv.DictReader(fh))[-1]["formation_error_mean"])
        assert float(r["formation_error_mean_end_no_obstacles"]) == ref
        assert float(r["formation_error_mean_end_excess"]) == pytest.approx(
            float(r["formation_error_mean_end"]) - ref, abs=1e-15)
    # the obstacle makes a difference here, so excess is not the raw error
    assert any(abs(float(r["formation_error_mean_end_excess"])
                   - float(r["formation_error_mean_end"])) > 1e-6 for r in rows)


@pytest.mark.dask
def test_summary_ranks_by_the_metric_with_a_plot(swept):
    _, out, s = swept
    assert s["rank"] == "formation_error_mean_end_excess"
    text = (out / "summary.md").read_text()
    assert "![summary](summary.png)" in text
    assert (out / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    head = [c.strip() for c in table[0].strip("|").split("|")]
    assert head[:4] == ["rank", "pattern", "obstacles.0.ko", "control.eps"]
    col = head.index("formation_error_mean_end_excess")
    got = [float(line.strip("|").split("|")[col]) for line in table[1:]]
    assert len(got) == 8 and got == sorted(got)
    expect = sorted(float(r["formation_error_mean_end_excess"]) for r in _rows(out))
    assert got == pytest.approx(expect, rel=1e-5)


@pytest.mark.dask
def test_rank_by_another_metric_reuses_every_run(swept, capsys):
    path, out, _ = swept
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--quiet",
                 "--rank", "min_obstacle_clearance"]) == 0
    s = json.loads((out / "sweep.json").read_text())
    assert s["ran"] == 0 and s["twins_ran"] == 0 and s["rank"] == "min_obstacle_clearance"
    text = (out / "summary.md").read_text()
    assert "ranked by `min_obstacle_clearance` (largest first)" in text
    table = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    col = [c.strip() for c in table[0].strip("|").split("|")].index("min_obstacle_clearance")
    got = [float(line.strip("|").split("|")[col]) for line in table[1:]]
    assert got == sorted(got, reverse=True) and len(set(got)) > 1


def test_bad_rank_is_a_one_line_error_that_creates_nothing(tmp_path, capsys):
    path = write(tmp_path, SWEEP)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--rank", "nonsense"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--rank nonsense" in err and "formation_error_mean_end" in err
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--no-twins",
                 "--rank", "formation_error_mean_end_excess"]) == 2
    assert not (tmp_path / "o").exists()


def test_failed_rows_rank_last():
    rows = [{"case": "x", "status": "failed"}, {"case": "y", "status": "complete", "m": 2.0},
            {"case": "z", "status": "complete", "m": -1.0}]
    assert [r["case"] for r in ranked(rows, "m")] == ["z", "y", "x"]


@pytest.mark.dask
def test_plot_labels_sweep_cases_by_their_swept_values(swept):
    _, out, _ = swept
    folders = sorted((out / "cases").iterdir())
    labels = run_labels([load_run(f) for f in folders])
    assert len(set(labels)) == 8
    for f, lab in zip(folders, labels):
        pattern = f.name.split("__")[0]
        ko = "300" if "ko=300.0" in f.name else "600"
        eps = "0.05" if "eps=0.05" in f.name else "0.1"
        assert lab.startswith(f"({pattern})") and f"ko = {ko}" in lab and f"eps = {eps}" in lab


@pytest.mark.dask
def test_sweep_without_obstacles_ranks_by_the_plain_error(tmp_path):
    path = write(tmp_path, 'base = "base.toml"\n[overrides]\n"obstacles" = []\n'
                 '[axes]\n"control.eps" = [0.05, 0.1]\n', steps=20)
    s = run_sweep(path, tmp_path / "out", workers=1, scheduler=None, progress=False)
    assert s["twins"] == 0 and s["rank"] == "formation_error_mean_end"
    rows = _rows(tmp_path / "out")
    # its own reference: the excess is exactly 0
    assert all(float(r["formation_error_mean_end_excess"]) == 0.0 for r in rows)
