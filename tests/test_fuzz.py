"""Property-based fuzzing of scenario files: valid and invalid TOML documents
(wrong types, out-of-range values, unknown keys, empty or huge grids, NaN and
inf literals, obstacles over the formation) either run a few steps or fail
with a one-line error and exit code 2 - never a traceback."""

from __future__ import annotations

import json
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from colswarm.cli import main

from . import conftest

f = st.floats
VALID = {  # a valid value for each field (hostile ones are mixed in below)
    "formation": {"ranks": st.integers(1, 4), "files": st.integers(1, 4), "spacing": f(0.2, 2),
                  "head_x": f(-10, 10), "center_y": f(-10, 10), "jitter": f(0, 0.5),
                  "seed": st.integers(0, 10)},
    "robot": {"radius": f(0.01, 0.3)},
    "control": {"pattern": st.sampled_from("abcde"),
                "weight": st.sampled_from(["pattern", "7", "19", "20", "21"]),
                "potential": st.sampled_from(["pattern", "circular", "angle", "elliptic"]),
                "eps": f(0.01, 0.9), "alpha": f(0.001, 0.1), "kg": f(0, 1), "kc": f(0, 10),
                "sigma_c": f(0.01, 1), "rho": f(0.5, 60), "sigma": f(0, 2), "D": f(0, 20),
                "kx": f(0, 0.2), "ky": f(0, 0.2), "cs": f(0.1, 3), "theta_s": f(0.1, 3.14),
                "c0": st.sampled_from(["continuous", "printed"]), "cutoff_tol": f(1e-15, 1e-6)},
    "target": {"mode": st.sampled_from(["common", "per_rank"]), "xg": f(-50, 50)},
    "run": {"steps": st.integers(0, 3), "record_every": st.integers(1, 3),
            "contacts": st.sampled_from(["detect", "resolve"]), "substeps": st.integers(1, 4),
            "max_step": f(0.1, 1e4)},
}
OBSTACLE = {"x": f(-5, 10), "y": f(-5, 5), "radius": f(0.1, 3), "ko": f(0, 1000),
            "sigma_o": f(0.1, 3)}
UNKNOWN = ["rankz", "colour", "gain", "shape"]

numbers = st.one_of(
    st.integers(-3, 8),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-5, 5),
    st.sampled_from([0.0, 1e-300, 1e300, -0.0, math.pi / 3, 10_000_000]),
)
words = st.sampled_from(["a", "b", "c", "d", "e", "f", "7", "19", "20", "21", "pattern", "circular",
                         "angle", "elliptic", "common", "per_rank", "detect", "resolve",
                         "continuous", "printed", "", "x" * 50])
values = st.one_of(numbers, words, st.booleans(), st.lists(st.integers(0, 3), max_size=3))


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def field(draw, valid):
    """A valid value most of the time, else anything (wrong type, NaN, out of range)."""
    return draw(valid) if draw(st.integers(0, 29)) else draw(values)


@st.composite
def scenario_text(draw):
    lines = []
    if draw(st.booleans()):
        name = draw(words) if draw(st.integers(0, 9)) else draw(numbers)
        lines.append(f"name = {toml_value(name)}")
    for section, keys in VALID.items():
        if section != "formation" and not draw(st.booleans()):
            continue
        lines.append(f"[{section}]")
        chosen = draw(st.lists(st.sampled_from(list(keys)), unique=True, max_size=5))
        if section == "formation":  # keep the grid small unless the draw says otherwise
            chosen = ["ranks", "files"] + [k for k in chosen if k not in ("ranks", "files")]
        for key in chosen:
            if section == "formation" and key in ("ranks", "files") and draw(
                    st.integers(0, 19)) == 0:
                v = draw(st.sampled_from([0, -1, 10_000_000]))  # empty or huge grids
            else:
                v = field(draw, keys[key])
            lines.append(f"{key} = {toml_value(v)}")
        if draw(st.integers(0, 14)) == 0:
            lines.append(f"{draw(st.sampled_from(UNKNOWN))} = 1")
    for _ in range(draw(st.integers(0, 2))):
        lines.append("[[obstacles]]")
        for key, valid in OBSTACLE.items():
            if draw(st.integers(0, 19)):  # now and then a required key is missing
                lines.append(f"{key} = {toml_value(field(draw, valid))}")
    if draw(st.integers(0, 19)) == 0:
        lines.append(draw(st.sampled_from(["[formation", "x = ", "= 3", "[[run]]\nsteps = 1"])))
    return "\n".join(lines) + "\n"


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(text=scenario_text())
def test_fuzzed_scenarios_run_or_fail_with_one_line(tmp_path_factory, text):
    conftest.FUZZ_CASES[0] += 1
    tmp = tmp_path_factory.mktemp("fuzz")
    path = tmp / "s.toml"
    path.write_text(text)
    # a few steps on a small grid: the file's own grid is kept when it is small
    import io
    from contextlib import redirect_stderr, redirect_stdout

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(["run", str(path), "--quiet", "--out", str(tmp / "run"), "--steps", "3"])
    msg = err.getvalue()
    if code == 2:
        assert msg.startswith("colswarm: error: ") and msg.count("\n") == 1, msg
        assert not (tmp / "run").exists()
    else:
        assert code in (0, 1), (code, msg)
        assert (tmp / "run" / "manifest.json").is_file()
