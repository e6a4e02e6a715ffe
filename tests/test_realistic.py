"""The realistic-table generator, the rank learner, the default continuous learner and its grid."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli
from bnrl.data import make_benchmark
from bnrl.data.realistic import DEFAULT_KNOBS, KNOBS, make_realistic, realistic_knobs
from bnrl.errors import ConfigError, DataError
from bnrl.experiments.realistic import (
    cpdag_shd,
    realistic_cell,
    realistic_cells,
    summarize_realistic,
    verdicts,
)
from bnrl.graphs import structure_metrics, write_graph
from bnrl.scores.linear import BICScore
from bnrl.structure.auto import auto_learn, residual_checks
from bnrl.structure.exact import exact_search
from bnrl.structure.learn import learn
from bnrl.structure.robust import (
    estimated_threshold,
    lingam_order,
    nonparanormal,
    robust_learn,
    sparse_parents,
)


@pytest.fixture(scope="module")
def table():
    return make_realistic(d=6, n=600, seed=3)


def test_generator_is_seeded_and_has_every_effect(table):
    again = make_realistic(d=6, n=600, seed=3)
    pd.testing.assert_frame_equal(table.data, again.data)
    assert set(table.dag.edges) == set(again.dag.edges) and nx.is_directed_acyclic_graph(table.dag)
    assert list(table.data.columns) == [f"X{i}" for i in range(6)]
    # one observational regime and 8 targeted ones: with d = 6, two variables are targeted twice (once each way)
    assert table.regime.iloc[0] == "obs" and table.regime.nunique() == 9
    assert all(kind in ("shift", "clamp") for _, kind in table.targets.values())
    assert table.log_columns and (table.data[table.log_columns] > 0).all().all()  # exp scale: positive
    assert table.knobs["tail_df"] == DEFAULT_KNOBS["tail_df"] and set(table.knobs) == set(KNOBS)
    assert make_realistic(d=6, n=600, seed=4).data.iloc[0, 0] != table.data.iloc[0, 0]
    frame = table.with_regime_column()
    assert frame.shape == (600, 7) and frame["regime"].iloc[-1] == table.regime.iloc[-1]


def test_knob_settings():
    plain = make_realistic(d=5, n=400, seed=0, preset="none")
    assert plain.regime.nunique() == 1 and not plain.log_columns and plain.knobs["tail_df"] is None
    assert realistic_knobs("no_tails")["tail_df"] is None and realistic_knobs("no_tails")["n_regimes"] == 9
    assert realistic_knobs("all", n_regimes=3)["n_regimes"] == 3
    for bad in ({"preset": "some"}, {"colour": 1}, {"tail_df": 2}, {"n_regimes": 12}, {"log_frac": 1.5}):
        with pytest.raises(ConfigError):
            make_realistic(d=5, n=400, **bad)
    with pytest.raises(ConfigError, match="regimes"):
        make_realistic(d=5, n=10, n_regimes=6)


def test_lingam_order_and_parents_on_a_linear_non_gaussian_chain():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, 3000)
    b = 1.5 * a + rng.uniform(-1, 1, 3000)
    c = -1.2 * b + rng.uniform(-1, 1, 3000)
    x = np.column_stack([c, a, b])  # columns out of causal order
    order = lingam_order(x)
    assert order == [1, 2, 0]
    w = sparse_parents(x, order)
    assert set(zip(*np.nonzero(w), strict=True)) == {(1, 2), (2, 0)}


def test_nonparanormal_is_rank_invariant(table):
    z = nonparanormal(table.data)
    z2 = nonparanormal(np.exp(table.data / table.data.abs().max()))  # a monotone distortion of every column
    np.testing.assert_allclose(z.to_numpy(), z2.to_numpy())
    assert abs(float(z.mean().abs().max())) < 1e-9


def test_robust_learn_contract(table):
    res = robust_learn(table.data, seed=1, n_boot=5)
    assert nx.is_directed_acyclic_graph(res.graph) and set(res.graph.nodes) == set(table.data.columns)
    arcs = res.params["arc_strength"]
    assert list(arcs.columns) == ["source", "target", "strength", "direction", "kept"]
    assert ((arcs.strength > 0) & (arcs.strength <= 1) & (arcs.direction >= 0.5)).all()
    kept = {(u, v) for u, v, k in zip(arcs.source, arcs.target, arcs.kept, strict=True) if k}
    used = res.params["threshold_used"]
    strong = arcs.strength[arcs.kept]
    assert kept == set(res.graph.edges) and ((strong > used) | (strong == 1)).all()
    fixed = robust_learn(table.data, seed=1, n_boot=5, strength_threshold=0.5)
    assert fixed.params["threshold_used"] == 0.5
    assert (fixed.params["arc_strength"].query("kept").strength >= 0.5).all()
    again = robust_learn(table.data, seed=1, n_boot=5)
    assert set(again.graph.edges) == set(res.graph.edges)
    short = robust_learn(table.data, seed=1, n_boot=50, time_budget_s=1e-6)
    assert short.params["n_boot_done"] == 1 and "time budget" in short.params["stopped"]
    with_regimes = robust_learn(table.data, seed=1, n_boot=3, regimes=table.regime)
    assert set(with_regimes.params["regime_affected"]) <= set(table.data.columns)
    assert set(with_regimes.graph.nodes) == set(table.data.columns)  # the context nodes are not reported
    with pytest.raises(DataError, match="regime labels"):
        robust_learn(table.data, regimes=table.regime.iloc[:10])
    with pytest.raises(DataError, match="one regime"):
        robust_learn(table.data, regimes=["a"] * len(table.data))
    with pytest.raises(ConfigError):
        robust_learn(table.data, n_boot=0)
    with pytest.raises(ConfigError, match="estimated"):
        robust_learn(table.data, strength_threshold="auto")


def test_estimated_threshold_is_scutari_and_nagarajans():
    # an ideal bootstrap (every pair held by all resamples or by none): every held pair is significant
    assert estimated_threshold([0.0] * 30 + [1.0] * 15) == 0.0
    assert estimated_threshold([0.0] * 14 + [0.95] * 4) == 0.0
    # F: 3/7 on [0, .4), 5/7 on [.4, .6), 6/7 on [.6, .65), 1 on [.65, 1]; the L1-nearest step has p0 = 5/7,
    # whose quantile is 0.4: the arcs at 0.6 and 0.65 are significant, those at 0.4 are not
    assert estimated_threshold([0, 0, 0, 0.4, 0.4, 0.6, 0.65]) == 0.4
    assert estimated_threshold([]) == 0.0
    with pytest.raises(DataError, match=r"\[0, 1\]"):
        estimated_threshold([0.2, 1.5])


def test_jci_context_nodes_are_exogenous_and_their_arcs_are_the_targets():
    ds = make_realistic(d=6, n=1800, seed=3)
    res = robust_learn(ds.data, seed=0, n_boot=8, regimes=ds.regime)
    targets = res.params["regime_targets"]
    assert set(targets) == set(ds.regime.unique())
    for label, (node, _kind) in ds.targets.items():  # each shift or clamp is found on the node it moves
        assert node in targets[label]
    arcs = res.params["context_arcs"]
    assert list(arcs.columns) == ["regime", "target", "strength", "kept"] and set(arcs.target) <= set(ds.nodes)
    # a context the data would place downstream (an indicator that is a function of a measured column) still
    # gets no parent: JCI's exogeneity is a constraint, not a finding
    rng = np.random.default_rng(0)
    x = rng.laplace(size=(2000, 3))
    x[:, 1] += 1.5 * x[:, 0]
    context = (x[:, [1]] > 0).astype(float)
    w, wc = sparse_parents(x, [0, 1, 2], context=context)
    assert w.shape == (3, 3) and wc.shape == (1, 3)  # context rows only as sources: no arc can enter one
    assert wc[0, 1] != 0 and w[0, 1] != 0 and not w[:, 2].any()  # read as context -> X1, beside X0 -> X1


def test_auto_prunes_the_equal_variance_optimum_to_the_truth():
    # an identifiable equal-variance Gaussian SEM whose exact BIC optimum holds one extra, near-zero arc
    ds = make_benchmark(d=5, n=2000, edge_prob=0.5, noise="gaussian", seed=15)
    optimum = exact_search(BICScore(ds.data, variance="equal")).graph
    assert structure_metrics(optimum, ds.dag)["shd"] == 1 and set(ds.dag.edges) < set(optimum.edges)
    res = auto_learn(ds.data, seed=0)
    assert res.params["score"] == "bic_equal" and "pruned" in res.params["choice"]
    assert structure_metrics(res.graph, ds.dag)["shd"] == 0


def test_auto_takes_the_linear_branch_on_a_linear_non_gaussian_sem():
    ds = make_benchmark(d=4, n=2000, edge_prob=0.6, noise="nongaussian", seed=0)
    res = learn("auto", ds.data, seed=0)
    assert res.params["branch"] == "linear" and "nongauss" in res.params["choice"]
    assert structure_metrics(res.graph, ds.dag)["shd"] == 0
    checks = residual_checks(ds.data, ds.dag)
    assert checks["linear"].all() and list(checks["node"]) == list(ds.data.columns)
    gauss = make_benchmark(d=4, n=2000, edge_prob=0.6, noise="gaussian", seed=0)  # equal noise variances
    res = learn("auto", gauss.data, seed=0)
    assert res.params["score"] == "bic_equal" and structure_metrics(res.graph, gauss.dag)["shd"] == 0
    scaled = gauss.data * [1.0, 10.0, 0.1, 3.0]  # other units: the equal-variance model no longer holds
    assert learn("auto", scaled, seed=0).params["score"] == "nongauss"


def test_auto_takes_the_rank_learner_on_a_realistic_table(table):
    res = auto_learn(table.data, seed=0)
    assert res.params["branch"] == "robust" and "linearity" in res.params["choice"]
    assert nx.is_directed_acyclic_graph(res.graph)
    wide = make_realistic(d=14, n=400, seed=0)
    assert "d = 14 > 12" in auto_learn(wide.data, seed=0).params["choice"]
    assert "regime" in auto_learn(table.data, regimes=table.regime).params["choice"]


def test_cli_learn_with_a_regime_column_from_a_pandas_csv(table, tmp_path):
    path = tmp_path / "cells.csv"
    frame = table.with_regime_column("condition")
    frame.loc[:9, "condition"] = "NA"  # a regime named NA is a label, not a missing cell
    frame.to_csv(path, index=False)
    truth = tmp_path / "true.json"
    write_graph(table.dag, truth)
    arcs = tmp_path / "arcs.csv"
    code, out, err = run_cli("learn", str(path), "--regime-column", "condition", "--true", str(truth),
                             "--arcs", str(arcs), "--no-progress")
    assert code == 0, err
    assert "choice: a regime column" in out and "regime_affected:" in out and "shd:" in out
    assert "regime_targets: " in out and "shift:" in out
    assert list(pd.read_csv(arcs).columns) == ["source", "target", "strength", "direction", "kept"]
    code, out, err = run_cli("learn", str(path), "--regime-column", "batch")
    assert code != 0 and "no column 'batch'" in err
    code, out, err = run_cli("learn", str(path), "--regime-column", "condition", "--method", "pc")
    assert code != 0 and "--regime-column" in err
    table.data.to_csv(tmp_path / "plain.csv", index=False)
    code, out, err = run_cli("learn", str(tmp_path / "plain.csv"), "--no-progress")
    assert code == 0, err
    assert "choice: residuals fail the linearity check" in out and "partial-regression t-tests" in out
    mixed = table.with_regime_column("condition").assign(X0=["a"] * len(table.data))
    mixed.to_csv(tmp_path / "mixed.csv", index=False)
    code, out, err = run_cli("learn", str(tmp_path / "mixed.csv"), "--regime-column", "condition")
    assert code != 0 and "not a number" in err


def test_cpdag_shd():
    chain = nx.DiGraph([("a", "b"), ("b", "c")])
    assert cpdag_shd(chain, chain) == 0
    assert cpdag_shd(nx.DiGraph([("c", "b"), ("b", "a")]), chain) == 0  # same class
    collider = nx.DiGraph([("a", "b"), ("c", "b")])
    assert cpdag_shd(collider, chain) == 2  # both pairs' marks differ
    empty = nx.DiGraph()
    empty.add_nodes_from("abc")
    assert cpdag_shd(empty, chain) == 2


def test_grid_cells_and_verdicts():
    row = realistic_cell({"d": 5, "n": 300, "knobs": "all", "method": "empty", "seed": 0, "cap_s": 5.0})
    assert row["shd"] == row["shd_empty"] and row["edges"] == 0 and row["status"] == "ok"
    jci = realistic_cell({"d": 5, "n": 900, "knobs": "all", "method": "auto_regime", "seed": 0, "cap_s": 5.0})
    assert 0 < jci["target_recall"] <= 1 and 0 < jci["target_precision"] <= 1 and jci["resamples"] >= 1
    assert np.isnan(row["target_recall"])
    cells = realistic_cells(blocks=((5, 300, "all"),), methods=("auto", "empty"), seeds=(0, 1))
    assert len(cells) == 4
    with pytest.raises(ConfigError):
        realistic_cells(methods=("rlss",))
    frame = pd.DataFrame([{"d": 5, "n": 300, "knobs": "all", "method": m, "seed": s, "shd": v, "shd_cpdag": v,
                           "edges": 1, "seconds": 1.0, "status": "ok", "shd_empty": 4}
                          for m, v in (("auto", 2), ("dagma", 3), ("pc", 1)) for s in (0, 1)])
    verdict = verdicts(summarize_realistic(frame)).iloc[0]
    assert verdict["shd_le_empty"] and not verdict["shd_le_best_peer"] and verdict["shd_best_peer_name"] == "pc"
