"""The public Python API is documented: every name of ``colswarm.__all__``, the
public methods and properties of those classes (and of the types they hand
out: Pattern, Laws, Penetration), and the entry points the README names
(plots, sweeps, tuning, Table 2, the report, ``expr.number``) has a numpydoc docstring --
a one-line summary, a Parameters section naming every parameter of its
signature, Returns (or Yields) where it returns something, and an Examples
section -- and its examples pass as doctests.

The list is built from ``colswarm.__all__`` and the classes' own members, so a
public function added to ``__all__`` (or a method added to one of these
classes) without such a docstring fails ``test_documented``.
"""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import inspect
import re
import tempfile
from collections.abc import Iterator
from typing import Any

import pytest

import colswarm
from tests.helpers import HAVE_PANDAS, ROOT, needs_pandas

#: the entry points the README's "Python API" section names, beside colswarm.__all__
ENTRY_POINTS = [
    "colswarm.viz.plots.plot_runs", "colswarm.viz.plots.figures", "colswarm.viz.plots.PlotOptions",
    "colswarm.experiments.sweep.load_sweep", "colswarm.experiments.sweep.run_sweep", "colswarm.experiments.sweep.Sweep",
    "colswarm.experiments.sweep.SweepCase",
    "colswarm.experiments.tune.load_study", "colswarm.experiments.tune.run_tune", "colswarm.experiments.tune.Study",
    "colswarm.expr.number", "colswarm.experiments.table2.run_table2", "colswarm.experiments.reproduce.reproduce",
    # the types that public results hold: PATTERNS's values, RunResult.laws,
    # RunResult.penetration(), RunResult.contacts
    "colswarm.patterns.Pattern", "colswarm.patterns.Laws", "colswarm.metrics.Penetration",
    "colswarm.metrics.ContactReport", "colswarm.metrics.ContactRow",
]
SECTIONS = ("Parameters", "Returns", "Yields", "Raises", "Warns", "Attributes", "Examples",
            "Notes", "See Also", "Other Parameters", "References")


def _resolve(dotted: str) -> Any:
    module, name = dotted.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def _members(cls: type) -> Iterator[tuple[str, Any]]:
    """The public methods and properties a class defines itself (not those it
    inherits from ndarray, Exception or object; not dataclass fields)."""
    for name, attr in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(attr, (staticmethod, classmethod)):
            yield name, attr.__func__
        elif isinstance(attr, property) or inspect.isfunction(attr):
            yield name, attr


def public_objects() -> dict[str, Any]:
    """{dotted name: object} of everything that must be documented."""
    top = [(f"colswarm.{n}", getattr(colswarm, n)) for n in colswarm.__all__]
    out: dict[str, Any] = {}
    for name, obj in top + [(d, _resolve(d)) for d in ENTRY_POINTS]:
        if not (inspect.isclass(obj) or callable(obj)):
            continue  # data (PATTERNS): its values' type is listed (Pattern)
        out[name] = obj
        if inspect.isclass(obj):
            for m, attr in _members(obj):
                out[f"{name}.{m}"] = attr
    return out


PUBLIC = public_objects()


def sections(doc: str) -> dict[str, list[str]]:
    """A cleaned docstring's numpydoc sections: {header: its lines}; the text
    before the first header is under "" (a header is a known name underlined
    by dashes of its length)."""
    lines = doc.splitlines()
    out: dict[str, list[str]] = {"": []}
    current = ""
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() in SECTIONS and re.fullmatch(r"-{3,}", nxt.strip()) \
                and len(nxt.strip()) == len(line.strip()):
            current = line.strip()
            out[current] = []
            i += 2
            continue
        out[current].append(line)
        i += 1
    return out


