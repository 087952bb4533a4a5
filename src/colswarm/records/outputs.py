"""Atomic writes, and outputs beside other people's files.

atomic_write writes a file through a temporary file in the same folder
(colswarm.records.locks), flushed to disk and renamed: an interrupted write
never leaves a truncated file behind.

Outputs beside other people's files (figures, stills, videos) are written
with write_output / place_output: never over a file colswarm did not write.
The folder's ledger ``.colswarm-outputs.json`` keeps the SHA-256 of each file
colswarm wrote there, and a file is replaced only if it is in the ledger with
that content (an edit of one of ours is protected too).  claim_output and
claim_batch take a batch command's output folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .errors import OutputError
from .locks import (
    LOCK,
    FolderLock,
    _FolderMutex,
    _mkstemp,
    default_mode,
    remove_stale_temps,
    writable_folder,
)


def _is_one(value: Any) -> bool:
    """The manifest's marker, exactly the integer 1 (not true, not 1.0)."""
    return type(value) is int and value == 1


def atomic_write(path: Path, write: Any, mode: str = "wb") -> None:
    """Write ``path`` through ``write(fileobj)`` into a temporary file in the same
    folder (``.NAME.<host>.<pid>.<random>.tmp``: see remove_stale), fsync and
    rename it into place."""
    path = Path(path)
    _through_temp(path, write, mode, lambda tmp: os.replace(tmp, path))


def _through_temp(path: Path, write: Any, mode: str, place: Any) -> Any:
    """``write(fileobj)`` into a new temporary file beside ``path``, flushed and
    fsynced, then ``place(tmp)`` (which moves it into place: its result is
    returned); the temporary is removed whatever happens, and a write's error
    that names no file (a full disk) names ``path``."""
    fd, tmp = _mkstemp(path)
    try:
        os.chmod(tmp, default_mode())
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        return place(tmp)
    except OSError as e:
        if e.filename is None and e.errno is not None:
            raise OSError(e.errno, e.strerror, str(path)) from None
        raise
    finally:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass


# ------------------------------------------------------------- outputs ledger
#: The ledger of the files colswarm wrote into a folder of outputs (figures,
#: stills, videos): {"colswarm_outputs": 1, "files": {name: {"sha256", "size"}}}.
#: A command replaces a file only if the ledger has it with the same content
#: (write_output): another program's file, or one of ours that a user edited,
#: is never written over.
OUTPUTS = ".colswarm-outputs.json"


def _digest(path: Path) -> dict[str, Any]:
    import hashlib

    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            h.update(chunk)
            size += len(chunk)
    return {"sha256": h.hexdigest(), "size": size}


def _read_ledger(folder: Path) -> dict[str, Any]:
    """The ledger's files (empty without one); OutputError if the file of its
    name is not a colswarm ledger."""
    path = Path(folder) / OUTPUTS
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as e:
        raise OutputError(f"{path}: not a readable colswarm outputs ledger ({e}); remove it "
                          "or write elsewhere") from None
    files = data.get("files") if isinstance(data, dict) else None
    if not (isinstance(data, dict) and _is_one(data.get("colswarm_outputs"))
            and isinstance(files, dict)):
        raise OutputError(f"{path}: not a colswarm outputs ledger; remove it or write elsewhere")
    return files


