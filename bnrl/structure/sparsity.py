"""Sparsity that survives misspecification: the BIC penalty multiplier chosen on held-out likelihood.

At large ``m`` BIC's ``log m`` per parameter is tiny beside the likelihood gain of any parent that improves
the fit of a misspecified model (a spline basis too coarse for the mechanism, a non-additive mechanism, a
linear model of a nonlinear one): such gains grow like ``m``, so the BIC optimum fills up with edges.

Choice (of the issue's three: extended BIC, a held-out multiplier, stability selection). Extended BIC adds
``2 gamma log C(d-1, |P|)`` per node, a term that does not grow with ``m``, so it cannot outgrow gains that
do; stability selection over bootstraps keeps an edge whose gain is real in the population however
spurious it is causally, and such edges are exactly as stable as true ones at large ``m``. We take the
multiplier ``c`` of the penalty ``c * df * log m`` (:class:`bnrl.scores.additive.AdditiveScore`'s
``penalty``) on held-out likelihood with the one-standard-error rule (Breiman et al. 1984; Hastie et al.,
ESL 7.10):

1. split the rows once (``numpy.random.default_rng(seed)``) into a training part and a held-out part
   (``test_fraction``);
2. for each ``c`` in ``grid``, learn a DAG on the training part under the score with penalty ``c`` (order
   search from a seeded random order) and compute each held-out row's Gaussian log-likelihood under the fitted
   network (each node: its ridge-spline prediction from its parents, residual variance ``RSS_i / m_train``);
3. let ``c*`` maximise the mean held-out log-likelihood; choose the LARGEST ``c`` whose mean is within one
   standard error of ``c*``'s, the standard error being that of the per-row differences to ``c*`` (paired).

The sparsest graph that predicts as well as the best, within noise, is what this buys; it is measured, not
assumed: :func:`select_penalty` returns the whole curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_int, check_number
from bnrl.data.loading import as_data_frame
from bnrl.errors import ConfigError
from bnrl.scores.additive import AdditiveScore
from bnrl.structure.k2 import random_orders
from bnrl.structure.ordering import order_search

__all__ = ["DEFAULT_GRID", "PenaltySelection", "heldout_loglik", "select_penalty"]

#: The multipliers tried by default (1 is BIC).
DEFAULT_GRID: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
RULES: tuple[str, ...] = ("1se", "best")


@dataclass(frozen=True, eq=False)
class PenaltySelection:
    """``penalty``: the chosen multiplier; ``table``: one row per tried multiplier with ``penalty, edges,
    heldout_loglik`` (mean per held-out row), ``se`` (standard error of the paired difference to the best)
    and ``chosen``; ``rule``: ``"1se"`` or ``"best"``; ``graphs``: the training DAG of each multiplier."""

    penalty: float
    table: pd.DataFrame
    rule: str
    graphs: dict


def heldout_loglik(score, graph: nx.DiGraph, test: pd.DataFrame) -> np.ndarray:
    """Per-row Gaussian log-likelihood of ``test`` under ``graph`` fitted by ``score`` (an
    :class:`~bnrl.scores.additive.AdditiveScore` on the training rows): the sum over nodes of
    ``log N(x_i; f_i(x_pa), RSS_i / m)`` with ``f_i`` the ridge-spline fit."""
    m = score.n_samples
    total = np.zeros(len(test))
    for node in score.nodes:
        parents = sorted(graph.predecessors(node), key=score.nodes.index)
        rss, _ = score.local_fit(node, parents)
        var = rss / m
        resid = test[node].to_numpy(dtype="float64") - score.predict(node, parents, test)
        total += -0.5 * (math.log(2.0 * math.pi * var) + resid**2 / var)
    return total


def select_penalty(data, grid=DEFAULT_GRID, test_fraction: float = 0.3, rule: str = "1se", seed: int = 0,
                   restarts: int = 5, **score_options) -> PenaltySelection:
    """Choose the penalty multiplier of the additive score on held-out likelihood (module docstring).

    ``data``: the continuous frame; ``grid``: multipliers ``>= 0`` to try (at least one); ``test_fraction``:
    share of rows held out, in ``(0, 1)``, leaving at least 20 rows on each side; ``rule``: ``"1se"``
    (default) or ``"best"`` (the argmax); ``restarts``: the order search's restarts per multiplier;
    ``score_options``: ``n_knots``, ``degree``, ``ridge`` of :class:`~bnrl.scores.additive.AdditiveScore`.
    """
    frame = as_data_frame(data, name="data", purpose="penalty selection", source="penalty data")
    try:
        grid = [float(c) for c in grid]
    except (TypeError, ValueError) as err:
        raise ConfigError(f"grid={grid!r} must be a sequence of numbers (penalty multipliers, e.g. 1, 2, 4)") from err
    if not grid:
        raise ConfigError("grid is empty; pass at least one penalty multiplier, e.g. (1, 2, 4, 8)")
    for c in grid:
        check_number("grid value", c, minimum=0, hint="penalty multipliers are >= 0 (1 is BIC)")
    grid = sorted(set(grid))
    check_number("test_fraction", test_fraction, above=0, below=1, hint="e.g. 0.3")
    check_choice("rule", rule, RULES)
    seed = check_int("seed", seed, minimum=0)
    restarts = check_int("restarts", restarts, minimum=0)
    if "penalty" in score_options:
        raise ConfigError("select_penalty chooses penalty itself; drop penalty=")
    m = len(frame)
    n_test = int(round(test_fraction * m))
    if n_test < 20 or m - n_test < 20:
        raise ConfigError(f"test_fraction={test_fraction} of {m} rows leaves {n_test} held out and {m - n_test} "
                          "to train; each needs at least 20 rows (use more data or another fraction)")
    perm = np.random.default_rng(seed).permutation(m)
    test, train = frame.iloc[np.sort(perm[:n_test])], frame.iloc[np.sort(perm[n_test:])]
    start = random_orders(list(frame.columns), 1, seed=seed)[0]
    rows, graphs, lls = [], {}, []
    for c in grid:
        score = AdditiveScore(train, penalty=c, **score_options)
        g = order_search(start, score, restarts=restarts, seed=seed)
        ll = heldout_loglik(score, g, test)
        graphs[c] = g
        lls.append(ll)
        rows.append({"penalty": c, "edges": g.number_of_edges(), "heldout_loglik": float(ll.mean())})
    means = np.array([r["heldout_loglik"] for r in rows])
    best = int(np.argmax(means))
    se = np.array([float(np.std(ll - lls[best], ddof=1) / math.sqrt(n_test)) for ll in lls])
    if rule == "best":
        chosen = best
    else:
        ok = np.flatnonzero(means >= means[best] - se)
        chosen = int(ok.max())
    table = pd.DataFrame(rows)
    table["se"] = se
    table["chosen"] = np.arange(len(grid)) == chosen
    return PenaltySelection(penalty=grid[chosen], table=table, rule=rule, graphs=graphs)
