"""Every reader of colswarm's input files gives a one-line error naming the
file or the field and the rule, never a traceback, a hang or unbounded memory
(issue #26, item 4: scenario TOML, parameter files, --set overrides, study
files, the study database and formation files).  Each test names the bug that
would make it fail; all of them failed before the fix that came with them."""

from __future__ import annotations

import dataclasses
import io
import os
import sqlite3
import zipfile
from pathlib import Path

import numpy as np
import pytest

from colswarm.config import (
    MAX_OBSTACLES,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_override,
    read_toml,
)
from colswarm.scene.formation import FormationError, read_formation_file

ROOT = Path(__file__).resolve().parents[1]
STABILITY = ROOT / "scenarios" / "stability.toml"


def one_line_error(kind: type[Exception], fn, *needles: str) -> str:
    """fn() raises ``kind`` with a one-line message holding every needle."""
    with pytest.raises(kind) as info:
        fn()
    text = str(info.value)
    assert type(info.value) is kind or isinstance(info.value, kind)
    assert "\n" not in text and "\r" not in text and text.isprintable(), text
    assert len(text) <= 2000, len(text)
    for n in needles:
        assert n in text, (n, text)
    return text


def scenario_file(tmp_path: Path, body: str | bytes, name: str = "s.toml") -> Path:
    p = tmp_path / name
    if isinstance(body, bytes):
        p.write_bytes(body)
    else:
        p.write_text(body)
    return p


# ------------------------------------------------------------- scenario files
@pytest.mark.parametrize("body, needles", [
    # OverflowError: int too large to convert to float
    ("[[obstacles]]\nx=1\ny=1\nradius=1\nko=1\nsigma_o=1\nvelocity=[" + "9" * 400 + ", 0]",
     ["obstacles.0.velocity[0]", "beyond the range of a double"]),
    ("[control]\neps = " + "9" * 400, ["control.eps", "beyond the range of a double"]),
    # seeds and strides had no upper bound: a 400-digit seed was taken
    ("[formation]\nseed = " + "9" * 400, ["formation.seed", "64-bit"]),
    ("[run]\nrecord_every = " + "9" * 30, ["run.record_every", "64-bit"]),
    # RecursionError out of tomllib
    ("a = " + "[" * 3000 + "]" * 3000, ["nested too deeply"]),
    # ValueError: Exceeds the limit (4300 digits) for integer string conversion
    ("[run]\nsteps = " + "9" * 5000, ["thousands of digits"]),
    # the message used to print all 400 digits
    ("[formation]\nranks = " + "9" * 400, ["formation.ranks", "got integer <400 digits>"]),
    ("name = '" + "x" * 5000 + "'", ["name: must be at most 1000 characters"]),
])
def test_a_pathological_scenario_file_is_one_line(tmp_path, body, needles):
    """Huge integers, deep nesting and long strings in a scenario file: a
    ScenarioError naming the file and the field (was: OverflowError,
    RecursionError, ValueError tracebacks, or accepted)."""
    p = scenario_file(tmp_path, body)
    one_line_error(ScenarioError, lambda: load_scenario(p), str(p), *needles)


def test_a_scenario_path_that_is_no_file_is_one_line(tmp_path):
    """A folder, a NUL in the path, a device, a FIFO: one line (was: ValueError
    'embedded null byte'; /dev/zero and a FIFO were read for ever)."""
    one_line_error(ScenarioError, lambda: load_scenario(tmp_path), "is a folder")
    one_line_error(ScenarioError, lambda: load_scenario("a\0b.toml"), "cannot be read")
    one_line_error(ScenarioError, lambda: load_scenario("/dev/zero"), "not a regular file")
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    one_line_error(ScenarioError, lambda: load_scenario(fifo), "not a regular file")


def test_a_scenario_file_too_large_is_refused_before_reading(tmp_path, monkeypatch):
    """A file over MAX_TOML_BYTES is refused by its size (was read whole)."""
    from colswarm import config

    monkeypatch.setattr(config, "MAX_TOML_BYTES", 100)
    p = scenario_file(tmp_path, "# " + "x" * 200 + "\n")
    one_line_error(ScenarioError, lambda: load_scenario(p), "more than a scenario file may hold")


