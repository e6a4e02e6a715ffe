"""Linear-Gaussian networks: the NIG closed form against NUTS, exact queries against pgmpy and Monte Carlo,
model files, and every bad input."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pandas as pd
import pyro
import pytest
import torch
from pgmpy.factors.continuous import LinearGaussianCPD
from pgmpy.models import LinearGaussianBayesianNetwork
from pyro.infer import MCMC, NUTS

from bnrl.data.synthetic import make_benchmark
from bnrl.errors import (
    ConfigError,
    CyclicGraphError,
    MissingValueError,
    ModelError,
    NodeMismatchError,
    NonNumericColumnError,
    QueryError,
)
from bnrl.inference.gaussian import LinearGaussianParams, answer, joint_gaussian
from bnrl.models.lgbn import LinearGaussianPosterior, lgbn_model


@pytest.fixture(scope="module")
def chain():
    """a -> b -> c, a -> c with intercepts and unequal noise, 60 rows."""
    rng = np.random.default_rng(1)
    n = 60
    a = 0.5 + rng.normal(size=n)
    b = -1.0 + 1.5 * a + 0.7 * rng.normal(size=n)
    c = 2.0 - 0.8 * b + 0.4 * a + 1.3 * rng.normal(size=n)
    return nx.DiGraph([("a", "b"), ("b", "c"), ("a", "c")]), pd.DataFrame({"a": a, "b": b, "c": c})


@pytest.fixture(scope="module")
def pgmpy_model():
    model = LinearGaussianBayesianNetwork([("x1", "x2"), ("x2", "x3"), ("x1", "x3"), ("x2", "x4"), ("x3", "x4")])
    model.add_cpds(LinearGaussianCPD("x1", [1.0], 2.0), LinearGaussianCPD("x2", [-1.0, 0.5], 1.5, ["x1"]),
                   LinearGaussianCPD("x3", [0.5, -1.0, 0.3], 1.0, ["x2", "x1"]),
                   LinearGaussianCPD("x4", [0.0, 0.7, 1.2], 0.5, ["x2", "x3"]))
    return model


@pytest.fixture(scope="module")
def fitted():
    ds = make_benchmark(d=6, n=300, edge_prob=0.5, seed=3)
    return ds, LinearGaussianPosterior().fit(ds.dag, ds.data)


# --- closed form ----------------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:`torch.jit.trace` is deprecated:DeprecationWarning")
def test_closed_form_matches_nuts(one_thread):
    """NUTS over the Pyro model of the whole network (a -> c <- b) against exact draws of the closed form."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=60), rng.normal(size=60)
    a, b = a - a.mean(), b - b.mean()  # centred roots keep NUTS fast (a well-conditioned posterior)
    data = pd.DataFrame({"a": a, "b": b, "c": 0.5 + 0.4 * a - 0.8 * b + rng.normal(size=60)})
    post = LinearGaussianPosterior(weight_scale=3.0).fit(nx.DiGraph([("a", "c"), ("b", "c")]), data)
    pyro.set_rng_seed(0)
    mcmc = MCMC(NUTS(lgbn_model, full_mass=True, jit_compile=True, ignore_jit_warnings=True), num_samples=300,
                warmup_steps=150, disable_progbar=True)
    mcmc.run({v: torch.tensor(data[v].to_numpy()) for v in post.nodes_}, post.parents_, post.priors_)
    draws = mcmc.get_samples()
    exact = post.posterior_samples(20000, seed=0)
    rank = {v: k for k, v in enumerate(post.nodes_)}
    for v in post.nodes_:
        k = rank[v]
        w_exact = torch.stack([exact.intercept[:, k], *(exact.weights[:, rank[p], k] for p in post.parents_[v])],
                              dim=-1)
        for name, nuts, ref in ((f"{v}/w", draws[f"{v}/w"], w_exact),
                                (f"{v}/sigma2", draws[f"{v}/sigma2"], exact.noise_variance[:, k])):
            sd = ref.std(0)
            assert torch.all((nuts.mean(0) - ref.mean(0)).abs() < 0.25 * sd), name
            assert torch.all((nuts.std(0) / sd - 1).abs() < 0.3), name
        # the exact draws centre on the NIG's own posterior mean
        assert torch.allclose(w_exact.mean(0), post.posteriors_[v].mean_weights(), atol=0.05 * float(sd.max()))


