"""Calibration of linear-Gaussian what-if intervals (continuous data), true DAG and learnt DAG.

On random linear-Gaussian SEMs (``bnrl.data.synthetic.make_benchmark``: d = 8, edge probability 0.4, unit
Gaussian noise) with n = 100, 1,000 and 10,000 rows, ``LinearGaussianPosterior`` (default prior) is fitted on
the TRUE DAG and on the DAG that ``bnrl.structure.learn`` finds from the same rows (``--method``, default
``obs``: the order search under eq. 11, which takes about a second here). Each (seed, n) asks ``--queries``
random queries, half ``E[X_j | do, evidence]`` and half ``P(X_j > t | do, evidence)``
(``bnrl.experiments.whatif.random_query``), the same for both DAGs, and scores them against the TRUE
network's exact answers:

* coverage and width of the 90% credible interval (``--draws`` posterior draws);
* peers in the same run: a bootstrap-refit percentile interval (``--boot`` refits on resampled rows, same
  DAG; ``width_ratio`` = Bayes / bootstrap width) and the plug-in error of the posterior-mean network
  (``err_ratio`` = error of the posterior mean answer / plug-in error);
* on the learnt DAG, a bagged interval (``--bags`` structure bootstraps: the DAG relearnt on resampled rows,
  posterior draws pooled over bags), which carries the structure's uncertainty as well.

Resumable: each finished (seed, n, dag) cell is kept under ``--out`` (``bnrl.experiments.run_grid``); the
summary is written atomically to ``benchmarks/results/continuous_whatif.csv`` (``--quick``: a tiny run for the
smoke test, into ``--out``).

Usage: ``python benchmarks/bench_continuous_whatif.py [--seeds 10] [--queries 24] [--jobs 2] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # tiny batched linear algebra: one thread per worker is fastest

import pandas as pd  # noqa: E402
from _results import results_dir  # noqa: E402  (benchmarks/_results.py: quick runs write under results/quick)

from bnrl.experiments import grid, run_grid  # noqa: E402
from bnrl.experiments.whatif import summarize_cells, whatif_cell  # noqa: E402
from bnrl.io import atomic_write_frame  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="random SEMs per n")
    parser.add_argument("--queries", type=int, default=24, help="random queries per (seed, n)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--d", type=int, default=8)
    parser.add_argument("--edge-prob", type=float, default=0.4)
    parser.add_argument("--method", default="obs", help="structure learner for the learnt DAG")
    parser.add_argument("--draws", type=int, default=1000, help="posterior draws per query")
    parser.add_argument("--boot", type=int, default=200, help="bootstrap refits (the peer interval)")
    parser.add_argument("--bags", type=int, default=10, help="structure bootstraps of the learnt DAG (0: none)")
    parser.add_argument("--level", type=float, default=0.9)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="grid folder (default results/continuous_whatif)")
    parser.add_argument("--quick", action="store_true", help="a tiny run (d=4, n=50/200, one seed) for the smoke test")
    args = parser.parse_args()
    csv = (args.out or results_dir(args.quick)) / "continuous_whatif.csv"  # the summary goes beside a given --out
    args.out = args.out or results_dir(args.quick) / "continuous_whatif"
    if args.quick:
        args.seeds, args.queries, args.sizes, args.d, args.draws, args.boot, args.bags = 1, 6, [50, 200], 4, 100, 20, 2
    cells = [{**c, "d": args.d, "edge_prob": args.edge_prob, "method": args.method, "queries": args.queries,
              "draws": args.draws, "boot": args.boot, "bags": args.bags, "level": args.level}
             for c in grid(seed=range(args.seeds), n=args.sizes, dag=["true", "learnt"])]
    raw = run_grid(whatif_cell, cells, args.out, jobs=args.jobs)
    summary = summarize_cells(raw)
    summary.insert(0, "method", args.method)
    atomic_write_frame(summary, csv, index=False)
    with pd.option_context("display.width", 200):
        print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {csv}")


if __name__ == "__main__":
    main()
