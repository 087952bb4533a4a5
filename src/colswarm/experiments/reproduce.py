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
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def plan(scs: dict[str, Scenario], out: Path) -> list[tuple[str, dict[str, Any], int | None, str]]:
    """The report's runs: (name, resolved scenario, stability stride, folder)."""
    cases = []
    traj = scs["trajectory"]
    free = Scenario.from_dict({**traj.to_dict(), "obstacles": [], "name": traj.name + "-free"})

    def case(name: str, sc: Scenario, pattern: str, mode: str = "detect",
             every: int | None = None) -> None:
        resolved = sc.with_overrides({"control.pattern": pattern, "run.contacts": mode})
        cases.append((name, resolved.to_dict(), every, str(out / "runs" / name)))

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


# ---------------------------------------------------------------------- report
def _v(ok: bool | None, partly: bool = False) -> str:
    return "partly" if partly else ("holds" if ok else "does not hold")


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, as the report's summary names it, and its
    verdict: "holds", "partly" or "does not hold"."""

    claim: str
    verdict: str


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
    the detect and resolve runs differ; ``claims``: by key, in the
    summary's order."""

    scs: dict[str, Scenario]
    conv: dict[str, dict[str, Any]]
    conv_ok: dict[str, bool]
    pert: dict[str, dict[str, Any]]
    pert_ok: dict[str, bool]
    tm: dict[str, dict[str, Any]]
    tr: dict[str, dict[str, Any]]
    osc: dict[str, bool]
    stability: dict[str, dict[str, Any]]
    parted: dict[str, int | None]
    claims: dict[str, Claim]

    def verdict(self, key: str) -> str:
        return self.claims[key].verdict


def _tally(oks: list[bool]) -> str:
    """holds if all, partly if some, does not hold if none."""
    return _v(all(oks), partly=any(oks) and not all(oks))


