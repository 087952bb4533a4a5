"""Deprecated: moved to colswarm.experiments.table2 (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
