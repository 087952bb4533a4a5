"""The command line: ``colswarm run``, ``render``, ``view``, ``plot``, ``bench``,
``schema``, ``patterns``.

Exit codes: 0 success; 1 the run diverged (its records are kept);
2 bad input (scenario, override, output path), with a one-line message;
130 interrupted by Ctrl-C, 143 by SIGTERM (its records are kept).

Signals: ``entry()`` (the ``colswarm`` command, ``python -m colswarm``)
installs its SIGINT and SIGTERM handlers before anything heavy is imported, so
that a signal at any moment (imports, parsing, building the world, compiling
the kernels, a batch's cluster) ends the command with one line on stderr
saying it was interrupted and what was kept, exit 130 (SIGINT) or 143
(SIGTERM), no traceback; ``main()`` installs them for its own call and
restores the caller's after it.  Only the standard library's light modules
are imported at the top of this module.
"""

from __future__ import annotations

import signal
import sys


class Interrupted(KeyboardInterrupt):
    """A stop signal (SIGINT or SIGTERM) turned into an exception in the main
    thread: a KeyboardInterrupt (every handler of those applies) that says
    which signal came (``signame``), for the exit code."""

    def __init__(self, signame: str = "SIGINT") -> None:
        super().__init__(signame)
        self.signame = signame


class _Stop:
    """The handler of the whole command: the first SIGINT or SIGTERM raises
    Interrupted where the main thread is; later ones are only recorded (the
    first one's clean-up is under way: closing a cluster, writing what was
    kept), so that no second exception cuts that clean-up half-way."""

    def __init__(self, raising: bool = True) -> None:
        self.received: list[str] = []
        self.raising = raising  # False: record only (module level, before entry())

    def __call__(self, signum: int, frame: object) -> None:
        name = _signame(signum)
        self.received.append(name)
        if len(self.received) == 1 and self.raising:
            raise Interrupted(name)

    def install(self) -> dict[int, object]:
        """Set this as the SIGINT and SIGTERM handler (main thread only); the
        handlers of before, to restore (empty outside the main thread)."""
        import threading

        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}


def _signame(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _restore(handlers: dict[int, object]) -> None:
    for s, h in handlers.items():
        signal.signal(s, h)  # type: ignore[arg-type]


#: python -m colswarm.cli: the signals that came during this module's imports
#: (recorded, handled by entry()); None when imported as a module
_EARLY: _Stop | None = None
if __name__ == "__main__":  # before the imports below
    _EARLY = _Stop(raising=False)
    _EARLY.install()

import argparse  # (after the early handlers above)
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, Self

if TYPE_CHECKING:
    from .config import Scenario
    from .records import FolderLock
    from .simulate import RunResult

EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_TERMINATED = 1, 2, 130, 143


class _Signals:
    """SIGINT (Ctrl-C) and SIGTERM stop a run cleanly at the top of the next step
    (while the kernels still compile, at once: Simulation.run ends there):
    what was recorded is written, with a checkpoint to resume from, and the
    manifest says interrupted; which signal came sets the exit code.  A second
    signal stops at once: every file is written atomically, so none is left
    half-written (the folder keeps its last checkpoint)."""

    def __init__(self) -> None:
        self.received: str | None = None

    def __enter__(self) -> Self:
        def on_signal(signum: int, frame: object) -> None:
            if self.received is not None:
                raise Interrupted(self.received)  # a second signal: stop at once
            self.received = _signame(signum)  # the loop stops at the next step
            if _compiling():  # its first step waits for the kernels (seconds): stop now
                raise Interrupted(self.received)

        self._old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        _restore(self._old)  # type: ignore[arg-type]

    @property
    def exit_code(self) -> int:
        return EXIT_TERMINATED if self.received == "SIGTERM" else EXIT_INTERRUPTED


def _compiling() -> bool:
    """Whether the kernels' background compilation is still under way (a run's
    first step waits for it: on a cold numba cache, many seconds)."""
    bg = sys.modules.get("colswarm.kernels.background")
    return any(t.is_alive() for t in getattr(bg, "_threads", ()))


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse's own convention)
        self.exit(EXIT_USAGE, f"colswarm: error: {message}\n")


def version_text() -> str:
    from .records import _own_version, git_revision

    rev = git_revision()
    return f"colswarm {_own_version()} (git {rev or 'revision unknown: not a git checkout'})"


def _pattern_help() -> str:
    from .patterns import PATTERNS

    return "; ".join(f"{k}: {p.name} (weights ({p.weight}), {p.potential})"
                     for k, p in PATTERNS.items())


@dataclass(frozen=True)
class Command:
    """One subcommand of ``colswarm``: its name, its one-line help, its
    description, the function that adds its arguments and the one that runs it
    (returning the exit code).  COMMANDS lists them in the order ``--help``
    shows them; build_parser and main read that table (as Optuna's cli does)."""

    name: str
    help: str
    description: Callable[[], str]
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    """The ``colswarm`` parser: the program's options, then one subparser per
    entry of COMMANDS."""
    parser = _Parser(
        prog="colswarm",
        description=(
            "Simulate large robot swarms in column formation avoiding obstacles with the "
            "control laws of Shibahara, Wakasa and Sawada (SICE JCMSI 2022), on a pymunk world."
        ),
        epilog="Exit codes: 0 ok, 1 diverged (records kept), 2 bad input, 130 interrupted "
               "(Ctrl-C), 143 terminated (SIGTERM); interrupted runs keep their records.",
    )
    parser.add_argument("--version", action="version", version=version_text(),
                        help="print colswarm's version and the git revision runs record")
    parser.add_argument("--debug", action="store_true",
                        help="where your own law (control.weight/potential = 'file.py:function') "
                             "fails, print its traceback too")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for command in COMMANDS:
        p = sub.add_parser(command.name, help=command.help, description=command.description())
        command.add_arguments(p)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="where your own law fails, print its traceback too")
    return parser


def _patterns() -> list[str]:
    from .patterns import PATTERNS

    return list(PATTERNS)

def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", nargs="?",
                   help="scenario TOML file (see `colswarm schema`); not with --resume")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR",
                   help="continue an interrupted or killed run from its checkpoint.npz; the "
                        "finished folder is the same as an uninterrupted run's")
    p.add_argument("--checkpoint-every", type=int, metavar="K",
                   help="write checkpoint.npz every K steps (overrides run.checkpoint_every; "
                        "default: every 60 s of wall time)")
    p.add_argument("--no-checkpoint", action="store_true", help="write no checkpoint")
    p.add_argument("--pattern", choices=_patterns(), help="the paper's pattern, overriding "
                   f"control.pattern: {_pattern_help()} (a scenario's own laws, control.weight "
                   "or control.potential = 'file.py:function', stay in force: to compare them "
                   "with the patterns, use `colswarm compare --patterns ...,own`)")
    p.add_argument("--steps", type=int, metavar="K", help="number of steps (overrides run.steps)")
    p.add_argument("--contacts", choices=["resolve", "detect"],
                   help="contact mode (overrides run.contacts): 'detect' counts contacts only "
                        "(the paper's ideal dynamics), 'resolve' lets the engine resolve them")
    p.add_argument("--record-every", type=int, metavar="K",
                   help="keep every K-th frame in trajectory.npz (overrides run.record_every)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario field by dotted name, e.g. --set control.eps=0.05 "
                        "--set obstacles.2.ko=1000 (repeatable; values are TOML; a table, "
                        "--set 'formation={ranks=2}', changes only the fields it names)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run folder to write (default: runs/<scenario>-<pattern>)")
    p.add_argument("--stability", action="store_true",
                   help="also compute the spectral radius of the linearised step A[k] "
                        "(Sec. 5.2) and write stability.csv")
    p.add_argument("--every", type=int, default=None, metavar="K",
                   help="with --stability: analyse every K-th step (default 1)")
    p.add_argument("--video", type=Path, metavar="FILE.mp4",
                   help="also render the run to an MP4 as it goes (options below)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    _video_options(p)


def _render_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", type=Path, help="a folder written by `colswarm run`")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.mp4",
                   help="the video file to write (or FILE.png: one still frame, see --at)")
    p.add_argument("--at", type=int, metavar="K",
                   help="with a .png output: the recorded frame at or before step K "
                        "(default the last)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _video_options(p)


def _plot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", metavar="RUN_DIR", type=Path, nargs="+",
                   help="one or more folders written by `colswarm run`")
    p.add_argument("-o", "--out", type=Path, default=Path("runs/figures"), metavar="DIR",
                   help="folder for the figures (default runs/figures)")
    p.add_argument("--labels", metavar="A,B,...",
                   help="one legend label per RUN_DIR, comma-separated (default: the pattern "
                        "and the differing parameters)")
    p.add_argument("--window", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="region of the zoomed trajectory figure, world units (default: "
                        "around the obstacles)")
    p.add_argument("--overlay", action="store_true",
                   help="trajectories and head-rank positions of all runs on one axis, a "
                        "colour per run (default: a panel per run)")
    p.add_argument("--paper-titles", action="store_true",
                   help="titles with the paper's figure numbers (\"Fig. 9: ...\")")
    p.add_argument("--format", choices=("png", "pdf", "svg"), default="png",
                   help="file format (default png)")
    p.add_argument("--dpi", type=int, default=300,
                   help="resolution of PNGs and of the rasterised paths (default 300)")
    p.add_argument("--width", type=float, default=None, metavar="INCHES",
                   help="every figure's width, 2.5 (a narrow column) to 7.2 (a journal "
                        "page); default: each figure's own (at most 7.2)")


