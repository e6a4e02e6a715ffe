"""The parent configurations a table never shows, drawn as one row (``unseen="tied"``,
bnrl.models.posterior_file.tie_unseen, a default table of Friedman & Goldszmidt 1996): the tied rows hold the
sum of their concentrations and share each draw, every posterior mean and point answer stays what independent
rows give, an answer summing over many unseen rows gets a wider interval, the model file keeps the ties (one
DAG and structure-averaged, complete tables and tables with holes), and a broken file or a bad option is a
bnrl error. Tables are read from pandas-written CSV files; they are small so the tests stay fast."""

import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.data.discrete import encode_discrete
from bnrl.errors import ConfigError, ModelError
from bnrl.models.dirichlet import UNSEEN_ROWS, prior_concentrations, tie_unseen
from bnrl.models.posterior_file import (
    AveragedDirichletNetwork,
    DirichletNetwork,
    load_posterior,
    sidecar_path,
    tied_draws,
)

ARCS = pd.DataFrame(columns=["source", "target", "strength", "direction"])
GRAPH = nx.DiGraph([("a", "c"), ("b", "c")])


def test_tie_unseen_pools_only_the_rows_with_no_count():
    counts = np.array([[3.0, 0, 1], [0, 0, 0], [0, 2, 0], [0, 0, 0], [0, 0, 0]])
    prior = prior_concentrations(counts, "bdeu", 1.0)
    alpha, mask = tie_unseen(prior + counts, counts)
    np.testing.assert_array_equal(mask, [False, True, False, True, True])
    np.testing.assert_allclose(alpha[~mask], (prior + counts)[~mask])  # seen rows untouched
    np.testing.assert_allclose(alpha[mask], np.full((3, 3), 3 * prior[0, 0]))  # the BDe mass of 3 configurations
    mean = alpha / alpha.sum(1, keepdims=True)
    np.testing.assert_allclose(mean, (prior + counts) / (prior + counts).sum(1, keepdims=True))  # means unchanged
    # one unseen row (or none) has nothing to tie to
    for seen in (np.array([[1.0, 0], [0, 0]]), np.array([[1.0, 0], [0, 2]])):
        a, m = tie_unseen(np.ones((2, 2)), seen)
        assert m is None and np.array_equal(a, np.ones((2, 2)))


def test_tied_rows_share_every_draw_and_the_others_do_not():
    alpha = np.array([[5.0, 1.0], [0.5, 0.5], [0.5, 0.5], [0.5, 0.5], [2.0, 2.0]])
    mask = np.array([False, True, True, True, False])
    draws = tied_draws(alpha, mask, 4000, np.random.default_rng(0))
    assert draws.shape == (4000, 5, 2)
    np.testing.assert_allclose(draws.sum(-1), 1.0)
    assert np.all(draws[:, 1] == draws[:, 2]) and np.all(draws[:, 1] == draws[:, 3])
    assert not np.allclose(draws[:, 0], draws[:, 4])
    # each row keeps its Dirichlet: the means agree with alpha's within Monte Carlo error
    np.testing.assert_allclose(draws.mean(0), alpha / alpha.sum(1, keepdims=True), atol=0.03)
    same = tied_draws(alpha, mask, 50, np.random.default_rng(3))
    np.testing.assert_array_equal(same, tied_draws(alpha, mask, 50, np.random.default_rng(3)))  # same seed, same draws


def _many_states(n: int = 80, seed: int = 0) -> pd.DataFrame:
    """a (12 states) -> c <- b (12 states): 144 parent configurations, far more than the rows show."""
    rng = np.random.default_rng(seed)
    a = rng.integers(12, size=n)
    b = rng.integers(12, size=n)
    c = np.where(rng.random(n) < 0.8, (a + b) % 2 == 0, rng.random(n) < 0.5)
    return pd.DataFrame({"a": [f"a{x}" for x in a], "b": [f"b{x}" for x in b], "c": np.where(c, "TRUE", "FALSE")})


def _read(tmp_path, frame: pd.DataFrame, name: str = "t.csv", allow_missing: bool = False):
    csv = tmp_path / name
    frame.to_csv(csv, index=False)  # None and NA are written as empty cells
    return encode_discrete(pd.read_csv(csv, dtype=str), allow_missing=allow_missing)


def test_an_answer_over_many_unseen_rows_is_wider_with_the_same_point(tmp_path):
    tab = _read(tmp_path, _many_states())
    models = {u: AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], ARCS,
                                                     unseen=u) for u in UNSEEN_ROWS}
    tied = models["tied"].fixed
    assert tied.tied_["c"].sum() > 60 and "a" not in tied.tied_ and "b" not in tied.tied_
    ans = {u: m.query(["c"], do={"a": "a3"}, samples=3000, seed=1) for u, m in models.items()}
    np.testing.assert_allclose(ans["tied"]["point"], ans["independent"]["point"], rtol=1e-12)
    np.testing.assert_allclose(ans["tied"]["mean"], ans["independent"]["mean"], atol=0.03)
    width = {u: float(a.loc["TRUE", "upper"] - a.loc["TRUE", "lower"]) for u, a in ans.items()}
    assert width["tied"] > 1.2 * width["independent"]
    assert "drawn as one row" in models["tied"].describe() and "drawn as one row" not in models["independent"].describe()