def test_an_unreadable_scenario_file_is_one_line(tmp_path, monkeypatch):
    """An unreadable file (chmod 000; root reads anything, so open is made to
    fail): 'cannot be read (Permission denied)'."""
    p = scenario_file(tmp_path, "name = 'x'\n")
    real = type(p).read_bytes

    def deny(self):
        if self == p:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(type(p), "read_bytes", deny)
    one_line_error(ScenarioError, lambda: load_scenario(p), str(p), "Permission denied")


def test_a_file_name_with_a_newline_stays_one_line(tmp_path):
    """A message names the file; a newline in its name was printed as is."""
    p = scenario_file(tmp_path, "[control]\neps = 5\n", name="a\nb.toml")
    one_line_error(ScenarioError, lambda: load_scenario(p), "a\\nb.toml", "control.eps")


def test_numpy_values_are_taken_as_python_numbers():
    """numpy float32/int64/bool_/str_ and arrays through from_dict,
    with_overrides and dataclasses.replace: accepted, held as plain Python
    values, the same dict as the Python numbers give (was: 'must be a finite
    number, got float32'; replace took anything)."""
    sc = Scenario.from_dict({"formation": {"ranks": np.int64(3), "files": np.int32(2),
                                           "spacing": np.float32(0.5)},
                             "control": {"eps": np.float64(0.2), "pattern": np.str_("a")},
                             "obstacles": [{"x": np.float32(1.5), "y": 1.0, "radius": 1.0,
                                            "ko": 1.0, "sigma_o": 1.0,
                                            "velocity": np.array([0.25, 0.0])}]})
    plain = Scenario.from_dict({"formation": {"ranks": 3, "files": 2, "spacing": 0.5},
                                "control": {"eps": 0.2, "pattern": "a"},
                                "obstacles": [{"x": 1.5, "y": 1.0, "radius": 1.0, "ko": 1.0,
                                               "sigma_o": 1.0, "velocity": [0.25, 0.0]}]})
    assert sc.to_dict() == plain.to_dict()
    assert type(sc.formation.ranks) is int and type(sc.formation.spacing) is float
    assert type(sc.control.pattern) is str and sc.obstacles[0].velocity == (0.25, 0.0)
    over = sc.with_overrides({"control.kg": np.float32(0.5), "run.steps": np.uint16(7)})
    assert type(over.control.kg) is float and over.run.steps == 7
    rep = dataclasses.replace(sc.control, eps=np.float32(0.25))
    assert type(rep.eps) is float and rep.eps == float(np.float32(0.25))
    # a numpy bool is a boolean, not a number
    one_line_error(ScenarioError, lambda: Scenario.from_dict({"run": {"steps": np.bool_(True)}}),
                   "run.steps", "boolean")


def test_replace_is_checked_like_a_file():
    """dataclasses.replace with a wrong type or range, or a grid too large:
    ScenarioError (was: a frozen scenario holding anything, failing later)."""
    sc = load_scenario(STABILITY)
    one_line_error(ScenarioError, lambda: dataclasses.replace(sc.control, eps=-1.0),
                   "control.eps", "> 0")
    one_line_error(ScenarioError, lambda: dataclasses.replace(sc.run, steps="many"),
                   "run.steps", "integer")
    big = dataclasses.replace(sc.formation, ranks=10**5, files=10**5)
    one_line_error(ScenarioError, lambda: dataclasses.replace(sc, formation=big),
                   "formation.ranks", "<= 1000000")
    one_line_error(ScenarioError, lambda: dataclasses.replace(sc, name=3), "name")


def test_deeply_nested_python_values_are_one_line():
    """A list nested 5000 deep through the Python API (was: RecursionError from
    repr/deepcopy)."""
    x: list = []
    for _ in range(5000):
        x = [x]
    one_line_error(ScenarioError, lambda: Scenario.from_dict({"control": {"eps": x}}),
                   "control.eps")
    sc = load_scenario(STABILITY)
    one_line_error(ScenarioError, lambda: sc.with_overrides({"control.eps": x}), "control.eps")


def test_obstacles_are_capped_before_forest_placement():
    """Ten [[forest]] tables of 5000 circles: refused by the total before any
    is placed (was: minutes of placement)."""
    tree = {"count": 5000, "radius": [0.1, 0.1], "region": [0, 1e6, 0, 1e6], "ko": 1.0,
            "sigma_o": 1.0}
    one_line_error(ScenarioError, lambda: Scenario.from_dict({"forest": [tree] * 10}),
                   f"at most {MAX_OBSTACLES} obstacles")


