"""``colswarm tune``: Optuna studies whose trials are colswarm runs, on Dask.

A study file (TOML)::

    name = "gains"
    base = "trajectory.toml"          # a scenario file, relative to the study file
    patterns = ["e"]                  # default: the base scenario's pattern
    steps = 300                       # run.steps of every run (default: the base's)
    stability_every = 10              # > 0: the stability analysis every K steps
    stability_scope = "max"           # optional: "all" (default) solves every analysed step;
                                      # "max" only those that can hold a run's largest radius
                                      # (the same max_spectral_radius, far fewer eigensolves)
    seed = 0                          # the sampler's seed
    seeds = 1                         # K > 1: each run made with K noise seeds (noise.seed,
                                      # and formation.seed with a jitter, + 0 .. K-1);
                                      # objectives and constraints are their means
    trials = 40                       # default of --trials
    sampler = "tpe"                   # tpe | random | grid | cmaes | nsga2, or a table
                                      # {kind = "tpe", n_startup_trials = 5, multivariate = true}
    penalty = [10.0]                  # optional: failed trials get these values (else FAIL)
    enqueue = [{"control.sigma_c" = 0.1}]  # optional: the first trials' parameters (e.g. the
                                      # defaults, as a baseline); unnamed ones are sampled
    [overrides]                       # fixed fields of every run
    "formation.ranks" = 50
    [cases.ko1000]                    # optional: several runs per trial ("columns"), each
    base = "stability.toml"           # with its own base, patterns and overrides
    "obstacles.0.ko" = 1000
    [cases.bc]                        # a case may set its own stability_every and
    patterns = ["b", "c"]             # stability_scope (default: the study's; a case with
    stability_every = 1               # stability_every = 0 has no analysis, scope "all"),
                                      # and its runs' length by "run.steps"
    stability_scope = "max"
    "run.steps" = 300
    [params]                          # the search space, by dotted scenario field
    "control.sigma_c" = {low = 0.05, high = 2.0, log = true}
    "formation.seed" = {low = 0, high = 9, int = true}
    "control.c0" = {choices = ["continuous", "printed"]}
    [[objectives]]
    metric = "max_spectral_radius"    # a name of METRICS
    reduce = "max"                    # over the trial's runs: mean | max | min | sum
    direction = "minimize"
    [[objectives]]                    # a distance to a table of target values
    name = "table_fit"
    metric = "max_spectral_radius"
    target = {"ko1000/a" = 1.28, "ko1000/e" = 1.09}   # or one number for every run
    loss = "squared_log_ratio"        # squared | abs | squared_log_ratio; mean over the table
    [[constraints]]                   # feasible when ge <= value (or value <= le)
    metric = "min_obstacle_clearance"
    reduce = "min"
    ge = 0.0
    [pruner]                          # intermediate values at these steps (one objective)
    kind = "median"                   # median | successive_halving | none
    stages = [100, 200]

A trial runs every (case, pattern) of the study (its "runs", named ``case/pattern``,
or ``pattern`` without cases) with the trial's parameters, each into
``DIR/trials/<number>/<case>-<pattern>/`` (a run folder of colswarm.records); a run
whose content key (records.run_key) matches an ended run of an earlier trial is not
run again, its records are read from there.  With ``seeds = K`` > 1 a run that
noise or a formation jitter makes random is made K times, into
``<case>-<pattern>.seedJ/`` with its seed fields raised by J = 0 .. K-1, and
every objective and constraint is the mean of its K values (their sample std
and n in trials.csv and summary.md).  With a pruner, every run stops at each
stage step (its full state kept as the folder's checkpoint.npz), the first objective
is computed on the records so far and reported to Optuna, and a trial the pruner
stops is PRUNED; the others resume from the checkpoint (detect mode: bit for bit the
records of an uninterrupted run).

Storage is Optuna's RDB storage on SQLite, ``DIR/study.db``.  The command holds
DIR's lock (records.claim_output), so a trial that the database says is RUNNING
when it starts was left by a process that died: it is marked FAIL (user attribute
``colswarm_status = "interrupted"``) and its parameters are enqueued, so that they
are asked again.  The requested number of trials counts the *finished* ones:
COMPLETE, PRUNED, and FAIL whose run failed or diverged (a result: the dynamics
are deterministic, the run would fail again); interrupted trials do not count.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import time
import tomllib
import warnings
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, ScenarioError, load_scenario, read_toml
from ..measures import CONTACT_MEASURES
from ..patterns import PATTERNS
from ..spec import Spec, _brief, _f, _show, _spec, build_table, schema_rows

#: the metrics an objective or a constraint can use: every one computed by the code
#: that computes it for `colswarm sweep` (sweep.SUMMARY) or `colswarm reproduce`
#: (measures.trajectory_measures), or the last value of a metrics.csv column
METRICS: dict[str, str] = {
    "steps_done": "steps the run made (fewer if it diverged)",
    "formation_error_mean_end": "mean formation error at the last step",
    "formation_error_max_end": "largest formation error at the last step",
    "head_x_end": "mean x of the head rank at the last step",
    "Vg_end": "Vg of (14) at the last step",
    "min_obstacle_clearance": "smallest |p_i - p_o| - r - R over the run (< 0: a robot "
                              "overlaps an obstacle; needs obstacles)",
    "min_robot_distance": "smallest centre distance of two robots over the run",
    "contact_steps": "steps with any robot-robot or robot-obstacle contact",
    "max_spectral_radius": "largest spectral radius of A[k] (needs stability_every >= 1)",
    "lateral_reversals": "lateral reversals near obstacles, all robots, at the last step",
    "reversals_per_robot": "lateral reversals per robot that was ever near an obstacle",
    "oscillation_near": "mean second difference of the robots near an obstacle",
    "robots_near": "robots that were ever near an obstacle",
    "stagnating_max": "most robots stagnating in front of an obstacle at once",
    "tail_passed_step": "the step the tail (x_min) passes the last obstacle (steps + 1: never)",
    "rr_steps": "steps with a robot-robot contact",
    "ro_steps": "steps with a robot-obstacle contact",
    "rr_max": "most robot-robot contacts at one step",
    "ro_max": "most robot-obstacle contacts at one step",
    # contact validation (colswarm.measures.CONTACT_MEASURES), counted at every state
    # whatever the record stride; fewer (0: none) is safer, so minimize them or bound
    # them with le (e.g. inside_edge_robot_steps <= 0: no robot ever inside)
    "inside_edge_robot_steps": "robot-steps with a robot's edge inside an obstacle (its "
                               "clearance < 0); minimize, or le = 0 for none",
    "inside_centre_robot_steps": "robot-steps with a robot's centre inside an obstacle; "
                                 "minimize",
    "inside_edge_robots": "robots whose edge was ever inside an obstacle; minimize",
    "inside_centre_robots": "robots whose centre was ever inside an obstacle; minimize",
    "deepest_penetration": "how far a robot's edge went into an obstacle at most (r + R - "
                           "distance; 0: none); minimize",
    "inside_steps": "steps with any robot's edge inside an obstacle; minimize",
}
_TRAJECTORY_KEYS = ("reversals_per_robot", "oscillation_near", "robots_near", "stagnating_max",
                    "tail_passed_step", "rr_steps", "ro_steps", "rr_max", "ro_max",
                    *CONTACT_MEASURES)
REDUCE = ("mean", "max", "min", "sum")
LOSSES = ("squared", "abs", "squared_log_ratio")
SAMPLERS: dict[str, tuple[str, ...]] = {  # kind -> the options its table may give
    "tpe": ("n_startup_trials", "multivariate"), "random": (), "grid": (),
    "cmaes": ("n_startup_trials",), "nsga2": ("population_size",)}
PRUNERS: dict[str, tuple[str, ...]] = {
    "none": ("stages",), "median": ("stages", "n_startup_trials", "n_warmup_steps"),
    "successive_halving": ("stages", "min_resource", "reduction_factor")}
#: seconds between two redrawings of the figures while trials finish (drawing five
#: matplotlib figures takes about a second); they are always drawn at the end
FIGURE_SECONDS = 15.0
#: user attribute of a trial: complete, diverged, failed or interrupted
STATUS = "colswarm_status"


#: the most trials a study may ask for (in all: --trials, the study file's trials)
MAX_TRIALS = 100_000
#: the most runs of a trial (cases x patterns), parameters, enqueued trials and
#: measures of a study file: each run's scenario is validated for every
#: parameter's range, and a trial runs them all
MAX_RUNS = 1000
MAX_PARAMS = 100
MAX_MEASURES = 100
#: the most seeds of a study (``seeds``): a trial makes runs x seeds runs, at most MAX_RUNS
MAX_SEEDS = MAX_RUNS
#: the most points of a grid sampler's grid (Optuna lists them all)
MAX_GRID = 1_000_000
#: the longest study name (it names best.toml's scenarios) and case name (a
#: folder of every trial)
MAX_NAME = 100
MAX_DESCRIPTION = 10_000


class TuneError(ValueError):
    """A study database that cannot be continued with this study file.  One line."""

    def __init__(self, message: object = "") -> None:
        from ..expr import one_line

        super().__init__(one_line(str(message)))


@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # float | int | choice
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    choices: tuple[Any, ...] = ()

    def distribution(self) -> Any:
        from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

        if self.kind == "choice":
            return CategoricalDistribution(list(self.choices))
        if self.kind == "int":
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return FloatDistribution(float(self.low), float(self.high), log=self.log)

    def grid(self) -> list[Any]:
        if self.kind == "choice":
            return list(self.choices)
        return list(range(int(self.low), int(self.high) + 1))

    @property
    def grid_size(self) -> int:
        """len(grid()), without making the list (an int range may be huge)."""
        if self.kind == "choice":
            return len(self.choices)
        return int(self.high) - int(self.low) + 1


def grid_size(params: tuple[Param, ...] | list[Param]) -> int:
    """The number of points of a grid sampler's grid over ``params``."""
    return math.prod(p.grid_size for p in params)


@dataclass(frozen=True)
class Measure:
    """An objective or a constraint: a metric over some of a trial's runs."""
    name: str
    metric: str
    runs: tuple[str, ...]  # the run ids it is computed over
    reduce: str = "mean"
    direction: str = "minimize"
    target: dict[str, float] | None = None  # a distance to these values (objectives)
    loss: str = "squared"
    ge: float | None = None  # constraints: feasible when ge <= value
    le: float | None = None  # ... or value <= le

    def value(self, results: dict[str, dict[str, Any]]) -> float | None:
        """The value on the runs' metrics ({run id: {metric: value}}); None if a run
        has no value of the metric (e.g. min_obstacle_clearance without obstacles)."""
        vals = []
        for rid in (list(self.target) if self.target is not None else self.runs):
            v = results.get(rid, {}).get(self.metric)
            if v is None or not math.isfinite(float(v)):
                return None
            v = float(v)
            if self.target is not None:
                t = self.target[rid]
                if self.loss == "squared":
                    v = (v - t) ** 2
                elif self.loss == "abs":
                    v = abs(v - t)
                else:
                    if v <= 0:
                        return None
                    v = math.log(v / t) ** 2
            vals.append(v)
        if self.target is not None or self.reduce == "mean":
            return float(np.mean(vals))
        if self.reduce == "max":
            return max(vals)
        if self.reduce == "min":
            return min(vals)
        return float(sum(vals))

    def violation(self, results: dict[str, dict[str, Any]]) -> float:
        """Optuna's constraint value: <= 0 when satisfied (1e300: no value)."""
        return self.violation_of(self.value(results))

    def violation_of(self, v: float | None) -> float:
        """Optuna's constraint value of the measure's value ``v``: <= 0 when
        satisfied (1e300: no value)."""
        if v is None:
            return 1e300
        return self.ge - v if self.ge is not None else v - float(self.le)  # type: ignore[arg-type]

    def over_seeds(self, per_seed: list[dict[str, dict[str, Any]]],
                   seeded: set[str]) -> tuple[float | None, float | None, int]:
        """(mean, sample std, n) of the value over the seeds' results (``per_seed``:
        one {run id: {metric: value}} per seed), with a std only for n >= 2 (ddof
        = 1); a measure none of whose runs is in ``seeded`` (the runs the seeds
        change) has the value of the first seed alone, n = 1.  (None, None, 0)
        if a seed gives no value: the measure has none, as for a run without it."""
        rids = set(self.target) if self.target is not None else set(self.runs)
        got = [self.value(r) for r in (per_seed if rids & seeded else per_seed[:1])]
        vals = [v for v in got if v is not None]
        if len(vals) < len(got):
            return None, None, 0
        if len(vals) == 1:
            return vals[0], None, 1
        return float(np.mean(vals)), float(np.std(vals, ddof=1)), len(vals)


@dataclass(frozen=True)
class Run:
    id: str
    scenario: dict[str, Any]  # the resolved scenario without the trial's parameters
    stability_every: int | None = None  # the run's stability stride (its case's, or the study's)
    stability_scope: str = "all"

    @property
    def folder_name(self) -> str:
        return re.sub(r"[^A-Za-z0-9_.=+-]", "_", self.id.replace("/", "-"))


