"""Scenario schema: frozen dataclasses, TOML in, one-line errors naming the field.

A scenario file has these tables (every key optional, defaults in brackets;
the docs' scenario schema page, docs/reference/schema.md, is generated from
the same ``Spec``s and lists them all):

    name, description
    [formation]   ranks, files, spacing, head_x, center_y, jitter, seed, shape,
                  half_angle, angle, count, path (the last five only for non-grid
                  shapes, omitted from to_dict while at their defaults)
    [robot]       radius
    [control]     pattern, weight, potential, eps, alpha, kg, kc, sigma_c,
                  rho, rho_reading, sigma, D, kx, ky, cs, theta_s, c0, cutoff_tol
    [target]      mode, xg
    [[obstacles]] x, y, radius, ko, sigma_o, velocity, path, speed, path_end,
                  shape, vertices                (one table per obstacle)
    [run]         steps, record_every, contacts, substeps, max_step
    [noise]       sensing, actuation, seed   (omitted from to_dict while all 0)

A float field may be written as an expression string, ``theta_s = "pi/3"``
(numbers, pi, + - * /, parentheses: colswarm.expr); it becomes the float
Python computes for ``math.pi / 3``.  Loading rejects unknown keys, wrong types (a bool is not a number, a float
is not an integer), non-finite numbers and out-of-range values, raising
:class:`ScenarioError` with ``<source>: <field>: <rule>``.

From Python::

    sc = load_scenario("scenarios/trajectory.toml")
    sc = sc.with_overrides({"control.eps": 0.05, "run.steps": 200})
"""

from __future__ import annotations

import copy
import math
import stat
import threading
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from .laws import user
from .laws.potentials import C0_MODES, min_elliptic_width
from .laws.table import POTENTIAL_NAMES, POTENTIALS, WEIGHT_LAWS, WEIGHTS
from .laws.weights import DEFAULT_RHO_READING, RHO_READINGS, detection_range
from .patterns import PATTERNS, Laws
from .scene.forest import ForestError, place_circles
from .scene.formation import SHAPES as FORMATION_SHAPES
from .scene.formation import Formation, FormationError, Grid, from_file, hex_lattice, line, wedge
from .scene.motion import PATH_ENDS, path_positions
from .scene.shapes import SHAPES as OBSTACLE_SHAPES
from .scene.shapes import check_core
from .spec import (  # noqa: F401 - the field machinery, importable from here as before
    _ARRAYS,
    _OPAQUE,
    _REPR,
    MAX_INT,
    MAX_WAYPOINTS,
    ScenarioError,
    Spec,
    _brief,
    _build_section,
    _checked,
    _f,
    _plain,
    _Repr,
    _show,
    _spec,
    build_table,
    schema_rows,
)

MAX_ROBOTS = 1_000_000
MAX_STEPS = 10_000_000
#: Every coordinate a scenario places (robots, obstacles, target) stays within
#: +-MAX_COORD: pymunk's spatial hash overflows its integer cell index near
#: 3.2e9 (and then hangs in Space.add), and at 1e7 a double still resolves
#: 2e-9, far below any length of the model.  A run whose robots leave
#: +-RUNAWAY_COORD stops as diverged.
MAX_COORD = 1e7
RUNAWAY_COORD = 1e9
#: pymunk's spatial hash turns a coordinate into an int cell index (x / cell):
#: past 2^31 cells it overflows and loops for ever.  The scene must start within
#: HASH_CELLS cells of the origin, and a run stops (runaway) before a robot
#: would be stepped beyond it.
HASH_CELLS = 2.0**29
#: ... and an obstacle of radius R covers about (2 R / cell)^2 of its cells: past a
#: radius of 500 cells (a million cells, about 2 s in Space.add) it is refused
MAX_OBSTACLE_CELLS = 500.0


@dataclass(frozen=True)
class FormationConfig:
    def __post_init__(self) -> None:
        _checked(self, "formation")

    ranks: int = _f(100, "int", "m: number of ranks (rows, counted from the head)", ge=1, fixed=True)
    files: int = _f(100, "int", "n: number of files (columns, counted from the left)", ge=1, fixed=True)
    spacing: float = _f(1.0, "float", "d: desired distance between neighbours", gt=0, le=1e5, fixed=True)
    head_x: float = _f(99.0, "float", "initial x of the head rank (rank 0)", ge=-MAX_COORD,
                       le=MAX_COORD, fixed=True)
    center_y: float = _f(199.5, "float", "initial y of the centre of the files", ge=-MAX_COORD,
                         le=MAX_COORD, fixed=True)
    jitter: float = _f(0.0, "float", "std. dev. of a Gaussian jitter added to each initial coordinate",
                       ge=0, le=1e5, fixed=True)
    seed: int = _f(0, "int", "seed of the initial jitter", ge=0, fixed=True)
    shape: str = _f("grid", "str", "the formation graph (docs/guide/scenarios.md, Formation shapes): 'grid' "
                    "(ranks x files, the paper's), 'wedge' (a V of `ranks` rows, 2 ranks - 1 "
                    "robots), 'hex' (ranks x files on a hexagonal lattice), 'line' (`count` "
                    "robots) or 'file' (offsets and edges from `path`)", omit_default=True,
                    choices=FORMATION_SHAPES, fixed=True)
    half_angle: float = _f(45.0, "float", "wedge: the angle between each arm and the heading, "
                           "in degrees (not radians: no pi)", omit_default=True, ge=1, le=90,
                           unit="degrees", fixed=True)
    angle: float = _f(0.0, "float", "line: the angle between the line and the heading, in "
                      "degrees (not radians: no pi; 0: one behind the other, 90: abreast)",
                      omit_default=True, ge=0, le=90, unit="degrees", fixed=True)
    count: int = _f(10, "int", "line: number of robots (a line needs an edge: >= 2)",
                    omit_default=True, ge=2, fixed=True)
    path: str = _f("", "str", "file: a CSV or NPZ of robot offsets (from head_x, center_y) and "
                   "edges (docs/guide/scenarios.md, Formation files); relative to the folder of the file that gives it "
                   "(scenario or sweep file; --set: the current folder), held absolute",
                   omit_default=True, fixed=True)


#: the [formation] fields each shape uses beyond spacing, head_x, center_y,
#: jitter, seed (a shape-specific field set for another shape is an error)
SHAPE_FIELDS = {"grid": ("ranks", "files"), "wedge": ("ranks", "half_angle"),
                "hex": ("ranks", "files"), "line": ("count", "angle"), "file": ("path",)}


def build_formation(f: FormationConfig) -> Formation:
    """The formation graph of a [formation] table (FormationError if it
    cannot be built: a formation file's rules, docs/guide/scenarios.md, Formation files)."""
    if f.shape == "grid":
        return Grid(f.ranks, f.files, f.spacing, f.head_x, f.center_y)
    if f.shape == "wedge":
        return wedge(f.ranks, f.half_angle, f.spacing, f.head_x, f.center_y)
    if f.shape == "hex":
        return hex_lattice(f.ranks, f.files, f.spacing, f.head_x, f.center_y)
    if f.shape == "line":
        return line(f.count, f.angle, f.spacing, f.head_x, f.center_y)
    if not f.path:
        raise FormationError("formation.path", "shape 'file' needs the path of a formation "
                             "file (CSV or NPZ, docs/guide/scenarios.md, Formation files)")
    return from_file(f.path, f.spacing, f.head_x, f.center_y)


@dataclass(frozen=True)
class RobotConfig:
    def __post_init__(self) -> None:
        _checked(self, "robot")

    radius: float = _f(0.1, "float", "r: robot radius", gt=0, le=1e5, fixed=True)


def _param_numbers(params: Any) -> Any:
    """[control.params] with expressions ("pi/3", as a float field takes them)
    as their numbers; anything else as it is, for check_params to judge."""
    if not isinstance(params, Mapping):
        return params
    number = Spec("float", "a user law's parameter")  # its rule and message for an expression
    return {key: number.check(f"control.params.{key}", value) if isinstance(value, str) else value
            for key, value in params.items()}


#: a user law (colswarm.laws.user) beside the built-in names of control.weight/potential
_USER_LAW: dict[str, Any] = {"also": r".+:[A-Za-z_][A-Za-z0-9_]*",
             "also_noun": "your own law, 'file.py:function' or 'package.module:function'"}


