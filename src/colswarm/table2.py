"""``colswarm table2``: the paper's Table 2 regenerated on the stability scenario.

Five patterns x six settings; each value is the largest spectral radius of
A[k] over the run.  Reading of the table's columns: the four gain columns
set the obstacle's ko to 1000, 1200, 1400, 1600 with rho at the scenario's
value (50, Table 1); the two range columns set rho to 5 and 15 with ko at the
scenario's value (6000, Table 1).
"""

from __future__ import annotations

import csv
import io
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .config import Scenario, load_scenario
from .patterns import PATTERNS

COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("ko=1000", "obstacles.0.ko", 1000.0),
    ("ko=1200", "obstacles.0.ko", 1200.0),
    ("ko=1400", "obstacles.0.ko", 1400.0),
    ("ko=1600", "obstacles.0.ko", 1600.0),
    ("rho=5", "control.rho", 5.0),
    ("rho=15", "control.rho", 15.0),
)

#: The paper's Table 2 (maximum eigenvalue), as in ../shared/MODEL.md.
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


def run_case(scenario: dict[str, Any], case: Case, steps: int | None, every: int) -> dict[str, Any]:
    """One cell: run the case with the stability analysis; its largest radius."""
    from .simulate import Simulation

    sc = Scenario.from_dict(scenario).with_overrides({case.key: case.value})
    t0 = time.perf_counter()
    # one process per core: no engine thread (it would only oversubscribe the cores)
    r = Simulation(sc, pattern=case.pattern, pipelined=False).run(steps=steps,
                                                                   stability_every=every)
    st = r.stability
    assert st is not None
    i = int(np.argmax(st[:, 1]))
    return {"pattern": case.pattern, "column": case.column, "value": float(st[i, 1]),
            "at_step": int(st[i, 0]), "analysed_steps": len(st), "status": r.status,
            "wall_s": time.perf_counter() - t0}


def run_table2(scenario_path: Path, out: Path, workers: int, steps: int | None, every: int,
               progress: bool = True) -> str:
    sc = load_scenario(scenario_path)
    if len(sc.obstacles) != 1:
        raise ValueError(f"{scenario_path}: Table 2 needs a scenario with one obstacle")
    out.mkdir(parents=True, exist_ok=True)
    todo = cases()
    results: list[dict[str, Any]] = []
    data = sc.to_dict()
    # Each worker process runs one case at a time on one core: its BLAS (used by
    # ARPACK) must not start threads of its own, or the cores are oversubscribed
    # and every case runs twice as slow (measured).  The variables are read when
    # numpy loads, so the workers are spawned, not forked.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_case, data, c, steps, every) for c in todo]
        for fut in tqdm(as_completed(futures), total=len(futures), disable=not progress,
                        unit="case", desc="table2"):
            results.append(fut.result())
    by = {(r["pattern"], r["column"]): r for r in results}
    from .records import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["pattern", "column", "max_spectral_radius", "at_step", "analysed_steps",
                "paper", "status", "wall_s"])
    for c in todo:
        r = by[(c.pattern, c.column)]
        paper = PAPER[c.pattern][[col for col, _, _ in COLUMNS].index(c.column)]
        w.writerow([c.pattern, c.column, repr(r["value"]), r["at_step"], r["analysed_steps"],
                    paper, r["status"], round(r["wall_s"], 2)])
    atomic_write(out / "table2.csv", lambda fh: fh.write(buf.getvalue()), "w")
    md = markdown(by, steps if steps is not None else sc.run.steps, every)
    atomic_write(out / "table2.md", lambda fh: fh.write(md), "w")
    return md


def markdown(by: dict[tuple[str, str], dict[str, Any]], steps: int, every: int) -> str:
    cols = [col for col, _, _ in COLUMNS]
    lines = [
        f"Largest spectral radius of A[k] over {steps} steps (every {every}. step analysed); "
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
