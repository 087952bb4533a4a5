"""``colswarm bench``: steps/s of the whole step loop and its split, per swarm size.

Each size runs the trajectory scenario on a square grid (same spacing, head
and centre; the obstacles stay where they are), a few warm-up steps, then
the timed steps.  The median over steps is quoted, since these machines are
shared and noisy; the split gives each part's median ms per step.
"""

from __future__ import annotations

import itertools
import math
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from .config import ScenarioError, load_scenario
from .simulate import PARTS, T_STABILITY, Simulation
from .stability import S_ITERATIONS
from .viz.render import FrameRenderer, VideoOptions, VideoWriter, trajectory_window
from .viz.viewer import LiveSource, Viewer, display_problem

WARMUP = 10


def default_scenario() -> Path:
    """scenarios/trajectory.toml, next to the working directory or the source checkout."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        path = base / "scenarios" / "trajectory.toml"
        if path.is_file():
            return path
    raise ScenarioError("cannot find scenarios/trajectory.toml; pass --scenario FILE")


def time_pair_term(sim: Simulation, p: np.ndarray, repeats: int = 15) -> dict[str, float]:
    """The robot-robot term (17) alone at positions p: the number of pairs
    within the cutoff and the median time of kernels.repulsion_sweep (all its
    stripes in this one thread) over ``repeats`` calls (the controller's own
    scratch)."""
    from . import kernels

    ctrl = sim.controller
    c, w = ctrl.c, ctrl._work
    x, y = p[:, 0].copy(), p[:, 1].copy()
    uc = np.empty_like(p)
    t = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        kernels.repulsion_sweep(x, y, ctrl.cutoff, c.kc, c.sigma_c, c.alpha, uc, w)
        t.append(time.perf_counter() - t0)
    pairs = int(w.total[0])
    ms = 1e3 * float(np.median(t[1:]))
    return {"pairs": pairs, "pair_ms": ms, "pair_ns": 1e6 * ms / pairs if pairs else 0.0,
            "cutoff": ctrl.cutoff}


def bench_case(scenario_path: str | Path | None, n: int, steps: int, pattern: str,
               contacts: str, plain: bool = False,
               overrides: dict[str, object] | None = None,
               pipelined: bool = True) -> dict[str, float]:
    sc = load_scenario(scenario_path or default_scenario())
    side = math.isqrt(n)
    sc = sc.resized(side, side).with_overrides({"run.steps": steps + WARMUP,
                                                "run.record_every": steps + WARMUP,
                                                **(overrides or {})})
    t0 = time.perf_counter()
    sim = Simulation(sc, pattern=pattern, contacts=contacts, plain=plain, pipelined=pipelined)
    build = time.perf_counter() - t0
    result = sim.run()
    timed = result.part_times[WARMUP:-1]  # the last row has no engine step
    total = result.step_wall[WARMUP:-1]
    import resource

    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    out = {"n": n, "build_s": build, "steps_per_s": 1.0 / float(np.median(total)),
           "ms_per_step": 1e3 * float(np.median(total)), "peak_mb": peak_mb}
    for i, part in enumerate(PARTS):
        out[f"{part}_ms"] = 1e3 * float(np.median(timed[:, i]))
    if not plain:
        out.update(time_pair_term(sim, result.positions[-1]))
    return out


def calibrated_overrides() -> dict[str, object] | None:
    """The overrides of scenarios/calibrated/params.toml (``--params
    calibrated``), or None where no scenario folder is at hand."""
    from .experiments.reproduce import CALIBRATED_FILE, load_params

    try:
        path = default_scenario().parent / CALIBRATED_FILE
    except ScenarioError:
        return None
    return load_params(path) if path.is_file() else None


def _floor(r: dict[str, float], alone: dict[str, float]) -> None:
    """The step against its floor: the pipelined step over max(engine alone,
    controller + metrics alone), both from a run without the engine thread."""
    r["engine_alone_ms"] = alone["engine_ms"] + alone["contacts_ms"]
    r["main_alone_ms"] = alone["controller_ms"] + alone["metrics_ms"]
    r["floor_ms"] = max(r["engine_alone_ms"], r["main_alone_ms"])
    r["over_floor"] = r["ms_per_step"] / r["floor_ms"]


def run_bench(scenario_path: str | Path | None, sizes: list[int], steps: int, pattern: str,
              contacts: str, profile: str | None = None, reference: bool = False,
              params: tuple[str, ...] = ("defaults", "calibrated"),
              floor: bool = True, rounds: int = 3) -> list[dict[str, float]]:
    """Print the table of ``colswarm bench`` and return its rows: each size at
    each parameter set of ``params`` ("defaults": the scenario's; "calibrated":
    scenarios/calibrated/params.toml on top), with the robot-robot term's pair
    count and time, and (``floor``) the step against its floor, from a second
    run of the same case without the engine thread; each case the least of
    ``rounds`` rounds that alternate the sets (a slow spell of a shared machine
    falls on all of them).  With ``reference`` each
    size is also run with the plain numpy reference of the controller and
    metrics (defaults), and the speed-up printed."""
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
        try:
            return run_bench(scenario_path, sizes, steps, pattern, contacts,
                             reference=reference, params=params, floor=floor, rounds=rounds)
        finally:
            prof.disable()
            prof.dump_stats(profile)
            print(f"profile written to {profile} (python -m pstats {profile})")
    sets: list[tuple[str, dict[str, object]]] = []
    for name in params:
        over = {} if name == "defaults" else calibrated_overrides()
        if over is None:
            print(f"calibrated: skipped (no scenarios/{Path('calibrated') / 'params.toml'} here)")
            continue
        sets.append((name, over))
    what = "trajectory scenario" if scenario_path is None else f"scenario {scenario_path}"
    print(f"colswarm bench: {what}, pattern ({pattern}), {contacts} mode, "
          f"{steps} timed steps after {WARMUP} warm-up; medians per step; each case the "
          f"least of {rounds} alternated round{'s' if rounds > 1 else ''}")
    print(f"host: {platform.node()}, {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}")
    for name, over in sets:
        if over:
            print(f"{name}: " + ", ".join(f"{k} = {v}" for k, v in over.items()))
    head = (f"{'N':>8} {'params':>10} {'steps/s':>9} {'ms/step':>8} "
            + " ".join(f"{p + '_ms':>13}" for p in PARTS) + f" {'peak_MB':>8}")
    print(head)
    rows = []

    def show(r: dict[str, float], name: str, label: str = "") -> None:
        print(f"{int(r['n']):>8d} {name:>10} {r['steps_per_s']:>9.1f} {r['ms_per_step']:>8.2f} "
              + " ".join(f"{r[p + '_ms']:>13.3f}" for p in PARTS) + f" {r['peak_mb']:>8.0f}"
              + label, flush=True)

    for n in sizes:
        here = []
        for name, r in zip([name for name, _ in sets],
                           _least_of(scenario_path, n, steps, pattern, contacts, sets, rounds,
                                     floor)):
            rows.append(r)
            here.append(r)
            show(r, name)
            if reference and name == "defaults":
                ref = bench_case(scenario_path, n, steps, pattern, contacts, plain=True)
                r["reference_ms_per_step"] = ref["ms_per_step"]
                show(ref, name, f"  plain numpy reference: the kernels are "
                                f"{ref['ms_per_step'] / r['ms_per_step']:.2f}x faster")
        _print_size(here)
    by_set: dict[str, list[dict[str, float]]] = {}
    for r in rows:
        by_set.setdefault(str(r["params"]), []).append(r)
    for name, rs in by_set.items():
        for prev, r in itertools.pairwise(rs):
            print(f"{name}: time per step at N = {r['n']} is "
                  f"{r['ms_per_step'] / prev['ms_per_step']:.2f}x that at N = {prev['n']} "
                  f"(N ratio {r['n'] / prev['n']:.1f}x)")
    print("peak_MB: the process's peak resident memory so far (sizes run in the order given)")
    if floor:
        print("floor: max(engine alone, controller + metrics alone), each part's median in a "
              "run of the same case without the engine thread (the engine alone is what "
              "pymunk takes here)")
    return rows


def _least_of(scenario_path: str | Path | None, n: int, steps: int, pattern: str,
              contacts: str, sets: list[tuple[str, dict[str, object]]], rounds: int,
              floor: bool) -> list[dict[str, float]]:
    """Each parameter set at size n, ``rounds`` rounds that alternate the sets:
    per set the round of the least ms per step, with the floor from the least
    of its runs without the engine thread (and the least pair-term time)."""
    best: list[dict[str, float] | None] = [None] * len(sets)
    alone: list[dict[str, float] | None] = [None] * len(sets)
    pair_ms = [math.inf] * len(sets)
    for _ in range(rounds):
        for i, (name, over) in enumerate(sets):
            r = bench_case(scenario_path, n, steps, pattern, contacts, overrides=over)
            r["params"] = name  # type: ignore[assignment]
            pair_ms[i] = min(pair_ms[i], r["pair_ms"])
            b = best[i]
            if b is None or r["ms_per_step"] < b["ms_per_step"]:
                best[i] = r
            if floor:
                a = bench_case(scenario_path, n, steps, pattern, contacts, overrides=over,
                               pipelined=False)
                prev = alone[i]
                if prev is None or a["ms_per_step"] < prev["ms_per_step"]:
                    alone[i] = a
    out = []
    for b, least_alone, ms in zip(best, alone, pair_ms):
        assert b is not None
        b["pair_ms"] = ms  # the same final state each round: the same pairs
        b["pair_ns"] = 1e6 * ms / b["pairs"] if b["pairs"] else 0.0
        if least_alone is not None:
            _floor(b, least_alone)
        out.append(b)
    return out


def _print_size(here: list[dict[str, float]]) -> None:
    """The lines under one size's rows: the pair term, the floor, the ratios."""
    for r in here:
        print(f"{'':>8} {r['params']:>10}  pair term (17): {int(r['pairs']):,} pairs within "
              f"the cutoff {r['cutoff']:.3g}, {r['pair_ms']:.2f} ms ({r['pair_ns']:.1f} ns "
              "per pair)" + (f"; step {r['ms_per_step']:.2f} ms / floor {r['floor_ms']:.2f} ms "
                             f"(engine alone {r['engine_alone_ms']:.2f}, controller + metrics "
                             f"alone {r['main_alone_ms']:.2f}) = {r['over_floor']:.2f}x"
                             if "floor_ms" in r else ""))
    if len(here) == 2:
        a, b = here
        print(f"{'':>8} {b['params']:>10}  / {a['params']}: controller "
              f"{b['controller_ms'] / a['controller_ms']:.2f}x, steps/s "
              f"{b['steps_per_s'] / a['steps_per_s']:.2f}x", flush=True)