@dataclass(frozen=True)
class ControlConfig:
    def __post_init__(self) -> None:
        _checked(self, "control")
        if self.potential_hessian and not user.is_reference(self.potential):
            raise ScenarioError("control.potential_hessian: only for your own potential "
                                "(control.potential = 'file.py:function')")
        if self.potential_hessian and not user.is_reference(self.potential_hessian):
            raise ScenarioError("control.potential_hessian: must be 'file.py:function' or "
                                f"'package.module:function', got {_brief(self.potential_hessian)}")
        if self.params is not None:
            try:
                params = user.check_params(_param_numbers(self.params))
            except user.LawError as e:
                raise ScenarioError(str(e)) from None
            object.__setattr__(self, "params", params or None)

    pattern: str = _f("e", "str", "the paper's pattern (a)-(e) of Sec. 5", choices=tuple(PATTERNS))
    weight: str = _f("pattern", "str", "network weight law, by equation number; 'pattern' = the "
                     "pattern's; or your own law, 'file.py:function' (a path relative to the "
                     "scenario file) or 'package.module:function'",
                     choices=("pattern",) + WEIGHT_LAWS, most=4096, **_USER_LAW)
    potential: str = _f("pattern", "str", "obstacle potential; 'pattern' = the pattern's; or your "
                        "own, 'file.py:function' or 'package.module:function'",
                        choices=("pattern",) + POTENTIAL_NAMES, most=4096, **_USER_LAW)
    potential_hessian: str = _f("", "str", "your own potential's Hessian, 'file.py:function' "
                                "returning (V_xx, V_xy, V_yy); '' = finite differences of its "
                                "gradient", omit_default=True, most=4096)
    params: Mapping[str, float] | None = _f(None, "table", "your own laws' parameters, name = number, passed to them "
                     "by keyword ([control.params]; sweep and tune vary control.params.NAME)",
                     omit_default=True)
    eps: float = _f(0.1, "float", "epsilon of the formation law (13)", gt=0, lt=1)
    alpha: float = _f(0.01, "float", "alpha, the step size of the gradient terms (15), (17), (26)", gt=0)
    kg: float = _f(0.05, "float", "kg, target gain (14)", ge=0)
    kc: float = _f(5.0, "float", "kc, robot-robot repulsion gain (16)", ge=0)
    sigma_c: float = _f(0.1, "float", "sigma_c, robot-robot Gaussian width (16)", gt=0)
    rho: float = _f(50.0, "float", "rho, sensing range (7), (17), (20)", gt=0)
    rho_reading: str = _f(DEFAULT_RHO_READING, "str",
                          "what rho gates: 'paper-7-20' (7), (20) and (17); 'all-weights' also "
                          "(19), (21); 'sensing' also the detection (18), within min(D, rho)",
                          choices=RHO_READINGS)
    sigma: float = _f(0.8, "float", "sigma, disconnection threshold of (20)", ge=0)
    D: float = _f(10.0, "float", "D, obstacle detection threshold (18)", ge=0)
    kx: float = _f(0.05, "float", "kx of (25)", ge=0)
    ky: float = _f(0.05, "float", "ky of (25)", ge=0)
    cs: float = _f(1.5, "float", "cs of the angle weight (24)", gt=0)
    theta_s: float = _f(math.pi / 3, "float", "theta_s [rad] of (24), (25)", gt=0, le=math.pi)
    c0: str = _f("continuous", "str", "constant c0 of (24): 'continuous' (w(theta_s) = 0) or 'printed'",
                 choices=C0_MODES)
    cutoff_tol: float = _f(1e-12, "float", "robot-robot pairs whose Gaussian is below this are skipped",
                           gt=0, le=1e-6)

    @property
    def detection_range(self) -> float:
        """The threshold of (18) in force: D, or min(D, rho) under the "sensing"
        reading of rho."""
        return detection_range(self.rho_reading, self.D, self.rho)


@dataclass(frozen=True)
class TargetConfig:
    def __post_init__(self) -> None:
        _checked(self, "target")

    mode: str = _f("common", "str", "'common': xg for all; 'per_rank': xg - a d for rank a (Fig. 7); for "
                   "another shape xg minus the robot's depth behind the leaders",
                   choices=("common", "per_rank"))
    xg: float = _f(400.0, "float", "target x coordinate (14)", ge=-MAX_COORD, le=MAX_COORD)


@dataclass(frozen=True)
class ObstacleConfig:
    def __post_init__(self) -> None:
        _checked(self, "obstacle")

    x: float = _f(MISSING, "float", "x of the centre p_o (segment, polygon: the reference point)", ge=-MAX_COORD, le=MAX_COORD, fixed=True)
    y: float = _f(MISSING, "float", "y of the centre p_o (segment, polygon: the reference point)", ge=-MAX_COORD, le=MAX_COORD, fixed=True)
    radius: float = _f(MISSING, "float", "R: obstacle radius (segment: half its thickness, the wall is 2R wide; polygon: rounding radius)", gt=0, le=1e6, fixed=True)
    ko: float = _f(MISSING, "float", "ko, obstacle gain (22), (25)", ge=0)
    sigma_o: float = _f(MISSING, "float", "sigma_o, obstacle Gaussian width (22), (25)", gt=0)
    velocity: tuple[float, float] = _f((0.0, 0.0), "vec2", "[vx, vy]: constant velocity per step "
                                       "(the centre at step k is p_o + k v; docs/guide/scenarios.md, Moving "
                                       "obstacles)", omit_default=True, ge=-1e6, le=1e6, fixed=True)
    path: tuple[tuple[float, float], ...] = _f(
        (), "points", "waypoints [[x, y], ...] after the centre (x, y): the obstacle moves along "
        "them at `speed` (not with a velocity)", omit_default=True, ge=-MAX_COORD, le=MAX_COORD, fixed=True)
    speed: float = _f(0.0, "float", "speed along `path`, d per step", omit_default=True, ge=0,
                      le=1e6, fixed=True)
    path_end: str = _f("stop", "str", "at the path's end: 'stop' there, 'loop' (on to the start "
                       "and round again) or 'reverse' (back and forth)", omit_default=True,
                       choices=PATH_ENDS, fixed=True)
    shape: str = _f("circle", "str", "the core: 'circle' (the point (x, y)), 'segment' (a wall "
                    "2R thick), 'polygon' (convex, rounded by R) or 'polyline' (one wall 2R thick "
                    "along an open chain of segments); docs/guide/scenarios.md, Obstacle shapes",
                    omit_default=True, choices=OBSTACLE_SHAPES, fixed=True)
    vertices: tuple[tuple[float, float], ...] = _f(
        (), "points", "the core's points [[x, y], ...] relative to (x, y): a segment's 2 end "
        "points, a polygon's 3 to 64 corners (convex, in order), a polyline's 2 to 64 points "
        "(in order along the wall)", omit_default=True,
        ge=-MAX_COORD, le=MAX_COORD, fixed=True)

    @property
    def moving(self) -> bool:
        return self.velocity != (0.0, 0.0) or (bool(self.path) and self.speed > 0)

    def path_positions(self, steps: Any) -> Any:
        """The centre (len(steps), 2) at the steps given, along ``path``: the arc
        length speed k along the polyline from (x, y), then as ``path_end`` says
        (colswarm.scene.motion.path_positions)."""
        return path_positions((self.x, self.y), self.path, self.speed, self.path_end, steps)


MAX_FOREST = 5000
#: the most obstacles of a scenario, the [[forest]] circles with them (each is
#: a static shape of the engine and a term of the laws at every step)
MAX_OBSTACLES = 20000


@dataclass(frozen=True, kw_only=True)
class ForestConfig:
    def __post_init__(self) -> None:
        _checked(self, "forest")

    count: int = _f(MISSING, "int", "number of circles to place", ge=1, le=MAX_FOREST, fixed=True)
    radius: tuple[float, float] = _f(MISSING, "vec2", "[lo, hi]: each radius R uniform in it",
                                     gt=0, le=1e6, fixed=True)
    region: tuple[float, float, float, float] = _f(
        MISSING, "vec4", "[xmin, xmax, ymin, ymax]: every circle lies inside it",
        ge=-MAX_COORD, le=MAX_COORD, fixed=True)
    min_gap: float = _f(0.0, "float", "least distance between two circles' edges (and to the "
                        "[[obstacles]])", ge=0, le=1e6, fixed=True)
    seed: int = _f(0, "int", "seed of the placement", ge=0, fixed=True)
    ko: float = _f(MISSING, "float", "ko of every circle (22), (25)", ge=0)
    sigma_o: float = _f(MISSING, "float", "sigma_o of every circle (22), (25)", gt=0)