def _bench_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=None, metavar="SCENARIO",
                   help="scenario file for all three benchmarks (default: "
                        "scenarios/trajectory.toml for the step and video benchmarks, "
                        "scenarios/stability.toml for the stability one)")
    p.add_argument("--sizes", default="10000,99856", metavar="N,N,...",
                   help="swarm sizes (square grids; default 10000,99856)")
    p.add_argument("--params", choices=["defaults", "calibrated", "both"], default="both",
                   help="the parameter set of the step benchmark: the scenario's "
                        "('defaults'), scenarios/calibrated/params.toml on top "
                        "('calibrated', sigma_c = 0.55: some 28 robot-robot pairs per robot "
                        "instead of 5), or each in turn with their ratios (default 'both')")
    p.add_argument("--rounds", type=int, default=3, metavar="R",
                   help="rounds of the step benchmark, alternating the parameter sets; each "
                        "case is the least of its rounds (default 3)")
    p.add_argument("--no-floor", action="store_true",
                   help="skip the step's floor (a second run of each case without the engine "
                        "thread, for the engine alone and the controller + metrics alone)")
    p.add_argument("--steps", type=int, default=200, metavar="K",
                   help="timed steps per size (default 200)")
    p.add_argument("--pattern", choices=_patterns(), default="e")
    p.add_argument("--contacts", choices=["resolve", "detect"], default="detect")
    p.add_argument("--profile", metavar="FILE.prof",
                   help="write a cProfile profile of the step benchmark to FILE.prof")
    p.add_argument("--reference", action="store_true",
                   help="also time the plain numpy reference of the controller and the "
                        "metrics (Simulation(plain=True)) at each size, for the speed-up")
    p.add_argument("--user-laws", action="store_true",
                   help="also time your own laws: pattern (d)'s (21) and (22) written as user "
                        "functions (scenarios/own_laws.py: numpy, and numba.njit) against the "
                        "built-in ones, at each size, 3 alternated rounds")
    p.add_argument("--no-stability", action="store_true",
                   help="skip the stability-analysis benchmark (N = 2,500)")
    p.add_argument("--no-render", action="store_true",
                   help="skip the video benchmark (render + encode of 10,000 robots at 1280x720)")
    p.add_argument("--no-view", action="store_true",
                   help="skip the live-viewer benchmark (the scenario's robots, one step per "
                        "frame, 1280x720; needs a display, skipped with a line where none is)")


def _table2_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=Path("scenarios/stability.toml"),
                   metavar="SCENARIO", help="default scenarios/stability.toml")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="default runs/table2 (runs/table2-calibrated with --params calibrated)")
    p.add_argument("--params", default="defaults", metavar="SET",
                   help="which values of the parameters the paper leaves open: 'defaults' (the scenario "
                        "files', docs/model.md's), 'calibrated' (the fit to Table 2 in "
                        "media/CALIBRATION.md, from the scenario's folder/calibrated/params.toml) or a "
                        "parameter file (.toml, one [control] table); default 'defaults'")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel processes (default: the number of CPU cores)")
    p.add_argument("--steps", type=int, default=None, metavar="K",
                   help="steps per case (default: the scenario's run.steps)")
    p.add_argument("--every", type=int, default=1, metavar="K",
                   help="analyse every K-th step (default 1)")
    p.add_argument("--scope", choices=("max", "all"), default="max",
                   help="'max' (default): bound every analysed step's spectral radius and run "
                        "the eigensolver only where the bound reaches the largest radius "
                        "solved so far (the same maxima, far fewer solves); 'all': solve "
                        "every analysed step")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _reproduce_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="report folder (default runs/reproduce; runs/reproduce-calibrated with "
                        "--params calibrated)")
    p.add_argument("--params", default="defaults", metavar="SET",
                   help="which values of the parameters the paper leaves open: 'defaults' (the scenario "
                        "files', docs/model.md's), 'calibrated' (the fit to Table 2 in "
                        "media/CALIBRATION.md, from --scenarios/calibrated/params.toml) or a "
                        "parameter file (.toml, one [control] table); default 'defaults'")
    p.add_argument("--scale", choices=["full", "small"], default="full",
                   help="'full': the paper's sizes (about 12 min on 2 cores from scratch); 'small': 20 x 20 grids, "
                        "a few hundred steps (under 2 min)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel processes (default: the number of CPU cores)")
    p.add_argument("--scenarios", type=Path, default=Path("scenarios"), metavar="DIR",
                   help="folder with trajectory.toml, stability.toml, convergence.toml")
    p.add_argument("--no-videos", action="store_true", help="skip the five videos")
    p.add_argument("--seeds", default="1", metavar="K",
                   help="run every case K times (an integer, 1 to 10000), from starts jittered by "
                        "0.01 d with formation.seed = 0 .. K-1, and report every measure as "
                        "mean ± std (n) and every verdict with the seeds it held in; default 1: "
                        "once, from the scenario files' exact start")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep_file", metavar="SWEEP.toml", type=Path)
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    _dask_options(p)
    p.add_argument("--rank", metavar="METRIC", default=None,
                   help="the results.csv metric OUT/summary.md ranks the cases by (default: "
                        "formation_error_mean_end_excess, the end formation error minus the "
                        "same case's without obstacles; formation_error_mean_end with "
                        "--no-twins)")
    p.add_argument("--no-twins", action="store_true",
                   help="do not run each case's no-obstacle twin (OUT/twins/): no *_excess "
                        "and *_no_obstacles columns")


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", metavar="SCENARIO", nargs="*", type=Path,
                   help="scenario TOML files (the scenes)")
    p.add_argument("--patterns", default=",".join(_patterns()), metavar="a,d,e",
                   help="the patterns to compare (default: all five); 'own' adds each scene "
                        "as its file gives it, e.g. with your own laws (control.weight = "
                        "'file.py:function'), which the letters leave out: a,b,c,d,e,own")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--seeds", metavar="N|S,S,...",
                   help="N: the seeds 0..N-1; or a comma list. Each sets noise.seed in a scene "
                        "with noise and formation.seed in one with a jitter (default: the "
                        "scenes' own, one run each)")
    p.add_argument("--steps", type=int, metavar="K", help="steps per run (overrides run.steps)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field of every scene by dotted name (repeatable)")
    p.add_argument("--latex", action="store_true",
                   help="also write OUT/compare.tex: a booktabs table per scene (a row per "
                        "measure, a column per pattern)")
    _dask_options(p)


def _tune_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study_file", metavar="STUDY.toml", type=Path)
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--trials", type=int, metavar="N",
                   help="finished trials to reach (default: the study file's trials)")
    _dask_options(p)


def _view_description() -> str:
    from .viz.viewer import CONTROLS

    return ("Open a window (pygame-ce; needs a display) that simulates SCENARIO live, "
            "or replays RUN_DIR with a timeline. Controls: "
            + "; ".join(f"{k}: {v}" for k, v in CONTROLS) + ".")


def _view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", metavar="SCENARIO|RUN_DIR",
                   help="a scenario TOML file (live) or a folder written by `colswarm run`")
    p.add_argument("--pattern", choices=_patterns(), help="live: the pattern to start with")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="live: override a scenario field, as for `colswarm run`")
    p.add_argument("--contacts", choices=["resolve", "detect"], help="live: contact mode")
    p.add_argument("--size", default="1280x720", metavar="WxH",
                   help="initial window size (default 1280x720; the window is resizable)")
    p.add_argument("--at", type=int, metavar="K", help="replay: start at step K")
    p.add_argument("--shots", type=Path, default=None, metavar="DIR",
                   help="folder for screenshots (S) and recordings (R) (default: here)")
    p.add_argument("--bench", type=int, metavar="K",
                   help="draw K frames with no input (live: one step per frame), print the "
                        "frames/s and exit")


