"""Nonlinear additive-noise data, the additive spline score, the held-out penalty choice, the nonlinear
peers and their benchmark (``benchmarks/bench_nonlinear.py``)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bnrl.data.nonlinear import MECHANISMS, make_nonlinear, simulate_nonlinear_sem
from bnrl.errors import ConfigError, DataError, GraphError
from bnrl.graphs import structure_metrics
from bnrl.scores.additive import AdditiveScore, additive_local_cost
from bnrl.scores.linear import BICScore
from bnrl.structure.additive import make_additive_score
from bnrl.structure.exact import exact_search
from bnrl.structure.learn import METHODS, learn
from bnrl.structure.ordering import order_search
from bnrl.structure.sparsity import heldout_loglik, select_penalty

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def gp5():
    return make_nonlinear(d=5, n=400, mechanism="gp", seed=3)


# -- data -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mechanism", MECHANISMS)
def test_generator_is_seeded_acyclic_and_nonlinear(mechanism):
    a = make_nonlinear(d=6, n=300, mechanism=mechanism, seed=1)
    b = make_nonlinear(d=6, n=300, mechanism=mechanism, seed=1)
    pd.testing.assert_frame_equal(a.data, b.data)
    assert sorted(a.dag.edges) == sorted(b.dag.edges)
    assert nx.is_directed_acyclic_graph(a.dag) and list(a.data.columns) == list(a.dag.nodes)
    assert not a.data.equals(make_nonlinear(d=6, n=300, mechanism=mechanism, seed=2).data)
    assert np.isfinite(a.data.to_numpy()).all()


def test_generator_children_depend_on_parents_nonlinearly():
    dag = nx.DiGraph([("a", "b")])
    x = simulate_nonlinear_sem(dag, 3000, mechanism="gp", seed=0)
    lin = BICScore(x).local_rss("b", ["a"])
    spline, _ = AdditiveScore(x).local_fit("b", ["a"])
    assert spline < 0.9 * lin  # a spline explains what a line cannot


@pytest.mark.parametrize("kwargs", [dict(mechanism="poly"), dict(d=1), dict(n=0), dict(edges_per_node=0),
                                    dict(d=4, edges_per_node=3), dict(seed=-1),
                                    dict(seed=np.random.default_rng(0))])
def test_generator_bad_inputs(kwargs):
    with pytest.raises(ConfigError):
        make_nonlinear(**{"d": 5, "n": 50, **kwargs})


def test_simulate_rejects_cyclic_graph():
    with pytest.raises(ConfigError, match="without cycles"):
        simulate_nonlinear_sem(nx.DiGraph([("a", "b"), ("b", "a")]), 10)


# -- the additive score -----------------------------------------------------------------------------------
def test_local_fit_matches_sklearn_ridge_on_the_same_basis(gp5):
    from sklearn.linear_model import Ridge

    s = AdditiveScore(gp5.data)
    x = gp5.data
    z = (x - x.mean()) / x.std(ddof=0)
    basis = np.hstack([s._splines[u][0].transform(z[[f"X{u}"]].to_numpy()) - s._splines[u][1] for u in (0, 2)])
    fit = Ridge(alpha=s.ridge).fit(basis, z["X4"])
    rss_sk = float(((z["X4"] - fit.predict(basis)) ** 2).sum() * x["X4"].var(ddof=0))
    rss, df = s.local_fit("X4", ["X0", "X2"])
    assert rss == pytest.approx(rss_sk, rel=1e-8)
    assert 0 < df <= 2 * s.n_basis
    assert s.local_fit("X4", []) == (pytest.approx(((x["X4"] - x["X4"].mean()) ** 2).sum()), 0.0)


def test_local_cost_is_eq10_with_effective_df_and_graph_score_decomposes(gp5):
    s = AdditiveScore(gp5.data, penalty=2.0)
    m = s.n_samples
    rss, df = s.local_fit("X1", ["X3"])
    cost = float(additive_local_cost(rss, df, m, penalty=2.0))
    assert s.local_score("X1", ["X3"]) == pytest.approx(cost)
    assert cost == pytest.approx(m * math.log(rss / m) + 2.0 * df * math.log(m))
    # the penalty-equivalent RSS makes eq. 11's local formula give the additive cost
    r = s.local_rss("X1", ["X3"])
    assert m * math.log(r / m) + math.log(m) == pytest.approx(cost)
    total = sum(s.local_score(v, sorted(gp5.dag.predecessors(v))) for v in gp5.nodes)
    assert s.score(gp5.dag) == pytest.approx(total)
    batch = s.score_batch(np.stack([nx.to_numpy_array(gp5.dag, nodelist=gp5.nodes), np.zeros((5, 5))]))
    assert batch[0] == pytest.approx(total) and batch[1] == pytest.approx(s.score(np.zeros((5, 5))))


def test_cache_and_penalty_order(gp5):
    s = AdditiveScore(gp5.data)
    s.local_score("X0", ["X1", "X2"])
    s.local_score("X0", ["X2", "X1"])
    assert s.cache_info()["hits"] >= 1
    heavy = AdditiveScore(gp5.data, penalty=10.0)
    assert heavy.local_score("X0", ["X1"]) > s.local_score("X0", ["X1"])
    assert heavy.local_score("X0", []) == pytest.approx(s.local_score("X0", []))


def test_exact_dp_and_order_search_take_the_additive_score(gp5):
    s = AdditiveScore(gp5.data)
    res = exact_search(s)
    assert res.score == pytest.approx(s.score(res.graph))
    g = order_search(list(gp5.data.columns), s, restarts=3, seed=0)
    assert s.score(g) == pytest.approx(res.score)
    assert s.score(res.graph) <= s.score(gp5.dag) + 1e-6
    assert structure_metrics(res.graph, gp5.dag)["shd"] <= structure_metrics(exact_search(BICScore(gp5.data)).graph,
                                                                               gp5.dag)["shd"]


def test_predict_reproduces_training_fit(gp5):
    s = AdditiveScore(gp5.data)
    pred = s.predict("X4", ["X0", "X2"], gp5.data)
    rss, _ = s.local_fit("X4", ["X0", "X2"])
    assert float(((gp5.data["X4"] - pred) ** 2).sum()) == pytest.approx(rss, rel=1e-8)
    with pytest.raises(DataError, match="parent columns"):
        s.predict("X4", ["X0"], gp5.data.drop(columns="X0"))


@pytest.mark.parametrize("kwargs, err", [(dict(n_knots=1), ConfigError), (dict(degree=0), ConfigError),
                                         (dict(ridge=0), ConfigError), (dict(penalty=-1), ConfigError)])
def test_score_bad_options(gp5, kwargs, err):
    with pytest.raises(err):
        AdditiveScore(gp5.data, **kwargs)


def test_score_rejects_discrete_and_tiny_data(gp5):
    disc = gp5.data.copy()
    disc["X0"] = (disc["X0"] > 0).astype(float)
    with pytest.raises(DataError, match="looks discrete"):
        AdditiveScore(disc)
    with pytest.raises(DataError, match="rows"):
        AdditiveScore(gp5.data.iloc[:12])
    s = AdditiveScore(gp5.data)
    with pytest.raises(GraphError, match="own parents"):
        s.local_score("X0", ["X0"])
    with pytest.raises(ConfigError, match="unknown additive score"):
        make_additive_score("splines", gp5.data)


# -- the held-out penalty ---------------------------------------------------------------------------------
def test_select_penalty_curve_and_one_se_rule(gp5):
    sel = select_penalty(gp5.data, grid=(1, 4, 64), seed=0, restarts=1)
    t = sel.table
    assert list(t["penalty"]) == [1.0, 4.0, 64.0] and t["chosen"].sum() == 1
    best = t["heldout_loglik"].idxmax()
    chosen = t.index[t["chosen"]][0]
    assert chosen >= best and t.loc[chosen, "heldout_loglik"] >= t.loc[best, "heldout_loglik"] - t.loc[chosen, "se"]
    assert t["edges"].is_monotonic_decreasing or t["edges"].iloc[-1] <= t["edges"].iloc[0]
    s = AdditiveScore(gp5.data.iloc[:300])
    ll = heldout_loglik(s, gp5.dag, gp5.data.iloc[300:])
    assert ll.shape == (100,) and np.isfinite(ll).all()
    assert select_penalty(gp5.data, grid=(1, 64), rule="best", restarts=0).rule == "best"


@pytest.mark.parametrize("kwargs", [dict(grid=()), dict(grid=(1, -2)), dict(grid="ab"), dict(test_fraction=1.0),
                                    dict(test_fraction=0.01), dict(rule="aic"), dict(penalty=2.0)])
def test_select_penalty_bad_inputs(gp5, kwargs):
    with pytest.raises(ConfigError):
        select_penalty(gp5.data, **kwargs)


# -- learn / CLI ------------------------------------------------------------------------------------------
def test_learn_registry_runs_the_additive_score(gp5):
    assert {"dagma_mlp", "pc_kci"} <= set(METHODS)
    r = learn("obs", gp5.data, seed=0, score="additive", restarts=2)
    assert r.params["score"] == "additive" and r.params["penalty"] == 1.0
    assert r.params["score_value"] == pytest.approx(AdditiveScore(gp5.data).score(r.graph))
    cv = learn("obs", gp5.data, seed=0, score="additive_cv", restarts=1)
    assert cv.params["penalty"] >= 1.0
    ex = learn("exact", gp5.data, score="additive", max_parents=2)
    assert max(dict(ex.graph.in_degree()).values()) <= 2
    with pytest.raises(ConfigError, match="does not take the additive score"):
        learn("pc", gp5.data, score="additive")
    with pytest.raises(ConfigError, match="does not take the option"):
        learn("obs", gp5.data, score="additive", max_parents=2)
    with pytest.raises(ConfigError, match="chooses the penalty"):
        learn("obs", gp5.data, score="additive_cv", penalty=2.0)


def test_rlss_p_searches_under_the_additive_score(gp5):
    opts = {"n_iterations": 5, "batch_size": 8, "input_batches": 2}
    if "certify" in _rlss_fields():  # the exact DP's certificate, where RLSS offers one, is not under test here
        opts["certify"] = False
    r = learn("rlss_p", gp5.data, seed=0, score="additive", **opts)
    s = AdditiveScore(gp5.data)
    assert r.params["score_value"] == pytest.approx(s.score(r.graph))
    assert r.params["score_value"] <= s.score(np.zeros((5, 5)))  # the polish never ends above the empty graph
    with pytest.raises(ConfigError, match="checkpoint"):
        learn("rlss_p", gp5.data, score="additive", n_iterations=2, checkpoint="x.pt")


def _rlss_fields():
    from dataclasses import fields

    from bnrl.structure.rlss import RLSSConfig

    return {f.name for f in fields(RLSSConfig)}


def test_cli_learn_with_the_additive_score(tmp_path, gp5):
    from bnrl.cli import app

    path = tmp_path / "x.csv"
    gp5.data.to_csv(path, index=False)
    runner = CliRunner()
    res = runner.invoke(app, ["learn", str(path), "--method", "obs", "--score", "additive", "--json"])
    assert res.exit_code == 0, res.output
    disc = tmp_path / "d.csv"
    pd.DataFrame({"a": np.arange(60) % 3, "b": np.arange(60) % 2}).to_csv(disc, index=False)
    res = runner.invoke(app, ["learn", str(disc), "--score", "additive"])  # bnrl.cli.main prints it, exit 2
    assert isinstance(res.exception, ConfigError) and "continuous columns" in str(res.exception)


# -- peers and the benchmark ------------------------------------------------------------------------------
def test_nonlinear_peers_run_and_check_options():
    ds = make_nonlinear(d=3, n=120, mechanism="mlp", seed=0)
    r = learn("pc_kci", ds.data, seed=0, max_rows=60)
    assert r.params["rows_used"] == 60 and r.is_cpdag
    d = learn("dagma_mlp", ds.data, seed=0, T=1, warm_iter=5, max_iter=10)
    assert nx.is_directed_acyclic_graph(d.graph)
    with pytest.raises(ConfigError):
        learn("pc_kci", ds.data, max_rows=2)
    with pytest.raises(ConfigError):
        learn("dagma_mlp", ds.data, hidden=0)


def test_bench_nonlinear_quick_smoke(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_nonlinear.py"), "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = pd.read_csv(out / "summary.csv")
    assert {"shd", "empty_shd", "seconds", "best_peer_shd"} <= set(summary.columns)
    assert (summary["empty_shd"] > 0).all()


def test_sparsity_case_table_and_plots():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bnrl.experiments.nonlinear import (
        nonlinear_cell,
        plot_penalty_curve,
        plot_shd_bars,
        sparsity_case,
        summarise_nonlinear,
    )

    table, sel = sparsity_case(d=4, n=400, seed=0, restarts=0, grid=(1, 8))
    assert list(table["graph"]) == ["BIC (penalty 1)", "held-out penalty", "additive spline score (BIC)",
                                    "empty graph"]
    assert table["edges"].iloc[-1] == 0 and table["shd"].iloc[-1] > 0  # the empty graph misses every true edge
    assert table.loc[1, "penalty"] == sel.penalty
    cells = [{"method": m, "d": 4, "mechanism": "gp", "n": 150, "seed": 0} for m in ("additive_obs", "notears")]
    summary = summarise_nonlinear(pd.DataFrame([{**c, **nonlinear_cell(c)} for c in cells]))
    assert summary["best_peer_shd"].notna().all() and (summary["empty_shd"] > 0).all()
    fig, axes = plt.subplots(1, 2)
    plot_shd_bars(summary, axes[0], 4, "gp")
    plot_penalty_curve(sel, axes[1])
    assert len(axes[0].patches) == 2
    plt.close(fig)
    with pytest.raises(ConfigError):
        nonlinear_cell({"method": "magic", "d": 4, "mechanism": "gp", "n": 100, "seed": 0})
