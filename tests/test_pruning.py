"""The greedy steps after RLSS_P's 0.3 cut: removal, removal with restoration, and hill climbing."""

from __future__ import annotations

import networkx as nx
import pytest

from bnrl.data import make_benchmark
from bnrl.errors import ConfigError, GraphError
from bnrl.graphs import is_dag
from bnrl.scores.linear import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.learn import learn
from bnrl.structure.pruning import PRUNE_MOVES, greedy_edge_removal, hill_climb, prune_by_coefficients
from bnrl.structure.rlss import RLSS_P


def test_restore_puts_back_an_edge_the_cut_removed(weak_edge):
    search = nx.DiGraph([("a", "b"), ("b", "c"), ("a", "c")])
    cut = prune_by_coefficients(search, weak_edge)
    assert set(cut.edges) == {("a", "b"), ("b", "c")}
    score = BICScore(weak_edge)
    removal_only = greedy_edge_removal(cut, score)
    restored = greedy_edge_removal(cut, score, restore=search)
    assert set(removal_only.edges) == {("a", "b"), ("b", "c")}  # removal can never undo the cut
    assert set(restored.edges) == set(search.edges)
    assert score.score(restored) < score.score(removal_only)


def test_restore_must_contain_the_graph(weak_edge):
    score = BICScore(weak_edge)
    smaller = nx.DiGraph([("a", "b")])
    smaller.add_node("c")
    with pytest.raises(ConfigError, match="restore must contain"):
        greedy_edge_removal(nx.DiGraph([("a", "b"), ("b", "c")]), score, restore=smaller)
    with pytest.raises(GraphError):
        greedy_edge_removal(nx.DiGraph([("a", "b"), ("b", "c")]), score,
                            restore=nx.DiGraph([("a", "b"), ("b", "c"), ("c", "a")]))


@pytest.mark.parametrize("variance", ["equal", "nonequal"])
def test_hill_climb_is_a_legal_monotone_local_search(variance):
    ds = make_benchmark(d=6, n=2000, edge_prob=0.5, noise="gaussian", seed=4)
    score = BICScore(ds.data, variance=variance)
    start = nx.DiGraph()
    start.add_nodes_from(ds.data.columns)
    out = hill_climb(start, score)
    assert is_dag(out) and list(out.nodes) == list(ds.data.columns)
    assert score.score(out) < score.score(start)
    # a local optimum: no single legal addition, removal or reversal lowers the score
    best = score.score(out)
    nodes = list(ds.data.columns)
    for i in nodes:
        for j in nodes:
            if i == j:
                continue
            g = out.copy()
            if g.has_edge(i, j):
                g.remove_edge(i, j)
                assert score.score(g) >= best - 1e-9
                g.add_edge(j, i)
            elif not g.has_edge(j, i):
                g.add_edge(i, j)
            if is_dag(g):
                assert score.score(g) >= best - 1e-9
    if variance == "equal":  # identifiable and easy at d = 6: greedy reaches the exact optimum
        assert best == pytest.approx(exact_search(score).score, abs=1e-6)


def test_hill_climb_max_steps_and_bad_inputs(weak_edge):
    score = BICScore(weak_edge)
    start = nx.DiGraph()
    start.add_nodes_from(weak_edge.columns)
    assert set(hill_climb(start, score, max_steps=0).edges) == set()
    assert hill_climb(start, score, max_steps=1).number_of_edges() == 1
    with pytest.raises(ConfigError, match="max_steps"):
        hill_climb(start, score, max_steps=-1)
    with pytest.raises(ConfigError, match="BICScore"):
        hill_climb(start, "bic")
    with pytest.raises(GraphError):
        hill_climb(nx.DiGraph([("a", "b"), ("b", "a"), ("c", "a")]), score)


def test_rlss_p_moves_option():
    ds = make_benchmark(d=5, n=1000, edge_prob=0.5, noise="gaussian", seed=1)
    fast = dict(n_iterations=60, batch_size=16, input_batches=4, input_rows=16, hidden_dim=8, n_heads=2,
                n_layers=1, lambda_every=20, progress=False, seed=0, score="bic")
    fits = {m: RLSS_P(prune_moves=m, **fast).fit(ds.data) for m in PRUNE_MOVES}
    score = BICScore(ds.data)
    for m, est in fits.items():
        assert is_dag(est.graph_) and est.score_ == pytest.approx(score.score(est.graph_))
        assert est.post_seconds_ >= 0
        if m in ("remove", "remove_restore"):
            assert set(est.graph_.edges) <= set(est.search_graph_.edges)
    # hill climbing starts where the cut leaves off, so it is never worse than removal alone
    assert fits["hill_climb"].score_ <= fits["remove"].score_ + 1e-9
    assert fits["remove_restore"].score_ <= fits["remove"].score_ + 1e-9
    with pytest.raises(ConfigError, match="prune_moves"):
        RLSS_P(prune_moves="reverse")
    res = learn("rlss_hc", ds.data, seed=0, **{k: v for k, v in fast.items() if k != "seed"})
    assert res.method == "rlss_hc" and is_dag(res.graph)
    assert res.params["search_seconds"] > 0


def test_greedy_removal_can_keep_the_graph_connected_and_logs_its_moves():
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)
    x0 = rng.normal(size=500)
    frame = pd.DataFrame({"a": x0, "b": 2 * x0 + rng.normal(size=500), "c": rng.normal(size=500)})
    score = BICScore(frame)
    g = nx.DiGraph([("a", "b"), ("b", "c")])  # c is independent: the BIC wants b -> c gone
    assert set(greedy_edge_removal(g, score).edges) == {("a", "b")}
    log: list = []
    kept = greedy_edge_removal(g, score, keep_connected=True, log=log)
    assert set(kept.edges) == {("a", "b"), ("b", "c")}
    refused = [m for m in log if not m["accepted"] and m["child"] == "c"]
    assert refused and refused[0]["reason"].startswith("would raise the number of weakly connected components from 1 to 2")
    assert refused[0]["change"] < 0  # it would have lowered the score
