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
    "control.theta_s" = { start = "pi/6", stop = "pi/2", step = "pi/6" }

A range includes its stop unless ``endpoint = false``: ``{start, stop, num}``
is ``np.linspace(start, stop, num, endpoint=...)``; ``{start, stop, step}`` is
start, start + step, ... up to stop, which it includes when stop lies on that
grid (within 1e-9 step), each value ``start + i * step`` computed from start
(as ``np.linspace`` computes its values, never accumulated), the last one stop
itself: ``{start = "pi/6", stop = "pi/2", step = "pi/6"}`` is exactly
``math.pi / 6, math.pi / 3, math.pi / 2``.  Numbers in a range,
and values of a float field anywhere in a sweep or scenario file, may be
expressions (``"pi/3"``: numbers, pi, + - * /, parentheses; colswarm.expr).
    [[cases]]                       # or an explicit list of cases (not with [axes])
    "obstacles.0.ko" = 1000

Every case is (pattern, seed, one combination of the axes or one listed case)
and writes its own run folder ``OUT/cases/<id>/``; ``OUT/results.csv`` has one
row per case (the value of every override and every axis it used, summary
metrics, wall time, status, and whether it was reused) and is rewritten as
cases finish.  Rerunning a sweep into the same folder reuses a case only if
its folder holds an ended run (complete or diverged: both are deterministic)
made from the same inputs, by the content key of colswarm.records.run_key;
every other case (missing, interrupted, failed, or made from other inputs,
e.g. after the overrides were edited) is run again over its folder.  A case
that raises is recorded as failed with its error; the others go on.

A sweep has at most MAX_CASES (100,000) cases: patterns x seeds x the product
of the axes' lengths (or the listed cases); the count is checked before any
list of values or cases is made, so a slip such as ``num = 100000000`` fails
at once.  The no-obstacle twins are not counted: a sweep runs at most as many
again (one per distinct obstacle-free configuration).  colswarm compare has
the same limit on scenes x patterns x seeds.  A field is set in one place
only: an axis that an override also sets, a listed case's or an axis's
``control.pattern`` (the patterns set it) or ``formation.seed`` beside
``seeds`` are refused, naming the key (a listed case may replace an override:
the override is its default).  A case folder holding a file colswarm did not
write is never run over: the case fails naming the folder and the file, and
runs again once the file is moved away.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, ScenarioError, load_scenario, read_toml
from ..expr import GRAMMAR, ExprError, number
from ..measures import CONTACT_MEASURES, contact_measures
from ..patterns import PATTERNS
from ..spec import Spec, _f, build_table, schema_rows
from ..tables import mean_std

#: The most cases one sweep may have (the product of the axes' lengths, or the
#: number of listed cases, x patterns x seeds).  Each case is a resolved scenario
#: in memory and a run folder on disk: an axis of 10^8 values grew past 6 GB
#: before a single case ran.  Split a larger study into several sweeps.
MAX_CASES = 100_000
SUMMARY = ("steps_done", "formation_error_mean_end", "formation_error_max_end", "head_x_end",
           "Vg_end", "min_obstacle_clearance", "min_robot_distance", "contact_steps",
           "max_spectral_radius", *CONTACT_MEASURES)
#: results.csv's columns relative to each case's no-obstacle twin (see Sweep.twins):
#: the twin's end formation error, and the case's minus the twin's ("excess": what
#: the obstacles left of the formation error, not the common target's compression)
RELATIVE = ("formation_error_mean_end_no_obstacles", "formation_error_mean_end_excess",
            "formation_error_max_end_no_obstacles", "formation_error_max_end_excess")


#: the largest stability stride (the longest run's steps, config's run.steps limit)
MAX_STRIDE = 10_000_000
#: a scenario file's name: a string that is not blank and holds no NUL
_FILE_NAME = r"(?s)(?=.*\S)[^\x00]*"


@dataclass(frozen=True, kw_only=True)
class SweepFile:
    """A sweep file's keys, as read and checked (``build_table``: an unknown key,
    a wrong type or range is a one-line error naming the key); the format is in
    this module's docstring and in ``schema_markdown``."""

    name: str = _f("", "str", "the sweep's name (default: the file's stem)")
    description: str = _f("", "str", "one line about the sweep (not used by its runs)")
    base: str = _f(MISSING, "str", "the base scenario file, relative to the sweep file",
                   match=_FILE_NAME, noun="the name of a scenario file (a string)")
    patterns: tuple[str, ...] | None = _f(
        None, "list", "the patterns of every case (default: the base scenario's)",
        item=Spec("str", "", choices=tuple(PATTERNS)), nonempty=True, distinct=True)
    seeds: tuple[int, ...] | None = _f(
        None, "list", "formation.seed values, each a case of every combination (default: "
        "the base's seed, one case)", item=Spec("int", "", ge=0), nonempty=True, distinct=True)
    stability_every: int = _f(0, "int", "> 0: the stability analysis every K steps; 0: none",
                              ge=0, le=MAX_STRIDE)
    overrides: Mapping[str, Any] | None = _f(
        None, "table", "dotted scenario fields set in every case (\"run.steps\" = 300)",
        noun="a table of dotted fields")
    axes: Mapping[str, Any] | None = _f(
        None, "table", "dotted scenario fields, each a list of values or a range {start, "
        "stop, step} or {start, stop, num} (optional endpoint = false): the cases are their "
        "product (not with cases)", noun="a table of dotted fields")
    cases: tuple[dict[str, Any], ...] | None = _f(
        None, "list", "an explicit list of cases ([[cases]]), each a table of dotted fields "
        "(not with axes)", item=Spec("table", ""), nonempty=True,
        noun="a non-empty array of tables")


SWEEP_KEYS = tuple(f.name for f in fields(SweepFile))


