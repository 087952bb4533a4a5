"""Modules that moved in 0.2 still import from their old paths for one release,
with a DeprecationWarning, as the very module at the new path."""

import importlib
import sys

import pytest

from colswarm._moved import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_path_is_the_new_module_with_a_warning(old, monkeypatch):
    monkeypatch.delitem(sys.modules, f"colswarm.{old}", raising=False)
    with pytest.warns(DeprecationWarning, match=f"colswarm.{old} moved to colswarm.{MOVED[old]}"):
        module = importlib.import_module(f"colswarm.{old}")
    assert module is importlib.import_module(f"colswarm.{MOVED[old]}")
    assert sys.modules[f"colswarm.{old}"] is module


def test_every_moved_module_exists_at_its_new_path():
    for new in MOVED.values():
        assert importlib.import_module(f"colswarm.{new}").__name__ == f"colswarm.{new}"
