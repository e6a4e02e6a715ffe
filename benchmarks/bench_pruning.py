"""RLSS_P's greedy step after the 0.3 cut (Sec 4.2 / 3.2), three readings on the same searches.

For every (noise, seed, score) of the Sec 4.2 benchmark, one RLSS search (``--iterations``; reused from
``--searches`` when ``bnrl bench structure`` already saved it there, else run and saved) is pruned three
ways: ``remove`` (the paper verbatim: greedy edge removal after the cut), ``remove_restore`` (removal, or
putting back a search edge the cut removed; bnrl's default under ``bic_equal``), ``hill_climb`` (add / remove /
reverse any arc) and, for eq. 11 (``bic``) only, ``order`` (order-based local search from the search DAG's
topological order; bnrl's default there). The peers, in the same run and under the same score: the same hill
climbing started from the EMPTY graph, and (eq. 11) the same order search started from a RANDOM order, which
say how much the RL search's starting point is worth. Reports the gap to the exact optimum and SHD.

Usage: ``python benchmarks/bench_pruning.py [--iterations 10000] [--searches DIR] [--seeds 0 1 2 3 4]``;
writes ``benchmarks/results/pruning.csv``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.experiments.structure import PAPER_SETTING, benchmark_data
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.scores.linear import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.ordering import order_search
from bnrl.structure.pruning import PRUNE_MOVES, hill_climb
from bnrl.structure.rlss import RLSS_P

HERE = Path(__file__).parent
VARIANCE = {"bic": "nonequal", "bic_equal": "equal"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10000)
    parser.add_argument("--searches", type=Path, default=HERE / "results" / "structure10k" / "searches")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--noises", nargs="+", default=["gaussian", "nongaussian"])
    parser.add_argument("--scores", nargs="+", default=["bic", "bic_equal"])
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    args = parser.parse_args()
    if args.quick:
        args.iterations, args.seeds, args.noises, args.scores = 20, [0], ["gaussian"], ["bic"]
    tag = "_".join(str(v) for v in PAPER_SETTING.values())
    rows = []
    for noise in args.noises:
        for seed in args.seeds:
            ds = benchmark_data(noise, seed)
            for score_name in args.scores:
                score = BICScore(ds.data, variance=VARIANCE[score_name])
                optimum = exact_search(score)
                ckpt = args.searches / f"{noise}_{seed}_{score_name}_{args.iterations}_{tag}.pt"
                ckpt.parent.mkdir(parents=True, exist_ok=True)
                graphs, seconds = {}, {}
                for moves in PRUNE_MOVES:
                    if moves == "order" and score_name == "bic_equal":
                        continue  # the equal-variance BIC is not a sum over nodes
                    est = RLSS_P(score=score_name, n_iterations=args.iterations, seed=seed, prune_moves=moves,
                                 progress=False).fit(ds.data, checkpoint=ckpt)
                    graphs[moves], seconds[moves] = est.graph_, est.post_seconds_
                    graphs["search"], seconds["search"] = est.search_graph_, est.seconds_
                empty = nx.DiGraph()
                empty.add_nodes_from(ds.data.columns)
                t0 = time.perf_counter()
                graphs["hill_climb_from_empty"] = hill_climb(empty, score)
                seconds["hill_climb_from_empty"] = time.perf_counter() - t0
                if score_name == "bic":
                    t0 = time.perf_counter()
                    start = list(np.random.default_rng(seed).permutation(ds.data.columns))
                    graphs["order_from_random"] = order_search(start, score, seed=seed)
                    seconds["order_from_random"] = time.perf_counter() - t0
                for step, g in graphs.items():
                    rows.append({"noise": noise, "seed": seed, "score": score_name, "step": step,
                                 "gap": score.score(g) - optimum.score,
                                 "shd": structure_metrics(g, ds.dag)["shd"],
                                 "optimum_shd": structure_metrics(optimum.graph, ds.dag)["shd"],
                                 "edges": g.number_of_edges(), "seconds": seconds[step]})
                print(f"{noise} seed {seed} {score_name}: " + ", ".join(
                    f"{r['step']} gap {r['gap']:.1f} SHD {r['shd']}" for r in rows[-len(graphs):]), flush=True)
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, results_dir(args.quick) / "pruning.csv", index=False)
    frame["at_optimum"] = frame["gap"].abs() < 1e-6
    table = frame.groupby(["score", "noise", "step"]).agg(
        median_gap=("gap", "median"), max_gap=("gap", "max"), at_optimum=("at_optimum", "sum"),
        median_shd=("shd", "median"), max_shd=("shd", "max"), seconds=("seconds", "median"))
    print(table.round(2).to_string())


if __name__ == "__main__":
    main()