def test_resolve_mode_substeps_advice_is_possible():
    """An obstacle too fast even for 64 substeps: the advice was 'raise
    run.substeps above 90' (the maximum is 64); it now says how slow."""
    data = {"run": {"contacts": "resolve"},
            "obstacles": [{"x": 140.0, "y": 1.0, "radius": 1.0, "ko": 1.0, "sigma_o": 1.0,
                           "velocity": [100.0, 0.0]}]}
    text = one_line_error(ScenarioError, lambda: Scenario.from_dict(data),
                          "obstacles.0.velocity", "at most 64", "70.4")
    assert "above 90" not in text
    data["obstacles"][0]["velocity"] = [10.0, 0.0]  # 10 substeps would do: 10 / 10 < 1.1
    one_line_error(ScenarioError, lambda: Scenario.from_dict(data), "raise run.substeps above 9")


# ------------------------------------------------------------------ --set
@pytest.mark.parametrize("text, needles", [
    ("run.steps=" + "9" * 5000, ["--set run.steps", "thousands of digits"]),  # ValueError
    ("control.eps=" + "9" * 400, ["control.eps", "beyond the range of a double"]),
    ("control.eps=\udcff", ["control.eps", "does not parse"]),  # UnicodeEncodeError
    ("control.eps=" + "[" * 3000, ["--set control.eps", "nested too deeply"]),  # RecursionError
    ("=1", ["no KEY"]),
    ("control..eps=1", ["not a field name"]),
    ("x" * 20000 + "=1", ["longer than"]),
])
def test_a_bad_set_is_one_line(text, needles):
    """--set texts that raised ValueError, UnicodeEncodeError or RecursionError."""
    sc = load_scenario(STABILITY)

    def apply():
        key, value = parse_override(text)
        return sc.with_overrides({key: value}, source="--set")

    one_line_error(ScenarioError, apply, *needles)


def test_set_a_table_merges_into_the_table():
    """--set 'formation={ranks=2}' reset every other [formation] field to its
    default (files 100, center_y 199.5); the table is now merged: only ranks
    changes.  An obstacle's table merges the same way."""
    sc = load_scenario(STABILITY)
    key, value = parse_override("formation={ranks=2}")
    got = sc.with_overrides({key: value}, source="--set")
    assert got.formation == dataclasses.replace(sc.formation, ranks=2)
    key, value = parse_override("obstacles.0={ko=5.0}")
    got = sc.with_overrides({key: value}, source="--set")
    assert got.obstacles[0] == dataclasses.replace(sc.obstacles[0], ko=5.0)
    # a shape-specific field in the merged table is still refused for a grid
    key, value = parse_override("formation={count=5}")
    one_line_error(ScenarioError, lambda: sc.with_overrides({key: value}, source="--set"),
                   "formation.count", "only for shape 'line'")


def test_an_override_key_that_is_no_string_is_one_line():
    """with_overrides({3: 1}) raised AttributeError ('int' has no split)."""
    sc = load_scenario(STABILITY)
    one_line_error(ScenarioError, lambda: sc.with_overrides({3: 1}), "named by a string")
    one_line_error(ScenarioError, lambda: sc.with_overrides([("control.eps", 0.2)]),
                   "must be a dict")


# --------------------------------------------------------- parameter files
def test_a_bad_parameter_file_is_one_line(tmp_path):
    """--params FILE (reproduce.load_params reads it with read_toml): a binary
    file, a FIFO, a deep nest, a 5000-digit integer (was: a hang or a
    traceback)."""
    from colswarm.experiments.reproduce import apply_params, load_params

    for body, needle in [(b"\x89PNG\x00\xff", "not a text (UTF-8) file"),
                         (b"[control]\nsigma_c = " + b"[" * 3000, "nested too deeply"),
                         (b"[control]\nsigma_c = " + b"9" * 5000, "thousands of digits")]:
        p = scenario_file(tmp_path, body, "params.toml")
        one_line_error(ScenarioError, lambda p=p: load_params(p), str(p), needle)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    one_line_error(ScenarioError, lambda: read_toml(fifo, "parameter file"), "not a regular file")
    p = scenario_file(tmp_path, "[control]\nsigma_c = " + "9" * 400 + "\n", "big.toml")
    params = load_params(p)
    one_line_error(ScenarioError, lambda: apply_params(load_scenario(STABILITY), params, str(p)),
                   "control.sigma_c", "beyond the range of a double")


