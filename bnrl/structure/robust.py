"""A structure learner for continuous tables that break the linear-Gaussian model: ranks, a LiNGAM order,
sparse regressions and the bootstrap's stable arcs.

Measured tables are heavy-tailed, bent by monotone nonlinearities, recorded in arbitrary units or on a log
scale, pooled over regimes and measured with error (:mod:`bnrl.data.realistic`). :func:`robust_learn` meets
each of these with a standard step:

1. **Nonparanormal transform** (Liu, Lafferty & Wasserman 2009, JMLR 10:2295): each column becomes
   ``Phi^-1(rank / (m + 1))``. Any monotone marginal distortion (units, a log scale, a saturating sensor) and
   any heavy tail is gone; what is left is the dependence between the columns' ranks.
2. **A causal order by DirectLiNGAM** (Shimizu et al. 2011, JMLR 12:1225) with the pairwise likelihood-ratio
   measure (Hyvarinen & Smith 2013, JMLR 14:111): the variable whose regressions on the others leave residuals
   most independent of it comes first; it is regressed out and the search repeats. Step ``k`` scores all
   ``k x k`` pairs at once (one array of ``k x k x m`` residuals), so the order costs ``O(d^3 m)`` array
   operations rather than ``d^3`` Python calls; on at most ``max_rows`` rows per resample (a seeded
   subsample), which keeps ``d = 50`` within seconds.
3. **Parents by regression along the order, with an effect-size floor**: each node on the nodes before it
   (least squares on standardised columns), arcs with standardised coefficient ``|w| <= w_threshold`` (0.3,
   the threshold of NOTEARS, DAGMA and the paper's pruning) dropped, the rest refitted and cut once more. A test at
   large ``m`` keeps any non-zero partial correlation, including those that measurement error on a mediator
   creates (``X -> Y -> Z`` with ``Y`` measured noisily leaves ``X`` and ``Z`` dependent given the measured
   ``Y``); the floor asks for an effect a user would act on.
4. **Stability** (Friedman, Goldszmidt & Wyner 1999; Meinshausen & Buehlmann 2010): steps 2-3 on ``n_boot``
   resamples; the reported DAG keeps the arcs present (either way) in at least ``strength_threshold`` of them,
   in their majority direction, strongest first, skipping any that would close a cycle; every arc's strength
   and direction share are returned as ``params["arc_strength"]`` (:func:`bnrl.structure.bootstrap.arc_strength`'s
   columns), the dropped ones included.

Regimes (``regimes``: one label per row, from ``bnrl learn --regime-column``) are used as Joint Causal
Inference does (Mooij, Magliacane & Claassen 2020, JMLR 21:99): the regime indicators are context variables
that precede every measured one. In a LiNGAM order that means regressing every column on the indicators
first (removing each regime's mean shift, which otherwise reads as a mixture) and learning on what is left;
the variables the regimes move are reported in ``params["regime_affected"]`` (those whose ranks differ between
regimes by a Kruskal-Wallis test at ``0.01 / d``: a regime's targets and, through them, their descendants).

A time budget stops the resampling early: the graph then rests on the resamples done, and
``params["stopped"]`` says so.
"""

from __future__ import annotations

import time

import networkx as nx
import numpy as np
import pandas as pd
from scipy import stats
from tqdm.auto import tqdm

from bnrl.checks import check_int, check_number
from bnrl.data import validate_frame
from bnrl.errors import DataError
from bnrl.graphs import to_adjacency
from bnrl.structure.baselines import LearnResult

__all__ = ["DEFAULT_BOOTSTRAPS", "DEFAULT_MAX_ROWS", "lingam_order", "nonparanormal", "robust_learn",
           "sparse_parents"]

#: Resamples of the stability step.
DEFAULT_BOOTSTRAPS = 20
#: Rows per resample (an m-out-of-n bootstrap past this).
DEFAULT_MAX_ROWS = 1000
#: The effect-size floor on a standardised coefficient.
W_THRESHOLD = 0.3
# Hyvarinen (1998) maximum-entropy approximation constants, as in lingam's DirectLiNGAM.
_K1, _K2, _GAMMA = 79.047, 7.4129, 0.37457


def nonparanormal(frame: pd.DataFrame) -> pd.DataFrame:
    """Each column as normal scores of its ranks, ``Phi^-1(rank / (m + 1))`` (ties: average rank)."""
    x = frame.to_numpy(dtype="float64")
    m = len(x)
    ranks = stats.rankdata(x, axis=0)
    return pd.DataFrame(stats.norm.ppf(ranks / (m + 1.0)), index=frame.index, columns=frame.columns)


def _entropy(u: np.ndarray, axis: int = 0) -> np.ndarray:
    """Hyvarinen's approximation of the differential entropy of standardised ``u`` along ``axis``."""
    a = np.mean(np.logaddexp(u, -u) - np.log(2.0), axis=axis)  # log cosh, overflow-free
    b = np.mean(u * np.exp(-0.5 * u * u), axis=axis)
    return (1.0 + np.log(2.0 * np.pi)) / 2.0 - _K1 * (a - _GAMMA) ** 2 - _K2 * b**2


