"""Users' tables through files: cells kept as written (TRUE, None, NA, 01), one-state columns kept, the model
file holding its posterior (queries without the table, and in batches), node-link JSON with 'links', and bad
input as one `error:` line. Every table is written with `DataFrame.to_csv`, as users' files arrive."""

import io
import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.filterwarnings("ignore::bnrl.errors.OneStateColumnWarning")


def _every_kind(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """One column of every kind pandas infers from a CSV: booleans, TRUE/FALSE text, None/NA text, numbers
    written with a leading zero, small integers, floats with few values, a one-state column; B depends on A,
    C on B."""
    rng = np.random.default_rng(seed)
    a = rng.random(n) < 0.5
    b = np.where(a, rng.choice(["None", "NA", "low"], n, p=[0.6, 0.3, 0.1]),
                 rng.choice(["None", "NA", "low"], n, p=[0.1, 0.3, 0.6]))
    c = np.where(b == "None", rng.choice(["01", "02", "10"], n, p=[0.7, 0.2, 0.1]),
                 rng.choice(["01", "02", "10"], n, p=[0.1, 0.3, 0.6]))
    return pd.DataFrame({"A": a, "T": np.where(rng.random(n) < 0.4, "TRUE", "FALSE"), "B": b, "C": c,
                         "I": rng.integers(0, 3, n), "F": rng.choice([0.5, 1.5, 2.0], n), "K": "only"})


SPELLING = {"A": ["False", "True"], "T": ["FALSE", "TRUE"], "B": ["NA", "None", "low"], "C": ["01", "02", "10"],
            "I": ["0", "1", "2"], "F": ["0.5", "1.5", "2.0"], "K": ["only"]}


@pytest.fixture(scope="module")
def learnt(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tables")
    table = folder / "table.csv"
    _every_kind().to_csv(table)  # with pandas' default index column, as users' files arrive
    model = folder / "model.bif"
    code, out, err = bnrl("learn", table, "--out", model, "--json")
    assert code == 0, err
    return folder, table, model, json.loads(out), err


def test_states_kept_as_written_in_the_model_files(learnt):
    from pgmpy.readwrite import BIFReader

    folder, _, model, report, err = learnt
    net = BIFReader(path=str(model)).get_model()
    assert {v: sorted(net.states[v]) for v in net.nodes()} == {v: sorted(s) for v, s in SPELLING.items()}
    side = json.loads((folder / "model.posterior.json").read_text())
    assert {n["name"]: sorted(n["states"]) for n in side["nodes"]} == {v: sorted(s) for v, s in SPELLING.items()}
    # the BIF holds the posterior means of the stored concentrations
    for node in side["nodes"]:
        alpha = np.asarray(node["alpha"])
        cpd = net.get_cpds(node["name"])
        assert list(cpd.variables[1:]) == node["parents"]
        order = [cpd.state_names[node["name"]].index(s) for s in node["states"]]
        np.testing.assert_allclose(cpd.get_values()[order].T, alpha / alpha.sum(1, keepdims=True), atol=1e-9)
    assert ("B", "A") in net.edges() or ("A", "B") in net.edges()


def test_one_state_column_is_a_node_with_one_warning_line(learnt):
    _, _, model, report, err = learnt
    lines = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(lines) == 1 and "'K'" in lines[0] and "one-state CPT" in lines[0]
    assert report["one_state_columns"] == ["K"]
    code, out, err = bnrl("query", model, "-t", "K", "--do", "A=True", "--json")
    assert code == 0, err
    (row,) = json.loads(out)["answer"]
    assert row["K"] == "only" and row["point"] == pytest.approx(1.0) and row["lower"] == pytest.approx(1.0)
    code, out, err = bnrl("query", model, "-t", "B", "-e", "K=only", "--json")
    assert code == 0, err


@pytest.mark.parametrize("column", list(SPELLING))
def test_round_trip_every_column_in_its_spelling(learnt, column):
    """table -> model -> query (stored posterior, and refitted on the same table), evidence as the table
    spells it; both answers agree, and each interval holds its draws' mean."""
    _, table, model, _, _ = learnt
    other = "B" if column != "B" else "C"
    state = SPELLING[column][-1]
    answers = []
    for extra in (["--fixed-structure"], ["--data", table]):  # the refit is on the BIF's one DAG
        code, out, err = bnrl("query", model, "-t", other, "-e", f"{column}={state}", "--samples", "300", "--json",
                              *extra)
        assert code == 0, err
        rows = json.loads(out)["answer"]
        assert [r[other] for r in rows] == SPELLING[other]
        for r in rows:
            assert r["lower"] <= r["mean"] <= r["upper"] and abs(r["point"] - r["mean"]) < 0.05
        answers.append(rows)
    for stored, refit in zip(*answers, strict=True):
        assert stored["point"] == pytest.approx(refit["point"], abs=1e-9)  # same posterior, same mean network
        assert abs(stored["lower"] - refit["lower"]) < 0.05 and abs(stored["upper"] - refit["upper"]) < 0.05


def test_case_only_difference_suggests_the_spelling(learnt):
    _, table, model, _, _ = learnt
    for extra in ([], ["--data", table]):
        code, _, err = bnrl("query", model, "-t", "B", "-e", "T=true", *extra)
        assert code == 2 and err.startswith("error:") and "did you mean 'TRUE'" in err and len(err.splitlines()) == 1


def test_evidence_the_column_never_holds(learnt):
    _, _, model, _, _ = learnt
    code, _, err = bnrl("query", model, "-t", "B", "-e", "C=03")
    assert code == 2 and "unknown state '03'" in err and "'01', '02', '10'" in err and len(err.splitlines()) == 1


def test_batch_equals_single_queries(learnt, tmp_path):
    _, _, model, _, _ = learnt
    queries = pd.DataFrame({"target": ["B", "K", "B,C"], "evidence": ["A=True", "", ""], "do": ["", "A=False", ""]})
    queries.to_csv(tmp_path / "q.csv", index=False)
    code, out, err = bnrl("query", model, "--batch", tmp_path / "q.csv", "--samples", "200")
    assert code == 0, err
    answers = pd.read_csv(io.StringIO(out), dtype={"state": str}, keep_default_na=False)
    assert answers["query"].tolist() == [1, 1, 1, 2] + [3] * 9
    code, out, err = bnrl("query", model, "-t", "B", "-e", "A=True", "--samples", "200", "--json")
    single = json.loads(out)["answer"]
    first = answers[answers["query"] == 1]
    assert first["state"].tolist() == [r["B"] for r in single]
    np.testing.assert_allclose(first["point"], [r["point"] for r in single], atol=1e-5)
    np.testing.assert_allclose(first["lower"], [r["lower"] for r in single], atol=1e-5)
    assert answers[answers["query"] == 3]["point"].sum() == pytest.approx(1.0, abs=1e-4)
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"target": ["B", "nope"]}).to_csv(bad, index=False)
    code, _, err = bnrl("query", model, "--batch", bad)
    assert code == 2 and "query 2" in err and "unknown target" in err


