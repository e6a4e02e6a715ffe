"""How many arcs a continuous structure bootstrap's DAGs hold: learnt on each draw with its repeated rows (the
default), or on the draw's distinct rows (``rows="distinct"``, :mod:`bnrl.structure.resampling`), beside the
same learner on the full table and the true DAG.

On each linear-Gaussian network of ``bnrl.experiments.whatif.LG_NETWORKS`` (the structure-averaging benchmark's),
one sample per n in ``--sizes`` (the benchmark's seed-0 sample, ``sample_rows(truth, n, seed=[0, n])``), the
bootstrap's learner (the order search under the Gaussian BIC, no restarts, seed ``k``) learns ``--draws``
bootstrap draws of the rows (from ``default_rng(0)``, as ``bootstrap_dags(seed=0)`` draws them) twice: with the
repeats (Friedman, Goldszmidt & Wyner's resample) and on the distinct rows. Recorded per (network, n): the true
DAG's arcs, the full table's DAG's arcs and SHD (the same learner, seed 0), and the mean arcs and SHD of the
draws' DAGs each way. The mechanism: a repeated row counts as new evidence for the Gaussian BIC, which makes a
spurious arc's likelihood ratio about twice what the data support.

Written atomically to ``benchmarks/results/bootstrap_density.csv`` (``--ship``: also
``data/results/bootstrap_density.csv``). Usage: ``python benchmarks/bench_bootstrap_density.py [--draws 5]
[--sizes 500 5000] [--quick] [--ship]``.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.experiments.shipped import write_shipped
from bnrl.experiments.whatif import LG_NETWORKS, _dag_of, lg_network, sample_rows
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.structure.learn import learn


def _learn(frame: pd.DataFrame, seed: int):
    return learn("obs", frame.reset_index(drop=True), seed=seed, kind="continuous", restarts=0).graph


def density_row(name: str, n: int, draws: int) -> dict:
    """One (network, n): arcs and SHD of the full table's DAG and of the draws' DAGs, with and without repeats."""
    truth = lg_network(name)
    dag = _dag_of(truth)
    data = sample_rows(truth, n, seed=[0, n])
    full = _learn(data, 0)
    rng = np.random.default_rng(0)
    ways: dict[str, list] = {"repeats": [], "distinct": []}
    for k in range(draws):
        rows = rng.integers(0, n, size=n)
        for way, picked in (("repeats", rows), ("distinct", np.unique(rows))):
            g = _learn(data.iloc[picked], k)
            ways[way].append((g.number_of_edges(), structure_metrics(g, dag)["shd"]))
    out = {"network": name, "n": n, "d": len(truth.nodes), "true_arcs": dag.number_of_edges(),
           "full_arcs": full.number_of_edges(), "full_shd": structure_metrics(full, dag)["shd"], "draws": draws}
    for way, got in ways.items():
        out[f"{way}_arcs"] = float(np.mean([a for a, _ in got]))
        out[f"{way}_shd"] = float(np.mean([s for _, s in got]))
    out["arcs_ratio_repeats_to_distinct"] = out["repeats_arcs"] / out["distinct_arcs"]
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=5, help="bootstrap draws per (network, n)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 5000])
    parser.add_argument("--networks", nargs="+", default=list(LG_NETWORKS))
    parser.add_argument("--quick", action="store_true", help="a smoke run: random20, n = 300, 2 draws")
    parser.add_argument("--ship", action="store_true", help="also write data/results/bootstrap_density.csv")
    args = parser.parse_args(argv)
    nets, sizes, draws = (["random20"], [300], 2) if args.quick else (args.networks, args.sizes, args.draws)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in nets:
            for n in sizes:
                rows.append(density_row(name, n, draws))
                print(pd.DataFrame(rows[-1:]).to_string(index=False, float_format=lambda v: f"{v:.1f}"), flush=True)
    frame = pd.DataFrame(rows)
    out = results_dir(args.quick) / "bootstrap_density.csv"
    atomic_write_frame(frame, out, index=False)
    print(f"wrote {out}")
    if args.ship and not args.quick:
        path = write_shipped(frame, "bootstrap_density", command_line("bench_bootstrap_density.py", parser, args),
                             note="arcs of a continuous bootstrap's DAGs learnt with repeated rows or on the "
                                  "distinct rows, beside the full table's DAG and the truth")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
