"""pytest's fixtures and hooks only; what tests share otherwise (small_scenario,
ROOT, DIVERGED, ...) lives in tests/helpers.py (``from tests.helpers import ...``)."""

from __future__ import annotations

import pytest

from colswarm.config import Scenario
from tests.helpers import FUZZ_CASES, small_scenario


def pytest_terminal_summary(terminalreporter):  # a pytest hook
    if FUZZ_CASES[0]:
        terminalreporter.write_line(f"scenario fuzzing: {FUZZ_CASES[0]} generated scenario "
                                    "files tried")


@pytest.fixture
def small() -> Scenario:
    return small_scenario()
