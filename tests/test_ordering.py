"""Order-based local search (bnrl's extension of Sec 3.2's greedy step for eq. 11) and RLSS_P's "auto" step."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from bnrl.data import make_benchmark
from bnrl.errors import ConfigError, CyclicGraphError, NodeMismatchError
from bnrl.graphs import is_dag
from bnrl.scores.linear import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.ordering import best_parents, order_search, order_search_result
from bnrl.structure.rlss import RLSS_P


@pytest.fixture(scope="module")
def bench():
    ds = make_benchmark(d=8, n=2000, edge_prob=0.5, noise="nongaussian", seed=2)
    return ds, BICScore(ds.data, variance="nonequal")


def _order_value(score, order):
    """The order's score, recomputed from scratch: each node's stepwise parents among the nodes before it."""
    return sum(score.local_score(v, best_parents(score, v, order[:i])) for i, v in enumerate(order))


def test_order_search_reaches_the_exact_optimum_and_is_consistent(bench):
    ds, score = bench
    optimum = exact_search(score).score
    start = list(np.random.default_rng(0).permutation(ds.data.columns))
    res = order_search_result(start, score, restarts=10, seed=0)
    assert res.score == pytest.approx(optimum, abs=1e-6)
    assert res.score <= res.start_score + 1e-9 and res.climbs == 11
    g = res.graph
    assert is_dag(g) and set(g.nodes) == set(ds.data.columns)
    assert score.score(g) == pytest.approx(res.score)
    rank = {n: i for i, n in enumerate(res.order)}
    assert all(rank[u] < rank[v] for u, v in g.edges)  # every arc follows the returned order
    assert _order_value(score, res.order) == pytest.approx(res.score)


def test_order_search_climb_is_a_local_optimum_under_insertions(bench):
    ds, score = bench
    res = order_search_result(list(ds.data.columns)[::-1], score, restarts=0)
    assert res.score == pytest.approx(res.start_score) and res.improved_by_restart == 0
    order = res.order
    for i in range(len(order)):  # no single node moved elsewhere lowers the score
        for j in range(len(order)):
            if i != j:
                moved = order[:i] + order[i + 1 :]
                moved.insert(j, order[i])
                assert _order_value(score, moved) >= res.score - 1e-6


def test_order_search_from_a_dag_and_same_seed_same_result(bench):
    ds, score = bench
    a = order_search(ds.dag, score, restarts=5, seed=3)
    b = order_search(ds.dag, score, restarts=5, seed=3)
    assert sorted(a.edges) == sorted(b.edges)
    # started from the true DAG's order, the search keeps the true graph's score or improves on it
    assert score.score(a) <= score.score(ds.dag) + 1e-6


def test_best_parents_finds_a_weak_true_parent(weak_edge):
    frame = weak_edge.assign(z=np.random.default_rng(1).normal(size=len(weak_edge)))
    score = BICScore(frame)
    assert sorted(best_parents(score, "c", ["a", "b", "z"])) == ["a", "b"]
    assert best_parents(score, "a", []) == []
    with pytest.raises(ConfigError, match="own candidate parents"):
        best_parents(score, "c", ["c", "a"])


def test_order_search_bad_inputs(bench):
    ds, score = bench
    cols = list(ds.data.columns)
    with pytest.raises(ConfigError, match="sum over nodes"):
        order_search(cols, BICScore(ds.data, variance="equal"))
    with pytest.raises(ConfigError, match="BICScore"):
        order_search(cols, "bic")
    with pytest.raises(NodeMismatchError, match="exactly once"):
        order_search(cols[:-1], score)
    with pytest.raises(NodeMismatchError, match="exactly once"):
        order_search([*cols[:-1], cols[0]], score)
    with pytest.raises(NodeMismatchError, match="not the score's variables"):
        order_search(nx.relabel_nodes(ds.dag, {cols[0]: "other"}), score)
    cyclic = nx.DiGraph([(cols[0], cols[1]), (cols[1], cols[0])])
    cyclic.add_nodes_from(cols)
    with pytest.raises(CyclicGraphError):
        order_search(cyclic, score)
    for name, value in (("restarts", -1), ("kick", 0), ("restarts", 1.5), ("kick", True)):
        with pytest.raises(ConfigError, match=name):
            order_search(cols, score, **{name: value})
    with pytest.raises(ConfigError, match="seed"):
        order_search(cols, score, seed="0")


def test_rlss_p_auto_step_follows_the_score():
    ds = make_benchmark(d=5, n=1000, edge_prob=0.5, noise="nongaussian", seed=1)
    fast = dict(n_iterations=40, batch_size=16, input_batches=4, input_rows=16, hidden_dim=8, n_heads=2,
                n_layers=1, lambda_every=20, progress=False, seed=0)
    est = RLSS_P(score="bic", **fast).fit(ds.data)
    assert est.prune_moves_ == "order"
    # the order search starts from the search graph's order and never ends above its best DAG
    start = order_search_result(est.search_graph_, est.score_object_, restarts=0)
    assert est.score_ <= start.score + 1e-9
    assert RLSS_P(score="bic_equal", **fast).prune_moves_ == "order"  # order_search_equal's rounds
    assert RLSS_P(score="bic", prune_moves="hill_climb", **fast).prune_moves_ == "hill_climb"
    with pytest.raises(ConfigError, match="order_restarts"):
        RLSS_P(order_restarts=-2)


def test_order_search_equal_reaches_the_equal_variance_optimum():
    from bnrl.structure.ordering import order_search_equal

    ds = make_benchmark(d=6, n=1000, edge_prob=0.5, noise="gaussian", seed=4)
    eq = BICScore(ds.data, variance="equal")
    opt = exact_search(eq).score
    start = nx.DiGraph()
    start.add_nodes_from(ds.data.columns)
    g = order_search_equal(start, eq, restarts=5)
    assert eq.score(g) == pytest.approx(opt, rel=1e-9)
    g2 = order_search_equal(list(ds.data.columns)[::-1], eq, restarts=5)
    assert eq.score(g2) <= eq.score(nx.DiGraph(start)) and nx.is_directed_acyclic_graph(g2)
    with pytest.raises(ConfigError, match="variance='equal'"):
        order_search_equal(start, BICScore(ds.data))
    with pytest.raises(ConfigError, match="max_rounds"):
        order_search_equal(start, eq, max_rounds=0)
