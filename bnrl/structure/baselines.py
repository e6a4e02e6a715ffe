"""The Sec. 4.2 "traditional method" baselines, learnt through :func:`bnrl.structure.learn.learn`.

Each method is a small adapter over its library; :data:`BASELINES` maps its name to the adapter, and every
adapter returns a :class:`LearnResult` over the data's columns (in column order).

=================  ===========================================================================  ==========
name               what runs                                                                    returns
=================  ===========================================================================  ==========
``pc``             causal-learn ``PC.pc`` (Fisher-z, ``alpha=0.05``, stable)                     CPDAG
``ges``            causal-learn ``GES.ges`` with ``local_score_BIC``                             CPDAG
``hc``             pgmpy ``causal_discovery.HillClimbSearch`` with ``structure_score.BICGauss``  DAG
``k2``             K2 search (Cooper & Herskovits 1992) on bnrl's BIC, one random node order     DAG
``notears``        linear NOTEARS (:mod:`bnrl.structure.notears`), ``lambda1=0.1``              DAG
``icalingam``      ``lingam.ICALiNGAM(random_state=seed)``, ``|w| > 0.3``                         DAG
``directlingam``   ``lingam.DirectLiNGAM(random_state=seed)``, ``|w| > 0.3``                      DAG
``dagma``          ``dagma.linear.DagmaLinear(loss_type="l2")``, ``lambda1=0.02``, ``w_threshold=0.3``  DAG
``exact``          :func:`bnrl.structure.exact.exact_search` on :class:`bnrl.scores.linear.BICScore`    DAG
``obs``            :func:`bnrl.structure.ordering.order_search` (eq. 11) from one random order    DAG
``dagma_mlp``      ``dagma.nonlinear.DagmaNonlinear(DagmaMLP(dims=[d, 10, 1]))``, the package's   DAG
                   defaults (``lambda1=0.02, lambda2=0.005, T=4, w_threshold=0.3``)
``pc_kci``         causal-learn PC with the kernel CI test (KCI), ``alpha=0.05``, on at most       CPDAG
                   ``max_rows`` rows (default 500; KCI costs O(n^3) per test)
=================  ===========================================================================  ==========

Conventions
-----------
* Graphs are read row -> column everywhere (``A[i, j] != 0`` means ``i -> j``). **lingam** stores the
  opposite, ``adjacency_matrix_[i, j]`` = effect of ``j`` on ``i``, so its matrix is transposed here.
  **causal-learn** ``GeneralGraph.graph``: ``G[j, i] = 1, G[i, j] = -1`` is ``i -> j``; ``G[i, j] = G[j, i]
  = -1`` is ``i - j``; ``G[i, j] = G[j, i] = 1`` is ``i <-> j`` (see :func:`general_graph_to_digraph`).
* A CPDAG's undirected edge ``i - j`` is stored as both arcs ``i -> j`` and ``j -> i`` (the
  :mod:`bnrl.graphs` convention; score it with ``structure_metrics(..., undirected="strict"|"lenient")``).
  PC can also return bidirected ``i <-> j`` pairs (conflicting v-structures); they are stored the same way
  (an unoriented adjacency) and counted in ``params["n_bidirected"]``.
* Weighted methods (NOTEARS, DAGMA, both LiNGAMs) keep the edges with ``|w| > w_threshold`` (0.3, the value
  of the NOTEARS / DAGMA papers and of the paper's pruning step) and return those weights in
  ``LearnResult.weights`` (row -> column). If thresholding leaves a cycle (possible for the continuous
  optimisers, whose ``h(W)`` is only ~0), the weakest edges are dropped until the graph is acyclic and the
  threshold used is recorded in ``params["dag_threshold"]``.
* ``seed`` fixes every random choice: K2's node order, FastICA (ICA-LiNGAM), DirectLiNGAM's
  ``random_state``, OBS's start order and restarts; PC, GES, hill climbing, NOTEARS, DAGMA and the exact search are deterministic. The same
  ``(method, data, seed, params)`` always gives the same graph.
* ``seconds`` is the wall time of the search itself (library imports and result conversion excluded).

K2 (its search, node orders and the choice of its cap on parents) is :mod:`bnrl.structure.k2`.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import io
import random
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_bool, check_choice, check_int, check_number, check_type
from bnrl.data import validate_frame
from bnrl.errors import ConfigError, DataError, GraphError
from bnrl.graphs import to_adjacency
from bnrl.scores.linear import VARIANCES, BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.k2 import K2_DEFAULT_MAX_PARENTS, check_order, k2_search, random_orders
from bnrl.structure.notears import notears_linear, single_thread_blas
from bnrl.structure.ordering import order_search, order_search_equal
from bnrl.structure.pruning import PRUNE_THRESHOLD, prune_by_coefficients

__all__ = [
    "BASELINES",
    "NONLINEAR_BASELINES",
    "LearnResult",
    "general_graph_to_digraph",
]

#: Default magnitude threshold for the weighted methods.
W_THRESHOLD = 0.3
#: The nonlinear peers among :data:`BASELINES`.
NONLINEAR_BASELINES: tuple[str, ...] = ("dagma_mlp", "pc_kci")


@dataclass(frozen=True, eq=False)
class LearnResult:
    """A learned graph and how it was obtained.

    ``graph``: DiGraph over the data's columns (column order); a CPDAG's undirected edges are both arcs.
    ``adjacency``: its 0/1 DataFrame (row -> column). ``seconds``: search wall time. ``method``: the
    :data:`BASELINES` name. ``params``: every option used (defaults included) plus what the run chose
    (e.g. K2's ``order``). ``is_cpdag``: True for PC and GES. ``weights``: the weighted adjacency (row ->
    column, thresholded) for NOTEARS / DAGMA / LiNGAM, else None.
    """

    graph: nx.DiGraph
    adjacency: pd.DataFrame
    seconds: float
    method: str
    params: dict[str, Any] = field(default_factory=dict)
    is_cpdag: bool = False
    weights: pd.DataFrame | None = None


# ----------------------------------------------------------------------------------------------------------
# option checks
# ----------------------------------------------------------------------------------------------------------
def _check_seed(seed) -> int:
    return check_int("seed", seed, minimum=0, maximum=2**32 - 1)


def _check_data(data) -> pd.DataFrame:
    check_type("data", data, pd.DataFrame, hint="a pandas DataFrame (samples x variables): wrap it in pd.DataFrame(...)")
    if data.shape[1] < 2:
        raise DataError(
            f"data has {data.shape[1]} column(s); structure learning needs at least 2 variables (columns)"
        )
    return validate_frame(data, source="baseline data")


# ----------------------------------------------------------------------------------------------------------
# conversions
# ----------------------------------------------------------------------------------------------------------
def _empty(nodes: Sequence[Hashable]) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(nodes)
    return g


def general_graph_to_digraph(graph, nodes: Sequence[Hashable]) -> tuple[nx.DiGraph, int]:
    """A causal-learn ``GeneralGraph`` (or its ``.graph`` matrix) as a DiGraph over ``nodes``.

    ``G[j, i] = 1, G[i, j] = -1``: ``i -> j``; ``G[i, j] = G[j, i] = -1``: undirected ``i - j``;
    ``G[i, j] = G[j, i] = 1``: bidirected ``i <-> j``. Undirected and bidirected pairs both become the two
    arcs ``i -> j``, ``j -> i``. Returns the graph and the number of bidirected pairs.

    Raises
    ------
    GraphError
        A non-square matrix, a size that does not match ``nodes``, or any other endpoint combination (circle
        marks of a PAG, a tail or arrow without its partner mark).
    """
    mat = np.asarray(getattr(graph, "graph", graph))
    nodes = list(nodes)
    if mat.ndim != 2 or mat.shape != (len(nodes), len(nodes)):
        raise GraphError(f"expected a {len(nodes)} x {len(nodes)} endpoint matrix, got shape {mat.shape}")
    g = _empty(nodes)
    n_bidirected = 0
    d = len(nodes)
    for i in range(d):
        for j in range(i + 1, d):
            a, b = int(mat[i, j]), int(mat[j, i])
            if (a, b) == (0, 0):
                continue
            if (a, b) == (-1, 1):
                g.add_edge(nodes[i], nodes[j])
            elif (a, b) == (1, -1):
                g.add_edge(nodes[j], nodes[i])
            elif (a, b) in ((-1, -1), (1, 1)):
                g.add_edge(nodes[i], nodes[j])
                g.add_edge(nodes[j], nodes[i])
                n_bidirected += (a, b) == (1, 1)
            else:
                raise GraphError(
                    f"unsupported causal-learn endpoints G[{i},{j}]={a}, G[{j},{i}]={b} between "
                    f"{nodes[i]!r} and {nodes[j]!r}; only tails (-1) and arrows (1) of a (C)PDAG are supported"
                )
    return g, n_bidirected


def _weights_to_dag(
    w: np.ndarray, nodes: Sequence[Hashable], w_threshold: float
) -> tuple[nx.DiGraph, pd.DataFrame, float]:
    """Keep ``|w| > w_threshold`` (row -> column); raise the threshold edge by edge until acyclic."""
    w = np.array(w, dtype="float64")
    np.fill_diagonal(w, 0.0)
    w[np.abs(w) <= w_threshold] = 0.0
    used = float(w_threshold)
    while True:
        g = _empty(nodes)
        for i, j in zip(*np.nonzero(w), strict=True):
            g.add_edge(nodes[i], nodes[j], weight=float(w[i, j]))
        if nx.is_directed_acyclic_graph(g):
            break
        used = float(np.abs(w[w != 0]).min())
        w[np.abs(w) <= used] = 0.0
    return g, pd.DataFrame(w, index=pd.Index(nodes), columns=pd.Index(nodes)), used


class _Clock:
    """Accumulates the wall time spent inside ``with clock:`` blocks."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.used = False

    def __enter__(self):
        self.used = True
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds += time.perf_counter() - self._t0


