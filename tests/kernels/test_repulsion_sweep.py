"""kernels.repulsion_sweep ((17) summed in the cell sweep) and kernels.pair_list
against a brute-force sum over all pairs, on states that stress the cells:
uniform, clustered, a jittered grid, a line, duplicates, a pair exactly at the
cutoff, far from the origin."""
import numpy as np
import pytest

from colswarm import kernels


def brute(p, cutoff, kc, sigma_c, alpha):
    """uc of (17), the pairs (i < j, lexicographic), their squared distances:
    every pair tested, summed in numpy."""
    dx = p[:, None, 0] - p[None, :, 0]
    dy = p[:, None, 1] - p[None, :, 1]
    d2 = dx * dx + dy * dy
    near = d2 <= cutoff * cutoff
    np.fill_diagonal(near, False)
    g = np.where(near, -2.0 * kc / sigma_c * np.exp(-d2 / sigma_c), 0.0)
    uc = -alpha * np.stack([(g * dx).sum(axis=1), (g * dy).sum(axis=1)], axis=1)
    i, j = np.nonzero(np.triu(near, k=1))
    return uc, np.stack([i, j], axis=1), d2[i, j]


def states():
    rng = np.random.default_rng(21)
    yield "uniform", rng.uniform(0.0, 12.0, (400, 2))
    yield "clustered", np.concatenate([rng.normal(c, 0.3, (80, 2)) for c in
                                       ([0, 0], [3, 1], [3.5, 1.2], [8, 8])])
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(15.0)), -1).reshape(-1, 2)
    yield "grid", 0.6 * g + rng.normal(0.0, 0.05, g.shape)
    yield "line", np.stack([np.linspace(0.0, 30.0, 200), np.full(200, 2.0)], axis=1)
    dup = rng.uniform(0.0, 4.0, (60, 2))
    yield "duplicates", np.concatenate([dup, dup[:20]])
    yield "far", 1e4 + rng.uniform(0.0, 10.0, (300, 2))


def sweep(p, cutoff, kc, sigma_c, alpha, work=None):
    x, y = p[:, 0].copy(), p[:, 1].copy()
    work = work or kernels.PairWork(len(p), max(8 * len(p), 4096))
    uc = np.full_like(p, np.nan)
    assert kernels.repulsion_sweep(x, y, cutoff, kc, sigma_c, alpha, uc, work)
    return uc, int(work.total[0]), float(work.total[1])


def pairs(p, cutoff):
    x, y = p[:, 0].copy(), p[:, 1].copy()
    room = len(p) * len(p) // 2 + 2
    pi, pj, d2 = np.empty(room, np.int64), np.empty(room, np.int64), np.empty(room)
    count = kernels.pair_list(x, y, cutoff, max(8 * len(p), 4096), pi, pj, d2)
    return np.stack([pi[:count], pj[:count]], axis=1), d2[:count]


@pytest.mark.parametrize("cutoff", [0.7, 1.66, 3.9])
def test_sweep_and_pair_list_equal_the_brute_force_sums(cutoff):
    kc, sigma_c, alpha = 5.0, 0.55, 0.01
    for name, p in states():
        want, want_pairs, want_d2 = brute(p, cutoff, kc, sigma_c, alpha)
        uc, count, least = sweep(p, cutoff, kc, sigma_c, alpha)
        assert count == len(want_pairs), name
        assert count > 0, name
        assert least == want_d2.min(), name
        scale = np.abs(want).max()
        np.testing.assert_allclose(uc, want, rtol=0, atol=1e-12 * max(scale, 1e-300),
                                   err_msg=name)
        got_pairs, got_d2 = pairs(p, cutoff)
        np.testing.assert_array_equal(got_pairs, want_pairs, err_msg=name)
        np.testing.assert_array_equal(got_d2, want_d2, err_msg=name)


def test_a_pair_exactly_at_the_cutoff_counts():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0 + 1e-12]])  # |p0 - p1| = 1 exactly
    uc, count, least = sweep(p, 1.0, 5.0, 0.5, 0.01)
    assert count == 1 and least == 1.0
    want, _, _ = brute(p, 1.0, 5.0, 0.5, 0.01)
    np.testing.assert_allclose(uc, want, rtol=0, atol=1e-18)
    assert uc[0, 0] < 0 < uc[1, 0] and uc[2].tolist() == [0.0, 0.0]


