"""Shared fixtures: small scenarios built in code (no files needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from colswarm.config import Scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if "sweep" not in p.name)
SWEEPS = sorted((ROOT / "scenarios").glob("*sweep*.toml"))
FUZZ_CASES = [0]  # scenario documents tried by tests/test_fuzz.py


def pytest_terminal_summary(terminalreporter):  # noqa: D103 - pytest hook
    if FUZZ_CASES[0]:
        terminalreporter.write_line(f"scenario fuzzing: {FUZZ_CASES[0]} generated scenario "
                                    "files tried")


def small_scenario(**sections: dict) -> Scenario:
    """A 6 x 6 grid heading +x at an obstacle placed just ahead of it (off the
    centre line, so detection, angles and the elliptic widths all vary), the
    other parameters those of Table 1."""
    data: dict = {
        "name": "small",
        "formation": {"ranks": 6, "files": 6, "head_x": 0.0, "center_y": 0.0},
        "target": {"xg": 60.0},
        "obstacles": [{"x": 6.0, "y": 0.4, "radius": 1.0, "ko": 450.0, "sigma_o": 1.5}],
        "run": {"steps": 20},
    }
    for key, value in sections.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    return Scenario.from_dict(data, "small")


@pytest.fixture
def small() -> Scenario:
    return small_scenario()
