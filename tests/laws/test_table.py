"""The laws' tables (colswarm.laws.table) say what the laws do: each property
is checked against the law's own numpy function, and the consumers read it."""

import numpy as np
import pytest

from colswarm.config import ScenarioError
from colswarm.kernels import codes
from colswarm.laws import potentials as pot
from colswarm.laws.table import (
    POTENTIAL_NAMES,
    POTENTIALS,
    WEIGHT_LAWS,
    WEIGHTS,
    edge_weights,
    potential_law,
    weight_law,
)
from colswarm.patterns import PATTERNS, Laws
from tests.helpers import small_scenario

DIST = np.linspace(0.05, 12.0, 240)
D_, RHO, SIGMA = 1.0, 4.0, 0.5


@pytest.mark.parametrize("name", WEIGHT_LAWS)
def test_gated_by_rho_is_what_the_law_does_beyond_rho(name):
    law = WEIGHTS[name]
    a = law.function(DIST, d=D_, rho=RHO, sigma=SIGMA, detecting=np.zeros(len(DIST), bool))
    beyond = DIST > RHO
    assert np.all(a[beyond] == 0.0) == law.gated_by_rho
    assert np.all(a[~beyond] > 0.0)  # every law weighs a neighbour within rho
    # gate=True: 0 beyond rho for every law, the law itself within it
    gated = law(DIST, d=D_, rho=RHO, sigma=SIGMA, detecting=np.zeros(len(DIST), bool), gate=True)
    np.testing.assert_array_equal(gated[beyond], 0.0)
    np.testing.assert_array_equal(gated[~beyond], a[~beyond])


@pytest.mark.parametrize("name", WEIGHT_LAWS)
def test_needs_detection_is_whether_the_law_reads_ah(name):
    law = WEIGHTS[name]
    args = {"d": D_, "rho": RHO, "sigma": SIGMA}
    free = law.function(DIST, detecting=np.zeros(len(DIST), bool), **args)
    busy = law.function(DIST, detecting=np.ones(len(DIST), bool), **args)
    assert (not np.array_equal(free, busy)) == law.needs_detection


def test_the_compiled_codes_follow_the_tables():
    assert list(codes.WEIGHT_CODES) == list(WEIGHTS) and list(codes.POTENTIAL_CODES) == list(
        POTENTIALS)
    for name, law in WEIGHTS.items():  # the gated variant exists exactly where the law needs it
        assert (codes.weight_code(name, True) != codes.weight_code(name, False)) == (
            not law.gated_by_rho)


def test_potential_properties_are_what_obstacle_shape_does():
    """angle_weighted: the strength varies with the angle (23); elliptic: the
    widths differ from sigma_o; read from obstacle_shape itself."""
    c = small_scenario().control
    theta = np.linspace(0.0, np.pi, 9)
    diff = np.stack([-np.cos(theta), np.sin(theta)], axis=-1)[:, None, :] * 2.0
    dist = np.full((len(theta), 1), 2.0)
    detected = np.ones_like(dist, dtype=bool)
    for law in POTENTIALS.values():
        s, wx, wy = pot.obstacle_shape(law, diff, dist, detected, ko=np.array([10.0]),
                                       sigma_o=np.array([1.5]), R=np.array([1.0]), r=0.5,
                                       D=c.D, c=c, shaped=False)
        assert (np.ptp(s) > 0) == law.angle_weighted
        assert (np.any(wx != 1.5) or np.any(wy != 1.5)) == law.elliptic


def test_lookups_name_the_known_laws():
    assert weight_law("21") is WEIGHTS["21"] and potential_law("angle") is POTENTIALS["angle"]
    with pytest.raises(ValueError, match=r"unknown weight law '8'.*'7', '19', '20', '21'"):
        weight_law("8")
    with pytest.raises(ValueError, match=r"unknown obstacle potential 'x'.*'circular'"):
        potential_law("x")
    assert np.array_equal(edge_weights("19", DIST, d=D_, rho=RHO, sigma=SIGMA,
                                       detecting=DIST < 0), D_ / DIST)


def test_consumers_read_the_tables():
    """The description of a run's laws and the schema's choices come from the tables."""
    assert Laws("e", "21", "elliptic").description == (
        "weights (21), obstacle potential (25) with w from (24)")
    assert {p.weight for p in PATTERNS.values()} <= set(WEIGHT_LAWS)
    assert {p.potential for p in PATTERNS.values()} == set(POTENTIAL_NAMES)
    from colswarm.config import ControlConfig, _spec

    # the schema lists the built-in names (a user law, 'file.py:function', is the other form)
    for name, known in (("weight", WEIGHT_LAWS), ("potential", POTENTIAL_NAMES)):
        assert _spec(ControlConfig, name).choices == ("pattern", *known)
        ControlConfig(**{name: known[-1]})
        ControlConfig(**{name: "mylaws.py:mine"})  # syntax only: loaded by law_objects
        with pytest.raises(ScenarioError, match=f"control.{name}: must be one of 'pattern', "
                           + ", ".join(f"'{law}'" for law in known)):
            ControlConfig(**{name: "nonesuch"})


@pytest.mark.parametrize("weight, potential, shown, hidden", [
    ("20", "circular", ["sigma = "], ["theta_s", "kx"]),
    ("21", "angle", ["theta_s = ", "cs = "], ["sigma = ", "kx"]),
    ("21", "elliptic", ["theta_s = ", "cs = ", "kx = ", "ky = "], ["sigma = "]),
])
def test_the_parameter_line_shows_the_parameters_the_laws_read(weight, potential, shown, hidden):
    from colswarm.viz.render import FrameRenderer, VideoOptions

    sc = small_scenario(control={"weight": weight, "potential": potential})
    text = FrameRenderer(sc, "x", VideoOptions(size=(320, 240)), (0.0, 60.0, -20.0, 20.0)).parameters_text()
    assert all(s in text for s in shown), text
    assert not any(h in text for h in hidden), text


def test_every_obstacle_kind_has_its_engine_shape_and_its_vertex_count():
    """scene.shapes.KINDS declares each kind once; the engine builds one pymunk
    shape per kind (world.ENGINE_SHAPES), and kind_of reads a kind from a count."""
    import pymunk

    from colswarm.scene.shapes import KINDS, SHAPES, kind_of
    from colswarm.world import ENGINE_SHAPES

    assert set(ENGINE_SHAPES) == set(KINDS) and SHAPES == tuple(KINDS)
    square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
    for pts in ([], square[:2], square[:3], square):
        kind = kind_of(pts)
        shape = ENGINE_SHAPES[kind.name](pymunk.Body(body_type=pymunk.Body.STATIC), pts, 0.5)
        assert type(shape).__name__ == kind.engine
        assert kind.vertices[0] <= len(pts) <= kind.vertices[1]
    with pytest.raises(ValueError, match="no obstacle shape has 1 vertices"):
        kind_of([(0.0, 0.0)])
