"""Behaviour of bnrl.scores.linear: BIC / GRSS costs (lower is better), caching, batching and eqs. 12-14
(bnrl.structure.acyclicity)."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pandas as pd
import pytest
import torch
from scipy.linalg import expm

from bnrl.data import load_benchmark, make_benchmark
from bnrl.errors import ConfigError, DataError, GraphError, MissingValueError, NodeMismatchError
from bnrl.scores.linear import BICScore, GRSSScore, LinearGaussianScore, bic_nonequal_variance
from bnrl.structure.acyclicity import h_acyclicity, not_dag_indicator, penalised_score, reward_eq13


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("gaussian", 0)


@pytest.fixture(scope="module")
def truth(bench):
    return bench.adjacency().to_numpy()


def _lstsq_rss(x: np.ndarray, v: int, parents) -> float:
    """Plain least squares on the raw samples, with an intercept column."""
    z = np.column_stack([x[:, list(parents)], np.ones(len(x))])
    resid = x[:, v] - z @ np.linalg.lstsq(z, x[:, v], rcond=None)[0]
    return float(resid @ resid)


def _complete_dag(order) -> np.ndarray:
    d = len(order)
    a = np.zeros((d, d), dtype=int)
    for i, u in enumerate(order):
        for w in order[i + 1 :]:
            a[u, w] = 1
    return a


def _random_digraphs(d: int, b: int, p: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = (rng.random((b, d, d)) < p).astype(int)
    a[:, np.arange(d), np.arange(d)] = 0
    return a


# ---------------------------------------------------------------------------------------------------------
# BIC
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("variance", ["nonequal", "equal"])
@pytest.mark.parametrize("cls", [BICScore, GRSSScore])
def test_true_graph_beats_empty_and_complete(bench, truth, cls, variance):
    s = cls(bench.data, variance=variance)
    order = [bench.nodes.index(n) for n in nx.topological_sort(bench.dag)]
    true_cost = s.score(truth)
    assert true_cost < s.score(np.zeros_like(truth))
    assert true_cost < s.score(_complete_dag(order))  # same fit, more edges
    assert true_cost < s.score(_complete_dag(order[::-1]))
    assert s.lower_is_better is True


def test_local_rss_matches_lstsq_on_raw_samples(bench):
    x = bench.data.to_numpy()
    s = BICScore(bench.data)
    rng = np.random.default_rng(1)
    d = x.shape[1]
    cases = [(0, ()), (5, tuple(i for i in range(d) if i != 5))]
    for _ in range(25):
        v = int(rng.integers(d))
        others = [i for i in range(d) if i != v]
        k = int(rng.integers(0, d))
        cases.append((v, tuple(rng.choice(others, size=k, replace=False).tolist())))
    for v, parents in cases:
        ref = _lstsq_rss(x, v, parents)
        assert abs(s.local_rss(v, parents) - ref) <= 1e-8 * ref, (v, parents)


def test_nodes_by_name_or_index_and_graph_types(bench, truth):
    s = BICScore(bench.data)
    assert s.local_rss("X3", ["X0", "X1"]) == s.local_rss(3, [1, 0])
    assert s.score(truth) == pytest.approx(s.score(bench.dag), rel=1e-12)
    assert s.score(truth) == pytest.approx(s.score(bench.adjacency()), rel=1e-12)
    # nonequal BIC is the sum of the local scores (eq. 11)
    total = sum(s.local_score(v, np.flatnonzero(truth[:, v])) for v in range(truth.shape[0]))
    assert s.score(truth) == pytest.approx(total, rel=1e-12)
    rss = s.graph_rss(truth)
    assert s.score(truth) == pytest.approx(bic_nonequal_variance(rss, truth.sum(), s.n_samples), rel=1e-12)


def test_equal_variance_formula_and_local_score_refused(bench, truth):
    s = BICScore(bench.data, variance="equal")
    d, m = truth.shape[0], s.n_samples
    rss = s.graph_rss(truth)
    assert s.score(truth) == pytest.approx(d * m * np.log(rss.sum() / (d * m)) + truth.sum() * np.log(m))
    assert not s.decomposable
    with pytest.raises(ConfigError, match="not decompose"):
        s.local_score(0, [1])


@pytest.mark.parametrize("cls", [BICScore, GRSSScore])
def test_batch_equals_one_by_one(bench, cls):
    d = bench.data.shape[1]
    graphs = _random_digraphs(d, 40, 0.3, seed=2)
    batched = cls(bench.data).score_batch(graphs)
    single = cls(bench.data)
    one_by_one = np.array([single.score(g) for g in graphs])
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-12)

    rng = np.random.default_rng(3)
    masks = rng.random((60, d)) < 0.4
    masks[:, 4] = False
    fast = cls(bench.data, cache=False).batch_local_rss(4, masks)
    slow = [cls(bench.data).local_rss(4, np.flatnonzero(row)) for row in masks]
    np.testing.assert_allclose(fast, slow, rtol=1e-12)


def test_cache_hits(bench, truth):
    s = BICScore(bench.data)
    s.score(truth)
    info = s.cache_info()
    assert info["misses"] == truth.shape[0] and info["hits"] == 0 and info["size"] == truth.shape[0]
    s.score(truth)
    s.local_rss(0, np.flatnonzero(truth[:, 0])[::-1])  # same set, other order
    info = s.cache_info()
    assert info["misses"] == truth.shape[0] and info["hits"] == truth.shape[0] + 1
    s.clear_cache()
    assert s.cache_info() == {"hits": 0, "misses": 0, "size": 0}
    off = BICScore(bench.data, cache=False)
    off.score(truth)
    off.score(truth)
    assert off.cache_info()["size"] == 0 and off.cache_info()["hits"] == 0


def test_many_columns_use_python_int_keys():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 70))
    x[:, 69] += x[:, 65] - x[:, 3]
    s = BICScore(x)
    a = np.zeros((1, 70, 70), dtype=int)
    a[0, [3, 65], 69] = 1
    assert s.score_batch(a)[0] == pytest.approx(s.score(a[0]))
    assert s.local_rss(69, [65, 3]) == pytest.approx(_lstsq_rss(x, 69, [3, 65]), rel=1e-8)
    assert s.cache_info()["hits"] >= 1


# ---------------------------------------------------------------------------------------------------------
# GRSS
# ---------------------------------------------------------------------------------------------------------
def test_grss_matches_explicit_cross_validation():
    ds = make_benchmark(d=5, n=103, seed=4)
    x = ds.data.to_numpy()
    g = GRSSScore(ds.data, n_folds=4, seed=7)
    for v, parents in [(0, ()), (2, (0, 1)), (4, (0, 1, 2, 3))]:
        ref = 0.0
        for fold in g.folds:
            train = np.setdiff1d(np.arange(len(x)), fold)
            z = np.column_stack([x[train][:, list(parents)], np.ones(len(train))])
            coef = np.linalg.lstsq(z, x[train, v], rcond=None)[0]
            zh = np.column_stack([x[fold][:, list(parents)], np.ones(len(fold))])
            ref += float(((x[fold, v] - zh @ coef) ** 2).sum())
        assert g.local_rss(v, parents) == pytest.approx(ref, rel=1e-9)
    assert sorted(np.concatenate(g.folds).tolist()) == list(range(len(x)))


def test_grss_exceeds_rss_in_expectation_and_converges():
    rng = np.random.default_rng(5)
    small = make_benchmark(d=6, n=60, seed=1)
    ratios = []
    for seed in range(5):
        g, b = GRSSScore(small.data, seed=seed), BICScore(small.data)
        for _ in range(10):
            v = int(rng.integers(6))
            pa = [i for i in range(6) if i != v and rng.random() < 0.5]
            ratios.append(g.local_rss(v, pa) / b.local_rss(v, pa))
    assert np.mean(ratios) > 1.0
    assert np.mean(np.array(ratios) >= 1.0) > 0.9

    big = make_benchmark(d=6, n=20000, seed=1)
    g, b = GRSSScore(big.data), BICScore(big.data)
    for v in range(6):
        pa = [i for i in range(6) if i != v]
        assert g.local_rss(v, pa) == pytest.approx(b.local_rss(v, pa), rel=2e-3)


def test_grss_is_seeded(bench, truth):
    a = GRSSScore(bench.data, seed=3).score(truth)
    assert GRSSScore(bench.data, seed=3).score(truth) == a
    assert GRSSScore(bench.data, seed=4).score(truth) != a


# ---------------------------------------------------------------------------------------------------------
# eqs. 12-14
# ---------------------------------------------------------------------------------------------------------
def test_h_zero_on_dags_positive_with_cycle(truth):
    assert h_acyclicity(truth) == pytest.approx(0.0, abs=1e-10)
    assert h_acyclicity(0.7 * np.triu(np.ones((5, 5)), 1)) == pytest.approx(0.0, abs=1e-12)
    cyc = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]])
    assert h_acyclicity(cyc) > 0
    assert h_acyclicity(pd.DataFrame(cyc)) == h_acyclicity(cyc)
    assert not_dag_indicator(truth) == 0 and not_dag_indicator(cyc) == 1
    assert not_dag_indicator(np.diag([0, 1.0])) == 1  # a self-loop is a cycle
    # the tensor path (batched) gives the same values as the array path
    batch = torch.as_tensor(np.stack([truth, np.pad(cyc, (0, len(truth) - 3))]), dtype=torch.float64)
    assert not_dag_indicator(batch).tolist() == [0.0, 1.0]
    np.testing.assert_allclose(h_acyclicity(batch).numpy(), [h_acyclicity(truth), h_acyclicity(cyc)], atol=1e-12)


def test_h_gradient_is_notears_closed_form():
    a = np.random.default_rng(1).normal(size=(4, 4)) * 0.5
    h, g = h_acyclicity(a, grad=True)
    assert h == h_acyclicity(a)
    step = 1e-6
    bumped = a.copy()
    bumped[1, 2] += step
    assert g[1, 2] == pytest.approx((h_acyclicity(bumped) - h) / step, rel=1e-4)


def test_torch_h_agrees_and_is_differentiable():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6)) * 0.5
    t = torch.tensor(a, requires_grad=True)
    h = h_acyclicity(t)
    assert float(h.detach()) == pytest.approx(h_acyclicity(a), rel=1e-10)
    h.backward()
    analytic = expm(a * a).T * 2 * a  # NOTEARS gradient
    np.testing.assert_allclose(t.grad.numpy(), analytic, rtol=1e-8, atol=1e-10)


def test_penalised_score_ordering(bench, truth):
    s = BICScore(bench.data)
    assert penalised_score(s, truth, 10.0, 10.0) == pytest.approx(s.score(truth))
    cyclic = truth.copy()
    u, v = np.argwhere(truth)[0]
    cyclic[v, u] = 1  # a 2-cycle
    base = s.score(cyclic)
    h = h_acyclicity(cyclic)
    assert penalised_score(s, cyclic, 0.0, 0.0) == pytest.approx(base)
    assert penalised_score(s, cyclic, 5.0, 2.0) == pytest.approx(base + 5.0 + 2.0 * h)
    assert penalised_score(s, cyclic, 1e4, 1.0) > penalised_score(s, cyclic, 1.0, 1.0)
    assert penalised_score(s, cyclic, 1e4, 1.0) > penalised_score(s, truth, 1e4, 1.0)
    assert reward_eq13(base, 1, h, 5.0, 2.0) == pytest.approx(-penalised_score(s, cyclic, 5.0, 2.0))
    assert isinstance(s, LinearGaussianScore)


# ---------------------------------------------------------------------------------------------------------
# bad inputs
# ---------------------------------------------------------------------------------------------------------
def test_bad_data_raises():
    x = np.random.default_rng(0).normal(size=(50, 3))
    bad = x.copy()
    bad[4, 1] = np.nan
    with pytest.raises(MissingValueError, match="NaN"):
        BICScore(bad)
    with pytest.raises(DataError, match="at least 2"):
        BICScore(x[:, :1])
    with pytest.raises(DataError, match="2-D"):
        BICScore(x[:, 0])
    with pytest.raises(DataError, match="DataFrame"):
        BICScore(x.tolist())
    with pytest.raises(ConfigError, match="variance"):
        BICScore(x, variance="shared")


def test_bad_graphs_and_nodes_raise():
    x = np.random.default_rng(0).normal(size=(50, 3))
    s = BICScore(x)
    with pytest.raises(GraphError, match="square"):
        s.score(np.zeros((3, 2)))
    with pytest.raises(NodeMismatchError, match="4 x 4.*3 variables"):
        s.score(np.zeros((4, 4)))
    with pytest.raises(NodeMismatchError, match=r"\(B, 3, 3\)"):
        s.score_batch(np.zeros((2, 4, 4)))
    with pytest.raises(GraphError, match="self-loop"):
        s.score(np.eye(3))
    with pytest.raises(GraphError, match="own parents"):
        s.local_rss(1, [1, 2])
    with pytest.raises(NodeMismatchError, match="unknown node"):
        s.local_rss("Z", [])
    with pytest.raises(GraphError, match=r"shape \(K, 3\)"):
        s.batch_local_rss(0, np.zeros((2, 5), dtype=bool))
    with pytest.raises(GraphError, match="includes the node itself"):
        s.batch_local_rss(0, np.ones((1, 3), dtype=bool))
    with pytest.raises(GraphError, match="square"):
        h_acyclicity(np.zeros((2, 3)))
    with pytest.raises(GraphError, match="square"):
        h_acyclicity(torch.zeros(2, 3))
    with pytest.raises(ConfigError, match="backward"):
        h_acyclicity(torch.zeros(2, 2), grad=True)
    with pytest.raises(GraphError, match="NaN"):
        not_dag_indicator(np.array([[0, np.nan], [0, 0]]))
    with pytest.raises(ConfigError, match="lambda1"):
        penalised_score(s, np.zeros((3, 3)), -1.0, 0.0)
    with pytest.raises(ConfigError, match="BICScore or GRSSScore"):
        penalised_score(3.0, np.zeros((3, 3)))


def test_bad_folds_raise():
    x = np.random.default_rng(0).normal(size=(20, 3))
    with pytest.raises(ConfigError, match="n_folds=1.*>= 2"):
        GRSSScore(x, n_folds=1)
    with pytest.raises(ConfigError, match="n_folds=21 exceeds the number of samples m=20"):
        GRSSScore(x, n_folds=21)
    with pytest.raises(ConfigError, match="integer"):
        GRSSScore(x, n_folds=2.5)
    with pytest.raises(ConfigError, match="seed"):
        GRSSScore(x, seed=-1)
    assert GRSSScore(x, n_folds=20).local_rss(0, [1]) > 0  # leave-one-out works


def test_collinear_data_gives_finite_reproducible_costs():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(100, 4))
    x[:, 2] = x[:, 0] + x[:, 1]  # exact linear function of two columns
    x[:, 3] = x[:, 0]  # duplicate column
    for cls in (BICScore, GRSSScore):
        s = cls(x)
        rss = s.local_rss(2, [0, 1, 3])  # singular Gram submatrix
        total = s.local_rss(2, [])
        assert rss == pytest.approx(1e-12 * total)
        assert np.isfinite(s.score(np.triu(np.ones((4, 4)), 1)))
        assert s.local_rss(2, [0, 1, 3]) == cls(x).local_rss(2, [0, 1, 3])