def test_lgbn_model_prior_predictive_runs_in_topological_order(chain):
    dag, data = chain
    post = LinearGaussianPosterior().fit(dag, data)
    trace = pyro.poutine.trace(lgbn_model).get_trace(None, post.parents_, post.priors_, num_rows=7)
    assert {"a/w", "a/sigma2", "a/y", "b/y", "c/y"} <= set(trace.nodes)
    assert trace.nodes["c/y"]["value"].shape == (7,)


def test_fit_recovers_the_sem_and_samples_are_seeded(fitted):
    ds, post = fitted
    mean = post.posterior_mean_params()
    true = LinearGaussianParams.from_weights(ds.weights)
    assert mean.nodes == true.nodes
    assert torch.allclose(mean.weights, true.weights, atol=0.3)
    assert torch.allclose(mean.noise_variance, true.noise_variance, atol=0.35)
    a, b = post.posterior_samples(50, seed=4), post.posterior_samples(50, seed=4)
    assert torch.equal(a.weights, b.weights) and torch.equal(a.noise_variance, b.noise_variance)
    assert not torch.equal(a.weights, post.posterior_samples(50, seed=5).weights)
    assert a.weights.shape == (50, 6, 6) and a.intercept.shape == (50, 6)
    # no arc, no weight: every draw keeps the graph's zeros
    rank = {v: k for k, v in enumerate(post.nodes_)}
    for u in post.nodes_:
        for v in post.nodes_:
            if not post.graph_.has_edge(u, v):
                assert bool((a.weights[:, rank[u], rank[v]] == 0).all())


# --- queries against pgmpy and Monte Carlo ---------------------------------------------------------------------
def test_joint_gaussian_equals_pgmpy(pgmpy_model):
    params = LinearGaussianParams.from_pgmpy(pgmpy_model)
    mean, cov = joint_gaussian(params)
    ref_mean, ref_cov = pgmpy_model.to_joint_gaussian()
    order = [params.index(v) for v in nx.topological_sort(pgmpy_model)]
    assert np.allclose(mean[0, order].numpy(), ref_mean, atol=1e-7)
    assert np.allclose(cov[0][np.ix_(order, order)].numpy(), ref_cov, atol=1e-7)


@pytest.mark.parametrize("do, evidence", [({"x2": 1.5}, {}), ({}, {"x4": 2.0}), ({"x1": -1.0}, {"x4": 0.5}),
                                          ({"x3": 1.0}, {"x2": 0.0})])
def test_queries_match_pgmpy_simulation(pgmpy_model, do, evidence):
    params = LinearGaussianParams.from_pgmpy(pgmpy_model)
    target = next(v for v in ("x3", "x2", "x1") if v not in do and v not in evidence)
    sim = pgmpy_model.simulate(200_000, do=do or None, evidence=evidence or None, seed=0)
    x = sim[target].to_numpy(dtype=float)
    se = x.std() / np.sqrt(len(x))
    assert abs(float(answer(params, target, evidence, do)[0]) - x.mean()) < 5 * se
    t = float(np.median(x)) + 0.3
    p_mc = float((x > t).mean())
    assert abs(float(answer(params, target, evidence, do, threshold=t)[0]) - p_mc) < 5 * np.sqrt(p_mc / len(x))


