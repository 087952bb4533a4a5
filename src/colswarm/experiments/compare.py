"""``colswarm compare``: the paper's patterns side by side on several scenes,
with the claim metrics of ``colswarm reproduce`` and, over several seeds, their
spread.

Every scene x pattern (x seed) is a case of the sweep machinery
(colswarm.experiments.sweep.run_cases): run on Dask into ``OUT/cases/<scene>__<pattern>[__seed=S]/``
with its no-obstacle twin in ``OUT/twins/`` (the reference of recovery),
reused on a rerun when its folder holds an ended run of the same content key,
so an interrupted compare continues where it stopped.

The claim metrics of a case are colswarm.measures.trajectory_measures of its
run and its twin (CLAIM_METRICS).  A seed ``s`` sets ``noise.seed = s`` in a
scene with noise (noise.sensing or noise.actuation > 0) and
``formation.seed = s`` in a scene with an initial jitter (formation.jitter > 0);
in a scene with neither the seed would change nothing, so it runs once per
pattern (n = 1).  A forest's placement seed is part of the scene and is not
varied.  With several seeds every metric is reported as mean, sample standard
deviation (ddof = 1), min, max and n over the seeds that gave a value.

The paper's ranking (docs/model.md, "What the paper claims", Figs. 8-10;
PAPER_CLAIMS) is judged on each scene from the metrics' means: (d) oscillates
less than (a), (b), (c); (e) ends nearer its obstacle-free formation than (d);
(e) stagnates less than (d).  The paper claims nothing of clearance or
contacts between the patterns: their rankings are shown without a verdict.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import Scenario, ScenarioError, load_scenario
from ..measures import CONTACT_MEASURES, OSCILLATION_MEASURES, noise_floor
from ..patterns import PATTERNS
from ..spec import Spec
from ..tables import latex_table, mean_std
from .sweep import (
    MAX_CASES,
    SEED_FIELDS,
    SweepCase,
    _with_twins,
    run_cases,
    seed_fields,
    spread,
)

#: (column, better: "lower" or "higher", what it measures); the values of one run
#: come from colswarm.measures.trajectory_measures (see case_metrics)
CLAIM_METRICS: tuple[tuple[str, str, str], ...] = (
    ("reversals_per_robot", "lower", ("oscillation: lateral direction reversals per robot "
     "within D of an obstacle")),
    ("oscillation_near", "lower", ("oscillation: mean |p[k] - 2 p[k-1] + p[k-2]| of the robots "
     "within D of an obstacle")),
    ("recovered", "higher", ("recovery: 1 if the last-step formation error is within "
     "reproduce.RECOVERY_FACTOR (+ RECOVERY_SLACK d) of the no-obstacle twin's and the tail "
     "passed the last obstacle, else 0 (over seeds: the fraction)")),
    ("formation_error_excess_end", "lower", ("recovery: last-step mean formation error minus "
     "the no-obstacle twin's")),
    ("recovery_step", "lower", ("recovery: the first step after the tail passed from which it "
     "stays recovered (only runs that recovered)")),
    ("stagnating_max", "lower", "stagnation: most robots stalled in front of an obstacle at once"),
    ("min_clearance", "higher", "least robot-obstacle clearance (negative: penetration)"),
    ("inside_edge_robot_steps", "lower", ("safety: robot-steps with a robot's edge inside an "
     "obstacle (its disc overlaps it, clearance < 0), counted at every step")),
    ("inside_centre_robot_steps", "lower", ("safety: robot-steps with a robot's centre inside "
     "an obstacle")),
    ("inside_edge_robots", "lower", "safety: robots whose edge was ever inside an obstacle"),
    ("inside_centre_robots", "lower", "safety: robots whose centre was ever inside an obstacle"),
    ("deepest_penetration", "lower", ("safety: the deepest a robot's edge went into an obstacle "
     "(0: none)")),
    ("inside_steps", "lower", "safety: steps with any robot's edge inside an obstacle"),
    ("robot_obstacle_contact_steps", "lower", "steps with a robot-obstacle contact"),
    ("robot_robot_contact_steps", "lower", "steps with a robot-robot contact"),
)
METRICS = tuple(m for m, _, _ in CLAIM_METRICS)
#: robots that came within D of an obstacle in a run: a claim on a pattern none of
#: whose robots did (a scene without obstacles, or one the swarm never reached)
#: cannot be judged
NEAR = "robots_near"
#: two means closer than this (absolute, plus relative to the larger) are a tie:
#: the paper's "less than" is then not met, and the ranking shows "="
TIE_ABS, TIE_REL = 1e-9, 1e-6
BETTER = {m: b for m, b, _ in CLAIM_METRICS}
STATS = ("mean", "std", "min", "max", "n")

#: the paper's ranking, as (claim, metric, the pattern that should be better,
#: the patterns it should beat): each judged on the means, strictly
PAPER_CLAIMS: tuple[tuple[str, str, str, str], ...] = (
    ("(d) oscillates less than (a), (b), (c)", "reversals_per_robot", "d", "abc"),
    ("(e) recovers the formation better than (d)", "formation_error_excess_end", "e", "d"),
    ("(e) stagnates less than (d)", "stagnating_max", "e", "d"),
)


class CompareError(ValueError):
    """A bad option of compare (one line naming it and its rule)."""


#: the pseudo-pattern of a scene's own laws: the scene as its file gives it (your
#: own laws of colswarm.laws.user, control.weight/potential = "file.py:function",
#: or any laws it names), beside the paper's patterns
OWN = "own"
KEYS = (*PATTERNS, OWN)


def parse_patterns(text: str) -> tuple[str, ...]:
    """``"a,d,e"`` -> ("a", "d", "e"); ``own``: the scene's own laws."""
    parts = [p.strip() for p in text.split(",")]
    rule = (f"a comma list of distinct pattern letters ({', '.join(PATTERNS)}) or '{OWN}' "
            "(the scene's own laws), e.g. a,d,e,own")
    bad = [p for p in parts if p not in KEYS]
    if bad:
        raise CompareError(f"--patterns {text}: unknown pattern {bad[0]!r}: must be {rule}")
    if len(set(parts)) != len(parts):
        raise CompareError(f"--patterns {text}: a pattern given twice: must be {rule}")
    return tuple(parts)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"3"`` -> (0, 1, 2) (a count); ``"0,4,7"`` -> (0, 4, 7) (the seeds)."""
    rule = ("must be a count N >= 1 (the seeds 0 .. N-1) or a comma list of distinct "
            "integers >= 0, e.g. 0,1,2")
    parts = [p.strip() for p in text.split(",")]
    if not all(re.fullmatch(r"\d+", p) for p in parts):
        raise CompareError(f"--seeds {text}: {rule}")
    vals = [int(p) for p in parts]
    if len(vals) == 1:
        if vals[0] < 1:
            raise CompareError(f"--seeds {text}: {rule}")
        if vals[0] > 10_000:
            raise CompareError(f"--seeds {text}: at most 10000 seeds")
        return tuple(range(vals[0]))
    if len(set(vals)) != len(vals):
        raise CompareError(f"--seeds {text}: a seed given twice: {rule}")
    return tuple(vals)


@dataclass(frozen=True)
class Scene:
    label: str  # its name in ids, tables and figures (the file's stem, made unique)
    path: str
    seeded: bool  # whether the seeds vary it (seed_fields)


@dataclass(frozen=True)
class Compare:
    scenes: tuple[Scene, ...]
    patterns: tuple[str, ...]
    seeds: tuple[int, ...] | None  # None: each scene's own seeds, one run each
    cases: tuple[SweepCase, ...]  # params: {"scene": label[, "seed": s]}
    twins: tuple[SweepCase, ...]

    @property
    def spread(self) -> bool:
        """Whether compare.csv has the spread columns (several seeds)."""
        return self.seeds is not None and len(self.seeds) > 1


def plan(paths: Sequence[str | Path], patterns: Sequence[str], seeds: Sequence[int] | None = None,
         overrides: dict[str, Any] | None = None) -> Compare:
    """The cases of a compare, every scene read and validated (ScenarioError naming
    the file and field) before anything is created."""
    if isinstance(paths, (str, Path)) or not isinstance(paths, Sequence) or not all(
            isinstance(p, (str, Path)) for p in paths):
        raise CompareError("SCENARIO: give a list of scenario files (paths)")
    if not paths:
        raise CompareError("SCENARIO: give at least one scenario file")
    patterns = _check_patterns(patterns)
    seeds = _check_seeds(seeds)
    overrides = _check_overrides(overrides, seeds)
    # count the cases before reading any scene: every scene x pattern (x seed)
    total = len(paths) * len(patterns) * (len(seeds) if seeds is not None else 1)
    if total > MAX_CASES:
        raise CompareError(f"SCENARIO: {len(paths)} scene(s) x {len(patterns)} pattern(s) x "
                           f"{len(seeds) if seeds is not None else 1} seed(s) make {total} "
                           f"cases, above the limit of {MAX_CASES} (colswarm.experiments.sweep.MAX_CASES); "
                           "split the comparison")
    scenes, cases = [], []
    labels: set[str] = set()
    seen: dict[Path, str] = {}
    for path in paths:
        key = Path(path).resolve()
        if key in seen:
            raise CompareError(f"SCENARIO: {path} is given twice (as {seen[key]} before): "
                               "each scene once")
        seen[key] = str(path)
        sc = load_scenario(path)
        if overrides:
            try:
                sc = sc.with_overrides(overrides, source="command line")
            except ScenarioError as e:
                raise ScenarioError(f"{path}: {e}") from None
        label = re.sub(r"[^A-Za-z0-9_.+-]", "_", Path(path).stem) or "scene"
        base, k = label, 2
        while label in labels:
            label, k = f"{base}-{k}", k + 1
        labels.add(label)
        fields = seed_fields(sc) if seeds is not None else ()
        scenes.append(Scene(label, str(path), bool(fields)))
        for seed in (seeds if fields and seeds is not None else [None]):
            over = {f: seed for f in fields}
            for p in patterns:
                resolved = _case_scene(sc, p, over, str(path))
                if resolved.laws().user or resolved.control.params:
                    try:  # user laws: loaded, their params taken, before anything runs
                        resolved.check_laws()
                    except ScenarioError as e:
                        raise ScenarioError(f"{path}: {e}") from None
                cid = f"{label}__{p}" + ("" if seed is None else f"__seed={seed}")
                params: dict[str, Any] = {"scene": label}
                if seed is not None:
                    params["seed"] = seed
                cases.append(SweepCase(cid, p, params, resolved.to_dict()))
    cases, twins = _with_twins(cases, twin_id=lambda c, kept: c.id)
    return Compare(tuple(scenes), tuple(patterns), tuple(seeds) if seeds is not None else None,
                   tuple(cases), twins)


def _case_scene(sc: Scenario, key: str, over: dict[str, Any], source: str) -> Scenario:
    """The scene ``sc`` of the case ``key`` (with the seed fields ``over``): as
    its file gives it (OWN), or running the paper's pattern ``key``, with the
    scene's own laws (colswarm.laws.user) and their [control.params] left out."""
    if key == OWN:
        return sc.with_overrides(over, source=source)
    fields: dict[str, Any] = {"control.pattern": key}
    if sc.laws().user:
        fields.update({"control.weight": "pattern", "control.potential": "pattern",
                       "control.potential_hessian": ""})
    out = sc.with_overrides({**over, **fields}, source=source)
    if out.control.params:
        data = out.to_dict()
        del data["control"]["params"]
        out = Scenario.from_dict(data, source)
    return out


