"""colswarm.spec: the field machinery that the scenario, sweep and study files
share (Spec's kinds beyond the scenario's, build_table's errors, the schema
tables the docs are made from)."""

from __future__ import annotations

from dataclasses import MISSING, dataclass

import numpy as np
import pytest

from colswarm.config import ScenarioError
from colswarm.spec import Spec, _f, build_table


def error(spec: Spec, value) -> str:
    with pytest.raises(ScenarioError) as e:
        spec.check("x", value)
    return str(e.value)


def test_a_list_names_the_item_that_breaks_its_rule():
    seeds = Spec("list", "", item=Spec("int", "", ge=0), nonempty=True, distinct=True)
    assert seeds.check("x", [3, 1]) == (3, 1)
    assert seeds.check("x", np.arange(2)) == (0, 1)  # the Python API's numpy array
    assert error(seeds, [1, -1]) == "x[1]: must be an integer >= 0, got -1"
    assert error(seeds, [1, 1]) == "x: 1 is given twice: give each value once"
    assert error(seeds, []).startswith("x: must be a non-empty array of distinct values, each "
                                       "an integer >= 0, got array []")
    assert error(seeds, 3).endswith("got integer 3")
    # distinct by type as well: 1, 1.0 and true are three choices
    anything = Spec("list", "", item=Spec("any", ""), distinct=True)
    assert anything.check("x", [1, 1.0, True]) == (1, 1.0, True)
    assert error(Spec("list", "", item=Spec("str", ""), most=2), ["a", "b", "c"]).endswith(
        "got 3 values")


def test_a_number_keeps_its_type_and_is_finite():
    n = Spec("number", "")
    assert (type(n.check("x", 3)), type(n.check("x", 3.0))) == (int, float)
    assert type(n.check("x", np.int64(3))) is int
    for bad in (float("nan"), float("inf"), 10**400, True, "1"):
        assert error(n, bad).startswith("x: must be a finite number, got ")


def test_the_other_kinds_check_their_type():
    assert error(Spec("bool", ""), 1) == "x: must be true or false, got integer 1"
    assert error(Spec("table", "", noun="a table of dotted fields"), [1]) == (
        "x: must be a table of dotted fields, got array [1]")
    assert error(Spec("table", "", nonempty=True), {}) == "x: must be a table, got table {}"
    name = Spec("str", "", match=r"[a-z]+", most=3, noun="a short name")
    assert name.check("x", "abc") == "abc"
    assert error(name, "abcd") == "x: must be a short name, got 'abcd'"
    assert error(name, "a b") == "x: must be a short name, got 'a b'"


def test_an_integer_bound_is_written_in_full():
    assert Spec("int", "", ge=0, le=10_000_000).rule() == "an integer >= 0 and <= 10000000"
    assert Spec("float", "", le=1e7).rule() == "a finite number <= 1e+07"


@dataclass(frozen=True, kw_only=True)
class Table:
    name: str = _f("", "str", "a name")
    size: int = _f(MISSING, "int", "a size", ge=1)


def test_build_table_names_the_key():
    assert build_table(Table, {"size": 2}, "") == Table(size=2)
    for data, where, message in [
        ({"size": 2, "colour": 1}, "", "colour: unknown key (allowed: name, size)"),
        ({}, "", "size: missing (must be an integer >= 1)"),
        ({"size": 0}, "t", "t.size: must be an integer >= 1, got 0"),
        ([1], "t", "t: must be a table, got array [1]"),
        ({"x" * 300: 1}, "t", f"t.{'x' * 97}...: unknown key (allowed: name, size)"),
    ]:
        with pytest.raises(ScenarioError) as e:
            build_table(Table, data, where)
        assert str(e.value) == message


