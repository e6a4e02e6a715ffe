"""Every benchmark script runs end to end at a tiny size (``--quick``), in a subprocess, as CleanRL tests its
scripts. The scripts run from a copy of ``benchmarks/`` in a temporary folder, so their results land there and
``benchmarks/results`` is never touched; inside the copy, a quick run must write under ``results/quick/`` only."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.name for p in BENCHMARKS.glob("bench_*.py"))


def test_every_benchmark_has_a_quick_mode():
    assert SCRIPTS, "no benchmarks/bench_*.py found"
    missing = [name for name in SCRIPTS if '"--quick"' not in (BENCHMARKS / name).read_text()]
    assert not missing, f"these benchmarks have no --quick smoke mode, so nothing tests them: {missing}"


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_runs_quick(script, tmp_path):
    copy = tmp_path / "benchmarks"
    shutil.copytree(BENCHMARKS, copy, ignore=shutil.ignore_patterns("results", "__pycache__"))
    env = {**os.environ, "BNRL_QUICK": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(copy / script), "--quick"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{script} --quick failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    written = [p for p in tmp_path.rglob("*") if p.is_file() and p.suffix in (".csv", ".json", ".parquet")]
    assert written, f"{script} --quick wrote no results (csv/json/parquet) under its folder"
    assert str(BENCHMARKS) not in proc.stdout, f"{script} --quick wrote outside its copy:\n{proc.stdout[-2000:]}"
    results = copy / "results"
    stray = [p for p in written if results in p.parents and results / "quick" not in p.parents]
    assert not stray, f"{script} --quick wrote beside a real run's results (use _results.results_dir): {stray}"


def test_results_helpers_doctests():
    """benchmarks/_results.py (where results go; the command recorded beside a shipped file) runs its examples."""
    import doctest
    import importlib.util

    # its own module name: a bench imported in-process by another test leaves the real ``_results`` in
    # sys.modules, and doctest then finds no examples in this copy
    spec = importlib.util.spec_from_file_location("_results_doctested", BENCHMARKS / "_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.results_dir(True) == module.results_dir(False) / "quick"
    failed, attempted = doctest.testmod(module)
    assert attempted and not failed