@dataclass(frozen=True)
class Study:
    """A study file, read and validated: the runs of a trial, the search space, the measures.

    Attributes
    ----------
    name, description : str
        The study's name (default: the file's stem) and one line about it.
    runs : tuple of Run
        The runs of every trial, ids ``case/pattern`` (or ``pattern``),
        each with its resolved scenario before the trial's parameters.
    params : tuple of Param
        The search space, by dotted scenario field (float, int or choice).
    objectives, constraints : tuple of Measure
        What a trial is scored by, and the feasibility bounds (``ge``/``le``).
    stability_every : int or None
        The study's stability stride (steps), None for no analysis: the default
        of its cases (each run's own is ``Run.stability_every``).
    stability_scope : str
        "all" (every analysed step solved) or "max" (only the steps that can
        hold a run's largest radius: ``Simulation.run``'s ``stability_scope``);
        the default of its cases (``Run.stability_scope``).
    seed : int
        The sampler's seed.
    trials : int
        The default number of finished trials to reach.
    sampler, pruner : dict
        ``{"kind": ..., options}``; the pruner's ``stages`` (steps).
    penalty : tuple of float or None
        The values a failed trial gets (None: it is FAIL).
    source : str
        The study file.
    enqueue : tuple of dict
        The first trials' parameters.
    fingerprint : str
        SHA-256 of everything that decides the trials' values (a database
        made by another study is refused).
    steps : int
        The fewest steps of a run.
    seeds : int
        K: each run that noise or a formation jitter makes random is made
        with K seeds (``trial_units``); objectives and constraints are the
        means over them.

    Examples
    --------
    >>> from colswarm.experiments.tune import load_study
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # head x = 99, target xg = 400
    >>> _ = (folder / "t.toml").write_text(f'''
    ... name = "tiny"
    ... base = "{base}"
    ... patterns = ["a"]
    ... steps = 4
    ... trials = 3
    ... sampler = "random"
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... [params]
    ... "control.kg" = {{low = 0.01, high = 0.1}}
    ... [[objectives]]
    ... metric = "head_x_end"
    ... direction = "maximize"
    ... ''')
    >>> st = load_study(folder / "t.toml")
    >>> st.name, [r.id for r in st.runs], [p.name for p in st.params], st.trials, st.steps
    ('tiny', ['a'], ['control.kg'], 3, 4)
    """

    name: str
    description: str
    runs: tuple[Run, ...]
    params: tuple[Param, ...]
    objectives: tuple[Measure, ...]
    constraints: tuple[Measure, ...]
    stability_every: int | None
    seed: int
    trials: int
    sampler: dict[str, Any]
    pruner: dict[str, Any]
    penalty: tuple[float, ...] | None
    source: str = ""
    enqueue: tuple[dict[str, Any], ...] = ()  # the first trials' parameters
    fingerprint: str = ""
    steps: int = field(default=0)  # the fewest steps of a run
    stability_scope: str = "all"
    seeds: int = 1  # K: each run of a trial made with K seeds (seed fields + 0 .. K-1)

    @property
    def directions(self) -> list[str]:
        """Optuna's directions, "minimize" or "maximize", one per objective.

        Examples
        --------
        >>> from colswarm.experiments.tune import load_study
        >>> import os, tempfile
        >>> from pathlib import Path
        >>> folder = Path(tempfile.mkdtemp())
        >>> base = os.path.abspath("scenarios/stability.toml")   # head x = 99, target xg = 400
        >>> _ = (folder / "t.toml").write_text(f'''
        ... name = "tiny"
        ... base = "{base}"
        ... patterns = ["a"]
        ... steps = 4
        ... trials = 3
        ... sampler = "random"
        ... [overrides]
        ... "formation.ranks" = 3
        ... "formation.files" = 3
        ... [params]
        ... "control.kg" = {{low = 0.01, high = 0.1}}
        ... [[objectives]]
        ... metric = "head_x_end"
        ... direction = "maximize"
        ... ''')
        >>> load_study(folder / "t.toml").directions
        ['maximize']
        """
        return [o.direction for o in self.objectives]

    def trial_scenarios(self, params: dict[str, Any], number: int) -> list[Scenario]:
        """The scenarios of a trial's runs: each run's scenario with the trial's parameters.

        Parameters
        ----------
        params : dict of str to value
            The trial's parameters, by dotted scenario field.
        number : int
            The trial's number (named in a validation error).

        Returns
        -------
        list of Scenario
            One per run of ``runs``, in order.

        Raises
        ------
        ScenarioError
            If a parameter value makes an invalid scenario.

        Examples
        --------
        >>> from colswarm.experiments.tune import load_study
        >>> import os, tempfile
        >>> from pathlib import Path
        >>> folder = Path(tempfile.mkdtemp())
        >>> base = os.path.abspath("scenarios/stability.toml")   # head x = 99, target xg = 400
        >>> _ = (folder / "t.toml").write_text(f'''
        ... name = "tiny"
        ... base = "{base}"
        ... patterns = ["a"]
        ... steps = 4
        ... trials = 3
        ... sampler = "random"
        ... [overrides]
        ... "formation.ranks" = 3
        ... "formation.files" = 3
        ... [params]
        ... "control.kg" = {{low = 0.01, high = 0.1}}
        ... [[objectives]]
        ... metric = "head_x_end"
        ... direction = "maximize"
        ... ''')
        >>> [sc.control.kg for sc in load_study(folder / "t.toml").trial_scenarios(
        ...     {"control.kg": 0.05}, 0)]
        [0.05]
        """
        return [Scenario.from_dict(r.scenario).with_overrides(params, source=f"trial {number}")
                for r in self.runs]

    def trial_units(self, params: dict[str, Any],
                    number: int) -> list[tuple[int, int | None, Scenario]]:
        """The runs a trial makes: (index in ``runs``, seed offset, scenario).

        With ``seeds`` = 1, or for a run whose scenario no seed changes (no
        noise, no formation jitter: ``sweep.seed_fields``), one per run, offset
        None.  Otherwise ``seeds`` per run, offsets 0 .. K-1: the trial's
        scenario with each of its seed fields (``noise.seed``, ``formation.seed``)
        raised by the offset (offset 0 is the trial's scenario itself).

        Parameters
        ----------
        params : dict of str to value
            The trial's parameters, by dotted scenario field.
        number : int
            The trial's number (named in a validation error).

        Returns
        -------
        list of (int, int or None, Scenario)
            In the order of ``runs``, each run's seed offsets in order.

        Raises
        ------
        ScenarioError
            If a parameter value makes an invalid scenario.

        Examples
        --------
        >>> from colswarm.experiments.tune import load_study
        >>> import os, tempfile
        >>> from pathlib import Path
        >>> folder = Path(tempfile.mkdtemp())
        >>> base = os.path.abspath("scenarios/stability.toml")
        >>> _ = (folder / "t.toml").write_text(f'''
        ... base = "{base}"
        ... patterns = ["a"]
        ... steps = 4
        ... seeds = 3
        ... [overrides]
        ... "formation.ranks" = 3
        ... "formation.files" = 3
        ... "noise.actuation" = 0.01
        ... "noise.seed" = 7
        ... [params]
        ... "control.kg" = {{low = 0.01, high = 0.1}}
        ... [[objectives]]
        ... metric = "head_x_end"
        ... ''')
        >>> [(i, j, sc.noise.seed) for i, j, sc in load_study(folder / "t.toml").trial_units(
        ...     {"control.kg": 0.05}, 0)]
        [(0, 0, 7), (0, 1, 8), (0, 2, 9)]
        """
        from .sweep import seed_fields

        out: list[tuple[int, int | None, Scenario]] = []
        for i, sc in enumerate(self.trial_scenarios(params, number)):
            names = seed_fields(sc) if self.seeds > 1 else ()
            if not names:
                out.append((i, None, sc))
                continue
            for j in range(self.seeds):
                out.append((i, j, sc if j == 0 else sc.with_overrides(
                    {f: _dotted(sc, f) + j for f in names},
                    source=f"trial {number}, seed offset {j}")))
        return out

    def unit_name(self, i: int, j: int | None) -> str:
        """The folder, in a trial's folder, of run ``i`` with seed offset ``j``.

        Parameters
        ----------
        i : int
            The run's index in ``runs``.
        j : int or None
            Its seed offset (``trial_units``), None for a run made once.

        Returns
        -------
        str
            The run's folder name, with ``.seedJ`` after it for an offset.

        Examples
        --------
        >>> from colswarm.experiments.tune import load_study
        >>> import os, tempfile
        >>> from pathlib import Path
        >>> folder = Path(tempfile.mkdtemp())
        >>> base = os.path.abspath("scenarios/stability.toml")
        >>> _ = (folder / "t.toml").write_text(f'''
        ... base = "{base}"
        ... patterns = ["a"]
        ... [params]
        ... "control.kg" = {{low = 0.01, high = 0.1}}
        ... [[objectives]]
        ... metric = "head_x_end"
        ... ''')
        >>> st = load_study(folder / "t.toml")
        >>> st.unit_name(0, None), st.unit_name(0, 2)
        ('a', 'a.seed2')
        """
        name = self.runs[i].folder_name
        return name if j is None else f"{name}.seed{j}"


def _dotted(sc: Scenario, name: str) -> Any:
    """The value of the scenario field ``section.field`` (a seed field)."""
    section, key = name.split(".")
    return getattr(getattr(sc, section), key)


# ----------------------------------------------------------------- the study file
#: a name of a study, an objective or a constraint (it names files and columns)
_NAME = r"[A-Za-z0-9_.+-]+"
_NAME_NOUN = f"a name of letters, digits and _ . + - (at most {MAX_NAME} characters)"
#: a scenario file's name: a string that is not blank and holds no NUL
_FILE_NAME = r"(?s)(?=.*\S)[^\x00]*"


@dataclass(frozen=True, kw_only=True)
class StudyFile:
    """A study file's top-level keys, as read and checked (``build_table``: an
    unknown key, a wrong type or range is a one-line error naming the key); the
    format is in this module's docstring and in ``schema_markdown``."""

    name: str = _f("", "str", "the study's name (default: the file's stem)", match=_NAME,
                   most=MAX_NAME, noun=_NAME_NOUN)
    description: str = _f("", "str", "one line about the study", most=MAX_DESCRIPTION)
    base: str | None = _f(None, "str", "the base scenario file of every case, relative to the "
                          "study file (required without cases)", match=_FILE_NAME,
                          noun="the name of a scenario file (a string)")
    patterns: tuple[str, ...] | None = _f(
        None, "list", "the patterns of every case (default: the base scenario's)",
        item=Spec("str", "", choices=tuple(PATTERNS)), nonempty=True, distinct=True)
    steps: int | None = _f(None, "int", "run.steps of every run (default: the base's)", ge=1)
    stability_every: int = _f(0, "int", "> 0: the stability analysis every K steps; 0: none "
                              "(a case may set its own)", ge=0)
    stability_scope: str = _f("all", "str", "'all' solves every analysed step, 'max' only "
                              "those that can hold a run's largest radius (needs "
                              "stability_every >= 1; a case may set its own)",
                              choices=("all", "max"))
    seed: int = _f(0, "int", "the sampler's seed", ge=0)
    seeds: int = _f(1, "int", "K: every run of a trial is made with K noise seeds (its "
                    "noise.seed and, with a jitter, formation.seed raised by 0 .. K-1); "
                    "objectives and constraints are the means over them", ge=1, le=MAX_SEEDS)
    trials: int = _f(20, "int", "the default of --trials", ge=1, le=MAX_TRIALS)
    sampler: str | Mapping[str, Any] | None = _f(None, "any", "tpe, random, grid, cmaes or nsga2, or a table {kind, "
                      "options} (default: tpe for one objective, nsga2 for several)",
                      noun="a sampler's name or a table {kind = ..., options}")
    penalty: tuple[float, ...] | None = _f(
        None, "list", "the values a failed trial gets, one per objective (default: FAIL)",
        item=Spec("number", ""), nonempty=True)
    overrides: Mapping[str, Any] | None = _f(None, "table", "dotted scenario fields of every "
                                             "run", noun="a table of dotted fields")
    cases: Mapping[str, Any] | None = _f(
        None, "table", "several runs per trial: [cases.NAME] tables, each with its own base, "
        "patterns, stability_every, stability_scope and dotted fields", nonempty=True,
        noun="a table of named cases")
    params: Mapping[str, Any] = _f(
        MISSING, "table", "the search space: dotted scenario fields, each {low, high[, log][, "
        "int]} or {choices}", nonempty=True, noun="a table of at least one dotted field")
    objectives: tuple[Mapping[str, Any], ...] = _f(
        MISSING, "list", "[[objectives]] tables", item=Spec("table", ""), nonempty=True,
        noun="an array of tables ([[objectives]])")
    constraints: tuple[Mapping[str, Any], ...] = _f(
        (), "list", "[[constraints]] tables", item=Spec("table", ""),
        noun="an array of tables ([[constraints]])")
    pruner: Mapping[str, Any] | None = _f(None, "table", "a [pruner] table (default: none)")
    enqueue: tuple[Mapping[str, Any], ...] = _f(
        (), "list", "the first trials' parameters, tables {parameter = value}",
        item=Spec("table", ""), most=MAX_TRIALS,
        noun="an array of tables {parameter = value}")


STUDY_KEYS = tuple(f.name for f in fields(StudyFile))


@dataclass(frozen=True, kw_only=True)
class ParamTable:
    """A ``[params]`` entry: a range {low, high[, log][, int]} or {choices}."""

    low: float | None = _f(None, "number", "the lowest value (a range)")
    high: float | None = _f(None, "number", "the highest value (a range), > low")
    log: bool = _f(False, "bool", "sample the range on a log scale (low > 0)")
    choices: tuple[Any, ...] | None = _f(
        None, "list", "the values to choose from, instead of a range", item=Spec(
            "any", "", noun="a finite number, a string or a boolean"), nonempty=True,
        distinct=True)
    int: bool = _f(False, "bool", "an integer range (low and high integers)")


@dataclass(frozen=True, kw_only=True)
class ObjectiveTable:
    """An ``[[objectives]]`` table: a metric over runs, or a distance to targets."""

    name: str | None = _f(None, "str", "its name (default: the metric)", match=_NAME,
                          most=MAX_NAME, noun=_NAME_NOUN)
    metric: str = _f(MISSING, "str", "a metric (tune.METRICS)", choices=tuple(METRICS))
    reduce: str | None = _f(None, "str", "over the runs (default mean)", choices=REDUCE)
    direction: str = _f("minimize", "str", "minimize or maximize",
                        choices=("minimize", "maximize"))
    target: float | Mapping[str, Any] | None = _f(None, "any", "a number for every run, or a table {run = value}: the "
                     "objective is the mean loss to it",
                     noun="a finite number or a table {run = value}")
    loss: str | None = _f(None, "str", "the loss of a target (default squared)", choices=LOSSES)
    runs: tuple[str, ...] | None = _f(None, "list", "the runs it is computed over (default: "
                                      "all)", item=Spec("str", ""), nonempty=True)


@dataclass(frozen=True, kw_only=True)
class ConstraintTable:
    """A ``[[constraints]]`` table: feasible when ge <= value (or value <= le)."""

    name: str | None = _f(None, "str", "its name (default: the metric)", match=_NAME,
                          most=MAX_NAME, noun=_NAME_NOUN)
    metric: str = _f(MISSING, "str", "a metric (tune.METRICS)", choices=tuple(METRICS))
    reduce: str = _f("mean", "str", "over the runs", choices=REDUCE)
    ge: float | None = _f(None, "number", "feasible when ge <= value (give ge or le)")
    le: float | None = _f(None, "number", "feasible when value <= le (give ge or le)")
    runs: tuple[str, ...] | None = _f(None, "list", "the runs it is computed over (default: "
                                      "all)", item=Spec("str", ""), nonempty=True)


@dataclass(frozen=True, kw_only=True)
class SamplerTable:
    """A ``sampler`` table (its options by kind: SAMPLERS)."""

    kind: str = _f(MISSING, "str", "the sampler", choices=tuple(SAMPLERS))
    n_startup_trials: int | None = _f(None, "int", "tpe, cmaes: random trials first", ge=0,
                                      le=MAX_TRIALS)
    multivariate: bool = _f(False, "bool", "tpe: the multivariate TPE")
    population_size: int | None = _f(None, "int", "nsga2: the population", ge=2,
                                     le=MAX_TRIALS)