@pytest.mark.parametrize("module", ["sweep", "tune"])
def test_the_file_schemas_document_every_key(module):
    """Every key of a sweep or study file is a row of its schema table, each row
    of four cells (a '|' in a doc string would split one)."""
    import importlib

    mod = importlib.import_module(f"colswarm.experiments.{module}")
    rows = mod.schema_markdown().splitlines()
    assert all(r.count("|") == 5 for r in rows), [r for r in rows if r.count("|") != 5]
    keys = mod.SWEEP_KEYS if module == "sweep" else mod.STUDY_KEYS
    documented = {r.split("`")[1] for r in rows[2:]}
    assert set(keys) <= documented
    assert len(rows) - 2 == len(documented)


def test_fixed_is_a_property_of_the_field():
    """Spec.fixed marks the fields that place robots or obstacles in the engine;
    config.fixed_fields reads it for a dotted key, a table value or a whole table."""
    from colswarm.config import field_spec, fixed_fields

    assert field_spec("formation.ranks").fixed and field_spec("robot.radius").fixed
    assert field_spec("obstacles.3.x").fixed and field_spec("forest.0.seed").fixed
    assert field_spec("run.contacts").fixed and field_spec("run.substeps").fixed
    for free in ("control.eps", "obstacles.0.ko", "obstacles.1.sigma_o", "forest.0.ko",
                 "run.steps", "target.xg", "noise.sensing"):
        assert not field_spec(free).fixed, free
    assert field_spec("control.nothing") is None and field_spec("obstacles.x.y") is None
    assert fixed_fields("control", {"eps": 0.2, "kg": 1.0}) == []
    assert fixed_fields("formation", {"ranks": 3}) == ["formation.ranks"]
    assert fixed_fields("obstacles.0") == ["obstacles.0"] and fixed_fields("formation") == [
        "formation"]


def test_set_refuses_a_table_that_changes_a_fixed_field():
    """Simulation.set("formation", {...}) changed the formation without rebuilding
    the world (only dotted keys were checked); now it is refused like
    set("formation.ranks", ...), and a control table still goes through."""
    from colswarm import Simulation
    from tests.helpers import small_scenario

    sim = Simulation(small_scenario(), pattern="e")
    sim.steps(2)
    with pytest.raises(ScenarioError, match=r"set: formation.ranks: fixed once the world is built"):
        sim.set("formation", {"ranks": 3})
    with pytest.raises(ScenarioError, match=r"set: obstacles.0.x: fixed once"):
        sim.set("obstacles.0", {"x": 3.0})
    sim.set("control", {"eps": 0.05})
    sim.set("obstacles.0.ko", 300.0)
    sim.steps(1)
    assert sim.scenario.control.eps == 0.05 and sim.scenario.obstacles[0].ko == 300.0
    sim.close()


def test_a_number_given_for_a_named_choice_gets_a_hint():
    """--set control.weight=21 reads 21 as a TOML integer: the error says to
    write the law's name as a string (a name that is no choice gets no hint)."""
    from colswarm.config import ControlConfig, _spec

    spec = _spec(ControlConfig, "weight")
    for value in (21, 21.0):
        with pytest.raises(ScenarioError, match=r'got .*21.* \(a name, not a number: write it '
                                                r'as the string "21"\)'):
            spec.check("control.weight", value)
    with pytest.raises(ScenarioError) as e:
        spec.check("control.weight", 8)
    assert "a name, not a number" not in str(e.value)
    assert spec.check("control.weight", "21") == "21"


def test_the_hint_survives_numbers_of_any_size():
    """Found by test_readers_fuzz: 10**400 for a named choice raised OverflowError
    in the hint (float(10**400)); inf and nan too must give the one-line error."""
    from colswarm.config import ControlConfig, FormationConfig, _spec

    for spec, name in ((_spec(FormationConfig, "shape"), "formation.shape"),
                       (_spec(ControlConfig, "weight"), "control.weight")):
        for value in (10**400, float("inf"), float("nan"), -7, 1e300):
            with pytest.raises(ScenarioError, match=rf"^{name}: must be one of"):
                spec.check(name, value)
