"""The vectorised controller against a plain per-robot loop written straight
from ../shared/MODEL.md (math module, named neighbours, no numpy tricks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm.controller import Controller, PairSearch
from colswarm.patterns import PATTERNS
from colswarm.simulate import initial_positions

from .conftest import small_scenario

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

    def detects(k):
        return any(math.dist(p[k], (o.x, o.y)) - r - o.radius <= c.D for o in obs)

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
            if dist - r - o.radius > c.D:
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


@pytest.mark.parametrize("pattern", list(PATTERNS))
@pytest.mark.parametrize("target", ["common", "per_rank"])
def test_vectorised_equals_loop(pattern, target):
    sc = small_scenario(control={"pattern": pattern, "rho": 1.4, "D": 3.0},
                        target={"mode": target})
    laws = sc.laws()
    ctrl = Controller(sc, laws)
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


def test_cutoff_against_uncut_sum():
    """Leaving out the pairs beyond the Gaussian cutoff changes uc by less than
    the documented bound (a few times 2 alpha kc cutoff tol / sigma_c)."""
    sc = small_scenario(control={"pattern": "a", "rho": 50.0})
    ctrl = Controller(sc, sc.laws())
    assert ctrl.cutoff == pytest.approx(1.6622583, rel=1e-6)
    c = sc.control
    bound = 2 * c.alpha * c.kc * ctrl.cutoff * c.cutoff_tol / c.sigma_c * sc.n_robots
    for p in jittered_states(sc, seed=3):
        control, _ = ctrl(p)
        uncut = loop_control(sc, sc.laws(), p, cutoff=None)[:, 2]
        assert np.max(np.abs(control.uc - uncut)) < bound
        assert bound < 1e-9


def test_pair_search_equals_fresh_search_every_step():
    """The Verlet list with partial updates gives exactly the pairs of a fresh
    KD-tree search at every step, on states with large local kicks."""
    rng = np.random.default_rng(4)
    p = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0)), -1).reshape(-1, 2)
    search = PairSearch(1.66, 0.5)
    for k in range(200):
        drift = np.array([0.3, 0.0])
        kick = np.zeros_like(p)
        hit = rng.choice(len(p), size=rng.integers(0, 40), replace=False)
        kick[hit] = rng.normal(0, 1.0, size=(len(hit), 2))
        p = p + drift + 0.02 * rng.standard_normal(p.shape) + kick
        i, j, d2 = search(p)
        got = set(zip(np.minimum(i, j).tolist(), np.maximum(i, j).tolist()))
        fi, fj = PairSearch.fresh(p, 1.66)
        assert got == set(zip(fi.tolist(), fj.tolist())), f"step {k}"
        assert len(got) == len(i)  # no pair twice
        np.testing.assert_allclose(d2, np.sum((p[i] - p[j]) ** 2, axis=1), rtol=1e-15)
    assert search.partial_updates > 0 and search.full_searches >= 1