# ------------------------------------------------------------ formation npz
def npz_file(tmp_path: Path, **arrays) -> Path:
    p = tmp_path / "f.npz"
    np.savez_compressed(p, **arrays)
    return p


def test_an_npz_bomb_is_refused_from_its_headers(tmp_path, monkeypatch):
    """A compressed NPZ whose offsets unpack to 100 times what the robot limit
    allows: refused from the zip header's size before anything is unpacked
    (was: unpacked in full - 6.4 GB for a 3 MB file - before the robot count
    was checked).  The limit is lowered to 1000 robots to keep the file small;
    the peak of traced allocations stays far below the unpacked array."""
    import tracemalloc

    from colswarm.scene import formation

    monkeypatch.setattr(formation, "MAX_FILE_ROBOTS", 1000)
    p = npz_file(tmp_path, offsets=np.zeros((1_000_000, 2)), edges=np.array([[0, 1]]))
    assert p.stat().st_size < 100_000
    tracemalloc.start()
    try:
        one_line_error(FormationError, lambda: read_formation_file(p), "formation.path",
                       "'offsets' unpacks to 16000128 bytes", "at most 1000 rows")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak


def test_an_npz_whose_header_claims_too_many_rows_is_refused(tmp_path):
    """A hand-made .npy header claiming 10**12 rows behind a small member:
    refused from the header (was: read_array asked for 16 TB)."""
    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False,
                                               "shape": (10**12, 2)})
    p = tmp_path / "f.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("offsets.npy", hdr.getvalue() + b"\0" * 64)
        z.writestr("edges.npy", hdr.getvalue())
    one_line_error(FormationError, lambda: read_formation_file(p), "'offsets' has 1000000000000 rows")


@pytest.mark.parametrize("make, needle", [
    (lambda b: b[: len(b) // 2], "not a readable NPZ file"),
    (lambda b: b"PK\x03\x04" + bytes(range(256)) * 2, "not a readable NPZ file"),
])
def test_a_damaged_npz_is_one_line(tmp_path, make, needle):
    """Truncated or garbage zips: a FormationError naming the path."""
    buf = io.BytesIO()
    np.savez(buf, offsets=np.array([[0.0, 0.0], [1.0, 0.0]]), edges=np.array([[0, 1]]))
    p = tmp_path / "f.npz"
    p.write_bytes(make(buf.getvalue()))
    one_line_error(FormationError, lambda: read_formation_file(p), str(p), needle)


def test_a_formation_path_with_a_nul_is_one_line(tmp_path):
    """formation.path = 'a\\0b': ScenarioError (was: ValueError from stat)."""
    one_line_error(FormationError, lambda: read_formation_file("a\0b.npz"), "cannot be read")
    p = scenario_file(tmp_path, "[formation]\nshape = 'file'\npath = 'a\\u0000b.csv'\n")
    one_line_error(ScenarioError, lambda: load_scenario(p), "formation.path")


# ------------------------------------------------------------- study files
STUDY = """name = "tiny"
base = "{base}"
patterns = ["a"]
steps = 4
trials = 3
sampler = "random"
[overrides]
"formation.ranks" = 3
"formation.files" = 3
[params]
"control.kg" = {{low = 0.01, high = 0.1}}
[[objectives]]
metric = "head_x_end"
direction = "maximize"
"""


def study_file(tmp_path: Path, old: str = "", new: str = "") -> Path:
    text = STUDY.format(base=STABILITY)
    if old:
        assert old in text
        text = text.replace(old, new)
    p = tmp_path / "t.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("old, new, needles", [
    ("trials = 3", "trials = 10000000000000", ["trials", "<= 100000"]),  # no cap
    ("trials = 3", "trials = 0", ["trials", ">= 1"]),
    ('patterns = ["a"]', "patterns = [{a = 1}]", ["patterns"]),  # TypeError: unhashable
    ('metric = "head_x_end"', 'metric = ["x"]', ["objectives.0.metric"]),  # unhashable
    ('sampler = "random"', 'sampler = {kind = ["x"]}', ["sampler"]),  # unhashable
    ("low = 0.01", "low = " + "9" * 400, ["params.control.kg.low"]),  # OverflowError
    ('sampler = "random"', 'sampler = {kind = "nsga2", population_size = ' + "9" * 30 + "}",
     ["sampler.population_size"]),
    ('"control.kg" = {low = 0.01, high = 0.1}',  # grid(): list(range(10**15)) (a hang)
     ('"formation.seed" = {low = 0, high = 1000000000000000, int = true}\n'
      '"control.c0" = {choices = ["continuous", "printed"]}'), None),
])
def test_a_bad_study_file_is_one_line(tmp_path, old, new, needles):
    """Study files that raised TypeError/OverflowError, or were taken with a
    trial count or grid that could never be run."""
    from colswarm.experiments.tune import load_study

    if needles is None:  # the grid case
        p = study_file(tmp_path, old, new)
        p.write_text(p.read_text().replace('sampler = "random"', 'sampler = "grid"'))
        needles = ["params: the grid has 2e+15 points, more than 1000000"]
    else:
        p = study_file(tmp_path, old, new)
    one_line_error(ScenarioError, lambda: load_study(p), str(p), *needles)


