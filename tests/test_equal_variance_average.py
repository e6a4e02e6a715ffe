"""The structure average of a continuous table keeps the variance model its DAG was learnt under.

Where the default learner takes the equal-variance BIC (its residual variances alike), the DAG is identified
within its Markov equivalence class, so the bootstrap learns each resample under the same model and keeps each
DAG as learnt; with unequal variances only the class is identified and each DAG is replaced by a uniformly drawn
member, as before. Tables are read from pandas-written CSV files; bad requests are bnrl errors."""

import json

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl
from bnrl.data import make_benchmark
from bnrl.errors import ConfigError
from bnrl.structure.bootstrap import bootstrap_dags
from bnrl.structure.learn import learn
from bnrl.structure.pruning import PRUNE_THRESHOLD, regression_coefficients
from bnrl.whatif import average_model, bootstrap_variance, learn_model, read_table


@pytest.fixture(scope="module")
def equal(tmp_path_factory):
    """An equal-variance linear-Gaussian SEM (the paper's benchmark generator), through a CSV file."""
    ds = make_benchmark(d=6, n=600, edge_prob=0.4, seed=3)
    path = tmp_path_factory.mktemp("eq") / "equal.csv"
    ds.data.to_csv(path, index=False)
    return ds, read_table(path)[1]


@pytest.fixture(scope="module")
def unequal(equal):
    """The same table with its columns rescaled 1x to 6x: the noise variances are no longer alike."""
    scaled = equal[1] * np.array([1.0, 6.0, 0.2, 3.0, 0.5, 4.0])
    return scaled


def test_equal_variance_dag_is_averaged_under_its_own_model(equal):
    ds, table = equal
    result, model = learn_model("continuous", table, n_boot=6, seed=0)
    assert result.params["score"] == "bic_equal" and bootstrap_variance(result) == "equal"
    assert model.bootstrap["variance"] == "equal" and model.bootstrap["equivalence"] == "learnt"
    assert [sorted(g.edges) for g in model.dags_] == [sorted(g.edges) for g in model.bootstrap_dags_]
    assert "equal noise variances" in model.describe() and "distinct rows" not in model.describe()
    assert model.bootstrap["rows"] == "draw"


def test_unequal_variances_keep_the_member_draw(unequal):
    result, model = learn_model("continuous", unequal, n_boot=6, seed=0)
    assert result.params["score"] != "bic_equal" and bootstrap_variance(result) == "nonequal"
    assert model.bootstrap["variance"] == "nonequal" and model.bootstrap["equivalence"] == "sample"


def test_cli_learn_names_the_variance_model(equal, tmp_path):
    ds, table = equal
    csv = tmp_path / "t.csv"
    table.to_csv(csv, index=False)
    out = tmp_path / "m.json"
    code, text, err = bnrl("learn", csv, "--model", out, "--bootstraps", "4", "--json")
    assert code == 0, err
    assert "equal noise variances" in json.loads(text)["structure"]
    assert json.loads(out.read_text())["averaged"]["bootstrap"]["variance"] == "equal"
    code, text, err = bnrl("query", out, "-t", str(table.columns[-1]), "--samples", "100")
    assert code == 0 and "equal noise variances" in text.splitlines()[0], err


def test_holes_keep_structural_em_dags_under_equal_variances(equal):
    ds, table = equal
    rng = np.random.default_rng(1)
    holes = table.mask(rng.random(table.shape) < 0.05)
    result, model = learn_model("continuous", holes, n_boot=3, seed=0)
    assert bootstrap_variance(result) == "equal"
    assert model.bootstrap["equivalence"] == "learnt"
    assert [sorted(g.edges) for g in model.dags_] == [sorted(g.edges) for g in model.bootstrap_dags_]


def test_obs_under_equal_variances_and_bad_requests(equal):
    ds, table = equal
    res = learn("obs", table, seed=0, variance="equal", restarts=0)
    assert res.params["variance"] == "equal" and nx.is_directed_acyclic_graph(res.graph)
    coef = regression_coefficients(res.graph, table)  # pruned as the default learner's equal branch prunes
    assert all(abs(coef.loc[u, v]) >= PRUNE_THRESHOLD for u, v in res.graph.edges)
    with pytest.raises(ConfigError, match="variance"):
        learn("obs", table, seed=0, variance="same")
    with pytest.raises(ConfigError, match="variance='equal'"):
        bootstrap_dags(table, n_boot=2, method="dagma", kind="continuous", variance="equal")
    with pytest.raises(ConfigError, match="variance"):
        bootstrap_dags(pd.DataFrame({"a": ["x", "y"] * 5, "b": ["u", "v"] * 5}), n_boot=2, variance="equal")
    with pytest.raises(ConfigError, match="variance"):
        average_model(ds.dag, table, n_boot=2, kind="continuous", variance="sometimes")
    with pytest.raises(ConfigError, match="rows"):
        average_model(ds.dag, table, n_boot=2, kind="continuous", rows="unique")


def test_distinct_rows_by_name_reach_the_model_file(equal, tmp_path):
    ds, table = equal
    model = average_model(ds.dag, table, n_boot=3, kind="continuous", rows="distinct")
    assert model.bootstrap["rows"] == "distinct" and "distinct rows" in model.describe()
