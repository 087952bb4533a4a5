"""``colswarm table2``: the paper's Table 2 regenerated on the stability scenario.

Five patterns x six settings; each value is the largest spectral radius of
A[k] over the run.  Reading of the table's columns: the four gain columns
set the obstacle's ko to 1000, 1200, 1400, 1600 with rho at the scenario's
value (50, Table 1); the two range columns set rho to 5 and 15 with ko at the
scenario's value (6000, Table 1).

A cell needs only the run's maximum, so by default (``scope="max"``) every
analysed step gets a cheap upper bound of its radius and the eigensolver runs
only at the steps whose bound reaches the largest radius solved so far
(colswarm.stability.MaxSpectrum): the same maximum as a solve at every step
(to 1e-6 relative; a test compares them) with 4-8x fewer solves at the
default parameters (2-8x at the calibrated ones, whose bounds are looser).
``scope="all"`` solves every analysed step, as ``colswarm run --stability``.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, load_scenario
from ..patterns import PATTERNS
from .parallel import run_each

COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("ko=1000", "obstacles.0.ko", 1000.0),
    ("ko=1200", "obstacles.0.ko", 1200.0),
    ("ko=1400", "obstacles.0.ko", 1400.0),
    ("ko=1600", "obstacles.0.ko", 1600.0),
    ("rho=5", "control.rho", 5.0),
    ("rho=15", "control.rho", 15.0),
)

#: The paper's Table 2 (maximum eigenvalue), as in docs/model.md.
PAPER: dict[str, tuple[float, ...]] = {
    "a": (1.28, 1.30, 1.32, 1.64, 1.68, 4.22),
    "b": (122, 60.6, 30.1, 131, 44.3, 177),
    "c": (20.9, 48.7, 80.2, 52.9, 48.5, 319),
    "d": (1.61, 1.61, 1.61, 1.61, 1.69, 1.63),
    "e": (1.09, 1.10, 1.11, 1.12, 1.63, 1.26),
}


@dataclass(frozen=True)
class Case:
    pattern: str
    column: str
    key: str
    value: float


def cases() -> list[Case]:
    return [Case(p, col, key, val) for p in PATTERNS for col, key, val in COLUMNS]


def case_scenario(sc: Scenario, case: Case, steps: int | None) -> Scenario:
    """The scenario of one cell, resolved: its pattern, its column's parameter, its steps."""
    over: dict[str, Any] = {case.key: case.value, "control.pattern": case.pattern}
    if steps is not None:
        over["run.steps"] = steps
    return sc.with_overrides(over, source=f"table2 ({case.pattern}) {case.column}")


def case_key(sc: Scenario, case: Case, steps: int | None, every: int, scope: str = "max") -> str:
    from ..records import run_key

    return run_key(case_scenario(sc, case, steps), stability_every=every, stability_scope=scope)


def run_case(scenario: dict[str, Any], case: Case, steps: int | None, every: int,
             scope: str = "max") -> dict[str, Any]:
    """One cell: run the case with the stability analysis; its largest radius
    (``scope``: see the module doc)."""
    from ..simulate import Simulation
    from ..stability import S_RHO, S_STEP

    sc = case_scenario(Scenario.from_dict(scenario), case, steps)
    t0 = time.perf_counter()
    # one process per core: no engine thread (it would only oversubscribe the cores)
    r = Simulation(sc, pipelined=False).run(stability_every=every, stability_scope=scope)
    st = r.stability
    assert st is not None
    i = int(np.argmax(st[:, S_RHO]))
    return {"pattern": case.pattern, "column": case.column, "value": float(st[i, S_RHO]),
            "at_step": int(st[i, S_STEP]),
            "analysed_steps": len(range(0, r.steps_done + 1, every)), "solved_steps": len(st),
            "status": r.status, "wall_s": time.perf_counter() - t0}


#: analysed_steps: the steps analysed (bounded); solved_steps: those the eigensolver ran at
CSV_COLUMNS = ("pattern", "column", "max_spectral_radius", "at_step", "analysed_steps",
               "solved_steps", "paper", "status", "wall_s", "run_key")