def documented_names(lines: list[str]) -> set[str]:
    """The names a Parameters/Attributes section documents: its unindented
    ``name : type`` (or ``a, b : type``, or a bare ``name``) lines."""
    names: set[str] = set()
    for line in lines:
        if not line.strip() or line[0].isspace():
            continue
        head = line.split(" : ", 1)[0]
        names.update(n.strip().lstrip("*") for n in head.split(","))
    return names


def _own_doc(obj: Any) -> str | None:
    doc = vars(obj).get("__doc__") if inspect.isclass(obj) else obj.__doc__
    return inspect.cleandoc(doc) if doc else None


def _signature(obj: Any) -> inspect.Signature | None:
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return None  # an exception takes its message
    try:
        return inspect.signature(obj)
    except (TypeError, ValueError):
        return None


def problems(obj: Any, name: str) -> list[str]:
    """What the docstring of ``obj`` lacks, as messages (empty: documented)."""
    doc = _own_doc(obj)
    if not doc:
        return [f"{name}: no docstring"]
    if inspect.isclass(obj) and doc.startswith(obj.__name__ + "("):
        return [f"{name}: only the signature dataclass writes as its docstring"]
    out = []
    secs = sections(doc)
    intro = secs[""]
    if not intro or not intro[0].strip():
        out.append(f"{name}: no summary line")
    elif len(intro) > 1 and intro[1].strip():
        out.append(f"{name}: the summary is more than one line")
    elif not intro[0].rstrip().endswith("."):
        out.append(f"{name}: the summary line does not end with a full stop")
    fn = obj.fget if isinstance(obj, property) else obj
    sig = None if isinstance(obj, property) else _signature(fn)
    if sig is not None:
        params = [p for p, v in sig.parameters.items() if p not in ("self", "cls")
                  and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD)]
        if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
            listed = documented_names(secs.get("Parameters", []) + secs.get("Attributes", []))
        else:
            listed = documented_names(secs.get("Parameters", []))
        missing = [p for p in params if p not in listed]
        if missing:
            out.append(f"{name}: Parameters does not document {', '.join(missing)}")
        stale = sorted(listed - set(sig.parameters)) if not dataclasses.is_dataclass(obj) else []
        if stale:
            out.append(f"{name}: Parameters documents {', '.join(stale)}, not parameters of it")
        returns = sig.return_annotation not in (None, "None", inspect.Signature.empty)
        if returns and not inspect.isclass(obj) and not (secs.get("Returns")
                                                         or secs.get("Yields")):
            out.append(f"{name}: returns {sig.return_annotation} but has no Returns section")
    if not any(line.lstrip().startswith(">>> ") for line in secs.get("Examples", [])):
        out.append(f"{name}: no Examples section with an example")
    return out


def test_the_list_covers_the_api():
    """The names the README's Python API section promises are on the list."""
    for name in ("colswarm.Simulation.run", "colswarm.Simulation.step",
                 "colswarm.Simulation.steps", "colswarm.Simulation.state",
                 "colswarm.Simulation.set", "colswarm.Simulation.result",
                 "colswarm.RunResult.column", "colswarm.RunResult.to_dataframe",
                 "colswarm.Scenario.with_overrides", "colswarm.Scenario.resized",
                 "colswarm.Table.to_dataframe", "colswarm.load_run", "colswarm.write_run",
                 "colswarm.load_scenario", "colswarm.viz.plots.plot_runs",
                 "colswarm.experiments.sweep.run_sweep", "colswarm.experiments.sweep.load_sweep",
                 "colswarm.experiments.tune.run_tune", "colswarm.Diverged"):
        assert name in PUBLIC
    assert len(PUBLIC) > 60


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_documented(name):
    assert problems(PUBLIC[name], name) == []


