"""Run folders: trajectory.npz, metrics.csv and manifest.json.

    stability.csv    (with --stability) step, spectral_radius, max_real, symmetric,
                     iterations of A[k] (colswarm.stability)
    trajectory.npz   positions (frames, N, 2) float64, steps (frames,) int64:
                     the step index k of each frame; obstacles (frames, c, 2)
                     float64, the obstacles' centres at each frame, only when
                     some obstacle moves (obstacles.N.velocity)
    metrics.csv      one row per step k = 0..K, columns of colswarm.metrics.COLUMNS
    formation.npz    (shape "file" only) the formation the run used: ``offsets``
                     (N, 2) from (head_x, center_y) and ``edges`` (H, 2), an NPZ
                     formation file; read back instead of the scenario's path
                     (which may have moved or changed since)
    manifest.json    the full resolved scenario, the laws, the contact mode,
                     status (complete / diverged / interrupted) and message,
                     package versions, git revision, and under "timing" the
                     wall time, steps/s and the split per part (the only
                     fields that differ between two runs of the same scenario)

Each file is written to a temporary file in the same folder,
``.NAME.<host>.<pid>.<random>.tmp``, flushed to disk and renamed, so an
interrupted write never leaves a truncated file behind; the next run into the
folder removes the temporary files whose process is gone (remove_stale), and
no other file: a run writes and removes only its own files (RUN_FILES), never
the user's others in its folder.  A run that fails (a full disk) leaves its
manifest saying "failed" with the reason (mark_failed).

Outputs beside other people's files (figures, stills, videos) are written
with write_output / place_output: never over a file colswarm did not write.
The folder's ledger ``.colswarm-outputs.json`` keeps the SHA-256 of each file
colswarm wrote there, and a file is replaced only if it is in the ledger with
that content (an edit of one of ours is protected too).
"""

from __future__ import annotations

import csv
import functools
import io
import json
import os
import platform
import re
import socket
import subprocess
import tempfile
import zipfile
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any, Self

import numpy as np

from ..laws.weights import DEFAULT_RHO_READING
from ..metrics import COLUMNS, INT_COLUMNS
from ..simulate import RunResult
from ..world import check_engine_state

RESULT_FILES = ("trajectory.npz", "metrics.csv", "stability.csv", "formation.npz")
#: the formation a run of shape "file" used, beside its trajectory
FORMATION_FILE = "formation.npz"
CHECKPOINT = "checkpoint.npz"
#: the lock file of a run folder (see FolderLock)
LOCK = ".colswarm.lock"
#: seconds of wall time between checkpoints when run.checkpoint_every = 0
CHECKPOINT_SECONDS = 60.0


#: Bumped whenever a change of the code changes the numbers a run writes (a law,
#: the summation order, a metric): it is part of every run's content key, so a
#: result made by code that computed differently is never reused.
NUMERICS_VERSION = 2


def run_key(scenario: Any, steps: int | None = None, record_every: int | None = None,
            stability_every: int | None = None, stability_scope: str = "all") -> str:
    """The content key of a run: a SHA-256 of everything that decides its records
    (the resolved scenario with the steps and recording actually used, the
    stability stride, colswarm's version and NUMERICS_VERSION); not of its name,
    its description or how often it checkpoints."""
    import hashlib

    data = scenario.to_dict()
    data.pop("name", None)
    data.pop("description", None)
    control = dict(data["control"])
    if control.get("rho_reading") == DEFAULT_RHO_READING:
        # added later with today's reading as the default: the runs made before
        # it keep their keys (and stay reusable)
        control.pop("rho_reading")
    data["control"] = control
    run = dict(data["run"])
    run.pop("checkpoint_every", None)
    if steps is not None:
        run["steps"] = steps
    if record_every is not None:
        run["record_every"] = record_every
    data["run"] = run
    payload = {"scenario": data, "stability_every": stability_every or None,
               "numerics": NUMERICS_VERSION, "colswarm": _own_version()}
    if stability_every and stability_scope != "all":
        # only the maximum's steps analysed (Simulation.run): other records; "all"
        # stays out of the payload, so that the keys made before it stay the same
        payload["stability_scope"] = stability_scope
    graph = formation_hash(scenario)
    if graph is not None:
        # the formation file's content, not only its path, decides the records
        payload["formation_graph"] = graph
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def formation_hash(scenario: Any) -> str | None:
    """A SHA-256 of the formation graph (reference positions and links) of a
    scenario of shape "file", None for the built-in shapes (their fields say it
    all).  Part of the content key, the manifest and the checkpoint: a changed
    formation file is told from the one the run used."""
    import hashlib

    if scenario.formation.shape != "file":
        return None
    g = scenario.graph
    return hashlib.sha256(g.reference.tobytes() + b"|" + g.links.tobytes()).hexdigest()


