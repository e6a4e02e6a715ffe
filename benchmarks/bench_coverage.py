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

With ``--priors bdeu,hierarchical`` every model is built under each CPT prior
(:data:`bnrl.models.dirichlet.CPT_PRIORS`) from the same DAGs (the bootstrap is run once; each prior's
posterior is rebuilt on its DAGs by :meth:`~bnrl.models.posterior_file.AveragedDirichletNetwork.from_table`),
so the priors' widths and coverages sit side by side (column ``prior``). ``--structure true`` skips the
learning and fits each prior's posterior on the TRUE DAG (interval ``true``): the coverage a prior gives with no
structure error, which isolates the parameter prior's share of the shortfall. A prior written ``NAME:tied``
(``--priors bdeu,bdeu:tied``) is that prior with each CPT's unseen parent configurations drawn as one row
(``unseen="tied"``, :func:`bnrl.models.posterior_file.tie_unseen`); a plain name draws them independently.

Per (network, n, prior, interval, kind): coverage of the true answers that are not exactly 0 or 1 (no Dirichlet
interval holds those; counted apart in ``sure``), its mean width, and the number of queries. Cells are written
atomically after each (network, n), and a rerun skips the cells already in the file. ``--ship`` writes the
summary to ``data/results/coverage_summary.csv``. Usage:
``python benchmarks/bench_coverage.py [--quick] [--networks ...] [--sizes 500,5000] [--queries 60]
[--bootstraps 50] [--samples 1000] [--seed 0] [--priors bdeu] [--structure learnt|true] [--replicates 1]
[--states table|network] [--out ...] [--per-query PATH] [--ship]`` (``--ship`` only for a learnt run; a rerun into the same
``--out`` skips the (network, n) cells it holds for every prior asked, whatever the other options were).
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
from bnrl.models.dirichlet import CPT_PRIORS, DEFAULT_CPT_PRIOR, UNSEEN_ROWS
from bnrl.models.posterior_file import AveragedDirichletNetwork
from bnrl.whatif import learn_model, to_dag

NETWORKS = "child,insurance,water,mildew,barley,hailfinder"
COLUMNS = ["network", "nodes", "n", "prior", "interval", "kind", "queries", "sure", "coverage", "width", "shd_fixed",
           "bootstraps", "distinct_dags", "learn_seconds", "replicates", "coverage_sd"]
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


def prior_options(name: str) -> dict:
    """``"bdeu"`` -> ``{"prior": "bdeu", "unseen": "independent"}``; ``"bdeu:tied"`` -> ``unseen="tied"``."""
    base, _, unseen = name.partition(":")
    return {"prior": base, "unseen": unseen or "independent"}


def _models(table, true: nx.DiGraph, structure: str, priors: list[str], n_boot: int, seed: int):
    """``(intervals, shd, members, n_structures, seconds, {prior: model})``: the DAGs learnt once (or the true
    DAG), then each prior's posterior on them."""
    cols, states = table.columns, table.states
    if structure == "true":
        models = {p: AveragedDirichletNetwork.from_table(table.codes, cols, states, true, [true], pd.DataFrame(
            columns=["source", "target", "strength", "direction"]), **prior_options(p)) for p in priors}
        return ("true",), 0, 1, 1, 0.0, models
    t0 = time.perf_counter()
    result, model = learn_model("discrete", table, n_boot=n_boot, seed=seed)
    seconds = time.perf_counter() - t0
    dags = [nx.DiGraph((p, v) for v in m.structure_.nodes for p in m.structure_.parents[v])
            for m, w in zip(model.members, model.weights, strict=True) for _ in range(int(round(w)))]
    for g in dags:
        g.add_nodes_from(cols)
    models = {p: AveragedDirichletNetwork.from_table(table.codes, cols, states, to_dag(nx.DiGraph(result.graph)), dags,
                                                     model.arcs, **prior_options(p)) for p in priors}
    shd = structure_metrics(result.graph, true)["shd"]
    return ("averaged", "fixed"), shd, len(model.members), model.n_structures, seconds, models