@dataclass(frozen=True, kw_only=True)
class PrunerTable:
    """The ``[pruner]`` table (its options by kind: PRUNERS)."""

    kind: str = _f("median", "str", "the pruner", choices=tuple(PRUNERS))
    stages: tuple[int, ...] | None = _f(
        None, "list", "the steps of the intermediate values, increasing (default: 1/4, 1/2 "
        "and 3/4 of the runs' steps)", item=Spec("int", "", ge=1))
    n_startup_trials: int | None = _f(None, "int", "median: trials before pruning", ge=0)
    n_warmup_steps: int | None = _f(None, "int", "median: steps before pruning", ge=0)
    min_resource: int | None = _f(None, "int", "successive_halving", ge=1)
    reduction_factor: int | None = _f(None, "int", "successive_halving", ge=2)


def schema_markdown() -> str:
    """The study file's keys as a markdown table (as config.schema_markdown
    documents the scenario's)."""
    return "\n".join(schema_rows([("", StudyFile), ("params.FIELD", ParamTable),
                                  ("objectives.N", ObjectiveTable),
                                  ("constraints.N", ConstraintTable),
                                  ("sampler", SamplerTable), ("pruner", PrunerTable)]))


def _table(cls: type, data: Any, field_name: str, where: str) -> Any:
    """build_table, the error naming the study file."""
    try:
        return build_table(cls, data, field_name)
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None


def _read_toml(path: Path) -> dict[str, Any]:
    return read_toml(path, "study file")


def _number(v: Any) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond the doubles (10**400)
        return False


def _param(where: str, name: str, spec: Any, bases: list[Scenario]) -> Param:
    f = f"params.{name}"
    t: ParamTable = _table(ParamTable, spec, f, where)
    f = f"{where}: {f}"
    if t.choices is not None:
        if set(spec) != {"choices"}:
            raise ScenarioError(f"{f}: give choices alone, or low and high")
        for i, c in enumerate(t.choices):
            if not (isinstance(c, (str, bool)) or _number(c)):
                raise ScenarioError(f"{f}.choices[{i}]: must be a finite number, a string or "
                                    f"a boolean, got {_show(c)}")
        p = Param(name, "choice", choices=t.choices)
        probes = [(f"{f}.choices[{i}]", c) for i, c in enumerate(t.choices)]
    else:
        if t.low is None or t.high is None:
            raise ScenarioError(f"{f}: a range needs low and high")
        for key, v in (("low", t.low), ("high", t.high)):
            if t.int and not isinstance(v, int):
                raise ScenarioError(f"{f}.{key}: must be an integer (int = true), got {v!r}")
        if not t.low < t.high:
            raise ScenarioError(f"{f}.low: must be < high, got low = {t.low!r}, high = "
                                f"{t.high!r}")
        if t.log and t.low <= 0:
            raise ScenarioError(f"{f}.low: must be > 0 for a log range, got {t.low!r}")
        p = Param(name, "int" if t.int else "float", float(t.low), float(t.high), t.log)
        probes = [(f"{f}.low", int(t.low) if t.int else float(t.low)),
                  (f"{f}.high", int(t.high) if t.int else float(t.high))]
    # every end of the range (every choice) must be a valid value of the field, in
    # every run's scenario: bad names and out-of-schema ranges fail here
    for source, value in probes:
        for sc in bases:
            probe = sc.with_overrides({name: value}, source=source)
            if probe.laws().user or probe.control.params:  # user laws and their params
                try:
                    probe.check_laws()
                except ScenarioError as e:
                    raise ScenarioError(f"{source}: {e}") from None
    return p


def _stride(where: str, prefix: str, every: Any, scope: Any) -> tuple[int, str]:
    """A study's (or a case's, ``prefix`` "cases.NAME.") stability_every and
    stability_scope, checked."""
    try:
        every = _spec(StudyFile, "stability_every").check(f"{prefix}stability_every", every)
        scope = _spec(StudyFile, "stability_scope").check(f"{prefix}stability_scope", scope)
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None
    if scope == "max" and not every:
        raise ScenarioError(f"{where}: {prefix}stability_scope: \"max\" needs "
                            "stability_every >= 1")
    return every, scope


def _measure(where: str, i: int, spec: Any, run_ids: list[str], analysed: set[str],
             objective: bool) -> Measure:
    kind = "objectives" if objective else "constraints"
    f = f"{kind}.{i}"
    t = _table(ObjectiveTable if objective else ConstraintTable, spec, f, where)
    f = f"{where}: {f}"
    runs = list(t.runs) if t.runs is not None else run_ids
    for r in runs:
        if r not in run_ids:
            raise ScenarioError(f"{f}.runs: must be a non-empty list of the study's runs "
                                f"({', '.join(run_ids)}), got {r!r}")
    if t.metric == "max_spectral_radius" and not set(runs) <= analysed:
        bare = [r for r in runs if r not in analysed]
        raise ScenarioError(f"{f}.metric: max_spectral_radius needs stability_every >= 1 "
                            f"(not analysed: {', '.join(bare)})")
    name = t.name if t.name is not None else t.metric
    if not objective:
        if (t.ge is None) == (t.le is None):
            raise ScenarioError(f"{f}: give one bound, ge or le")
        return Measure(name, t.metric, tuple(runs), t.reduce,
                       ge=float(t.ge) if t.ge is not None else None,
                       le=float(t.le) if t.le is not None else None)
    if t.target is None:
        if t.loss is not None:
            raise ScenarioError(f"{f}.loss: applies to a target: give target with it")
        return Measure(name, t.metric, tuple(runs), t.reduce or "mean", t.direction)
    return _target_measure(f, t, name, run_ids)


def _target_measure(f: str, t: ObjectiveTable, name: str, run_ids: list[str]) -> Measure:
    """An objective that is the mean loss to a table of target values."""
    loss = t.loss or "squared"
    if t.direction != "minimize":
        raise ScenarioError(f"{f}.direction: a distance to a target is minimised")
    if t.runs is not None or t.reduce is not None:
        raise ScenarioError(f"{f}.target: a target table names its runs and is averaged: "
                            "give no runs or reduce with it")
    table: Any = {r: t.target for r in run_ids} if _number(t.target) else t.target
    if not isinstance(table, dict) or not table:
        raise ScenarioError(f"{f}.target: must be a number or a table {{run = value}}, got "
                            f"{_show(table)}")
    for rid, v in table.items():
        if rid not in run_ids:
            raise ScenarioError(f"{f}.target.{rid}: not a run of the study ({', '.join(run_ids)})")
        if not _number(v) or (loss == "squared_log_ratio" and v <= 0):
            raise ScenarioError(f"{f}.target.{rid}: must be a finite number"
                                + (" > 0 (loss squared_log_ratio)" if loss == "squared_log_ratio"
                                   else "") + f", got {_show(v)}")
    return Measure(name, t.metric, tuple(table), "mean", "minimize",
                   {k: float(v) for k, v in table.items()}, loss)


def load_study(path: Path) -> Study:
    """Read and validate a study file, every run's scenario and every parameter's range with it.

    Nothing is created, so a bad file is refused before any folder.  The
    file's format is in this module's docstring.

    Parameters
    ----------
    path : path
        The study file (TOML); its ``base`` files are relative to it.

    Returns
    -------
    Study

    Raises
    ------
    ScenarioError
        One line naming the file and the key (an unknown key or metric, a
        bad range, a run's scenario that is invalid).

    Examples
    --------
    >>> from colswarm.experiments.tune import load_study
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # head x = 99, target xg = 400
    >>> _ = (folder / "t.toml").write_text(f'''
    ... name = "tiny"
    ... base = "{base}"
    ... patterns = ["a"]
    ... steps = 4
    ... trials = 3
    ... sampler = "random"
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... [params]
    ... "control.kg" = {{low = 0.01, high = 0.1}}
    ... [[objectives]]
    ... metric = "head_x_end"
    ... direction = "maximize"
    ... ''')
    >>> st = load_study(folder / "t.toml")
    >>> st.params[0].name, st.params[0].low, st.params[0].high, st.sampler["kind"]
    ('control.kg', 0.01, 0.1, 'random')
    """
    path = Path(path)
    where = str(path)
    sf = _read_study(path)
    every, scope = _stride(where, "", sf.stability_every, sf.stability_scope)
    runs = _runs(sf, path, every, scope)
    run_ids = [r.id for r in runs]
    if len(runs) > MAX_RUNS:
        raise ScenarioError(f"{where}: cases: a trial would make {len(runs)} runs (cases x "
                            f"patterns), more than {MAX_RUNS}")
    bases = [Scenario.from_dict(r.scenario) for r in runs]
    if len(sf.params) > MAX_PARAMS:
        raise ScenarioError(f"{where}: params: at most {MAX_PARAMS} parameters, got "
                            f"{len(sf.params)}")
    params = tuple(_param(where, k, v, bases) for k, v in sf.params.items())
    if len(sf.objectives) + len(sf.constraints) > MAX_MEASURES:
        raise ScenarioError(f"{where}: objectives: at most {MAX_MEASURES} objectives and "
                            "constraints in all")
    analysed = {r.id for r in runs if r.stability_every}
    objectives = tuple(_measure(where, i, o, run_ids, analysed, True)
                       for i, o in enumerate(sf.objectives))
    constraints = tuple(_measure(where, i, c, run_ids, analysed, False)
                        for i, c in enumerate(sf.constraints))
    names = [m.name for m in objectives + constraints]
    if len(set(names)) != len(names):
        raise ScenarioError(f"{where}: objectives: two objectives or constraints have the same "
                            "name (give each a name)")
    sampler = _check_sampler(sf.sampler, objectives, params, sf.trials, where)
    steps = min(sc.run.steps for sc in bases)
    pruner = _check_pruner(sf.pruner, steps, len(objectives), where)
    penalty = None
    if sf.penalty is not None:
        if len(sf.penalty) != len(objectives):
            raise ScenarioError(f"{where}: penalty: must be a list of {len(objectives)} finite "
                                f"number(s), one per objective, got {len(sf.penalty)}")
        penalty = tuple(float(v) for v in sf.penalty)
    enqueue = _enqueue(where, sf.enqueue, params)
    _check_seeds(where, sf.seeds, bases, params)
    study = Study(sf.name, sf.description, tuple(runs), params, objectives, constraints,
                  every or None, sf.seed, sf.trials, sampler, pruner, penalty, where, enqueue,
                  steps=steps, stability_scope=scope, seeds=sf.seeds)
    return _with_fingerprint(study)


#: the scenario fields that make a run's seeds matter (sweep.seed_fields)
_NOISY_FIELDS = ("noise.sensing", "noise.actuation", "formation.jitter")


def _check_seeds(where: str, seeds: int, bases: list[Scenario],
                 params: tuple[Param, ...]) -> None:
    """``seeds`` > 1 needs a run the seeds change (noise, or a formation jitter,
    in a base scenario or among the parameters), and at most MAX_RUNS runs a trial."""
    from .sweep import seed_fields

    if seeds == 1:
        return
    if len(bases) * seeds > MAX_RUNS:
        raise ScenarioError(f"{where}: seeds: a trial would make {len(bases) * seeds} runs "
                            f"({len(bases)} runs x {seeds} seeds), more than {MAX_RUNS}")
    if not any(seed_fields(sc) for sc in bases) and not any(
            p.name in _NOISY_FIELDS for p in params):
        raise ScenarioError(f"{where}: seeds: {seeds} seeds of runs without noise "
                            "(noise.sensing, noise.actuation) or a formation.jitter: every seed "
                            "would make the same run (give seeds = 1, or noise)")


def _read_study(path: Path) -> StudyFile:
    """A study file's top-level table, checked key by key (its name defaults to
    the file's stem, which must then be a name)."""
    where = str(path)
    sf: StudyFile = _table(StudyFile, _read_toml(path), "", where)
    if not sf.name:
        try:
            _spec(StudyFile, "name").check("name", path.stem)
        except ScenarioError as e:
            raise ScenarioError(f"{where}: {e} (the file's stem: give a name)") from None
        sf = replace(sf, name=path.stem)
    return sf


def _scenario(path: Path, field_name: str, name: str) -> Scenario:
    """A base scenario of a study file (its name checked by StudyFile's base)."""
    try:
        _spec(StudyFile, "base").check(field_name, name)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    return load_scenario(path.parent / name)


def _runs(sf: StudyFile, path: Path, every: int, scope: str) -> list[Run]:
    """The runs of a trial: every (case, pattern), or every pattern without cases,
    each with its resolved scenario before the trial's parameters."""
    where = str(path)
    overrides = dict(sf.overrides or {})
    if sf.steps is not None:
        overrides["run.steps"] = sf.steps
    top = _scenario(path, "base", sf.base) if sf.base is not None else None
    if sf.cases is None:
        if top is None:
            raise ScenarioError(f"{where}: base: missing (must be the name of a scenario file "
                                "(a string); or give cases with their bases)")
        sc = top.with_overrides(overrides, source=f"{where}: overrides")
        return [Run(p, sc.with_overrides({"control.pattern": p}, source=where).to_dict(),
                    every or None, scope) for p in sf.patterns or [sc.control.pattern]]
    if len(sf.cases) > MAX_RUNS:
        raise ScenarioError(f"{where}: cases: at most {MAX_RUNS} cases, got {len(sf.cases)}")
    runs: list[Run] = []
    for cname, case in sf.cases.items():
        f = f"cases.{cname}"
        if len(cname) > MAX_NAME or not re.fullmatch(r"[A-Za-z0-9_.+=-]+", cname):
            raise ScenarioError(f"{where}: {f}: a case name is letters, digits and _ . + = - "
                                f"(at most {MAX_NAME})")
        if not isinstance(case, dict):
            raise ScenarioError(f"{where}: {f}: must be a table, got {_show(case)}")
        case = dict(case)
        base = _scenario(path, f"{f}.base", case.pop("base")) if "base" in case else top
        if base is None:
            raise ScenarioError(f"{where}: {f}.base: no base scenario (give base here or "
                                "at the top)")
        pats = sf.patterns
        if "patterns" in case:
            try:
                pats = _spec(StudyFile, "patterns").check(f"{f}.patterns", case.pop("patterns"))
            except ScenarioError as e:
                raise ScenarioError(f"{where}: {e}") from None
        c_every = case.pop("stability_every", every)
        c_every, c_scope = _stride(where, f"{f}.", c_every,
                                   case.pop("stability_scope", scope if c_every else "all"))
        sc = base.with_overrides(overrides, source=f"{where}: overrides")
        sc = sc.with_overrides(case, source=f"{where}: {f}")
        for p in pats or [sc.control.pattern]:
            runs.append(Run(f"{cname}/{p}", sc.with_overrides({"control.pattern": p},
                                                              source=where).to_dict(),
                            c_every or None, c_scope))
    return runs


