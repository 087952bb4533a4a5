"""Each law against values computed by hand (with a calculator: the literals
below are not produced by the code under test), including the borders of
its cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from colswarm.laws import potentials as pot
from colswarm.laws import weights as w

PI3 = math.pi / 3


def test_weight_7_threshold_border():
    dist = np.array([0.5, 50.0, 50.000001])
    assert w.weight_threshold(dist, 50.0).tolist() == [1.0, 1.0, 0.0]


def test_weight_19_inverse_and_floor():
    out = w.weight_inverse(np.array([0.5, 1.0, 4.0, 0.0]), 1.0)
    assert out[:3].tolist() == [2.0, 1.0, 0.25]
    assert np.isfinite(out[3]) and out[3] == 1e12  # documented floor, no inf


def test_weight_20_disconnect_cases():
    d, rho, sigma = 1.0, 5.0, 0.8
    dist = np.array([1.0, 1.3, 1.2, 6.0, 1.3, 1.25])
    detecting = np.array([False, True, True, False, False, True])
    out = w.weight_disconnect(dist, d, rho, sigma, detecting)
    # 1/1.3 = 0.769 < 0.8 and detecting -> cut; 1/1.2 = 0.833 kept; 6 > rho -> 0;
    # not detecting -> kept; 1/1.25 = 0.8 is not < 0.8 -> kept (border)
    assert out == pytest.approx([1.0, 0.0, 1 / 1.2, 0.0, 1 / 1.3, 0.8], abs=1e-15)


def test_weight_21_exponential():
    out = w.weight_exponential(np.array([1.0, 2.0, 0.0, 1.5]), 1.0)
    assert out == pytest.approx([1.0, 0.36787944117144233, 0.36787944117144233,
                                 0.6065306597126334], rel=1e-15)


def test_target_gradient():
    p = np.array([[99.0, 5.0], [400.0, 0.0]])
    g = pot.target_gradient(p, np.array([400.0, 400.0]), 0.05)
    assert g.ravel().tolist() == pytest.approx([-30.1, 0.0, 0.0, 0.0])
    assert pot.target_potential(np.array([99.0]), np.array([400.0]), 0.05)[0] == pytest.approx(4530.05)


def test_repulsion_cutoff_value():
    # sqrt(0.1 * ln 1e12) = sqrt(2.7631021) = 1.6622583
    assert pot.repulsion_cutoff(0.1, 1e-12) == pytest.approx(1.6622583, rel=1e-7)


def test_repulsion_gradient_two_robots():
    p = np.array([[0.0, 0.0], [0.3, 0.0]])
    i, j = np.array([0]), np.array([1])
    g = pot.repulsion_gradient(p, i, j, 5.0, 0.1)
    # -(2 kc / sigma_c) exp(-0.09 / 0.1) (p_0 - p_1) = -100 * 0.40656966 * (-0.3, 0)
    assert g[0] == pytest.approx([12.19709, 0.0], rel=1e-6)
    assert g[1] == pytest.approx([-12.19709, 0.0], rel=1e-6)
    v = pot.repulsion_potential(p, i, j, 5.0, 0.1)
    assert v == pytest.approx([2.0328483, 2.0328483], rel=1e-7)


def test_detection_border():
    r, R, D = 0.25, np.array([0.75]), 10.0
    dist = np.array([[11.0], [11.000001], [2.0]])
    assert pot.detection(dist, r, R, D)[:, 0].tolist() == [True, False, True]


@pytest.mark.parametrize(
    "obstacle, theta",
    [((10.0, 0.0), 0.0), ((0.0, 10.0), math.pi / 2), ((-10.0, 0.0), math.pi),
     ((10.0, 10.0), math.pi / 4), ((10.0, -10.0), math.pi / 4)],
)
def test_relative_angle(obstacle, theta):
    diff, dist = pot.obstacle_offsets(np.array([[0.0, 0.0]]), np.array([obstacle]))
    assert pot.relative_angle(diff, dist)[0, 0] == pytest.approx(theta, abs=1e-15)


def test_angle_weight_continuous():
    th = np.array([0.0, 0.5, PI3 - 1e-12, PI3, 2.0, math.pi])
    out = pot.angle_weight(th, 1.5, PI3, "continuous")
    # cw = 1 / (1 - e^{-pi/2}) = 1.2624343, c0 = -cw e^{-pi/2} = -0.2624343
    # w(0.5) = 1.2624343 e^{-0.75} - 0.2624343 = 0.3338974
    assert out == pytest.approx([1.0, 0.3338974, 0.0, 0.0, 0.0, 0.0], abs=1e-7)


def test_angle_weight_printed_has_jump():
    out = pot.angle_weight(np.array([0.0, PI3 - 1e-12, PI3]), 1.5, PI3, "printed")
    # cw - e^{-pi/2} = 1.2624343 - 0.2078796 = 1.0545547; just below theta_s:
    # e^{-pi/2} (cw - 1) = 0.0545547; at theta_s: 0
    assert out == pytest.approx([1.0545547, 0.0545547, 0.0], abs=1e-7)


def test_elliptic_widths():
    theta = np.array([[0.0], [0.5], [PI3]])
    dist = np.array([[5.0], [5.0], [5.0]])
    sx, sy = pot.elliptic_widths(theta, dist, np.array([2.5]), 0.1, 0.05, 0.05, PI3)
    # kx R / r = 1.25: sx = 1.25 |pi/3 - theta|; sy = 1.25 / 5 - |pi/3 - theta|
    assert sx[:, 0] == pytest.approx([1.3089969, 0.6839969, 0.0], abs=1e-7)
    assert sy[:, 0] == pytest.approx([-0.7971976, -0.2971976, 0.0], abs=1e-7)


def test_min_elliptic_width():
    # 2.75 + 0.125 / (0.1 * 12.6) - pi/3 = 2.75 + 0.0992063 - 1.0471976
    assert pot.min_elliptic_width(2.75, 2.5, 0.1, 0.05, PI3, 10.0) == pytest.approx(1.8020087)
    # the docs/model.md warning: theta_s = pi/2 with sigma_o = 1.5, R = 0.75 goes below zero
    assert pot.min_elliptic_width(1.5, 0.75, 0.1, 0.05, math.pi / 2, 10.0) < 0


def test_obstacle_gradient_circular():
    diff, _ = pot.obstacle_offsets(np.array([[1.0, 0.0]]), np.array([[0.0, 0.0]]))
    strength = np.array([[6000.0]])
    width = np.array([[2.75]])
    v = pot.obstacle_potential(diff, strength, width, width)
    g = pot.obstacle_gradient(diff, strength, width, width)
    # 6000 exp(-1 / 2.75) = 6000 * 0.6951439 = 4170.8636; d/dx = -2 x / 2.75 * V = -3033.3553
    assert v[0, 0] == pytest.approx(4170.8636, rel=1e-7)
    assert g[0] == pytest.approx([-3033.3553, 0.0], rel=1e-7)


def test_obstacle_gradient_elliptic_axes():
    diff = np.array([[[1.0, 2.0]]])
    strength = np.array([[10.0]])
    v = pot.obstacle_potential(diff, strength, np.array([[2.0]]), np.array([[0.5]]))
    g = pot.obstacle_gradient(diff, strength, np.array([[2.0]]), np.array([[0.5]]))
    # V = 10 exp(-(1/2 + 4/0.5)) = 10 e^{-8.5} = 2.0346836e-3
    assert v[0, 0] == pytest.approx(2.0346836e-3, rel=1e-7)
    assert g[0] == pytest.approx([-2.0346836e-3, -1.6277469e-2], rel=1e-7)


def test_inactive_terms_never_nan():
    """Far outside detection sigma_o + sigma_y may be <= 0; the term is inactive
    (strength 0) and must give 0, not NaN."""
    diff = np.array([[[30.0, 1.0]]])
    out = pot.obstacle_gradient(diff, np.array([[0.0]]), np.array([[1.0]]), np.array([[0.0]]))
    assert np.all(out == 0.0)
