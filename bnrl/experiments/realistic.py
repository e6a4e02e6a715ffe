"""The realistic-table grid: ``bnrl bench structure --generator realistic``.

Each cell draws one table from :func:`bnrl.data.realistic.make_realistic` (``d``, ``n``, a knob setting of
:func:`~bnrl.data.realistic.realistic_knobs`, ``seed``) and runs one method on it, with the defaults a user gets
(the raw table, as ``bnrl learn`` reads it). Methods: ``auto`` (``bnrl learn``'s default), ``auto_regime`` (the
same with the regime labels, ``--regime-column``), the peers ``dagma``, ``directlingam``, ``pc``, ``ges``, and
``empty`` (no arc). A cell records DAG SHD (:func:`bnrl.graphs.structure_metrics`, a CPDAG's undirected edge on a
true arc counting as one error), CPDAG SHD (:func:`cpdag_shd`: both graphs as CPDAGs, one error per pair that
differs), edges (adjacencies), seconds and a status; the default's cells also record the rank learner's resamples
(``resamples``, NaN where another branch ran) and, for ``auto_regime``, how well the regimes' targets (JCI's context
arcs) match the generator's (``target_recall``, ``target_precision``).

A peer is given :data:`PEER_TIME_CAP_S` seconds per cell: it runs in a forked process, and past the cap the cell
records ``status="timeout"`` with NaN SHD (the summary counts them; they are never read as a win for anyone).
The default has no cap here: it bounds itself (``bnrl.structure.auto``). Cells are resumable
(:func:`bnrl.experiments.grid.run_grid`).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_choice
from bnrl.data.realistic import make_realistic
from bnrl.errors import ConfigError
from bnrl.experiments.grid import run_grid
from bnrl.graphs import cpdag, structure_metrics, to_digraph
from bnrl.io import atomic_write_frame
from bnrl.structure.learn import learn

__all__ = ["DEFAULT_CELLS", "PEERS", "REALISTIC_METHODS", "cpdag_of", "cpdag_shd", "realistic_cell",
           "plot_realistic", "realistic_cells", "run_realistic_benchmark", "summarize_realistic", "verdicts"]

#: The peers of the issue's comparison, run on the raw table with their defaults.
PEERS: tuple[str, ...] = ("dagma", "directlingam", "pc", "ges")
REALISTIC_METHODS: tuple[str, ...] = ("auto", "auto_regime", *PEERS, "empty")
#: Seconds a peer may take in one cell.
PEER_TIME_CAP_S = 60.0
#: The shipped grid: (d, n, knob setting) blocks; each runs every method on seeds 0-4.
DEFAULT_CELLS: tuple[tuple[int, int, str], ...] = (
    (10, 1000, "all"), (10, 5000, "all"), (20, 1000, "all"), (20, 5000, "all"), (50, 2000, "all"),
    *((10, 2000, k) for k in ("none", "no_regimes", "no_tails", "no_nonlinear", "no_measurement", "no_log",
                              "no_units")),
)


def cpdag_of(graph) -> nx.DiGraph:
    """The CPDAG (undirected edges as both arcs) of a DAG (pgmpy's ``DAG.to_pdag``); a graph with undirected
    edges (a learner's CPDAG) is returned as it is."""
    g = to_digraph(graph)
    if any(g.has_edge(v, u) for u, v in g.edges) or not nx.is_directed_acyclic_graph(g):
        return g
    return cpdag(g)


def cpdag_shd(est, true) -> int:
    """SHD between the CPDAGs of ``est`` and ``true``: the pairs whose marks differ (missing, extra, a
    direction, or directed against undirected), each once."""
    a, b = cpdag_of(est), cpdag_of(true)
    nodes = list(b.nodes)
    return int(sum((a.has_edge(u, v), a.has_edge(v, u)) != (b.has_edge(u, v), b.has_edge(v, u))
                   for i, u in enumerate(nodes) for v in nodes[i + 1:]))


def _child(method, data, seed, queue):  # pragma: no cover - runs in the forked process
    res = learn(method, data, seed=seed)
    queue.put(list(res.graph.edges))


def _capped(method: str, data: pd.DataFrame, seed: int, cap: float):
    """``(graph, seconds, status)`` of ``method`` in a forked process, or ``(None, cap, "timeout")``."""
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    start = time.perf_counter()
    proc = ctx.Process(target=_child, args=(method, data, seed, queue))
    proc.start()
    try:
        edges = queue.get(timeout=cap)
    except Exception:  # queue.Empty: past the cap (or the child died)
        proc.kill()
        proc.join()
        return None, time.perf_counter() - start, "timeout" if proc.exitcode in (None, -9) else "error"
    proc.join()
    g = nx.DiGraph()
    g.add_nodes_from(data.columns)
    g.add_edges_from(edges)
    return g, time.perf_counter() - start, "ok"


def realistic_cell(cell: dict) -> dict:
    """One (method, d, n, knobs, seed) cell of the grid (module docstring)."""
    ds = make_realistic(d=int(cell["d"]), n=int(cell["n"]), seed=int(cell["seed"]), preset=cell["knobs"])
    method, seed = cell["method"], int(cell["seed"])
    status = "ok"
    extra = {"resamples": float("nan"), "target_recall": float("nan"), "target_precision": float("nan")}
    start = time.perf_counter()
    if method == "empty":
        graph = nx.DiGraph()
        graph.add_nodes_from(ds.data.columns)
    elif method in ("auto", "auto_regime"):
        regimes = ds.regime if method == "auto_regime" and ds.regime.nunique() > 1 else None
        res = learn("auto", ds.data, seed=seed, regimes=regimes)
        graph = res.graph
        extra["resamples"] = res.params.get("n_boot_done", float("nan"))
        if res.params.get("regime_targets") is not None:
            extra.update(_target_scores(res.params["regime_targets"], ds.targets))
    elif method in PEERS:
        graph, _, status = _capped(method, ds.data, seed, float(cell.get("cap_s", PEER_TIME_CAP_S)))
    else:
        raise ConfigError(f"unknown method {method!r}; choose one of {', '.join(REALISTIC_METHODS)}")
    seconds = time.perf_counter() - start
    out = {"shd_empty": ds.dag.number_of_edges(), "seconds": seconds, "status": status, **extra}
    if graph is None:
        return {**out, "shd": float("nan"), "shd_cpdag": float("nan"), "edges": float("nan")}
    m = structure_metrics(graph, ds.dag)
    edges = len({frozenset(e) for e in graph.edges})
    return {**out, "shd": m["shd"], "shd_cpdag": cpdag_shd(graph, ds.dag), "edges": edges}


def _target_scores(found: dict, truth: dict) -> dict:
    """JCI's reported targets (regime -> nodes) against the generator's (regime -> (node, kind)): the share of
    true (regime, node) pairs reported, and the share of reported pairs that are true."""
    true_pairs = {(r, node) for r, (node, _kind) in truth.items()}
    reported = {(r, v) for r, nodes in found.items() for v in nodes}
    hits = len(true_pairs & reported)
    return {"target_recall": hits / len(true_pairs) if true_pairs else float("nan"),
            "target_precision": hits / len(reported) if reported else float("nan")}


def realistic_cells(blocks=DEFAULT_CELLS, methods=REALISTIC_METHODS, seeds=(0, 1, 2, 3, 4),
                    cap_s: float = PEER_TIME_CAP_S) -> list[dict]:
    """Every (block, method, seed) cell; a bad method name is a :class:`ConfigError`."""
    for m in methods:
        check_choice("method", m, REALISTIC_METHODS)
    return [{"d": int(d), "n": int(n), "knobs": k, "method": m, "seed": int(s), "cap_s": float(cap_s)}
            for d, n, k in blocks for s in seeds for m in methods]


def summarize_realistic(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (d, n, knobs, method): median SHD (DAG, CPDAG) and edges over the seeds that finished, the empty
    graph's median SHD, median seconds and its ratio to DAGMA's in the same cell, seeds run and timeouts; for
    the default, the median resamples its rank learner made and, with the regime column, the median recall and
    precision of the regimes' reported targets."""
    keys = ["d", "n", "knobs", "method"]
    ok = frame[frame["status"] == "ok"]
    g = ok.groupby(keys)
    out = pd.DataFrame({"shd": g["shd"].median(), "shd_cpdag": g["shd_cpdag"].median(), "edges": g["edges"].median(),
                        "seconds": g["seconds"].median()})
    for col in ("resamples", "target_recall", "target_precision"):  # the default's; NaN for the others
        if col in ok:
            out[col] = g[col].median()
    out["shd_empty"] = frame.groupby(keys)["shd_empty"].median()
    out["seeds"] = frame.groupby(keys).size()
    out["timeouts"] = frame.groupby(keys)["status"].apply(lambda s: int((s != "ok").sum()))
    out = out.reset_index()
    dagma = out[out.method == "dagma"].set_index(["d", "n", "knobs"])["seconds"]
    out["time_vs_dagma"] = [row.seconds / dagma.get((row.d, row.n, row.knobs), float("nan"))
                            for row in out.itertuples()]
    return out


def verdicts(summary: pd.DataFrame, method: str = "auto") -> pd.DataFrame:
    """Per (d, n, knobs): ``method``'s median SHD beside the empty graph's and the best peer's (peers with every
    seed finished), and whether it is at or below each, for DAG and CPDAG SHD."""
    rows = []
    for (d, n, k), block in summary.groupby(["d", "n", "knobs"]):
        me = block[block.method == method]
        if me.empty:
            continue
        peers = block[block.method.isin(PEERS) & (block.timeouts == 0)]
        row = {"d": d, "n": n, "knobs": k, "shd_empty": float(me.shd_empty.iloc[0])}
        for col in ("shd", "shd_cpdag"):
            ours = float(me[col].iloc[0])
            best = float(peers[col].min()) if len(peers) else float("nan")
            empty = row["shd_empty"]
            row.update({f"{col}_{method}": ours, f"{col}_best_peer": best,
                        f"{col}_best_peer_name": peers.loc[peers[col].idxmin(), "method"] if len(peers) else "",
                        f"{col}_le_empty": ours <= empty, f"{col}_le_best_peer": bool(ours <= best)})
        row["seconds"] = float(me.seconds.iloc[0])
        rows.append(row)
    return pd.DataFrame(rows)


def run_realistic_benchmark(out, blocks=DEFAULT_CELLS, methods=REALISTIC_METHODS, seeds=(0, 1, 2, 3, 4),
                            cap_s: float = PEER_TIME_CAP_S, jobs: int = 1, progress: bool = True) -> pd.DataFrame:
    """Run the grid under ``out`` (``cells/``, ``results.csv``; resumable) and write ``summary.csv`` and
    ``verdicts.csv``; returns the cells' frame."""
    cells = realistic_cells(blocks, methods, seeds, cap_s)
    frame = run_grid(realistic_cell, cells, out, jobs=jobs, progress=progress,
                     priority=lambda c: float(c["d"]) ** 3 * float(c["n"]))
    summary = summarize_realistic(frame)
    atomic_write_frame(summary, Path(out) / "summary.csv", index=False)
    atomic_write_frame(verdicts(summary), Path(out) / "verdicts.csv", index=False)
    return frame


def plot_realistic(summary: pd.DataFrame, axes=None, knobs: str = "all"):
    """Median DAG SHD per method for each (d, n) block of knob setting ``knobs``, the empty graph's as a dashed
    line per block; returns the Axes."""
    import matplotlib.pyplot as plt

    part = summary[summary.knobs == knobs]
    blocks = list(part.groupby(["d", "n"]).groups)
    if axes is None:
        _, axes = plt.subplots(1, len(blocks), figsize=(3.2 * len(blocks), 3.4), squeeze=False)
        axes = axes[0]
    for ax, (d, n) in zip(np.atleast_1d(axes), blocks, strict=False):
        b = part[(part.d == d) & (part.n == n) & (part.method != "empty")]
        ax.bar(b.method, b.shd, color=["C3" if m.startswith("auto") else "C0" for m in b.method])
        ax.axhline(float(b.shd_empty.iloc[0]), color="grey", ls="--", lw=1)
        ax.set_title(f"d={d}, n={n}", fontsize=9)
        ax.tick_params(axis="x", rotation=60, labelsize=8)
    np.atleast_1d(axes)[0].set_ylabel("median SHD (dashed: empty graph)")
    return axes
