"""``colswarm reproduce``: run the paper's experiments for all five patterns and
check each of its claims against measured figures, with fixed thresholds.

The claims (docs/model.md, end) and how each is judged; every threshold
is a module constant set before any result was seen, with the reason:

* Fig. 7 - all patterns converge in the collision-free steady state: per
  pattern, Vg never increases and ends below ``CONVERGED_VG`` of its start.
* (a), (b), (c) oscillate near obstacles: a pattern oscillates if its robots
  near an obstacle reverse their lateral direction more than
  ``OSCILLATING_REVERSALS`` times each on average (a smooth pass swerves out
  and back: one or two reversals).
* (d) oscillates less: fewer reversals per near robot and a smaller mean
  second difference near obstacles than each of (a), (b), (c).
* (d) does not recover the formation after the obstacles / stagnates in front
  of the large one; (e) recovers without stagnating: recovered means the
  formation error at the last step is within ``RECOVERY_FACTOR`` (+
  ``RECOVERY_SLACK`` d) of the same pattern's run without obstacles (a common
  target compresses the column even without obstacles, so the obstacle-free
  run is the reference); stagnation is robots stalled in front of an
  obstacle (colswarm.metrics.STAGNATION_*).
* Fig. 11 / Table 2: (b), (c) reach tens to hundreds (max >= ``LARGE_RADIUS``);
  (d), (e) are not oscillatory (oscillation index of the spectral radius
  series <= ``OSCILLATORY_INDEX``) while (a)-(c) are; (e) has the smallest
  maximum in every column of Table 2.

Each claim is split into sub-claims (a ``SubClaim`` per pattern, measure or
source, with the figures it was judged on): HOLDS, FAILS, or not testable
(UNTESTABLE: the runs cannot show it, e.g. no pattern recovers before the
runs end; UNTESTABLE_NOISE: below the noise floor), each with why.  A
``Claim``'s verdict is the conjunction of its sub-claims' (no "partly");
claims judged on two sources (the stability run and Table 2) flag where
they disagree.  ``--seeds K`` (``reproduce(seeds=K)``) runs everything K
times from jittered starts (``seeded``) and reports every measure over the
seeds (``Stat``, ``Count``) and every verdict with the seeds it held in
(``judge_seeds``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Scenario, ScenarioError, load_scenario

# the run-level measures live in colswarm.measures (sweeps, tune and compare use
# them too); imported here by their old names as well
from ..measures import (
    RECOVERY_FACTOR,
    RECOVERY_SLACK,
    convergence_measures,
    divergence_step,
    oscillation_index,
    trajectory_measures,
)
from ..measures import run_status as _status
from ..patterns import PATTERNS
from .parallel import run_parallel

#: From the perturbed start (jitter of 0.2 d), the mean formation error must end below a
#: tenth of its start: the jitter is mostly of short wavelength, which the formation law
#: (13) removes within a few hundred steps at eps = 0.1; a law that does not pull robots
#: to their offsets (or diverges) keeps it.
CONVERGED_FORMATION = 0.1
#: Vg below 1 % of its start: the target terms alone shrink it by (1 - 2 alpha kg)^(2k),
#: 1 % by k = 2300 with the paper's gains; the convergence runs have 3000 steps.
CONVERGED_VG = 1e-2
#: more than two lateral reversals per robot near an obstacle: a smooth pass has
#: one (out, then back) or two.
OSCILLATING_REVERSALS = 2.0
#: the last-step formation error within RECOVERY_FACTOR (10 %) of the obstacle-free
#: run's plus RECOVERY_SLACK (1 % of the spacing): colswarm.measures, imported above
#: "tens to hundreds": a maximum spectral radius of at least 10.
LARGE_RADIUS = 10.0
#: total variation of the spectral radius over its excursion (max - min): one rise
#: and fall gives about 2; above 6 it has swung up and down at least three times.
OSCILLATORY_INDEX = 6.0

#: ``--seeds K`` (K > 1): each robot starts off its place by a Gaussian jitter of this
#: many spacings d, drawn with formation.seed = 0 .. K-1: a hundredth of the spacing
#: keeps every run close to the paper's exact start (far inside the detection range
#: and the robots' 0.2 d of free space between neighbours) while making the seeds'
#: runs distinct.
SEED_JITTER = 0.01

SCENARIOS = ("trajectory", "stability", "convergence", "convergence_perturbed")

#: the named parameter sets of ``--params``: "defaults", the scenario files' values
#: (docs/model.md's), and "calibrated", the values fitted to Table 2
#: (media/CALIBRATION.md), kept in one file, ``<scenarios>/calibrated/params.toml``
PARAMS = ("defaults", "calibrated")
CALIBRATED_FILE = Path("calibrated") / "params.toml"


# ---------------------------------------------------------------- parameters
def params_file(spec: str, root: Path) -> Path | None:
    """The parameter file that ``--params SPEC`` names, relative to the scenario
    folder ROOT: None for "defaults", ROOT/calibrated/params.toml for
    "calibrated", the file itself for a path ending in .toml."""
    if spec == "defaults":
        return None
    if spec == "calibrated":
        return root / CALIBRATED_FILE
    if spec.endswith(".toml"):
        return Path(spec)
    raise ScenarioError(f"--params {spec!r}: give 'defaults', 'calibrated' or a parameter "
                        "file (.toml)")


def load_params(path: Path | None) -> dict[str, Any]:
    """The overrides of a parameter file ({"control.sigma_c": 0.5, ...}; {} for
    None): a TOML file with one [control] table of values, checked against a
    scenario by :func:`apply_params`.  A one-line ScenarioError otherwise."""
    from ..config import read_toml

    if path is None:
        return {}
    data = read_toml(path, "parameter file")
    for key, value in data.items():
        if key != "control" or not isinstance(value, dict):
            raise ScenarioError(f"{path}: {key}: a parameter file holds one [control] table "
                                "(the fitted control.* values), nothing else")
    control = data.get("control", {})
    if not control:
        raise ScenarioError(f"{path}: [control]: sets no parameter")
    for key, value in control.items():
        if isinstance(value, (dict, list)):
            raise ScenarioError(f"{path}: control.{key}: must be a single value, not a "
                                f"{'table' if isinstance(value, dict) else 'list'}")
    return {f"control.{k}": v for k, v in control.items()}


def apply_params(sc: Scenario, params: dict[str, Any], source: str) -> Scenario:
    """SC with the parameter overrides, validated like a scenario file (an unknown
    field, a wrong type or a value out of range names the field)."""
    return sc.with_overrides(params, source=source) if params else sc


def params_note(spec: str, path: Path | None, params: dict[str, Any]) -> str:
    """One sentence for a report: which parameters its runs used."""
    if path is None:
        return ("Parameters: **defaults** (the scenario files' values, docs/model.md's; "
                "`--params calibrated` runs the values fitted to Table 2).")
    values = ", ".join(f"`{k}` = {v!r}" for k, v in params.items())
    name = spec if spec in PARAMS else "from a file"
    return (f"Parameters: **{name}** (`{path}`: {values}; every other value as in the "
            "scenario files).")


# ----------------------------------------------------------------- scenarios
def small(sc: Scenario, side: int = 20, steps: int | None = None) -> Scenario:
    """A side x side version: the same spacing and head; obstacles keep their
    x, radius and gains, their lateral offset from the formation's centre is
    scaled by side / files (so they sit at the same place across the files)."""
    s = side / sc.formation.files
    over: dict[str, Any] = {"formation.ranks": side, "formation.files": side}
    for i, o in enumerate(sc.obstacles):
        over[f"obstacles.{i}.y"] = sc.formation.center_y + s * (o.y - sc.formation.center_y)
    if steps is not None:
        over["run.steps"] = steps
    return sc.with_overrides(over)


def scenarios(root: Path, scale: str, params: Path | None = None) -> dict[str, Scenario]:
    """The report's four scenarios from ROOT at SCALE, with the parameter file's
    values (none: the files' own)."""
    over = load_params(params)
    out = {name: apply_params(load_scenario(root / f"{name}.toml"), over, str(params))
           for name in SCENARIOS}
    for name, sc in out.items():
        if sc.formation.shape != "grid":  # the paper's claims are about its grids
            raise ScenarioError(f"{root / (name + '.toml')}: formation.shape: the paper's "
                                f"experiments are grids (shape 'grid'), got {sc.formation.shape!r}")
    if scale == "small":
        out = {"trajectory": small(out["trajectory"], steps=400),
               "stability": small(out["stability"], steps=300),
               "convergence": small(out["convergence"], steps=2500),
               "convergence_perturbed": small(out["convergence_perturbed"], steps=2500)}
    for name in out:
        out[name] = out[name].with_overrides({"run.record_every": 1 if scale == "small" else 2})
    return out


# ---------------------------------------------------------------------- cases
def run_case(name: str, scenario: dict[str, Any], stability_every: int | None,
             out: str) -> dict[str, Any]:
    """One run of the report, from its resolved scenario (pattern and contact mode
    included, so its manifest says exactly what ran), into its folder
    (records.run_into: locked, and reused if a run of the same inputs ended
    there meanwhile, "reused" then says so)."""
    from ..records import run_into

    t0 = time.perf_counter()
    done = run_into(out, scenario, stability_every=stability_every)
    return {"name": name, "status": done.status, "message": done.message,
            "wall_s": time.perf_counter() - t0, "dir": out, "reused": done.reused,
            "why": done.why}


def seeded(scs: dict[str, Scenario], seed: int) -> dict[str, Scenario]:
    """The report's scenarios for seed SEED of ``--seeds K`` (K > 1): each robot
    starts off its place by a Gaussian jitter of SEED_JITTER d (or the scenario's
    own, if larger: the perturbed start keeps its 0.2 d) drawn with
    ``formation.seed = SEED``; a scenario with noise also gets ``noise.seed =
    SEED`` (as ``colswarm compare --seeds``)."""
    out = {}
    for name, sc in scs.items():
        over: dict[str, Any] = {
            "formation.seed": seed,
            "formation.jitter": max(sc.formation.jitter, SEED_JITTER * sc.formation.spacing)}
        if sc.noise.active:
            over["noise.seed"] = seed
        out[name] = sc.with_overrides(over, source=f"--seeds (seed {seed})")
    return out


def plan(scs: dict[str, Scenario], out: Path, seed: int | None = None
         ) -> list[tuple[str, dict[str, Any], int | None, str]]:
    """The report's runs: (name, resolved scenario, stability stride, folder),
    in ``OUT/runs/<name>`` (``seed``: ``OUT/runs/seed-<seed>/<name>``, named
    ``seed-<seed>/<name>``)."""
    cases = []
    traj = scs["trajectory"]
    free = Scenario.from_dict({**traj.to_dict(), "obstacles": [], "name": traj.name + "-free"})
    prefix = "" if seed is None else f"seed-{seed}/"

    def case(name: str, sc: Scenario, pattern: str, mode: str = "detect",
             every: int | None = None) -> None:
        resolved = sc.with_overrides({"control.pattern": pattern, "run.contacts": mode})
        cases.append((prefix + name, resolved.to_dict(), every, str(out / "runs" / prefix / name)))

    for p in PATTERNS:
        for mode in ("detect", "resolve"):
            case(f"trajectory-{p}-{mode}", traj, p, mode)
        case(f"trajectory-{p}-free", free, p)
        case(f"stability-{p}", scs["stability"], p, every=1)
        case(f"convergence-{p}", scs["convergence"], p)
        case(f"convergence_perturbed-{p}", scs["convergence_perturbed"], p)
    return cases


def case_key(case: tuple[str, dict[str, Any], int | None, str]) -> str:
    from ..records import run_key

    return run_key(Scenario.from_dict(case[1]), stability_every=case[2])


# -------------------------------------------------------------- over seeds
def _number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


class Stat:
    """A measure over seeds: its mean, sample standard deviation (ddof = 1),
    min, max and n over the seeds that gave a finite value (of ``of`` seeds).
    Formatted as ``mean ± std (n = 3)`` (the format spec applies to the mean,
    the std gets 2 significant digits), compared by its mean (so a claim's
    figures can be written from the means; its verdict is counted per seed)."""

    def __init__(self, values: list[Any]) -> None:
        v = np.array([float(x) for x in values if x is not None and math.isfinite(float(x))])
        self.values = tuple(float(x) for x in v)
        self.of = len(values)
        self.n = len(v)
        self.mean = float(v.mean()) if self.n else math.nan
        self.std = float(v.std(ddof=1)) if self.n > 1 else None
        self.min = float(v.min()) if self.n else math.nan
        self.max = float(v.max()) if self.n else math.nan

    def __format__(self, spec: str) -> str:
        if not self.n:
            return "-"
        spec = spec or ".4g"
        n = f"n = {self.n}" + (f" of {self.of}" if self.n < self.of else "")
        std = "" if self.std is None else f" ± {self.std:.2g}"
        return f"{self.mean:{spec}}{std} ({n})"

    def __str__(self) -> str:
        return format(self)

    def __float__(self) -> float:
        return self.mean

    def __lt__(self, other: Any) -> bool:
        return self.mean < float(other)

    def __le__(self, other: Any) -> bool:
        return self.mean <= float(other)

    def __gt__(self, other: Any) -> bool:
        return self.mean > float(other)

    def __ge__(self, other: Any) -> bool:
        return self.mean >= float(other)


class Count:
    """A yes/no measure over seeds: true in ``k`` of ``n`` (true only if in all)."""

    def __init__(self, values: list[Any]) -> None:
        self.k, self.n = sum(bool(v) for v in values), len(values)

    def __bool__(self) -> bool:
        return self.k == self.n

    def __str__(self) -> str:
        return "yes" if self.k == self.n else ("no" if not self.k else f"yes in {self.k} of {self.n}")


def merge(values: list[Any]) -> Any:
    """One measure of several seeds' runs (the same key of each seed's measures):
    dicts key by key, yes/no as a Count, numbers (None and NaN left out) as a
    Stat, words as themselves if all agree, else each with its count."""
    if all(isinstance(v, dict) for v in values):
        return {k: merge([v[k] for v in values]) for k in values[0]}
    if all(isinstance(v, (bool, np.bool_)) for v in values):
        return Count(values)
    if all(v is None or _number(v) for v in values):
        return None if all(v is None for v in values) else Stat(values)
    if all(isinstance(v, str) for v in values):
        kinds = list(dict.fromkeys(values))
        return kinds[0] if len(kinds) == 1 else ", ".join(
            f"{k or '-'} ({values.count(k)})" for k in kinds)
    return values[0]


# ---------------------------------------------------------------------- verdicts
#: the verdicts of a sub-claim; a claim holds if every sub-claim holds, fails if
#: any fails, and is not testable otherwise (the conjunction)
HOLDS = "holds"
FAILS = "fails"
#: the runs cannot show it at their size or length (the sub-claim says why, with numbers)
UNTESTABLE = "not testable at this scale"
#: its measure is below the scene's noise floor (colswarm.measures.noise_floor)
UNTESTABLE_NOISE = "not testable below the noise floor"


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def over_seeds(verdict: str, held: int, seeds: int, untested: int) -> str:
    """A verdict over ``seeds`` seeds as the report writes it: "holds in 3 of 3
    seeds", "fails (holds in 1 of 2 seeds)", "not testable at this scale in 2 of
    2 seeds" (with ", holds in k" and ", fails in m" where some did); one seed:
    the verdict alone."""
    if seeds == 1:
        return verdict
    if verdict == HOLDS:
        return f"holds in {held} of {seeds} seeds"
    if verdict == FAILS:
        return f"fails (holds in {held} of {seeds} seeds)"
    failed = seeds - untested - held
    return (f"{verdict} in {untested} of {seeds} seeds" + (f", holds in {held}" if held else "")
            + (f", fails in {failed}" if failed else ""))


@dataclass(frozen=True)
class SubClaim:
    """One checkable part of a claim: what is checked, with its threshold
    (``text``), the source of its figures (``source``: which runs), the figures
    (``numbers``), its verdict (HOLDS, FAILS, UNTESTABLE or UNTESTABLE_NOISE)
    and, when not testable, why (``why``, with numbers).  Over K seeds
    (``seeds``) it holds if it holds in every seed, fails if it fails in any,
    and ``held`` counts the seeds it held in."""

    text: str
    verdict: str
    numbers: str
    source: str = ""
    why: str = ""
    held: int = 1
    seeds: int = 1
    rule: str = ""
    untested: int = 0  # over seeds: in how many it was not testable

    @property
    def full(self) -> str:
        """The sub-claim with its threshold."""
        return f"{self.text} ({self.rule})" if self.rule else self.text

    @property
    def testable(self) -> bool:
        return self.verdict in (HOLDS, FAILS)

    @property
    def shown(self) -> str:
        """The verdict as the report writes it; over seeds, with the number of
        seeds it held in ("holds in 3 of 3 seeds")."""
        return over_seeds(self.verdict, self.held, self.seeds, self.untested)


def _sub(text: str, ok: Any, numbers: str, source: str = "", why: str = "",
         untestable: str = UNTESTABLE, rule: str = "") -> SubClaim:
    """A sub-claim: HOLDS if ``ok``, FAILS if not, ``untestable`` if ``why`` says
    why the runs cannot show it."""
    verdict = untestable if why else (HOLDS if ok else FAILS)
    return SubClaim(text, verdict, numbers, source, why, rule=rule)


def conjunction(verdicts: list[str]) -> str:
    """HOLDS if every verdict holds, FAILS if any fails, else the first 'not
    testable' one."""
    if FAILS in verdicts:
        return FAILS
    return next((v for v in verdicts if v != HOLDS), HOLDS)


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, as the report's summary names it, split into
    sub-claims: its verdict is their conjunction (``verdict``; stated with
    ``tally``, "k of n sub-claims hold").  ``checks`` pairs groups of
    sub-claims that judge the same thing on different sources (the stability
    run and Table 2): where a pair disagrees, ``flags`` says so.  Over seeds,
    ``held`` counts the seeds in which every sub-claim held."""

    claim: str
    subs: tuple[SubClaim, ...]
    checks: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = ()
    held: int = 1
    seeds: int = 1

    @property
    def verdict(self) -> str:
        return conjunction([s.verdict for s in self.subs])

    @property
    def tally(self) -> str:
        k = sum(s.verdict == HOLDS for s in self.subs)
        return f"{k} of {len(self.subs)} sub-claims hold"

    @property
    def shown(self) -> str:
        # not testable: none failed, so it could not be shown in the seeds it did not hold in
        return over_seeds(self.verdict, self.held, self.seeds, self.seeds - self.held)

    @property
    def not_holding(self) -> list[SubClaim]:
        return [s for s in self.subs if s.verdict != HOLDS]

    @property
    def flags(self) -> list[str]:
        """A sentence for each pair of ``checks`` whose verdicts disagree."""
        out = []
        for a, b in self.checks:
            va = conjunction([self.subs[i].verdict for i in a])
            vb = conjunction([self.subs[i].verdict for i in b])
            if va != vb:
                def said(group: tuple[int, ...], v: str) -> str:
                    s = [self.subs[i] for i in group]
                    return (f"{s[0].source} says {v} ("
                            + "; ".join(f"{x.text}: {x.numbers}" for x in s) + ")")
                out.append(f"{said(a, va)}, but {said(b, vb)}; the claim is judged on both")
        return out

    @property
    def disagreeing(self) -> list[str]:
        """The sources of the checks that disagree ("stability run and Table 2")."""
        out = []
        for a, b in self.checks:
            if (conjunction([self.subs[i].verdict for i in a])
                    != conjunction([self.subs[i].verdict for i in b])):
                out.append(f"{self.subs[a[0]].source} and {self.subs[b[0]].source} disagree")
        return list(dict.fromkeys(out))


@dataclass
class Findings:
    """What the report says, computed from the runs (``judge``) before any
    markdown is written (``render``): the measures of each pattern's runs
    and the verdict on each claim.

    ``conv`` and ``pert``: convergence_measures of the convergence runs from
    the paper's start and the perturbed one, with ``conv_ok``/``pert_ok``
    per pattern; ``tm`` and ``tr``: trajectory_measures in detect and resolve
    mode; ``osc``: whether a pattern oscillates near obstacles;
    ``stability``: per pattern its run's status, largest spectral radius,
    its step and the oscillation index; ``parted``: the first step at which
    the detect and resolve runs differ; ``table2``: Table 2's cells;
    ``claims``: by key, in the summary's order.  Over K > 1 seeds
    (``seeds``) every measure is a Stat or Count over the seeds and every
    verdict counts the seeds it held in (``judge_seeds``)."""

    scs: dict[str, Scenario]
    conv: dict[str, dict[str, Any]]
    conv_ok: dict[str, Any]
    pert: dict[str, dict[str, Any]]
    pert_ok: dict[str, Any]
    tm: dict[str, dict[str, Any]]
    tr: dict[str, dict[str, Any]]
    osc: dict[str, Any]
    stability: dict[str, dict[str, Any]]
    parted: dict[str, Any]
    claims: dict[str, Claim]
    table2: dict[tuple[str, str], Any]
    seeds: int = 1

    def verdict(self, key: str) -> str:
        return self.claims[key].shown


def _ran(t: dict[str, Any]) -> str:
    """"" for a complete run, else "; run diverged at step 101"."""
    return "" if t["status"] == "complete" else f"; run {t['status']}"


def _judge_convergence(conv: dict[str, dict[str, Any]], pert: dict[str, dict[str, Any]]
                       ) -> dict[str, Any]:
    """Fig. 7, from the paper's start and from the perturbed one: a sub-claim per pattern."""
    conv_ok = {p: bool(c["mono"] and c["vg_ratio"] <= CONVERGED_VG and c["complete"])
               for p, c in conv.items()}
    pert_ok = {p: bool(c["complete"] and c["vg_ratio"] <= CONVERGED_VG
                       and c["fe_ratio"] <= CONVERGED_FORMATION) for p, c in pert.items()}
    claims = {
        "converge": Claim("Fig. 7: all patterns converge to the target", tuple(
            _sub(f"({p}) converges", conv_ok[p],
                 f"Vg ratio {c['vg_ratio']:.3g}, never increases: {_fmt(c['mono'])}" + _ran(c),
                 "convergence run",
                 rule=f"Vg never increases and ends below {CONVERGED_VG:g} of its start")
            for p, c in conv.items())),
        "converge_perturbed": Claim(
            "Fig. 7 from a perturbed start: all patterns converge (target and formation)", tuple(
                _sub(f"({p}) converges from the perturbed start", pert_ok[p],
                     f"Vg ratio {c['vg_ratio']:.3g}, formation error ratio {c['fe_ratio']:.3g}"
                     + _ran(c), "perturbed convergence run",
                     rule=f"run completes, Vg ends below {CONVERGED_VG:g} and the formation "
                          f"error below {CONVERGED_FORMATION:g} of their starts")
                for p, c in pert.items())),
    }
    return {"conv": conv, "conv_ok": conv_ok, "pert": pert, "pert_ok": pert_ok, "claims": claims}


def _judge_trajectory(tm: dict[str, dict[str, Any]], sc: Scenario
                      ) -> tuple[dict[str, bool], dict[str, Claim]]:
    """Figs. 8-10 (trajectory runs of scenario ``sc`` in detect mode): oscillation
    near obstacles, recovery and stagnation.  The oscillation sub-claims are not
    testable below the noise floor; the recovery ones are not testable at this
    scale when no pattern recovers (the runs end too soon after the obstacles for
    any formation to re-form, so "does not recover" says nothing of a pattern)."""
    src = "trajectory runs (detect)"
    floor = next((t["oscillation_noise_floor"] for t in tm.values()
                  if t.get("oscillation_noise_floor")), "")
    osc = {p: bool(tm[p]["reversals_per_robot"] > OSCILLATING_REVERSALS) for p in PATTERNS}
    oscillate = tuple(
        _sub(f"({p}) oscillates near obstacles", osc[p],
             f"{tm[p]['reversals_per_robot']:.3g}{_ran(tm[p])}", src, floor, UNTESTABLE_NOISE,
             rule=f"reversals per near robot > {OSCILLATING_REVERSALS:g}")
        for p in "abc")
    less = []
    for key, label in (("reversals_per_robot", "reversals per near robot"),
                       ("oscillation_near", "second difference near obstacles")):
        ok = tm["d"][key] < min(tm[p][key] for p in "abc")
        less.append(_sub(f"(d) oscillates less by {label}", ok,
                         f"(d) {tm['d'][key]:.3g}; " + ", ".join(
                             f"({p}) {tm[p][key]:.3g}" for p in "abc"), src, floor,
                         UNTESTABLE_NOISE, rule=f"{label}: (d) below each of (a), (b), (c)"))
    no_recovery = ""
    if not any(tm[p]["recovered"] for p in PATTERNS):
        tails = [tm[p]["tail_passed_step"] for p in PATTERNS]
        no_recovery = (
            "no pattern recovers in these runs (error at end against the obstacle-free "
            "run's: " + ", ".join(f"({p}) {tm[p]['fe_last']:.3g} vs {tm[p]['fe_free_last']:.3g}"
                                  for p in PATTERNS)
            + f"; tails past the last obstacle at steps {', '.join(_fmt(x) for x in tails)} "
            f"of {sc.run.steps}): not recovering cannot be told from the run ending too soon")

    def rec(p: str) -> str:
        t = tm[p]
        return (f"error at end {t['fe_last']:.3g}, without obstacles {t['fe_free_last']:.3g}, "
                f"tail passed at step {_fmt(t['tail_passed_step'])}{_ran(t)}")

    bound = (f"recovered: error at end <= {RECOVERY_FACTOR:g} x the obstacle-free run's + "
             f"{RECOVERY_SLACK:g} d, tail past the last obstacle")
    return osc, {
        "oscillate": Claim("(a), (b), (c) oscillate near obstacles", oscillate),
        "d_less": Claim("(d) oscillates less than (a)-(c)", tuple(less)),
        "d_stagnates": Claim("(d) does not recover; it stagnates in front of the large obstacle", (
            _sub("(d) does not recover its formation", not tm["d"]["recovered"], rec("d"), src,
                 no_recovery, rule=bound),
            _sub("(d) stagnates in front of an obstacle", tm["d"]["stagnating_max"] > 0,
                 f"{tm['d']['stagnating_max']} robots", src, rule="stagnating robots (max) > 0"))),
        "e_recovers": Claim("(e) recovers the formation without stagnating", (
            _sub("(e) recovers its formation", tm["e"]["recovered"], rec("e"), src, no_recovery,
                 rule=bound),
            _sub("(e) does not stagnate", tm["e"]["stagnating_max"] <= 0,
                 f"{tm['e']['stagnating_max']} robots", src, rule="stagnating robots (max) = 0"))),
    }


def _judge_stability(stab: dict[str, dict[str, Any]], table2: dict[tuple[str, str], Any]
                     ) -> dict[str, Claim]:
    """Fig. 11 and Table 2: each judged on the stability run and on Table 2's
    cells where both say something, the two cross-checked."""
    run = "stability run"
    cols = list(dict.fromkeys(c for _, c in table2))
    large = f"max spectral radius >= {LARGE_RADIUS:g}"
    big: list[SubClaim] = [
        _sub(f"({p}) reaches tens to hundreds", stab[p]["rmax"] >= LARGE_RADIUS,
             f"{stab[p]['rmax']:.4g}", run, rule=large) for p in "bc"]
    checks: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
    if cols:
        for i, p in enumerate("bc"):
            cells = [(c, table2[(p, c)]) for c in cols]
            low = [(c, v) for c, v in cells if v < LARGE_RADIUS]
            lo, hi = min(v for _, v in cells), max(v for _, v in cells)
            big.append(_sub(
                f"({p}) reaches tens to hundreds in every column", not low,
                f"{lo:.3g} to {hi:.3g}" + ("; below: " + ", ".join(f"{c} {v:.3g}" for c, v in low)
                                           if low else ""), "Table 2", rule=large))
            checks.append(((i,), (i + 2,)))
    fig11 = tuple(
        _sub(f"({p}) {'' if p in 'abc' else 'not '}oscillatory",
             (stab[p]["oi"] > OSCILLATORY_INDEX) == (p in "abc"), f"{stab[p]['oi']:.3g}", run,
             rule=f"oscillation index {'>' if p in 'abc' else '<='} {OSCILLATORY_INDEX:g}")
        for p in PATTERNS)

    def smallest(value: Any) -> tuple[bool, str]:
        """(e) smallest of the patterns' values, and the figures: (e)'s and the
        smallest of the others'."""
        other = min((p for p in PATTERNS if p != "e"), key=value)
        return bool(value("e") < value(other)), f"(e) {value('e'):.3g}, ({other}) {value(other):.3g}"

    rule = "max spectral radius below every other pattern's"
    small_e = [_sub(f"(e) smallest at {c}", *smallest(lambda p, c=c: table2[(p, c)]),
                    source="Table 2", rule=rule) for c in cols]
    small_e.append(_sub("(e) smallest", *smallest(lambda p: stab[p]["rmax"]), source=run,
                        rule=rule))
    n = len(small_e) - 1
    return {
        "large": Claim("(b), (c) maximum eigenvalue tens to hundreds", tuple(big), tuple(checks)),
        "fig11": Claim("(a)-(c) oscillatory, (d), (e) not (Fig. 11)", fig11),
        "table2": Claim("Table 2: (e) smallest in every column", tuple(small_e),
                        ((tuple(range(n)), (n,)),) if n else ()),
    }


def measure(scs: dict[str, Scenario], runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The report's measures of one set of runs (read_run's data, by plan's names)."""
    traj = scs["trajectory"]
    stab: dict[str, dict[str, Any]] = {}
    for p in PATTERNS:
        st = runs[f"stability-{p}"]["stability"]
        rho = st["spectral_radius"]
        oi = oscillation_index(rho)
        stab[p] = {"status": _status(runs[f"stability-{p}"]), "rmax": float(rho.max()),
                   "at_step": int(st["step"][rho.argmax()]), "oi": oi,
                   "oscillatory": oi > OSCILLATORY_INDEX}
    return {
        "conv": {p: convergence_measures(runs[f"convergence-{p}"]) for p in PATTERNS},
        "pert": {p: convergence_measures(runs[f"convergence_perturbed-{p}"]) for p in PATTERNS},
        "tm": {p: trajectory_measures(runs[f"trajectory-{p}-detect"], runs[f"trajectory-{p}-free"],
                                      traj) for p in PATTERNS},
        "tr": {p: trajectory_measures(runs[f"trajectory-{p}-resolve"],
                                      runs[f"trajectory-{p}-free"], traj) for p in PATTERNS},
        "stability": stab,
        "parted": {p: divergence_step(runs[f"trajectory-{p}-detect"],
                                      runs[f"trajectory-{p}-resolve"]) for p in PATTERNS},
    }


def judge_measures(scs: dict[str, Scenario], m: dict[str, Any],
                   table2: dict[tuple[str, str], Any]) -> Findings:
    """The verdict on each claim from the report's measures (``measure``'s, or
    hand-made ones) and Table 2's cells, against the thresholds of this module."""
    conv = _judge_convergence(m["conv"], m["pert"])
    osc, traj_claims = _judge_trajectory(m["tm"], scs["trajectory"])
    claims = dict(conv.pop("claims"))
    claims.update(traj_claims)
    claims.update(_judge_stability(m["stability"], table2))
    return Findings(scs=scs, tm=m["tm"], tr=m["tr"], osc=osc, stability=m["stability"],
                    parted=m["parted"], claims=claims, table2=table2, **conv)


def judge(scs: dict[str, Scenario], runs: dict[str, dict[str, Any]],
          table2: dict[tuple[str, str], float]) -> Findings:
    """The measures of the report's runs (read_run's data, by plan's names) and
    the verdict on each claim, against the thresholds of this module."""
    return judge_measures(scs, measure(scs, runs), table2)


def judge_seeds(scs: dict[str, Scenario], ms: list[dict[str, Any]],
                table2s: list[dict[tuple[str, str], float]]) -> Findings:
    """The findings over K seeds from each seed's measures and Table 2: every
    measure merged (a Stat: mean, std, n; a Count), every sub-claim judged in
    each seed (it holds if it holds in all; ``held`` counts the seeds), its
    figures written from the means.  One seed: that seed's findings."""
    per = [judge_measures(scs, m, t) for m, t in zip(ms, table2s, strict=True)]
    if len(per) == 1:
        return per[0]
    k = len(per)
    agg = judge_measures(scs, merge(ms), merge(table2s))
    claims = {}
    for key, c in agg.claims.items():
        subs = []
        for i, s in enumerate(c.subs):
            each = [f.claims[key].subs[i] for f in per]
            why = next((x.why for x in each if not x.testable), "")
            subs.append(replace(s, verdict=conjunction([x.verdict for x in each]), why=why,
                                held=sum(x.verdict == HOLDS for x in each),
                                untested=sum(not x.testable for x in each), seeds=k))
        claims[key] = replace(c, subs=tuple(subs), seeds=k,
                              held=sum(f.claims[key].verdict == HOLDS for f in per))
    agg.claims = claims
    for name in ("conv_ok", "pert_ok", "osc"):
        setattr(agg, name, {p: Count([getattr(f, name)[p] for f in per]) for p in PATTERNS})
    agg.seeds = k
    return agg


# -------------------------------------------------------------- the markdown
#: the paper's sizes (robots, steps) of the report's experiments: a report of
#: other sizes warns that its verdicts may differ from the full scale's
FULL_SCALE = {"trajectory": (10000, 1500), "stability": (2500, 1200),
              "convergence": (10000, 3000), "convergence_perturbed": (10000, 3000)}


def params_name(spec: str) -> str:
    """The parameter set as the report's title names it."""
    return f"{spec} parameters" if spec in PARAMS else f"parameters from {Path(spec).name}"


def title(scale: str, params: str, seeds: int = 1) -> str:
    """The report's first heading: its scale and parameter set (and seeds)."""
    more = "" if seeds == 1 else f", {seeds} seeds (jittered starts)"
    return f"# colswarm reproduction report: {scale} scale, {params_name(params)}{more}"


def scale_warning(scs: dict[str, Scenario], scale: str) -> str:
    """A warning line when the runs are not the paper's sizes ("" when they are)."""
    sizes = {name: (sc.n_robots, sc.run.steps) for name, sc in scs.items()}
    if all(sizes.get(k) == v for k, v in FULL_SCALE.items()):
        return ""
    what = ", ".join(f"{name} {n} robots x {k} steps" for name, (n, k) in sizes.items())
    full = ", ".join(f"{n} x {k}" for n, k in FULL_SCALE.values())
    return (f"> **Warning:** {scale} scale: these runs are not the paper's sizes ({what}; the "
            f"paper's: {full}), and verdicts at this scale may differ from those at full scale. "
           
            "`colswarm reproduce --scale full` runs the paper's sizes.\n")


def _md_head(f: Findings, scale: str, wall: float, note: str, params: str = "defaults"
             ) -> list[str]:
    traj, stab, conv = f.scs["trajectory"], f.scs["stability"], f.scs["convergence"]
    L = [title(scale, params, f.seeds) + "\n"]
    warning = scale_warning(f.scs, scale)
    if warning:
        L.append(warning)
    L.append(f"Scale: **{scale}** ({traj.n_robots} robots in the trajectory experiment, "
             f"{stab.n_robots} in the stability experiment, {conv.n_robots} in the convergence "
             f"experiment; {traj.run.steps}, {stab.run.steps} and {conv.run.steps} steps). "
             f"Wall time {wall / 60:.1f} min. Trajectory runs in `detect` mode unless stated. "
             "Thresholds are fixed in `colswarm/experiments/reproduce.py`, `colswarm/measures.py` and `colswarm/metrics.py`.\n")
    if f.seeds > 1:
        L.append(f"Seeds: **{f.seeds}**: every run of the report ran once per seed s = 0 .. "
                 f"{f.seeds - 1}, each robot starting off its place by a Gaussian jitter of "
                 f"{SEED_JITTER:g} d drawn with `formation.seed = s` (the perturbed start keeps "
                 "its 0.2 d). Every measure is the mean ± sample standard deviation over the "
                 "seeds (n = the seeds that gave a value); every sub-claim is judged in each "
                 "seed, holds if it holds in all of them and says in how many it held. "
                 "Figures and videos show seed 0.\n")
    L.append("Each claim is split into sub-claims, each judged on its own figures: a claim "
             "holds if all of its sub-claims hold, fails if any fails, and is not testable "
             "(at this scale, or below the noise floor) if none fails and one cannot be "
             "shown by these runs.\n")
    if note:
        L.append(note + "\n")
    return L


def _md_summary(f: Findings) -> str:
    rows = []
    for c in f.claims.values():
        k = sum(s.verdict == HOLDS for s in c.subs)
        subs = f"{k} of {len(c.subs)} hold"
        bad = c.not_holding
        if bad:
            subs += "; " + "; ".join(
                f"{v}: " + ", ".join(s.text for s in bad if s.verdict == v)
                for v in dict.fromkeys(s.verdict for s in bad))
        check = "; ".join(c.disagreeing) or "-"
        rows.append(f"| {c.claim} | {c.shown} | {subs} | {check} |")
    text = ("## Summary\n\n| claim | verdict | sub-claims that hold | cross-check |\n|---|---|---|---|\n"
            + "\n".join(rows) + "\n")
    flags = [(c, fl) for c in f.claims.values() for fl in c.flags]
    if flags:
        text += "\n" + "\n".join(f"- **Cross-check ({c.claim}):** {fl}." for c, fl in flags) + "\n"
    return text


def _md_claim(c: Claim) -> list[str]:
    """A claim's verdict, its sub-claims with their figures, and its cross-checks."""
    L = [f"\n**Verdict, {c.claim}: {c.shown}** ({c.tally}).\n",
         "| sub-claim | judged on | figures | verdict |\n|---|---|---|---|"]
    for s in c.subs:
        L.append(f"| {s.full} | {s.source} | {s.numbers} | {s.shown}"
                 + (f": {s.why}" if s.why and s.verdict != HOLDS else "") + " |")
    L += [f"\n**Cross-check:** {fl}." for fl in c.flags]
    L.append("")
    return L


def _md_convergence(f: Findings) -> list[str]:
    L = ["## 1. Convergence without collision (Fig. 7)\n"]
    L.append("> \"the all patterns converge to the target position after enough time has "
             "passed\"\n")
    L.append(f"Vg = sum_i kg (x_i - xg + a d)^2 (per-rank targets, no obstacles). Holds for a "
             f"pattern if Vg never increases and ends below {CONVERGED_VG:g} of its start.\n")
    L.append("In the paper's setting the robots start exactly in formation, so the formation "
             "and robot-robot terms stay 0 and every pattern gives the same Vg (the target term "
             "alone): this part cannot tell the patterns apart. The second table starts from a "
             "perturbed grid (`convergence_perturbed.toml`: jitter 0.2 d, seeded, target 200 d "
             "farther), where the formation law acts.\n")
    if f.seeds > 1:
        L.append(f"With --seeds the robots start off their places by {SEED_JITTER:g} d, so the "
                 "formation and robot-robot terms act a little here too.\n")
    L.append("| pattern | run | Vg[0] | Vg[end] | ratio | never increases | converges |\n"
             "|---|---|---|---|---|---|---|")
    for p, c in f.conv.items():
        L.append(f"| ({p}) | {c['status']} | {c['vg0']:.4g} | {c['vg_end']:.4g} | "
                 f"{c['vg_ratio']:.3g} | {_fmt(c['mono'])} | {_fmt(f.conv_ok[p])} |")
    L += _md_claim(f.claims["converge"])
    L.append(f"From the perturbed start a pattern converges if its run completes, Vg ends below "
             f"{CONVERGED_VG:g} of its start and the mean formation error below "
             f"{CONVERGED_FORMATION:g} of its start (Vg need not fall at every step here: the "
             "formation law moves robots against their own targets while it repairs the grid).\n")
    L.append("| pattern | run | Vg ratio | Vg never increases | formation error at start | "
             "at end | ratio | converges |\n|---|---|---|---|---|---|---|---|")
    for p, c in f.pert.items():
        L.append(f"| ({p}) | {c['status']} | {c['vg_ratio']:.3g} | {_fmt(c['mono'])} | "
                 f"{c['fe0']:.3g} | {c['fe_end']:.3g} | {c['fe_ratio']:.3g} | "
                 f"{_fmt(f.pert_ok[p])} |")
    L += _md_claim(f.claims["converge_perturbed"])
    return L


def _md_oscillation(f: Findings) -> list[str]:
    L = ["## 2. Oscillation near obstacles (Figs. 8-10)\n"]
    L.append("> \"In pattern (a), oscillatory behaviours are observed near the obstacles. "
             "Patterns (b) and (c) ... also show oscillatory behaviours.\" \"(d) ... reduces "
             "the oscillatory behaviours near obstacles.\"\n")
    L.append(f"Reversals: lateral direction reversals per robot while within D of an obstacle "
             f"(a pattern oscillates above {OSCILLATING_REVERSALS:g}). Second difference: mean "
             "|p[k] - 2 p[k-1] + p[k-2]| over the robots within D, averaged over the steps with "
             "such robots.\n")
    L.append("| pattern | run | robots near | reversals per robot | second difference | "
             "oscillates |\n|---|---|---|---|---|---|")
    for p, t in f.tm.items():
        L.append(f"| ({p}) | {t['status']} | {t['robots_near']} | {t['reversals_per_robot']:.3g} | "
                 f"{t['oscillation_near']:.3g} | {_fmt(f.osc[p])} |")
    L += _md_claim(f.claims["oscillate"])
    L += _md_claim(f.claims["d_less"])
    return L


def _md_recovery(f: Findings) -> list[str]:
    L = ["## 3. Formation recovery and stagnation (Figs. 8-10)\n"]
    L.append("> \"(d) ... the swarm robots are not able to recover to the desired formation "
             "after avoiding obstacles. The cause of this is thought to be the stagnation of the "
             "swarm robots in front of the large obstacle. In pattern (e) ... the swarm robots "
             "are able to recover to the desired formation without stagnating in front of the "
             "obstacle.\"\n")
    L.append(f"Recovered: the mean formation error at the last step is at most {RECOVERY_FACTOR:g} "
             f"x that of the same pattern without obstacles + {RECOVERY_SLACK:g} d, and the tail "
             "has passed the last obstacle. Recovery step: the first step after the tail passed "
             "from which that holds to the end. Stagnating: robots stalled in front of an "
             "obstacle for 50 steps or more (forward step < 0.02 d).\n")
    L.append("A run that diverged (a step beyond run.max_step) is not recovered; the errors "
             "are then compared at the last step both runs reached.\n")
    L.append("| pattern | run | run without obstacles | tail passed at step | error at end | "
             "without obstacles | recovered | recovery step | stagnating robots (max) |\n"
             "|---|---|---|---|---|---|---|---|---|")
    for p, t in f.tm.items():
        L.append(f"| ({p}) | {t['status']} | {t['free_status']} | {_fmt(t['tail_passed_step'])} | "
                 f"{t['fe_last']:.3g} | {t['fe_free_last']:.3g} | {_fmt(t['recovered'])} | "
                 f"{_fmt(t['recovery_step'])} | {t['stagnating_max']} |")
    L += _md_claim(f.claims["d_stagnates"])
    L += _md_claim(f.claims["e_recovers"])
    return L


def _md_stability(f: Findings, table2_md: str) -> list[str]:
    L = ["## 4. Stability: Fig. 11 and Table 2\n"]
    L.append("> \"the maximum eigenvalues of Patterns (a)-(c) are oscillatory and the robots "
             "divergence is large. In Patterns (d) and (e), the maximum eigenvalues are not "
             "oscillatory\" \"pattern (e) is the smallest even when the gain is changed\"\n")
    L.append(f"Spectral radius of A[k] at every step of the stability experiment. Oscillation "
             f"index: total variation / (max - min) of the series (oscillatory above "
             f"{OSCILLATORY_INDEX:g}).\n")
    L.append("| pattern | run | max spectral radius | at step | oscillation index | oscillatory |\n"
             "|---|---|---|---|---|---|")
    for p, s in f.stability.items():
        L.append(f"| ({p}) | {s['status']} | {s['rmax']:.4g} | {s['at_step']} | {s['oi']:.3g} | "
                 f"{_fmt(s.get('oscillatory', s['oi'] > OSCILLATORY_INDEX))} |")
    L.append("\nTable 2 (largest spectral radius over the run; measured / paper's):\n")
    L.append(table2_md)
    L += _md_claim(f.claims["large"])
    L += _md_claim(f.claims["fig11"])
    L += _md_claim(f.claims["table2"])
    return L


def _md_safety(f: Findings) -> list[str]:
    L = ["## 5. Safety and the two contact modes\n"]
    L.append("Trajectory experiment. `detect` is the paper's ideal dynamics (contacts counted, "
             "not resolved); in `resolve` the engine pushes overlapping robots apart. Inside: "
             "the contact validation of each run, counted at every step (contacts.csv): the "
             "robot-steps with a robot's edge inside an obstacle (clearance < 0) and with its "
             "centre inside, and the deepest penetration (d). Corrections: robots the engine "
             "moved off the integrator (8).\n")
    L.append("| pattern | mode | run | min clearance | robot-steps inside (edge, centre) | "
             "deepest penetration | min robot distance | robot-robot contacts (max, "
             "steps) | robot-obstacle contacts (max, steps) | correction steps | max robots "
             "corrected | max correction | error at end | runs differ from step |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for p in PATTERNS:
        for mode, t in (("detect", f.tm[p]), ("resolve", f.tr[p])):
            L.append(f"| ({p}) | {mode} | {t['status']} | {t['min_clearance']:.3g} | "
                     f"{_fmt(t.get('inside_edge_robot_steps'))}, "
                     f"{_fmt(t.get('inside_centre_robot_steps'))} | "
                     f"{_fmt(t.get('deepest_penetration'))} | "
                     f"{t['min_robot_distance']:.3g}"
                     f" | {t['rr_max']}, {t['rr_steps']} | {t['ro_max']}, {t['ro_steps']} | "
                     f"{t['correction_steps']} | {t['corrections_max']} | "
                     f"{t['correction_max']:.3g} | {t['fe_last']:.3g} | "
                     f"{_fmt(f.parted[p]) if mode == 'resolve' else ''} |")
    L.append("")
    return L


def render(out: Path, f: Findings, table2_md: str, figures: list[Path], videos: list[Path],
           scale: str, wall: float, note: str = "", params: str = "defaults") -> str:
    """The report's markdown from its findings (``judge``): the title (scale,
    parameter set, seeds), the summary of the verdicts and cross-checks, a
    section per claim with its measures and sub-claims, the figures and videos
    (linked relative to ``out``)."""
    L = _md_head(f, scale, wall, note, params)
    L.append(_md_summary(f))
    for section in (_md_convergence(f), _md_oscillation(f), _md_recovery(f),
                    _md_stability(f, table2_md), _md_safety(f)):
        L += section
    L.append("## Figures and videos\n")
    L += [f"- [{p.name}]({p.relative_to(out)})" for p in figures]
    L += [f"- [{p.name}]({p.relative_to(out)})" for p in videos]
    return "\n".join(L) + "\n"


def report(out: Path, scs: dict[str, Scenario], runs: dict[str, dict[str, Any]],
           table2_md: str, table2: dict[tuple[str, str], float], figures: list[Path],
           videos: list[Path], scale: str, wall: float, note: str = "",
           params: str = "defaults") -> str:
    """The report's markdown: the verdicts computed from the runs (``judge``),
    then written (``render``)."""
    return render(out, judge(scs, runs, table2), table2_md, figures, videos, scale, wall, note,
                  params)


def table2_seeds_md(t2: dict[tuple[str, str], Any], steps: int, seeds: int) -> str:
    """Table 2 over seeds (each cell a Stat of the seeds' values) beside the paper's."""
    from .table2 import PAPER

    cols = list(dict.fromkeys(c for _, c in t2))
    L = [(f"Largest spectral radius of A[k] over {steps} steps (every step analysed), mean ± "
          f"sample std over {seeds} seeds (n); measured here / paper's Table 2."), "",
         "| pattern | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for p, pat in PATTERNS.items():
        L.append(f"| ({p}) {pat.name} | " + " | ".join(
            f"{t2[(p, c)]:.3g} / {PAPER[p][i]:g}" for i, c in enumerate(cols)) + " |")
    return "\n".join(L) + "\n"


def _figures_and_videos(out: Path, first: Path, scale: str, videos: bool
                        ) -> tuple[list[Path], list[Path]]:
    """The report's figures into OUT/figures/ and (``videos``) the five
    trajectory videos into OUT/videos/, from the runs in ``first`` (seed 0's
    with several seeds)."""
    from ..viz.plots import plot_runs
    from ..viz.render import VideoOptions, render_run

    figs = []
    fig_dir = out / "figures"
    wanted = {"trajectory": {"fig8_trajectories.png", "fig9_trajectories_zoom.png",
                             "fig10_head_x.png", "formation_error.png", "clearance.png"},
              "stability": {"fig11_spectral_radius.png"},
              "convergence": {"fig7_vg.png"}}
    for group, names in (("trajectory", [f"trajectory-{p}-detect" for p in PATTERNS]),
                         ("stability", [f"stability-{p}" for p in PATTERNS]),
                         # Fig. 7 with the perturbed start beside the paper's
                         ("convergence", [f"convergence-{p}" for p in PATTERNS]
                          + [f"convergence_perturbed-{p}" for p in PATTERNS])):
        made = plot_runs([first / n for n in names], fig_dir / group)
        for f in made:
            if f.name in wanted[group]:
                figs.append(f)
            else:
                f.unlink()
    vids = []
    if videos:
        opt = VideoOptions(size=(1280, 720) if scale == "full" else (640, 368))
        for p in PATTERNS:
            vids.append(render_run(first / f"trajectory-{p}-detect",
                                   out / "videos" / f"trajectory-{p}.mp4", opt, progress=False))
    return figs, vids


def reproduce(root: Path, out: Path, scale: str, workers: int, progress: bool = True,
              videos: bool = True, params: str = "defaults", seeds: int = 1
              ) -> tuple[Path, str]:
    """Run the paper's experiments and write the reproduction report ``OUT/REPORT.md``.

    The runs of ``plan`` (5 patterns x trajectory in detect and resolve
    mode and without obstacles, stability with the analysis at every step,
    convergence and perturbed convergence: 30 runs) into ``OUT/runs/``,
    Table 2 into ``OUT/table2/``, the figures into ``OUT/figures/`` and
    (``videos``) the five trajectory videos into ``OUT/videos/``.  A run
    whose folder was made from the same inputs (content key) is reused.
    With ``seeds`` K > 1 every run and Table 2 run once per seed s = 0 ..
    K-1 from a jittered start (``seeded``), into ``OUT/runs/seed-<s>/`` and
    ``OUT/table2/seed-<s>/``; the report gives every measure over the seeds
    and every verdict with the seeds it held in (``judge_seeds``).

    Parameters
    ----------
    root : path
        The folder of the paper's scenario files (``scenarios/``).
    out : path
        The output folder (created).
    scale : {"full", "small"}
        "full": the paper's swarms and steps (hours); "small": 20 x 20
        versions with fewer steps (``small``).
    workers : int
        Dask worker processes (1: in this process).
    progress : bool
        Show progress bars.
    videos : bool
        Also render the trajectory videos.
    params : str
        "defaults" (the scenario files' values), "calibrated"
        (``ROOT/calibrated/params.toml``) or the path of a parameter file
        (a ``[control]`` table applied on top of each scenario).
    seeds : int
        K >= 1: 1 (default) runs each case once, from the scenario files'
        start; K > 1 runs each K times, from starts jittered by SEED_JITTER d
        with formation.seed = 0 .. K-1.

    Returns
    -------
    path : Path
        ``OUT/REPORT.md``.
    text : str
        Its markdown.

    Examples
    --------
    What a small-scale report would run (it takes minutes, so only its plan
    here):

    >>> import tempfile
    >>> from pathlib import Path
    >>> from colswarm.experiments.reproduce import plan, scenarios
    >>> scs = scenarios(Path("scenarios"), "small")
    >>> sorted(scs), scs["stability"].n_robots, scs["stability"].run.steps
    (['convergence', 'convergence_perturbed', 'stability', 'trajectory'], 400, 300)
    >>> runs = plan(scs, Path(tempfile.mkdtemp()))
    >>> len(runs), [name for name, _, _, _ in runs][:3]
    (30, ['trajectory-a-detect', 'trajectory-a-resolve', 'trajectory-a-free'])
    """
    from ..records import atomic_write, read_run, reusable
    from .table2 import COLUMNS as T2COLS
    from .table2 import run_table2

    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds = {seeds!r}: must be an integer >= 1")
    t0 = time.perf_counter()
    ppath = params_file(params, root)
    scs = scenarios(root, scale, ppath)
    note = params_note(params, ppath, load_params(ppath))
    out.mkdir(parents=True, exist_ok=True)
    # one seed: the scenario files' own start, the runs in OUT/runs/<name> as always
    seed_list: list[int | None] = [None] if seeds == 1 else list(range(seeds))
    scs_of = {s: scs if s is None else seeded(scs, s) for s in seed_list}
    cases = [c for s in seed_list for c in plan(scs_of[s], out, s)]
    # a run that ended is reused only if its folder was made from the same inputs
    todo, reasons = [], {}
    for c in cases:
        ok, why = reusable(Path(c[-1]), case_key(c))
        reasons[c[0]] = why
        if not ok:
            todo.append(c)
    reused = len(cases) - len(todo)
    more = "" if seeds == 1 else f", {seeds} seeds"
    print(f"reproduce ({scale}, {params} parameters{more}): {len(cases)} runs: reusing {reused} "
          f"made from the same inputs, running {len(todo)}", flush=True)
    results = run_parallel(run_case, todo, workers, progress, desc=f"reproduce ({scale})")
    # a run that another process finished meanwhile (same inputs) was reused, not run
    reasons.update({r["name"]: r["why"] for r in results if r["reused"]})
    ran = {r["name"] for r in results if not r["reused"]}
    reused = len(cases) - len(ran)
    import csv

    measures, t2s, failed = [], [], []
    t2counts = {"ran": 0, "reused": 0}
    for s in seed_list:
        # one seed's runs in memory at a time (a full-scale trajectory run holds ~100 MB)
        prefix = "" if s is None else f"seed-{s}/"
        runs = {c[0][len(prefix):]: read_run(Path(c[-1])) for c in cases
                if c[0].startswith(prefix) and "/" not in c[0][len(prefix):]}
        failed += [(prefix + name, r["manifest"]) for name, r in runs.items()
                   if r["manifest"]["status"] != "complete"]
        measures.append(measure(scs_of[s], runs))
        del runs
        # its cells are reused by content key too (table2.csv keeps each cell's key)
        t2dir = out / "table2" / ("" if s is None else f"seed-{s}")
        t2md, counts = run_table2(scs_of[s]["stability"], t2dir, workers, None, 1, progress)
        t2counts = {k: t2counts[k] + counts[k] for k in t2counts}
        with open(t2dir / "table2.csv", newline="") as fh:
            t2 = {(r["pattern"], r["column"]): float(r["max_spectral_radius"])
                  for r in csv.DictReader(fh)}
        assert len(t2) == len(PATTERNS) * len(T2COLS)
        t2s.append(t2)
    findings = judge_seeds(scs_of[seed_list[0]], measures, t2s)
    if seeds > 1:
        t2md = table2_seeds_md(findings.table2, scs["stability"].run.steps, seeds)
    figs, vids = _figures_and_videos(out, out / "runs" / ("" if seeds == 1 else "seed-0"),
                                     scale, videos)
    text = render(out, findings, t2md, figs, vids, scale, time.perf_counter() - t0, note, params)
    text += ("\n## Runs reused\n\nA run is reused only when its folder's manifest records the "
             "same content key (a hash of the resolved scenario, steps, recording, analysis "
             "stride and scope, and numerics version) and its run ended. "
             f"This report ran {len(ran)} of {len(cases)} runs and reused {reused}; of Table 2 "
             f"it ran {t2counts['ran']} cells and reused {t2counts['reused']}.\n\n"
             "| run | ran or reused | why |\n|---|---|---|\n" + "\n".join(
                 f"| {name} | {'ran' if name in ran else 'reused'} | {why} |"
                 for name, why in reasons.items()) + "\n")
    if failed:
        text += "\n## Runs that did not complete\n\n" + "\n".join(
            f"- {name}: {man['status']}: {man['message']}" for name, man in failed) + "\n"
    atomic_write(out / "REPORT.md", lambda fh: fh.write(text), "w")
    return out / "REPORT.md", text
