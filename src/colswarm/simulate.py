"""The loop: controller -> world -> recorder, with progress and divergence checks.

    sim = Simulation(load_scenario("scenarios/trajectory.toml"), pattern="e")
    result = sim.run(steps=200)
    result.positions.shape   # (frames, N, 2)

or step by step (what ``colswarm view`` and the scripts in scenarios/ use):

    sim = Simulation(scenario, pattern="a")
    sim.state.k, sim.state.positions, sim.state.uo, sim.state.metrics["Vg"]
    state = sim.step()                  # k -> k + 1
    for state in sim.steps(50): ...     # 50 more
    sim.set("control.pattern", "e")     # validated like --set; from this step on
    result = sim.result()               # what was stepped, as a RunResult

At every step k = 0..K the controller evaluates u[k] at p[k], the metrics of
state p[k] are recorded (using what the controller computed), and, unless
k = K, the world is commanded p[k+1] = p[k] + u[k].  ``run`` is a loop over
the same stepper, with the progress bar, checkpoints and the stop request.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Self, cast

import numpy as np
from tqdm import tqdm

from . import kernels
from .config import HASH_CELLS, MAX_STEPS, NoiseConfig, Scenario, ScenarioError, fixed_fields
from .controller import Control, Controller, Geometry
from .laws.potentials import sqnorm
from .laws.user import LawError
from .metrics import COLUMNS, INT_COLUMNS, ContactReport, MetricsRecorder, Penetration, penetration
from .patterns import Laws
from .scene.shapes import extra_pieces
from .tables import Table
from .world import Contacts, World, check_engine_state

PARTS = ("controller", "engine", "contacts", "metrics", "stability")
#: columns of RunResult.part_times, by name
T_CONTROLLER, T_ENGINE, T_CONTACTS, T_METRICS, T_STABILITY = range(len(PARTS))
# the step loop times both threads for the metrics rows over ROW_TRIAL steps
# each, once every ROW_PERIOD steps (_Stepper._choose_row_thread)
ROW_TRIAL, ROW_PERIOD = 12, 400


# ------------------------------------------------------ argument checks
# Every public entry point checks its arguments once, on entry, before anything
# reaches pymunk or a compiled kernel (which trust the shapes they are given: a
# short array is read or written past its end).  Wrong types raise TypeError,
# bad values ValueError (ScenarioError for scenario fields), each one line
# naming the argument and the rule, in the words of colswarm.config.


def _is_int(value: object) -> bool:
    """An integer (a numpy integer too), not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _show_arg(value: object) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of dtype {value.dtype} and shape {value.shape}"
    text = " ".join(repr(value).split())  # one line
    return f"{type(value).__name__} {text[:37] + '...' if len(text) > 40 else text}"


def check_int(where: str, value: object, low: int, high: int | None = None) -> int:
    """``value`` as an int (numpy integers taken), ``low <= value <= high``."""
    rule = f"an integer >= {low}" + (f" and <= {high}" if high is not None else "")
    if not _is_int(value):
        raise TypeError(f"{where}: must be {rule}, got {_show_arg(value)}")
    v = int(value)  # type: ignore[call-overload]
    if v < low or (high is not None and v > high):
        raise ValueError(f"{where}: must be {rule}, got {v}")
    return v


def check_stride(where: str, value: object) -> int | None:
    """A stride in steps: None (the default), or an integer >= 1."""
    return None if value is None else check_int(where, value, 1)


