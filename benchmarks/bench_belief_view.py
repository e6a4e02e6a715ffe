"""How long the belief view takes to answer a click: every node's marginal with its credible interval.

For each network (default hepar2, 70 nodes, and win95pts, 76; pgmpy bundles both): ``--rows`` rows
forward-sampled (seed 0) to a CSV, fitted on the true DAG with ``bnrl fit`` (``model.bif`` with its Dirichlet
posterior beside it), opened as a :class:`bnrl.views.belief.BeliefState` with ``--samples`` posterior draws
(default 1,000, as ``bnrl query``). Then ``--clicks`` clicks, each on the state of a random node in a random
data row (every third one a do(), the rest evidence), each from the prior (a reset between clicks), in this
process. Figures, medians over the clicks:

* ``view_click``: one click answered, i.e. all marginals under every draw by the junction tree, their means and
  90% intervals, and the beliefs as the JSON the page receives (``json.dumps``); target 0.3 s;
* ``pgmpy_ve_all_marginals``, the peer, in the same run on the same evidence clicks: pgmpy's
  ``VariableElimination`` on the posterior-mean network (the BIF), one query per node left, i.e. all
  marginals once, point values only, no interval;
* ``bnrl_query_per_node``: the library's query (``DirichletNetwork.query``: one batched contraction over the
  same draws per node) for every node, for the first ``--per-node-clicks`` clicks: what the view would cost
  without the junction tree.

With ``--boot B`` (default 0: off) also ``view_click_averaged``: the same clicks on the structure-averaged model
``bnrl learn`` writes by default (the true DAG as the fixed one, the CPT posteriors of the B bootstrap DAGs'
hill climbs, :func:`bnrl.whatif.average_model`), where a click runs one junction tree per distinct DAG.

Also ``view_open`` (loading the model file, compiling the junction tree, drawing the posterior CPTs, the first
answer) and the tree's width. Writes ``results/belief_view.csv`` (``results/quick/`` with ``--quick``).

Usage: ``python benchmarks/bench_belief_view.py [--quick] [--networks hepar2,win95pts] [--rows 5000]
[--samples 1000] [--clicks 15] [--per-node-clicks 2] [--boot 0]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.cli import run_cli
from bnrl.data import forward_sample
from bnrl.graphs import write_graph
from bnrl.io import atomic_write_frame

TARGET_SECONDS = 0.3


def bundled(name: str):
    from pgmpy.utils import get_example_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return get_example_model(name)


def clicks(frame: pd.DataFrame, k: int, seed: int) -> list[tuple[str, str, str]]:
    """``k`` clicks: (node, state, mode), the state that of a random data row, every third one a do()."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(k):
        col = int(rng.integers(frame.shape[1]))
        row = int(rng.integers(len(frame)))
        out.append((str(frame.columns[col]), str(frame.iloc[row, col]), "do" if i % 3 == 2 else "evidence"))
    return out


def one_network(name: str, args, work: Path) -> list[dict]:
    from pgmpy.inference import VariableElimination

    from bnrl.data import read_bif
    from bnrl.views.belief import BeliefState
    from bnrl.whatif import _STORED

    net = bundled(name)
    frame = forward_sample(net, args.rows, seed=0)
    table, graph, model = work / f"{name}.csv", work / f"{name}.json", work / f"{name}.bif"
    frame.to_csv(table, index=False)
    g = nx.DiGraph(net.edges())
    g.add_nodes_from(net.nodes())
    write_graph(g, graph)
    code, _, err = run_cli("fit", graph, table, "--out", model, "--max-states", "100")
    if code:
        raise RuntimeError(err)
    _STORED.clear()
    t0 = time.perf_counter()
    state = BeliefState(model, samples=args.samples, max_states=100)
    opened = time.perf_counter() - t0
    ve = VariableElimination(read_bif(model))
    post = state.model
    view, peer, per_node = [], [], []
    for i, (node, value, mode) in enumerate(clicks(frame, args.clicks, seed=1)):
        state.reset()
        t0 = time.perf_counter()
        beliefs = state.set(node, value, mode=mode)
        json.dumps(beliefs)
        view.append(time.perf_counter() - t0)
        if beliefs["error"]:
            raise RuntimeError(beliefs["error"])
        if mode == "evidence":
            rest = [v for v in state.nodes if v != node]
            t0 = time.perf_counter()
            for v in rest:
                ve.query([v], evidence={node: value}, show_progress=False)
            peer.append(time.perf_counter() - t0)
        if i < args.per_node_clicks:
            kw = {"evidence": {node: value}} if mode == "evidence" else {"do": {node: value}}
            t0 = time.perf_counter()
            for v in state.nodes:
                if v != node:
                    post.query([v], samples=args.samples, seed=0, **kw)
            per_node.append(time.perf_counter() - t0)
    averaged = []
    if args.boot:
        from bnrl.whatif import average_model, read_table, save_model

        save_model(average_model(g, read_table(table)[1], n_boot=args.boot, seed=0), work / f"{name}_avg.bif")
        avg = BeliefState(work / f"{name}_avg.bif", samples=args.samples, max_states=100)
        for node, value, mode in clicks(frame, args.clicks, seed=1):
            avg.reset()
            t0 = time.perf_counter()
            json.dumps(avg.set(node, value, mode=mode))
            averaged.append(time.perf_counter() - t0)
    base = {"network": name, "nodes": len(state.nodes), "rows": args.rows, "samples": args.samples,
            "treewidth": state.members[0].tree.treewidth, "view_open_seconds": opened,
            "peer": "pgmpy_ve_all_marginals", "peer_seconds": statistics.median(peer)}
    rows = []
    for figure, times, target in [("view_click", view, TARGET_SECONDS), ("pgmpy_ve_all_marginals", peer, None),
                                  ("bnrl_query_per_node", per_node, None),
                                  ("view_click_averaged", averaged, TARGET_SECONDS)]:
        if not times:
            continue
        med = statistics.median(times)
        rows.append({**base, "figure": figure, "clicks": len(times), "seconds": med, "max_seconds": max(times),
                     "target_seconds": target, "meets_target": None if target is None else bool(med <= target),
                     "ratio_to_peer": med / base["peer_seconds"]})
    return rows


def main(argv: list[str] | None = None) -> pd.DataFrame:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: alarm, 500 rows, 200 draws, 4 clicks, 2 bootstrap DAGs")
    parser.add_argument("--networks", default="hepar2,win95pts")
    parser.add_argument("--rows", type=int, default=5000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--clicks", type=int, default=15)
    parser.add_argument("--per-node-clicks", type=int, default=2)
    parser.add_argument("--boot", type=int, default=0, help="bootstrap DAGs of an averaged model (0: none)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.quick:
        args.networks, args.rows, args.samples, args.clicks, args.per_node_clicks = "alarm", 500, 200, 4, 1
        args.boot = 2  # the averaged path too, on two bootstrap DAGs
    out = args.out or results_dir(args.quick) / "belief_view.csv"
    with tempfile.TemporaryDirectory() as tmp:
        rows = [r for name in args.networks.split(",") for r in one_network(name.strip(), args, Path(tmp))]
    frame = pd.DataFrame(rows)
    frame["command"] = command_line(__file__, parser, args)
    frame["date"] = time.strftime("%Y-%m-%d")
    atomic_write_frame(frame, out, index=False)
    cols = ["network", "nodes", "treewidth", "figure", "seconds", "max_seconds", "ratio_to_peer", "meets_target"]
    print(frame[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"wrote {out}")
    return frame


if __name__ == "__main__":
    main(sys.argv[1:])
