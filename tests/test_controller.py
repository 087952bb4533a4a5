"""The controller against a plain per-robot loop written straight from
docs/model.md (math module, named neighbours, no numpy tricks), and the
compiled kernels against the numpy reference (Controller(plain=True))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm import kernels
from colswarm.controller import Controller, cutoff_pairs
from colswarm.patterns import PATTERNS
from colswarm.simulate import Simulation, initial_positions
from tests.helpers import small_scenario

OFFSETS = {"R": (0.0, 1.0), "L": (0.0, -1.0), "F": (-1.0, 0.0), "B": (1.0, 0.0)}  # d_j / d, (11)


def loop_control(sc, laws, p, cutoff=None):
    """u_i = uf + ug + uc + uo for every robot, one robot at a time."""
    c, grid, r = sc.control, sc.grid, sc.robot.radius
    d = grid.spacing
    obs = sc.obstacles
    n = len(p)
    if c.c0 == "continuous":
        cw = 1 / (1 - math.exp(-c.cs * c.theta_s))
        c0 = -cw * math.exp(-c.cs * c.theta_s)
    else:
        cw = 1 / (1 - math.exp(-c.cs * c.theta_s))
        c0 = -math.exp(-c.cs * c.theta_s)
    out = np.zeros((n, 4, 2))
    # the readings of rho (docs/model.md, "Open questions"): "all-weights" puts every
    # weight law to 0 beyond rho; "sensing" also detects within min(D, rho) only
    gated = c.rho_reading in ("all-weights", "sensing")
    D = min(c.D, c.rho) if c.rho_reading == "sensing" else c.D

    def detects(k):
        return any(math.dist(p[k], (o.x, o.y)) - r - o.radius <= D for o in obs)

    for i in range(n):
        xi, yi = p[i]
        # (13)
        ufx = ufy = 0.0
        for name, j in grid.neighbours(i).items():
            dx, dy = OFFSETS[name]
            dist = math.dist(p[i], p[j])
            if laws.weight == "7":
                a = 1.0 if dist <= c.rho else 0.0
            elif laws.weight == "19":
                a = d / dist
            elif laws.weight == "20":
                a = d / dist if dist <= c.rho else 0.0
                if detects(i) and d / dist < c.sigma:
                    a = 0.0
            else:
                a = math.exp(-abs(dist - d))
            if gated and dist > c.rho:
                a = 0.0
            ufx += a * (xi - p[j][0] - dx * d)
            ufy += a * (yi - p[j][1] - dy * d)
        out[i, 0] = (-c.eps * ufx, -c.eps * ufy)
        # (15)
        xg = sc.target.xg - (grid.rank[i] * d if sc.target.mode == "per_rank" else 0.0)
        out[i, 1] = (-c.alpha * 2 * c.kg * (xi - xg), 0.0)
        # (17): all j within rho (or within the cutoff, if given)
        gx = gy = 0.0
        for j in range(n):
            if j == i:
                continue
            s = math.dist(p[i], p[j])
            if s <= c.rho and (cutoff is None or s <= cutoff):
                e = math.exp(-s * s / c.sigma_c)
                gx += -2 * c.kc / c.sigma_c * e * (xi - p[j][0])
                gy += -2 * c.kc / c.sigma_c * e * (yi - p[j][1])
        out[i, 2] = (-c.alpha * gx, -c.alpha * gy)
        # (22) / (25) with (26)
        gx = gy = 0.0
        for o in obs:
            dist = math.dist(p[i], (o.x, o.y))
            if dist - r - o.radius > D:
                continue  # ah = 0
            theta = math.acos(max(-1.0, min(1.0, (o.x - xi) / dist)))
            if laws.potential == "circular":
                wgt = 1.0
            else:
                wgt = cw * math.exp(-c.cs * theta) + c0 if 0 <= theta < c.theta_s else 0.0
            sx = sy = 0.0
            if laws.potential == "elliptic" and 0 <= theta < c.theta_s:
                sx = c.kx * o.radius / r * abs(c.theta_s - theta)
                sy = c.ky * o.radius / (r * dist) - abs(c.theta_s - theta)
            ax, ay = o.sigma_o + sx, o.sigma_o + sy
            v = o.ko * wgt * math.exp(-((xi - o.x) ** 2 / ax + (yi - o.y) ** 2 / ay))
            gx += v * -2 * (xi - o.x) / ax
            gy += v * -2 * (yi - o.y) / ay
        out[i, 3] = (-c.alpha * gx, -c.alpha * gy)
    return out


def jittered_states(sc, seed):
    """A few states around the obstacle: the grid moved at the obstacle and
    jittered, so that edges, detections and angles take many values."""
    rng = np.random.default_rng(seed)
    base = initial_positions(sc)
    for shift in (0.0, 2.5, 5.0, 8.0):
        yield base + [shift, 0.0] + 0.25 * rng.standard_normal(base.shape)


@pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
@pytest.mark.parametrize("reading", ["all-weights", "sensing"])
def test_rho_readings_equal_loop(pattern, reading, plain):
    """The readings of rho against the loop: rho = 1.1 cuts some grid edges
    (jitter 0.25) and, read as a sensing range, some detections (D = 3)."""
    sc = small_scenario(control={"pattern": pattern, "rho": 1.1, "D": 3.0,
                                 "rho_reading": reading})
    laws = sc.laws()
    ctrl = Controller(sc, laws, plain=plain)
    default = Controller(sc.with_overrides({"control.rho_reading": "paper-7-20"}), laws)
    changed = set()
    for p in jittered_states(sc, seed=4):
        control, geom = ctrl(p)
        ref = loop_control(sc, laws, p, cutoff=ctrl.cutoff)
        for t, name in enumerate(("uf", "ug", "uc", "uo")):
            np.testing.assert_allclose(getattr(control, name), ref[:, t], rtol=0, atol=1e-12,
                                       err_msg=f"pattern {pattern}, term {name}")
        base, bgeom = default(p)
        if not np.array_equal(control.uf, base.uf):
            changed.add("uf")
        if not np.array_equal(geom.detected, bgeom.detected):
            changed.add("detected")
    # the reading does something: (19), (21) now gated; (7) was already (and
    # (20) was, though its ah_i may change under "sensing")
    if laws.weight in ("19", "21"):
        assert "uf" in changed
    elif laws.weight == "7":
        assert "uf" not in changed
    assert ("detected" in changed) == (reading == "sensing")


@pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
@pytest.mark.parametrize("target", ["common", "per_rank"])
def test_controller_equals_loop(pattern, target, plain):
    sc = small_scenario(control={"pattern": pattern, "rho": 1.4, "D": 3.0},
                        target={"mode": target})
    laws = sc.laws()
    ctrl = Controller(sc, laws, plain=plain)
    for p in jittered_states(sc, seed=1):
        control, _ = ctrl(p)
        ref = loop_control(sc, laws, p, cutoff=ctrl.cutoff)
        for t, name in enumerate(("uf", "ug", "uc", "uo")):
            np.testing.assert_allclose(getattr(control, name), ref[:, t], rtol=0, atol=1e-12,
                                       err_msg=f"pattern {pattern}, term {name}")


def test_printed_c0_equals_loop():
    sc = small_scenario(control={"pattern": "e", "c0": "printed"})
    ctrl = Controller(sc, sc.laws())
    for p in jittered_states(sc, seed=2):
        control, _ = ctrl(p)
        ref = loop_control(sc, sc.laws(), p, cutoff=ctrl.cutoff)
        np.testing.assert_allclose(control.uo, ref[:, 3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
@pytest.mark.parametrize("tol", [1e-12, 1e-6])
def test_cutoff_against_uncut_sum(tol, plain):
    """The cutoff leaves out exactly the pairs between sqrt(sigma_c ln(1 / tol))
    and rho: the uncut sum (every pair within rho, a plain loop) minus the cut
    one equals the sum of the left-out pairs' terms, found by brute force (so a
    cutoff too wide leaves out nothing, and one too narrow drops pairs whose
    terms are not negligible), the difference is not zero, and each left-out
    pair's term is below the documented 2 alpha kc s tol / sigma_c."""
    sc = small_scenario(control={"pattern": "a", "rho": 50.0, "cutoff_tol": tol})
    c = sc.control
    ctrl = Controller(sc, sc.laws(), plain=plain)
    s_cut = math.sqrt(c.sigma_c * math.log(1.0 / tol))  # exp(-s^2 / sigma_c) = tol
    assert ctrl.cutoff == pytest.approx(s_cut, rel=1e-12)
    g = 2 * c.alpha * c.kc / c.sigma_c  # uc_i = g sum_j exp(-s^2 / sigma_c) (p_i - p_j)
    n = sc.n_robots
    for p in jittered_states(sc, seed=3):
        control, _ = ctrl(p)
        uncut = loop_control(sc, sc.laws(), p, cutoff=None)[:, 2]
        left = np.zeros((n, 2))  # the left-out pairs' terms, summed per robot
        bound = np.zeros(n)  # the documented bound, summed over them
        n_left = 0
        for i in range(n):
            for j in range(n):
                s = math.dist(p[i], p[j])
                if i != j and s_cut < s <= c.rho:
                    term = g * math.exp(-s * s / c.sigma_c) * (p[i] - p[j])
                    assert math.hypot(*term) <= 2 * c.alpha * c.kc * s * tol / c.sigma_c
                    left[i] += term
                    bound[i] += 2 * c.alpha * c.kc * s * tol / c.sigma_c
                    n_left += 1
        assert n_left > 0  # pairs between the cutoff and rho exist in these states
        diff = uncut - control.uc
        np.testing.assert_allclose(diff, left, rtol=0, atol=1e-16)
        assert np.abs(diff).max() > 1e-14  # nonzero: well above the comparison's rounding
        assert np.all(np.hypot(diff[:, 0], diff[:, 1]) <= bound + 1e-16)