def schema_markdown() -> str:
    """The sweep file's keys as a markdown table (as config.schema_markdown
    documents the scenario's)."""
    return "\n".join(schema_rows([("", SweepFile)]))


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep: a pattern and one combination of the axes (or a listed case).

    Attributes
    ----------
    id : str
        Its folder name under ``OUT/cases/`` (pattern and parameters).
    pattern : str
        "a" .. "e".
    params : dict
        Its dotted overrides (axes or listed fields, and ``formation.seed``).
    scenario : dict
        The resolved scenario (``Scenario.to_dict``).
    twin : str
        The id of its no-obstacle twin (``Sweep.twins``); "" if it has no
        obstacles.

    Examples
    --------
    >>> from colswarm.experiments.sweep import load_sweep
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # 40 d before one obstacle
    >>> _ = (folder / "s.toml").write_text(f'''
    ... base = "{base}"
    ... patterns = ["a", "e"]
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... "run.steps" = 4
    ... [axes]
    ... "obstacles.0.ko" = [1000.0, 2000.0]
    ... ''')
    >>> case = load_sweep(folder / "s.toml").cases[0]
    >>> case.id, case.pattern, case.params, case.twin
    ('a__obstacles.0.ko=1000.0', 'a', {'obstacles.0.ko': 1000.0}, 'a')
    >>> case.scenario["formation"]["ranks"], case.scenario["obstacles"][0]["ko"]
    (3, 1000.0)
    """

    id: str
    pattern: str
    params: dict[str, Any]  # the dotted overrides of this case (axes or listed), and the seed
    scenario: dict[str, Any]  # the resolved scenario
    twin: str = ""  # the id of its no-obstacle twin (Sweep.twins); "" if it has no obstacles

    def key(self, stability_every: int | None) -> str:
        """The content key its run folder must record to be reused (``colswarm.records.run_key``).

        Parameters
        ----------
        stability_every : int or None
            The stability stride the case runs with (part of the key).

        Returns
        -------
        str
            A hex digest of the scenario, the steps, strides and code version.

        Examples
        --------
        >>> from colswarm.experiments.sweep import load_sweep
        >>> import os, tempfile
        >>> from pathlib import Path
        >>> folder = Path(tempfile.mkdtemp())
        >>> base = os.path.abspath("scenarios/stability.toml")   # 40 d before one obstacle
        >>> _ = (folder / "s.toml").write_text(f'''
        ... base = "{base}"
        ... patterns = ["a", "e"]
        ... [overrides]
        ... "formation.ranks" = 3
        ... "formation.files" = 3
        ... "run.steps" = 4
        ... [axes]
        ... "obstacles.0.ko" = [1000.0, 2000.0]
        ... ''')
        >>> a, b = load_sweep(folder / "s.toml").cases[:2]
        >>> a.key(None) == a.key(None), a.key(None) == a.key(10), a.key(None) == b.key(None)
        (True, False, False)
        """
        from ..records import run_key

        return run_key(Scenario.from_dict(self.scenario), stability_every=stability_every)


@dataclass(frozen=True)
class Sweep:
    """A sweep file, read and resolved: its cases and their no-obstacle twins.

    Attributes
    ----------
    name : str
        The sweep's name (default: the file's stem).
    cases : tuple of SweepCase
        Every (pattern, seed, combination) case, each a resolved scenario.
    param_names : tuple of str
        The parameter columns of results.csv: every override, axis or
        listed field, and the seed.
    stability_every : int or None
        The stability stride (steps), None for no analysis.
    twins : tuple of SweepCase
        One run without obstacles per distinct non-obstacle configuration
        of the cases (``OUT/twins/<id>/``), the reference of the
        ``*_no_obstacles`` columns.

    Examples
    --------
    >>> from colswarm.experiments.sweep import load_sweep
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # 40 d before one obstacle
    >>> _ = (folder / "s.toml").write_text(f'''
    ... base = "{base}"
    ... patterns = ["a", "e"]
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... "run.steps" = 4
    ... [axes]
    ... "obstacles.0.ko" = [1000.0, 2000.0]
    ... ''')
    >>> sw = load_sweep(folder / "s.toml")
    >>> len(sw.cases), [t.id for t in sw.twins]     # 2 patterns x 2 ko; a twin per pattern
    (4, ['a', 'e'])
    >>> sw.param_names
    ('formation.ranks', 'formation.files', 'run.steps', 'obstacles.0.ko')
    """

    name: str
    cases: tuple[SweepCase, ...]
    param_names: tuple[str, ...]  # the results.csv columns: every override, axis or listed field
    stability_every: int | None
    #: one run without obstacles per distinct non-obstacle configuration of the
    #: cases (OUT/twins/<id>/), the reference of the *_no_obstacles columns
    twins: tuple[SweepCase, ...] = ()


def _axis(key: str, spec: Any, where: str) -> tuple[int, Callable[[], list[Any]]]:
    """The number of values of an axis, and a function that makes them: the count
    is known (and checked against MAX_CASES) before a list of that length exists."""
    if isinstance(spec, list):
        if not spec:
            raise ScenarioError(f"{where}: axes.{key}: an empty list")
        return len(spec), lambda: spec
    if isinstance(spec, dict):
        allowed = {"start", "stop", "step", "num", "endpoint"}
        bad = set(spec) - allowed
        if bad or not {"start", "stop"} <= set(spec) or ("step" in spec) == ("num" in spec):
            raise ScenarioError(f"{where}: axes.{key}: a range is {{start, stop, step}} or "
                                "{start, stop, num}, with an optional endpoint = true/false")
        endpoint = spec.get("endpoint", True)
        if not isinstance(endpoint, bool):
            raise ScenarioError(f"{where}: axes.{key}.endpoint: must be true or false")
        vals: dict[str, Any] = {}
        for name in ("start", "stop", "step"):
            v = spec.get(name, 1)
            if isinstance(v, str):
                try:
                    v = number(v)
                except ExprError as e:
                    raise ScenarioError(f"{where}: axes.{key}.{name}: must be a finite number "
                                        f"or an expression of {GRAMMAR}: {e}") from None
            if isinstance(v, (np.integer, np.floating)):  # the Python API's numpy scalars
                v = v.item()
            if isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_INT:
                raise ScenarioError(f"{where}: axes.{key}.{name}: an integer of {v.bit_length()} "
                                    "bits, beyond the 64-bit integers (|value| <= 2**63 - 1)")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScenarioError(f"{where}: axes.{key}.{name}: must be a finite number")
            vals[name] = v
        start, stop, step = vals["start"], vals["stop"], vals["step"]
        ints = all(isinstance(vals[n], int) for n in ("start", "stop", "step"))
        if "num" in spec:
            num = spec["num"]
            if isinstance(num, np.integer):
                num = int(num)
            if isinstance(num, bool) or not isinstance(num, int) or num < 1:
                raise ScenarioError(f"{where}: axes.{key}.num: must be an integer >= 1")
            return num, lambda: [float(v) for v in np.linspace(start, stop, num,
                                                                endpoint=endpoint)]
        if step == 0 or (stop - start) / step < 0:
            raise ScenarioError(f"{where}: axes.{key}.step: must go from start to stop")
        # the number of grid points start + i step up to stop (stop counts as on the
        # grid within 1e-9 step); a quotient too large for a float (1e308 / 1e-308)
        # is counted exactly instead
        span = (stop - start) / step + 1e-9
        if math.isfinite(span):
            count = math.floor(span) + 1
            on_grid = abs(span - 1e-9 - round(span - 1e-9)) <= 1e-9
        else:
            q = (Fraction(stop) - Fraction(start)) / Fraction(step)
            count, on_grid = math.floor(q) + 1, q.denominator == 1
        if on_grid and not endpoint:
            count -= 1
            if count < 1:
                raise ScenarioError(f"{where}: axes.{key}: endpoint = false leaves no value")
        if ints:
            return count, lambda: [int(start + i * step) for i in range(count)]
        # each value start + i step computed from start (not accumulated, as
        # np.linspace does), and a grid that reaches stop ends on stop itself:
        # {start = "pi/6", stop = "pi/2", step = "pi/6"} is pi/6, pi/3, pi/2 exactly
        def make() -> list[Any]:
            vals = [float(start + i * step) for i in range(count)]
            if on_grid and endpoint:
                vals[-1] = float(stop)
            return vals

        return count, make
    raise ScenarioError(f"{where}: axes.{key}: must be a list or a range table")


def _values(key: str, spec: Any, where: str) -> list[Any]:
    """The values of one axis (refused above MAX_CASES values)."""
    count, make = _axis(key, spec, where)
    if count > MAX_CASES:
        raise ScenarioError(f"{where}: axes.{key}: {count} values, above the limit of "
                            f"{MAX_CASES} cases a sweep (colswarm.experiments.sweep.MAX_CASES)")
    return make()


def _dotted(data: dict[str, Any], key: str) -> Any:
    """The value at a dotted field of a resolved scenario ("obstacles.2.ko")."""
    node: Any = data
    try:
        for part in key.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
    except (KeyError, IndexError, ValueError, TypeError):
        # a field to_dict leaves out at its default (formation.shape = "grid",
        # formation.half_angle = 45): the value the case used; else a field
        # another case has (a listed case that replaced the obstacle list)
        return _default(data, key)
    return node


def _default(data: dict[str, Any], key: str) -> Any:
    """The default of the dataclass field at dotted ``key`` (a section's field,
    or a field of an obstacle the case has), "" for anything else."""
    from dataclasses import MISSING, fields

    from ..config import _SECTIONS, ObstacleConfig

    parts = key.split(".")
    cls: Any = None
    if len(parts) == 2 and parts[0] in _SECTIONS:
        cls = _SECTIONS[parts[0]]
    elif len(parts) == 3 and parts[0] == "obstacles" and parts[1].isdecimal() \
            and int(parts[1]) < len(data.get("obstacles", [])):
        cls = ObstacleConfig
    for f in fields(cls) if cls is not None else ():
        if f.name == parts[-1] and f.default is not MISSING:
            return list(f.default) if isinstance(f.default, tuple) else f.default
    return ""


def _case_id(pattern: str, params: dict[str, Any]) -> str:
    # repr keeps every digit of a float, so close values never share a folder
    parts = [pattern] + [f"{k}={v!r}" for k, v in params.items()]
    return re.sub(r"[^A-Za-z0-9_.=+-]", "_", "__".join(parts))


def load_sweep(path: Path, progress: bool = False) -> Sweep:
    """Read and validate a sweep file and resolve every case, each validated like a scenario file.

    Nothing is created, so a caller can refuse a bad sweep before making any
    folder.  The file's format is in this module's docstring.

    Parameters
    ----------
    path : path
        The sweep file (TOML); its ``base`` is relative to it.
    progress : bool
        Show a progress bar (stderr) while the cases are resolved, for a
        sweep of PROGRESS_CASES cases or more (a minute or two at 90,000).

    Returns
    -------
    Sweep
        Its cases (patterns x seeds x the product of the axes, or the
        listed cases) and their no-obstacle twins.

    Raises
    ------
    ScenarioError
        One line naming the file and the key: an unknown key, a wrong type,
        a bad range, a field set in two places, more than MAX_CASES cases,
        or a case that is not a valid scenario.

    Examples
    --------
    >>> from colswarm.experiments.sweep import load_sweep
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # 40 d before one obstacle
    >>> _ = (folder / "s.toml").write_text(f'''
    ... base = "{base}"
    ... patterns = ["a", "e"]
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... "run.steps" = 4
    ... [axes]
    ... "obstacles.0.ko" = [1000.0, 2000.0]
    ... ''')
    >>> sw = load_sweep(folder / "s.toml")
    >>> sw.name, [c.id for c in sw.cases][:2]
    ('s', ['a__obstacles.0.ko=1000.0', 'e__obstacles.0.ko=1000.0'])
    >>> _ = (folder / "bad.toml").write_text(f'''
    ... base = "{base}"
    ... paterns = ["a"]
    ... ''')
    >>> load_sweep(folder / "bad.toml")
    Traceback (most recent call last):
    ...
    colswarm.config.ScenarioError: .../bad.toml: paterns: unknown key (allowed: name, ...)
    """
    path = Path(path)
    where = str(path)
    sf, base = _read_sweep(path)
    patterns, seeds = sf.patterns or [base.control.pattern], sf.seeds
    overrides = dict(sf.overrides or {})
    _claim_all(sf, overrides, where)
    # a relative formation.path of the sweep file is taken from its folder
    base = base.with_overrides(overrides, source=f"{where}: overrides", base=path.parent)
    combos, total = _combos(sf, len(patterns), where)
    cases = []
    # the columns of results.csv: every override (the same for every case unless a
    # listed case sets it too), then the axes, listed fields and the seed
    names: dict[str, None] = dict.fromkeys(overrides)
    bar = _progress(progress and total >= PROGRESS_CASES, total, f"reading {path.name}")
    try:
        for combo in combos:
            for seed in (seeds or [None]):
                params = dict(combo)
                if seed is not None:
                    params["formation.seed"] = seed
                names.update(dict.fromkeys(params))
                for p in patterns:
                    cases.append(_case(base, p, params, path))
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    seen: dict[str, SweepCase] = {}
    for c in cases:
        other = seen.setdefault(c.id, c)
        if other is not c:
            raise ScenarioError(f"{where}: two cases have the same parameters "
                                f"({_short(c.id)}): each combination once")
    cases, twins = _with_twins(cases)
    return Sweep(sf.name or path.stem, tuple(cases), tuple(names), sf.stability_every or None,
                 twins)


def _read_sweep(path: Path) -> tuple[SweepFile, Scenario]:
    """A sweep file's table, checked key by key, and its base scenario."""
    where = str(path)
    _check_file(path, "sweep file")
    data = read_toml(path, "sweep file")
    try:
        sf: SweepFile = build_table(SweepFile, data, "")
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None
    if sf.axes is not None and sf.cases is not None:
        raise ScenarioError(f"{where}: give [axes] or [[cases]], not both")
    try:
        base = load_scenario(path.parent / sf.base)
    except ScenarioError as e:  # naming the sweep file too: which base, read from where
        raise ScenarioError(f"{where}: base: {e}") from None
    return sf, base


