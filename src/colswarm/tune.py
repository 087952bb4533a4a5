"""Deprecated: moved to colswarm.experiments.tune (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