def own_laws_file() -> Path:
    """scenarios/own_laws.py (the worked example of user laws: the paper's (21)
    and (22) as user functions), next to the working directory or the source
    checkout."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        path = base / "scenarios" / "own_laws.py"
        if path.is_file():
            return path
    raise ScenarioError("cannot find scenarios/own_laws.py (the user-law benchmark's laws); "
                        "run it from the repository")


#: the user-law benchmark's variants: (label, the overrides of pattern (d) with
#: the circular potential); the built-in first, the reference of the ratios
USER_LAW_VARIANTS: tuple[tuple[str, dict[str, str]], ...] = (
    ("built-in (21), (22)", {}),
    ("(21) as a numpy user law", {"control.weight": "paper_21"}),
    ("(21) as a numba.njit user law", {"control.weight": "paper_21_compiled"}),
    ("(22) as a numpy user potential", {"control.potential": "paper_22"}),
)


def bench_user_laws(scenario_path: str | Path | None, n: int, steps: int, contacts: str,
                    rounds: int = 3) -> list[dict[str, Any]]:
    """Steps/s of pattern (d) with the circular potential, the built-in laws
    against the same laws written as user functions (own_laws_file), each
    variant run ``rounds`` times, alternated (one round runs every variant), so
    that a slow spell of a shared machine falls on all of them; the median of
    the rounds' medians per variant."""
    law_file = own_laws_file()
    runs: dict[str, list[float]] = {label: [] for label, _ in USER_LAW_VARIANTS}
    for _ in range(rounds):
        for label, over in USER_LAW_VARIANTS:
            fields: dict[str, object] = {"control.potential": "circular",
                                         **{k: f"{law_file}:{v}" for k, v in over.items()}}
            r = bench_case(scenario_path, n, steps, "d", contacts, overrides=fields)
            runs[label].append(r["steps_per_s"])
    base = float(np.median(runs[USER_LAW_VARIANTS[0][0]]))
    return [{"label": label, "n": n, "steps_per_s": float(np.median(v)),
             "ratio": float(np.median(v)) / base, "rounds": len(v)} for label, v in runs.items()]


