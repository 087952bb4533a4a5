"""The ``--field`` underlay (colswarm.viz.render.obstacle_field) shows the
obstacle potential the controller applies: the same detection range (18)
(min(D, rho) under ``rho_reading = "sensing"``), the same angle weight (24)
and elliptic widths (25) with the controller's clamp for segment and polygon
cores."""

import numpy as np
import pytest

from colswarm.controller import Controller
from colswarm.laws import potentials as pot
from colswarm.scene import shapes as shp
from colswarm.viz.underlay import obstacle_field
from tests.helpers import small_scenario

WALL = {"x": 0.0, "y": 0.0, "radius": 0.5, "ko": 100.0, "sigma_o": 4.0, "shape": "segment",
        "vertices": [[-10.0, 0.0], [10.0, 0.0]]}
BLOCK = {"x": 14.0, "y": 6.0, "radius": 0.2, "ko": 300.0, "sigma_o": 2.0, "shape": "polygon",
         "vertices": [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]]}  # about (x, y)
CIRCLE = {"x": 4.0, "y": -7.0, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5}


def test_under_the_sensing_reading_a_wall_is_felt_only_within_rho():
    """rho = 3 < D = 50, "sensing": a robot 5 from the wall (5 - r - R > 3) does
    not detect it, so the underlay is 0 there; 2 from it, within both, the
    potential is ko exp(-s^2 / sigma_o) (pattern (a): w = 1, no widths)."""
    sc = small_scenario(control={"pattern": "a", "D": 50.0, "rho": 3.0,
                                 "rho_reading": "sensing"}, obstacles=[WALL])
    r, R = sc.robot.radius, WALL["radius"]
    assert 5.0 - r - R > 3.0 and 2.0 - r - R < 3.0  # the two sides of min(D, rho)
    V = obstacle_field(sc, np.array([[0.0, 3.0, -6.0]]), np.array([[5.0, -5.0, 2.0]]))
    np.testing.assert_array_equal(V[0, :2], 0.0)
    assert V[0, 2] == pytest.approx(100.0 * np.exp(-4.0 / 4.0), rel=1e-12)
    # the paper's reading: D alone decides, so the wall is felt 5 away
    paper = small_scenario(control={"pattern": "a", "D": 50.0, "rho": 3.0}, obstacles=[WALL])
    assert obstacle_field(paper, np.array([[0.0]]), np.array([[5.0]]))[0, 0] == pytest.approx(
        100.0 * np.exp(-25.0 / 4.0), rel=1e-12)


@pytest.mark.parametrize("pattern", ["a", "d", "e"])
@pytest.mark.parametrize("reading", ["paper-7-20", "sensing"])
def test_the_underlay_is_the_potential_the_controller_applies(pattern, reading):
    """At points all over a scene of a wall, a block and a circle, the underlay
    equals sum_l Vo_l (22)/(25) with the strength ko w ah and the widths the
    controller freezes for a robot standing there (Controller.obstacle_shape)."""
    sc = small_scenario(control={"pattern": pattern, "D": 6.0, "rho": 2.5,
                                 "rho_reading": reading}, obstacles=[WALL, BLOCK, CIRCLE])
    ctrl = Controller(sc, sc.laws(), plain=True)
    rng = np.random.default_rng(7)
    pts = rng.uniform([-14.0, -12.0], [20.0, 12.0], size=(400, 2))
    pts[:3] = [[0.0, 0.0], [14.0, 6.0], [4.0, -7.0]]  # on the wall, in the block, at the centre
    diff, dist, _ = shp.core_offsets(pts, ctrl.po, ctrl.cores)
    detected = pot.detection(dist, ctrl.r, ctrl.R, ctrl.D)
    strength, wx, wy = ctrl.obstacle_shape(diff, dist, detected)
    expected = np.zeros(len(pts))
    for o in range(len(ctrl.R)):
        on = strength[:, o] != 0.0
        expected[on] += pot.obstacle_potential(diff[on, o:o + 1], strength[on, o:o + 1],
                                               wx[on, o:o + 1], wy[on, o:o + 1])[:, 0]
    V = obstacle_field(sc, pts[None, :, 0], pts[None, :, 1])[0]
    assert (V > 0).sum() > 20 and (V == 0).sum() > 20  # both kinds of point are tested
    np.testing.assert_allclose(V, expected, rtol=1e-12, atol=0.0)


def test_inside_a_large_block_the_widths_take_the_controllers_clamp():
    """Deep inside a polygon's core |r| exceeds D + r + R: the controller takes the
    elliptic widths (25) at D + r + R there (Controller.obstacle_shape), and so
    does the underlay (it used |r| unclamped)."""
    big = {"x": 20.0, "y": 0.0, "radius": 0.2, "ko": 300.0, "sigma_o": 2.0, "shape": "polygon",
           "vertices": [[-14.0, 0.0], [0.0, -14.0], [14.0, 0.0], [0.0, 14.0]]}  # a diamond
    sc = small_scenario(control={"pattern": "e", "D": 0.5}, obstacles=[big])
    ctrl = Controller(sc, sc.laws(), plain=True)
    pts = np.array([[10.0, -2.0], [9.0, 0.0], [12.0, -1.0], [11.0, 1.5], [20.0, 3.0]])
    diff, dist, _ = shp.core_offsets(pts, ctrl.po, ctrl.cores)
    assert np.all(-dist > ctrl.D + ctrl.r + ctrl.R)  # deep inside: the clamp is in force
    detected = pot.detection(dist, ctrl.r, ctrl.R, ctrl.D)
    strength, wx, wy = ctrl.obstacle_shape(diff, dist, detected)
    expected = pot.obstacle_potential(diff, strength, wx, wy)[:, 0]
    V = obstacle_field(sc, pts[None, :, 0], pts[None, :, 1])[0]
    assert (expected > 0).sum() >= 2  # where the angle weight (24) lets it act
    np.testing.assert_allclose(V, expected, rtol=1e-12, atol=0.0)