def result_key(result: RunResult) -> str:
    return run_key(result.scenario, result.steps_requested, result.record_every,
                   result.stability_every, result.stability_scope)


@functools.cache
def _own_version() -> str:
    try:
        return metadata.version("colswarm")
    except metadata.PackageNotFoundError:
        return "unknown"


def reusable(folder: Path, key: str) -> tuple[bool, str]:
    """Whether ``folder`` holds an ended run (complete or diverged) made from the
    inputs whose content key is ``key``; and, in words, why (not)."""
    folder = Path(folder)
    try:
        man = read_manifest(folder)
    except RunFolderError as e:
        return False, f"its manifest is not a readable colswarm run's ({e})"
    if man is None:
        return False, "no run there yet"
    status = man.get("status")
    if status not in ("complete", "diverged"):
        return False, f"its run did not end (status {status!r})"
    old = man.get("run_key")
    if old != key:
        return False, ("it was made from other inputs (content key "
                       f"{str(old)[:12]} != {key[:12]})" if old else
                       "it records no content key (made by an older colswarm)")
    for name in ("trajectory.npz", "metrics.csv"):
        if not (folder / name).is_file():
            return False, f"its {name} is missing"
    return True, f"same inputs (content key {key[:12]}), status {status}"


class OutputError(OSError):
    """An output path that cannot be written."""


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


def _is_one(value: Any) -> bool:
    """The manifest's marker, exactly the integer 1 (not true, not 1.0)."""
    return type(value) is int and value == 1


def check_resume_state(sc: Any, state: dict[str, np.ndarray], path: Path) -> None:
    """Refuse a checkpoint whose arrays do not fit its own scenario (a damaged or
    edited file): the compiled kernels would otherwise read past them."""
    from ..metrics import COLUMNS as METRIC_COLUMNS
    from ..simulate import PARTS

    n, steps = sc.n_robots, sc.run.steps

    def bad(what: str) -> RunFolderError:
        return RunFolderError(f"{path}: {what}; it does not fit its scenario ({n} robots, "
                              f"{steps} steps) and cannot be resumed")

    try:
        k = int(state["k"])
    except (TypeError, ValueError):
        raise bad("step k is not an integer") from None
    if not 0 <= k <= steps:
        raise bad(f"step k = {k} is outside 0..{steps}")
    shapes = {"p": (n, 2), "rows": (k, len(METRIC_COLUMNS)), "part_times": (k, len(PARTS)),
              "step_wall": (k,)}
    if "prev_u" in state:
        shapes["prev_u"] = (n, 2)
    if "metrics/prev_p" in state:
        shapes["metrics/prev_p"] = (n, 2)
    for key, shape in shapes.items():
        arr = state.get(key)
        if arr is None or arr.shape != shape or arr.dtype.kind not in "fi":
            got = "missing" if arr is None else f"{arr.dtype} {arr.shape}"
            raise bad(f"{key} is {got}, not {shape}")
    if not np.all(np.isfinite(state["p"])):
        raise bad("positions p are not finite")
    rec, frames = state.get("recorded"), state.get("frames")
    if rec is None or frames is None or rec.ndim != 1 or frames.shape != (len(rec), n, 2) \
            or (len(rec) and (rec.min() < 0 or rec.max() > k)):
        raise bad("recorded frames and their steps do not match")
    for key in ("contacts_rr", "contacts_ro"):
        arr = state.get(key)
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or (arr.size and (
                arr.min() < 0 or arr.max() >= n + len(sc.obstacles))):
            raise bad(f"{key} is not a list of index pairs")
    st = state.get("stab_rows")
    if st is None or st.ndim != 2 or st.shape[1] != 5:
        raise bad("stab_rows is not (analysed steps, 5)")
    for key in ("metrics/lat_sign", "metrics/ever_near", "metrics/stall", "metrics/prev_dp"):
        arr = state.get(key)
        if arr is not None and (arr.ndim < 1 or arr.shape[0] != n):
            raise bad(f"{key} has shape {arr.shape}, not {n} robots")
    # the engine's contact state (World.engine_state); a resolve run needs it
    engine = {key[len("engine/"):]: v for key, v in state.items() if key.startswith("engine/")}
    if engine or (sc.run.contacts == "resolve" and k > 0):
        try:
            check_engine_state(engine, n, len(sc.obstacles), sc.run.contacts, where=str(path))
        except ValueError as e:
            raise RunFolderError(f"{e}; it cannot be resumed") from None


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The folder's manifest.json if it is a colswarm run's (``"colswarm_run": 1``);
    None if there is none; RunFolderError if it is unreadable or someone else's."""
    path = Path(folder) / "manifest.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as e:
        raise RunFolderError(f"{path}: cannot be read ({e})") from None
    try:
        man = json.loads(text)
    except ValueError:
        raise RunFolderError(f"{path}: not valid JSON (truncated or not a colswarm "
                             "manifest)") from None
    if not isinstance(man, dict) or not _is_one(man.get("colswarm_run")):
        raise RunFolderError(f"{path}: not a colswarm run's manifest (no \"colswarm_run\": 1)")
    return man


