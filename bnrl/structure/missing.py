"""Structure of a continuous table with missing cells: structural EM under the Gaussian BIC.

The default learner of a complete continuous table (:mod:`bnrl.structure.auto`) needs every cell. With holes
(missing at random), :func:`learn_missing` runs structural EM (Friedman 1997, "Learning belief networks in
the presence of missing values and hidden variables"; Friedman 1998 for the BIC form), specialised to the
linear-Gaussian model, where it is exact and cheap:

* The Gaussian BIC of eq. 11 depends on a table only through its covariance and its row count
  (:meth:`bnrl.scores.linear.BICScore.from_moments`). Its complete-data log-likelihood is linear in the
  sufficient statistics ``sum x`` and ``sum x x^T``, so the *expected* score under a current model
  ``(G_t, theta_t)`` (Friedman's ``Q``) is the BIC evaluated at the expected statistics, which the Gaussian
  E-step gives in closed form (:func:`bnrl.models.lg_missing.expected_moments`).
* Round 0 takes the expected statistics under the unrestricted Gaussian fitted by EM
  (:func:`bnrl.models.lg_missing.em_linear_gaussian` with no DAG: the observed cells' maximum-likelihood
  mean and covariance). Each round then (i) searches the DAG of least expected BIC: the exact DP
  (:func:`bnrl.structure.exact.exact_search`) for ``d <= EXACT_D``, the order search
  (:func:`bnrl.structure.ordering.order_search`, Teyssier & Koller 2005) from the previous DAG beyond, as
  the default learner's linear-Gaussian branches do; the equal-variance BIC's DAG (the identifiable Gaussian
  setting) is taken where its own residual variances lie within
  :data:`~bnrl.structure.auto.EQUAL_VARIANCE_RATIO` of one another, and its arcs with a regression
  coefficient below :data:`~bnrl.structure.auto.PRUNE_THRESHOLD` in size dropped, as :mod:`bnrl.structure.auto`
  does; and
  (ii) refits that DAG's parameters by EM and recomputes the expected statistics under it. Rounds stop when
  the DAG repeats, or after ``max_rounds``.

With missing cells the linearity and Gaussianity checks of the default learner cannot be run on raw
residuals; the table is taken as linear-Gaussian, which is the model EM fits, and ``params["choice"]`` says
so. ``moments="pairwise"`` scores the available-case (pairwise-deletion) covariance once instead, the
test-wise-deletion idea of Kalisch & Buhlmann (2007) / Tu et al. (2019) transferred to a score: valid under
MCAR only, kept as the benchmark's peer (``benchmarks/bench_missing_lg.py``).
"""

from __future__ import annotations

import time

import networkx as nx
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from bnrl.checks import check_choice, check_int
from bnrl.graphs import to_adjacency
from bnrl.scores.linear import BICScore
from bnrl.structure.auto import (
    EQUAL_VARIANCE_RATIO,
    EXACT_D,
    EXACT_TIME_LIMIT_S,
    ORDER_RESTARTS,
    PRUNE_THRESHOLD,
)
from bnrl.structure.baselines import LearnResult
from bnrl.structure.exact import ExactSearchTimeout, exact_search
from bnrl.structure.ordering import order_search, order_search_equal
from bnrl.structure.resampling import DEFAULT_ROWS, bootstrap_rows

__all__ = ["MAX_ROUNDS", "MOMENTS", "bootstrap_missing_dags", "learn_missing"]

#: Structural-EM rounds at most (each: a structure search, then EM on its DAG).
MAX_ROUNDS = 5
#: Where the scored covariance comes from: structural EM (default) or pairwise deletion (the MCAR peer).
MOMENTS: tuple[str, ...] = ("em", "pairwise")


def _search(cov: np.ndarray, n: int, nodes: list, start: nx.DiGraph | None, seed: int) -> tuple[nx.DiGraph, str, float]:
    """The DAG of least BIC on ``(cov, n)``: ``(graph, score name, its score)`` (module docstring, step i)."""
    bic = BICScore.from_moments(cov, n, nodes)
    equal_score = BICScore.from_moments(cov, n, nodes, variance="equal")
    d = len(nodes)
    graph = equal = None
    if d <= EXACT_D:
        try:
            graph = exact_search(bic, time_limit=EXACT_TIME_LIMIT_S).graph
            equal = exact_search(equal_score, time_limit=EXACT_TIME_LIMIT_S).graph
        except ExactSearchTimeout:
            graph = equal = None
    if graph is None:
        graph = order_search(start if start is not None else nodes, bic, restarts=ORDER_RESTARTS, seed=seed)
        equal = order_search_equal(graph, equal_score, restarts=5, seed=seed)
    var = equal_score.graph_rss(equal) / n
    if var.max() <= EQUAL_VARIANCE_RATIO * var.min():
        equal = _prune(equal, cov, nodes)
        return equal, "bic_equal", float(equal_score.score(equal))
    return graph, "bic", float(bic.score(graph))


def _prune(graph: nx.DiGraph, cov: np.ndarray, nodes: list) -> nx.DiGraph:
    """The equal-variance DAG without its arcs whose regression coefficient on ``cov`` (each node refitted on
    its parents) is below :data:`~bnrl.structure.auto.PRUNE_THRESHOLD` in size: the default learner's cut
    (RLSS_P's, Sec. 4.2), here on the expected statistics."""
    pos = {v: k for k, v in enumerate(nodes)}
    out = nx.DiGraph(graph)
    for v in nodes:
        pa = sorted(graph.predecessors(v), key=pos.__getitem__)
        if not pa:
            continue
        idx = [pos[p] for p in pa]
        beta = np.linalg.lstsq(cov[np.ix_(idx, idx)], cov[idx, pos[v]], rcond=None)[0]
        out.remove_edges_from((p, v) for p, b in zip(pa, beta, strict=True) if abs(b) < PRUNE_THRESHOLD)
    return out


