"""The scenario scripts (scenarios/*.py) run reduced (--small), write their
figure, and use only colswarm's public API."""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

import colswarm
from tests.helpers import ROOT

SCRIPTS = sorted((ROOT / "scenarios").glob("*.py"))


def test_there_are_at_least_three_scripts():
    assert len(SCRIPTS) >= 3


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_script_uses_only_the_public_api(script):
    tree = ast.parse(script.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("colswarm"):
            assert node.module == "colswarm", f"{script.name} imports {node.module}"
            for alias in node.names:
                assert alias.name in colswarm.__all__, f"{script.name}: {alias.name}"
        if isinstance(node, ast.Import):
            assert not any(a.name.startswith("colswarm.") for a in node.names), script.name


@pytest.mark.parametrize("script,expect", [
    ("switch_pattern", "switched at step "),
    ("raise_ko", "changes [{'step': "),
    ("ko_study", "(e) ko 6000: largest formation error"),
])
@pytest.mark.subprocess
def test_script_runs_reduced(tmp_path, script, expect):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(ROOT / "scenarios" / f"{script}.py"), "--small",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300,
                          env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    assert expect in proc.stdout
    png = tmp_path / f"{script}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    if script == "switch_pattern":  # it did switch, at a step of the run
        k = int(proc.stdout.split("switched at step ")[1].split(";")[0])
        assert 0 < k < 250
