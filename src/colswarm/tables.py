"""Named columns for the per-step records of a run (``RunResult.metrics`` and
``RunResult.stability``).

A ``Table`` is a 2-D float64 numpy array, rows by step, whose columns also have
names: ``t["Vg"]`` is a column, ``t.columns`` the names in order.  Everything
that worked on the plain array still works (``t[:, 3]``, ``len(t)``, iterating
over rows, ``np.array_equal``); arithmetic and reductions give plain arrays.

    >>> import numpy as np
    >>> t = Table(np.array([[0.0, 1.5], [1.0, 2.5]]), ("step", "Vg"))
    >>> t["Vg"]
    array([1.5, 2.5])
    >>> t.columns
    ('step', 'Vg')
    >>> t[:, 0].tolist(), len(t)
    ([0.0, 1.0], 2)
    >>> t["vg"]
    Traceback (most recent call last):
    ...
    KeyError: "no column 'vg'; the columns are: step, Vg"
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from typing import Any, Self

import numpy as np

PANDAS_MISSING = ("to_dataframe needs pandas, an optional extra of colswarm: "
                  "pip install 'colswarm[data]' (or pip install pandas)")


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ImportError(PANDAS_MISSING) from None
    return pandas


class Table(np.ndarray):
    """A (rows, len(columns)) float64 array whose columns have names.

    Parameters
    ----------
    data : array_like, shape (rows, len(columns))
        The values; a (0,) or empty input gives a table with no rows.
    columns : sequence of str
        The column names, in order (e.g. ``colswarm.metrics.COLUMNS``).

    Raises
    ------
    ValueError
        If ``data`` is not (rows, len(columns)).

    Examples
    --------
    >>> from colswarm import Table
    >>> t = Table([[0, 2.0], [1, 3.0]], ["step", "x"])
    >>> t["x"].tolist(), "x" in t.columns, t.names(), t.shape
    ([2.0, 3.0], True, ('step', 'x'), (2, 2))
    >>> t[["x"]].columns, t[1].tolist(), float(t.sum())   # plain arrays from slices and sums
    (('x',), [1.0, 3.0], 6.0)
    """

    columns: tuple[str, ...]

    def __new__(cls, data: Any, columns: Sequence[str]) -> Self:
        cols = tuple(str(c) for c in columns)
        arr = np.asarray(data, dtype=np.float64)
        if arr.size == 0:
            arr = arr.reshape(0, len(cols))
        if arr.ndim != 2 or arr.shape[1] != len(cols):
            raise ValueError(f"a table of {len(cols)} columns needs shape (rows, {len(cols)}), "
                             f"not {arr.shape}")
        obj = arr.view(cls)
        obj.columns = cols
        return obj

    def __array_finalize__(self, obj: Any) -> None:
        self.columns = getattr(obj, "columns", ())

    def __array_wrap__(self, arr: Any, context: Any = None, return_scalar: bool = False) -> Any:
        # arithmetic and reductions give plain arrays (or scalars): their
        # columns need not be the table's
        out = np.asarray(arr).view(np.ndarray)
        return out[()] if return_scalar else out

    def __reduce__(self) -> Any:
        return (Table, (np.asarray(self).view(np.ndarray).copy(), self.columns))

    def names(self) -> tuple[str, ...]:
        """The column names, in order (the same as ``columns``).

        Returns
        -------
        tuple of str

        Examples
        --------
        >>> from colswarm import Table
        >>> Table([[0.0, 1.0]], ["step", "Vg"]).names()
        ('step', 'Vg')
        """
        return self.columns

    def index(self, name: str) -> int:
        """The position of column ``name``.

        Parameters
        ----------
        name : str
            A column name.

        Returns
        -------
        int
            Its index, 0-based (``t[:, t.index(name)]`` is the column).

        Raises
        ------
        KeyError
            Listing the valid names, if ``name`` is none of them.

        Examples
        --------
        >>> from colswarm import Table
        >>> t = Table([[0.0, 1.0]], ["step", "Vg"])
        >>> t.index("Vg")
        1
        >>> t.index("vg")
        Traceback (most recent call last):
        ...
        KeyError: "no column 'vg'; the columns are: step, Vg"
        """
        try:
            return self.columns.index(name)
        except ValueError:
            raise KeyError(f"no column {name!r}; the columns are: "
                           + ", ".join(self.columns)) from None

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return np.asarray(self).view(np.ndarray)[:, self.index(key)]
        if isinstance(key, list) and key and all(isinstance(k, str) for k in key):
            return Table(np.asarray(self)[:, [self.index(k) for k in key]], key)
        out = super().__getitem__(key)
        if isinstance(out, Table) and (out.ndim != 2 or out.shape[1] != len(self.columns)):
            return out.view(np.ndarray)  # a column or a cell: its name no longer applies
        return out

    def as_dict(self) -> dict[str, np.ndarray]:
        """The columns as {name: (rows,) array}, in order.

        Returns
        -------
        dict of str to ndarray, shape (rows,)
            Views of the columns (plain float64 arrays).

        Examples
        --------
        >>> from colswarm import Table
        >>> d = Table([[0.0, 1.5], [1.0, 2.5]], ["step", "Vg"]).as_dict()
        >>> list(d), d["Vg"].tolist()
        (['step', 'Vg'], [1.5, 2.5])
        """
        plain = np.asarray(self).view(np.ndarray)
        return {c: plain[:, i] for i, c in enumerate(self.columns)}

    def items(self) -> Iterator[tuple[str, np.ndarray]]:
        """(name, column) pairs, in order.

        Returns
        -------
        iterator of (str, ndarray of shape (rows,))

        Examples
        --------
        >>> from colswarm import Table
        >>> [(n, c.tolist()) for n, c in Table([[0.0, 1.5]], ["step", "Vg"]).items()]
        [('step', [0.0]), ('Vg', [1.5])]
        """
        return iter(self.as_dict().items())

    def to_dataframe(self, index: str | None = "step") -> Any:
        """The table as a pandas DataFrame (pandas: the optional extra ``colswarm[data]``).

        Parameters
        ----------
        index : str or None
            The column to use as the index (default ``step``, as an integer
            index); None for a plain range index.

        Returns
        -------
        pandas.DataFrame
            (rows, len(columns)), or one column fewer with the index.

        Raises
        ------
        ImportError
            Without pandas, saying how to install it.

        Examples
        --------
        >>> from colswarm import Table
        >>> t = Table([[0.0, 1.5], [1.0, 2.5]], ["step", "Vg"])
        >>> df = t.to_dataframe()
        >>> df.index.tolist(), df.columns.tolist(), t.to_dataframe(index=None).shape
        ([0, 1], ['Vg'], (2, 2))
        """
        pd = _pandas()
        df = pd.DataFrame(self.as_dict())
        if index is not None and index in df.columns:
            df[index] = df[index].astype("int64")
            df = df.set_index(index)
        return df


# ------------------------------------------------------------------ printed tables
def mean_std(mean: float, std: float | None = None) -> str:
    """A mean and its spread to consistent precision: the spread to two
    significant digits and the mean to the same decimal place (a spread of
    None, one run: the mean to 4 significant digits).

    Parameters
    ----------
    mean : float
    std : float or None
        The sample standard deviation (or any spread of the same unit).

    Returns
    -------
    str
        "169.9 ± 1.1", "0.0123 ± 0.0041", "(3.2 ± 1.5)e-06", "12 ± 0" (every
        run the same), or "169.9" without a spread.

    Examples
    --------
    >>> mean_std(169.9, 1.087), mean_std(0.0, 0.0), mean_std(2.5), mean_std(1234.5, 250.0)
    ('169.9 ± 1.1', '0 ± 0', '2.5', '1230 ± 250')
    >>> mean_std(3.21e-6, 1.5e-6), mean_std(4.0e7, 3.3e6)
    ('(3.2 ± 1.5)e-06', '(4.00 ± 0.33)e+07')
    """
    if std is None or not math.isfinite(std) or not math.isfinite(mean):
        return f"{mean:.4g}"
    if std == 0:
        return f"{mean:.4g} ± 0"
    e = math.floor(math.log10(abs(std)))
    if e < -3 or max(abs(mean), std) >= 1e6:  # scientific, the exponent of the larger
        big = math.floor(math.log10(max(abs(mean), std)))
        k = min(big - e + 1, 6)  # two significant digits of the spread
        return f"({mean / 10 ** big:.{k}f} ± {std / 10 ** big:.{k}f})e{big:+03d}"
    decimals = 1 - e  # two significant digits of the spread
    if decimals <= 0:
        step = 10 ** (-decimals)
        return f"{round(mean / step) * step:.0f} ± {round(std / step) * step:.0f}"
    return f"{mean:.{decimals}f} ± {std:.{decimals}f}"


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}",
                  # text-mode glyphs the default (OT1) encoding lacks
                  "<": r"$<$", ">": r"$>$", "|": r"$|$"}
#: mean_std's scientific form "(6.8 ± 2.8)e-04"
_SCIENTIFIC = re.compile(r"\(([-0-9.]+) ± ([0-9.]+)\)e([+-])0*(\d+)")


def latex_escape(text: str) -> str:
    """Text for a LaTeX table cell: its special characters escaped, ± as $\\pm$.

    Parameters
    ----------
    text : str

    Returns
    -------
    str

    Examples
    --------
    >>> print(latex_escape("min_clearance 0.5 ± 0.1 (50%)"))
    min\\_clearance 0.5 $\\pm$ 0.1 (50\\%)
    >>> print(latex_escape("(6.8 ± 2.8)e-04 |u| < 1"))
    $(6.8 \\pm 2.8) \\times 10^{-4}$ $|$u$|$ $<$ 1
    """
    # (control characters mark the scientific form's parts through the escaping)
    sci = _SCIENTIFIC.sub(lambda m: "\0" + m.group(1) + "\1" + m.group(2) + "\2"
                          + ("-" if m.group(3) == "-" else "") + m.group(4) + "\3", text)
    out = "".join(_LATEX_ESCAPES.get(ch, ch) for ch in sci)
    out = out.replace("\0", "$(").replace("\1", r" \pm ").replace("\2", r") \times 10^{")
    out = out.replace("\3", "}$")
    return out.replace("±", r"$\pm$").replace("↑", r"$\uparrow$")


def latex_table(head: Sequence[str], rows: Sequence[Sequence[str]], caption: str = "",
                label: str = "") -> str:
    """A booktabs table (``\\usepackage{booktabs}``) of text cells: the first
    column left-aligned, the others right-aligned.

    Parameters
    ----------
    head : sequence of str
        The column headers.
    rows : sequence of sequences of str
        The cells (escaped here: pass plain text).
    caption, label : str
        The table's caption and ``\\label`` (none if empty).

    Returns
    -------
    str
        A ``table`` environment.

    Examples
    --------
    >>> print(latex_table(["pattern", "clearance"], [["(a)", "0.5 ± 0.1"]], "Safety."))
    \\begin{table}
    \\centering
    \\caption{Safety.}
    \\begin{tabular}{lr}
    \\toprule
    pattern & clearance \\\\
    \\midrule
    (a) & 0.5 $\\pm$ 0.1 \\\\
    \\bottomrule
    \\end{tabular}
    \\end{table}
    """
    lines = [r"\begin{table}", r"\centering"]
    if caption:
        lines.append(r"\caption{" + latex_escape(caption) + "}")
    if label:
        lines.append(r"\label{" + label + "}")
    lines += [r"\begin{tabular}{l" + "r" * (len(head) - 1) + "}", r"\toprule",
              " & ".join(latex_escape(h) for h in head) + r" \\", r"\midrule"]
    lines += [" & ".join(latex_escape(str(c)) for c in r) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines)