def learn_missing(data: pd.DataFrame, seed: int = 0, progress: bool = False, moments: str = "em",
                  max_rounds: int = MAX_ROUNDS, tol: float = 1e-6, max_iter: int = 500) -> LearnResult:
    """A DAG of a continuous table whose NaN cells are missing, by structural EM (module docstring).

    ``params``: ``choice`` (the line ``bnrl learn`` prints), ``score`` (``bic`` or ``bic_equal``),
    ``score_value`` (the expected BIC of the DAG, lower is better), ``rounds``, ``missing_cells``,
    ``em_iterations`` (of the unrestricted Gaussian's EM) and ``moments``. Bad tables (a column entirely
    missing, a pair of columns never observed together) are the errors of
    :func:`bnrl.models.lg_missing.check_missing_frame`. Same seed, same DAG.
    """
    # deferred: loads pyro (bnrl.models.lg_missing's posterior side), which a learn of a complete table never needs
    from bnrl.models.lg_missing import (
        _available_case,
        check_missing_frame,
        em_linear_gaussian,
        expected_moments,
    )

    check_choice("moments", moments, MOMENTS)
    check_int("max_rounds", max_rounds, minimum=1)
    start = time.perf_counter()
    frame = check_missing_frame(data, pairs=True)
    nodes = list(frame.columns)
    values = frame.to_numpy()
    n, d = values.shape
    holes = int(np.isnan(values).sum())
    graph, rounds, em_iter = None, 0, 0
    with tqdm(total=max_rounds if moments == "em" else 1, desc="learn (structural EM, Gaussian BIC)", unit="round",
              disable=not progress, leave=False) as bar:
        if moments == "pairwise":
            _, cov = _available_case(values)
            graph, name, value = _search(cov, n, nodes, None, seed)
            rounds = 1
        else:
            em = em_linear_gaussian(frame, None, tol=tol, max_iter=max_iter, what="structural EM (unrestricted Gaussian)")
            em_iter, mean, cov = em.n_iter, em.mean, em.cov
            for _ in range(max_rounds):
                new, name, value = _search(cov, n, nodes, graph, seed)
                rounds += 1
                bar.update()
                if graph is not None and set(new.edges) == set(graph.edges):
                    break
                graph = new
                if not holes:
                    break
                fit = em_linear_gaussian(frame, graph, tol=tol, max_iter=max_iter, init=(mean, cov),
                                         what="structural EM")
                mean, cov = fit.mean, fit.cov
                sx, sxx, _ = expected_moments(values, mean, cov)
                cov = sxx / n - np.outer(sx / n, sx / n)
    what = {"bic": "the Gaussian BIC (eq. 11, unequal variances; one member of its class)",
            "bic_equal": "the equal-variance BIC (bic_equal; residual variances within a factor "
                         f"{EQUAL_VARIANCE_RATIO:g}; arcs with |coefficient| < {PRUNE_THRESHOLD:g} pruned)"}[name]
    how = "exact optimum" if d <= EXACT_D else "order search"
    if moments == "em":
        choice = (f"{holes} missing cell(s): structural EM (Friedman 1997), {how} of {what} on EM's expected "
                  f"statistics, {rounds} round(s); the table is taken as linear-Gaussian")
    else:
        choice = f"{holes} missing cell(s): {how} of {what} on the pairwise-deletion covariance (valid under MCAR)"
    graph = nx.DiGraph(graph)
    graph.add_nodes_from(nodes)
    return LearnResult(graph=graph, adjacency=to_adjacency(graph, nodes), seconds=time.perf_counter() - start,
                       method="missing", params={"choice": choice, "branch": "missing", "score": name,
                                                  "score_value": value, "rounds": rounds, "missing_cells": holes,
                                                  "em_iterations": em_iter, "moments": moments, "seed": seed},
                       is_cpdag=False, weights=None)


def bootstrap_missing_dags(data: pd.DataFrame, n_boot: int, seed: int = 0, progress: bool = False,
                           rows: str = DEFAULT_ROWS) -> list[nx.DiGraph]:
    """The DAG bootstrap (Friedman, Goldszmidt & Wyner 1999) of a table with missing cells: ``n_boot`` resamples
    of its rows, holes and all, drawn with replacement from one ``default_rng(seed)`` (``rows``:
    :func:`bnrl.structure.resampling.bootstrap_rows`, as drawn or their distinct rows), each learnt by
    :func:`learn_missing` (seed ``seed + k``). Same seed, same DAGs."""
    from bnrl.models.lg_missing import check_missing_frame  # deferred: loads pyro

    check_int("n_boot", n_boot, minimum=1)
    frame = check_missing_frame(data, pairs=True)
    rng = np.random.default_rng(seed)
    dags = []
    for k in tqdm(range(int(n_boot)), desc="structure bootstrap", unit="resample", disable=not progress, leave=False):
        resample = frame.iloc[bootstrap_rows(rng, len(frame), rows)].reset_index(drop=True)
        dags.append(learn_missing(resample, seed=int(seed) + k).graph)
    return dags