def _check_sampler(spec: Any, objectives: tuple[Measure, ...], params: tuple[Param, ...],
             trials: int, where: str) -> dict[str, Any]:
    """The sampler, {"kind": ..., options}: its name or its table, checked (its
    options by kind, cmaes installed, a grid that can be listed)."""
    if spec is None:
        spec = "tpe" if len(objectives) == 1 else "nsga2"
    if isinstance(spec, str):
        try:
            spec = {"kind": _spec(SamplerTable, "kind").check("sampler", spec)}
        except ScenarioError as e:
            raise ScenarioError(f"{where}: {e}") from None
    elif not isinstance(spec, dict):
        raise ScenarioError(f"{where}: sampler: must be one of {', '.join(SAMPLERS)} or a "
                            f"table {{kind = ..., options}}, got {_show(spec)}")
    t: SamplerTable = _table(SamplerTable, spec, "sampler", where)
    _only(spec, ("kind", *SAMPLERS[t.kind]), f"sampler {t.kind!r}", "sampler", where)
    if t.kind == "cmaes":
        if len(objectives) > 1:
            raise ScenarioError(f"{where}: sampler: cmaes optimises one objective (nsga2 or tpe "
                                "for several)")
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ScenarioError(f"{where}: sampler: cmaes needs the Python package cmaes "
                                "(pip install cmaes)") from None
    if t.kind == "grid":
        for par in params:
            if par.kind == "float":
                raise ScenarioError(f"{where}: params.{par.name}: the grid sampler needs choices "
                                    "or an int range")
        size = grid_size(params)
        if size > MAX_GRID:
            raise ScenarioError(f"{where}: params: the grid has {size:.4g} points, more than "
                                f"{MAX_GRID} (the grid sampler lists them all): narrow the "
                                "ranges or give fewer choices")
        if trials > size:
            raise ScenarioError(f"{where}: trials: {trials} above the grid's {size} points")
    return spec


def _only(table: dict[str, Any], allowed: tuple[str, ...], what: str, field_name: str,
          where: str) -> None:
    """Refuse a key of ``table`` that its kind does not take (SAMPLERS, PRUNERS)."""
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{where}: {field_name}.{key}: not an option of {what} (its "
                                f"keys: {', '.join(allowed)})")


def _check_pruner(spec: Mapping[str, Any] | None, steps: int, n_objectives: int,
            where: str) -> dict[str, Any]:
    """The pruner, {"kind": ..., "stages": [...], options}, checked against the
    runs' ``steps`` (default stages: a quarter, half and three quarters)."""
    pr: dict[str, Any] = dict(spec) if spec is not None else {"kind": "none"}
    t: PrunerTable = _table(PrunerTable, pr, "pruner", where)
    pkind = pr.setdefault("kind", t.kind)
    _only(pr, ("kind", *PRUNERS[pkind]), f"pruner {pkind!r}", "pruner", where)
    if pkind != "none" and n_objectives > 1:
        raise ScenarioError(f"{where}: pruner: Optuna prunes studies of one objective only")
    stages = list(t.stages) if t.stages is not None else (
        sorted({steps * i // 4 for i in (1, 2, 3)} - {0}) if pkind != "none" else [])
    if any(not 1 <= s < steps for s in stages) or sorted(set(stages)) != stages:
        raise ScenarioError(f"{where}: pruner.stages: must be increasing steps between 1 and "
                            f"{steps - 1} (the runs make {steps} steps), got {_brief(stages)}")
    pr["stages"] = stages
    return pr


def _enqueue(where: str, spec: Any, params: tuple[Param, ...]) -> tuple[dict[str, Any], ...]:
    """The ``enqueue`` list: tables {parameter: value}, each value within its range
    (or one of its choices)."""
    by_name = {p.name: p for p in params}
    out = []
    for i, table in enumerate(spec):
        for name, v in table.items():
            f = f"{where}: enqueue.{i}.{name}"
            par = by_name.get(name)
            if par is None:
                raise ScenarioError(f"{f}: not a parameter of the study "
                                    f"({', '.join(by_name)})")
            if par.kind == "choice":
                if not any(type(v) is type(c) and v == c for c in par.choices):
                    raise ScenarioError(f"{f}: must be one of its choices "
                                        f"{list(par.choices)}, got {v!r}")
            elif not _number(v) or (par.kind == "int" and not isinstance(v, int)) \
                    or not par.low <= v <= par.high:
                raise ScenarioError(f"{f}: must be a{'n integer' if par.kind == 'int' else ' number'}"
                                    f" in [{par.low:g}, {par.high:g}], got {v!r}")
        out.append(dict(table))
    return tuple(out)


def _with_fingerprint(study: Study) -> Study:
    """The study with its fingerprint: a SHA-256 of everything that decides its
    trials' values (the runs' content keys, the parameters, the measures, the
    sampler, the pruner, the seed, the penalty), not of its name or trial count."""
    from dataclasses import asdict, replace

    from ..records import run_key

    payload = {
        "runs": [[r.id, run_key(Scenario.from_dict(r.scenario),
                                stability_every=r.stability_every,
                                stability_scope=r.stability_scope)] for r in study.runs],
        "params": [asdict(p) for p in study.params],
        "objectives": [asdict(m) for m in study.objectives],
        "constraints": [asdict(m) for m in study.constraints],
        "sampler": study.sampler, "pruner": study.pruner, "seed": study.seed,
        "penalty": study.penalty,
    }
    if study.enqueue:  # (only when given: older studies keep their fingerprints)
        payload["enqueue"] = list(study.enqueue)
    if study.seeds != 1:  # (likewise)
        payload["seeds"] = study.seeds
    text = json.dumps(payload, sort_keys=True, default=repr)
    return replace(study, fingerprint=hashlib.sha256(text.encode()).hexdigest())


# ------------------------------------------------------------------ on the workers
def measures(run: dict[str, Any], sc: Scenario) -> dict[str, Any]:
    """Every METRICS value of a run (as records.read_run returns it), by the code
    that computes it for sweeps and for the reproduction."""
    from ..measures import trajectory_measures
    from .sweep import SUMMARY, summarise_run

    s = summarise_run(run)
    with warnings.catch_warnings():  # nanmin of a scenario without obstacles
        warnings.simplefilter("ignore", RuntimeWarning)
        t = trajectory_measures(run, run, sc)
    out: dict[str, Any] = {k: s[k] for k in SUMMARY}
    out.update({k: t[k] for k in _TRAJECTORY_KEYS})
    if out["tail_passed_step"] is None:
        out["tail_passed_step"] = int(s["steps_done"]) + 1
    out["lateral_reversals"] = float(run["metrics"]["lateral_reversals"][-1])
    for k, v in out.items():
        if isinstance(v, (float, np.floating)) and not math.isfinite(v):
            out[k] = None
    return out


def _partial(state: dict[str, np.ndarray], sc: Scenario) -> dict[str, Any]:
    """The measures of a run stopped at a stage, from its checkpoint state."""
    from ..metrics import COLUMNS
    from ..stability import STABILITY_COLUMNS

    rows, st = state["rows"], state["stab_rows"]
    run = {"manifest": {"status": "running", "message": "", "steps": int(state["k"]) - 1},
           "metrics": {c: rows[:, i] for i, c in enumerate(COLUMNS)}}
    if len(st):
        run["stability"] = {c: st[:, i] for i, c in enumerate(STABILITY_COLUMNS)}
    return measures(run, sc)


def run_trial_run(scenario: dict[str, Any], folder: str, stability_every: int | None,
                  until: int | None, stability_scope: str = "all") -> dict[str, Any]:
    """Run one run of a trial into ``folder``: to its end (``until`` None), written as
    a run folder; or to step ``until``, kept as the folder's checkpoint.npz (a later
    call continues from it; so can `colswarm run --resume`, the manifest says
    "running").  Returns {"ended", "status", "message", "k", "measures"}; an error
    is a result ("failed"), not an exception (records.run_into: the study holds
    the folder's lock, and decided that it runs)."""
    from ..records import read_run, run_into

    try:
        sc = Scenario.from_dict(scenario)
        done = run_into(folder, sc, stability_every=stability_every,
                        stability_scope=stability_scope, reuse=False, until=until, lock=False)
        if done.state is not None:
            return {"ended": False, "status": "running", "message": "", "k": until,
                    "measures": _partial(done.state, sc)}
        return {"ended": True, "status": done.status, "message": done.message, "k": done.k,
                "measures": measures(read_run(Path(folder)), sc)}
    except Exception as e:  # noqa: BLE001 - a failing run is a result, not the end of the study
        return {"ended": True, "status": "failed",
                "message": f"{type(e).__name__}: {e}".splitlines()[0], "k": None,
                "measures": None}


# ------------------------------------------------------------------ the study
def _url(out: Path) -> str:
    return f"sqlite:///{(Path(out) / 'study.db').resolve()}"


def _sampler(study: Study, n_existing: int) -> Any:
    import optuna

    # a resumed study gets a new seed (the same for the same database): the
    # sampler's random numbers would otherwise repeat the first trials' values
    seed = (study.seed + 1_000_003 * n_existing) % 2**32
    s = study.sampler
    kind = s["kind"]
    cons = _constraints_func if study.constraints and not _set_constraint_api() else None
    if kind == "tpe":
        return optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=s.get("n_startup_trials", 10),
            multivariate=s.get("multivariate", False), constraints_func=cons)
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(
            seed=seed, population_size=s.get("population_size", 50), constraints_func=cons)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed,
                                            n_startup_trials=s.get("n_startup_trials", 1))
    return _grid_sampler({p.name: p.grid() for p in study.params}, seed=seed)


def _grid_sampler_class() -> Any:
    import optuna

    class GridSampler(optuna.samplers.GridSampler):
        """Optuna's grid sampler without its study.stop() once the grid is used up
        (which raises outside study.optimize): the tuner counts the trials itself."""

        def after_trial(self, study: Any, trial: Any, state: Any, values: Any) -> None:
            return None

    return GridSampler


def _grid_sampler(search_space: dict[str, list[Any]], seed: int) -> Any:
    return _grid_sampler_class()(search_space, seed=seed)


def _constraints_func(trial: Any) -> list[float]:
    return list(trial.user_attrs.get("constraints", [1e300]))


def _set_constraint_api() -> bool:
    """Whether Optuna takes constraints through Trial.set_constraint (5.0, which
    deprecates the samplers' constraints_func) rather than constraints_func (4.x)."""
    import optuna

    return hasattr(optuna.trial.Trial, "set_constraint")


def _set_constraints(study: Study, trial: Any, values: list[float]) -> None:
    """The trial's constraint values (<= 0: met), for the samplers and for us."""
    trial.set_user_attr("constraints", values)
    if _set_constraint_api():
        for c, v in zip(study.constraints, values):
            trial.set_constraint(c.name, v)


def _pruner(study: Study) -> Any:
    import optuna

    p = study.pruner
    if p["kind"] == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=p.get("n_startup_trials", 5),
                                           n_warmup_steps=p.get("n_warmup_steps", 0))
    if p["kind"] == "successive_halving":
        return optuna.pruners.SuccessiveHalvingPruner(
            min_resource=p.get("min_resource", p["stages"][0] if p["stages"] else "auto"),
            reduction_factor=p.get("reduction_factor", 4))
    return optuna.pruners.NopPruner()


def open_study(study: Study, out: Path) -> Any:
    """The Optuna study in ``out/study.db`` (created, or loaded if it exists and was
    made from the same study file: TuneError otherwise)."""
    try:
        return _open_study(study, out)
    except TuneError:
        raise
    except Exception as e:  # noqa: BLE001 - sqlalchemy's and Optuna's errors on a bad database
        if type(e).__name__ == "DuplicatedStudyError":  # tables that disagree with each other
            raise TuneError(f"--out {out}: its study.db is inconsistent (Optuna finds "
                            f"rows of a study {study.name!r} its studies table does not "
                            "hold: an edited or damaged database); remove it or choose "
                            "another folder") from None
        first = (str(e).splitlines() or [""])[0]
        raise TuneError(f"--out {out}: its study.db cannot be used as an Optuna study "
                        f"({type(e).__name__}: {first}); choose another folder") from None


#: seconds to wait for another program's lock on study.db before refusing it
LOCK_WAIT_S = 2.0
#: the first bytes of an SQLite database file
SQLITE_MAGIC = b"SQLite format 3\x00"


