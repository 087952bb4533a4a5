"""One run into its folder, from the lock to the last file: run_into.

What ``colswarm run``, a sweep's case, a tune trial's run and the
reproduction's runs each did in their own words, once: take the folder
(FolderLock), reuse the run it holds if it was made from the same inputs
(its content key, colswarm.records.keys.run_key), else resume its checkpoint
if that is of the same inputs, else start over; mark the folder as holding a
run in progress (a manifest "running"), run, write the records atomically
(write_run), and whatever stops it on the way leaves the manifest saying so
(mark_failed), never looking as if it ran on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .checkpoint import CHECKPOINT_SECONDS, check_resume_state, load_checkpoint, write_checkpoint
from .errors import RunFolderError
from .folder import (
    CHECKPOINT,
    mark_failed,
    prepare_out_dir,
    read_contacts,
    read_manifest,
    remove_stale,
    start_run,
    write_run,
)
from .keys import formation_hash, law_hashes, run_key
from .locks import FolderLock

if TYPE_CHECKING:
    from ..config import Scenario
    from ..simulate import RunResult, Simulation

#: run_into's ``resume``: continue the folder's checkpoint when it is of the same
#: inputs ("auto"), never ("never"), or refuse to start over ("required")
RESUME = ("auto", "never", "required")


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
    for name in ("trajectory.npz", "metrics.csv", "contacts.csv"):
        if not (folder / name).is_file():  # (contacts.csv: made before contact validation)
            return False, f"its {name} is missing"
    try:  # (small: read whole, so that a damaged or edited one is made again)
        read_contacts(folder, man.get("n_robots") if isinstance(man.get("n_robots"), int)
                      else None)
    except RunFolderError as e:
        return False, f"its contacts.csv cannot be used ({e})"
    return True, f"same inputs (content key {key[:12]}), status {status}"


@dataclass
class RunOutcome:
    """What run_into did in its folder.

    Attributes
    ----------
    folder : Path
        The run folder.
    key : str
        The content key of the run's inputs (run_key), as its manifest records it.
    reused : bool
        The folder held an ended run of that key: nothing ran (``result``
        is None; read the folder with read_run).
    why : str
        Why the run was reused or run, in words (reusable's reason, or
        "asked to run again (reuse=False)").
    status : str
        "complete", "diverged", "interrupted" (``stop`` ended it: its
        records so far are written) or "running" (stopped at step
        ``until``: ``state`` is its checkpoint, the manifest says "running").
    message : str
        The manifest's message.
    k : int
        The last step of its records (the steps done), or ``until``.
    result : RunResult or None
        The records of the run it ran (None if reused, or stopped at ``until``).
    state : dict of ndarray or None
        Stopped at ``until``: the state checkpoint.npz holds (else None).
    resumed_from : int or None
        The step of the checkpoint the run continued from (None: from step 0).
    """

    folder: Path
    key: str
    reused: bool
    why: str
    status: str
    message: str
    k: int
    result: RunResult | None = None
    state: dict[str, np.ndarray] | None = None
    resumed_from: int | None = None

    @property
    def ended(self) -> bool:
        """Whether the folder holds the run's records (reused or written), not
        a checkpoint at step ``until`` to continue from."""
        return self.state is None


def failure(e: BaseException) -> tuple[str, str]:
    """The status and message a run's manifest records when ``e`` stopped it
    after it started (run_into, through mark_failed): "interrupted" for a
    KeyboardInterrupt (the signal's name from its ``signame``: "interrupted at
    once (SIGTERM)"), else "failed" with "cannot write FILE: why" for an
    OSError, "out of memory", or "failed: Type: message" (its first line)."""
    if isinstance(e, KeyboardInterrupt):
        return "interrupted", f"interrupted at once ({getattr(e, 'signame', 'SIGINT')})"
    if isinstance(e, OSError):
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        return "failed", f"cannot write{where}: {e.strerror or e}"
    if isinstance(e, MemoryError):
        return "failed", "out of memory"
    return "failed", f"failed: {type(e).__name__}: {e}".splitlines()[0]


def run_into(folder: Path | str, scenario: Scenario | Mapping[str, Any], *,
             stability_every: int | None = None, stability_scope: str = "all",
             reuse: bool = True, resume: str = "auto",
             resume_state: dict[str, np.ndarray] | None = None, until: int | None = None,
             checkpoint: bool = False, lock: bool = True, simulation: Simulation | None = None,
             pipelined: bool = False, progress: bool = False, on_frame: Any = None,
             stop: Callable[[], bool] | None = None,
             on_result: Callable[[RunResult], None] | None = None) -> RunOutcome:
    """Run ``scenario`` into the run folder ``folder``: reuse, resume or run, and write.

    In this order, holding the folder's lock: (1) reuse: a folder that
    holds an ended run (complete or diverged) whose manifest records the
    content key of these inputs (run_key of the scenario, the stability
    stride and scope, the code's numerics) is returned as it is, nothing
    run or written; (2) resume: a checkpoint.npz of the same content key
    (and fitting its scenario, check_resume_state) is continued from its
    step, with the records of an uninterrupted run bit for bit; (3) else
    the run starts at step 0.  The manifest says "running" first (start_run:
    the earlier run's result files go, the earlier manifest is replaced
    only once the new one is written), then the run, then its files, each
    written atomically, the manifest last (write_run).  An exception after
    the start (a full disk, a second Ctrl-C, an error in a callback) leaves
    the manifest saying "failed" or "interrupted" with the reason
    (``failure``, mark_failed), the checkpoint kept, and is raised again:
    no folder is left half-written looking as if it ran on or finished.

    What each caller does with it (the options that give its behaviour):

    ================================ =====================================
    caller                           options
    ================================ =====================================
    ``colswarm run`` (cli)           ``reuse=False``; ``resume="never"`` or
                                     ``resume_state=`` the checkpoint
                                     ``--resume`` read and checked;
                                     ``checkpoint=not --no-checkpoint``;
                                     ``lock=False`` (it holds the lock from
                                     before its checks), ``simulation=`` the
                                     one it built, ``progress``, ``on_frame``
                                     (video), ``stop`` (signals),
                                     ``on_result`` (the signal's name in
                                     the message); the manifest's texts on
                                     an exception are its own (``failure``),
                                     and it turns the exception into its
                                     one-line error; the video recorder's
                                     close/abort and the summary stay its
    reproduce's runs                 ``reuse=True`` (a run that another
                                     process finished meanwhile is taken)
    a sweep's case                   ``reuse=False`` (the batch decided),
                                     ``resume="never"``, ``lock=False`` (the
                                     batch's lock holds its folders); it
                                     checks for a user's file and clears the
                                     folder (clear_run) first itself
    a tune trial's run               ``reuse=False``, ``resume="auto"``,
                                     ``until=`` the stage's step,
                                     ``lock=False`` (the study's lock)
    ================================ =====================================

    Parameters
    ----------
    folder : path
        The run folder: created, or one that holds a colswarm run (a
        non-empty folder that holds none is refused, OutputError); the
        user's other files in it are left alone.
    scenario : Scenario or dict
        The resolved scenario (a dict as ``Scenario.to_dict`` gives).
    stability_every : int, optional
        The stride of the stability analysis (None: none).
    stability_scope : {"all", "max"}
        As Simulation.run's (only with ``stability_every``).
    reuse : bool
        Return an ended run of the same content key without running
        (False: run again over it, "force").
    resume : {"auto", "never", "required"}
        "auto": continue the folder's checkpoint.npz if it is of the same
        content key, fits the scenario and (with ``until``) is not past
        ``until``, else start over; "never": start over (the checkpoint is
        removed when the run starts); "required": continue it or raise
        RunFolderError saying why not (no checkpoint, other inputs, damaged)
        before anything is written.
    resume_state : dict of ndarray, optional
        A checkpoint state the caller read and checked itself (``colswarm
        run --resume``): continued as it is, whatever ``resume`` says.
    until : int, optional
        Stop at the top of step ``until`` and keep the state as
        checkpoint.npz (the manifest says "running"; a later call with the
        same inputs continues from it): tune's stages.  A run that ends
        (complete, diverged) before step ``until`` is written as usual.
    checkpoint : bool
        Write checkpoint.npz as the run goes: every ``run.checkpoint_every``
        steps, or (0) every CHECKPOINT_SECONDS of wall time, and when
        ``stop`` stops it; a complete run removes it.
    lock : bool
        Hold FolderLock(folder) for the call (a second writer is refused
        with OutputError naming the process that holds it); False where the
        caller holds it, or a batch's lock holds the folder.
    simulation : Simulation, optional
        The caller's Simulation of ``scenario`` (built before it chose the
        folder): only with ``resume="never"``, or built from
        ``resume_state["p"]``.
    pipelined : bool
        The Simulation's engine thread, when run_into builds it (off: one
        process per core in the batch commands).
    progress : bool
        A progress bar (Simulation.run).
    on_frame : callable, optional
        ``on_frame(k, p)`` for every recorded frame (Simulation.run).
    stop : callable, optional
        ``stop()`` before each step; True ends the run there, "interrupted",
        its records written (with ``checkpoint``, its checkpoint kept).
    on_result : callable, optional
        ``on_result(result)`` before the result is written (it may change
        its message).

    Returns
    -------
    RunOutcome
        Whether it was reused, the status, the result (or the checkpoint's
        state at ``until``), the step it resumed from.

    Raises
    ------
    OutputError
        The folder cannot be written, holds another program's files, or
        another process holds its lock; nothing written.
    RunFolderError
        ``resume="required"`` and no checkpoint of these inputs to continue.
    ValueError
        A ``resume`` that is not one, or a ``simulation`` with a checkpoint
        to continue that it was not built from.
    Exception
        Whatever stopped the run after it started, raised again once the
        manifest says so.

    Examples
    --------
    >>> import tempfile
    >>> from colswarm import load_scenario
    >>> from colswarm.records import run_into
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> sc = sc.with_overrides({"run.steps": 6})
    >>> folder = tempfile.mkdtemp() + "/run"
    >>> first = run_into(folder, sc, until=4)         # stopped at step 4, kept
    >>> first.status, first.k, first.ended
    ('running', 4, False)
    >>> second = run_into(folder, sc)                 # continues from it
    >>> second.status, second.resumed_from, second.reused
    ('complete', 4, False)
    >>> run_into(folder, sc).reused                   # the same inputs: reused
    True
    >>> run_into(folder, sc.with_overrides({"run.steps": 5})).reused
    False
    """
    from ..config import Scenario

    if resume not in RESUME:
        raise ValueError(f"run_into: resume = {resume!r}: one of 'auto', 'never', 'required'")
    if simulation is not None and resume_state is None and resume != "never":
        raise ValueError("run_into: a simulation built by the caller starts where it was "
                         "built: give it with resume='never', or with the resume_state it was "
                         "built from")
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(dict(scenario))
    scope = stability_scope if stability_every else "all"
    key = run_key(sc, stability_every=stability_every, stability_scope=scope)
    out = prepare_out_dir(Path(folder), clean=False)
    held = FolderLock(out).acquire() if lock else None
    try:
        remove_stale(out)  # holding the lock: the temporary files of writers that are gone
        if reuse:
            ok, why = reusable(out, key)
            if ok:
                man = read_manifest(out) or {}
                return RunOutcome(out, key, True, why, str(man.get("status")),
                                  str(man.get("message") or ""), int(man.get("steps", -1)))
        else:
            why = "asked to run again (reuse=False)"
        state = resume_state if resume_state is not None else \
            _checkpoint_state(out, sc, key, resume, until)
        run = _Run(out, sc, key, scope, stability_every, why, state, until)
        if state is not None and until is not None and int(state["k"]) == until:
            return run.outcome("running", "", until, state=state)  # nothing left to run
        return run.start(simulation, pipelined, checkpoint,
                         {"progress": progress, "on_frame": on_frame}, stop, on_result)
    finally:
        if held is not None:
            held.release()


def _checkpoint_state(out: Path, sc: Scenario, key: str, resume: str,
                      until: int | None) -> dict[str, np.ndarray] | None:
    """The folder's checkpoint state to continue from, or None to start over
    (``resume="required"``: RunFolderError saying why there is none)."""
    if resume == "never":
        return None
    path = out / CHECKPOINT
    try:
        meta, state = load_checkpoint(out)
        check_resume_state(sc, state, path)
        old = meta.get("run_key")
        if old != key:
            raise RunFolderError(f"{path}: made from other inputs (content key "
                                 f"{str(old)[:12]} != {key[:12]}): start the run again")
        if until is not None and int(state["k"]) > until:
            raise RunFolderError(f"{path}: at step {int(state['k'])}, past step {until}")
    except RunFolderError:
        if resume == "required":
            raise
        return None
    return state


@dataclass
class _Run:
    """One run that run_into starts, in its locked folder."""

    out: Path
    sc: Scenario
    key: str
    scope: str
    stability_every: int | None
    why: str
    state: dict[str, np.ndarray] | None
    until: int | None

    def outcome(self, status: str, message: str, k: int, **kw: Any) -> RunOutcome:
        return RunOutcome(self.out, self.key, False, self.why, status, message, k,
                          resumed_from=None if self.state is None else int(self.state["k"]),
                          **kw)

    def meta(self, contacts: str) -> dict[str, Any]:
        """What checkpoint.npz records beside the state: what ``colswarm run
        --resume`` rebuilds the run from, and what it compares (the content
        key, and the graph of a formation file, which the scenario names only
        by its path)."""
        meta = {"scenario": self.sc.to_dict(), "contacts": contacts,
                "stability_every": self.stability_every,
                **({"stability_scope": self.scope} if self.scope != "all" else {}),
                "run_key": self.key}
        graph = formation_hash(self.sc)
        if graph is not None:
            meta["formation_graph"] = graph
        laws = law_hashes(self.sc)
        if laws:
            meta["user_laws"] = laws
        return meta

    def start(self, simulation: Simulation | None, pipelined: bool, checkpoint: bool,
              show: dict[str, Any], stop: Callable[[], bool] | None,
              on_result: Callable[[RunResult], None] | None) -> RunOutcome:
        """Build the Simulation, mark the folder "running", run and write; an
        exception on the way leaves the manifest saying so (and goes on up)."""
        from ..simulate import Simulation

        sim = simulation if simulation is not None else Simulation(
            self.sc, pipelined=pipelined,
            start_positions=None if self.state is None else self.state["p"])
        start_run(self.out, self.sc, sim.laws, sim.contacts_mode, resuming=self.state is not None)
        try:
            return self.run(sim, checkpoint, show, stop, on_result)
        except BaseException as e:
            status, message = failure(e)
            mark_failed(self.out, message, status=status)
            raise

    def run(self, sim: Simulation, checkpoint: bool, show: dict[str, Any],
            stop: Callable[[], bool] | None,
            on_result: Callable[[RunResult], None] | None) -> RunOutcome:
        meta = self.meta(sim.contacts_mode)
        until = self.until
        saved: dict[str, dict[str, np.ndarray]] = {}
        calls = [0 if self.state is None else int(self.state["k"])]
        reached = [False]

        def stopping() -> bool:  # asked at the top of every step k > the first
            if until is not None:
                calls[0] += 1
                if calls[0] >= until:
                    reached[0] = True
                    return True
            return stop is not None and bool(stop())

        def keep(state: dict[str, np.ndarray]) -> None:
            saved["state"] = state
            if checkpoint:
                write_checkpoint(self.out, state, meta)

        every = self.sc.run.checkpoint_every
        r = sim.run(**show, stability_every=self.stability_every, stability_scope=self.scope,
                    checkpoint=keep if checkpoint or until is not None else None,
                    checkpoint_every=(every or None) if checkpoint else None,
                    checkpoint_seconds=(None if every else CHECKPOINT_SECONDS)
                    if checkpoint else None,
                    resume=self.state,
                    stop=stopping if until is not None or stop is not None else None)
        if reached[0] and r.status == "interrupted" and "state" in saved:
            if not checkpoint:
                write_checkpoint(self.out, saved["state"], meta)
            return self.outcome("running", "", int(until or 0), state=saved["state"])
        if on_result is not None:
            on_result(r)
        write_run(r, self.out)
        return self.outcome(r.status, r.message, r.steps_done, result=r)
