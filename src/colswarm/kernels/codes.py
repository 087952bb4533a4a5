"""Named codes shared by the numpy side and the compiled side.

Plain Python ints: numba reads a module global as a compile-time constant,
so ``law == WEIGHT_DISCONNECT`` inside a kernel costs the same as
``law == 2``.  The codes are built from the numpy side's own names
(colswarm.laws.table: a law's code is its position in WEIGHTS or POTENTIALS),
so the two cannot drift apart; the tests check each name against its law.
"""

from __future__ import annotations

from ..laws.table import POTENTIALS, WEIGHTS
from ..laws.weights import DISTANCE_FLOOR

#: weight law by name -> code (the order of colswarm.laws.table.WEIGHTS)
WEIGHT_CODES = {law: code for code, law in enumerate(WEIGHTS)}
WEIGHT_THRESHOLD = WEIGHT_CODES["7"]  # (7)
WEIGHT_INVERSE = WEIGHT_CODES["19"]  # (19)
WEIGHT_DISCONNECT = WEIGHT_CODES["20"]  # (20): the only one that depends on ah_i
WEIGHT_EXPONENTIAL = WEIGHT_CODES["21"]  # (21)
#: a weight law of the user's own (colswarm.laws.user): the caller fills the
#: weights (numpy, before the formation kernel), the kernels keep them
WEIGHT_GIVEN = 15
#: added to a law's code: the law, and 0 beyond rho as well (the "all-weights"
#: and "sensing" readings of rho, for (19) and (21); (7), (20) gate already)
WEIGHT_GATED = 16


def weight_code(law: str, gate: bool) -> int:
    """The kernels' code of weight law ``law``, gated by rho if ``gate`` (and the
    law does not gate itself)."""
    code = WEIGHT_CODES[law]
    if gate and not WEIGHTS[law].gated_by_rho:
        code += WEIGHT_GATED
    return code

#: obstacle potential by name -> code (the order of colswarm.laws.table.POTENTIALS)
POTENTIAL_CODES = {name: code for code, name in enumerate(POTENTIALS)}
POTENTIAL_CIRCULAR = POTENTIAL_CODES["circular"]  # (22), w = 1
POTENTIAL_ANGLE = POTENTIAL_CODES["angle"]  # (22), w of (24)
POTENTIAL_ELLIPTIC = POTENTIAL_CODES["elliptic"]  # (25), w of (24)

#: distances are floored here before dividing by them (colswarm.laws.weights)
FLOOR = DISTANCE_FLOOR

#: slots of the array filled by kernels.step_metrics (columns of metrics.csv)
METRIC_SLOTS = ("formation_error_mean", "formation_error_max", "min_obstacle_clearance", "Vg",
                "head_x_mean", "step_max", "engine_correction_max", "engine_corrections",
                "x_min", "near_obstacle", "oscillation_near", "new_reversals", "ever_near",
                "stagnating")
M_ERROR_MEAN = METRIC_SLOTS.index("formation_error_mean")
M_ERROR_MAX = METRIC_SLOTS.index("formation_error_max")
M_CLEARANCE = METRIC_SLOTS.index("min_obstacle_clearance")
M_VG = METRIC_SLOTS.index("Vg")
M_HEAD_X = METRIC_SLOTS.index("head_x_mean")
M_STEP_MAX = METRIC_SLOTS.index("step_max")
M_CORRECTION_MAX = METRIC_SLOTS.index("engine_correction_max")
M_CORRECTIONS = METRIC_SLOTS.index("engine_corrections")
M_X_MIN = METRIC_SLOTS.index("x_min")
M_NEAR = METRIC_SLOTS.index("near_obstacle")
M_OSCILLATION = METRIC_SLOTS.index("oscillation_near")
M_NEW_REVERSALS = METRIC_SLOTS.index("new_reversals")
M_EVER_NEAR = METRIC_SLOTS.index("ever_near")
M_STAGNATING = METRIC_SLOTS.index("stagnating")