@dataclass(frozen=True)
class RunConfig:
    def __post_init__(self) -> None:
        _checked(self, "run")

    steps: int = _f(1500, "int", "number of steps k", ge=0, le=MAX_STEPS)
    record_every: int = _f(1, "int", "keep every K-th position frame in trajectory.npz", ge=1)
    contacts: str = _f("detect", "str", "'detect': the paper's ideal dynamics, contacts counted only; "
                       "'resolve': the engine resolves contacts", choices=("detect", "resolve"), fixed=True)
    substeps: int = _f(4, "int", "engine substeps per step in 'resolve' mode", ge=1, le=64, fixed=True)
    max_step: float = _f(1000.0, "float", "a step |u_i| larger than this stops the run as diverged",
                         gt=0, le=1e6)
    checkpoint_every: int = _f(0, "int", "write checkpoint.npz every K steps; 0: every 60 s of wall "
                               "time (so only runs longer than a minute get one)", ge=0)


@dataclass(frozen=True)
class NoiseConfig:
    def __post_init__(self) -> None:
        _checked(self, "noise")

    sensing: float = _f(0.0, "float", "std. dev. of each robot's position-estimate error per axis "
                        "and step; every law but the target term (15) is evaluated at the "
                        "estimates (docs/guide/scenarios.md, Noise)", ge=0, le=1e5)
    actuation: float = _f(0.0, "float", "std. dev. per axis of a Gaussian added to the applied "
                          "step u_i[k]", ge=0, le=1e5)
    seed: int = _f(0, "int", "seed of the noise: step k draws from default_rng([seed, k, 0]) "
                   "(sensing) and ([seed, k, 1]) (actuation)", ge=0)

    @property
    def active(self) -> bool:
        return self.sensing > 0 or self.actuation > 0


#: the longest name and description of a scenario (a run's manifest holds them)
MAX_NAME = 1000
MAX_DESCRIPTION = 10_000

