"""RLSS (Sec. 3.1, eqs. 9-14) and the RLSS_P pruning (Sec. 4.2): small, fast runs."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pandas as pd
import pytest
import torch

from bnrl.data import make_benchmark
from bnrl.errors import BnrlError, ConfigError, DataError
from bnrl.graphs import is_dag
from bnrl.scores.linear import BICScore
from bnrl.structure.acyclicity import h_acyclicity, not_dag_indicator, penalised_score, reward_eq13
from bnrl.structure.exact import exact_search
from bnrl.structure.pruning import greedy_edge_removal, prune_by_coefficients
from bnrl.structure.rlss import (
    RLSS,
    RLSS_P,
    RLSSConfig,
    decoder_logits,
    update_lambdas,
)

FAST = dict(n_iterations=300, batch_size=32, input_batches=4, input_rows=32, hidden_dim=16, n_heads=2,
            n_layers=1, lambda_every=50, log_every=25, progress=False, seed=0)


@pytest.fixture(scope="module")
def small():
    return make_benchmark(d=5, n=1000, edge_prob=0.5, noise="gaussian", seed=1)


@pytest.fixture(scope="module")
def fitted(small):
    return RLSS(score="bic_equal", encoder="mlp", **FAST).fit(small.data)


def test_finds_exact_optimum_on_five_variables(small, fitted):
    opt = exact_search(BICScore(small.data, variance="equal"))
    assert fitted.score_ == pytest.approx(opt.score, abs=1e-6)
    assert fitted.score_ == pytest.approx(BICScore(small.data, variance="equal").score(fitted.graph_))


def test_result_is_dag_with_column_names_and_history(small, fitted):
    assert isinstance(fitted.graph_, nx.DiGraph)
    assert list(fitted.graph_.nodes) == list(small.data.columns)
    assert is_dag(fitted.graph_)
    assert list(fitted.adjacency_.columns) == list(small.data.columns)
    assert list(fitted.history_.columns) == [
        "iteration", "mean_reward", "best_score", "mean_h", "lambda1", "lambda2", "dag_fraction", "seconds"
    ]
    assert fitted.history_["iteration"].iloc[-1] == fitted.n_iter_ == 300
    assert fitted.history_["best_score"].is_monotonic_decreasing
    assert fitted.seconds_ > 0 and not fitted.stopped_early_


def test_deterministic_with_same_seed(small, fitted):
    again = RLSS(score="bic_equal", encoder="mlp", **FAST).fit(small.data)
    assert nx.utils.graphs_equal(again.graph_, fitted.graph_)
    cols = [c for c in fitted.history_.columns if c != "seconds"]
    pd.testing.assert_frame_equal(again.history_[cols], fitted.history_[cols])


def test_eq9_decoder_shape_and_no_self_loops():
    torch.manual_seed(0)
    enc, w1, w2, u = torch.randn(3, 6, 8), torch.randn(4, 8), torch.randn(4, 8), torch.randn(4)
    g = decoder_logits(enc, w1, w2, u)
    assert g.shape == (3, 6, 6)
    assert torch.isneginf(g.diagonal(dim1=1, dim2=2)).all()
    assert (torch.sigmoid(g).diagonal(dim1=1, dim2=2) == 0).all()
    i, j = 1, 4
    expected = u @ torch.tanh(w1 @ enc[2, i] + w2 @ enc[2, j])
    assert g[2, i, j] == pytest.approx(float(expected), rel=1e-5)


def test_eq13_batched_reward_matches_one_graph_at_a_time(small):
    score = BICScore(small.data)
    rng = np.random.default_rng(0)
    adj = rng.random((6, 5, 5)) < 0.4
    adj[:, np.arange(5), np.arange(5)] = False
    s = score.score_batch(adj)
    t = torch.as_tensor(adj.astype("float64"))
    ind, h = not_dag_indicator(t).numpy(), h_acyclicity(t).numpy()
    ours = reward_eq13(s, ind, h, 2.0, 0.5)
    for b in range(6):
        assert ind[b] == not_dag_indicator(adj[b])
        assert h[b] == pytest.approx(h_acyclicity(adj[b]), abs=1e-9)
        assert ours[b] == pytest.approx(-penalised_score(score, adj[b].astype(float), 2.0, 0.5), rel=1e-9)


def test_cycle_indicator_catches_long_cycles():
    a = torch.zeros(1, 12, 12)
    for i in range(12):
        a[0, i, (i + 1) % 12] = 1
    assert not_dag_indicator(a).item() == 1.0
    assert h_acyclicity(a.double()).item() < 1e-5  # h below RL-BIC's tolerance


def test_lambda_schedule_increases_and_is_capped():
    l1, l2, up = 0.0, 1e-4, 5.0
    seen = []
    for _ in range(10):
        l1, l2, up = update_lambdas(l1, l2, up, best_dag_score=None, best_cyclic_penalised=0.5)
        seen.append((l1, l2))
    assert all(b >= a for a, b in zip([s[0] for s in seen], [s[0] for s in seen[1:]], strict=False))
    assert seen[-1] == (5.0, 0.01)
    # once the best penalised graph is a DAG, lambda1 is capped at that DAG's normalised score
    l1, l2, up = update_lambdas(5.0, 0.01, 5.0, best_dag_score=1.3, best_cyclic_penalised=6.0)
    assert (l1, up) == (1.3, 1.3)
    # a cyclic graph still better: the bound stays
    assert update_lambdas(0.0, 0.01, 5.0, best_dag_score=1.3, best_cyclic_penalised=1.0)[2] == 5.0


def test_time_budget_stops_early(small):
    est = RLSS(score="bic", **dict(FAST, n_iterations=100000, time_budget_s=0.5)).fit(small.data)
    assert est.stopped_early_ and 0 < est.n_iter_ < 100000
    assert est.history_["iteration"].iloc[-1] == est.n_iter_
    assert is_dag(est.graph_)


def test_resuming_a_spent_time_budget_does_not_search_further(small, tmp_path):
    ckpt = tmp_path / "search.pt"
    opts = dict(FAST, n_iterations=100000, time_budget_s=0.5, checkpoint_every=10)
    first = RLSS(score="bic", **opts).fit(small.data, checkpoint=ckpt)
    again = RLSS_P(score="bic", **opts).fit(small.data, checkpoint=ckpt)  # e.g. the benchmark's next method
    assert again.stopped_early_ and again.n_iter_ == first.n_iter_
    assert set(again.search_graph_.edges) == set(first.graph_.edges)


@pytest.mark.parametrize(
    ("opts", "match"),
    [(dict(score="aic"), "score='aic' is not supported"),
     (dict(n_iterations=0), "n_iterations=0 must be an integer >= 1"),
     (dict(batch_size=-1), "batch_size"), (dict(time_budget_s=0), "allows no iteration"),
     (dict(encoder="lstm"), "encoder"), (dict(batch_size=30, input_batches=4), "multiple of input_batches"),
     (dict(hidden_dim=0), "hidden_dim"), (dict(no_such_option=1), "unknown RLSS option"),
     (dict(n_layers=True), "n_layers=True must be an integer"), (dict(baseline_decay=1.0), "baseline_decay"),
     (dict(init_edge_prob=1.0), r"init_edge_prob=1.0 must be None or a probability in \(0, 1\)"),
     (dict(logit_clip=0.0), "logit_clip"), (dict(lambda2_init=-1.0), "lambda2_init"),
     (dict(threads=0), "threads"), (dict(progress="yes"), "progress must be True or False"),
     (dict(lr_actor=float("nan")), "lr_actor"), (dict(prune_moves="shuffle"), "prune_moves"),
     (dict(patience=0), "patience"), (dict(certify="maybe"), "certify"), (dict(order_restarts=-1), "order_restarts")],
)
def test_bad_options_raise(opts, match):
    with pytest.raises(ConfigError, match=match):
        RLSS(**opts)


TINY = dict(FAST, n_iterations=20)


def test_edge_bias_and_logit_clip_shape_the_initial_policy():
    from bnrl.structure.rlss import Actor

    x = torch.randn(4, 6, TINY["input_rows"])
    off = ~torch.eye(6, dtype=torch.bool)
    with torch.no_grad():
        torch.manual_seed(0)
        biased = torch.sigmoid(Actor(RLSSConfig(**TINY, init_edge_prob=0.05), 6)(x)[1])[:, off]
        torch.manual_seed(0)
        verbatim = Actor(RLSSConfig(**TINY, init_edge_prob=None), 6)
        assert verbatim.bias is None  # eq. 9 with no added bias
        assert float(biased.mean()) < float(torch.sigmoid(verbatim(x)[1])[:, off].mean())
        clipped = Actor(RLSSConfig(**TINY, init_edge_prob=1e-6, logit_clip=2.0), 6)(x)[1]
    assert float(clipped[:, off].min()) >= -2.0 and torch.isinf(clipped[:, ~off]).all()


def test_lambda2_init_none_is_rl_bics_rule_and_advantage_switch_changes_the_path():
    X = make_benchmark(d=4, n=200, seed=2).data  # RL-BIC: 10 ** -round(d / 3) = 0.1 at d = 4
    est = RLSS(**dict(TINY, lambda_every=1000), lambda2_init=None).fit(X)
    assert est.lambda2_ == pytest.approx(0.1)
    plain = RLSS(**TINY, normalize_advantage=False).fit(X)
    normed = RLSS(**TINY, normalize_advantage=True).fit(X)
    assert not np.allclose(plain.history_["mean_reward"], normed.history_["mean_reward"])


def test_rlss_p_cut_options_reach_the_pruning(small):
    base = dict(TINY, score="bic", prune_moves="remove", prune_greedy=False)
    for standardize in (False, True):
        est = RLSS_P(**base, prune_standardize=standardize, prune_threshold=0.5).fit(small.data)
        cut = prune_by_coefficients(est.search_graph_, small.data, threshold=0.5, standardize=standardize)
        assert set(est.graph_.edges) == set(cut.edges)  # prune_greedy=False: the cut alone


def test_bad_data_raise(small):
    est = RLSS(**FAST)
    with pytest.raises(DataError, match="at least 2"):
        est.fit(small.data[["X0"]])
    bad = small.data.copy()
    bad.iloc[3, 2] = np.nan
    with pytest.raises(DataError):
        est.fit(bad)
    with pytest.raises(BnrlError):
        est.fit([[1.0, 2.0]])
    with pytest.raises(ConfigError):
        RLSS(config="fast")


def test_prune_by_coefficients_removes_weak_planted_edge(weak_edge):
    x = weak_edge
    g = nx.DiGraph([("a", "b"), ("b", "c"), ("a", "c")])
    pruned = prune_by_coefficients(g, x, threshold=0.3)
    assert set(pruned.edges) == {("a", "b"), ("b", "c")}
    assert list(pruned.nodes) == ["a", "b", "c"]


def test_greedy_removal_never_raises_score(small):
    score = BICScore(small.data)
    rng = np.random.default_rng(3)
    for _ in range(5):
        order = rng.permutation(5)
        dense = nx.DiGraph()
        dense.add_nodes_from(small.data.columns)
        cols = list(small.data.columns)
        dense.add_edges_from((cols[order[i]], cols[order[j]]) for i in range(5) for j in range(i + 1, 5))
        out = greedy_edge_removal(dense, score)
        assert score.score(out) <= score.score(dense)
        assert set(out.edges) <= set(dense.edges)
        # no single removal improves the result further
        for e in list(out.edges):
            smaller = out.copy()
            smaller.remove_edge(*e)
            assert score.score(smaller) >= score.score(out)


def test_rlss_p_prunes_and_never_worse_than_search(small):
    est = RLSS_P(score="bic", **FAST).fit(small.data)
    assert is_dag(est.graph_)
    assert set(est.graph_.edges) <= set(est.search_graph_.edges)
    assert est.score_ == pytest.approx(BICScore(small.data).score(est.graph_))
    assert est.score_ <= est.search_score_ + 1e-9  # what the name says: the pruning never made it worse


def test_config_overrides():
    est = RLSS(RLSSConfig(batch_size=16, input_batches=4), lr_actor=0.01)
    assert est.config.batch_size == 16 and est.config.lr_actor == 0.01


def test_fit_does_not_depend_on_a_global_default_dtype():
    import torch

    from bnrl.data import make_benchmark
    from bnrl.structure import RLSS

    X = make_benchmark(d=4, n=300, seed=0).data
    ref = RLSS(n_iterations=20, seed=0, progress=False).fit(X)
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # as some libraries (gCastle) leave it
    try:
        again = RLSS(n_iterations=20, seed=0, progress=False).fit(X)
        assert torch.get_default_dtype() == torch.float64  # restored
    finally:
        torch.set_default_dtype(old)
    assert sorted(again.graph_.edges()) == sorted(ref.graph_.edges())