def print_user_law_bench(scenario_path: str | Path | None, sizes: list[int], steps: int,
                         contacts: str, rounds: int = 3) -> list[dict[str, Any]]:
    rows = []
    for n in sizes:
        print(f"user laws, N = {n}, pattern (d) with the circular potential, {contacts} mode: "
              f"median steps/s of {rounds} alternated rounds of {steps} steps", flush=True)
        for r in bench_user_laws(scenario_path, n, steps, contacts, rounds):
            rows.append(r)
            print(f"  {r['label']:32s} {r['steps_per_s']:9.1f} steps/s  "
                  f"{100 * r['ratio']:6.1f} % of the built-in", flush=True)
    return rows


def bench_render(scenario_path: str | Path | None, n: int = 10000, frames: int = 150,
                 size: tuple[int, int] = (1280, 720)) -> dict[str, float]:
    """Render + encode ``frames`` frames of a real run of the trajectory scenario
    (N robots, trails on) to an MP4 in a temporary folder; frames per second."""
    import tempfile

    sc = load_scenario(scenario_path or default_scenario())
    side = math.isqrt(n)
    sc = sc.resized(side, side)
    result = Simulation(sc).run(steps=frames - 1, record_every=1)
    opt = VideoOptions(size=size)
    window = trajectory_window(sc, result.positions, size)
    fr = FrameRenderer(sc, result.laws.label, opt, window)
    with tempfile.TemporaryDirectory() as tmp:
        writer = VideoWriter(Path(tmp) / "bench.mp4", size, opt.fps, opt.preset)
        t_draw = np.zeros(frames)
        t0 = time.perf_counter()
        for i, (k, p) in enumerate(zip(result.frame_steps, result.positions)):
            t = time.perf_counter()
            fr.draw(int(k), p)
            raw = fr.raw()
            t_draw[i] = time.perf_counter() - t
            writer.write(raw)
        writer.close()
        total = time.perf_counter() - t0
    return {"n": n, "frames": frames, "fps": frames / total,
            "draw_ms": 1e3 * float(np.median(t_draw)), "total_s": total}