def test_run_tune_caps_trials(tmp_path):
    """run_tune(trials=10**30) was taken (a study that never ends); refused
    before any folder is made."""
    from colswarm.experiments.tune import TuneError, load_study, run_tune

    st = load_study(study_file(tmp_path))
    one_line_error(TuneError, lambda: run_tune(st, tmp_path / "out", trials=10**30,
                                               progress=False), "--trials", "<= 100000")
    assert not (tmp_path / "out").exists()


def test_trials_line_says_what_finished_when():
    """'5 of 2 trials finished' for a continued study whose 5 trials had all
    finished before; now it says they were finished before and none ran."""
    from colswarm.experiments.tune import trials_line

    assert trials_line({"finished": 24, "requested": 24, "finished_before": 0,
                        "ran": 24}) == "24 of 24 trials finished"
    text = trials_line({"finished": 5, "requested": 2, "finished_before": 5, "ran": 0})
    assert "5 of 2" not in text and "all before" in text and "none ran" in text
    text = trials_line({"finished": 5, "requested": 5, "finished_before": 3, "ran": 2})
    assert text == "5 of 5 trials finished (3 before, 2 now)"


# ---------------------------------------------------------------- study.db
def _db_case(tmp_path: Path, make) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    make(out / "study.db")
    return out


_TEMPLATES: dict[tuple[str, ...], bytes] = {}


def _optuna_db(path: Path, *names: str) -> None:
    """An Optuna database holding the studies ``names`` (default "other"),
    copied from one made once per session (Optuna takes a second to make one)."""
    import tempfile

    import optuna

    names = names or ("other",)
    if names not in _TEMPLATES:
        optuna.logging.set_verbosity(optuna.logging.ERROR)
        with tempfile.TemporaryDirectory() as tmp:
            db = Path(tmp) / "study.db"
            for name in names:
                optuna.create_study(storage=f"sqlite:///{db}", study_name=name)
            _TEMPLATES[names] = db.read_bytes()
    path.write_bytes(_TEMPLATES[names])


def _corrupt(path: Path) -> None:
    _optuna_db(path, "tiny")
    b = bytearray(path.read_bytes())
    b[4096:8192] = bytes(range(256)) * 16
    path.write_bytes(bytes(b))


