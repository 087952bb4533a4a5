"""The package's layering, read from its source (ast): the import graph has no
cycle, each layer imports only the layers below it, and no function outside
the compiled kernels is longer than 80 lines of code."""

import ast
from functools import cache
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "colswarm"

#: the deprecated aliases of moved modules (colswarm._moved): not part of the graph
ALIASES = {"formation", "shapes", "render", "viewer", "plots", "parallel", "reproduce",
           "table2", "sweep", "compare", "tune"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                lines.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return lines


def imports_of(path: Path, known: set[str]) -> set[str]:
    """The colswarm modules ``path`` imports, at its top or inside functions
    (imports under ``if TYPE_CHECKING`` left out: they never run)."""
    tree = ast.parse(path.read_text())
    skip = _type_checking_lines(tree)
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = [f"{target}.{a.name}" for a in node.names]
            found.update(s for s in subs if s in known)
            if not any(s in known for s in subs):
                found.add(target)
    return {f for f in found if f in known and f != name}


@cache
def graph() -> dict[str, frozenset[str]]:
    paths = [p for p in SRC.rglob("*.py")
             if not (p.parent == SRC and (p.stem in ALIASES or p.stem == "_moved"))]
    known = {module_name(p) for p in paths}
    return {module_name(p): frozenset(imports_of(p, known)) for p in paths}


def cycles(g: dict[str, set[str]] | dict[str, frozenset[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_cycles() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle() -> None:
    assert cycles(graph()) == []


#: what each layer may import (besides itself): lower layers only
LAYERS = {
    "colswarm.laws": {"colswarm.laws"},
    "colswarm.scene": {"colswarm.scene", "colswarm.expr"},
    "colswarm.kernels": {"colswarm.kernels", "colswarm.laws"},
}


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_layers_import_only_what_is_below_them(layer: str) -> None:
    g = graph()
    wrong = {m: sorted(t for t in ts if not any(t == a or t.startswith(a + ".")
                                                for a in LAYERS[layer]))
             for m, ts in g.items() if m == layer or m.startswith(layer + ".")}
    assert {m: ts for m, ts in wrong.items() if ts} == {}


def code_lines(node: ast.AST, lines: list[str]) -> int:
    """Lines of code in a function: not blank, not a comment, not a docstring."""
    docs: set[int] = set()
    for sub in ast.walk(node):
        body = getattr(sub, "body", None)
        if (isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            docs.update(range(body[0].lineno, (body[0].end_lineno or 0) + 1))
    return sum(1 for i in range(node.lineno, (node.end_lineno or node.lineno) + 1)  # type: ignore[attr-defined]
               if i not in docs and lines[i - 1].strip()
               and not lines[i - 1].strip().startswith("#"))


def test_code_lines_counts_code_only() -> None:
    src = 'def f():\n    """doc\n    more"""\n    # comment\n\n    x = 1\n    return x\n'
    assert code_lines(ast.parse(src).body[0], src.splitlines()) == 3


def test_no_long_function_outside_the_kernels() -> None:
    long = []
    for path in SRC.rglob("*.py"):
        if "kernels" in path.parts:
            continue  # the compiled loops stay whole (one pass over the robots each)
        text = path.read_text()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = code_lines(node, text.splitlines())
                if n > 80:
                    long.append(f"{module_name(path)}.{node.name}: {n}")
    assert sorted(long) == []
