"""Post-search pruning of a DAG (RLSS_P, Sec. 4.2): drop weak regression coefficients, then greedy edge removal.

Sec. 4.2 prunes the RL search's best graph with "the traditional ... pruning method ... The threshold is set to
the default value of 0.3 described in the paper" -- the paper is RL-BIC (Zhu et al. 2020), whose pruning refits
each node's linear regression on its parents and drops the edges whose coefficient is small in absolute value.
Sec. 3.2 adds "a greedy method to remove estimated edges based on regression performance or a score function";
:func:`greedy_edge_removal` is that second step with the bnrl score.

Reading (standardised or raw data?): :func:`prune_by_coefficients` uses the RAW data by default, as RL-BIC
does. The 0.3 threshold is meant for the paper's data, whose weights are drawn with ``|w|`` in ``[0.5, 2]`` and
unit noise: raw least-squares coefficients estimate those weights directly, so 0.3 separates true edges from
spurious ones. Standardised coefficients ``w sd(parent) / sd(child)`` shrink true edges into children with a
large variance (deep nodes of a linear SEM) below 0.3, so they would cut true edges there. Pass
``standardize=True`` for data whose columns have arbitrary units (then the threshold is on the coefficient per
standard deviation of both variables).

Reading (the threshold's side effects): on a search graph whose order is not the generating one (any
graph in a Markov equivalence class of the non-equal-variance BIC, or a wrong order), needed edges can have
small refitted coefficients; the one-shot 0.3 cut then removes them and removal alone can never bring them
back (how far that went on the benchmarks: ``docs/readings.md``). :func:`greedy_edge_removal` therefore takes ``restore=search_graph``: its
greedy step may also put back an edge of the search graph that the cut removed, while the score improves.
:func:`hill_climb` (add / remove / reverse any arc, bnrl's extension beyond the paper) is the local search
that a greedy refinement with the same score reaches from any start.
"""

from __future__ import annotations

from collections.abc import Hashable

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_int, check_number, check_type
from bnrl.data.loading import validate_frame
from bnrl.errors import ConfigError, DataError, NodeMismatchError
from bnrl.graphs import check_dag, to_adjacency
from bnrl.scores.linear import LinearGaussianScore

__all__ = ["PRUNE_MOVES", "greedy_edge_removal", "hill_climb", "prune_by_coefficients", "regression_coefficients"]

#: Values of ``RLSSConfig.prune_moves``: the greedy step after the 0.3 cut (``"order"``:
#: :func:`bnrl.structure.ordering.order_search` in place of cut and greedy step; eq. 11 / GRSS only).
PRUNE_MOVES = ("remove", "remove_restore", "hill_climb", "order")
#: RLSS_P's coefficient cut (Sec. 4.2, RL-BIC's 0.3), which the equal-variance optima are pruned by.
PRUNE_THRESHOLD = 0.3


def _frame(X, nodes: list[Hashable] | None = None) -> pd.DataFrame:
    if isinstance(X, np.ndarray):
        if X.ndim != 2:
            raise DataError(f"X must be a 2-D (samples x variables) array, got shape {X.shape}")
        names = (
            nodes if nodes is not None and len(nodes) == X.shape[1] else [f"X{i}" for i in range(X.shape[1])]
        )
        X = pd.DataFrame(X, columns=pd.Index(names))
    elif not isinstance(X, pd.DataFrame):
        raise DataError(f"X must be a pandas DataFrame or a 2-D numpy array, got {type(X).__name__}")
    return validate_frame(X, source="pruning data")


