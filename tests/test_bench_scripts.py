"""Every bench script parses its flags: ``--help`` exits 0, and the flags ``make bench`` passes exist in it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.name for p in (ROOT / "bench").glob("*.py"))


def _make_bench_calls() -> list[tuple[str, list[str]]]:
    """(script, flags) of each bench script the Makefile's ``bench`` recipe runs."""
    text = (ROOT / "Makefile").read_text()
    recipe = text.split("\nbench:", 1)[1].split("\n\n", 1)[0]
    return [(m.group(1), m.group(2).split()) for m in re.finditer(r"bench/(\w+\.py)([^\n|;&]*)", recipe)]


def test_bench_has_scripts():
    assert {"planner.py", "sim.py", "trainer_env.py", "execute_plans.py"} <= set(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_runs(script):
    r = subprocess.run([sys.executable, str(ROOT / "bench" / script), "--help"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "usage:" in r.stdout


@pytest.mark.parametrize(("script", "flags"), _make_bench_calls())
def test_make_bench_flags_exist(script, flags):
    r = subprocess.run([sys.executable, str(ROOT / "bench" / script), "--help"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    for f in flags:
        if f.startswith("--"):
            assert f in r.stdout, f"make bench passes {f} to bench/{script}, which has no such flag"


def test_make_bench_runs_every_script():
    called = {s for s, _ in _make_bench_calls()}
    assert {"planner.py", "sim.py", "trainer_env.py"} <= called
