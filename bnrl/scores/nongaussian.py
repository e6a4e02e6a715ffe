"""An identifiable, decomposable score for linear SEMs with non-Gaussian noise.

.. warning:: LOWER IS BETTER, as every bnrl score (:mod:`bnrl.scores`).

Why: under eq. 11 the members of a Markov equivalence class score the same, so a linear SEM with non-Gaussian
noise (LiNGAM, Shimizu et al. 2006) -- which IS identifiable from the data -- is learnt only up to its class,
and the eq. 11 optimum can even be a wrong DAG. Its likelihood orients the arcs: the noise of each node is
the residual of its regression on its parents, and only the true graph leaves independent, non-Gaussian
residuals.

The score (:func:`negentropy_local_cost` for one node)
------------------------------------------------------
For a linear SEM ``x_i = b_i^T x_pa(i) + e_i`` the Jacobian of ``x -> e`` is triangular with unit diagonal,
so ``-2 log p(X) = -2 sum_i sum_k log p_i(e_ik)``. With ``p_i`` the density of ``sigma_i u_i`` (``u_i``
standardised) and its average log-density replaced by minus its differential entropy,
``-2 log p(X) ~ sum_i 2m [log sigma_i + H(u_i)]``. Write ``H(u) = H(N(0,1)) - J(u)`` (``J`` the negentropy)
and estimate ``J`` by Hyvärinen's (1998) maximum-entropy approximation, the one DirectLiNGAM's pairwise
likelihood ratio uses (Hyvärinen & Smith 2013):

    ``J(u) ~ k1 (E[log cosh u] - gamma)^2 + k2 (E[u exp(-u^2/2)])^2``,  ``k1 = 79.047``, ``k2 = 7.4129``,

``gamma = E[log cosh Z]`` for ``Z ~ N(0, 1)``. Up to a graph-independent constant the local cost of node
``i`` with parents ``P`` is then

    ``ls(i, P) = m log(RSS_i(P) / m) + |P| log m - w max(0, T_i(P) - tau)``,   ``T_i(P) = 2 m J(u_i(P))``

(the first two terms are node ``i``'s term of eq. 11), with ``u_i(P)`` the least-squares residual of ``i``
on ``P`` (with intercept) divided by its root mean square. The score of a graph is the sum of its nodes'
local costs, so it is decomposable: the order search, the exact DP and the RLSS reward use it unchanged.

The weight ``w`` (default 1/4; ``w = 1`` is the approximate likelihood itself) tempers the non-Gaussian
term. Reading: the max-entropy ``J`` is an approximation whose sampling fluctuation between nested parent
sets grows with its size, unlike a likelihood ratio's chi-square; at ``w = 1`` a zero-coefficient parent
can lift a strongly non-Gaussian residual's ``T`` by more than eq. 11's ``log m`` edge penalty and be kept.
Orientation evidence (``T`` of a true residual against a mixed one) is far larger, so a quarter of it still
orients. ``tests/test_nongauss_score.py`` and ``bnrl bench structure --scores nongauss`` measure both.

The fall-back to eq. 11 (the decision rule)
-------------------------------------------
``T_i(P)`` is the test statistic of "node ``i``'s residual is Gaussian". Under that null, for large ``m``,
``T = 2 k1 v1 chi2_1 + 2 k2 v2 chi2_1`` (two independent ``chi2_1``: the even and odd moment are
uncorrelated), where ``v1 = Var(log cosh Z - c Z^2)`` and ``v2 = Var(Z exp(-Z^2/2) - c' Z)`` are the
variances of the two sample moments once the residual is centred and scaled by its own mean and root mean
square (``c``, ``c'`` the regression coefficients that removes; :func:`null_moments`). The threshold
``tau`` is the ``1 - alpha`` quantile of that null (:func:`gaussian_threshold`; ``alpha = 1e-3`` by
default). A residual with ``T <= tau`` "looks Gaussian" and its local cost IS eq. 11's; above ``tau`` only
the excess ``T - tau`` is credited (a soft threshold, so that a chance exceedance on Gaussian data moves a
cost by little rather than by ``tau``). Gaussian data therefore get eq. 11 up to rare, small corrections;
non-Gaussian residuals have ``T`` growing like ``m`` and the score tends to the LiNGAM likelihood.

Cost: a local cost needs the residual vector (``O(m d)``) on top of eq. 11's Gram solve; the values are
cached per ``(node, parent set)``. Discrete tables are refused (:class:`~bnrl.errors.ConfigError`): their
states have no additive residual.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache

import numpy as np
import pandas as pd

from bnrl.checks import check_number
from bnrl.data.discrete import infer_data_type
from bnrl.errors import ConfigError
from bnrl.graphs import GraphLike
from bnrl.scores.linear import BICScore, _mask_keys, _solve_stack, through_cache

__all__ = ["K1", "K2", "NonGaussianScore", "gaussian_threshold", "negentropy_local_cost", "negentropy_maxent",
           "null_moments"]

#: Hyvärinen's (1998) maximum-entropy constants for ``G1 = log cosh`` and ``G2 = u exp(-u^2/2)``.
K1, K2 = 79.047, 7.4129
# rows of residual vectors built at once (each m floats)
_CHUNK_ENTRIES = 2_000_000


@lru_cache(maxsize=1)
def null_moments() -> tuple[float, float, float]:
    """``(gamma, v1, v2)`` for ``Z ~ N(0, 1)``: ``gamma = E[log cosh Z]`` and the large-sample variances of
    the two sample moments of a residual standardised by its own mean and root mean square (module docstring)."""
    x, w = np.polynomial.hermite.hermgauss(160)  # E[f(Z)] = sum_i w_i f(sqrt(2) x_i) / sqrt(pi)
    z, w = math.sqrt(2.0) * x, w / math.sqrt(math.pi)
    g1 = np.abs(z) + np.log1p(np.exp(-2.0 * np.abs(z))) - math.log(2.0)
    g2 = z * np.exp(-0.5 * z * z)
    gamma = float(w @ g1)
    c = float(w @ ((g1 - gamma) * (z * z - 1))) / 2.0  # Cov(G1, Z^2) / Var(Z^2)
    v1 = float(w @ (g1 - gamma - c * (z * z - 1)) ** 2)
    c2 = float(w @ (g2 * z))  # Cov(G2, Z) / Var(Z)
    v2 = float(w @ (g2 - c2 * z) ** 2)
    return float(gamma), float(v1), float(v2)


@lru_cache(maxsize=16)
def gaussian_threshold(alpha: float = 1e-3) -> float:
    """``tau``: the ``1 - alpha`` quantile of ``T = 2 k1 v1 chi2_1 + 2 k2 v2 chi2_1``, the null law of the
    Gaussianity statistic ``T = 2 m J(u)`` of a Gaussian residual (module docstring)."""
    from scipy.optimize import brentq
    from scipy.stats import chi2, norm

    alpha = check_number("alpha", alpha, above=0, below=1, hint="e.g. 1e-3")
    _, v1, v2 = null_moments()
    a, b = 2 * K1 * v1, 2 * K2 * v2
    nodes, weights = np.polynomial.legendre.leggauss(400)

    def sf(t: float) -> float:  # P(a X + b W^2 > t), X ~ chi2_1, W ~ N(0, 1), by Gauss-Legendre over W
        top = math.sqrt(t / b)
        w = 0.5 * top * (nodes + 1.0)
        inner = 0.5 * top * float((weights * chi2.sf((t - b * w * w) / a, 1) * norm.pdf(w)).sum())
        return 2.0 * inner + chi2.sf(t / b, 1)

    return float(brentq(lambda t: sf(t) - alpha, 1e-6, 200.0 * (a + b)))


def negentropy_maxent(u: np.ndarray) -> np.ndarray:
    """Hyvärinen's maximum-entropy negentropy ``k1 (E[log cosh u] - gamma)^2 + k2 (E[u e^{-u^2/2}])^2`` of
    each row of ``u`` (standardised samples on the last axis); ``>= 0``, near 0 for Gaussian rows."""
    gamma, _, _ = null_moments()
    au = np.abs(u)
    a = (au + np.log1p(np.exp(-2.0 * au))).mean(axis=-1) - math.log(2.0) - gamma
    b = (u * np.exp(-0.5 * u * u)).mean(axis=-1)
    return K1 * a * a + K2 * b * b


def negentropy_local_cost(rss, t_stat, n_parents, m: int, tau: float, weight: float = 1.0) -> np.ndarray:
    """# The non-Gaussian local cost -- ``m log(RSS/m) + |P| log m - w max(0, T - tau)`` (lower is better).

    Eq. 11's term of one node, less the soft-thresholded Gaussianity statistic ``T = 2 m J(u)`` of its
    residual (the module docstring derives it from the LiNGAM likelihood). Elementwise over arrays.
    """
    rss = np.maximum(np.asarray(rss, dtype="float64"), np.finfo("float64").tiny)
    excess = np.maximum(np.asarray(t_stat, dtype="float64") - tau, 0.0)
    return m * np.log(rss / m) + np.asarray(n_parents, dtype="float64") * math.log(m) - weight * excess


class NonGaussianScore(BICScore):
    """Eq. 11 plus the LiNGAM likelihood's non-Gaussianity term, per node; decomposable, LOWER IS BETTER.

    Parameters
    ----------
    data
        ``m x d`` DataFrame or 2-D array of real numbers (as :class:`~bnrl.scores.linear.BICScore`). A table whose
        columns are discrete states (text, or integers with at most ``max_states`` values) is refused.
    weight
        ``w`` in ``(0, 1]``, the weight of the non-Gaussian term (module docstring).
    alpha
        Level of the Gaussianity test that decides between the non-Gaussian term and eq. 11 (module
        docstring): residuals with ``T <= gaussian_threshold(alpha)`` are scored by eq. 11 exactly.
    cache, max_states
        Cache the local costs per (node, parent set); the discrete-column rule of :mod:`bnrl.data.discrete`.

    ``local_score``, ``batch_local_scores``, ``score`` and ``score_batch`` are the non-Gaussian costs;
    ``local_rss`` / ``batch_local_rss`` stay the least-squares residual sums of squares.
    """

    kind = "non-gaussian"
    supports_local_costs = True  # its local costs are not eq. 11's formula of the RSS
    supports_fit_floor = True

    def __init__(self, data, alpha: float = 1e-3, weight: float = 0.25, cache: bool = True, max_states: int = 50):
        _refuse_discrete(data, max_states)
        self.weight = check_number("weight", weight, above=0, maximum=1, hint="e.g. 0.25")
        self.alpha = check_number("alpha", alpha, above=0, below=1, hint="e.g. 1e-3")
        self.tau = gaussian_threshold(float(alpha))
        self._t_cache: dict[tuple[int, object], float] = {}
        super().__init__(data, variance="nonequal", cache=cache)

    def _setup(self, xc: np.ndarray) -> None:
        super()._setup(xc)
        self._xc = xc

    # -- the statistic ------------------------------------------------------------------------------------
    def _t_sets(self, v: int, idx: np.ndarray) -> np.ndarray:
        """``T = 2 m J(u)`` of node ``v``'s residual on each parent set (rows of ``idx``, one size)."""
        k, j = idx.shape
        m, d = self._xc.shape
        y = self._xc[:, v]
        if j == 0:
            u = y / math.sqrt(max(float(y @ y) / m, np.finfo("float64").tiny))
            return np.full(k, 2.0 * m * float(negentropy_maxent(u)))
        g = self._gram
        out = np.empty(k)
        step = max(1, _CHUNK_ENTRIES // m)
        for s in range(0, k, step):
            sub = idx[s : s + step]
            beta = _solve_stack(g[sub[:, :, None], sub[:, None, :]], g[sub, v])
            coef = np.zeros((len(sub), d))
            np.put_along_axis(coef, sub, beta, axis=1)
            r = y[None, :] - coef @ self._xc.T  # (K, m) residuals
            scale = np.sqrt(np.maximum((r * r).mean(axis=1, keepdims=True), np.finfo("float64").tiny))
            out[s : s + step] = 2.0 * m * negentropy_maxent(r / scale)
        return out

    def _t_masks(self, v: int, masks: np.ndarray) -> np.ndarray:
        sizes = masks.sum(axis=1)
        t = np.empty(len(masks))
        for j in np.unique(sizes):
            rows = np.flatnonzero(sizes == j)
            t[rows] = self._t_sets(v, np.nonzero(masks[rows])[1].reshape(len(rows), int(j)))
        return t

    def _cached_t(self, v: int, masks: np.ndarray, keys=None) -> np.ndarray:
        """``T`` of node ``v`` for each parent mask, through the cache (the costs are combined on the fly)."""
        if not self.cache_enabled:
            return self._t_masks(v, masks)
        if keys is None:
            keys = _mask_keys(masks)
        return through_cache(self._t_cache, v, masks, keys, self._t_masks)[0]

    def _cached_local(self, v: int, masks: np.ndarray, keys=None) -> np.ndarray:
        if keys is None and self.cache_enabled:
            keys = _mask_keys(masks)
        rss = self._cached_rss(v, masks, keys)
        t = self._cached_t(v, masks, keys)
        return negentropy_local_cost(rss, t, masks.sum(axis=1), self.n_samples, self.tau, self.weight)

    # -- public local terms -------------------------------------------------------------------------------
    def gaussianity_statistic(self, node, parents: Iterable = ()) -> float:
        """``T = 2 m J(u)`` of ``node``'s least-squares residual on ``parents`` (large: non-Gaussian)."""
        v = self._node(node)
        return float(self._t_sets(v, self._parents(v, parents)[None, :])[0])

    def looks_gaussian(self, node, parents: Iterable = ()) -> bool:
        """The decision rule: ``T <= tau``, so ``node``'s local cost on ``parents`` is eq. 11's exactly."""
        return self.gaussianity_statistic(node, parents) <= self.tau

    def batch_local_scores(self, node, parent_masks) -> np.ndarray:
        """Local costs of ``node`` for ``K`` boolean parent masks ``(K, d)`` (cached); the searches' fast path."""
        v = self._node(node)
        return self._cached_local(v, self._check_masks(v, parent_masks))

    def local_score(self, node, parents: Iterable = ()) -> float:
        """Local cost ``m log(RSS/m) + |P| log m - w max(0, T - tau)`` of ``node`` on ``parents``."""
        return float(self._cached_local(*self._one_mask(node, parents))[0])

    def fit_floor(self) -> float:
        """The complete graph's cost without its edge penalty (RLSS's normalisation bound of eq. 13's ``S``)."""
        d = self.n_variables
        return float(self.score(~np.eye(d, dtype=bool))) - d * (d - 1) * math.log(self.n_samples)

    # -- graph scores ---------------------------------------------------------------------------------------
    def score(self, graph: GraphLike) -> float:
        """Cost of a directed graph: the sum of its nodes' local costs (lower is better)."""
        return float(self.score_batch(self._adjacency(graph)[None])[0])

    def score_batch(self, adjacencies: np.ndarray) -> np.ndarray:
        """Costs of a batch ``(B, d, d)`` of adjacency matrices -> ``(B,)``; cyclic graphs are scored too."""
        a = np.asarray(adjacencies)
        a = a[None] if a.ndim == 2 else a
        self.batch_graph_rss(a)  # validates the batch (shape, dtype, NaN, self-loops) and fills the RSS cache
        edges = a != 0
        out = np.zeros(len(edges))
        for v in range(self.n_variables):  # each node's distinct parent sets once, by bitmask key
            keys = _mask_keys(edges[:, :, v])
            uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
            out += self._cached_local(v, edges[first, :, v], uniq)[inverse.reshape(-1)]
        return out

    def clear_cache(self) -> None:
        """Empty the RSS and local-cost caches."""
        super().clear_cache()
        self._t_cache.clear()

    def __repr__(self) -> str:
        return (f"NonGaussianScore(m={self.n_samples}, d={self.n_variables}, weight={self.weight}, alpha={self.alpha}, "
                f"tau={self.tau:.3g})")


def _refuse_discrete(data, max_states: int) -> None:
    """A table of discrete states has no additive residual: a :class:`ConfigError` naming the scores that fit."""
    frame = pd.DataFrame(data) if isinstance(data, np.ndarray) and data.ndim == 2 else data
    if not isinstance(frame, pd.DataFrame):
        return  # BICScore's validation names the problem
    try:
        kind = infer_data_type(frame, max_states)
    except ConfigError:
        raise
    except Exception:  # mixed or empty tables: BICScore's validation reports them
        return
    if kind == "discrete":
        raise ConfigError(
            "the non-Gaussian score models each variable as a linear function of its parents plus a "
            "continuous non-Gaussian noise, but this table is discrete (text states, or integers with at most "
            f"{max_states} values per column); use score 'discrete_bic' or 'bdeu' for discrete data"
        )
