"""The content key of a run: what decides its records, hashed.

A finished run is reused (colswarm.records.lifecycle.reusable), and a
checkpoint resumed, only where the key its folder records is the key of the
inputs asked for.
"""

from __future__ import annotations

import functools
import json
from importlib import metadata
from typing import Any

from ..laws.weights import DEFAULT_RHO_READING
from ..simulate import RunResult

#: Bumped whenever a change of the code changes the numbers a run writes (a law,
#: the summation order, a metric): it is part of every run's content key, so a
#: result made by code that computed differently is never reused.
NUMERICS_VERSION = 3  # 3: (17) summed in the cell sweep (kernels.repulsion_sweep), 2026-12-20


def run_key(scenario: Any, steps: int | None = None, record_every: int | None = None,
            stability_every: int | None = None, stability_scope: str = "all") -> str:
    """The content key of a run: a SHA-256 of everything that decides its records
    (the resolved scenario with the steps and recording actually used, the
    stability stride, colswarm's version and NUMERICS_VERSION); not of its name,
    its description or how often it checkpoints."""
    import hashlib

    data = scenario.to_dict()
    data.pop("name", None)
    data.pop("description", None)
    control = dict(data["control"])
    if control.get("rho_reading") == DEFAULT_RHO_READING:
        # added later with today's reading as the default: the runs made before
        # it keep their keys (and stay reusable)
        control.pop("rho_reading")
    data["control"] = control
    run = dict(data["run"])
    run.pop("checkpoint_every", None)
    if steps is not None:
        run["steps"] = steps
    if record_every is not None:
        run["record_every"] = record_every
    data["run"] = run
    payload = {"scenario": data, "stability_every": stability_every or None,
               "numerics": NUMERICS_VERSION, "colswarm": _own_version()}
    if stability_every and stability_scope != "all":
        # only the maximum's steps analysed (Simulation.run): other records; "all"
        # stays out of the payload, so that the keys made before it stay the same
        payload["stability_scope"] = stability_scope
    graph = formation_hash(scenario)
    if graph is not None:
        # the formation file's content, not only its path, decides the records
        payload["formation_graph"] = graph
    laws = law_hashes(scenario)
    if laws:
        # a user law's file and function, not only its name, decide the records
        payload["user_laws"] = laws
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def formation_hash(scenario: Any) -> str | None:
    """A SHA-256 of the formation graph (reference positions and links) of a
    scenario of shape "file", None for the built-in shapes (their fields say it
    all).  Part of the content key, the manifest and the checkpoint: a changed
    formation file is told from the one the run used."""
    import hashlib

    if scenario.formation.shape != "file":
        return None
    g = scenario.graph
    return hashlib.sha256(g.reference.tobytes() + b"|" + g.links.tobytes()).hexdigest()


def law_hashes(scenario: Any) -> dict[str, dict[str, str]]:
    """The SHA-256 of each user law's file and of its function's source, by
    role ("weight", "potential"; colswarm.laws.user), {} where both laws are
    built in.  Part of the content key, the manifest and the checkpoint: a
    changed law file is told from the one the run used."""
    laws = scenario.laws()
    if not laws.user:
        return {}
    return {role: {"file_sha256": rec["file_sha256"], "source_sha256": rec["source_sha256"]}
            for role, rec in scenario.user_laws().items()}


def result_key(result: RunResult) -> str:
    return run_key(result.scenario, result.steps_requested, result.record_every,
                   result.stability_every, result.stability_scope)


@functools.cache
def _own_version() -> str:
    try:
        return metadata.version("colswarm")
    except metadata.PackageNotFoundError:
        return "unknown"
