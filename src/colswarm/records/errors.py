"""The errors of run folders and output paths."""

from __future__ import annotations


class OutputError(OSError):
    """An output path that cannot be written."""


class RunFolderError(ValueError):
    """A folder that is not a (complete) colswarm run; the message says why.

    Raised by ``load_run`` (and ``read_run``) for a missing folder, one with
    no manifest.json, a run still going or killed before it wrote its
    records, or truncated or damaged files.

    Examples
    --------
    >>> import tempfile
    >>> from colswarm import RunFolderError, load_run
    >>> try:
    ...     load_run(tempfile.mkdtemp())
    ... except RunFolderError as e:
    ...     print(str(e).split(": ", 1)[1])
    not a colswarm run folder (no manifest.json)
    """
