"""The `bnrl` command: help on every command, the data commands, one-line errors with a non-zero exit."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from bnrl.cli import app
from bnrl.data import make_benchmark

runner = CliRunner()
BNRL = [sys.executable, "-m", "bnrl.cli"]


@pytest.mark.parametrize("args", [["--help"], ["data", "--help"], ["data", "generate", "--help"],
                                  ["data", "inspect", "--help"], ["report", "--help"]])
def test_help(args):
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output


def test_generate_matches_library_and_inspect_reads_it(tmp_path: Path):
    out = tmp_path / "x.csv"
    result = runner.invoke(app, ["data", "generate", "--out", str(out), "--d", "6", "--n", "300",
                                 "--noise", "nongaussian", "--seed", "3"])
    assert result.exit_code == 0, result.output
    expected = make_benchmark(d=6, n=300, noise="nongaussian", seed=3)
    got = pd.read_csv(out)
    np.testing.assert_allclose(got.to_numpy(), expected.data.to_numpy(), rtol=1e-12)
    w = pd.read_csv(tmp_path / "x_W.csv", index_col=0)
    np.testing.assert_allclose(w.to_numpy(), expected.weights.to_numpy(), rtol=1e-12)
    assert list(w.columns) == list(expected.data.columns)

    result = runner.invoke(app, ["data", "inspect", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["rows"] == 300 and summary["columns"] == [f"X{i}" for i in range(6)]
    assert set(summary["summary"]["X0"]) >= {"mean", "std", "normaltest_p"}


def test_generate_parquet(tmp_path: Path):
    out = tmp_path / "x.parquet"
    result = runner.invoke(app, ["data", "generate", "--out", str(out), "--d", "4", "--n", "50"])
    assert result.exit_code == 0, result.output
    assert pd.read_parquet(out).shape == (50, 4)


def test_inspect_text_and_impute(tmp_path: Path):
    path = tmp_path / "t.csv"
    path.write_text("a,b\n1,2\n2,\n3,5\n4,1\n")
    result = runner.invoke(app, ["data", "inspect", str(path), "--on-invalid", "impute"])
    assert result.exit_code == 0, result.output
    assert "imputed cells: 1" in result.output


def _run(*args, cwd=None):
    return subprocess.run([*BNRL, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize(
    "content, needle",
    [
        ("a,b\n1,2\n,3\n4,5\n", "NaN"),
        ("a,b\n1,x\n2,3\n4,5\n", "'b'"),
        ("a,a\n1,2\n3,4\n5,6\n", "more than once"),
        ("a,b\n1,2\n1,3\n1,4\n", "'a' hold a single value"),
        ("", "empty"),
    ],
)
def test_bad_data_gives_one_line_and_exit_2(tmp_path: Path, content, needle):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    proc = _run("data", "inspect", str(path))
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert needle.lower() in lines[0].lower()
    assert "Traceback" not in proc.stderr


def test_bad_option_value_is_a_usage_error(tmp_path: Path):
    proc = _run("data", "generate", "--out", str(tmp_path / "x.csv"), "--noise", "cauchy")
    assert proc.returncode == 2
    assert "cauchy" in proc.stderr and "Traceback" not in proc.stderr
    proc = _run("data", "generate", "--out", str(tmp_path / "x.csv"), "--d", "1")
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr
    proc = _run("data", "generate", "--out", str(tmp_path / "x.txt"))
    assert proc.returncode == 2 and ".txt" in proc.stderr


def test_report_on_missing_folder(tmp_path: Path):
    proc = _run("report", "--notebooks", str(tmp_path / "nope"), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "does not exist" in proc.stderr


@pytest.fixture(scope="module")
def asia_csv(tmp_path_factory):
    from bnrl.data import load_network, sample_network

    path = tmp_path_factory.mktemp("q") / "asia.csv"
    sample_network(load_network("asia"), 300, seed=0).to_csv(path, index=False)
    return path


ASIA = str(Path(__file__).resolve().parents[1] / "data" / "networks" / "asia.bif")


def test_query_exact_matches_library():
    from bnrl.data import load_network
    from bnrl.inference import query

    result = runner.invoke(app, ["query", ASIA, "-t", "lung", "-e", "xray=yes", "--do", "smoke=yes", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    expect = query(load_network("asia"), "lung", evidence={"xray": "yes"}, do={"smoke": "yes"})
    got = {r["lung"]: r["probability"] for r in out["answer"]}
    assert got["yes"] == pytest.approx(expect["yes"])


def test_query_with_data_reports_interval(asia_csv):
    result = runner.invoke(app, ["query", ASIA, "-t", "lung", "-e", "xray=yes", "--data", str(asia_csv),
                                 "--samples", "200", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)["answer"]
    assert {"point", "mean", "lower", "upper"} <= set(rows[0])
    assert all(r["lower"] <= r["mean"] <= r["upper"] for r in rows)
    text = runner.invoke(app, ["query", ASIA, "-t", "lung", "-t", "tub", "--data", str(asia_csv), "--samples", "50"])
    assert text.exit_code == 0 and "90% interval" in text.output


@pytest.mark.parametrize(
    "args, needle",
    [
        (["-t", "nope"], "unknown target"),
        (["-t", "lung", "-e", "xray"], "NAME=STATE"),
        (["-t", "lung", "-e", "xray=maybe"], "unknown state 'maybe'"),
        (["-t", "lung", "-e", "smoke=yes", "--do", "smoke=no"], "both as evidence and as intervention"),
    ],
)
def test_query_bad_input(args, needle):
    proc = _run("query", ASIA, *args)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr


def test_query_bad_files(tmp_path: Path, asia_csv):
    bad = tmp_path / "bad.bif"
    bad.write_text("network { this is not BIF")
    proc = _run("query", str(bad), "-t", "x")
    assert proc.returncode == 2 and "bad.bif" in proc.stderr and "Traceback" not in proc.stderr
    cyclic = tmp_path / "cyc.bif"
    cyclic.write_text(
        "network unknown {\n}\n"
        "variable a {\n  type discrete [ 2 ] { yes, no };\n}\nvariable b {\n  type discrete [ 2 ] { yes, no };\n}\n"
        "probability ( a | b ) {\n  (yes) 0.5, 0.5;\n  (no) 0.5, 0.5;\n}\n"
        "probability ( b | a ) {\n  (yes) 0.5, 0.5;\n  (no) 0.5, 0.5;\n}\n")
    proc = _run("query", str(cyclic), "-t", "a")
    assert proc.returncode == 2 and "Loops are not allowed" in proc.stderr and "Traceback" not in proc.stderr
    wrong = tmp_path / "wrong.csv"
    pd.read_csv(asia_csv).rename(columns={"lung": "lungs"}).to_csv(wrong, index=False)
    proc = _run("query", ASIA, "-t", "tub", "--data", str(wrong))
    assert proc.returncode == 2 and "lung" in proc.stderr and "Traceback" not in proc.stderr


@pytest.fixture(scope="module")
def sem_files(tmp_path_factory):
    from bnrl.graphs import to_digraph, write_graph

    folder = tmp_path_factory.mktemp("learn")
    ds = make_benchmark(d=5, n=400, seed=2)
    ds.data.to_csv(folder / "x.csv", index=False)
    write_graph(to_digraph(ds.weights), folder / "true.json")
    return folder


def test_learn_writes_graph_and_reports_metrics(sem_files):
    from bnrl.graphs import read_graph, structure_metrics

    out = sem_files / "est.json"
    result = runner.invoke(app, ["learn", str(sem_files / "x.csv"), "-m", "exact", "--true",
                                 str(sem_files / "true.json"), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    est = read_graph(out)
    assert report["edges"] == est.number_of_edges()
    assert report["shd"] == structure_metrics(est, read_graph(sem_files / "true.json"))["shd"]
    csv_out = sem_files / "est.csv"
    assert runner.invoke(app, ["learn", str(sem_files / "x.csv"), "-m", "k2", "--out", str(csv_out)]).exit_code == 0
    assert list(pd.read_csv(csv_out, index_col=0).columns) == [f"X{i}" for i in range(5)]


def test_learn_rlss_with_small_budget(sem_files):
    result = runner.invoke(app, ["learn", str(sem_files / "x.csv"), "-m", "rlss", "--iterations", "60", "--json"])
    assert result.exit_code == 0, result.output
    assert "bic" in json.loads(result.output)


def test_learn_bad_input(sem_files, tmp_path: Path):
    import networkx as nx

    from bnrl.graphs import write_graph

    x = str(sem_files / "x.csv")
    cyclic = tmp_path / "cyc.json"
    write_graph(nx.DiGraph([("X0", "X1"), ("X1", "X2"), ("X2", "X0")]), cyclic)
    one = tmp_path / "one.csv"
    one.write_text("a\n1\n2\n3\n")
    cases = [
        (["learn", x, "-m", "magic"], "unknown method 'magic'"),
        (["learn", x, "-m", "exact", "--true", str(cyclic)], "cycle"),
        (["learn", str(one), "-m", "exact"], "column"),
        (["learn", x, "-m", "rlss", "--iterations", "0"], "iteration"),
        (["learn", x, "-m", "pc", "--iterations", "10"], "rlss_cp only"),
    ]
    for args, needle in cases:
        proc = _run(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle.lower() in proc.stderr.lower() and "Traceback" not in proc.stderr, (args, proc.stderr)


def test_bench_structure_small_grid(tmp_path: Path):
    result = runner.invoke(app, ["bench", "structure", "--out", str(tmp_path), "--methods", "exact,k2",
                                 "--seeds", "0", "--noises", "gaussian", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    frame = pd.read_csv(tmp_path / "results.csv")
    assert set(frame.method) == {"exact", "k2"} and len(frame) == 2
    assert frame.loc[frame.method == "exact", "bic_gap"].abs().max() < 1e-6
    assert (tmp_path / "shd_gaussian.png").exists() and (tmp_path / "summary.csv").exists()
    bad = _run("bench", "structure", "--out", str(tmp_path), "--methods", "exact,nope")
    assert bad.returncode == 2 and "nope" in bad.stderr


def test_train_and_evaluate_maddpg_with_render(tmp_path: Path):
    run = tmp_path / "run"
    result = runner.invoke(app, ["train", "--env", "line", "--algo", "maddpg", "--episodes", "3", "--seed", "1",
                                 "--out", str(run), "--no-progress"])
    assert result.exit_code == 0, result.output
    log = pd.read_csv(run / "log.csv")
    assert list(log.columns[:2]) == ["episode", "return"] and len(log) == 3
    gif = tmp_path / "roll.gif"
    result = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--render", str(gif)])
    assert result.exit_code == 0, result.output
    assert "mean return per agent" in result.output and gif.stat().st_size > 1000
    proc = _run("evaluate", str(run), "--agents", "4")  # MADDPG's critics are sized for 3 agents
    assert proc.returncode == 2 and "n_agents=3" in proc.stderr


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--env", "nope"], "env='nope' is not supported"),
        (["--agents", "1"], ">= 2"),
        (["--algo", "ppo"], "unknown algorithm 'ppo'"),
    ],
)
def test_train_bad_input(tmp_path: Path, args, needle):
    proc = _run("train", "--out", str(tmp_path / "r"), "--episodes", "1", "--algo", "maddpg", *args)
    assert proc.returncode == 2 and needle in proc.stderr and "Traceback" not in proc.stderr


def test_control_command_learns_the_faults_and_rejects_bad_input(tmp_path):
    import pandas as pd
    from typer.testing import CliRunner

    from bnrl.cli import app

    out = tmp_path / "control.csv"
    ok = CliRunner().invoke(app, ["control", "--fault", "0.1,0.9", "--episodes", "20", "--no-progress",
                                  "--out", str(out)])
    assert ok.exit_code == 0, ok.output
    assert "agent_1: posterior fault probability 0.8" in ok.output or "agent_1: posterior fault probability 0.9" in ok.output
    frame = pd.read_csv(out)
    assert len(frame) == 20 and {"return", "on_target", "fault_mean_agent_0"} <= set(frame.columns)
    for args, message in ((["--fault", "0.1,x"], "cannot read"), (["--fault", "1.5"], "fault_prob"),
                          (["--controller", "magic"], "controller"), (["--policy", str(tmp_path / "none")], "checkpoint")):
        proc = _run("control", "--episodes", "2", "--no-progress", *args)
        assert proc.returncode == 2 and proc.stderr.startswith("error: ") and message in proc.stderr
        assert "Traceback" not in proc.stderr


def test_bench_control_command_runs_its_grid_and_rejects_bad_names(tmp_path):
    out = tmp_path / "control"
    proc = _run("bench", "control", "--out", str(out), "--policies", "landmark", "--faults", "0.9",
                "--seeds", "0", "--episodes", "4", "--jobs", "1")
    assert proc.returncode == 0, proc.stderr
    assert (out / "summary.csv").exists() and "gap_closed" in proc.stdout
    for args, message in ((["--faults", "0.95"], "fault setting"), (["--policies", "expert"], "policy name"),
                          (["--seeds", "a"], "--seeds")):
        bad = _run("bench", "control", "--out", str(out), "--episodes", "2", *args)
        assert bad.returncode == 2 and bad.stderr.startswith("error: ") and message in bad.stderr