def cmd_view(args: argparse.Namespace) -> int:
    from .config import load_scenario, parse_override
    from .viz.render import RenderError, parse_size

    try:
        size = parse_size(args.size)
    except RenderError as e:
        raise UsageError(str(e).replace("--video-size", "--size")) from None
    if not (64 <= size[0] <= 7680 and 64 <= size[1] <= 4320):
        raise UsageError(f"--size {args.size}: between 64x64 and 7680x4320")
    if args.bench is not None and args.bench < 1:
        raise UsageError(f"--bench {args.bench}: must be >= 1")
    from .viz.viewer import Viewer, display_problem

    src = Path(args.source)
    problem = display_problem()
    if problem:
        raise UsageError(problem)
    if src.is_dir():
        if args.pattern or args.set or args.contacts:
            raise UsageError("--pattern, --set and --contacts apply to a live scenario, not to "
                             "a replayed run folder")
        from .records import RunFolderError
        from .viz.viewer import ReplaySource

        try:
            source: object = ReplaySource(src)
        except RunFolderError as e:
            raise UsageError(str(e)) from None
        if args.at is not None:
            source.seek_step(args.at)  # type: ignore[attr-defined]
    else:
        if args.at is not None:
            raise UsageError("--at K applies to a replayed run folder")
        from .simulate import Simulation
        from .viz.viewer import LiveSource

        sc = load_scenario(src)
        overrides = dict(parse_override(s) for s in args.set)
        if overrides:
            sc = sc.with_overrides(overrides, source="command line")
        source = LiveSource(Simulation(sc, pattern=args.pattern, contacts=args.contacts))
    try:
        viewer = Viewer(source, size, shots=args.shots,
                        fps_cap=None if args.bench is not None else 60)
    except Exception as e:  # noqa: BLE001 - SDL cannot open the window: one line
        raise UsageError(f"cannot open a window: {e}".splitlines()[0]) from None
    try:
        if args.bench is not None:
            viewer.loop(args.bench)  # a first frame outside the timing: the window maps
            fps = viewer.loop(args.bench)
            kind = "live, one step per frame" if getattr(source, "live", False) else "replay"
            print(f"colswarm view: {args.bench} frames at {viewer.size[0]}x{viewer.size[1]}, "
                  f"{viewer.sc.n_robots} robots ({kind}): {fps:.1f} frames/s")
        else:
            viewer.loop()
    finally:
        viewer.close()
    return 0


def _dask_options(p: argparse.ArgumentParser) -> None:
    """Where a batch command's cases run (local workers or an existing Dask
    scheduler, one or the other), and --quiet."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="local worker processes (default: the number of CPU cores)")
    where.add_argument("--scheduler", metavar="ADDRESS|FILE",
                       help="an existing Dask scheduler: tcp://host:8786 or a scheduler JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _video_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("video options")
    g.add_argument("--video-size", default="1280x720", metavar="WxH",
                   help="frame size in pixels, multiples of 16, at most 8K (default 1280x720)")
    g.add_argument("--fps", type=int, default=30,
                   help="frames per second, 1 to 240 (default 30)")
    g.add_argument("--frame-stride", type=int, default=1, metavar="K",
                   help="render every K-th recorded frame, K >= 1 (default 1)")
    g.add_argument("--window", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="a fixed world window, shown whole and centred at equal scale: the "
                        "limiting span fills the frame, gray bars pad the other (default: "
                        "fitted to the scene). Spans between 1e-6 and 1e12 units. Robot dots "
                        "are drawn at most 12 px in radius, however far it zooms in")
    g.add_argument("--follow", action="store_true", help="a window that follows the swarm in x")
    g.add_argument("--no-trails", action="store_true", help="draw no trajectory trails")
    g.add_argument("--field", action="store_true",
                   help="underlay the obstacle potential in force for the pattern ((22) or "
                        "(25), with the detection (18), the angle weight (24) and the elliptic "
                        "widths, as a robot at each point sees them)")
    g.add_argument("--colour", choices=["plain", "error"], default="plain",
                   help="'error' shades robots from black to red by formation error")


def _video(args: argparse.Namespace) -> object:
    from .viz.render import RenderError, VideoOptions, parse_size, parse_window

    try:
        return VideoOptions(
            size=parse_size(args.video_size), fps=args.fps, stride=args.frame_stride,
            window=parse_window(args.window) if args.window else None, follow=args.follow,
            trails=not args.no_trails, field=args.field, colour=args.colour,
        )
    except RenderError as e:
        raise UsageError(str(e)) from None


def _summary(result: object, out: Path) -> str:
    from .simulate import RunResult

    assert isinstance(result, RunResult)
    sc = result.scenario
    if not len(result.metrics):  # stopped before state 0 was recorded (a user law failed)
        return (f"{result.status.upper()}: scenario '{sc.name}', pattern {result.laws.label}: "
                f"nothing recorded ({result.message}). Wrote {out}/.")
    col = result.column
    last = -1
    fe_mean, fe_max = col("formation_error_mean")[last], col("formation_error_max")[last]
    clear = col("min_obstacle_clearance")
    rr, ro = col("contacts_robot_robot"), col("contacts_robot_obstacle")
    clear_txt = "no obstacles" if math.isnan(clear[0]) else f"smallest obstacle clearance {clear.min():.3g}"
    status = {"complete": "Ran", "diverged": "DIVERGED:", "interrupted": "INTERRUPTED:",
              "failed": "FAILED:"}[result.status]
    return (
        f"{status} scenario '{sc.name}', pattern {result.laws.label} [{result.laws.description}], "
        f"{sc.n_robots} robots, {result.steps_done} of {sc.run.steps} steps in {result.contacts_mode} "
        f"mode, {result.wall_time:.1f} s ({result.steps_per_second:.0f} steps/s). "
        f"At the last step: formation error mean {fe_mean:.3g} / max {fe_max:.3g}, head rank at "
        f"mean x {col('head_x_mean')[last]:.2f} (target {sc.target.xg:g}), Vg {col('Vg')[last]:.4g}. "
        f"Over the run: smallest robot-robot distance {col('min_robot_distance').min():.3g}, "
        f"{clear_txt}; engine contacts: {int(rr.max())} robot-robot and {int(ro.max())} "
        f"robot-obstacle at most at once, in {int((rr > 0).sum())} and {int((ro > 0).sum())} steps. "
        + (f"{result.message}. " if result.message else "")
        + f"Wrote {out}/ (trajectory.npz with {len(result.frame_steps)} frames, metrics.csv, "
        + ("contacts.csv, " if result.contacts is not None else "") + "manifest.json)."
    )


def _check_space(out: Path, sc: Scenario) -> None:
    """Refuse a run whose records cannot fit on the output's disk: the frames,
    twice over (the result and the checkpoint), plus metrics."""
    import shutil

    frames = sc.run.steps // sc.run.record_every + 2
    need = 2 * frames * sc.n_robots * 16 + (sc.run.steps + 1) * 300 + 10_000_000
    probe = Path(out).absolute()
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < need:
        raise UsageError(f"--out {out}: {free / 1e9:.2f} GB free on its disk, but the run needs "
                         f"about {need / 1e9:.2f} GB (raise run.record_every or free space)")


def _check_memory(sc: Scenario) -> None:
    """Refuse a run whose records cannot fit in memory, before anything is written."""
    from .simulate import available_memory, memory_needed

    need, free = memory_needed(sc), available_memory()
    if free is not None and need > free:
        raise UsageError(f"run.steps: the run would keep about {need / 2**30:.1f} GiB of records "
                         f"in memory ({sc.run.steps + 1} steps, a frame every "
                         f"{sc.run.record_every} of {sc.n_robots} robots), but "
                         f"{free / 2**30:.1f} GiB is available (raise run.record_every or lower "
                         "run.steps)")


def _safe_name(name: str) -> str:
    """A scenario name as a folder name: no path separators, no '..', nothing
    that is not a plain letter, digit or one of _ . + - (a shared scenario file
    must not choose where a run writes)."""
    import re

    safe = re.sub(r"[^A-Za-z0-9_.+-]", "_", name).lstrip(".")
    return safe[:100] or "scenario"


def _refuse_if_busy(folder: Path) -> None:
    """UsageError naming the process if another run holds ``folder``'s lock."""
    from .records import FolderLock, OutputError

    if not Path(folder).is_dir():
        return
    try:
        FolderLock(folder).acquire().release()
    except OutputError as e:
        raise UsageError(str(e)) from None


