"""RLSS / RLSS_P benchmark (Sec. 4.2): score gap to the exact optimum, SHD/TPR/FDR, seconds, iterations.

For each seed and each dataset -- ``gaussian`` with the equal-variance BIC (``score="bic_equal"``) and
``nongaussian`` with the nonequal BIC (``score="bic"``), the shipped ``d=12, n=5000`` benchmarks -- one
:class:`~bnrl.structure.rlss.RLSS_P` fit with the default config is made. Its ``search_graph_`` IS the RLSS
result (same seed and config, so the same search, deterministically) and its ``graph_`` the RLSS_P result;
both rows are reported. The optimum is ``exact_search`` under the same score.

Usage: ``python benchmarks/bench_rlss.py [--seeds 0 1 2 3 4] [--iterations N] [--noise gaussian nongaussian]``;
writes ``benchmarks/results/rlss.csv`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from bnrl.data import load_benchmark
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.scores import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.rlss import RLSS_P, RLSSConfig

DATASETS = {"gaussian": ("bic_equal", "equal"), "nongaussian": ("bic", "nonequal")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--iterations", type=int, default=RLSSConfig().n_iterations)
    parser.add_argument("--noise", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "rlss.csv")
    args = parser.parse_args()

    rows = []
    for noise in args.noise:
        score_name, variance = DATASETS[noise]
        for seed in args.seeds:
            ds = load_benchmark(noise, seed)
            score = BICScore(ds.data, variance=variance)
            opt = exact_search(score)
            t0 = time.perf_counter()
            est = RLSS_P(score=score_name, n_iterations=args.iterations, progress=False).fit(ds.data)
            total = time.perf_counter() - t0
            for method, graph, value in (
                ("RLSS", est.search_graph_, est.search_score_),
                ("RLSS_P", est.graph_, est.score_),
            ):
                m = structure_metrics(graph, ds.dag)
                rows.append(
                    {
                        "method": method, "noise": noise, "score": score_name, "seed": seed,
                        "score_value": value, "optimum": opt.score, "gap": value - opt.score,
                        "reached_optimum": bool(value - opt.score <= 1e-6 * max(1.0, abs(opt.score))),
                        "shd": m["shd"], "tpr": m["tpr"], "fdr": m["fdr"],
                        "optimum_shd": structure_metrics(opt.graph, ds.dag)["shd"],
                        "seconds": est.seconds_ if method == "RLSS" else total,
                        "iterations": est.n_iter_,
                    }
                )
                print({k: rows[-1][k] for k in ("method", "noise", "seed", "gap", "shd", "seconds", "iterations")},
                      flush=True)
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    print(frame.groupby(["method", "noise"])[["gap", "shd", "tpr", "fdr", "seconds"]].mean().to_string())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