def kicked_states(seed, side=30, steps=200):
    """A drifting grid with random local kicks (robots leave their cells, pile
    up, spread out)."""
    rng = np.random.default_rng(seed)
    p = np.stack(np.meshgrid(np.arange(float(side)), np.arange(float(side))), -1).reshape(-1, 2)
    for _ in range(steps):
        kick = np.zeros_like(p)
        hit = rng.choice(len(p), size=rng.integers(0, 40), replace=False)
        kick[hit] = rng.normal(0, 1.0, size=(len(hit), 2))
        p = p + [0.3, 0.0] + 0.02 * rng.standard_normal(p.shape) + kick
        yield p


def test_cell_list_finds_exactly_the_pairs_within_the_cutoff():
    """The kernel's cell list gives the pairs of a brute-force O(N^2) check, in
    lexicographic order, on states with large local kicks, and the KD-tree
    reference gives the same."""
    sc = small_scenario(formation={"ranks": 30, "files": 30})
    ctrl = Controller(sc, sc.laws())
    cut2 = ctrl.cutoff ** 2
    for k, p in enumerate(kicked_states(4)):
        _, geom = ctrl(p)
        dx = p[:, None, 0] - p[None, :, 0]
        dy = p[:, None, 1] - p[None, :, 1]
        i, j = np.nonzero(np.triu(dx * dx + dy * dy <= cut2, k=1))  # lexicographic
        np.testing.assert_array_equal(geom.pairs, np.stack([i, j], 1), err_msg=f"state {k}")
        np.testing.assert_array_equal(geom.pair_dist, np.sqrt((dx * dx + dy * dy)[i, j]))
        ri, rj, _ = cutoff_pairs(p, ctrl.cutoff)
        np.testing.assert_array_equal(np.stack([ri, rj], 1), geom.pairs)