def test_evidence_conditioning_matches_monte_carlo_regression(pgmpy_model):
    """Independent Monte Carlo: simulate the network by hand; E[x1 | x3, x4] is linear in (x3, x4), so the
    least-squares fit of x1 on them gives the conditional mean, and its residual variance the variance."""
    rng = np.random.default_rng(0)
    n = 400_000
    x1 = 1.0 + 2.0 * rng.normal(size=n)
    x2 = -1.0 + 0.5 * x1 + 1.5 * rng.normal(size=n)
    x3 = 0.5 - 1.0 * x2 + 0.3 * x1 + rng.normal(size=n)
    x4 = 0.7 * x2 + 1.2 * x3 + 0.5 * rng.normal(size=n)
    design = np.column_stack([np.ones(n), x3, x4])
    coef, *_ = np.linalg.lstsq(design, x1, rcond=None)
    resid_sd = (x1 - design @ coef).std()
    params = LinearGaussianParams.from_pgmpy(pgmpy_model)
    ev = {"x3": 0.4, "x4": -1.0}
    mc_mean = coef @ [1.0, 0.4, -1.0]
    assert abs(float(answer(params, "x1", ev)[0]) - mc_mean) < 0.02
    p = float(answer(params, "x1", ev, threshold=mc_mean + resid_sd)[0])
    assert abs(p - 0.158655) < 0.005  # P(Z > 1)


def test_do_cuts_incoming_arcs_only(pgmpy_model):
    params = LinearGaussianParams.from_pgmpy(pgmpy_model)
    # x1 is upstream of x2: do(x2) leaves it alone; x4 = 0.7 x2 + 1.2 x3 with x3 = 0.5 - x2 + 0.3 x1
    assert float(answer(params, "x1", do={"x2": 5.0})[0]) == pytest.approx(1.0)
    assert float(answer(params, "x4", do={"x2": 2.0})[0]) == pytest.approx(0.7 * 2 + 1.2 * (0.5 - 2 + 0.3))
    # observing x2 instead tells about x1 (it is its parent)
    assert float(answer(params, "x1", evidence={"x2": 5.0})[0]) != pytest.approx(1.0)


def test_point_is_the_posterior_mean_network_and_pgmpy_agrees(fitted):
    ds, post = fitted
    model = post.to_pgmpy()
    assert isinstance(model, LinearGaussianBayesianNetwork) and model.check_model()
    mean, cov = joint_gaussian(LinearGaussianParams.from_pgmpy(model))
    ref_mean, ref_cov = joint_gaussian(post.posterior_mean_params())
    assert torch.allclose(mean, ref_mean) and torch.allclose(cov, ref_cov)
    q = dict(target="X3", evidence={"X5": 0.5}, do={"X1": -1.0})
    ans = post.query(**q, samples=400)
    assert set(ans) == {"point", "mean", "sd", "lower", "upper"}
    assert ans["point"] == pytest.approx(float(answer(LinearGaussianParams.from_pgmpy(model), **q)[0]))
    assert ans["lower"] < ans["mean"] < ans["upper"] and ans["sd"] > 0
    prob = post.query(**q, threshold=0.0, samples=400)
    assert 0 <= prob["lower"] <= prob["point"] <= prob["upper"] <= 1


def test_answer_draws_match_an_explicit_loop_over_draws(fitted):
    _, post = fitted
    batch = post.answer_draws("X0", evidence={"X4": 1.0}, do={"X2": 0.5}, samples=5, seed=2)
    draws = post.posterior_samples(5, seed=2)
    for s in range(5):
        one = LinearGaussianParams(draws.nodes, draws.intercept[s:s + 1], draws.weights[s:s + 1],
                                   draws.noise_variance[s:s + 1])
        assert float(answer(one, "X0", {"X4": 1.0}, {"X2": 0.5})[0]) == pytest.approx(float(batch[s]))


