"""The first run on a cold numba cache: the compile thread and its helper
process (colswarm.kernels.background).  Each test runs a fresh interpreter
with an empty NUMBA_CACHE_DIR, since this process has every kernel in memory
already."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from colswarm.kernels.background import _cores  # the helper's own test of the machine
from tests.helpers import ROOT

RUN = r"""
import json, sys
import numpy as np
from colswarm.simulate import Simulation
from colswarm.kernels import background
from tests.helpers import small_scenario

sc = small_scenario(formation={"ranks": 5, "files": 5}, run={"steps": 20})
sim = Simulation(sc, pattern="e")
pending = sim.controller.cold_kernels
result = sim.run()
report = {}
hits = {}
for t in background._threads:
    report.update(t.report)
for kernel, args in sim.controller.kernel_calls():
    sig = background.signature(args)
    name = kernel.py_func.__module__ + "." + kernel.py_func.__name__
    hits[name] = [kernel._cache_hits[sig], kernel._cache_misses[sig]]
np.save(sys.argv[1], result.positions)
print(json.dumps({"status": result.status, "report": report, "hits": hits, "pending": pending,
                  "helpers": [p.returncode for p in background._helpers]}))
"""


def _fresh(code: str, tmp_path: Path, *args: str, src: Path = ROOT / "src", **env: str) -> dict:
    cache = tmp_path / "numba-cache"
    cache.mkdir(exist_ok=True)
    environ = {k: v for k, v in os.environ.items() if k != "COLSWARM_COMPILE_PROCESS"}
    environ.update(NUMBA_CACHE_DIR=str(cache),
                   PYTHONPATH=os.pathsep.join([str(src), str(ROOT)]), **env)
    out = subprocess.run([sys.executable, "-c", code, *args], check=False, env=environ, cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(_cores() < 2 or os.name != "posix", reason="the helper needs a second core")
@pytest.mark.subprocess
def test_helper_compiles_part_of_a_cold_run_and_the_run_loads_it(tmp_path):
    """On a cold cache the helper process compiles some of the run's kernels and
    the run loads each of those from the cache the helper wrote (one cache hit,
    no compilation of its own); the thread compiles the others; nothing is
    compiled twice, and the run's trajectory is the same bits as this
    process's (whose kernels were compiled here).  The package is imported
    through a symlink: numba names its cache folder after the path as
    imported, so the helper must import it by that same path."""
    from colswarm.simulate import Simulation
    from tests.helpers import small_scenario

    link = tmp_path / "linked-src"
    link.symlink_to(ROOT / "src", target_is_directory=True)
    data = _fresh(RUN, tmp_path, str(tmp_path / "p.npy"), src=link)
    assert data["status"] == "complete"
    assert data["pending"] == len(data["hits"])  # every kernel of the run was cold
    report, hits = data["report"], data["hits"]
    assert set(hits) <= set(report)
    ways = set(report.values())
    assert ways <= {"helper", "thread"}, report  # a cold cache: nothing in memory or cached
    assert "helper" in ways and "thread" in ways, report
    for name, way in report.items():
        if name in hits:
            cache_hits, misses = hits[name]
            if way == "helper":
                assert (cache_hits, misses) == (1, 0), (name, hits[name])
            else:
                assert (cache_hits, misses) == (0, 1), (name, hits[name])
    assert len(data["helpers"]) == 1 and data["helpers"][0] is not None  # it ended
    sc = small_scenario(formation={"ranks": 5, "files": 5}, run={"steps": 20})
    here = Simulation(sc, pattern="e").run()
    np.testing.assert_array_equal(np.load(tmp_path / "p.npy"), here.positions)


FAKE = r"""
import json, os, subprocess, sys
import numpy as np
from colswarm import kernels
from colswarm.kernels import background

claimed = []

def fake_start(entries, folder):
    # a helper that claims every cold kernel at once and dies without a word
    for i, *_ in entries:
        open(os.path.join(folder, str(i)), "x").close()
        claimed.append(i)
    proc = subprocess.Popen([sys.executable, "-c", "pass"], stdout=subprocess.PIPE)
    background._helpers.append(proc)
    return proc

