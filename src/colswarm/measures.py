"""The run-level measures that the reproduction, sweeps, tuning and comparisons share.

Each takes runs as colswarm.records.read_run returns them (plain data: the
manifest, the positions, the metrics' columns): the claim metrics of a
trajectory run against its obstacle-free twin (trajectory_measures), of a
convergence run (convergence_measures), the oscillation of a spectral radius
series (oscillation_index), and where two runs part (divergence_step).
colswarm.experiments.reproduce judges the paper's claims on them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .config import Scenario

#: contact validation (colswarm.metrics.ContactReport.measures), counted at every
#: state: robot-steps with a robot's edge inside an obstacle (clearance < 0) and with
#: its centre inside, the robots ever so, the deepest penetration (d) and the steps
#: with any robot's edge inside.  None for a run folder written before them.
CONTACT_MEASURES = ("inside_edge_robot_steps", "inside_centre_robot_steps", "inside_edge_robots",
                    "inside_centre_robots", "deepest_penetration", "inside_steps")


def contact_measures(run: dict[str, Any]) -> dict[str, Any]:
    """CONTACT_MEASURES of a run as read_run returns it (None each without its
    contacts.csv)."""
    rep = run.get("contacts")
    if rep is None:
        return dict.fromkeys(CONTACT_MEASURES)
    return rep.measures()


#: the last-step formation error within 10 % of the obstacle-free run's ...
RECOVERY_FACTOR = 1.10
#: ... plus 1 % of the spacing (absolute slack for an error that is near zero).
RECOVERY_SLACK = 0.01


def oscillation_index(rho: np.ndarray) -> float:
    """Total variation of a series over its excursion (max - min); 0 if flat."""
    if len(rho) < 2:
        return 0.0
    span = float(rho.max() - rho.min())
    return float(np.abs(np.diff(rho)).sum() / span) if span > 1e-12 else 0.0


#: the oscillation measures: lateral reversals counted outside a dead-band of
#: REVERSAL_DEADBAND d (colswarm.metrics), and the second difference
OSCILLATION_MEASURES = ("reversals_per_robot", "oscillation_near")
#: noise whose lateral step is at least this fraction of the dead-band crosses it
#: often enough by itself (a Gaussian of std 0.5 dead-band: 5 % of the steps)
NOISE_FLOOR_FRACTION = 0.5


def lateral_noise(sc: Scenario) -> float:
    """The std (world units) of the lateral step a robot takes from the noise
    alone: the actuation noise, and the formation law's response (13) to its
    own and its (about four) neighbours' sensing errors, eps sqrt(8) sensing;
    sqrt of the sum of their squares.  0 without noise."""
    n = sc.noise
    return math.sqrt(n.actuation ** 2 + 8.0 * (sc.control.eps * n.sensing) ** 2)


def noise_floor(sc: Scenario) -> str | None:
    """Why the oscillation measures of scenario ``sc`` are below its noise floor
    and are not to be ranked (None when they are not): the lateral step its
    noise alone makes (lateral_noise) reaches NOISE_FLOOR_FRACTION of the
    reversal dead-band, so that a robot going straight already counts
    reversals."""
    from .metrics import REVERSAL_DEADBAND

    band = REVERSAL_DEADBAND * sc.formation.spacing
    noise = lateral_noise(sc)
    if noise < NOISE_FLOOR_FRACTION * band:
        return None
    return (f"below the noise floor: the noise alone moves a robot sideways by {noise:.3g} "
            f"(std per step), {noise / band:.2g} x the reversal dead-band {band:.3g}")


def trajectory_measures(run: dict[str, Any], free: dict[str, Any], sc: Scenario) -> dict[str, Any]:
    """The claim metrics of a trajectory run ``run`` of scenario ``sc`` against
    the same pattern's run without obstacles ``free`` (a run may be its own
    ``free``): lateral reversals and second difference near obstacles,
    stagnation, whether and when the formation recovered (within
    RECOVERY_FACTOR x the free run's error + RECOVERY_SLACK d once the tail
    passed the last obstacle), clearances, contacts, contact validation
    (CONTACT_MEASURES) and engine corrections."""
    m, f = run["metrics"], free["metrics"]
    d = sc.formation.spacing
    n = min(len(m["step"]), len(f["step"]))  # a diverged run stops early
    f_fe = f["formation_error_mean"][:n]
    near_steps = m["near_obstacle"] > 0
    ever = float(m["ever_near"][-1])
    line = max((o.x + o.radius for o in sc.obstacles), default=-math.inf)
    passed = np.nonzero(m["x_min"] > line)[0]
    threshold = RECOVERY_FACTOR * f_fe + RECOVERY_SLACK * d
    ok = m["formation_error_mean"][:n] <= threshold
    both_complete = (run["manifest"]["status"] == "complete"
                     and free["manifest"]["status"] == "complete")
    recovery_step = None
    if len(passed) and both_complete:
        # the first step after the tail passed from which the error stays under
        tail_ok = np.flip(np.logical_and.accumulate(np.flip(ok)))
        after = np.nonzero(tail_ok & (m["step"][:n] >= passed[0]))[0]
        recovery_step = int(m["step"][after[0]]) if len(after) else None
    rr, ro = m["contacts_robot_robot"], m["contacts_robot_obstacle"]
    return {
        "reversals_per_robot": float(m["lateral_reversals"][-1]) / ever if ever else 0.0,
        "oscillation_near": float(m["oscillation_near"][near_steps].mean()) if near_steps.any()
        else 0.0,
        "robots_near": int(ever),
        "stagnating_max": int(m["stagnating"].max()),
        "tail_passed_step": int(m["step"][passed[0]]) if len(passed) else None,
        "status": run_status(run),
        "free_status": run_status(free),
        "fe_last": float(m["formation_error_mean"][n - 1]),
        "fe_free_last": float(f_fe[-1]),
        "recovered": bool(ok[-1]) and len(passed) > 0 and both_complete,
        "recovery_step": recovery_step,
        # nan without obstacles (every row nan), without numpy's all-nan warning
        "min_clearance": (float(np.nanmin(m["min_obstacle_clearance"]))
                          if not np.isnan(m["min_obstacle_clearance"]).all() else math.nan),
        "min_robot_distance": float(m["min_robot_distance"].min()),
        "rr_max": int(rr.max()), "ro_max": int(ro.max()),
        "rr_steps": int((rr > 0).sum()), "ro_steps": int((ro > 0).sum()),
        "correction_steps": int((m["engine_corrections"] > 0).sum()),
        "corrections_max": int(m["engine_corrections"].max()),
        "correction_max": float(m["engine_correction_max"].max()),
        # the oscillation measures are noise where this says why ("" where not)
        "oscillation_noise_floor": noise_floor(sc) or "",
        **contact_measures(run),
    }


def convergence_measures(run: dict[str, Any]) -> dict[str, Any]:
    """Vg and formation error at the start and end of a convergence run (Fig. 7)."""
    m = run["metrics"]
    vg, fe = m["Vg"], m["formation_error_mean"]
    return {
        "status": run_status(run),
        "complete": run["manifest"]["status"] == "complete",
        "vg0": float(vg[0]), "vg_end": float(vg[-1]),
        "vg_ratio": float(vg[-1] / vg[0]) if vg[0] else 0.0,
        "mono": bool(np.all(np.diff(vg) <= 1e-9 * vg[0])),
        "fe0": float(fe[0]), "fe_end": float(fe[-1]),
        "fe_ratio": float(fe[-1] / fe[0]) if fe[0] else 0.0,
    }


def run_status(run: dict[str, Any]) -> str:
    """A run's status in words: "complete", or how far it got ("diverged at step 412")."""
    man = run["manifest"]
    return "complete" if man["status"] == "complete" else f"{man['status']} at step {man['steps']}"


def divergence_step(a: dict[str, Any], b: dict[str, Any], tol: float = 1e-9) -> int | None:
    """The first recorded step at which two runs' positions differ by more than tol."""
    n = min(len(a["steps"]), len(b["steps"]))
    for i in range(n):
        if np.max(np.abs(a["positions"][i] - b["positions"][i])) > tol:
            return int(a["steps"][i])
    return None