#: plan's patterns and seeds, checked by the Specs of a sweep file's (the same
#: rules and one-line messages, ``--patterns[1]: must be one of 'a', ...``)
PATTERNS_SPEC = Spec("list", "the patterns compared", item=Spec("str", "", choices=KEYS),
                     nonempty=True, distinct=True)
SEEDS_SPEC = Spec("list", "the seeds of every seeded scene", item=Spec("int", "", ge=0),
                  nonempty=True, distinct=True, most=MAX_CASES)


def _check_patterns(patterns: Any) -> tuple[str, ...]:
    if isinstance(patterns, Sequence) and not isinstance(patterns, (str, tuple)):
        patterns = list(patterns)
    try:
        out: tuple[str, ...] = PATTERNS_SPEC.check("--patterns", patterns)
    except ScenarioError as e:
        raise CompareError(str(e)) from None
    return out


def _check_seeds(seeds: Any) -> tuple[int, ...] | None:
    """The seeds as Python integers (numpy integers accepted), or None."""
    import numpy as np

    if seeds is None:
        return None
    if not isinstance(seeds, (str, bytes, list, tuple, np.ndarray)) and hasattr(seeds, "__iter__"):
        # a range or another iterable of the Python API: at most one seed too many
        # is taken (range(10**12) is not listed)
        seeds = list(itertools.islice(seeds, MAX_CASES + 1))
        if len(seeds) > MAX_CASES:
            raise CompareError(f"--seeds: more than {MAX_CASES} seeds "
                               "(colswarm.experiments.sweep.MAX_CASES)")
    try:
        out: tuple[int, ...] = SEEDS_SPEC.check("--seeds", seeds)
    except ScenarioError as e:
        raise CompareError(str(e)) from None
    return out