def check_database(out: Path) -> None:
    """TuneError (one line) unless ``out/study.db`` is absent, empty, or an
    Optuna storage that SQLite can read: not a file of another kind, not
    damaged (truncated), not another program's database, not locked by
    another program.  Read-only: nothing is created or changed."""
    import sqlite3

    db = Path(out) / "study.db"
    if not db.exists() and not db.is_symlink():
        return
    where = f"--out {out}: its study.db"
    if not db.is_file():
        raise TuneError(f"{where} is not a file (a folder, a dangling link or a device); "
                        "choose another folder")
    try:
        with open(db, "rb") as fh:
            head = fh.read(100)
    except OSError as e:
        raise TuneError(f"{where} cannot be read ({e.strerror or e})") from None
    if not head:
        return  # an empty file: SQLite makes a new database in it
    if head.startswith(SQLITE_MAGIC) and len(head) < 100:
        raise TuneError(f"{where} is truncated ({len(head)} bytes, less than an SQLite "
                        "database's header); choose another folder")
    if not head.startswith(SQLITE_MAGIC):
        raise TuneError(f"{where} is not an SQLite database (its first bytes are "
                        f"{head[:16]!r}); a study's storage is Optuna's SQLite file: choose "
                        "another folder")
    try:
        con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=LOCK_WAIT_S)
        try:
            tables = {r[0] for r in con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables and not {"studies", "trials", "version_info"} <= tables:
                raise TuneError(f"{where} is an SQLite database of another program (no Optuna "
                                f"tables; it has {', '.join(sorted(tables)[:5])}); choose "
                                "another folder")
            if tables:
                bad = con.execute("PRAGMA quick_check(1)").fetchone()
                if bad is None or bad[0] != "ok":
                    why = "; ".join(str(bad[0]).split("\n")) if bad else "no answer"
                    raise TuneError(f"{where} is damaged (SQLite: {why}); choose another "
                                    "folder")
                names = [r[0] for r in con.execute("SELECT study_name FROM studies")]
                if any(not isinstance(n, str) or not n for n in names):
                    raise TuneError(f"{where} holds a study without a name (not one colswarm "
                                    "made); choose another folder")
                orphans = _orphan_tables(con, tables)
                if orphans:
                    raise TuneError(f"{where} is inconsistent (rows of {', '.join(orphans)} "
                                    "belong to no study in its studies table: an edited or "
                                    "damaged database); remove it or choose another folder")
        finally:
            con.close()
    except sqlite3.OperationalError as e:
        what = ("is locked by another program" if "locked" in str(e) else
                f"cannot be read by SQLite ({e})")
        raise TuneError(f"{where} {what}; choose another folder") from None
    except sqlite3.DatabaseError as e:  # "file is not a database", "malformed"
        raise TuneError(f"{where} is damaged or not an SQLite database ({e}); choose another "
                        "folder") from None


def _orphan_tables(con: Any, tables: set[str]) -> list[str]:
    """The tables of an Optuna database with rows whose study_id is no study's
    (Optuna would refuse the database with a DuplicatedStudyError or worse)."""
    bad = []
    for table in sorted(tables - {"studies"}):
        cols = {r[1] for r in con.execute(f'PRAGMA table_info("{table}")')}
        if "study_id" in cols and con.execute(
                f'SELECT 1 FROM "{table}" WHERE study_id NOT IN '
                "(SELECT study_id FROM studies) LIMIT 1").fetchone():
            bad.append(table)
    return bad


def _open_study(study: Study, out: Path) -> Any:
    check_database(out)
    import optuna

    storage = optuna.storages.RDBStorage(_url(out))
    existing = {s.study_name: s for s in storage.get_all_studies()}
    others = sorted(set(existing) - {study.name})
    if others and study.name in existing:
        # a study's folder (trials/<number>/, trials.csv, best.toml) is one study's:
        # another study in its database was not put there by colswarm
        names = sorted(existing)
        held = ", ".join(map(repr, names[:4])) + (", ..." if len(names) > 4 else "")
        raise TuneError(f"--out {out}: its study.db holds {len(names)} studies ({held}): "
                        f"{study.name!r} and {len(others)} other(s), but a study's folder "
                        "holds only its own; choose another folder")
    if others:
        held = (f"the study {others[0]!r}" if len(others) == 1 else
                f"{len(others)} other studies ({', '.join(map(repr, others[:3]))}"
                + (", ..." if len(others) > 3 else "") + ")")
        raise TuneError(f"--out {out}: its study.db holds {held}, not {study.name!r}; choose "
                        "another folder")
    if study.name in existing:
        fs = existing[study.name]
        fp = fs.user_attrs.get("colswarm_fingerprint")
        if fp != study.fingerprint:
            raise TuneError(f"--out {out}: its study {study.name!r} was made from other inputs "
                            f"(fingerprint {str(fp)[:12]} != {study.fingerprint[:12]}: the "
                            "runs, parameters, objectives, sampler, pruner, seed or colswarm's "
                            "numerics differ); choose another folder")
        n = len(storage.get_all_trials(fs._study_id, deepcopy=False))
        return optuna.load_study(study_name=study.name, storage=storage,
                                 sampler=_sampler(study, n), pruner=_pruner(study))
    directions: Any = study.directions
    s = optuna.create_study(storage=storage, study_name=study.name, directions=directions,
                            sampler=_sampler(study, 0), pruner=_pruner(study))
    s.set_user_attr("colswarm_fingerprint", study.fingerprint)
    s.set_user_attr("colswarm_study", study.source)
    for params in study.enqueue:  # a new study only: a continued one has them already
        s.enqueue_trial(params)
    return s


def recover(ostudy: Any, reason: str = "its process died (or was killed) while it ran; "
            "its parameters are queued to be asked again") -> list[int]:
    """Mark the trials left RUNNING (by a dead process, or by this one when it is
    interrupted) as FAIL (interrupted) and enqueue their parameters to be asked
    again; returns their numbers.  Call only holding the output folder's lock
    (then no other live process runs a trial of this study)."""
    from optuna.trial import TrialState

    storage = ostudy._storage
    numbers = []
    for t in ostudy.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        storage.set_trial_user_attr(t._trial_id, STATUS, "interrupted")
        storage.set_trial_user_attr(t._trial_id, "reason", reason)
        storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        if t.params:
            ostudy.enqueue_trial(t.params)
        numbers.append(t.number)
    return numbers


def _waiting(ostudy: Any) -> set[int]:
    """The numbers of the study's queued (WAITING) trials."""
    from optuna.trial import TrialState

    return {t.number for t in ostudy.get_trials(deepcopy=False, states=(TrialState.WAITING,))}


def _on_interrupt(e: BaseException, study: Study, ostudy: Any, out: Path) -> None:
    """A signal stopped the study: its trials in flight are marked interrupted
    (their parameters queued), trials.csv and summary.md are rewritten from
    study.db, and ``e.kept`` says what was kept, counted from study.db (the
    trials.csv of the last finished trial may be older: a trial told during
    the shutdown was missing from the count)."""
    sig = getattr(e, "signame", None) or "SIGINT"
    try:
        stopped = recover(ostudy, f"the study was interrupted ({sig}) while it ran; its "
                          "parameters are queued to be asked again")
        n = len(finished(ostudy))
        write_outputs(study, ostudy, out, figures=False)
    except Exception:  # noqa: BLE001 - the database or disk failed too: the CLI says less
        return
    if getattr(e, "kept", None) is None:
        e.kept = (f"the study's {n} finished trial(s) are kept in "  # type: ignore[attr-defined]
                  f"{out}/study.db (trials.csv): the same command continues it"
                  + (f"; the {len(stopped)} trial(s) it was running were marked interrupted, "
                     "their parameters queued to be asked again" if stopped else ""))


def finished(ostudy: Any) -> list[Any]:
    """The trials that count toward the requested total (see the module's doc)."""
    from optuna.trial import TrialState

    return [t for t in ostudy.get_trials(deepcopy=False)
            if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
            or (t.state == TrialState.FAIL and t.user_attrs.get(STATUS) in ("diverged", "failed"))]


@dataclass
class _Live:
    """A trial in flight: its runs (one per run of the study and seed offset:
    Study.trial_units), the stage they are at, their results so far."""
    trial: Any
    units: list[tuple[int, int | None]]  # (index in Study.runs, seed offset or None)
    scenarios: list[Scenario]
    folders: list[Path]
    todo: list[int]  # indexes (in units) of the runs still to run
    results: dict[int, dict[str, Any]]  # unit index -> the result of its last stage
    stage: int = 0
    waiting: int = 0
    t0: float = field(default_factory=time.perf_counter)
    reused: list[str] = field(default_factory=list)


class Tuner:
    """The ask/tell loop of one `colswarm tune` (holding the output folder)."""

    def __init__(self, study: Study, out: Path, ostudy: Any, progress: bool):
        self.study, self.out, self.ostudy, self.progress = study, Path(out), ostudy, progress
        self.stages: list[int | None] = [*study.pruner["stages"], None]
        self.index: dict[str, Path] = {}  # content key -> a folder with that ended run
        self.live: dict[int, _Live] = {}
        self.last_figures = -math.inf
        self._scan()

    def _scan(self) -> None:
        from ..records import RunFolderError, read_manifest

        for man_path in sorted((self.out / "trials").glob("*/*/manifest.json")):
            try:
                man = read_manifest(man_path.parent)
            except RunFolderError:
                continue
            if man and man.get("status") in ("complete", "diverged") and man.get("run_key"):
                self.index.setdefault(man["run_key"], man_path.parent)

    # -------------------------------------------------------------- one trial
    def start(self, submit: Any) -> None:
        from ..records import read_run, reusable

        trial = self.ostudy.ask({p.name: p.distribution() for p in self.study.params})
        folder = self.out / "trials" / str(trial.number)
        try:
            units = self.study.trial_units(trial.params, trial.number)
        except ScenarioError as e:
            self.finish_failed(trial, "failed", str(e), {})
            return
        live = _Live(trial, [(i, j) for i, j, _ in units], [sc for _, _, sc in units],
                     [folder / self.study.unit_name(i, j) for i, j, _ in units], [], {})
        trial.set_user_attr("runs", [str(f.relative_to(self.out)) for f in live.folders])
        for u, sc in enumerate(live.scenarios):
            key = _key(sc, self.study.runs[live.units[u][0]])
            old = self.index.get(key)
            if old is not None and reusable(old, key)[0]:
                try:
                    run = read_run(old)
                    live.results[u] = {"ended": True, "status": run["manifest"]["status"],
                                       "message": run["manifest"]["message"],
                                       "measures": measures(run, sc)}
                    live.reused.append(str(old.relative_to(self.out)))
                    continue
                except ValueError:
                    pass
            live.todo.append(u)
        trial.set_user_attr("reused", live.reused)
        self.live[trial.number] = live
        self._advance(live, submit)

    def _advance(self, live: _Live, submit: Any) -> None:
        """Submit the runs of the trial's current stage, or finish it."""
        pending = [u for u in live.todo if not live.results.get(u, {}).get("ended")]
        if not pending or live.stage >= len(self.stages):
            self.finish(live)
            return
        until = self.stages[live.stage]
        live.waiting = len(pending)
        for u in pending:
            r = self.study.runs[live.units[u][0]]
            submit(live.trial.number, u, (live.scenarios[u].to_dict(), str(live.folders[u]),
                                          r.stability_every, until, r.stability_scope))

    def on_result(self, number: int, u: int, res: dict[str, Any], submit: Any) -> None:
        live = self.live[number]
        live.results[u] = res
        live.waiting -= 1
        if res.get("ended") and res.get("status") in ("complete", "diverged"):
            self.index.setdefault(_key(live.scenarios[u], self.study.runs[live.units[u][0]]),
                                  live.folders[u])
        if live.waiting:
            return
        failed = [r for r in live.results.values() if r["status"] not in ("complete", "running")]
        until = self.stages[live.stage]
        if until is not None and not failed:
            value = self.study.objectives[0].over_seeds(*self._per_seed(live))[0]
            if value is not None:
                live.trial.report(value, until)
                if live.trial.should_prune():
                    self.finish(live, pruned=until)
                    return
        live.stage += 1
        if failed:
            self.finish(live)
        else:
            self._advance(live, submit)

    def _per_seed(self, live: _Live) -> tuple[list[dict[str, dict[str, Any]]], set[str]]:
        """The trial's results by seed, one {run id: {metric: value}} per seed
        offset (a run the seeds do not change in each), and the ids of the runs
        the seeds change (Measure.over_seeds)."""
        seeded = {self.study.runs[i].id for i, j in live.units if j is not None}
        per_seed: list[dict[str, dict[str, Any]]] = [
            {} for _ in range(self.study.seeds if seeded else 1)]
        for u, r in sorted(live.results.items()):
            i, j = live.units[u]
            for k, res in enumerate(per_seed):
                if j is None or j == k:
                    res[self.study.runs[i].id] = r.get("measures") or {}
        return per_seed, seeded

    def _metrics(self, live: _Live) -> dict[str, dict[str, Any]]:
        return _mean_metrics(*self._per_seed(live))

    def _unit_id(self, live: _Live, u: int) -> str:
        i, j = live.units[u]
        return self.study.runs[i].id + ("" if j is None else f" (seed offset {j})")

    def finish(self, live: _Live, pruned: int | None = None) -> None:
        from optuna.trial import TrialState

        self.live.pop(live.trial.number, None)
        trial = live.trial
        per_seed, seeded = self._per_seed(live)
        metrics = _mean_metrics(per_seed, seeded)
        trial.set_user_attr("metrics", metrics)
        if seeded:
            trial.set_user_attr("seed_metrics", _seed_metrics(self.study, per_seed, seeded))
        trial.set_user_attr("duration_s", round(time.perf_counter() - live.t0, 3))
        bad = [(self._unit_id(live, u), r) for u, r in sorted(live.results.items())
               if r["status"] not in ("complete", "running")]
        if pruned is not None:
            trial.set_user_attr(STATUS, "pruned")
            trial.set_user_attr("reason", f"pruned at step {pruned}")
            self.ostudy.tell(trial, state=TrialState.PRUNED)
            return
        if bad:
            rid, r = bad[0]
            status = "diverged" if r["status"] == "diverged" else "failed"
            self.finish_failed(trial, status, f"run {rid}: {r['message']}", metrics)
            return
        stats = [o.over_seeds(per_seed, seeded) for o in self.study.objectives]
        values = [m for m, _, _ in stats]
        missing = [o for o, v in zip(self.study.objectives, values) if v is None]
        if missing:
            self.finish_failed(trial, "failed", f"objective {missing[0].name}: the metric "
                               f"{missing[0].metric} has no finite value on its runs", metrics)
            return
        cstats = [c.over_seeds(per_seed, seeded) for c in self.study.constraints]
        if self.study.constraints:
            trial.set_user_attr("constraint_values", [m for m, _, _ in cstats])
        if self.study.seeds > 1:
            trial.set_user_attr("spread", {"objectives": [[sd, n] for _, sd, n in stats],
                                           "constraints": [[sd, n] for _, sd, n in cstats]})
        _set_constraints(self.study, trial, [c.violation_of(m) for c, (m, _, _) in
                                             zip(self.study.constraints, cstats)])
        trial.set_user_attr(STATUS, "complete")
        self.ostudy.tell(trial, values)

    def finish_failed(self, trial: Any, status: str, reason: str,
                      metrics: dict[str, Any]) -> None:
        from optuna.trial import TrialState

        self.live.pop(trial.number, None)
        trial.set_user_attr(STATUS, status)
        trial.set_user_attr("reason", reason)
        trial.set_user_attr("metrics", metrics)
        _set_constraints(self.study, trial, [1e300] * len(self.study.constraints))
        if self.study.penalty is not None:
            self.ostudy.tell(trial, list(self.study.penalty))
        else:
            self.ostudy.tell(trial, state=TrialState.FAIL)


def _mean_metrics(per_seed: list[dict[str, dict[str, Any]]],
                  seeded: set[str]) -> dict[str, dict[str, Any]]:
    """{run id: {metric: value}} of a trial: a run's own values, or, for a run
    the seeds change, each metric's mean over the seeds (None unless every seed
    gave a finite number)."""
    out: dict[str, dict[str, Any]] = {}
    for rid, first in per_seed[0].items():
        if rid not in seeded:
            out[rid] = first
            continue
        keys = list(dict.fromkeys(k for res in per_seed for k in res.get(rid, {})))
        row: dict[str, Any] = {}
        for k in keys:
            vals = [res.get(rid, {}).get(k) for res in per_seed]
            row[k] = (float(np.mean([float(v) for v in vals if v is not None]))
                      if all(_number(v) for v in vals) else None)
        out[rid] = row
    return out


def _seed_metrics(study: Study, per_seed: list[dict[str, dict[str, Any]]],
                  seeded: set[str]) -> dict[str, dict[str, list[Any]]]:
    """{run id: {metric: [its value with each seed]}} of the metrics the
    objectives and constraints use, on the runs the seeds change."""
    out: dict[str, dict[str, list[Any]]] = {}
    for m in study.objectives + study.constraints:
        for rid in (m.target or m.runs):
            if rid in seeded:
                out.setdefault(rid, {})[m.metric] = [res.get(rid, {}).get(m.metric)
                                                     for res in per_seed]
    return out


def _key(sc: Scenario, run: Run) -> str:
    from ..records import run_key

    return run_key(sc, stability_every=run.stability_every, stability_scope=run.stability_scope)


def run_tune(study: Study | Path | str, out: Path, trials: int | None = None,
             workers: int | None = None, scheduler: str | None = None,
             progress: bool = True) -> dict[str, Any]:
    """Run (or continue) an Optuna study whose trials are colswarm runs, on Dask.

    Trials run until ``trials`` of them have finished (COMPLETE, PRUNED, or
    FAIL from a failed or diverged run).  Writes ``OUT/study.db`` (Optuna's
    SQLite storage), ``OUT/trials/<number>/<run>/`` (run folders),
    ``OUT/trials.csv``, ``OUT/best.toml``, ``OUT/summary.md`` and figures
    under ``OUT/figures/``.

    Parameters
    ----------
    study : Study or path
        A Study (``load_study``) or a study file.
    out : path
        The output folder (created; locked while the study runs).
    trials : int, optional
        How many finished trials to reach (default: the study file's).
    workers : int, optional
        Worker processes of the local Dask cluster (default: one per core).
    scheduler : str, optional
        An existing Dask scheduler's address or scheduler JSON file.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``name``, ``requested``, ``finished``, ``finished_before``, ``ran``,
        ``states`` (counts by status), ``best`` (trial number) and
        ``best_values``, ``wall_s`` (seconds), ``outputs`` (files written).

    Raises
    ------
    colswarm.experiments.parallel.SchedulerError, colswarm.records.OutputError, TuneError
        Before anything is written, for a bad scheduler, folder or database
        (one made by another study).
    ValueError
        For ``trials`` < 1 (or above a grid sampler's points) or ``workers`` < 1.

    Examples
    --------
    Three random trials of kg on a one-worker Dask cluster in this process;
    the objective ``head_x_end`` grows with kg (the target pulls harder),
    so the best trial is the one with the largest kg:

    >>> import optuna
    >>> from distributed import LocalCluster
    >>> from colswarm.experiments.tune import run_tune
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # head x = 99, target xg = 400
    >>> _ = (folder / "t.toml").write_text(f'''
    ... name = "tiny"
    ... base = "{base}"
    ... patterns = ["a"]
    ... steps = 4
    ... trials = 3
    ... sampler = "random"
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... [params]
    ... "control.kg" = {{low = 0.01, high = 0.1}}
    ... [[objectives]]
    ... metric = "head_x_end"
    ... direction = "maximize"
    ... ''')
    >>> with LocalCluster(n_workers=1, processes=False, dashboard_address=":0",
    ...                   silence_logs=40) as cluster:
    ...     s = run_tune(folder / "t.toml", folder / "out", scheduler=cluster.scheduler_address,
    ...                  progress=False)
    >>> s["finished"], s["states"], sorted(os.listdir(folder / "out" / "trials"))
    (3, {'complete': 3}, ['0', '1', '2'])
    >>> db = optuna.load_study(study_name=None, storage=f"sqlite:///{folder}/out/study.db")
    >>> s["best"] == max(db.trials, key=lambda t: t.params["control.kg"]).number
    True
    """
    if not isinstance(study, Study):
        study = load_study(Path(study))
    total = study.trials if trials is None else trials
    if isinstance(total, bool) or not isinstance(total, int) or not 1 <= total <= MAX_TRIALS:
        raise TuneError(f"--trials {total!r}: must be an integer >= 1 and <= {MAX_TRIALS} "
                        "(the finished trials to reach, the earlier ones counted)")
    if study.sampler["kind"] == "grid":
        size = grid_size(study.params)
        if total > size:
            raise TuneError(f"--trials {total}: above the grid's {size} points")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise TuneError(f"--workers {workers!r}: must be an integer >= 1")
    import optuna

    from ..records import claim_batch, remove_stale
    from .parallel import dask_client

    # Optuna's own log lines (a trial finished, a plot with no feasible trial) would
    # interleave with the progress bar; what they say is in trials.csv and summary.md
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    out = Path(out)
    t_start = time.perf_counter()
    with ExitStack() as stack:
        client = None
        if scheduler:
            client = stack.enter_context(dask_client(None, scheduler))
        claim_batch(stack, out, "tune", ("trials",))
        remove_stale(out)
        ostudy = open_study(study, out)
        try:
            summary = _tune_loop(study, out, ostudy, total, workers, client, stack, progress)
        except KeyboardInterrupt as e:
            _on_interrupt(e, study, ostudy, out)
            raise
    summary["wall_s"] = time.perf_counter() - t_start
    return summary


def _tune_loop(study: Study, out: Path, ostudy: Any, total: int, workers: int | None,
               client: Any, stack: ExitStack, progress: bool) -> dict[str, Any]:
    """run_tune's work once it holds ``out`` and the study is open."""
    from distributed import wait
    from tqdm import tqdm

    from .parallel import dask_client

    waiting = _waiting(ostudy)
    interrupted = recover(ostudy)
    queued = _waiting(ostudy) - waiting  # the parameters recover queued again
    done_before = len(finished(ostudy))
    tuner = Tuner(study, out, ostudy, progress)
    write_outputs(study, ostudy, out, figures=True)
    if done_before < total:
        if client is None:
            client = stack.enter_context(dask_client(workers, None))
        n_workers = len(client.scheduler_info()["workers"]) or 1
        slots = max(1, math.ceil(n_workers / (len(study.runs) * study.seeds)))
        futures: dict[Any, tuple[int, int]] = {}

        def submit(number: int, i: int, args: tuple[Any, ...]) -> None:
            futures[client.submit(run_trial_run, *args, pure=False)] = (number, i)

        bar = tqdm(total=total, initial=min(done_before, total), disable=not progress,
                   unit="trial", desc=f"tune {study.name}")
        try:
            while True:
                while len(tuner.live) < slots and \
                        len(finished(ostudy)) + len(tuner.live) < total:
                    tuner.start(submit)
                if not futures:
                    break
                done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
                for fut in done:
                    number, u = futures.pop(fut)
                    try:
                        res = fut.result()
                    except Exception as e:  # noqa: BLE001 - a lost worker fails the run
                        res = {"ended": True, "status": "failed", "k": None,
                               "message": f"{type(e).__name__}: {e}".splitlines()[0],
                               "measures": None}
                    tuner.on_result(number, u, res, submit)
                n_done = len(finished(ostudy))
                if n_done != bar.n:
                    bar.n = n_done
                    best = best_trial(study, ostudy)
                    if best is not None:
                        bar.set_postfix_str(f"best {_fmt_values(best.values)} "
                                            f"(trial {best.number}"
                                            f"{'' if _feasible(best) else ', infeasible'})")
                    bar.refresh()
                    now = time.perf_counter()
                    figs = now - tuner.last_figures >= FIGURE_SECONDS
                    write_outputs(study, ostudy, out, figures=figs)
                    if figs:
                        tuner.last_figures = time.perf_counter()
        finally:
            bar.close()
    paths = write_outputs(study, ostudy, out, figures=True)
    fin = finished(ostudy)
    best = best_trial(study, ostudy)
    left = queued & _waiting(ostudy)
    return {"name": study.name, "requested": total, "finished": len(fin),
            "finished_before": done_before, "ran": len(fin) - done_before,
            "interrupted_reasked": interrupted,
            "interrupted_asked": len(queued - left), "interrupted_queued": len(left),
            "states": _counts([t.user_attrs.get(STATUS, t.state.name.lower()) for t in fin]),
            "best": None if best is None else best.number,
            "best_values": None if best is None else list(best.values),
            "outputs": paths}


def trials_line(s: dict[str, Any]) -> str:
    """How many trials finished, for run_tune's summary ``s``: ``--trials`` is
    the number of finished trials to reach, the earlier ones counted, so a
    continued study says how many finished before and how many now.

    >>> trials_line({"finished": 5, "requested": 5, "finished_before": 0, "ran": 5})
    '5 of 5 trials finished'
    >>> trials_line({"finished": 5, "requested": 5, "finished_before": 3, "ran": 2})
    '5 of 5 trials finished (3 before, 2 now)'
    >>> trials_line({"finished": 5, "requested": 2, "finished_before": 5, "ran": 0})
    '5 trials finished, all before (2 requested in all: none ran)'
    """
    fin, req, before, ran = s["finished"], s["requested"], s["finished_before"], s["ran"]
    if before >= req:
        return f"{fin} trials finished, all before ({req} requested in all: none ran)"
    if before:
        return f"{fin} of {req} trials finished ({before} before, {ran} now)"
    return f"{fin} of {req} trials finished"


def recovered_text(s: dict[str, Any]) -> str:
    """What became of the trials an earlier process left running (it died or was
    killed: a cleanly interrupted study marks its own), for run_tune's summary
    ``s``: they are marked failed and their parameters queued, asked again only
    when this run started trials ("" when there were none).

    >>> recovered_text({"interrupted_reasked": [3], "interrupted_asked": 1,
    ...                 "interrupted_queued": 0})
    '; 1 trial(s) left running by a process that died or was killed were marked failed (interrupted) and their parameters asked again'
    >>> recovered_text({"interrupted_reasked": [3, 4], "interrupted_asked": 0,
    ...                 "interrupted_queued": 2})
    '; 2 trial(s) left running by a process that died or was killed were marked failed (interrupted) and their parameters queued for the next run that asks for more trials'
    """
    n = len(s.get("interrupted_reasked") or ())
    if not n:
        return ""
    asked, queued = s.get("interrupted_asked", 0), s.get("interrupted_queued", 0)
    fate = []
    if asked:
        fate.append("asked again" if asked == n and not queued else f"{asked} asked again")
    if queued:
        fate.append(("" if queued == n and not asked else f"{queued} ")
                    + "queued for the next run that asks for more trials")
    return (f"; {n} trial(s) left running by a process that died or was killed were marked "
            "failed (interrupted)"
            + (f" and their parameters {', '.join(fate)}" if fate else ""))


def _counts(labels: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for label in labels:
        out[label] = out.get(label, 0) + 1
    return out


def _fmt_values(values: Any) -> str:
    return ", ".join(f"{v:.4g}" for v in values)


# ------------------------------------------------------------------ results
def _feasible(t: Any) -> bool:
    return all(c <= 0 for c in t.user_attrs.get("constraints", []))


def _scored(study: Study, ostudy: Any) -> list[Any]:
    """COMPLETE trials whose runs completed (not penalised)."""
    from optuna.trial import TrialState

    return [t for t in ostudy.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.user_attrs.get(STATUS) == "complete"]


def pareto_front(study: Study, trials: list[Any]) -> list[Any]:
    sign = [1.0 if d == "minimize" else -1.0 for d in study.directions]

    def dominates(a: Any, b: Any) -> bool:
        va = [s * v for s, v in zip(sign, a.values)]
        vb = [s * v for s, v in zip(sign, b.values)]
        return all(x <= y for x, y in zip(va, vb)) and any(x < y for x, y in zip(va, vb))

    return [t for t in trials if not any(dominates(o, t) for o in trials if o is not t)]


def best_trial(study: Study, ostudy: Any) -> Any:
    """The best trial: among the feasible ones (all constraints met, or the least
    violation if none is), the best first objective on the Pareto front."""
    scored = _scored(study, ostudy)
    if not scored:
        return None
    pool = [t for t in scored if _feasible(t)] or sorted(
        scored, key=lambda t: sum(max(c, 0.0) for c in t.user_attrs.get("constraints", [])))[:1]
    front = pareto_front(study, pool)
    s = 1.0 if study.directions[0] == "minimize" else -1.0
    return min(front, key=lambda t: (s * t.values[0], t.number))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dict):  # control.params: an inline table (its keys are names)
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {v!r}")


def scenario_toml(sc: Scenario, header: str) -> str:
    """A scenario file that load_scenario reads back as ``sc`` (checked)."""
    d = sc.to_dict()
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [f"name = {_toml_value(d['name'])}", f"description = {_toml_value(d['description'])}"]
    # every section to_dict gives ([noise] only with noise: it was left out, and a
    # noisy scenario's best.toml did not read back)
    for sec in [k for k, v in d.items() if isinstance(v, dict)]:
        lines += ["", f"[{sec}]"] + [f"{k} = {_toml_value(v)}" for k, v in d[sec].items()]
    for o in d["obstacles"]:
        lines += ["", "[[obstacles]]"] + [f"{k} = {_toml_value(v)}" for k, v in o.items()]
    text = "\n".join(lines) + "\n"
    back = Scenario.from_dict(tomllib.loads(text), "best.toml")
    if back.to_dict() != d:
        raise AssertionError("best.toml does not read back as the scenario it was made from")
    return text


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def write_outputs(study: Study, ostudy: Any, out: Path, figures: bool) -> list[str]:
    """trials.csv, best.toml (and best/<run>.toml with several runs), summary.md
    and (with ``figures``) figures/*.png, each written atomically."""
    from ..records import atomic_write

    trials = ostudy.get_trials(deepcopy=False)
    obj_names = [o.name for o in study.objectives]
    con_names = [c.name for c in study.constraints]
    used = list(dict.fromkeys((m.metric, rid) for m in study.objectives + study.constraints
                              for rid in (m.target or m.runs)))
    seeds = study.seeds > 1
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    spread_cols = (lambda n: [n, f"{n}:std", f"{n}:n"]) if seeds else (lambda n: [n])
    w.writerow(["number", "state", "status", *[c for n in obj_names for c in spread_cols(n)],
                *[c for n in con_names for c in spread_cols(f"constraint:{n}")],
                "feasible", *[p.name for p in study.params],
                *[f"{rid}:{metric}" for metric, rid in used], "duration_s", "reason", "runs",
                "reused"])
    for t in trials:
        ua = t.user_attrs
        vals = list(t.values) if t.values is not None else [None] * len(obj_names)
        cons = _constraint_values(study, t)
        spread = ua.get("spread", {})
        if seeds:  # each value, its std and n (blank where the trial has none)
            vals = [x for v, sn in zip(vals, spread.get("objectives", [[None, None]] * len(vals)))
                    for x in (v, *sn)]
            cons = [x for v, sn in zip(cons, spread.get("constraints",
                                                        [[None, None]] * len(cons)))
                    for x in (v, *sn)]
        metrics = ua.get("metrics", {})
        w.writerow([t.number, t.state.name, ua.get(STATUS, ""), *map(_csv_value, vals),
                    *map(_csv_value, cons),
                    "" if not con_names or "constraints" not in ua else _feasible(t),
                    *[_csv_value(t.params.get(p.name)) for p in study.params],
                    *[_csv_value(metrics.get(rid, {}).get(metric)) for metric, rid in used],
                    _csv_value(ua.get("duration_s")), ua.get("reason", ""),
                    ";".join(ua.get("runs", [])), ";".join(ua.get("reused", []))])
    atomic_write(out / "trials.csv", lambda fh: fh.write(buf.getvalue()), "w")
    written = ["trials.csv"]
    best = best_trial(study, ostudy)
    if best is not None:
        scs = study.trial_scenarios(best.params, best.number)
        feasible = "" if _feasible(best) else " (INFEASIBLE: no trial meets the constraints)"
        for i, (r, sc) in enumerate(zip(study.runs, scs)):
            sc = sc.with_overrides({}, source="best")
            from dataclasses import replace

            sc = replace(sc, name=f"{study.name}-best-{best.number}-{r.folder_name}",
                         description=f"colswarm tune {study.name}: trial {best.number}, run "
                                     f"{r.id}{feasible}")
            header = (f"The best trial of the study {study.name!r} ({study.source}): trial "
                      f"{best.number}{feasible}, run {r.id}.\n"
                      + "\n".join(f"{o.name} = {v!r}" for o, v in zip(study.objectives,
                                                                      best.values))
                      + "\nparameters: " + ", ".join(f"{k} = {v!r}" for k, v in
                                                     best.params.items())
                      + (f"\nThe values are means over {study.seeds} seeds; this file is "
                         "seed offset 0's (its own noise.seed and formation.seed)."
                         if study.seeds > 1 else "")
                      + "\nWritten by `colswarm tune`; `colswarm run` runs it.")
            text = scenario_toml(sc, header)
            if i == 0:
                atomic_write(out / "best.toml", lambda fh, t=text: fh.write(t), "w")
                written.append("best.toml")
            if len(study.runs) > 1:
                (out / "best").mkdir(exist_ok=True)
                atomic_write(out / "best" / f"{r.folder_name}.toml",
                             lambda fh, t=text: fh.write(t), "w")
                written.append(f"best/{r.folder_name}.toml")
    notes: list[str] = []
    figs: list[str] = []
    if figures:
        figs, notes = write_figures(study, ostudy, out)
    md = summary_md(study, ostudy, best, figs, notes)
    atomic_write(out / "summary.md", lambda fh: fh.write(md), "w")
    return written + ["summary.md"] + figs


def summary_md(study: Study, ostudy: Any, best: Any, figs: list[str], notes: list[str]) -> str:
    fin = finished(ostudy)
    all_trials = ostudy.get_trials(deepcopy=False)
    counts = _counts([t.user_attrs.get(STATUS, t.state.name.lower()) for t in all_trials])
    L = [f"# Study {study.name}", ""]
    if study.description:
        L += [study.description, ""]
    L += [f"Study file: `{study.source}`. Storage: `study.db` (Optuna RDB, SQLite). Sampler: "
          f"{study.sampler['kind']} (seed {study.seed}); pruner: {study.pruner['kind']}"
          + (f" at steps {study.pruner['stages']}" if study.pruner["stages"] else "") + ".",
          "",
          f"Runs per trial: {', '.join(r.id for r in study.runs)}. Parameters: "
          + ", ".join(f"`{p.name}` " + (f"in {list(p.choices)}" if p.kind == "choice" else
                                        f"in [{p.low:g}, {p.high:g}]"
                                        + (" (log)" if p.log else "")
                                        + (" (int)" if p.kind == "int" else ""))
                      for p in study.params) + ".",
          "",
          "Objectives: " + "; ".join(
              f"{o.name}: {o.direction} " + (f"the {o.loss} distance of {o.metric} to "
                                             f"{o.target}" if o.target else
                                             f"{o.reduce} of {o.metric} over {', '.join(o.runs)}")
              for o in study.objectives) + "."]
    if study.constraints:
        L += ["", "Constraints: " + "; ".join(
            f"{c.reduce} of {c.metric} over {', '.join(c.runs)} "
            + (f">= {c.ge:g}" if c.ge is not None else f"<= {c.le:g}") for c in study.constraints)
            + "."]
    if study.seeds > 1:
        L += ["", (f"Seeds: every run that noise or a formation jitter makes random is run "
              f"with {study.seeds} seeds (its noise.seed, and formation.seed with a jitter, "
              f"+ 0 .. {study.seeds - 1}: folders `<run>.seedJ`); each objective and "
              "constraint is the mean over them, shown with its sample standard deviation "
              "and n (the Pareto front and trials.csv's per-run metrics: means).")]
    L += ["", f"Trials finished: {len(fin)} (" + ", ".join(f"{n} {k}" for k, n in
                                                         sorted(counts.items())) + ")."]
    if study.constraints:
        scored = _scored(study, ostudy)
        ok = sum(_feasible(t) for t in scored)
        L += ["", f"Feasible (every constraint met): {ok} of {len(scored)} completed trial"
              f"{'s' if len(scored) != 1 else ''}" + (
                  "; the best below is the least infeasible" if scored and not ok else "") + "."]
    if best is None:
        L += ["", "No trial has completed yet: no best.toml."]
    else:
        L += ["", f"## Best: trial {best.number}" + ("" if _feasible(best) else
                                                  " (infeasible: no trial meets the constraints)"),
              "", "| | value |", "|---|---|"]
        spread = best.user_attrs.get("spread", {})
        o_spread = spread.get("objectives", [None] * len(best.values))
        c_spread = spread.get("constraints", [None] * len(study.constraints))
        L += [f"| {o.name} | {_spread_text(v, sp)} |"
              for o, v, sp in zip(study.objectives, best.values, o_spread)]
        L += [f"| constraint {c.name} | {_constraint_text(c, v, m, sp)} |"
              for c, v, m, sp in zip(study.constraints, best.user_attrs.get("constraints", []),
                                     _constraint_values(study, best), c_spread)]
        L += [f"| `{k}` | {_param_text(v)} |" for k, v in best.params.items()]
        L += _resolution(study, ostudy, best)
        L += ["", "`best.toml` holds its scenario" + (" (of its first run; `best/` one per run)"
                                                     if len(study.runs) > 1 else "")
              + ": `colswarm run best.toml` runs it."]
    if len(study.objectives) > 1:
        front = pareto_front(study, [t for t in _scored(study, ostudy) if _feasible(t)])
        L += ["", "## Pareto front (feasible trials)", "",
              "| trial | " + " | ".join(o.name for o in study.objectives) + " |",
              "|---" * (len(study.objectives) + 1) + "|"]
        L += [f"| {t.number} | " + " | ".join(f"{v:.4g}" for v in t.values) + " |"
              for t in sorted(front, key=lambda t: t.values[0])]
    failed = [t for t in all_trials if t.user_attrs.get(STATUS) in ("diverged", "failed")]
    if failed:
        L += ["", "## Failed or diverged trials", ""]
        L += [f"- trial {t.number}: {t.user_attrs.get('reason', '')}" for t in failed]
    if figs or notes:
        L += ["", "## Figures", ""]
        L += [f"![{f}]({f})" for f in figs]
        L += [f"- {n}" for n in notes]
    return "\n".join(L) + "\n"


def _mean_se(t: Any) -> tuple[float, float] | None:
    """A trial's first objective and its standard error over the seeds (std /
    sqrt(n)); None without a spread of n >= 2."""
    sp = t.user_attrs.get("spread", {}).get("objectives")
    if not sp or sp[0][0] is None or not sp[0][1] or sp[0][1] < 2:
        return None
    return float(t.values[0]), float(sp[0][0]) / math.sqrt(sp[0][1])


def _resolution(study: Study, ostudy: Any, best: Any) -> list[str]:
    """With seeds: how many other feasible trials the best one's first objective
    does not tell apart from it, their means within two standard errors (of
    the difference, over the seeds) of the best's; [] without seeds."""
    b = _mean_se(best)
    if study.seeds < 2 or b is None:
        return []
    others = [t for t in _scored(study, ostudy)
              if t.number != best.number and _feasible(t) == _feasible(best)]
    close = [t for t in others if (m := _mean_se(t)) is not None
             and abs(m[0] - b[0]) <= 2.0 * math.hypot(m[1], b[1])]
    name = study.objectives[0].name
    if not others:
        return []
    if not close:
        return ["", (f"No other {'feasible ' if study.constraints else ''}trial's {name} is "
                "within two standard errors of the best's (over the seeds): the seeds tell "
                "it apart.")]
    return ["", (f"{len(close)} of the {len(others)} other "
            f"{'feasible ' if study.constraints else ''}trials have a {name} within two "
            f"standard errors of the best's (over {study.seeds} seeds; e.g. trial "
            f"{close[0].number}, {close[0].values[0]:.4g}): the seeds do not tell them apart "
            "(more seeds, or a larger difference, would).")]


def _constraint_values(study: Study, t: Any) -> list[float | None]:
    """The measures of a trial's constraints (means over the seeds), None where
    it has none: its ``constraint_values``, or (a trial of an older colswarm)
    taken back from Optuna's violations."""
    if not study.constraints:
        return []
    vals = t.user_attrs.get("constraint_values")
    if vals is not None:
        return list(vals)
    viols = t.user_attrs.get("constraints")
    if viols is None:
        return [None] * len(study.constraints)
    return [None if v >= 1e299 else (c.ge - v if c.ge is not None
                                     else float(c.le) + v)  # type: ignore[arg-type]
            for c, v in zip(study.constraints, viols)]


def _spread_text(value: float, spread: Any) -> str:
    """A value to 4 significant digits, with its std and n over seeds when it
    has them: "0.3123 (std 0.012, 3 seeds)"."""
    std, n = spread if spread else (None, None)
    if std is None or not n or n < 2:
        return f"{value:.4g}"
    return f"{value:.4g} (std {std:.2g}, {n} seeds)"


def _constraint_text(c: Measure, violation: float, value: float | None = None,
                     spread: Any = None) -> str:
    """A constraint as its measure and its bound: "-0.3455, needs >= 0 (not met)"
    (Optuna's stored value is the violation, <= 0 when met; ``value``, the
    measure itself, when known; ``spread``, its [std, n] over seeds)."""
    if violation >= 1e299:
        return "no value (a run without it), not met"
    if c.ge is not None:
        rule = f">= {c.ge:g}"
        value = c.ge - violation if value is None else value
    else:
        rule = f"<= {c.le:g}"
        value = float(c.le) + violation if value is None else value  # type: ignore[arg-type]
    return (f"{_spread_text(value, spread)}, needs {rule} "
            f"({'met' if violation <= 0 else 'not met'})")


def _param_text(v: Any) -> str:
    """A parameter's value to 6 significant digits (best.toml holds it in full)."""
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


#: parameter importances from fewer completed trials than this are a rough guide
IMPORTANCE_TRIALS = 20


#: the units of the metrics (axis labels); "L" is a length: "d" when the
#: formation spacing is 1 in every run (as in the paper's scenarios), else "world units"
METRIC_UNITS: dict[str, str] = {
    "steps_done": "steps", "formation_error_mean_end": "L", "formation_error_max_end": "L",
    "head_x_end": "L", "min_obstacle_clearance": "L", "min_robot_distance": "L",
    "contact_steps": "steps", "lateral_reversals": "reversals",
    "reversals_per_robot": "reversals per robot", "oscillation_near": "L",
    "robots_near": "robots", "stagnating_max": "robots", "tail_passed_step": "step",
    "rr_steps": "steps", "ro_steps": "steps", "rr_max": "contacts", "ro_max": "contacts",
    "inside_edge_robot_steps": "robot-steps", "inside_centre_robot_steps": "robot-steps",
    "inside_edge_robots": "robots", "inside_centre_robots": "robots",
    "deepest_penetration": "L", "inside_steps": "steps",
}
#: the narrowest panel of slice.png, inches, and the least height of a row
SLICE_PANEL = 2.3
SLICE_MIN = 1.6
SLICE_ROW = 1.9
#: the default width of tune's figures, inches (a journal page: viz.plots.PAGE_WIDTH)
FIGURE_WIDTH = 7.16


def _length_unit(study: Study) -> str:
    d = {Scenario.from_dict(r.scenario).formation.spacing for r in study.runs}
    return "d" if d == {1.0} else "world units"


def _axis_label(study: Study, m: Measure, suffix: str = "") -> str:
    """An objective's axis label: its name, what it is (``suffix`` after it),
    and its unit."""
    if m.target is not None:
        return f"{m.name}{suffix} ({m.loss} loss of {m.metric})"
    unit = METRIC_UNITS.get(m.metric, "")
    unit = _length_unit(study) if unit == "L" else unit
    what = m.metric if m.name == m.metric else f"{m.name}: {m.metric}"
    if len(m.runs) > 1:
        what += f", {m.reduce} over runs"
    return f"{what}{suffix} ({unit})" if unit else what + suffix


def _wrap(text: str, width_in: float, size_pt: float = 8.0) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``size_pt``
    (measured: viz.plots.wrap)."""
    from ..viz.plots import wrap

    return wrap(text, size_pt, max(width_in, 0.5))


def _importances(study: Study, scored: list[Any]) -> tuple[dict[str, float], str]:
    """Optuna's parameter importances for the first objective over ``scored``
    (the completed, unpenalised trials), and the method's name: PED-ANOVA,
    Optuna's default evaluator (the same on every machine: fANOVA would need
    scikit-learn), on the first objective made lower-is-better."""
    import optuna
    from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

    evaluator, method = PedAnovaImportanceEvaluator(), "PED-ANOVA"
    sign = 1.0 if study.directions[0] == "minimize" else -1.0
    quiet = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    try:
        mem = optuna.create_study(directions=study.directions)  # type: ignore[arg-type]
    finally:
        optuna.logging.set_verbosity(quiet)
    mem.add_trials(scored)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        imp = get_param_importances(mem, evaluator=evaluator,
                                    target=lambda t: sign * t.values[0])
    return dict(imp), method


def tune_figures(study: Study, ostudy: Any,
                 width: float = FIGURE_WIDTH) -> tuple[dict[str, Any], list[str]]:
    """The study's figures as matplotlib Figures on their own Agg canvas (no
    pyplot: the caller's backend, rcParams and open figures are left alone),
    ``width`` inches wide, at most 9 in tall: {file name: Figure}, and a note
    for each figure left out.

    history.png (history_NAME.png per objective with several): each completed
    trial's value, feasible and infeasible apart, with the best feasible value
    so far (and the std over seeds as error bars); importances.png (>= 2
    parameters, >= 4 completed trials; PED-ANOVA); slice.png: the first objective against
    each parameter, a panel each; intermediate.png (with a pruner): the first
    objective at each stage, completed and pruned trials apart; pareto.png (2
    or 3 objectives): the trials and the feasible Pareto front, a panel per
    pair of objectives."""
    from ..viz.plots import _RC, Figures

    scored = _scored(study, ostudy)
    figs: dict[str, Any] = {}
    notes: list[str] = []
    if not scored:
        return figs, ["no figures: no trial has completed yet"]
    names = [o.name for o in study.objectives]
    feas = [t for t in scored if _feasible(t)]
    infeas = [t for t in scored if not _feasible(t)]
    constrained = bool(study.constraints)
    feasible_label = "feasible trial" if constrained else "trial"
    with Figures.rc_context(_RC), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for i, o in enumerate(study.objectives):
            fname = "history.png" if len(names) == 1 else f"history_{o.name}.png"
            figs[fname] = _history(study, i, feas, infeas, feasible_label, width)
        if len(study.params) >= 2 and len(scored) >= 4:
            try:
                imp, method = _importances(study, scored)
                figs["importances.png"] = _importance_figure(study, imp, method, len(scored),
                                                             width)
                if len(scored) < IMPORTANCE_TRIALS:
                    notes.append(f"importances.png is from {len(scored)} completed trials, "
                                 f"fewer than {IMPORTANCE_TRIALS}: a rough guide, not a ranking "
                                 "to rely on")
            except Exception as e:  # noqa: BLE001 - Optuna cannot rank them: a note
                notes.append(f"importances.png not drawn: {type(e).__name__}: "
                             f"{(str(e).splitlines() or [''])[0]}")
        else:
            notes.append("importances.png not drawn: it needs >= 2 parameters and >= 4 "
                         f"completed trials ({len(study.params)} parameter(s), {len(scored)} "
                         "trial(s))")
        fig, shown = _slice(study, feas, infeas, feasible_label, width)
        figs["slice.png"] = fig
        if shown < len(study.params):
            notes.append(f"slice.png shows the first {shown} of the {len(study.params)} "
                         "parameters (the panels that fit a page)")
        if study.pruner["stages"]:
            figs["intermediate.png"] = _intermediate(study, ostudy, width)
        if len(names) in (2, 3):
            figs["pareto.png"] = _pareto(study, feas, infeas, width)
        elif len(names) > 3:
            notes.append("pareto.png not drawn: a Pareto front is drawn for 2 or 3 objectives")
    return figs, notes


def _single_height(width: float) -> float:
    """The height of a one-panel figure ``width`` inches wide (room for its
    title, legend below and a y label of up to three lines)."""
    return min(9.0, max(3.0, 0.55 * width))


def _spread_of(t: Any, i: int) -> float:
    sp = t.user_attrs.get("spread", {}).get("objectives")
    std = sp[i][0] if sp else None
    return float(std) if std is not None else 0.0


def _history(study: Study, i: int, feas: list[Any], infeas: list[Any], feasible_label: str,
             width: float) -> Any:
    from ..viz.plots import Figures

    o = study.objectives[i]
    fig, ax = Figures.subplots(figsize=(width, _single_height(width)),
                               layout="constrained")
    seeds = study.seeds > 1
    for group, label, style in ((feas, feasible_label, {"fmt": "o", "color": "C0"}),
                                (infeas, "infeasible trial", {"fmt": "x", "color": "0.55"})):
        if not group:
            continue
        x = [t.number for t in group]
        y = [t.values[i] for t in group]
        if seeds:
            ax.errorbar(x, y, yerr=[_spread_of(t, i) for t in group], ms=3.5, lw=0,
                        elinewidth=0.8, capsize=2,
                        label=f"{label} (mean and std over {study.seeds} seeds)", **style)
        else:
            ax.plot(x, y, style["fmt"], color=style["color"], ms=3.5, label=label)
    if feas:
        s = 1.0 if o.direction == "minimize" else -1.0
        order = sorted(feas, key=lambda t: t.number)
        best, xs, ys = math.inf, [], []
        for t in order:
            best = min(best, s * t.values[i])
            xs.append(t.number)
            ys.append(s * best)
        ax.step(xs, ys, where="post", color="C1",
                label="best feasible so far" if study.constraints else "best so far")
    _maybe_log(ax, "y", [t.values[i] for t in feas + infeas])
    ax.set_xlabel("trial number")
    ax.set_ylabel(_wrap(_axis_label(study, o), _single_height(width) - 1.2))
    fig.suptitle(_wrap(f"{o.name} ({o.direction}) over the trials of {study.name}",
                       width - 0.4, 9.0))
    _legend_below(fig, ax, width)
    return fig


def _legend_below(fig: Any, ax: Any, width: float) -> None:
    """The axes' legend below it, outside (over none of its points or bars)."""
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="outside lower center",
                   ncols=_legend_cols(labels, width))