def _claim_all(sf: SweepFile, overrides: Mapping[str, Any], where: str) -> None:
    """Every field is set in one place only: an axis or listed field that an
    override, the patterns or the seeds also set would silently win over it."""
    owner = {"control.pattern": "patterns"}
    if sf.seeds is not None:
        owner["formation.seed"] = "seeds"
    claimed = _claim(dict(owner), _dotted_keys(overrides), "overrides", where)
    if sf.axes is not None:  # (an axis's table is its range, not fields)
        _claim(claimed, dict(sf.axes), "axes", where)
    for i, case in enumerate(sf.cases or []):
        # a listed field may replace an override for its case (that is what a
        # listed case is for), but not the patterns or the seeds
        _claim(dict(owner), _dotted_keys(case), f"cases[{i}]", where)


def _combos(sf: SweepFile, n_patterns: int, where: str) -> tuple[list[dict[str, Any]], int]:
    """The combinations of the axes (or the listed cases), and the number of
    cases they make with the patterns and seeds: counted before any list of
    them is made (see MAX_CASES)."""
    n_seeds = len(sf.seeds or [None])
    counted: list[tuple[str, int, Callable[[], list[Any]]]] = []
    if sf.axes is not None:
        counted = [(f"axes.{key}", *_axis(key, spec, where)) for key, spec in sf.axes.items()]
    elif sf.cases is not None:
        listed = list(sf.cases)
        counted = [("cases", len(listed), lambda: listed)]
    total = math.prod(n for _, n, _ in counted) * n_patterns * n_seeds
    if total > MAX_CASES:
        field, n, _ = max(counted, key=lambda c: c[1]) if counted else ("patterns", 1, None)
        raise ScenarioError(
            f"{where}: {field}: {n} values make {total} cases with the rest of the sweep "
            f"({n_patterns} pattern(s) x {n_seeds} seed(s) x the product of "
            f"the axes), above the limit of {MAX_CASES} (colswarm.experiments.sweep.MAX_CASES); "
            "split it into smaller sweeps")
    combos: list[dict[str, Any]] = [{}]
    if sf.axes is not None:
        for (_, _, make), key in zip(counted, sf.axes):
            combos = [{**c, key: v} for c in combos for v in make()]
    elif sf.cases is not None:
        combos = [dict(c) for c in sf.cases]
    return combos, total


def _case(base: Scenario, pattern: str, params: dict[str, Any], path: Path) -> SweepCase:
    """The case of ``pattern`` and ``params`` (dotted fields), resolved from the
    (overridden) base scenario and validated."""
    cid = _case_id(pattern, params)
    try:
        sc = base.with_overrides({**params, "control.pattern": pattern},
                                 source=f"{path}: case {_short(cid)}", base=path.parent)
        if sc.laws().user or sc.control.params:  # user laws: loaded, their params taken
            try:
                sc.check_laws()
            except ScenarioError as e:
                raise ScenarioError(f"{path}: case {_short(cid)}: {e}") from None
    except ScenarioError as e:
        raise ScenarioError(str(e)) from None
    except RecursionError:
        raise ScenarioError(f"{path}: case {_short(cid)}: a value nested too deeply") from None
    return SweepCase(cid, pattern, params, sc.to_dict())