def _new_folders(path: Path) -> list[Path]:
    """The folders that creating ``path`` (a folder) would create, innermost first."""
    out = []
    p = Path(path).absolute()
    while not p.exists():
        out.append(p)
        p = p.parent
    return out


def _remove_empty(folders: list[Path]) -> None:
    for f in folders:
        try:
            f.rmdir()
        except OSError:
            break


#: the video options and their defaults (colswarm run ignores none of them silently)
VIDEO_DEFAULTS = {"video_size": "1280x720", "fps": 30, "frame_stride": 1, "window": None,
                  "follow": False, "no_trails": False, "field": False, "colour": "plain"}


def _given_video_options(args: argparse.Namespace, names: tuple[str, ...] | None = None
                         ) -> list[str]:
    """The video options given with a value other than their default, as flags."""
    return ["--" + k.replace("_", "-") for k, v in VIDEO_DEFAULTS.items()
            if (names is None or k in names) and getattr(args, k, v) != v]


def _scope(meta: dict) -> str:
    """The stability scope a checkpoint's run was made with ("all" unless it says)."""
    scope = meta.get("stability_scope", "all")
    return scope if scope in ("all", "max") else "all"


def _check_resume_inputs(sc: Scenario, meta: dict, where: Path) -> None:
    """Refuse to resume from inputs other than the run's: a formation file
    changed since the run started (its graph hash), or another content key
    (another colswarm numerics); a checkpoint older than these records is
    taken as it is."""
    from .records import RunFolderError, formation_hash, law_hashes, run_key

    old = meta.get("formation_graph")
    if isinstance(old, str) and formation_hash(sc) != old:
        raise RunFolderError(f"formation.path: the formation file changed since the run started "
                             f"({sc.formation.path}); restore it, or start the run again")
    laws = meta.get("user_laws")
    if isinstance(laws, dict):
        now = law_hashes(sc)
        for role, rec in laws.items():
            if now.get(role) != rec:
                raise RunFolderError(f"control.{role}: your law changed since the run started "
                                     f"({getattr(sc.control, role, '?')}: its file or function "
                                     "differs); restore it, or start the run again")
    key = meta.get("run_key")
    if isinstance(key, str) and run_key(sc, stability_every=meta.get("stability_every"),
                                        stability_scope=_scope(meta)) != key:
        raise RunFolderError(f"{where}: made from other inputs (content key {key[:12]}; another "
                             "colswarm version or numerics): start the run again")


def _resolve_run_args(args: argparse.Namespace) -> tuple[Scenario, dict | None]:
    """The scenario a `colswarm run` runs (with its overrides), and the checkpoint
    state it resumes from, if any; every flag checked before anything is written."""
    from .config import Scenario, ScenarioError, load_scenario, parse_override
    from .records import RunFolderError, check_resume_state, load_checkpoint

    if args.no_checkpoint and args.checkpoint_every is not None:
        raise UsageError("--no-checkpoint and --checkpoint-every contradict each other: give one")
    if args.every is not None and not args.stability and args.resume is None:
        raise UsageError("--every K applies to the stability analysis: give --stability with it")
    if args.every is not None and args.every < 1:
        raise UsageError(f"--every {args.every}: must be >= 1")
    if args.video is None and _given_video_options(args):
        raise UsageError(f"{_given_video_options(args)[0]} is a video option: give --video "
                         "FILE.mp4 with it")
    resume_state = None
    if args.resume is not None:
        if args.scenario or args.set or args.pattern or args.steps is not None or args.contacts \
                or args.record_every is not None or args.stability or args.out or args.video \
                or args.every is not None:
            raise UsageError("--resume RUN_DIR continues the run as it was started: give no "
                             "scenario, --set, --pattern, --steps, --contacts, --record-every, "
                             "--stability, --every, --out or --video with it")
        try:
            meta, resume_state = load_checkpoint(args.resume)
            sc = Scenario.from_dict(meta["scenario"], f"{args.resume}/checkpoint.npz")
            check_resume_state(sc, resume_state, args.resume / "checkpoint.npz")
            _check_resume_inputs(sc, meta, args.resume / "checkpoint.npz")
        except (RunFolderError, ScenarioError) as e:
            _refuse_if_busy(args.resume)  # a run still writing there: say that instead
            raise UsageError(str(e)) from None
        args.out = args.resume
        args.stability, args.every = meta["stability_every"] is not None, meta["stability_every"]
        args.stability_scope = _scope(meta)
        args.contacts = meta["contacts"]
    elif args.scenario is None:
        raise UsageError("give a SCENARIO file, or --resume RUN_DIR")
    else:
        sc = load_scenario(args.scenario)
    overrides = dict(parse_override(s) for s in args.set)
    if args.pattern:
        overrides["control.pattern"] = args.pattern
    if args.steps is not None:
        overrides["run.steps"] = args.steps
    if args.contacts and resume_state is None:
        overrides["run.contacts"] = args.contacts
    if args.record_every is not None:
        overrides["run.record_every"] = args.record_every
    if args.checkpoint_every is not None:
        if args.checkpoint_every < 0:
            raise UsageError(f"--checkpoint-every {args.checkpoint_every}: must be >= 0")
        overrides["run.checkpoint_every"] = args.checkpoint_every
    if overrides:
        sc = sc.with_overrides(overrides, source="command line")
    return sc, resume_state


def cmd_run(args: argparse.Namespace) -> int:
    try:
        return _cmd_run(args)
    except KeyboardInterrupt as e:
        out = getattr(args, "run_folder", None)
        raise _kept(e, "before the run started: nothing was written" if out is None else
                    f"the records are in {out}/ (its manifest says how far it got)") from None


def _cmd_run(args: argparse.Namespace) -> int:
    from .config import ScenarioError
    from .records import FolderLock, OutputError, prepare_out_dir, remove_stale
    from .simulate import Simulation

    sc, resume_state = _resolve_run_args(args)
    out = args.out or Path("runs") / f"{_safe_name(sc.name)}-{sc.control.pattern}"
    _check_memory(sc)  # from the scenario alone: before building the world (minutes at 1e6)
    # rejects degenerate parameters before anything is written
    try:
        sim = Simulation(sc, start_positions=None if resume_state is None else resume_state["p"])
    except ScenarioError as e:  # a check of the built world: name the file like load_scenario
        source = args.scenario if args.scenario is not None else args.resume
        if source is None or str(e).startswith(str(source)):
            raise
        raise ScenarioError(f"{source}: {e}") from None
    cold = sim.controller.cold_kernels
    if cold and not args.quiet:  # the progress bar would sit at 0 % meanwhile, unexplained
        print(f"colswarm: compiling {cold} kernels of the step loop (the first run here; "
              "numba caches them for the next ones)", file=sys.stderr)
    options = _video(args) if args.video is not None else None
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        raise UsageError(f"--video {args.video}: the file name must end in .mp4")
    created = _new_folders(out)
    try:
        prepare_out_dir(out, clean=False)  # fail before the run, not after it
        _check_space(out, sc)
        if args.video is not None:
            from .viz.render import RenderError, check_video_path

            try:
                check_video_path(args.video)
            except RenderError as e:
                raise UsageError(str(e)) from None
        lock = FolderLock(out).acquire()
        remove_stale(out)  # only now: another run's temporary files are its own
    except OutputError as e:
        _remove_empty(created)
        raise UsageError(str(e)) from None
    except (UsageError, KeyboardInterrupt):
        _remove_empty(created)
        raise
    try:
        args.run_folder = out  # from here on the folder says what became of the run
        return _run_locked(args, sc, sim, out, options, resume_state)
    finally:
        lock.release()