if sys.argv[1] == "fake":
    background._start_helper = fake_start
if sys.argv[1] == "notmp":  # a read-only /tmp: no claim folder
    def no_folder(*args, **kwargs):
        raise OSError("No usable temporary directory found")
    background.tempfile.mkdtemp = no_folder
x = np.arange(4.0)
p = np.arange(8.0).reshape(4, 2)
calls = [(kernels.target, (x, x + 1.0, 2.0, -0.5, p.copy())),
         (kernels.combine, (p, p, p, p, 100.0, p.copy())),
         (kernels.same_and_finite, (p, p))]
t = kernels.compile_in_background(calls)
kernels.wait_for_compilation()
ug = np.empty((4, 2))
kernels.target(x, x + 1.0, 2.0, -0.5, ug)
ready = [kernels.signature(args) in kernel.overloads for kernel, args in calls]
print(json.dumps({"claimed": claimed, "report": t.report, "ready": ready,
                  "ug": ug.tolist(), "helpers": len(background._helpers)}))
"""


@pytest.mark.skipif(_cores() < 2 or os.name != "posix", reason="the helper needs a second core")
@pytest.mark.subprocess
def test_thread_compiles_what_a_failed_helper_claimed(tmp_path):
    """A helper that claims kernels and ends without compiling them (killed,
    crashed): the thread sees it end and compiles them itself, so every kernel
    is ready when the run waits for it."""
    t0 = time.perf_counter()
    data = _fresh(FAKE, tmp_path, "fake")
    # it saw the helper end: no wait for HELPER_WAIT_S (60 s)
    assert time.perf_counter() - t0 < 30
    assert sorted(data["claimed"]) == [0, 1, 2]
    assert data["ready"] == [True, True, True]
    assert set(data["report"].values()) == {"thread"}, data["report"]
    assert data["ug"] == [[-0.5 * (2.0 * -1.0), -0.0]] * 4


@pytest.mark.skipif(_cores() < 2 or os.name != "posix", reason="the helper needs a second core")
@pytest.mark.subprocess
def test_no_temporary_folder_means_the_thread_alone(tmp_path):
    """No writable temporary folder for the claims (a read-only root file
    system): the run does not fail, the thread compiles everything."""
    data = _fresh(FAKE, tmp_path, "notmp")
    assert data["helpers"] == 0
    assert set(data["report"].values()) == {"thread"}, data["report"]
    assert data["ready"] == [True, True, True]


@pytest.mark.subprocess
def test_no_helper_when_turned_off_or_warm(tmp_path):
    """COLSWARM_COMPILE_PROCESS=0: the thread alone compiles a cold run; and a
    run whose kernels are in memory starts no helper at all."""
    from colswarm import kernels
    from colswarm.kernels import background
    from colswarm.simulate import Simulation
    from tests.helpers import small_scenario

    data = _fresh(FAKE, tmp_path, "real", COLSWARM_COMPILE_PROCESS="0")
    assert data["helpers"] == 0
    assert set(data["report"].values()) == {"thread"}, data["report"]
    assert data["ready"] == [True, True, True]
    sc = small_scenario(formation={"ranks": 3, "files": 3}, run={"steps": 2})
    Simulation(sc).run()  # every kernel of the run in memory now
    before = len(background._helpers)
    sim = Simulation(sc)
    kernels.wait_for_compilation()
    assert len(background._helpers) == before
    assert set(background._threads[-1].report.values()) == {"memory"}
    assert sim.controller.cold_kernels == 0
    assert sim.run().status == "complete"


def test_a_kernel_another_one_calls_stays_with_the_thread():
    """The helper's share leaves out a kernel that another kernel of the list
    calls (a scene of polygons in resolve mode: obstacles_shaped calls
    obstacles_shaped_rows), which the thread compiles with its caller; the
    list is sorted largest first and the helper's share smallest first."""
    from colswarm.config import load_scenario
    from colswarm.controller import Controller
    from colswarm.kernels import background
    from colswarm.kernels import shapes as kshapes

    assert kshapes.obstacles_shaped_rows.py_func in background._reachable(
        kshapes.obstacles_shaped)[1:]
    sc = load_scenario(ROOT / "scenarios" / "polygons.toml").with_overrides(
        {"run.contacts": "resolve"})
    ctrl = Controller(sc, sc.laws())
    todo = [(kernel, background.signature(args)) for kernel, args in ctrl.kernel_calls()]
    names = [k.py_func.__name__ for k, _ in todo]
    assert "obstacles_shaped" in names and "obstacles_shaped_rows" in names
    ordered, before, entries = background._plan(todo, dict.fromkeys(range(len(todo)), "cold"))
    assert set(before.values()) == {"cold"}
    sizes = [background._size(k) for k, _ in ordered]
    assert sizes == sorted(sizes, reverse=True)
    given = [name for _, _, name, _ in entries]
    assert "obstacles_shaped_rows" not in given and "obstacles_shaped" in given
    for kernel, _ in ordered:  # left out exactly when another kernel of the list calls it
        called = any(kernel.py_func in background._reachable(other)[1:]
                     for other, _ in ordered if other is not kernel)
        assert (kernel.py_func.__name__ not in given) == called, kernel.py_func.__name__
    assert [i for i, *_ in entries] == sorted((i for i, *_ in entries), reverse=True)
    for i, module, name, sig in entries:
        assert (ordered[i][0].py_func.__module__, ordered[i][0].py_func.__name__) == (module, name)
        assert ordered[i][1] == sig
    # nothing cold: nothing for the helper; the states follow their kernels
    assert background._plan(todo, dict.fromkeys(range(len(todo)), "cache"))[2] == []
    mixed = {i: "cold" if i % 2 else "cache" for i in range(len(todo))}
    ordered, before, entries = background._plan(todo, mixed)
    for new, (kernel, _) in enumerate(ordered):
        old = next(i for i, (k, _) in enumerate(todo) if k is kernel)
        assert before[new] == mixed[old]
    assert all(before[i] == "cold" for i, *_ in entries)


