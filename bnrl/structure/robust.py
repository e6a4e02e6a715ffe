"""A structure learner for continuous tables that break the linear-Gaussian model: ranks, a LiNGAM order,
regressions whose arcs are tested, and the resamples' stable arcs.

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
3. **Parents by regression along the order, each arc tested**: each node on the nodes before it (least
   squares on the resample's standardised normal scores), each partial regression coefficient ``b`` tested
   two-sided, ``t = b / se(b)`` with ``m - p - 1`` degrees of freedom (``m`` rows, ``p`` regressors; the
   same test as the partial correlation's), and kept at ``p < alpha / N``: Bonferroni over the resample's
   ``N = d (d - 1) / 2`` candidate arcs (every pair is a candidate once along an order), ``alpha = 0.01``
   family-wise (:data:`DEFAULT_ALPHA`). The kept parents are refitted and tested once more (a backward step).
   Why a test and not a fixed effect size: the cut then follows the data's own precision (at ``m = 1000``
   rows and ``d = 10`` it falls near ``|b| = 0.12`` for uncorrelated regressors, higher where the regressors
   are collinear or ``m`` is smaller), and no number is chosen by looking at a benchmark. Why Bonferroni over
   all candidate arcs rather than per node: one resample then holds any null arc (a zero partial coefficient
   given the node's predecessors in the order) with probability at most ``alpha``, so the expected number of
   null arcs in one resample's graph is at most ``alpha`` (see step 4). The test runs on each resample's own
   rows, at most ``max_rows`` (1000): the smallest effect it resolves stops shrinking past ``n = 2 max_rows``,
   which bounds what a test at very large ``m`` would do, keep every non-zero partial correlation, including
   those that measurement error on a mediator creates (``X -> Y -> Z`` with ``Y`` measured noisily leaves
   ``X`` and ``Z`` dependent given the measured ``Y``). ``w_threshold`` (e.g. :data:`W_THRESHOLD`, 0.3, the
   threshold of NOTEARS, DAGMA and the paper's pruning) is the previous rule, a fixed floor
   ``|b| > w_threshold`` on bootstrap resamples, kept by name for comparison.
4. **Stability** (Friedman, Goldszmidt & Wyner 1999; Meinshausen & Buehlmann 2010): steps 2-3 on ``n_boot``
   resamples; an arc's strength is the share of resamples that hold it either way. Under the test rule the
   resamples are subsamples without replacement of ``min(n // 2, max_rows)`` rows (Meinshausen & Buehlmann's
   half-samples; a t-test needs distinct rows, and a bootstrap's duplicated rows would make it
   anti-conservative); under the fixed floor they are bootstrap resamples of ``min(n, max_rows)`` rows, as
   before. The false arcs this keeps: with ``V_b`` the null arcs of resample ``b`` (``E[V_b] <= alpha`` by
   step 3) and ``V`` the null arcs whose strength reaches a fixed threshold ``pi``, Markov's inequality pair by
   pair gives ``E[V] <= sum over null pairs of P(selected) / pi = E[V_b] / pi <= alpha / pi`` (0.1 at
   ``pi = 0.1``); Meinshausen & Buehlmann's exchangeability bound ``E[V] <= q^2 / ((2 pi - 1) p)`` (``q``
   the arcs a resample selects, ``p = d (d - 1) / 2`` pairs, ``pi > 1/2``) is weaker here, since ``q`` is about
   the number of true arcs (``q = 14``, ``p = 45``, ``pi = 0.9`` give 5.4). Both bounds take the order of each
   resample as given and the linear model on normal scores as true: a misspecified model's dependence
   (measurement error, a nonlinearity that ranks do not undo) is not null, and only the resample size bounds
   it, as step 3 says. The reported DAG keeps the
   arcs whose strength is above the threshold (or 1), in their majority direction, strongest first, skipping any
   that would close a cycle; every arc's strength and direction share are returned as ``params["arc_strength"]``
   (:func:`bnrl.structure.bootstrap.arc_strength`'s columns), the dropped ones included. The threshold is, by
   default (``strength_threshold="estimated"``), Scutari & Nagarajan's (2013, *Artif. Intell. Med.* 57:207)
   estimate, bnlearn's default in ``averaged.network`` (:func:`estimated_threshold`): the strengths of all
   ``d (d - 1) / 2`` pairs, those no resample held included, are compared with the ideal bootstrap in which
   every pair is held by all resamples or by none; the threshold is the quantile of the strengths at the share
   of absent pairs that puts the ideal's step function nearest the empirical CDF in the L1 norm (it is
   data-dependent, so the ``alpha / pi`` bound is a guide for it, not a guarantee). A number in ``(0, 1]``
   is a fixed threshold instead (the reported arcs then have strength at least that).

Regimes (``regimes``: one label per row, from ``bnrl learn --regime-column``) enter as Joint Causal Inference
does (Mooij, Magliacane & Claassen 2020, JMLR 21:99, JCI assumption 1: no system variable causes a context
variable): one indicator column per regime (one-hot) is added to each resample as a context variable; the
contexts are candidate parents of every measured variable, ahead of all of them in the order, and never
children (no arcs into or among them). A measured node's regression of step 3 is on the contexts and its
predecessors; the indicators sum to one, so the fit is least squares' minimum-norm one, which treats every
regime alike (no reference regime to choose; a regime's coefficient measures how far it moves the node from
the pooled mean), and the test of step 3 applies to it as to any parent (its standard error from the
pseudo-inverse, the minimum-norm estimate's covariance; the Bonferroni family then also counts the ``k d``
context arcs). The causal order of step 2 is the pooled table's: putting the contexts first in
DirectLiNGAM would regress them out before the order search and remove the regimes' shifts, the
non-Gaussian signal the order reads (measured worse on the realistic grid, docs/benchmarks.md, 2026-12-24).
The context nodes are dropped from the reported graph; their stable arcs context -> X are the regimes'
targets: ``params["regime_targets"]`` (regime label -> the nodes it moves directly) and, with their
strengths, ``params["context_arcs"]``. ``params["regime_affected"]`` lists the variables whose ranks differ
between regimes at all (a Kruskal-Wallis test at ``0.01 / d``: the targets and, through them, their
descendants). What the regimes add is their targets: the graph among the measured variables is not more accurate
with them than without on the realistic grid (docs/benchmarks.md, 2026-12-24).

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
from bnrl.errors import ConfigError, DataError
from bnrl.graphs import to_adjacency
from bnrl.structure.baselines import LearnResult

__all__ = ["DEFAULT_ALPHA", "DEFAULT_BOOTSTRAPS", "DEFAULT_MAX_ROWS", "W_THRESHOLD", "estimated_threshold",
           "lingam_order", "nonparanormal", "parent_rule", "robust_learn", "sparse_parents"]

#: Resamples of the stability step.
DEFAULT_BOOTSTRAPS = 20
#: Rows per resample (an m-out-of-n bootstrap past this).
DEFAULT_MAX_ROWS = 1000
#: The previous rule's effect-size floor on a standardised coefficient (``w_threshold=W_THRESHOLD``).
W_THRESHOLD = 0.3
#: The parent test's family-wise level per resample (Bonferroni over the resample's candidate arcs).
DEFAULT_ALPHA = 0.01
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


def sparse_parents(x: np.ndarray, order: list[int], w_threshold: float | None = None,
                   context: np.ndarray | None = None,
                   alpha: float = DEFAULT_ALPHA) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The weighted adjacency (row -> column) of ``x`` along ``order``: each node's least-squares regression
    on the nodes before it, on standardised columns, cut, refitted on the kept parents and cut once more (a
    backward step; the regressions come from the correlation matrix, so the whole adjacency costs ``O(d^4)``
    at most, not ``d`` fits on the rows).

    The cut (step 3 of the module docstring): with ``w_threshold=None`` the partial regression coefficient's
    two-sided t-test on the ``m`` rows of ``x`` (``t = b / se(b)``, ``m - p - 1`` degrees of freedom for ``p``
    regressors), each arc kept at ``p < alpha / N`` with ``N`` the call's candidate arcs (``d (d - 1) / 2``,
    plus ``k d`` context arcs): Bonferroni, so a whole adjacency holds a null arc with probability at most
    ``alpha``. A number ``w_threshold`` is the fixed effect floor instead (``|w| > w_threshold``).

    ``context`` (``m x k`` indicator columns, JCI's context variables): candidate parents of every node, ahead
    of the whole order, never children; the fits are then least squares' minimum-norm ones (one-hot columns
    are collinear with the intercept; their standard errors from the pseudo-inverse, the minimum-norm
    estimate's covariance) and the return is ``(w, wc)`` with ``wc`` the ``k x d`` context arcs."""
    z = _standardise(np.asarray(x, dtype="float64"))
    m, d = z.shape
    k = 0
    if context is not None:
        zc = _standardise(np.asarray(context, dtype="float64"))
        k = zc.shape[1]
        z = np.column_stack([zc, z])
    c = z.T @ z / m
    if not k:
        c = c + 1e-9 * np.eye(d)
    level = alpha / max(d * (d - 1) // 2 + k * d, 1)  # Bonferroni over the candidate arcs
    w = np.zeros((k + d, k + d))
    full = [*range(k), *(k + o for o in order)]
    for pos in range(max(1, k), len(full)):
        target, preds = full[pos], list(full[:pos])
        coef = np.zeros(0)
        for _ in range(2):  # fit, cut, refit on the kept parents, cut again
            if not preds:
                break
            sub, rhs = c[np.ix_(preds, preds)], c[preds, target]
            coef = np.linalg.solve(sub, rhs) if not k else np.linalg.lstsq(sub, rhs, rcond=1e-10)[0]
            if w_threshold is None:
                inv = np.linalg.inv(sub) if not k else np.linalg.pinv(sub, rcond=1e-10, hermitian=True)
                keep = _significant(coef, np.diag(inv), c[target, target] - rhs @ coef, m, level)
            else:
                keep = np.abs(coef) > w_threshold
            preds, coef = [p for p, kk in zip(preds, keep, strict=True) if kk], coef[keep]
        if preds:
            w[preds, target] = coef
    if not k:
        return w
    w[:, :k] = 0.0  # no arcs into a context
    return w[k:, k:], w[:k, k:]


def _significant(coef: np.ndarray, inv_diag: np.ndarray, rss_share: float, m: int, level: float) -> np.ndarray:
    """Which standardised coefficients pass the two-sided t-test at ``level``: ``se_i^2 = s^2 [C^-1]_ii / m``
    with ``s^2 = m * rss_share / (m - p - 1)`` (``rss_share``: the residual sum of squares over ``m``, on
    standardised columns); none where the fit has no degrees of freedom left."""
    dof = m - coef.size - 1
    if dof < 1:
        return np.zeros(coef.size, dtype=bool)
    se = np.sqrt(max(rss_share, 0.0) * np.maximum(inv_diag, 0.0) / dof)
    t = np.abs(coef) / np.maximum(se, 1e-300)
    return t > stats.t.isf(level / 2.0, dof)


def parent_rule(w_threshold: float | None = None, alpha: float = DEFAULT_ALPHA) -> str:
    """The words ``bnrl learn`` prints for the parent rule of step 3."""
    if w_threshold is not None:
        return f"effect floor |standardised coefficient| > {w_threshold:g} on bootstrap resamples"
    return (f"partial-regression t-tests at {alpha:g} family-wise (Bonferroni over the candidate arcs) on "
            "half-subsamples")


def estimated_threshold(strength) -> float:
    """Scutari & Nagarajan's (2013) significance threshold of arc strengths (bnlearn's ``inclusion.threshold``).

    ``strength``: one value in ``[0, 1]`` per pair of nodes, pairs no resample held included (as zeros). With
    ``F`` their empirical CDF, the ideal bootstrap's CDF is the step ``p * 1[t >= 0] + (1 - p) * 1[t >= 1]``
    (a share ``p`` of pairs never held, the rest always); ``p0`` minimises ``integral_0^1 |F(t) - p| dt``, a
    weighted median of ``F``'s levels (each weighted by the length of the interval it holds on), and the
    threshold is ``F``'s quantile at ``p0`` (the smallest strength ``s`` with ``F(s) >= p0``). Arcs with strength
    above it (or equal to 1) are significant."""
    s = np.sort(np.asarray(strength, dtype="float64").ravel())
    if s.size == 0:
        return 0.0
    if s.min() < 0 or s.max() > 1:
        raise DataError("arc strengths lie in [0, 1]; pass the share of resamples holding each pair")
    points = np.unique(np.concatenate([[0.0], s, [1.0]]))
    widths = np.diff(points)
    levels = np.searchsorted(s, points[:-1], side="right") / s.size  # F at each interval's left end
    cum = np.cumsum(widths) / widths.sum()
    k = int(np.searchsorted(cum, 0.5 - 1e-12))  # the weighted median's level
    p0 = levels[k]
    if abs(cum[k] - 0.5) < 1e-12 and k + 1 < len(levels):  # flat between two levels: their midpoint
        p0 = 0.5 * (levels[k] + levels[k + 1])
    index = max(int(np.ceil(p0 * s.size - 1e-12)) - 1, 0)
    return float(s[index])


def _regime_codes(regimes, m: int) -> np.ndarray:
    labels = pd.Series(np.asarray(regimes, dtype=object))
    if len(labels) != m:
        raise DataError(f"the regime labels have {len(labels)} entries for a table of {m} rows; pass one per row")
    if labels.isna().any():
        raise DataError("the regime column has missing cells; give every row a regime (e.g. 'obs')")
    codes, uniques = pd.factorize(labels.astype(str), sort=True)  # labels as text, sorted: a stable one-hot
    if len(uniques) < 2:
        raise DataError("the regime column holds one regime only; drop --regime-column (nothing to pool)")
    counts = np.bincount(codes)
    if counts.min() < 5:
        raise DataError(f"regime {uniques[int(np.argmin(counts))]!r} has {int(counts.min())} row(s); each regime "
                        "needs at least 5 rows")
    return codes, [str(u) for u in uniques]


def _regime_targets(z: np.ndarray, codes: np.ndarray, columns) -> list:
    """Columns whose rank distribution differs between regimes (Kruskal-Wallis, 0.01 / d)."""
    groups = [z[codes == r] for r in np.unique(codes)]
    p = np.array([stats.kruskal(*(g[:, j] for g in groups)).pvalue for j in range(z.shape[1])])
    return [columns[j] for j in np.flatnonzero(p < 0.01 / z.shape[1])]


def _aggregate(counts: np.ndarray, done: int, columns, threshold) -> tuple[nx.DiGraph, pd.DataFrame, float]:
    """The stable DAG, the arc strengths and the threshold used, from ``done`` resamples' arc counts
    (``counts[i, j]``: ``i -> j``); ``threshold`` a number (keep ``strength >= threshold``) or ``"estimated"``
    (keep ``strength > estimated_threshold(...)`` or ``strength == 1``)."""
    d = len(columns)
    iu = np.triu_indices(d, 1)
    pair_strength = np.minimum((counts[iu] + counts.T[iu]) / max(done, 1), 1.0)
    if threshold == "estimated":
        used = estimated_threshold(pair_strength)
        significant = lambda s: s > used or s >= 1.0  # noqa: E731
    else:
        used = float(threshold)
        significant = lambda s: s >= used  # noqa: E731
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
        if not significant(row.strength):
            kept.append(False)
            continue
        g.add_edge(row.source, row.target)
        if not nx.is_directed_acyclic_graph(g):
            g.remove_edge(row.source, row.target)
            kept.append(False)
        else:
            kept.append(True)
    arcs["kept"] = kept
    return g, arcs, used


def robust_learn(data, seed: int = 0, n_boot: int = DEFAULT_BOOTSTRAPS, strength_threshold="estimated",
                 w_threshold: float | None = None, alpha: float | None = None, max_rows: int = DEFAULT_MAX_ROWS,
                 regimes=None, time_budget_s: float | None = None, progress: bool = False) -> LearnResult:
    """Learn a DAG of a continuous table by the four steps of the module docstring.

    ``data``: the numeric frame (``d >= 2``); ``n_boot``: resamples (at least 1); ``strength_threshold``:
    ``"estimated"`` (Scutari & Nagarajan's threshold, :func:`estimated_threshold`) or the share of resamples an
    arc needs to be reported, in ``(0, 1]``; the parent rule of step 3: ``alpha`` (default
    :data:`DEFAULT_ALPHA`), the t-tests' family-wise level per resample, on subsamples of ``min(n // 2,
    max_rows)`` rows without replacement, or ``w_threshold`` (e.g. :data:`W_THRESHOLD`, the previous default),
    a fixed standardised-effect floor on bootstrap resamples of ``min(n, max_rows)`` rows, the previous learner
    (one of the two, not both); ``max_rows``: the most rows per resample; ``regimes``: one regime label per
    row (JCI context variables), or None; ``time_budget_s``: stop resampling past this many seconds (at least
    one resample is made); ``progress``: a tqdm bar with the time left. Same ``seed``, same graph.
    ``params["threshold_used"]`` is the strength threshold applied, ``params["parent_rule"]`` the rule's words.
    """
    frame = validate_frame(data, source="robust learner data")
    if frame.shape[1] < 2:
        raise DataError(f"the table has {frame.shape[1]} column(s); structure learning needs at least 2")
    seed = check_int("seed", seed, minimum=0, maximum=2**32 - 1)
    n_boot = check_int("n_boot", n_boot, minimum=1, hint="e.g. 20")
    if not (isinstance(strength_threshold, str) and strength_threshold == "estimated"):
        strength_threshold = check_number("strength_threshold", strength_threshold, above=0, maximum=1,
                                          hint="'estimated' (Scutari & Nagarajan 2013) or a share, e.g. 0.5")
    if w_threshold is not None and alpha is not None:
        raise ConfigError("pass one parent rule: alpha (the t-tests' level, the default) or w_threshold (a fixed "
                          f"effect floor, e.g. {W_THRESHOLD}), not both")
    if w_threshold is not None:
        w_threshold = check_number("w_threshold", w_threshold, minimum=0, hint=f"e.g. {W_THRESHOLD}")
    alpha = DEFAULT_ALPHA if alpha is None else check_number("alpha", alpha, above=0, below=1, hint="e.g. 0.01")
    max_rows = check_int("max_rows", max_rows, minimum=20, hint="e.g. 1000")
    if time_budget_s is not None:
        time_budget_s = check_number("time_budget_s", time_budget_s, above=0, hint="seconds, e.g. 60")
    columns = list(frame.columns)
    m, d = frame.shape
    start = time.perf_counter()
    z = nonparanormal(frame).to_numpy()
    affected = labels = onehot = None
    if regimes is not None:
        codes, labels = _regime_codes(regimes, m)
        affected = _regime_targets(z, codes, columns)
        onehot = np.eye(len(labels))[codes]  # JCI context variables, one per regime
    rng = np.random.default_rng(seed)
    counts = np.zeros((d, d))
    weights = np.zeros((d, d))
    context_counts = np.zeros((0, d)) if onehot is None else np.zeros((len(labels), d))
    done, stopped = 0, None
    tested = w_threshold is None
    size = min(m // 2, max_rows) if tested else min(m, max_rows)
    if tested and size < d + context_counts.shape[0] + 2:
        raise DataError(f"the parent test needs half-subsamples of at least {d + context_counts.shape[0] + 2} rows "
                        f"(the candidate parents plus 2) and the table has {m} rows; pass more rows or "
                        f"w_threshold={W_THRESHOLD} (a fixed effect floor)")
    with tqdm(total=n_boot, desc="robust learn (resamples)", unit="resample", disable=not progress,
              leave=False) as bar:
        for b in range(n_boot):
            rows = rng.choice(m, size=size, replace=False) if tested else rng.integers(0, m, size=size)
            xb = z[rows]
            order = lingam_order(xb)
            if onehot is None:
                w = sparse_parents(xb, order, w_threshold, alpha=alpha)
            else:
                w, wc = sparse_parents(xb, order, w_threshold, context=onehot[rows], alpha=alpha)
                context_counts += wc != 0
            counts += w != 0
            weights += w
            done += 1
            bar.update()
            if time_budget_s is not None and time.perf_counter() - start > time_budget_s and b + 1 < n_boot:
                stopped = f"time budget {time_budget_s:g} s reached after {done} of {n_boot} resamples"
                break
    graph, arcs, used = _aggregate(counts, done, columns, strength_threshold)
    mean_w = np.where(counts > 0, weights / np.maximum(counts, 1), 0.0)
    wframe = pd.DataFrame(0.0, index=pd.Index(columns), columns=pd.Index(columns))
    for u, v in graph.edges:
        wframe.loc[u, v] = mean_w[columns.index(u), columns.index(v)]
    params = {"n_boot": n_boot, "n_boot_done": done, "strength_threshold": strength_threshold,
              "threshold_used": used, "w_threshold": w_threshold, "alpha": None if w_threshold is not None else alpha,
              "parent_rule": parent_rule(w_threshold, alpha), "rows_per_resample": size, "max_rows": max_rows,
              "seed": seed,
              "stopped": stopped, "arc_strength": arcs, "regime_affected": affected,
              "transform": "nonparanormal", "score": "lingam order + regressions along it + stability"}
    if onehot is not None:
        params.update(_context_report(context_counts / done, labels, columns, used, strength_threshold))
    seconds = time.perf_counter() - start
    return LearnResult(graph=graph, adjacency=to_adjacency(graph, columns), seconds=seconds, method="robust",
                       params=params, is_cpdag=False, weights=wframe)


def _context_report(strength: np.ndarray, labels, columns, used: float, rule) -> dict:
    """JCI's context arcs (regime -> node, with the share of resamples holding each) and the regimes' targets:
    the arcs significant under the same threshold as the measured arcs."""
    rows = [{"regime": labels[r], "target": columns[j], "strength": float(strength[r, j])}
            for r in range(len(labels)) for j in range(len(columns)) if strength[r, j] > 0]
    arcs = pd.DataFrame(rows, columns=["regime", "target", "strength"])
    arcs = arcs.sort_values(["regime", "strength"], ascending=[True, False], kind="stable").reset_index(drop=True)
    keep = (arcs.strength > used) | (arcs.strength >= 1.0) if rule == "estimated" else arcs.strength >= used
    arcs["kept"] = keep.to_numpy(dtype=bool)
    targets = {label: list(arcs.target[(arcs.regime == label) & arcs.kept]) for label in labels}
    return {"context_arcs": arcs, "regime_targets": targets}