def test_the_check_finds_what_is_missing():
    """The checker itself: an undocumented function, a stale Parameters section,
    a missing Returns or Examples section are each reported."""

    def bare(x: int) -> int:
        return x

    def no_stop(x: int) -> None:
        """Do nothing

        Parameters
        ----------
        x : int

        Examples
        --------
        >>> no_stop(1)
        """

    def stale(x: int, y: int) -> int:
        """Add.

        Parameters
        ----------
        x : int
            A number.
        z : int
            Renamed to y long ago.

        Returns
        -------
        int

        Examples
        --------
        >>> 1
        1
        """
        return x + y

    def no_returns(x: int) -> int:
        """Add.
        Two lines of summary.

        Parameters
        ----------
        x : int

        Examples
        --------
        Nothing to run.
        """
        return x

    @dataclasses.dataclass
    class Auto:
        a: int

    assert problems(bare, "bare") == ["bare: no docstring"]
    assert problems(no_stop, "n") == ["n: the summary line does not end with a full stop"]
    assert problems(stale, "stale") == ["stale: Parameters does not document y",
                                        "stale: Parameters documents z, not parameters of it"]
    assert problems(no_returns, "r") == [
        "r: the summary is more than one line",
        "r: returns int but has no Returns section",
        "r: no Examples section with an example"]
    assert problems(Auto, "Auto") == ["Auto: only the signature dataclass writes as its docstring"]
    assert documented_names(["a, b : float", "    a description : not a name", "c"]) == {
        "a", "b", "c"}


def run_examples(obj: Any, name: str) -> tuple[doctest.TestResults, str]:
    """Run the examples of ``obj``'s own docstring as a doctest with empty
    globals (so each must import what it uses); (results, the failure report)."""
    module = inspect.getmodule(obj.fget if isinstance(obj, property) else obj)
    finder = doctest.DocTestFinder(recurse=False)
    tests = [t for t in finder.find(obj, name, module=module, globs={}) if t.examples]
    report: list[str] = []
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t, out=report.append)
    return runner.summarize(verbose=False), "".join(report)


#: the examples that start a Dask cluster (marked dask: CI runs them after the default suite)
DASK_EXAMPLES = {"colswarm.experiments.sweep.run_sweep", "colswarm.experiments.tune.run_tune"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.dask) if n in DASK_EXAMPLES
                                  else n for n in sorted(PUBLIC)])
def test_examples_pass(name, monkeypatch, tmp_path):
    """The examples of ``name``'s docstring pass, each on its own (importing
    what it uses, as a reader copying it would), from the repository root
    (they read scenarios/) and writing only into temporary folders (here
    made under pytest's tmp_path, so they are cleaned up)."""
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    if not HAVE_PANDAS and needs_pandas(inspect.getdoc(PUBLIC[name]) or ""):
        pytest.skip("the example needs pandas (pip install 'colswarm[data]')")
    before = _tree()
    result, report = run_examples(PUBLIC[name], name)
    assert result.attempted > 0, f"{name}: no examples"
    assert result.failed == 0, report
    assert _tree() == before  # nothing written into the repository


def test_the_dask_examples_are_public_names():
    """DASK_EXAMPLES names examples that exist (a renamed one would lose its mark)."""
    assert DASK_EXAMPLES <= set(PUBLIC)


def test_a_wrong_example_fails():
    """The runner itself: a wrong expected output, and an example that uses a
    name it did not import, are failures."""

    def wrong() -> None:
        """Nothing.

        Examples
        --------
        >>> 1 + 1
        3
        >>> load_scenario  # not imported here
        <function load_scenario at ...>
        """

    result, report = run_examples(wrong, "wrong")
    assert (result.attempted, result.failed) == (2, 2)
    assert "Expected:\n    3\nGot:\n    2" in report and "NameError" in report


def _tree() -> set[str]:
    """The files and folders at the repository's top and in scenarios/."""
    return {str(p.relative_to(ROOT)) for d in (ROOT, ROOT / "scenarios") for p in d.iterdir()}


def test_package_example(monkeypatch):
    """The example of ``colswarm``'s own docstring (``help(colswarm)``)."""
    monkeypatch.chdir(ROOT)
    result = doctest.testmod(colswarm, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 3 and result.failed == 0
