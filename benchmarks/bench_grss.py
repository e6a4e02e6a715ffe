"""Sec 3.1's claim about GRSS (eq. 11 footnote): more robust than plain BIC with few samples, outliers, or
missing values. Both scores feed the same exact search (so search error plays no part); SHD of the
score-optimal DAG to the truth, over seeds, per condition.

Conditions on the Sec 4.2 benchmark (d=12, Gaussian and non-Gaussian noise):
- ``clean``: n=5000; ``few``: the first n=100 rows; ``outliers``: 5% of the rows get one cell replaced by
  +-10 sd; ``missing``: 10% of the cells removed, then filled with the column mean (bnrl's ``impute``;
  neither score can use missing cells directly).

Usage: ``python benchmarks/bench_grss.py [--seeds 0 1 2 3 4]``; writes ``benchmarks/results/grss.csv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import load_benchmark, validate_frame
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.scores.linear import BICScore, GRSSScore
from bnrl.structure import exact_search


def corrupt(X: pd.DataFrame, condition: str, rng: np.random.Generator) -> pd.DataFrame:
    if condition == "clean":
        return X
    if condition == "few":
        return X.iloc[:100]
    if condition == "outliers":
        Y = X.copy()
        rows = rng.choice(len(Y), size=len(Y) // 20, replace=False)
        cols = rng.integers(0, Y.shape[1], size=len(rows))
        sd = Y.std().to_numpy()
        for r, c in zip(rows, cols, strict=True):
            Y.iat[r, c] = rng.choice([-10, 10]) * sd[c]
        return Y
    if condition == "missing":
        Y = X.mask(rng.random(X.shape) < 0.10)
        return validate_frame(Y, on_invalid="impute")
    raise ValueError(condition)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, default=None, help="results csv (default results/grss.csv)")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "grss.csv"
    noises, conditions, columns = ("gaussian", "nongaussian"), ("clean", "few", "outliers", "missing"), None
    if args.quick:  # one noise, two conditions, the first 6 variables
        args.seeds, noises, conditions, columns = [0], ("gaussian",), ("clean", "missing"), 6
    rows = []
    for noise in noises:
        for seed in args.seeds:
            ds = load_benchmark(noise, seed)
            data, dag = ds.data.iloc[:, :columns], ds.dag.subgraph(list(ds.data.columns[:columns]))
            for condition in conditions:
                X = corrupt(data, condition, np.random.default_rng(seed))
                for name, score in (("BIC", BICScore(X)), ("GRSS", GRSSScore(X, n_folds=5, seed=seed))):
                    m = structure_metrics(exact_search(score).graph, dag)
                    rows.append({"noise": noise, "seed": seed, "condition": condition, "score": name,
                                 "shd": m["shd"], "tpr": m["tpr"], "fdr": m["fdr"]})
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    table = frame.pivot_table(index=["noise", "condition"], columns="score", values="shd", aggfunc="mean")
    table["GRSS - BIC"] = table["GRSS"] - table["BIC"]
    print("mean SHD of the score-optimal DAG (lower is better)")
    print(table.round(2).to_string())


if __name__ == "__main__":
    main()