def _other_program(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE photos (id INTEGER)")
    con.commit()
    con.close()


def _unnamed(path: Path) -> None:
    _optuna_db(path, "x")
    con = sqlite3.connect(path)
    con.execute("UPDATE studies SET study_name = ''")
    con.commit()
    con.close()


@pytest.mark.parametrize("make, needle", [
    (lambda p: p.write_text("not a database\n" * 20), "is not an SQLite database"),
    pytest.param(lambda p: (_optuna_db(p, "tiny"), p.write_bytes(p.read_bytes()[:50])),
                 "is truncated", marks=pytest.mark.slow),  # Optuna makes its database
    pytest.param(lambda p: (_optuna_db(p, "tiny"), p.write_bytes(p.read_bytes()[:12000])),
                 "damaged", marks=pytest.mark.slow),
    pytest.param(_corrupt, "damaged", marks=pytest.mark.slow),
    (_other_program, "of another program"),
    pytest.param(_unnamed, "a study without a name", marks=pytest.mark.slow),
    (lambda p: p.mkdir(), "is not a file"),
])
def test_a_bad_study_database_is_one_line(tmp_path, make, needle):
    """A study.db that is not SQLite, truncated, damaged, another program's,
    holding an unnamed study, or a folder: TuneError before Optuna touches it
    (was: sqlalchemy tracebacks; another program's database got Optuna's
    tables added; an unnamed study read 'holds the study None')."""
    from colswarm.experiments.tune import TuneError, load_study, open_study

    st = load_study(study_file(tmp_path))
    out = _db_case(tmp_path, make)
    before = (out / "study.db").read_bytes() if (out / "study.db").is_file() else None
    one_line_error(TuneError, lambda: open_study(st, out), "--out", "study.db", needle)
    if before is not None:
        assert (out / "study.db").read_bytes() == before  # nothing written into it


@pytest.mark.slow
def test_a_locked_study_database_is_one_line(tmp_path, monkeypatch):
    """Another program holding an exclusive lock on study.db: 'is locked'
    (was: sqlalchemy OperationalError after Optuna's retries)."""
    from colswarm.experiments import tune
    from colswarm.experiments.tune import TuneError, load_study, open_study

    monkeypatch.setattr(tune, "LOCK_WAIT_S", 0.05)
    st = load_study(study_file(tmp_path))
    out = _db_case(tmp_path, lambda p: _optuna_db(p, "tiny"))
    con = sqlite3.connect(out / "study.db", isolation_level=None)
    con.execute("BEGIN EXCLUSIVE")
    try:
        one_line_error(TuneError, lambda: open_study(st, out), "is locked by another program")
    finally:
        con.close()


@pytest.mark.slow
def test_a_database_of_other_studies_names_them(tmp_path):
    """Two other studies: both named, and a study's own database still opens."""
    from colswarm.experiments.tune import TuneError, load_study, open_study

    st = load_study(study_file(tmp_path))
    out = _db_case(tmp_path, lambda p: _optuna_db(p, "x", "y"))
    one_line_error(TuneError, lambda: open_study(st, out), "2 other studies ('x', 'y')")
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    assert open_study(st, fresh).study_name == "tiny"
    assert open_study(st, fresh).study_name == "tiny"  # and again, continued


@pytest.mark.slow
def test_a_database_holding_the_study_and_another_names_them_all(tmp_path):
    """study.db holding the study's own 'tiny' and a second 'zzz': refused,
    naming both and the one asked for (was: "holds the study 'zzz', not
    'tiny'", false: it does hold 'tiny'); nothing written into it."""
    from colswarm.experiments.tune import TuneError, load_study, open_study

    st = load_study(study_file(tmp_path))
    out = _db_case(tmp_path, lambda p: _optuna_db(p, "tiny", "zzz"))
    before = (out / "study.db").read_bytes()
    text = one_line_error(TuneError, lambda: open_study(st, out),
                          "2 studies ('tiny', 'zzz')", "'tiny' and 1 other")
    assert "not 'tiny'" not in text
    assert (out / "study.db").read_bytes() == before


def _no_studies_rows(path: Path) -> None:
    _optuna_db(path, "tiny")
    con = sqlite3.connect(path)
    con.execute("DELETE FROM studies")
    con.commit()
    con.close()


def _orphan_trial(path: Path) -> None:
    _optuna_db(path, "tiny")
    con = sqlite3.connect(path)
    con.execute("PRAGMA foreign_keys = OFF")
    con.execute("INSERT INTO trials (number, study_id, state) VALUES (0, 99, 'COMPLETE')")
    con.commit()
    con.close()


@pytest.mark.slow
@pytest.mark.parametrize("make", [_no_studies_rows, _orphan_trial])
def test_a_database_with_rows_of_no_study_is_one_line(tmp_path, make):
    """Every row of `studies` deleted (or a trial of a study id that is not
    there): 'is inconsistent ... remove it or choose another folder' (was:
    "(DuplicatedStudyError: Another study with study_name='tiny' already
    exists ...)", false: the database holds no study); nothing written."""
    from colswarm.experiments.tune import TuneError, check_database, load_study, open_study

    st = load_study(study_file(tmp_path))
    out = _db_case(tmp_path, make)
    before = (out / "study.db").read_bytes()
    for fn in (lambda: check_database(out), lambda: open_study(st, out)):
        text = one_line_error(TuneError, fn, "--out", "study.db", "is inconsistent",
                              "remove it or choose another folder")
        assert "Duplicated" not in text and "already exists" not in text
    assert (out / "study.db").read_bytes() == before