_SECTIONS = {
    "formation": FormationConfig,
    "robot": RobotConfig,
    "control": ControlConfig,
    "target": TargetConfig,
    "run": RunConfig,
    "noise": NoiseConfig,
}
#: sections to_dict leaves out while they hold their defaults (so that the
#: manifests and content keys of scenarios without them stay as they were)
_OPTIONAL = ("noise",)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the swarm, its control laws, target, obstacles and run.

    Made by ``load_scenario`` (a TOML file) or ``Scenario.from_dict`` and
    changed by ``with_overrides`` / ``resized``, which validate like a file;
    frozen.  Lengths are in world units (the formation spacing d in the
    paper's scenarios), angles in radians, times in steps k.  The docs'
    scenario schema (docs/reference/schema.md) lists every field with its
    rule and default.

    Attributes
    ----------
    name, description : str
        The scenario's name (default: the file's stem) and one line about it.
    formation : FormationConfig
        The m x n grid: ``ranks`` m, ``files`` n, ``spacing`` d, ``head_x``,
        ``center_y``, ``jitter`` (d) and its ``seed``.
    robot : RobotConfig
        ``radius`` r (d).
    control : ControlConfig
        The pattern, the weight law and obstacle potential, and the gains of
        (9)-(26) (``eps``, ``alpha``, ``kg``, ``kc``, ``theta_s`` in radians ...).
    target : TargetConfig
        ``mode`` and ``xg``, the target x (d).
    obstacles : tuple of ObstacleConfig
        Each ``x``, ``y``, ``radius`` R (d), ``ko``, ``sigma_o`` and its
        motion; the ``[[forest]]`` tables' circles come last.
    forest : tuple of ForestConfig
        Random fields of obstacles, as written (their circles are in
        ``obstacles``).
    run : RunConfig
        ``steps`` K, ``record_every``, ``contacts``, ``substeps``, ``max_step`` (d).
    noise : NoiseConfig
        Sensing and actuation noise (d) and its seed.

    Examples
    --------
    >>> from colswarm import load_scenario
    >>> sc = load_scenario("scenarios/stability.toml")
    >>> sc.name, sc.formation.ranks, sc.formation.files, sc.n_robots
    ('stability', 50, 50, 2500)
    >>> o = sc.obstacles[0]
    >>> (o.x, o.y, o.radius), sc.control.pattern, sc.run.contacts
    ((140.0, 190.0, 2.5), 'e', 'detect')
    """

    name: str = "scenario"
    description: str = ""
    formation: FormationConfig = field(default_factory=FormationConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    obstacles: tuple[ObstacleConfig, ...] = ()
    forest: tuple[ForestConfig, ...] = ()
    run: RunConfig = field(default_factory=RunConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def __post_init__(self) -> None:
        # made by from_dict, or directly / by dataclasses.replace: the same checks
        for key, most in (("name", MAX_NAME), ("description", MAX_DESCRIPTION)):
            value = _plain(getattr(self, key))
            if not isinstance(value, str):
                raise ScenarioError(f"{key}: must be a string, got {_show(value)}")
            if len(value) > most:
                raise ScenarioError(f"{key}: must be at most {most} characters, got "
                                    f"{len(value)}")
            object.__setattr__(self, key, str(value))
        for key, cls in _SECTIONS.items():
            if not isinstance(getattr(self, key), cls):
                raise ScenarioError(f"{key}: must be a {cls.__name__}, got "
                                    f"{_show(getattr(self, key))}")
        for key, cls in (("obstacles", ObstacleConfig), ("forest", ForestConfig)):
            items = getattr(self, key)
            if not isinstance(items, (tuple, list)) or not all(isinstance(o, cls) for o in items):
                raise ScenarioError(f"{key}: must be a tuple of {cls.__name__}, got "
                                    f"{_show(items)}")
            object.__setattr__(self, key, tuple(items))
        if not getattr(_BUILDING, "on", False):
            _check_scenario(self, graph=False)

    # ------------------------------------------------------------ derived
    @cached_property
    def graph(self) -> Formation:
        """The formation graph of ``[formation]`` (a Grid for shape "grid"); positions in d.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> g = load_scenario("scenarios/stability.toml").resized(2, 3).graph
        >>> g.reference.shape, g.size, g.leaders.tolist()   # the head rank leads
        ((6, 2), 6, [0, 1, 2])
        """
        return build_formation(self.formation)

    @property
    def grid(self) -> Formation:
        """The formation graph (the name of old; a ``Grid`` only for shape "grid").

        ``grid.reference`` (N, 2) are the desired positions q_i in d; for the
        grid, robot i = a n + b of rank a (0 = head) and file b (0 = largest y).

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> g = load_scenario("scenarios/stability.toml").resized(2, 3).grid
        >>> g.reference.tolist()   # head_x = 99, center_y = 190, d = 1
        [[99.0, 191.0], [99.0, 190.0], [99.0, 189.0], [98.0, 191.0], [98.0, 190.0], [98.0, 189.0]]
        >>> g.n_undirected         # 3 back edges + 2 x 2 side edges
        7
        """
        return self.graph

    @property
    def engine_cell(self) -> float:
        """The engine's spatial-hash cell, in d: 1.5 spacings, at least 4 robot radii.

        (1.5 spacings measured fastest at 10,000 robots.)

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")   # d = 1, r = 0.1
        >>> sc.engine_cell, sc.with_overrides({"robot.radius": 0.45}).engine_cell
        (1.5, 1.8)
        """
        return max(4.0 * self.robot.radius, 1.5 * self.formation.spacing)

    @property
    def coord_limit(self) -> float:
        """The largest |coordinate| (d) a robot may reach before the run stops as diverged.

        ``RUNAWAY_COORD``, or fewer if the engine's cell is small:
        ``HASH_CELLS`` cells of ``engine_cell``.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> from colswarm.config import HASH_CELLS
        >>> sc = load_scenario("scenarios/stability.toml")
        >>> sc.coord_limit == HASH_CELLS * 1.5
        True
        """
        return min(RUNAWAY_COORD, HASH_CELLS * self.engine_cell)

    @property
    def n_robots(self) -> int:
        """N, the number of robots of the formation.

        ranks x files for a grid or a hex lattice, 2 ranks - 1 for a wedge,
        count for a line, the file's robots for a file.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> load_scenario("scenarios/stability.toml").resized(4, 6).n_robots
        24
        """
        f = self.formation
        if f.shape in ("grid", "hex"):
            return f.ranks * f.files
        if f.shape == "wedge":
            return 2 * f.ranks - 1
        if f.shape == "line":
            return f.count
        return self.graph.size

    def laws(self, pattern: str | None = None) -> Laws:
        """The laws in force: the pattern's weight law and potential, or the scenario's own.

        Parameters
        ----------
        pattern : str, optional
            A key of ``colswarm.PATTERNS`` instead of ``control.pattern``.

        Returns
        -------
        colswarm.patterns.Laws
            ``pattern``, ``weight`` (equation number) and ``potential``.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")
        >>> sc.laws()
        Laws(pattern='e', weight='21', potential='elliptic')
        >>> sc.laws("a").label
        '(a) conventional'
        """
        c = self.control
        return resolve_laws(pattern or c.pattern, c.weight, c.potential)

    def law_objects(self, pattern: str | None = None, laws: Laws | None = None
                    ) -> tuple[Any, Any]:
        """The weight law and the obstacle potential in force, as objects.

        Entries of colswarm.laws.table (WEIGHTS, POTENTIALS), or your own laws
        loaded from the files the scenario names (colswarm.laws.user.UserWeight,
        UserPotential; their signatures checked, the file read afresh: a
        changed file is imported again).

        Parameters
        ----------
        pattern : str, optional
            A key of ``colswarm.PATTERNS`` instead of ``control.pattern``.
        laws : colswarm.patterns.Laws, optional
            These laws instead of ``Scenario.laws(pattern)``.

        Returns
        -------
        tuple
            (weight law, obstacle potential).

        Raises
        ------
        ScenarioError
            One line, where a user law cannot be had (no such file, an import
            error, no such function, a signature it cannot be called with); its
            ``__cause__``, a LawError, keeps the law's own traceback.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> weight, potential = load_scenario("scenarios/own_laws.toml").law_objects()
        >>> weight.label, weight.names, potential.label, potential.parameters
        ('own_laws.py:smooth', ('d',), 'own_laws.py:cauchy', ('tail',))
        >>> load_scenario("scenarios/stability.toml").law_objects()[1].name
        'elliptic'
        """
        laws = self.laws(pattern) if laws is None else laws
        c = self.control
        params = c.params or {}
        try:
            weight = (user.load_weight(laws.weight, params) if user.is_reference(laws.weight)
                      else WEIGHTS[laws.weight])
            potential = (user.load_potential(laws.potential, params,
                                             hessian=c.potential_hessian or None)
                         if user.is_reference(laws.potential) else POTENTIALS[laws.potential])
        except user.LawError as e:
            raise ScenarioError(str(e)) from e
        return weight, potential

    def check_laws(self, pattern: str | None = None) -> tuple[Any, Any]:
        """The laws in force loaded, and every [control.params] entry taken by one.

        What check_model checks of the laws (``law_objects``); the sweep,
        compare and tune plans check it of every case before any runs.

        Parameters
        ----------
        pattern : str, optional
            A key of ``colswarm.PATTERNS`` instead of ``control.pattern``.

        Returns
        -------
        tuple
            (weight law, obstacle potential), as ``law_objects`` gives them.

        Raises
        ------
        ScenarioError
            One line: a user law that cannot be had, or a [control.params]
            entry no law in force takes (a typo, most likely).

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/own_laws.toml")
        >>> sc.check_laws()[1].label
        'own_laws.py:cauchy'
        >>> sc.with_overrides({"control.params.tial": 2.0}).check_laws()
        Traceback (most recent call last):
        ...
        colswarm.config.ScenarioError: control.params.tial: no law in force takes it (your laws take: tail)
        """
        chosen = self.law_objects(pattern)
        own = [law for law in chosen if getattr(law, "user", False)]
        unused = user.unused_params(self.control.params or {}, own)
        if unused:
            takes = sorted({n for law in own for n in law.parameters})
            raise ScenarioError(f"control.params.{unused[0]}: no law in force takes it " + (
                f"(your laws take: {', '.join(takes) or 'none of them'})" if own else
                "(control.params is for your own laws, control.weight or control.potential = "
                "'file.py:function')"))
        return chosen

    def user_laws(self, pattern: str | None = None) -> dict[str, Any]:
        """What the manifest records of each of your own laws in force.

        Parameters
        ----------
        pattern : str, optional
            A key of ``colswarm.PATTERNS`` instead of ``control.pattern``.

        Returns
        -------
        dict
            By role ("weight", "potential"): the reference, the file, the
            file's SHA-256 and the function's source and its SHA-256; empty
            where both laws are built in.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> rec = load_scenario("scenarios/own_laws.toml").user_laws()
        >>> sorted(rec), rec["weight"]["source"].splitlines()[0]
        (['potential', 'weight'], 'def smooth(dist, *, d):')
        >>> load_scenario("scenarios/stability.toml").user_laws()
        {}
        """
        out = {}
        for role, law in zip(("weight", "potential"), self.law_objects(pattern)):
            if getattr(law, "user", False) and law.source is not None:
                out[role] = law.source.record()
            hessian = getattr(law, "hessian_source", None)
            if hessian is not None:  # control.potential_hessian: a file of its own, maybe
                out["potential_hessian"] = hessian.record()
        return out

    # ------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML/JSON values, as a file would hold it.

        Sections by name (``[noise]`` left out while all 0; the obstacles the
        ``[[forest]]`` tables placed are not listed, their tables are).
        ``Scenario.from_dict`` reads it back as the same scenario (a run
        folder's manifest keeps it).

        Returns
        -------
        dict
            {"name", "description", "formation", ..., "obstacles": [...]}.

        Examples
        --------
        >>> from colswarm import Scenario, load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")
        >>> d = sc.to_dict()
        >>> d["formation"]["ranks"], d["obstacles"][0]["ko"]
        (50, 6000.0)
        >>> Scenario.from_dict(d) == sc
        True
        """
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for key in _SECTIONS:
            section = getattr(self, key)
            if key in _OPTIONAL and section == type(section)():
                continue
            out[key] = _section_dict(section)
        explicit = self.obstacles[: len(self.obstacles) - self.n_generated]
        out["obstacles"] = [_section_dict(o) for o in explicit]
        if self.forest:
            out["forest"] = [_section_dict(f) for f in self.forest]
        return out

    @property
    def moving(self) -> bool:
        """Whether some obstacle moves (a velocity or a path).

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")
        >>> sc.moving, sc.with_overrides({"obstacles.0.velocity": [0.0, 0.1]}).moving
        (False, True)
        """
        return any(o.moving for o in self.obstacles)

    def obstacle_positions(self, steps: Any) -> Any:
        """The obstacles' centres at the steps given, in d.

        p_o + k v, or along the path (float64, the values the controller and
        the engine use).

        Parameters
        ----------
        steps : array_like of int, shape (S,)
            Steps k.

        Returns
        -------
        ndarray, shape (S, c, 2)
            The centre of each of the c obstacles at each step.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")     # obstacle at (140, 190)
        >>> sc = sc.with_overrides({"obstacles.0.velocity": [-0.5, 0.0]})
        >>> sc.obstacle_positions([0, 10]).tolist()            # 10 steps of 0.5 d to -x
        [[[140.0, 190.0]], [[135.0, 190.0]]]
        """
        import numpy as np

        k = np.asarray(steps, dtype=float).reshape(-1, 1, 1)
        po = np.array([[o.x, o.y] for o in self.obstacles], dtype=float).reshape(1, -1, 2)
        v = np.array([o.velocity for o in self.obstacles], dtype=float).reshape(1, -1, 2)
        out = po + k * v
        for l, o in enumerate(self.obstacles):
            if o.path:
                out[:, l] = o.path_positions(k)
        return out

    @property
    def n_generated(self) -> int:
        """How many of ``obstacles`` (the last ones) the ``[[forest]]`` tables placed.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> load_scenario("scenarios/stability.toml").n_generated   # no [[forest]]
        0
        >>> sc = load_scenario("scenarios/forest.toml")
        >>> sc.n_generated == sum(f.count for f in sc.forest) > 0
        True
        """
        return sum(f.count for f in self.forest)

    def obstacle_field(self, i: int, name: str) -> str:
        """The field to name in an error about ``obstacles[i].<name>``.

        The ``[[obstacles]]`` entry, or the ``[[forest]]`` table that placed
        the circle.

        Parameters
        ----------
        i : int
            Index into ``obstacles``.
        name : str
            The obstacle field ("ko", "sigma_o", "x", ...).

        Returns
        -------
        str
            e.g. ``"obstacles.0.ko"`` or ``"forest.0.ko (its circle 3)"``.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> load_scenario("scenarios/stability.toml").obstacle_field(0, "sigma_o")
        'obstacles.0.sigma_o'
        """
        first = len(self.obstacles) - self.n_generated
        if i < first:
            return f"obstacles.{i}.{name}"
        j = i - first
        for t, f in enumerate(self.forest):
            if j < f.count:
                key = name if name in ("ko", "sigma_o", "radius") else "region"
                return f"forest.{t}.{key} (its circle {j})"
            j -= f.count
        return f"obstacles.{i}.{name}"

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scenario",
                  base: str | Path | None = None) -> Scenario:
        """Build and validate a scenario from plain data (a parsed TOML file, ``to_dict``).

        Parameters
        ----------
        data : dict
            Sections by name, as in a scenario file; missing keys take their
            defaults.
        source : str
            What to name in an error message (a file name).
        base : path, optional
            The folder a relative ``formation.path`` is taken from: default
            the folder of ``source`` if that names a file, else the current
            folder.  The scenario holds it absolute (so a run's manifest
            names it from anywhere).

        Returns
        -------
        Scenario

        Raises
        ------
        ScenarioError
            ``<source>: <field>: <rule>`` for an unknown key, a wrong type or
            an out-of-range value.

        Examples
        --------
        >>> from colswarm import Scenario
        >>> sc = Scenario.from_dict({"formation": {"ranks": 2, "files": 3}, "target": {"xg": 50.0}})
        >>> sc.n_robots, sc.target.xg, sc.obstacles
        (6, 50.0, ())
        >>> Scenario.from_dict({"formation": {"ranks": 0}}, "mine.toml")
        Traceback (most recent call last):
        ...
        colswarm.config.ScenarioError: mine.toml: formation.ranks: must be an integer >= 1...
        """
        if base is None:
            try:
                base = Path(source).parent if Path(source).is_file() else Path.cwd()
            except (OSError, ValueError):  # a source that is no path (too long, a NUL)
                base = Path.cwd()
        try:
            return _build(_absolute_law_paths(_absolute_formation_path(data, Path(base)),
                                              Path(base)))
        except ScenarioError as e:
            raise ScenarioError(f"{source}: {e}") from None
        except RecursionError:  # a value nested thousands of levels deep
            raise ScenarioError(f"{source}: a value is nested too deeply (tables or arrays "
                                "within each other)") from None

    def with_overrides(self, overrides: dict[str, Any], source: str = "override",
                       base: str | Path | None = None) -> Scenario:
        """A copy with fields replaced by dotted name, validated like a file.

        Parameters
        ----------
        overrides : dict of str to value
            ``{"control.eps": 0.05, "run.steps": 200, "obstacles.0.ko": 3000.0}``:
            dotted field names (an obstacle by its index) and values in the
            field's unit (a float field also takes an expression such as
            ``"pi/3"``).
        source : str
            What to name in an error message.
        base : path, optional
            The folder a relative ``formation.path`` among the overrides is
            taken from (default: the current folder); held absolute.

        Returns
        -------
        Scenario
            A new scenario; this one is unchanged.

        Raises
        ------
        ScenarioError
            Naming the field, for an unknown field or a bad value.

        Examples
        --------
        >>> import math
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml")
        >>> sc2 = sc.with_overrides({"obstacles.0.ko": 3000.0, "control.theta_s": "pi/4"})
        >>> sc2.obstacles[0].ko, sc2.control.theta_s == math.pi / 4, sc.obstacles[0].ko
        (3000.0, True, 6000.0)
        >>> sc.with_overrides({"control.epsilon": 0.1})
        Traceback (most recent call last):
        ...
        colswarm.config.ScenarioError: override: control.epsilon: unknown key (allowed: ...)
        """
        if not isinstance(overrides, dict):
            raise ScenarioError(f"{source}: overrides must be a dict {{dotted field: value}}, "
                                f"got {_show(overrides)}")
        data = copy.deepcopy(self.to_dict())
        for key in _OPTIONAL:
            data.setdefault(key, _section_dict(getattr(self, key)))
        data["control"].setdefault("params", {})  # control.params.NAME may be set
        for key, value in overrides.items():
            _set_dotted(data, key, value, source)
        sc = Scenario.from_dict(data, source, Path.cwd() if base is None else base)
        given = [k.split(".", 1)[1] for k in overrides
                 if isinstance(k, str) and k.startswith("formation.")]
        if isinstance(overrides.get("formation"), dict):  # formation = {count = 5}, merged
            given += [k for k in overrides["formation"] if isinstance(k, str)]
        try:
            _check_unused_given(sc.formation.shape, given)
        except ScenarioError as e:
            raise ScenarioError(f"{source}: {e}") from None
        return sc

    def with_pattern(self, pattern: str) -> Scenario:
        """A copy running pattern ``pattern``: ``with_overrides({"control.pattern": pattern})``.

        Parameters
        ----------
        pattern : {"a", "b", "c", "d", "e"}
            A key of ``colswarm.PATTERNS``.

        Returns
        -------
        Scenario

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> load_scenario("scenarios/stability.toml").with_pattern("b").laws().weight
        '19'
        """
        return self.with_overrides({"control.pattern": pattern})

    def resized(self, ranks: int, files: int) -> Scenario:
        """The same scenario with an m x n grid (same spacing, head and centre).

        Another shape gets about as many robots: a hex lattice of m x n, a
        wedge of m rows, a line of m n robots (a formation file cannot be
        resized).

        Parameters
        ----------
        ranks : int
            m, the number of ranks (rows across the heading), >= 1.
        files : int
            n, the number of files (columns along the heading), >= 1.

        Returns
        -------
        Scenario
            For a grid N = m n robots; the head rank stays at ``head_x`` and
            the files centred on ``center_y``.

        Raises
        ------
        ScenarioError
            For a formation read from a file.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").resized(3, 5)
        >>> q = sc.grid.reference
        >>> sc.n_robots, float(q[:, 0].max()), float(q[:, 1].mean())
        (15, 99.0, 190.0)
        """
        shape = self.formation.shape
        if shape == "file":
            raise ScenarioError(f"formation.shape: a formation of a file ({self.formation.path})"
                                " cannot be resized")
        if shape == "line":
            return self.with_overrides({"formation.count": ranks * files})
        if shape == "wedge":
            return self.with_overrides({"formation.ranks": ranks})
        return self.with_overrides({"formation.ranks": ranks, "formation.files": files})

    def check_model(self, pattern: str | None = None) -> None:
        """Reject parameter combinations that make a law degenerate for the laws in force.

        Pattern-dependent: the elliptic potential (25) needs sigma_o +
        sigma_y > 0 wherever an obstacle is detected.

        Parameters
        ----------
        pattern : str, optional
            Check for this pattern's laws instead of ``control.pattern``'s.

        Raises
        ------
        ScenarioError
            Naming the field and what to change.

        Examples
        --------
        >>> from colswarm import load_scenario
        >>> sc = load_scenario("scenarios/stability.toml").with_overrides(
        ...     {"control.pattern": "a", "obstacles.0.sigma_o": 0.01, "control.theta_s": 1.5})
        >>> sc.check_model()           # (a): the circular potential (22), no width to check
        >>> sc.check_model("e")
        Traceback (most recent call last):
        ...
        colswarm.config.ScenarioError: obstacles.0.sigma_o: with the elliptic potential (25) ...
        """
        c = self.control
        chosen = self.check_laws(pattern)
        if getattr(chosen[1], "elliptic", False):
            for i, o in enumerate(self.obstacles):
                w = min_elliptic_width(o.sigma_o, o.radius, self.robot.radius, c.ky, c.theta_s,
                                       c.detection_range)
                if w <= 0.0:
                    raise ScenarioError(
                        f"{self.obstacle_field(i, 'sigma_o')}: with the elliptic potential (25) sigma_o + sigma_y "
                        f"must stay > 0 where the obstacle is detected, but its minimum "
                        f"sigma_o + ky R / (r (D + r + R)) - theta_s = {w:.4g}; raise sigma_o or "
                        f"lower control.theta_s"
                    )


