"""Linear-Gaussian models averaged over the DAGs of a structure bootstrap: the pooled answer is the mixture over
DAGs, arc strengths and their round trip through the model file, `bnrl learn` averaged by default on a pandas
CSV, `bnrl query` naming the interval it gives, the belief view, and bad requests. Small tables keep it fast."""

import json

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl
from bnrl.errors import ConfigError, ModelError
from bnrl.models.lgbn import AveragedLinearGaussianNetwork, LinearGaussianPosterior, load_linear_gaussian
from bnrl.structure.bootstrap import arc_strength, bootstrap_dags
from bnrl.views.belief import BeliefState
from bnrl.whatif import average_model, learn_model, query_model, save_model


@pytest.fixture(scope="module")
def table():
    rng = np.random.default_rng(0)
    a = rng.normal(size=300)
    b = 1.0 + 1.5 * a + rng.normal(size=300)
    c = -0.5 * b + rng.normal(scale=0.7, size=300)
    d = rng.normal(size=300)
    return pd.DataFrame({"a": a, "b": b, "c": c, "d": d})


@pytest.fixture(scope="module")
def two_dags(table):
    chain = nx.DiGraph([("a", "b"), ("b", "c")])
    chain.add_node("d")
    empty = nx.DiGraph()
    empty.add_nodes_from(table.columns)
    posts = [LinearGaussianPosterior().fit(g, table) for g in (chain, empty)]
    return chain, empty, posts


def test_pooled_answer_is_the_mixture_of_the_dags(two_dags):
    chain, empty, (p_chain, p_empty) = two_dags
    arcs = arc_strength([chain, empty], weights=[3, 1])
    model = AveragedLinearGaussianNetwork(p_chain, [p_chain, p_empty], [3, 1], arcs)
    query = {"target": "c", "do": {"a": 2.0}}
    # the point: the weighted average of the two DAGs' answers on their posterior-mean networks
    one, two = p_chain.query(**query)["point"], p_empty.query(**query)["point"]
    assert model.query(**query, samples=400)["point"] == pytest.approx(0.75 * one + 0.25 * two, rel=1e-12)
    assert abs(one - two) > 0.5  # the do() moves c in the chain only, so the two DAGs disagree
    # the draws: each DAG's share (300 and 100 of 400) from its own posterior, pooled
    draws = model.answer_draws(**query, samples=400, seed=3)
    shares = model.member_draws(400, seed=3)
    assert [d.n_draws for _, _, d in shares] == [300, 100]
    from bnrl.inference.gaussian import answer

    expected = np.concatenate([answer(d, **query).numpy() for _, _, d in shares])
    np.testing.assert_array_equal(draws.numpy(), expected)
    # so the interval spans both DAGs' answers, and the fixed DAG's sits inside the chain's alone
    ans, fixed = model.query(**query, samples=400, seed=3), model.query(**query, samples=400, seed=3,
                                                                         structure="fixed")
    assert ans["lower"] < min(one, two) + 0.2 and ans["upper"] > max(one, two) - 0.2
    assert fixed == p_chain.query(**query, samples=400, seed=3)
    assert model.query(**query, samples=400, seed=3) == ans  # same seed, same answer


def test_arc_strengths_sum_as_shares_of_the_bootstrap(table):
    dags = bootstrap_dags(table, n_boot=8, seed=2, kind="continuous")
    assert len(dags) == 8 and all(nx.is_directed_acyclic_graph(g) and set(g) == set(table.columns) for g in dags)
    assert [sorted(g.edges) for g in dags] == [sorted(g.edges) for g in bootstrap_dags(table, n_boot=8, seed=2,
                                                                                        kind="continuous")]
    arcs = arc_strength(dags)
    for r in arcs.itertuples():
        either = sum(g.has_edge(r.source, r.target) or g.has_edge(r.target, r.source) for g in dags)
        forward = sum(g.has_edge(r.source, r.target) for g in dags)
        assert r.strength == pytest.approx(either / 8) and r.direction == pytest.approx(forward / either)
        assert 0.5 <= r.direction <= 1.0
    strong = {frozenset((r.source, r.target)) for r in arcs.itertuples() if r.strength == 1.0}
    assert {frozenset("ab"), frozenset("bc")} <= strong


