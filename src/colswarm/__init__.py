"""colswarm: robot swarms in column formation avoiding obstacles.

The control laws of Shibahara, Wakasa and Sawada, "Network weight and
time-varying potential function for obstacle avoidance of swarm robots in
column formation", SICE JCMSI 15(1), 2022, on a pymunk world.

    >>> from colswarm import load_scenario, Simulation
    >>> sc = load_scenario("scenarios/trajectory.toml").resized(5, 5)
    >>> result = Simulation(sc, pattern="e").run(steps=10)
    >>> result.status, result.positions.shape[1:], len(result.metrics)
    ('complete', (25, 2), 11)

or step by step (``sim.step()``, ``sim.steps(K)``, ``sim.state``, ``sim.set``,
``sim.result()``; see colswarm.simulate).  Every name below has a numpydoc
docstring with the shapes and units of its arrays and a checked example
(``help(colswarm.Simulation.run)``); lengths are in world units (the
formation spacing d in the paper's scenarios), time in steps k, angles in
radians.
"""

from typing import TYPE_CHECKING

__all__ = ["PATTERNS", "Diverged", "RunFolderError", "RunResult", "Scenario", "ScenarioError",
           "Simulation", "State", "Table", "load_run", "load_scenario", "write_run"]

# where each name lives: imported on first use (``import colswarm.kernels`` in a
# process that compiles the kernels need not load the simulator, pymunk, scipy)
_HOME = {"Scenario": "config", "ScenarioError": "config", "load_scenario": "config",
         "PATTERNS": "patterns", "RunFolderError": "records", "load_run": "records",
         "write_run": "records", "Diverged": "simulate", "RunResult": "simulate",
         "Simulation": "simulate", "State": "simulate", "Table": "tables"}

if TYPE_CHECKING:
    from .config import Scenario, ScenarioError, load_scenario
    from .patterns import PATTERNS
    from .records import RunFolderError, load_run, write_run
    from .simulate import Diverged, RunResult, Simulation, State
    from .tables import Table


if not TYPE_CHECKING:  # (type checkers see the imports above, and no catch-all)
    def __getattr__(name: str) -> object:
        import importlib

        if name in _HOME:
            value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
            globals()[name] = value
            return value
        try:  # a submodule, as ``import colswarm; colswarm.simulate`` always gave
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) - {"TYPE_CHECKING"} | set(__all__))