def test_stale_posterior_is_an_error_naming_the_fix(learnt, tmp_path):
    folder, _, model, _, _ = learnt
    copy = tmp_path / "m.bif"
    copy.write_text(model.read_text().replace("network unknown", "network edited"))
    (tmp_path / "m.posterior.json").write_text((folder / "model.posterior.json").read_text())
    code, _, err = bnrl("query", copy, "-t", "B")
    assert code == 2 and "BIF changed" in err and "delete m.posterior.json" in err
    (tmp_path / "m.posterior.json").unlink()
    code, out, err = bnrl("query", copy, "-t", "B")  # a BIF alone: exact on its CPTs
    assert code == 0 and "exact" in out


def test_fit_takes_node_link_json_with_links(learnt, tmp_path):
    _, table, _, _, _ = learnt
    g = nx.DiGraph([("A", "B"), ("B", "C")])
    g.add_nodes_from(["T", "I", "F", "K"])
    doc = nx.node_link_data(g, edges="links")
    assert "links" in doc and "edges" not in doc
    (tmp_path / "g.json").write_text(json.dumps(doc))
    code, out, err = bnrl("fit", tmp_path / "g.json", table, "--out", tmp_path / "fit.bif")
    assert code == 0, err
    assert (tmp_path / "fit.posterior.json").is_file()
    code, out, err = bnrl("query", tmp_path / "fit.bif", "-t", "C", "--do", "B=None", "--json")
    assert code == 0, err
    assert "stored beside the model" in json.loads(out)["method"]


