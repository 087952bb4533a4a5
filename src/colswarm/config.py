"""Scenario schema: frozen dataclasses, TOML in, one-line errors naming the field.

A scenario file has these tables (every key optional, defaults in brackets;
the README's "Scenario files" section is generated from the same ``Spec``s
and lists them all):

    name, description
    [formation]   ranks, files, spacing, head_x, center_y, jitter, seed
    [robot]       radius
    [control]     pattern, weight, potential, eps, alpha, kg, kc, sigma_c,
                  rho, rho_reading, sigma, D, kx, ky, cs, theta_s, c0, cutoff_tol
    [target]      mode, xg
    [[obstacles]] x, y, radius, ko, sigma_o        (one table per obstacle)
    [run]         steps, record_every, contacts, substeps, max_step

Loading rejects unknown keys, wrong types (a bool is not a number, a float
is not an integer), non-finite numbers and out-of-range values, raising
:class:`ScenarioError` with ``<source>: <field>: <rule>``.

From Python::

    sc = load_scenario("scenarios/trajectory.toml")
    sc = sc.with_overrides({"control.eps": 0.05, "run.steps": 200})
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .formation import Grid
from .laws.potentials import C0_MODES, min_elliptic_width
from .laws.weights import DEFAULT_RHO_READING, RHO_READINGS, WEIGHT_LAWS, detection_range
from .patterns import PATTERNS, POTENTIALS, Laws, resolve_laws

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


class ScenarioError(ValueError):
    """A scenario (file, override or parameter combination) that cannot be run.
    The message is one line and names the field."""


@dataclass(frozen=True)
class Spec:
    """What a field accepts: its type ("int", "float", "str"), its range and its doc."""

    kind: str
    doc: str
    ge: float | None = None  # >=
    gt: float | None = None  # >
    le: float | None = None  # <=
    lt: float | None = None  # <
    choices: tuple[str, ...] | None = None

    def rule(self) -> str:
        parts = []
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.lt is not None:
            parts.append(f"< {self.lt:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        noun = {"int": "an integer", "float": "a finite number", "str": "a string"}[self.kind]
        return noun + (" " + " and ".join(parts) if parts else "")

    def check(self, name: str, value: Any) -> Any:
        """Return the value converted to its type, or raise ScenarioError."""
        if self.kind == "str":
            ok = isinstance(value, str)
        elif self.kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok:
            raise ScenarioError(f"{name}: must be {self.rule()}, got {_show(value)}")
        if self.kind == "float":
            value = float(value)
            if not math.isfinite(value):
                raise ScenarioError(f"{name}: must be {self.rule()}, got {value}")
        if self.choices is not None and value not in self.choices:
            raise ScenarioError(f"{name}: must be {self.rule()}, got {value!r}")
        bad = (
            (self.ge is not None and value < self.ge)
            or (self.gt is not None and value <= self.gt)
            or (self.le is not None and value > self.le)
            or (self.lt is not None and value >= self.lt)
        )
        if bad:
            raise ScenarioError(f"{name}: must be {self.rule()}, got {value!r}")
        return value


def _show(value: Any) -> str:
    kind = {bool: "boolean", str: "string", int: "integer", float: "number", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{kind} {text}"


def _f(default: Any, kind: str, doc: str, **rules: Any) -> Any:
    return field(default=default, metadata={"spec": Spec(kind, doc, **rules)})


@dataclass(frozen=True)
class FormationConfig:
    ranks: int = _f(100, "int", "m: number of ranks (rows, counted from the head)", ge=1)
    files: int = _f(100, "int", "n: number of files (columns, counted from the left)", ge=1)
    spacing: float = _f(1.0, "float", "d: desired distance between neighbours", gt=0, le=1e5)
    head_x: float = _f(99.0, "float", "initial x of the head rank (rank 0)", ge=-MAX_COORD,
                       le=MAX_COORD)
    center_y: float = _f(199.5, "float", "initial y of the centre of the files", ge=-MAX_COORD,
                         le=MAX_COORD)
    jitter: float = _f(0.0, "float", "std. dev. of a Gaussian jitter added to each initial coordinate",
                       ge=0, le=1e5)
    seed: int = _f(0, "int", "seed of the initial jitter", ge=0)


@dataclass(frozen=True)
class RobotConfig:
    radius: float = _f(0.1, "float", "r: robot radius", gt=0, le=1e5)


@dataclass(frozen=True)
class ControlConfig:
    pattern: str = _f("e", "str", "the paper's pattern (a)-(e) of Sec. 5", choices=tuple(PATTERNS))
    weight: str = _f("pattern", "str", "network weight law, by equation number; 'pattern' = the pattern's",
                     choices=("pattern",) + WEIGHT_LAWS)
    potential: str = _f("pattern", "str", "obstacle potential; 'pattern' = the pattern's",
                        choices=("pattern",) + POTENTIALS)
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
    mode: str = _f("common", "str", "'common': xg for all; 'per_rank': xg - a d for rank a (Fig. 7)",
                   choices=("common", "per_rank"))
    xg: float = _f(400.0, "float", "target x coordinate (14)", ge=-MAX_COORD, le=MAX_COORD)


@dataclass(frozen=True)
class ObstacleConfig:
    x: float = _f(MISSING, "float", "x of the centre p_o", ge=-MAX_COORD, le=MAX_COORD)
    y: float = _f(MISSING, "float", "y of the centre p_o", ge=-MAX_COORD, le=MAX_COORD)
    radius: float = _f(MISSING, "float", "R: obstacle radius", gt=0, le=1e6)
    ko: float = _f(MISSING, "float", "ko, obstacle gain (22), (25)", ge=0)
    sigma_o: float = _f(MISSING, "float", "sigma_o, obstacle Gaussian width (22), (25)", gt=0)


@dataclass(frozen=True)
class RunConfig:
    steps: int = _f(1500, "int", "number of steps k", ge=0, le=MAX_STEPS)
    record_every: int = _f(1, "int", "keep every K-th position frame in trajectory.npz", ge=1)
    contacts: str = _f("detect", "str", "'detect': the paper's ideal dynamics, contacts counted only; "
                       "'resolve': the engine resolves contacts", choices=("detect", "resolve"))
    substeps: int = _f(4, "int", "engine substeps per step in 'resolve' mode", ge=1, le=64)
    max_step: float = _f(1000.0, "float", "a step |u_i| larger than this stops the run as diverged",
                         gt=0, le=1e6)
    checkpoint_every: int = _f(0, "int", "write checkpoint.npz every K steps; 0: every 60 s of wall "
                               "time (so only runs longer than a minute get one)", ge=0)


_SECTIONS = {
    "formation": FormationConfig,
    "robot": RobotConfig,
    "control": ControlConfig,
    "target": TargetConfig,
    "run": RunConfig,
}


@dataclass(frozen=True)
class Scenario:
    name: str = "scenario"
    description: str = ""
    formation: FormationConfig = field(default_factory=FormationConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    obstacles: tuple[ObstacleConfig, ...] = ()
    run: RunConfig = field(default_factory=RunConfig)

    # ------------------------------------------------------------ derived
    @property
    def grid(self) -> Grid:
        f = self.formation
        return Grid(f.ranks, f.files, f.spacing, f.head_x, f.center_y)

    @property
    def engine_cell(self) -> float:
        """The engine's spatial-hash cell: 1.5 spacings (measured fastest at 10,000
        robots), at least 4 robot radii."""
        return max(4.0 * self.robot.radius, 1.5 * self.formation.spacing)

    @property
    def coord_limit(self) -> float:
        """The largest |coordinate| a robot may reach: RUNAWAY_COORD, or fewer if
        the engine's cell is small (HASH_CELLS cells)."""
        return min(RUNAWAY_COORD, HASH_CELLS * self.engine_cell)

    @property
    def n_robots(self) -> int:
        return self.formation.ranks * self.formation.files

    def laws(self, pattern: str | None = None) -> Laws:
        c = self.control
        return resolve_laws(pattern or c.pattern, c.weight, c.potential)

    # ------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for key in _SECTIONS:
            out[key] = _section_dict(getattr(self, key))
        out["obstacles"] = [_section_dict(o) for o in self.obstacles]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scenario") -> Scenario:
        try:
            return _build(data)
        except ScenarioError as e:
            raise ScenarioError(f"{source}: {e}") from None

    def with_overrides(self, overrides: dict[str, Any], source: str = "override") -> Scenario:
        """A copy with fields replaced by dotted name ("control.eps", "run.steps",
        "obstacles.2.ko"), validated like a file."""
        data = copy.deepcopy(self.to_dict())
        for key, value in overrides.items():
            _set_dotted(data, key, value, source)
        return Scenario.from_dict(data, source)

    def with_pattern(self, pattern: str) -> Scenario:
        return self.with_overrides({"control.pattern": pattern})

    def resized(self, ranks: int, files: int) -> Scenario:
        """The same scenario with an m x n grid (same spacing, head and centre)."""
        return self.with_overrides({"formation.ranks": ranks, "formation.files": files})

    def check_model(self, pattern: str | None = None) -> None:
        """Reject parameter combinations that make a law degenerate for the laws in
        force (pattern-dependent), naming the field."""
        laws = self.laws(pattern)
        c = self.control
        if laws.potential == "elliptic":
            for i, o in enumerate(self.obstacles):
                w = min_elliptic_width(o.sigma_o, o.radius, self.robot.radius, c.ky, c.theta_s,
                                       c.detection_range)
                if w <= 0.0:
                    raise ScenarioError(
                        f"obstacles.{i}.sigma_o: with the elliptic potential (25) sigma_o + sigma_y "
                        f"must stay > 0 where the obstacle is detected, but its minimum "
                        f"sigma_o + ky R / (r (D + r + R)) - theta_s = {w:.4g}; raise sigma_o or "
                        f"lower control.theta_s"
                    )