def test_no_robot_one_robot_and_no_pair():
    for p in (np.zeros((0, 2)), np.zeros((1, 2)), np.array([[0.0, 0.0], [5.0, 0.0]])):
        uc, count, least = sweep(p, 1.0, 5.0, 0.5, 0.01)
        assert count == 0 and least == np.inf
        assert np.all(uc == 0.0)
        assert len(pairs(p, 1.0)[0]) == 0


def test_the_sums_depend_on_the_positions_only():
    """The same positions give the same bits, with fresh or reused scratch,
    after another state went through the same scratch."""
    rng = np.random.default_rng(4)
    p = rng.uniform(0.0, 10.0, (500, 2))
    q = rng.uniform(-3.0, 30.0, (500, 2))
    work = kernels.PairWork(len(p), 8 * len(p))
    a = sweep(p, 1.5, 5.0, 0.55, 0.01)
    sweep(q, 1.5, 5.0, 0.55, 0.01, work)
    b = sweep(p, 1.5, 5.0, 0.55, 0.01, work)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]


def test_the_bands_give_the_same_sums_in_any_order():
    """The stripes (bands of cell columns) have their own accumulators: taken
    in any order, or by another thread, they give the bits of one sweep."""
    rng = np.random.default_rng(8)
    g = np.stack(np.meshgrid(np.arange(60.0), np.arange(50.0)), -1).reshape(-1, 2)
    p = g + rng.normal(0.0, 0.2, g.shape)
    x, y = p[:, 0].copy(), p[:, 1].copy()
    cutoff, kc, sigma_c, alpha = 3.9, 5.0, 0.55, 0.01
    want, count, least = sweep(p, cutoff, kc, sigma_c, alpha)
    w = kernels.PairWork(len(p), 8 * len(p))
    assert kernels.bin_cells(x, y, cutoff, w.max_cells, w.cell, w.order, w.xs, w.ys, w.start,
                             w.grid)
    assert w.grid[2] == kernels.cells.STRIPES  # 16 columns of cells: every band used
    for order in (rng.permutation(int(w.grid[2])) for _ in range(3)):
        for q in order:
            kernels.sweep_stripe(q, w.grid, cutoff, kc, sigma_c, w.xs, w.ys, w.start, w.accx,
                                 w.accy, w.hit, w.hit_d2, w.stripe_out)
        uc = np.full_like(p, np.nan)
        kernels.finish_sweep(w.grid, alpha, w.order, w.start, w.accx, w.accy, w.stripe_out, uc,
                             w.total)
        np.testing.assert_array_equal(uc, want)
        assert (int(w.total[0]), float(w.total[1])) == (count, least)


@pytest.mark.integration  # two runs of 2,500 robots (about 5 s): CI runs it
def test_a_helper_thread_leaves_the_sums_unchanged():
    """Controller.helper (the step loop's engine thread) takes bands of the
    sweep: the controller's terms are the same bits with a helper that takes
    every band, one that takes none, and none at all; and a pipelined run
    (whose engine thread takes some) equals a run without the engine thread."""
    from concurrent.futures import Future, ThreadPoolExecutor

    from colswarm.controller import Controller
    from colswarm.simulate import Simulation
    from tests.helpers import small_scenario

    class Eager(ThreadPoolExecutor):  # runs the job at once: it takes every band
        def submit(self, fn, /, *args, **kwargs):
            f = Future()
            f.set_result(fn(*args, **kwargs))
            return f

    sc = small_scenario(formation={"ranks": 50, "files": 50}, control={"sigma_c": 0.55},
                        run={"steps": 40, "record_every": 20})
    p = Simulation(sc, pipelined=False).run(steps=5).positions[-1]
    alone = Controller(sc, sc.laws())
    want = alone(p)[0].uc
    for helper in (Eager(1), ThreadPoolExecutor(1)):
        ctrl = Controller(sc, sc.laws())
        ctrl.helper = helper
        np.testing.assert_array_equal(ctrl(p)[0].uc, want)
        helper.shutdown()
    a = Simulation(sc).run()
    b = Simulation(sc, pipelined=False).run()
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.metrics, b.metrics)
