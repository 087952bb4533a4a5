"""The test markers: every marker a test carries is registered in pyproject.toml
(its [tool.pytest.ini_options] markers), and CI runs every test: the pytest
steps of .ci/run (the README's test command, which selects with pyproject's
addopts, then the others) select, together, a test of any combination of
markers.  Both lists are read from the files, not written here a second time."""

from __future__ import annotations

import ast
import itertools
import re
import shlex
import tomllib

import pytest
from _pytest.mark.expression import Expression

from tests.helpers import ROOT

#: pytest's own marks (not registered in pyproject)
BUILTIN = {"parametrize", "skip", "skipif", "xfail", "usefixtures", "filterwarnings"}
INI = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
REGISTERED = {re.split(r"[:(]", line, maxsplit=1)[0].strip() for line in INI["markers"]}


def used_markers() -> dict[str, set[str]]:
    """{marker: the test files that use it} for every ``pytest.mark.NAME`` in tests/."""
    used: dict[str, set[str]] = {}
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
                    and node.value.attr == "mark" and isinstance(node.value.value, ast.Name)
                    and node.value.value.id == "pytest"):
                used.setdefault(node.attr, set()).add(str(path.relative_to(ROOT)))
    return used


def selection(command: str) -> str | None:
    """The -m expression of the pytest run in a shell command line (pyproject's
    addopts' when the command gives none; the last -m wins, as in pytest), or
    None if the line runs no pytest."""
    words = shlex.split(command, comments=True)
    for i, word in enumerate(words):
        if word == "pytest" and i and words[i - 1] == "-m" or word.endswith("/pytest"):
            args = list(itertools.takewhile(lambda w: w not in {"&&", "||", ";", "|"},
                                            words[i + 1:]))
            break
    else:
        return None
    expr = default_selection()
    for j, arg in enumerate(args):
        if arg == "-m" and j + 1 < len(args):
            expr = args[j + 1]
        elif arg.startswith("-m") and len(arg) > 2:
            expr = arg[2:]
    return expr


def default_selection() -> str:
    addopts = shlex.split(INI.get("addopts", ""))
    expr = ""
    for j, arg in enumerate(addopts):
        if arg == "-m":
            expr = addopts[j + 1]
    return expr


def readme_command() -> str:
    """The README's test command, found as .ci/run finds it."""
    lines = (ROOT / "README.md").read_text().splitlines()
    return lines[lines.index("# install and run the tests") + 1]


def ci_selections() -> list[str]:
    """The -m expressions of .ci/run's pytest steps, in their order."""
    text = (ROOT / ".ci" / "run").read_text().replace("\\\n", " ")
    found = []
    for line in text.splitlines():
        if re.match(r'\s*eval "\$readme_test"', line):
            line = readme_command()
        elif "pytest" not in line or line.lstrip().startswith(("#", "echo", "*")):
            continue
        expr = selection(line)
        if expr is not None:
            found.append(expr)
    return found


def selects(expr: str, marks: set[str]) -> bool:
    return not expr.strip() or Expression.compile(expr).evaluate(
        lambda name, **kwargs: name in marks)


def test_every_marker_used_is_registered():
    used = used_markers()
    unknown = {name: sorted(files) for name, files in used.items()
               if name not in REGISTERED | BUILTIN}
    assert not unknown, f"markers not in pyproject.toml's list: {unknown}"
    # this file's reading finds the marks tests carry (a reading that found none
    # would make the check above pass on anything)
    assert {"slow", "parametrize"} <= set(used)


def test_the_default_is_the_readme_command_and_deselects_the_heavy_kinds():
    assert selection(readme_command()) == default_selection()
    assert not selects(default_selection(), {"slow"})
    assert selects(default_selection(), set())  # plain unit tests run by default


def test_ci_names_only_registered_markers():
    for expr in ci_selections():
        names = set(re.findall(r"[A-Za-z_]\w*", expr)) - {"and", "or", "not"}
        assert names <= REGISTERED, f".ci/run selects unregistered markers: {expr!r}"


@pytest.mark.parametrize("n", range(len(REGISTERED) + 1))
def test_ci_runs_every_test(n):
    """A test carrying any n of the registered markers (n = 0: none) is run by
    some pytest step of .ci/run."""
    steps = ci_selections()
    assert len(steps) >= 2, steps  # the README's command and the deselected rest
    missed = [set(marks) for marks in itertools.combinations(sorted(REGISTERED), n)
              if not any(selects(expr, set(marks)) for expr in steps)]
    assert not missed, f"tests marked {missed} run in no step of .ci/run ({steps})"