def test_na_values_token_marks_missing_cells(tmp_path):
    frame = _every_kind(60)
    frame.loc[3, "B"] = "?"
    frame.to_csv(tmp_path / "t.csv", index=False)
    code, out, err = bnrl("learn", tmp_path / "t.csv", "--out", tmp_path / "m.bif")
    assert code == 0, err  # '?' is a state as written
    assert "?" in (tmp_path / "m.posterior.json").read_text()
    code, _, err = bnrl("learn", tmp_path / "t.csv", "--out", tmp_path / "m2.bif", "--na-values", "?")
    assert code == 0, err  # now a missing cell, which learn takes (each family scored where it is observed)
    assert '"?"' not in (tmp_path / "m2.posterior.json").read_text()
    from bnrl.whatif import read_table

    kind, table = read_table(tmp_path / "t.csv")
    assert kind == "discrete" and "?" in table.states["B"] and table.states["T"] == ["FALSE", "TRUE"]
    from bnrl.data import load_discrete_table

    cells = load_discrete_table(tmp_path / "t.csv", na_values=["?", "NA"])["B"]
    assert cells.isna().sum() == 1 + (frame["B"] == "NA").sum() and set(cells.dropna()) == {"None", "low"}


@pytest.mark.parametrize("sep", [";", "\t"])
def test_bom_and_other_delimiters_are_read(tmp_path, sep):
    frame = _every_kind(80)
    path = tmp_path / "t.csv"
    path.write_bytes(b"\xef\xbb\xbf" + frame.to_csv(index=False, sep=sep).encode())
    from bnrl.whatif import read_table

    kind, table = read_table(path)
    assert kind == "discrete" and table.columns == list(frame.columns)
    assert table.states == {v: SPELLING[v] for v in frame.columns}


def test_continuous_table_still_parses_as_floats(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=200)
    pd.DataFrame({"x": x, "y": 2 * x + rng.normal(size=200)}).to_csv(tmp_path / "c.csv")
    from bnrl.whatif import read_table

    kind, table = read_table(tmp_path / "c.csv")
    assert kind == "continuous" and (table.dtypes == "float64").all() and list(table.columns) == ["x", "y"]
    code, out, err = bnrl("data", "inspect", tmp_path / "c.csv", "--json")
    assert code == 0 and json.loads(out)["columns"] == ["x", "y"]


@pytest.mark.parametrize(("text", "needle"), [
    ("a,b,c\nx,y,z\nx,y\nx,y,z\n", "data row 2 has 2 field(s) but the header has 3"),
    ("a,b,c\nx,y,z\nx,y,z,w\n", "data row 2 has 4 field(s) but the header has 3"),
    ("a;b;c\nx;y;z\nx;y\n", "(semicolon-separated)"),
    ("a,b,a\nx,y,z\nu,v,w\n", "'a' appear more than once"),
    ("a,b\n1.5,2.25\nn/a,0.5\n2.5,0.75\n3.5,1.125\n", "--na-values n/a"),
])
def test_bad_tables_are_one_error_line(tmp_path, text, needle):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    for args in (["learn", path, "--out", tmp_path / "m.bif"], ["data", "inspect", path]):
        code, out, err = bnrl(*args)
        if "n/a" in text and args[0] == "data":
            needle_here = "--na-values"
        else:
            needle_here = needle
        assert code == 2 and err.startswith("error:") and needle_here in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "m.bif").exists()