def cell_rows(name: str, n: int, n_queries: int, n_boot: int, samples: int, seed: int,
              priors: list[str] | None = None, structure: str = "learnt", replicates: int = 1,
              states: str = "table", per_query: list | None = None) -> list[dict]:
    """The rows of one (network, n): ``replicates`` data sets (seeds ``seed, seed + 1, ...``), each with its
    own model(s) and its share of the ``n_queries`` queries, pooled; ``coverage_sd`` is the spread of the
    replicates' coverages (a single data set's coverage varies that much by chance). ``states="network"``
    declares every column's states as the network has them (``encode_discrete(..., states=...)``), so states
    the sample never shows keep their place (and their share of the truth) in the model; ``"table"`` (what
    ``bnrl learn`` of a CSV sees) knows only the states the sample shows. ``per_query``, a list, receives
    one dict per (query, prior, interval): the query, its truth, the interval and posterior mean, and
    ``rows``, how many of the table's rows hold the query's evidence (observational) or its do() value (the
    rows informing the answer's CPT rows most directly), for the diagnosis of the misses."""
    priors = priors or [DEFAULT_CPT_PRIOR]
    net = bundled(name)
    true = nx.DiGraph(net.edges())
    true.add_nodes_from(net.nodes())
    declared = {v: [str(x) for x in net.get_cpds(v).state_names[v]] for v in net.nodes()}
    hits: dict = {}
    meta = []
    shares = np.full(replicates, n_queries // replicates) + (np.arange(replicates) < n_queries % replicates)
    for r in range(replicates):
        rs = seed + r
        frame = forward_sample(net, n, seed=rs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # one-state columns at small n
            table = encode_discrete(frame, max_states=200, states=declared if states == "network" else None)
        intervals, shd, distinct, n_structures, seconds, models = _models(table, true, structure, priors, n_boot, rs)
        meta.append((shd, distinct, n_structures, seconds))
        rng = np.random.default_rng([rs, n])
        text = table.state_frame().astype(str)
        for q in random_queries(net, text, {c: [str(s) for s in table.states[c]] for c in table.columns},
                                int(shares[r]), rng):
            sure = q["truth"] < 1e-12 or q["truth"] > 1 - 1e-12
            (var, val), = (q["evidence"] or q["do"]).items()
            rows_seen = int((text[var] == val).sum())
            for prior, model in models.items():
                for interval in intervals:
                    ans = model.query([q["target"]], evidence=q["evidence"], do=q["do"], samples=samples, level=LEVEL,
                                      seed=rs, structure="averaged" if interval == "averaged" else "fixed")
                    lo, hi = float(ans.loc[q["state"], "lower"]), float(ans.loc[q["state"], "upper"])
                    hits.setdefault((prior, interval, q["kind"]), []).append(
                        (lo - 1e-12 <= q["truth"] <= hi + 1e-12, hi - lo, sure, r))
                    if per_query is not None:
                        per_query.append(dict(network=name, n=n, replicate=r, prior=prior, interval=interval,
                                              kind=q["kind"], target=q["target"], state=q["state"], given=var,
                                              value=val, rows=rows_seen, truth=q["truth"], lower=lo, upper=hi,
                                              mean=float(ans.loc[q["state"], "mean"]), sure=sure))
    groups = dict(hits)
    for prior in priors:
        for interval in intervals:
            groups[(prior, interval, "all")] = [h for (pr, iv, _), hs in hits.items() if (pr, iv) == (prior, interval)
                                                for h in hs]
    shd, distinct, n_structures, seconds = (float(np.mean(x)) for x in zip(*meta, strict=True))
    rows = []
    for (prior, interval, label), part in groups.items():
        keep = [(c, w, r) for c, w, s, r in part if not s]
        per = [np.mean([c for c, _, rr in keep if rr == r]) for r in range(replicates) if any(rr == r for *_, rr in keep)]
        rows.append(dict(network=name, nodes=len(true), n=n, prior=prior, interval=interval, kind=label,
                         queries=len(part), sure=len(part) - len(keep),
                         coverage=float(np.mean([c for c, _, _ in keep])) if keep else np.nan,
                         width=float(np.mean([w for _, w, _ in keep])) if keep else np.nan, shd_fixed=shd,
                         bootstraps=n_structures, distinct_dags=distinct, learn_seconds=round(seconds, 2),
                         replicates=replicates, coverage_sd=float(np.std(per, ddof=1)) if len(per) > 1 else np.nan))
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
    parser.add_argument("--priors", default=DEFAULT_CPT_PRIOR,
                        help=f"comma-separated CPT priors, each its own rows ({', '.join(CPT_PRIORS)}; NAME:tied ties unseen rows)")
    parser.add_argument("--structure", choices=("learnt", "true"), default="learnt",
                        help="learnt: the default model (averaged) beside the fixed DAG; true: the TRUE DAG")
    parser.add_argument("--replicates", type=int, default=1,
                        help="independent data sets per (network, n), seeds seed, seed+1, ...; --queries split over them")
    parser.add_argument("--states", choices=("table", "network"), default="table",
                        help="table: the states the sample shows (as bnrl learn sees a CSV); network: the network's")
    parser.add_argument("--out", type=Path, default=None,
                        help="results csv (default results/coverage.csv; coverage_true_dag.csv with --structure true)")
    parser.add_argument("--ship", action="store_true", help="also write data/results/coverage_summary.csv")
    parser.add_argument("--per-query", type=Path, default=None,
                        help="also write every query's truth, interval and rows seen to this csv (the new cells')")
    args = parser.parse_args(argv)
    priors = [p.strip() for p in args.priors.split(",") if p.strip()]
    bad = [p for p in priors if prior_options(p)["prior"] not in CPT_PRIORS
           or prior_options(p)["unseen"] not in UNSEEN_ROWS]
    if bad or not priors:
        parser.error(f"--priors: unknown {bad}; choose from {', '.join(CPT_PRIORS)}")
    stem = "coverage" if args.structure == "learnt" else "coverage_true_dag"
    out = args.out or results_dir(args.quick) / f"{stem}.csv"
    if args.quick:
        networks, sizes, n_queries, n_boot, samples, replicates = ["child"], [300], 6, 4, 200, min(args.replicates, 2)
    else:
        networks = [x.strip() for x in args.networks.split(",") if x.strip()]
        sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
        n_queries, n_boot, samples, replicates = args.queries, args.bootstraps, args.samples, args.replicates
    if replicates < 1:
        parser.error("--replicates must be >= 1")
    done = pd.read_csv(out) if out.is_file() else pd.DataFrame(columns=COLUMNS)
    per_query: list | None = None if args.per_query is None else []
    if "prior" not in done.columns:  # a file written before the priors were compared: every row BDeu
        done.insert(3, "prior", "bdeu")
    for col, value in (("replicates", 1), ("coverage_sd", np.nan)):
        if col not in done.columns:
            done[col] = value
    for name in networks:
        for n in sizes:
            if set(priors) <= set(done.loc[(done["network"] == name) & (done["n"] == n), "prior"]):
                print(f"{name} n={n}: done, skipped")
                continue
            done = done[~((done["network"] == name) & (done["n"] == n))]
            rows = pd.DataFrame(cell_rows(name, n, n_queries, n_boot, samples, args.seed, priors, args.structure,
                                          replicates, args.states, per_query), columns=COLUMNS)
            if args.per_query is not None:
                atomic_write_frame(pd.DataFrame(per_query), args.per_query, index=False)
            done = pd.concat([done, rows], ignore_index=True) if len(done) else rows
            atomic_write_frame(done, out, index=False)
            view = rows[rows["kind"] == "all"][["prior", "interval", "queries", "sure", "coverage", "coverage_sd", "width"]]
            print(f"--- {name} n={n} (learn {rows['learn_seconds'].iloc[0]} s, SHD {rows['shd_fixed'].iloc[0]})\n"
                  f"{view.to_string(index=False, float_format=lambda v: f'{v:.3f}')}", flush=True)
    print(f"wrote {out}")
    if args.ship and not args.quick and args.structure == "learnt":
        path = write_shipped(done, "coverage_summary", command_line("bench_coverage.py", parser, args),
                             note="coverage of 90% intervals of true answers not exactly 0 or 1 (sure: those)")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
