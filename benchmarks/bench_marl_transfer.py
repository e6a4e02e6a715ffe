"""Spread transfer across team sizes over seeds: entity ATMA trained at N=3, run at N=4, 5, 6.

Beside it, in the same run: entity and agent-level ATMA trained at each N, and a random policy. Thin wrapper of
:func:`bnrl.experiments.marl_transfer.run_transfer` (one ``bnrl bench marl`` grid per seed under
``--out/seed<S>/``; finished runs are reused, unfinished ones resume). Prints the seed-mean table and writes
``transfer_seeds.csv`` (one row per N, column and seed); ``--ship`` also writes
``data/results/marl_transfer_spread.csv`` for notebook 06.

Usage: ``python benchmarks/bench_marl_transfer.py [--seeds 0 1] [--episodes 3000] [--sizes 4 5 6] [--jobs 2]
[--ship]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.experiments.marl_transfer import run_transfer, ship_transfer, summarize_transfer, wide_transfer
from bnrl.io import atomic_write_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 5, 6])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--out", type=Path, default=None, help="study folder (default results/marl_transfer_spread)")
    parser.add_argument("--ship", action="store_true", help="also write data/results/marl_transfer_spread.csv")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_entities.py)")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "marl_transfer_spread"
    if args.quick:
        args.seeds, args.episodes, args.sizes, args.jobs = [0], 2, [4], 1
    long = run_transfer(args.out, args.seeds, args.episodes, args.sizes, jobs=args.jobs, num_envs=args.num_envs,
                        progress=not args.quick)
    atomic_write_frame(long, args.out / "transfer_seeds.csv", index=False)
    print(wide_transfer(long).to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    summary = summarize_transfer(long)
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if args.ship and not args.quick:
        print("wrote", ship_transfer(args.out, args.seeds, command_line(__file__, parser, args)))


if __name__ == "__main__":
    main()