def _judge_convergence(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Fig. 7, from the paper's start and from the perturbed one."""
    conv = {p: convergence_measures(runs[f"convergence-{p}"]) for p in PATTERNS}
    pert = {p: convergence_measures(runs[f"convergence_perturbed-{p}"]) for p in PATTERNS}
    conv_ok = {p: c["mono"] and c["vg_ratio"] <= CONVERGED_VG and c["complete"]
               for p, c in conv.items()}
    pert_ok = {p: (c["complete"] and c["vg_ratio"] <= CONVERGED_VG
                   and c["fe_ratio"] <= CONVERGED_FORMATION) for p, c in pert.items()}
    claims = {
        "converge": Claim("Fig. 7: all patterns converge to the target",
                          _tally(list(conv_ok.values()))),
        "converge_perturbed": Claim(("Fig. 7 from a perturbed start: all patterns converge "
                                     "(target and formation)"), _tally(list(pert_ok.values()))),
    }
    return {"conv": conv, "conv_ok": conv_ok, "pert": pert, "pert_ok": pert_ok, "claims": claims}


def _judge_trajectory(tm: dict[str, dict[str, Any]]) -> tuple[dict[str, bool], dict[str, Claim]]:
    """Figs. 8-10: oscillation near obstacles, recovery and stagnation."""
    osc = {p: tm[p]["reversals_per_robot"] > OSCILLATING_REVERSALS for p in PATTERNS}
    less_r = tm["d"]["reversals_per_robot"] < min(tm[p]["reversals_per_robot"] for p in "abc")
    less_o = tm["d"]["oscillation_near"] < min(tm[p]["oscillation_near"] for p in "abc")
    d_norec, d_stag = not tm["d"]["recovered"], tm["d"]["stagnating_max"] > 0
    e_rec, e_nostag = tm["e"]["recovered"], tm["e"]["stagnating_max"] == 0
    return osc, {
        "oscillate": Claim("(a), (b), (c) oscillate near obstacles", _tally([osc[p] for p in "abc"])),
        "d_less": Claim("(d) oscillates less than (a)-(c)",
                        _v(less_r and less_o, partly=less_r != less_o)),
        "d_stagnates": Claim("(d) does not recover; it stagnates in front of the large obstacle",
                             _v(d_norec and d_stag, partly=d_norec != d_stag)),
        "e_recovers": Claim("(e) recovers the formation without stagnating",
                            _v(e_rec and e_nostag, partly=e_rec != e_nostag)),
    }


def _judge_stability(runs: dict[str, dict[str, Any]], table2: dict[tuple[str, str], float]
                     ) -> tuple[dict[str, dict[str, Any]], dict[str, Claim]]:
    """Fig. 11 and Table 2."""
    stab: dict[str, dict[str, Any]] = {}
    for p in PATTERNS:
        st = runs[f"stability-{p}"]["stability"]
        rho = st["spectral_radius"]
        stab[p] = {"status": _status(runs[f"stability-{p}"]), "rmax": float(rho.max()),
                   "at_step": int(st["step"][rho.argmax()]), "oi": oscillation_index(rho)}
    big = all(stab[p]["rmax"] >= LARGE_RADIUS for p in "bc")
    osc_abc = [stab[p]["oi"] > OSCILLATORY_INDEX for p in "abc"]
    calm_de = [stab[p]["oi"] <= OSCILLATORY_INDEX for p in "de"]
    good = all(osc_abc) and all(calm_de)
    cols = sorted({c for _, c in table2})
    e_small = [min(PATTERNS, key=lambda p: table2[(p, c)]) == "e" for c in cols]
    return stab, {
        "large": Claim("(b), (c) maximum eigenvalue tens to hundreds", _v(big, partly=any(
            stab[p]["rmax"] >= LARGE_RADIUS for p in "bc") and not big)),
        "fig11": Claim("(a)-(c) oscillatory, (d), (e) not (Fig. 11)",
                       _v(good, partly=not good and (any(osc_abc) or any(calm_de)))),
        "table2": Claim("Table 2: (e) smallest in every column", _tally(e_small)),
    }


def judge(scs: dict[str, Scenario], runs: dict[str, dict[str, Any]],
          table2: dict[tuple[str, str], float]) -> Findings:
    """The measures of the report's runs (read_run's data, by plan's names) and
    the verdict on each claim, against the thresholds of this module."""
    traj = scs["trajectory"]
    tm = {p: trajectory_measures(runs[f"trajectory-{p}-detect"], runs[f"trajectory-{p}-free"], traj)
          for p in PATTERNS}
    tr = {p: trajectory_measures(runs[f"trajectory-{p}-resolve"], runs[f"trajectory-{p}-free"],
                                 traj) for p in PATTERNS}
    conv = _judge_convergence(runs)
    osc, traj_claims = _judge_trajectory(tm)
    stab, stab_claims = _judge_stability(runs, table2)
    claims = dict(conv.pop("claims"))
    claims.update(traj_claims)
    claims.update(stab_claims)
    parted = {p: divergence_step(runs[f"trajectory-{p}-detect"], runs[f"trajectory-{p}-resolve"])
              for p in PATTERNS}
    return Findings(scs=scs, tm=tm, tr=tr, osc=osc, stability=stab, parted=parted,
                    claims=claims, **conv)


# -------------------------------------------------------------- the markdown
def _md_head(f: Findings, scale: str, wall: float, note: str) -> list[str]:
    traj, stab, conv = f.scs["trajectory"], f.scs["stability"], f.scs["convergence"]
    L = ["# colswarm reproduction report\n"]
    L.append(f"Scale: **{scale}** ({traj.n_robots} robots in the trajectory experiment, "
             f"{stab.n_robots} in the stability experiment, {conv.n_robots} in the convergence "
             f"experiment; {traj.run.steps}, {stab.run.steps} and {conv.run.steps} steps). "
             f"Wall time {wall / 60:.1f} min. Trajectory runs in `detect` mode unless stated. "
             "Thresholds are fixed in `colswarm/reproduce.py` and `colswarm/metrics.py`.\n")
    if note:
        L.append(note + "\n")
    return L


def _md_summary(f: Findings) -> str:
    return "## Summary\n\n| claim | verdict |\n|---|---|\n" + "\n".join(
        f"| {c.claim} | {c.verdict} |" for c in f.claims.values()) + "\n"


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
    L.append("| pattern | run | Vg[0] | Vg[end] | ratio | never increases | verdict |\n"
             "|---|---|---|---|---|---|---|")
    for p, c in f.conv.items():
        L.append(f"| ({p}) | {c['status']} | {c['vg0']:.4g} | {c['vg_end']:.4g} | "
                 f"{c['vg_ratio']:.3g} | {_fmt(c['mono'])} | {_v(f.conv_ok[p])} |")
    L.append(f"\n**Verdict (paper's setting): {f.verdict('converge')}.**\n")
    L.append(f"From the perturbed start a pattern converges if its run completes, Vg ends below "
             f"{CONVERGED_VG:g} of its start and the mean formation error below "
             f"{CONVERGED_FORMATION:g} of its start (Vg need not fall at every step here: the "
             "formation law moves robots against their own targets while it repairs the grid).\n")
    L.append("| pattern | run | Vg ratio | Vg never increases | formation error at start | "
             "at end | ratio | verdict |\n|---|---|---|---|---|---|---|---|")
    for p, c in f.pert.items():
        L.append(f"| ({p}) | {c['status']} | {c['vg_ratio']:.3g} | {_fmt(c['mono'])} | "
                 f"{c['fe0']:.3g} | {c['fe_end']:.3g} | {c['fe_ratio']:.3g} | "
                 f"{_v(f.pert_ok[p])} |")
    L.append(f"\n**Verdict (perturbed start): {f.verdict('converge_perturbed')}.**\n")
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
    L.append(f"\n**Verdict, (a)-(c) oscillate: {f.verdict('oscillate')}.** **(d) oscillates less "
             f"than each of (a)-(c) (both measures): {f.verdict('d_less')}.**\n")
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
    L.append(f"\n**Verdict, (d) does not recover and stagnates: {f.verdict('d_stagnates')}.** "
             f"**(e) recovers without stagnating: {f.verdict('e_recovers')}.**\n")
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
                 f"{_fmt(s['oi'] > OSCILLATORY_INDEX)} |")
    L.append("\nTable 2 (largest spectral radius over the run; measured / paper's):\n")
    L.append(table2_md)
    L.append("")
    return L


