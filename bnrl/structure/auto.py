"""``bnrl learn``'s default for a continuous table (``method="auto"``): check the linear model, then choose.

The rule, in order (each branch says why in ``params["choice"]``, the one line ``bnrl learn`` prints):

1. **A regime column** (``regimes`` given): the rank learner of branch 4 on the table augmented with one
   context variable per regime (Joint Causal Inference, Mooij et al. 2020: exogenous, no arcs into or among
   them; :func:`bnrl.structure.robust.robust_learn`); the context nodes are dropped from the reported graph and
   their arcs are the regimes' targets (``params["regime_targets"]``).
2. **d <= EXACT_D (12), the linear model holds.** The exact DP (:func:`bnrl.structure.exact.exact_search`)
   under the non-Gaussian score (:mod:`bnrl.scores.nongaussian`; eq. 11 where a node's residuals look
   Gaussian) gives a DAG in seconds at d = 12; its residuals are then checked node by node:

   * **linearity**: Ramsey's RESET (1969): the residual of each node's least-squares fit on its parents
     regressed on the squared and cubed fitted values, an F test at ``0.01 / d`` (Bonferroni);
   * **Gaussianity**: the score's own test (``looks_gaussian``).

   If every node passes linearity, the table is taken as a linear SEM and the answer is an exact optimum:
   with every residual Gaussian, the equal-variance BIC's optimum (``bic_equal``, the identifiable Gaussian
   setting of the paper's benchmark) where its own residual variances lie within a factor
   :data:`EQUAL_VARIANCE_RATIO` of one another; otherwise the non-Gaussian score's optimum itself. This keeps the d = 12 benchmark at the
   score optima the RL search reached there. The equal-variance optimum is then pruned as RLSS_P prunes
   (Sec. 4.2, RL-BIC's step, :func:`bnrl.structure.pruning.prune_by_coefficients`): each node refitted on its
   parents and the arcs with ``|coefficient| <`` :data:`PRUNE_THRESHOLD` (0.3) dropped. BIC's ``log(m) / 2``
   per parameter admits an arc whose likelihood gain passes it by chance (a chi-square(1) above ``log m``:
   probability 0.004 per absent pair at ``m = 5000``), and such an arc's coefficient is near zero. The cut is on
   raw coefficients because the equal-variance model fixes the scale (all noise variances alike; a common
   change of units leaves the coefficients as they are); under the other scores the units are arbitrary and
   nothing is pruned.
3. **d > EXACT_D, the checks say linear-Gaussian.** The order-based search (:func:`bnrl.structure.ordering.
   order_search`, Teyssier & Koller 2005) under the Gaussian BIC (eq. 11, unequal variances): one climb from the
   column order, then the checks of branch 2 on its DAG. If every node passes both (RESET linear, residuals
   Gaussian), :data:`ORDER_RESTARTS` iterated-local-search restarts continue from that DAG, and the
   equal-variance BIC (:func:`~bnrl.structure.ordering.order_search_equal`, from the BIC DAG) is taken where its
   own residual variances lie within :data:`EQUAL_VARIANCE_RATIO` of one another, and pruned, as in branch 2. Eq. 11 is
   score-equivalent and scale-free: a standardised table gives the same DAG, so unlike a continuous
   optimisation such as DAGMA it does not lean on the variance order of raw columns (varsortability,
   Reisach et al. 2021); with unequal variances only the Markov equivalence class is identified, and the DAG
   is one member of it.
4. **Otherwise** (a check failed, the exact DP ran past its time limit): the
   rank-based learner :func:`~bnrl.structure.robust.robust_learn` (nonparanormal ranks, a LiNGAM order,
   regressions along it whose arcs pass a Bonferroni t-test on each half-subsample, the resamples' stable
   arcs), whose cost grows like ``d^3`` and fits ``d = 50, m = 10,000`` within the default time budget. Its
   sparsity comes from the tests' family-wise level and the stability step, not from a penalty on a
   likelihood the data do not follow, which is why the held-out penalty (:mod:`bnrl.structure.sparsity`, a
   choice among BIC multipliers) is not the lever here. Its LiNGAM
   order needs non-Gaussian residuals, which is why linear-Gaussian tables go to branch 3 instead.

The RL searches (``rlss``, ``rlss_p``, ``rlss_cp``) stay available by name; on the d = 12 benchmark they reach
the same optima as branch 2 at many times its time (``bnrl bench structure``; docs/benchmarks.md).
"""

from __future__ import annotations

import math
import time

import networkx as nx
import numpy as np
import pandas as pd
from scipy import stats
from tqdm.auto import tqdm

