"""Nonlinear structure benchmark: the additive spline score beside the nonlinear peers.

Data: :func:`bnrl.data.nonlinear.make_nonlinear` (ER-1 DAGs, ``n`` samples) with CAM's additive GP and
GraN-DAG's random-MLP mechanisms, at d = 10 and 20. Methods: :data:`bnrl.experiments.nonlinear.NONLINEAR_METHODS`
-- bnrl's order search / exact DP / RLSS_P under the additive score (BIC penalty, or the held-out multiplier
of :mod:`bnrl.structure.sparsity`), the linear eq. 11 order search, and the peers DAGMA-MLP (a tenth of its default
iterations, see ``DAGMA_BENCH_ITERS``), linear NOTEARS, PC with the KCI test on 300 sampled rows, and
DirectLiNGAM. The exact DP runs at d <= 12 only, PC-KCI at d <= 10; DAGMA-MLP and RLSS_P (20-s budget) on ``--slow-seeds`` at
d <= ``--slow-max-d`` only. Every row carries the empty graph's SHD and the ratio of the
method's mean SHD to the best peer's from the same run.

Resumable (:func:`bnrl.experiments.grid.run_grid`): cells go to ``--out/cells``; the summary is written
atomically to ``--out/summary.csv`` and ``benchmarks/results/nonlinear.csv`` (``results/quick/`` for ``--quick``).

Usage: ``python benchmarks/bench_nonlinear.py [--d 10 20] [--mechanisms gp mlp] [--seeds 0 1] [--n 1000]
[--methods ...] [--jobs 2] [--quick]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _results import command_line, results_dir  # benchmarks/_results.py

from bnrl.experiments.grid import run_grid
from bnrl.experiments.nonlinear import NONLINEAR_METHODS, SLOW_METHODS, nonlinear_cell, summarise_nonlinear
from bnrl.io import atomic_write_frame

_EXACT_MAX_D = 12
_KCI_MAX_D = 10  # KCI costs O(rows^3) per test and d = 20 needs many more tests than d = 10


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--mechanisms", nargs="+", default=["gp", "mlp"], choices=["gp", "gp_joint", "mlp"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--methods", nargs="+", default=list(NONLINEAR_METHODS), choices=list(NONLINEAR_METHODS))
    parser.add_argument("--slow-seeds", type=int, nargs="+", default=[0], help="seeds of dagma_mlp, additive_rlss_p")
    parser.add_argument("--slow-max-d", type=int, default=10, help="largest d of dagma_mlp and additive_rlss_p")
    parser.add_argument("--ship", action="store_true", help="also write data/results/nonlinear_summary.csv")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="grid folder (default results/nonlinear_grid)")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test")
    args = parser.parse_args()
    if args.quick:
        args.d, args.mechanisms, args.seeds, args.n, args.jobs = [4], ["gp"], [0], 200, 1
        args.methods = ["additive_obs", "eq11_obs"]
    out = args.out or results_dir(args.quick) / "nonlinear_grid"
    cells = [{"method": m, "d": d, "mechanism": mech, "n": args.n, "seed": s}
             for d in args.d for mech in args.mechanisms for s in args.seeds for m in args.methods
             if not (m == "additive_exact" and d > _EXACT_MAX_D) and not (m == "pc_kci" and d > _KCI_MAX_D)
             and not (m in SLOW_METHODS and (s not in args.slow_seeds or d > args.slow_max_d))]
    results = run_grid(nonlinear_cell, cells, out, jobs=args.jobs, progress=not args.quick)
    summary = summarise_nonlinear(results)
    atomic_write_frame(summary, out / "summary.csv", index=False)
    if args.out is None:
        atomic_write_frame(summary, results_dir(args.quick) / "nonlinear.csv", index=False)
    if args.ship and not args.quick:
        from bnrl.experiments.shipped import write_shipped

        write_shipped(summary, "nonlinear_summary", command_line(__file__, parser, args))
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.2f}"))


if __name__ == "__main__":
    main()