# ----------------------------------------------------------------------------------------------------------
# registry
# ----------------------------------------------------------------------------------------------------------
#: Method name -> adapter ``(data, seed=0, **params) -> LearnResult``.
BASELINES: dict[str, Callable[..., LearnResult]] = {}


def _baseline(name: str, is_cpdag: bool = False):
    """Register ``fit(frame, seed, clock, **params) -> (graph, weights, extra_params)`` as ``name``."""

    def deco(fit):
        sig = inspect.signature(fit)
        defaults = {k: p.default for k, p in sig.parameters.items() if k not in ("frame", "seed", "clock")}

        @functools.wraps(fit)
        def run(data: pd.DataFrame, seed: int = 0, **params) -> LearnResult:
            unknown = sorted(set(params) - set(defaults))
            if unknown:
                raise ConfigError(
                    f"{name!r} does not take the option(s) {unknown}; its options are "
                    f"{sorted(defaults) or 'none'}"
                )
            frame = _check_data(data)
            seed = _check_seed(seed)
            used = {**defaults, **params}
            clock = _Clock()
            t0 = time.perf_counter()
            graph, weights, extra = fit(frame, seed, clock, **used)
            seconds = clock.seconds if clock.used else time.perf_counter() - t0
            nodes = list(frame.columns)

            return LearnResult(
                graph=graph,
                adjacency=to_adjacency(graph, nodes=nodes),
                seconds=float(seconds),
                method=name,
                params={**used, **extra},
                is_cpdag=is_cpdag,
                weights=weights,
            )

        run.__doc__ = (
            f"Run the {name!r} baseline (see :mod:`bnrl.structure.baselines`).\n\n{fit.__doc__ or ''}"
        )
        BASELINES[name] = run
        return run

    return deco


