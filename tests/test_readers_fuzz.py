"""Fuzzing of every reader of colswarm's input files (issue #26, item 4): a
scenario TOML file, a parameter file (--params), a --set text, a study file
and an NPZ formation file, made of hostile pieces (huge integers, NaN and inf,
strings for numbers and tables for strings, deep nesting, numpy values, bytes
that are no UTF-8, damaged archives).  Each reader either accepts the input
or raises its documented error - ScenarioError (FormationError for
read_formation_file) with a one-line message that names the file or the
field - never another exception, within a time and a memory bound.

Each fuzz test has a small unmarked smoke version (a few derandomised
examples) and a ``slow`` one with many.  A reader that lets an internal
exception through (OverflowError, RecursionError, TypeError: unhashable,
a 4300-digit ValueError, sqlalchemy's errors), prints a message of several
lines, or unpacks a bomb makes them fail."""

from __future__ import annotations

import io
import resource
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from colswarm.config import Scenario, ScenarioError, load_scenario, parse_override
from colswarm.scene.formation import FormationError, read_formation_file

ROOT = Path(__file__).resolve().parents[1]
STABILITY = ROOT / "scenarios" / "stability.toml"
#: the bounds of one reader call: seconds, and growth of the process's peak memory
SECONDS = 20.0
MEGABYTES = 1000

SMOKE = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                 suppress_health_check=list(HealthCheck))
MANY = settings(max_examples=300, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def check(fn, errors: tuple[type[Exception], ...], names: tuple[str, ...] = ()):
    """fn() returns, or raises one of ``errors`` with a one-line message that
    holds one of ``names`` (the file, the field); within SECONDS and MEGABYTES."""
    t0, m0 = time.perf_counter(), _peak_mb()
    try:
        out = fn()
    except errors as e:
        text = str(e)
        assert text and "\n" not in text and "\r" not in text and text.isprintable(), repr(text)
        assert len(text) <= 2000
        if names:
            assert any(n in text for n in names), (names, text)
        out = e
    assert time.perf_counter() - t0 < SECONDS
    assert _peak_mb() - m0 < MEGABYTES
    return out


# ------------------------------------------------------------------ values
BIG = [10**400, -(10**400), 2**63, 2**64 + 1, 10**30]
ints = st.one_of(st.sampled_from([-1, 0, 1, 2, 3, 5, 2**31, *BIG]), st.integers(-5, 12))
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, 0.5, 1.0, -1.0, 1e308, 1e-320]))
strings = st.one_of(st.sampled_from(["", "nan", "inf", "-inf", "pi/3", "1e400", "2**10", "grid",
                                     "file", "resolve", "e", "a", "x" * 3000, "\udcff",
                                     "a\nb", "\x00", "((((1))))", "9" * 250]),
                    st.text(max_size=20))
scalars = st.one_of(ints, floats, strings, st.booleans())


class Nest:
    """A value nested ``depth`` levels, lists or tables of one element (held
    as its recipe: repr and the TOML writer would recurse)."""

    def __init__(self, kind: str, depth: int):
        self.kind, self.depth = kind, depth

    def toml(self) -> str:
        if self.kind == "list":
            return "[" * self.depth + "1" + "]" * self.depth
        return "{a = " * self.depth + "1" + "}" * self.depth

    def value(self) -> object:
        x: object = 1
        for _ in range(self.depth):
            x = [x] if self.kind == "list" else {"a": x}
        return x

    def __repr__(self) -> str:
        return f"Nest({self.kind!r}, {self.depth})"


def nested(depth: int):
    """A Nest of ``depth`` levels."""
    return st.sampled_from(["list", "table"]).map(lambda kind: Nest(kind, depth))


def plain(v: object) -> object:
    """v with its Nest made (for the Python API)."""
    return v.value() if isinstance(v, Nest) else v


values = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.dictionaries(st.sampled_from(["ranks", "x", "eps", "a.b", ""]), scalars, max_size=3),
    st.sampled_from([3, 50, 2000]).flatmap(nested),
)
numpy_values = st.one_of(
    st.floats(-1e3, 1e3).map(np.float32), st.integers(-5, 200).map(np.int64),
    st.booleans().map(np.bool_), st.sampled_from([np.str_("a"), np.str_("grid")]),
    st.lists(st.floats(-10, 10), min_size=2, max_size=2).map(np.array))

