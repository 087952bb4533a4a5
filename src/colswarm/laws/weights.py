"""Network weights a_ij of the formation law (13): equations (7), (19), (20), (21).

The laws by name, with their properties: colswarm.laws.table.WEIGHTS.

Every function is pure numpy and works on one entry per *directed* edge
i -> j of the grid graph (j in N_i, the front/back/left/right neighbours of i):

    dist      (E,)  |p_i - p_j|, the current distance along the edge
    returns   (E,)  a_ij >= 0

No engine import here: the laws can be tested, plotted and differentiated alone.
"""

from __future__ import annotations

import numpy as np

#: Distances are floored at this value before dividing by them in (19) and
#: (20), so that two robots at exactly the same point give a huge but finite
#: weight (the divergence check then stops the run) instead of inf/NaN.
DISTANCE_FLOOR = 1e-12

#: Readings of the sensing range rho (docs/model.md, "Open questions"), selected by
#: ``control.rho_reading``:
#:
#: * ``"paper-7-20"`` (the default): rho gates (7), (20) and the robot-robot
#:   set Nt_i of (17) only; (19) and (21) ignore it.
#: * ``"all-weights"``: every weight law is 0 beyond rho (a robot cannot weigh
#:   a neighbour it does not sense): (19) and (21) are gated like (7).
#: * ``"sensing"``: "all-weights", and obstacles are sensed only within rho
#:   too: detection (18) needs |p_i - p_o| - r - R <= min(D, rho).
RHO_READINGS = ("paper-7-20", "all-weights", "sensing")
DEFAULT_RHO_READING = RHO_READINGS[0]


def gates_all_weights(reading: str) -> bool:
    """True if, under this reading of rho, every weight law is 0 beyond rho."""
    if reading not in RHO_READINGS:
        raise ValueError(f"unknown rho reading {reading!r}; expected one of {RHO_READINGS}")
    return reading != "paper-7-20"


def detection_range(reading: str, D: float, rho: float) -> float:
    """The threshold of (18) under this reading of rho: D, or min(D, rho) for "sensing"."""
    if reading not in RHO_READINGS:
        raise ValueError(f"unknown rho reading {reading!r}; expected one of {RHO_READINGS}")
    return min(D, rho) if reading == "sensing" else D


def weight_threshold(dist: np.ndarray, rho: float) -> np.ndarray:
    """(7): a_ij = 1 if |p_i - p_j| <= rho else 0 (the conventional law)."""
    return (dist <= rho).astype(float)


def weight_inverse(dist: np.ndarray, d: float) -> np.ndarray:
    """(19): a_ij = d / |p_i - p_j| (previous 1): the closer, the stronger."""
    return d / np.maximum(dist, DISTANCE_FLOOR)


def weight_disconnect(
    dist: np.ndarray, d: float, rho: float, sigma: float, detecting: np.ndarray
) -> np.ndarray:
    """(20): a_ij = d / |p_i - p_j| if |p_i - p_j| <= rho, but 0 if robot i
    detects an obstacle (ah_i = 1) and d / |p_i - p_j| < sigma (previous 2).

    ``detecting`` (E,) bool is ah_i of the edge's *source* robot i, so a_ij and
    a_ji can differ.  Edges longer than rho get 0, as in (7).
    """
    ratio = d / np.maximum(dist, DISTANCE_FLOOR)
    a = np.where(dist <= rho, ratio, 0.0)
    a[detecting & (ratio < sigma)] = 0.0
    return a


def weight_exponential(dist: np.ndarray, d: float) -> np.ndarray:
    """(21): a_ij = exp(-| |p_i - p_j| - d |) (proposed 1): weakest when the edge
    is far from its desired length d, whether stretched or compressed."""
    return np.exp(-np.abs(dist - d))


def __getattr__(name: str) -> object:
    """``edge_weights`` and ``WEIGHT_LAWS`` moved to colswarm.laws.table: the old
    names work for one release, with a DeprecationWarning."""
    if name in ("edge_weights", "WEIGHT_LAWS"):
        import importlib
        import warnings

        # (by name: a deprecated alias, not a dependency of this module)
        table = importlib.import_module("colswarm.laws.table")

        warnings.warn(f"colswarm.laws.weights.{name} moved to colswarm.laws.table.{name}; "
                      "the old name goes in the next release", DeprecationWarning, stacklevel=2)
        return getattr(table, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
