"""Printed tables (colswarm.tables.mean_std, latex_table; table2.tex): the
digits a reader sees, written out here by hand."""

from __future__ import annotations

import pytest

from colswarm.tables import latex_escape, latex_table, mean_std


@pytest.mark.parametrize("mean, std, text", [
    (169.9, 1.087, "169.9 ± 1.1"),       # the "169.9 +- 1.087 (3)"
    (0.0, 0.0, "0 ± 0"),
    (2.5, None, "2.5"),
    (0.01234, 0.00411, "0.0123 ± 0.0041"),
    (1234.5, 250.0, "1230 ± 250"),
    (-0.6789, 0.05, "-0.679 ± 0.050"),
    (3.21e-6, 1.5e-6, "(3.2 ± 1.5)e-06"),
    (4.0e7, 3.3e6, "(4.00 ± 0.33)e+07"),
])
def test_mean_and_spread_share_their_last_digit(mean, std, text):
    assert mean_std(mean, std) == text


def test_latex_cells_are_escaped_and_aligned():
    assert latex_escape("a_b & 50% ± #1") == r"a\_b \& 50\% $\pm$ \#1"
    tex = latex_table(["x", "y_1", "z"], [["r_1", "1 ± 2", "3"]], "cap_tion", "tab:t")
    lines = tex.splitlines()
    assert lines[:4] == [r"\begin{table}", r"\centering", r"\caption{cap\_tion}", r"\label{tab:t}"]
    assert r"\begin{tabular}{lrr}" in lines and r"x & y\_1 & z \\" in lines
    assert r"r\_1 & 1 $\pm$ 2 & 3 \\" in lines and lines[-1] == r"\end{table}"


def test_table2_tex_holds_each_cell_beside_the_papers():
    from colswarm.experiments.table2 import COLUMNS, PAPER, latex
    from colswarm.patterns import PATTERNS

    cols = [c for c, _, _ in COLUMNS]
    by = {(p, c): {"value": 1.23456 + i} for p in PATTERNS for i, c in enumerate(cols)}
    tex = latex(by, 1500, 5)
    assert "every 5th step analysed" in tex and r"\toprule" in tex
    row_a = next(line for line in tex.splitlines() if line.startswith("(a)"))
    assert row_a.startswith(f"(a) {PATTERNS['a'].name} & 1.23 / {PAPER['a'][0]:g} & 2.23 / ")
    assert row_a.count("&") == len(cols)
