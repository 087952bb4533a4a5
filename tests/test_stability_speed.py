"""The fast spectrum (colswarm.stability.SpectrumSolver) against dense solves,
step after step, on a reduced stability scenario: every value within 1e-6
relative, over the steps where the obstacle is out of reach (lambda = 1, the
shift in y, and below it the slow cluster 1 - eps lambda(L)), where it
decides, and where eigenvalue 1 is N-fold (no grid edge in force); the
bounds the solver takes lambda_max from are true bounds; the compiled
assembly equals the plain scipy build; the solver's state round-trips."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl
import scipy.sparse as sp

from colswarm.config import load_scenario
from colswarm.laws import potentials as pot
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation
from colswarm.stability import (
    MaxSpectrum,
    SpectrumSolver,
    _block_bounds,
    linearise,
    obstacle_hessian,
    radius_bound,
    repulsion_hessian,
    target_hessian_xx,
)

STABILITY = Path(__file__).resolve().parents[1] / "scenarios" / "stability.toml"


@cache
def reduced(pattern: str, **control: float):
    """The stability scenario at 10 x 10 robots (centred on the obstacle, as the
    full one), 400 steps: the obstacle is reached near step 125 and passed by
    step 300.  Returns (controller, positions of steps 0..400)."""
    sc = load_scenario(STABILITY).with_overrides(
        {"formation.ranks": 10, "formation.files": 10, "run.steps": 400,
         "control.pattern": pattern, **{f"control.{k}": v for k, v in control.items()}},
        source="reduced")
    sim = Simulation(sc, pipelined=False)
    r = sim.run(record_every=1)
    assert r.status == "complete", r.message
    return sim.controller, r.positions


def dense(lin):
    A = lin.A.toarray()
    return sl.eigvalsh(A) if lin.symmetric else np.linalg.eigvals(A)


def check_run(ctrl, positions, steps):
    """Solve the steps in order (warm starts as in a run); compare with dense."""
    solver = SpectrumSolver()
    out = []
    for k in steps:
        lin = linearise(ctrl, positions[k])
        spec = solver(lin)
        w = dense(lin)
        rho, max_real = np.abs(w).max(), w.real.max()
        assert spec.spectral_radius == pytest.approx(rho, rel=1e-6), k
        assert spec.max_real == pytest.approx(max_real, rel=1e-6, abs=1e-9), k
        out.append((k, max_real, spec.iterations, np.sum(np.abs(w - 1.0) < 1e-9)))
    return np.array(out)


def patterns(*default: str) -> list:
    """The patterns, those not in ``default`` marked integration: each runs 400
    steps against dense solves, so the default suite keeps the patterns named
    (a and e, the two ends, and any a test treats apart) and CI runs them all."""
    return [p if p in default else pytest.param(p, marks=pytest.mark.integration)
            for p in PATTERNS]


@pytest.mark.parametrize("pattern", patterns("a", "c", "e"))
def test_every_value_against_dense(pattern):
    ctrl, pos = reduced(pattern)
    rows = check_run(ctrl, pos, range(0, 401, 3))
    # the run covered both regimes the solver tells apart:
    assert np.any(rows[:, 1] > 1.05)  # the obstacle decides
    if pattern != "c":
        # the obstacle out of reach: lambda_max = 1 from the bounds, no eigensolve
        # (one matrix-vector product: the Rayleigh quotient of the shift in y)
        certified = rows[rows[:, 2] == 1]
        assert len(certified) > 20
        np.testing.assert_allclose(certified[:, 1], 1.0, rtol=0, atol=2e-7)


def test_eigenvalue_one_n_fold():
    """rho below the spacing cuts every grid edge (7) and every pair: each
    robot's y is neutral, eigenvalue 1 is N-fold where the obstacle is out of
    reach, and the obstacle alone makes the rest."""
    ctrl, pos = reduced("a", rho=0.9)
    rows = check_run(ctrl, pos, range(0, 401, 8))
    assert rows[:, 3].max() >= 90  # N = 100: 1 is (nearly) 100-fold
    assert np.any(rows[:, 1] > 1.05)


@pytest.mark.parametrize("pattern", ["a", "e"])
def test_bounds_hold(pattern):
    """The bounds are bounds: lambda_max <= 1 + max excess, lambda_min >= min low,
    at every step (a wrong sign or a path charged twice would break them), and
    the upper one is tight to 1e-9 where the obstacle is out of reach."""
    ctrl, pos = reduced(pattern)
    tight = 0
    for k in range(0, 401, 4):
        lin = linearise(ctrl, pos[k])
        A = lin.A.tocsr()
        excess, low, ok = _block_bounds(A.indptr, A.indices, A.data)
        assert ok
        w = sl.eigvalsh(A.toarray())
        assert w[-1] <= 1.0 + excess.max() + 1e-12, k
        assert w[0] >= low.min() - 1e-12, k
        tight += bool(excess.max() < 1e-9 and abs(w[-1] - 1.0) < 1e-12)
    assert tight > 10


def test_bounds_refuse_another_layout():
    """A matrix not in linearise's 2x2 block layout gets no bounds (the solver
    then solves both ends)."""
    A = sp.random(8, 8, density=0.3, random_state=1, format="csr")
    A = (A + A.T).tocsr()
    A.sort_indices()
    assert not _block_bounds(A.indptr, A.indices, A.data)[2]


def coo_linearise(ctrl, p, geom=None):
    """A[k] built entry by entry through scipy's COO -> CSR (duplicates summed):
    the plain reference of the compiled assembly (and the assembly before it,
    which tests/bench/bench_stability.py times)."""
    if geom is None:
        _, geom = ctrl(p)
    c, n = ctrl.c, len(p)
    rows, cols, vals = [np.arange(2 * n)], [np.arange(2 * n)], [np.ones(2 * n)]
    a = geom.weights
    for comp in (0, 1):
        rows += [2 * ctrl.src + comp, 2 * ctrl.src + comp]
        cols += [2 * ctrl.src + comp, 2 * ctrl.dst + comp]
        vals += [-c.eps * a, c.eps * a]
    rows.append(2 * np.arange(n))
    cols.append(2 * np.arange(n))
    vals.append(np.full(n, -c.alpha * target_hessian_xx(c.kg)))

    def blocks(i, j, h):
        for x in (0, 1):
            for y in (0, 1):
                rows.append(2 * i + x)
                cols.append(2 * j + y)
                vals.append(h[:, x, y])

    i, j = geom.pairs[:, 0], geom.pairs[:, 1]
    dx, dy = pot.pair_deltas(p, i, j)
    h = -c.alpha * repulsion_hessian(dx, dy, c.kc, c.sigma_c)
    blocks(i, i, h)
    blocks(j, j, h)
    blocks(i, j, -h)
    blocks(j, i, -h)
    near = np.nonzero(geom.detecting)[0]
    if len(near):
        s, wx, wy = ctrl.obstacle_shape(geom.obstacle_diff[near], geom.obstacle_dist[near],
                                        geom.detected[near])
        blocks(near, near, -c.alpha * obstacle_hessian(geom.obstacle_diff[near], s, wx, wy))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(2 * n, 2 * n))


@pytest.mark.parametrize("pattern", ["c", "e"])
def test_assembly_equals_coo_build(pattern):
    ctrl, pos = reduced(pattern)
    for k in (0, 130, 200, 260):
        A = linearise(ctrl, pos[k]).A
        A.check_format(full_check=True)
        ref = coo_linearise(ctrl, pos[k])
        assert abs(A - ref).max() <= 1e-15 * max(1.0, abs(ref).max()), k


def test_state_round_trip_is_bitwise():
    """A solver restored from get_state continues bit for bit (what --resume needs)."""
    ctrl, pos = reduced("e")
    steps = range(120, 220, 5)
    a = SpectrumSolver()
    full = [a(linearise(ctrl, pos[k])) for k in steps]
    b = SpectrumSolver()
    head = [b(linearise(ctrl, pos[k])) for k in steps[:10]]
    c = SpectrumSolver()
    c.set_state(b.get_state())
    tail = [c(linearise(ctrl, pos[k])) for k in steps[10:]]
    assert head + tail == full


def test_both_ends_in_one_run_against_dense():
    """Pattern (a) near the obstacle: the bottom end decides the radius at most
    steps, and the solver takes both ends from one eigsh "BE" run there (the
    state flag it keeps says so); every value still matches the dense one, at
    every step of the stretch (warm starts carry over from step to step)."""
    ctrl, pos = reduced("a")
    solver = SpectrumSolver()
    both = 0
    for k in range(120, 320):
        lin = linearise(ctrl, pos[k])
        used_both = solver._bottom
        spec = solver(lin)
        w = dense(lin)
        assert spec.spectral_radius == pytest.approx(np.abs(w).max(), rel=1e-6), k
        assert spec.max_real == pytest.approx(w.real.max(), rel=1e-6, abs=1e-9), k
        both += used_both and spec.iterations > 1
    assert both > 20


@pytest.mark.parametrize("pattern", ["a", "e"])
def test_capped_bounds_are_bounds(pattern):
    """With the charging skipped (cap = 0: any positive own part), the bounds
    are looser but still bounds, and never tighter than the charged ones."""
    ctrl, pos = reduced(pattern)
    skipped = 0
    for k in range(100, 320, 6):
        A = linearise(ctrl, pos[k]).A.tocsr()
        full, low, _ = _block_bounds(A.indptr, A.indices, A.data)
        capped, low_c, ok = _block_bounds(A.indptr, A.indices, A.data, 0.0)
        assert ok
        np.testing.assert_array_equal(low_c, low)
        assert np.all(capped >= full - 1e-15), k
        w = sl.eigvalsh(A.toarray())
        assert w[-1] <= 1.0 + capped.max() + 1e-12, k
        skipped += bool(np.any(capped > full))
    assert skipped > 5


def test_state_keeps_the_two_end_flag():
    ctrl, pos = reduced("a")
    a = SpectrumSolver()
    for k in range(200, 212):
        a(linearise(ctrl, pos[k]))
    b = SpectrumSolver()
    b.set_state(a.get_state())
    assert b._bottom == a._bottom
    assert [b(linearise(ctrl, pos[k])) for k in range(212, 230)] == \
        [a(linearise(ctrl, pos[k])) for k in range(212, 230)]


def test_warm_starts_alone_would_fail():
    """The checks above can fail: the same solver without the random part of its
    start vectors (warm starts alone) misses modes of the other parity at some
    steps of (e) on the reduced grid (9 of 401 when written)."""
    ctrl, pos = reduced("e")
    solver = SpectrumSolver()
    solver.MIX = 0.0
    bad = 0
    for k in range(401):
        lin = linearise(ctrl, pos[k])
        spec = solver(lin)
        w = dense(lin)
        bad += bool(abs(spec.spectral_radius / np.abs(w).max() - 1.0) > 1e-6
                    or abs(spec.max_real / w.real.max() - 1.0) > 1e-6)
    assert bad > 0


def test_both_ends_run_that_does_not_converge_falls_back():
    """A both-ends run is capped at BOTH_RESTARTS restarts; one that does not
    converge by then hands over to the one-end solves, which still give the
    dense values.  (Uncapped, a few steps of pattern (a) at rho = 15 took tens
    of thousands of products each and one Table 2 cell 10 minutes.)  With one
    restart allowed the runs cannot converge, so this stretch goes through the
    fallback at every both-ends step: the products of every step stay within
    what one capped run plus two one-end solves may take."""
    ctrl, pos = reduced("a")
    solver = SpectrumSolver()
    solver.BOTH_RESTARTS = 1
    outcomes = []
    both = solver._solve_both

    def spy(*args):
        out = both(*args)
        outcomes.append(isinstance(out, int))
        return out

    solver._solve_both = spy
    for k in range(120, 220):
        lin = linearise(ctrl, pos[k])
        spec = solver(lin)
        w = dense(lin)
        assert spec.spectral_radius == pytest.approx(np.abs(w).max(), rel=1e-6), k
        assert spec.max_real == pytest.approx(w.real.max(), rel=1e-6, abs=1e-9), k
        assert spec.iterations < 2000, k
    assert sum(outcomes) > 10  # the capped runs handed over


# ------------------------------------------------ only the maximum (Table 2)
@pytest.mark.parametrize("pattern", patterns("a", "e"))
def test_radius_bound_is_a_bound(pattern):
    """radius_bound >= the dense spectral radius at every state of a run (a bound
    below rho, e.g. the norms of (c) on the wrong axis or a dropped charging
    term, would let MaxSpectrum skip the maximum), and close to it on most
    steps (else it would skip nothing)."""
    ctrl, pos = reduced(pattern)
    ratio = []
    for k in range(0, 401, 5):
        lin = linearise(ctrl, pos[k])
        rho = np.abs(dense(lin)).max()
        ub = radius_bound(lin)
        assert ub >= rho * (1 - 1e-12), k
        ratio.append(ub / rho)
    assert np.median(ratio) < 1.25


@pytest.mark.parametrize("pattern", patterns("a", "e"))
def test_max_scope_gives_the_same_maximum(pattern):
    """A run with stability_scope="max" has the maximum (value and step) of the
    run that solves every step, with far fewer solves; its rows are solves of
    those steps (the same radii to 1e-6), and its maximum is within 1e-6 of a
    dense solve at that step."""
    sc = load_scenario(STABILITY).with_overrides(
        {"formation.ranks": 10, "formation.files": 10, "run.steps": 400,
         "control.pattern": pattern}, source="reduced")
    full = Simulation(sc, pipelined=False).run(stability_every=1).stability
    sim = Simulation(sc, pipelined=False)
    r = sim.run(stability_every=1, stability_scope="max", record_every=1)
    part = r.stability
    assert r.stability_scope == "max"
    i, j = np.argmax(full["spectral_radius"]), np.argmax(part["spectral_radius"])
    assert part["spectral_radius"][j] == pytest.approx(full["spectral_radius"][i], rel=1e-6)
    assert part["step"][j] == full["step"][i]
    assert len(part) < 0.6 * len(full)
    at = {int(s): v for s, v in zip(full["step"], full["spectral_radius"])}
    for s, v in zip(part["step"], part["spectral_radius"]):
        assert v == pytest.approx(at[int(s)], rel=1e-6), s
    k = int(part["step"][j])
    rho = np.abs(dense(linearise(sim.controller, r.positions[k]))).max()
    assert part["spectral_radius"][j] == pytest.approx(rho, rel=1e-6)


def test_max_scope_skips_only_below_the_best():
    """A step is skipped exactly where its bound is below (1 - 1e-6) times the
    best radius solved so far (a best just above that threshold skips, just
    below it solves: a larger margin, a smaller one or the other inequality
    fails), and a solve raises the best to the radius it found."""
    ctrl, pos = reduced("e")
    m = MaxSpectrum()
    assert MaxSpectrum.MARGIN == 1e-6
    for n, k in enumerate(range(150, 200, 10)):
        lin = linearise(ctrl, pos[k])
        ub = radius_bound(lin)
        threshold = ub / (1 - 1e-6)
        m.best = threshold * (1 + 1e-9)
        assert m(lin) is None
        assert m.best == threshold * (1 + 1e-9)  # a skip leaves the best alone
        m.best = threshold * (1 - 1e-9)
        spec = m(lin)
        assert spec is not None
        m.best = 0.0
        assert m(lin).spectral_radius == m.best == pytest.approx(
            np.abs(dense(lin)).max(), rel=1e-6)
        assert m.bounded == 3 * (n + 1)


def test_max_scope_resumes_bit_for_bit():
    """Its state (the best radius so far, the solver's vectors) travels in the
    checkpoint: a run stopped and resumed gives the same rows bit for bit."""
    import itertools

    sc = load_scenario(STABILITY).with_overrides(
        {"formation.ranks": 8, "formation.files": 8, "run.steps": 260}, source="reduced")
    ref = Simulation(sc).run(stability_every=1, stability_scope="max")
    states = []
    calls = itertools.count()
    cut = Simulation(sc).run(stability_every=1, stability_scope="max",
                             checkpoint=states.append, stop=lambda: next(calls) >= 190)
    assert cut.status == "interrupted" and float(states[-1]["solver/best"]) > 1.0
    rest = Simulation(sc, start_positions=states[-1]["p"]).run(
        stability_every=1, stability_scope="max", resume=states[-1])
    np.testing.assert_array_equal(rest.stability, ref.stability)


def test_scope_decides_the_content_key():
    from colswarm.records import run_key

    sc = load_scenario(STABILITY)
    # the key of an "all" run has the layout it had before scopes existed (c2654fb,
    # then "bb3a3ae0..."), so that its folders stay reusable; this is its value at
    # NUMERICS_VERSION 3: update with NUMERICS_VERSION or the version
    assert run_key(sc, stability_every=1) == \
        "c6db7f014f3a5acba5a9a88e954e82f4f9cda2a2008bbe419d0a84469afa13d6"
    assert run_key(sc, stability_every=1) == run_key(sc, stability_every=1,
                                                     stability_scope="all")
    assert run_key(sc, stability_every=1) != run_key(sc, stability_every=1,
                                                     stability_scope="max")
    with pytest.raises(ValueError, match="stability_scope"):
        Simulation(sc.resized(3, 3)).run(steps=2, stability_every=1, stability_scope="some")


def test_resume_refuses_the_other_scope():
    """A checkpoint of a "max" run continued as "all" (or the other way round)
    would mix rows of the two kinds under one scope's key: refused."""
    sc = load_scenario(STABILITY).resized(4, 4)
    for made, asked in (("max", "all"), ("all", "max")):
        states = []
        Simulation(sc).run(steps=30, stability_every=1, stability_scope=made,
                           checkpoint=states.append, checkpoint_every=10)
        with pytest.raises(ValueError, match="stability_scope"):
            Simulation(sc, start_positions=states[-1]["p"]).run(
                steps=30, stability_every=1, stability_scope=asked, resume=states[-1])


def test_table2_cell_in_max_scope():
    """table2.run_case passes its scope on: the same maximum and step as the
    cell solved at every step, from fewer solves (a run_case that ignored the
    scope would solve all)."""
    from colswarm.experiments.table2 import cases, run_case

    sc = load_scenario(STABILITY).with_overrides(
        {"formation.ranks": 10, "formation.files": 10}, source="reduced").to_dict()
    case = next(c for c in cases() if c.pattern == "e" and c.column == "ko=1000")
    some, every = run_case(sc, case, 300, 1, "max"), run_case(sc, case, 300, 1, "all")
    assert some["value"] == pytest.approx(every["value"], rel=1e-6)
    assert some["at_step"] == every["at_step"]
    assert some["analysed_steps"] == every["analysed_steps"] == every["solved_steps"] == 301
    assert some["solved_steps"] < 0.75 * 301


def _charge_paths_in_full(bptr, bcol, C, can):
    """The charging of stability._charge_paths with every common neighbour's
    room computed (the two rows merged, no test passed over): the reference of
    the pruned search."""
    from colswarm.stability import _eig2

    load = np.zeros((len(bcol), 3))
    for i in range(len(bptr) - 1):
        for s in range(bptr[i], bptr[i + 1]):
            j = bcol[s]
            if j <= i:
                continue
            lo, _, ux, uy = _eig2(C[s, 0], C[s, 1], C[s, 2])
            if lo >= 0.0:
                continue
            lxx, lxy, lyy = -2.0 * lo * ux * ux, -2.0 * lo * ux * uy, -2.0 * lo * uy * uy
            row_i = {int(bcol[a]): a for a in range(bptr[i], bptr[i + 1])}
            best, b1, b2 = 0.0, -1, -1
            for b in range(bptr[j], bptr[j + 1]):
                k = int(bcol[b])
                if k not in row_i or k in (i, j):
                    continue
                ca, cb = can[row_i[k]], can[b]
                room = min(_eig2(*(C[ca] - load[ca] - (lxx, lxy, lyy)))[0],
                           _eig2(*(C[cb] - load[cb] - (lxx, lxy, lyy)))[0])
                if room >= best:
                    best, b1, b2 = room, ca, cb
            if b1 >= 0:
                C[s] -= (lo * ux * ux, lo * ux * uy, lo * uy * uy)
                load[b1] += (lxx, lxy, lyy)
                load[b2] += (lxx, lxy, lyy)
    return load


@pytest.mark.parametrize("sigma_c", [0.1, 0.55])
def test_pruned_path_search_charges_as_the_full_one(sigma_c):
    """_best_path passes over a common neighbour whose diagonal entries already
    rule it out: the loads (and so the bounds) are those of computing every
    neighbour's room, bit for bit, on states near the obstacle at both
    parameter sets (where a third to all of the couplings have a negative
    part to charge)."""
    from colswarm.stability import _canonical_copies, _charge_paths, _read_blocks

    ctrl, pos = reduced("e", sigma_c=sigma_c)
    charged = 0
    for k in (140, 180, 220):
        A = linearise(ctrl, pos[k]).A.tocsr()
        bptr, bcol, C, ok = _read_blocks(A.indptr, A.indices, A.data)
        can, ok2 = _canonical_copies(bptr, bcol)
        assert ok and ok2
        C2 = C.copy()
        got = _charge_paths(bptr, bcol, C, can, True)
        want = _charge_paths_in_full(bptr, bcol, C2, can)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(C, C2)
        charged += int(np.count_nonzero(want[:, 0]))
    assert charged > 100  # the states do charge paths


def test_uncharged_bound_is_looser_and_skips_the_same_steps(monkeypatch):
    """The bound without the charging of paths is at least the charged one (so
    a step it skips, the charged one skips too), and a run's "max" rows are
    the same bits with and without that first test."""
    from colswarm import stability

    for sigma_c in (0.1, 0.55):
        ctrl, pos = reduced("e", sigma_c=sigma_c)
        for k in range(100, 301, 20):
            lin = linearise(ctrl, pos[k])
            assert stability._uncharged_bound(lin) >= radius_bound(lin)
    sc = load_scenario(STABILITY).with_overrides(
        {"formation.ranks": 10, "formation.files": 10, "run.steps": 300,
         "control.pattern": "e", "control.sigma_c": 0.55}, source="reduced")
    calls = []
    real = stability._uncharged_bound

    def counted(lin):
        b = real(lin)
        calls.append(b)
        return b

    charged = []
    real_charged = stability._radius_bound

    def charged_counted(lin):
        charged.append(1)
        return real_charged(lin)

    monkeypatch.setattr(stability, "_uncharged_bound", counted)
    monkeypatch.setattr(stability, "_radius_bound", charged_counted)
    rows = Simulation(sc, pipelined=False).run(stability_every=1, stability_scope="max")
    assert len(charged) < len(calls) - 50  # the first test skipped steps on its own
    monkeypatch.setattr(stability, "_uncharged_bound", lambda lin: np.inf)  # no first test
    want = Simulation(sc, pipelined=False).run(stability_every=1, stability_scope="max")
    assert len(calls) > 100 and 0 < len(want.stability) < 301
    np.testing.assert_array_equal(rows.stability, want.stability)
