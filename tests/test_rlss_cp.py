"""RLSS_CP (Sec 3.2): RLSS_P plus arc optimisation; and `bnrl orient` on any learner's graph."""

import networkx as nx
import pytest
from typer.testing import CliRunner

from bnrl.cli import app
from bnrl.data import make_benchmark
from bnrl.errors import ConfigError
from bnrl.graphs import is_dag, read_graph, structure_metrics, to_digraph, write_graph
from bnrl.structure import RLSS_CP, exact_search
from bnrl.structure.learn import learn


@pytest.fixture(scope="module")
def ds():
    return make_benchmark(d=6, n=1500, noise="nongaussian", seed=3)


def test_rlss_cp_records_changes_and_keeps_connectivity(ds):
    model = RLSS_CP(score="bic", n_iterations=150, seed=0, progress=False, n_jobs=1).fit(ds.data)
    opt = model.arc_optimisation_
    assert is_dag(model.graph_) and list(model.adjacency_.columns) == list(ds.data.columns)
    assert nx.number_weakly_connected_components(model.graph_) <= nx.number_weakly_connected_components(
        model.pruned_graph_)
    assert set(opt.changes.columns) >= {"step", "action", "parent", "child", "accepted", "reason"}
    # the guarded preset never trades score for direction: the result scores no worse than RLSS_P's graph
    assert model.score_ <= model.score_object_.score(model.pruned_graph_) + 1e-9
    again = RLSS_CP(score="bic", n_iterations=150, seed=0, progress=False, n_jobs=1).fit(ds.data)
    assert sorted(again.graph_.edges()) == sorted(model.graph_.edges())


def test_rlss_cp_through_learn_and_bad_options(ds):
    res = learn("rlss_cp", ds.data, seed=0, n_iterations=60, preset="paper", n_jobs=1)
    assert is_dag(res.graph) and res.method == "rlss_cp"
    with pytest.raises(ConfigError, match="unknown preset"):
        RLSS_CP(preset="magic")
    with pytest.raises(ConfigError, match="inverse"):
        RLSS_CP(inverse="flip")


def test_orient_cli_improves_or_keeps_a_baseline_graph(ds, tmp_path):
    from bnrl.scores.linear import BICScore

    start = exact_search(BICScore(ds.data)).graph
    write_graph(start, tmp_path / "g.json")
    write_graph(to_digraph(ds.weights), tmp_path / "true.json")
    ds.data.to_csv(tmp_path / "x.csv", index=False)
    result = CliRunner().invoke(app, ["orient", str(tmp_path / "g.json"), str(tmp_path / "x.csv"), "--out",
                                      str(tmp_path / "g2.csv"), "--true", str(tmp_path / "true.json"),
                                      "--jobs", "1"])
    assert result.exit_code == 0, result.output
    out = read_graph(tmp_path / "g2.csv")
    assert is_dag(out) and "SHD" in result.output
    before = structure_metrics(start, ds.dag)["shd"]
    assert structure_metrics(out, ds.dag)["shd"] <= before + 1
    bad = CliRunner().invoke(app, ["orient", str(tmp_path / "g.json"), str(tmp_path / "x.csv"), "--out",
                                   str(tmp_path / "g3.csv"), "--preset", "nope"])
    assert bad.exit_code != 0
