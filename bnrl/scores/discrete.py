"""Scores of discrete Bayesian-network structures: BIC (eq. 10 for categorical CPTs) and BDeu.

.. warning::
   **Cost convention: LOWER IS BETTER**, as in :mod:`bnrl.scores` (eqs. 10, 14 minimise). pgmpy's ``BIC`` and
   ``BDeu`` structure scores are HIGHER-is-better: ``DiscreteBICScore`` is ``-2 x`` pgmpy's ``BIC`` (eq. 10:
   ``-2 log p(X; theta_hat, g) + d_theta log m``) and ``BDeuScore`` is ``-1 x`` pgmpy's ``BDeu`` (the negative
   log marginal likelihood). Both carry ``lower_is_better = True``.

Model: node ``i`` with ``r_i`` states and parent set ``P`` with ``q = prod_{p in P} r_p`` configurations,
``N_jk`` the number of rows with parents in configuration ``j`` and node ``i`` in state ``k``, ``N_j = sum_k
N_jk``, ``m`` rows. Both scores are sums of local terms over nodes (decomposable):

* BIC: ``ls(i, P) = -2 sum_jk N_jk log(N_jk / N_j) + q (r_i - 1) log m`` (:func:`discrete_bic_local`);
* BDeu with equivalent sample size ``ess``, ``a_j = ess / q``, ``a_jk = ess / (q r_i)``:
  ``ls(i, P) = -sum_j [lgamma(a_j) - lgamma(a_j + N_j)] - sum_jk [lgamma(a_jk + N_jk) - lgamma(a_jk)]``
  (:func:`bdeu_local`; unobserved parent configurations contribute 0).

Counts are vectorised: the family's codes are combined into one mixed-radix key per row and counted with
``np.bincount`` (``np.unique`` when the key space is much larger than the rows); every local score is cached
per ``(node, parent bitmask)``. The interface is that of :class:`bnrl.scores.linear.BICScore` where the structure
learners use it: ``nodes``, ``n_samples``, ``n_variables``, ``decomposable``, ``batch_local_scores(node,
masks)``, ``local_score(node, parents)``, ``score(graph)``, ``score_batch(adjacencies)``.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping
from numbers import Integral

import numpy as np
import pandas as pd  # noqa: F401  (doctest)
from scipy.special import gammaln

from bnrl.checks import check_bool, check_number
from bnrl.data.discrete import DEFAULT_MAX_STATES, DiscreteTable, encode_discrete
from bnrl.errors import ConfigError, GraphError, NodeMismatchError
from bnrl.graphs import GraphLike, to_adjacency
from bnrl.scores.linear import _mask_keys as _linear_mask_keys

__all__ = ["BDeuScore", "DiscreteBICScore", "bdeu_local", "discrete_bic_local", "is_discrete_score",
           "pnal_bic_local"]


def discrete_bic_local(counts: np.ndarray, q: float, m: int) -> float:
    """# eq. 10 for one categorical node -- ``-2 sum_jk N_jk log(N_jk/N_j) + q (r - 1) log m`` (lower is better).

    ``counts`` is ``(n_observed_configurations, r)``; ``q`` the number of parent configurations (all of them,
    observed or not: they are the CPT's columns).
    """
    n_j = counts.sum(axis=1, keepdims=True)
    nz = counts > 0
    ll = float((counts[nz] * np.log(counts[nz] / np.broadcast_to(n_j, counts.shape)[nz])).sum())
    return -2.0 * ll + float(q) * (counts.shape[1] - 1) * math.log(m)


def pnal_bic_local(counts: np.ndarray, q: float, m: int) -> float:
    """The penalised node-average likelihood of one family on a table with missing cells (Balov 2013,
    "Consistent model selection of discrete Bayesian networks from incomplete data", *Electron. J. Stat.* 7;
    bnlearn's ``pnal`` score) on eq. 10's scale: ``-2 (m / m_f) sum_jk N_jk log(N_jk/N_j) + q (r - 1) log m``.

    ``counts`` come from the ``m_f`` rows where the node and all its parents are observed (available cases);
    the log-likelihood per available row is scaled to the table's ``m`` rows so that families observed on
    different rows compare, and the penalty is BIC's. With no available row the family is unusable (``inf``).
    """
    m_f = float(counts.sum())
    if m_f <= 0:
        return math.inf
    n_j = counts.sum(axis=1, keepdims=True)
    nz = counts > 0
    ll = float((counts[nz] * np.log(counts[nz] / np.broadcast_to(n_j, counts.shape)[nz])).sum())
    return -2.0 * (m / m_f) * ll + float(q) * (counts.shape[1] - 1) * math.log(m)


def bdeu_local(counts: np.ndarray, q: float, ess: float) -> float:
    """Negative log BDeu marginal likelihood of one node's family (Heckerman et al. 1995; lower is better).

    ``-sum_j [lgamma(a_j) - lgamma(a_j + N_j)] - sum_jk [lgamma(a_jk + N_jk) - lgamma(a_jk)]`` with
    ``a_j = ess / q``, ``a_jk = ess / (q r)``, over the observed configurations (the others give 0).
    """
    r = counts.shape[1]
    a_j, a_jk = ess / q, ess / (q * r)
    n_j = counts.sum(axis=1)
    cfg = gammaln(a_j) - gammaln(a_j + n_j)
    cell = gammaln(a_jk + counts) - gammaln(a_jk)
    return -float(cfg.sum() + cell.sum())


def _mask_keys(masks: np.ndarray) -> list:
    return _linear_mask_keys(masks).tolist()


class _DiscreteScore:
    """Shared machinery: encoding, vectorised family counts, the local-score cache, graph scores."""

    lower_is_better = True
    decomposable = True
    #: What the score supports (read by the learners; :mod:`bnrl.scores.registry` says what each means).
    kind = "discrete"
    data_type = "discrete"
    supports_local_costs = True
    supports_fit_floor = True
    supports_missing = False

    def __init__(self, data, cache: bool = True, max_states: int = DEFAULT_MAX_STATES,
                 states: Mapping | None = None):
        table = data if isinstance(data, DiscreteTable) else encode_discrete(data, max_states=max_states,
                                                                             states=states, min_columns=2)
        check_bool("cache", cache)
        self.table = table
        self.nodes: list[Hashable] = table.columns
        self.states = table.states
        self.codes = table.codes
        self.cards = table.cardinalities
        self.n_samples, self.n_variables = table.codes.shape
        self.has_missing = table.has_missing
        self._observed = table.codes >= 0 if self.has_missing else None
        self.cache_enabled = cache
        self._index = {name: i for i, name in enumerate(self.nodes)}
        self._cache: dict[tuple[int, int], float] = {}
        self.cache_hits = self.cache_misses = 0

    # -- the local term (subclasses) -------------------------------------------------------------------
    def _local_from_counts(self, counts: np.ndarray, q: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- counts ------------------------------------------------------------------------------------------
    def family_counts(self, v: int, parents: np.ndarray) -> tuple[np.ndarray, float]:
        """``(counts, q)``: the ``(observed configurations, r_v)`` count table of node ``v`` on ``parents``
        (column indices) and the number ``q`` of parent configurations."""
        r = int(self.cards[v])
        x = self.codes[:, v]
        codes, n_rows = self.codes, self.n_samples
        if self.has_missing:  # available cases: the rows where the node and every parent are observed
            ok = self._observed[:, [v, *parents]].all(axis=1)
            codes, x, n_rows = codes[ok], x[ok], int(ok.sum())
        if len(parents) == 0:
            return np.bincount(x, minlength=r)[None, :].astype("float64"), 1.0
        cards = self.cards[parents]
        q = float(np.prod(cards.astype("float64")))
        if q * r < 2.0**62:
            key = np.zeros(n_rows, dtype=np.int64)
            for p, c in zip(parents, cards, strict=True):
                key = key * int(c) + codes[:, p]
            if q * r <= 4 * n_rows:
                counts = np.bincount(key * r + x, minlength=int(q) * r).reshape(int(q), r)
                return counts[counts.sum(axis=1) > 0].astype("float64"), q
            _, cfg = np.unique(key, return_inverse=True)
        else:
            _, cfg = np.unique(codes[:, parents], axis=0, return_inverse=True)
        cfg = cfg.reshape(-1)
        if len(cfg) == 0:
            return np.zeros((0, r)), q
        counts = np.bincount(cfg * r + x, minlength=(int(cfg.max()) + 1) * r).reshape(-1, r)
        return counts.astype("float64"), q

    # -- node / parent resolution ------------------------------------------------------------------------
    def _node(self, node) -> int:
        if node in self._index:
            return self._index[node]
        if isinstance(node, Integral) and not isinstance(node, bool) and 0 <= node < self.n_variables:
            return int(node)
        raise NodeMismatchError(f"unknown node {node!r}: the data's variables are {self.nodes[:10]}; pass a "
                                f"column name or an index 0..{self.n_variables - 1}")

    def _parents(self, v: int, parents: Iterable) -> np.ndarray:
        if isinstance(parents, str | bytes) or not isinstance(parents, Iterable):
            parents = [parents]
        idx = sorted({self._node(p) for p in parents})
        if v in idx:
            raise GraphError(f"node {self.nodes[v]!r} is listed among its own parents; self-loops are not allowed")
        return np.asarray(idx, dtype=np.int64)

    # -- local scores ------------------------------------------------------------------------------------
    def batch_local_scores(self, node, parent_masks) -> np.ndarray:
        """Local costs of ``node`` for ``K`` parent sets, boolean masks ``(K, d)`` -> ``(K,)``; cached."""
        v = self._node(node)
        masks = np.asarray(parent_masks)
        if masks.ndim == 1:
            masks = masks[None, :]
        if masks.ndim != 2 or masks.shape[1] != self.n_variables:
            raise GraphError(f"parent_masks must have shape (K, {self.n_variables}), got {masks.shape}")
        masks = masks != 0
        if masks[:, v].any():
            raise GraphError(f"a parent mask of node {self.nodes[v]!r} includes the node itself; no self-loops")
        out = np.empty(len(masks))
        keys = _mask_keys(masks) if self.cache_enabled else [None] * len(masks)
        for r, key in enumerate(keys):
            val = self._cache.get((v, key)) if key is not None else None
            if val is None:
                self.cache_misses += 1
                val = self._local_from_counts(*self.family_counts(v, np.flatnonzero(masks[r])))
                if key is not None:
                    self._cache[(v, key)] = val
            else:
                self.cache_hits += 1
            out[r] = val
        return out

    def local_score(self, node, parents: Iterable = ()) -> float:
        """Local cost of ``node`` with ``parents`` (lower is better); the graph's score is their sum."""
        v = self._node(node)
        mask = np.zeros((1, self.n_variables), dtype=bool)
        mask[0, self._parents(v, parents)] = True
        return float(self.batch_local_scores(v, mask)[0])

    def fit_floor(self) -> float:
        """A lower bound of every graph's cost: each node's fit term given all other nodes, no penalty.

        (The fit term only falls as parents are added, and BIC's penalty and the gap between BDeu's marginal
        likelihood and the maximum likelihood are >= 0.) RLSS normalises its reward between this and the
        empty graph."""
        total = 0.0
        for v in range(self.n_variables):
            counts, _ = self.family_counts(v, np.asarray([u for u in range(self.n_variables) if u != v]))
            n_j = counts.sum(axis=1, keepdims=True)
            nz = counts > 0
            ll = float((counts[nz] * np.log(counts[nz] / np.broadcast_to(n_j, counts.shape)[nz])).sum())
            total += -self._fit_scale * ll
        return total

    _fit_scale = 2.0

    def cache_info(self) -> dict[str, int]:
        """``{"hits", "misses", "size"}`` of the local-score cache."""
        return {"hits": self.cache_hits, "misses": self.cache_misses, "size": len(self._cache)}

    # -- graph scores ------------------------------------------------------------------------------------
    def _adjacency(self, graph: GraphLike) -> np.ndarray:
        if isinstance(graph, np.ndarray):
            if graph.ndim != 2 or graph.shape != (self.n_variables, self.n_variables):
                raise NodeMismatchError(f"an adjacency matrix over the data must be {self.n_variables} x "
                                        f"{self.n_variables}, got shape {graph.shape}")
            return graph
        return to_adjacency(graph, nodes=self.nodes).to_numpy()

    def score(self, graph: GraphLike) -> float:
        """Cost of a directed graph (adjacency ndarray / DataFrame / DiGraph; lower is better)."""
        return float(self.score_batch(self._adjacency(graph)[None])[0])

    def score_batch(self, adjacencies: np.ndarray) -> np.ndarray:
        """Costs of a batch ``(B, d, d)`` of adjacency matrices (row -> column) -> ``(B,)``; cyclic graphs too."""
        a = np.asarray(adjacencies)
        if a.ndim == 2:
            a = a[None]
        d = self.n_variables
        if a.ndim != 3 or a.shape[1:] != (d, d):
            raise NodeMismatchError(f"adjacencies must have shape (B, {d}, {d}), got {a.shape}")
        edges = a != 0
        if edges[:, np.arange(d), np.arange(d)].any():
            raise GraphError("a graph of the batch has a self-loop; set the diagonal to 0")
        total = np.zeros(len(edges))
        for v in range(d):
            masks = edges[:, :, v]
            uniq, inverse = np.unique(masks, axis=0, return_inverse=True)
            total += self.batch_local_scores(v, uniq)[inverse.reshape(-1)]
        return total

    def __repr__(self) -> str:
        return f"{type(self).__name__}(m={self.n_samples}, d={self.n_variables}, cache={self.cache_enabled})"


class DiscreteBICScore(_DiscreteScore):
    """BIC cost of a discrete DAG, eq. 10 with categorical CPTs (``-2 x`` pgmpy's ``BIC``); LOWER IS BETTER.

    ``data``: a DataFrame of states (or a :class:`~bnrl.data.discrete.DiscreteTable`), checked by
    :func:`~bnrl.data.discrete.encode_discrete` (``max_states``, ``states``). ``cache``: keep every local score.

    >>> df = pd.DataFrame({"a": [0, 1] * 50, "b": [0, 1] * 45 + [1, 0] * 5})
    >>> s = DiscreteBICScore(df)
    >>> s.score(np.array([[0, 1], [0, 0]])) < s.score(np.zeros((2, 2)))
    True
    """

    supports_missing = True  # on the available cases (pnal_bic_local)

    def _local_from_counts(self, counts: np.ndarray, q: float) -> float:
        if self.has_missing:
            return pnal_bic_local(counts, q, self.n_samples)
        return discrete_bic_local(counts, q, self.n_samples)


class BDeuScore(_DiscreteScore):
    """BDeu cost of a discrete DAG: ``-log p(data | g)`` under the BDeu prior (``-1 x`` pgmpy's ``BDeu``);
    LOWER IS BETTER. ``equivalent_sample_size`` (> 0, default 1) is the prior's weight in rows."""

    _fit_scale = 1.0

    def __init__(self, data, equivalent_sample_size: float = 1.0, cache: bool = True,
                 max_states: int = DEFAULT_MAX_STATES, states: Mapping | None = None):
        self.equivalent_sample_size = check_number("equivalent_sample_size", equivalent_sample_size, above=0)
        super().__init__(data, cache=cache, max_states=max_states, states=states)
        if self.has_missing:
            raise ConfigError("the table has missing cells: BDeu's marginal likelihood needs complete rows; score "
                              "it with 'bic' (the penalised node-average likelihood on the available cases)")

    def _local_from_counts(self, counts: np.ndarray, q: float) -> float:
        return bdeu_local(counts, q, self.equivalent_sample_size)

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", equivalent_sample_size={self.equivalent_sample_size})"


def is_discrete_score(score) -> bool:
    """True for a bnrl discrete score (:class:`DiscreteBICScore`, :class:`BDeuScore`)."""
    return isinstance(score, _DiscreteScore)