def print_render_bench(scenario_path: str | Path | None) -> None:
    r = bench_render(scenario_path)
    print(f"render + encode (libx264 veryfast, 1280x720, trails on), N = {r['n']}: "
          f"{r['fps']:.1f} frames/s over {r['frames']} frames "
          f"(median draw {r['draw_ms']:.2f} ms/frame; encoding runs in ffmpeg's process)")


def bench_view(scenario_path: str | Path | None, frames: int = 150,
               size: tuple[int, int] = (1280, 720)) -> dict[str, float] | str:
    """Frames/s of the live viewer (``colswarm view SCENARIO --bench K``: one
    simulated step per drawn frame, no input) on the scenario at its own size,
    after ``frames`` untimed frames (the window maps, the kernels warm up); or,
    where no window can open, the reason."""

    problem = display_problem()
    if problem:
        return problem
    sc = load_scenario(scenario_path or default_scenario())
    viewer = Viewer(LiveSource(Simulation(sc)), size, shots=None, fps_cap=None)
    try:
        viewer.loop(frames)
        fps = viewer.loop(frames)
    finally:
        viewer.close()
    return {"n": sc.n_robots, "fps": fps, "frames": frames}


def print_view_bench(scenario_path: str | Path | None) -> None:
    r = bench_view(scenario_path)
    if isinstance(r, str):
        print(f"view: skipped ({r.split(':')[0]})")
        return
    print(f"view (live, one step per frame, 1280x720), N = {r['n']}: {r['fps']:.1f} frames/s "
          f"over {r['frames']} frames")


def bench_stability(scenario_path: str | Path | None = None,
                    steps: int = 300) -> dict[str, float]:
    """Median and mean time of one analysed step (A[k] and its spectrum),
    analysing every step, for patterns (a), (c) and (e): on ``scenario_path``
    (``bench --scenario``) at its own size, or by default on the stability
    scenario (N = 2,500).  Also the share of steps whose lambda_max came from
    the bounds alone (one matrix-vector product; symmetric patterns).  The
    comparison with a cold eigsh and with the previous solver is
    tests/bench/bench_stability.py."""
    path = Path(scenario_path) if scenario_path else default_scenario().parent / "stability.toml"
    out: dict[str, float] = {}
    for pattern in ("a", "c", "e"):
        sc = load_scenario(path)
        out["n"] = sc.n_robots
        r = Simulation(sc, pattern=pattern).run(steps=min(steps, sc.run.steps),
                                                stability_every=1)
        t = r.part_times[:, T_STABILITY]
        out[pattern] = 1e3 * float(np.median(t))
        out[pattern + "_mean"] = 1e3 * float(t.mean())
        out[pattern + "_max"] = 1e3 * float(t.max())

        st = r.stability
        out[pattern + "_bounded"] = float(np.mean(st[:, S_ITERATIONS] == 1)) if st is not None and len(st) \
            else 0.0
    return out


def print_stability_bench(scenario_path: str | Path | None = None, steps: int = 300) -> None:
    r = bench_stability(scenario_path, steps)
    name = Path(scenario_path).name if scenario_path else "the stability scenario"
    print(f"stability (A[k] + spectral radius), N = {int(r['n']):,}, first {steps} steps of "
          f"{name}, every step: median (mean, max) " + ", ".join(
              f"({p}) {r[p]:.1f} ms ({r[p + '_mean']:.1f}, {r[p + '_max']:.0f}; "
              f"{100 * r[p + '_bounded']:.0f} % from the bounds)" for p in ("a", "c", "e")))