def test_interval_narrows_with_rows():
    widths = []
    for n in (100, 3000):
        ds = make_benchmark(d=4, n=n, edge_prob=0.6, seed=0)
        ans = LinearGaussianPosterior().fit(ds.dag, ds.data).query("X2", do={"X0": 1.0}, samples=300)
        widths.append(ans["upper"] - ans["lower"])
    assert widths[1] < widths[0] / 3


# --- model files -----------------------------------------------------------------------------------------------
def test_save_load_round_trip(fitted, tmp_path):
    _, post = fitted
    path = post.save(tmp_path / "model.json")
    back = LinearGaussianPosterior.load(path)
    assert back.to_dict() == post.to_dict()
    assert list(back.graph_.edges) == list(post.graph_.edges) and back.nodes_ == post.nodes_
    assert back.prior_options() == post.prior_options() and back.n_rows_ == post.n_rows_
    q = dict(target="X0", evidence={"X3": 1.0}, do={"X1": 0.0}, samples=200, seed=7)
    assert back.query(**q) == post.query(**q)
    content = json.loads(path.read_text())
    assert content["format"] == "bnrl.linear_gaussian" and len(content["cpds"]) == 6


def test_round_trip_keeps_integer_node_names(tmp_path):
    rng = np.random.default_rng(0)
    a = rng.normal(size=50)
    df = pd.DataFrame({0: a, 1: a + rng.normal(size=50)})
    post = LinearGaussianPosterior().fit(nx.DiGraph([(0, 1)]), df)
    back = LinearGaussianPosterior.load(post.save(tmp_path / "m.json"))
    assert back.nodes_ == [0, 1] and back.query(1, do={0: 1.0}) == post.query(1, do={0: 1.0})


def _edit(content: dict, how: str) -> object:
    content = json.loads(json.dumps(content))
    if how == "format":
        content["format"] = "bnrl.cpt"
    elif how == "version":
        content["version"] = 99
    elif how == "missing":
        del content["cpds"][0]["posterior"]
    elif how == "edited_weight":
        content["cpds"][-1]["intercept"] += 1.0
    elif how == "shape":
        content["cpds"][-1]["posterior"]["mean"] = [0.0]
    elif how == "cycle":
        content["edges"].append([content["nodes"][-1], content["nodes"][0]])
    elif how == "negative_b":
        content["cpds"][0]["posterior"]["b"] = -1.0
    elif how == "prior":
        content["prior"]["weight_scale"] = 0.0
    elif how == "list":
        content = [1, 2]
    return content


@pytest.mark.parametrize("how", ["format", "version", "missing", "edited_weight", "shape", "cycle", "negative_b",
                                 "prior", "list"])
def test_bad_model_files_name_the_file(fitted, tmp_path, how):
    _, post = fitted
    path = tmp_path / f"{how}.json"
    path.write_text(json.dumps(_edit(post.to_dict(), how)))
    with pytest.raises(ModelError, match=f"{how}.json") as err:
        LinearGaussianPosterior.load(path)
    assert "save" in str(err.value) or "refit" in str(err.value)


def test_unparsable_and_missing_model_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ModelError, match="bad.json.*not JSON"):
        LinearGaussianPosterior.load(bad)
    with pytest.raises(ModelError, match="cannot be read"):
        LinearGaussianPosterior.load(tmp_path / "absent.json")


# --- bad input ---------------------------------------------------------------------------------------------------
def test_bad_fit_inputs(chain):
    dag, data = chain
    post = LinearGaussianPosterior()
    with pytest.raises(CyclicGraphError):
        post.fit(nx.DiGraph([("a", "b"), ("b", "c"), ("c", "a")]), data)
    with pytest.raises(NodeMismatchError, match=r"missing columns \['c'\]"):
        post.fit(dag, data[["a", "b"]])
    with pytest.raises(NodeMismatchError, match=r"extra columns \['z'\]"):
        post.fit(dag, data.assign(z=1.0))
    with pytest.raises(NonNumericColumnError, match="'b'.*CPTPosterior"):
        post.fit(dag, data.assign(b=np.where(data.b > 0, "high", "low")))
    with pytest.raises(NonNumericColumnError, match="'b' is discrete"):
        post.fit(dag, data.assign(b=pd.Categorical(data.b.round())))
    with pytest.raises(NonNumericColumnError, match="'a' is discrete"):
        post.fit(dag, data.assign(a=data.a > 0))
    for bad in (np.nan, np.inf):
        broken = data.copy()
        broken.loc[3, "c"] = bad
        with pytest.raises(MissingValueError):
            post.fit(dag, broken)
    with pytest.raises(ModelError, match="not fitted"):
        post.query("a")