def test_model_file_round_trip_and_old_files(table, tmp_path):
    result, model = learn_model("continuous", table, n_boot=6, seed=1)
    assert isinstance(model, AveragedLinearGaussianNetwork) and model.n_structures == 6
    assert set(model.fixed.graph_.edges) == set(result.graph.edges)
    path = save_model(model, tmp_path / "m.json")
    back = load_linear_gaussian(path)
    assert isinstance(back, AveragedLinearGaussianNetwork)
    pd.testing.assert_frame_equal(back.arcs, model.arcs)
    np.testing.assert_array_equal(back.weights, model.weights)
    assert back.bootstrap == model.bootstrap
    query = {"target": "c", "evidence": {"a": 0.5}, "samples": 300, "seed": 4}
    for which in ("averaged", "fixed"):
        assert back.query(**query, structure=which) == pytest.approx(model.query(**query, structure=which),
                                                                     rel=1e-9)
    # a reader of one DAG gets the fixed DAG's posterior from the same file
    assert LinearGaussianPosterior.load(path).query(**query) == pytest.approx(model.fixed.query(**query), rel=1e-9)
    # a file of one DAG (version 1, as older bnrl wrote) still loads as one
    _, fixed = learn_model("continuous", table, structure="fixed")
    one = save_model(fixed, tmp_path / "one.json")
    assert json.loads(one.read_text())["version"] == 1
    assert isinstance(load_linear_gaussian(one), LinearGaussianPosterior)
    ans, how = query_model(one, ["c"], do={"a": "1"}, samples=50)
    assert "interval: on a fixed DAG" in how
    with pytest.raises(ConfigError):
        query_model(one, ["c"], do={"a": "1"}, samples=50, structure="bootstrap")