def _md_safety(f: Findings) -> list[str]:
    L = ["## 5. Safety and the two contact modes\n"]
    L.append("Trajectory experiment. `detect` is the paper's ideal dynamics (contacts counted, "
             "not resolved); in `resolve` the engine pushes overlapping robots apart. Penetration: "
             "-(min clearance) when negative. Corrections: robots the engine moved off the "
             "integrator (8).\n")
    L.append("| pattern | mode | run | min clearance | min robot distance | robot-robot contacts (max, "
             "steps) | robot-obstacle contacts (max, steps) | correction steps | max robots "
             "corrected | max correction | error at end | runs differ from step |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for p in PATTERNS:
        for mode, t in (("detect", f.tm[p]), ("resolve", f.tr[p])):
            L.append(f"| ({p}) | {mode} | {t['status']} | {t['min_clearance']:.3g} | "
                     f"{t['min_robot_distance']:.3g}"
                     f" | {t['rr_max']}, {t['rr_steps']} | {t['ro_max']}, {t['ro_steps']} | "
                     f"{t['correction_steps']} | {t['corrections_max']} | "
                     f"{t['correction_max']:.3g} | {t['fe_last']:.3g} | "
                     f"{_fmt(f.parted[p]) if mode == 'resolve' else ''} |")
    L.append("")
    return L


def render(out: Path, f: Findings, table2_md: str, figures: list[Path], videos: list[Path],
           scale: str, wall: float, note: str = "") -> str:
    """The report's markdown from its findings (``judge``): the summary of the
    verdicts, a section per claim with its measures, the figures and videos
    (linked relative to ``out``)."""
    L = _md_head(f, scale, wall, note)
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
           videos: list[Path], scale: str, wall: float, note: str = "") -> str:
    """The report's markdown: the verdicts computed from the runs (``judge``),
    then written (``render``)."""
    return render(out, judge(scs, runs, table2), table2_md, figures, videos, scale, wall, note)


