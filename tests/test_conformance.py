"""Conformance: every discrete network pgmpy bundles with at most 80 nodes, sampled at a small n and written with
`DataFrame.to_csv`, goes `learn` (three bootstrap DAGs) -> `query --data` -> `query --fixed-structure` (the stored
posterior) -> `query --batch` (averaged over the DAGs) with no
error, and every column can be queried. The CLI runs in-process (the subprocess path is in
test_real_tables.py); hill climbing on the larger networks keeps the file fast (the default learner's
figures at n = 5,000 are in benchmarks/bench_query.py's conformance part)."""

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl
from bnrl.data import forward_sample

#: pgmpy's bundled discrete networks with at most 80 nodes (pgmpy.utils.get_example_model reads them offline).
NETWORKS = ["asia", "cancer", "earthquake", "sachs", "survey", "alarm", "barley", "child", "insurance", "mildew",
            "water", "hailfinder", "hepar2", "win95pts"]
N_ROWS = 200


def bundled(name: str):
    from pgmpy.utils import get_example_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return get_example_model(name)


@pytest.mark.parametrize("name", NETWORKS)
def test_bundled_network_from_csv_to_every_answer(tmp_path, name):
    net = bundled(name)
    assert len(net.nodes()) <= 80
    frame = forward_sample(net, N_ROWS, seed=1)
    table, model = tmp_path / f"{name}.csv", tmp_path / f"{name}.bif"
    frame.to_csv(table)  # pandas' defaults, index included, as users' files arrive
    method = ["--method", "hc"] if len(net.nodes()) > 30 else []
    code, out, err = bnrl("learn", table, "--out", model, "--max-states", "100", "--bootstraps", "3", "--json",
                          *method)
    assert code == 0, err
    assert all(ln.startswith("warning:") for ln in err.splitlines()), err
    assert (tmp_path / f"{name}.posterior.json").is_file()
    columns = list(frame.columns)
    first, last = columns[0], columns[-1]
    evidence = f"{first}={frame.loc[0, first]}"
    answers = {}
    for extra in (["--data", table], ["--fixed-structure"]):  # the refit is on the BIF's one DAG
        code, out, err = bnrl("query", model, "-t", last, "-e", evidence, "--samples", "100", "--json", *extra)
        assert code == 0, err
        rows = json.loads(out)["answer"]
        assert sum(r["point"] for r in rows) == pytest.approx(1.0)
        answers[extra[0]] = [r["point"] for r in rows]
    np.testing.assert_allclose(answers["--data"], answers["--fixed-structure"], atol=1e-6)  # stored or refitted
    queries = pd.DataFrame({"target": columns, "evidence": [""] + [evidence] * (len(columns) - 1), "do": ""})
    queries.to_csv(tmp_path / "queries.csv", index=False)
    code, out, err = bnrl("query", model, "--batch", tmp_path / "queries.csv", "--samples", "50", "--json")
    assert code == 0, err
    got = pd.DataFrame(json.loads(out))
    assert got["target"].drop_duplicates().tolist() == columns  # every column answers
    sums = got.groupby("target")["point"].sum()
    np.testing.assert_allclose(sums.to_numpy(), 1.0, atol=1e-6)
    assert (got["lower"] >= -1e-12).all() and (got["lower"] <= got["upper"]).all() and (got["upper"] <= 1 + 1e-12).all()
    for v in columns:  # states in the table's spelling
        assert set(got.loc[got["target"] == v, "state"]) <= set(net.states[v])
