"""Old import paths of modules that moved in 0.2 (kept for one release)."""

import importlib
import sys
import warnings

#: old module name -> its new home
MOVED = {"formation": "scene.formation", "shapes": "scene.shapes", "render": "viz.render",
         "viewer": "viz.viewer", "plots": "viz.plots", "parallel": "experiments.parallel",
         "reproduce": "experiments.reproduce", "table2": "experiments.table2",
         "sweep": "experiments.sweep", "compare": "experiments.compare",
         "tune": "experiments.tune"}


def alias(old: str) -> None:
    """Make ``colswarm.<old>`` the module at its new path (the same module object,
    so attributes set on one are seen on the other), with a DeprecationWarning."""
    leaf = old.rsplit(".", 1)[-1]
    new = f"colswarm.{MOVED[leaf]}"
    warnings.warn(f"{old} moved to {new}; the old name goes in the next release",
                  DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