def test_edited_model_file_is_a_model_error(table, tmp_path):
    _, model = learn_model("continuous", table, n_boot=3, seed=0)
    doc = model.to_dict()
    fam = next(f for f in doc["averaged"]["families"] if f["parents"])
    fam["parents"] = fam["parents"][:-1]  # the posterior block no longer matches its parents
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError):
        load_linear_gaussian(tmp_path / "bad.json")
    doc = model.to_dict()
    del doc["averaged"]["structures"]
    (tmp_path / "bad2.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="schema"):
        AveragedLinearGaussianNetwork.load(tmp_path / "bad2.json")


def test_cli_pandas_csv_learn_and_query_by_default(table, tmp_path):
    frame = table.copy()
    frame.to_csv(tmp_path / "t.csv", index=False)  # as pandas writes it
    code, out, err = bnrl("learn", tmp_path / "t.csv", "--model", tmp_path / "m.json", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["structure"].startswith("averaged over 50 structures") and report["strong_arcs"] >= 2
    code, out, err = bnrl("query", tmp_path / "m.json", "-t", "c", "--do", "a=1", "--samples", "200")
    assert code == 0, err
    assert "interval: averaged over 50 structures" in out.splitlines()[0]
    code, out, err = bnrl("query", tmp_path / "m.json", "-t", "c", "--do", "a=1", "--samples", "200",
                          "--fixed-structure", "--json")
    assert code == 0, err
    assert "interval: on a fixed DAG" in json.loads(out)["method"]
    code, out, err = bnrl("learn", tmp_path / "t.csv", "--model", tmp_path / "f.json", "--fixed-structure")
    assert code == 0, err
    code, out, err = bnrl("query", tmp_path / "f.json", "-t", "c", "--samples", "50")
    assert code == 0 and "interval: on a fixed DAG" in out.splitlines()[0], err


def test_bad_requests_are_bnrl_errors(table, tmp_path, two_dags):
    table.to_csv(tmp_path / "t.csv", index=False)
    for extra in (["--fixed-structure", "--bootstraps", "3"], ["--bootstraps", "0"],
                  ["--bootstrap-method", "pc"], ["--bootstrap-method", "nope"]):
        code, _, err = bnrl("learn", tmp_path / "t.csv", "--model", tmp_path / "x.json", *extra)
        assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1, (extra, err)
        assert not (tmp_path / "x.json").exists()
    with pytest.raises(ConfigError):
        learn_model("continuous", table, structure="sometimes")
    with pytest.raises(ConfigError):
        bootstrap_dags(table, n_boot=2, method="ges", kind="continuous")
    with pytest.raises(ConfigError):
        average_model(nx.DiGraph([("a", "b")]), table, n_boot=2, kind="tabular")
    _, _, (p_chain, p_empty) = two_dags
    model = AveragedLinearGaussianNetwork(p_chain, [p_chain, p_empty], [1, 1], arc_strength([p_chain.graph_]))
    with pytest.raises(ConfigError):
        model.query("c", structure="maybe")
    with pytest.raises(ModelError):
        AveragedLinearGaussianNetwork(p_chain, [p_chain], [0], arc_strength([p_chain.graph_]))


def test_belief_view_pools_the_dags(table, tmp_path):
    _, model = learn_model("continuous", table, n_boot=5, seed=2)
    path = save_model(model, tmp_path / "m.json")
    view = BeliefState(path, samples=300, seed=1)
    assert "pooled over 5 bootstrap DAGs" in view.interval
    assert all(e["strength"] is not None and 0 <= e["strength"] <= 1 for e in view.view()["edges"])
    beliefs = view.set("a", 1.0, mode="do")
    ans = load_linear_gaussian(path).query("c", do={"a": 1.0}, samples=300, seed=1)
    got = beliefs["nodes"]["c"]
    assert got["point"] == pytest.approx(ans["point"], rel=1e-9)
    assert got["lower"] == pytest.approx(ans["lower"], rel=1e-9) and got["upper"] == pytest.approx(ans["upper"],
                                                                                                  rel=1e-9)


def test_benchmark_queries_and_summary():
    from bnrl.experiments.whatif import LG_NETWORKS, lg_network, sample_rows, split_query, summarize_averaging

    truth = lg_network("random20")
    assert len(lg_network("ecoli70").nodes) == 46 and "random35" in LG_NETWORKS
    dag = nx.DiGraph([(truth.nodes[i], truth.nodes[j]) for i, j in zip(*np.nonzero(truth.weights[0].numpy()),
                                                                     strict=True)])
    rng = np.random.default_rng(0)
    for _ in range(10):
        obs, do = split_query(truth, rng, "obs"), split_query(truth, rng, "do", "prob")
        assert not obs["do"] and 1 <= len(obs["evidence"]) <= 2 and obs["target"] not in obs["evidence"]
        (cause,) = do["do"]
        assert cause in nx.ancestors(dag, do["target"]) and do["threshold"] is not None
    rows = sample_rows(truth, 50, seed=1)
    assert rows.shape == (50, 20) and list(rows.columns) != list(truth.nodes)  # columns shuffled
    cell = {"network": "random20", "n": 50, "d": 20, "shd": 3, "n_distinct": 7, "seconds": 1.0}
    for mode in ("obs", "do"):
        for kind in ("mean", "prob"):
            for which, covered, width in (("averaged", 9, 4.0), ("fixed", 6, 2.0)):
                cell.update({f"{mode}_{kind}_{which}_queries": 10, f"{mode}_{kind}_{which}_covered": covered,
                             f"{mode}_{kind}_{which}_width": width})
    summary = summarize_averaging(pd.DataFrame([cell, {**cell}]))
    pooled = summary[summary["kind"] == "all"]
    assert list(pooled["mode"]) == ["obs", "do"] and (pooled["queries"] == 40).all()
    assert (pooled["coverage_averaged"] == 0.9).all() and (pooled["coverage_fixed"] == 0.6).all()
    assert pooled["in_target"].all() and (pooled["se_averaged"] == 0).all() and (pooled["seeds"] == 2).all()
    one = summary[summary["kind"] == "mean"].iloc[0]
    assert one["width_ratio"] == pytest.approx(2.0) and one["width_averaged"] == pytest.approx(0.4)
    # a variant scored by every cell gets its columns; the standard error is between the data sets
    other = {**cell, **{f"{m}_{k}_averaged_covered": 5 for m in ("obs", "do") for k in ("mean", "prob")}}
    for c in (cell, other):
        c.update({f"{m}_{k}_learnt_{f}": v for m in ("obs", "do") for k in ("mean", "prob")
                  for f, v in (("queries", 10), ("covered", 8), ("width", 3.0))})
    summary = summarize_averaging(pd.DataFrame([cell, other]))
    pooled = summary[summary["kind"] == "all"].iloc[0]
    assert pooled["coverage_learnt"] == pytest.approx(0.8) and pooled["coverage_averaged"] == pytest.approx(0.7)
    assert pooled["se_averaged"] == pytest.approx(np.std([0.9, 0.5], ddof=1) / np.sqrt(2)) and pooled["se_learnt"] == 0
    assert "coverage_bayesbag" not in summary


def test_true_dag_reference_cells_and_summary():
    from bnrl.experiments.whatif import summarize_true_dag, true_dag_cell

    cells = [{"network": "random20", "n": 120, "seed": s, "queries": 6, "samples": 80, "level": 0.9} for s in (0, 1)]
    rows = [true_dag_cell(c) for c in cells]
    assert rows[0] == true_dag_cell(cells[0])  # same seed, same answers
    assert all(r["obs_queries"] == r["do_queries"] == 6 and 0 <= r["do_covered"] <= 6 for r in rows)
    summary = summarize_true_dag(pd.DataFrame([{**c, **r} for c, r in zip(cells, rows, strict=True)]))
    assert list(summary["mode"]) == ["obs", "do"] and (summary["seeds"] == 2).all()
    obs = summary.iloc[0]
    per_seed = [r["obs_covered"] / 6 for r in rows]
    assert obs["coverage_true_dag"] == pytest.approx(np.mean(per_seed))
    assert obs["se"] == pytest.approx(np.std(per_seed, ddof=1) / np.sqrt(2), abs=1e-12)
    assert obs["lowest_seed"] == min(per_seed) and obs["highest_seed"] == max(per_seed)