def _run_locked(args: argparse.Namespace, sc: Scenario, sim: object, out: Path, options: object,
                resume_state: dict | None) -> int:
    """The run itself, in a folder this process holds the lock of, through the
    one run-into-a-folder lifecycle (records.run_into: the manifest says
    "running" until the run ends, and whatever stops it, an error, a full disk,
    a second Ctrl-C, leaves the manifest saying so); the video recorder, the
    one-line errors and the summary are the command's own."""
    from .records import run_into
    from .records.lifecycle import failure
    from .simulate import Simulation

    assert isinstance(sim, Simulation)
    recorder = None
    stability_every = (args.every or 1) if args.stability else None
    # "max" only when continuing a run made so (a tune study's checkpoint)
    scope = getattr(args, "stability_scope", "all") if stability_every else "all"
    try:
        if args.video is not None:
            from .viz.render import VideoRecorder

            recorder = VideoRecorder(args.video, sc, sim.laws.label, options)  # type: ignore[arg-type]
        with _Signals() as signals:
            def signal_named(result: RunResult) -> None:
                if signals.received:
                    result.message = f"{result.message} ({signals.received})"

            outcome = run_into(
                out, sc, stability_every=stability_every, stability_scope=scope, reuse=False,
                resume="never" if resume_state is None else "auto", resume_state=resume_state,
                checkpoint=not args.no_checkpoint, lock=False, simulation=sim,
                progress=not args.quiet, on_frame=recorder,
                stop=lambda: signals.received is not None, on_result=signal_named)
            video = recorder.close() if recorder is not None else None
    except BaseException as e:  # noqa: BLE001 - the manifest says it, then it goes on up
        if recorder is not None:
            recorder.abort()
        # run_into's manifest says so already (failure(e)'s text); the video
        # recorder's close after the run leaves an ended manifest as it is
        raise _run_error(e, out, failure(e)[1]) from None
    result = outcome.result
    assert result is not None
    if not args.quiet:
        _print_run(result, out, recorder, video)
    if result.status == "diverged":
        print(f"colswarm: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    if result.status == "failed":  # a user law: what it did wrong, its traceback with --debug
        print(f"colswarm: error: {result.message}; the records so far are in {out}/",
              file=sys.stderr)
        if getattr(args, "debug", False) and result.detail:
            print(result.detail.rstrip(), file=sys.stderr)
        return EXIT_USAGE
    if result.status == "interrupted":
        print(f"colswarm: {result.message}; the records so far are in {out}/", file=sys.stderr)
        return signals.exit_code
    return 0


def _run_error(e: BaseException, out: Path, what: str) -> BaseException:
    """What ``colswarm run`` raises for ``e``, which stopped a run after it started
    (its manifest says ``what``): the one-line UsageError of a full disk or of
    memory, the interrupt with what was kept, or ``e`` itself."""
    if isinstance(e, KeyboardInterrupt):  # a second signal (or one before the loop): at once
        kept = ("its last checkpoint is kept: `colswarm run --resume` continues from it"
                if (out / "checkpoint.npz").is_file() else "its manifest says interrupted")
        return _kept(e, f"stopped at once, {out}/ was not finished ({kept})")
    if isinstance(e, OSError):
        return UsageError(what)
    if isinstance(e, MemoryError):
        return UsageError("out of memory during the run (raise run.record_every, lower "
                          "run.steps or the number of robots)")
    return e


def _print_run(result: RunResult, out: Path, recorder: object, video: object) -> None:
    """The summary of a finished ``colswarm run``: the run, the penetration
    warning of detect mode, the contact validation, the video, the stability
    analysis."""
    print(_summary(result, out))
    warning = result.penetration().warning()
    if warning:
        print(warning)
    if result.contacts is not None and result.contacts.rows:  # at every state (contacts.csv)
        print(result.contacts.summary()[0].upper() + result.contacts.summary()[1:] + ".")
    if recorder is not None:
        print(f"Video: {video} ({recorder.writer.frames} frames).")  # type: ignore[attr-defined]
    if result.stability is not None and len(result.stability):
        from .stability import S_RHO, S_STEP, S_SYMMETRIC

        st = result.stability
        print(f"Stability: largest spectral radius of A[k] {st[:, S_RHO].max():.4g} at step "
              f"{int(st[st[:, S_RHO].argmax(), S_STEP])} over {len(st)} analysed steps "
              f"({'symmetric' if st[:, S_SYMMETRIC].all() else 'non-symmetric at some steps'}).")


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench
    from .config import MAX_ROBOTS, ScenarioError, load_scenario

    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        raise UsageError(f"--sizes {args.sizes!r}: expected comma-separated integers") from None
    if not sizes:
        raise UsageError(f"--sizes {args.sizes!r}: give at least one size, e.g. 2500,10000")
    for n in sizes:
        if n < 1 or n > MAX_ROBOTS:
            raise UsageError(f"--sizes: {n} must be between 1 and {MAX_ROBOTS}")
        side = math.isqrt(n)
        if side * side != n:
            raise UsageError(f"--sizes: {n} is not a square number (the grid is m x m)")
    if args.scenario is not None:
        try:
            load_scenario(args.scenario)
        except ScenarioError as e:
            raise UsageError(f"--scenario: {e}") from None
    if args.steps < 1:
        raise UsageError("--steps: must be >= 1")
    if args.rounds < 1:
        raise UsageError("--rounds: must be >= 1")
    params = ("defaults", "calibrated") if args.params == "both" else (args.params,)
    run_bench(args.scenario, sizes, args.steps, args.pattern, args.contacts, args.profile,
              reference=args.reference, params=params, floor=not args.no_floor,
              rounds=args.rounds)
    if args.user_laws:
        from .bench import print_user_law_bench

        print_user_law_bench(args.scenario, sizes, args.steps, args.contacts)
    if not args.no_stability:
        from .bench import print_stability_bench

        print_stability_bench(args.scenario)
    if not args.no_render:
        from .bench import print_render_bench

        print_render_bench(args.scenario)
    if not args.no_view:
        from .bench import print_view_bench

        print_view_bench(args.scenario)
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from .records import RunFolderError
    from .viz.render import (
        RenderError,
        RenderInterrupted,
        check_video_path,
        render_run,
        render_still,
    )

    options = _video(args)
    out = args.output
    kind = out.suffix.lower()
    if kind not in (".mp4", ".png"):
        raise UsageError(f"-o {out}: the file name must end in .mp4 (a video) or .png "
                         f"(a still frame)")
    if kind == ".mp4" and args.at is not None:
        raise UsageError("--at K picks the frame of a still: give -o FILE.png with it")
    if kind == ".png":
        given = _given_video_options(args, ("fps", "frame_stride"))
        if given:
            raise UsageError(f"{given[0]} applies to videos, not to a still frame (-o {out})")
    # SIGTERM as Ctrl-C: the render stops at the next frame and removes its
    # temporary file; nothing is written (exit 143, or 130 for SIGINT)
    with _Signals() as signals:
        def stop() -> bool:
            return signals.received is not None

        try:
            if kind == ".png":
                path = render_still(args.run_dir, out, options, args.at, stop=stop)  # type: ignore[arg-type]
            else:
                check_video_path(out, "-o")
                path = render_run(args.run_dir, out, options, progress=not args.quiet,  # type: ignore[arg-type]
                                  stop=stop)
        except (RunFolderError, RenderError) as e:
            raise UsageError(str(e)) from None
        except (RenderInterrupted, KeyboardInterrupt):  # a second signal: at once
            print(f"colswarm: render interrupted ({signals.received or 'SIGINT'}); {out} was not "
                  f"written", file=sys.stderr)
            return signals.exit_code
    if not args.quiet:
        print(f"Wrote {path}.")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from .records import RunFolderError
    from .viz.plots import PlotError, PlotOptions, parse_window, plot_runs

    try:
        labels = None if args.labels is None else [t.strip() for t in args.labels.split(",")]
        window = None if args.window is None else parse_window(args.window)
        options = PlotOptions(labels=labels, window=window, overlay=args.overlay,
                              paper_titles=args.paper_titles, format=args.format, dpi=args.dpi,
                              width=args.width)
        paths = plot_runs(args.run_dirs, args.out, options)
    except (RunFolderError, PlotError) as e:
        raise UsageError(str(e)) from None
    except OSError as e:
        raise UsageError(f"--out {args.out}: cannot be written ({e.strerror or e})") from None
    print("Wrote " + ", ".join(str(p) for p in paths) + ".")
    return 0


def _claim(out: Path, kind: str) -> FolderLock:
    """The output folder of a batch command, checked, created, locked and marked."""
    from .records import OutputError, claim_output

    created = _new_folders(out)
    try:
        return claim_output(out, kind)
    except OutputError as e:
        _remove_empty(created)
        raise UsageError(str(e)) from None


def _check_batch_memory(scenarios: list[Scenario], workers: int, field: str) -> None:
    """Refuse a batch whose runs cannot fit in memory side by side (``workers`` at
    once), before anything is written."""
    from .simulate import available_memory, memory_needed

    if not scenarios:
        return
    need = max(memory_needed(s) for s in scenarios) * min(workers, len(scenarios))
    free = available_memory()
    if free is not None and need > free:
        raise UsageError(f"{field}: {min(workers, len(scenarios))} runs side by side would keep "
                         f"about {need / 2**30:.1f} GiB of records in memory, but "
                         f"{free / 2**30:.1f} GiB is available (fewer steps, a larger "
                         "run.record_every or fewer --workers)")


def _ended_runs(out: Path, folders: tuple[str, ...] = ("cases", "twins")) -> int:
    """How many run folders OUT/<folder>/*/ hold an ended run (complete or
    diverged: what a rerun reuses), for the line of an interrupted batch; the
    temporary files its stopped workers left there are removed."""
    import json

    from .records import RUN_FILES, remove_stale_temps

    n = 0
    for sub in folders:
        try:
            for folder in Path(out, sub).glob("*/"):
                # the temporary file of a write that the workers' end cut short
                remove_stale_temps(folder, RUN_FILES)
            mans = list(Path(out, sub).glob("*/manifest.json"))
        except OSError:
            continue
        for man in mans:
            try:
                status = json.loads(man.read_text()).get("status")
            except (OSError, ValueError, AttributeError):
                continue
            n += status in ("complete", "diverged")
    return n


def _batch_kept(out: Path, what: str) -> str:
    """The kept-text of an interrupted sweep or compare (``what``: its runs)."""
    n = _ended_runs(out)
    if not n:
        return f"no {what} had finished"
    subs = ", ".join(f"{sub}/" for sub in ("cases", "twins")
                     if next(iter(Path(out, sub).glob("*/manifest.json")), None) is not None)
    kept = (f"1 finished {what.removesuffix('s')} is" if n == 1
            else f"{n} finished {what} are")
    return (f"{kept} kept in {out}/" + (f" ({subs})" if subs else "")
            + f": the same command reuses {'it' if n == 1 else 'them'} and runs the rest")


def _workers(args: argparse.Namespace) -> int | None:
    """--workers checked: >= 1, and at most the cores this process may use (more
    would only share them: capped, with a warning line); None if not given."""
    if args.workers is None:
        return None
    if args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, not {args.workers}")
    from .experiments.parallel import cores

    n = cores()
    if args.workers > n:
        print(f"colswarm: warning: --workers {args.workers} is more than the {n} CPU "
              f"core{'s' if n > 1 else ''} here: using {n}", file=sys.stderr)
        return n
    return int(args.workers)


def cmd_table2(args: argparse.Namespace) -> int:
    import os

    from .config import load_scenario
    from .experiments.table2 import run_table2

    if args.every < 1 or (args.steps is not None and args.steps < 1):
        raise UsageError("--every and --steps must be >= 1")
    workers = _workers(args) or os.cpu_count() or 1
    if not args.scenario.is_file():
        raise UsageError(f"--scenario {args.scenario}: no such scenario file")
    sc = load_scenario(args.scenario)  # bad input fails here, with the field's name
    from .experiments.reproduce import apply_params, load_params, params_file, params_note
    from .experiments.table2 import case_scenario, cases

    ppath = params_file(args.params, args.scenario.parent)
    if ppath is not None and not ppath.is_file():
        raise UsageError(f"--params {args.params}: no parameter file {ppath}")
    params = load_params(ppath)
    sc = apply_params(sc, params, str(ppath))
    if args.out is None:
        args.out = Path("runs/table2" if ppath is None else f"runs/table2-{_params_tag(args)}")

    _check_batch_memory([case_scenario(sc, c, args.steps) for c in cases()[:1]], workers,
                        "--steps")
    lock = _claim(args.out, "table2")
    try:
        md, counts = run_table2(sc, args.out, workers, args.steps, args.every,
                                progress=not args.quiet,
                                note=params_note(args.params, ppath, params), scope=args.scope)
    except ValueError as e:
        raise UsageError(str(e)) from None
    except KeyboardInterrupt as e:  # run_table2 says what it kept
        raise _kept(e, f"nothing was written in {args.out}/") from None
    finally:
        lock.release()
    print(md, end="")
    reused = (f"; reused {counts['reused']} cells of the earlier {args.out}/table2.csv made from "
              "the same inputs (content key)" if counts["reused"] else "")
    print(f"Ran {counts['ran']} cells{reused}. Wrote {args.out}/table2.csv and "
          f"{args.out}/table2.md.")
    return 0


def _params_tag(args: argparse.Namespace) -> str:
    """The default output folder's suffix for --params: its name, or the file's stem."""
    return args.params if args.params == "calibrated" else Path(args.params).stem


def cmd_reproduce(args: argparse.Namespace) -> int:
    import os

    from .config import load_scenario
    from .experiments.reproduce import SCENARIOS, reproduce
    from .viz.plots import PlotError
    from .viz.render import RenderError

    text = args.seeds.strip()
    if not (text.isascii() and text.isdigit()) or not 1 <= int(text) <= 10000:
        raise UsageError(f"--seeds {args.seeds}: must be an integer from 1 to 10000 (the "
                         "number of seeds)")
    seeds = int(text)
    workers = _workers(args) or os.cpu_count() or 1
    for name in SCENARIOS:
        path = args.scenarios / f"{name}.toml"
        if not path.is_file():
            raise UsageError(f"--scenarios {args.scenarios}: no {name}.toml there")
        load_scenario(path)
    from .experiments.reproduce import params_file, scenarios

    ppath = params_file(args.params, args.scenarios)
    if ppath is not None and not ppath.is_file():
        raise UsageError(f"--params {args.params}: no parameter file {ppath}")
    # a bad parameter file fails here, before anything is written, naming the field
    scs = scenarios(args.scenarios, args.scale, ppath)
    if args.out is None:
        args.out = Path("runs/reproduce" if ppath is None
                        else f"runs/reproduce-{_params_tag(args)}")
    _check_batch_memory(list(scs.values()), workers, "--scale")
    lock = _claim(args.out, "reproduce")
    try:
        path, text = reproduce(args.scenarios, args.out, args.scale, workers,
                               progress=not args.quiet, videos=not args.no_videos,
                               params=args.params, seeds=seeds)
    except OSError as e:
        raise UsageError(f"--out {args.out}: cannot be written ({e.strerror or e})") from None
    except (PlotError, RenderError) as e:  # a figure or video there colswarm did not write
        raise UsageError(str(e).splitlines()[0]) from None
    except KeyboardInterrupt as e:
        # --seeds K > 1: the runs are in runs/seed-<s>/
        n = _ended_runs(args.out, ("runs",) if seeds == 1
                        else tuple(f"runs/seed-{s}" for s in range(seeds)))
        t2 = getattr(e, "kept", None)  # Table 2's, if it was running
        e.kept = None  # type: ignore[attr-defined]
        runs = "1 finished run is" if n == 1 else f"{n} finished runs are"
        raise _kept(e, f"no REPORT.md; {runs} kept in {args.out}/runs/"
                    + (f"; Table 2: {t2}" if t2 else ": the same command reuses them")) from None
    finally:
        lock.release()
    summary = text.split("## Summary", 1)[1].split("##", 1)[0].strip()
    print(summary)
    print(next(line for line in text.splitlines() if line.startswith("Parameters: ")))
    print(f"Wrote {path}.")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import os

    from .experiments.parallel import SchedulerError
    from .experiments.sweep import load_sweep, run_sweep
    from .records import OutputError

    workers = _workers(args)
    # the whole sweep file (every case) is validated before anything is created, and
    # run_sweep reaches the scheduler before it makes --out: a bad input leaves nothing
    sweep = load_sweep(args.sweep_file, progress=not args.quiet)
    from .experiments.sweep import rank_metric

    try:
        rank_metric(args.rank, not args.no_twins)
    except ValueError as e:
        raise UsageError(str(e)) from None
    from .config import Scenario as _Scenario

    _check_batch_memory([_Scenario.from_dict(c.scenario) for c in sweep.cases[:1000]],
                        workers or os.cpu_count() or 1, "run.steps")
    try:
        s = run_sweep(sweep, args.out, workers, args.scheduler, progress=not args.quiet,
                      twins=not args.no_twins, rank=args.rank)
    except (SchedulerError, OutputError) as e:
        raise UsageError(str(e)) from None
    except KeyboardInterrupt as e:
        kept = _batch_kept(args.out, "runs")
        if _ended_runs(args.out) and (args.out / "results.csv").is_file():
            kept += f" ({args.out}/results.csv lists the finished cases)"
        raise _kept(e, kept) from None
    over = ""
    if "overhead_fraction" in s:
        over = (f"; Dask: {s['compute_s']:.1f} s computing in {s['elapsed_s']:.1f} s wall, "
                f"idle or scheduling {100 * s['overhead_fraction']:.1f} % of worker time")
    because = ", ".join(f"{n} {why}" for why, n in s["ran_because"].items())
    ran = f"ran {s['ran']}" + (f" ({because})" if because else "")
    reused = f"reused {s['reused']}" + (" (same inputs)" if s["reused"] else "")
    print(f"Sweep '{s['name']}': {s['cases']} cases, {ran}, {reused}, {len(s['failed'])} "
          f"failed or diverged{over}; {s['twins']} no-obstacle twins ({s['twins_ran']} ran). "
          f"Wrote {args.out}/results.csv and {args.out}/summary.md (ranked by {s['rank']}).")
    for cid in s["failed"]:
        print(f"  failed: {cid}", file=sys.stderr)
    return 1 if s["failed"] else 0


def cmd_compare(args: argparse.Namespace) -> int:
    import os

    from .config import Scenario, parse_override
    from .experiments.compare import CompareError, parse_patterns, parse_seeds, plan, run_compare
    from .experiments.parallel import SchedulerError
    from .records import OutputError

    workers = _workers(args)
    if args.steps is not None and args.steps < 1:
        raise UsageError(f"--steps {args.steps}: must be >= 1")
    # every option and scene is checked before anything is created
    try:
        patterns = parse_patterns(args.patterns)
        seeds = parse_seeds(args.seeds) if args.seeds is not None else None
        overrides = dict(parse_override(s) for s in args.set)
        if args.steps is not None:
            overrides["run.steps"] = args.steps
        cmp = plan(args.scenarios, patterns, seeds, overrides)
    except CompareError as e:
        raise UsageError(str(e)) from None
    _check_batch_memory([Scenario.from_dict(c.scenario) for c in cmp.cases[:1000]],
                        workers or os.cpu_count() or 1, "run.steps")
    created = _new_folders(args.out)
    try:
        s = run_compare(cmp, args.out, workers, args.scheduler, progress=not args.quiet,
                        latex=args.latex)
    except (SchedulerError, OutputError) as e:
        _remove_empty(created)
        raise UsageError(str(e)) from None
    except KeyboardInterrupt as e:
        raise _kept(e, _batch_kept(args.out, "runs")) from None
    print(f"Compare: {s['cases']} runs, ran {s['ran']}, reused {s['reused']} (same inputs), "
          f"{len(s['failed'])} failed or diverged; {s['twins']} no-obstacle twins "
          f"({s['twins_ran']} ran). Wrote {args.out}/compare.csv, {args.out}/cases.csv, "
          f"{args.out}/summary.md" + (f", {args.out}/compare.tex" if args.latex else "")
          + f" and {args.out}/compare.png.")
    for scene, verdict in s["verdicts"].items():
        print(f"  {scene}: the paper's ranking {verdict}")
    for cid in s["failed"]:
        print(f"  failed: {cid}", file=sys.stderr)
    return 1 if s["failed"] else 0


def cmd_tune(args: argparse.Namespace) -> int:
    import os

    from .config import Scenario
    from .experiments.parallel import SchedulerError
    from .experiments.tune import TuneError, load_study, recovered_text, run_tune
    from .records import OutputError

    workers = _workers(args)
    if args.trials is not None and args.trials < 1:
        raise UsageError(f"--trials: must be >= 1, not {args.trials}")
    # the whole study file (every run, every range) is validated before anything is
    # created, and run_tune reaches the scheduler before it makes --out
    study = load_study(args.study_file)
    if args.trials is not None and study.sampler["kind"] == "grid":
        import math

        size = math.prod(len(p.grid()) for p in study.params)
        if args.trials > size:
            raise UsageError(f"--trials {args.trials}: above the grid's {size} points")
    _check_batch_memory([Scenario.from_dict(r.scenario) for r in study.runs],
                        workers or os.cpu_count() or 1, "run.steps")
    created = _new_folders(args.out)
    try:
        s = run_tune(study, args.out, args.trials, workers, args.scheduler,
                     progress=not args.quiet)
    except (SchedulerError, OutputError, TuneError) as e:
        _remove_empty(created)
        raise UsageError(str(e)) from None
    except KeyboardInterrupt as e:
        raise _kept(e, _tune_kept(args.out)) from None
    states = ", ".join(f"{n} {k}" for k, n in sorted(s["states"].items()))
    again = recovered_text(s)  # what became of trials a dead process left running
    best = ("no trial completed" if s["best"] is None else
            f"best trial {s['best']} ({', '.join(f'{v:.6g}' for v in s['best_values'])})")
    from .experiments.tune import trials_line

    print(f"Study '{s['name']}': {trials_line(s)} ({states}){again}; {best}. "
          f"Wrote {args.out}/trials.csv, {args.out}/summary.md"
          + (f", {args.out}/best.toml" if s["best"] is not None else "") + ".")
    return 0 if s["best"] is not None else 1


def exit_code(e: BaseException) -> int:
    """The exit code of an interruption: 143 for SIGTERM, else 130."""
    return EXIT_TERMINATED if getattr(e, "signame", None) == "SIGTERM" else EXIT_INTERRUPTED


def _kept(e: KeyboardInterrupt, text: str) -> KeyboardInterrupt:
    """``e`` with what the interrupted command kept (printed on its one line)."""
    if getattr(e, "kept", None) is None:
        e.kept = text  # type: ignore[attr-defined]
    return e


def _tune_kept(out: Path) -> str:
    """The kept-text of an interrupted study: its finished trials (study.db)."""
    import csv

    try:
        with open(out / "trials.csv", newline="") as fh:
            n = sum(r.get("state") not in ("RUNNING", "WAITING")
                    and r.get("status") != "interrupted" for r in csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error):
        return "no trial had finished"
    return (f"the study's {n} finished trials are kept in {out}/study.db (trials.csv): the "
            "same command continues it (trials left running are queued to be asked again)")


def cmd_schema(args: argparse.Namespace) -> int:
    from .config import schema_markdown

    print(schema_markdown())
    return 0


def cmd_patterns(args: argparse.Namespace) -> int:
    from .patterns import PATTERNS

    for k, p in PATTERNS.items():
        print(f"({k}) {p.name:15s} weights ({p.weight:>2s})  obstacle potential {p.potential}")
    return 0


def _no_arguments(p: argparse.ArgumentParser) -> None:
    pass


#: the subcommands, in the order of ``colswarm --help``
COMMANDS: tuple[Command, ...] = (
    Command("run", "run a scenario and write a run folder",
            lambda: ("Run a scenario file for one pattern and write a run folder with "
                 "trajectory.npz, metrics.csv and manifest.json."),
            _run_arguments, cmd_run),
    Command("render", "render a saved run folder to an MP4",
            lambda: ("Re-render a run folder's trajectory.npz to an MP4 video (H.264, yuv420p) "
                 "in the style of the paper's videos, without a display."),
            _render_arguments, cmd_render),
    Command("plot", "the paper's figures (Figs. 7-11 and more) from run folders",
            lambda: ("Write figures comparing run folders (or sweep cases): fig7_vg, "
                 "fig8_trajectories, fig9_trajectories_zoom, fig10_head_x, "
                 "fig11_spectral_radius (runs made with --stability), formation_error, "
                 "clearance.  Each run is labelled by its pattern and the parameters in "
                 "which the runs differ; obstacles are outlines over the paths, and robot "
                 "centres inside an obstacle are marked red."),
            _plot_arguments, cmd_plot),
    Command("bench", "measure steps/s and the split of a step",
            lambda: ("Time the trajectory scenario's step loop at several swarm sizes, at the "
                 "default and the calibrated parameters, and print the median steps/s, the "
                 "split of a step (controller, engine, contacts, metrics), the robot-robot "
                 "term's pairs and time, and the step against its floor (the longer of the "
                 "engine alone and the controller + metrics alone)."),
            _bench_arguments, cmd_bench),
    Command("table2", "regenerate the paper's Table 2 (stability per pattern, gain, range)",
            lambda: ("Run the stability scenario for the five patterns x ko in {1000, 1200, 1400, "
                 "1600} (rho as in the scenario) and rho in {5, 15} (ko as in the scenario), "
                 "with the stability analysis; write table2.csv and table2.md (each value the "
                 "largest spectral radius over the run, beside the paper's) and say for each "
                 "column whether (e) is the smallest."),
            _table2_arguments, cmd_table2),
    Command("reproduce", "run the paper's experiments and check its claims (REPORT.md)",
            lambda: ("Run the trajectory (both contact modes and without obstacles), stability "
                 "and convergence experiments for all five patterns, Table 2, the figures and "
                 "the videos, and write REPORT.md: one section per claim of the paper with "
                 "the measured figures, each claim split into sub-claims with a verdict each "
                 "(holds / fails / not testable at this scale) under thresholds fixed in code, "
                 "and the claim's verdict their conjunction."),
            _reproduce_arguments, cmd_reproduce),
    Command("sweep", "run a parameter sweep on Dask (local or a cluster)",
            lambda: ("Run every case of a sweep file (patterns x seeds x the product of axes, or "
                 "a list of cases) on Dask distributed: an embedded LocalCluster by default, "
                 "or an existing cluster. Each case writes OUT/cases/<id>/; OUT/results.csv "
                 "gets a row per case as it finishes; OUT/summary.md ranks them (--rank) "
                 "with a plot over the axes (OUT/summary.png). Each distinct configuration "
                 "is also run without obstacles (OUT/twins/<id>/), so results.csv reports "
                 "each case's end formation error relative to that twin. Rerunning into the same --out reuses "
                 "a case only if its folder holds an ended run made from the same inputs "
                 "(its content key); the others run again."),
            _sweep_arguments, cmd_sweep),
    Command("compare", "the patterns side by side on several scenes: the paper's claim metrics",
            lambda: ("Run every pattern of --patterns on each SCENARIO (x each seed of --seeds) "
                 "on Dask, each with its no-obstacle twin, and write OUT/compare.csv (one "
                 "row per scene and pattern: oscillation, recovery, stagnation, min "
                 "clearance, contacts, robots inside obstacles and a safety rank; over several seeds their mean, std, min, max and "
                 "n), OUT/cases.csv (one row per run), OUT/summary.md (a table per scene, "
                 "the patterns ranked per metric, whether the paper's ranking holds) and "
                 "OUT/compare.png. Rerunning into the same --out reuses every run made "
                 "from the same inputs (content key)."),
            _compare_arguments, cmd_compare),
    Command("tune", "tune parameters with Optuna on Dask (local or a cluster)",
            lambda: ("Run (or continue) an Optuna study whose trials are colswarm runs: the "
                 "parameters, objectives and constraints of a study file, ask/tell with as "
                 "many trials in flight as Dask workers, stored in OUT/study.db (SQLite). "
                 "The same command again continues the study: trials an interrupted or "
                 "killed process left running are marked failed and their parameters queued "
                 "to be asked again, finished ones are kept, and "
                 "the study stops when --trials trials have finished. Writes "
                 "OUT/trials.csv, OUT/best.toml, OUT/summary.md and OUT/figures/."),
            _tune_arguments, cmd_tune),
    Command("view", "watch a scenario live in a window, or replay a run folder",
            _view_description, _view_arguments, cmd_view),
    Command("schema", "print the scenario schema (markdown)",
            lambda: "Print every scenario field with its rule, default and meaning.",
            _no_arguments, cmd_schema),
    Command("patterns", "list the paper's five patterns",
            lambda: "List the patterns (a)-(e) and the laws each combines.",
            _no_arguments, cmd_patterns),
)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: parse ``argv`` (default sys.argv[1:]), run the command,
    return its exit code.  SIGINT and SIGTERM are handled for the call (the
    caller's handlers are restored after it): the first ends the command with
    one line saying what was kept, exit 130 or 143."""
    stop = _Stop()
    old = stop.install()
    started: list[str] = []  # the command, once dispatched
    try:
        return _main(argv, started)
    except KeyboardInterrupt as e:
        name = getattr(e, "signame", None) or (stop.received[0] if stop.received else "SIGINT")
        kept = getattr(e, "kept", None) or (None if started else "nothing was written")
        print(f"colswarm: interrupted ({name})" + (f"; {kept}" if kept else ""), file=sys.stderr)
        return EXIT_TERMINATED if name == "SIGTERM" else EXIT_INTERRUPTED
    finally:
        _restore(old)


def _main(argv: Sequence[str] | None, started: list[str]) -> int:
    for stream in (sys.stdout, sys.stderr):
        # a terminal that cannot print a character (a non-UTF-8 locale) gets an
        # escape instead of a UnicodeEncodeError after the run
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            reconfigure(errors="backslashreplace")
    from .config import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    started.append(args.command)
    try:
        return {c.name: c for c in COMMANDS}[args.command].run(args)
    except (ScenarioError, UsageError) as e:
        print(f"colswarm: error: {e}", file=sys.stderr)
        detail = _law_detail(e)
        if getattr(args, "debug", False) and detail:  # a user law's own traceback
            print(detail.rstrip(), file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:  # e.g. the disk filled up while writing: no file is half-written
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"colswarm: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE


def _law_detail(e: BaseException) -> str:
    """The traceback of the user law (colswarm.laws.user.LawError.detail) that
    caused ``e``, found along its causes and contexts (an error re-raised with
    the file's name in front keeps the LawError as its context); "" if none."""
    seen: set[int] = set()
    stack: list[BaseException | None] = [e]
    while stack:
        x = stack.pop()
        if x is None or id(x) in seen:
            continue
        seen.add(id(x))
        detail = getattr(x, "detail", "")
        if isinstance(detail, str) and detail:
            return detail
        stack += [x.__cause__, x.__context__]
    return ""


def _end_compilation() -> None:
    """Stop the kernels' background compilation (its thread and helper process,
    colswarm.kernels.background), as its atexit hook would: entry() leaves by
    os._exit, which runs no atexit hook, and an interrupted run may leave it
    compiling.  The thread ends after the kernel it is compiling."""
    bg = sys.modules.get("colswarm.kernels.background")
    finish = getattr(bg, "_finish", None)
    if not callable(finish):
        return
    finish()
    # a join that a signal interrupted (the run's wait for the kernels) can leave
    # a thread marked as stopped while it still runs (CPython before 3.13), and
    # the join above then returns at once: wait for the thread itself to end
    # (its kernel, then its clean-up: the helper and its claim folder)
    import time

    deadline = time.monotonic() + 120
    while _compiling_threads(bg) and time.monotonic() < deadline:
        time.sleep(0.02)


def _compiling_threads(bg: object) -> set[int]:
    """The idents of the compile threads of ``bg`` (colswarm.kernels.background)
    that still run: a listed thread's ident whose live stack is in bg's code.
    (An ended thread's ident is reused by the next thread started, e.g. tqdm's
    monitor: the ident alone kept entry() waiting its full 120 s after a run.)"""
    home = getattr(bg, "__file__", None)
    frames = sys._current_frames()
    running = set()
    for t in getattr(bg, "_threads", ()):
        frame = frames.get(t.ident) if t.ident is not None else None
        while frame is not None and frame.f_code.co_filename != home:
            frame = frame.f_back
        if frame is not None:
            running.add(t.ident)
    return running


def _run_finalizers() -> None:
    """multiprocessing's exit work, which os._exit skips: the finalizers of its
    objects that are still alive (the queues and locks of a Dask cluster that an
    interruption closed), whose semaphores its resource tracker would otherwise
    report as "leaked" on stderr once this process is gone."""
    util = sys.modules.get("multiprocessing.util")
    if util is None:
        return
    import gc

    gc.collect()
    run = getattr(util, "_run_finalizers", None)
    if callable(run):
        run()


def entry() -> None:
    """The ``colswarm`` command: main(), then exit without tearing down the
    interpreter.  Every file is written and closed by then; what is skipped is
    freeing the pymunk space body by body, which takes over a minute for a
    million robots.  SIGINT and SIGTERM are handled from the first line on
    (before the heavy imports); the compile helper is stopped before the exit."""
    stop = _Stop()
    stop.install()
    import os

    code = EXIT_INTERRUPTED
    try:
        try:
            if _EARLY is not None and _EARLY.received:  # during python -m's imports
                raise Interrupted(_EARLY.received[0])
            code = main()
        except KeyboardInterrupt as e:  # between entry()'s first line and main()'s
            print(f"colswarm: interrupted ({getattr(e, 'signame', 'SIGINT')})", file=sys.stderr)
            code = exit_code(e)
        except SystemExit as e:  # --help, --version, a usage error: argparse's own exit
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USAGE)
            if e.code is not None and not isinstance(e.code, int):
                print(e.code, file=sys.stderr)
        except BaseException:  # noqa: BLE001 - a bug: its traceback, as Python prints it
            import traceback

            traceback.print_exc()
            code = 1
        stop.received.append("(exiting)")  # from here on a signal is only recorded
        _end_compilation()
        _run_finalizers()
        sys.stdout.flush()
        sys.stderr.flush()
    except KeyboardInterrupt as e:  # a signal in the short window before the line above
        code = exit_code(e) if code == 0 else code
    finally:
        os._exit(code)


if __name__ == "__main__":
    entry()