def resolve_laws(pattern: str, weight: str = "pattern", potential: str = "pattern") -> Laws:
    """The laws of ``pattern``, with ``weight``/``potential`` overriding when not "pattern".

    An unknown pattern, weight law or potential is a one-line ScenarioError
    naming it (the Python API: ``Scenario.laws("z")``, ``Simulation(sc, pattern=...)``)."""
    for name, value, allowed in (("pattern", pattern, tuple(PATTERNS)),
                                 ("control.weight", weight, ("pattern", *WEIGHT_LAWS)),
                                 ("control.potential", potential, ("pattern", *POTENTIAL_NAMES))):
        if name != "pattern" and user.is_reference(value):
            continue  # your own law (loaded by Scenario.law_objects)
        if not isinstance(value, str) or value not in allowed:
            raise ScenarioError(f"{name}: must be one of {', '.join(map(repr, allowed))}, got "
                                f"{_brief(value)}")
    p = PATTERNS[pattern]
    return Laws(
        pattern=pattern,
        weight=p.weight if weight == "pattern" else weight,
        potential=p.potential if potential == "pattern" else potential,
    )


def _absolute_formation_path(data: Any, base: Path) -> Any:
    """``data`` with a relative formation.path taken from ``base`` (a copy;
    anything else, even a malformed table, as it is for _build to judge)."""
    form = data.get("formation") if isinstance(data, dict) else None
    path = form.get("path") if isinstance(form, dict) else None
    if not isinstance(form, dict) or not isinstance(path, str) or not path \
            or Path(path).is_absolute():
        return data
    try:
        full = (base / path).resolve()
    except (OSError, ValueError):  # a NUL, a loop of links: read_formation_file says why
        full = base / path
    return {**data, "formation": {**form, "path": str(full)}}


