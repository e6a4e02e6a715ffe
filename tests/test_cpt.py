"""Dirichlet priors over CPT columns and their posterior (bnrl.models.cpt; Sec 2.1 eqs. 4-5, Sec 3.4 Step 7)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd
import pyro
import pytest
import torch
from pyro.infer import Predictive

from bnrl.data.repository import load_network
from bnrl.errors import (
    ConfigError,
    CyclicGraphError,
    DataError,
    EmptyDataError,
    ModelError,
    NodeMismatchError,
    QueryError,
)
from bnrl.models.cpt import CPTPosterior, CPTStructure, cpt_model


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Pyro's tiny tensors run faster on one thread (and do not fight other processes for cores)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def asia():
    return load_network("asia")


def _sample(model, n: int, seed: int) -> pd.DataFrame:
    from pgmpy.sampling import BayesianModelSampling

    return BayesianModelSampling(model).forward_sample(size=n, seed=seed, show_progress=False)


@pytest.fixture(scope="module")
def asia_big(asia):
    return _sample(asia, 20000, seed=0)


@pytest.fixture(scope="module")
def asia_small(asia):
    return _sample(asia, 1000, seed=2)


@pytest.fixture(scope="module")
def conj_big(asia, asia_big):
    return CPTPosterior(asia).fit(asia_big, method="conjugate")


@pytest.fixture(scope="module")
def conj_small(asia, asia_small):
    return CPTPosterior(asia).fit(asia_small, method="conjugate")


def _true_tables(model) -> dict[str, np.ndarray]:
    return {v: model.get_cpds(v).get_values().T for v in model.nodes()}


def _chain_data(n: int = 300, seed: int = 0) -> tuple[nx.DiGraph, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    a = rng.random(n) < 0.3
    b = np.where(a, rng.random(n) < 0.8, rng.random(n) < 0.2)
    c = np.where(b, rng.random(n) < 0.6, rng.random(n) < 0.1)
    frame = pd.DataFrame({k: np.where(x, "y", "n") for k, x in (("a", a), ("b", b), ("c", c))})
    return nx.DiGraph([("a", "b"), ("b", "c")]), frame


# --- structure and column order -------------------------------------------------------------------------
def test_structure_mixed_radix_last_parent_fastest():
    s = CPTStructure(["a", "b", "c"], {"a": [0, 1], "b": ["x", "y", "z"], "c": [0, 1]},
                     {"a": [], "b": [], "c": ["a", "b"]})
    assert s.n_cols("c") == 6 and s.shape("c") == (6, 2)
    assert s.column_index("c", {"a": 1, "b": 0}) == 3
    assert s.column_index("c", {"a": 0, "b": 2}) == 2
    assert s.column_labels("c")[:2] == ["a=0, b=x", "a=0, b=y"]
    assert s.column_labels("a") == [""]
    with pytest.raises(ModelError, match="topological"):
        CPTStructure(["c", "a"], {"a": [0], "c": [0]}, {"a": [], "c": ["a"]})


def test_column_order_matches_pgmpy(asia, conj_big):
    s = conj_big.structure_
    assert s.parents["either"] == list(asia.get_cpds("either").variables[1:])
    assert s.states["tub"] == ["yes", "no"]  # states come from the network's CPDs, not the data
    rebuilt = conj_big.to_model(_true_tables(asia))
    for v in asia.nodes():
        np.testing.assert_allclose(rebuilt.get_cpds(v).get_values(), asia.get_cpds(v).get_values())


# --- conjugate (exact) ------------------------------------------------------------------------------------
def test_conjugate_update_is_alpha_plus_counts():
    df = pd.DataFrame({"a": ["x", "y", "x", "x"], "b": [0, 1, 1, 1]})
    g = nx.DiGraph([("a", "b")])
    post = CPTPosterior(g, equivalent_sample_size=4.0).fit(df, method="conjugate")
    assert post.structure_.states == {"a": ["x", "y"], "b": [0, 1]}  # sorted data values, types kept
    np.testing.assert_allclose(post.alpha_["b"], np.full((2, 2), 1.0))  # BDeu: 4 / (2 * 2)
    np.testing.assert_allclose(post.alpha_["a"], [[2.0, 2.0]])  # 4 / (2 * 1)
    np.testing.assert_allclose(post.alpha_post_["b"], [[2.0, 3.0], [1.0, 2.0]])
    k2 = CPTPosterior(g, prior="uniform", concentration=0.5).fit(df)
    assert k2.method_ == "conjugate"
    np.testing.assert_allclose(k2.alpha_post_["a"], [[3.5, 1.5]])
    user = CPTPosterior(g, prior={"a": [1.0, 2.0], "b": [[1, 1], [3, 3]]}).fit(df)
    np.testing.assert_allclose(user.alpha_post_["b"], [[2.0, 3.0], [3.0, 4.0]])


def test_conjugate_mean_approaches_truth(asia, asia_big, conj_big):
    truth = _true_tables(asia)
    small = CPTPosterior(asia).fit(asia_big.iloc[:500], method="conjugate")
    err_big, err_small = [], []
    for v in conj_big.structure_.nodes:
        ok = conj_big.counts_[v].sum(axis=1) >= 200
        err_big.append(np.abs(conj_big.posterior_mean()[v] - truth[v])[ok])
        err_small.append(np.abs(small.posterior_mean()[v] - truth[v])[ok])
    err_big, err_small = np.concatenate(err_big), np.concatenate(err_small)
    assert err_big.max() < 0.05
    assert err_big.mean() < err_small.mean()


# --- Pyro posteriors agree with the conjugate one -------------------------------------------------------
def test_nuts_agrees_with_conjugate():
    g, df = _chain_data()
    exact = CPTPosterior(g, prior="k2").fit(df, method="conjugate")
    nuts = CPTPosterior(g, prior="k2").fit(df, method="nuts", num_samples=150, num_warmup=100, show_progress=False)
    assert nuts.alpha_post_ is None and nuts.samples_["b"].shape == (150, 2, 2)
    for v in "abc":
        assert np.abs(nuts.posterior_mean()[v] - exact.posterior_mean()[v]).max() < 0.03
    ci = nuts.credible_intervals()
    assert ((ci["lower"] <= ci["mean"]) & (ci["mean"] <= ci["upper"])).all()
    draws = nuts.posterior_samples(40, seed=3)
    assert draws["c"].shape == (40, 2, 2)
    torch.testing.assert_close(draws["c"], nuts.posterior_samples(40, seed=3)["c"])


def test_svi_agrees_with_conjugate_on_complete_data(asia, asia_small, conj_small):
    svi = CPTPosterior(asia).fit(asia_small, method="svi", num_steps=150, show_progress=False)
    assert svi.method_ == "svi" and len(svi.losses_) == 150
    for v in svi.structure_.nodes:
        np.testing.assert_allclose(svi.posterior_mean()[v], conj_small.posterior_mean()[v], atol=0.02)
        np.testing.assert_allclose(svi.alpha_post_[v].sum(1), conj_small.alpha_post_[v].sum(1), rtol=0.25)


# --- missing values ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def asia_missing(asia_small):
    rng = np.random.default_rng(0)
    return asia_small.mask(rng.random(asia_small.shape) < 0.2)


def test_model_enumerates_missing_cells(asia, asia_missing):
    post = CPTPosterior(asia)
    s = post._build_structure(asia_missing)
    codes = s.encode(asia_missing)
    assert int((codes["tub"] < 0).sum()) == int(asia_missing["tub"].isna().sum()) > 0
    alpha = {v: torch.ones(s.shape(v), dtype=torch.float64) for v in s.nodes}
    trace = pyro.poutine.trace(cpt_model).get_trace(codes, s, alpha)
    assert trace.nodes["theta_either"]["value"].shape == (4, 2)
    assert trace.nodes["x_tub_unobserved"]["infer"].get("enumerate") == "parallel"
    assert trace.nodes["x_tub_observed"]["is_observed"]
    prior_draws = Predictive(cpt_model, num_samples=3, return_sites=["x_dysp"])(None, s, alpha, num_rows=5)
    assert prior_draws["x_dysp"].shape == (3, 5)


def test_svi_with_missing_values(asia, asia_missing, conj_small):
    with pytest.raises(DataError, match="svi"):
        CPTPosterior(asia).fit(asia_missing, method="conjugate")
    with pytest.raises(DataError, match="missing cell"):
        CPTPosterior(asia).fit(asia_missing, method="nuts")
    post = CPTPosterior(asia).fit(asia_missing, method="svi", num_steps=100, show_progress=False)
    assert post.method_ == "svi" and post.n_missing_ > 0
    truth = _true_tables(asia)
    for v in post.structure_.nodes:
        ok = conj_small.counts_[v].sum(axis=1) >= 200  # columns well supported by the full data
        mean = post.posterior_mean()[v]
        np.testing.assert_allclose(mean.sum(1), 1.0)
        assert np.abs(mean - truth[v])[ok].max() < 0.08, v
        assert np.abs(mean - conj_small.posterior_mean()[v])[ok].max() < 0.05, v


def test_svi_is_seeded(asia, asia_missing):
    data = asia_missing.iloc[:200]
    first = CPTPosterior(asia).fit(data, method="svi", num_steps=15, seed=5, show_progress=False)
    again = CPTPosterior(asia).fit(data, method="svi", num_steps=15, seed=5, show_progress=False)
    other = CPTPosterior(asia).fit(data, method="svi", num_steps=15, seed=6, show_progress=False)
    for v in first.structure_.nodes:
        np.testing.assert_array_equal(first.alpha_post_[v], again.alpha_post_[v])
    assert any(not np.array_equal(first.alpha_post_[v], other.alpha_post_[v]) for v in first.structure_.nodes)


# --- reading the posterior ---------------------------------------------------------------------------------
def test_posterior_samples_shapes_and_seed(conj_small):
    s = conj_small.structure_
    draws = conj_small.posterior_samples(64, seed=1)
    assert set(draws) == set(s.nodes)
    for v, d in draws.items():
        assert d.shape == (64, *s.shape(v))
        torch.testing.assert_close(d.sum(-1), torch.ones(64, s.n_cols(v), dtype=d.dtype))
        assert (d >= 0).all()
    again = conj_small.posterior_samples(64, seed=1)
    other = conj_small.posterior_samples(64, seed=2)
    assert all(torch.equal(draws[v], again[v]) for v in s.nodes)
    assert not torch.equal(draws["dysp"], other["dysp"])
    big = conj_small.posterior_samples(4000, seed=0)["bronc"].mean(0).numpy()
    np.testing.assert_allclose(big, conj_small.posterior_mean()["bronc"], atol=0.01)
    one = conj_small.to_model({v: d[0] for v, d in draws.items()})
    assert one.check_model()


def test_posterior_mean_model(conj_small):
    bn = conj_small.posterior_mean_model()
    assert bn.check_model()
    mean = conj_small.posterior_mean()
    for v in conj_small.structure_.nodes:
        cpd = bn.get_cpds(v)
        np.testing.assert_allclose(cpd.get_values(), mean[v].T)
        assert cpd.state_names[v] == ["yes", "no"]
    assert sorted(bn.edges()) == sorted(load_network("asia").edges())


def test_credible_intervals_cover_truth(asia, conj_big):
    ci = conj_big.credible_intervals(level=0.9)
    n_entries = sum(np.prod(conj_big.structure_.shape(v)) for v in conj_big.structure_.nodes)
    assert len(ci) == n_entries
    assert list(ci.columns) == ["node", "column", "parents", "state", "mean", "lower", "upper",
                                "prior_mean", "prior_lower", "prior_upper"]
    assert ((ci["lower"] <= ci["mean"]) & (ci["mean"] <= ci["upper"])).all()
    assert ((ci["prior_upper"] - ci["prior_lower"]) >= (ci["upper"] - ci["lower"]) - 1e-9).all()
    truth = _true_tables(asia)
    ci["true"] = [truth[v][c, conj_big.structure_.states[v].index(st)]
                  for v, c, st in zip(ci["node"], ci["column"], ci["state"], strict=True)]
    inner = ci[(ci["true"] > 0) & (ci["true"] < 1)]  # equal-tailed intervals never reach exactly 0 or 1
    covered = ((inner["lower"] <= inner["true"]) & (inner["true"] <= inner["upper"])).mean()
    assert covered >= 0.75  # 14 free binary columns: a 90% interval may miss a few
    wide = conj_big.credible_intervals(level=0.99).loc[inner.index]
    assert ((wide["lower"] <= inner["true"]) & (inner["true"] <= wide["upper"])).mean() >= 0.9
    row = ci[(ci["node"] == "either") & (ci["column"] == 1)].iloc[0]
    assert row["parents"] == "lung=yes, tub=no"
    with pytest.raises(ConfigError, match="level"):
        conj_big.credible_intervals(level=1.5)


def test_plot_cpt_returns_axes(conj_small):
    ax = conj_small.plot_cpt("either")
    assert isinstance(ax, plt.Axes)
    assert len(ax.get_xticks()) == 8
    _, given = plt.subplots()
    assert conj_small.plot_cpt("asia", ax=given) is given
    plt.close("all")
    with pytest.raises(QueryError, match="unknown node 'nope'"):
        conj_small.plot_cpt("nope")


# --- bad inputs ---------------------------------------------------------------------------------------------
def test_bad_graph_and_prior_options():
    with pytest.raises(CyclicGraphError, match="directed cycle a -> b -> c -> a"):
        CPTPosterior(nx.DiGraph([("a", "b"), ("b", "c"), ("c", "a")]))
    g = nx.DiGraph([("a", "b")])
    with pytest.raises(ConfigError, match="equivalent_sample_size"):
        CPTPosterior(g, equivalent_sample_size=0)
    with pytest.raises(ConfigError, match="concentration"):
        CPTPosterior(g, prior="uniform", concentration=-1.0)
    with pytest.raises(ConfigError, match="prior='dirichlet'"):
        CPTPosterior(g, prior="dirichlet")
    with pytest.raises(NodeMismatchError, match=r"states name node\(s\) \['z'\] that are not in the graph"):
        CPTPosterior(g, states={"z": [0, 1]})
    df = pd.DataFrame({"a": [0, 1], "b": [0, 1]})
    with pytest.raises(ConfigError, match="finite and > 0"):
        CPTPosterior(g, prior={"a": [1.0, 0.0], "b": 1.0}).fit(df)
    with pytest.raises(ConfigError, match=r"\(n_cols, card\) = \(2, 2\)"):
        CPTPosterior(g, prior={"a": 1.0, "b": np.ones((3, 2))}).fit(df)
    with pytest.raises(NodeMismatchError, match=r"missing \['b'\]"):
        CPTPosterior(g, prior={"a": 1.0}).fit(df)


def test_bad_data_and_fit_options(asia, asia_small):
    post = CPTPosterior(asia)
    with pytest.raises(ModelError, match="not fitted"):
        post.posterior_mean()
    with pytest.raises(NodeMismatchError, match=r"missing \['dysp'\], extra \['other'\]"):
        post.fit(asia_small.drop(columns="dysp").assign(other=1))
    bad = asia_small.copy()
    bad.loc[3, "smoke"] = "maybe"
    with pytest.raises(DataError, match=r"column 'smoke'.*'maybe'.*\['yes', 'no'\]"):
        post.fit(bad)
    with pytest.raises(EmptyDataError, match="no rows"):
        post.fit(asia_small.iloc[:0])
    with pytest.raises(DataError, match="DataFrame"):
        post.fit(asia_small.to_numpy())
    with pytest.raises(ConfigError, match="method='mle'"):
        post.fit(asia_small, method="mle")
    with pytest.raises(ConfigError, match="num_steps"):
        post.fit(asia_small, method="svi", num_steps=0)
    post.fit(asia_small.iloc[:50], method="conjugate")
    with pytest.raises(ConfigError, match="n=0 must be an integer >= 1"):
        post.posterior_samples(0)
    with pytest.raises(ModelError, match="shape"):
        post.to_model({v: np.ones((1, 1)) for v in asia.nodes()})
    with pytest.raises(NodeMismatchError, match="missing"):
        post.to_model({"asia": np.array([[0.5, 0.5]])})
