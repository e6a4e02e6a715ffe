"""Coverage of what-if intervals from learnt discrete models: averaged over the bootstrap's DAGs vs one fixed DAG.

For every network (pgmpy's bundled ``child, insurance, water, mildew, barley, hailfinder``, 20-56 nodes, none
used elsewhere in the project's data or benchmarks) and n (500, 5,000): ``bnrl.data.forward_sample(net, n,
seed)``; the model ``bnrl learn`` builds by default (:func:`bnrl.whatif.learn_model`: ``tabu_obs`` DAG on the
full table, then B bootstrap DAGs by hill climbing, each with its Dirichlet CPT posterior from the full table);
then ``--queries`` random queries, half observational P(T = t | E = e), half interventional P(T = t | do(D =
d)) (T, E, D distinct random nodes; e from a random data row; d and t random states of the table). The truth is
the exact answer on the TRUE network (:func:`bnrl.inference.query`). For each query, both intervals of the same
model file, the same draws count and level (90%):

* ``averaged``: the default answer, pooled over the B DAGs (:class:`bnrl.models.posterior_file.AveragedDirichletNetwork`);
* ``fixed``: the peer, the CPT posterior on the one learnt DAG (``bnrl learn --fixed-structure``).

Per (network, n, interval, kind): coverage of the true answers that are not exactly 0 or 1 (no Dirichlet
interval holds those; counted apart in ``sure``), its mean width, and the number of queries. Cells are written
atomically after each (network, n), and a rerun skips the cells already in the file. ``--ship`` writes the
summary to ``data/results/coverage_summary.csv``. Usage:
``python benchmarks/bench_coverage.py [--quick] [--networks ...] [--sizes 500,5000] [--queries 60]
[--bootstraps 50] [--samples 1000] [--seed 0] [--out ...] [--ship]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import forward_sample
from bnrl.data.discrete import encode_discrete
from bnrl.experiments.shipped import write_shipped
from bnrl.graphs import structure_metrics
from bnrl.inference import query
from bnrl.io import atomic_write_frame
from bnrl.whatif import learn_model

NETWORKS = "child,insurance,water,mildew,barley,hailfinder"
COLUMNS = ["network", "nodes", "n", "interval", "kind", "queries", "sure", "coverage", "width", "shd_fixed",
           "bootstraps", "distinct_dags", "learn_seconds"]
LEVEL = 0.9


def bundled(name: str):
    """A network pgmpy bundles (read offline)."""
    from pgmpy.utils import get_example_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return get_example_model(name)


def random_queries(net, frame: pd.DataFrame, states: dict, k: int, rng: np.random.Generator) -> list[dict]:
    """``k`` queries, alternating observational (``evidence`` from a random row) and interventional (``do``)."""
    nodes = [c for c in frame.columns if len(states[c]) > 1]
    out = []
    for q in range(k):
        t, other = (nodes[i] for i in rng.choice(len(nodes), size=2, replace=False))
        state = str(states[t][int(rng.integers(len(states[t])))])
        if q % 2 == 0:
            row = int(rng.integers(len(frame)))
            out.append({"kind": "observational", "target": t, "state": state,
                        "evidence": {other: str(frame[other].iloc[row])}, "do": {}})
        else:
            out.append({"kind": "do", "target": t, "state": state, "evidence": {},
                        "do": {other: str(states[other][int(rng.integers(len(states[other])))])}})
    for item in out:
        truth = query(net, item["target"], evidence=item["evidence"], do=item["do"]).to_frame().iloc[:, 0]
        item["truth"] = float(truth.rename(index=str).loc[item["state"]])
    return out


def cell_rows(name: str, n: int, n_queries: int, n_boot: int, samples: int, seed: int) -> list[dict]:
    net = bundled(name)
    frame = forward_sample(net, n, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one-state columns at small n
        table = encode_discrete(frame, max_states=200)
    t0 = time.perf_counter()
    result, model = learn_model("discrete", table, n_boot=n_boot, seed=seed)
    seconds = time.perf_counter() - t0
    true = nx.DiGraph(net.edges())
    true.add_nodes_from(net.nodes())
    shd = structure_metrics(result.graph, true)["shd"]
    rng = np.random.default_rng([seed, n])
    hits: dict = {}
    for q in random_queries(net, table.state_frame().astype(str), {c: [str(s) for s in table.states[c]]
                                                                    for c in table.columns}, n_queries, rng):
        sure = q["truth"] < 1e-12 or q["truth"] > 1 - 1e-12
        for interval in ("averaged", "fixed"):
            ans = model.query([q["target"]], evidence=q["evidence"], do=q["do"], samples=samples, level=LEVEL,
                              seed=seed, structure=interval)
            lo, hi = float(ans.loc[q["state"], "lower"]), float(ans.loc[q["state"], "upper"])
            hits.setdefault((interval, q["kind"]), []).append((lo - 1e-12 <= q["truth"] <= hi + 1e-12, hi - lo, sure))
    groups = dict(hits)
    for interval in ("averaged", "fixed"):
        groups[(interval, "all")] = [h for (iv, _), hs in hits.items() if iv == interval for h in hs]
    rows = []
    for (interval, label), part in groups.items():
        keep = [(c, w) for c, w, s in part if not s]
        rows.append(dict(network=name, nodes=len(table.columns), n=n, interval=interval, kind=label,
                         queries=len(part), sure=len(part) - len(keep),
                         coverage=float(np.mean([c for c, _ in keep])) if keep else np.nan,
                         width=float(np.mean([w for _, w in keep])) if keep else np.nan, shd_fixed=shd,
                         bootstraps=model.n_structures, distinct_dags=len(model.members),
                         learn_seconds=round(seconds, 2)))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: child, n=300, 6 queries, B=4")
    parser.add_argument("--networks", default=NETWORKS)
    parser.add_argument("--sizes", default="500,5000")
    parser.add_argument("--queries", type=int, default=60)
    parser.add_argument("--bootstraps", type=int, default=50)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="results csv (default results/coverage.csv)")
    parser.add_argument("--ship", action="store_true", help="also write data/results/coverage_summary.csv")
    args = parser.parse_args(argv)
    out = args.out or results_dir(args.quick) / "coverage.csv"
    if args.quick:
        networks, sizes, n_queries, n_boot, samples = ["child"], [300], 6, 4, 200
    else:
        networks = [x.strip() for x in args.networks.split(",") if x.strip()]
        sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
        n_queries, n_boot, samples = args.queries, args.bootstraps, args.samples
    done = pd.read_csv(out) if out.is_file() else pd.DataFrame(columns=COLUMNS)
    for name in networks:
        for n in sizes:
            if ((done["network"] == name) & (done["n"] == n)).any():
                print(f"{name} n={n}: done, skipped")
                continue
            rows = pd.DataFrame(cell_rows(name, n, n_queries, n_boot, samples, args.seed), columns=COLUMNS)
            done = pd.concat([done, rows], ignore_index=True) if len(done) else rows
            atomic_write_frame(done, out, index=False)
            view = rows[rows["kind"] == "all"][["interval", "queries", "sure", "coverage", "width"]]
            print(f"--- {name} n={n} (learn {rows['learn_seconds'].iloc[0]} s, SHD {rows['shd_fixed'].iloc[0]})\n"
                  f"{view.to_string(index=False, float_format=lambda v: f'{v:.3f}')}", flush=True)
    print(f"wrote {out}")
    if args.ship and not args.quick:
        path = write_shipped(done, "coverage_summary", command_line("bench_coverage.py", parser, args),
                             note="coverage of 90% intervals of true answers not exactly 0 or 1 (sure: those)")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
