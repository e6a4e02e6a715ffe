"""The nonlinear structure grid: learners under the additive score beside the nonlinear peers, on
:func:`bnrl.data.nonlinear.make_nonlinear` data, one cell per (method, d, mechanism, n, seed).

Each cell returns ``shd`` (strict: a CPDAG's undirected edge on a true edge counts as reversed), ``edges``,
``empty_shd`` (the SHD of the empty graph, i.e. the number of true edges), ``tpr``, ``fdr`` and ``seconds``
(the learner's own wall time). Cells seed everything from their parameters, so :func:`bnrl.experiments.grid.run_grid`
resumes a killed sweep with the same result.

Methods (:data:`NONLINEAR_METHODS`, each a ``(learn method, options)`` pair of :func:`bnrl.structure.learn.learn`):
``additive_obs`` / ``additive_cv_obs`` / ``additive_exact`` / ``additive_rlss_p`` (the additive score with BIC's
penalty, or the held-out-chosen multiplier, under the order search, the exact DP, RLSS_P), ``eq11_obs``
(the linear eq. 11 score under the order search), and the peers ``dagma_mlp``, ``notears``, ``pc_kci``,
``directlingam``.
"""

from __future__ import annotations

import pandas as pd

from bnrl.checks import check_choice
from bnrl.data.nonlinear import make_nonlinear
from bnrl.graphs import structure_metrics
from bnrl.scores.additive import AdditiveScore

__all__ = ["NONLINEAR_METHODS", "PEERS", "SLOW_METHODS", "nonlinear_cell", "summarise_nonlinear"]

#: DAGMA-MLP's iterations in the benchmark: 1/50 of the package's defaults (5e4 warm-up, 8e4 final), whose
#: 230,000 full-batch Adam steps do not fit a CPU benchmark on a shared 2-core machine (times in the report);
#: at this budget DAGMA may not have converged, which any table that shows it must say.
DAGMA_BENCH_ITERS = {"warm_iter": 1000, "max_iter": 1600}
#: The costly methods: the benchmark runs them on its first seed(s) and at small d only.
SLOW_METHODS: tuple[str, ...] = ("dagma_mlp", "additive_rlss_p")
#: Method -> (learn method, options).
NONLINEAR_METHODS: dict[str, tuple[str, dict]] = {
    "additive_obs": ("obs", {"score": "additive"}),
    "additive_cv_obs": ("obs", {"score": "additive_cv"}),
    "additive_exact": ("exact", {"score": "additive"}),
    "additive_rlss_p": ("rlss_p", {"score": "additive", "time_budget_s": 20.0}),
    "eq11_obs": ("obs", {}),
    "dagma_mlp": ("dagma_mlp", dict(DAGMA_BENCH_ITERS)),
    "notears": ("notears", {}),
    "pc_kci": ("pc_kci", {"max_rows": 300}),
    "directlingam": ("directlingam", {}),
}
#: The peers (not bnrl's own learners).
PEERS: tuple[str, ...] = ("dagma_mlp", "notears", "pc_kci", "directlingam")


def nonlinear_cell(cell: dict) -> dict:
    """One grid cell: ``method``, ``d``, ``mechanism``, ``n``, ``seed`` (and optional ``edges_per_node``)."""
    from bnrl.structure.learn import learn  # deferred: loads scipy and torch

    check_choice("method", cell["method"], tuple(NONLINEAR_METHODS))
    ds = make_nonlinear(d=cell["d"], n=cell["n"], mechanism=cell["mechanism"],
                        edges_per_node=cell.get("edges_per_node", 1.0), seed=cell["seed"])
    name, options = NONLINEAR_METHODS[cell["method"]]
    result = learn(name, ds.data, seed=cell["seed"], **options)
    m = structure_metrics(result.graph, ds.dag)
    return {"shd": int(m["shd"]), "edges": int(result.graph.number_of_edges()),
            "empty_shd": int(ds.dag.number_of_edges()), "tpr": float(m["tpr"]), "fdr": float(m["fdr"]),
            "seconds": float(result.seconds), "penalty": result.params.get("penalty", float("nan"))}


def summarise_nonlinear(results: pd.DataFrame) -> pd.DataFrame:
    """Per (d, mechanism, method): mean SHD, edges, empty-graph SHD, seconds over seeds, the seed count, and
    the ratio of the method's mean SHD to the best peer's mean SHD in the same (d, mechanism)."""
    keys = ["d", "mechanism", "method"]
    s = results.groupby(keys, sort=False).agg(shd=("shd", "mean"), edges=("edges", "mean"),
                                              empty_shd=("empty_shd", "mean"), seconds=("seconds", "mean"),
                                              seeds=("seed", "nunique")).reset_index()
    peers = s[s["method"].isin(PEERS)].groupby(["d", "mechanism"])["shd"].min().rename("best_peer_shd")
    s = s.merge(peers, on=["d", "mechanism"], how="left")
    s["shd_vs_best_peer"] = s["shd"] / s["best_peer_shd"].where(s["best_peer_shd"] > 0)
    return s


