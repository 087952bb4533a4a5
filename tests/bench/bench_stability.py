"""Benchmark of the stability analysis (issue "Speed, part 2"), side by side in
one process over the same states: steps 0-400 of patterns (a), (d), (e) on
scenarios/stability.toml (N = 2,500).  Per step it times

* new:  linearise + SpectrumSolver (colswarm.stability), warm-started along the run,
* old:  the previous COO assembly + the previous SpectrumSolver (ARPACK, ncv 40,
        warm start from the previous eigenvector only), kept below for comparison,
* cold: one ``eigsh(A, k=1, which='LM')`` on the same A[k] (eigs for (c)),
* max:  linearise + MaxSpectrum (what ``colswarm table2`` pays per analysed
        step: a bound at every step, a solve where it could hold the maximum),

and prints the medians and means, the ratios cold / new of the medians and of
the means (the means: the time over the same states, the measure the issue
quotes its 1.5-2.6x in; the floor: >= 4) and cold / old,
and how far old and new values differ (new is checked against dense solves by
tests/test_stability_speed.py).  BLAS runs on one thread, as in colswarm
table2's workers.

    PYTHONPATH=src python tests/bench/bench_stability.py [--steps 400] [--patterns ade]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the tests' reference assembly

import numpy as np
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs, eigsh

from colswarm.config import load_scenario
from colswarm.simulate import Simulation
from colswarm.stability import (
    Linearisation,
    MaxSpectrum,
    SpectrumSolver,
    linearise,
)

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "stability.toml"


# ------------------------------------------------ the previous implementation
def old_linearise(ctrl, p, geom):
    """A[k] through a scipy COO -> CSR build from Python lists (before the change),
    the same code as the tests' reference of the compiled assembly."""
    from tests.test_stability_speed import coo_linearise

    a = geom.weights
    half = len(a) // 2
    return Linearisation(coo_linearise(ctrl, p, geom), bool(np.array_equal(a[:half], a[half:])))


class OldSpectrumSolver:
    """The previous SpectrumSolver: LM (then LA if needed), tol 1e-8, ncv 40,
    warm-started from the previous eigenvector alone."""

    def __init__(self):
        self._v = {}

    def _solve(self, A, which, symmetric):
        n = A.shape[0]
        v0 = self._v.get(which)
        v0 = np.random.default_rng(0).standard_normal(n) if v0 is None else np.real(v0)
        op = LinearOperator(A.shape, matvec=lambda x: A @ x, dtype=float)
        kw = {"k": 1, "which": which, "tol": 1e-8, "v0": v0, "ncv": min(n, 40),
              "maxiter": 20 * n}
        try:
            w, v = (eigsh if symmetric else eigs)(op, **kw)
        except ArpackNoConvergence as e:
            w, v = e.eigenvalues, e.eigenvectors
        self._v[which] = v[:, 0].real if symmetric else v[:, 0]
        return complex(w[0])

    def __call__(self, lin):
        sym = lin.symmetric
        lam = self._solve(lin.A, "LM", sym)
        if sym and lam.real > 0:
            return abs(lam), lam.real
        return abs(lam), self._solve(lin.A, "LA" if sym else "LR", sym).real


# ------------------------------------------------------------------- bench
def bench(pattern: str, steps: int) -> dict:
    sc = load_scenario(SCENARIO)
    sim = Simulation(sc, pattern=pattern, pipelined=False)
    pos = sim.run(steps=steps, record_every=1).positions
    ctrl = sim.controller
    new, old, top = SpectrumSolver(), OldSpectrumSolver(), MaxSpectrum()
    # compile and warm up once, outside the timings
    SpectrumSolver()(linearise(ctrl, pos[0]))
    MaxSpectrum()(linearise(ctrl, pos[0]))
    t_new, t_old, t_cold, t_max, dev, its = [], [], [], [], [], []
    top_rho, all_rho, solved = -np.inf, -np.inf, 0
    for k in range(steps + 1):
        _, geom = ctrl(pos[k])
        t0 = time.perf_counter()
        spec = new(linearise(ctrl, pos[k], geom))
        t1 = time.perf_counter()
        o = old(old_linearise(ctrl, pos[k], geom))
        t2 = time.perf_counter()
        lin = linearise(ctrl, pos[k], geom)
        t3 = time.perf_counter()
        (eigsh if lin.symmetric else eigs)(lin.A, k=1, which="LM")
        t4 = time.perf_counter()
        m = top(linearise(ctrl, pos[k], geom))
        t_max.append(time.perf_counter() - t4)
        if m is not None:
            top_rho, solved = max(top_rho, m.spectral_radius), solved + 1
        all_rho = max(all_rho, spec.spectral_radius)
        t_new.append(t1 - t0)
        t_old.append(t2 - t1)
        t_cold.append(t4 - t3)
        its.append(spec.iterations)
        dev.append(max(abs(spec.spectral_radius - o[0]) / o[0],
                       abs(spec.max_real - o[1]) / abs(o[1])))
    ms = {name: 1e3 * np.asarray(t) for name, t in
          (("new", t_new), ("old", t_old), ("cold", t_cold), ("max", t_max))}
    dev_a = np.asarray(dev)
    return {"pattern": pattern, "steps": steps + 1,
            **{f"{k}_median": float(np.median(v)) for k, v in ms.items()},
            **{f"{k}_mean": float(np.mean(v)) for k, v in ms.items()},
            "per_step_ratio_median": float(np.median(ms["cold"] / ms["new"])),
            "certified": int(np.sum(np.asarray(its) == 1)),
            "old_vs_new_over_1e-6": int(np.sum(dev_a > 1e-6)), "old_vs_new_max": float(dev_a.max()),
            "max_solved": solved, "max_rel": abs(top_rho - all_rho) / all_rho}