def regression_coefficients(graph, X, standardize: bool = False) -> pd.DataFrame:
    """Least-squares coefficients (with intercept) of every node on its parents in ``graph``.

    Returns a ``d x d`` DataFrame ``B`` over the data's columns with ``B.loc[p, c]`` the coefficient of parent
    ``p`` in the regression of child ``c`` (0 where ``p -> c`` is not an edge). ``standardize=True`` fits on
    columns scaled to unit standard deviation (see the module docstring for the default, raw data).
    """
    frame = _frame(X)
    g = check_dag(graph)
    nodes = list(frame.columns)
    if set(g.nodes) != set(nodes):
        raise NodeMismatchError(
            f"the graph's nodes {sorted(map(str, g.nodes))[:10]} are not the data's columns "
            f"{[str(c) for c in nodes[:10]]}; pass data whose columns are the graph's nodes"
        )
    x = frame.to_numpy(dtype="float64")
    x = x - x.mean(axis=0)
    if standardize:
        x = x / x.std(axis=0)
    index = {n: i for i, n in enumerate(nodes)}
    coef = np.zeros((len(nodes), len(nodes)))
    for child in nodes:
        parents = [index[p] for p in g.predecessors(child)]
        if not parents:
            continue
        c = index[child]
        beta, *_ = np.linalg.lstsq(x[:, parents], x[:, c], rcond=None)
        coef[parents, c] = beta
    return pd.DataFrame(coef, index=pd.Index(nodes), columns=pd.Index(nodes))


def prune_by_coefficients(graph, X, threshold: float = 0.3, standardize: bool = False) -> nx.DiGraph:
    """Drop every edge whose refitted regression coefficient has ``|coefficient| < threshold`` (RL-BIC, Sec. 4.2).

    Each node is regressed (least squares with intercept) on its parents in ``graph`` and the edges
    ``p -> c`` with ``|B[p, c]| < threshold`` are removed, all at once (one refit, as RL-BIC). Returns a new
    DiGraph over the data's columns; ``graph`` must be a DAG over them. ``standardize``: see the module
    docstring (default raw data, as RL-BIC and the paper's 0.3).
    """
    check_number("threshold", threshold, minimum=0, hint="the paper uses 0.3")
    coef = regression_coefficients(graph, X, standardize=standardize)
    nodes = list(coef.columns)
    keep = np.abs(coef.to_numpy()) >= threshold
    adj = to_adjacency(check_dag(graph), nodes=nodes).to_numpy() != 0
    out = nx.DiGraph()
    out.add_nodes_from(nodes)
    for i, j in zip(*np.nonzero(adj & keep), strict=True):
        out.add_edge(nodes[i], nodes[j])
    return out


def _check_score(score):
    check_type("score", score, LinearGaussianScore, hint="a bnrl BICScore or GRSSScore (lower is better)")
    return score


def _check_steps(max_steps) -> None:
    check_int("max_steps", max_steps, minimum=0, optional=True)


def _digraph(a: np.ndarray, nodes: list) -> nx.DiGraph:
    out = nx.DiGraph()
    out.add_nodes_from(nodes)
    out.add_edges_from((nodes[i], nodes[j]) for i, j in zip(*np.nonzero(a), strict=True))
    return out


def _n_components(a: np.ndarray) -> int:
    from scipy.sparse.csgraph import connected_components

    return int(connected_components(a, directed=True, connection="weak")[0])