def _section_dict(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def _build_section(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: must be a table, got {_show(data)}")
    known = {f.name: f for f in fields(cls)}
    for key in data:
        if key not in known:
            raise ScenarioError(
                f"{where}.{key}: unknown key (allowed: {', '.join(known)})"
            )
    kwargs = {}
    for name, f in known.items():
        spec: Spec = f.metadata["spec"]
        if name in data:
            kwargs[name] = spec.check(f"{where}.{name}", data[name])
        elif f.default is MISSING:
            raise ScenarioError(f"{where}.{name}: missing (must be {spec.rule()})")
    return cls(**kwargs)


def _build(data: Any) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario must be a table, got {_show(data)}")
    allowed = ["name", "description", *_SECTIONS, "obstacles"]
    for key in data:
        if key not in allowed:
            raise ScenarioError(f"{key}: unknown key (allowed: {', '.join(allowed)})")
    kwargs: dict[str, Any] = {}
    for key in ("name", "description"):
        if key in data:
            if not isinstance(data[key], str):
                raise ScenarioError(f"{key}: must be a string, got {_show(data[key])}")
            kwargs[key] = data[key]
    for key, cls in _SECTIONS.items():
        if key in data:
            kwargs[key] = _build_section(cls, data[key], key)
    obs = data.get("obstacles", [])
    if not isinstance(obs, list):
        raise ScenarioError(f"obstacles: must be an array of tables ([[obstacles]]), got {_show(obs)}")
    kwargs["obstacles"] = tuple(
        _build_section(ObstacleConfig, o, f"obstacles.{i}") for i, o in enumerate(obs)
    )
    sc = Scenario(**kwargs)
    if sc.n_robots > MAX_ROBOTS:
        raise ScenarioError(
            f"formation: ranks * files must be <= {MAX_ROBOTS}, got {sc.n_robots}"
        )
    _check_extent(sc.formation)
    _check_hash_range(sc)
    return sc


def _check_hash_range(sc: Scenario) -> None:
    """Every place the scene starts from within the engine's hash range."""
    f, limit = sc.formation, sc.coord_limit
    margin = 10.0 * f.jitter
    reach = max(abs(f.head_x) + margin, abs(f.head_x - (f.ranks - 1) * f.spacing) + margin,
                abs(f.center_y) + 0.5 * (f.files - 1) * f.spacing + margin)
    rule = (f"the engine's spatial-hash cell is max(4 robot.radius, 1.5 formation.spacing) = "
            f"{sc.engine_cell:.3g}, and coordinates must stay within {HASH_CELLS:.3g} cells "
            f"(+-{limit:.3g})")
    if reach > limit:
        raise ScenarioError(f"formation.spacing: the grid reaches |coordinate| {reach:.3g}, but "
                            f"{rule}: move it nearer the origin or raise the spacing")
    for i, o in enumerate(sc.obstacles):
        if o.radius > MAX_OBSTACLE_CELLS * sc.engine_cell:
            raise ScenarioError(
                f"obstacles.{i}.radius: must be <= {MAX_OBSTACLE_CELLS:g} engine cells "
                f"({MAX_OBSTACLE_CELLS * sc.engine_cell:.4g} with the cell max(4 robot.radius, "
                f"1.5 formation.spacing) = {sc.engine_cell:.3g}), got {o.radius:g}: pymunk "
                "puts a static circle into every hash cell it covers")
        if max(abs(o.x), abs(o.y)) + o.radius > limit:
            raise ScenarioError(f"obstacles.{i}.x: the obstacle reaches |coordinate| "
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


def _set_dotted(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            # isdecimal, not isdigit: '²' is a digit that int() refuses
            if not (part.isascii() and part.isdecimal()) or int(part) >= len(node):
                raise ScenarioError(f"{source}: {key}: no obstacle {part!r} "
                                    f"(there are {len(node)})")
            node = node[int(part)]
        elif isinstance(node, dict) and part in node and isinstance(node[part], (dict, list)):
            node = node[part]
        else:
            where = ".".join(parts[: depth + 1])
            raise ScenarioError(f"{source}: {where}: unknown section")
    last = parts[-1]
    if isinstance(node, list):
        raise ScenarioError(f"{source}: {key}: name a field of an obstacle, e.g. obstacles.0.ko")
    node[last] = value  # unknown keys are caught by from_dict


def parse_override(text: str) -> tuple[str, Any]:
    """'control.eps=0.2' -> ('control.eps', 0.2); the value is read as a TOML value
    (so strings need quotes, or are taken as bare strings if they do not parse)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. control.eps=0.2")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot be read ({e})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML ({e})") from None
    data.setdefault("name", path.stem)
    return Scenario.from_dict(data, str(path))


def schema_markdown() -> str:
    """The schema as a markdown table (used for the README)."""
    rows = ["| field | type and rule | default | meaning |", "|---|---|---|---|"]
    sections: list[tuple[str, type]] = [*_SECTIONS.items(), ("obstacles.N", ObstacleConfig)]
    for key, cls in sections:
        for f in fields(cls):
            spec: Spec = f.metadata["spec"]
            default = "required" if f.default is MISSING else repr(f.default)
            rows.append(f"| `{key}.{f.name}` | {spec.rule()} | {default} | {spec.doc} |")
    return "\n".join(rows)


__all__ = [
    "ControlConfig", "FormationConfig", "ObstacleConfig", "RobotConfig", "RunConfig",
    "Scenario", "ScenarioError", "TargetConfig", "load_scenario", "parse_override",
    "replace", "schema_markdown",
]