def _plain(value: Any) -> Any:
    """A numpy scalar (or array) of the Python API as the Python value a TOML file gives."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _check_overrides(overrides: Any, seeds: tuple[int, ...] | None) -> dict[str, Any]:
    if overrides is None:
        return {}
    if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
        raise CompareError("--set: the overrides must be a table of dotted fields")
    out = {k: _plain(v) for k, v in overrides.items()}
    for key in out:
        field = ".".join(key.split("."))
        if field == "control.pattern":
            raise CompareError(f"--set {key}: the patterns are set by --patterns; give them "
                               "there only")
        if seeds is not None and field in SEED_FIELDS:
            raise CompareError(f"--set {key}: --seeds sets it in every seeded scene; give it "
                               "in one place only")
    return out


# ------------------------------------------------------------------ measures
def case_metrics(folder: Path, twin: Path | None, scenario: dict[str, Any]) -> dict[str, Any]:
    """The CLAIM_METRICS of one run folder, against its no-obstacle twin's folder
    (None: the scene has no obstacles, the run is its own reference)."""
    from ..measures import trajectory_measures
    from ..records import read_run

    run = read_run(folder)
    free = run if twin is None else read_run(twin)
    t = trajectory_measures(run, free, Scenario.from_dict(scenario))
    return {
        "reversals_per_robot": t["reversals_per_robot"],
        "oscillation_near": t["oscillation_near"],
        "recovered": 1.0 if t["recovered"] else 0.0,
        "formation_error_excess_end": t["fe_last"] - t["fe_free_last"],
        "recovery_step": t["recovery_step"],
        "stagnating_max": t["stagnating_max"],
        "min_clearance": t["min_clearance"] if math.isfinite(t["min_clearance"]) else None,
        "robot_obstacle_contact_steps": t["ro_steps"],
        "robot_robot_contact_steps": t["rr_steps"],
        **{m: t[m] for m in CONTACT_MEASURES},
        NEAR: t["robots_near"] if twin is not None else 0,
    }


def aggregate(per_seed: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each metric's spread (colswarm.experiments.sweep.spread) over the runs of one scene and
    pattern."""
    return {m: spread([r.get(m) for r in per_seed]) for m in (*METRICS, NEAR)}


#: differences below which a measure's two means say nothing about the laws
#: (fixed before any comparison was read): lengths to 1 % of the spacing d (the
#: recovery slack), the second difference to 0.1 %, counts to 1 % relative
RESOLUTION: dict[str, tuple[float, float]] = {  # metric: (absolute in d, relative)
    "formation_error_excess_end": (0.01, 0.0), "min_clearance": (0.01, 0.0),
    "deepest_penetration": (0.01, 0.0), "oscillation_near": (0.001, 0.0),
    "reversals_per_robot": (0.0, 0.01), "inside_edge_robot_steps": (0.0, 0.01),
    "inside_centre_robot_steps": (0.0, 0.01), "inside_steps": (0.0, 0.01),
    "stagnating_max": (0.0, 0.01), "robot_obstacle_contact_steps": (0.0, 0.01),
    "robot_robot_contact_steps": (0.0, 0.01),
}


def tie(a: float, b: float, metric: str | None = None, error: float | None = None) -> bool:
    """Whether two means tell nothing apart: within TIE_ABS + TIE_REL max(|a|,
    |b|) (rounding), within the metric's RESOLUTION (a difference no physics
    would read: 9.7e-05 against 9.3e-05 d), or within twice ``error``, the
    standard error of their difference over the seeds (seed noise).

    Examples
    --------
    >>> tie(9.707e-05, 9.293e-05), tie(9.707e-05, 9.293e-05, "formation_error_excess_end")
    (False, True)
    >>> tie(449, 450, "inside_edge_robot_steps"), tie(40, 2388, "inside_edge_robot_steps")
    (True, False)
    >>> tie(1.0, 1.3, error=0.2), tie(1.0, 1.3, error=0.1)
    (True, False)
    """
    d, top = abs(a - b), max(abs(a), abs(b))
    absolute, relative = RESOLUTION.get(metric or "", (0.0, 0.0))
    return (d <= TIE_ABS + TIE_REL * top or d <= absolute + relative * top
            or (error is not None and d <= 2.0 * error))