def test_the_model_file_keeps_the_ties(tmp_path):
    tab = _read(tmp_path, _many_states())
    other = nx.DiGraph([("a", "c")])
    other.add_node("b")
    avg = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH, GRAPH, other], ARCS,
                                              unseen="tied")
    path = tmp_path / "avg.bif"
    path.write_text("network m {}\n")
    avg.save(path)
    doc = json.loads(sidecar_path(path).read_text())
    assert doc["unseen"] == "tied" and any("tied" in f for f in doc["families"])
    back = load_posterior(path)
    for m, b in zip([avg.fixed, *avg.members], [back.fixed, *back.members], strict=True):
        assert set(m.tied_) == set(b.tied_)
        for v in m.tied_:
            np.testing.assert_array_equal(m.tied_[v], b.tied_[v])
    q = {"targets": ["c"], "do": {"a": "a5"}, "samples": 400, "seed": 2}
    pd.testing.assert_frame_equal(back.query(**q), avg.query(**q))
    assert "drawn as one row" in back.describe()
    # a one-DAG file round-trips its ties too
    one = tmp_path / "one.bif"
    one.write_text("network m {}\n")
    avg.fixed.save(one)
    single = load_posterior(one)
    np.testing.assert_array_equal(single.tied_["c"], avg.fixed.tied_["c"])
    pd.testing.assert_frame_equal(single.query(["c"], do={"a": "a5"}, samples=400, seed=2),
                                  avg.fixed.query(["c"], do={"a": "a5"}, samples=400, seed=2))


def test_a_table_with_holes_ties_the_rows_no_complete_case_shows(tmp_path):
    holes = _many_states(120).astype(object)
    holes.loc[holes.sample(frac=0.1, random_state=0).index, "c"] = None
    holes.loc[holes.sample(frac=0.05, random_state=1).index, "a"] = pd.NA
    tab = _read(tmp_path, holes, "holes.csv", allow_missing=True)
    avg = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], ARCS, unseen="tied")
    fixed = avg.fixed
    assert fixed.meta["method"] == "em"
    complete = tab.codes[(tab.codes >= 0).all(1)]
    seen = {(a, b) for a, b in complete[:, [tab.columns.index("a"), tab.columns.index("b")]]}
    mask = fixed.tied_["c"]
    rows = [(i, j) for i in range(len(tab.states["a"])) for j in range(len(tab.states["b"]))]
    assert all(mask[k] == (rows[k] not in seen) for k in range(len(rows)))
    tied_rows = fixed.alpha_post_["c"][mask]
    assert np.allclose(tied_rows, tied_rows[0]) and np.all(tied_rows > 0)
    assert fixed.query(["c"], do={"a": "a1"}, samples=300)["upper"].le(1).all()


def test_bad_ties_and_options_are_bnrl_errors(tmp_path):
    tab = _read(tmp_path, _many_states())
    with pytest.raises(ConfigError, match="unseen"):
        AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], ARCS, unseen="shared")
    net = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], ARCS,
                                              unseen="tied").fixed
    alpha = dict(net.alpha_post_)
    mask = net.tied_["c"].copy()
    bad = alpha["c"].copy()
    bad[np.flatnonzero(mask)[0]] *= 2  # tied rows that disagree
    with pytest.raises(ModelError, match="tied rows"):
        DirichletNetwork(net.structure_, {**alpha, "c": bad}, tied={"c": mask})
    with pytest.raises(ModelError, match="tied rows"):
        DirichletNetwork(net.structure_, alpha, tied={"c": mask[:-1]})
    path = tmp_path / "m.bif"
    path.write_text("network m {}\n")
    net.save(path)
    doc = json.loads(sidecar_path(path).read_text())
    doc["nodes"][[n["name"] for n in doc["nodes"]].index("c")]["tied"] = [0, 10_000]
    sidecar_path(path).write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="not a readable bnrl posterior file"):
        load_posterior(path)


def test_the_coverage_benchmark_runs_tied_beside_independent(tmp_path):
    root = Path(__file__).resolve().parents[1] / "benchmarks"
    out = tmp_path / "cov.csv"

    def bench(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, str(root / "bench_coverage.py"), *args, "--out", str(out)],
                              capture_output=True, text=True, timeout=300, cwd=root)

    proc = bench("--networks", "asia", "--sizes", "300", "--queries", "4", "--samples", "200", "--priors",
                 "bdeu,bdeu:tied", "--structure", "true")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert set(pd.read_csv(out)["prior"]) == {"bdeu", "bdeu:tied"}
    bad = bench("--priors", "bdeu:shared")
    assert bad.returncode != 0 and "--priors" in bad.stderr


