"""Deprecated: moved to colswarm.scene.formation (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
