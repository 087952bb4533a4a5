"""The kernels package: every kernel reachable from it, the named codes of the
compiled side equal to the numpy side's, numba's disk cache on, and the
background compilation covering what a run calls."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from colswarm import kernels
from colswarm.kernels import codes
from colswarm.laws.table import WEIGHT_LAWS, edge_weights
from colswarm.laws.weights import DISTANCE_FLOOR
from colswarm.patterns import POTENTIALS

MODULES = ("laws", "cells", "update", "metrics", "contacts")


def _dispatchers(module):
    return {name: f for name, f in vars(module).items()
            if isinstance(f, CPUDispatcher) and f.py_func.__module__ == module.__name__}


def test_every_public_kernel_is_reachable_from_the_package():
    seen = set()
    for name in MODULES:
        mod = importlib.import_module(f"colswarm.kernels.{name}")
        for kname, f in _dispatchers(mod).items():
            if kname.startswith("_"):
                continue
            assert getattr(kernels, kname, None) is f, f"kernels.{kname} (from {name})"
            assert kname in kernels.__all__
            seen.add(kname)
    assert {"formation", "obstacles", "bin_cells", "sweep_stripe", "finish_sweep", "pair_list",
            "step_metrics",
            "contact_pairs", "combine", "same_and_finite", "moved_rows"} <= seen
    for name in kernels.__all__:
        assert hasattr(kernels, name), name


def test_every_kernel_is_cached_on_disk_next_to_its_module():
    """cache=True on every kernel (a kernel without it is compiled again by
    every process: seconds per run), and numba's cache files go to the
    __pycache__ of the kernel's own module (or NUMBA_CACHE_DIR)."""
    for name in MODULES:
        mod = importlib.import_module(f"colswarm.kernels.{name}")
        for kname, f in _dispatchers(mod).items():
            cache = f._cache
            assert type(cache).__name__ == "FunctionCache", f"{name}.{kname}: no disk cache"
            path = Path(cache._cache_path)
            source = Path(mod.__file__).resolve().parent
            assert path.name == "__pycache__" and path.parent.resolve() == source \
                or "NUMBA_CACHE_DIR" in __import__("os").environ, (kname, path)


def test_weight_codes_are_the_numpy_side_laws():
    assert tuple(codes.WEIGHT_CODES) == WEIGHT_LAWS
    assert sorted(codes.WEIGHT_CODES.values()) == list(range(len(WEIGHT_LAWS)))
    named = {"7": codes.WEIGHT_THRESHOLD, "19": codes.WEIGHT_INVERSE,
             "20": codes.WEIGHT_DISCONNECT, "21": codes.WEIGHT_EXPONENTIAL}
    assert named == codes.WEIGHT_CODES
    assert kernels.FLOOR == DISTANCE_FLOOR


@pytest.mark.parametrize("gate", [False, True], ids=["paper-7-20", "all-weights"])
@pytest.mark.parametrize("law", WEIGHT_LAWS)
@pytest.mark.parametrize("detecting", [False, True])
def test_compiled_weight_of_each_code_is_its_numpy_law(law, detecting, gate):
    """The compiled weight law behind each code against the numpy law of the
    same name (a swapped code would pass the name check but not this), with
    and without the gate by rho of the "all-weights" reading."""
    from colswarm.kernels.laws import _weight

    d, rho, sigma = 1.0, 2.5, 0.8
    dist = np.array([0.0, 0.3, 0.9, 1.0, 1.3, 2.4, 2.5, 2.6, 7.0])
    want = edge_weights(law, dist, d=d, rho=rho, sigma=sigma,
                        detecting=np.full(len(dist), detecting), gate=gate)
    got = [_weight(codes.weight_code(law, gate), v, d, rho, sigma, detecting) for v in dist]
    np.testing.assert_array_equal(got, want)
    # gated: nothing beyond rho (every law); ungated: (19), (21) reach beyond it
    beyond = np.asarray(got)[dist > rho]
    assert (not beyond.any()) == (gate or law in ("7", "20"))


def test_potential_codes_are_the_numpy_side_potentials():
    assert tuple(codes.POTENTIAL_CODES) == POTENTIALS
    assert (codes.POTENTIAL_CIRCULAR, codes.POTENTIAL_ANGLE, codes.POTENTIAL_ELLIPTIC) == \
        tuple(codes.POTENTIAL_CODES[p] for p in ("circular", "angle", "elliptic"))


def test_metric_slots_are_named_metrics_columns():
    from colswarm.metrics import COLUMNS

    assert set(codes.METRIC_SLOTS) - {"new_reversals"} <= set(COLUMNS)
    for const, name in ((codes.M_ERROR_MEAN, "formation_error_mean"), (codes.M_VG, "Vg"),
                        (codes.M_STAGNATING, "stagnating"), (codes.M_X_MIN, "x_min")):
        assert codes.METRIC_SLOTS[const] == name
    slots = [v for k, v in vars(codes).items() if k.startswith("M_")]
    assert sorted(slots) == list(range(len(codes.METRIC_SLOTS)))