def _absolute_law_paths(data: Any, base: Path) -> Any:
    """``data`` with the relative files of user laws (control.weight,
    control.potential, control.potential_hessian = "file.py:function") taken
    from ``base`` (a copy; anything malformed as it is, for _build to judge)."""
    control = data.get("control") if isinstance(data, dict) else None
    if not isinstance(control, dict):
        return data
    out = dict(control)
    for key in ("weight", "potential", "potential_hessian"):
        value = control.get(key)
        if isinstance(value, str) and user.is_reference(value):
            try:
                out[key] = user.parse_reference(value, base).text
            except user.LawError:
                pass  # ControlConfig says what is wrong with it
    return {**data, "control": out} if out != control else data


def _section_dict(obj: Any) -> dict[str, Any]:
    """A section as plain TOML/JSON values (arrays as lists).  A field whose
    metadata says ``omit_default`` is left out while it holds its default (so
    that options added later leave older scenarios' dicts as they were)."""
    out = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("omit_default") and value == f.default:
            continue
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def _build(data: Any) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario must be a table, got {_show(data)}")
    allowed = ["name", "description", *_SECTIONS, "obstacles", "forest"]
    for key in data:
        if key not in allowed:
            raise ScenarioError(f"{key}: unknown key (allowed: {', '.join(allowed)})")
    kwargs: dict[str, Any] = {}
    for key in ("name", "description"):
        if key in data:
            kwargs[key] = data[key]  # checked by Scenario
    for key, cls in _SECTIONS.items():
        if key in data:
            kwargs[key] = _build_section(cls, data[key], key)
    obs = _plain(data.get("obstacles", []))
    if isinstance(obs, tuple):  # as a Scenario holds them (the Python API)
        obs = list(obs)
    if not isinstance(obs, list):
        raise ScenarioError(f"obstacles: must be an array of tables ([[obstacles]]), got {_show(obs)}")
    if len(obs) > MAX_OBSTACLES:
        raise ScenarioError(f"obstacles: at most {MAX_OBSTACLES} obstacles, got {len(obs)}")
    explicit = tuple(
        _build_section(ObstacleConfig, o, f"obstacles.{i}") for i, o in enumerate(obs)
    )
    for i, o in enumerate(explicit):
        _check_motion(o, f"obstacles.{i}")
        bad = check_core(o.shape, o.vertices)
        if bad is not None:
            raise ScenarioError(f"obstacles.{i}.{bad[0]}: {bad[1]}")
    trees = _plain(data.get("forest", []))
    if isinstance(trees, tuple):
        trees = list(trees)
    if not isinstance(trees, list):
        raise ScenarioError(f"forest: must be an array of tables ([[forest]]), got {_show(trees)}")
    if len(trees) > MAX_OBSTACLES:
        raise ScenarioError(f"forest: at most {MAX_OBSTACLES} obstacles in all, got "
                            f"{len(trees)} [[forest]] tables")
    forest = tuple(_build_section(ForestConfig, f, f"forest.{i}") for i, f in enumerate(trees))
    total = len(explicit) + sum(f.count for f in forest)
    if total > MAX_OBSTACLES:  # before placing them (each placement tries many times)
        where = "forest" if forest else "obstacles"
        raise ScenarioError(f"{where}: at most {MAX_OBSTACLES} obstacles in all ([[obstacles]] "
                            f"and the [[forest]] circles), got {total}")
    placed = list(explicit)
    for i, f in enumerate(forest):
        placed += place_forest(f, placed, f"forest.{i}")
    kwargs["obstacles"] = tuple(placed)
    kwargs["forest"] = forest
    _BUILDING.on = True  # the checks below, with the graph's, in their order
    try:
        sc = Scenario(**kwargs)
    finally:
        _BUILDING.on = False
    _check_scenario(sc)
    return sc


#: set while _build makes a Scenario (which then checks it whole, graph and all)
_BUILDING = threading.local()


def _check_scenario(sc: Scenario, graph: bool = True) -> None:
    """What a scenario's sections must obey together.  Without ``graph`` (a
    Scenario made directly or by dataclasses.replace) the checks that build the
    formation graph are left out: reading a formation file, its robot count,
    the extent of a non-grid formation (a run folder's scenario holds the graph
    of a file that may have changed since; records.run_scenario)."""
    if len(sc.obstacles) > MAX_OBSTACLES:
        raise ScenarioError(f"obstacles: at most {MAX_OBSTACLES} obstacles (with the [[forest]] "
                            f"circles), got {len(sc.obstacles)}")
    _check_shape_fields(sc.formation)
    file = sc.formation.shape == "file"
    if file and not graph:
        pass
    elif file:
        try:
            _ = sc.graph  # reads and checks the formation file
        except FormationError as e:
            raise ScenarioError(str(e)) from None
    field_of = {"grid": "ranks", "hex": "ranks", "wedge": "ranks", "line": "count",
                "file": "path"}[sc.formation.shape]
    if (graph or not file) and sc.n_robots > MAX_ROBOTS:
        what = {"grid": "ranks * files", "hex": "ranks * files", "wedge": "2 ranks - 1",
                "line": "count", "file": "the number of robots of path"}[sc.formation.shape]
        raise ScenarioError(
            f"formation.{field_of}: {what} must be <= {MAX_ROBOTS}, got {sc.n_robots}"
        )
    if sc.formation.shape in ("wedge", "hex") and sc.n_robots < 2:
        # as a formation file needs: a robot without a neighbour keeps no formation
        raise ScenarioError(f"formation.{'ranks' if sc.formation.shape == 'wedge' else 'files'}:"
                            f" a {sc.formation.shape} of one robot has no edge; it needs >= 2 "
                            "robots (wedge: ranks >= 2; hex: ranks * files >= 2)")
    if sc.formation.shape == "grid":
        _check_extent(sc.formation)
    elif graph:
        try:
            _ = sc.graph
        except FormationError as e:
            raise ScenarioError(str(e)) from None
        _check_graph_extent(sc)
    _check_hash_range(sc)
    _check_resolve_motion(sc)


def _check_resolve_motion(sc: Scenario) -> None:
    """In resolve mode an obstacle may move less than robot.radius + radius per
    engine substep: a robot it touches then still has its centre on the near side
    of the core after the substep and is pushed out that way; a faster obstacle
    jumps over the robots (the engine finds them on its far side, or not at
    all), and a wall sweeps through the column."""
    if sc.run.contacts != "resolve":
        return
    for i, o in enumerate(sc.obstacles):
        moved = o.speed if o.path else math.hypot(*o.velocity)
        bound = sc.robot.radius + o.radius
        if moved / sc.run.substeps >= bound:
            field = "speed" if o.path else "velocity"
            most = int(_spec(RunConfig, "substeps").le or 1)
            need = math.floor(moved / bound) + 1  # the fewest substeps it would need
            fix = (f"slow it or raise run.substeps above {need - 1}" if need <= most else
                   f"slow it below {most:g} x {bound:g} = {most * bound:g} per step (it would "
                   f"need {need:.4g} substeps, and run.substeps is at most {most:g}), or run "
                   "with run.contacts = 'detect'")
            raise ScenarioError(
                f"{sc.obstacle_field(i, field)}: in resolve mode an obstacle must move less than "
                f"robot.radius + radius = {bound:g} per engine substep, but it moves {moved:g} "
                f"per step in run.substeps = {sc.run.substeps} (the engine would carry it "
                f"through the robots): {fix}")


def _check_shape_fields(f: FormationConfig) -> None:
    """A shape-specific field of [formation] given for a shape that does not use it."""
    used = SHAPE_FIELDS[f.shape]
    for x in fields(f):
        if x.metadata.get("omit_default") and x.name != "shape" and x.name not in used \
                and getattr(f, x.name) != x.default:
            users = [k for k, v in SHAPE_FIELDS.items() if x.name in v]
            raise ScenarioError(f"formation.{x.name}: only for shape {' or '.join(map(repr, users))}"
                                f", but shape is {f.shape!r}")