from bnrl.data import validate_frame
from bnrl.graphs import to_adjacency
from bnrl.scores.linear import BICScore
from bnrl.scores.nongaussian import NonGaussianScore
from bnrl.structure.baselines import LearnResult
from bnrl.structure.exact import ExactSearchTimeout, exact_search
from bnrl.structure.ordering import order_search, order_search_equal
from bnrl.structure.pruning import PRUNE_THRESHOLD, prune_by_coefficients
from bnrl.structure.robust import robust_learn

__all__ = ["AUTO_TIME_BUDGET_S", "EQUAL_VARIANCE_RATIO", "EXACT_D", "ORDER_RESTARTS", "PRUNE_THRESHOLD",
           "auto_learn", "residual_checks"]

#: Largest table the linear branch takes (the non-Gaussian score's exact DP: seconds at d = 12).
EXACT_D = 12
#: Seconds the exact DP of the linear branch may take before the rank learner is used instead.
EXACT_TIME_LIMIT_S = 20.0
#: Residual variances within this factor of one another count as equal (for ``bic_equal``).
EQUAL_VARIANCE_RATIO = 2.0
#: The rank learner's time budget for its resamples in the default learn (it stops with the resamples done).
AUTO_TIME_BUDGET_S = 40.0
RESET_ALPHA = 0.01
#: Iterated-local-search restarts of branch 3's order search once the checks pass (``order_search``'s default).
ORDER_RESTARTS = 20
#: Restarts of branch 3's equal-variance order search (each round of its majorise-minimise runs them).
EQUAL_RESTARTS = 5


def residual_checks(data, graph: nx.DiGraph, score: NonGaussianScore | None = None) -> pd.DataFrame:
    """Per node of ``graph``: its least-squares fit on its parents in ``data``, and the checks of branch 2.

    Columns ``node, parents, reset_p`` (RESET's p-value; NaN for a root, whose fit has no shape to test),
    ``linear`` (``reset_p >= 0.01 / d``), ``gaussian`` (the non-Gaussian score's ``looks_gaussian``) and
    ``residual_var``."""
    frame = validate_frame(data, source="residual check data")
    score = score or NonGaussianScore(frame)
    cols = list(frame.columns)
    x = frame.to_numpy(dtype="float64")
    m, d = x.shape
    rows = []
    for j, v in enumerate(cols):
        parents = sorted(graph.predecessors(v), key=cols.index)
        design = np.column_stack([np.ones(m), *(x[:, cols.index(p)] for p in parents)])
        beta, *_ = np.linalg.lstsq(design, x[:, j], rcond=None)
        fitted = design @ beta
        resid = x[:, j] - fitted
        rss0 = float(resid @ resid)
        p_value = float("nan")
        if parents:
            f = (fitted - fitted.mean()) / (fitted.std() or 1.0)
            aux = np.column_stack([design, f**2, f**3])
            b1, *_ = np.linalg.lstsq(aux, x[:, j], rcond=None)
            r1 = x[:, j] - aux @ b1
            rss1 = float(r1 @ r1)
            dof = m - aux.shape[1]
            if dof > 0 and rss1 > 0:
                stat = ((rss0 - rss1) / 2.0) / (rss1 / dof)
                p_value = float(stats.f.sf(stat, 2, dof))
        rows.append({"node": v, "parents": parents, "reset_p": p_value,
                     "linear": bool(math.isnan(p_value) or p_value >= RESET_ALPHA / d),
                     "gaussian": bool(score.looks_gaussian(v, parents)), "residual_var": rss0 / m})
    return pd.DataFrame(rows)


def auto_learn(data, seed: int = 0, regimes=None, progress: bool = False,
               time_budget_s: float | None = None) -> LearnResult:
    """The default learner of a continuous table (module docstring); ``params["choice"]`` says which branch
    ran and why, ``params["checks"]`` holds :func:`residual_checks`' frame where branch 2 ran its checks.
    ``time_budget_s`` (default :data:`AUTO_TIME_BUDGET_S`) bounds the rank learner's resampling."""
    frame = validate_frame(data, source="continuous table")
    budget = AUTO_TIME_BUDGET_S if time_budget_s is None else time_budget_s
    start = time.perf_counter()
    d = frame.shape[1]
    reason = None
    if regimes is not None:
        reason = ("a regime column: rank learner on the table with one context variable per regime (JCI: "
                  "exogenous, no arcs into them; the regimes' arcs are their targets)")
    elif d > EXACT_D:
        found, reason = _large_gaussian_branch(frame, seed, progress, start)
        if found is not None:
            return found
    else:
        score = NonGaussianScore(frame)
        try:
            found = exact_search(score, time_limit=EXACT_TIME_LIMIT_S)
        except ExactSearchTimeout:
            found = None
            reason = f"the exact search passed {EXACT_TIME_LIMIT_S:g} s: rank learner"
        if found is not None:
            checks = residual_checks(frame, found.graph, score)
            failed = checks[~checks["linear"]]
            if len(failed):
                reason = (f"residuals fail the linearity check (RESET p < {RESET_ALPHA}/d) at {len(failed)} of {d} "
                          "nodes: rank learner")
            else:
                return _linear_branch(frame, found, checks, score, start)
    result = robust_learn(frame, seed=seed, regimes=regimes, progress=progress, time_budget_s=budget)
    used = result.params["threshold_used"]
    held = f"more than {used:.2f} of the resamples" if used < 1 else "every resample"
    choice = (f"{reason} (nonparanormal, LiNGAM order, parents by {result.params['parent_rule']}); arcs held by "
              f"{held} (Scutari & Nagarajan's estimated threshold)"
              + (f"; {result.params['stopped']}" if result.params.get("stopped") else ""))
    seconds = time.perf_counter() - start
    return LearnResult(graph=result.graph, adjacency=result.adjacency, seconds=seconds, method="auto",
                       params={**result.params, "choice": choice, "branch": "robust"}, is_cpdag=False,
                       weights=result.weights)