def _learn_baseline(method: str, data: pd.DataFrame, seed: int = 0, **params) -> LearnResult:
    """Learn a structure from ``data`` with the baseline ``method`` (a :data:`BASELINES` name): the baselines'
    part of :func:`bnrl.structure.learn.learn`.

    Parameters
    ----------
    method
        A name in :data:`BASELINES` (the table in the module docstring: ``pc, ges, hc, k2, notears,
        icalingam, directlingam, dagma, exact, obs``, and the nonlinear peers ``dagma_mlp, pc_kci``).
    data
        ``n x d`` numeric DataFrame (validated by :func:`bnrl.data.validate_frame`; ``d >= 2``).
    seed
        Seed of every random choice (see the module docstring).
    **params
        The method's options (see each adapter in :data:`BASELINES`); unknown names raise.

    Raises
    ------
    ConfigError
        Unknown method (the message lists the valid names), unknown or out-of-range options, bad seed.
    DataError
        Fewer than 2 columns, NaN / inf cells, constant columns, fewer rows than columns, ...
    """
    check_choice("method", method, sorted(BASELINES), hint=f"unknown baseline {method!r}")
    return BASELINES[method](data, seed=seed, **params)


# ----------------------------------------------------------------------------------------------------------
# causal-learn
# ----------------------------------------------------------------------------------------------------------
@_baseline("pc", is_cpdag=True)
def _pc(frame, seed, clock, alpha: float = 0.05, indep_test: str = "fisherz", stable: bool = True):
    """causal-learn PC; options ``alpha`` (0.05), ``indep_test`` (``"fisherz"``), ``stable`` (True)."""
    alpha = check_number("alpha", alpha, above=0, below=1)
    if indep_test not in ("fisherz", "kci", "chisq", "gsq", "mv_fisherz"):
        raise ConfigError(
            f"indep_test must be a causal-learn test name such as 'fisherz', got {indep_test!r}"
        )
    check_bool("stable", stable)
    from causallearn.search.ConstraintBased.PC import pc

    x = frame.to_numpy(dtype="float64")
    with clock, contextlib.redirect_stdout(io.StringIO()):
        cg = pc(x, alpha=alpha, indep_test=indep_test, stable=stable, show_progress=False, verbose=False)
    g, n_bi = general_graph_to_digraph(cg.G, list(frame.columns))
    return g, None, {"n_bidirected": n_bi}


