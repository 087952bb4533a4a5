"""A[k] against finite differences and dense solvers; the consensus case
against the closed-form spectrum of I - eps L for a grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm.controller import Controller
from colswarm.laws import potentials as pot
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation, initial_positions
from colswarm.stability import SpectrumSolver, dense_spectrum, linearise

from .conftest import small_scenario


def fd_jacobian(f, p, h=1e-6):
    """Central differences of f: (N, 2) -> (N, 2), as a (2N, 2N) matrix."""
    x = p.ravel()
    J = np.empty((x.size, x.size))
    for c in range(x.size):
        e = np.zeros_like(x)
        e[c] = h
        J[:, c] = ((f((x + e).reshape(p.shape)) - f((x - e).reshape(p.shape))) / (2 * h)).ravel()
    return J


def state(sc, seed, shift=4.0, jitter=0.08):
    rng = np.random.default_rng(seed)
    return initial_positions(sc) + [shift, 0.0] + jitter * rng.standard_normal((sc.n_robots, 2))


def test_pattern_a_equals_the_full_jacobian_away_from_thresholds():
    """Pattern (a) with every edge within rho and every robot detecting the
    obstacle (D large): nothing frozen varies near p, so A[k] is the exact
    Jacobian of the one-step map p -> p + u(p)."""
    sc = small_scenario(formation={"ranks": 4, "files": 4, "spacing": 0.5},
                        control={"pattern": "a", "D": 100.0, "kc": 5.0})
    ctrl = Controller(sc, sc.laws())
    p = state(sc, 1)
    _, geom = ctrl(p)
    d = np.sqrt(np.sum((p[:, None] - p[None]) ** 2, -1))
    assert np.all(np.abs(d[np.triu_indices(len(p), 1)] - ctrl.cutoff) > 1e-3)  # no pair at the cutoff
    lin = linearise(ctrl, p, geom)
    J = np.eye(p.size) + fd_jacobian(lambda q: ctrl(q)[0].u, p)
    np.testing.assert_allclose(lin.A.toarray(), J, rtol=0, atol=2e-7)
    assert lin.symmetric


def frozen_u(ctrl, p):
    """u(q) with the weights, ah, w and sigma_x, sigma_y frozen at p (and the
    robot pairs of p): the definition A[k] linearises."""
    c = ctrl.c
    _, geom = ctrl(p)
    a = geom.weights
    pairs = geom.pairs
    diff, dist = pot.obstacle_offsets(p, ctrl.po)
    strength, wx, wy = ctrl.obstacle_shape(diff, dist, geom.detected)

    def u(q):
        rel = q[ctrl.src] - q[ctrl.dst] - ctrl.offsets
        uf = np.zeros_like(q)
        np.add.at(uf, ctrl.src, -c.eps * a[:, None] * rel)
        ug = -c.alpha * pot.target_gradient(q, ctrl.xg, c.kg)
        uc = -c.alpha * pot.repulsion_gradient(q, pairs[:, 0], pairs[:, 1], c.kc, c.sigma_c)
        dq, _ = pot.obstacle_offsets(q, ctrl.po)
        uo = -c.alpha * pot.obstacle_gradient(dq, strength, wx, wy)
        return uf + ug + uc + uo

    return u


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_a_equals_the_frozen_parameter_definition(pattern):
    sc = small_scenario(formation={"ranks": 4, "files": 5},
                        control={"pattern": pattern, "D": 2.0, "rho": 1.3})
    ctrl = Controller(sc, sc.laws())
    for seed in (2, 3):
        p = state(sc, seed, shift=3.5, jitter=0.25)
        lin = linearise(ctrl, p)
        J = np.eye(p.size) + fd_jacobian(frozen_u(ctrl, p), p)
        np.testing.assert_allclose(lin.A.toarray(), J, rtol=0, atol=3e-6 * max(1, np.abs(J).max()))


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_sparse_spectrum_against_dense(pattern):
    sc = small_scenario(formation={"ranks": 6, "files": 6},
                        control={"pattern": pattern, "D": 2.0, "rho": 1.3, "sigma": 0.9})
    ctrl = Controller(sc, sc.laws())
    solver = SpectrumSolver()
    seen_asym = False
    for seed in range(4):
        p = state(sc, seed, shift=3.0 + seed, jitter=0.3)
        lin = linearise(ctrl, p)
        w = dense_spectrum(lin.A)
        spec = solver(lin)
        assert spec.spectral_radius == pytest.approx(np.abs(w).max(), rel=1e-6)
        assert spec.max_real == pytest.approx(w.real.max(), rel=1e-6, abs=1e-9)
        dense = lin.A.toarray()
        dense_sym = np.allclose(dense, dense.T, rtol=0, atol=1e-14 * np.abs(dense).max())
        assert lin.symmetric == dense_sym
        seen_asym |= not lin.symmetric
    if pattern == "c":
        assert seen_asym  # (20) did disconnect one direction of some edge


@pytest.mark.parametrize("m, n, eps", [(5, 6, 0.3), (8, 3, 0.1), (1, 7, 0.45)])
def test_consensus_spectrum_closed_form(m, n, eps):
    """No obstacle, no repulsion, no target, constant weights (7): A = I - eps L kron I_2,
    and L of an m x n grid has eigenvalues 4 sin^2(p pi / 2m) + 4 sin^2(q pi / 2n)."""
    sc = small_scenario(formation={"ranks": m, "files": n}, obstacles=[],
                        control={"pattern": "a", "eps": eps, "kc": 0.0, "kg": 0.0})
    ctrl = Controller(sc, sc.laws())
    p = initial_positions(sc) + 0.05 * np.random.default_rng(0).standard_normal((m * n, 2))
    lin = linearise(ctrl, p)
    lam = np.array([4 * math.sin(a * math.pi / (2 * m)) ** 2 + 4 * math.sin(b * math.pi / (2 * n)) ** 2
                    for a in range(m) for b in range(n)])
    expected = np.sort(np.repeat(1 - eps * lam, 2))
    got = np.sort(dense_spectrum(lin.A).real)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    spec = SpectrumSolver()(lin)
    assert spec.spectral_radius == pytest.approx(np.abs(expected).max(), rel=1e-8)
    assert spec.max_real == pytest.approx(1.0, abs=1e-9)


def test_run_writes_stability_rows(tmp_path):
    from colswarm.records import load_run, write_run

    sc = small_scenario(run={"steps": 30})
    r = Simulation(sc, pattern="c").run(stability_every=3)
    assert r.stability is not None and r.stability[:, 0].tolist() == list(range(0, 31, 3))
    run = load_run(write_run(r, tmp_path / "run"))
    st = run["stability"]
    assert list(st) == ["step", "spectral_radius", "max_real", "symmetric", "iterations"]
    assert np.all(st["spectral_radius"] >= np.abs(st["max_real"]) - 1e-12)
    assert run["manifest"]["stability"]["analysed_steps"] == 11


def test_table2_small(tmp_path, capsys):
    """The Table 2 command end to end on a 6 x 6 stability scenario, 15 steps."""
    from colswarm.cli import main

    path = tmp_path / "st.toml"
    path.write_text(
        "[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n[target]\nxg = 60.0\n"
        "[[obstacles]]\nx = 4.0\ny = 0.4\nradius = 1.0\nko = 6000.0\nsigma_o = 2.75\n")
    out = tmp_path / "t2"
    assert main(["table2", "--scenario", str(path), "--out", str(out), "--steps", "15",
                 "--workers", "2", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "| (e) smallest? |" in text and "/ 319" in text
    rows = (out / "table2.csv").read_text().splitlines()
    assert len(rows) == 1 + 30
    assert rows[0].startswith("pattern,column,max_spectral_radius")
    vals = [float(r.split(",")[2]) for r in rows[1:]]
    assert all(v >= 0.99 for v in vals)  # the y translation mode has eigenvalue 1


def test_plot_fig11(tmp_path):
    from colswarm.cli import main
    from colswarm.records import write_run

    dirs = []
    for pattern in ("a", "c"):
        r = Simulation(small_scenario(run={"steps": 20}), pattern=pattern).run(stability_every=2)
        dirs.append(str(write_run(r, tmp_path / pattern)))
    assert main(["plot", *dirs, "-o", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "fig11_spectral_radius.png").stat().st_size > 5000