def difference_error(stats_a: dict[str, Any], stats_b: dict[str, Any]) -> float | None:
    """The standard error of the difference of two means over seeds,
    sqrt(s_a^2 / n_a + s_b^2 / n_b) (None unless both have a std over n >= 2)."""
    sa, sb, na, nb = (stats_a.get("std"), stats_b.get("std"), stats_a.get("n") or 0,
                      stats_b.get("n") or 0)
    if sa is None or sb is None or na < 2 or nb < 2:
        return None
    return math.sqrt(sa * sa / na + sb * sb / nb)


def ranking(means: dict[str, Any], metric: str) -> list[str]:
    """The patterns best first by ``metric`` (those without a value left out)."""
    sign = -1.0 if BETTER[metric] == "higher" else 1.0
    have = [p for p, v in means.items() if v is not None]
    return sorted(have, key=lambda p: sign * means[p])


#: safety, safest first: the fewest robot-steps inside obstacles, then the
#: shallowest penetration, then the largest least clearance (each a tie within
#: ``tie`` passes to the next); min_clearance alone is one moment of one robot
SAFETY = ("inside_edge_robot_steps", "deepest_penetration", "min_clearance")


def _error(stats: dict[str, dict[str, Any]] | None, p: str, q: str, m: str) -> float | None:
    """difference_error of patterns p and q on metric m (None without stats)."""
    if stats is None or p not in stats or q not in stats:
        return None
    return difference_error(stats[p].get(m, {}), stats[q].get(m, {}))


def safety_ranking(means: dict[str, dict[str, Any]],
                   stats: dict[str, dict[str, dict[str, Any]]] | None = None
                   ) -> list[list[str]]:
    """The patterns safest first by SAFETY, as groups of patterns that tie on
    all three (``tie``: with each metric's RESOLUTION and, given ``stats``
    (each pattern's aggregate), the seeds' standard error; a pattern without
    the robot-steps inside is left out).

    Examples
    --------
    >>> means = {"a": {"inside_edge_robot_steps": 40, "deepest_penetration": 0.78,
    ...                "min_clearance": -0.78},
    ...          "e": {"inside_edge_robot_steps": 2388, "deepest_penetration": 0.67,
    ...                "min_clearance": -0.67}}
    >>> safety_ranking(means)
    [['a'], ['e']]
    """
    import functools

    have = [p for p in means if means[p].get(SAFETY[0]) is not None]

    def cmp(p: str, q: str) -> int:
        for m in SAFETY:
            a, b = means[p].get(m), means[q].get(m)
            if a is None or b is None:
                if (a is None) != (b is None):
                    return 1 if a is None else -1
                continue
            if tie(a, b, m, _error(stats, p, q, m)):
                continue
            sign = -1.0 if BETTER[m] == "higher" else 1.0
            return -1 if sign * a < sign * b else 1
        return 0

    order = sorted(have, key=functools.cmp_to_key(cmp))
    groups: list[list[str]] = []
    for p in order:
        if groups and cmp(groups[-1][0], p) == 0:
            groups[-1].append(p)
        else:
            groups.append([p])
    return groups


def safety_sentence(means: dict[str, dict[str, Any]],
                    stats: dict[str, dict[str, dict[str, Any]]] | None = None) -> str:
    """summary.md's safety line: the safety ranking with its numbers, and where
    min_clearance alone would put another pattern first."""
    groups = safety_ranking(means, stats)
    if not groups:
        return "Safety: no values."

    def show(p: str) -> str:
        m = means[p]
        return (f"({p}) {_g(m[SAFETY[0]])} robot-steps inside, deepest "
                f"{_g(m.get('deepest_penetration'))}")

    text = ("Safety, safest first (fewest robot-steps with a robot inside an obstacle, then the "
            "shallowest penetration, then the largest clearance): "
            + " < ".join(" = ".join(show(p) for p in g) for g in groups))
    by_clear = ranking({p: means[p].get("min_clearance") for p in means}, "min_clearance")
    if by_clear and len(groups) > 1 and by_clear[0] not in groups[0]:
        text += (f". min_clearance alone would rank ({by_clear[0]}) safest "
                 f"({_g(means[by_clear[0]]['min_clearance'])}): it sees only the one deepest "
                 "moment, not how often robots were inside")
    return text + "."


def paper_ranking(means: dict[str, dict[str, Any]], floor: str | None = None,
                  stats: dict[str, dict[str, dict[str, Any]]] | None = None
                  ) -> tuple[str, list[tuple[str, bool | None, str]]]:
    """The verdict on the paper's ranking (holds / partly holds / does not hold /
    cannot be judged) from ``means[pattern][metric]``, and each claim of
    PAPER_CLAIMS with whether it holds (None: a pattern it needs is missing, or
    none of its robots came within D of an obstacle: means[p][NEAR] is 0) and the
    figures that decide it.  "Less than" is strict beyond a tie (``tie``).
    ``floor``: why the scene's oscillation measures are below its noise floor
    (colswarm.measures.noise_floor): their claim is not judged.  "Less" is
    beyond a ``tie``: the metric's RESOLUTION and, given ``stats`` (each
    pattern's aggregate), twice the seeds' standard error of the difference."""
    checks: list[tuple[str, bool | None, str]] = []
    for claim, metric, best, others in PAPER_CLAIMS:
        if floor and metric in OSCILLATION_MEASURES:
            checks.append((claim, None, f"{metric} is {floor}"))
            continue
        v = means.get(best, {}).get(metric)
        rivals = [(o, means[o][metric]) for o in others
                  if o in means and means[o].get(metric) is not None]
        if v is None or not rivals:
            need = f"({best}) and " + (" or ".join(f"({o})" for o in others))
            checks.append((claim, None, f"needs {need}"))
            continue
        far = [q for q in (best, *[o for o, _ in rivals]) if not means[q].get(NEAR, 1)]
        if far:
            checks.append((claim, None, "no robot of " + ", ".join(f"({q})" for q in far)
                           + " came within D of an obstacle"))
            continue
        sign = -1.0 if BETTER[metric] == "higher" else 1.0
        tied = [o for o, r in rivals if tie(v, r, metric, _error(stats, best, o, metric))]
        ok = not tied and all(sign * v < sign * r for _, r in rivals)
        checks.append((claim, ok, f"{metric}: ({best}) {_g(v)} vs "
                       + ", ".join(f"({o}) {_g(r)}" for o, r in rivals)
                       + (f"; a tie with {', '.join(f'({o})' for o in tied)} (within the "
                          "measure's resolution or the seeds' spread)" if tied else "")))
    judged = [ok for _, ok, _ in checks if ok is not None]
    if not judged:
        verdict = "cannot be judged"
    elif all(judged):
        verdict = "holds"
    elif not any(judged):
        verdict = "does not hold"
    else:
        verdict = "partly holds"
    return verdict, checks