def test_a_fixed_dag_fit_ties_in_memory_and_in_its_model_file(tmp_path):
    from bnrl.inference.posterior import posterior_query
    from bnrl.models.cpt import CPTPosterior
    from bnrl.whatif import save_model

    tab = _read(tmp_path, _many_states())
    frame = tab.state_frame()
    posts = {u: CPTPosterior(GRAPH, states=tab.states, unseen=u).fit(frame, show_progress=False) for u in UNSEEN_ROWS}
    tied = posts["tied"]
    assert tied.unseen_ == "tied" and set(tied.tied_) == {"c"}
    np.testing.assert_array_equal(tied.tied_["c"], posts["independent"].counts_["c"].sum(1) == 0)
    draws = tied.posterior_samples(200, seed=0)["c"].numpy()
    rows = np.flatnonzero(tied.tied_["c"])
    assert np.all(draws[:, rows] == draws[:, rows[:1]])
    width = {}
    for u, post in posts.items():
        ans = posterior_query(post, "c", do={"a": "a3"}, samples=3000, seed=1)
        width[u] = float(ans.loc["TRUE", "upper"] - ans.loc["TRUE", "lower"])
        path = save_model(post, tmp_path / f"{u}.bif")
        back = load_posterior(path)
        assert back.meta["unseen"] == u and set(back.tied_) == set(post.tied_)
        file_ans = back.query(["c"], do={"a": "a3"}, samples=3000, seed=1)
        file_width = float(file_ans.loc["TRUE", "upper"] - file_ans.loc["TRUE", "lower"])
        assert abs(file_width - width[u]) < 0.25 * width[u]  # torch's and numpy's draws of one posterior
        np.testing.assert_allclose(file_ans["point"], ans["point"], atol=1e-9)
    assert width["tied"] > 1.2 * width["independent"]
    small = pd.DataFrame({"a": ["x", "y", "x", "y"], "b": ["u", "u", "v", "u"], "c": ["TRUE", "FALSE", "TRUE", "TRUE"]})
    nuts = CPTPosterior(GRAPH).fit(small, method="nuts", num_samples=10, num_warmup=10, show_progress=False)
    assert nuts.unseen_ == "independent" and nuts.tied_ == {}  # NUTS draws the independent rows' model
    with pytest.raises(ConfigError, match="NUTS"):
        CPTPosterior(GRAPH, states=tab.states, unseen="tied").fit(frame, method="nuts", show_progress=False)
    with pytest.raises(ConfigError, match="unseen"):
        CPTPosterior(GRAPH, unseen="pooled")


def test_bnrl_fit_draws_unseen_rows_as_the_option_says(tmp_path, monkeypatch, capsys):
    from bnrl.cli import main
    from bnrl.graphs import write_graph
    from bnrl.models.dirichlet import FIT_UNSEEN

    def run(*args) -> tuple[int, str]:
        monkeypatch.setattr(sys, "argv", ["bnrl", *map(str, args)])
        with pytest.raises(SystemExit) as info:
            main()
        return info.value.code or 0, capsys.readouterr().err

    _many_states().to_csv(tmp_path / "t.csv", index=False)
    write_graph(GRAPH, tmp_path / "g.json")
    for unseen in (None, *UNSEEN_ROWS):
        out = tmp_path / f"{unseen}.bif"
        code, err = run("fit", tmp_path / "g.json", tmp_path / "t.csv", "--out", out,
                        *(() if unseen is None else ("--unseen", unseen)))
        assert code == 0, err
        doc = json.loads(sidecar_path(out).read_text())
        assert doc["unseen"] == (unseen or FIT_UNSEEN)
        node = next(n for n in doc["nodes"] if n["name"] == "c")
        assert ("tied" in node) == (doc["unseen"] == "tied")
    code, err = run("fit", tmp_path / "g.json", tmp_path / "t.csv", "--out", tmp_path / "x.bif", "--unseen", "pooled")
    assert code == 2 and "--unseen" in err and not (tmp_path / "x.bif").exists()
    pd.DataFrame({"a": [0.1, 0.5, 0.9, 1.3], "c": [1.0, 0.2, 0.4, 2.0], "b": [0.3, 0.1, 0.2, 0.5]}).to_csv(
        tmp_path / "cont.csv", index=False)
    code, err = run("fit", tmp_path / "g.json", tmp_path / "cont.csv", "--out", tmp_path / "c.json", "--unseen", "tied")
    assert code == 2 and "unseen" in err
