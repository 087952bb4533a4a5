"""Named records: RunResult.metrics / stability by column name, column()'s
error, to_dataframe (optional pandas), load_run giving back the same result;
the penetration warning; the doctests of the public modules."""

from __future__ import annotations

import doctest
import importlib
import pickle
from pathlib import Path

import numpy as np
import pytest

from colswarm import RunResult, Table, load_run, write_run
from colswarm.cli import main
from colswarm.metrics import COLUMNS
from colswarm.simulate import Simulation
from colswarm.stability import STABILITY_COLUMNS
from tests.helpers import HAVE_PANDAS, needs_pandas, small_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run() -> RunResult:
    sc = small_scenario(run={"steps": 30, "record_every": 3})
    return Simulation(sc, pattern="a").run(stability_every=5)


def test_records_by_name_and_as_before(run):
    m = run.metrics
    assert isinstance(m, Table) and m.columns == COLUMNS
    assert isinstance(run.stability, Table) and run.stability.columns == STABILITY_COLUMNS
    i = COLUMNS.index("Vg")
    np.testing.assert_array_equal(m["Vg"], m[:, i])  # the old positional access still works
    np.testing.assert_array_equal(run.column("Vg"), m[:, i])
    assert run.column("spectral_radius").tolist() == run.stability[:, 1].tolist()
    assert len(m) == 31 and [row[0] for row in m][:3] == [0.0, 1.0, 2.0]
    # a column, arithmetic and reductions are plain arrays, not tables
    assert type(m["Vg"]) is np.ndarray and type(m[:, 1]) is np.ndarray
    assert type(m * 2) is np.ndarray and isinstance(m.max(), float)
    assert m[:5].columns == COLUMNS and m[["step", "Vg"]].columns == ("step", "Vg")
    back = pickle.loads(pickle.dumps(m))  # Dask ships results between processes
    assert isinstance(back, Table) and back.columns == COLUMNS and np.array_equal(back, m)


def test_a_wrong_name_lists_the_valid_ones(run):
    with pytest.raises(KeyError) as e:
        run.column("vg")
    msg = str(e.value)
    assert "no column 'vg'" in msg and "Vg" in msg and "spectral_radius" in msg
    with pytest.raises(KeyError, match="the columns are: step, spectral_radius"):
        run.stability["rho"]


def test_to_dataframe(run):
    pd = pytest.importorskip("pandas")
    df = run.to_dataframe()
    assert isinstance(df, pd.DataFrame) and df.index.name == "step"
    assert list(df.columns) == list(COLUMNS[1:]) and len(df) == 31
    assert df["contacts_robot_obstacle"].dtype == np.int64
    np.testing.assert_array_equal(df["Vg"].to_numpy(), run.column("Vg"))
    st = run.to_dataframe("stability")
    assert st.index.tolist() == [0, 5, 10, 15, 20, 25, 30]
    assert st["iterations"].dtype == np.int64
    with pytest.raises(ValueError, match="'metrics' or 'stability'"):
        run.to_dataframe("spectrum")


def test_to_dataframe_without_pandas_says_how_to_install(run, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(ImportError, match=r"pip install 'colswarm\[data\]'"):
        run.to_dataframe()


def test_load_run_gives_the_same_result(run, tmp_path):
    back = load_run(write_run(run, tmp_path / "r"))
    assert isinstance(back, RunResult)
    assert np.array_equal(back.metrics, run.metrics) and back.metrics.columns == COLUMNS
    assert np.array_equal(back.stability, run.stability)
    assert np.array_equal(back.positions, run.positions)
    assert np.array_equal(back.frame_steps, run.frame_steps)
    assert back.scenario == run.scenario and back.laws == run.laws
    assert (back.status, back.steps_done, back.record_every, back.stability_every) == \
        (run.status, run.steps_done, run.record_every, run.stability_every)
    assert back.manifest is not None and back.manifest["versions"]["numba"]


def test_run_summary_warns_of_robots_inside_obstacles(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        "[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n[target]\nxg = 60.0\n"
        "[control]\npattern = 'e'\n"
        "[[obstacles]]\nx = 6.0\ny = 0.4\nradius = 1.0\nko = 10.0\nsigma_o = 1.5\n"
        "[run]\nsteps = 150\nrecord_every = 3\n")
    assert main(["run", str(path), "--out", str(tmp_path / "r"), "--no-checkpoint"]) == 0
    lines = capsys.readouterr().out.splitlines()
    warning = [ln for ln in lines if ln.startswith("WARNING")]
    pen = load_run(tmp_path / "r").penetration()
    assert pen.depth > 0.5 and pen.centres_inside > 0
    assert warning == [pen.warning()]
    assert f"deepest penetration {pen.depth:.3g}" in warning[0]
    assert f"at step {pen.depth_step}" in warning[0]
    assert f"{pen.centres_inside} robot centres inside an obstacle" in warning[0]
    # with a strong obstacle the same run keeps out of it, and says nothing
    path.write_text(path.read_text().replace("ko = 10.0", "ko = 450.0").replace("'e'", "'a'"))
    assert main(["run", str(path), "--out", str(tmp_path / "r2"), "--no-checkpoint"]) == 0
    assert "WARNING" not in capsys.readouterr().out


@pytest.mark.parametrize("module", ["colswarm.tables", "colswarm.metrics", "colswarm.simulate",
                                    "colswarm.records", "colswarm.viz.plots", "colswarm.config",
                                    "colswarm.expr"])
def test_docstring_examples(module, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples read scenarios/
    mod = importlib.import_module(module)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for t in doctest.DocTestFinder().find(mod):
        if HAVE_PANDAS or not needs_pandas(t.docstring or ""):  # pandas is optional
            runner.run(t, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 and result.failed == 0, "".join(report)


def guide_pages_with_examples():
    """The user guide's pages that hold Python examples (a line starting ``>>>``)."""
    return sorted(p for p in (ROOT / "docs" / "guide").glob("*.md")
                  if any(ln.startswith(">>> ") for ln in p.read_text().splitlines()))


def test_guide_pages_with_examples_include_the_python_api_page():
    assert "python-api.md" in {p.name for p in guide_pages_with_examples()}


@pytest.mark.parametrize("page", guide_pages_with_examples(), ids=lambda p: p.name)
def test_guide_examples(page, monkeypatch):
    """The user guide's Python examples (docs/guide/python-api.md and any other
    page with ``>>>`` lines), run as doctests from the repository root."""
    monkeypatch.chdir(ROOT)
    result = doctest.testfile(str(page), module_relative=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted >= (10 if page.name == "python-api.md" else 1)