SECTIONS = {
    "formation": ["ranks", "files", "spacing", "head_x", "center_y", "jitter", "seed", "shape",
                  "half_angle", "angle", "count", "path"],
    "robot": ["radius"],
    "control": ["pattern", "weight", "potential", "eps", "alpha", "kg", "kc", "sigma_c", "rho",
                "theta_s", "c0", "cutoff_tol"],
    "target": ["mode", "xg"],
    "run": ["steps", "record_every", "contacts", "substeps", "max_step", "checkpoint_every"],
    "noise": ["sensing", "actuation", "seed"],
}
OBSTACLE = ["x", "y", "radius", "ko", "sigma_o", "velocity", "path", "speed", "path_end",
            "shape", "vertices"]
fields_ = st.sampled_from([f"{s}.{k}" for s, ks in SECTIONS.items() for k in ks]
                          + [f"obstacles.0.{k}" for k in OBSTACLE]
                          + ["name", "description", "formation", "control", "obstacles",
                             "obstacles.0", "obstacles.7.ko", "forest", "nosuch.key", "a..b"])


def toml_value(v: object) -> str:
    """v written as a TOML value (a hostile one where Python's has no TOML)."""
    if isinstance(v, Nest):
        return v.toml()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {toml_value(x)}' for k, x in v.items()) + "}"
    raise TypeError(v)


@st.composite
def scenario_texts(draw) -> bytes:
    """A scenario file: random bytes, or TOML built from hostile values at real
    (and unknown) fields."""
    kind = draw(st.sampled_from(["toml", "toml", "toml", "bytes", "text"]))
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    if kind == "text":
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    lines = []
    for name, value in draw(st.lists(st.tuples(fields_, values), max_size=6)):
        lines.append(f'"{name}" = {toml_value(value)}' if "." not in name or name.count(".") > 2
                     else f"{name} = {toml_value(value)}")
    if draw(st.booleans()):
        lines.append("[[obstacles]]\nx = 140.0\ny = 190.0\nradius = 2.5\nko = 1.0\nsigma_o = 1.0")
    return "\n".join(lines).encode("utf-8", "surrogatepass")


def _scenario(tmp: Path, raw: bytes) -> None:
    p = tmp / "s.toml"
    p.write_bytes(raw)
    check(lambda: load_scenario(p), (ScenarioError,), (str(p),))


@SMOKE
@given(raw=scenario_texts())
def test_scenario_files_smoke(tmp_path_factory, raw):
    """Scenario TOML: accepted or one line naming the file."""
    _scenario(tmp_path_factory.mktemp("s"), raw)


@pytest.mark.slow
@MANY
@given(raw=scenario_texts())
def test_scenario_files_many(tmp_path_factory, raw):
    """Scenario TOML, many examples."""
    _scenario(tmp_path_factory.mktemp("s"), raw)


def _from_dict(data: dict) -> None:
    check(lambda: Scenario.from_dict(data, "api"), (ScenarioError,), ("api",))


@SMOKE
@given(field=fields_, value=st.one_of(values, numpy_values))
def test_python_api_smoke(field, value):
    """Scenario.from_dict with hostile and numpy values: accepted (numpy numbers
    as Python numbers) or one line naming the source."""
    section, _, key = field.partition(".")
    value = plain(value)
    data: dict = {section: {key: value}} if key and section in SECTIONS else {section: value}
    _from_dict(data)


_BASE = None


def _base() -> Scenario:
    global _BASE
    if _BASE is None:
        _BASE = load_scenario(STABILITY).resized(3, 3)
    return _BASE


def _set(text: str) -> None:
    def apply():
        key, value = parse_override(text)
        return _base().with_overrides({key: value}, source="--set")

    check(apply, (ScenarioError,), ("--set",))


def _set_value(key: str, value: object) -> None:
    """with_overrides with a Python value (a Nest made)."""
    def apply():
        return _base().with_overrides({key: plain(value)}, source="--set")

    check(apply, (ScenarioError,), ("--set",))