def _check_unused_given(shape: str, given: list[str]) -> None:
    """A shape-specific [formation] field written in a scenario file or given
    as an override for a shape that does not use it, even at its default
    value (a wedge's files: ignored, but it would change the content key).
    Not for from_dict, which reads manifests (to_dict always has ranks, files)."""
    used = SHAPE_FIELDS[shape]
    for name in given:
        users = [k for k, v in SHAPE_FIELDS.items() if name in v]
        if users and name not in used:
            raise ScenarioError(f"formation.{name}: only for shape {' or '.join(map(repr, users))}"
                                f", but shape is {shape!r}")


def _check_graph_extent(sc: Scenario) -> None:
    """A non-grid formation: within +-MAX_COORD (and the engine's hash range),
    no two robots overlapping at the start."""
    import numpy as np

    f, q = sc.formation, sc.graph.reference
    margin = 10.0 * f.jitter
    reach = float(np.abs(q).max()) + margin
    if reach > MAX_COORD:
        # a file whose offsets (not its place) reach that far names its path
        spread = float(np.abs(q - np.array([f.head_x, f.center_y])).max())
        field = "path" if f.shape == "file" and spread >= max(abs(f.head_x), abs(f.center_y)) \
            else "head_x"
        raise ScenarioError(f"formation.{field}: the {f.shape} formation reaches |coordinate| "
                            f"{reach:.4g} (from head_x, center_y, with 10 x jitter), which must "
                            f"stay within +-{MAX_COORD:g}")
    if reach > sc.coord_limit:
        raise ScenarioError(f"formation.spacing: the {f.shape} formation reaches |coordinate| "
                            f"{reach:.3g}, but the engine's spatial-hash cell is max(4 robot.radius,"
                            f" 1.5 formation.spacing) = {sc.engine_cell:.3g}, and coordinates must "
                            f"stay within {HASH_CELLS:.3g} cells (+-{sc.coord_limit:.3g})")
    if len(q) > 1:
        from scipy.spatial import cKDTree

        d, j = cKDTree(q).query(q, k=2)
        i = int(np.argmin(d[:, 1]))
        if d[i, 1] < 2.0 * sc.robot.radius:
            a, b = sorted((i, int(j[i, 1])))
            field = {"wedge": "half_angle", "line": "spacing", "file": "path"}.get(f.shape,
                                                                                 "spacing")
            raise ScenarioError(f"formation.{field}: robots {a} and {b} of the {f.shape} "
                                f"formation start {d[i, 1]:.4g} apart, closer than two robot "
                                f"radii ({2.0 * sc.robot.radius:g}): they would overlap")


def _check_motion(o: ObstacleConfig, where: str) -> None:
    """A velocity or a path with a speed, not both; no zero-length segment."""
    if o.path and o.velocity != (0.0, 0.0):
        raise ScenarioError(f"{where}.path: give the obstacle a velocity or a path, not both")
    if o.path and o.speed <= 0:
        raise ScenarioError(f"{where}.speed: must be > 0 to move along the path, got {o.speed:g}")
    if not o.path and o.speed > 0:
        raise ScenarioError(f"{where}.speed: there is no path to move along ({where}.path)")
    prev = (o.x, o.y)
    for j, point in enumerate(o.path):
        if point == prev:
            raise ScenarioError(f"{where}.path[{j}]: the same point as the one before it "
                                f"({point[0]:g}, {point[1]:g}): a segment of zero length")
        prev = point


def place_forest(f: ForestConfig, others: list[ObstacleConfig],
                 where: str = "forest") -> list[ObstacleConfig]:
    """The circles of a [[forest]] table (colswarm.scene.forest.place_circles:
    seeded, deterministic) as obstacles with the table's ko and sigma_o; a
    packing that cannot be done raises ScenarioError naming the field."""
    try:
        placed = place_circles(f.count, f.radius, f.region, f.min_gap, f.seed, others, where)
    except ForestError as e:
        raise ScenarioError(str(e)) from None
    return [ObstacleConfig(x=x, y=y, radius=r, ko=f.ko, sigma_o=f.sigma_o) for x, y, r in placed]


def _check_hash_range(sc: Scenario) -> None:
    """Every place the scene starts from within the engine's hash range."""
    f, limit = sc.formation, sc.coord_limit
    margin = 10.0 * f.jitter
    reach = max(abs(f.head_x) + margin, abs(f.head_x - (f.ranks - 1) * f.spacing) + margin,
                abs(f.center_y) + 0.5 * (f.files - 1) * f.spacing + margin)
    rule = (f"the engine's spatial-hash cell is max(4 robot.radius, 1.5 formation.spacing) = "
            f"{sc.engine_cell:.3g}, and coordinates must stay within {HASH_CELLS:.3g} cells "
            f"(+-{limit:.3g})")
    if f.shape == "grid" and reach > limit:  # other shapes: _check_graph_extent
        raise ScenarioError(f"formation.spacing: the grid reaches |coordinate| {reach:.3g}, but "
                            f"{rule}: move it nearer the origin or raise the spacing")
    for i, o in enumerate(sc.obstacles):
        if o.vertices:  # a segment or polygon: its bounding box, grown by R
            vx = [o.x + v[0] for v in o.vertices]
            vy = [o.y + v[1] for v in o.vertices]
            # a polyline's pieces are shapes of their own (one Segment each): each its box
            boxes = ([(f"piece to vertices[{j}]", vx[j - 1:j + 1], vy[j - 1:j + 1])
                      for j in range(1, len(vx))] if o.shape == "polyline" else
                     [(o.shape, vx, vy)])
            for what, bx, by in boxes:
                cells = ((max(bx) - min(bx) + 2 * o.radius) / sc.engine_cell + 1) * (
                    (max(by) - min(by) + 2 * o.radius) / sc.engine_cell + 1)
                if cells > (2 * MAX_OBSTACLE_CELLS) ** 2:
                    raise ScenarioError(
                        f"obstacles.{i}.vertices: the {what}'s bounding box covers {cells:.3g} "
                        f"engine cells of {sc.engine_cell:.3g}, more than {(2 * MAX_OBSTACLE_CELLS) ** 2:g}: "
                        "pymunk puts a static shape into every hash cell its box covers; split it")
            far = max(max(abs(a) for a in vx), max(abs(b) for b in vy)) + o.radius
            if far > limit:
                raise ScenarioError(f"obstacles.{i}.vertices: the {o.shape} reaches |coordinate| "
                                    f"{far:.3g}, but {rule}")
            continue
        if o.radius > MAX_OBSTACLE_CELLS * sc.engine_cell:
            raise ScenarioError(
                f"{sc.obstacle_field(i, 'radius')}: must be <= {MAX_OBSTACLE_CELLS:g} engine cells "
                f"({MAX_OBSTACLE_CELLS * sc.engine_cell:.4g} with the cell max(4 robot.radius, "
                f"1.5 formation.spacing) = {sc.engine_cell:.3g}), got {o.radius:g}: pymunk "
                "puts a static circle into every hash cell it covers")
        if max(abs(o.x), abs(o.y)) + o.radius > limit:
            raise ScenarioError(f"{sc.obstacle_field(i, 'x')}: the obstacle reaches |coordinate| "
                                f"{max(abs(o.x), abs(o.y)) + o.radius:.3g}, but {rule}")


def _check_extent(f: FormationConfig) -> None:
    """The initial grid (with 10 standard deviations of jitter) within +-MAX_COORD."""
    margin = 10.0 * f.jitter
    back = f.head_x - (f.ranks - 1) * f.spacing - margin
    half = 0.5 * (f.files - 1) * f.spacing + margin
    if f.head_x + margin > MAX_COORD or back < -MAX_COORD:
        raise ScenarioError(
            f"formation.head_x: the grid's ranks span x {back:.4g} .. {f.head_x + margin:.4g} "
            f"(head_x - (ranks - 1) spacing, with 10 x jitter), which must stay within "
            f"+-{MAX_COORD:g}")
    if abs(f.center_y) + half > MAX_COORD:
        raise ScenarioError(
            f"formation.center_y: the grid's files span y {f.center_y - half:.4g} .. "
            f"{f.center_y + half:.4g} (center_y +- (files - 1) spacing / 2, with 10 x jitter), "
            f"which must stay within +-{MAX_COORD:g}")


