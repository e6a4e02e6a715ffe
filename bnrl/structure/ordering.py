"""Order-based local search (Teyssier & Koller 2005), started from a search DAG's topological order.

bnrl's extension of Sec 3.2's greedy step, for scores that decompose over nodes (eq. 11's per-node-variance
BIC; GRSS). Under eq. 11 the members of a Markov equivalence class score the same and arc-space moves
(:func:`bnrl.structure.pruning.hill_climb`) stall far from the optimum. Searching over topological ORDERS
instead, where an order's score is that of the best DAG consistent with it, removes the acyclicity bookkeeping
and most of those plateaus.

Readings (each measured by ``benchmarks/bench_pruning.py``; the figures are in ``docs/readings.md``):

* The RL search's contribution is its order: ``order_search(search_graph, score)`` starts from
  ``networkx.lexicographical_topological_sort`` of the search's best DAG (deterministic tie-break).
* The parents of a node given the nodes before it: stepwise selection (each step adds or removes the one
  predecessor that lowers the node's local score ``m log(RSS_i/m) + |pa_i| log m`` the most, until none does);
  exact best-subset selection is exponential in the number of predecessors. Memoised per (node, predecessors).
* Moves: insertions (one node moved to another position; only it and the nodes it passes change parent
  sets), taken node by node, each node to its best position, until a full pass improves nothing. Adjacent
  swaps alone stall higher on the benchmark.
* Iterated local search: from the best order so far, ``restarts`` times move ``kick`` random nodes to random
  positions and climb again; keep the result when it scores lower. Same ``seed``, same result.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np

from bnrl.checks import check_int, check_number, check_seed
from bnrl.errors import ConfigError, NodeMismatchError
from bnrl.graphs import check_dag
from bnrl.scores.discrete import is_discrete_score
from bnrl.scores.linear import BICScore, LinearGaussianScore, bic_nonequal_variance

__all__ = ["OrderSearchResult", "best_parents", "order_search", "order_search_equal"]


@dataclass(frozen=True, eq=False)
class OrderSearchResult:
    """Result of :func:`order_search_result`: ``graph`` (the best DAG found), ``order`` (its topological
    order, node names), ``score`` (its score, lower is better), ``start_score`` (the start order's best DAG),
    ``climbs`` (local searches run: 1 + restarts) and ``improved_by_restart`` (restarts that lowered it)."""

    graph: nx.DiGraph
    order: list[Hashable]
    score: float
    start_score: float
    climbs: int
    improved_by_restart: int


def _check_decomposable(score):
    if not isinstance(score, LinearGaussianScore) and not is_discrete_score(score):
        raise ConfigError(
            f"score must be a bnrl BICScore, GRSSScore, DiscreteBICScore or BDeuScore (lower is better), got "
            f"{type(score).__name__}"
        )
    if not score.decomposable:
        raise ConfigError(
            "order search needs a score that is a sum over nodes (variance='nonequal', eq. 11); the "
            "equal-variance BIC is not, so use bnrl.structure.pruning.hill_climb with it instead"
        )
    return score


class _Selector:
    """Stepwise parent selection of each node among an allowed set, memoised on (node, allowed bitmask).

    Under a linear-Gaussian score the selection runs on bitmasks: for each (node, current parent set) met,
    the local terms of every set one parent away (added or removed) are computed once, as one vector (the
    sets never seen before in one stacked solve, their ``RSS_i`` through the score's cache), so a stepwise
    step under any allowed set is one indexing and one ``argmin``. The terms are those :meth:`local` returns
    and the candidates are taken in column order, so the steps are the ones the mask path
    (:meth:`_best_masks`) takes; only the bookkeeping is shared between allowed sets."""

    def __init__(self, score):
        self.score = score
        self.d, self.m = score.n_variables, score.n_samples
        self.memo: dict[tuple[int, int], tuple[float, int]] = {}
        fast = isinstance(score, LinearGaussianScore) and not score.supports_local_costs
        self._terms: list[dict[int, float]] | None = [{} for _ in range(self.d)] if fast else None
        self._eager = fast and isinstance(score, BICScore)  # one Gram solve per set: batches cost little more
        self._flips: dict[int, tuple[np.ndarray, list[int]]] = {}  # node -> (the other nodes, their bits)
        self._steps: dict[tuple[int, int], np.ndarray] = {}  # (node, parent bits) -> terms one flip away

    def local(self, v: int, masks: np.ndarray) -> np.ndarray:
        """Node ``v``'s term of eq. 11 for each parent mask (``bic_nonequal_variance`` on one node); a discrete
        score's own local terms (:mod:`bnrl.scores.discrete`)."""
        if self.score.supports_local_costs:
            return self.score.batch_local_scores(v, masks)
        return bic_nonequal_variance(self.score.batch_local_rss(v, masks)[:, None], masks.sum(axis=1), self.m)

    def _terms_of(self, v: int, keys: list[int]) -> list[float]:
        """:meth:`local` of node ``v`` for the parent bitmasks ``keys``; the ones not memoised yet are
        computed in one batch (``RSS_i`` through the score's cache, then eq. 11's term, as :meth:`local`)."""
        memo = self._terms[v]
        miss = [key for key in keys if key not in memo]
        if miss:
            keys_arr = np.array(miss, dtype="int64" if self.d <= 62 else object)  # as _mask_keys writes them
            masks = (keys_arr[:, None] >> np.arange(self.d)) & 1 != 0
            rss = self.score._cached_rss(v, masks, keys_arr)
            memo.update(zip(miss, bic_nonequal_variance(rss[:, None], masks.sum(axis=1), self.m).tolist(),
                            strict=True))
        return [memo[key] for key in keys]

    def _step_terms(self, v: int, cur: int) -> np.ndarray:
        """The terms of node ``v`` with parent set ``cur`` with node ``u`` added or removed, at index ``u``
        (``inf`` at ``v``)."""
        hit = self._steps.get((v, cur))
        if hit is None:
            if v not in self._flips:
                others = [u for u in range(self.d) if u != v]
                self._flips[v] = (np.array(others), [1 << u for u in others])
            others, bits = self._flips[v]
            hit = np.full(self.d, np.inf)
            hit[others] = self._terms_of(v, [cur ^ b for b in bits])
            self._steps[(v, cur)] = hit
        return hit

    def best(self, v: int, allowed: int) -> tuple[float, int]:
        """(local score, parent bitmask) of node ``v`` with parents chosen among the bits of ``allowed``."""
        key = (v, allowed)
        hit = self.memo.get(key)
        if hit is not None:
            return hit
        cand = [u for u in range(self.d) if allowed >> u & 1]
        hit = self._best_bits(v, cand) if self._terms is not None else self._best_masks(v, cand)
        self.memo[key] = hit
        return hit

    def _best_bits(self, v: int, cand: list[int]) -> tuple[float, int]:
        """Stepwise selection on bitmasks (a linear-Gaussian score): each step adds or removes the candidate
        whose term is lowest (the first such in column order) while that lowers the term, as
        :meth:`_best_masks` does."""
        cur, value = 0, self._terms_of(v, [0])[0]
        idx = np.array(cand, dtype=np.intp)
        while cand:
            if self._eager:
                vals = self._step_terms(v, cur)[idx]
            else:
                vals = np.array(self._terms_of(v, [cur ^ 1 << u for u in cand]))
            b = int(np.argmin(vals))
            if not vals[b] < value - 1e-9 * max(1.0, abs(value)):
                break
            cur, value = cur ^ 1 << cand[b], float(vals[b])
        return value, cur

    def _best_masks(self, v: int, cand: list[int]) -> tuple[float, int]:
        """Stepwise selection on boolean masks through :meth:`local` (any decomposable score)."""
        cur = np.zeros(self.d, dtype=bool)
        value = float(self.local(v, cur[None])[0])
        while cand:
            moves = np.repeat(cur[None], len(cand), axis=0)
            moves[np.arange(len(cand)), cand] = ~cur[cand]
            vals = self.local(v, moves)
            b = int(np.argmin(vals))
            if not vals[b] < value - 1e-9 * max(1.0, abs(value)):
                break
            cur, value = moves[b], float(vals[b])
        mask = sum(1 << int(u) for u in np.flatnonzero(cur))
        return value, mask


def best_parents(score, node, candidates: Sequence) -> list[Hashable]:
    """The parents of ``node`` chosen among ``candidates`` by stepwise selection under ``score`` (eq. 11)."""
    _check_decomposable(score)
    sel = _Selector(score)
    v = score._node(node)
    allowed = 0
    for c in candidates:
        u = score._node(c)
        if u == v:
            raise ConfigError(f"node {node!r} is among its own candidate parents; self-loops are not allowed")
        allowed |= 1 << u
    _, mask = sel.best(v, allowed)
    return [score.nodes[u] for u in range(score.n_variables) if mask >> u & 1]


def _start_order(start, score) -> list[int]:
    nodes = list(score.nodes)
    if isinstance(start, nx.DiGraph):
        g = check_dag(start)
        if set(g.nodes) != set(nodes):
            raise NodeMismatchError(
                f"the start graph's nodes {sorted(map(str, g.nodes))[:10]} are not the score's variables "
                f"{[str(n) for n in nodes[:10]]}; build the score on the same data"
            )
        rank = {n: i for i, n in enumerate(nodes)}
        return [rank[n] for n in nx.lexicographical_topological_sort(g, key=lambda n: rank[n])]
    order = [score._node(n) for n in start]
    if sorted(order) != list(range(len(nodes))):
        raise NodeMismatchError(
            f"a start order must list every one of the {len(nodes)} variables exactly once, got {list(start)!r}"
        )
    return order


def _locals(sel: _Selector, order: list[int]) -> tuple[list[int], list[tuple[float, int]]]:
    prefix = [0] * (len(order) + 1)
    for i, v in enumerate(order):
        prefix[i + 1] = prefix[i] | 1 << v
    return prefix, [sel.best(v, prefix[i]) for i, v in enumerate(order)]


def _best_insertion(sel: _Selector, order: list[int], prefix: list[int], local, i: int) -> tuple[float, int]:
    """(change of the score, new position) of the best move of ``order[i]`` to another position."""
    v, bv = order[i], 1 << order[i]
    best_delta, best_j = 0.0, i
    passed, allowed = 0.0, prefix[i]  # moving right: each passed node loses v, v gains it
    for j in range(i + 1, len(order)):
        w = order[j]
        passed += sel.best(w, prefix[j] & ~bv)[0] - local[j][0]
        allowed |= 1 << w
        delta = passed + sel.best(v, allowed)[0] - local[i][0]
        if delta < best_delta:
            best_delta, best_j = delta, j
    passed = 0.0  # moving left: each passed node gains v, v loses it
    for j in range(i - 1, -1, -1):
        w = order[j]
        passed += sel.best(w, prefix[j] | bv)[0] - local[j][0]
        delta = passed + sel.best(v, prefix[j])[0] - local[i][0]
        if delta < best_delta:
            best_delta, best_j = delta, j
    return best_delta, best_j


def _climb(sel: _Selector, order: list[int]) -> tuple[float, list[int], list[tuple[float, int]]]:
    """Move one node at a time to its best position (insertion moves), until no move lowers the score."""
    prefix, local = _locals(sel, order)
    improved = True
    while improved:
        improved = False
        for v in list(order):
            i = order.index(v)
            tol = 1e-9 * max(1.0, abs(sum(s for s, _ in local)))
            delta, j = _best_insertion(sel, order, prefix, local, i)
            if delta < -tol:
                order.insert(j, order.pop(i))
                prefix, local = _locals(sel, order)
                improved = True
    return sum(s for s, _ in local), order, local


def _graph(order: list[int], local, nodes: list) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(nodes)
    for v, (_, mask) in zip(order, local, strict=True):
        g.add_edges_from((nodes[u], nodes[v]) for u in range(len(nodes)) if mask >> u & 1)
    return g


def order_search_result(start, score, restarts: int = 20, kick: int = 3, seed: int = 0) -> OrderSearchResult:
    """:func:`order_search` with its bookkeeping (:class:`OrderSearchResult`)."""
    _check_decomposable(score)
    return _order_search(start, score, restarts, kick, seed)


def _order_search(start, score, restarts: int, kick: int, seed: int) -> OrderSearchResult:
    """The order search under any object with ``nodes``, ``n_variables``, ``n_samples``, ``_node`` and the
    local costs (``batch_local_scores`` or ``batch_local_rss``); the public functions check the score."""
    restarts, kick = check_int("restarts", restarts, minimum=0), check_int("kick", kick, minimum=1)
    check_seed("seed", seed)
    nodes = list(score.nodes)
    order = _start_order(start, score)
    sel = _Selector(score)
    rng = np.random.default_rng(int(seed))
    best, order, local = _climb(sel, order)
    start_score, improved = best, 0
    d = len(order)
    for _ in range(restarts if d > 1 else 0):
        trial = list(order)
        for _ in range(kick):
            v = trial.pop(int(rng.integers(d)))
            trial.insert(int(rng.integers(d)), v)
        value, trial, trial_local = _climb(sel, trial)
        if value < best - 1e-9 * max(1.0, abs(best)):
            best, order, local, improved = value, trial, trial_local, improved + 1
    return OrderSearchResult(graph=_graph(order, local, nodes), order=[nodes[v] for v in order], score=best,
                             start_score=start_score, climbs=1 + restarts, improved_by_restart=improved)


def order_search(start, score, restarts: int = 20, kick: int = 3, seed: int = 0) -> nx.DiGraph:
    """The best DAG found by order-based local search from ``start`` under a decomposable ``score``.

    ``start``: a DAG (its topological order is the start) or a sequence of every variable. ``restarts``
    iterated-local-search rounds each move ``kick`` random nodes to random positions before climbing again.
    Returns a DiGraph over the score's variables; its score is never above the start order's best DAG.
    """
    return order_search_result(start, score, restarts=restarts, kick=kick, seed=seed).graph


class _EqualVarianceMajoriser:
    """A decomposable upper bound of the equal-variance BIC, tight at ``R0`` (see :func:`order_search_equal`)."""

    supports_local_costs = True  # the order search takes its local costs as they are

    def __init__(self, score, r0: float):
        self.score, self.r0 = score, float(r0)
        self.nodes, self.n_variables, self.n_samples = score.nodes, score.n_variables, score.n_samples
        self._node = score._node

    def batch_local_scores(self, v: int, masks: np.ndarray) -> np.ndarray:
        d, m = self.n_variables, self.n_samples
        return d * m * self.score.batch_local_rss(v, masks) / self.r0 + masks.sum(axis=1) * np.log(m)


def order_search_equal(start, score, restarts: int = 20, kick: int = 3, seed: int = 0,
                       max_rounds: int = 20) -> nx.DiGraph:
    """Order search under the equal-variance BIC, which is not a sum over nodes, by majorise-minimise.

    ``S(g) = d m log(R(g) / (d m)) + k(g) log m`` with ``R = sum_i RSS_i``. The log is concave, so at any
    ``R0 > 0`` ``S(g) <= d m log(R0 / (d m)) + d m (R(g) - R0) / R0 + k(g) log m`` with equality at
    ``R(g) = R0``; up to a constant the bound is the decomposable ``sum_i [d m RSS_i / R0 + |pa_i| log m]``.
    Each round runs the order search on that bound, from the current graph's order, with ``R0`` the current
    graph's ``R``; the new graph's bound is at most the current graph's, which is its true score, so ``S``
    never rises. Rounds stop when ``S`` stops falling (or after ``max_rounds``). ``score`` is a bnrl
    ``BICScore(variance="equal")``; ``start`` a DAG or an order, as for :func:`order_search`.
    """
    if not isinstance(score, LinearGaussianScore) or score.variance != "equal":
        raise ConfigError(
            f"order_search_equal needs a bnrl score with variance='equal', got {score!r}; for scores that are "
            "sums over nodes use order_search"
        )
    max_rounds = check_int("max_rounds", max_rounds, minimum=1)
    check_seed("seed", seed)
    nodes = list(score.nodes)
    order = _start_order(start, score)
    if isinstance(start, nx.DiGraph):
        graph = nx.DiGraph(start)
    else:  # an order alone: its complete DAG sets the first R0 (the smallest R the order allows)
        graph = nx.DiGraph([(nodes[a], nodes[b]) for i, a in enumerate(order) for b in order[i + 1:]])
        graph.add_nodes_from(nodes)
    best = score.score(graph)
    for _ in range(max_rounds):
        r0 = float(score.graph_rss(graph).sum())
        if not r0 > 0:
            break
        trial = _order_search(graph, _EqualVarianceMajoriser(score, r0), restarts, kick, seed).graph
        value = score.score(trial)
        if not value < best - 1e-9 * max(1.0, abs(best)):
            break
        graph, best = trial, value
    return graph


def random_restart_order_search(score, time_budget_s: float, seed: int = 0) -> tuple[nx.DiGraph, int]:
    """Order search from uniformly random orders, restarted until ``time_budget_s`` seconds have passed (at
    least one climb runs): the peer that the RL search must beat at the same wall time
    (``benchmarks/bench_scaling.py``).

    Each climb is :func:`order_search` (``order_search_equal`` for an equal-variance BIC) with no kicks.
    Returns the best DAG by ``score`` and the number of climbs that finished.
    """
    import time

    budget = check_number("time_budget_s", time_budget_s, above=0, hint="seconds, e.g. 60")
    check_seed("seed", seed)
    equal = isinstance(score, LinearGaussianScore) and score.variance == "equal"
    if not equal:
        _check_decomposable(score)
    rng = np.random.default_rng(int(seed))
    nodes = list(score.nodes)
    start, best, best_value, climbs = time.perf_counter(), None, np.inf, 0
    while best is None or time.perf_counter() - start < budget:
        order = [nodes[i] for i in rng.permutation(len(nodes))]
        g = order_search_equal(order, score, restarts=0) if equal else order_search(order, score, restarts=0)
        value, climbs = score.score(g), climbs + 1
        if value < best_value:
            best, best_value = g, value
    return best, climbs