@pytest.mark.parametrize("field, value", [("weight_scale", 0.0), ("noise_shape", -1.0), ("noise_rate", np.inf),
                                          ("weight_mean", np.nan), ("weight_scale", "big")])
def test_bad_prior_options(field, value):
    with pytest.raises(ConfigError, match=field):
        LinearGaussianPosterior(**{field: value})


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(target="nope"), QueryError, "unknown target"),
    (dict(target="X0", evidence={"nope": 1.0}), QueryError, "unknown evidence"),
    (dict(target="X0", do={"nope": 1.0}), QueryError, "unknown do"),
    (dict(target="X0", evidence={"X1": 1.0}, do={"X1": 1.0}), QueryError, "both observed"),
    (dict(target="X0", evidence={"X0": 1.0}), QueryError, "target 'X0' is itself"),
    (dict(target="X0", do={"X1": "high"}), QueryError, "must be a number"),
    (dict(target="X0", evidence={"X1": np.nan}), QueryError, "finite"),
    (dict(target="X0", threshold=np.inf), QueryError, "finite"),
    (dict(target="X0", samples=0), ConfigError, "samples"),
    (dict(target="X0", samples=2.5), ConfigError, "samples"),
    (dict(target="X0", level=1.0), ConfigError, "level"),
    (dict(target="X0", level=0.0), ConfigError, "level"),
])
def test_bad_queries(fitted, kwargs, error, match):
    _, post = fitted
    with pytest.raises(error, match=match):
        post.query(**kwargs)


def test_numeric_strings_are_accepted_as_values(fitted):
    _, post = fitted
    assert post.query("X0", do={"X1": "1.5"}, samples=50) == post.query("X0", do={"X1": 1.5}, samples=50)


# --- calibration experiment, plots and the benchmark ------------------------------------------------------------
def test_random_queries_are_well_formed():
    from bnrl.experiments.whatif import random_query

    ds = make_benchmark(d=5, n=10, edge_prob=0.5, seed=2)
    truth = LinearGaussianParams.from_weights(ds.weights)
    rng = np.random.default_rng(0)
    for k in range(40):
        q = random_query(truth, rng, kind="prob" if k % 2 else "mean")
        assert q["target"] not in q["evidence"] and q["target"] not in q["do"]
        assert not set(q["evidence"]) & set(q["do"]) and (q["evidence"] or q["do"])
        if k % 2:
            assert 0.04 < float(answer(truth, **q)[0]) < 0.96
        else:
            assert q["threshold"] is None


def test_whatif_cell_and_summary():
    from bnrl.experiments.whatif import summarize_cells, whatif_cell

    base = dict(seed=0, d=4, edge_prob=0.5, method="obs", queries=6, draws=100, boot=20, bags=2, level=0.9)
    rows = [{**base, "n": 200, "dag": dag, **whatif_cell({**base, "n": 200, "dag": dag})} for dag in ("true", "learnt")]
    assert rows[0]["shd"] == 0 and rows[0]["mean_queries"] == 3 and rows[0]["prob_queries"] == 3
    assert 0 <= rows[0]["mean_covered_bayes"] <= 3
    summary = summarize_cells(pd.DataFrame(rows))
    assert list(summary["kind"]) == ["mean", "prob", "all"] * 2
    one = summary.iloc[0]
    assert one["coverage_bayes"] == rows[0]["mean_covered_bayes"] / 3
    assert one["width_ratio"] == pytest.approx(rows[0]["mean_width_bayes"] / rows[0]["mean_width_boot"])
    assert summary.loc[2, "queries"] == 6
    assert rows[0]["mean_bagged_queries"] == 0 and rows[1]["mean_bagged_queries"] == 3
    assert np.isnan(summary.loc[0, "coverage_bagged"]) and 0 <= summary.loc[3, "coverage_bagged"] <= 1
    assert summary.loc[3, "width_bagged"] == pytest.approx(rows[1]["mean_width_bagged"] / 3)


