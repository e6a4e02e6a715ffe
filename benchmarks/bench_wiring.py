"""Sec 3.4 Step 6's structure updates on a coupled wiring: SHD over episodes, returns against the peers.

Spread with the ``coupled`` actuator wiring (agent i is moved by agent i+1's command, through an axis swap
or sign flips; bnrl.envs.wirings) and a 0.1 mirror fault, the scripted landmark team. For each seed the loop
runs ``--episodes`` episodes under each controller (bnrl.control.coupled): ``learnt`` (RLSS_P re-learns the
wiring every ``--relearn-every`` episodes, the decision network is rebuilt from it and Step 8 decides jointly
by a pgmpy MAP query), its peers ``uncoupled`` (the loop's A_i -> M_i, today's rule), ``true_graph`` (the
true graph, CPTs learnt), ``oracle`` (true graph and CPTs) and ``none``. Reports the learnt wiring's SHD to
the true one per episode and seed, the episode it reaches 0 (target: within 50), and the returns, with the
share of the uncoupled-to-oracle gap closed. Resumable (bnrl.experiments.run_grid); writes
``benchmarks/results/wiring/{results,curves,shd,summary}.csv``; ``--ship`` also writes the shipped summaries
``data/results/wiring_summary.csv`` and ``wiring_curves.csv`` (another wiring, decision or a switch adds a
suffix, e.g. ``wiring_eu_summary.csv``: bnrl.experiments.wiring.shipped_stem).

Usage: ``python benchmarks/bench_wiring.py [--seeds 0 1 2 3 4] [--episodes 50] [--relearn-every 5]
[--n-iterations 200] [--jobs 2] [--backend ray] [--ship]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _results import command_line, results_dir  # benchmarks/_results.py

from bnrl.control.coupled import COUPLED_CONTROLLERS, DECISIONS
from bnrl.envs.wirings import WIRINGS
from bnrl.experiments.wiring import run_wiring_benchmark, shipped_stem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+", default=list(COUPLED_CONTROLLERS), choices=COUPLED_CONTROLLERS)
    parser.add_argument("--wiring", default="coupled", choices=list(WIRINGS))
    parser.add_argument("--fault", type=float, default=0.1)
    parser.add_argument("--decision", default="map", choices=list(DECISIONS),
                        help="Step 8's rule: a MAP query (map) or expected utility (eu)")
    parser.add_argument("--switch-at", type=int, default=None,
                        help="the wiring changes to --switch-to at this episode (a wiring that changes within the run)")
    parser.add_argument("--switch-to", default="mirrored", choices=list(WIRINGS))
    parser.add_argument("--detect", action="store_true",
                        help="the loops watch each episode's surprise for a change of wiring, forget and relearn")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--relearn-every", type=int, default=5)
    parser.add_argument("--n-iterations", type=int, default=200)
    parser.add_argument("--max-cycles", type=int, default=25)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--backend", default="local", choices=["local", "ray"])
    parser.add_argument("--out", type=Path, default=None, help="grid folder (default results/wiring)")
    parser.add_argument("--ship", action="store_true", help="also write the shipped summaries under data/results/")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "wiring"
    if args.quick:
        args.seeds, args.episodes, args.relearn_every, args.n_iterations, args.max_cycles, args.jobs = \
            [0], 2, 2, 10, 8, 1
    frames = run_wiring_benchmark(args.out, args.controllers, args.seeds, args.episodes, args.wiring, args.fault,
                                  args.relearn_every, args.n_iterations, args.max_cycles, jobs=args.jobs,
                                  backend=args.backend, decision=args.decision, switch_at=args.switch_at,
                                  switch_to=args.switch_to, detect=args.detect)
    shd = frames["shd"].pivot(index="seed", columns="episode", values="shd")
    print("learnt wiring's SHD to the true one, per seed (rows) and episode (columns):")
    print(shd.to_string(float_format=lambda v: f"{v:.0f}"))
    summary = frames["summary"]
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.ship and not args.quick:
        from bnrl.experiments.shipped import write_shipped

        command = command_line(__file__, parser, args)
        stem = shipped_stem(args.wiring, args.decision, args.switch_at, args.detect)
        print("wrote", write_shipped(summary, f"{stem}_summary", command))
        print("wrote", write_shipped(frames["curves"], f"{stem}_curves", command))


if __name__ == "__main__":
    main()