def greedy_edge_removal(
    graph, score, max_steps: int | None = None, restore=None, keep_connected: bool = False, log: list | None = None
) -> nx.DiGraph:
    """Remove edges one at a time, each time the one whose removal lowers ``score`` the most, while any does.

    ``score`` is a bnrl score (lower is better; e.g. :class:`~bnrl.scores.linear.BICScore`) over the graph's nodes.
    Every step scores all single-edge moves in one ``score_batch`` call, so the returned DAG's score is
    never above the input's. ``restore``: a DAG over the same nodes that contains ``graph`` (the search graph
    before the threshold cut); its edges missing from the current graph are candidate moves too (put back),
    so a step takes the best removal or restoration (the result stays a subgraph of ``restore``, hence a
    DAG). ``max_steps`` caps the number of moves (``None``: until no move helps).

    ``keep_connected``: a removal that would raise the number of weakly connected components is refused and
    the next-best move taken (Sec. 3.2's "no new subgraphs", :func:`bnrl.structure.arcs.optimise_arcs`).
    ``log``: a list that receives one dict per move decided (``parent, child, action`` ``"remove"`` /
    ``"restore"``, ``accepted``, ``reason``, ``change`` of the score): every move taken, each refused
    removal (once per edge) and the first move that no longer lowers the score.
    """
    _check_score(score)
    _check_steps(max_steps)
    nodes = list(score.nodes)
    a = to_adjacency(check_dag(graph), nodes=nodes).to_numpy() != 0
    allowed = None
    if restore is not None:
        allowed = to_adjacency(check_dag(restore), nodes=nodes).to_numpy() != 0
        if (a & ~allowed).any():
            raise ConfigError("restore must contain every edge of graph (it is the graph before pruning)")
    log = [] if log is None else log

    def note(i, j, accepted, reason, change):
        log.append({"parent": nodes[i], "child": nodes[j], "action": "remove" if a[i, j] else "restore",
                    "accepted": accepted, "reason": reason, "change": float(change)})

    current = float(score.score_batch(a[None])[0])
    refused: set[tuple[int, int]] = set()
    steps = 0
    while max_steps is None or steps < max_steps:
        # the current edges (remove them), and with ``restore`` also its missing edges (put them back)
        flips = np.argwhere(a if allowed is None else allowed)
        if not len(flips):
            break
        cands = np.repeat(a[None], len(flips), axis=0)
        idx = np.arange(len(flips))
        cands[idx, flips[:, 0], flips[:, 1]] = ~a[flips[:, 0], flips[:, 1]]
        values = score.score_batch(cands)
        taken = None
        for best in np.argsort(values, kind="stable"):  # best first; the first index among equal values
            i, j = flips[best]
            if not values[best] < current:
                note(i, j, False, f"score did not improve (the best remaining move changes it by "
                                  f"{values[best] - current:+.4g})", values[best] - current)
                break
            if keep_connected and a[i, j]:
                before, after = _n_components(a), _n_components(cands[best])
                if after > before:
                    if (i, j) not in refused:
                        refused.add((i, j))
                        note(i, j, False, f"would raise the number of weakly connected components from {before} "
                                          f"to {after}", values[best] - current)
                    continue
            taken = best
            note(i, j, True, f"score improved by {current - values[best]:.4g}", values[best] - current)
            break
        if taken is None:
            break
        a = cands[taken]
        current = float(values[taken])
        steps += 1
    return _digraph(a, nodes)


def hill_climb(graph, score, max_steps: int | None = None) -> nx.DiGraph:
    """Greedy local search from ``graph``: each step takes the best single-arc addition, removal or reversal
    that keeps the graph a DAG, while one lowers ``score`` (bnrl's extension of Sec 3.2's greedy step).

    Legality comes from the reachability of the current DAG (networkx): ``i -> j`` may be added iff ``j``
    does not reach ``i``; ``i -> j`` may be reversed iff ``i`` reaches ``j`` only through that arc. All
    candidate moves of a step are scored in one ``score_batch`` call. Returns the local optimum reached
    (``max_steps`` caps the moves).
    """
    _check_score(score)
    _check_steps(max_steps)
    nodes = list(score.nodes)
    a = to_adjacency(check_dag(graph), nodes=nodes).to_numpy() != 0
    d = len(nodes)
    current = float(score.score_batch(a[None])[0])
    steps = 0
    while max_steps is None or steps < max_steps:
        g = nx.from_numpy_array(a.astype(np.int8), create_using=nx.DiGraph)
        closure = nx.transitive_closure_dag(g)
        reach = nx.to_numpy_array(closure, nodelist=range(d), weight=None) != 0
        add = ~a & ~a.T & ~reach.T
        np.fill_diagonal(add, False)
        moves = [(i, j, 1) for i, j in np.argwhere(add)] + [(i, j, 0) for i, j in np.argwhere(a)]
        for i, j in np.argwhere(a):
            g.remove_edge(i, j)
            if not nx.has_path(g, i, j):
                moves.append((i, j, 2))
            g.add_edge(i, j)
        if not moves:
            break
        m = np.asarray(moves)
        cands = np.repeat(a[None], len(m), axis=0)
        k = np.arange(len(m))
        cands[k, m[:, 0], m[:, 1]] = m[:, 2] == 1
        rev = m[:, 2] == 2
        cands[k[rev], m[rev, 1], m[rev, 0]] = True
        values = score.score_batch(cands)
        best = int(np.argmin(values))
        if not values[best] < current - 1e-9 * max(1.0, abs(current)):
            break
        a = cands[best]
        current = float(values[best])
        steps += 1
    return _digraph(a, nodes)
