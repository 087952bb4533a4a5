"""``colswarm sweep``: parameter sweeps on Dask distributed.

A sweep file (TOML)::

    name = "gains"
    base = "trajectory.toml"        # a scenario file, relative to the sweep file
    patterns = ["a", "e"]           # default: the base scenario's pattern
    seeds = [0, 1]                  # formation.seed values (default: the base's)
    stability_every = 0             # > 0: the stability analysis every K steps
    [overrides]                     # applied to every case
    "run.steps" = 300
    [axes]                          # the product of these (dotted scenario fields)
    "control.eps" = [0.05, 0.1]
    "obstacles.2.ko" = { start = 1000, stop = 1600, num = 4 }   # or step = ...
    [[cases]]                       # or an explicit list of cases (not with [axes])
    "obstacles.0.ko" = 1000

Every case is (pattern, seed, one combination of the axes or one listed case)
and writes its own run folder ``OUT/cases/<id>/``; ``OUT/results.csv`` has one
row per case (its parameters, summary metrics, wall time, status) and is
rewritten as cases finish.  Rerunning the same command skips the cases whose
folder holds a complete run and reruns failed, interrupted or missing ones.
A case that raises is recorded as failed with its error; the others go on.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import Scenario, ScenarioError, load_scenario
from .patterns import PATTERNS

SWEEP_KEYS = ("name", "description", "base", "patterns", "seeds", "stability_every",
              "overrides", "axes", "cases")
SUMMARY = ("steps_done", "formation_error_mean_end", "formation_error_max_end", "head_x_end",
           "Vg_end", "min_obstacle_clearance", "min_robot_distance", "contact_steps",
           "max_spectral_radius")


@dataclass(frozen=True)
class SweepCase:
    id: str
    pattern: str
    params: dict[str, Any]  # the dotted overrides of this case (axes or listed), and the seed
    scenario: dict[str, Any]  # the resolved scenario


@dataclass(frozen=True)
class Sweep:
    name: str
    cases: tuple[SweepCase, ...]
    param_names: tuple[str, ...]
    stability_every: int | None


def _values(key: str, spec: Any, where: str) -> list[Any]:
    if isinstance(spec, list):
        if not spec:
            raise ScenarioError(f"{where}: axes.{key}: an empty list")
        return spec
    if isinstance(spec, dict):
        allowed = {"start", "stop", "step", "num"}
        bad = set(spec) - allowed
        if bad or not {"start", "stop"} <= set(spec) or ("step" in spec) == ("num" in spec):
            raise ScenarioError(f"{where}: axes.{key}: a range is {{start, stop, step}} or "
                                "{start, stop, num}")
        start, stop = spec["start"], spec["stop"]
        for name in ("start", "stop", "step", "num"):
            v = spec.get(name, 1)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScenarioError(f"{where}: axes.{key}.{name}: must be a finite number")
        if "num" in spec:
            num = spec["num"]
            if not isinstance(num, int) or num < 1:
                raise ScenarioError(f"{where}: axes.{key}.num: must be an integer >= 1")
            vals = np.linspace(start, stop, num)
        else:
            step = spec["step"]
            if step == 0 or (stop - start) / step < 0:
                raise ScenarioError(f"{where}: axes.{key}.step: must go from start to stop")
            vals = np.arange(start, stop + step * 1e-9, step)
        ints = all(isinstance(spec.get(n, 1), int) for n in ("start", "stop", "step"))
        return [int(v) if ints and "num" not in spec else float(v) for v in vals]
    raise ScenarioError(f"{where}: axes.{key}: must be a list or a range table")


def _case_id(pattern: str, params: dict[str, Any]) -> str:
    # repr keeps every digit of a float, so close values never share a folder
    parts = [pattern] + [f"{k}={v!r}" for k, v in params.items()]
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts))


def load_sweep(path: Path) -> Sweep:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such sweep file") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML ({e})") from None
    where = str(path)
    for key in data:
        if key not in SWEEP_KEYS:
            raise ScenarioError(f"{where}: {key}: unknown key (allowed: {', '.join(SWEEP_KEYS)})")
    if not isinstance(data.get("base"), str):
        raise ScenarioError(f"{where}: base: must name a scenario file (a string)")
    base = load_scenario(path.parent / data["base"])
    patterns = data.get("patterns", [base.control.pattern])
    if not isinstance(patterns, list) or not patterns or any(p not in PATTERNS for p in patterns):
        raise ScenarioError(f"{where}: patterns: must be a non-empty list of {list(PATTERNS)}")
    seeds = data.get("seeds")
    if seeds is not None and (not isinstance(seeds, list) or not seeds or any(
            isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)):
        raise ScenarioError(f"{where}: seeds: must be a non-empty list of integers >= 0")
    every = data.get("stability_every", 0)
    if isinstance(every, bool) or not isinstance(every, int) or every < 0:
        raise ScenarioError(f"{where}: stability_every: must be an integer >= 0")
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ScenarioError(f"{where}: overrides: must be a table of dotted fields")
    base = base.with_overrides(overrides, source=f"{where}: overrides")
    axes, listed = data.get("axes"), data.get("cases")
    if axes is not None and listed is not None:
        raise ScenarioError(f"{where}: give [axes] or [[cases]], not both")
    combos: list[dict[str, Any]] = [{}]
    if axes is not None:
        if not isinstance(axes, dict):
            raise ScenarioError(f"{where}: axes: must be a table")
        for key, spec in axes.items():
            combos = [{**c, key: v} for c in combos for v in _values(key, spec, where)]
    elif listed is not None:
        if not isinstance(listed, list) or not listed or not all(isinstance(c, dict) for c in listed):
            raise ScenarioError(f"{where}: cases: must be a non-empty array of tables")
        combos = [dict(c) for c in listed]
    cases = []
    names: list[str] = []
    for combo in combos:
        for seed in (seeds or [None]):
            params = dict(combo)
            if seed is not None:
                params["formation.seed"] = seed
            for k in params:
                if k not in names:
                    names.append(k)
            for p in patterns:
                try:
                    sc = base.with_overrides({**params, "control.pattern": p}, source=where)
                except ScenarioError as e:
                    raise ScenarioError(str(e)) from None
                cases.append(SweepCase(_case_id(p, params), p, params, sc.to_dict()))
    ids = [c.id for c in cases]
    if len(set(ids)) != len(ids):
        raise ScenarioError(f"{where}: two cases have the same parameters")
    name = data.get("name", path.stem)
    return Sweep(str(name), tuple(cases), tuple(names), every or None)


# ------------------------------------------------------------------ one case
def summarise(folder: Path) -> dict[str, Any]:
    from .records import load_run

    run = load_run(folder)
    m, man = run["metrics"], run["manifest"]
    st = run.get("stability")
    rr, ro = m["contacts_robot_robot"], m["contacts_robot_obstacle"]
    clear = m["min_obstacle_clearance"]
    return {
        "status": man["status"], "message": man["message"],
        "steps_done": man["steps"],
        "formation_error_mean_end": float(m["formation_error_mean"][-1]),
        "formation_error_max_end": float(m["formation_error_max"][-1]),
        "head_x_end": float(m["head_x_mean"][-1]), "Vg_end": float(m["Vg"][-1]),
        "min_obstacle_clearance": float(np.nanmin(clear)) if np.isfinite(clear).any() else None,
        "min_robot_distance": float(np.nanmin(m["min_robot_distance"])),
        "contact_steps": int(((rr > 0) | (ro > 0)).sum()),
        "max_spectral_radius": float(st["spectral_radius"].max()) if st else None,
        "wall_s": man.get("timing", {}).get("wall_time_s"),
    }


def run_sweep_case(case: SweepCase, folder: str, stability_every: int | None) -> dict[str, Any]:
    """Run one case into its folder and return its summary (or its error)."""
    from .records import write_run
    from .simulate import Simulation

    try:
        sc = Scenario.from_dict(case.scenario)
        r = Simulation(sc, pipelined=False).run(stability_every=stability_every)
        write_run(r, Path(folder))
        return summarise(Path(folder))
    except Exception as e:  # noqa: BLE001 - a failing case is a result, not the end of the sweep
        return {"status": "failed", "message": f"{type(e).__name__}: {e}".splitlines()[0]}


def complete(folder: Path) -> bool:
    try:
        return json.loads((folder / "manifest.json").read_text())["status"] == "complete"
    except (OSError, ValueError, KeyError):
        return False


def write_results(out: Path, sweep: Sweep, rows: dict[str, dict[str, Any]]) -> None:
    from .records import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["case", "pattern", *sweep.param_names, *SUMMARY, "wall_s", "status", "message"])
    for c in sweep.cases:
        r = rows.get(c.id)
        if r is None:
            continue
        w.writerow([c.id, c.pattern, *[c.params.get(k, "") for k in sweep.param_names],
                    *["" if r.get(k) is None else r.get(k) for k in SUMMARY],
                    "" if r.get("wall_s") is None else round(r["wall_s"], 3), r["status"],
                    r.get("message", "")])
    atomic_write(out / "results.csv", lambda fh: fh.write(buf.getvalue()), "w")


def run_sweep(path: Path, out: Path, workers: int | None, scheduler: str | None,
              progress: bool = True) -> dict[str, Any]:
    from .parallel import Batch, dask_client

    sweep = load_sweep(path)
    out = Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for c in sweep.cases:
        folder = out / "cases" / c.id
        if complete(folder):
            rows[c.id] = summarise(folder)
        else:
            todo.append(c)
    skipped = len(rows)
    write_results(out, sweep, rows)
    t0 = time.perf_counter()
    stats: dict[str, float] = {}
    if todo:
        with dask_client(workers, scheduler) as client:
            n_workers = len(client.scheduler_info()["workers"]) or 1
            batch = Batch(client)
            args = [(c, str(out / "cases" / c.id), sweep.stability_every) for c in todo]
            for i, res in batch.run(run_sweep_case, args, progress, desc=f"sweep {sweep.name}"):
                rows[todo[i].id] = res
                write_results(out, sweep, rows)
            stats = batch.overhead(n_workers)
    failed = [cid for cid, r in rows.items() if r["status"] != "complete"]
    summary = {"name": sweep.name, "cases": len(sweep.cases), "ran": len(todo),
               "skipped": skipped, "failed": failed, "wall_s": time.perf_counter() - t0, **stats}
    from .records import atomic_write

    text = json.dumps(summary, indent=2) + "\n"
    atomic_write(out / "sweep.json", lambda fh: fh.write(text), "w")
    return summary