def ranking_sentence(scene: str, means: dict[str, dict[str, Any]],
                     floor: str | None = None,
                     stats: dict[str, dict[str, dict[str, Any]]] | None = None) -> str:
    verdict, checks = paper_ranking(means, floor, stats)
    parts = [f"{c}: {'yes' if ok else 'no'} ({d})" for c, ok, d in checks if ok is not None]
    skipped = [f"{c} ({d})" for c, ok, d in checks if ok is None]
    text = f"The paper's ranking {verdict} on `{scene}`"
    if parts:
        text += ": " + "; ".join(parts)
    if skipped:
        text += (". Not judged: " if parts else ": not judged: ") + "; ".join(skipped)
    return text + "."


def _scene_floor(cmp: Compare, label: str) -> str | None:
    """Why a scene's oscillation measures are below its noise floor (None if
    not): the noise is the scene's, the same in all its cases."""
    for c in cmp.cases:
        if c.params.get("scene") == label:
            return noise_floor(Scenario.from_dict(c.scenario))
    return None


def _g(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


# ------------------------------------------------------------------ running
def run_compare(cmp: Compare, out: Path, workers: int | None = None, scheduler: str | None = None,
                progress: bool = True, latex: bool = False) -> dict[str, Any]:
    """Run (or reuse) every case and twin of ``cmp`` into ``out`` and write
    OUT/cases.csv (one row per run), OUT/compare.csv (one per scene x pattern),
    OUT/summary.md, OUT/compare.png and OUT/compare.json (with ``latex`` also
    OUT/compare.tex, latex_tables).  Raises SchedulerError
    or OutputError (records) before creating anything, like colswarm.experiments.sweep."""
    from ..records import atomic_write

    out = Path(out)
    # cases.csv is written as cases finish (and when a Ctrl-C stops the batch:
    # the runs that finished are listed), each case's metrics read once
    cases_csv = _CasesTable(out, cmp)
    b = run_cases(cmp.cases, cmp.twins, out, "compare", None, workers, scheduler, progress,
                  "compare", cases_csv)
    per_case = cases_csv.per_case(b.rows, b.twin_rows)
    groups: dict[tuple[str, str], list[SweepCase]] = {}
    for c in cmp.cases:
        groups.setdefault((c.params["scene"], c.pattern), []).append(c)
    table = {key: aggregate([per_case[c.id] for c in cs if per_case[c.id].get(METRICS[0])
                             is not None]) for key, cs in groups.items()}
    status = {key: _status([per_case[c.id]["status"] for c in cs]) for key, cs in groups.items()}
    _write_compare_csv(out, cmp, table, status)
    plotted = _plot(out, cmp, table)
    verdicts = write_summary(out, cmp, table, status, plotted)
    if latex:
        tex = latex_tables(cmp, table)
        atomic_write(out / "compare.tex", lambda fh: fh.write(tex), "w")
    else:  # not one of an earlier --latex beside these results
        (out / "compare.tex").unlink(missing_ok=True)
    ran = b.ran()
    failed = [c.id for c in cmp.cases if per_case[c.id]["status"] != "complete"]
    summary = {"scenes": [s.label for s in cmp.scenes], "patterns": list(cmp.patterns),
               "seeds": list(cmp.seeds) if cmp.seeds is not None else None,
               "cases": len(cmp.cases), "ran": len(ran), "reused": b.reused,
               "twins": len(cmp.twins), "twins_ran": len(b.todo) - len(ran),
               "failed": failed, "verdicts": verdicts, "wall_s": b.wall_s, **b.stats}
    text = json.dumps(summary, indent=2) + "\n"
    atomic_write(out / "compare.json", lambda fh: fh.write(text), "w")
    return summary


class _CasesTable:
    """run_cases' ``written`` for a compare: OUT/cases.csv from the rows so far,
    a case's CLAIM_METRICS read from its folder (case_metrics) once its run
    and its twin's have finished."""

    def __init__(self, out: Path, cmp: Compare):
        self.out, self.cmp = out, cmp
        self.done: dict[str, dict[str, Any]] = {}

    def per_case(self, rows: dict[str, dict[str, Any]],
                 twin_rows: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        waiting = {}
        for c in self.cmp.cases:
            if c.id in self.done or c.id not in rows:
                continue
            row = rows[c.id]
            if c.twin and c.twin not in twin_rows:  # listed, its metrics once the twin ran
                waiting[c.id] = {"status": row["status"], "reused": row.get("reused", "")}
                continue
            values: dict[str, Any] = {}
            status = row["status"]
            if status == "failed" and row.get("message"):  # say why (a user law, ...)
                status = "failed: " + str(row["message"]).splitlines()[0][:200]
            if row["status"] != "failed" and (not c.twin or twin_rows[c.twin]["status"] != "failed"):
                try:
                    values = case_metrics(self.out / "cases" / c.id,
                                          self.out / "twins" / c.twin if c.twin else None,
                                          c.scenario)
                except (ValueError, KeyError, IndexError, TypeError, OSError) as e:
                    # a run folder damaged since it ran (RunFolderError is a ValueError)
                    status = "failed: " + f"{type(e).__name__}: {e}".splitlines()[0][:200]
            self.done[c.id] = {"status": status, "reused": row.get("reused", ""), **values}
        return {c.id: self.done.get(c.id) or waiting[c.id] for c in self.cmp.cases
                if c.id in self.done or c.id in waiting}

    def __call__(self, rows: dict[str, dict[str, Any]],
                 twin_rows: dict[str, dict[str, Any]]) -> None:
        _write_cases_csv(self.out, self.cmp, self.per_case(rows, twin_rows))


def _status(statuses: list[str]) -> str:
    bad = [s for s in statuses if s != "complete"]
    if not bad:
        return "complete"
    return f"{len(bad)} of {len(statuses)} runs did not complete ({', '.join(sorted(set(bad)))})"


def _csv_write(out: Path, name: str, head: list[str], rows: list[list[Any]]) -> None:
    from ..records import atomic_write

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        w.writerow(["" if v is None else v for v in r])
    atomic_write(out / name, lambda fh: fh.write(buf.getvalue()), "w")


def _write_cases_csv(out: Path, cmp: Compare, per_case: dict[str, dict[str, Any]]) -> None:
    rows = [[c.id, c.params["scene"], c.pattern, c.params.get("seed"),
             *[per_case[c.id].get(m) for m in METRICS], per_case[c.id]["status"],
             per_case[c.id]["reused"]] for c in cmp.cases if c.id in per_case]
    _csv_write(out, "cases.csv", ["case", "scene", "pattern", "seed", *METRICS, "status",
                                  "reused"], rows)


def _write_compare_csv(out: Path, cmp: Compare, table: dict[tuple[str, str], dict[str, Any]],
                       status: dict[tuple[str, str], str]) -> None:
    if cmp.spread:
        cols = [f"{m}_{s}" for m in METRICS for s in STATS]
    else:
        cols = list(METRICS)
    safety: dict[tuple[str, str], int] = {}  # 1: the safest of its scene (SAFETY)
    for scene in {sc for sc, _ in table}:
        means = {p: {m: st[m]["mean"] for m in METRICS} for (sc, p), st in table.items()
                 if sc == scene}
        stats = {p: st for (sc, p), st in table.items() if sc == scene}
        for i, group in enumerate(safety_ranking(means, stats), 1):
            safety.update({(scene, p): i for p in group})
    rows = []
    for (scene, p), stats in table.items():
        n = max((stats[m]["n"] for m in METRICS), default=0)
        vals = ([stats[m][s] for m in METRICS for s in STATS] if cmp.spread
                else [stats[m]["mean"] for m in METRICS])
        rows.append([scene, p, n, *vals, safety.get((scene, p)), status[(scene, p)]])
    _csv_write(out, "compare.csv", ["scene", "pattern", "n", *cols, "safety_rank", "status"],
               rows)


def _cell(stats: dict[str, Any], several: bool, n: bool = True) -> str:
    """A table's cell: the mean, with several seeds "mean ± std (n)", the std to
    two significant digits and the mean to the same place (tables.mean_std)."""
    if stats["mean"] is None:
        return ""
    if not several:
        return _g(stats["mean"])
    return mean_std(stats["mean"], stats["std"]) + (f" ({stats['n']})" if n else "")


def latex_tables(cmp: Compare, table: dict[tuple[str, str], dict[str, Any]]) -> str:
    """compare.tex: a booktabs table per scene, a row per metric (in words, with
    its unit) and a column per pattern; the cells as summary.md's."""
    spacing = {float(c.scenario.get("formation", {}).get("spacing", 1.0)) for c in cmp.cases}
    unit = "d" if spacing <= {1.0} else "world units"
    parts = ["% colswarm compare: \\usepackage{booktabs}; one table per scene"]
    for scene in cmp.scenes:
        rows = []
        for m in METRICS:
            cells = [_cell(table[(scene.label, p)][m], cmp.spread, n=False)
                     for p in cmp.patterns]
            if not any(cells):
                continue
            title, ylabel = _panel(m, unit)
            bracket = re.search(r"\[([^\]]+)\]", ylabel)  # the unit of "words [d]"
            name = f"{title} [{bracket.group(1)}]" if bracket else f"{title} ({ylabel})"
            rows.append([name, *[c or "--" for c in cells]])
        ns = sorted({table[(scene.label, p)][m]["n"] for p in cmp.patterns for m in METRICS
                     if table[(scene.label, p)][m]["n"]})
        spread = (f" Cells: mean ± sample std over n = {ns[0] if len(ns) == 1 else ns} runs "
                  "(seeds)." if cmp.spread else " One run per pattern.")
        parts.append(latex_table(["measure", *[f"({p})" for p in cmp.patterns]], rows,
                                 f"Patterns on scene {scene.label}.{spread}",
                                 "tab:compare-" + re.sub(r"[^A-Za-z0-9]+", "-", scene.label)))
    return "\n\n".join(parts) + "\n"


def write_summary(out: Path, cmp: Compare, table: dict[tuple[str, str], dict[str, Any]],
                  status: dict[tuple[str, str], str], plotted: bool) -> dict[str, str]:
    """OUT/summary.md; returns each scene's verdict on the paper's ranking."""
    from ..records import atomic_write

    pats = ", ".join(f"({p})" for p in cmp.patterns)
    L = [f"# Patterns {pats} on {len(cmp.scenes)} scene(s)", ""]
    if cmp.seeds is not None:
        L += [(f"Seeds {', '.join(map(str, cmp.seeds))}: each sets noise.seed in a scene with "
               "noise and formation.seed in one with an initial jitter. "
               + ("Cells are mean ± sample std (n runs)." if cmp.spread else "")), ""]
    L += ["Metrics (lower is better unless marked ↑): "
          + "; ".join(f"`{m}`{' ↑' if b == 'higher' else ''}: {d}" for m, b, d in CLAIM_METRICS)
          + ".", ""]
    if plotted:
        L += ["![compare](compare.png)", ""]
    verdicts = {}
    for scene in cmp.scenes:
        L += [f"## `{scene.label}` ({scene.path})", ""]
        if cmp.spread and not scene.seeded:
            L += [("This scene has no noise and no jitter: a seed changes nothing, so each "
                  "pattern ran once."), ""]
        L += ["| pattern | " + " | ".join(METRICS) + " | status |",
              "|" + "---|" * (len(METRICS) + 2)]
        for p in cmp.patterns:
            st = table[(scene.label, p)]
            L.append(f"| ({p}) | " + " | ".join(_cell(st[m], cmp.spread) for m in METRICS)
                     + f" | {status[(scene.label, p)]} |")
        means = {p: {m: table[(scene.label, p)][m]["mean"] for m in (*METRICS, NEAR)}
                 for p in cmp.patterns}
        stats = {p: table[(scene.label, p)] for p in cmp.patterns}
        floor = _scene_floor(cmp, scene.label)
        L += ["", "Ranking, best first:", ""]
        for m in METRICS:
            if floor and m in OSCILLATION_MEASURES:  # noise, not the laws: not ranked
                L.append(f"- `{m}`: not ranked, {floor}")
                continue
            order = ranking({p: means[p][m] for p in cmp.patterns}, m)
            up = BETTER[m] == "higher"
            text = f"- `{m}`{' ↑' if up else ''}: " + (f"({order[0]}) {_g(means[order[0]][m])}"
                                                      if order else "no values")
            for prev, p in itertools.pairwise(order):
                same = tie(means[p][m], means[prev][m], m, _error(stats, p, prev, m))
                sep = "=" if same else (">" if up else "<")
                text += f" {sep} ({p}) {_g(means[p][m])}"
            L.append(text)
        verdicts[scene.label] = paper_ranking(means, floor, stats)[0]
        L += ["", safety_sentence(means, stats), "",
              f"**{ranking_sentence(scene.label, means, floor, stats)}**", ""]
    L += [("Every run is in cases/<scene>__<pattern>[__seed=S]/, its no-obstacle twin in twins/; "
          "one row per run in cases.csv, one per scene and pattern in compare.csv."), ""]
    text = "\n".join(L)
    atomic_write(out / "summary.md", lambda fh: fh.write(text), "w")
    return verdicts


#: compare.png's panel of each metric: (title in words, y label; "{d}" is the
#: length unit, "d" where every scene's spacing is 1, else "world units").  A
#: metric not listed here is drawn under its column name.
PANELS: dict[str, tuple[str, str]] = {
    "reversals_per_robot": ("Lateral reversals near obstacles", "reversals per robot"),
    "oscillation_near": ("Oscillation near obstacles",
                         "mean |p[k] - 2p[k-1] + p[k-2]| [{d}]"),
    "recovered": ("Formation recovered", "fraction of runs"),
    "formation_error_excess_end": ("Formation error left at the end",
                                   "minus the obstacle-free twin's [{d}]"),
    "recovery_step": ("Step of recovery", "step k"),
    "stagnating_max": ("Robots stalled at once (most)", "robots"),
    "min_clearance": ("Least robot-obstacle clearance", "clearance [{d}] (< 0: inside)"),
    "robot_obstacle_contact_steps": ("Steps with a robot-obstacle contact", "steps"),
    "robot_robot_contact_steps": ("Steps with a robot-robot contact", "steps"),
    "inside_edge_robot_steps": ("Robot-steps inside obstacles (edge)", "robot-steps"),
    "inside_centre_robot_steps": ("Robot-steps inside obstacles (centre)", "robot-steps"),
    "inside_edge_robots": ("Robots ever inside an obstacle", "robots"),
    "inside_centre_robots": ("Robots ever inside an obstacle (centre)", "robots"),
    "deepest_penetration": ("Deepest penetration", "depth [{d}]"),
    "inside_steps": ("Steps with a robot inside", "steps"),
}
#: measures in the tables but not drawn in compare.png (the robot-steps inside and
#: the deepest penetration stand for safety there; these follow from them)
TABLE_ONLY = frozenset({"inside_centre_robot_steps", "inside_edge_robots", "inside_centre_robots",
                        "inside_steps"})
#: compare.png's width, inches (a journal page)
FIGURE_WIDTH = 7.2


def _panel(metric: str, unit: str) -> tuple[str, str]:
    title, ylabel = PANELS.get(metric, (metric.replace("_", " ").capitalize(), metric))
    if BETTER.get(metric) == "higher":
        title += " (higher is better)"
    return title, ylabel.replace("{d}", unit)


def compare_figure(cmp: Compare, table: dict[tuple[str, str], dict[str, Any]],
                   width: float = FIGURE_WIDTH) -> Any | None:
    """compare.png as a matplotlib Figure ``width`` inches wide (None when no
    metric has a value): a panel per metric with values, a group of bars (one
    per pattern) per scene, the bars the means over the seeds and, with several
    seeds, error bars of their sample std; the metrics without any value are
    listed in the caption, not drawn as empty panels."""
    # Figures, not pyplot: the caller's matplotlib backend and figures are left alone
    import numpy as np

    from ..viz.plots import Figures, legend_columns, text_width, wrap

    metrics = [m for m in METRICS if m in {k for st in table.values() for k in st}
               and m not in TABLE_ONLY]
    have = [m for m in metrics if any(st.get(m, {}).get("mean") is not None
                                      for st in table.values())]
    if not have:
        return None
    empty = [m for m in metrics if m not in have]
    spacing = {float(c.scenario.get("formation", {}).get("spacing", 1.0)) for c in cmp.cases}
    unit = "d" if spacing <= {1.0} else "world units"
    cols = 1 if width < 3.0 else 2 if width < 6.0 else 3
    cols = min(cols, len(have))
    rows = math.ceil(len(have) / cols)
    fs = 7.0
    panel_w = width / cols
    # heights: the panels share what is left of a 9 in page below the title,
    # the legend and the caption, at most 2.2 in each
    height = min(9.0, rows * min(2.2, 7.4 / rows) + 1.4)
    fig, axes = Figures.subplots(rows, cols, figsize=(width, height), layout="constrained",
                                 squeeze=False)
    one = len(cmp.scenes) == 1
    x = np.arange(len(cmp.scenes))
    bar = 0.8 / len(cmp.patterns)
    colours = [f"C{j % 10}" for j in range(len(cmp.patterns))]
    ns: set[int] = set()
    for ax, m in zip(axes.flat, have):
        for j, p in enumerate(cmp.patterns):
            st = [table.get((s.label, p), {}).get(m, {}) for s in cmp.scenes]
            mean = [np.nan if s.get("mean") is None else s["mean"] for s in st]
            err = [0.0 if s.get("std") is None else s["std"] for s in st]
            ns.update(int(s.get("n") or 0) for s in st if s.get("mean") is not None)
            ax.bar(x - 0.4 + bar * (j + 0.5), mean, bar, color=colours[j],
                   yerr=err if cmp.spread else None, capsize=2,
                   error_kw={"elinewidth": 0.8, "capthick": 0.8}, label=f"({p})")
        if one:  # one scene: the bars' patterns on the axis, the scene in the caption
            ax.set_xticks(x - 0.4 + bar * (np.arange(len(cmp.patterns)) + 0.5),
                          [f"({p})" for p in cmp.patterns], fontsize=fs - 1)
        else:
            names = [wrap(s.label.replace("_", " "), fs - 1, 0.9 * panel_w / len(x))
                     for s in cmp.scenes]
            wide = sum(text_width(n, fs - 1) for n in names) > 0.7 * (panel_w - 0.5)
            ax.set_xticks(x, [s.label for s in cmp.scenes] if wide else names, fontsize=fs - 1,
                          rotation=90 if wide else 0)
        _zero_and_scale(ax, m, [table.get((s.label, p), {}).get(m, {}).get("mean")
                                for s in cmp.scenes for p in cmp.patterns], fs)
        title, ylabel = _panel(m, unit)
        ax.set_title(wrap(title, fs, panel_w - 0.7), fontsize=fs)
        ax.set_ylabel(wrap(ylabel, fs - 1, 1.2), fontsize=fs - 1)
        ax.tick_params(axis="y", labelsize=fs - 1)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(have):]:
        ax.axis("off")
    pats = ", ".join(f"({p})" for p in cmp.patterns)
    scenes = "scene " + cmp.scenes[0].label if one else f"{len(cmp.scenes)} scenes"
    fig.suptitle(wrap(f"Patterns {pats} on {scenes}", fs + 1, width - 0.2), fontsize=fs + 1)
    if cmp.spread:
        n = f"n = {min(ns)}" if len(ns) == 1 else f"n = {min(ns)} to {max(ns)}"
        once = ("; a scene without noise or jitter ran once, n = 1"
                if any(not s.seeded for s in cmp.scenes) else "")
        bars = (f"Bars: mean over the seeds' runs, error bars: +- sample std (mean +- std "
                f"over n seeds, {n}{once}).")
    else:
        bars = "Bars: one run per scene and pattern."
    missing = ("No values (not drawn): " + "; ".join(_panel(m, unit)[0].lower() for m in empty)
               + ".") if empty else ""
    labels = [f"({p})" for p in cmp.patterns]
    handles = [axes.flat[0].patches[j * len(cmp.scenes)] for j in range(len(cmp.patterns))]
    # the caption as the legend's title, below the panels (a legend and a
    # supxlabel would both take the bottom and overlap)
    caption = " ".join(t for t in (bars, missing) if t)
    fig.legend(handles, labels, loc="outside lower center", frameon=False, fontsize=fs,
               ncol=legend_columns(labels, fs, width - 0.2),
               title=wrap(caption, fs - 1, width - 0.2), title_fontsize=fs - 1,
               alignment="left")
    return fig


def _zero_and_scale(ax: Any, metric: str, vals: list[float | None], fs: float) -> None:
    """A compare.png panel's zero line (values below 0, or the clearance), its
    symlog scale where penetrations would vanish, and a panel of zeros said so
    on a 0..1 axis (matplotlib's own is -0.04 .. 0.04)."""
    have = [v for v in vals if v is not None]
    if any(v < 0 for v in have) or metric == "min_clearance":
        ax.axhline(0.0, color="0.3", lw=0.6)
    _keep_small_negatives(ax, have)
    if all(v == 0 for v in have):
        ax.set_ylim(0.0, 1.0)
        ax.text(0.5, 0.5, "0 for every pattern", transform=ax.transAxes, ha="center",
                va="center", fontsize=fs - 1, color="0.3")


def _keep_small_negatives(ax: Any, vals: list[float]) -> None:
    """A symmetric-log y axis where negative values (penetrations: a clearance
    of -0.7) would vanish beside positive ones ten times larger (40): linear
    within 1 of 0 and logarithmic beyond, with plain tick labels ("-1", "0", "1",
    "10"; plots.symlog_where_needed, as the clearance figure)."""
    from ..viz.plots import symlog_where_needed

    neg = [-v for v in vals if v < 0]
    pos = [v for v in vals if v > 0]
    if neg and pos and max(pos) > 10 * max(neg):
        symlog_where_needed(ax, vals, 1.0)


def _plot(out: Path, cmp: Compare, table: dict[tuple[str, str], dict[str, Any]]) -> bool:
    """compare.png (compare_figure); False when there is nothing to plot."""
    from ..records import atomic_write

    fig = compare_figure(cmp, table)
    if fig is None:
        return False
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=200)
    atomic_write(out / "compare.png", lambda fh: fh.write(buf.getvalue()), "wb")
    return True
