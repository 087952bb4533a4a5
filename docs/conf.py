"""Sphinx configuration of colswarm's documentation.

Why Sphinx: numpydoc docstrings are the house style of colswarm's Python API,
and Sphinx reads them (autodoc + numpydoc) into the API reference; a small
extension of our own (``_ext/colswarm_docs.py``) generates the command-line
reference from ``colswarm.cli.build_parser()`` and the scenario schema from
``colswarm.config.schema_markdown()`` at build time, so neither is written by
hand.  The pages are Markdown (MyST), with the equations in LaTeX.

Build (offline: no intersphinx, no remote images):

    pip install -e '.[docs]'
    sphinx-build -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import sys
from pathlib import Path

from sphinx.application import Sphinx

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "colswarm"
author = "the colswarm authors"
copyright = "the colswarm authors (MIT licence)"
try:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    release = _version("colswarm")
except PackageNotFoundError:  # not installed: the build then fails at autodoc anyway
    release = "unknown"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "colswarm_docs",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "README.md"]

# MyST: $...$ and $$...$$ (with equation labels), amsmath environments,
# ::: fences, heading anchors for [text](#anchor) links within a page
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# numpydoc renders the docstrings' sections; members are listed by autodoc
# (:members:), not by numpydoc's autosummary tables
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc Parameters sections give the types

# MathJax is loaded by the browser when a page is read, not at build time;
# the build itself fetches nothing
# "--set" and 'detect' in the generated CLI reference stay as the code writes them
smartquotes = False

html_theme = "furo"
html_title = f"colswarm {release}"
html_show_sourcelink = False

# Module docstrings (and a few prose class docstrings) are plain text, not
# reStructuredText: |p_i - p_j| would be a substitution, indented formulas a
# block quote.  They are shown as written, as a literal block; the numpydoc
# docstrings of functions, classes and methods are rendered as numpydoc.
PLAIN_TEXT = {"colswarm.stability.SpectrumSolver"}
# the laws' functions: each docstring is its formula, written as plain text
PLAIN_PREFIXES = ("colswarm.laws.weights.", "colswarm.laws.potentials.",
                  "colswarm.scene.motion.", "colswarm.scene.forest.")

# Docstrings whose prose uses a character reStructuredText reads as markup
# (|lambda| is a substitution, *_no_obstacles an unclosed emphasis): that
# character is escaped there (outside ``literals`` and examples), so the text
# shows as written.
ESCAPE = {
    "colswarm.simulate.Simulation.run": "|",
    "colswarm.config.Scenario.coord_limit": "|",
    "colswarm.experiments.sweep.Sweep.twins": "*",
}


def _escape(line: str, chars: str) -> str:
    if line.lstrip().startswith((">>>", "...")):
        return line
    parts = line.split("``")
    for i in range(0, len(parts), 2):  # the even parts are outside ``literals``
        for c in chars:
            parts[i] = parts[i].replace(c, "\\" + c)
    return "``".join(parts)


def _plain_text(app: Sphinx, what: str, name: str, obj: object, options: object,
                lines: list[str]) -> None:
    if name in ESCAPE:
        lines[:] = [_escape(line, ESCAPE[name]) for line in lines]
        return
    plain = what == "module" or name in PLAIN_TEXT or name.startswith(PLAIN_PREFIXES)
    if not plain or not any(line.strip() for line in lines):
        return
    # numpydoc ends what it processed with a comment (".." + "!! processed by
    # numpydoc !!"): keep it out of the literal block
    cut = next((i for i, line in enumerate(lines) if "processed by numpydoc" in line), len(lines))
    if cut > 0 and lines[cut - 1].strip() == "..":
        cut -= 1
    text, tail = lines[:cut], lines[cut:]
    lines[:] = ["::", ""] + ["    " + line for line in text] + [""] + tail


def setup(app: Sphinx) -> None:
    # after numpydoc (priority 500), so that numpydoc sees the docstring as written
    app.connect("autodoc-process-docstring", _plain_text, priority=600)