def test_spread_out_swarm_falls_back_to_the_kd_tree():
    """A swarm too spread out for a dense cell grid: the KD-tree's pairs, and
    (17) summed over them in their (lexicographic) order, within rounding of
    the cell sweep's sums."""
    sc = small_scenario(formation={"ranks": 30, "files": 30})
    ctrl = Controller(sc, sc.laws())
    narrow = Controller(sc, sc.laws())
    narrow._work.max_cells = 4  # every state is "too spread out"
    for p in kicked_states(5, steps=20):
        (a, ga), (b, gb) = ctrl(p), narrow(p)
        np.testing.assert_array_equal(ga.pairs, gb.pairs)
        np.testing.assert_array_equal(ga.pair_dist, gb.pair_dist)
        assert ga.min_pair_dist == gb.min_pair_dist == ga.pair_dist.min()
        scale = np.abs(a.uc).max()
        assert scale > 0.0
        np.testing.assert_allclose(b.uc, a.uc, rtol=0, atol=1e-13 * scale)
    work = kernels.PairWork(len(p), 4)
    x = np.ascontiguousarray(p[:, 0])
    assert not kernels.repulsion_sweep(x, x, 1.0, 1.0, 1.0, 1.0, np.empty_like(p), work)
    pi = np.empty(10, dtype=np.int64)
    assert kernels.pair_list(x, x, 1.0, 4, pi, pi.copy(), np.empty(10)) == -1


