"""RLSS / RLSS_P benchmark (Sec. 4.2): score gap to the exact optimum, SHD/TPR/FDR, seconds, iterations.

For each seed and each dataset -- ``gaussian`` with the equal-variance BIC (``score="bic_equal"``) and
``nongaussian`` with the nonequal BIC (``score="bic"``), the shipped ``d=12, n=5000`` benchmarks -- one
:class:`~bnrl.structure.rlss.RLSS_P` fit with the default config is made. Its ``search_graph_`` IS the RLSS
result (same seed and config, so the same search, deterministically) and its ``graph_`` the RLSS_P result;
both rows are reported. The optimum is ``exact_search`` under the same score.

Peer (``--peer-iterations N``, default 100; 0 skips it): gCastle's ``RL`` (RL-BIC, the code base the paper
used; a benchmark-only dependency, ``pip install -e .[bench]``) and RLSS run the same number of iterations
on gaussian seed 0 in the same process: seconds per iteration and SHD, as a ratio.

Usage: ``python benchmarks/bench_rlss.py [--seeds 0 1 2 3 4] [--iterations N] [--noise gaussian nongaussian]``;
writes ``benchmarks/results/rlss.csv`` and ``rlss_peer.csv`` (``--out`` to change).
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


def gcastle_peer(iterations: int, noise: str = "gaussian", seed: int = 0) -> pd.DataFrame:
    """gCastle's RL (BIC, linear regression, its defaults otherwise) vs RLSS for the same iteration count."""
    import contextlib
    import io

    from castle.algorithms import RL

    ds = load_benchmark(noise, seed)
    rows = []
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(io.StringIO()):  # its tqdm bar
        peer = RL(nb_epoch=iterations, score_type="BIC", reg_type="LR", device_type="cpu", seed=seed)
        peer.learn(ds.data.to_numpy())
    peer_s = time.perf_counter() - t0
    import numpy as np

    peer_graph = pd.DataFrame(np.asarray(peer.causal_matrix), index=ds.data.columns, columns=ds.data.columns)
    ours = RLSS_P(score="bic", n_iterations=iterations, seed=seed, progress=False).fit(ds.data)
    for name, seconds, graph in (("gcastle RL", peer_s, peer_graph), ("bnrl RLSS", ours.seconds_, ours.search_graph_)):
        rows.append({"method": name, "iterations": iterations, "seconds": seconds,
                     "seconds_per_iteration": seconds / iterations, "shd": structure_metrics(graph, ds.dag)["shd"]})
    frame = pd.DataFrame(rows)
    frame["time_ratio_vs_rlss"] = frame.seconds_per_iteration / frame.seconds_per_iteration.iloc[1]
    return frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--iterations", type=int, default=RLSSConfig().n_iterations)
    parser.add_argument("--noise", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    parser.add_argument("--peer-iterations", type=int, default=100)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "rlss.csv")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    args = parser.parse_args()
    if args.quick:
        args.seeds, args.iterations, args.noise, args.peer_iterations = [0], 20, ["nongaussian"], 0

    rows = []
    for noise in args.noise:
        score_name, variance = DATASETS[noise]
        for seed in args.seeds:
            ds = load_benchmark(noise, seed)
            score = BICScore(ds.data, variance=variance)
            opt = exact_search(score)
            t0 = time.perf_counter()
            est = RLSS_P(score=score_name, n_iterations=args.iterations, seed=seed, progress=False).fit(ds.data)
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
    if args.peer_iterations:
        peer = gcastle_peer(args.peer_iterations)
        atomic_write_frame(peer, args.out.with_name("rlss_peer.csv"), index=False)
        print(peer.to_string(index=False))
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    print(frame.groupby(["method", "noise"])[["gap", "shd", "tpr", "fdr", "seconds"]].mean().to_string())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
