"""One cell of the structure-learning benchmark (paper Sec 4.2, Figs 9-10): learn, then measure.

``structure_cell({"method", "noise", "seed", "d", "n", "edge_prob"})`` draws (or loads) the linear-SEM
benchmark, runs the method, and returns SHD (strict and lenient about CPDAG edges), TPR, FDR, the number
of predicted edges, wall time, and for DAG outputs the BIC (per-node form, eq. 11) gap to the exact
optimum. The shipped datasets are used for the paper's setting (d=12, n=5000, p=0.5, seeds 0-4).
"""

from __future__ import annotations

import time

from bnrl.data import BENCHMARK_SEEDS, load_benchmark, make_benchmark
from bnrl.graphs import is_dag, structure_metrics
from bnrl.scores import BICScore
from bnrl.structure import exact_search, learn_baseline

PAPER_SETTING = {"d": 12, "n": 5000, "edge_prob": 0.5}


def benchmark_data(noise: str, seed: int, d: int = 12, n: int = 5000, edge_prob: float = 0.5):
    """The shipped dataset for the paper's setting, else a freshly generated one (same generator)."""
    if (d, n, edge_prob) == tuple(PAPER_SETTING.values()) and seed in BENCHMARK_SEEDS:
        return load_benchmark(noise, seed)
    return make_benchmark(d=d, n=n, edge_prob=edge_prob, noise=noise, seed=seed)


def structure_cell(cell: dict) -> dict:
    """Run ``cell["method"]`` on one benchmark dataset and measure it against the truth and the optimum."""
    setting = {k: cell.get(k, v) for k, v in PAPER_SETTING.items()}
    ds = benchmark_data(cell["noise"], int(cell["seed"]), **setting)
    params = dict(cell.get("params") or {})
    start = time.perf_counter()
    result = learn_baseline(cell["method"], ds.data, seed=int(cell["seed"]), **params)
    seconds = time.perf_counter() - start
    strict = structure_metrics(result.graph, ds.dag, undirected="strict")
    lenient = structure_metrics(result.graph, ds.dag, undirected="lenient")
    out = {"shd": strict["shd"], "shd_lenient": lenient["shd"], "tpr": strict["tpr"], "fdr": strict["fdr"],
           "tpr_lenient": lenient["tpr"], "fdr_lenient": lenient["fdr"], "nnz": strict["nnz"],
           "seconds": seconds, "is_cpdag": bool(result.is_cpdag)}
    score = BICScore(ds.data)
    optimum = exact_search(score).score
    out["bic_optimum"] = optimum
    out["bic"] = score.score(result.graph) if is_dag(result.graph) else float("nan")
    out["bic_gap"] = out["bic"] - optimum
    return out