@_baseline("ges", is_cpdag=True)
def _ges(frame, seed, clock, max_parents: int | None = None):
    """causal-learn GES with ``local_score_BIC`` (standard BIC penalty); option ``max_parents`` (None)."""
    max_parents = check_int("max_parents", max_parents, minimum=1, optional=True)
    from causallearn.search.ScoreBased.GES import ges

    x = frame.to_numpy(dtype="float64")
    with clock, contextlib.redirect_stdout(io.StringIO()):
        record = ges(x, score_func="local_score_BIC", maxP=max_parents)
    g, n_bi = general_graph_to_digraph(record["G"], list(frame.columns))
    return g, None, {"n_bidirected": n_bi}


# ----------------------------------------------------------------------------------------------------------
# pgmpy hill climbing
# ----------------------------------------------------------------------------------------------------------
def _deterministic_hill_climb(hill_climb_cls):
    """``HillClimbSearch`` whose candidate moves are visited in a fixed order.

    pgmpy builds the candidate additions from a ``set`` of node pairs, so the order it visits them -- and
    therefore which of two equally good moves wins (``X -> Y`` and ``Y -> X`` always tie under a
    score-equivalent BIC) -- depends on Python's per-process string hashing (``PYTHONHASHSEED``). Sorting the
    generated ``(operation, delta)`` pairs by operation makes ``max`` pick the same move in every process.
    """

    class _SortedHillClimbSearch(hill_climb_cls):
        def _legal_operations_dag(self, *args, **kwargs):
            ops = list(super()._legal_operations_dag(*args, **kwargs))
            return iter(sorted(ops, key=lambda t: (t[0][0], int(t[0][1][0][1:]), int(t[0][1][1][1:]))))

    return _SortedHillClimbSearch


