"""One writer per folder, and the temporary files of atomic writes.

FolderLock holds a run folder (``.colswarm.lock``, flock) for as long as a
run writes into it.  A write goes through a temporary file beside its target,
``.NAME.<host>.<pid>.<random>.tmp`` (host_tag, temp_pattern): a pid means
something only on its own host, so remove_stale_temps removes only the
temporary files of this host's processes that are gone.
"""

from __future__ import annotations

import os
import platform
import re
import socket
import tempfile
from pathlib import Path
from typing import Any, Self

from .errors import OutputError

#: the lock file of a run folder (see FolderLock)
LOCK = ".colswarm.lock"

#: the suffix of atomic_write's temporary files
TEMP_SUFFIX = ".tmp"


def host_tag() -> str:
    """This host's name as it appears in a temporary file's name: a pid only
    means something on its own host (a folder may be shared over the network)."""
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:32] or "host"


def _mkstemp(path: Path, suffix: str = TEMP_SUFFIX) -> tuple[int, str]:
    """A temporary file beside ``path``: ``.NAME.<host>.<pid>.<random>SUFFIX``."""
    return tempfile.mkstemp(prefix=f".{path.name}.{host_tag()}.{os.getpid()}.", suffix=suffix,
                            dir=path.parent)


def temp_pattern(name: str | None, suffix: str = TEMP_SUFFIX,
                 prefix: bool = False) -> re.Pattern[str]:
    """The temporary files of ``name`` (of any name for None; with ``prefix``,
    of any name that starts with ``name``): ``.NAME.<host>.<pid>.<random>SUFFIX``,
    groups host and pid.  mkstemp's random part has no dots, so the temporary
    file of ``NAME.x`` never matches NAME's."""
    head = r"\..+\." if name is None else \
        re.escape(f".{name}") + r".*\." if prefix else re.escape(f".{name}.")
    return re.compile(head + r"([A-Za-z0-9-]+)\.(\d+)\.[a-z0-9_]+" + re.escape(suffix))


def alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user's counts)."""
    if pid <= 0:
        return True  # not a writer's pid; 0 would signal our own process group
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OverflowError, ValueError):
        return False  # no process can have it
    except OSError:  # EPERM: it exists, another user's
        return True
    return True


def remove_stale_temps(folder: Path, names: Any = None, suffix: str = TEMP_SUFFIX,
                       prefix: bool = False) -> list[Path]:
    """Remove the temporary files of the files ``names`` (an iterable of file
    names, or with ``prefix`` of the names that start with one of them; None:
    of any name) in ``folder`` left by processes of this host
    that are gone: a kill -9, a crash or a power cut leaves them, and nothing
    else would.  A live process's file is kept (its pid may be reused by an
    unrelated process: then the file is kept too), and so is every file of
    another form (a user's ``.notes.tmp``).  Returns the files removed."""
    folder = Path(folder)
    patterns = [temp_pattern(None, suffix)] if names is None else \
        [temp_pattern(n, suffix, prefix) for n in names]
    host = host_tag()
    removed: list[Path] = []
    try:
        entries = [e.name for e in os.scandir(folder)]
    except OSError:
        return removed
    for entry in entries:
        m = next((m for m in (p.fullmatch(entry) for p in patterns) if m), None)
        if m and m[1] == host and not alive(int(m[2])):
            try:
                (folder / entry).unlink()
                removed.append(folder / entry)
            except OSError:  # removed by another writer meanwhile, or not ours to remove
                pass
    return removed


def default_mode() -> int:
    """The mode a new file gets from the umask (mkstemp's files are 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


class _FolderMutex:
    """flock on the folder itself, for a ledger's read-modify-write (nothing
    is left in the folder; a file system without flock: no mutual exclusion)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.fd: int | None = None

    def __enter__(self) -> Self:
        import fcntl

        try:
            self.fd = os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY)
            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except OSError:
            pass
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)  # drops the lock
            self.fd = None


class FolderLock:
    """An exclusive lock on a run folder for as long as a run writes into it
    (``fcntl.flock`` on ``DIR/.colswarm.lock``: the kernel drops it when the
    process dies, so a kill -9 leaves no lock held, only the file, which the
    next run takes over).  A second run into a busy folder is refused with
    OutputError naming the process that holds it.  The file is removed on
    release; a process that locked a file just removed notices (the path no
    longer names its file) and tries again."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.fd: int | None = None

    def acquire(self) -> Self:
        import fcntl

        path = self.folder / LOCK
        for _ in range(100):
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
                finally:
                    os.close(fd)
                raise OutputError(f"--out {self.folder}: another colswarm run is writing into it "
                                  f"({holder or 'another process'}); wait for it or choose "
                                  "another folder") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"pid {os.getpid()} on {platform.node()}\n".encode(), 0)
                self.fd = fd
                return self
            os.close(fd)  # its holder removed it as we locked it: lock the new one
        raise OutputError(f"--out {self.folder}: cannot lock {path}")

    def release(self) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.folder / LOCK)  # before unlocking: see acquire
            except FileNotFoundError:
                pass
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> Self:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def writable_folder(folder: Path) -> str | None:
    """Create ``folder`` if needed and try a file in it: None if that works, else why not."""
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.", delete=True):
            pass
    except OSError as e:
        return str(e.strerror or e)
    return None