@SMOKE
@given(key=fields_, value=st.one_of(values, numpy_values))
def test_overrides_with_python_values_smoke(key, value):
    """with_overrides({field: value}) with hostile and numpy values."""
    _set_value(key, value)


@pytest.mark.slow
@MANY
@given(key=fields_, value=st.one_of(values, numpy_values))
def test_overrides_with_python_values_many(key, value):
    """with_overrides with Python values, many examples."""
    _set_value(key, value)


@pytest.mark.slow
@MANY
@given(field=fields_, value=st.one_of(values, numpy_values))
def test_python_api_many(field, value):
    """Scenario.from_dict, many examples."""
    section, _, key = field.partition(".")
    value = plain(value)
    _from_dict({section: {key: value}} if key and section in SECTIONS else {section: value})


set_texts = st.one_of(
    st.text(max_size=60),
    st.tuples(fields_, values).map(lambda kv: f"{kv[0]}={toml_value(kv[1])}"),
    st.tuples(fields_, st.text(max_size=30)).map(lambda kv: f"{kv[0]}={kv[1]}"),
)


@SMOKE
@given(text=set_texts)
def test_set_texts_smoke(text):
    """--set KEY=VALUE texts: accepted or one line naming --set."""
    _set(text)


@pytest.mark.slow
@MANY
@given(text=set_texts)
def test_set_texts_many(text):
    """--set texts, many examples."""
    _set(text)


# ------------------------------------------------------------ parameter files
@st.composite
def params_texts(draw) -> bytes:
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=100))
    keys = st.sampled_from(SECTIONS["control"] + ["nosuch", "a.b"])
    lines = ["[control]"] if draw(st.integers(0, 5)) else ["[other]"]
    for k, v in draw(st.lists(st.tuples(keys, values), max_size=5,
                              unique_by=lambda kv: kv[0])):
        lines.append(f'"{k}" = {toml_value(v)}')
    return "\n".join(lines).encode("utf-8", "surrogatepass")


def _params(tmp: Path, raw: bytes) -> None:
    from colswarm.experiments.reproduce import apply_params, load_params

    p = tmp / "params.toml"
    p.write_bytes(raw)

    def read():
        return apply_params(_base(), load_params(p), str(p))

    check(read, (ScenarioError,), (str(p),))


@SMOKE
@given(raw=params_texts())
def test_params_files_smoke(tmp_path_factory, raw):
    """--params FILE: accepted or one line naming the file."""
    _params(tmp_path_factory.mktemp("p"), raw)


@pytest.mark.slow
@MANY
@given(raw=params_texts())
def test_params_files_many(tmp_path_factory, raw):
    """--params FILE, many examples."""
    _params(tmp_path_factory.mktemp("p"), raw)


# ---------------------------------------------------------------- study files
STUDY_KEYS = {
    "name": '"tiny"', "patterns": '["a"]', "steps": "4", "trials": "3", "seed": "0",
    "sampler": '"random"', "stability_every": "0", "penalty": None, "enqueue": None,
    "seeds": None,
}
STUDY_TAIL = """[overrides]
"formation.ranks" = 3
"formation.files" = 3
[params]
"control.kg" = {low = 0.01, high = 0.1}
[[objectives]]
metric = "head_x_end"
direction = "maximize"
"""
study_parts = st.sampled_from(["params", "objectives", "pruner", "cases", "constraints"])


@st.composite
def study_texts(draw) -> str:
    """The tiny study of test_tune with some top-level values replaced by
    hostile ones, or one of its tables replaced by a hostile value."""
    top = {k: v for k, v in STUDY_KEYS.items() if v is not None}
    for k in draw(st.lists(st.sampled_from(list(STUDY_KEYS)), max_size=3, unique=True)):
        top[k] = toml_value(draw(values))
    tail = STUDY_TAIL
    swap = draw(st.one_of(st.none(), st.tuples(study_parts, values)))
    if swap is not None:
        part, value = swap
        if part == "params":
            tail = tail.replace("{low = 0.01, high = 0.1}", toml_value(value))
        elif part == "objectives":
            tail = tail[: tail.index("[[objectives]]")]
            top[part] = toml_value(value)
        else:
            top[part] = toml_value(value)
    head = "\n".join(f"{k} = {v}" for k, v in top.items())
    return f'base = "{STABILITY}"\n{head}\n{tail}'