@_baseline("hc")
def _hc(frame, seed, clock, max_indegree: int | None = None, tabu_length: int = 100, epsilon: float = 1e-4):
    """pgmpy HillClimbSearch (add / delete / reverse, tabu list) maximising pgmpy's Gaussian BIC
    (``BICGauss``, "bic-g"; higher is better there), from the empty graph. Options ``max_indegree`` (None),
    ``tabu_length`` (100), ``epsilon`` (1e-4). Columns are renamed ``v0 .. v{d-1}`` for pgmpy (its
    Gaussian scores build statsmodels formulas from the names) and ties between moves are broken in a
    fixed order, so the result does not depend on the process's hash seed."""
    max_indegree = check_int("max_indegree", max_indegree, minimum=1, optional=True)
    tabu_length = check_int("tabu_length", tabu_length, minimum=0)
    epsilon = check_number("epsilon", epsilon, minimum=0)
    from pgmpy.causal_discovery import HillClimbSearch
    from pgmpy.structure_score import BICGauss

    nodes = list(frame.columns)
    safe = frame.set_axis([f"v{i}" for i in range(len(nodes))], axis=1)
    with clock:
        est = _deterministic_hill_climb(HillClimbSearch)(
            scoring_method=BICGauss(safe),
            max_indegree=max_indegree,
            tabu_length=tabu_length,
            epsilon=epsilon,
            return_type="dag",
            show_progress=False,
        ).fit(safe)
    g = _empty(nodes)
    g.add_edges_from((nodes[int(u[1:])], nodes[int(v[1:])]) for u, v in est.causal_graph_.edges())
    return g, None, {}


# ----------------------------------------------------------------------------------------------------------
# K2 (bnrl.structure.k2)
# ----------------------------------------------------------------------------------------------------------
@_baseline("k2")
def _k2(frame, seed, clock, max_parents: int | None = K2_DEFAULT_MAX_PARENTS, order: Sequence | None = None):
    """K2 on bnrl's BIC for ONE node order: ``order`` if given, else ``random_orders(columns, 1, seed)[0]``
    (recorded in ``params["order"]``). Option ``max_parents`` (4; None = no cap)."""
    max_parents = check_int("max_parents", max_parents, minimum=0, optional=True)
    nodes = list(frame.columns)
    order = random_orders(nodes, 1, seed)[0] if order is None else check_order(order, nodes)
    with clock:
        g = k2_search(frame, order, max_parents)
    out = _empty(nodes)
    out.add_edges_from(g.edges)
    return out, None, {"order": list(order)}


# ----------------------------------------------------------------------------------------------------------
# continuous optimisation
# ----------------------------------------------------------------------------------------------------------
@_baseline("notears")
def _notears(frame, seed, clock, lambda1: float = 0.1, w_threshold: float = W_THRESHOLD, max_iter: int = 100):
    """Linear NOTEARS (:func:`bnrl.structure.notears.notears_linear`); options ``lambda1`` (0.1),
    ``w_threshold`` (0.3), ``max_iter`` (100)."""
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    with clock:
        w = notears_linear(
            frame.to_numpy(), lambda1=lambda1, w_threshold=w_threshold, max_iter=max_iter, seed=seed
        )
    g, weights, used = _weights_to_dag(w, list(frame.columns), w_threshold)
    return g, weights, {"dag_threshold": used}


@contextlib.contextmanager
def _seeded_global_rngs(seed: int):
    """Seed Python's and numpy's global generators for the block, then restore their previous states."""
    py_state, np_state = random.getstate(), np.random.get_state()
    random.seed(seed)
    np.random.seed(seed)
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)


@_baseline("dagma")
def _dagma(frame, seed, clock, lambda1: float = 0.02, w_threshold: float = W_THRESHOLD, T: int = 5):
    """DAGMA linear, least squares (``DagmaLinear(loss_type="l2").fit(X, lambda1, w_threshold, T)``);
    options ``lambda1`` (0.02), ``w_threshold`` (0.3), ``T`` (5). Its progress bar is silenced."""
    lambda1 = check_number("lambda1", lambda1, minimum=0)
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    T = check_int("T", T, minimum=1)
    from unittest import mock

    import dagma.linear
    from tqdm.auto import tqdm

    x = frame.to_numpy(dtype="float64").copy()  # DagmaLinear centres X in place
    quiet = functools.partial(tqdm, disable=True)
    with (
        clock,
        single_thread_blas(),
        _seeded_global_rngs(seed),
        mock.patch.object(dagma.linear, "tqdm", quiet),
    ):
        w = dagma.linear.DagmaLinear(loss_type="l2", verbose=False).fit(
            x, lambda1=lambda1, w_threshold=w_threshold, T=T
        )
    g, weights, used = _weights_to_dag(w, list(frame.columns), w_threshold)
    return g, weights, {"dag_threshold": used}


