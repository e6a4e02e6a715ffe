"""benchmarks/bench_update.py at its smoke size: every algo's row, FLOPs and GEMM floor that make sense, written
atomically under results/quick (run from a copy of benchmarks/, so the repository's results stay untouched)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_bench_update_quick(tmp_path):
    copy = tmp_path / "benchmarks"
    shutil.copytree(BENCHMARKS, copy, ignore=shutil.ignore_patterns("results", "__pycache__"))
    proc = subprocess.run([sys.executable, str(copy / "bench_update.py"), "--quick", "--algos", "atma", "maddpg_sched"],
                          cwd=tmp_path, env={**os.environ, "BNRL_QUICK": "1"}, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    frame = pd.read_csv(copy / "results" / "quick" / "update.csv")
    assert list(frame["algo"]) == ["atma", "maddpg_sched"]
    assert list(frame["batch_size"]) == [256, 256]  # the batch each schedule draws by default
    for col in ("ms_wall", "ms_cpu", "gflop", "gemm_gflops_768x64x64", "gemm_gflops_1024cubed", "gemm_floor_ms"):
        assert np.isfinite(frame[col]).all() and (frame[col] > 0).all(), col
    atma = frame.iloc[0]
    assert 0.2 < atma["gflop"] < 0.5  # ATMA's update at batch 256: about a third of a GFLOP of products
    np.testing.assert_allclose(frame["gemm_floor_ms"], frame["gflop"] / frame["gemm_gflops_768x64x64"] * 1e3)
    np.testing.assert_allclose(frame["ratio_cpu_vs_floor"], frame["ms_cpu"] / frame["gemm_floor_ms"])
    assert atma["ratio_vs_atma"] == 1.0
    assert frame["command"].str.contains("--quick").all()
