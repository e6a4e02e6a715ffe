"""The default continuous learner's time and SHD beside DAGMA's, in the same run, on the sizes it must fit.

Tables: the realistic generator (``bnrl.data.realistic``, every knob at its default) at d = 20 and 50 with
n = 10,000, the same generator with every knob off at d = 50 (linear-Gaussian, unit-variance columns: no
variance order to lean on), and a linear-Gaussian SEM at d = 46, n = 5,000 (ER with 1.5 edges per node; the size of the
46-column table the default once took 518 s on). For each: ``learn("auto")`` (what ``bnrl learn`` runs, its
choice line recorded) and ``learn("dagma")`` with its defaults, wall seconds, the ratio, SHD and the empty
graph's SHD. Writes ``default_learn.csv``.

Usage: ``python benchmarks/bench_default_learn.py [--seeds 0] [--quick]``.
"""

from __future__ import annotations

import argparse
import time

import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import make_benchmark
from bnrl.data.realistic import make_realistic
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.structure.learn import learn


def tables(quick: bool, seed: int):
    if quick:
        yield "realistic d=6 n=400", make_realistic(d=6, n=400, seed=seed)
        return
    for d in (20, 50):
        yield f"realistic d={d} n=10000", make_realistic(d=d, n=10000, seed=seed)
    yield "realistic none d=50 n=10000", make_realistic(d=50, n=10000, seed=seed, preset="none")
    yield "linear-gaussian d=46 n=5000", make_benchmark(d=46, n=5000, edge_prob=3.0 / 45, noise="gaussian",
                                                        seed=seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    rows = []
    for seed in args.seeds:
        for name, ds in tables(args.quick, seed):
            for method in ("auto", "dagma"):
                start = time.perf_counter()
                res = learn(method, ds.data, seed=seed)
                seconds = time.perf_counter() - start
                rows.append({"table": name, "seed": seed, "method": method, "seconds": seconds,
                             "shd": structure_metrics(res.graph, ds.dag)["shd"], "shd_empty": ds.dag.number_of_edges(),
                             "edges": res.graph.number_of_edges(), "choice": res.params.get("choice", "")})
                print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    dagma = frame[frame.method == "dagma"].set_index(["table", "seed"])["seconds"]
    frame["time_vs_dagma"] = [r.seconds / dagma[(r.table, r.seed)] for r in frame.itertuples()]
    out = results_dir(args.quick) / "default_learn.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_frame(frame, out, index=False)
    print(frame.drop(columns="choice").to_string(index=False))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
