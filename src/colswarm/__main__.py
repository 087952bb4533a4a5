"""``python -m colswarm``: the same as the ``colswarm`` command."""

from .cli import entry

entry()