def _linear_branch(frame, found, checks, score, start) -> LearnResult:
    gaussian = bool(checks["gaussian"].all())
    equal = False
    if gaussian:  # the equal-variance model, judged on its own optimum's residuals
        graph = exact_search(BICScore(frame, variance="equal"), time_limit=EXACT_TIME_LIMIT_S).graph
        var = residual_checks(frame, graph, score)["residual_var"].to_numpy()
        equal = bool(var.max() <= EQUAL_VARIANCE_RATIO * var.min())
    if equal:
        graph = prune_by_coefficients(graph, frame, threshold=PRUNE_THRESHOLD)
        choice = ("residuals linear and Gaussian with equal variances: exact optimum of the equal-variance BIC "
                  f"(bic_equal), arcs with |coefficient| < {PRUNE_THRESHOLD:g} pruned (RLSS_P)")
        name = "bic_equal"
    else:
        graph = found.graph
        what = "Gaussian with unequal variances" if gaussian else "non-Gaussian at some nodes"
        choice = f"residuals linear, {what}: exact optimum of the non-Gaussian score (nongauss; eq. 11 where Gaussian)"
        name = "nongauss"
    seconds = time.perf_counter() - start
    return LearnResult(graph=graph, adjacency=to_adjacency(graph, list(frame.columns)), seconds=seconds,
                       method="auto", params={"choice": choice, "branch": "linear", "score": name, "checks": checks},
                       is_cpdag=False, weights=None)


def _large_gaussian_branch(frame, seed, progress, start):
    """Branch 3: ``(result, None)`` where the checks say linear-Gaussian, else ``(None, the reason for branch 4)``."""
    d, nodes = frame.shape[1], list(frame.columns)
    bic = BICScore(frame)
    with tqdm(total=3, desc="auto learn (Gaussian BIC order search)", unit="stage", disable=not progress,
              leave=False) as bar:
        graph = order_search(nodes, bic, restarts=0, seed=seed)
        checks = residual_checks(frame, graph)
        bar.update()
        bad_lin, bad_gauss = int((~checks["linear"]).sum()), int((~checks["gaussian"]).sum())
        if bad_lin or bad_gauss:
            return None, (f"d = {d} > {EXACT_D}, residuals of the Gaussian BIC order search fail the linearity check "
                          f"(RESET p < {RESET_ALPHA}/d) at {bad_lin} and the Gaussianity check at {bad_gauss} of {d} "
                          "nodes: rank learner")
        graph = order_search(graph, bic, restarts=ORDER_RESTARTS, seed=seed)
        bar.update()
        equal_graph = order_search_equal(graph, BICScore(frame, variance="equal"), restarts=EQUAL_RESTARTS, seed=seed)
        var = residual_checks(frame, equal_graph)["residual_var"].to_numpy()
        bar.update()
    if var.max() <= EQUAL_VARIANCE_RATIO * var.min():
        graph, name = prune_by_coefficients(equal_graph, frame, threshold=PRUNE_THRESHOLD), "bic_equal"
        what = (f"with equal variances: order search under the equal-variance BIC (bic_equal), arcs with "
                f"|coefficient| < {PRUNE_THRESHOLD:g} pruned (RLSS_P)")
    else:
        name = "bic"
        what = "with unequal variances: order search under the Gaussian BIC (bic, eq. 11; a member of its class)"
    choice = f"d = {d} > {EXACT_D}, residuals linear and Gaussian {what}"
    seconds = time.perf_counter() - start
    return LearnResult(graph=graph, adjacency=to_adjacency(graph, nodes), seconds=seconds, method="auto",
                       params={"choice": choice, "branch": "gaussian", "score": name, "checks": checks},
                       is_cpdag=False, weights=None), None