def test_robots_past_the_hit_buffer_sum_in_the_same_order():
    """A robot with more candidates than the sweep's hit buffer (a pile-up) is
    summed one pair at a time: bit for bit what the buffered path gives (the
    same terms in the same order), and equal to the numpy reference."""
    sc = small_scenario(formation={"ranks": 16, "files": 16})
    ctrl, tiny = Controller(sc, sc.laws()), Controller(sc, sc.laws())
    plain = Controller(sc, sc.laws(), plain=True)
    tiny._work.hit = np.empty(1, dtype=np.int64)  # every robot past it
    tiny._work.hit_d2 = np.empty(1)
    for seed in range(3):
        p, _ = piled_state(16, 16, 150, seed)
        (a, ga), (b, gb), (c, _) = ctrl(p), tiny(p), plain(p)
        np.testing.assert_array_equal(a.uc, b.uc)
        assert ga.min_pair_dist == gb.min_pair_dist
        np.testing.assert_allclose(a.uc, c.uc, rtol=0, atol=1e-12 * np.abs(c.uc).max())
        assert np.abs(a.uc).max() > 1.0  # the pile's repulsion is what was summed


@pytest.mark.parametrize("reading", ["paper-7-20", "all-weights", "sensing"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_kernels_equal_plain_numpy_per_step(pattern, reading):
    """Every term and every Geometry field of the kernels against the numpy
    reference on the same states (to 1e-12: exp and arccos may round
    differently in the last bit on some machines; here they agree exactly),
    for each reading of rho (rho = 1.1 cuts some edges and detections of the
    other readings)."""
    rho = {"paper-7-20": 50.0}.get(reading, 1.1)
    sc = small_scenario(control={"pattern": pattern, "D": 3.0, "rho": rho,
                                 "rho_reading": reading},
                        formation={"ranks": 12, "files": 12})
    laws = sc.laws()
    fast, plain = Controller(sc, laws), Controller(sc, laws, plain=True)
    for p in jittered_states(sc, seed=7):
        (a, ga), (b, gb) = fast(p), plain(p)
        for name in Control_TERMS:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                       err_msg=name)
        for f in ("edge_rel", "edge_dist", "weights", "pair_dist", "obstacle_diff",
                  "obstacle_dist"):
            np.testing.assert_allclose(getattr(ga, f), getattr(gb, f), rtol=1e-12, atol=0,
                                       err_msg=f)
        for f in ("pairs", "detected", "detecting"):
            np.testing.assert_array_equal(getattr(ga, f), getattr(gb, f), err_msg=f)


Control_TERMS = ("uf", "ug", "uc", "uo")


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_kernel_runs_follow_the_plain_numpy_runs(pattern):
    """Whole runs (engine, controller, metrics): the kernels against the numpy
    reference, 100 steps of the trajectory scenario on a 30 x 30 grid past its
    obstacles.  Trajectories to 1e-9, every metric to 1e-9 (relative), the
    integer ones exactly.  (These dynamics amplify rounding: a one-ulp change
    of the initial positions grows past 1e-9 after ~150 steps for patterns
    (b) and (c), so a longer horizon would test the chaos, not the code.)"""
    from colswarm.config import load_scenario
    from colswarm.metrics import COLUMNS, INT_COLUMNS
    from colswarm.simulate import Simulation
    from tests.helpers import ROOT

    sc = load_scenario(ROOT / "scenarios" / "trajectory.toml").resized(30, 30)
    a = Simulation(sc, pattern=pattern).run(steps=100, record_every=1)
    b = Simulation(sc, pattern=pattern, plain=True).run(steps=100, record_every=1)
    assert a.status == b.status == "complete"
    assert a.metrics[-1, COLUMNS.index("near_obstacle")] > 0 or a.metrics[:, COLUMNS.index(
        "ever_near")].max() > 0  # the swarm reached the obstacles
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    for col, name in enumerate(COLUMNS):
        if name in INT_COLUMNS:
            np.testing.assert_array_equal(a.metrics[:, col], b.metrics[:, col], err_msg=name)
        else:
            np.testing.assert_allclose(a.metrics[:, col], b.metrics[:, col], rtol=1e-9,
                                       atol=1e-12, err_msg=name)


def assert_same_evaluation(got, want):
    (a, ga), (b, gb) = got, want
    for name in Control_TERMS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for f in ("edge_rel", "edge_dist", "weights", "pairs", "pair_dist", "obstacle_diff",
              "obstacle_dist", "detected", "detecting"):
        np.testing.assert_array_equal(getattr(ga, f), getattr(gb, f), err_msg=f)
    assert ga.min_pair_dist == gb.min_pair_dist


@pytest.mark.parametrize("reading", ["paper-7-20", "sensing"])
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_update_after_a_few_robots_moved_equals_a_full_evaluation(pattern, reading):
    """Controller.update (the engine held a few robots back) gives exactly what
    a full evaluation at the new positions gives: small corrections, jumps
    across cells, into and out of the detection range, next to each other,
    out of the swarm's bounding box."""
    rho = 50.0 if reading == "paper-7-20" else 1.1
    sc = small_scenario(control={"pattern": pattern, "D": 3.0, "rho": rho,
                                 "rho_reading": reading},
                        formation={"ranks": 16, "files": 16})
    laws = sc.laws()
    fast, full = Controller(sc, laws), Controller(sc, laws)
    rng = np.random.default_rng(8)
    for k, p in enumerate(jittered_states(sc, seed=9)):
        for trial in range(6):
            prev = fast(p)
            q = p.copy()
            hit = rng.choice(len(p), size=rng.integers(1, 12), replace=False)
            scale = [1e-6, 0.05, 0.8, 3.0][trial % 4]
            q[hit] += scale * rng.standard_normal((len(hit), 2))
            if trial == 5:
                q[hit[0]] = p.max(axis=0) + [4.0, 1.0]  # leaves the bounding box
                q[hit[-1]] = p[(hit[-1] + 1) % len(p)] + [0.05, 0.0]  # onto a neighbour
            got = fast.update(q, *prev)
            assert_same_evaluation(got, full(q))
    assert fast.partial_updates >= 20  # the partial path ran, not only its fallback


def test_update_falls_back_to_a_full_evaluation():
    sc = small_scenario(formation={"ranks": 16, "files": 16})
    ctrl, ref = Controller(sc, sc.laws()), Controller(sc, sc.laws())
    p = next(iter(jittered_states(sc, seed=10)))
    first = ctrl(p)
    ctrl(p + 0.01)  # another last call: first is stale
    q = p.copy()
    q[3] += 0.2
    assert_same_evaluation(ctrl.update(q, *first), ref(q))
    many = p + 0.01 * np.random.default_rng(0).standard_normal(p.shape)  # every robot moved
    assert_same_evaluation(ctrl.update(many, *ctrl(p)), ref(many))
    assert ctrl.partial_updates == 0


# the paper's patterns as docs/model.md tabulates them: (weight law, obstacle potential)
MODEL_LAWS = {"a": ("7", "circular"), "b": ("19", "circular"), "c": ("20", "circular"),
              "d": ("21", "angle"), "e": ("21", "elliptic")}


@pytest.mark.parametrize("plain", [False, True], ids=["kernels", "plain"])
@pytest.mark.parametrize("pattern, weight, potential", [
    ("a", "21", "elliptic"), ("a", "19", "pattern"), ("b", "pattern", "angle"),
    ("c", "7", "elliptic"), ("d", "20", "circular"), ("e", "7", "pattern"),
    ("e", "pattern", "circular"), ("c", "pattern", "pattern"),
])
def test_weight_and_potential_overrides_equal_loop(pattern, weight, potential, plain):
    """control.weight / control.potential pick the law in force whatever the
    pattern ("pattern" keeps the pattern's own): every term equals the loop
    reference run with the laws named by hand (so a controller that ignored
    an override, or applied it to the wrong term, fails)."""
    from types import SimpleNamespace

    sc = small_scenario(control={"pattern": pattern, "weight": weight, "potential": potential,
                                 "rho": 1.4, "D": 3.0})
    want = SimpleNamespace(weight=MODEL_LAWS[pattern][0] if weight == "pattern" else weight,
                           potential=MODEL_LAWS[pattern][1] if potential == "pattern"
                           else potential)
    ctrl = Controller(sc, sc.laws(), plain=plain)
    sim_ctrl = Simulation(sc, pipelined=False).controller  # the controller a run uses
    for p in jittered_states(sc, seed=11):
        ref = loop_control(sc, want, p, cutoff=ctrl.cutoff)
        for got in (ctrl(p)[0], sim_ctrl(p)[0]):
            for t, name in enumerate(Control_TERMS):
                np.testing.assert_allclose(getattr(got, name), ref[:, t], rtol=0, atol=1e-12,
                                           err_msg=f"{pattern}/{weight}/{potential}: {name}")


def test_overrides_change_the_terms_they_name():
    """The overrides are not no-ops on these states: (a) with weight (21) and
    the elliptic potential differs from plain (a) in uf and uo, not in ug, uc."""
    base = small_scenario(control={"pattern": "a", "D": 3.0})
    over = small_scenario(control={"pattern": "a", "weight": "21", "potential": "elliptic",
                                   "D": 3.0})
    p = next(iter(jittered_states(base, seed=12))) + [3.0, 0.0]
    a, b = Controller(base, base.laws())(p)[0], Controller(over, over.laws())(p)[0]
    assert np.abs(a.uf - b.uf).max() > 1e-3 and np.abs(a.uo - b.uo).max() > 1e-3
    np.testing.assert_array_equal(a.ug, b.ug)
    np.testing.assert_array_equal(a.uc, b.uc)


def piled_state(ranks, files, piled, seed, radius=0.4):
    """A grid with ``piled`` of its robots dropped into one disk (a pile-up)."""
    rng = np.random.default_rng(seed)
    p = np.stack(np.meshgrid(np.arange(float(files)), np.arange(float(ranks))), -1).reshape(-1, 2)
    hit = rng.choice(len(p), size=piled, replace=False)
    ang = rng.uniform(0, 2 * np.pi, piled)
    rad = radius * np.sqrt(rng.uniform(0, 1, piled))
    p[hit] = [files / 2, ranks / 2] + np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    return p, hit


def brute_pairs(p, cutoff):
    dx = p[:, None, 0] - p[None, :, 0]
    dy = p[:, None, 1] - p[None, :, 1]
    return np.stack(np.nonzero(np.triu(dx * dx + dy * dy <= cutoff * cutoff, k=1)), 1)


def test_pile_up_equals_the_reference():
    """A pile-up (~150 robots in a disk of radius 0.4): the pair list equals a
    brute-force one and the numpy reference's, every term the reference's."""
    sc = small_scenario(formation={"ranks": 16, "files": 16})
    ctrl, plain = Controller(sc, sc.laws()), Controller(sc, sc.laws(), plain=True)
    for seed in range(3):
        p, _ = piled_state(16, 16, 150, seed)
        want_pairs = brute_pairs(p, ctrl.cutoff)
        assert len(want_pairs) > 6 * len(p)
        (a, ga), (b, gb) = ctrl(p), plain(p)
        np.testing.assert_array_equal(ga.pairs, want_pairs)
        np.testing.assert_array_equal(gb.pairs, want_pairs)
        for name in Control_TERMS:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                       err_msg=name)
        assert np.abs(a.uc).max() > 1.0  # the pile's repulsion is what was summed


