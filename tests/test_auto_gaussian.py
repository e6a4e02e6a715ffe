"""The default continuous learner past d = 12 on linear-Gaussian tables: the Gaussian BIC order-search branch."""

from __future__ import annotations

import re

import networkx as nx
import pandas as pd

from bnrl.cli import run_cli
from bnrl.data import make_benchmark
from bnrl.data.realistic import make_realistic
from bnrl.graphs import structure_metrics, write_graph
from bnrl.structure.auto import auto_learn
from bnrl.structure.robust import robust_learn


def test_cli_learn_takes_the_gaussian_branch_on_a_wide_linear_gaussian_csv(tmp_path):
    ds = make_benchmark(d=14, n=2000, edge_prob=3.0 / 13, noise="gaussian", seed=1)  # unit noise: equal variances
    frame = ds.data.round(6)
    path = tmp_path / "wide.csv"
    frame.to_csv(path, index=False)
    truth = tmp_path / "true.json"
    write_graph(ds.dag, truth)
    code, out, err = run_cli("learn", str(path), "--true", str(truth), "--no-progress")
    assert code == 0, err
    choice = [line for line in out.splitlines() if line.startswith("choice:")]
    assert len(choice) == 1 and "d = 14 > 12, residuals linear and Gaussian" in choice[0]
    assert "equal-variance BIC" in choice[0]  # unit noise everywhere: the identifiable equal-variance model
    shd = int(re.search(r"^shd: (\d+)", out, re.M).group(1))
    loaded = pd.read_csv(path)
    rank = structure_metrics(robust_learn(loaded, seed=0).graph, ds.dag)["shd"]
    assert shd < rank and shd < ds.dag.number_of_edges()
    # standardised columns: no variance order to lean on; the score-equivalent BIC's DAG, one of its class
    z = (loaded - loaded.mean()) / loaded.std()
    res = auto_learn(z, seed=0)
    assert res.params["branch"] == "gaussian" and res.params["score"] == "bic"
    assert nx.is_directed_acyclic_graph(res.graph)
    assert res.params["checks"]["linear"].all() and res.params["checks"]["gaussian"].all()
    assert auto_learn(z, seed=0).graph.edges == res.graph.edges  # same seed, same DAG


def test_the_gaussian_branch_does_not_fire_on_a_realistic_table():
    wide = make_realistic(d=14, n=600, seed=0)  # Student-t noise, saturating responses, log-scale columns
    res = auto_learn(wide.data, seed=0)
    assert res.params["branch"] == "robust" and "Gaussianity check" in res.params["choice"]