def reproduce(root: Path, out: Path, scale: str, workers: int, progress: bool = True,
              videos: bool = True, params: str = "defaults") -> tuple[Path, str]:
    """Run the paper's experiments and write the reproduction report ``OUT/REPORT.md``.

    The runs of ``plan`` (5 patterns x trajectory in detect and resolve
    mode and without obstacles, stability with the analysis at every step,
    convergence and perturbed convergence: 30 runs) into ``OUT/runs/``,
    Table 2 into ``OUT/table2/``, the figures into ``OUT/figures/`` and
    (``videos``) the five trajectory videos into ``OUT/videos/``.  A run
    whose folder was made from the same inputs (content key) is reused.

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
    from ..viz.plots import plot_runs
    from ..viz.render import VideoOptions, render_run
    from .table2 import COLUMNS as T2COLS
    from .table2 import run_table2

    t0 = time.perf_counter()
    ppath = params_file(params, root)
    scs = scenarios(root, scale, ppath)
    note = params_note(params, ppath, load_params(ppath))
    out.mkdir(parents=True, exist_ok=True)
    cases = plan(scs, out)
    # a run that ended is reused only if its folder was made from the same inputs
    todo, reasons = [], {}
    for c in cases:
        ok, why = reusable(Path(c[-1]), case_key(c))
        reasons[c[0]] = why
        if not ok:
            todo.append(c)
    reused = len(cases) - len(todo)
    print(f"reproduce ({scale}, {params} parameters): {len(cases)} runs: reusing {reused} made from the same "
          f"inputs, running {len(todo)}", flush=True)
    results = run_parallel(run_case, todo, workers, progress, desc=f"reproduce ({scale})")
    # a run that another process finished meanwhile (same inputs) was reused, not run
    reasons.update({r["name"]: r["why"] for r in results if r["reused"]})
    ran = {r["name"] for r in results if not r["reused"]}
    reused = len(cases) - len(ran)
    runs = {c[0]: read_run(Path(c[-1])) for c in cases}
    failed = [(name, r["manifest"]) for name, r in runs.items()
              if r["manifest"]["status"] != "complete"]
    # its cells are reused by content key too (table2.csv keeps each cell's key)
    t2md, t2counts = run_table2(scs["stability"], out / "table2", workers, None, 1, progress)
    import csv

    with open(out / "table2" / "table2.csv", newline="") as fh:
        t2 = {(r["pattern"], r["column"]): float(r["max_spectral_radius"])
              for r in csv.DictReader(fh)}
    assert len(t2) == len(PATTERNS) * len(T2COLS)
    figs = []
    fig_dir = out / "figures"
    wanted = {"trajectory": {"fig8_trajectories.png", "fig9_trajectories_zoom.png",
                             "fig10_head_x.png", "formation_error.png", "clearance.png"},
              "stability": {"fig11_spectral_radius.png"},
              "convergence": {"fig7_vg.png"}}
    for group, names in (("trajectory", [f"trajectory-{p}-detect" for p in PATTERNS]),
                         ("stability", [f"stability-{p}" for p in PATTERNS]),
                         ("convergence", [f"convergence-{p}" for p in PATTERNS])):
        made = plot_runs([out / "runs" / n for n in names], fig_dir / group)
        for f in made:
            if f.name in wanted[group]:
                figs.append(f)
            else:
                f.unlink()
    vids = []
    if videos:
        opt = VideoOptions(size=(1280, 720) if scale == "full" else (640, 368))
        for p in PATTERNS:
            vids.append(render_run(out / "runs" / f"trajectory-{p}-detect",
                                   out / "videos" / f"trajectory-{p}.mp4", opt, progress=False))
    text = report(out, scs, runs, t2md, t2, figs, vids, scale, time.perf_counter() - t0, note)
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