def _set_dotted(data: dict[str, Any], key: Any, value: Any, source: str) -> None:
    """Set the field named by the dotted ``key`` in a scenario's dict.  A table
    given for a table (``formation = {ranks = 2}``, a whole section or an
    obstacle) is merged into it: the fields it names change, the others keep
    their values (it does not reset them to their defaults)."""
    if not isinstance(key, str):
        raise ScenarioError(f"{source}: {_brief(key)}: a field is named by a string "
                            f"('control.eps', 'obstacles.0.ko'), got {_show(key)}")
    parts = key.split(".")
    if len(parts) > 8 or not all(parts):
        raise ScenarioError(f"{source}: {key}: not a field name (section.field, e.g. "
                            "control.eps, or obstacles.N.field)")
    node: Any = data

    def item(part: str) -> Any:
        # isdecimal, not isdigit: '²' is a digit that int() refuses
        if not (part.isascii() and part.isdecimal()) or len(part) > 9 \
                or int(part) >= len(node):
            raise ScenarioError(f"{source}: {key}: no obstacle {part!r} "
                                f"(there are {len(node)})")
        return node[int(part)]

    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = item(part)
        elif isinstance(node, dict) and part in node and isinstance(node[part], (dict, list)):
            node = node[part]
        else:
            where = ".".join(parts[: depth + 1])
            raise ScenarioError(f"{source}: {where}: unknown section")
    last = parts[-1]
    if isinstance(node, list):
        if isinstance(value, dict) and isinstance(item(last), dict):  # obstacles.0 = {ko = 1}
            node[int(last)] = {**node[int(last)], **value}
            return
        raise ScenarioError(f"{source}: {key}: name a field of an obstacle, e.g. obstacles.0.ko"
                            " (or give a table of its fields)")
    old = node.get(last)
    if isinstance(old, dict) and isinstance(value, dict):
        node[last] = {**old, **value}  # merged; unknown keys are caught by from_dict
    else:
        node[last] = value  # unknown keys are caught by from_dict


#: the longest ``--set`` text
MAX_OVERRIDE = 10_000


def parse_override(text: str) -> tuple[str, Any]:
    """'control.eps=0.2' -> ('control.eps', 0.2); the value is read as a TOML value
    (so strings need quotes, or are taken as bare strings if they do not parse).
    A table value is merged into the table it names (``formation={ranks=2}``
    sets formation.ranks; the other fields of [formation] keep their values)."""
    if not isinstance(text, str):
        raise ScenarioError(f"--set {_brief(text)}: expected a string KEY=VALUE")
    if len(text) > MAX_OVERRIDE:
        raise ScenarioError(f"--set {text[:40]!r}...: longer than {MAX_OVERRIDE} characters")
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. control.eps=0.2")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ScenarioError(f"--set {text!r}: no KEY before '=' (KEY=VALUE, e.g. "
                            "control.eps=0.2)")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except (tomllib.TOMLDecodeError, KeyError):
        value = raw.strip()
    except RecursionError:
        raise ScenarioError(f"--set {key}: the value is nested too deeply") from None
    except ValueError:  # an integer of more than 4300 digits
        raise ScenarioError(f"--set {key}: the value is not a number colswarm can read (an "
                            "integer of thousands of digits?)") from None
    return key, value


#: the largest TOML file read (a scenario, sweep, study or parameter file is a
#: few kilobytes; checked before reading: /dev/zero, a FIFO)
MAX_TOML_BYTES = 16 * 2**20


def read_toml(path: Path, kind: str) -> dict[str, Any]:
    """The table of a TOML file that should hold a ``kind`` ("sweep file",
    "study file"), or a one-line ScenarioError saying why it cannot be read
    (no such file, a folder, a device or FIFO, too large, unreadable, not
    UTF-8, not TOML, nested too deeply)."""
    try:
        st = path.stat()  # before opening: a FIFO would block, /dev/zero never end
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(st.st_mode):
            raise ScenarioError(f"{path}: not a regular file (a device, FIFO or socket); a "
                                f"{kind} is a TOML file")
        if st.st_size > MAX_TOML_BYTES:
            raise ScenarioError(f"{path}: {st.st_size} bytes, more than a {kind} may hold "
                                f"({MAX_TOML_BYTES} bytes)")
        raw = path.read_bytes()  # a regular file of at most MAX_TOML_BYTES (just checked)
        if len(raw) > MAX_TOML_BYTES:  # (it grew since)
            raise ScenarioError(f"{path}: more than {MAX_TOML_BYTES} bytes")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such {kind}") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a folder, not a {kind}") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read ({e.strerror or e})") from None
    except ValueError as e:  # a NUL in the path
        if isinstance(e, ScenarioError):
            raise
        raise ScenarioError(f"{path}: cannot be read ({e})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not a text (UTF-8) file: byte {e.start} is "
                            f"{raw[e.start]:#04x}; a {kind} is TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML ({e})") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid TOML for colswarm (arrays or tables nested too "
                            "deeply)") from None
    except ValueError:  # tomllib: an integer of more than 4300 digits
        raise ScenarioError(f"{path}: not valid TOML for colswarm (an integer of thousands of "
                            "digits)") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        The file (``scenarios/*.toml``); its stem is the name if it gives none.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line naming the file and the field (a missing or unreadable file,
        invalid TOML, an unknown key, a wrong type or range).

    Examples
    --------
    >>> from colswarm import load_scenario
    >>> sc = load_scenario("scenarios/trajectory.toml")
    >>> sc.name, sc.n_robots == sc.formation.ranks * sc.formation.files
    ('trajectory', True)
    >>> load_scenario("scenarios/no_such.toml")
    Traceback (most recent call last):
    ...
    colswarm.config.ScenarioError: scenarios/no_such.toml: no such scenario file
    """
    try:
        path = Path(path)
    except TypeError:
        raise ScenarioError(f"{_brief(path)}: a scenario file is named by a path, got "
                            f"{_show(path)}") from None
    data = read_toml(path, "scenario file")
    data.setdefault("name", path.stem)
    # a formation file is found beside the scenario file (an absolute path,
    # so that the run's manifest names it from anywhere)
    sc = Scenario.from_dict(data, str(path), path.parent)
    form = data.get("formation")
    try:
        _check_unused_given(sc.formation.shape, list(form) if isinstance(form, dict) else [])
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None
    return sc


def schema_markdown() -> str:
    """The schema as a markdown table (the docs' scenario schema page, ``colswarm schema``)."""
    return "\n".join(schema_rows(_ALL_SECTIONS))


#: every table of a scenario file, as (dotted prefix, section class)
_ALL_SECTIONS: list[tuple[str, type]] = [*_SECTIONS.items(), ("obstacles.N", ObstacleConfig),
                                         ("forest.N", ForestConfig)]


def field_spec(key: str) -> Spec | None:
    """The Spec of the scenario field named by the dotted ``key`` ("control.eps",
    "obstacles.3.x", "forest.0.seed"), or None if it names no field (a whole
    table, or a name with no field)."""
    parts = str(key).split(".")
    if len(parts) == 3 and parts[0] in ("obstacles", "forest") and parts[1].isdigit():
        parts = [f"{parts[0]}.N", parts[2]]
    if len(parts) != 2:
        return None
    cls = dict(_ALL_SECTIONS).get(parts[0])
    found = [f for f in fields(cls) if f.name == parts[1]] if cls is not None else []
    return found[0].metadata["spec"] if found else None


def fixed_fields(key: str, value: Any = None) -> list[str]:
    """The fields among ``key`` (and, when ``value`` is a table, the dotted
    fields it sets under ``key``) that are fixed once a Simulation is built
    (Spec.fixed: they place robots or obstacles in the engine).  A whole table
    of such fields ("formation", "obstacles.0", "obstacles") counts as fixed."""
    if isinstance(value, dict):
        return [f for k, v in value.items() for f in fixed_fields(f"{key}.{k}", v)]
    spec = field_spec(key)
    if spec is not None:
        return [key] if spec.fixed else []
    parts = str(key).split(".")
    prefix = f"{parts[0]}.N" if parts[0] in ("obstacles", "forest") else parts[0]
    cls = dict(_ALL_SECTIONS).get(prefix)
    if cls is not None and any(f.metadata["spec"].fixed for f in fields(cls)):
        return [key]
    return []


__all__ = [
    "ControlConfig", "ForestConfig", "FormationConfig", "NoiseConfig", "ObstacleConfig", "RobotConfig", "RunConfig",
    "Scenario", "ScenarioError", "TargetConfig", "load_scenario", "parse_override",
    "replace", "schema_markdown",
]
