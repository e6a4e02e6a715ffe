"""Every benchmark runs end to end at a tiny size (``--quick``), in a subprocess, as CleanRL tests its scripts.

The grids have one front end, ``bnrl bench X`` (their logic and published defaults in ``bnrl.experiments``);
each runs in a temporary folder, where a quick run must write under ``benchmarks/results/quick/`` only. The
micro-benchmarks without a command (``benchmarks/bench_*.py``) run from a copy of ``benchmarks/`` in a temporary
folder, so their results land there and ``benchmarks/results`` is never touched; inside the copy, a quick run
must write under ``results/quick/`` only."""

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


def _bayesrl_figures(folder: Path) -> None:
    import pandas as pd

    result = pd.read_csv(folder / "bayesrl_quick.csv")
    assert {"riverswim_psrl_regret", "psrl_time_over_numpy_loop", "riverswim_qlearning_over_psrl"} <= set(result["figure"])
    figures = result.set_index("figure")["value"]  # the NUTS fits' ArviZ diagnostics are measured, not left blank
    assert figures["riverswim_hier_first_fit_max_r_hat"] >= 1.0 and figures["riverswim_hier_refit_max_r_hat"] >= 1.0
    assert 0 < figures["riverswim_hier_nuts_share_of_time"] < 1


# the grid front ends, the files each quick run must write (under benchmarks/results/quick/) and a check of them
GRIDS = {
    "marl": (["marl_grid/summary.csv", "marl_grid/claims.csv", "marl_grid/returns_spread.png"], None),
    "marl_transfer": (["marl_transfer_spread/transfer_seeds.csv", "marl_transfer_spread/seed0/transfer.csv"], None),
    "control": (["control/results.csv", "control/summary.csv"], None),
    "beliefs": (["beliefs/summary.csv", "beliefs/gaps.csv", "beliefs/beliefs.csv", "beliefs/beliefs_scripted.csv"],
                None),
    "bayesrl": (["bayesrl_quick.csv", "bayesrl_qlearning_grid.csv", "bayesrl_deepsea.csv"], _bayesrl_figures),
}


@pytest.mark.parametrize("name", list(GRIDS))
def test_bench_command_runs_quick(name, tmp_path):
    files, check = GRIDS[name]
    env = {**os.environ, "BNRL_QUICK": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "bnrl.cli", "bench", name, "--quick"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"bnrl bench {name} --quick failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    quick = tmp_path / "benchmarks" / "results" / "quick"
    missing = [f for f in files if not (quick / f).is_file()]
    assert not missing, f"bnrl bench {name} --quick did not write {missing}"
    stray = [p for p in tmp_path.rglob("*") if p.is_file() and quick not in p.parents]
    assert not stray, f"bnrl bench {name} --quick wrote outside benchmarks/results/quick: {stray}"
    if check is not None:
        check(quick)


def test_no_script_duplicates_a_bench_command():
    """A grid has one front end: no ``benchmarks/bench_X.py`` beside ``bnrl bench X``."""
    from typer.main import get_command

    from bnrl.cli import app

    commands = set(get_command(app).commands["bench"].commands)
    assert {"marl", "marl_transfer", "control", "beliefs", "bayesrl"} <= commands
    twins = sorted(c for c in commands if (BENCHMARKS / f"bench_{c}.py").exists())
    assert not twins, f"these grids have a script beside their `bnrl bench` command: {twins}"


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