LAZY = r"""
import json, sys
import colswarm.kernels
light = "pymunk" not in sys.modules and "colswarm.simulate" not in sys.modules
import colswarm
print(json.dumps({"light": light, "simulate": colswarm.simulate.__name__,
                  "Simulation": colswarm.Simulation.__name__,
                  "all": sorted(colswarm.__all__), "home": sorted(colswarm._HOME)}))
"""


@pytest.mark.subprocess
def test_package_imports_its_names_on_first_use(tmp_path):
    """``import colswarm.kernels`` (what the helper imports) loads neither the
    simulator nor pymunk; every public name and every submodule is still
    there on first use."""
    data = _fresh(LAZY, tmp_path)
    assert data["light"]
    assert data["simulate"] == "colswarm.simulate" and data["Simulation"] == "Simulation"
    assert data["all"] == data["home"]


NOJIT = r"""
import json, threading
import numpy as np
from colswarm import kernels
errors = []
threading.excepthook = lambda args: errors.append(repr(args.exc_value))
x = np.arange(4.0)
p = np.zeros((4, 2))
t = kernels.compile_in_background([(kernels.target, (x, x, 2.0, -0.5, p)),
                                    (kernels.combine, (p, p, p, p, 1.0, p))])
kernels.wait_for_compilation()
ug = np.empty((4, 2))
kernels.target(x, x + 1.0, 2.0, -0.5, ug)
print(json.dumps({"errors": errors, "report": t.report, "ug": ug.tolist()}))
"""


@pytest.mark.subprocess
def test_numba_disabled_leaves_the_thread_quiet(tmp_path):
    """NUMBA_DISABLE_JIT=1 (debugging the kernels as Python): the compile thread
    has nothing to compile and must not die with a traceback."""
    data = _fresh(NOJIT, tmp_path, NUMBA_DISABLE_JIT="1")
    assert data["errors"] == []
    assert set(data["report"]) == {"colswarm.kernels.laws.target", "colswarm.kernels.laws.combine"}
    assert data["ug"] == [[1.0, -0.0]] * 4
