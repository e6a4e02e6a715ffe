"""The beliefs benchmark: ATMA fed the network's posterior of per-episode hidden factors.

Each episode every agent's mirror-fault probability is drawn anew from a prior (bnrl.envs.hidden.PRIORS).
Variants, same training episodes and seeds: ``beliefs`` (ATMA with the summary of the exact posterior,
bnrl.envs.beliefs.SUMMARY, appended to each observation), ``none`` (ATMA without), ``oracle`` (ATMA given the true factors),
``maddpg_beliefs`` and ``thompson_commands`` (the control loop's Thompson command correction on a plain
ATMA). The headline is a ratio against the peers of the same run: the share of the ``none``-to-``oracle``
gap that ``beliefs`` closes, per prior (target: at least 1/2, with a gap of at least 1 per agent).
Resumable (bnrl.experiments.run_grid); writes ``OUT/summary.csv``, ``gaps.csv``, ``curves.csv`` and the
per-prior table to ``benchmarks/results/beliefs.csv`` (``results/quick/`` with ``--quick``) (or ``OUT/beliefs.csv`` with ``--out``). Beside it, with no
training: the scripted landmark team without beliefs, with them (Step 8 on the belief: command the mirror
when the belief says the mirror is the better bet) and with the true factors (``beliefs_scripted.csv``).

Also ``bnrl bench beliefs``. Usage: ``python benchmarks/bench_beliefs.py [--episodes 3000] [--seeds 0 1 2]
[--priors bimodal skewed] [--jobs 2] [--backend ray] [--quick]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _results import results_dir  # benchmarks/_results.py

from bnrl.envs.hidden import PRIORS
from bnrl.experiments.beliefs import VARIANTS, run_beliefs_benchmark, scripted_gaps
from bnrl.io import atomic_write_frame


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--priors", nargs="+", default=list(PRIORS), choices=list(PRIORS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--backend", default="local", choices=["local", "ray"])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_beliefs.py)")
    args = parser.parse_args(argv)
    calibration = 64
    if args.quick:
        args.episodes, args.seeds, args.priors, args.jobs, calibration = 8, [0], ["bimodal"], 1, 8
        args.variants = ["beliefs", "none", "oracle"]
    out = args.out or results_dir(args.quick) / "beliefs"
    summary, gaps = run_beliefs_benchmark(out, args.variants, args.priors, args.seeds, args.episodes,
                                          backend=args.backend, jobs=args.jobs, calibration_episodes=calibration)
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(gaps.T.to_string(header=False, float_format=lambda v: f"{v:.3f}"))
    scripted = scripted_gaps(args.priors, episodes=3 if args.quick else 200)
    print("scripted landmark team (no training), same episodes:")
    print(scripted.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    folder = args.out if args.out else results_dir(args.quick)
    atomic_write_frame(gaps, folder / "beliefs.csv", index=False)
    atomic_write_frame(scripted, folder / "beliefs_scripted.csv", index=False)


if __name__ == "__main__":
    main()
