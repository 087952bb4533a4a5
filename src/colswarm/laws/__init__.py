"""The paper's laws as pure numpy functions (no engine): network weights and potentials."""

from . import potentials, weights

__all__ = ["potentials", "weights"]
