"""Run folders: trajectory.npz, metrics.csv, contacts.csv and manifest.json.

    stability.csv    (with --stability) step, spectral_radius, max_real, symmetric,
                     iterations of A[k] (colswarm.stability)
    trajectory.npz   positions (frames, N, 2) float64, steps (frames,) int64:
                     the step index k of each frame; obstacles (frames, c, 2)
                     float64, the obstacles' centres at each frame, only when
                     some obstacle moves (obstacles.N.velocity)
    metrics.csv      one row per step k = 0..K, columns of colswarm.metrics.COLUMNS
    contacts.csv     contact validation (colswarm.metrics.ContactReport): one row
                     per obstacle and a last row "any", columns CONTACT_COLUMNS
                     (robot-steps, robots and steps with a robot's edge / centre
                     inside, the deepest penetration with its step and robot)
    formation.npz    (shape "file" only) the formation the run used: ``offsets``
                     (N, 2) from (head_x, center_y) and ``edges`` (H, 2), an NPZ
                     formation file; read back instead of the scenario's path
                     (which may have moved or changed since)
    manifest.json    the full resolved scenario, the laws, the contact mode,
                     status (complete / diverged / interrupted) and message,
                     package versions, git revision, and under "timing" the
                     wall time, steps/s and the split per part (the only
                     fields that differ between two runs of the same scenario)
    checkpoint.npz   (while the run can be resumed) colswarm.records.checkpoint

Each file is written to a temporary file in the same folder,
``.NAME.<host>.<pid>.<random>.tmp``, flushed to disk and renamed, so an
interrupted write never leaves a truncated file behind; the next run into the
folder removes the temporary files whose process is gone (remove_stale), and
no other file: a run writes and removes only its own files (RUN_FILES), never
the user's others in its folder.  A run that fails (a full disk) leaves its
manifest saying "failed" with the reason (mark_failed).
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import re
import subprocess
import zipfile
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..metrics import COLUMNS, CONTACT_COLUMNS, INT_COLUMNS, ContactReport
from ..simulate import RunResult
from .errors import OutputError, RunFolderError
from .keys import formation_hash, result_key
from .locks import LOCK, remove_stale_temps, temp_pattern, writable_folder
from .outputs import OUTPUTS, _is_one, atomic_write

RESULT_FILES = ("trajectory.npz", "metrics.csv", "stability.csv", "formation.npz", "contacts.csv")

#: the formation a run of shape "file" used, beside its trajectory
FORMATION_FILE = "formation.npz"
#: contact validation (colswarm.metrics.ContactReport)
CONTACTS_FILE = "contacts.csv"
CHECKPOINT = "checkpoint.npz"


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
                 "description": laws.description,
                 # your own laws: their files, the files' hashes, the functions' source
                 **({"user": sc.user_laws(laws.pattern)} if laws.user else {})},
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
    """Write a RunResult as a run folder (trajectory.npz, metrics.csv, contacts.csv, ...).

    The files: trajectory.npz, metrics.csv, contacts.csv and manifest.json.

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
    ['contacts.csv', 'manifest.json', 'metrics.csv', 'trajectory.npz']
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
    rep = result.contacts
    if rep is not None:
        atomic_write(out / CONTACTS_FILE, lambda fh: fh.write(rep.csv()), "w")
    else:
        (out / CONTACTS_FILE).unlink(missing_ok=True)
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
    out["contacts"] = read_contacts(folder, positions.shape[1])
    return out


def read_contacts(folder: Path, n_robots: int | None = None) -> ContactReport | None:
    """The folder's contacts.csv as a ContactReport, None if it has none (a run
    written before contact validation); RunFolderError if it is damaged or
    holds what no run's tally can (ContactReport.inconsistency, for a run of
    ``n_robots``)."""
    path = Path(folder) / CONTACTS_FILE
    if not path.is_file():
        return None
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        header, body = rows[0], rows[1:]
        if tuple(header) != CONTACT_COLUMNS:
            raise ValueError(f"its header is not {','.join(CONTACT_COLUMNS)}")
        if any(len(r) != len(header) for r in body):
            raise ValueError("rows do not match its header")
        rep = ContactReport.from_columns({h: [r[i] for r in body]
                                          for i, h in enumerate(header)})
    except (OSError, ValueError, IndexError, UnicodeDecodeError) as e:
        raise RunFolderError(f"{path}: unreadable ({type(e).__name__}: {e}; damaged?)") from None
    problem = rep.inconsistency(n_robots)
    if problem:
        raise RunFolderError(f"{path}: {problem} (damaged or edited: run it again)")
    return rep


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
        stability_scope=str((man.get("stability") or {}).get("scope", "all")), manifest=man,
        contacts=raw["contacts"])