def _maybe_log(ax: Any, axis: str, values: list[float]) -> None:
    """A log scale for positive values spanning more than three decades."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) and (v > 0).all() and v.max() / v.min() > 1e3:
        (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
        _log_ticks(ax.yaxis if axis == "y" else ax.xaxis, 1.5, float(v.min()), float(v.max()))


def _log_ticks(axis: Any, length_in: float, lo: float | None = None,
               hi: float | None = None) -> None:
    """A log axis' labels as plain numbers ("0.05"), at 1, 2, 5 x 10^n, or 1, 3
    x 10^n, or powers of ten, whichever leave about half an inch for each
    along the axis' ``length_in`` inches over [lo, hi] (matplotlib's default
    labels the minor ticks of a short range "2x10^-2", "3x10^-2", ..., which
    touch on a narrow panel)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    if lo is None or hi is None:
        lo, hi = axis.get_view_interval()
    decades = math.log10(hi / lo) if lo and hi and lo > 0 and hi > lo else 1.0
    per_decade = length_in / max(decades, 1e-9) / 0.5
    subs = (1.0, 2.0, 5.0) if per_decade >= 3 else (1.0, 3.0) if per_decade >= 2 else (1.0,)
    axis.set_major_locator(LogLocator(base=10.0, subs=subs,
                                      numticks=max(2, int(length_in / 0.5))))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _importance_figure(study: Study, imp: dict[str, float], method: str, n: int,
                       width: float) -> Any:
    from ..viz.plots import Figures

    names = list(imp)[::-1]  # the most important on top
    height = min(9.0, max(2.2, 1.0 + 0.28 * len(names)))
    fig, ax = Figures.subplots(figsize=(width, height), layout="constrained")
    ax.barh(range(len(names)), [imp[k] for k in names], color="C0",
            label=f"importance for {study.objectives[0].name}")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel(_wrap(f"importance ({method}, normalised to sum 1)", 0.55 * width))
    fig.suptitle(_wrap(f"Parameter importances for {study.objectives[0].name} ({n} completed "
                       f"trials{'; a rough guide' if n < IMPORTANCE_TRIALS else ''})",
                       width - 0.4, 9.0))
    ax.legend(loc="lower right")
    return fig