def _standardise(x: np.ndarray) -> np.ndarray:
    sd = x.std(axis=0)
    return (x - x.mean(axis=0)) / np.where(sd > 0, sd, 1.0)


def lingam_order(x: np.ndarray) -> list[int]:
    """DirectLiNGAM's causal order of the columns of ``x`` (``m x d``) under the pairwise measure.

    At each step, with ``U`` the variables left (standardised, the chosen ones regressed out): for every pair
    ``(i, j)``, ``D_ij = H(x_j) + H(r_i|j) - H(x_i) - H(r_j|i)`` (``r_i|j`` the standardised residual of
    ``x_i`` on ``x_j``); the next variable minimises ``sum_j min(0, D_ij)^2`` (Shimizu et al. 2011, eq. 14)."""
    x = np.array(x, dtype="float32")  # single precision: half the time, and the measure needs no more
    left = list(range(x.shape[1]))
    order = []
    while len(left) > 1:
        z = _standardise(x[:, left])
        m, k = z.shape
        c = np.clip(z.T @ z / m, -0.9999, 0.9999)  # correlations
        h = _entropy(z)
        res_sd = np.sqrt(1.0 - c**2)
        hr = np.empty((k, k))  # hr[i, j]: entropy of the standardised residual of i on j
        for i in range(k):
            r = (z[:, [i]] - z * c[i][None, :]) / res_sd[i][None, :]
            hr[i] = _entropy(r)
        diff = h[None, :] + hr - h[:, None] - hr.T
        np.fill_diagonal(diff, 0.0)
        cost = np.sum(np.minimum(0.0, diff) ** 2, axis=1)
        pick = int(np.argmin(cost))
        chosen = left[pick]
        order.append(chosen)
        xm = x[:, chosen]
        xm_c = xm - xm.mean()
        var = float(xm_c @ xm_c)
        rest = [v for v in left if v != chosen]
        if var > 0:
            xr = x[:, rest]
            beta = (xm_c @ (xr - xr.mean(axis=0))) / var
            x[:, rest] = xr - np.outer(xm, beta)
        left = rest
    return order + left


def sparse_parents(x: np.ndarray, order: list[int], w_threshold: float = W_THRESHOLD) -> np.ndarray:
    """The weighted adjacency (row -> column) of ``x`` along ``order``: each node's least-squares regression
    on the nodes before it, on standardised columns, keeping ``|w| > w_threshold``, refitted on the kept
    parents and cut once more (a backward step; the regressions come from the correlation matrix, so the
    whole adjacency costs ``O(d^4)`` at most, not ``d`` fits on the rows)."""
    z = _standardise(np.asarray(x, dtype="float64"))
    m, d = z.shape
    c = z.T @ z / m + 1e-9 * np.eye(d)
    w = np.zeros((d, d))
    for pos in range(1, len(order)):
        target, preds = order[pos], list(order[:pos])
        coef = np.zeros(0)
        for _ in range(2):  # fit, cut, refit on the kept parents, cut again
            if not preds:
                break
            coef = np.linalg.solve(c[np.ix_(preds, preds)], c[preds, target])
            keep = np.abs(coef) > w_threshold
            preds, coef = [p for p, k in zip(preds, keep, strict=True) if k], coef[keep]
        if preds:
            w[preds, target] = coef
    return w


def _regime_codes(regimes, m: int) -> np.ndarray:
    labels = pd.Series(np.asarray(regimes, dtype=object))
    if len(labels) != m:
        raise DataError(f"the regime labels have {len(labels)} entries for a table of {m} rows; pass one per row")
    if labels.isna().any():
        raise DataError("the regime column has missing cells; give every row a regime (e.g. 'obs')")
    codes, uniques = pd.factorize(labels.astype(str), sort=True)
    if len(uniques) < 2:
        raise DataError("the regime column holds one regime only; drop --regime-column (nothing to pool)")
    counts = np.bincount(codes)
    if counts.min() < 5:
        raise DataError(f"regime {uniques[int(np.argmin(counts))]!r} has {int(counts.min())} row(s); each regime "
                        "needs at least 5 rows")
    return codes


