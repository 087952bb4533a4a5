"""Deprecated: moved to colswarm.experiments.parallel (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