#: the largest sweep file read (bytes): 100,000 listed cases fit in a few MB
MAX_FILE_BYTES = 64 * 2**20
#: the largest integer a seed may be (a 64-bit one, as the scenario's seeds)
MAX_INT = 2**63 - 1
#: load_sweep and run_cases show a progress bar (with ``progress``) from this many cases
PROGRESS_CASES = 5_000


def _check_file(path: Path, kind: str) -> None:
    """Refuse, before reading it, a ``kind`` file that is no regular file (a FIFO
    or a device would be read without end) or larger than MAX_FILE_BYTES."""
    import stat

    try:
        st = path.stat()
    except (OSError, ValueError):
        return  # read_toml says why it cannot be read
    if stat.S_ISDIR(st.st_mode):
        return
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError(f"{path}: not a regular file (a device, FIFO or socket); a {kind} "
                            "is a TOML file")
    if st.st_size > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: {st.st_size} bytes, above the {MAX_FILE_BYTES} a {kind} "
                            "may have (colswarm.experiments.sweep.MAX_FILE_BYTES)")


def _short(text: str, most: int = 100) -> str:
    """``text`` cut to ``most`` characters (a case id or key in a one-line message)."""
    text = str(text)
    return text if len(text) <= most else text[: most - 3] + "..."


def _field(key: str) -> str:
    """The field a dotted key names: ``obstacles.00.ko`` and ``obstacles.0.ko``
    are the same field (config reads an index as an integer)."""
    return ".".join(str(int(p)) if p.isascii() and p.isdecimal() else p for p in key.split("."))


def _dotted_keys(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``table`` with its tables spelt out as dotted keys (``control = {eps =
    0.1}`` sets ``control.eps``, as config's with_overrides merges a table into
    the table it names)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict) and value:
            out.update(_dotted_keys(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _claim(owner: dict[str, str], table: dict[str, Any], what: str,
           where: str) -> dict[str, str]:
    """Record that ``what`` (overrides, axes, cases[i]) sets the fields of ``table``
    in ``owner`` (field -> who sets it), refusing a field another one sets, or
    one that ``table`` names twice (``obstacles.0.ko``, ``obstacles.00.ko``)."""
    mine: dict[str, str] = {}
    for key in table:
        field = _field(key)
        if field in mine:
            raise ScenarioError(f"{where}: {what}.{_short(key)}: the same field as "
                                f"{what}.{_short(mine[field])}; give it once")
        mine[field] = key
        other = owner.get(field)
        if other is not None:
            if other in ("patterns", "seeds"):
                raise ScenarioError(f"{where}: {what}.{_short(key)}: also set by {other} "
                                    f"(give it as {other} = [...] only; default: the base's)")
            raise ScenarioError(f"{where}: {what}.{_short(key)}: also set by "
                                f"{other}.{_short(field)}; give each field in one place only")
        owner[field] = what
    return owner


def _progress(show: bool, total: int, desc: str) -> Any:
    """A tqdm bar on stderr for a long start-up (None when not shown)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="case", desc=desc, mininterval=1.0, leave=False)


def _with_twins(cases: list[SweepCase], twin_id: Callable[[SweepCase, dict[str, Any]], str]
                | None = None) -> tuple[list[SweepCase], tuple[SweepCase, ...]]:
    """The cases, each naming its no-obstacle twin, and the twins: one per distinct
    scenario that a case becomes without its obstacles (so the four ko values of
    one pattern share one twin).  ``twin_id(case, its non-obstacle params)`` names
    a twin's folder (default: the case id of those params)."""
    twins: dict[str, SweepCase] = {}
    by_scene: dict[str, str] = {}
    out = []
    for c in cases:
        if not c.scenario["obstacles"] and not c.scenario.get("forest"):
            out.append(c)
            continue
        # without its [[obstacles]] and the circles of its [[forest]] tables
        scene = {k: v for k, v in c.scenario.items() if k != "forest"}
        scene["obstacles"] = []
        text = json.dumps(scene, sort_keys=True)
        tid = by_scene.get(text)
        if tid is None:
            kept = {k: v for k, v in c.params.items()
                    if not k.startswith(("obstacles", "forest"))}
            tid = twin_id(c, kept) if twin_id else _case_id(c.pattern, kept)
            while tid in twins:  # a listed case that changed something else as well
                tid += "_"
            twins[tid] = SweepCase(tid, c.pattern, kept, scene)
            by_scene[text] = tid
        out.append(replace(c, twin=tid))
    return out, tuple(twins.values())


# ------------------------------------------------------------------ one case
def summarise(folder: Path) -> dict[str, Any]:
    from ..records import read_run

    return summarise_run(read_run(folder))


def summarise_run(run: dict[str, Any]) -> dict[str, Any]:
    """The SUMMARY values of a run as colswarm.records.read_run returns it (also
    used by colswarm.experiments.tune on the records of a run cut short at a stage)."""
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
        **contact_measures(run),
        "wall_s": man.get("timing", {}).get("wall_time_s"),
    }


def run_sweep_case(case: SweepCase, folder: str, stability_every: int | None) -> dict[str, Any]:
    """Run one case into its folder (over whatever run it held) and return its
    summary (or its error).  A folder that holds a file colswarm did not write
    (foreign_file) is left exactly as it is and the case fails, naming it."""
    from ..records import clear_run, run_into

    try:
        path = Path(folder)
        if path.exists() and not path.is_dir():
            return {"status": "failed", "message": f"{path}: exists and is not a folder, so "
                    "the case cannot be run there; move it away and run again"}
        user = foreign_file(path)
        if user is not None:
            return {"status": "failed", "message": (
                f"{path}: holds {_short(user, 60)!r}, which colswarm did not write: the case "
                "is not run over it and nothing there was removed; move it out of the folder "
                "and run again")}
        # a run it held came from other inputs or did not end: remove it first (the
        # manifest before the rest), so that a case which now fails leaves no
        # numbers from other inputs behind
        clear_run(path)
        # the batch decided it runs (run_cases' reuse check) and holds its lock
        run_into(path, case.scenario, stability_every=stability_every, reuse=False,
                 resume="never", lock=False)
        return summarise(path)
    except Exception as e:  # noqa: BLE001 - a failing case is a result, not the end of the sweep
        return {"status": "failed", "message": f"{type(e).__name__}: {e}".splitlines()[0]}


def _own_run_names() -> tuple[str, ...]:
    from .. import records

    return tuple(getattr(records, "RUN_FILES", ("manifest.json", *records.RESULT_FILES,
                                                records.CHECKPOINT)))


def foreign_file(folder: Path) -> str | None:
    """The name of the first entry of a case's run folder that colswarm did not
    write there (None if there is none, or no folder): colswarm writes only a
    run's files (records.write_run: manifest.json, trajectory.npz, metrics.csv,
    stability.csv, formation.npz; checkpoint.npz), their temporary files
    (``.NAME.*.tmp``), a run's lock (``.colswarm.lock``) and the probe of
    records.writable_folder (``.probe.*``).  A case is never run over anything
    else: clearing the folder and then refusing it (records.prepare_out_dir
    refuses a folder with other files and no manifest) lost the case's results
    and failed it on every rerun."""
    from ..records import LOCK

    names = _own_run_names()
    own = set(names) | {LOCK}
    temp = re.compile("|".join(re.escape(f".{n}.") + r"[^/]+\.tmp" for n in names)
                      + r"|\.probe\..+")
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except (FileNotFoundError, NotADirectoryError):
        return None
    for e in entries:
        if (e.name in own or temp.fullmatch(e.name)) and e.is_file(follow_symlinks=False):
            continue
        return e.name
    return None


#: short names for reusable()'s reasons, to count them in sweep.json and the CLI
#: summary (first match wins; a reason none matches is counted under itself)
WHY = (("no run there", "missing"), ("other inputs", "made from other inputs"),
       ("no content key", "made by an older colswarm"), ("did not end", "not ended"),
       ("is missing", "files missing"), ("manifest.json", "no readable manifest"))


def why_label(reason: str) -> str:
    for words, label in WHY:
        if words in reason:
            return label
    return re.sub(r"\s*\(.*\)", "", reason)


def relative(case: dict[str, Any], twin: dict[str, Any] | None) -> dict[str, Any]:
    """The RELATIVE columns of a case from its own summary and its twin's (None: the
    case has no obstacles, so it is its own reference)."""
    out: dict[str, Any] = {}
    for m in ("formation_error_mean_end", "formation_error_max_end"):
        ref = case.get(m) if twin is None else (
            twin.get(m) if twin.get("status") == "complete" else None)
        out[f"{m}_no_obstacles"] = ref
        v = case.get(m)
        out[f"{m}_excess"] = None if ref is None or v is None else v - ref
    return out


def write_results(out: Path, sweep: Sweep, rows: dict[str, dict[str, Any]],
                  twin_rows: dict[str, dict[str, Any]] | None = None) -> None:
    from ..records import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["case", "pattern", *sweep.param_names, *SUMMARY, *RELATIVE, "wall_s", "status",
                "message", "reused"])
    twin_rows = twin_rows or {}
    for c in sweep.cases:
        r = rows.get(c.id)
        if r is None:
            continue
        rel = relative(r, twin_rows.get(c.twin, {}) if c.twin else None)
        w.writerow([c.id, c.pattern, *[_dotted(c.scenario, k) for k in sweep.param_names],
                    *["" if r.get(k) is None else r.get(k) for k in SUMMARY],
                    *["" if rel[k] is None else rel[k] for k in RELATIVE],
                    "" if r.get("wall_s") is None else round(r["wall_s"], 3), r["status"],
                    r.get("message", ""), r.get("reused", "")])
    atomic_write(out / "results.csv", lambda fh: fh.write(buf.getvalue()), "w")