def table2_check(ranks: int, steps: int) -> None:
    """Table 2 reduced (ranks x ranks robots, ``steps`` steps) for (a), (d), (e):
    the largest spectral radius of each cell from the old and the new solver on
    the same states, and a tight eigsh (tol 1e-13) at the new argmax step."""
    from colswarm.experiments.table2 import COLUMNS

    base = load_scenario(SCENARIO).with_overrides(
        {"formation.ranks": ranks, "formation.files": ranks, "run.steps": steps}, source="t2")
    print(f"reduced Table 2: {ranks} x {ranks} robots, {steps} steps; max spectral radius")
    print(f"{'cell':16}{'old':>14}{'new':>14}{'tight':>14}{'new/old-1':>11}{'new/tight-1':>12}")
    for pattern in "ade":
        for col, key, val in COLUMNS:
            sc = base.with_overrides({key: val, "control.pattern": pattern}, source="t2")
            sim = Simulation(sc, pipelined=False)
            pos = sim.run(record_every=1).positions
            ctrl = sim.controller
            new, old = SpectrumSolver(), OldSpectrumSolver()
            r_new, r_old = [], []
            for k in range(len(pos)):
                _, geom = ctrl(pos[k])
                r_new.append(new(linearise(ctrl, pos[k], geom)).spectral_radius)
                r_old.append(old(old_linearise(ctrl, pos[k], geom))[0])
            k = int(np.argmax(r_new))
            A = linearise(ctrl, pos[k]).A
            v0 = np.random.default_rng(k).standard_normal(A.shape[0])
            ends = [eigsh(A, k=1, which=w, tol=1e-13, ncv=80, v0=v0)[0][0] for w in ("LA", "SA")]
            tight = max(ends[0], -ends[1])
            mn, mo = max(r_new), max(r_old)
            print(f"({pattern}) {col:11}{mo:14.8f}{mn:14.8f}{tight:14.8f}{mn / mo - 1:11.1e}"
                  f"{mn / tight - 1:12.1e}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--patterns", default="ade")
    ap.add_argument("--table2", type=int, metavar="RANKS", default=0,
                    help="instead: the reduced Table 2 check on a RANKS x RANKS grid "
                         "(--steps steps)")
    args = ap.parse_args()
    if args.table2:
        table2_check(args.table2, args.steps)
        return
    print(f"stability analysis, N = 2,500, steps 0-{args.steps}, ms per analysed step "
          "(assembly + spectral radius + largest real part)")
    print(f"{'':4}{'new':>16}{'old':>16}{'cold eigsh':>16}{'cold/new':>10}{'(means)':>9}"
          f"{'cold/old':>10}{'step ratio':>11}{'certified':>10}{'old != new':>11}")
    tot = {"new": 0.0, "cold": 0.0}
    for p in args.patterns:
        r = bench(p, args.steps)
        print(f"({p}) " + "".join(f"{r[k + '_median']:7.2f} ({r[k + '_mean']:6.2f})"
                                    for k in ("new", "old", "cold"))
              + f"{r['cold_median'] / r['new_median']:10.1f}{r['cold_mean'] / r['new_mean']:9.1f}"
              f"{r['cold_median'] / r['old_median']:10.1f}"
              f"{r['per_step_ratio_median']:11.1f}{r['certified']:10d}"
              f"{r['old_vs_new_over_1e-6']:11d}", flush=True)
        tot["new"] += r["new_mean"]
        tot["cold"] += r["cold_mean"]
        print(f"    max scope (colswarm table2): {r['max_mean']:.2f} ms per analysed step "
              f"(mean; median {r['max_median']:.2f}), cold / max of the means "
              f"{r['cold_mean'] / r['max_mean']:.1f}x; solved {r['max_solved']} of "
              f"{r['steps']} steps; its maximum vs every step solved: {r['max_rel']:.1e} "
              "relative", flush=True)
    print(f"all patterns: cold / new of the total time over the same states "
          f"{tot['cold'] / tot['new']:.1f}x")
    print("columns: median (mean) ms; cold/new and cold/old: ratios of the medians, (means): of "
          "the means; step ratio: "
          "median of cold/new per step; certified: steps whose lambda_max came from the bounds; "
          "old != new: steps where the old solver's value differs from the new by > 1e-6 "
          "relative (the new one is checked against dense solves in tests/test_stability_speed.py)")


if __name__ == "__main__":
    main()