#: The linear basis of :class:`~bnrl.scores.additive.AdditiveScore` (2 knots, degree 1: one centred linear
#: column per parent, ``df ~ 1``): eq. 11 with a penalty multiplier, for :func:`sparsity_case`.
LINEAR_BASIS = {"n_knots": 2, "degree": 1, "ridge": 1e-6}


def sparsity_case(d: int = 10, n: int = 50000, mechanism: str = "gp", edges_per_node: float = 1.0, seed: int = 0,
                  linear: bool = True, restarts: int = 3, grid=None) -> tuple[pd.DataFrame, object]:
    """BIC's optimum against the held-out multiplier's on one (large-``n``, misspecified) dataset.

    ``linear=True`` scores with eq. 11's linear model (:data:`LINEAR_BASIS`), else with the spline score.
    Returns ``(table, selection)``: the table has one row per graph -- ``"BIC (penalty 1)"``, ``"held-out
    penalty"`` (:func:`bnrl.structure.sparsity.select_penalty`, refitted on all rows), with ``linear=True`` also
    ``"additive spline score (BIC)"``, and ``"empty graph"`` -- with ``penalty, edges, shd``; ``selection`` is
    the :class:`~bnrl.structure.sparsity.PenaltySelection`.
    """
    from bnrl.structure.k2 import random_orders  # deferred: loads scipy and torch
    from bnrl.structure.ordering import order_search  # deferred: loads scipy and torch
    from bnrl.structure.sparsity import DEFAULT_GRID, select_penalty  # deferred: loads scipy and torch

    ds = make_nonlinear(d=d, n=n, mechanism=mechanism, edges_per_node=edges_per_node, seed=seed)
    opts = LINEAR_BASIS if linear else {}
    sel = select_penalty(ds.data, grid=DEFAULT_GRID if grid is None else grid, seed=seed, restarts=restarts, **opts)
    start = random_orders(list(ds.data.columns), 1, seed=seed)[0]
    rows = []
    for label, c in (("BIC (penalty 1)", 1.0), ("held-out penalty", sel.penalty)):
        g = order_search(start, AdditiveScore(ds.data, penalty=c, **opts), restarts=restarts, seed=seed)
        rows.append({"graph": label, "penalty": c, "edges": g.number_of_edges(),
                     "shd": int(structure_metrics(g, ds.dag)["shd"])})
    if linear:  # the model that is not misspecified for additive mechanisms, for comparison
        g = order_search(start, AdditiveScore(ds.data), restarts=restarts, seed=seed)
        rows.append({"graph": "additive spline score (BIC)", "penalty": 1.0, "edges": g.number_of_edges(),
                     "shd": int(structure_metrics(g, ds.dag)["shd"])})
    rows.append({"graph": "empty graph", "penalty": float("nan"), "edges": 0, "shd": ds.dag.number_of_edges()})
    return pd.DataFrame(rows), sel


def plot_shd_bars(summary: pd.DataFrame, ax, d: int, mechanism: str) -> None:
    """Mean SHD per method (bars, peers hatched) for one ``(d, mechanism)`` of :func:`summarise_nonlinear`'s
    table, with the empty graph's SHD as a dashed line."""
    s = summary[(summary["d"] == d) & (summary["mechanism"] == mechanism)]
    colours = ["tab:grey" if m in PEERS else "tab:blue" for m in s["method"]]
    bars = ax.bar(range(len(s)), s["shd"], color=colours)
    for bar, m in zip(bars, s["method"], strict=True):
        if m in PEERS:
            bar.set_hatch("//")
    ax.axhline(float(s["empty_shd"].mean()), color="tab:red", ls="--", label="empty graph")
    ax.set_xticks(range(len(s)), s["method"], rotation=60, ha="right")
    ax.set_ylabel("mean SHD (lower is better)")
    ax.set_title(f"d = {d}, {mechanism} mechanisms")
    ax.legend()


def plot_penalty_curve(selection, ax) -> None:
    """Held-out log-likelihood per row against the penalty multiplier (error bars: the paired standard error
    to the best), the edges on a second axis, the chosen multiplier marked."""
    t = selection.table
    ax.errorbar(t["penalty"], t["heldout_loglik"], yerr=t["se"], marker="o", label="held-out log-lik / row")
    chosen = t[t["chosen"]]
    ax.scatter(chosen["penalty"], chosen["heldout_loglik"], s=150, facecolors="none", edgecolors="tab:red",
               label=f"chosen ({selection.rule})", zorder=3)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("penalty multiplier c (c * df * log m; 1 is BIC)")
    ax.set_ylabel("held-out log-likelihood per row")
    twin = ax.twinx()
    twin.plot(t["penalty"], t["edges"], color="tab:green", marker="s", ls=":", label="edges")
    twin.set_ylabel("edges of the training DAG", color="tab:green")
    ax.legend(loc="lower left")