def _study(tmp: Path, text: str) -> None:
    from colswarm.experiments.tune import TuneError, load_study

    p = tmp / "t.toml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    check(lambda: load_study(p), (ScenarioError, TuneError), (str(p), "trial"))


@SMOKE
@given(text=study_texts())
def test_study_files_smoke(tmp_path_factory, text):
    """Study files: accepted or one line naming the file."""
    _study(tmp_path_factory.mktemp("t"), text)


@pytest.mark.slow
@settings(max_examples=100, deadline=None, database=None,
          suppress_health_check=list(HealthCheck))
@given(text=study_texts())
def test_study_files_many(tmp_path_factory, text):
    """Study files, many examples."""
    _study(tmp_path_factory.mktemp("t"), text)


# ------------------------------------------------------------ formation NPZ
DTYPES = ["<f8", "<f4", "<i8", "<u1", "|b1", "<c16", "<U2", "<f16", "|V8"]


@st.composite
def npz_bytes(draw) -> bytes:
    """An NPZ formation file: arrays of random shapes and dtypes (some huge and
    compressible: bombs), or a valid file truncated or with bytes changed."""
    buf = io.BytesIO()
    kind = draw(st.sampled_from(["arrays", "arrays", "damaged", "header"]))
    if kind == "header":  # a .npy header claiming a shape its data does not hold
        shape = draw(st.tuples(st.sampled_from([0, 2, 10**6, 10**12, 2**62]),
                               st.sampled_from([2, 3])))
        hdr = io.BytesIO()
        np.lib.format.write_array_header_1_0(hdr, {"descr": draw(st.sampled_from(DTYPES[:4])),
                                                   "fortran_order": False, "shape": shape})
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr("offsets.npy", hdr.getvalue() + b"\0" * 64)
            z.writestr("edges.npy", hdr.getvalue() + b"\0" * 64)
        return buf.getvalue()
    arrays = {}
    for key in draw(st.lists(st.sampled_from(["offsets", "edges", "other"]), min_size=0,
                             max_size=3, unique=True)):
        shape = draw(st.sampled_from([(2, 2), (3, 2), (1, 2), (0, 2), (0,), (2,), (2, 2, 2),
                                      (2, 3), (2_000_000, 2), (10**7,)]))
        dtype = draw(st.sampled_from(DTYPES))
        arr = np.zeros(shape, dtype=np.uint8 if np.prod(shape) > 10**5 else dtype)
        if arr.size and arr.size <= 10**5 and arr.dtype.kind in "iuf":
            arr.flat[:] = draw(st.lists(st.integers(0, 3), min_size=arr.size, max_size=arr.size))
        arrays[key] = arr
    if kind == "damaged":
        arrays = {"offsets": np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
                  "edges": np.array([[0, 1], [1, 2]])}
    np.savez_compressed(buf, **arrays)
    raw = buf.getvalue()
    if kind == "damaged":
        cut = draw(st.integers(0, len(raw)))
        raw = raw[:cut] + draw(st.binary(max_size=20)) + raw[cut + draw(st.integers(0, 40)):]
    return raw


def _npz(tmp: Path, raw: bytes) -> None:
    p = tmp / "f.npz"
    p.write_bytes(raw)
    check(lambda: read_formation_file(p), (FormationError,), (str(p),))
    # and through a scenario (the graph's rules too): a ScenarioError naming the path
    check(lambda: Scenario.from_dict({"formation": {"shape": "file", "path": str(p)}}, "api"),
          (ScenarioError,), ("formation.path",))


@SMOKE
@given(raw=npz_bytes())
def test_npz_formation_files_smoke(tmp_path_factory, raw):
    """NPZ formation files: accepted or one line naming the path, bombs refused
    within the memory bound."""
    _npz(tmp_path_factory.mktemp("f"), raw)


@pytest.mark.slow
@MANY
@given(raw=npz_bytes())
def test_npz_formation_files_many(tmp_path_factory, raw):
    """NPZ formation files, many examples."""
    _npz(tmp_path_factory.mktemp("f"), raw)