def output_problem(path: Path, remedy: str = "move or rename it, or write elsewhere") -> str | None:
    """Why ``path`` may not be written by a colswarm command, or None: it does
    not exist, or it is a file the folder's ledger (OUTPUTS) says colswarm
    wrote, with the same content.  Anything else, another program's file, one
    of ours changed since, a link or a folder, is never written over."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as e:
        return f"{path}: cannot be checked ({e.strerror or e})"
    import stat

    if stat.S_ISLNK(st.st_mode):
        return f"{path}: exists and is a link, which colswarm does not write over; {remedy}"
    if stat.S_ISDIR(st.st_mode):
        return f"{path}: exists and is a folder; {remedy}"
    if path.name == OUTPUTS:
        return f"{path}: is colswarm's ledger of the folder's outputs; {remedy}"
    entry = _read_ledger(path.parent).get(path.name)
    if not isinstance(entry, dict) or not stat.S_ISREG(st.st_mode):
        return f"{path}: exists and colswarm did not write it, so it is not written over; {remedy}"
    same = False
    if entry.get("size") == st.st_size:  # else changed, and no need to read it
        try:
            same = _digest(path) == {"sha256": entry.get("sha256"), "size": entry.get("size")}
        except OSError:
            same = False
    if same:
        return None
    return (f"{path}: exists and was changed since colswarm wrote it, so it is not written "
            f"over; {remedy}")


def _record(folder: Path, name: str, entry: dict[str, Any]) -> None:
    """Add ``name`` with ``entry`` to the folder's ledger (held under _FolderMutex),
    dropping the names whose files are gone."""
    folder = Path(folder)
    files = {k: v for k, v in _read_ledger(folder).items()
             if k != name and os.path.lexists(folder / k)}
    files[name] = entry
    text = json.dumps({"colswarm_outputs": 1, "files": files}, indent=1, sort_keys=True) + "\n"
    atomic_write(folder / OUTPUTS, lambda fh: fh.write(text), "w")


def place_output(tmp: Path, path: Path, remedy: str = "move or rename it, or write elsewhere") -> Path:
    """Move the finished temporary file ``tmp`` (beside ``path``) to ``path`` if
    output_problem allows it (OutputError naming the file if not), and record
    it in the ledger.  A new name is taken with a hard link, which fails if
    another process made the file meanwhile."""
    tmp, path = Path(tmp), Path(path)
    with _FolderMutex(path.parent):
        existed = os.path.lexists(path)  # before the check: a name free now is linked
        problem = output_problem(path, remedy)
        if problem:
            raise OutputError(problem)
        _record(path.parent, path.name, _digest(tmp))  # first: a stray entry harms nothing
        if existed:
            os.replace(tmp, path)
            return path
        try:
            os.link(tmp, path)
        except FileExistsError:
            raise OutputError(output_problem(path, remedy) or f"{path}: appeared meanwhile; "
                              f"{remedy}") from None
        except OSError:  # no hard links here (some network and FAT file systems)
            os.replace(tmp, path)
            return path
        os.unlink(tmp)
    return path


def place_new(tmp: Path, path: Path) -> Path:
    """Move the finished temporary file ``tmp`` to ``path``, or to the first of
    ``STEM-2.SUFFIX``, ``STEM-3.SUFFIX``, ... that does not exist: never over a
    file (a hard link fails on an existing name).  Returns the name taken."""
    tmp, path = Path(tmp), Path(path)
    for i in range(1, 1_000_000):
        name = path if i == 1 else path.with_name(f"{path.stem}-{i}{path.suffix}")
        try:
            os.link(tmp, name)
        except FileExistsError:
            continue
        except OSError:  # no hard links here: a rename onto a name that is free
            if os.path.lexists(name):
                continue
            os.replace(tmp, name)
            return name
        os.unlink(tmp)
        return name
    raise OutputError(f"{path}: no free name like it in its folder")


def write_output(path: Path, write: Any, mode: str = "wb", new_name: bool = False,
                 remedy: str = "move or rename it, or write elsewhere") -> Path:
    """Write an output file (a figure, a still, a screenshot) through
    ``write(fileobj)`` as atomic_write does, but never over a file colswarm
    did not write (place_output: OutputError naming it; with ``new_name``
    under the first free name like it, place_new).  First removes the
    temporary files of ``path`` that dead processes left (remove_stale_temps).
    Returns the path written."""
    path = Path(path)
    remove_stale_temps(path.parent, [path.name, OUTPUTS])
    return _through_temp(path, write, mode, lambda tmp: place_new(Path(tmp), path) if new_name
                         else place_output(Path(tmp), path, remedy))

OUTPUT_MARK = ".colswarm-output"


def claim_output(out: Path, kind: str) -> FolderLock:
    """Take ``out`` for a batch command (``kind``: sweep, table2, reproduce): refuse
    a file, or a non-empty folder not marked as that command's (another
    program's files are never overwritten); create it, lock it (FolderLock: a
    second command into a busy folder is refused naming the other process) and
    mark it.  The caller releases the returned lock."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(f.name != LOCK for f in out.iterdir()):
        try:
            owner = json.loads((out / OUTPUT_MARK).read_text()).get("colswarm_output")
        except (OSError, ValueError, AttributeError):
            owner = None
        if owner != kind:
            raise OutputError(f"--out {out}: folder is not empty and holds no colswarm {kind} "
                              "output; choose another folder")
    problem = writable_folder(out)
    if problem:
        raise OutputError(f"--out {out}: cannot be written ({problem})")
    lock = FolderLock(out).acquire()
    try:
        text = json.dumps({"colswarm_output": kind}) + "\n"
        atomic_write(out / OUTPUT_MARK, lambda fh: fh.write(text), "w")
    except BaseException:
        lock.release()
        raise
    return lock


def claim_batch(stack: Any, out: Path, kind: str, folders: tuple[str, ...] = ()) -> None:
    """claim_output(``out``, ``kind``) for a batch command, released when ``stack``
    (a contextlib.ExitStack) closes, with the sub-folders ``folders`` made in it;
    any failure is an OutputError naming --out (one line)."""
    out = Path(out)
    try:
        stack.callback(claim_output(out, kind).release)
        for name in folders:
            (out / name).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        if isinstance(e, OutputError):
            raise
        raise OutputError(f"--out {out}: cannot be written ({e.strerror or e})") from None