# ----------------------------------------------------------------------------------------------------------
# LiNGAM
# ----------------------------------------------------------------------------------------------------------
def _lingam_result(model, frame, w_threshold):
    # lingam: adjacency_matrix_[i, j] is the effect of j on i (column -> row); bnrl reads row -> column.
    w = np.asarray(model.adjacency_matrix_, dtype="float64").T
    g, weights, used = _weights_to_dag(w, list(frame.columns), w_threshold)
    return (
        g,
        weights,
        {"causal_order": [frame.columns[i] for i in model.causal_order_], "dag_threshold": used},
    )


@_baseline("icalingam")
def _icalingam(frame, seed, clock, w_threshold: float = W_THRESHOLD, max_iter: int = 1000):
    """``lingam.ICALiNGAM(random_state=seed, max_iter)``; edges ``|w| > w_threshold`` (0.3)."""
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    import lingam

    with clock, _seeded_global_rngs(seed):
        model = lingam.ICALiNGAM(random_state=seed, max_iter=max_iter).fit(frame.to_numpy(dtype="float64"))
    return _lingam_result(model, frame, w_threshold)


@_baseline("directlingam")
def _directlingam(frame, seed, clock, w_threshold: float = W_THRESHOLD, measure: str = "pwling"):
    """``lingam.DirectLiNGAM(random_state=seed, measure)``; edges ``|w| > w_threshold`` (0.3)."""
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    if measure not in ("pwling", "kernel", "pwling_fast"):
        raise ConfigError(f"measure must be 'pwling', 'kernel' or 'pwling_fast', got {measure!r}")
    import lingam

    with clock, _seeded_global_rngs(seed):
        model = lingam.DirectLiNGAM(random_state=seed, measure=measure).fit(frame.to_numpy(dtype="float64"))
    return _lingam_result(model, frame, w_threshold)


# ----------------------------------------------------------------------------------------------------------
# exact
# ----------------------------------------------------------------------------------------------------------
@_baseline("exact")
def _exact(
    frame,
    seed,
    clock,
    variance: str = "nonequal",
    max_parents: int | None = None,
    time_limit: float | None = None,
):
    """:func:`bnrl.structure.exact.exact_search` on ``BICScore(data, variance)``; options ``variance``
    (``"nonequal"``), ``max_parents`` (None), ``time_limit`` (None)."""
    with clock:
        res = exact_search(BICScore(frame, variance=variance), max_parents=max_parents, time_limit=time_limit)
    return res.graph.copy(), None, {"score": res.score}


# ----------------------------------------------------------------------------------------------------------
# order-based search
# ----------------------------------------------------------------------------------------------------------
@_baseline("obs")
def _obs(frame, seed, clock, restarts: int = 20, kick: int = 3, variance: str = "nonequal"):
    """Order-based search (Teyssier & Koller 2005; :func:`bnrl.structure.ordering.order_search`) under eq. 11
    from ``random_orders(columns, 1, seed)[0]``: the peer that says what RLSS's start order is worth. Options
    ``restarts`` (20), ``kick`` (3), ``variance``: ``"nonequal"`` (eq. 11, a member of the Markov equivalence
    class) or ``"equal"``: then, from that DAG, the equal-variance BIC's order search
    (:func:`~bnrl.structure.ordering.order_search_equal`, the same ``restarts``) and its arcs with
    ``|coefficient| <`` :data:`~bnrl.structure.pruning.PRUNE_THRESHOLD` pruned, the steps of the default
    learner's equal-variance branch (:mod:`bnrl.structure.auto`): under equal noise variances the DAG itself is
    identified (Peters & Buehlmann 2014), which is what a structure bootstrap of such a table must resample."""
    check_choice("variance", variance, VARIANCES)
    start = random_orders(list(frame.columns), 1, seed=seed)[0]
    with clock:
        graph = order_search(start, BICScore(frame, variance="nonequal"), restarts=restarts, kick=kick, seed=seed)
        if variance == "equal":
            graph = order_search_equal(graph, BICScore(frame, variance="equal"), restarts=restarts, seed=seed)
            graph = prune_by_coefficients(graph, frame, threshold=PRUNE_THRESHOLD)
    return graph, None, {"start_order": list(start), "variance": variance}



