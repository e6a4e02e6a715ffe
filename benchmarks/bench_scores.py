"""Score and exact-search benchmark: what bnrl's cached batched scores and the exact DP cost, each against a peer.

- scoring 1,000 random 12-node directed graphs (5000 samples): ``BICScore.score_batch`` (Gram matrix, batched
  solves, cache; cold = fresh object, warm = second pass) versus a naive per-graph ``numpy.linalg.lstsq`` of
  every node on its parents over the raw samples;
- ``exact_search`` (nonequal BIC; equal-variance BIC up to d = 16) wall time at d = 8, 10, 12, 14, ... for
  as long as the previous size took under ``--max-seconds / 6``, against brute-force enumeration of every
  DAG, *extrapolated* as A003024(d) times the naive per-graph scoring time measured above (scaled by d/12);
- how many DAGs exist on 12 nodes (OEIS A003024, exact integer) and how many directed graphs (the paper's
  "2132" reads as 2^132 = 2^(d(d-1)), every zero-diagonal 0/1 matrix), versus the d 2^(d-1) local scores the
  DP evaluates.

Usage: ``python benchmarks/bench_scores.py [--graphs N] [--max-seconds S]``; writes
``benchmarks/results/scores.csv``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import load_benchmark, make_benchmark
from bnrl.graphs import shd
from bnrl.io import atomic_write_frame
from bnrl.scores.linear import BICScore
from bnrl.structure import MAX_EXACT_D_EQUAL, exact_search
from bnrl.structure.exact import count_dags as n_dags


def naive_score(x: np.ndarray, adj: np.ndarray) -> float:
    """Eq. 11 with RSS from a fresh lstsq of every node on its parents (plus intercept) over the raw samples."""
    m, d = x.shape
    ones = np.ones((m, 1))
    total = 0.0
    for v in range(d):
        z = np.hstack([x[:, np.flatnonzero(adj[:, v])], ones])
        resid = x[:, v] - z @ np.linalg.lstsq(z, x[:, v], rcond=None)[0]
        total += m * math.log(float(resid @ resid) / m)
    return total + adj.sum() * math.log(m)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graphs", type=int, default=1000)
    parser.add_argument(
        "--max-seconds", type=float, default=120.0, help="rough budget for the exact-search sizes"
    )
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    args = parser.parse_args()
    if args.quick:
        args.graphs, args.max_seconds = 20, 1.0
    rows = []

    # 1. cached batched scoring vs naive per-graph lstsq
    ds = load_benchmark("gaussian", 0)
    x = ds.data.to_numpy()
    d = x.shape[1]
    rng = np.random.default_rng(0)
    graphs = (rng.random((args.graphs, d, d)) < 0.3).astype(np.int8)
    graphs[:, np.arange(d), np.arange(d)] = 0
    t0 = time.perf_counter()
    score = BICScore(ds.data)
    ours = score.score_batch(graphs)
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    again = score.score_batch(graphs)
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    single = BICScore(ds.data)
    one_by_one = np.array([single.score(g) for g in graphs])
    loop = time.perf_counter() - t0
    t0 = time.perf_counter()
    peer = np.array([naive_score(x, g) for g in graphs])
    naive = time.perf_counter() - t0
    err = float(np.max(np.abs(ours - peer) / np.abs(peer)))
    assert err < 1e-8 and np.array_equal(ours, again) and np.allclose(ours, one_by_one, rtol=1e-12), err
    note = f"{args.graphs} graphs, max rel diff {err:.1e}, cache {score.cache_info()}"
    rows.append(("score_batch cold (new score + cache) vs naive lstsq", "s", cold, naive, note))
    rows.append(("score_batch warm (all cache hits) vs naive lstsq", "s", warm, naive, note))
    rows.append(("score() one graph at a time (new score + cache) vs naive lstsq", "s", loop, naive, note))
    naive_per_graph = naive / args.graphs

    # 2. exact search vs (extrapolated) enumeration of all DAGs
    budget_left = args.max_seconds
    for dd in range(8, 26, 2):
        data = make_benchmark(d=dd, n=5000, seed=0)
        last = 0.0
        for variance in ("nonequal", "equal"):
            if variance == "equal" and dd > min(16, MAX_EXACT_D_EQUAL):
                continue
            res = exact_search(BICScore(data.data, variance=variance))
            brute = n_dags(dd) * naive_per_graph * dd / d
            rows.append(
                (
                    f"exact_search d={dd} ({variance} BIC) vs enumerating {n_dags(dd):.3g} DAGs (extrapolated)",
                    "s",
                    res.seconds,
                    brute,
                    f"{res.n_local_scores} local scores, SHD to truth {shd(res.graph, data.dag)}",
                )
            )
            last = max(last, res.seconds)
            budget_left -= res.seconds
        if last > args.max_seconds / 6 or budget_left < 8 * last:
            break

    # 3. counts
    dags12, local12 = n_dags(12), 12 * 2**11
    rows.append(
        ("DAGs on 12 nodes (A003024) vs local scores of the DP", "count", local12, dags12, "exact ints")
    )
    rows.append(
        ("directed graphs on 12 nodes 2^132 (paper's '2132') vs local scores", "count", local12, 2**132, "")
    )

    frame = pd.DataFrame(rows, columns=["case", "unit", "bnrl", "peer", "note"])
    frame["ratio_bnrl_over_peer"] = [float(b) / float(p) for b, p in zip(frame.bnrl, frame.peer, strict=True)]
    frame = frame[["case", "unit", "bnrl", "peer", "ratio_bnrl_over_peer", "note"]]
    out = results_dir(args.quick) / "scores.csv"
    atomic_write_frame(frame, out, index=False)
    with pd.option_context("display.max_colwidth", 90, "display.width", 250):
        print(
            frame.to_string(
                index=False, formatters={c: "{:.4g}".format for c in ("bnrl", "peer", "ratio_bnrl_over_peer")}
            )
        )
    print(f"A003024(12) = {dags12}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
