"""Your own laws, the worked example (docs/guide/own-laws.md).

Each function is plain numpy, named from a scenario file as
``control.weight = "own_laws.py:smooth"`` or
``control.potential = "own_laws.py:cauchy"``.  colswarm calls it once per step
on whole arrays and passes, by keyword, only what its signature names
(colswarm.laws.user.WEIGHT_CONTEXT, POTENTIAL_CONTEXT and the scenario's
[control.params]).

smooth and cauchy are new laws; paper_21 and paper_22 are the paper's own (21)
and (22) written the same way (they give the built-in laws' numbers: the tests
check it), as a template to start from; paper_21_compiled is (21) compiled with
numba (``colswarm bench --user-laws`` times them against the built-in laws).
"""

import numba
import numpy as np


def smooth(dist, *, d):
    """Weight a_ij = 1 / (1 + (|p_i - p_j| - d)^2): 1 at the desired spacing d,
    falling off smoothly either side (like (21), but with no kink at d).

    ``dist`` (E,): the lengths of the formation's directed edges."""
    return 1.0 / (1.0 + (dist - d) ** 2)


def cauchy(dx, dy, *, ko, sigma_o, ah, tail):
    """Obstacle potential Vo = ko ah / (1 + |r|^2 / sigma_o)^tail: a Cauchy bump
    (tail = 1), with heavier tails than the Gaussian of (22).

    ``dx, dy`` (M,): r = p_i - p_o for each robot and the obstacle it detects;
    ``tail`` comes from [control.params].  Returns V and its gradient in r."""
    q = 1.0 + (dx * dx + dy * dy) / sigma_o
    V = ko * ah * q ** (-tail)
    g = -2.0 * tail * V / (q * sigma_o)  # dV/d(dx) = g dx
    return V, g * dx, g * dy


def paper_21(dist, *, d, rho, sigma):
    """The paper's (21): a_ij = exp(-| |p_i - p_j| - d |)."""
    return np.exp(-np.abs(dist - d))


def paper_22(dx, dy, *, ko, sigma_o, R, theta, ah):
    """The paper's (22) with w = 1: Vo = ko ah exp(-|r|^2 / sigma_o), and its gradient."""
    V = ko * ah * np.exp(-(dx * dx + dy * dy) / sigma_o)
    return V, -2.0 * dx / sigma_o * V, -2.0 * dy / sigma_o * V


@numba.njit(cache=False)  # cache=True would write a cache beside this file
def paper_21_compiled(dist, *, d):
    """The paper's (21) compiled by numba (a law may be: colswarm calls it on the
    whole array once per step, so its loop runs as machine code)."""
    out = np.empty_like(dist)
    for e in range(len(dist)):
        out[e] = np.exp(-abs(dist[e] - d))
    return out