def test_bootstrap_peer_spreads_like_the_posterior(fitted):
    from bnrl.experiments.whatif import bootstrap_params

    ds, post = fitted
    boot = bootstrap_params(post, ds.data, n_boot=300, seed=0)
    assert boot.n_draws == 300 and boot.nodes == post.nodes_
    bayes = post.posterior_samples(300, seed=0)
    ratio = boot.weights.std(0)[bayes.weights.std(0) > 0] / bayes.weights.std(0)[bayes.weights.std(0) > 0]
    assert 0.7 < float(ratio.median()) < 1.4


def test_interval_width_by_rows_and_plots():
    import matplotlib.pyplot as plt

    from bnrl.experiments.whatif import interval_width_by_rows
    from bnrl.plots import plot_answer_draws, plot_interval_by_rows

    frame = interval_width_by_rows([50, 400, 3000], samples=200)
    assert list(frame.columns) == ["n", "edges", "point", "lower", "upper", "width", "truth"]
    assert frame["width"].is_monotonic_decreasing and frame.attrs["do"]
    ax = plot_interval_by_rows(frame)
    assert ax.get_xscale() == "log" and len(ax.lines) == 2
    ds, _ = make_benchmark(d=4, n=200, seed=0), None
    post = LinearGaussianPosterior().fit(ds.dag, ds.data)
    draws = post.answer_draws("X1", do={"X0": 1.0}, samples=100)
    ax = plot_answer_draws(draws, post.query("X1", do={"X0": 1.0}, samples=100), truth=0.0)
    assert len(ax.patches) == 40 and len(ax.lines) == 4
    plt.close("all")


def test_bench_continuous_whatif_quick(root, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "whatif"
    run = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_continuous_whatif.py"), "--quick",
                          "--jobs", "1", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    summary = pd.read_csv(out / "continuous_whatif.csv")
    assert set(summary["dag"]) == {"true", "learnt"} and set(summary["n"]) == {50, 200}
    assert {"coverage_bayes", "coverage_bootstrap", "coverage_bagged", "width_ratio", "err_ratio"} <= set(summary.columns)
    assert summary["coverage_bayes"].between(0, 1).all()


def test_summary_matches_the_draws(fitted):
    ds, post = fitted
    table = post.summary(level=0.8)
    assert len(table) == sum(2 + len(post.parents_[v]) for v in post.nodes_)
    draws = post.posterior_samples(20000, seed=1)
    rank = {v: k for k, v in enumerate(post.nodes_)}
    for row in table.itertuples():
        k = rank[row.node]
        x = (draws.intercept[:, k] if row.term == "intercept" else draws.noise_variance[:, k]
             if row.term == "noise_variance" else draws.weights[:, rank[row.term], k]).numpy()
        assert row.mean == pytest.approx(x.mean(), abs=0.03 * row.sd + 1e-9)
        assert row.sd == pytest.approx(x.std(), rel=0.05)
        assert row.lower == pytest.approx(np.quantile(x, 0.1), abs=0.05 * row.sd)
        assert row.upper == pytest.approx(np.quantile(x, 0.9), abs=0.05 * row.sd)
    with pytest.raises(ConfigError, match="level"):
        post.summary(level=2)
