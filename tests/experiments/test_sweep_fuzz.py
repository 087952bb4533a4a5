"""Property-based fuzzing of the sweep file reader (colswarm.experiments.sweep.load_sweep):
generated sweep documents (every key of a sweep file, hostile values: huge and
negative integers, NaN and inf, strings, arrays and tables where numbers go,
ranges of every form, axes that overrides, patterns or seeds also set, two
spellings of one field) and random bytes either load, with at most MAX_CASES
cases each a valid scenario, or fail with a one-line ScenarioError naming the
file: never another exception (TypeError on an unhashable pattern,
OverflowError on a range of huge integers were two)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from colswarm.config import Scenario, ScenarioError
from colswarm.experiments.sweep import MAX_CASES, load_sweep
from tests.helpers import ROOT

BASE = str(ROOT / "scenarios" / "stability.toml")
FIELDS = ["control.eps", "control.rho", "run.steps", "obstacles.0.ko", "obstacles.00.ko",
          "obstacles.7.ko", "formation.seed", "control.pattern", "control.theta_s",
          "formation.ranks", "colour", "", ".", "control", "obstacles", "obstacles.0"]

text = st.text(st.characters(exclude_categories=("Cs",)), max_size=8)
scalar = st.one_of(
    st.integers(-3, 8), st.integers(-(2**70), 2**70), st.sampled_from([2**63 - 1, 2**63, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(0.01, 0.9), st.booleans(),
    st.sampled_from(["pi/3", "a", "e", "", "1e400", "pi/", "0.1"]), text)
value = st.recursive(scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.sampled_from(["a", "start", "stop"]), inner,
                                                 max_size=2)), max_leaves=6)
range_spec = st.fixed_dictionaries({}, optional={
    "start": st.one_of(scalar, st.just(0.05)), "stop": st.one_of(scalar, st.just(0.5)),
    "step": st.one_of(scalar, st.just(0.2)), "endpoint": st.one_of(st.booleans(), scalar),
    "num": st.one_of(st.integers(-1, 3), st.sampled_from([10**12, 0, 2.0, "3"]))})
axis = st.one_of(st.lists(scalar, max_size=3), range_spec, value)
document = st.fixed_dictionaries({}, optional={
    "base": st.one_of(st.just(BASE), st.just(BASE), text, st.integers()),
    "name": st.one_of(text, value), "description": st.one_of(text, value),
    "patterns": st.one_of(st.lists(st.sampled_from("abcdez"), max_size=3), value),
    "seeds": st.one_of(st.lists(st.integers(-1, 3), max_size=2), value),
    "stability_every": st.one_of(st.integers(-1, 5), scalar),
    "overrides": st.one_of(st.dictionaries(st.sampled_from(FIELDS), value, max_size=3), value),
    "axes": st.one_of(st.dictionaries(st.sampled_from(FIELDS), axis, max_size=2), value),
    "cases": st.one_of(st.lists(st.dictionaries(st.sampled_from(FIELDS), value, max_size=2),
                                max_size=3), value),
    "colour": value,
})


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (\uXXXX escapes)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml(doc):
    lines = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in doc.items()]
    return "\n".join(lines) + "\n"


def check(path):
    try:
        sw = load_sweep(path)
    except ScenarioError as e:
        msg = str(e)
        assert "\n" not in msg, msg
        assert msg.startswith(f"{path}: "), msg  # the file, then the field
        return None
    assert 1 <= len(sw.cases) <= MAX_CASES
    assert len({c.id for c in sw.cases}) == len(sw.cases)
    for c in sw.cases[:3]:
        Scenario.from_dict(c.scenario)  # each a valid scenario
        json.dumps(c.scenario)  # plain data (the content key hashes its JSON)
    return sw


FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@FUZZ
@given(doc=document)
def test_generated_sweep_documents_load_or_fail_in_one_line(tmp_path, doc):
    """Catches any exception other than a one-line ScenarioError from load_sweep."""
    path = tmp_path / "s.toml"
    path.write_text(toml(doc))
    check(path)


@FUZZ
@given(data=st.binary(max_size=200))
def test_random_bytes_fail_in_one_line(tmp_path, data):
    """Catches a traceback on a binary or truncated sweep file."""
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    check(path)


@pytest.mark.slow
@settings(max_examples=600, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(doc=document)
def test_many_generated_sweep_documents(tmp_path, doc):
    """As above, with many more (random) documents."""
    path = tmp_path / "s.toml"
    path.write_text(toml(doc))
    check(path)
