"""Deprecated: moved to colswarm.scene.shapes (this name goes in the next release)."""

from ._moved import alias

alias(__name__)