def _remove_regime_means(z: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """``z`` regressed on the one-hot regime indicators: each regime's column means subtracted."""
    out = z.copy()
    for r in np.unique(codes):
        rows = codes == r
        out[rows] -= z[rows].mean(axis=0)
    return out


def _regime_targets(z: np.ndarray, codes: np.ndarray, columns) -> list:
    """Columns whose rank distribution differs between regimes (Kruskal-Wallis, 0.01 / d)."""
    groups = [z[codes == r] for r in np.unique(codes)]
    p = np.array([stats.kruskal(*(g[:, j] for g in groups)).pvalue for j in range(z.shape[1])])
    return [columns[j] for j in np.flatnonzero(p < 0.01 / z.shape[1])]


def _aggregate(counts: np.ndarray, done: int, columns, threshold: float) -> tuple[nx.DiGraph, pd.DataFrame]:
    """The stable DAG and the arc strengths of ``done`` resamples' arc counts (``counts[i, j]``: ``i -> j``)."""
    d = len(columns)
    rows = []
    for i in range(d):
        for j in range(i + 1, d):
            f, b = counts[i, j], counts[j, i]
            if f + b == 0:
                continue
            u, v, fw = (i, j, f) if f >= b else (j, i, b)
            rows.append({"source": columns[u], "target": columns[v], "strength": min((f + b) / done, 1.0),
                         "direction": fw / (f + b)})
    arcs = pd.DataFrame(rows, columns=["source", "target", "strength", "direction"])
    arcs = arcs.sort_values(["strength", "direction"], ascending=False, kind="stable").reset_index(drop=True)
    g = nx.DiGraph()
    g.add_nodes_from(columns)
    kept = []
    for row in arcs.itertuples(index=False):
        if row.strength < threshold:
            kept.append(False)
            continue
        g.add_edge(row.source, row.target)
        if not nx.is_directed_acyclic_graph(g):
            g.remove_edge(row.source, row.target)
            kept.append(False)
        else:
            kept.append(True)
    arcs["kept"] = kept
    return g, arcs


def robust_learn(data, seed: int = 0, n_boot: int = DEFAULT_BOOTSTRAPS, strength_threshold: float = 0.5,
                 w_threshold: float = W_THRESHOLD, max_rows: int = DEFAULT_MAX_ROWS, regimes=None,
                 time_budget_s: float | None = None, progress: bool = False) -> LearnResult:
    """Learn a DAG of a continuous table by the four steps of the module docstring.

    ``data``: the numeric frame (``d >= 2``); ``n_boot``: resamples (at least 1); ``strength_threshold``: the
    share of resamples an arc needs to be reported, in ``(0, 1]``; ``w_threshold``: the standardised-effect
    floor; ``max_rows``: rows per resample; ``regimes``: one regime label per row, or None; ``time_budget_s``:
    stop resampling past this many seconds (at least one resample is made); ``progress``: a tqdm bar with
    the time left. Same ``seed``, same graph.
    """
    frame = validate_frame(data, source="robust learner data")
    if frame.shape[1] < 2:
        raise DataError(f"the table has {frame.shape[1]} column(s); structure learning needs at least 2")
    seed = check_int("seed", seed, minimum=0, maximum=2**32 - 1)
    n_boot = check_int("n_boot", n_boot, minimum=1, hint="e.g. 20")
    strength_threshold = check_number("strength_threshold", strength_threshold, above=0, maximum=1, hint="e.g. 0.5")
    w_threshold = check_number("w_threshold", w_threshold, minimum=0, hint="e.g. 0.3")
    max_rows = check_int("max_rows", max_rows, minimum=20, hint="e.g. 1000")
    if time_budget_s is not None:
        time_budget_s = check_number("time_budget_s", time_budget_s, above=0, hint="seconds, e.g. 60")
    columns = list(frame.columns)
    m, d = frame.shape
    start = time.perf_counter()
    z = nonparanormal(frame).to_numpy()
    targets = None
    if regimes is not None:
        codes = _regime_codes(regimes, m)
        targets = _regime_targets(z, codes, columns)
        z = _remove_regime_means(z, codes)
    rng = np.random.default_rng(seed)
    counts = np.zeros((d, d))
    weights = np.zeros((d, d))
    done, stopped = 0, None
    size = min(m, max_rows)
    with tqdm(total=n_boot, desc="robust learn (resamples)", unit="resample", disable=not progress,
              leave=False) as bar:
        for b in range(n_boot):
            rows = rng.integers(0, m, size=size)
            xb = z[rows]
            order = lingam_order(xb)
            w = sparse_parents(xb, order, w_threshold)
            counts += w != 0
            weights += w
            done += 1
            bar.update()
            if time_budget_s is not None and time.perf_counter() - start > time_budget_s and b + 1 < n_boot:
                stopped = f"time budget {time_budget_s:g} s reached after {done} of {n_boot} resamples"
                break
    graph, arcs = _aggregate(counts, done, columns, strength_threshold)
    mean_w = np.where(counts > 0, weights / np.maximum(counts, 1), 0.0)
    wframe = pd.DataFrame(0.0, index=pd.Index(columns), columns=pd.Index(columns))
    for u, v in graph.edges:
        wframe.loc[u, v] = mean_w[columns.index(u), columns.index(v)]
    seconds = time.perf_counter() - start
    params = {"n_boot": n_boot, "n_boot_done": done, "strength_threshold": strength_threshold,
              "w_threshold": w_threshold, "max_rows": max_rows, "seed": seed, "stopped": stopped,
              "arc_strength": arcs, "regime_affected": targets,
              "transform": "nonparanormal", "score": "lingam order + adaptive lasso (BIC) + stability"}
    return LearnResult(graph=graph, adjacency=to_adjacency(graph, columns), seconds=seconds, method="robust",
                       params=params, is_cpdag=False, weights=wframe)