# ----------------------------------------------------------------------------------------------------------
# nonlinear peers (Sec 4.2 on nonlinear data)
# ----------------------------------------------------------------------------------------------------------
# ``pc_kci`` subsamples because KCI's Gram matrices make one test cost ``O(n^3)``; the rows are drawn with
# ``numpy.random.default_rng(seed)`` without replacement and ``params["rows_used"]`` records how many.
@_baseline("dagma_mlp")
def _dagma_mlp(frame, seed, clock, lambda1: float = 0.02, lambda2: float = 0.005, T: int = 4,
               hidden: int = 10, w_threshold: float = W_THRESHOLD, max_iter: int = 80000, warm_iter: int = 50000):
    """DAGMA's nonlinear MLP model (Bello et al. 2022) with the package's defaults; options ``lambda1``
    (0.02), ``lambda2`` (0.005), ``T`` (4), ``hidden`` (10), ``w_threshold`` (0.3), ``max_iter`` (80000),
    ``warm_iter`` (50000). The torch seed is ``seed``; its progress bar is silenced."""
    lambda1 = check_number("lambda1", lambda1, minimum=0)
    lambda2 = check_number("lambda2", lambda2, minimum=0)
    T = check_int("T", T, minimum=1)
    hidden = check_int("hidden", hidden, minimum=1)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    warm_iter = check_int("warm_iter", warm_iter, minimum=1)
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    from unittest import mock

    import dagma.nonlinear
    import torch
    from tqdm.auto import tqdm

    x = frame.to_numpy(dtype="float64").copy()
    d = x.shape[1]
    quiet = functools.partial(tqdm, disable=True)
    old_dtype = torch.get_default_dtype()
    try:
        with clock, _seeded_global_rngs(seed), torch.random.fork_rng(devices=[]), \
                mock.patch.object(dagma.nonlinear, "tqdm", quiet):
            torch.manual_seed(seed)
            model = dagma.nonlinear.DagmaMLP(dims=[d, hidden, 1], bias=True, dtype=torch.float64)
            w = dagma.nonlinear.DagmaNonlinear(model, dtype=torch.float64).fit(
                x, lambda1=lambda1, lambda2=lambda2, T=T, w_threshold=w_threshold, max_iter=max_iter,
                warm_iter=warm_iter)
    finally:
        torch.set_default_dtype(old_dtype)  # DagmaNonlinear.fit sets float64 globally
    g, weights, used = _weights_to_dag(np.asarray(w, dtype="float64"), list(frame.columns), w_threshold)
    return g, weights, {"dag_threshold": used}


@_baseline("pc_kci", is_cpdag=True)
def _pc_kci(frame, seed, clock, alpha: float = 0.05, max_rows: int = 500):
    """causal-learn PC with ``indep_test="kci"`` on at most ``max_rows`` rows (a seeded subsample); options
    ``alpha`` (0.05), ``max_rows`` (500)."""
    alpha = check_number("alpha", alpha, above=0, below=1)
    max_rows = check_int("max_rows", max_rows, minimum=10, hint="KCI needs a few dozen rows at least")
    from causallearn.search.ConstraintBased.PC import pc

    x = frame.to_numpy(dtype="float64")
    rows = len(x)
    if rows > max_rows:
        keep = np.sort(np.random.default_rng(seed).choice(rows, size=max_rows, replace=False))
        x, rows = x[keep], max_rows
    with clock, contextlib.redirect_stdout(io.StringIO()), _seeded_global_rngs(seed):
        cg = pc(x, alpha=alpha, indep_test="kci", stable=True, show_progress=False, verbose=False)
    g, n_bi = general_graph_to_digraph(cg.G, list(frame.columns))
    return g, None, {"n_bidirected": n_bi, "rows_used": rows}