def _counts(labels: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for label in labels:
        out[label] = out.get(label, 0) + 1
    return out


@dataclass
class Batched:
    """What run_cases did: the summary row of every case and twin (by id), the
    jobs it ran (case, folder, stability stride, the rows it went to), why each
    ran (by folder), how many cases it reused, its wall time and Dask's
    scheduling figures (Batch.overhead and workers; empty when nothing ran)."""
    rows: dict[str, dict[str, Any]]
    twin_rows: dict[str, dict[str, Any]]
    todo: list[tuple[SweepCase, Path, int | None, dict[str, dict[str, Any]]]]
    why: dict[str, str]
    reused: int
    wall_s: float
    stats: dict[str, float]

    def ran(self) -> list[Path]:
        """The folders of the cases (not twins) it ran."""
        return [folder for _, folder, _, dest in self.todo if dest is self.rows]


def run_cases(cases: tuple[SweepCase, ...], twins: tuple[SweepCase, ...], out: Path, kind: str,
              stability_every: int | None, workers: int | None, scheduler: str | None,
              progress: bool = True, desc: str = "cases",
              written: Callable[[dict[str, dict[str, Any]], dict[str, dict[str, Any]]], None]
              | None = None) -> Batched:
    """The machinery of a batch command (``kind``: sweep, compare): reach the
    scheduler, take ``out`` (records.claim_batch) and remove the temporary files
    that killed runs left there (remove_stale_outputs), reuse every case and twin
    whose folder (OUT/cases/<id>/, OUT/twins/<id>/) holds an ended run of the
    same content key, and run the others on Dask.  ``written(rows, twin_rows)``
    is called after the reuse check, as cases finish (at most every
    WRITE_EVERY_S seconds, and never more than a tenth of the time: a rewrite
    of every row after each of 90,000 cases made the sweep quadratic), and
    once more when the batch ends or is interrupted (Ctrl-C: the rows of the
    cases that finished are written, then KeyboardInterrupt goes on up).

    Start-up (sweep file to first result, 2 shared cores, stand-in cases):
    1,000 / 10,000 cases 16.8 s / 213 s before (the reuse check computed every
    case's content key, 2-16 ms each in records.run_key, even for folders with
    no run), 3.9 s / 45.5 s / 113 s at 90,000 after; the rest is load_sweep's
    per-case validation (linear, 0.3-2 ms a case) and Dask's submit per case
    (81 s of the 113; 33 s with one client.map)."""
    from contextlib import ExitStack

    from ..records import claim_batch, reusable
    from .parallel import Batch, dask_client

    out = Path(out)
    with ExitStack() as stack:
        client = None
        if scheduler:
            # connect first: an address that names no scheduler must not leave an
            # empty output folder behind
            client = stack.enter_context(dask_client(None, scheduler))
        claim_batch(stack, out, kind, ("cases", "twins") if twins else ("cases",))
        remove_stale_outputs(out)
        rows: dict[str, dict[str, Any]] = {}
        twin_rows: dict[str, dict[str, Any]] = {}
        # (case, its folder, its stability_every, the rows it goes to)
        jobs = [(c, out / "cases" / c.id, stability_every, rows) for c in cases]
        jobs += [(t, out / "twins" / t.id, None, twin_rows) for t in twins]
        todo: list[tuple[SweepCase, Path, int | None, dict[str, dict[str, Any]]]] = []
        why: dict[str, str] = {}
        bar = _progress(progress and len(jobs) >= PROGRESS_CASES, len(jobs),
                        f"{desc}: reuse check")
        try:
            for job in jobs:
                c, folder, every, dest = job
                if os.path.lexists(folder / "manifest.json"):
                    ok, reason = reusable(folder, c.key(every))
                else:  # what reusable says of a folder without one, without the key:
                    ok, reason = False, "no run there yet"  # 2-10 ms a case (records.run_key)
                if ok:
                    try:
                        dest[c.id] = {**summarise(folder), "reused": "yes"}
                    except (ValueError, KeyError, IndexError, TypeError, OSError) as e:
                        # a damaged record (RunFolderError is a ValueError): run it again
                        ok, reason = False, ("its records cannot be read ("
                                             + f"{type(e).__name__}: {e}".splitlines()[0] + ")")
                if not ok:
                    todo.append(job)
                    why[str(folder)] = reason
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        reused = len(rows)
        writer = _Writer(written, rows, twin_rows)
        writer.write()
        t0 = time.perf_counter()
        stats: dict[str, float] = {}
        if todo:
            try:
                if client is None:
                    client = stack.enter_context(dask_client(workers, None))
                n_workers = len(client.scheduler_info()["workers"]) or 1
                batch = Batch(client)
                args = [(c, str(folder), every) for c, folder, every, _ in todo]
                for i, res in batch.run(run_sweep_case, args, progress, desc=desc):
                    c, folder, _, dest = todo[i]
                    dest[c.id] = {**res, "reused": f"no: {why[str(folder)]}"}
                    writer.changed()
                stats = {**batch.overhead(n_workers), "workers": n_workers}
            finally:
                # also on Ctrl-C or a lost cluster: the rows of what finished
                writer.write()
    return Batched(rows, twin_rows, todo, why, reused, time.perf_counter() - t0, stats)


#: run_cases rewrites results at most this often while cases finish (seconds)
WRITE_EVERY_S = 2.0


class _Writer:
    """Calls ``written(rows, twin_rows)`` now (write), or after a change once
    WRITE_EVERY_S seconds and ten times the last write's duration have passed
    (changed): the rewrites of the whole table take at most about a tenth of
    the batch's time, however many cases it has."""

    def __init__(self, written: Callable[[dict[str, dict[str, Any]], dict[str, dict[str, Any]]],
                                         None] | None,
                 rows: dict[str, dict[str, Any]], twin_rows: dict[str, dict[str, Any]]):
        self.written, self.rows, self.twin_rows = written, rows, twin_rows
        self.last = 0.0
        self.cost = 0.0
        self.pending = False

    def write(self) -> None:
        if self.written is None:
            return
        t = time.perf_counter()
        self.pending = False
        self.written(self.rows, self.twin_rows)
        self.last = time.perf_counter()
        self.cost = self.last - t

    def changed(self) -> None:
        self.pending = True
        if time.perf_counter() - self.last >= max(WRITE_EVERY_S, 10 * self.cost):
            self.write()


#: the files a batch command writes into its output folder (OUT/): their
#: temporary files (records.atomic_write) are its own to remove
BATCH_FILES = ("results.csv", "sweep.json", "summary.md", "summary.png", "cases.csv",
               "compare.csv", "compare.json", "compare.png", "compare.tex", "summary.tex",
               ".colswarm-output")


def remove_stale_outputs(out: Path) -> list[Path]:
    """Remove from ``out`` the temporary files of BATCH_FILES (``.NAME.*.tmp``,
    records.atomic_write) that a killed batch left: a kill -9 during a rewrite
    of results.csv left one that no later run removed.  Called holding the
    folder's lock (records.claim_output), before this run writes anything but
    its mark: every such file older than the lock is a dead process's (only
    the lock's holder writes there).  Another file, a user's ``.notes.tmp``,
    is never touched.  Returns the files removed."""
    from ..records import LOCK

    out = Path(out)
    try:
        since = (out / LOCK).stat().st_mtime
    except OSError:
        return []
    pattern = re.compile("|".join(re.escape(f".{n}.") + r"[^/]+\.tmp" for n in BATCH_FILES))
    removed = []
    try:
        entries = list(os.scandir(out))
    except OSError:
        return []
    for e in entries:
        if not pattern.fullmatch(e.name):
            continue
        try:
            if e.is_file(follow_symlinks=False) and e.stat(follow_symlinks=False).st_mtime <= since:
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            pass
    return removed


def run_sweep(sweep: Sweep | Path | str, out: Path, workers: int | None, scheduler: str | None,
              progress: bool = True, twins: bool = True,
              rank: str | None = None) -> dict[str, Any]:
    """Run a sweep's cases on Dask and write its results, reusing runs made from the same inputs.

    Every case that ``out`` holds no reusable run of (by content key) runs
    into ``OUT/cases/<id>/``, and (``twins``) each case's no-obstacle twin
    into ``OUT/twins/<id>/``; then ``OUT/results.csv`` (a row per case),
    ``OUT/sweep.json`` (the counts below) and ``OUT/summary.md`` (the cases
    ranked by ``rank``, with ``OUT/summary.png``).

    Parameters
    ----------
    sweep : Sweep or path
        A Sweep (``load_sweep``) or a sweep file.
    out : path
        The output folder (created; locked while the sweep runs).
    workers : int or None
        Worker processes of the local Dask cluster (default: one per core);
        not used with ``scheduler``.
    scheduler : str or None
        An existing Dask scheduler's address or scheduler JSON file.
    progress : bool
        Show a progress bar.
    twins : bool
        Also run each case's no-obstacle twin (the ``*_excess`` columns).
    rank : str, optional
        The results column summary.md ranks by (default
        ``DEFAULT_RANK``, or the plain end error without twins).

    Returns
    -------
    dict
        ``name``, ``cases``, ``ran``, ``reused``, ``twins``, ``twins_ran``,
        ``failed`` (ids of cases that did not complete), ``rank``,
        ``wall_s`` (seconds) and the Dask overhead.

    Raises
    ------
    colswarm.experiments.parallel.SchedulerError
        For a scheduler that cannot be reached, before creating anything.
    colswarm.records.OutputError
        For an ``out`` that cannot be written, before creating anything.
    ValueError
        For an unknown ``rank`` or ``workers`` < 1.

    Examples
    --------
    A one-worker Dask cluster in this process (a real run would use the
    default local cluster, ``scheduler=None``):

    >>> from distributed import LocalCluster
    >>> from colswarm.experiments.sweep import run_sweep
    >>> import os, tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> base = os.path.abspath("scenarios/stability.toml")   # 40 d before one obstacle
    >>> _ = (folder / "s.toml").write_text(f'''
    ... base = "{base}"
    ... patterns = ["a", "e"]
    ... [overrides]
    ... "formation.ranks" = 3
    ... "formation.files" = 3
    ... "run.steps" = 4
    ... [axes]
    ... "obstacles.0.ko" = [1000.0, 2000.0]
    ... ''')
    >>> with LocalCluster(n_workers=1, processes=False, dashboard_address=":0",
    ...                   silence_logs=40) as cluster:
    ...     first = run_sweep(folder / "s.toml", folder / "out", None,
    ...                       cluster.scheduler_address, progress=False)
    ...     again = run_sweep(folder / "s.toml", folder / "out", None,
    ...                       cluster.scheduler_address, progress=False)
    >>> first["cases"], first["ran"], first["twins_ran"], first["failed"]
    (4, 4, 2, [])
    >>> again["ran"], again["reused"]      # the same inputs: every run reused
    (0, 4)
    >>> sorted(os.listdir(folder / "out" / "cases"))[:1]
    ['a__obstacles.0.ko=1000.0']
    >>> len(open(folder / "out" / "results.csv").readlines())   # a header and 4 cases
    5
    """
    from ..records import atomic_write

    if not isinstance(sweep, Sweep):
        sweep = load_sweep(Path(sweep))
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, not {workers}")
    # a sweep without obstacles is its own reference (every excess 0): rank it by
    # the plain end error unless told otherwise
    rank = rank_metric(rank, twins and (bool(sweep.twins) or rank is not None))
    if not twins:
        sweep = replace(sweep, cases=tuple(replace(c, twin="") for c in sweep.cases), twins=())
    out = Path(out)
    done = sweep

    def written(rows: dict[str, dict[str, Any]], twin_rows: dict[str, dict[str, Any]]) -> None:
        write_results(out, done, rows, twin_rows)

    b = run_cases(sweep.cases, sweep.twins, out, "sweep", sweep.stability_every, workers,
                  scheduler, progress, f"sweep {sweep.name}", written)
    rows, twin_rows = b.rows, b.twin_rows
    failed = [c.id for c in sweep.cases if rows[c.id]["status"] != "complete"]
    failed += [f"twins/{t.id}" for t in sweep.twins if twin_rows[t.id]["status"] != "complete"]
    ran = b.ran()
    summary = {"name": sweep.name, "cases": len(sweep.cases), "ran": len(ran),
               "ran_because": _counts([why_label(b.why[str(f)]) for f in ran]),
               "reused": b.reused, "twins": len(sweep.twins), "twins_ran": len(b.todo) - len(ran),
               "failed": failed, "rank": rank,
               "wall_s": b.wall_s, **b.stats}
    text = json.dumps(summary, indent=2) + "\n"
    atomic_write(out / "sweep.json", lambda fh: fh.write(text), "w")
    write_summary(out, sweep, rows, twin_rows, rank)
    return summary


# ------------------------------------------------------------------ summary.md
#: the metric summary.md ranks by unless told (with twins; without them, the
#: plain end error)
DEFAULT_RANK = "formation_error_mean_end_excess"
#: metrics where more is better (ranked from the largest); all others from the smallest
HIGHER_BETTER = ("min_obstacle_clearance", "min_robot_distance")
RANKABLE = tuple(k for k in (*SUMMARY, *RELATIVE) if k != "steps_done") + ("wall_s",)


def rank_metric(rank: str | None, twins: bool = True) -> str:
    """The metric to rank by: ``rank``, checked, or the default."""
    if rank is None:
        return DEFAULT_RANK if twins else "formation_error_mean_end"
    if rank not in RANKABLE:
        raise ValueError(f"--rank {rank}: not a results.csv metric (one of {', '.join(RANKABLE)})")
    if rank in RELATIVE and not twins:
        raise ValueError(f"--rank {rank}: needs the no-obstacle twins (drop --no-twins)")
    return rank


def _table(sweep: Sweep, rows: dict[str, dict[str, Any]],
           twin_rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    table = []
    for c in sweep.cases:
        r = rows.get(c.id, {"status": "missing"})
        rel = relative(r, twin_rows.get(c.twin, {}) if c.twin else None)
        table.append({"case": c.id, "pattern": c.pattern,
                      **{k: _dotted(c.scenario, k) for k in sweep.param_names}, **r, **rel})
    return table


def ranked(table: list[dict[str, Any]], rank: str) -> list[dict[str, Any]]:
    """The rows best first by ``rank``; rows without a value (failed) last."""
    sign = -1.0 if rank in HIGHER_BETTER else 1.0
    return sorted(table, key=lambda r: (r.get(rank) is None or r.get("status") != "complete",
                                        sign * (r.get(rank) or 0.0)))


def _cell(v: Any) -> str:
    if v is None or v == "":
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def varying(sweep: Sweep) -> list[str]:
    """The results.csv parameter columns (and pattern) whose value differs between cases."""
    cols = ["pattern", *sweep.param_names]
    vals = {k: {_cell(c.pattern if k == "pattern" else _dotted(c.scenario, k)) for c in sweep.cases}
            for k in cols}
    return [k for k in cols if len(vals[k]) > 1]


def write_summary(out: Path, sweep: Sweep, rows: dict[str, dict[str, Any]],
                  twin_rows: dict[str, dict[str, Any]], rank: str) -> None:
    """OUT/summary.md: the cases ranked by ``rank`` and OUT/summary.png, ``rank``
    over the first varying numeric parameter, one line per value of the others."""
    from ..records import atomic_write

    table = _table(sweep, rows, twin_rows)
    order = ranked(table, rank)
    params = varying(sweep)
    shown = [rank] + [m for m in ("formation_error_mean_end", "formation_error_mean_end_excess",
                                  "min_obstacle_clearance", "inside_edge_robot_steps") if m != rank
                      and (m not in RELATIVE or sweep.twins)]
    best = "largest" if rank in HIGHER_BETTER else "smallest"
    lines = [f"# Sweep '{sweep.name}'", "",
             f"{len(sweep.cases)} cases ranked by `{rank}` ({best} first).", ""]
    if sweep.twins:
        lines += [(f"`*_excess` = the case's end formation error minus that of the same case "
                   f"without obstacles (one of {len(sweep.twins)} no-obstacle twins in "
                   "twins/): what the obstacles left, not the common target's compression."), ""]
    plotted = _summary_plot(out, table, params, rank, length_unit(sweep))
    if plotted:
        lines += ["![summary](summary.png)", ""]
    head = ["rank", *params, *shown, "status"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, r in enumerate(order, 1):
        lines.append("| " + " | ".join([str(i), *[_cell(r.get(k)) for k in params],
                                        *[_cell(r.get(k)) for k in shown],
                                        str(r.get("status", ""))]) + " |")
    lines += ["", "Every case's folder is cases/<case>/; all columns are in results.csv.", ""]
    lines += _seed_spread(sweep, table, params, shown)
    text = "\n".join(lines)
    atomic_write(out / "summary.md", lambda fh: fh.write(text), "w")


#: the scenario fields that are seeds: a sweep varying one of them gets the spread
#: over it in summary.md
SEED_FIELDS = ("noise.seed", "formation.seed")


def seed_fields(sc: Scenario) -> tuple[str, ...]:
    """The seeds that change a scene's runs: noise.seed with noise, formation.seed
    with an initial jitter; none when a seed would change nothing."""
    out = []
    if sc.noise.active:
        out.append("noise.seed")
    if sc.formation.jitter > 0:
        out.append("formation.seed")
    return tuple(out)


def spread(values: Sequence[Any]) -> dict[str, Any]:
    """mean, sample standard deviation (ddof = 1; None below 2 values), min, max
    and n of the finite numbers among ``values`` (None and NaN are left out)."""
    v = np.array([float(x) for x in values if _number(x) and math.isfinite(x)])
    n = len(v)
    if not n:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if n > 1 else None,
            "min": float(v.min()), "max": float(v.max()), "n": n}


def _seed_spread(sweep: Sweep, table: list[dict[str, Any]], params: list[str],
                 shown: list[str]) -> list[str]:
    """summary.md's section on a sweep that varies a seed (SEED_FIELDS): for each
    combination of the other varying parameters, each shown metric's mean ± sample
    std (n) over the seeds' complete cases.  Empty for a sweep without one."""
    seeds = [k for k in params if k in SEED_FIELDS]
    if not seeds:
        return []
    others = [k for k in params if k not in seeds]
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for r in table:
        groups.setdefault(tuple(_cell(r.get(k)) for k in others), []).append(r)
    # seed_fields reads only noise and formation.jitter: one scenario per distinct
    # pair of those sections, not one per case (90,000 from_dict took a minute)
    distinct = {json.dumps([c.scenario.get("noise"), c.scenario["formation"].get("jitter")],
                           sort_keys=True): c for c in sweep.cases}
    used = set().union(*(seed_fields(Scenario.from_dict(c.scenario))
                         for c in distinct.values()))
    idle = [k for k in seeds if k not in used]
    lines = [f"## Spread over {', '.join(f'`{k}`' for k in seeds)}", "",
             ("Mean ± sample standard deviation (n complete cases) over the seeds, for each "
             "combination of the other parameters."), ""]
    if idle:
        why = {"noise.seed": "no case has noise", "formation.seed": "no case has an initial "
               "jitter (formation.jitter = 0)"}
        lines += [("**" + "; ".join(f"`{k}` changes nothing here: {why[k]}" for k in idle)
                   + ". The runs of a group differ only in that seed, so they are identical: "
                   "the spread below is no sample of anything.**"), ""]
    lines += [
             "| " + " | ".join([*others, *shown, "cases"]) + " |",
             "|" + "---|" * (len(others) + len(shown) + 1)]
    for key, rs in groups.items():
        done = [r for r in rs if r.get("status") == "complete"]
        cells = []
        for m in shown:
            st = spread([r.get(m) for r in done])
            cells.append("" if st["mean"] is None else
                         mean_std(st["mean"], st["std"]) + f" ({st['n']})")
        lines.append("| " + " | ".join([*key, *cells, str(len(rs))]) + " |")
    return lines + [""]


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: summary.png draws at most this many lines, or bars (the first ones)
MAX_LINES, MAX_BARS = 20, 200


#: summary.png's y label of each metric ("{d}": the length unit)
METRIC_WORDS = {
    "formation_error_mean_end": "mean formation error at the end [{d}]",
    "formation_error_max_end": "max formation error at the end [{d}]",
    "head_x_end": "mean x of the leaders at the end [{d}]",
    "Vg_end": "Vg at the end [{d}^2]",
    "min_obstacle_clearance": "least robot-obstacle clearance [{d}]",
    "min_robot_distance": "least robot-robot distance [{d}]",
    "contact_steps": "steps with a contact",
    "max_spectral_radius": "largest spectral radius of A[k]",
    "formation_error_mean_end_no_obstacles": "mean formation error at the end, no obstacles [{d}]",
    "formation_error_mean_end_excess": "mean formation error at the end minus the twin's [{d}]",
    "formation_error_max_end_no_obstacles": "max formation error at the end, no obstacles [{d}]",
    "formation_error_max_end_excess": "max formation error at the end minus the twin's [{d}]",
    "wall_s": "wall time [s]",
}
#: summary.png's width, inches (between a column and a page)
SUMMARY_WIDTH = 5.0


def length_unit(sweep: Sweep) -> str:
    """"d" when every case's spacing is 1 (lengths in d), else "world units"."""
    sp = {float(c.scenario.get("formation", {}).get("spacing", 1.0)) for c in sweep.cases}
    return "d" if sp <= {1.0} else "world units"


def _summary_bars(done: list[dict[str, Any]], params: list[str], seeds: list[str], rank: str,
                  width: float, ylabel: str, notes: list[str]) -> tuple[Any, Any]:
    """summary_figure without a numeric parameter: a bar per case (with seeds,
    per combination of the others); adds its caption's notes to ``notes``."""
    import numpy as np

    from ..viz.plots import Figures, text_width, wrap

    fs = 7.0
    # a bar per case, on its own line with its label beside it (labels side by
    # side under rotated bars overlap at a column's width); as many as fit
    # with seeds, a bar per combination of the other parameters: the mean over
    # the seeds, its whisker from their min to their max
    keys = [k for k in params if k not in seeds]
    bars: dict[str, list[float]] = {}
    for r in done:
        name = (", ".join(_cell(r.get(k)) for k in keys) or "all cases") if seeds else \
            (", ".join(_cell(r.get(k)) for k in params) or str(r["case"]))
        bars.setdefault(name, []).append(float(r[rank]))
    fit = int((9.0 - 1.4) / 0.13)
    names = list(bars)[:min(MAX_BARS, fit)]
    if len(names) < len(bars):
        notes.append(f"The first {len(names)} of {len(bars)} bars (all cases are in "
                     "summary.md).")
    fig, ax = Figures.subplots(figsize=(width, min(9.0, 0.13 * len(names) + 1.4)),
                               layout="constrained")
    mean = np.array([np.mean(bars[n]) for n in names])
    err = np.array([[mean[i] - min(bars[n]), max(bars[n]) - mean[i]]
                    for i, n in enumerate(names)]).T if seeds else None
    ax.barh(range(len(names)), mean, height=0.7, xerr=err, capsize=2)
    if seeds:
        counts = sorted({len(v) for v in bars.values()})
        n = f"n = {counts[0]}" if len(counts) == 1 else f"n = {counts[0]} to {counts[-1]}"
        notes.append(f"Each bar: the mean over the seeds ({', '.join(seeds)}; {n}), its "
                     "whisker from their min to their max.")
        params = keys
    longest = max(text_width(n, fs - 1) for n in names)
    most = 0.45 * width
    names = [n if text_width(n, fs - 1) <= most else wrap(n, fs - 1, most) for n in names]
    ax.set_yticks(range(len(names)), names, fontsize=fs - 1 if longest < most else fs - 2)
    ax.invert_yaxis()
    ax.set_ylabel(wrap(", ".join(params) or "case", fs, 2.0), fontsize=fs)
    ax.set_xlabel(wrap(ylabel, fs, width - 1.0), fontsize=fs)
    return fig, ax


def summary_figure(table: list[dict[str, Any]], params: list[str], rank: str,
                   width: float = SUMMARY_WIDTH, unit: str = "world units") -> Any | None:
    """summary.png as a matplotlib Figure ``width`` inches wide (None when no
    complete case has a value of ``rank``): ``rank`` over the varying numeric
    parameter with the most values, one line per combination of the others; a
    seed among the parameters (SEED_FIELDS) is not a line of its own: each line
    is the mean over the seeds with a band from their min to their max.  With no
    numeric parameter, a bar per case."""
    # Figures, not pyplot: the caller's matplotlib backend and figures are left alone
    import numpy as np

    from ..viz.plots import Figures, legend_columns, wrap

    done = [r for r in table if _number(r.get(rank)) and r.get("status") == "complete"]
    if not done:
        return None
    fs = 7.0
    ylabel = METRIC_WORDS.get(rank, rank).replace("{d}", unit)
    seeds = [k for k in params if k in SEED_FIELDS]
    numeric = [k for k in params if all(_number(r.get(k)) for r in table) and k not in seeds]
    notes: list[str] = []
    if numeric:
        x = max(numeric, key=lambda k: len({r[k] for r in table}))
        others = [k for k in params if k != x and k not in seeds]
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in done:
            label = ", ".join(f"{k} = {_cell(r.get(k))}" for k in others) or rank
            groups.setdefault(label, []).append(r)
        # the axes' height, and the legend's rows below it
        labs = [wrap(g, fs - 1, width - 0.6) for g in list(groups)[:MAX_LINES]]
        cols = legend_columns(labs, fs - 1, width - 0.2)
        legend_h = math.ceil(len(labs) / cols) * (fs + 3) / 72 * max(
            g.count("\n") + 1 for g in labs) if len(labs) > 1 or others else 0.0
        axes_h = min(0.62 * width, 4.0)
        fig, ax = Figures.subplots(figsize=(width, min(9.0, axes_h + 1.2 + legend_h)),
                                   layout="constrained")
        # a line per group up to MAX_LINES (thousands of lines and a legend of
        # thousands took minutes and showed nothing); all rows are in summary.md
        ns: set[int] = set()
        for label, rs in list(groups.items())[:MAX_LINES]:
            at: dict[float, list[float]] = {}
            for r in rs:
                at.setdefault(r[x], []).append(float(r[rank]))
            xs = sorted(at)
            mean = np.array([np.mean(at[v]) for v in xs])
            (line,) = ax.plot(xs, mean, marker="o", ms=3, label=wrap(label, fs - 1, width - 0.6))
            if seeds:
                ns.update(len(at[v]) for v in xs)
                lo = [min(at[v]) for v in xs]
                hi = [max(at[v]) for v in xs]
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_xlabel(x, fontsize=fs)
        if len(groups) > MAX_LINES:
            notes.append(f"The first {MAX_LINES} of {len(groups)} lines (all cases are in "
                         "summary.md).")
        if seeds:
            n = f"n = {min(ns)}" if len(ns) == 1 else f"n = {min(ns)} to {max(ns)}"
            notes.append(f"Each line: the mean over the seeds ({', '.join(seeds)}; {n}), its "
                         "band from their min to their max.")
        show_legend = len(groups) > 1 or bool(others)
    else:
        fig, ax = _summary_bars(done, params, seeds, rank, width, ylabel, notes)
        show_legend = False
    if any(r[rank] < 0 for r in done) or rank.endswith("_excess"):
        (ax.axhline if numeric else ax.axvline)(0.0, color="0.5", lw=0.6)
    if numeric:
        ax.set_ylabel(wrap(ylabel, fs, 0.8 * axes_h), fontsize=fs)
    ax.tick_params(labelsize=fs - 1)
    caption = " ".join(notes)
    if show_legend:
        handles, labels = ax.get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", frameon=False, fontsize=fs - 1,
                   ncol=legend_columns(labels, fs - 1, width - 0.2),
                   title=wrap(caption, fs - 1, width - 0.2) if caption else None,
                   title_fontsize=fs - 1, alignment="left")
    elif caption:
        fig.supxlabel(wrap(caption, fs - 1, width - 0.2), fontsize=fs - 1, color="0.3")
    return fig


def _summary_plot(out: Path, table: list[dict[str, Any]], params: list[str], rank: str,
                  unit: str = "world units") -> bool:
    """summary.png (summary_figure); False when there is nothing to plot."""
    import io as _io

    from ..records import atomic_write

    fig = summary_figure(table, params, rank, unit=unit)
    if fig is None:
        return False
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=200)
    atomic_write(out / "summary.png", lambda fh: fh.write(buf.getvalue()), "wb")
    return True