def previous_cells(path: Path) -> dict[str, dict[str, Any]]:
    """The cells of an earlier table2.csv, by content key (none if unreadable)."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    out = {}
    for r in rows:
        try:
            out[r["run_key"]] = {"pattern": r["pattern"], "column": r["column"],
                                 "value": float(r["max_spectral_radius"]),
                                 "at_step": int(r["at_step"]),
                                 "analysed_steps": int(r["analysed_steps"]),
                                 "solved_steps": int(r.get("solved_steps")
                                                     or r["analysed_steps"]),
                                 "status": r["status"], "wall_s": float(r["wall_s"])}
        except (KeyError, TypeError, ValueError):
            continue
    return out


def run_table2(scenario: Path | Scenario, out: Path, workers: int, steps: int | None, every: int,
               progress: bool = True, reuse: bool = True,
               scheduler: str | None = None, note: str = "",
               scope: str = "max") -> tuple[str, dict[str, int]]:
    """Compute the paper's Table 2 (5 patterns x 6 settings) on a one-obstacle scenario.

    Each cell is the largest spectral radius of A[k] over a run, analysed at
    every ``every``-th step.  With ``reuse`` the cells of ``OUT/table2.csv``
    whose content key is unchanged are taken from there; writes
    ``OUT/table2.csv``, ``OUT/table2.md`` and ``OUT/table2.tex`` (the table for
    LaTeX).  Stopped by a KeyboardInterrupt (a signal), it stops its workers
    and writes the cells finished so far to ``OUT/table2.csv`` (reused by the
    next call), no table2.md nor table2.tex, and raises
    it again with ``kept`` saying so.

    Parameters
    ----------
    scenario : Scenario or path
        The base scenario (``scenarios/stability.toml``): exactly one obstacle.
    out : path
        The output folder (created).
    workers : int
        Worker processes; 1 (and no ``scheduler``) runs the cells in this
        process.
    steps : int or None
        Steps K of every run (None: the scenario's ``run.steps``).
    every : int
        The stability stride (steps).
    progress : bool
        Show a progress bar.
    reuse : bool
        Take unchanged cells from a previous ``OUT/table2.csv``.
    scheduler : str, optional
        An existing Dask scheduler's address or scheduler JSON file.
    note : str
        A sentence written under the table in table2.md (e.g. which
        parameters the cells used).
    scope : {"max", "all"}
        "max" (default): the eigensolver only at the steps that can hold a
        cell's maximum (the same maximum, far fewer solves); "all": at every
        analysed step.

    Returns
    -------
    markdown : str
        The table, measured / paper's value per cell.
    counts : dict
        ``{"ran": cells computed, "reused": cells taken from table2.csv}``.

    Raises
    ------
    ValueError
        If the scenario has not exactly one obstacle.

    Examples
    --------
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> from colswarm import load_scenario
    >>> from colswarm.experiments.table2 import run_table2
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> out = Path(tempfile.mkdtemp())
    >>> md, counts = run_table2(sc, out, 1, 4, 2, progress=False)
    >>> counts, sorted(os.listdir(out))
    ({'ran': 30, 'reused': 0}, ['table2.csv', 'table2.md', 'table2.tex'])
    >>> [line.split(" | ")[0] for line in md.splitlines() if line.startswith("| (")][:2]
    ['| (a) conventional', '| (b) previous 1']
    >>> run_table2(sc, out, 1, 4, 2, progress=False)[1]    # the same inputs: all reused
    {'ran': 0, 'reused': 30}
    """
    if scope not in ("max", "all"):
        raise ValueError(f"scope = {scope!r}: 'max' or 'all'")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if len(sc.obstacles) != 1:
        raise ValueError(f"{sc.name}: Table 2 needs a scenario with one obstacle")
    out.mkdir(parents=True, exist_ok=True)
    todo = cases()
    keys = {c: case_key(sc, c, steps, every, scope) for c in todo}
    old = previous_cells(out / "table2.csv") if reuse else {}
    by = {(c.pattern, c.column): old[keys[c]] for c in todo if keys[c] in old}
    missing = [c for c in todo if (c.pattern, c.column) not in by]
    data = sc.to_dict()
    ran = 0
    each = run_each(run_case, [(data, c, steps, every, scope) for c in missing], workers,
                    progress, desc="table2", scheduler=scheduler)
    try:
        for _, r in each:
            by[(r["pattern"], r["column"])] = r
            ran += 1
    except KeyboardInterrupt as e:
        # a signal: the workers stopped first, then the cells finished so far kept
        # in table2.csv (by content key: a rerun reuses them); no table2.md
        each.close()
        if ran:  # the cells of other inputs than an earlier table2.md's
            _write_csv(out, todo, by, keys)
            (out / "table2.md").unlink(missing_ok=True)
            (out / "table2.tex").unlink(missing_ok=True)
        kept = len(by)
        e.kept = (f"kept the {kept} finished cells of {len(todo)} in {out}/table2.csv "  # type: ignore[attr-defined]
                  f"({ran} ran, {kept - ran} reused): the same command reuses them"
                  if kept else f"no cell had finished: nothing was written in {out}/")
        raise
    finally:
        each.close()
    _write_csv(out, todo, by, keys)
    from ..records import atomic_write

    md = markdown(by, steps if steps is not None else sc.run.steps, every, scope)
    if note:
        md += f"\n{note}\n"
    atomic_write(out / "table2.md", lambda fh: fh.write(md), "w")
    tex = latex(by, steps if steps is not None else sc.run.steps, every)
    atomic_write(out / "table2.tex", lambda fh: fh.write(tex), "w")
    return md, {"ran": len(missing), "reused": len(todo) - len(missing)}


def _write_csv(out: Path, todo: list[Case], by: dict[tuple[str, str], dict[str, Any]],
               keys: dict[Case, str]) -> None:
    """OUT/table2.csv (atomically): a row per cell of ``todo`` that ``by`` holds,
    in the table's order (all of them, or those finished before a signal)."""
    from ..records import atomic_write

    if not any((c.pattern, c.column) in by for c in todo):
        return  # nothing to keep: an earlier table2.csv stays as it was
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for c in todo:
        r = by.get((c.pattern, c.column))
        if r is None:
            continue
        paper = PAPER[c.pattern][[col for col, _, _ in COLUMNS].index(c.column)]
        w.writerow([c.pattern, c.column, repr(r["value"]), r["at_step"], r["analysed_steps"],
                    r["solved_steps"], paper, r["status"], round(r["wall_s"], 2), keys[c]])
    atomic_write(out / "table2.csv", lambda fh: fh.write(buf.getvalue()), "w")


def latex(by: dict[tuple[str, str], dict[str, Any]], steps: int, every: int) -> str:
    """table2.tex: table2.md's table for LaTeX (booktabs), each cell "measured /
    paper's", to table2.md's 3 significant digits."""
    from ..tables import latex_table

    cols = [col for col, _, _ in COLUMNS]
    rows = [[f"({p}) {pat.name}", *[f"{by[(p, c)]['value']:.3g} / {PAPER[p][i]:g}"
                                    for i, c in enumerate(cols)]]
            for p, pat in PATTERNS.items()]
    caption = (f"Largest spectral radius of A[k] over {steps} steps ("
               + ("every step" if every == 1 else f"every {every}th step")
               + " analysed): measured here / the paper's Table 2.")
    return latex_table(["pattern", *[c.replace("=", " = ") for c in cols]], rows, caption,
                       "tab:table2") + "\n"


def markdown(by: dict[tuple[str, str], dict[str, Any]], steps: int, every: int,
             scope: str = "all") -> str:
    cols = [col for col, _, _ in COLUMNS]
    solved = sum(r.get("solved_steps", r["analysed_steps"]) for r in by.values())
    analysed = sum(r["analysed_steps"] for r in by.values())
    how = ("" if scope == "all" else
           f"; the eigensolver at the {solved} of {analysed} analysed steps whose bound could "
           "hold their cell's maximum")
    lines = [
        f"Largest spectral radius of A[k] over {steps} steps ("
        + ("every step" if every == 1 else f"every {every}th step") + f" analysed{how}); "
        "measured here / paper's Table 2.",
        "",
        "| pattern | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for p, pat in PATTERNS.items():
        cells = [f"{by[(p, c)]['value']:.3g} / {PAPER[p][i]:g}" for i, c in enumerate(cols)]
        lines.append(f"| ({p}) {pat.name} | " + " | ".join(cells) + " |")
    verdict = []
    for c in cols:
        vals = {p: by[(p, c)]["value"] for p in PATTERNS}
        best = min(vals, key=lambda p: vals[p])
        verdict.append("yes" if best == "e" else f"no ({best})")
    lines.append("| (e) smallest? | " + " | ".join(verdict) + " |")
    return "\n".join(lines) + "\n"