def _own_entry(name: str) -> bool:
    """Whether ``name`` in a run folder is colswarm's own bookkeeping: its lock,
    its outputs ledger, or the temporary file of a write of a run's file
    (another run's, or one cut short by a kill)."""
    return name in (LOCK, OUTPUTS) or bool(_RUN_TEMP.fullmatch(name) or _LEGACY_TEMP.fullmatch(name))


def prepare_out_dir(out: Path, clean: bool = True) -> Path:
    """Create the run folder (or reuse one that holds a previous colswarm run).
    Refuse a file, or a non-empty folder whose manifest does not say it is a
    colswarm run (another program's folder is never overwritten), with
    OutputError.  A run folder's other files (a user's notes) are left alone:
    a run writes and removes only its own files (RUN_FILES and their
    temporary files)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(not _own_entry(f.name) for f in out.iterdir()):
        try:
            ours = read_manifest(out) is not None
        except RunFolderError:
            ours = False
        if not ours:
            raise OutputError(f"--out {out}: folder is not empty and holds no colswarm run; "
                              "choose another folder")
    problem = writable_folder(out)
    if problem:
        raise OutputError(f"--out {out}: cannot be written ({problem})")
    if clean:
        remove_stale(out)
    return out


#: the files a run writes into its folder (and only these, with their temporaries)
RUN_FILES = ("manifest.json", *RESULT_FILES, CHECKPOINT)
_RUN_TEMP = re.compile("|".join(temp_pattern(n).pattern for n in RUN_FILES))
# the temporary files of colswarm before 0.x named them .NAME.<random>.tmp
_LEGACY_TEMP = re.compile("|".join(re.escape(f".{n}.") + r"[a-z0-9_]{8}\.tmp" for n in RUN_FILES))


def remove_stale(out: Path) -> list[Path]:
    """Remove the temporary files of the writes into a run folder (or a batch's
    folder) that a kill -9 cut short: atomic_write's, of any name, whose
    process on this host is gone (remove_stale_temps: a live process's
    temporary files are kept, and so is any file not of that form, such as
    a user's ``.notes.tmp``), and those of the run's files (RUN_FILES) that
    older colswarm versions named ``.NAME.<random>.tmp``, with no pid (only
    call this holding the folder's lock)."""
    out = Path(out)
    removed = remove_stale_temps(out)
    try:
        legacy = [e.name for e in os.scandir(out) if _LEGACY_TEMP.fullmatch(e.name)]
    except OSError:
        legacy = []
    for name in legacy:
        try:
            (out / name).unlink()
            removed.append(out / name)
        except OSError:
            pass
    return removed


def clear_run(folder: Path) -> None:
    """Empty a run folder that a batch command (sweep, tune) is about to run
    again: the temporary files of writes a kill cut short, then the manifest
    (so that a folder caught half-way is never taken for a finished run), then
    the result files and the checkpoint.  Left behind, a killed write's
    temporary file made the next write refuse the folder as "not a colswarm
    run".  Call it only holding the batch's lock."""
    folder = Path(folder)
    remove_stale(folder)
    for name in RUN_FILES:
        (folder / name).unlink(missing_ok=True)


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


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    # every package whose version can change the numbers a run writes (numpy,
    # scipy's eigensolvers and KD-tree, numba and its llvmlite compiling the
    # kernels, pymunk's engine), and those that write the files (tqdm, for
    # completeness; matplotlib, pygame-ce and imageio-ffmpeg draw figures and
    # videos from the records, which they do not change)
    for pkg in ("colswarm", "numpy", "scipy", "numba", "llvmlite", "pymunk", "tqdm",
                "matplotlib", "pygame-ce", "imageio-ffmpeg"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _cpu_model() -> str:
    """The processor's model name (from /proc/cpuinfo where there is one)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine() -> dict[str, str]:
    """What the numbers of a run can depend on besides the versions: the CPU and
    the target numba compiles the kernels for (its CPU name; NUMBA_CPU_NAME
    overrides the host's).  Iterative solvers (the stability analysis) and
    BLAS kernels may differ in their last bits between CPUs; the README says
    which outputs are bitwise the same on every CPU."""
    out = {"cpu": _cpu_model(), "arch": platform.machine(), "system": platform.system()}
    try:
        import llvmlite.binding as ll
        from numba.core import config as nconfig

        out["numba_target"] = str(getattr(nconfig, "CPU_NAME", None) or ll.get_host_cpu_name())
    except Exception:  # noqa: BLE001 - a record, never a reason to fail a run
        out["numba_target"] = "unknown"
    return out


def git_revision() -> str | None:
    """The git revision of the colswarm source, with '-dirty' if it has changes."""
    here = Path(__file__).resolve().parents[1]  # the colswarm package
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=False)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "."],
                               capture_output=True, text=True, timeout=5, check=False)
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def manifest(result: RunResult) -> dict[str, Any]:
    sc = result.scenario
    laws = result.laws
    max_rho = None
    if result.stability is not None and len(result.stability):
        from ..stability import S_RHO

        max_rho = float(result.stability[:, S_RHO].max())
    return {
        "colswarm_run": 1,
        "status": result.status,
        "message": result.message,
        "scenario": sc.to_dict(),
        "pattern": laws.pattern,
        "pattern_label": laws.label,
        "laws": {"weight": laws.weight, "potential": laws.potential,
                 "description": laws.description},
        "contacts": result.contacts_mode,
        "run_key": result_key(result),
        "stability_every": result.stability_every,
        "record_every": result.record_every,
        "n_robots": sc.n_robots,
        # shape "file": the graph the run used (its formation.npz; read_run checks it)
        **({"formation_graph": formation_hash(sc)} if sc.formation.shape == "file" else {}),
        "steps": result.steps_done,
        "steps_requested": result.steps_requested if result.steps_requested >= 0 else sc.run.steps,
        "frames": len(result.frame_steps),
        "stability": None if result.stability is None else {
            "analysed_steps": len(result.stability) if result.stability_scope == "all" else
            len(range(0, result.steps_done + 1, result.stability_every or 1)),
            "max_spectral_radius": max_rho,
            # rows only where a step could hold the maximum (Simulation.run)
            **({"scope": result.stability_scope, "solved_steps": len(result.stability)}
               if result.stability_scope != "all" else {}),
        },
        "metrics_columns": list(COLUMNS),
        # parameters changed between steps (Simulation.set), only when some were
        **({"changes": result.changes} if result.changes else {}),
        "versions": versions(),
        "machine": machine(),
        "git_revision": git_revision(),
        "timing": {
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "wall_time_s": round(result.wall_time, 4),
            "steps_per_s": round(result.steps_per_second, 3),
            "split_s": {k: round(v, 4) for k, v in result.timings.items()},
            "host": platform.node(),
        },
    }


def metrics_csv(result: RunResult) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    ints = [c in INT_COLUMNS for c in COLUMNS]
    for row in result.metrics:
        w.writerow([str(int(v)) if is_int else repr(float(v)) for v, is_int in zip(row, ints)])
    return buf.getvalue()


def stability_csv(result: RunResult) -> str:
    from ..stability import STABILITY_COLUMNS

    assert result.stability is not None
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(STABILITY_COLUMNS)
    for k, rho, lr, sym, it in result.stability:
        w.writerow([int(k), repr(float(rho)), repr(float(lr)), int(sym), int(it)])
    return buf.getvalue()


def write_run(result: RunResult, out: Path) -> Path:
    """Write a RunResult as a run folder (trajectory.npz, metrics.csv, manifest.json).

    With stability records also stability.csv.

    Each file is written atomically, the manifest last, so a folder whose
    manifest says "complete" holds the others.  A manifest "running" is
    written first, so that a write cut short by a kill leaves a folder that
    is still known as a run folder (and is run again) instead of an unknown
    one.  ``load_run`` reads it back.

    Parameters
    ----------
    result : RunResult
        From ``Simulation.run``, ``Simulation.result`` or ``load_run``.
    out : path
        The folder: created, or one that holds a previous colswarm run
        (overwritten).

    Returns
    -------
    Path
        ``out``.  ``trajectory.npz`` holds ``positions`` (frames, N, 2)
        float64 in d and ``steps`` (frames,) int64; ``metrics.csv`` one row
        per step k = 0..steps_done.

    Raises
    ------
    colswarm.records.OutputError
        If ``out`` is a file, cannot be written, or is a non-empty folder
        holding no colswarm run (another program's folder is never
        overwritten).

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from colswarm import Simulation, load_scenario, write_run
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)   # record_every = 2
    >>> r = Simulation(sc).run(steps=4)
    >>> folder = write_run(r, tempfile.mkdtemp() + "/run")
    >>> sorted(os.listdir(folder))
    ['manifest.json', 'metrics.csv', 'trajectory.npz']
    >>> with np.load(folder / "trajectory.npz") as z:
    ...     z["positions"].shape, z["steps"].tolist()
    ((3, 9, 2), [0, 2, 4])
    >>> len(open(folder / "metrics.csv").readlines())   # a header and k = 0..4
    6
    """
    out = prepare_out_dir(out)
    start_run(out, result.scenario, result.laws, result.contacts_mode, resuming=True)

    def npz(fh: Any) -> None:
        arrays = [("positions", result.positions), ("steps", result.frame_steps)]
        if result.scenario.moving:
            arrays.append(("obstacles", result.obstacle_positions))
        _write_npz(fh, arrays)

    atomic_write(out / "trajectory.npz", npz)
    graph = result.scenario.graph if result.scenario.formation.shape == "file" else None
    if graph is not None:
        off = getattr(graph, "file_offsets", None)  # formation.Graph of from_file
        if off is None:  # not read from a file: the offsets from (head_x, center_y)
            f = result.scenario.formation
            off = graph.reference - np.array([f.head_x, f.center_y])
        atomic_write(out / FORMATION_FILE,
                     lambda fh: _write_npz(fh, [("offsets", off), ("edges", graph.links)]))
    else:
        (out / FORMATION_FILE).unlink(missing_ok=True)
    atomic_write(out / "metrics.csv", lambda fh: fh.write(metrics_csv(result)), "w")
    if result.stability is not None:
        atomic_write(out / "stability.csv", lambda fh: fh.write(stability_csv(result)), "w")
    if result.stability is None:
        (out / "stability.csv").unlink(missing_ok=True)
    text = json.dumps(manifest(result), indent=2, sort_keys=False) + "\n"
    atomic_write(out / "manifest.json", lambda fh: fh.write(text), "w")
    if result.status == "complete":
        (out / CHECKPOINT).unlink(missing_ok=True)  # nothing left to resume
    return out


def _write_npz(fh: Any, arrays: list[tuple[str, Any]]) -> None:
    """Like np.savez, but with fixed zip timestamps so that two runs of the
    same scenario give byte-identical files."""
    with zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in arrays:
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)


def start_run(out: Path, sc: Any, laws: Any, contacts: str, resuming: bool = False) -> None:
    """Mark the folder as holding a run in progress: a manifest with status
    "running" (a killed run leaves it so), and no result files of an earlier
    run that could be taken for this one's.  The manifest is written first: a
    write that fails (a full disk) leaves the earlier run whole, its manifest
    and its files."""
    man = {"colswarm_run": 1, "status": "running",
           "message": "in progress, or killed (if the folder holds a checkpoint.npz, "
                      "`colswarm run --resume` continues from it)", "scenario": sc.to_dict(), "pattern": laws.pattern,
           "pattern_label": laws.label, "contacts": contacts}
    text = json.dumps(man, indent=2) + "\n"
    atomic_write(out / "manifest.json", lambda fh: fh.write(text), "w")
    if not resuming:
        for name in RESULT_FILES + (CHECKPOINT,):
            (out / name).unlink(missing_ok=True)


def mark_failed(out: Path, message: str, status: str = "failed") -> bool:
    """Rewrite a run folder's "running" manifest as ``status`` ("failed",
    "interrupted") with ``message`` (a run that stopped on an error is never
    left looking as if it ran on).  Where the new manifest cannot be written
    (the full disk that stopped the run), the old one is overwritten in place,
    in the blocks it already has (the message shortened to fit); where that
    fails too, stderr says that the manifest still says "running", and why.
    Returns whether the manifest says ``status`` now (False also for a
    manifest that did not say "running")."""
    import sys

    path = Path(out) / "manifest.json"
    try:
        man = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(man, dict) or man.get("status") != "running":
        return False
    man["status"] = status
    hint = (" (its last checkpoint is kept: `colswarm run --resume` continues from it)"
            if (Path(out) / CHECKPOINT).is_file() else "")
    man["message"] = message + hint
    text = json.dumps(man, indent=2) + "\n"
    try:
        atomic_write(path, lambda fh: fh.write(text), "w")
        return True
    except OSError as e:
        first = e
    try:
        _overwrite_in_place(path, man)
        return True
    except OSError:
        pass
    why = first.strerror or str(first)
    print(f"colswarm: warning: {path} still says \"running\": the run {status} ({message}), "
          f"but that could not be recorded ({why})", file=sys.stderr)
    return False


def _overwrite_in_place(path: Path, man: dict[str, Any]) -> None:
    """Write the manifest ``man`` over the file ``path`` in place, padded with
    blanks to its size (valid JSON): no new block is needed, as on a full
    disk.  The message is shortened if the text would not fit."""
    size = path.stat().st_size
    # the folder goes without saying (the file is in it); then the middle goes
    msg = str(man.get("message", "")).replace(f"{path.parent}{os.sep}", "")
    man["message"] = msg
    while True:
        data = (json.dumps(man, indent=2)).encode()
        if len(data) + 1 <= size or not msg:
            break
        keep = max(len(msg) - (len(data) + 1 - size) - 3, 0)
        msg = msg[: (keep + 1) // 2] + msg[len(msg) - keep // 2:] if keep else ""
        man["message"] = msg[: (keep + 1) // 2] + "..." + msg[(keep + 1) // 2:] if msg else ""
    if len(data) + 1 > size:
        raise OSError(f"{path}: the new manifest does not fit in the old one's size")
    data = data + b" " * (size - len(data) - 1) + b"\n"
    fd = os.open(path, os.O_WRONLY)
    try:
        os.pwrite(fd, data, 0)
        os.fsync(fd)
    finally:
        os.close(fd)


def write_checkpoint(out: Path, state: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """The full state of a run at the top of a step, atomically."""
    arrays: dict[str, Any] = dict(state)
    arrays["meta"] = np.array(json.dumps(meta))

    def write(fh: Any) -> None:
        np.savez(fh, **arrays)

    atomic_write(Path(out) / CHECKPOINT, write)


def load_checkpoint(folder: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise RunFolderError(f"{folder}: no {CHECKPOINT} (nothing to resume: the run finished, "
                             "or was stopped before its first checkpoint)")
    try:
        with np.load(path, allow_pickle=False) as z:
            state = {k: z[k] for k in z.files}
        meta = json.loads(str(state.pop("meta")))
        if not isinstance(meta, dict) or not {"scenario", "contacts", "stability_every"} <= set(meta):
            raise KeyError("meta")
        for key in ("k", "p", "rows"):
            if key not in state:
                raise KeyError(key)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise RunFolderError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e}); "
                             "it cannot be resumed") from None
    return meta, state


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


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader)
            data = np.array([[float(x) for x in row] for row in reader])
    except StopIteration:
        raise RunFolderError(f"{path}: empty (truncated?)") from None
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise RunFolderError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    try:
        data = data.reshape(-1, len(header))
    except ValueError:
        raise RunFolderError(f"{path}: rows do not match its header (truncated?)") from None
    return {h: data[:, i] for i, h in enumerate(header)}


def read_run(folder: Path) -> dict[str, Any]:
    """Read a run folder as plain data: {'manifest', 'positions', 'steps',
    'metrics' (dict of columns)[, 'stability' (dict of columns)]}.  A folder
    whose run is still going or was killed before its records were written, or
    whose files are truncated, raises RunFolderError saying which.
    ``load_run`` gives the same as a RunResult."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunFolderError(f"{folder}: no such run folder")
    man = read_manifest(folder)
    if man is None:
        raise RunFolderError(f"{folder}: not a colswarm run folder (no manifest.json)")
    status = man.get("status")
    missing = [n for n in ("trajectory.npz", "metrics.csv") if not (folder / n).is_file()]
    if missing:
        why = {"running": "its run is still running, or was killed before it wrote its records",
               "failed": f"its run failed ({man.get('message', '')})"}.get(
            str(status), f"its manifest says {status!r}")
        hint = "; `colswarm run --resume` continues it" if (folder / CHECKPOINT).is_file() else ""
        raise RunFolderError(f"{folder}: {' and '.join(missing)} missing: {why}{hint}")
    try:
        with np.load(folder / "trajectory.npz", allow_pickle=False) as z:
            positions, steps = z["positions"], z["steps"]
            obstacles = z["obstacles"] if "obstacles" in z.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise RunFolderError(f"{folder}/trajectory.npz: unreadable ({type(e).__name__}: {e}; "
                             "truncated?)") from None
    if positions.ndim != 3 or positions.shape[2] != 2 or len(steps) != len(positions):
        raise RunFolderError(f"{folder}/trajectory.npz: positions {positions.shape} and steps "
                             f"{steps.shape} do not match (frames, N, 2) and (frames,)")
    if len(positions) == 0:
        raise RunFolderError(f"{folder}/trajectory.npz: no frames")
    n = man.get("n_robots")
    if isinstance(n, int) and positions.shape[1] != n:
        raise RunFolderError(f"{folder}/trajectory.npz: {positions.shape[1]} robots, but the "
                             f"manifest's run has {n}")
    if not np.all(np.isfinite(positions)):
        raise RunFolderError(f"{folder}/trajectory.npz: positions that are not finite (a run "
                             "keeps only finite states: the file is damaged)")
    metrics = _read_csv(folder / "metrics.csv")
    missing_cols = [c for c in COLUMNS if c not in metrics]
    if missing_cols:
        raise RunFolderError(f"{folder}/metrics.csv: no column {missing_cols[0]!r} "
                             "(truncated, or not a colswarm metrics file)")
    if len(metrics["step"]) == 0:
        raise RunFolderError(f"{folder}/metrics.csv: no rows")
    out = {"manifest": man, "positions": positions, "steps": steps, "metrics": metrics}
    if obstacles is not None:
        if obstacles.shape[:1] != positions.shape[:1] or obstacles.ndim != 3:
            raise RunFolderError(f"{folder}/trajectory.npz: obstacles {obstacles.shape} do not "
                                 f"match (frames, c, 2) for {len(positions)} frames")
        out["obstacles"] = obstacles
    if (folder / "stability.csv").is_file():
        out["stability"] = _read_csv(folder / "stability.csv")
    return out


def run_scenario(folder: Path, man: dict[str, Any], robots: int | None = None) -> Any:
    """The Scenario of a run folder's manifest ``man``, with the formation the
    run used: for shape "file" the folder's formation.npz (not the scenario's
    path, which may have moved or changed since; the scenario still names
    that path).  A folder without one (written before it was kept) reads the
    path, and RunFolderError says so if that graph is not the run's (its
    hash, or its number of robots against the trajectory's ``robots``).
    ScenarioError for a manifest whose scenario is not valid."""
    import copy
    import dataclasses

    from ..config import Scenario

    folder = Path(folder)
    where = f"{folder}/manifest.json"
    data = man["scenario"]
    form = data.get("formation") if isinstance(data, dict) else None
    stored = folder / FORMATION_FILE
    if isinstance(form, dict) and form.get("shape") == "file" and stored.is_file():
        local = copy.deepcopy(data)
        local["formation"]["path"] = str(stored.resolve())
        sc_local = Scenario.from_dict(local, f"{folder}/{FORMATION_FILE}")
        sc = dataclasses.replace(sc_local, formation=dataclasses.replace(
            sc_local.formation, path=str(form.get("path", ""))))
        sc.__dict__["graph"] = sc_local.graph  # Scenario.graph is a cached_property
    else:
        sc = Scenario.from_dict(data, where)
    recorded = man.get("formation_graph")
    if isinstance(recorded, str) and formation_hash(sc) != recorded:
        raise RunFolderError(f"{where}: formation.path: {sc.formation.path} is not the formation "
                             f"file the run used (it changed since, and the folder has no "
                             f"{FORMATION_FILE})")
    if robots is not None and sc.n_robots != robots:
        raise RunFolderError(f"{where}: its formation has {sc.n_robots} robots but the run's "
                             f"trajectory.npz {robots}" + (
                                 f" (formation.path {sc.formation.path} changed since the run)"
                                 if sc.formation.shape == "file" else ""))
    return sc


def load_run(folder: Path) -> RunResult:
    """Read a run folder back as the RunResult that wrote it.

    Parameters
    ----------
    folder : path
        A folder written by ``colswarm run`` or ``write_run``.

    Returns
    -------
    RunResult
        ``positions`` (frames, N, 2), ``frame_steps`` (frames,), ``metrics``
        and ``stability`` (Tables, columns by name), the scenario and laws of
        the manifest, ``status`` and ``message``; ``manifest`` holds the
        manifest itself (versions, timing).  The per-part timings are not
        kept in a folder: ``part_times`` and ``step_wall`` are empty and
        ``wall_time`` is the manifest's.

    Raises
    ------
    RunFolderError
        If the folder is not a finished colswarm run, or its files are
        damaged (the message says which).

    Examples
    --------
    >>> import tempfile
    >>> from colswarm import Simulation, load_run, load_scenario, write_run
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> r = Simulation(sc, pattern="a").run(steps=4, stability_every=2)
    >>> folder = write_run(r, tempfile.mkdtemp() + "/run")
    >>> back = load_run(folder)
    >>> back.metrics.columns == r.metrics.columns, bool((back.metrics == r.metrics).all())
    (True, True)
    >>> back.stability["step"].tolist(), back.laws.label == r.laws.label
    ([0.0, 2.0, 4.0], True)
    """
    from ..stability import STABILITY_COLUMNS
    from ..tables import Table

    folder = Path(folder)
    raw = read_run(folder)
    man = raw["manifest"]
    where = f"{folder}/manifest.json"
    try:
        sc = run_scenario(folder, man, raw["positions"].shape[1])
        laws = sc.laws(man.get("pattern"))
    except RunFolderError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise RunFolderError(f"{where}: its scenario cannot be read ({e})") from None
    metrics = Table(np.column_stack([raw["metrics"][c] for c in COLUMNS]), COLUMNS)
    stability = None
    if "stability" in raw:
        st = raw["stability"]
        missing = [c for c in STABILITY_COLUMNS if c not in st]
        if missing:
            raise RunFolderError(f"{folder}/stability.csv: no column {missing[0]!r}")
        stability = Table(np.column_stack([st[c] for c in STABILITY_COLUMNS]).reshape(
            -1, len(STABILITY_COLUMNS)), STABILITY_COLUMNS)
    timing = man.get("timing") or {}
    every = man.get("record_every")
    return RunResult(
        scenario=sc, laws=laws, contacts_mode=str(man.get("contacts", sc.run.contacts)),
        positions=raw["positions"], frame_steps=raw["steps"], metrics=metrics,
        status=str(man.get("status")), message=str(man.get("message") or ""),
        steps_done=int(metrics["step"][-1]),
        wall_time=float(timing.get("wall_time_s", 0.0) or 0.0),
        stability=stability,
        steps_requested=int(man.get("steps_requested", -1)),
        record_every=every if isinstance(every, int) else sc.run.record_every,
        stability_every=man.get("stability_every"),
        stability_scope=str((man.get("stability") or {}).get("scope", "all")), manifest=man)
