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


@pytest.mark.parametrize("old, new", [
    ("colswarm.patterns:resolve_laws", "colswarm.config:resolve_laws"),
    ("colswarm.laws.weights:edge_weights", "colswarm.laws.table:edge_weights"),
    ("colswarm.laws.weights:WEIGHT_LAWS", "colswarm.laws.table:WEIGHT_LAWS"),
])
def test_moved_names_work_from_their_old_module_with_a_warning(old, new):
    (om, on), (nm, nn) = old.split(":"), new.split(":")
    with pytest.warns(DeprecationWarning, match=f"{om}.{on} moved to {nm}.{nn}"):
        value = getattr(importlib.import_module(om), on)
    assert value is getattr(importlib.import_module(nm), nn)
    with pytest.raises(AttributeError):
        importlib.import_module(om).no_such_name  # noqa: B018
