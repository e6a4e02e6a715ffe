"""Scaling: the RL structure search at d = 20, 50, 100 against DAGMA and random-restart order search.

The generator is Sec 4.2's (linear SEM, weights +-[0.5, 2], n = 5000) with edge probability
``degree / (d - 1)``, so the expected degree (in + out) is ``degree`` (default 3, inside the issue's 3-4). The
RL methods run with the defaults a user gets (RLSSConfig: at most 3,000 iterations, patience 500,
``search="auto"``: graphs below 20 variables, orders from 20 on) under the identifiable score of each noise
(``bic_equal`` on Gaussian, ``nongauss`` on non-Gaussian data). ``rlss`` is the search's own graph (for
orders: the best sampled order climbed by the order search, ``RLSSConfig.order_polish``), ``rlss_p`` adds
Sec 4.2's cut (0.3 threshold and greedy removal), ``rlss_cp`` the arc judges; the three share one search per
dataset. ``orders_restart`` is the peer given the same wall time: order search from random orders, restarted
for as long as ``rlss_p`` took on that dataset, with the same cut
(:func:`bnrl.experiments.structure.order_restart_cell`; ``shd_search`` is its SHD before the cut).

Every (method, d, noise, seed) cell runs in its own process, never two RL cells of one dataset at once (they
share its search checkpoint); one that passes ``--timeout`` seconds is killed and recorded as ``status =
timeout``. Finished cells are written atomically to ``OUT/cells/<key>.json`` and skipped on a re-run; a
timed-out cell is retried only with a larger ``--timeout``, a failed one always.
Writes ``OUT/results.csv`` and prints SHD (with the empty graph's), seconds, and each method's time as a ratio
to DAGMA's in the same run. For the order search it also writes ``OUT/attribution.csv``, which part finds
what (:func:`attribution`): the SHD of the RL policy's best sampled order's DAG (``shd_order``), after the
polish's climb (``shd_polish``, RLSS's output), after the 0.3 cut (RLSS_P) and the judges (RLSS_CP), with the
search's and the polish's seconds; the peer's ``shd_search`` / ``shd`` / ``climbs`` sit beside them.

Usage: ``python benchmarks/bench_scaling.py [--d 20 50 100] [--seeds 0] [--noises gaussian nongaussian]
[--methods rlss rlss_p rlss_cp dagma orders_restart] [--timeout 1800] [--iterations N] [--patience N|off]
[--rl-budget S] [--search auto|graphs|orders] [--jobs 2] [--ship [--note TEXT]]``; ``--quick`` is the smoke run.
``--ship`` also writes ``data/results/scaling_summary.csv`` (one row per cell) and
``data/results/scaling_attribution.csv`` with the command, date and machine (:mod:`bnrl.experiments.shipped`).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.experiments import cell_key
from bnrl.experiments.structure import order_restart_cell, structure_cell
from bnrl.io import atomic_write_frame, atomic_write_text

METHODS = ["rlss", "rlss_p", "rlss_cp", "dagma", "orders_restart"]
OTHERS = ["rlss_hc", "pc", "ges", "hc", "k2", "notears", "icalingam", "directlingam", "exact", "obs"]
RL = ("rlss", "rlss_p", "rlss_hc", "rlss_cp")
PEER = "orders_restart"
#: Columns of results.csv kept in the shipped summary (``--ship``).
SHIPPED_COLUMNS = ("method", "d", "noise", "seed", "n", "edge_prob", "status", "shd", "shd_empty", "nnz", "seconds",
                   "n_iter", "stopped_early", "search", "search_score", "shd_search", "climbs", "budget_s", "params")


def _key(cell: dict) -> str:
    """The cell's file name; the peer's time budget (RLSS_P's measured time) is not part of it."""
    return cell_key({k: v for k, v in cell.items() if k != "budget_s"})


def _dataset(cell: dict) -> tuple:
    return cell["d"], cell["noise"], cell["seed"], cell["n"], cell["edge_prob"]


def _child(cell: dict, queue) -> None:
    try:
        fn = order_restart_cell if cell["method"] == PEER else structure_cell
        queue.put({"status": "ok", **fn(cell)})
    except Exception as err:  # recorded, not raised: one failing method must not stop the study
        queue.put({"status": f"error: {type(err).__name__}: {str(err)[:300]}"})


def run_cells(cells: list[dict], out: Path, timeout: float, jobs: int, report_only: bool = False) -> pd.DataFrame:
    folder = out / "cells"
    folder.mkdir(parents=True, exist_ok=True)
    if report_only:  # the cells finished so far, nothing run
        done = [folder / f"{_key(c)}.json" for c in cells]
        rows = [json.loads(p.read_text()) for p in done if p.exists()]
        return pd.DataFrame(rows) if rows else pd.DataFrame(columns=["method", "d", "noise", "seed", "status"])
    todo = []
    for cell in cells:
        path = folder / f"{_key(cell)}.json"
        if path.exists():
            old = json.loads(path.read_text())
            if old["status"] == "ok" or (old["status"] == "timeout" and old["timeout"] >= timeout):
                continue  # done, or timed out under this limit already; an error is retried
        todo.append(cell)
    ctx = mp.get_context("spawn")
    running: list[tuple[dict, mp.Process, mp.Queue, float]] = []
    while todo or running:
        while todo and len(running) < jobs:
            # one RL cell per dataset at a time: the later ones resume the first one's search checkpoint
            busy = {_dataset(c) for c, *_ in running if c["method"] in RL}
            cell = next((c for c in todo if c["method"] not in RL or _dataset(c) not in busy), None)
            if cell is None:
                break
            todo.remove(cell)
            queue = ctx.Queue()
            proc = ctx.Process(target=_child, args=(cell, queue), daemon=True)
            proc.start()
            running.append((cell, proc, queue, time.perf_counter()))
        time.sleep(0.5)
        for item in list(running):
            cell, proc, queue, t0 = item
            elapsed = time.perf_counter() - t0
            row = None
            if not queue.empty():
                row = queue.get()
                proc.join()
            elif not proc.is_alive():
                row = {"status": f"error: exit code {proc.exitcode}"}
            elif elapsed > timeout:
                proc.kill()
                proc.join()
                row = {"status": "timeout"}
            if row is None:
                continue
            running.remove(item)
            row = {**cell, **row, "wall_seconds": elapsed, "timeout": timeout}
            atomic_write_text(folder / f"{_key(cell)}.json", json.dumps(row, default=str, indent=1))
            print(f"{cell['method']:>12} d={cell['d']} {cell['noise']:<11} seed={cell['seed']}: "
                  f"{row['status']} SHD={row.get('shd', '-')} {elapsed:.0f}s", flush=True)
    frame = pd.DataFrame([json.loads((folder / f"{_key(c)}.json").read_text()) for c in cells])
    atomic_write_frame(frame, out / "results.csv", index=False)
    return frame


def attribution(out: Path, frame: pd.DataFrame) -> pd.DataFrame:
    """Which part finds what, per (d, noise, seed) searched over orders: read from the shared search checkpoint
    (``OUT/searches``) the policy's best order's DAG before and after the polish, scored against the truth."""
    import networkx as nx

    from bnrl.experiments.structure import benchmark_data
    from bnrl.graphs import structure_metrics
    from bnrl.structure.rlss_core import read_search

    rows = []
    ok = frame[frame.status == "ok"] if len(frame) else frame
    for (d, noise, seed, n, p), _ in ok[ok.method.isin(RL)].groupby(["d", "noise", "seed", "n", "edge_prob"]):
        for path in sorted((out / "searches").glob(f"{noise}_{int(seed)}_*_{int(d)}_{int(n)}_{float(p)}.pt")):
            state = read_search(path)
            if "order_edges" not in state:
                continue  # a graph search, or one made before the polish existed
            truth = benchmark_data(noise, int(seed), d=int(d), n=int(n), edge_prob=float(p)).dag
            nodes = list(truth.nodes)

            def shd(edges, nodes=nodes, truth=truth) -> int:
                g = nx.DiGraph([(nodes[a], nodes[b]) for a, b in edges])
                g.add_nodes_from(nodes)
                return int(structure_metrics(g, truth)["shd"])

            cell = ok[(ok.d == d) & (ok.noise == noise) & (ok.seed == seed)].set_index("method")
            get = lambda m, col, cell=cell: cell.at[m, col] if m in cell.index and col in cell else None  # noqa: E731
            rows.append({"d": d, "noise": noise, "seed": seed, "n_iter": state["iteration"],
                         "shd_order": shd(state["order_edges"]), "shd_polish": shd(state["graph_edges"]),
                         "shd_rlss_p": get("rlss_p", "shd"), "shd_rlss_cp": get("rlss_cp", "shd"),
                         "search_seconds": state["seconds"] - state.get("polish_seconds", 0.0),
                         "polish_seconds": state.get("polish_seconds"),
                         "peer_shd_search": get(PEER, "shd_search"), "peer_shd": get(PEER, "shd"),
                         "peer_climbs": get(PEER, "climbs"), "shd_empty": truth.number_of_edges()})
    table = pd.DataFrame(rows)
    if len(table):
        atomic_write_frame(table, out / "attribution.csv", index=False)
    return table


def _table(frame: pd.DataFrame, value: str, title: str) -> None:
    if value in frame and frame[value].notna().any():
        print(f"{title}:")
        print(frame.pivot_table(index="method", columns=["d", "noise"], values=value, aggfunc="median").round(2)
              .to_string())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d", type=int, nargs="+", default=[20, 50, 100])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--noises", nargs="+", default=["gaussian", "nongaussian"])
    parser.add_argument("--methods", nargs="+", default=METHODS, choices=METHODS + OTHERS)
    parser.add_argument("--degree", type=float, default=3.0)
    parser.add_argument("--n", type=int, default=5000)
    parser.add_argument("--timeout", type=float, default=1800.0)
    parser.add_argument("--iterations", type=int, default=None, help="RLSS iterations (default: RLSSConfig's)")
    parser.add_argument("--rl-budget", type=float, default=None,
                        help="seconds of RL search per (d, noise, seed) (default: none, the user's default)")
    parser.add_argument("--patience", default="default",
                        help="RLSS early stopping: an integer, 'off' (all --iterations) or 'default' (RLSSConfig's)")
    parser.add_argument("--search", default="auto", choices=["auto", "graphs", "orders"],
                        help="RLSSConfig.search (default auto: orders from 20 variables on)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="default results/scaling (quick: results/quick/)")
    parser.add_argument("--report-only", action="store_true", help="print the tables of the cells done so far")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_rlss_orders.py)")
    parser.add_argument("--ship", action="store_true",
                        help="also write data/results/scaling_summary.csv and scaling_attribution.csv")
    parser.add_argument("--note", default=None, help="--ship: a note kept in the shipped files' header (e.g. the load)")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "scaling"
    if args.quick:
        args.d, args.noises, args.methods, args.iterations, args.timeout, args.jobs, args.n, args.search = \
            [6], ["gaussian"], ["rlss_p", "dagma", PEER], 20, 200.0, 1, 500, "orders"
    cells, peers = [], []
    for d in args.d:
        for noise in args.noises:
            for seed in args.seeds:
                for method in args.methods:
                    cell = {"method": method, "noise": noise, "seed": seed, "d": d, "n": args.n,
                            "edge_prob": round(args.degree / (d - 1), 6), "optimum_time_limit": 300.0,
                            "optimum_dir": str(args.out / "optima")}
                    if method in RL:
                        params = {} if args.rl_budget is None else {"time_budget_s": args.rl_budget}
                        if args.search != "auto":
                            params["search"] = args.search
                        cell |= {"search_dir": str(args.out / "searches"), "params": params}
                        if args.iterations is not None:
                            cell["iterations"] = args.iterations
                        if args.patience != "default":
                            cell["patience"] = None if args.patience == "off" else int(args.patience)
                    (peers if method == PEER else cells).append(cell)
    # the searches first (the first RL method of each d/noise/seed saves the one the others resume)
    first_rl = next((m for m in args.methods if m in RL), None)
    cells.sort(key=lambda c: (c["method"] != first_rl, c["method"] not in RL, c["d"]))
    frame = run_cells(cells, args.out, args.timeout, args.jobs, args.report_only) if cells else pd.DataFrame()
    if peers:  # the peer's budget: RLSS_P's wall time on the same dataset in this run
        times = {} if frame.empty else {
            (r.d, r.noise, r.seed): r.seconds for r in frame[(frame.method == "rlss_p") & (frame.status == "ok")]
            .itertuples()}
        for cell in peers:
            cell["budget_s"] = float(times.get((cell["d"], cell["noise"], cell["seed"]), args.rl_budget or 60.0))
        frame = pd.concat([frame, run_cells(peers, args.out, args.timeout, args.jobs, args.report_only)],
                          ignore_index=True)
        if not args.report_only:
            atomic_write_frame(frame, args.out / "results.csv", index=False)
    ok = frame[frame.status == "ok"]
    print(frame.pivot_table(index="method", columns=["d", "noise"], values="status",
                            aggfunc=lambda s: f"{(s == 'ok').sum()}/{len(s)}").to_string())
    if len(ok):
        _table(ok, "shd", "SHD (median)")
        _table(ok, "shd_empty", "the empty graph's SHD (median, same datasets)")
        _table(ok[ok.method == PEER], "shd_search", f"{PEER}: SHD before the polish (median)")
        _table(ok[ok.method == PEER], "climbs", f"{PEER}: climbs from random orders in RLSS_P's time")
        _table(ok[ok.method.isin(RL)], "n_iter", "RL iterations done (median)")
        secs = ok.pivot_table(index="method", columns=["d", "noise"], values="seconds", aggfunc="median")
        print("seconds (median):")
        print(secs.round(1).to_string())
        if "dagma" in secs.index:
            print("seconds / DAGMA's (same run):")
            print((secs / secs.loc["dagma"]).round(2).to_string())
        parts = attribution(args.out, frame)
        if len(parts):
            print("which part finds what (SHD: the policy's best order, + polish, + 0.3 cut, + judges; the peer):")
            print(parts.round(1).to_string(index=False))
        if args.ship and not args.quick:
            from bnrl.experiments.shipped import write_shipped

            cols = [c for c in SHIPPED_COLUMNS if c in frame]
            command = command_line(__file__, parser, args)
            print("shipped:", write_shipped(frame[cols], "scaling_summary", command, note=args.note))
            if len(parts):
                print("shipped:", write_shipped(parts, "scaling_attribution", command, note=args.note))


if __name__ == "__main__":
    main()
