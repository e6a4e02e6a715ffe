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
* on the learnt DAG, the structure-averaged interval of the library (``bnrl.whatif.average_model``: ``--bags``
  bootstrap DAGs learnt by ``--method``, each NIG posterior on the full table, draws pooled), which carries the
  structure's uncertainty as well.

``--networks`` runs the structure-averaging benchmark instead (``bnrl.experiments.whatif.averaging_cell``): on
the linear-Gaussian networks of ``bnrl.experiments.whatif.LG_NETWORKS`` (pgmpy's copies of bnlearn's ecoli70,
magic-niab and magic-irri, and two random networks with their seeds fixed in the code), ``--seeds`` samples at
each n in ``--sizes`` (default 500 and 5,000), the model learnt as ``bnrl learn --model m.json`` learns it by
default (``bnrl.whatif.learn_model``: the default learner's DAG and a 50-DAG bootstrap), ``--queries``
observational and ``--queries`` do() queries (``split_query``), each answered by the averaged model and by its
fixed DAG (``--fixed-structure``) in the same run: coverage and width of both 90% intervals per (network, n,
mode, kind), written to ``lg_averaging.csv`` (``--ship``: also ``data/results/lg_averaging_summary.csv``;
``--timing --ship``: ``data/results/lg_averaging_timing.csv``).
Each cell also scores, from the same bootstrap DAGs and rows, ``--variants`` (``learnt``: the DAGs as the search
returned them, the average before each was replaced by a uniform member of its Markov equivalence class;
``bayesbag``: each DAG's NIG posterior on its own resample) and the NIG posterior on the TRUE DAG (``true_dag``,
the reference); the summary gives each coverage's standard error between the data sets (``se_*``).
``--seed-from S`` runs only seeds S.. of the grid (a second process fills the same folder).
``--reference-seeds N`` runs the true-DAG reference alone over N data sets per (network, n) (``lg_true_dag.csv``;
``--ship``: ``data/results/lg_true_dag_summary.csv``): how far one data set's coverage scatters when the
structure is right.
``--timing`` times ``bnrl learn TABLE --model m.json`` (averaged, the default: the bootstrap on every core)
against ``--fixed-structure`` in the same run on one d = 50, n = 10,000 table of a random linear-Gaussian
network, and the averaged learn with ``--jobs 1`` (the bootstrap serially) beside them (``lg_timing.csv``, with
the 1-minute load average before and after each run, since the machine may be shared).

Resumable: each finished (seed, n, dag) cell is kept under ``--out`` (``bnrl.experiments.run_grid``); the
summary is written atomically to ``benchmarks/results/continuous_whatif.csv`` (``--quick``: a tiny run for the
smoke test, into ``--out``).

Usage: ``python benchmarks/bench_continuous_whatif.py [--seeds 10] [--queries 24] [--jobs 2] [--quick]``;
``python benchmarks/bench_continuous_whatif.py --networks [--seeds 3] [--queries 60] [--ship]``;
``python benchmarks/bench_continuous_whatif.py --timing [--ship]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # tiny batched linear algebra: one thread per worker is fastest

import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import pandas as pd  # noqa: E402
from _results import command_line, results_dir  # noqa: E402  (benchmarks/_results.py: quick runs under results/quick)

from bnrl.experiments import grid, run_grid  # noqa: E402
from bnrl.experiments.shipped import write_shipped  # noqa: E402
from bnrl.experiments.whatif import (  # noqa: E402
    AVERAGING_VARIANTS,
    LG_NETWORKS,
    averaging_cell,
    lg_network,
    sample_rows,
    summarize_averaging,
    summarize_cells,
    summarize_true_dag,
    true_dag_cell,
    whatif_cell,
)
from bnrl.io import atomic_write_frame  # noqa: E402


def _write(frame: pd.DataFrame, csv: Path, shipped: str, args, command: str) -> None:
    """Write ``frame`` to ``csv``, and with --ship to ``data/results/SHIPPED.csv`` with its command, date and
    machine (``bnrl.experiments.shipped.write_shipped``)."""
    atomic_write_frame(frame, csv, index=False)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(frame.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {csv}")
    if args.ship and not args.quick:
        print(f"wrote {write_shipped(frame, shipped, command)}")


def networks(args, command: str) -> None:
    """The structure-averaging benchmark: averaged beside fixed-DAG intervals on LG_NETWORKS."""
    sizes = args.sizes if args.sizes != [100, 1000, 10000] else [500, 5000]
    nets = args.network or list(LG_NETWORKS)
    seeds, queries, samples = args.seeds, args.queries, args.draws
    if args.quick:
        nets, sizes, seeds, queries, samples = ["random20"], [300], 1, 4, 200
    out = args.out or results_dir(args.quick) / "lg_averaging"
    cells = [{**c, "queries": queries, "samples": samples, "level": args.level, "variants": list(args.variants)}
             for c in grid(network=nets, n=sizes, seed=range(min(args.seed_from, seeds), seeds))]
    raw = run_grid(averaging_cell, cells, out, jobs=args.jobs)
    summary = summarize_averaging(raw)
    _write(summary, out / "lg_averaging.csv", "lg_averaging_summary", args, command)


def reference(args, command: str) -> None:
    """The true-DAG reference over ``--reference-seeds`` data sets per (network, n): how far one data set's
    coverage scatters when the structure is right (``bnrl.experiments.whatif.true_dag_cell``)."""
    sizes = args.sizes if args.sizes != [100, 1000, 10000] else [500, 5000]
    nets, seeds, queries = args.network or list(LG_NETWORKS), args.reference_seeds, args.queries
    if args.quick:
        nets, sizes, seeds, queries = ["random20"], [300], 2, 4
    out = args.out or results_dir(args.quick) / "lg_true_dag"
    cells = [{**c, "queries": queries, "samples": args.draws, "level": args.level}
             for c in grid(network=nets, n=sizes, seed=range(seeds))]
    summary = summarize_true_dag(run_grid(true_dag_cell, cells, out, jobs=args.jobs))
    _write(summary, out / "lg_true_dag.csv", "lg_true_dag_summary", args, command)


def timing(args, command: str) -> None:
    """``bnrl learn`` on one d = 50, n = 10,000 table: the default (averaged, bootstrap on every core),
    --fixed-structure and the averaged one with --jobs 1, each timed end to end as a user runs it (its own
    process), in the same run, with the load average around each."""
    n, name = (400, "random20") if args.quick else (10_000, "random50")
    table = sample_rows(lg_network(name), n, seed=0)
    out = args.out or results_dir(args.quick)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.csv"
        table.to_csv(path, index=False)
        for label, extra in (("averaged (default)", []), ("fixed (--fixed-structure)", ["--fixed-structure"]),
                             ("averaged, serial bootstrap (--jobs 1)", ["--jobs", "1"])):
            load_before = os.getloadavg()[0]
            start = time.perf_counter()
            proc = subprocess.run([str(Path(sys.executable).parent / "bnrl"), "learn", str(path), "--model",
                                   str(Path(tmp) / "m.json"), "--json", *extra], capture_output=True, text=True)
            seconds = time.perf_counter() - start
            if proc.returncode:
                raise SystemExit(proc.stderr)
            rows.append({"network": name, "d": table.shape[1], "n": n, "model": label, "seconds": seconds,
                         "structure": json.loads(proc.stdout)["structure"], "cores": os.cpu_count(),
                         "load_before": load_before, "load_after": os.getloadavg()[0]})
    frame = pd.DataFrame(rows)
    frame["ratio_to_fixed"] = frame["seconds"] / frame["seconds"].iloc[1]
    _write(frame, out / "lg_timing.csv", "lg_averaging_timing", args, command)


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
    parser.add_argument("--networks", action="store_true", help="the structure-averaging benchmark on LG_NETWORKS")
    parser.add_argument("--network", nargs="+", default=None, help="--networks: only these networks")
    parser.add_argument("--seed-from", type=int, default=0, help="--networks: run only seeds seed_from .. seeds-1 "
                        "(another process runs the rest into the same grid folder; the summary covers these)")
    parser.add_argument("--variants", nargs="*", default=list(AVERAGING_VARIANTS), choices=AVERAGING_VARIANTS,
                        help="--networks: other averages scored beside the default, from its own bootstrap DAGs")
    parser.add_argument("--reference-seeds", type=int, default=0, help="the true-DAG reference alone over this "
                        "many data sets per (network, n) of --networks' grid (lg_true_dag.csv)")
    parser.add_argument("--timing", action="store_true", help="bnrl learn's time, averaged against --fixed-structure")
    parser.add_argument("--ship", action="store_true", help="--networks / --timing: also write to data/results/")
    args = parser.parse_args()
    command = command_line("bench_continuous_whatif.py", parser, args)
    if args.networks:
        return networks(args, command)
    if args.timing:
        return timing(args, command)
    if args.reference_seeds:
        return reference(args, command)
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