@pytest.mark.parametrize("piled", [150, 600])
def test_update_in_a_pile_up_equals_the_reference(piled):
    """Controller.update when a robot inside a pile-up moved (~150 or ~600
    neighbours, more than the sweep's hit buffer of 512 at 600): the result
    equals the numpy reference and, bit for bit, a full evaluation."""
    side = 16 if piled == 150 else 26
    sc = small_scenario(formation={"ranks": side, "files": side})
    ctrl, full = Controller(sc, sc.laws()), Controller(sc, sc.laws())
    plain = Controller(sc, sc.laws(), plain=True)
    p, hit = piled_state(side, side, piled, seed=4)
    mover = hit[0]
    q = p.copy()
    q[mover] += [0.05, -0.03]  # stays in the pile
    neighbours = np.sum(np.hypot(*(q - q[mover]).T) <= ctrl.cutoff) - 1
    assert neighbours > (128 if piled == 150 else 512)
    got = ctrl.update(q, *ctrl(p))
    assert ctrl.partial_updates == 1
    assert_same_evaluation(got, full(q))
    (a, ga), (b, gb) = got, plain(q)
    np.testing.assert_array_equal(ga.pairs, brute_pairs(q, ctrl.cutoff))
    np.testing.assert_array_equal(ga.pairs, gb.pairs)
    for name in Control_TERMS:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                   err_msg=name)
