"""`bnrl learn / fit / query` from a user's table to what-if answers: discrete (.bif) and linear-Gaussian (.json)
models end to end, every bad input as one `error:` line with exit status 2 and no file written, and the
discrete benchmark's smoke run."""

import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

from bnrl.cli import main
from bnrl.data import load_network, make_benchmark, sample_network
from bnrl.graphs import write_graph

ROOT = Path(__file__).resolve().parents[1]
ASIA = str(ROOT / "data" / "networks" / "asia.bif")


def run(monkeypatch, capsys, *args) -> tuple[int, str, str]:
    """``bnrl ARGS`` in-process through the console entry point: (exit status, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["bnrl", *map(str, args)])
    with pytest.raises(SystemExit) as exit_info:
        main()
    out = capsys.readouterr()
    return exit_info.value.code or 0, out.out, out.err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("whatif")
    sample_network(load_network("asia"), 2000, seed=0).to_csv(folder / "asia.csv", index=False)
    ds = make_benchmark(d=5, n=400, seed=2)
    ds.data.to_csv(folder / "x.csv", index=False)
    write_graph(ds.dag, folder / "true.json")
    (folder / "mixed.csv").write_text("a,b\n1.5,2.25\nn/a,0.5\n2.5,0.75\n3.5,1.125\n")
    (folder / "empty.csv").write_text("a,b\n,x\n,y\n,x\n")
    (folder / "bad.bif").write_text("this is not a network\n")
    (folder / "bad.json").write_text("{ not json")
    return folder


@pytest.mark.parametrize("cmd", ["learn", "fit", "query"])
def test_help(monkeypatch, capsys, cmd):
    code, out, _ = run(monkeypatch, capsys, cmd, "--help")
    assert code == 0 and "Usage" in out
    if cmd == "learn":
        assert "--data-type" in out and "--max-states" in out and "--model" in out and ".bif" in out


def test_discrete_learn_writes_bif_and_query_answers_with_intervals(monkeypatch, capsys, files):
    from pgmpy.readwrite import BIFReader

    model = files / "asia_model.bif"
    code, out, err = run(monkeypatch, capsys, "learn", files / "asia.csv", "--out", model, "--true", ASIA, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["data_type"] == "discrete" and report["method"] == "tabu_obs" and report["shd"] <= 3
    net = BIFReader(path=str(model)).get_model()
    assert sorted(map(tuple, report["edge_list"])) == sorted(net.edges())
    code, out, err = run(monkeypatch, capsys, "query", model, "-t", "lung", "-e", "xray=yes", "--do", "smoke=yes",
                         "--data", files / "asia.csv", "--samples", "100", "--json")
    assert code == 0, err
    rows = json.loads(out)["answer"]
    assert {r["lung"] for r in rows} == {"yes", "no"}
    for r in rows:
        assert set(r) >= {"point", "mean", "sd", "lower", "upper"} and r["lower"] <= r["point"] <= r["upper"]
    assert sum(r["point"] for r in rows) == pytest.approx(1.0)


def test_continuous_learn_model_json_and_fit(monkeypatch, capsys, files):
    graph, model = files / "g.json", files / "m.json"
    code, out, err = run(monkeypatch, capsys, "learn", files / "x.csv", "-m", "exact", "--out", graph,
                         "--model", model, "--json")
    assert code == 0, err
    assert json.loads(out)["data_type"] == "continuous" and json.loads(model.read_text())["nodes"]
    code, out, err = run(monkeypatch, capsys, "query", model, "-t", "X4", "--do", "X0=1", "--samples", "200",
                         "--json")
    assert code == 0, err
    ans = json.loads(out)["answer"][0]
    assert ans["lower"] <= ans["point"] <= ans["upper"] and ans["sd"] > 0
    code, out, err = run(monkeypatch, capsys, "query", model, "-t", "X4", "--threshold", "0", "--samples", "50")
    assert code == 0 and "P(X4 > 0.0)" in out, err
    refit = files / "refit.json"
    code, out, err = run(monkeypatch, capsys, "fit", files / "true.json", files / "x.csv", "--out", refit)
    assert code == 0 and "continuous network" in out, err
    code, _, err = run(monkeypatch, capsys, "fit", ASIA, files / "asia.csv", "--out", files / "refit.bif")
    assert code == 0, err


def test_bad_inputs_one_line_and_nothing_written(monkeypatch, capsys, files):
    asia, x = files / "asia.csv", files / "x.csv"
    bif = files / "asia_ok.bif"
    assert run(monkeypatch, capsys, "fit", ASIA, asia, "--out", bif)[0] == 0
    out = files / "never.bif"
    cases = [
        (("query", bif, "-t", "lung", "-e", "xray=maybe"), "unknown state 'maybe'"),
        (("query", bif, "-t", "lung", "--data", x), "differ"),
        (("learn", files / "mixed.csv", "--out", out), "mixes numbers and text (e.g. 'n/a' at data row 2)"),
        (("learn", files / "empty.csv", "--out", out), "no value"),
        (("learn", asia, "-m", "notears", "--out", out), "does not take a discrete table"),
        (("learn", x, "-m", "tabu_obs", "--out", files / "never.json"), "does not take a continuous table"),
        (("learn", x, "--out", out), "table is continuous"),
        (("learn", asia, "--model", files / "never.json"), "table is discrete"),
        (("learn", asia, "--data-type", "continuous", "--out", files / "never.csv"), "not numeric"),
        (("learn", x, "--data-type", "discrete", "--out", out), "more than max_states=50"),
        (("fit", files / "true.json", asia, "--out", files / "never.json"), "table is discrete"),
        (("query", files / "bad.bif", "-t", "a"), "not a bif network"),
        (("query", files / "bad.json", "-t", "a"), "is not json"),
        (("query", files / "m.txt", "-t", "a"), ".bif"),
    ]
    for args, needle in cases:
        code, _, err = run(monkeypatch, capsys, *args)
        assert code == 2, (args, err)
        assert err.startswith("error: ") and err.count("\n") == 1, (args, err)
        assert needle.lower() in err.lower() and "Traceback" not in err, (args, err)
    assert not any(p.name.startswith("never") for p in files.iterdir())


def test_state_mismatch_between_data_and_model(monkeypatch, capsys, files, tmp_path):
    import pandas as pd

    frame = pd.read_csv(files / "asia.csv")
    frame.loc[0, "smoke"] = "sometimes"
    frame.to_csv(tmp_path / "odd.csv", index=False)
    code, _, err = run(monkeypatch, capsys, "query", ASIA, "-t", "lung", "--data", tmp_path / "odd.csv")
    assert code == 2 and "sometimes" in err and "allowed states" in err


def test_learn_discrete_cpdag_to_model(monkeypatch, capsys, files):
    model = files / "pc.bif"
    code, out, err = run(monkeypatch, capsys, "learn", files / "asia.csv", "-m", "pc", "--out", model)
    assert code == 0, err
    from bnrl.data import read_bif

    assert nx.is_directed_acyclic_graph(nx.DiGraph(read_bif(model).edges()))


def test_bench_discrete_quick_subprocess(tmp_path):
    out = tmp_path / "discrete.csv"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_discrete.py"), "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import pandas as pd

    frame = pd.read_csv(out)
    assert set(frame["section"]) == {"structure", "rl_vs_obs", "calibration"}
    exact = frame[(frame.method == "exact")]
    assert (exact["gap"] == 0).all() and (frame[frame.section == "structure"]["gap"].dropna() >= -1e-6).all()
    again = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_discrete.py"), "--quick", "--out",
                            str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert "skipped" in again.stdout and len(pd.read_csv(out)) == len(frame)