@pytest.mark.parametrize("contacts", ["detect", "resolve"])
def test_background_compilation_covers_every_kernel_call_of_a_run(monkeypatch, contacts):
    """Controller.kernel_calls (what the background thread compiles) has the
    exact signature of every kernel call a run makes: a wrong dtype or layout
    there would leave that kernel to be compiled in the run's first step."""
    from colswarm.simulate import Simulation
    from tests.helpers import small_scenario

    # an obstacle the head rank touches from the first steps: in resolve mode
    # the engine holds robots back at every step (Controller.update runs)
    sc = small_scenario(formation={"ranks": 8, "files": 8}, run={"steps": 30},
                        obstacles=[{"x": 1.0, "y": 0.4, "radius": 1.0, "ko": 1.0,
                                    "sigma_o": 1.5}])
    sim = Simulation(sc, contacts=contacts)
    warm: dict[str, tuple] = {}
    for kernel, args in sim.controller.kernel_calls():
        warm[kernel.py_func.__name__] = kernels.signature(args)  # type: ignore[attr-defined]
    seen: list[tuple[str, tuple]] = []
    for name in warm:
        real = getattr(kernels, name)

        def spy(*args, _real=real, _name=name):
            seen.append((_name, kernels.signature(args)))
            return _real(*args)

        monkeypatch.setattr(kernels, name, spy)
        home = sys.modules[real.py_func.__module__]  # calls from within the package too
        if getattr(home, name, None) is real:
            monkeypatch.setattr(home, name, spy)
    result = sim.run()
    assert result.status == "complete"
    names = {name for name, _ in seen}
    assert {"obstacles", "formation", "bin_cells", "sweep_stripe", "finish_sweep", "combine",
            "step_metrics",
            "contact_pairs", "same_and_finite"} <= names
    if contacts == "resolve":
        assert sim.controller.partial_updates > 0
        assert {"moved_rows", "formation_rows"} <= names
    else:
        assert "moved_rows" not in warm  # detect mode never updates: nothing compiled for it
    for name, sig in seen:
        assert sig == warm[name], name


def test_contact_filter_sort_and_search_are_numpy_s():
    """The contact filter's hand-written np.unique and np.searchsorted (which
    spare the first run numba's generic sort) against numpy's."""
    from colswarm.kernels.contacts import _search, _sort_unique

    rng = np.random.default_rng(5)
    for n in (0, 1, 2, 3, 7, 64, 1000):
        a = rng.integers(0, max(n // 2, 1), n).astype(np.int64)
        want = np.unique(a)
        b = a.copy()
        count = _sort_unique(b)
        np.testing.assert_array_equal(b[:count], want)
        ids = np.sort(rng.choice(10_000, size=max(n, 1), replace=False)).astype(np.uintp)
        for v in np.concatenate([ids[:5], ids[-3:], [0, 5_000, 20_000]]).astype(np.uintp):
            assert _search(ids, v) == np.searchsorted(ids, v)


def test_cached_kernels_are_dropped_when_any_source_of_the_package_changes(tmp_path):
    """numba's cache only watches each kernel's own file; a helper inlined from
    another module of the package would stay stale without this guard."""
    from colswarm.kernels import guard_cache

    pkg = tmp_path / "kernels"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "laws.py").write_text("x = 1\n")
    (pkg / "update.py").write_text("y = 2\n")
    cached = [pkg / "__pycache__" / "update.moved_rows-10.py311.nbi",
              pkg / "__pycache__" / "update.moved_rows-10.py311.1.nbc"]
    for f in cached:
        f.write_bytes(b"compiled")
    assert guard_cache(pkg)  # first sight: no stamp, so nothing cached can be trusted
    assert not any(f.exists() for f in cached)
    for f in cached:
        f.write_bytes(b"compiled")
    assert not guard_cache(pkg) and all(f.exists() for f in cached)  # unchanged sources
    (pkg / "laws.py").write_text("x = 3\n")  # the helper's module, not the kernel's
    assert guard_cache(pkg)
    assert not any(f.exists() for f in cached)
    other = pkg / "__pycache__" / "laws.cpython-311.pyc"
    other.write_bytes(b"bytecode")
    (pkg / "laws.py").write_text("x = 4\n")
    guard_cache(pkg)
    assert other.exists()  # only numba's files go
    # a file whose constants the kernels compile in counts too
    numpy_side = tmp_path / "weights.py"
    numpy_side.write_text("FLOOR = 1e-12\n")
    guard_cache(pkg, (numpy_side,))
    for f in cached:
        f.write_bytes(b"compiled")
    assert not guard_cache(pkg, (numpy_side,))
    numpy_side.write_text("FLOOR = 1e-9\n")
    assert guard_cache(pkg, (numpy_side,)) and not any(f.exists() for f in cached)


def test_compiled_target_term_is_the_numpy_laws_bit_for_bit():
    """kernels.target gives -alpha * potentials.target_gradient exactly (the
    same operations in the same order): the paper's runs stay byte-identical."""
    from colswarm.laws.potentials import target_gradient

    rng = np.random.default_rng(7)
    p = rng.normal(0.0, 300.0, (257, 2))
    xg = rng.normal(400.0, 50.0, 257)
    for kg, alpha in ((0.05, 0.01), (1.0 / 3.0, 0.7), (2.5e-3, 1e-5)):
        want = -alpha * target_gradient(p, xg, kg)
        got = np.empty_like(p)
        kernels.target(np.ascontiguousarray(p[:, 0]), xg, 2.0 * kg, -alpha, got)
        assert got.tobytes() == want.tobytes()
    with pytest.raises(ValueError, match="one row per robot"):  # not a write past the end
        kernels.target(np.ascontiguousarray(p[:, 0]), xg[:10], 0.1, -0.01, got)
