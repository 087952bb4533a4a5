"""The laws as tables: every network weight law and obstacle potential is
declared here once, with its equation, its properties and its numpy function.

Every consumer reads these tables: the controller and its numpy reference,
the compiled kernels' codes (colswarm.kernels.codes: a law's code is its
position here), the stability analysis, the ``--field`` underlay and the
parameter line of videos (colswarm.viz.render), the viewer's inspector, the
model checks of a scenario (colswarm.config) and the schema's choices.

Adding a weight law is one entry in :data:`WEIGHTS` with its numpy function
(colswarm.laws.weights), its compiled twin in colswarm.kernels.laws (the
branch of ``_weight`` for the new code: a code with no branch gives NaN, which
stops the run), and tests; docs/guide/laws.md shows a worked example.

    >>> from colswarm.laws.table import WEIGHTS, POTENTIALS
    >>> list(WEIGHTS), list(POTENTIALS)
    (['7', '19', '20', '21'], ['circular', 'angle', 'elliptic'])
    >>> WEIGHTS["20"].needs_detection, WEIGHTS["19"].gated_by_rho
    (True, False)
    >>> POTENTIALS["elliptic"].description
    '(25) with w from (24)'
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import weights as w


@dataclass(frozen=True)
class WeightLaw:
    """A network weight a_ij of the formation law (13).

    Attributes
    ----------
    name : str
        Its name in scenario files (``control.weight``): the paper's equation number.
    equation : str
        "(7)", "(19)", ...
    title : str
        What it does, in a few words.
    gated_by_rho : bool
        The law itself is 0 beyond the sensing range rho (else only the
        "all-weights" and "sensing" readings of rho gate it).
    needs_detection : bool
        a_ij depends on whether robot i detects an obstacle (ah_i of (18)), so
        a_ij and a_ji may differ.
    parameters : tuple of str
        The ``control`` fields it reads (shown on the parameter line of videos).
    function : callable
        ``function(dist, *, d, rho, sigma, detecting)`` -> a (E,): the numpy law.
    """

    name: str
    equation: str
    title: str
    gated_by_rho: bool
    needs_detection: bool
    parameters: tuple[str, ...]
    function: Callable[..., np.ndarray]

    def __call__(self, dist: np.ndarray, *, d: float, rho: float, sigma: float,
                 detecting: np.ndarray, gate: bool = False) -> np.ndarray:
        """a_ij (E,) at the distances ``dist`` (E,); ``gate``: also 0 beyond rho
        (the "all-weights" and "sensing" readings; a law gated by rho already
        is unchanged)."""
        a = self.function(dist, d=d, rho=rho, sigma=sigma, detecting=detecting)
        return np.where(dist <= rho, a, 0.0) if gate and not self.gated_by_rho else a


@dataclass(frozen=True)
class ObstaclePotential:
    """An obstacle potential Vo of (22) or (25), applied through (26).

    Attributes
    ----------
    name : str
        Its name in scenario files (``control.potential``).
    equation : str
        "(22)" or "(25)".
    title : str
        What it does, in a few words.
    angle_weighted : bool
        Its strength ko ah is weighted by w(theta) of (24) (theta of (23)).
    elliptic : bool
        Its widths are sigma_o + sigma_x, sigma_o + sigma_y of (25) (else sigma_o).
    parameters : tuple of str
        The ``control`` fields it reads besides D (shown on the parameter line of videos).
    """

    name: str
    equation: str
    title: str
    angle_weighted: bool
    elliptic: bool
    parameters: tuple[str, ...]

    @property
    def description(self) -> str:
        """"(22) with w = 1", "(22) with w from (24)", "(25) with w from (24)"."""
        return f"{self.equation} with w " + ("from (24)" if self.angle_weighted else "= 1")


def _threshold(dist: np.ndarray, *, d: float, rho: float, sigma: float,
               detecting: np.ndarray) -> np.ndarray:
    return w.weight_threshold(dist, rho)


def _inverse(dist: np.ndarray, *, d: float, rho: float, sigma: float,
             detecting: np.ndarray) -> np.ndarray:
    return w.weight_inverse(dist, d)


def _disconnect(dist: np.ndarray, *, d: float, rho: float, sigma: float,
                detecting: np.ndarray) -> np.ndarray:
    return w.weight_disconnect(dist, d, rho, sigma, detecting)


def _exponential(dist: np.ndarray, *, d: float, rho: float, sigma: float,
                 detecting: np.ndarray) -> np.ndarray:
    return w.weight_exponential(dist, d)


#: the weight laws by name, in the order of their compiled codes
WEIGHTS: dict[str, WeightLaw] = {law.name: law for law in (
    WeightLaw("7", "(7)", "1 within rho, else 0 (conventional)", gated_by_rho=True,
              needs_detection=False, parameters=("rho",), function=_threshold),
    WeightLaw("19", "(19)", "d / |p_i - p_j|: the closer, the stronger", gated_by_rho=False,
              needs_detection=False, parameters=(), function=_inverse),
    WeightLaw("20", "(20)", "(19) within rho, 0 while i detects an obstacle and d/|p_i - p_j| "
              "< sigma", gated_by_rho=True, needs_detection=True, parameters=("rho", "sigma"),
              function=_disconnect),
    WeightLaw("21", "(21)", "exp(-| |p_i - p_j| - d |): weakest far from d", gated_by_rho=False,
              needs_detection=False, parameters=(), function=_exponential),
)}

#: the obstacle potentials by name, in the order of their compiled codes
POTENTIALS: dict[str, ObstaclePotential] = {p.name: p for p in (
    ObstaclePotential("circular", "(22)", "a Gaussian hill about the obstacle",
                      angle_weighted=False, elliptic=False, parameters=()),
    ObstaclePotential("angle", "(22)", "(22) weighted by the angle to the obstacle",
                      angle_weighted=True, elliptic=False, parameters=("theta_s", "cs")),
    ObstaclePotential("elliptic", "(25)", "angle-weighted, stretched along the heading "
                      "(time-varying widths)", angle_weighted=True, elliptic=True,
                      parameters=("theta_s", "cs", "kx", "ky")),
)}

#: the weight law names, in the order of their compiled codes
WEIGHT_LAWS: tuple[str, ...] = tuple(WEIGHTS)
#: the obstacle potential names, in the order of their compiled codes
POTENTIAL_NAMES: tuple[str, ...] = tuple(POTENTIALS)


def weight_law(name: str) -> WeightLaw:
    """The weight law named ``name`` (ValueError naming the known ones)."""
    try:
        return WEIGHTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown weight law {name!r}; expected one of {WEIGHT_LAWS}") from None


def potential_law(name: str) -> ObstaclePotential:
    """The obstacle potential named ``name`` (ValueError naming the known ones)."""
    try:
        return POTENTIALS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown obstacle potential {name!r}; expected one of "
                         f"{POTENTIAL_NAMES}") from None


def edge_weights(law: str, dist: np.ndarray, *, d: float, rho: float, sigma: float,
                 detecting: np.ndarray, gate: bool = False) -> np.ndarray:
    """a_ij (E,) of the weight law named ``law`` ("7", "19", "20", "21").

    ``gate``: also 0 beyond rho for the laws not gated by rho themselves (the
    "all-weights" and "sensing" readings of rho)."""
    return weight_law(law)(dist, d=d, rho=rho, sigma=sigma, detecting=detecting, gate=gate)
