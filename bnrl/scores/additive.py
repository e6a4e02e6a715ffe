"""An additive-model score for nonlinear additive-noise data: per-node spline regression, Gaussian residual
likelihood, a BIC penalty on effective degrees of freedom. LOWER IS BETTER, as every bnrl score.

Model. Node ``i`` with parents ``P`` is ``x_i = sum_{p in P} g_p(x_p) + e_i``, ``e_i ~ N(0, s_i^2)``, each
``g_p`` in the span of a cubic B-spline basis of ``x_p`` (:class:`sklearn.preprocessing.SplineTransformer`,
knots at quantiles, linear extrapolation) fitted by ridge regression. The local cost is

    ``c_i(P) = m log(RSS_i(P) / m) + penalty * df_i(P) * log m``,

the eq. 10 BIC with ``-2 log p`` of the Gaussian residuals and ``d_theta`` replaced by the ridge smoother's
effective degrees of freedom ``df = trace(Z (Z^T Z + alpha I)^{-1} Z^T) = sum_k s_k / (s_k + alpha)``
(Hastie & Tibshirani's definition for linear smoothers; ``s_k`` the eigenvalues of ``Z^T Z``). With
``penalty=1`` and a linear basis this is eq. 11. ``penalty`` is the multiplier that
:mod:`bnrl.structure.sparsity` chooses.

Why splines + ridge, not a backfitted GAM (pygam) or a GP per node: with a FIXED basis the fit is linear in
the basis columns, so after one pass over the samples (the Gram matrix of all ``d * k`` basis columns) every
local fit is one ``(k|P|) x (k|P|)`` eigen-decomposition, independent of ``m``, giving RSS and df in closed
form; stacks of parent sets are solved at once. That is what lets the exact DP score all ``d 2^(d-1)``
parent sets at d = 10 and the order search run at d = 20. Backfitting or GP marginal likelihoods would cost
a pass over the data per parent set. Ridge (``alpha = ridge``, absolute, so its shrinkage vanishes as ``m``
grows) keeps the centred, rank-deficient B-spline blocks solvable.

Interface. :class:`AdditiveScore` is a :class:`~bnrl.scores.linear.LinearGaussianScore` (``variance="nonequal"``,
decomposable), so the order search, the exact DP, the pruning moves and RLSS's reward take it unchanged. Its
cache holds, per (node, parent set), the *penalty-equivalent residual sum of squares*
``r_i(P) = RSS_i(P) * m^((penalty * df_i(P) - |P|) / m)``: the unique value for which eq. 11's local formula
``m log(r/m) + |P| log m`` equals ``c_i(P)`` exactly, so every consumer of that formula (the exact DP, the
order search, ``score_batch``) computes the additive cost. ``local_rss`` / ``graph_rss`` therefore return
``r``; :meth:`AdditiveScore.local_fit` gives the true ``RSS`` and ``df``.

Data are standardised once (each column to mean 0, variance 1) for the basis and the ridge; RSS is reported
in the data's own units. Only continuous columns are accepted (:func:`check_continuous`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pandas as pd

from bnrl.checks import check_int, check_number
from bnrl.errors import DataError
from bnrl.scores.linear import LinearGaussianScore, _as_matrix

__all__ = ["ADDITIVE_SCORES", "AdditiveScore", "additive_local_cost", "check_continuous"]

#: ``--score`` names of this module: the spline score with BIC's penalty, and with the held-out-chosen
#: multiplier of :func:`bnrl.structure.sparsity.select_penalty`.
ADDITIVE_SCORES: tuple[str, ...] = ("additive", "additive_cv")
#: Fewest distinct values a column needs to be treated as continuous by the spline score.
MIN_DISTINCT = 10
_CHUNK_ENTRIES = 4_000_000  # float64 entries of stacked Gram blocks decomposed at once


def additive_local_cost(rss, df, m: int, penalty: float = 1.0):
    """# eq. 10 for an additive Gaussian model -- ``m log(RSS/m) + penalty * df * log m`` (lower is better).

    ``-2 log p`` of Gaussian residuals at the ML variance ``RSS/m`` (up to a constant) plus BIC's penalty with
    the effective degrees of freedom ``df`` in place of the parameter count.
    """
    rss = np.maximum(np.asarray(rss, dtype="float64"), np.finfo("float64").tiny)
    return m * np.log(rss / m) + penalty * np.asarray(df, dtype="float64") * math.log(m)


def check_continuous(frame: pd.DataFrame, what: str = "the additive score") -> None:
    """Raise :class:`DataError` when a column has fewer than :data:`MIN_DISTINCT` distinct values: a spline
    basis with quantile knots needs continuous data, and such a column is discrete (or nearly so)."""
    for col in frame.columns:
        k = frame[col].nunique()
        if k < MIN_DISTINCT:
            raise DataError(
                f"column {col!r} has only {k} distinct values, so it looks discrete; {what} fits splines and "
                f"needs continuous columns (>= {MIN_DISTINCT} distinct values). For a discrete table use "
                "score 'bic' or 'bdeu' (bnrl learn --data-type discrete); for continuous data with a few "
                "discrete columns use score 'bic' (eq. 11)"
            )


class AdditiveScore(LinearGaussianScore):
    """Additive spline-regression BIC cost of a DAG (module docstring); LOWER IS BETTER.

    Parameters
    ----------
    data
        ``m x d`` DataFrame or 2-D array of continuous numbers (validated as for
        :class:`~bnrl.scores.linear.BICScore`, and every column needs >= :data:`MIN_DISTINCT` distinct values).
    n_knots, degree
        Spline basis per parent: ``n_knots`` knots at quantiles, polynomial ``degree``; ``n_knots + degree - 1``
        basis columns, centred (the intercept is the node's mean).
    ridge
        Ridge weight ``alpha`` on the basis coefficients, in the units of the Gram matrix of standardised
        data (absolute: the shrinkage vanishes as ``m`` grows).
    penalty
        Multiplier of the ``df log m`` penalty (1: BIC).
    cache
        Keep every local fit keyed by (node, parent set).

    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=500); y = np.sin(2 * x) + 0.3 * rng.normal(size=500)
    >>> s = AdditiveScore(np.column_stack([x, y]))
    >>> s.local_score(1, [0]) < s.local_score(1, [])
    True
    """

    kind = "additive"
    supports_fit_floor = True  # a ridge fit's RSS can rise with a parent: the floor is not the complete graph's

    def __init__(self, data, n_knots: int = 5, degree: int = 3, ridge: float = 1.0, penalty: float = 1.0,
                 cache: bool = True):
        self.n_knots = check_int("n_knots", n_knots, minimum=2, maximum=50, hint="e.g. 5")
        self.degree = check_int("degree", degree, minimum=1, maximum=5, hint="3 is cubic")
        self.ridge = check_number("ridge", ridge, above=0, hint="a small positive weight, e.g. 1.0")
        self.penalty = check_number("penalty", penalty, minimum=0, hint="1 is BIC's penalty")
        x, names = _as_matrix(data)
        check_continuous(pd.DataFrame(x, columns=pd.Index(names)))
        if x.shape[0] < 2 * (self.n_knots + self.degree):
            raise DataError(
                f"the additive score needs at least {2 * (self.n_knots + self.degree)} rows for "
                f"n_knots={self.n_knots}, degree={self.degree}; got {x.shape[0]}. Use more rows or fewer knots"
            )
        self._raw = x
        super().__init__(pd.DataFrame(x, columns=pd.Index(names)), variance="nonequal", cache=cache)

    # -- setup: the basis and its Gram matrix, once ------------------------------------------------------
    def _setup(self, xc: np.ndarray) -> None:
        from sklearn.preprocessing import SplineTransformer

        m, d = xc.shape
        self._mean = self._raw.mean(axis=0)
        self._sd = xc.std(axis=0)
        z = xc / self._sd
        self._splines = []
        blocks = []
        for j in range(d):
            sp = SplineTransformer(n_knots=self.n_knots, degree=self.degree, knots="quantile",
                                   extrapolation="linear").fit(z[:, [j]])
            b = sp.transform(z[:, [j]])
            self._splines.append((sp, b.mean(axis=0)))
            blocks.append(b - b.mean(axis=0))
        self.n_basis = blocks[0].shape[1]
        basis = np.hstack(blocks)
        self._q = basis.T @ basis  # (d k, d k)
        self._c = basis.T @ z  # (d k, d)
        self._yy = (z * z).sum(axis=0)  # = m

    def _basis_idx(self, idx: np.ndarray) -> np.ndarray:
        k = self.n_basis
        return (idx[:, :, None] * k + np.arange(k)).reshape(len(idx), -1)

    def _fit_idx(self, v: int, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(RSS in standardised units, df) of node ``v`` on each parent set row of ``idx`` ``(K, j)``."""
        bidx = self._basis_idx(idx)
        p = bidx.shape[1]
        step = max(1, _CHUNK_ENTRIES // (p * p))
        rss, df = np.empty(len(idx)), np.empty(len(idx))
        a = self.ridge
        for s in range(0, len(idx), step):
            bi = bidx[s : s + step]
            s_k, u = np.linalg.eigh(self._q[bi[:, :, None], bi[:, None, :]])
            s_k = np.maximum(s_k, 0.0)
            proj = np.einsum("kab,ka->kb", u, self._c[bi, v])
            rss[s : s + step] = self._yy[v] - (proj**2 * (s_k + 2 * a) / (s_k + a) ** 2).sum(axis=1)
            df[s : s + step] = (s_k / (s_k + a)).sum(axis=1)
        return np.maximum(rss, 1e-12 * self._yy[v]), df

    # -- the hooks of LinearGaussianScore: the penalty-equivalent RSS -------------------------------------
    def _rss_empty(self, v: int) -> float:
        return float(self._yy[v] * self._sd[v] ** 2)

    def _rss_idx(self, v: int, idx: np.ndarray) -> np.ndarray:
        rss, df = self._fit_idx(v, idx)
        m = self.n_samples
        return rss * self._sd[v] ** 2 * np.exp((self.penalty * df - idx.shape[1]) * math.log(m) / m)

    # -- public --------------------------------------------------------------------------------------------
    def local_fit(self, node, parents: Iterable = ()) -> tuple[float, float]:
        """``(RSS, df)`` of the ridge spline fit of ``node`` on ``parents``: the residual sum of squares in the
        data's units and the smoother's effective degrees of freedom (0 for no parents)."""
        v = self._node(node)
        idx = self._parents(v, parents)
        if len(idx) == 0:
            return self._rss_empty(v), 0.0
        rss, df = self._fit_idx(v, idx[None])
        return float(rss[0] * self._sd[v] ** 2), float(df[0])

    def fit_floor(self) -> float:
        """Sum over nodes of the fit term ``m log(RSS_i/m)`` on all the other nodes (RLSS's normalisation
        bound). A ridge fit's RSS can rise slightly with a parent, so each node takes the smaller of its fit on
        all others and on none."""
        d, m = self.n_variables, self.n_samples
        total = 0.0
        for v in range(d):
            rss, _ = self.local_fit(v, [u for u in range(d) if u != v])
            total += m * math.log(min(rss, self._rss_empty(v)) / m)
        return total

    def predict(self, node, parents: Iterable, data) -> np.ndarray:
        """Predictions of ``node`` from ``parents`` on new rows ``data`` (a frame with the same columns), using
        the ridge spline fit on this score's data; the node's mean where there are no parents."""
        v = self._node(node)
        idx = self._parents(v, parents)
        frame = data if isinstance(data, pd.DataFrame) else pd.DataFrame(np.asarray(data), columns=self.nodes)
        missing = [self.nodes[u] for u in idx if self.nodes[u] not in frame.columns]
        if missing:
            raise DataError(f"predict needs the parent columns {missing}; the rows passed lack them")
        if len(idx) == 0:
            return np.full(len(frame), self._mean[v])
        bidx = self._basis_idx(idx[None])[0]
        beta = np.linalg.solve(self._q[np.ix_(bidx, bidx)] + self.ridge * np.eye(len(bidx)), self._c[bidx, v])
        cols = []
        for u in idx:
            sp, centre = self._splines[u]
            z = (frame[self.nodes[u]].to_numpy(dtype="float64") - self._mean[u]) / self._sd[u]
            cols.append(sp.transform(z[:, None]) - centre)
        return self._mean[v] + self._sd[v] * (np.hstack(cols) @ beta)

    def __repr__(self) -> str:
        return (f"AdditiveScore(m={self.n_samples}, d={self.n_variables}, n_knots={self.n_knots}, "
                f"degree={self.degree}, ridge={self.ridge:g}, penalty={self.penalty:g}, cache={self.cache_enabled})")