def test_query_from_a_model_file_imports_neither_pgmpy_nor_torch(learnt):
    """One real process: the stored posterior answers without importing pgmpy or torch."""
    _, _, model, _, _ = learnt
    code = ("import sys; from bnrl.cli import main; sys.argv = ['bnrl', 'query', sys.argv[1], '-t', 'C', '-e', "
            "'A=True', '--json']\ntry:\n    main()\nfinally:\n    print('HEAVY', sorted(m for m in ('pgmpy', 'torch', "
            "'pyro') if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code, str(model)], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "HEAVY []" in done.stderr
    assert [r["C"] for r in json.loads(done.stdout)["answer"]] == SPELLING["C"]


def test_inspect_a_discrete_table_lists_states_as_written(learnt):
    _, table, _, _, _ = learnt
    code, out, err = bnrl("data", "inspect", table, "--data-type", "auto", "--json")
    assert code == 0, err
    summary = json.loads(out)["summary"]
    assert json.loads(out)["data_type"] == "discrete" and summary["K"]["one_state"]
    assert summary["T"]["states"] == "FALSE, TRUE" and summary["C"]["states"] == "01, 02, 10"


def test_panel_answers_from_a_model_file(learnt):
    from bnrl.whatif import stored_posterior
    from bnrl.widgets import WhatIfPanel

    _, _, model, _, _ = learnt
    post = stored_posterior(model)
    panel = WhatIfPanel(post, target="B", samples=100, plot=False)
    panel.states["A"].value = "True"
    panel.modes["A"].value = "do"
    assert panel.error == "" and list(panel.answer.index) == SPELLING["B"]
    assert panel.answer["point"].sum() == pytest.approx(1.0)


def test_large_tables_draw_in_chunks_with_the_same_answer(learnt, monkeypatch):
    import bnrl.models.posterior_file as pf
    from bnrl.whatif import stored_posterior

    _, _, model, _, _ = learnt
    post = stored_posterior(model)
    whole = post.query("C", evidence={"A": "True"}, samples=2000, seed=3)
    monkeypatch.setattr(pf, "DRAW_BUDGET", 500)  # a few draws per chunk
    chunked = post.query("C", evidence={"A": "True"}, samples=2000, seed=3)
    np.testing.assert_allclose(chunked["point"], whole["point"], atol=1e-12)
    np.testing.assert_allclose(chunked[["mean", "lower", "upper"]], whole[["mean", "lower", "upper"]], atol=0.03)


def test_states_a_bif_cannot_hold_are_one_error_line(tmp_path):
    frame = pd.DataFrame({"A": ["x,y", "z"] * 20, "B": ["1", "2", "2", "1"] * 10})
    frame.to_csv(tmp_path / "t.csv", index=False)
    code, _, err = bnrl("learn", tmp_path / "t.csv", "--out", tmp_path / "m.bif")
    assert code == 2 and "'x,y'" in err and "cannot hold" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.bif").exists() and not (tmp_path / "m.posterior.json").exists()


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_four_rows_with_true_false_round_trip(tmp_path, fmt):
    frame = pd.DataFrame({"DISCONNECT": ["TRUE", "FALSE", "FALSE", "TRUE"], "flag": [True, False, True, True],
                          "X": ["a", "b", "a", "b"]})
    path = tmp_path / f"t.{fmt}"
    frame.to_csv(path) if fmt == "csv" else frame.to_parquet(path)
    code, _, err = bnrl("learn", path, "--out", tmp_path / "m.bif")
    assert code == 0, err
    for extra in ([], ["--data", path]):
        code, out, err = bnrl("query", tmp_path / "m.bif", "-t", "X", "-e", "DISCONNECT=TRUE,flag=True", "--json",
                              "--samples", "50", *extra)
        assert code == 0, err
        assert [r["X"] for r in json.loads(out)["answer"]] == ["a", "b"]


def test_linear_gaussian_batch(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    pd.DataFrame({"x": x, "y": 2 * x + rng.normal(size=300)}).to_csv(tmp_path / "c.csv", index=False)
    code, _, err = bnrl("learn", tmp_path / "c.csv", "-m", "exact", "--model", tmp_path / "m.json")
    assert code == 0, err
    pd.DataFrame({"target": ["y", "x"], "do": ["x=1", ""], "evidence": ["", "y=2"]}).to_csv(tmp_path / "q.csv",
                                                                                          index=False)
    code, out, err = bnrl("query", tmp_path / "m.json", "--batch", tmp_path / "q.csv", "--samples", "200", "--json")
    assert code == 0, err
    rows = json.loads(out)
    assert [r["state"] for r in rows] == ["E[y]", "E[x]"]
    assert rows[0]["lower"] < rows[0]["point"] < rows[0]["upper"] and 0 < rows[1]["point"] < 2


def test_forward_sample_matches_the_network_and_the_seed():
    from bnrl.data import forward_sample, load_network
    from bnrl.inference import query

    net = load_network("asia")
    a, b = forward_sample(net, 20000, seed=5), forward_sample(net, 20000, seed=5)
    pd.testing.assert_frame_equal(a, b)
    assert list(a.columns) == list(net.nodes())
    for target in ("lung", "either", "dysp"):
        exact = query(net, target)
        np.testing.assert_allclose(a[target].value_counts(normalize=True).reindex(exact.index), exact, atol=0.015)
    xray = a[a.smoke == "yes"]
    assert abs((xray.lung == "yes").mean() - float(query(net, "lung", evidence={"smoke": "yes"})["yes"])) < 0.02
