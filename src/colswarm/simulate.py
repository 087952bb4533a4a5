"""The loop: controller -> world -> recorder, with progress and divergence checks.

    sim = Simulation(load_scenario("scenarios/trajectory.toml"), pattern="e")
    result = sim.run(steps=200)
    result.positions.shape   # (frames, N, 2)

At every step k = 0..K the controller evaluates u[k] at p[k], the metrics of
state p[k] are recorded (using what the controller computed), and, unless
k = K, the world is commanded p[k+1] = p[k] + u[k].
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from tqdm import tqdm

from . import kernels
from .config import HASH_CELLS, Scenario
from .controller import Control, Controller
from .laws.potentials import sqnorm
from .metrics import COLUMNS, INT_COLUMNS, MetricsRecorder, Penetration, penetration
from .patterns import Laws
from .tables import Table
from .world import Contacts, World

PARTS = ("controller", "engine", "contacts", "metrics", "stability")
#: columns of RunResult.part_times, by name
T_CONTROLLER, T_ENGINE, T_CONTACTS, T_METRICS, T_STABILITY = range(len(PARTS))


def initial_positions(scenario: Scenario) -> np.ndarray:
    """The grid's reference positions plus the scenario's Gaussian jitter (seeded)."""
    p = scenario.grid.reference.copy()
    f = scenario.formation
    if f.jitter > 0:
        rng = np.random.default_rng(f.seed)
        p += f.jitter * rng.standard_normal(p.shape)
    return p


def memory_needed(scenario: Scenario, steps: int | None = None,
                  record_every: int | None = None) -> int:
    """Bytes a run keeps in memory for its records: the recorded frames, the
    metrics rows and the per-step timings (the world and the controller's
    arrays come on top, about 3 kB per robot)."""
    K = scenario.run.steps if steps is None else steps
    every = record_every or scenario.run.record_every
    frames = K // every + 2
    n = scenario.n_robots
    return frames * n * 16 + (K + 1) * (len(COLUMNS) + len(PARTS) + 1) * 8 + n * 3000


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _sub(state: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {key[len(prefix):]: v for key, v in state.items() if key.startswith(prefix)}


class Diverged(RuntimeError):
    """The run produced a non-finite or runaway step."""


@dataclass
class RunResult:
    """What a run gives: its records, by name, and what it was asked for.

    Returned by ``Simulation.run`` and by ``colswarm.load_run(DIR)`` (from a run
    folder written by ``colswarm run`` or ``colswarm.records.write_run``).

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario that ran (its pattern and contact mode included).
    laws : Laws
        The weight law and obstacle potential (``laws.label``, e.g. "(e)").
    contacts_mode : str
        "detect" or "resolve".
    positions : ndarray, shape (frames, N, 2), float64
        The recorded robot positions, in world units (d).
    frame_steps : ndarray, shape (frames,), int64
        The step k of each recorded frame.
    metrics : Table, shape (steps_done + 1, len(COLUMNS))
        One row per state p[k], k = 0..steps_done; columns by name:
        ``metrics["Vg"]`` (names: ``colswarm.metrics.COLUMNS``).
    status : str
        "complete", "diverged" or "interrupted".
    message : str
        Why a run stopped early ("" when complete).
    steps_done : int
        Steps taken (the last state is p[steps_done]).
    wall_time : float
        Seconds the run took (0 for a run read back from a folder: the
        manifest's ``timing`` has it).
    part_times : ndarray, shape (steps_done + 1, len(PARTS))
        Seconds per part (controller, engine, contacts, metrics, stability)
        at each step; empty for a run read back from a folder.
    step_wall : ndarray, shape (steps_done + 1,)
        Wall time of each step; empty for a run read back from a folder.
    stability : Table or None, shape (analysed steps, 5)
        With ``stability_every``: the columns of
        ``colswarm.stability.STABILITY_COLUMNS`` (step, spectral_radius,
        max_real, symmetric, iterations).
    steps_requested, record_every, stability_every : int, int, int or None
        What the run was asked for (with the scenario, its content key).
    manifest : dict or None
        The run folder's manifest.json, for a run read by ``load_run``.

    Examples
    --------
    >>> from colswarm import Simulation, load_scenario
    >>> sc = load_scenario("scenarios/stability.toml").resized(4, 4)
    >>> r = Simulation(sc, pattern="e").run(steps=5, progress=False)
    >>> r.positions.shape[1:], r.metrics.shape == (6, len(r.metrics.columns))
    ((16, 2), True)
    >>> r.metrics["step"].tolist()
    [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    >>> bool(r.column("Vg")[0] == r.metrics["Vg"][0])
    True
    """

    scenario: Scenario
    laws: Laws
    contacts_mode: str
    positions: np.ndarray  # (frames, N, 2)
    frame_steps: np.ndarray  # (frames,)
    metrics: np.ndarray  # Table (steps_done + 1, len(COLUMNS))
    status: str  # "complete", "diverged" or "interrupted"
    message: str
    steps_done: int
    wall_time: float
    # (steps_done + 1, len(PARTS)) seconds spent in each part at each step k
    # (row k: the controller and metrics at p[k], the engine step k -> k + 1)
    part_times: np.ndarray = field(default_factory=lambda: np.zeros((0, len(PARTS))))
    # (steps_done + 1,) wall time of each step (parts overlap when pipelined)
    step_wall: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (analysed steps, 5): Table of colswarm.stability.STABILITY_COLUMNS, or None
    stability: np.ndarray | None = None
    # what the run was asked for (with the scenario, the inputs of its content key)
    steps_requested: int = -1
    record_every: int = 1
    stability_every: int | None = None
    # the manifest.json of a run read back from its folder (colswarm.load_run)
    manifest: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        from .stability import STABILITY_COLUMNS

        if not isinstance(self.metrics, Table):
            self.metrics = Table(self.metrics, COLUMNS)
        if self.stability is not None and not isinstance(self.stability, Table):
            self.stability = Table(self.stability, STABILITY_COLUMNS)

    @property
    def steps_per_second(self) -> float:
        """Steps per second of wall time (nan if no time was measured)."""
        return self.steps_done / self.wall_time if self.wall_time > 0 else float("nan")

    @property
    def timings(self) -> dict[str, float]:
        """Seconds spent in each part over the whole run."""
        return {p: float(t) for p, t in zip(PARTS, self.part_times.sum(axis=0))}

    def column(self, name: str) -> np.ndarray:
        """One column of the metrics, shape (steps_done + 1,).

        Parameters
        ----------
        name : str
            A name of ``colswarm.metrics.COLUMNS`` (e.g. "Vg",
            "min_obstacle_clearance"), or of the stability columns
            ("spectral_radius", ...: then shape (analysed steps,)).

        Raises
        ------
        KeyError
            Naming the valid columns, if ``name`` is none of them.
        """
        metrics = cast(Table, self.metrics)
        stability = cast("Table | None", self.stability)
        if name in metrics.columns:
            return metrics[name]
        if stability is not None and name in stability.columns:
            return stability[name]
        names = list(COLUMNS)
        if stability is not None:
            names += [c for c in stability.columns if c != "step"]
        raise KeyError(f"no column {name!r}; the columns are: {', '.join(names)}")

    def to_dataframe(self, which: str = "metrics") -> Any:
        """The metrics (or the stability rows) as a pandas DataFrame indexed by step.

        pandas is the optional extra ``colswarm[data]``: without it this raises
        ImportError saying how to install it.

        Parameters
        ----------
        which : {"metrics", "stability"}
            Which records.

        Returns
        -------
        pandas.DataFrame
            One row per step (index ``step``), one column per name; the
            count columns as int64.
        """
        from .stability import STABILITY_COLUMNS

        if which not in ("metrics", "stability"):
            raise ValueError(f"which = {which!r}: 'metrics' or 'stability'")
        table = self.metrics if which == "metrics" else self.stability
        if table is None:
            raise ValueError("this run has no stability records (run it with stability_every)")
        assert isinstance(table, Table)
        df = table.to_dataframe()
        ints = INT_COLUMNS if which == "metrics" else {"symmetric", "iterations"}
        for c in df.columns:
            if c in ints and c in COLUMNS + STABILITY_COLUMNS:
                df[c] = df[c].astype("int64")
        return df

    def penetration(self) -> Penetration:
        """How far robots went into obstacles (colswarm.metrics.penetration)."""
        return penetration(self.positions, self.frame_steps, self.metrics["step"],
                           self.metrics["min_obstacle_clearance"], self.scenario.obstacles)


def step_problem(k: int, control: Control, u: np.ndarray, bound: float,
                 controller: Controller) -> str | None:
    """None if the step u[k] is finite and within ``bound`` for every robot, else
    the message of the divergence: the step, the robot and the term of u that
    blew up."""
    norms = np.sqrt(sqnorm(u))
    finite = np.isfinite(norms)
    if finite.all() and norms.max() <= bound:
        return None
    i = int(np.argmin(finite)) if not finite.all() else int(np.argmax(norms))
    terms = {t: getattr(control, t)[i] for t in Control.TERMS}
    bad = [t for t, v in terms.items() if not np.all(np.isfinite(v))]
    if bad:
        term = bad[0]
        what = f"u is not finite ({term} = {terms[term].tolist()})"
    else:
        term = max(terms, key=lambda t: float(np.hypot(*terms[t])))
        what = (f"|u| = {norms[i]:.4g} exceeds run.max_step = {bound:g} "
                f"(largest term {term}, |{term}| = {float(np.hypot(*terms[term])):.4g})")
    return f"diverged at step {k}: {controller.grid.label(i)}: {what}"


class Simulation:
    """A scenario with its laws, controller and pymunk world, ready to run."""

    def __init__(self, scenario: Scenario, pattern: str | None = None, contacts: str | None = None,
                 pipelined: bool = True, start_positions: np.ndarray | None = None,
                 plain: bool = False):
        # the pattern and contact mode are folded into the scenario, so that the
        # scenario a run keeps (and its manifest records) is exactly what ran
        over: dict[str, object] = {}
        if pattern is not None and pattern != scenario.control.pattern:
            over["control.pattern"] = pattern
        if contacts is not None and contacts != scenario.run.contacts:
            over["run.contacts"] = contacts
        if over:
            scenario = scenario.with_overrides(over, source="Simulation")
        self.scenario = scenario
        self.laws = scenario.laws()
        self.contacts_mode = scenario.run.contacts
        # plain: the numpy reference of the controller and metrics instead of the
        # compiled kernels (for the tests; several times slower)
        self.plain = plain
        self.controller = Controller(scenario, self.laws, plain=plain)
        self.p0 = initial_positions(scenario) if start_positions is None else start_positions
        # overlap the engine step with the next controller evaluation
        self.pipelined = pipelined
        self.world = World(
            self.p0,
            scenario.robot.radius,
            self.controller.po,
            self.controller.R,
            contacts=self.contacts_mode,
            substeps=scenario.run.substeps,
            cell=scenario.engine_cell,
        )

    def run(
        self,
        steps: int | None = None,
        record_every: int | None = None,
        progress: bool = False,
        on_frame: object = None,
        stability_every: int | None = None,
        checkpoint: Callable[[dict[str, np.ndarray]], None] | None = None,
        checkpoint_every: int | None = None,
        checkpoint_seconds: float | None = None,
        resume: dict[str, np.ndarray] | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> RunResult:
        """Run K steps (default: the scenario's).  ``on_frame(k, p)``, if given, is
        called for every recorded frame (used by the video writer).  With
        ``stability_every = E`` the spectrum of A[k] (colswarm.stability) is
        computed at every E-th step and returned as ``RunResult.stability``.

        Checkpoints: ``checkpoint(state)`` is called with the full state at the
        top of a step, every ``checkpoint_every`` steps or ``checkpoint_seconds``
        of wall time, and when ``stop()`` returns True (then the run ends there,
        interrupted).  ``resume=state`` continues from such a state (the
        Simulation must have been built with ``start_positions=state["p"]``) and
        gives the same records as an uninterrupted run, bit for bit, in detect
        mode."""
        sc = self.scenario
        K = sc.run.steps if steps is None else steps
        every = record_every or sc.run.record_every
        schedule = np.unique(np.append(np.arange(0, K + 1, every), K))
        frames = np.empty((len(schedule), sc.n_robots, 2))
        recorded: list[int] = []  # the step of each stored frame
        rows = np.empty((K + 1, len(COLUMNS)))
        n_rows = 0
        part_times = np.zeros((K + 1, len(PARTS)))  # seconds per step and part
        step_wall = np.zeros(K + 1)  # seconds of wall time per step
        status, message = "complete", ""
        ctrl, world = self.controller, self.world
        p = world.positions()
        last_p = p
        # how far from the origin the robots are: a robot must never be stepped past
        # the engine's hash range (colswarm.config.HASH_CELLS), where pymunk hangs
        limit = sc.coord_limit
        reach = max(float(p.max()), -float(p.min()))
        contacts = world.query_contacts()
        prev_u: np.ndarray | None = None
        metrics = MetricsRecorder(ctrl, plain=self.plain)
        k = 0
        stab_rows: list[tuple[float, ...]] = []
        solver = None
        if stability_every:
            from .stability import SpectrumSolver, linearise

            solver = SpectrumSolver()
        if resume is not None:
            k = int(resume["k"])
            if not np.array_equal(resume["p"], p) or k > K:
                raise ValueError("resume: the simulation must start at the state's positions "
                                 "and the state must be within the run")
            prev_u = resume.get("prev_u")
            contacts = Contacts(resume["contacts_rr"].astype(np.intp),
                                resume["contacts_ro"].astype(np.intp))
            n_rows = k
            rows[:k] = resume["rows"]
            recorded = [int(v) for v in resume["recorded"]]
            frames[: len(recorded)] = resume["frames"]
            stab_rows = [tuple(r) for r in resume["stab_rows"]]
            part_times[:k] = resume["part_times"]
            step_wall[:k] = resume["step_wall"]
            metrics.set_state(_sub(resume, "metrics/"))
            if solver is not None:
                solver.set_state(_sub(resume, "solver/"))
            last_p = metrics.prev_p if metrics.prev_p is not None else p
        k_start = k

        def snapshot() -> dict[str, np.ndarray]:
            state: dict[str, np.ndarray] = {
                "k": np.array(k), "p": p, "contacts_rr": contacts.robot_robot,
                "contacts_ro": contacts.robot_obstacle, "rows": rows[:k],
                "recorded": np.array(recorded, dtype=np.int64),
                "frames": frames[: len(recorded)],
                "stab_rows": np.array(stab_rows, dtype=float).reshape(-1, 5),
                "part_times": part_times[:k], "step_wall": step_wall[:k],
            }
            if prev_u is not None:
                state["prev_u"] = prev_u
            for prefix, part in (("metrics/", metrics), ("solver/", solver)):
                if part is not None:
                    state.update({prefix + key: v for key, v in part.get_state().items()})
            return state

        bar = tqdm(total=K, initial=k, disable=not progress, unit="step", mininterval=0.5,
                   desc=f"{sc.name} {self.laws.label}", leave=False)
        pool = ThreadPoolExecutor(1, thread_name_prefix="colswarm-engine") if self.pipelined else None
        t_checkpoint = time.perf_counter()

        def engine(u: np.ndarray, filter_here: bool) -> tuple[np.ndarray, object, float, float]:
            """Step the engine and read its arbiters; filter them into the contacts
            here, or (filter_here False) later in the main thread while the engine
            takes its next step: whichever thread has time to spare."""
            t = time.perf_counter()
            q = world.step(u)
            t_mid = time.perf_counter()
            ids = world.arbiters()
            found = world.contacts_from(ids, q) if filter_here else ids
            return q, found, t_mid - t, time.perf_counter() - t_mid

        pending: list = []  # (arbiters or contacts, positions, step) of the last engine step
        filter_in_engine = True

        def settle() -> Contacts:
            """The contacts of the current state (filtering them if the engine
            thread left that to this one)."""
            if not pending:
                return contacts
            found, q, step = pending.pop()
            if isinstance(found, Contacts):
                return found
            t = time.perf_counter()
            cts = world.contacts_from(found, q)
            part_times[step, T_CONTACTS] += time.perf_counter() - t
            return cts

        t_start = time.perf_counter()
        try:
            t0 = time.perf_counter()
            control, geom = ctrl(p)
            part_times[0, T_CONTROLLER] = time.perf_counter() - t0
            while True:
                if k > k_start and k < K:
                    if stop is not None and stop():
                        status, message = "interrupted", f"interrupted after step {k - 1}"
                        if checkpoint is not None:
                            contacts = settle()
                            checkpoint(snapshot())
                        break
                    now = time.perf_counter()
                    if checkpoint is not None and (
                            (checkpoint_every and k % checkpoint_every == 0)
                            or (checkpoint_seconds and now - t_checkpoint >= checkpoint_seconds)):
                        contacts = settle()
                        checkpoint(snapshot())
                        t_checkpoint = time.perf_counter()
                t1 = time.perf_counter()
                u = np.empty_like(p)
                fine = kernels.combine(control.uf, control.ug, control.uc, control.uo,
                                       sc.run.max_step, u)  # u = control.u, checked
                problem = job = None
                if k < K and not fine:
                    problem = step_problem(k, control, u, sc.run.max_step, ctrl)
                if k < K and problem is None and reach + sc.run.max_step > limit \
                        and float(np.abs(p + u).max()) > limit:  # rare: near the edge only
                    problem = (f"diverged at step {k}: a robot would leave +-{limit:.3g} (runaway: "
                               "the engine's spatial hash cannot hold coordinates beyond "
                               f"{HASH_CELLS:.3g} cells of {sc.engine_cell:.3g})")
                if k < K and problem is None and pool is not None:
                    # the engine steps k -> k + 1 in its thread while this one
                    # records state k and evaluates the controller at k + 1
                    job = pool.submit(engine, u, filter_in_engine)
                t_s = time.perf_counter()
                contacts = settle()
                t_settle = time.perf_counter() - t_s
                rows[k] = metrics(k, p, geom, contacts, prev_u)
                n_rows, last_p = k + 1, p
                if len(recorded) < len(schedule) and schedule[len(recorded)] == k:
                    frames[len(recorded)] = p
                    recorded.append(k)
                    if on_frame is not None:
                        on_frame(k, p)  # type: ignore[operator]
                t_m = time.perf_counter()
                if solver is not None and k % stability_every == 0:  # type: ignore[operator]
                    spec = solver(linearise(ctrl, p, geom))
                    stab_rows.append((k, spec.spectral_radius, spec.max_real,
                                      int(spec.symmetric), spec.iterations))
                t2 = time.perf_counter()
                part_times[k, T_METRICS] = t_m - t1 - t_settle
                part_times[k, T_STABILITY] = t2 - t_m
                if k == K:
                    step_wall[k] += t2 - t1
                    break
                if problem is not None:
                    raise Diverged(problem)
                t_ctrl = 0.0
                if job is not None:
                    # Where no contact holds them back the engine puts the robots at
                    # world.predict(p, u), bit for bit (in detect mode always: it resolves
                    # nothing).  Evaluate the controller there while the engine steps
                    # (pymunk and the kernels release the GIL), then check the engine
                    # agrees.
                    p_next = world.predict(p, u)
                    t3 = time.perf_counter()
                    next_control, next_geom = ctrl(p_next)
                    t_ctrl = time.perf_counter() - t3
                    p_eng, ids, t_eng, t_con = job.result()
                    same, finite = kernels.same_and_finite(p_next, p_eng)
                    p_next = p_eng
                else:
                    p_next, ids, t_eng, t_con = engine(u, True)
                    same, finite = False, bool(np.all(np.isfinite(p_next)))
                if not finite:
                    raise Diverged(f"diverged at step {k}: the engine returned non-finite positions")
                reach = max(float(p_next.max()), -float(p_next.min()))
                if not same:  # no prediction, or a contact was resolved
                    t3 = time.perf_counter()
                    if job is not None:  # only the robots held back differ
                        next_control, next_geom = ctrl.update(p_next, next_control, next_geom,
                                                               in_place=True)
                    else:
                        next_control, next_geom = ctrl(p_next)
                    t_ctrl += time.perf_counter() - t3
                part_times[k, T_ENGINE], part_times[k, T_CONTACTS] = t_eng, t_con
                pending.append((ids, p_next, k))
                # the contacts go to the thread that waited for the other last step
                filter_in_engine = t_eng + t_con < part_times[k, T_METRICS] + t_ctrl
                part_times[k + 1, T_CONTROLLER] = t_ctrl
                step_wall[k] += time.perf_counter() - t1
                prev_u, p = u, p_next
                control, geom = next_control, next_geom
                k += 1
                bar.update(1)
        except Diverged as e:
            status, message = "diverged", str(e)
        except KeyboardInterrupt:
            status, message = "interrupted", f"interrupted after step {n_rows - 1}"
        finally:
            bar.close()
            if pool is not None:
                pool.shutdown(wait=True)
        wall = time.perf_counter() - t_start
        # a run that stopped early keeps the frame of the last state it recorded
        if n_rows and (not recorded or recorded[-1] != n_rows - 1):
            frames[len(recorded)] = last_p
            recorded.append(n_rows - 1)
        return RunResult(
            scenario=sc,
            laws=self.laws,
            contacts_mode=self.contacts_mode,
            positions=frames[: len(recorded)],
            frame_steps=np.array(recorded, dtype=np.int64),
            metrics=rows[:n_rows],
            status=status,
            message=message,
            steps_done=max(n_rows - 1, 0),
            wall_time=wall,
            part_times=part_times[:n_rows],
            step_wall=step_wall[:n_rows],
            stability=np.array(stab_rows, dtype=float).reshape(-1, 5) if solver else None,
            steps_requested=K,
            record_every=every,
            stability_every=stability_every or None,
        )