def _param_values(p: Param, group: list[Any]) -> list[Any]:
    vals = [t.params.get(p.name) for t in group]
    return [str(v) for v in vals] if p.kind == "choice" else vals


def _slice(study: Study, feas: list[Any], infeas: list[Any], feasible_label: str,
           width: float) -> tuple[Any, int]:
    """slice.png: the first objective against each parameter; the number of
    parameters shown (the panels that fit 9 in)."""
    from ..viz.plots import Figures, text_width

    n = len(study.params)
    rows_fit = int((9.0 - 0.8) // SLICE_ROW)
    # panels SLICE_PANEL wide, or narrower (down to SLICE_MIN) where the rows
    # that fit 9 in would not hold them all
    ncols = max(1, min(n, max(int(width // SLICE_PANEL), math.ceil(n / rows_fit)),
                       int(width // SLICE_MIN)))
    shown = min(n, ncols * rows_fit)
    nrows = math.ceil(shown / ncols)
    fig, axes = Figures.subplots(nrows, ncols, figsize=(width, min(9.0, 0.8 + SLICE_ROW * nrows)),
                                 layout="constrained", squeeze=False)
    o = study.objectives[0]
    for k, ax in enumerate(axes.flat):
        if k >= shown:
            ax.set_visible(False)
            continue
        p = study.params[k]
        if p.kind == "choice":  # every choice on the axis, in the file's order
            ax.plot([str(c) for c in p.choices], [math.nan] * len(p.choices), lw=0)
        for group, label, fmt, color in ((feas, feasible_label, "o", "C0"),
                                         (infeas, "infeasible trial", "x", "0.55")):
            if group and study.seeds > 1:  # the std over the seeds as error bars
                ax.errorbar(_param_values(p, group), [t.values[0] for t in group],
                            yerr=[_spread_of(t, 0) for t in group], fmt=fmt, ms=3,
                            elinewidth=0.6, capsize=1.5, color=color,
                            label=f"{label} (mean and std over {study.seeds} seeds)")
            elif group:
                ax.plot(_param_values(p, group), [t.values[0] for t in group], fmt, ms=3,
                        color=color, label=label)
        if p.log:
            ax.set_xscale("log")
            _log_ticks(ax.xaxis, width / ncols - 0.5, p.low, p.high)
        elif p.kind == "choice" and sum(text_width(str(c), 7.0) + 0.15 for c in p.choices) > \
                width / ncols - 0.5:  # choices that would not fit side by side
            ax.tick_params(axis="x", labelrotation=90)
        _maybe_log(ax, "y", [t.values[0] for t in feas + infeas])
        ax.set_xlabel(_wrap(p.name, width / ncols - 0.3))
        if k % ncols == 0:
            ax.set_ylabel(_wrap(_axis_label(study, o), SLICE_ROW - 0.3))
    # one legend for the panels, below them (over none of their points)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=_legend_cols(labels, width))
    fig.suptitle(_wrap(f"{o.name} against each parameter ({len(feas) + len(infeas)} completed "
                       "trials)", width - 0.4, 9.0))
    return fig, shown


def _legend_cols(labels: list[str], width: float) -> int:
    """The most columns in which a legend's entries (7 pt) fit side by side in
    ``width`` inches (measured: viz.plots.legend_columns)."""
    from ..viz.plots import legend_columns

    return legend_columns(labels, 7.0, width - 0.2)


def _intermediate(study: Study, ostudy: Any, width: float) -> Any:
    from ..viz.plots import Figures

    fig, ax = Figures.subplots(figsize=(width, _single_height(width)),
                               layout="constrained")
    groups = {"complete": ("completed trial", "C0"), "pruned": ("pruned trial", "C3")}
    counts = {k: 0 for k in groups}
    for t in ostudy.get_trials(deepcopy=False):
        status = t.user_attrs.get(STATUS)
        if status not in groups or not t.intermediate_values:
            continue
        steps = sorted(t.intermediate_values)
        label, color = groups[status]
        ax.plot(steps, [t.intermediate_values[k] for k in steps], "o-", ms=2.5, lw=0.8,
                color=color, alpha=0.7, label=label if not counts[status] else "_nolegend_")
        counts[status] += 1
    for h in ax.get_legend_handles_labels()[0]:  # each group's count in its entry
        status = "complete" if h.get_label() == "completed trial" else "pruned"
        h.set_label(f"{h.get_label()}s ({counts[status]})")
    o = study.objectives[0]
    ax.set_xlabel("step k (a stage of the pruner)")
    ax.set_ylabel(_wrap(_axis_label(study, o, " so far"), _single_height(width) - 1.2))
    fig.suptitle(_wrap(f"{o.name} at the pruner's stages ({study.pruner['kind']})",
                       width - 0.4, 9.0))
    if any(counts.values()):
        _legend_below(fig, ax, width)
    return fig


def _pareto(study: Study, feas: list[Any], infeas: list[Any], width: float) -> Any:
    from ..viz.plots import Figures

    objs = study.objectives
    pairs = [(0, 1)] if len(objs) == 2 else [(0, 1), (0, 2), (1, 2)]
    ncols = 1 if len(pairs) == 1 else max(1, min(3, int(width // SLICE_PANEL)))
    nrows = math.ceil(len(pairs) / ncols)
    panel_h = min(0.75 * width / ncols, 3.6)
    fig, axes = Figures.subplots(nrows, ncols, figsize=(width, min(9.0, 0.6 + panel_h * nrows)),
                                 layout="constrained", squeeze=False)
    front = pareto_front(study, feas)
    others = [t for t in feas if t not in front]
    for k, ax in enumerate(axes.flat):
        if k >= len(pairs):
            ax.set_visible(False)
            continue
        a, b = pairs[k]
        for group, label, fmt, color in (
                (others, "feasible trial" if study.constraints else "trial", "o", "C0"),
                (infeas, "infeasible trial", "x", "0.55")):
            if group:
                ax.plot([t.values[a] for t in group], [t.values[b] for t in group], fmt, ms=3,
                        color=color, label=label)
        if front:
            pts = sorted((t.values[a], t.values[b]) for t in front)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "D", ms=4, color="C1",
                    label="Pareto front" + (" (feasible)" if study.constraints else ""))
        ax.set_xlabel(_wrap(_axis_label(study, objs[a]), width / ncols - 1.0))
        ax.set_ylabel(_wrap(_axis_label(study, objs[b]), panel_h - 0.3))
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=_legend_cols(labels, width))
    fig.suptitle(_wrap(f"Pareto front of {study.name} ({len(feas) + len(infeas)} completed "
                       "trials" + (f", {len(feas)} feasible" if study.constraints else "") + ")",
                       width - 0.4, 9.0))
    return fig


def write_figures(study: Study, ostudy: Any, out: Path) -> tuple[list[str], list[str]]:
    """figures/*.png of ``tune_figures`` (history, importances, slice, intermediate
    values with a pruner, Pareto front with 2 or 3 objectives), each written
    atomically.  Returns the files written and a note for each figure left
    out.  The caller's matplotlib backend and rcParams are left alone."""
    from ..records import atomic_write
    from ..viz.plots import _RC, Figures

    (out / "figures").mkdir(exist_ok=True)
    written: list[str] = []
    try:
        figs, notes = tune_figures(study, ostudy)
    except Exception as e:  # noqa: BLE001 - a figure that cannot be drawn is a note
        first = (str(e).splitlines() or [""])[0]
        return written, [f"figures not drawn: {type(e).__name__}: {first}"]
    for name, fig in figs.items():
        try:
            with Figures.rc_context(_RC):
                atomic_write(out / "figures" / name,
                             lambda fh, f=fig: f.savefig(fh, format="png", dpi=150))
            written.append(f"figures/{name}")
        except Exception as e:  # noqa: BLE001
            notes.append(f"{name} not drawn: {type(e).__name__}: "
                         f"{(str(e).splitlines() or [''])[0]}")
    return written, notes
