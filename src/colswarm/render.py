"""Deprecated: moved to colswarm.viz.render (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
