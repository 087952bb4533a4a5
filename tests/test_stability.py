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
from tests.helpers import small_scenario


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


@pytest.mark.parametrize("reading", ["paper-7-20", "all-weights", "sensing"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_a_equals_the_frozen_parameter_definition(pattern, reading):
    """A[k] against finite differences of u with the weights, ah, w and the
    widths frozen, for each reading of rho (rho = 1.3 cuts edges for all, and
    detection under "sensing", where it is below D)."""
    sc = small_scenario(formation={"ranks": 4, "files": 5},
                        control={"pattern": pattern, "D": 2.0, "rho": 1.3,
                                 "rho_reading": reading})
    ctrl = Controller(sc, sc.laws())
    for seed in (2, 3):
        p = state(sc, seed, shift=3.5, jitter=0.25)
        lin = linearise(ctrl, p)
        J = np.eye(p.size) + fd_jacobian(frozen_u(ctrl, p), p)
        np.testing.assert_allclose(lin.A.toarray(), J, rtol=0, atol=3e-6 * max(1, np.abs(J).max()))


@pytest.mark.parametrize("reading", ["paper-7-20", "sensing"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_sparse_spectrum_against_dense(pattern, reading):
    sc = small_scenario(formation={"ranks": 6, "files": 6},
                        control={"pattern": pattern, "D": 2.0, "rho": 1.3, "sigma": 0.9,
                                 "rho_reading": reading})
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


@pytest.mark.parametrize("pattern", ["a", "c", "e"])
def test_run_writes_stability_rows(tmp_path, pattern):
    """The recorded spectrum of every analysed step is that of A[k] at that
    step's own state: rebuilt from the recorded positions and solved densely
    with numpy (no ARPACK, no warm start), spectral radius and largest real
    part agree to 1e-6; the symmetric flag is the dense matrix's; and
    stability.csv holds the same numbers."""
    from colswarm.records import read_run, write_run

    sc = small_scenario(run={"steps": 30, "record_every": 1},
                        formation={"jitter": 0.15, "seed": 1, "head_x": 4.0},
                        control={"pattern": pattern, "D": 2.0, "rho": 1.3, "sigma": 0.95})
    r = Simulation(sc).run(stability_every=3)
    assert r.status == "complete", r.message
    assert r.stability is not None and r.stability[:, 0].tolist() == list(range(0, 31, 3))
    assert np.ptp(r.stability[:, 1]) > 0.01  # the radius varies: a step off would show
    ctrl = Controller(sc, sc.laws(), plain=True)
    for step, radius, max_real, symmetric, _ in r.stability:
        p = r.positions[int(step)]
        assert r.frame_steps[int(step)] == step
        dense = linearise(ctrl, p).A.toarray()
        w = np.linalg.eigvals(dense)
        assert radius == pytest.approx(np.abs(w).max(), rel=1e-6), f"step {step}"
        assert max_real == pytest.approx(w.real.max(), rel=1e-6, abs=1e-9), f"step {step}"
        assert bool(symmetric) == np.allclose(dense, dense.T, rtol=0, atol=1e-14)
    if pattern == "c":
        assert 0 < r.stability[:, 3].sum() < len(r.stability)  # eigs and eigsh both ran
    run = read_run(write_run(r, tmp_path / "run"))
    st = run["stability"]
    assert list(st) == ["step", "spectral_radius", "max_real", "symmetric", "iterations"]
    np.testing.assert_array_equal(np.stack([st[k] for k in st], 1), r.stability)
    assert run["manifest"]["stability"]["analysed_steps"] == 11


# The paper's Table 2, as docs/model.md transcribes it (columns as below)
PAPER_TABLE2 = {
    "a": (1.28, 1.30, 1.32, 1.64, 1.68, 4.22),
    "b": (122, 60.6, 30.1, 131, 44.3, 177),
    "c": (20.9, 48.7, 80.2, 52.9, 48.5, 319),
    "d": (1.61, 1.61, 1.61, 1.61, 1.69, 1.63),
    "e": (1.09, 1.10, 1.11, 1.12, 1.63, 1.26),
}
TABLE2_COLUMNS = ("ko=1000", "ko=1200", "ko=1400", "ko=1600", "rho=5", "rho=15")
TABLE2_SMALL = ("[formation]\nranks = 6\nfiles = 6\nhead_x = 0.0\ncenter_y = 0.0\n[target]\n"
                "xg = 60.0\n[[obstacles]]\nx = 4.0\ny = 0.4\nradius = 1.0\nko = 6000.0\n"
                "sigma_o = 2.75\n")


@pytest.mark.dask
def test_table2_small(tmp_path, capsys):
    """The Table 2 command end to end on a 6 x 6 stability scenario, 15 steps:
    each cell is the largest spectral radius of that case's own run (two cells
    rerun alone), the gain columns set ko (for every pattern the four differ)
    and the range columns rho with ko left at the scenario's 6000, and the
    printed table shows the csv's values beside the paper's, with the "(e)
    smallest?" verdict of the csv's values."""
    import csv

    from colswarm.cli import main
    from colswarm.config import load_scenario

    path = tmp_path / "st.toml"
    path.write_text(TABLE2_SMALL)
    out = tmp_path / "t2"
    assert main(["table2", "--scenario", str(path), "--out", str(out), "--steps", "15",
                 "--workers", "2", "--quiet"]) == 0
    text = capsys.readouterr().out
    with open(out / "table2.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    cell = {(r["pattern"], r["column"]): r for r in rows}
    assert len(rows) == 30 and set(cell) == {(p, c) for p in "abcde" for c in TABLE2_COLUMNS}
    value = {k: float(r["max_spectral_radius"]) for k, r in cell.items()}
    # two cells rerun alone: the csv holds the maximum of their own series
    sc = load_scenario(path)
    for (pattern, column), over in ((("a", "ko=1200"), {"obstacles.0.ko": 1200.0}),
                                    (("e", "rho=5"), {"control.rho": 5.0})):
        st = Simulation(sc.with_overrides(over), pattern=pattern).run(
            steps=15, stability_every=1).stability
        assert st[:, 0].tolist() == list(range(16))
        row = cell[(pattern, column)]
        assert value[(pattern, column)] == pytest.approx(st[:, 1].max(), rel=1e-9)
        assert int(row["at_step"]) == int(st[np.argmax(st[:, 1]), 0])
        assert int(row["analysed_steps"]) == 16 and row["status"] == "complete"
    for p in "abcde":
        ko_cells = [value[(p, c)] for c in TABLE2_COLUMNS[:4]]
        assert len(set(ko_cells)) == 4, (p, ko_cells)  # each gain column sets its own ko
        for c in TABLE2_COLUMNS[4:]:  # ko = 6000 there, not one of the gain columns' values
            assert all(abs(value[(p, c)] - v) > 1e-6 for v in ko_cells), (p, c)
    for p in "bde":  # (19), (21) ignore rho; the repulsion is cut at 1.66 < 5 (README)
        assert value[(p, "rho=5")] == value[(p, "rho=15")]
    # the printed table: measured / paper's per cell, and the verdict row
    lines = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]]
             for ln in text.splitlines() if ln.startswith("| (")}
    for p in "abcde":
        got = next(v for k, v in lines.items() if k.startswith(f"({p}) "))
        assert got == [f"{value[(p, c)]:.3g} / {PAPER_TABLE2[p][i]:g}"
                       for i, c in enumerate(TABLE2_COLUMNS)], p
        assert [float(cell[(p, c)]["paper"]) for c in TABLE2_COLUMNS] == list(PAPER_TABLE2[p])
    best = [min("abcde", key=lambda p: value[(p, c)]) for c in TABLE2_COLUMNS]
    assert lines["(e) smallest?"] == ["yes" if b == "e" else f"no ({b})" for b in best]


@pytest.mark.integration  # the figure of a whole run with the analysis
def test_plot_fig11(tmp_path, monkeypatch):
    """Fig. 11 as `colswarm plot` draws it: in both panels one curve per run,
    labelled with the run's pattern, whose points are exactly the run's
    (step, spectral radius) series; the enlarged panel shows 0.95..2 on a
    linear axis, the overall one a log axis; and the saved PNG has both
    curves' colours where the enlarged panel's curves lie."""
    import matplotlib.image as mpimg
    from matplotlib.colors import to_rgb

    from colswarm.cli import main
    from colswarm.records import write_run
    from colswarm.viz import plots

    figures = []
    real = plots._plt()

    class Keep:  # pyplot, but the figures are kept for the test instead of closed
        def __getattr__(self, name):
            return getattr(real, name)

        def close(self, fig):
            figures.append(fig)

    monkeypatch.setattr(plots, "_plt", lambda: Keep())
    runs, dirs = {}, []
    for pattern in ("a", "e"):
        sc = small_scenario(run={"steps": 20}, formation={"head_x": 4.0})
        r = Simulation(sc, pattern=pattern).run(stability_every=2)
        runs[sc.laws(pattern).label] = r.stability
        dirs.append(str(write_run(r, tmp_path / pattern)))
    assert all(np.ptp(st[:, 1]) > 1e-3 for st in runs.values())  # curves, not flat lines
    assert main(["plot", *dirs, "-o", str(tmp_path / "f"), "--paper-titles", "--dpi", "120"]) == 0
    fig = next(f for f in figures if f._suptitle is not None
               and f._suptitle.get_text().startswith("Fig. 11"))
    overall, zoom = fig.axes[:2]
    for ax in (overall, zoom):
        curves = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
        assert set(curves) == set(runs) == {"(a) conventional", "(e) proposed 1 + 2"}
        for label, st in runs.items():
            np.testing.assert_array_equal(curves[label].get_xdata(), st[:, 0])
            np.testing.assert_array_equal(curves[label].get_ydata(), st[:, 1])
    assert overall.get_yscale() == "log" and zoom.get_yscale() == "linear"
    assert zoom.get_ylim() == (0.95, 2.0)
    # the PNG: the curves' colours are drawn inside the enlarged panel
    img = mpimg.imread(tmp_path / "f" / "fig11_spectral_radius.png")[..., :3]
    h, w = img.shape[:2]
    x0, y0, x1, y1 = zoom.get_position().extents  # figure fraction, y up
    panel = img[int((1 - y1) * h) + 2:int((1 - y0) * h) - 2, int(x0 * w) + 2:int(x1 * w) - 2]
    for label in runs:
        colour = np.array(to_rgb(next(ln for ln in zoom.get_lines()
                                      if ln.get_label() == label).get_color()))
        n_px = np.sum(np.all(np.abs(panel - colour) < 0.06, axis=-1))
        assert n_px > 150, (label, n_px)  # more than its legend sample (~25 px)
    for f in figures:  # (Figures, not pyplot's: nothing holds them)
        real.close(f)


@pytest.mark.parametrize("pattern", ["b", "d", "e"])
def test_rho_readings_change_a_where_rho_did_not_act(pattern):
    """(19), (21) ignore rho under today's reading, so A[k] of (b), (d), (e) is
    the same at rho = 1.3 and rho = 50; gated by rho ("all-weights") it is not,
    and "sensing" (detection within min(D, rho)) changes it again."""
    def matrix(rho, reading):
        sc = small_scenario(formation={"ranks": 4, "files": 5},
                            control={"pattern": pattern, "D": 2.0, "rho": rho,
                                     "rho_reading": reading})
        ctrl = Controller(sc, sc.laws())
        return linearise(ctrl, state(sc, 2, shift=3.5, jitter=0.25)).A.toarray()

    today = matrix(1.3, "paper-7-20")
    # only the robot-robot pairs between 1.3 and the cutoff 1.66 differ (< 1e-7)
    np.testing.assert_allclose(today, matrix(50.0, "paper-7-20"), rtol=0, atol=1e-6)
    gated = matrix(1.3, "all-weights")
    assert np.abs(gated - today).max() > 1e-3
    # nothing is beyond 50: the readings agree
    np.testing.assert_array_equal(matrix(50.0, "all-weights"), matrix(50.0, "paper-7-20"))
    assert np.abs(matrix(1.3, "sensing") - gated).max() > 1e-6