def check_flag(where: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{where}: must be True or False, got {_show_arg(value)}")
    return bool(value)


def check_callable(where: str, value: object) -> Any:
    if value is not None and not callable(value):
        raise TypeError(f"{where}: must be a callable or None, got {_show_arg(value)}")
    return value


def check_positions(where: str, value: object, n: int, limit: float) -> np.ndarray:
    """Positions (n, 2) in d as a fresh C-contiguous float64 array: real numbers
    (no bools, strings or complex), finite, within +-limit (the engine's
    spatial hash)."""
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise TypeError(f"{where}: must be an array of shape ({n}, 2) of finite numbers, "
                        f"got {_show_arg(value)}")
    try:
        a = np.asarray(value)
        if a.dtype.kind not in "iufO":
            raise TypeError
        a = np.array(a, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{where}: must be an array of shape ({n}, 2) of finite numbers, got "
                        f"{_show_arg(value)}") from None
    if a.shape != (n, 2):
        raise ValueError(f"{where}: must have shape ({n}, 2) (one row [x, y] per robot of the "
                         f"scenario), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: must be finite numbers, got {int((~np.isfinite(a)).sum())} "
                         "nan or inf value(s)")
    if a.size and float(np.abs(a).max()) > limit:
        raise ValueError(f"{where}: coordinates must be within +-{limit:.3g} (the engine's "
                         f"spatial hash), got {float(np.abs(a).max()):.3g}")
    return a


def plain_value(value: object) -> object:
    """A value for the scenario's validators: numpy scalars as Python numbers,
    numpy arrays and tuples as lists (of Python numbers), recursively."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return plain_value(value.tolist())
    if isinstance(value, (list, tuple)):
        return [plain_value(v) for v in value]
    return value


def scenario_key(scenario: Scenario) -> str:
    """A SHA-256 of what decides a run's dynamics: the scenario without its
    name, description, steps and recording (a checkpoint keeps it, and a resume
    into another scenario is refused)."""
    import hashlib
    import json

    data = scenario.to_dict()
    for key in ("name", "description"):
        data.pop(key, None)
    data["run"] = {k: v for k, v in data["run"].items()
                   if k not in ("steps", "record_every", "checkpoint_every")}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


_RESUME_FLOATS = ("p", "prev_u", "rows", "frames", "stab_rows", "part_times", "step_wall",
                  "metrics/prev_p", "metrics/prev_dp")


def check_resume(state: object, scenario: Scenario, p0: np.ndarray, steps: int,
                 stability_every: int | None, stability_scope: str) -> dict[str, np.ndarray]:
    """A checkpoint's state (``Simulation.run(checkpoint=...)``) checked against
    the run that resumes it: every array the stepper reads, with its shape, its
    dtype and its range, the positions those the Simulation starts at, the
    step within the run, the same stability analysis, and (if the state says)
    the same scenario.  Returns the arrays; TypeError or ValueError otherwise,
    before anything of the Simulation changed."""
    out = _resume_arrays(state)
    n, nobs = scenario.n_robots, len(scenario.obstacles)
    k = _resume_step(out, scenario, steps)
    _check_resume_shapes(out, n, k)
    _check_resume_motion(out, n, k, p0)
    _check_resume_contacts(out, n, nobs)
    _check_resume_solver(out, n, k, stability_every, stability_scope)
    # the engine's contact state (World.engine_state): without it a resolve run
    # cannot go on exactly where robots touch (its impulses and bias velocities)
    engine = _sub(out, "engine/")
    if engine or (scenario.run.contacts == "resolve" and k > 0):
        check_engine_state(engine, n, nobs, scenario.run.contacts, where="run: resume",
                           pieces=extra_pieces(scenario.obstacles))
    return out


def _bad_resume(what: str) -> ValueError:
    """The ValueError of a checkpoint's state that does not fit the run."""
    return ValueError(f"run: resume: {what}")


def _resume_arrays(state: object) -> dict[str, np.ndarray]:
    """A checkpoint's state as a dict of number arrays (the floats the kernels
    read as contiguous float64); TypeError for anything else."""
    if not isinstance(state, Mapping):
        raise TypeError("run: resume: must be a checkpoint's state (the dict of arrays that "
                        f"run's checkpoint callback is given), got {_show_arg(state)}")
    out: dict[str, np.ndarray] = {}
    for key, value in state.items():
        if not isinstance(key, str):
            raise TypeError(f"run: resume: its keys must be strings, got {_show_arg(key)}")
        try:
            arr = np.asarray(value)
        except Exception:  # noqa: BLE001 - whatever it is, it is not an array
            raise TypeError(f"run: resume: {key} must be an array, got {_show_arg(value)}"
                            ) from None
        if key != "scenario_key" and arr.dtype.kind not in "biuf":
            raise TypeError(f"run: resume: {key} must be an array of numbers, got dtype "
                            f"{arr.dtype}")
        if key in _RESUME_FLOATS or key.startswith("solver/v_"):
            # the kernels and the world take float64 (another dtype would compile
            # another signature or be refused by numba)
            arr = np.ascontiguousarray(arr, dtype=np.float64)
        out[key] = arr
    return out


def _resume_step(out: dict[str, np.ndarray], scenario: Scenario, steps: int) -> int:
    """The state's step k, checked: every required array there, the same
    scenario (where the state names one), 0 <= k <= steps."""
    required = ("k", "p", "contacts_rr", "contacts_ro", "rows", "recorded", "frames", "stab_rows",
                "part_times", "step_wall", "metrics/lat_sign", "metrics/ever_near",
                "metrics/stall", "metrics/reversals")
    missing = [key for key in required if key not in out]
    if missing:
        raise _bad_resume(f"no {', '.join(missing)} (not a checkpoint's state)")
    key = out.get("scenario_key")
    if key is not None and (key.shape != () or str(key) != scenario_key(scenario)):
        raise _bad_resume("the state was made by a run of another scenario (its scenario_key "
                          "differs): resume it with the scenario that made it")
    kk = out["k"]
    if kk.shape != () or kk.dtype.kind not in "iu":
        raise _bad_resume(f"k must be an integer step, got {kk.dtype} {kk.shape}")
    k = int(kk)
    if not 0 <= k <= steps:
        raise _bad_resume(f"step k = {k} is outside this run's 0..{steps}")
    return k


def _check_resume_shapes(out: dict[str, np.ndarray], n: int, k: int) -> None:
    """The arrays' shapes for n robots at step k, their finiteness, the times
    (seconds >= 0) and the stability rows' whole columns."""
    from .metrics import COLUMNS as METRIC_COLUMNS

    shapes: dict[str, tuple[int, ...]] = {
        "p": (n, 2), "rows": (k, len(METRIC_COLUMNS)), "part_times": (k, len(PARTS)),
        "step_wall": (k,), "prev_u": (n, 2), "metrics/prev_p": (n, 2),
        "metrics/prev_dp": (n, 2), "metrics/lat_sign": (n,), "metrics/ever_near": (n,),
        "metrics/stall": (n,), "metrics/reversals": ()}
    for name, shape in shapes.items():
        if name in out and out[name].shape != shape:
            raise _bad_resume(f"{name} has shape {out[name].shape}, not {shape} (this run: "
                              f"{n} robots, step {k})")
    for name in ("p", "prev_u", "metrics/prev_p", "metrics/prev_dp", "frames"):
        if name in out and not np.all(np.isfinite(out[name])):
            raise _bad_resume(f"{name} is not finite")
    for name in ("part_times", "step_wall"):  # seconds
        if not np.all(np.isfinite(out[name]) & (out[name] >= 0)):
            raise _bad_resume(f"{name} holds a time that is not a finite number of seconds >= 0")
    stab = out["stab_rows"]
    if stab.size:  # (step, radius, largest real part, symmetric, iterations)
        whole = stab[:, [0, 3, 4]] if stab.ndim == 2 and stab.shape[1] == 5 else None
        if whole is None or not np.all(np.isfinite(whole)) or np.any(whole != np.round(whole)) \
                or np.any(whole < 0) or np.any(stab[:, 0] > k) or np.any(stab[:, 3] > 1):
            raise _bad_resume("stab_rows are not rows of (step <= k, radius, largest real "
                              "part, symmetric 0/1, iterations >= 0)")


def _check_resume_motion(out: dict[str, np.ndarray], n: int, k: int, p0: np.ndarray) -> None:
    """The previous step u[k - 1] there past step 0, the positions those the
    Simulation starts at, the recorded steps and their frames."""
    if k > 0 and "prev_u" not in out:
        raise _bad_resume(f"no prev_u (the step u[k - 1] of a state at step k = {k})")
    if not np.array_equal(out["p"], p0):
        raise _bad_resume("the Simulation must start at the state's positions (build it with "
                          "start_positions=state['p'])")
    rec, frames = out["recorded"], out["frames"]
    if rec.ndim != 1 or (rec.size and rec.dtype.kind not in "iu") \
            or frames.shape != (len(rec), n, 2) \
            or (len(rec) and (rec.min() < 0 or rec.max() >= max(k, 1)
                              or np.any(np.diff(rec) <= 0))):
        raise _bad_resume(f"recorded (steps, increasing, < k = {k}) and frames (recorded, {n}, "
                          "2) do not match")


def _check_resume_contacts(out: dict[str, np.ndarray], n: int, nobs: int) -> None:
    """The contact lists: index pairs (M, 2) of robots and of robot-obstacle."""
    for name, high in (("contacts_rr", (n, n)), ("contacts_ro", (n, nobs))):
        arr = out[name]
        if arr.ndim != 2 or arr.shape[1] != 2 or (arr.size and (
                arr.dtype.kind not in "iu" or arr.min() < 0 or arr[:, 0].max() >= high[0]
                or arr[:, 1].max() >= high[1])):
            raise _bad_resume(f"{name} is not a list of index pairs (M, 2) within {high}")


def _check_resume_solver(out: dict[str, np.ndarray], n: int, k: int,
                         stability_every: int | None, stability_scope: str) -> None:
    """The stability rows' shape and the solver's state against the run's
    stability analysis (on or off, its scope)."""
    stab = out["stab_rows"]
    if stab.ndim != 2 or stab.shape[1] != 5:
        raise _bad_resume(f"stab_rows has shape {stab.shape}, not (analysed steps, 5)")
    solver = {name for name in out if name.startswith("solver/")}
    if (bool(solver) or len(stab) > 0) and not stability_every:
        raise _bad_resume("the state was made with the stability analysis: give the run its "
                          "stability_every")
    if stability_every and k > 0 and not solver:
        raise _bad_resume("the state was made without the stability analysis: give no "
                          "stability_every")
    if solver and ("solver/best" in solver) != (stability_scope == "max"):
        raise _bad_resume("the state was made with stability_scope = "
                          f"{'max' if 'solver/best' in solver else 'all'!r}, this run asks for "
                          f"{stability_scope!r}")
    for name in solver:
        arr = out[name]
        if name.startswith("solver/v_") and (arr.ndim != 1 or len(arr) != 2 * n
                                             or not np.all(np.isfinite(arr))):
            raise _bad_resume(f"{name} is not a finite vector of {2 * n} (2 per robot)")
        if not name.startswith("solver/v_") and arr.shape != ():
            raise _bad_resume(f"{name} has shape {arr.shape}, not ()")


def initial_positions(scenario: Scenario) -> np.ndarray:
    """The formation's reference positions plus the scenario's Gaussian jitter (seeded)."""
    p = scenario.graph.reference.copy()
    f = scenario.formation
    if f.jitter > 0:
        rng = np.random.default_rng(f.seed)
        p += f.jitter * rng.standard_normal(p.shape)
    return p


def check_start_clear(scenario: Scenario, p: np.ndarray, ctrl: Controller) -> None:
    """In resolve mode no robot may start overlapping a segment, polyline or polygon (the
    engine would shoot it out at once): ScenarioError naming the obstacle."""
    for l, o in enumerate(scenario.obstacles):
        if o.shape == "circle":
            continue
        _, s, _ = ctrl.cores.offset(l, p, ctrl.po[l])  # (a polyline is not a polygon)
        bad = np.nonzero(s < scenario.robot.radius + o.radius)[0]
        if len(bad):
            raise ScenarioError(
                f"obstacles.{l}.vertices: with run.contacts = 'resolve' no robot may start "
                f"overlapping the {o.shape} (distance to its core >= robot.radius + radius "
                f"= {scenario.robot.radius + o.radius:g}), but {len(bad)} robot(s) do (robot "
                f"{int(bad[0])} at distance {float(s[bad[0]]):.3g}): move the obstacle or the "
                "formation")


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


def sensing_error(noise: NoiseConfig, k: int, n: int) -> np.ndarray:
    """nu[k] (n, 2): the robots' position-estimate errors at step k (``[noise]
    sensing``), from default_rng([seed, k, 0]): the same for a given seed and
    step whatever came before (a resumed run draws what it would have)."""
    rng = np.random.default_rng([noise.seed, k, 0])
    return noise.sensing * rng.standard_normal((n, 2))


def actuation_error(noise: NoiseConfig, k: int, n: int) -> np.ndarray:
    """The error (n, 2) added to the applied step u[k] (``[noise] actuation``),
    from default_rng([seed, k, 1])."""
    rng = np.random.default_rng([noise.seed, k, 1])
    return noise.actuation * rng.standard_normal((n, 2))


def control_at(ctrl: Controller, p: np.ndarray, k: int, noise: NoiseConfig) -> tuple[Control, Geometry]:
    """u[k]'s terms and the geometry at the true p[k].  With sensing noise every
    law but the target term is evaluated at the estimates p + nu[k] (README:
    Noise), ug at p; the geometry (metrics, stability) is the true one.  Moving
    obstacles are put where they are at step k first."""
    ctrl.move_obstacles(k)
    if noise.sensing <= 0:
        return ctrl(p)
    sensed, _ = ctrl(p + sensing_error(noise, k, len(p)))
    true, geom = ctrl(p)  # last: the geometry the next update() would start from
    return Control(sensed.uf, true.ug, sensed.uc, sensed.uo), geom


def _inline() -> Any:
    """colswarm.viz.inline (frames, videos and summaries for notebooks), by name:
    the one call of this layer into the presentation layer above it, so that a
    RunResult shows itself (docs/architecture.md)."""
    import importlib

    return importlib.import_module("colswarm.viz.inline")


class Diverged(RuntimeError):
    """The run produced a non-finite or runaway step.

    Raised by ``Simulation.step`` (and ``steps``) when u[k] is not finite or
    some robot's step ``|u_i[k]|`` exceeds ``run.max_step`` (in d), or the
    engine returns non-finite positions; the message names the step k, the
    robot (rank, file) and the term of u that blew up.  ``Simulation.run``
    catches it and returns a RunResult with ``status == "diverged"`` and the
    message.

    Examples
    --------
    >>> from colswarm import Diverged, Simulation, load_scenario
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> sc = sc.with_overrides({"run.max_step": 1e-9})   # any step is too large
    >>> r = Simulation(sc).run(steps=5)
    >>> r.status, r.steps_done, r.message[:20]
    ('diverged', 0, 'diverged at step 0: ')
    >>> Simulation(sc).step()
    Traceback (most recent call last):
    ...
    colswarm.simulate.Diverged: diverged at step 0: robot ... exceeds run.max_step = 1e-09 ...
    """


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
        "complete", "diverged", "interrupted" or "failed" (a user law of
        colswarm.laws.user raised or returned what cannot be used).
    message : str
        Why a run stopped early ("" when complete).
    detail : str
        Status "failed": the user law's own traceback ("" otherwise; the
        command line prints it with --debug).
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
        What the run was asked for (with the scenario, its content key):
        steps K, the frame stride (steps) and the stability stride (steps).
    stability_scope : str
        "all" (a stability row per analysed step) or "max" (rows only at the
        steps that can hold the run's largest radius; see ``Simulation.run``).
    manifest : dict or None
        The run folder's manifest.json, for a run read by ``load_run``.
    changes : list of dict
        The parameters changed between steps by ``Simulation.set``, each
        ``{"step": k, "key": dotted name, "value": new value}`` (the
        manifest's "changes"); empty for a plain run.
    contacts : ContactReport or None
        Contact validation: per obstacle and over all of them, the
        robot-steps with a robot's edge inside (clearance < 0) and with its
        centre inside, the robots ever inside, the deepest penetration with
        its step and robot, the steps with any robot inside; counted at every
        state, whatever ``record_every`` (colswarm.metrics.ContactReport; the
        run folder's contacts.csv).  None for a folder written before it.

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
    status: str  # "complete", "diverged", "interrupted" or "failed"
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
    # "all": a stability row per analysed step; "max": only the steps that can
    # hold the run's largest radius (colswarm.stability.MaxSpectrum)
    stability_scope: str = "all"
    # the manifest.json of a run read back from its folder (colswarm.load_run)
    manifest: dict[str, Any] | None = None
    # parameters changed between steps (Simulation.set): {"step", "key", "value"}
    changes: list[dict[str, object]] = field(default_factory=list)
    # status "failed": the user law's own traceback (LawError.detail), for --debug
    detail: str = ""
    # contact validation over every state (colswarm.metrics.ContactReport; the run
    # folder's contacts.csv); None for a folder written before it existed
    contacts: ContactReport | None = None

    def __post_init__(self) -> None:
        from .stability import STABILITY_COLUMNS

        if not isinstance(self.metrics, Table):
            self.metrics = Table(self.metrics, COLUMNS)
        if self.stability is not None and not isinstance(self.stability, Table):
            self.stability = Table(self.stability, STABILITY_COLUMNS)

    def __repr__(self) -> str:
        """One line: the scenario, the laws, the robots, the status and the steps
        (the records are attributes; a notebook shows ``_repr_html_``)."""
        return (f"RunResult({self.scenario.name!r}, {self.laws.label}, "
                f"{self.scenario.n_robots} robots, {self.status}, {self.steps_done} of "
                f"{self.steps_requested} steps, {len(self.frame_steps)} frames, "
                f"{self.contacts_mode})")

    def _repr_html_(self) -> str:
        return _inline().summary_html(self)

    def show(self, k: int | None = None, size: tuple[int, int] = (640, 368),
             trails: bool = True, field: bool = False) -> Any:
        """Frame ``k`` as an image, as colswarm's videos draw it.

        Parameters
        ----------
        k : int, optional
            A step: the recorded frame at or before it (default the last).
        size : (int, int)
            Pixels (multiples of 16).
        trails, field : bool
            The trails up to the frame; the obstacle potential's underlay.

        Returns
        -------
        colswarm.viz.inline.Frame
            ``rgb`` (H, W, 3) uint8 and ``k``; a notebook shows it, ``save(path)``
            writes a PNG.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> r = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3)).run(steps=10)
        >>> frame = r.show(4, size=(320, 192))
        >>> frame.k, frame.rgb.shape
        (4, (192, 320, 3))
        """
        return _inline().show(self, k, size=size, trails=trails, field=field)

    def animate(self, size: tuple[int, int] = (640, 368), fps: int = 30, stride: int = 1,
                trails: bool = True, field: bool = False) -> Any:
        """The recorded frames as an MP4 in memory, an inline video in a notebook.

        Parameters
        ----------
        size : (int, int)
            Pixels (multiples of 16).
        fps : int
            Frames per second.
        stride : int
            Every stride-th recorded frame (and the last).
        trails, field : bool
            The trails; the obstacle potential's underlay.

        Returns
        -------
        colswarm.viz.inline.Video
            ``data`` (the MP4's bytes) and ``frames``; a notebook shows it,
            ``save(path)`` writes the MP4.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> r = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3)).run(steps=10)
        >>> video = r.animate(size=(320, 192))
        >>> video.frames, video.data[4:8]
        (6, b'ftyp')
        """
        return _inline().animate(self, size=size, fps=fps, stride=stride, trails=trails,
                                 field=field)

    @property
    def steps_per_second(self) -> float:
        """Steps per second of wall time, ``steps_done / wall_time`` (nan if none measured).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> r = Simulation(sc).run(steps=4)
        >>> bool(r.steps_per_second > 0), r.steps_per_second == r.steps_done / r.wall_time
        (True, True)
        """
        return self.steps_done / self.wall_time if self.wall_time > 0 else float("nan")

    @property
    def timings(self) -> dict[str, float]:
        """Seconds spent in each part over the whole run, by part name.

        The parts are ``colswarm.simulate.PARTS``: the column sums of
        ``part_times`` (all 0 for a run read back from a folder).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> t = Simulation(sc).run(steps=4).timings
        >>> list(t)
        ['controller', 'engine', 'contacts', 'metrics', 'stability']
        >>> all(seconds >= 0 for seconds in t.values())
        True
        """
        return {p: float(t) for p, t in zip(PARTS, self.part_times.sum(axis=0))}

    def column(self, name: str) -> np.ndarray:
        """One column of the metrics (or of the stability records), by name.

        Parameters
        ----------
        name : str
            A name of ``colswarm.metrics.COLUMNS`` (e.g. "Vg",
            "min_obstacle_clearance"), or of the stability columns
            ("spectral_radius", ...).

        Returns
        -------
        ndarray, shape (steps_done + 1,), float64
            The column, one value per step k = 0..steps_done (lengths in d);
            a stability column has shape (analysed steps,).

        Raises
        ------
        KeyError
            Naming the valid columns, if ``name`` is none of them.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> r = Simulation(sc).run(steps=6, stability_every=3)
        >>> r.column("Vg").shape, r.column("spectral_radius").shape
        ((7,), (3,))
        >>> r.column("step").tolist()
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        >>> r.column("vg")
        Traceback (most recent call last):
        ...
        KeyError: "no column 'vg'; the columns are: step, formation_error_mean, ..."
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

        Raises
        ------
        ValueError
            For another ``which``, or "stability" of a run without
            stability records.
        ImportError
            Without pandas, saying how to install it.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> r = Simulation(sc).run(steps=4, stability_every=2)
        >>> df = r.to_dataframe()
        >>> df.shape == (5, len(r.metrics.columns) - 1), df.index.name
        (True, 'step')
        >>> str(df["contacts_robot_robot"].dtype)
        'int64'
        >>> r.to_dataframe("stability").index.tolist()
        [0, 2, 4]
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

    @property
    def obstacle_positions(self) -> np.ndarray:
        """The obstacles' centres at each recorded frame, shape (frames, c, 2), in d.

        p_o + k v at the frame's step k (``Scenario.obstacle_positions``):
        constant where no obstacle moves.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> r = Simulation(sc).run(steps=4)       # frames at k = 0, 2, 4
        >>> r.obstacle_positions.shape
        (3, 1, 2)
        >>> r.obstacle_positions[-1].tolist()     # obstacles.0 at (140, 190)
        [[140.0, 190.0]]
        """
        return self.scenario.obstacle_positions(self.frame_steps)

    def penetration(self) -> Penetration:
        """How far robots went into obstacles over the run (``colswarm.metrics.penetration``).

        Returns
        -------
        colswarm.metrics.Penetration
            The deepest overlap (d) and its step, the most robot centres
            inside an obstacle at once; ``.warning()`` is the run summary's
            warning line (None if no robot overlapped an obstacle).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> p = Simulation(sc).run(steps=4).penetration()  # 40 d from the obstacle
        >>> p.depth, p.depth_step, p.centres_inside, p.warning()
        (0.0, -1, 0, None)
        """
        return penetration(self.positions, self.frame_steps, self.metrics["step"],
                           self.metrics["min_obstacle_clearance"], self.scenario.obstacles,
                           self.obstacle_positions if self.scenario.moving else None)


def step_problem(k: int, control: Control, u: np.ndarray, bound: float,
                 controller: Controller, eta: np.ndarray | None = None,
                 noise: NoiseConfig | None = None) -> str | None:
    """None if the step u[k] is finite and within ``bound`` for every robot, else
    the message of the divergence: the step, the robot and the term of u that
    blew up.  With noise: ``eta`` is the actuation error added to the applied
    step ``u`` (a term like the others: named when it is the largest), and
    with sensing noise the message says that uf, uc, uo were evaluated at the
    position estimates."""
    norms = np.sqrt(sqnorm(u))
    finite = np.isfinite(norms)
    if finite.all() and norms.max() <= bound:
        return None
    i = int(np.argmin(finite)) if not finite.all() else int(np.argmax(norms))
    terms = {t: getattr(control, t)[i] for t in Control.TERMS}
    if eta is not None:
        terms["eta"] = eta[i]
    bad = [t for t, v in terms.items() if not np.all(np.isfinite(v))]
    if bad:
        term = bad[0]
        what = f"u is not finite ({term} = {terms[term].tolist()})"
    else:
        term = max(terms, key=lambda t: float(np.hypot(*terms[t])))
        size = float(np.hypot(*terms[term]))
        what = f"|u| = {norms[i]:.4g} exceeds run.max_step = {bound:g} "
        if eta is None:
            what += f"(largest term {term}, |{term}| = {size:.4g})"
        else:
            e = float(np.hypot(*eta[i]))
            without = float(np.hypot(*(u[i] - eta[i])))
            a = f"noise.actuation = {noise.actuation:g}" if noise is not None else "noise.actuation"
            if without <= bound:  # the step without its noise was within the bound
                term = "eta"
                what += (f"(caused by eta, the actuation noise of {a}: |eta| = {e:.4g}, the "
                         f"step without it |u - eta| = {without:.4g})")
            elif term == "eta":
                what += f"(largest term eta, the actuation noise of {a}, |eta| = {e:.4g})"
            else:
                what += (f"(largest term {term}, |{term}| = {size:.4g}; actuation noise of {a}: "
                         f"|eta| = {e:.4g})")
    if noise is not None and noise.sensing > 0 and term in ("uf", "uc", "uo"):
        what += (f" (with noise.sensing = {noise.sensing:g}: {term} was evaluated at the "
                 "robots' position estimates)")
    return f"diverged at step {k}: {controller.graph.label(i)}: {what}"


@dataclass(frozen=True)
class State:
    """The simulation at step k, as ``Simulation.state`` and ``step`` give it.

    Attributes
    ----------
    k : int
        The step.
    positions : ndarray, shape (N, 2), float64
        p[k], in world units (d).
    control : colswarm.controller.Control
        The four terms of u[k] of (9), each (N, 2), in d per step:
        ``uf`` (formation, (13)), ``ug`` (target, (15)), ``uc`` (robot
        repulsion, (17)), ``uo`` (obstacles, (26)); also as properties of
        the state itself.
    metrics : mapping of str to float
        The row of metrics.csv of state k, by column name.
    contacts : colswarm.world.Contacts
        The engine's contacts at p[k]: ``robot_robot`` (pairs, 2) and
        ``robot_obstacle`` (pairs, 2) index arrays.

    Examples
    --------
    >>> from colswarm import Simulation, load_scenario
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> st = Simulation(sc).state
    >>> st.k, st.positions.shape, st.uo.shape, st.metrics["step"]
    (0, (9, 2), (9, 2), 0.0)
    >>> st.positions[0].tolist()   # robot 0: head rank x = 99, left file y = 190 + 1
    [99.0, 191.0]
    """

    k: int
    positions: np.ndarray
    control: Control
    metrics: Mapping[str, float]
    contacts: Contacts

    @property
    def uf(self) -> np.ndarray:
        """The formation term of u[k], (13): shape (N, 2), in d per step.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> st = Simulation(sc).state   # the grid is exactly in formation at k = 0
        >>> st.uf.shape, bool((st.uf == 0).all())
        ((9, 2), True)
        """
        return self.control.uf

    @property
    def ug(self) -> np.ndarray:
        """The target term of u[k], (15): shape (N, 2), in d per step.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> st = Simulation(sc).state   # the target xg = 400 lies ahead, in +x
        >>> st.ug.shape, bool((st.ug[:, 0] > 0).all())
        ((9, 2), True)
        """
        return self.control.ug

    @property
    def uc(self) -> np.ndarray:
        """The robot-robot repulsion term of u[k], (17): shape (N, 2), in d per step.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> Simulation(sc).state.uc.shape
        (9, 2)
        """
        return self.control.uc

    @property
    def uo(self) -> np.ndarray:
        """The obstacle term of u[k], (26): shape (N, 2), in d per step.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> st = Simulation(sc).state   # the obstacle is 40 d ahead, beyond D = 10
        >>> st.uo.shape, bool((st.uo == 0).all())
        ((9, 2), True)
        """
        return self.control.uo

    @property
    def u(self) -> np.ndarray:
        """The whole step u[k] = uf + ug + uc + uo of (9): shape (N, 2), in d per step.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> st = Simulation(sc).state
        >>> bool((st.u == st.uf + st.ug + st.uc + st.uo).all())
        True
        """
        return self.control.u


class _Grow:
    """Rows of a fixed shape, growing by doubling when the number of steps is
    not known in advance (a run knows it: no growth there)."""

    def __init__(self, shape: tuple[int, ...], capacity: int, zero: bool = False):
        self.a = (np.zeros if zero else np.empty)((max(capacity, 1), *shape))
        self.zero = zero

    def ensure(self, n: int) -> np.ndarray:
        if n > len(self.a):
            grown = (np.zeros if self.zero else np.empty)((max(n, 2 * len(self.a)), *self.a.shape[1:]))
            grown[: len(self.a)] = self.a
            self.a = grown
        return self.a


class _Stepper:
    """The state of one run of a Simulation and the work of one step, shared by
    ``Simulation.run``, ``Simulation.step`` and the viewer.

    A step k -> k + 1 (``advance``) computes u[k], hands the engine its step in
    a thread (pipelined), records state k (``record``: contacts, metrics row,
    frame, stability) while the engine steps, evaluates the controller at the
    predicted p[k+1] and checks it against the engine.  ``record`` of the new
    state k + 1 is left to the next ``advance`` (where it overlaps the engine
    again) unless someone asks for it first (``Simulation.state``)."""

    def __init__(self, sim: Simulation, steps: int | None, record_every: int,
                 on_frame: Callable[[int, np.ndarray], None] | None,
                 stability_every: int | None, resume: dict[str, np.ndarray] | None,
                 stability_scope: str = "all"):
        sc = sim.scenario
        self.sim = sim
        self.scenario0 = sc
        self.K = steps
        self.every = record_every
        self.on_frame = on_frame
        self.stability_every = stability_every or None
        self.ctrl, self.world = sim.controller, sim.world
        n_frames = (steps // record_every + 2) if steps is not None else 16
        cap = steps + 1 if steps is not None else 64
        self.frames = _Grow((sc.n_robots, 2), n_frames)
        self.recorded: list[int] = []  # the step of each stored frame
        self.rows = _Grow((len(COLUMNS),), cap)
        self.part_times = _Grow((len(PARTS),), cap + 1, zero=True)  # seconds per step and part
        self.step_wall = _Grow((), cap + 1, zero=True)  # seconds of wall time per step
        self.n_rows = 0
        self.changes: list[dict[str, object]] = []
        p = self.world.positions()
        self.p = self.last_p = p
        # how far from the origin the robots are: a robot must never be stepped past
        # the engine's hash range (colswarm.config.HASH_CELLS), where pymunk hangs
        self.reach = max(float(p.max()), -float(p.min())) if p.size else 0.0
        self.contacts = self.world.query_contacts()
        self.prev_u: np.ndarray | None = None
        self.metrics = MetricsRecorder(self.ctrl, plain=sim.plain)
        self.k = 0
        self.stab_rows: list[tuple[float, ...]] = []
        self.solver: Any = None
        # "all" for a run without the analysis (nothing to scope)
        self.stability_scope = stability_scope if stability_every else "all"
        if stability_every:
            from .stability import MaxSpectrum, SpectrumSolver

            self.solver = MaxSpectrum() if stability_scope == "max" else SpectrumSolver()
        if resume is not None:
            self._resume(resume)
        self.k_start = self.k
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="colswarm-engine") \
            if sim.pipelined else None
        # the controller shares the stripes of its robot-robot sweep with the
        # engine thread once that is done with its step (Controller.helper)
        self.ctrl.helper = self.pool
        # (arbiters or contacts, positions, step) of the last engine step
        self.pending: list = []
        self.filter_in_engine = True
        self.row_in_engine = True  # the engine thread takes the metrics rows
        self.row_seconds = 0.0  # what the last metrics row took
        # which thread takes the rows is measured, not guessed (the two threads
        # share the memory bus and the GIL, so moving the row also slows or
        # speeds the other thread's work): each period of ROW_PERIOD steps
        # starts with ROW_TRIAL steps each way, then keeps the faster way
        self._row_walls: dict[bool, list[float]] = {True: [], False: []}
        self._worker_row: tuple[int, list[float], float] | None = None  # (k, row, seconds)
        self.control: Control | None = None
        self.geom: Geometry | None = None
        self.recorded_row = False  # row k is in self.rows
        self.failed: str | None = None  # why no further step can be taken
        self._key: str | None = None  # scenario_key(scenario0), on the first snapshot

    def _resume(self, resume: dict[str, np.ndarray]) -> None:
        k = int(resume["k"])
        if not np.array_equal(resume["p"], self.p) or (self.K is not None and k > self.K):
            raise ValueError("resume: the simulation must start at the state's positions "
                             "and the state must be within the run")
        self.k = k
        self.world.set_step(k)
        engine = _sub(resume, "engine/")
        if engine:  # the engine's contacts, impulses and bias velocities at step k
            self.world.restore_engine_state(engine)
        self.prev_u = resume.get("prev_u")
        self.contacts = Contacts(resume["contacts_rr"].astype(np.intp),
                                 resume["contacts_ro"].astype(np.intp))
        self.n_rows = k
        self.rows.ensure(k)[:k] = resume["rows"]
        self.recorded = [int(v) for v in resume["recorded"]]
        self.frames.ensure(len(self.recorded))[: len(self.recorded)] = resume["frames"]
        self.stab_rows = [tuple(r) for r in resume["stab_rows"]]
        self.part_times.ensure(k + 1)[:k] = resume["part_times"]
        self.step_wall.ensure(k + 1)[:k] = resume["step_wall"]
        self.metrics.set_state(_sub(resume, "metrics/"))
        if ("solver/best" in resume) != (self.stability_scope == "max") \
                and any(key.startswith("solver/") for key in resume):
            raise ValueError("resume: the state was made with stability_scope = "
                             f"{'max' if 'solver/best' in resume else 'all'!r}, this run asks "
                             f"for {self.stability_scope!r}")
        if self.solver is not None:
            self.solver.set_state(_sub(resume, "solver/"))
        self.last_p = self.metrics.prev_p if self.metrics.prev_p is not None else self.p

    # ------------------------------------------------------------- the parts
    def begin(self) -> None:
        """The controller at the first state (once)."""
        if self.control is None:
            t0 = time.perf_counter()
            self.control, self.geom = self._control_at(self.p, self.k)
            self.part_times.ensure(self.k + 1)[self.k, T_CONTROLLER] = time.perf_counter() - t0

    def _control_at(self, p: np.ndarray, k: int) -> tuple[Control, Geometry]:
        try:
            return control_at(self.ctrl, p, k, self.sim.scenario.noise)
        except LawError as e:  # a user law: say the step
            raise e.at_step(k) from None

    def engine(self, u: np.ndarray, filter_here: bool) -> tuple[np.ndarray, object, float, float]:
        """Step the engine and read its arbiters; filter them into the contacts
        here, or (filter_here False) later in the main thread while the engine
        takes its next step: whichever thread has time to spare."""
        world = self.world
        t = time.perf_counter()
        q = world.step(u)
        t_mid = time.perf_counter()
        ids = world.arbiters()
        found = world.contacts_from(ids, q) if filter_here else ids
        return q, found, t_mid - t, time.perf_counter() - t_mid

    def settle(self) -> Contacts:
        """The contacts of the current state (filtering them if the engine
        thread left that to this one)."""
        if self.pending:
            found, q, step = self.pending.pop()
            if isinstance(found, Contacts):
                self.contacts = found
            else:
                t = time.perf_counter()
                self.contacts = self.world.contacts_from(found, q,
                                                         self.world.obstacles_at(step + 1))
                self.part_times.a[step, T_CONTACTS] += time.perf_counter() - t
        return self.contacts

    def record(self) -> float:
        """Record state k (once): its contacts, its metrics row, its frame if
        due, its spectrum if due.  Returns the seconds spent settling the
        contacts (they count as contacts, not metrics)."""
        if self.recorded_row:
            return 0.0
        self.begin()
        k, p = self.k, self.p
        t1 = time.perf_counter()
        contacts = self.settle()
        t_settle = time.perf_counter() - t1
        assert self.geom is not None
        t_r = time.perf_counter()
        self._store_row(k, p, self.metrics(k, p, self.geom, contacts, self.prev_u))
        self.row_seconds = time.perf_counter() - t_r
        t_m, t2 = self._record_rest()
        pt = self.part_times.ensure(k + 1)
        pt[k, T_METRICS] += t_m - t1 - t_settle
        pt[k, T_STABILITY] += t2 - t_m
        self.step_wall.ensure(k + 1)[k] += t2 - t1
        return t_settle

    def _store_row(self, k: int, p: np.ndarray, row: list[float]) -> None:
        self.rows.ensure(k + 1)[k] = row
        self.n_rows, self.last_p, self.recorded_row = k + 1, p, True

    def _record_rest(self) -> tuple[float, float]:
        """The parts of record() besides the metrics row: the frame if due (and
        the on_frame callback), the spectrum if due; returns the clock before
        and after the spectrum."""
        k, p = self.k, self.p
        if k % self.every == 0 or k == self.K:
            self.frames.ensure(len(self.recorded) + 1)[len(self.recorded)] = p
            self.recorded.append(k)
            if self.on_frame is not None:
                self.on_frame(k, p)
        t_m = time.perf_counter()
        if self.solver is not None and k % self.stability_every == 0:  # type: ignore[operator]
            from .stability import linearise

            spec = self.solver(linearise(self.ctrl, p, self.geom))
            if spec is not None:  # None: skipped by MaxSpectrum (cannot be the maximum)
                self.stab_rows.append((k, spec.spectral_radius, spec.max_real,
                                       int(spec.symmetric), spec.iterations))
        return t_m, time.perf_counter()

    def _choose_row_thread(self, k: int, with_row: bool, wall: float) -> None:
        """Where the next steps' metrics rows go (``row_in_engine``): each
        ROW_PERIOD steps (counted from the run's first) begin with ROW_TRIAL
        steps with the row in the engine thread and ROW_TRIAL with it here,
        timed by this thread's wall clock per step (its wait for the engine
        included; the first two of each trial left out as the change-over);
        the rest of the period goes the faster way.  Only the clock depends
        on it: the row is the same in either thread."""
        i = (k - self.k_start) % ROW_PERIOD
        if i < 2 * ROW_TRIAL:
            if i % ROW_TRIAL >= 2:
                self._row_walls[with_row].append(wall)
            self.row_in_engine = i + 1 < ROW_TRIAL or i + 1 == 2 * ROW_TRIAL
            if i + 1 == 2 * ROW_TRIAL:
                there, here = self._row_walls[True], self._row_walls[False]
                if there and here:
                    self.row_in_engine = float(np.median(there)) <= float(np.median(here))
                self._row_walls = {True: [], False: []}

    def _join_row(self, job: Any, k: int, p: np.ndarray) -> None:
        """Wait for the engine thread's job (also after an error on this thread
        or in the engine) and store the metrics row of state k if it made it:
        the run's result holds every state it recorded, frame and row."""
        if not job.done():
            with contextlib.suppress(BaseException):  # the error raised here says enough
                job.result()
        made = self._worker_row
        if made is not None and made[0] == k and not self.recorded_row:
            self._store_row(k, p, made[1])
            self.part_times.a[k, T_METRICS] += made[2]
            self.row_seconds = made[2]

    def _metrics_then_engine(self, k: int, p: np.ndarray, geom: Geometry,
                             prev_u: np.ndarray | None, u: np.ndarray,
                             filter_here: bool) -> tuple:
        """The engine thread's work when it also takes the metrics row of state
        k: the contacts of state k (filtered here if the last step left them to
        this thread), the row from its inputs (p[k], the settled geometry, the
        contacts, u[k-1]: nothing that this thread's controller evaluation at
        k + 1 changes), kept in ``_worker_row``; then the engine step
        (:meth:`engine`)."""
        contacts = self.settle()  # its filtering counts as contacts (settle)
        t = time.perf_counter()
        row = self.metrics(k, p, geom, contacts, prev_u)
        self._worker_row = (k, row, time.perf_counter() - t)
        return self.engine(u, filter_here)

    def advance(self) -> None:
        """One step k -> k + 1, recording state k on the way; Diverged (with
        state k recorded) if u[k] or the engine's answer is not a step to take."""
        if self.failed is not None:
            raise Diverged(self.failed)
        self.begin()
        try:
            self._advance()
        except Diverged as e:
            self.failed = str(e)
            raise
        except BaseException:
            self.failed = f"interrupted during step {self.k}"
            raise

    def _take_u(self, k: int, p: np.ndarray, control: Control) -> tuple[np.ndarray, str | None]:
        """The step u[k] to apply (control.u, plus its actuation error where the
        scenario has one) and why it is not a step to take, None where it is:
        too long or not finite (step_problem), or a robot or a moving obstacle
        that would leave the engine's spatial hash."""
        sc, ctrl = self.sim.scenario, self.ctrl
        u = np.empty_like(p)
        fine = kernels.combine(control.uf, control.ug, control.uc, control.uo,
                               sc.run.max_step, u)  # u = control.u, checked
        eta = None
        if sc.noise.actuation > 0:  # the step applied: u[k] plus its error
            eta = actuation_error(sc.noise, k, len(u))
            u += eta
            fine = fine and bool(np.all(np.isfinite(u))) \
                and float(sqnorm(u).max(initial=0.0)) <= sc.run.max_step ** 2
        problem = None
        if not fine:
            problem = step_problem(k, control, u, sc.run.max_step, ctrl, eta, sc.noise)
        limit = sc.coord_limit
        if problem is None and self.reach + sc.run.max_step > limit \
                and float(np.abs(p + u).max()) > limit:  # rare: near the edge only
            problem = (f"diverged at step {k}: a robot would leave +-{limit:.3g} (runaway: "
                       "the engine's spatial hash cannot hold coordinates beyond "
                       f"{HASH_CELLS:.3g} cells of {sc.engine_cell:.3g})")
        if problem is None and ctrl.moving:
            far = np.abs(sc.obstacle_positions([k + 1])[0]).max(axis=1) + ctrl.R + ctrl.cores.reach
            if far.max() > limit:
                problem = (f"diverged at step {k}: obstacle {int(np.argmax(far))} (moving) would "
                           f"leave +-{limit:.3g} (the engine's spatial hash cannot hold it)")
        return u, problem

    def _submit_engine(self, k: int, p: np.ndarray, u: np.ndarray) -> tuple[Any, bool]:
        """Hand the engine thread its step k -> k + 1, and the metrics row of
        state k with it when that is the faster way (row_in_engine, measured:
        _choose_row_thread), computed there before the engine step from inputs
        that nothing changes meanwhile.  Returns the job and whether it takes
        the row."""
        assert self.pool is not None
        if not self.recorded_row and self.row_in_engine:
            assert self.geom is not None  # advance() ran begin()
            self._worker_row = None
            return self.pool.submit(self._metrics_then_engine, k, p, self.geom, self.prev_u, u,
                                    self.filter_in_engine), True
        return self.pool.submit(self.engine, u, self.filter_in_engine), False

    def _advance(self) -> None:
        """The step k -> k + 1 of advance: u[k] checked (_take_u), the engine's
        step (in its thread where pipelined: _submit_engine) while this thread
        records state k and evaluates the controller at the predicted p[k+1],
        then the controller corrected where the engine differs, and the
        seconds of each part."""
        sc, ctrl, world = self.sim.scenario, self.ctrl, self.world
        k, p, control = self.k, self.p, self.control
        assert control is not None
        t1 = time.perf_counter()
        u, problem = self._take_u(k, p, control)
        job = None
        with_row = False  # the engine thread takes the metrics row of state k too
        t_main = 0.0  # seconds this thread records state k while the engine thread works
        # grown before the engine thread may write into them (settling the contacts)
        pt = self.part_times.ensure(k + 2)
        self.step_wall.ensure(k + 2)
        if problem is None and self.pool is not None:
            # the engine steps k -> k + 1 in its thread while this one records
            # state k (the frame and the spectrum stay here) and evaluates the
            # controller at k + 1
            job, with_row = self._submit_engine(k, p, u)
        t_pre = time.perf_counter() - t1
        pt[k, T_METRICS] += t_pre  # computing and checking u counts with the metrics
        t_ctrl = 0.0
        try:
            if with_row:
                t1 = time.perf_counter()
                t_m, t2 = self._record_rest()
                pt[k, T_METRICS] += t_m - t1
                pt[k, T_STABILITY] += t2 - t_m
                self.step_wall.a[k] += t2 - t1
                t_main = t2 - t1
            else:
                self.record()
            if problem is not None:
                raise Diverged(problem)
            t1 = time.perf_counter()
            if job is not None:
                # Where no contact holds them back the engine puts the robots at
                # world.predict(p, u), bit for bit (in detect mode always: it
                # resolves nothing).  Evaluate the controller there while the
                # engine steps (pymunk and the kernels release the GIL), then
                # check the engine agrees.
                p_next = world.predict(p, u)
                t3 = time.perf_counter()
                next_control, next_geom = self._control_at(p_next, k + 1)
                t_ctrl = time.perf_counter() - t3
                p_eng, ids, t_eng, t_con = job.result()
                same, finite = kernels.same_and_finite(p_next, p_eng)
                p_next = p_eng
            else:
                p_next, ids, t_eng, t_con = self.engine(u, True)
                same, finite = False, bool(np.all(np.isfinite(p_next)))
        finally:
            if with_row:  # also after an error here or there: row k is kept if it was made
                self._join_row(job, k, p)
        if not finite:
            raise Diverged(f"diverged at step {k}: the engine returned non-finite positions")
        self.reach = max(float(p_next.max()), -float(p_next.min()))
        if not same:  # no prediction, or a contact was resolved
            t3 = time.perf_counter()
            if job is not None and sc.noise.sensing <= 0:  # only the robots held back differ
                next_control, next_geom = ctrl.update(p_next, next_control, next_geom,
                                                       in_place=True)
            else:
                next_control, next_geom = self._control_at(p_next, k + 1)
            t_ctrl += time.perf_counter() - t3
        pt = self.part_times.a
        pt[k, T_ENGINE], pt[k, T_CONTACTS] = t_eng, t_con
        # the contacts go to the thread that waited for the other last step: the
        # seconds of each at this step (here, computing u, recording state k --
        # the frame, the spectrum, the row when it stayed here -- and the
        # controller; there, the row when it went there and the engine)
        here = (t_pre + t_main if with_row else pt[k, T_METRICS] + pt[k, T_STABILITY]) + t_ctrl
        there = (self.row_seconds if with_row else 0.0) + t_eng + t_con
        self.filter_in_engine = there < here
        self.pending.append((ids, p_next, k))
        pt[k + 1, T_CONTROLLER] = t_ctrl
        self.step_wall.a[k] += t_pre + time.perf_counter() - t1
        if job is not None:
            self._choose_row_thread(k, with_row, float(self.step_wall.a[k]))
        self.prev_u, self.p = u, p_next
        self.control, self.geom = next_control, next_geom
        self.k = k + 1
        self.recorded_row = False

    def state(self) -> State:
        self.record()
        assert self.control is not None
        row = self.rows.a[self.k]
        return State(self.k, self.p, self.control, dict(zip(COLUMNS, row.tolist())),
                     self.contacts)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The full state at the top of step k (before its row is recorded), for
        a checkpoint that ``Simulation.run(resume=...)`` continues from."""
        if self.recorded_row or self.changes:
            raise RuntimeError("a checkpoint is taken at the top of a step of a run "
                               "without parameter changes")
        k = self.k
        self.settle()
        state: dict[str, np.ndarray] = {
            "k": np.array(k), "p": self.p, "contacts_rr": self.contacts.robot_robot,
            "contacts_ro": self.contacts.robot_obstacle, "rows": self.rows.a[:k],
            "recorded": np.array(self.recorded, dtype=np.int64),
            "frames": self.frames.a[: len(self.recorded)],
            "stab_rows": np.array(self.stab_rows, dtype=float).reshape(-1, 5),
            "part_times": self.part_times.a[:k], "step_wall": self.step_wall.a[:k],
            # which scenario made it (a resume into another is refused: check_resume)
            "scenario_key": np.array(self._scenario_key()),
        }
        if self.prev_u is not None:
            state["prev_u"] = self.prev_u
        for prefix, part in (("metrics/", self.metrics), ("solver/", self.solver)):
            if part is not None:
                state.update({prefix + key: v for key, v in part.get_state().items()})
        # what the engine keeps between steps (World.engine_state): a resolve run
        # resumes bit for bit where contacts persist
        state.update({"engine/" + key: v for key, v in self.world.engine_state().items()})
        return state

    def _scenario_key(self) -> str:
        if self._key is None:
            self._key = scenario_key(self.scenario0)
        return self._key

    def swap_controller(self, ctrl: Controller) -> None:
        """New laws or parameters from the current step on: state k keeps the
        row recorded under the old ones; u[k] is evaluated afresh."""
        self.record()
        self.ctrl.helper = None
        self.ctrl = ctrl
        self.ctrl.helper = self.pool
        self.metrics.ctrl = ctrl
        t0 = time.perf_counter()
        self.control, self.geom = self._control_at(self.p, self.k)
        self.part_times.a[self.k, T_CONTROLLER] += time.perf_counter() - t0

    def close(self) -> None:
        if self.pool is not None:
            if self.ctrl.helper is self.pool:
                self.ctrl.helper = None
            self.pool.shutdown(wait=True)
            self.pool = None

    def result(self, status: str, message: str, wall: float) -> RunResult:
        n_rows, recorded = self.n_rows, list(self.recorded)
        frames = self.frames.a
        # a run that stopped early keeps the frame of the last state it recorded
        if n_rows and (not recorded or recorded[-1] != n_rows - 1):
            frames = self.frames.ensure(len(recorded) + 1)
            frames[len(recorded)] = self.last_p
            recorded.append(n_rows - 1)
        if self.K is None:
            frames = frames[: len(recorded)].copy()  # the stepper may go on
        return RunResult(
            scenario=self.scenario0,
            laws=self.scenario0.laws(),
            contacts_mode=self.scenario0.run.contacts,
            positions=frames[: len(recorded)],
            frame_steps=np.array(recorded, dtype=np.int64),
            metrics=self.rows.a[:n_rows].copy() if self.K is None else self.rows.a[:n_rows],
            status=status,
            message=message,
            steps_done=max(n_rows - 1, 0),
            wall_time=wall,
            part_times=self.part_times.a[:n_rows],
            step_wall=self.step_wall.a[:n_rows],
            stability=np.array(self.stab_rows, dtype=float).reshape(-1, 5)
            if self.solver else None,
            steps_requested=self.K if self.K is not None else max(n_rows - 1, 0),
            record_every=self.every,
            stability_every=self.stability_every,
            stability_scope=self.stability_scope,
            changes=list(self.changes),
            contacts=self.metrics.contacts.report(),
        )


class Simulation:
    """A scenario with its laws, controller and pymunk world, ready to run.

    All at once (``run``) or step by step (``step``, ``steps``, ``state``,
    ``set``, then ``result``).  The robots start at the grid's reference
    positions plus the scenario's seeded jitter.

    Parameters
    ----------
    scenario : Scenario
        What to run (``load_scenario``, ``Scenario.with_overrides``).
    pattern : {"a", "b", "c", "d", "e"}, optional
        The paper's pattern (``colswarm.PATTERNS``), instead of
        ``control.pattern``; folded into the scenario the result keeps.
    contacts : {"detect", "resolve"}, optional
        Instead of ``run.contacts``: "detect" counts contacts only (the
        paper's ideal dynamics), "resolve" lets the engine push robots apart.
    pipelined : bool
        Overlap the engine step with the next controller evaluation (two
        threads; the same records either way).
    start_positions : ndarray, shape (N, 2), optional
        Initial positions p[0] in d (e.g. a checkpoint's ``"p"`` to resume).
    plain : bool
        Use the plain numpy reference of the controller and metrics instead
        of the compiled kernels (for tests; several times slower).
    stability_every : int, optional
        The stride E (steps) of the stability analysis for the step-by-step
        interface (``run`` takes its own).

    Raises
    ------
    ScenarioError
        For a pattern or contact mode that is not one, or parameters that
        make a law degenerate, naming the field.
    TypeError, ValueError
        For an argument of the wrong type, or ``start_positions`` that are not
        (N, 2) finite real numbers within the engine's range; checked before
        anything is built.  A Simulation cannot be pickled (TypeError): pickle
        its ``scenario``, or a RunResult.

    Examples
    --------
    >>> from colswarm import Simulation, load_scenario
    >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
    >>> sim = Simulation(sc, pattern="a", contacts="resolve")
    >>> sim.scenario.control.pattern, sim.contacts_mode, sim.laws.label, sim.k
    ('a', 'resolve', '(a) conventional', 0)
    >>> r = sim.run(steps=4)
    >>> r.scenario.control.pattern, r.positions.shape   # frames at k = 0, 2, 4
    ('a', (3, 9, 2))
    """

    def __init__(self, scenario: Scenario, pattern: str | None = None, contacts: str | None = None,
                 pipelined: bool = True, start_positions: np.ndarray | None = None,
                 plain: bool = False, stability_every: int | None = None):
        # not yet built: what close(), __del__-time finalisers or a failed
        # constructor may look at
        self._stepper: _Stepper | None = None
        self._busy: str | None = None  # "run" while run() is running (its callbacks)
        self._ran = False  # run() took this Simulation's world through its steps
        # every argument checked before anything is built (the compiled kernels
        # and pymunk trust the shapes they are given)
        if not isinstance(scenario, Scenario):
            raise TypeError("Simulation: scenario must be a Scenario (colswarm.load_scenario, "
                            f"Scenario.from_dict), got {_show_arg(scenario)}")
        for name, value in (("pattern", pattern), ("contacts", contacts)):
            if value is not None and not isinstance(value, str):
                raise TypeError(f"Simulation: {name} must be a string or None, got "
                                f"{_show_arg(value)}")
        pipelined = check_flag("Simulation: pipelined", pipelined)
        plain = check_flag("Simulation: plain", plain)
        stability_every = check_stride("Simulation: stability_every", stability_every)
        # the pattern and contact mode are folded into the scenario, so that the
        # scenario a run keeps (and its manifest records) is exactly what ran
        over: dict[str, object] = {}
        if pattern is not None and pattern != scenario.control.pattern:
            over["control.pattern"] = str(pattern)
        if contacts is not None and contacts != scenario.run.contacts:
            over["run.contacts"] = str(contacts)
        if over:
            scenario = scenario.with_overrides(over, source="Simulation")
        p0 = initial_positions(scenario) if start_positions is None else check_positions(
            "Simulation: start_positions", start_positions, scenario.n_robots,
            scenario.coord_limit)
        self.scenario = scenario
        self.laws = scenario.laws()
        self.contacts_mode = scenario.run.contacts
        # plain: the numpy reference of the controller and metrics instead of the
        # compiled kernels (for the tests; several times slower)
        self.plain = plain
        self.controller = Controller(scenario, self.laws, plain=plain)
        self.p0 = p0
        # resolve mode: no robot may start inside a segment or polygon.  Positions
        # given (start_positions) are checked when a run starts from them, not when
        # it resumes a checkpoint there: a resolve run's robots touch the obstacles
        # (by up to the engine's collision slop), and the state says how they do
        self._clear_pending = self.contacts_mode == "resolve"
        if self._clear_pending and start_positions is None:
            check_start_clear(scenario, self.p0, self.controller)
            self._clear_pending = False
        # overlap the engine step with the next controller evaluation
        self.pipelined = pipelined
        # the stepper's stability stride (step/steps/state; run takes its own)
        self.stability_every = stability_every
        self.world = World(
            self.p0,
            scenario.robot.radius,
            self.controller.po,
            self.controller.R,
            contacts=self.contacts_mode,
            substeps=scenario.run.substeps,
            cell=scenario.engine_cell,
            obstacle_motion=(lambda k: scenario.obstacle_positions([k])[0])
            if scenario.moving else None,
            moving=[l for l, o in enumerate(scenario.obstacles) if o.moving],
            cores=self.controller.cores,
        )
        if self.controller.user_weight or self.controller.user_potential:
            self._try_user_laws()
        self._t_created = time.perf_counter()

    def _try_user_laws(self) -> None:
        """Your own laws (colswarm.laws.user) evaluated once at the start
        positions, so that a law that raises or returns what cannot be used
        there is a ScenarioError before the run (nothing recorded yet, nothing
        written) rather than a run that fails at its first step."""
        try:
            self.controller(self.p0)
        except LawError as e:
            raise ScenarioError(f"{e} (at the start positions, before the run)") from e

    def __repr__(self) -> str:
        """One line: the scenario, the laws, the robots and the step reached."""
        return (f"Simulation({self.scenario.name!r}, {self.laws.label}, "
                f"{self.scenario.n_robots} robots, {self.contacts_mode}, step {self.k})")

    def _repr_html_(self) -> str:
        """The scenario's summary and the current state drawn (a notebook)."""
        return _inline().simulation_html(self)

    def __reduce_ex__(self, protocol: object) -> Any:
        raise TypeError("a Simulation cannot be pickled or copied (it holds a pymunk world, "
                        "compiled kernels' buffers and an engine thread): pickle its scenario "
                        "(sim.scenario) and build a new Simulation from it, or pickle a "
                        "RunResult (sim.run(), sim.result())")

    def _idle(self, what: str) -> None:
        """Refuse a call made from inside run() (its on_frame, checkpoint or stop
        callback): the run's stepper would not see it, or it would step the
        world under the run."""
        if self._busy is not None:
            raise RuntimeError(f"Simulation.{what} cannot be called from inside run() (its "
                               "on_frame, checkpoint or stop callback); use step()/steps() "
                               "and set() between steps, or a new Simulation")

    def _fresh(self, what: str) -> None:
        """Refuse the step-by-step interface after run(): run() took the world
        through its steps, so the stepper would start from its last state as k = 0."""
        self._idle(what)
        if self._ran:
            raise RuntimeError(f"Simulation.{what}: this Simulation already ran (run() took "
                               "its world through the steps): build a new Simulation")

    def _check_start_clear(self) -> None:
        """check_start_clear of the start positions given (start_positions), once,
        for a run that starts from them (not one that resumes a checkpoint)."""
        if self._clear_pending:
            check_start_clear(self.scenario, self.p0, self.controller)
            self._clear_pending = False

    # ------------------------------------------------------------- stepwise
    def _live(self, what: str = "state") -> _Stepper:
        self._fresh(what)
        if self._stepper is None:
            self._check_start_clear()
            self._stepper = _Stepper(self, None, self.scenario.run.record_every, None,
                                     self.stability_every, None)
        return self._stepper

    @property
    def k(self) -> int:
        """The current step k of the step-by-step interface (0 before the first step).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sim = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3))
        >>> before = sim.k
        >>> _ = sim.step()
        >>> before, sim.k
        (0, 1)
        >>> sim.close()
        """
        return self._stepper.k if self._stepper is not None else 0

    @property
    def state(self) -> State:
        """The State at the current step k (its metrics row is computed on first use).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sim = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3))
        >>> st = sim.state
        >>> st.k, st.positions.shape, st.metrics["step"]
        (0, (9, 2), 0.0)
        >>> st.positions[:3, 1].tolist()   # the head rank's files, y = 190 + 1, 190, 190 - 1
        [191.0, 190.0, 189.0]
        >>> sim.close()
        """
        return self._live().state()

    def step(self) -> State:
        """One step k -> k + 1: command p[k + 1] = p[k] + u[k] and return the new state.

        In "resolve" mode the engine may hold robots back from p[k] + u[k]
        where they touch; in "detect" mode p[k + 1] is p[k] + u[k].

        Returns
        -------
        State
            The state at k + 1 (positions (N, 2) in d, u[k + 1]'s terms,
            its metrics row, contacts).

        Raises
        ------
        Diverged
            If u[k] is not finite or too large (the message says the step,
            the robot and the term), and at every later call.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sim = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3))
        >>> p0, u0 = sim.state.positions.copy(), sim.state.u.copy()
        >>> st = sim.step()
        >>> st.k, st.metrics["step"]
        (1, 1.0)
        >>> bool(abs(st.positions - (p0 + u0)).max() < 1e-9)   # detect mode: the integrator
        True
        >>> sim.close()
        """
        self._live("step").advance()
        return self.state

    def steps(self, count: int) -> Iterator[State]:
        """Take ``count`` steps, yielding the state after each.

        Parameters
        ----------
        count : int
            How many steps (k -> k + count).

        Yields
        ------
        State
            The state at k + 1, k + 2, ..., k + count.

        Raises
        ------
        TypeError, ValueError
            At the call (not at the first step) for a count that is not an
            integer 0..10,000,000.
        Diverged
            As ``step``.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> with Simulation(load_scenario("scenarios/stability.toml").resized(3, 3)) as sim:
        ...     [st.k for st in sim.steps(3)] + [st.k for st in sim.steps(2)]
        [1, 2, 3, 4, 5]
        """
        count = check_int("Simulation.steps: count", count, 0, MAX_STEPS)
        self._fresh("steps")
        return self._steps(count)

    def _steps(self, count: int) -> Iterator[State]:
        for _ in range(count):
            yield self.step()

    def set(self, key: str, value: object) -> None:
        """Change a scenario parameter by dotted name from the current step on.

        u[k] and every later step use it.  Recorded in ``RunResult.changes``
        (the manifest's "changes") with the step.

        Parameters
        ----------
        key : str
            A dotted scenario field (``control.pattern``, ``obstacles.0.ko``,
            ``control.theta_s``, ...).  Fields that shape the world
            (formation.*, robot.*, run.contacts, run.substeps, an
            obstacle's x, y, radius, ...) cannot change.
        value : object
            Its new value, validated like ``--set`` (in the field's unit).

        Raises
        ------
        TypeError
            For a key that is not a string.
        ScenarioError
            For a bad value, an unknown or a fixed field, naming the field
            (numpy scalars are taken as the Python numbers they hold).
        RuntimeError
            From inside ``run()``'s callbacks (the run would not see the
            change), or after ``run()``.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sim = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3), pattern="a")
        >>> _ = list(sim.steps(2))
        >>> sim.set("control.pattern", "e")
        >>> sim.laws.label, sim.result().changes
        ('(e) proposed 1 + 2', [{'step': 2, 'key': 'control.pattern', 'value': 'e'}])
        >>> sim.set("formation.ranks", 4)
        Traceback (most recent call last):
        ...
        colswarm.config.ScenarioError: set: formation.ranks: fixed once the world is built ...
        >>> sim.close()
        """
        if not isinstance(key, str):
            raise TypeError(f"set: key must be a string (a dotted scenario field such as "
                            f"'control.eps'), got {_show_arg(key)}")
        key = str(key)
        value = plain_value(value)  # numpy scalars as Python numbers
        self._fresh("set")
        fixed = fixed_fields(key, value)  # Spec.fixed of the fields (config)
        if fixed:
            raise ScenarioError(f"set: {fixed[0]}: fixed once the world is built (it places "
                                "robots or obstacles in the engine); start a new Simulation")
        sc = self.scenario.with_overrides({key: value}, source="set")
        laws = sc.laws()
        ctrl = Controller(sc, laws, plain=self.plain)  # rejects degenerate parameters
        st = self._live("set")
        self.scenario, self.laws, self.controller = sc, laws, ctrl
        st.swap_controller(ctrl)
        st.changes.append({"step": st.k, "key": key, "value": value})

    def result(self) -> RunResult:
        """What the step-by-step interface has stepped so far, as a RunResult.

        For ``write_run`` or the plots: frames every ``run.record_every``
        steps and the current one; the metrics of every step k = 0..k now.

        Returns
        -------
        RunResult
            ``status`` "complete" (or "diverged" after a Diverged step),
            ``steps_done`` the current k, ``positions`` (frames, N, 2).

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)  # record_every = 2
        >>> with Simulation(sc) as sim:
        ...     _ = list(sim.steps(5))
        ...     r = sim.result()
        >>> r.status, r.steps_done, r.frame_steps.tolist(), r.positions.shape
        ('complete', 5, [0, 2, 4, 5], (4, 9, 2))
        """
        st = self._live("result")
        st.record()
        status = "diverged" if st.failed else "complete"
        return st.result(status, st.failed or "", time.perf_counter() - self._t_created)

    def close(self) -> None:
        """End the engine thread of the step-by-step interface (``run`` ends its own).

        A Simulation is also a context manager that closes on exit.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sim = Simulation(load_scenario("scenarios/stability.toml").resized(3, 3))
        >>> _ = sim.step()
        >>> sim.close()
        >>> sim.result().steps_done   # what was stepped stays readable
        1
        """
        self._idle("close")
        if self._stepper is not None:
            self._stepper.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ run
    def run(
        self,
        steps: int | None = None,
        record_every: int | None = None,
        progress: bool = False,
        on_frame: object = None,
        stability_every: int | None = None,
        stability_scope: str = "all",
        checkpoint: Callable[[dict[str, np.ndarray]], None] | None = None,
        checkpoint_every: int | None = None,
        checkpoint_seconds: float | None = None,
        resume: dict[str, np.ndarray] | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> RunResult:
        """Run K steps from the first state and return the records.

        At every step k = 0..K the metrics of p[k] are recorded; a divergence
        or an interruption ends the run early (its status says which), it
        does not raise.

        Parameters
        ----------
        steps : int, optional
            K, the number of steps (default: ``run.steps``).
        record_every : int, optional
            Keep every K-th position frame (default: ``run.record_every``);
            the last state is always kept.
        progress : bool
            Show a tqdm progress bar.
        on_frame : callable, optional
            ``on_frame(k, p)`` for every recorded frame, p (N, 2) in d (the
            video writer uses it).
        stability_every : int, optional
            E: the spectrum of A[k] (``colswarm.stability``) at every E-th
            step, in ``RunResult.stability``.
        stability_scope : {"all", "max"}
            "all" (default): every analysed step gets its spectrum (Fig. 11).
            "max": only the run's largest spectral radius is wanted (Table 2):
            every analysed step gets a cheap upper bound of its radius and
            the eigensolver runs only where that bound reaches the largest
            radius solved so far (``colswarm.stability.MaxSpectrum``); the
            maximum is exact, the other steps get no row (and for
            non-symmetric A, pattern (c), ``max_real`` is the real part of the
            largest-|lambda| eigenvalue, not a second solve).
        checkpoint : callable, optional
            ``checkpoint(state)`` is called with the full state (a dict of
            arrays) at the top of a step, every ``checkpoint_every`` steps or
            ``checkpoint_seconds`` of wall time, and when ``stop()`` returns
            True.
        checkpoint_every : int, optional
            Steps between checkpoints.
        checkpoint_seconds : float, optional
            Seconds of wall time between checkpoints.
        resume : dict of ndarray, optional
            A checkpoint's state to continue from (the Simulation must have
            been built with ``start_positions=state["p"]``): the same
            records as an uninterrupted run, bit for bit, in either contact
            mode (the state carries the engine's contacts in resolve mode).
        stop : callable, optional
            ``stop()`` is asked before each step; True ends the run there,
            "interrupted" (after a last checkpoint).

        Returns
        -------
        RunResult
            ``positions`` (frames, N, 2) in d, ``metrics`` (K + 1 rows),
            ``stability`` (one row per analysed step) or None, ``status``
            "complete", "diverged" or "interrupted".

        Raises
        ------
        TypeError, ValueError
            For an argument of the wrong type or out of range (steps an
            integer 0..10,000,000, the strides integers >= 1 or None, the
            callbacks callables, ``checkpoint_seconds`` a finite number > 0),
            or a ``resume`` state that is not a checkpoint of this scenario
            and run (its arrays' keys, shapes, dtypes and ranges, its
            positions, its stability analysis), one line naming it; before
            anything is stepped.
        RuntimeError
            If this Simulation was already stepped (``step``/``steps``) or
            ran, or when called from inside one of its own run's callbacks.

        Examples
        --------
        >>> from colswarm import Simulation, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 3)
        >>> r = Simulation(sc).run(steps=6, record_every=3, stability_every=2)
        >>> r.status, r.frame_steps.tolist(), len(r.metrics), r.stability["step"].tolist()
        ('complete', [0, 3, 6], 7, [0.0, 2.0, 4.0, 6.0])
        >>> states = []
        >>> r = Simulation(sc).run(steps=6, checkpoint=states.append, checkpoint_every=100,
        ...                        stop=lambda: True)
        >>> r.status, r.message, r.steps_done, int(states[0]["k"])
        ('interrupted', 'interrupted after step 0', 0, 1)

        (Step 0 -> 1 was taken, then ``stop()`` ended the run: its records
        hold state 0, the checkpoint the top of step 1, where a resumed run
        goes on.)
        """
        self._idle("run")
        if self._stepper is not None:
            raise RuntimeError("run() starts from the first state: this Simulation was already "
                               "stepped (use step()/steps() and result(), or a new Simulation)")
        if self._ran:
            raise RuntimeError("run() starts from the first state: this Simulation already ran "
                               "(its world is at the last state): build a new Simulation")
        sc = self.scenario
        K = sc.run.steps if steps is None else check_int("run: steps", steps, 0, MAX_STEPS)
        every = check_stride("run: record_every", record_every) or sc.run.record_every
        progress = check_flag("run: progress", progress)
        frame_callback = check_callable("run: on_frame", on_frame)
        stability_every = check_stride("run: stability_every", stability_every)
        if not isinstance(stability_scope, str) or stability_scope not in ("all", "max"):
            raise ValueError(f"run: stability_scope: must be 'all' or 'max', got "
                             f"{_show_arg(stability_scope)}")
        stability_scope = str(stability_scope)
        checkpoint = check_callable("run: checkpoint", checkpoint)
        checkpoint_every = check_stride("run: checkpoint_every", checkpoint_every)
        if checkpoint_seconds is not None:
            if not isinstance(checkpoint_seconds, (int, float, np.integer, np.floating)) \
                    or isinstance(checkpoint_seconds, (bool, np.bool_)):
                raise TypeError("run: checkpoint_seconds: must be a finite number > 0 or None, "
                                f"got {_show_arg(checkpoint_seconds)}")
            checkpoint_seconds = float(checkpoint_seconds)
            if not (np.isfinite(checkpoint_seconds) and checkpoint_seconds > 0):
                raise ValueError("run: checkpoint_seconds: must be a finite number > 0 or None, "
                                 f"got {checkpoint_seconds}")
        stop = check_callable("run: stop", stop)
        if resume is not None:
            resume = check_resume(resume, sc, self.p0, K, stability_every, stability_scope)
        else:
            self._check_start_clear()
        need, free = memory_needed(sc, K, every), available_memory()
        if free is not None and need > free:
            raise ValueError(f"run: steps: the run would keep about {need / 2**30:.1f} GiB of "
                             f"records in memory ({K + 1} steps, a frame every {every} of "
                             f"{sc.n_robots} robots), but {free / 2**30:.1f} GiB is available "
                             "(raise record_every or lower steps)")
        self._busy = "run"
        try:
            self._ran = True
            return self._run(K, every, progress, frame_callback, stability_every, stability_scope,
                             checkpoint, checkpoint_every, checkpoint_seconds, resume, stop)
        finally:
            self._busy = None

    def _run(self, K: int, every: int, progress: bool,
             on_frame: Callable[[int, np.ndarray], None] | None, stability_every: int | None,
             stability_scope: str, checkpoint: Callable[[dict[str, np.ndarray]], None] | None,
             checkpoint_every: int | None, checkpoint_seconds: float | None,
             resume: dict[str, np.ndarray] | None, stop: Callable[[], bool] | None) -> RunResult:
        sc = self.scenario
        st = _Stepper(self, K, every, on_frame, stability_every, resume, stability_scope)
        k_start = st.k_start
        status, message, detail = "complete", "", ""
        bar = tqdm(total=K, initial=k_start, disable=not progress, unit="step", mininterval=0.5,
                   desc=f"{sc.name} {self.laws.label}", leave=False)
        t_start = t_checkpoint = time.perf_counter()
        try:
            st.begin()
            # the first evaluation waited for the kernels' compilation (seconds on a
            # machine's first run): the bar's rate and ETA count from here
            bar.reset(total=K)
            bar.initial = bar.n = k_start
            bar.refresh()
            while st.k < K:
                if st.k > k_start:
                    if stop is not None and stop():
                        status, message = "interrupted", f"interrupted after step {st.k - 1}"
                        if checkpoint is not None:
                            checkpoint(st.snapshot())
                        break
                    if checkpoint is not None and (
                            (checkpoint_every and st.k % checkpoint_every == 0)
                            or (checkpoint_seconds
                                and time.perf_counter() - t_checkpoint >= checkpoint_seconds)):
                        checkpoint(st.snapshot())
                        t_checkpoint = time.perf_counter()
                st.advance()
                bar.update(1)
            else:
                st.record()  # the last state, K
        except Diverged as e:
            status, message = "diverged", str(e)
        except LawError as e:  # a user law: a clean stop, the records so far kept
            status, message = "failed", str(e if "(at step " in str(e) else e.at_step(st.k))
            detail = e.detail
        except KeyboardInterrupt:
            status, message = "interrupted", (f"interrupted after step {st.n_rows - 1}"
                                              if st.n_rows else "interrupted before step 0")
        finally:
            bar.close()
            st.close()
        result = st.result(status, message, time.perf_counter() - t_start)
        result.detail = detail
        return result
