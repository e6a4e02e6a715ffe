"""The CPT parameter priors (bnrl.models.dirichlet.prior_concentrations): BDeu, BDs, K2, Jeffreys, Perks
and the hierarchical (empirical-Bayes) prior whose rows share the child's pooled distribution. Its posterior mean pulls an unseen
row to that pooled distribution, it is BDeu exactly when s = ESS / q and the base is uniform, its s is the
marginal likelihood's optimum on a fine grid, bad input is a bnrl error, and a model fitted under it keeps its
prior through the model file and the command line. Small tables keep it fast."""

import json

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.cli import run_cli as bnrl
from bnrl.data.discrete import encode_discrete
from bnrl.errors import ConfigError, DataError
from bnrl.models.cpt import CPTPosterior
from bnrl.models.dirichlet import (
    CPT_PRIORS,
    dirichlet_marginals,
    hierarchical_concentrations,
    prior_concentrations,
    row_log_marginal,
)
from bnrl.models.posterior_file import AveragedDirichletNetwork, load_posterior, sidecar_path
from bnrl.whatif import save_model


def _table(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """a -> c <- b, a with 6 states (some parent configurations rare), c skewed toward 'x' in every row."""
    rng = np.random.default_rng(seed)
    a = rng.choice(list("pqrstu"), size=n, p=[0.5, 0.3, 0.12, 0.05, 0.02, 0.01])
    b = rng.choice(["0", "1"], size=n)
    lean = np.where(b == "1", 0.1, 0.0) + np.where(np.isin(a, ["p", "q"]), 0.05, 0.0)
    u = rng.random(n)
    c = np.where(u < 0.7 + lean, "x", np.where(u < 0.9 + lean / 2, "y", "z"))
    return pd.DataFrame({"a": a, "b": b, "c": c})


GRAPH = nx.DiGraph([("a", "c"), ("b", "c")])


def test_unseen_row_shrinks_to_the_pooled_distribution_not_uniform():
    counts = np.array([[30.0, 8.0, 2.0], [0.0, 0.0, 0.0], [12.0, 3.0, 1.0], [1.0, 0.0, 0.0]])
    alpha, s, base = hierarchical_concentrations(counts, equivalent_sample_size=1.0)
    pooled = (counts.sum(0) + 1 / 3) / (counts.sum() + 1)
    np.testing.assert_allclose(base, pooled)
    post = alpha + counts
    mean = post / post.sum(1, keepdims=True)
    np.testing.assert_allclose(mean[1], pooled)  # the unseen row: exactly the pooled distribution
    assert mean[1, 0] > 0.6 and abs(mean[1, 0] - 1 / 3) > 0.3  # far from uniform
    bdeu = prior_concentrations(counts, "bdeu") + counts
    np.testing.assert_allclose(bdeu[1] / bdeu[1].sum(), np.full(3, 1 / 3))  # BDeu: uniform
    assert s > 0 and np.allclose(alpha, s * base)


def test_fitted_posterior_of_a_rare_parent_configuration():
    post = CPTPosterior(GRAPH, prior="hierarchical").fit(_table(), method="conjugate", show_progress=False)
    counts, mean = post.counts_["c"], post.posterior_mean()["c"]
    pooled = counts.sum(0) / counts.sum()
    rare = int(np.argmin(counts.sum(1)))
    assert counts[rare].sum() <= 3
    bdeu = CPTPosterior(GRAPH, prior="bdeu").fit(_table(), method="conjugate", show_progress=False)
    # the rare row is nearer the pooled distribution under the hierarchical prior than under BDeu
    assert np.abs(mean[rare] - pooled).sum() < np.abs(bdeu.posterior_mean()["c"][rare] - pooled).sum()
    # a root has no rows to share: its prior is BDeu's
    np.testing.assert_allclose(post.alpha_["a"], bdeu.alpha_["a"])


def test_the_fixed_priors_per_cell_and_per_row():
    counts = np.array([[5.0, 0, 1, 0], [0, 0, 0, 0], [2, 2, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]])
    q, r = counts.shape
    np.testing.assert_array_equal(prior_concentrations(counts, "k2"), np.ones((q, r)))
    np.testing.assert_array_equal(prior_concentrations(counts, "jeffreys"), np.full((q, r), 0.5))
    np.testing.assert_allclose(prior_concentrations(counts, "perks").sum(axis=1), np.ones(q))  # each row's mass 1
    bdeu, bds = prior_concentrations(counts, "bdeu", 2.0), prior_concentrations(counts, "bds", 2.0)
    np.testing.assert_allclose(bdeu.sum(), 2.0)
    # BDs: the ESS over the 3 observed parent configurations, so each observed row carries ESS / 3
    np.testing.assert_allclose(bds[counts.sum(1) > 0].sum(), 2.0)
    np.testing.assert_allclose(bds / bdeu, q / 3)
    full = counts + 1.0  # every configuration observed: BDs is BDeu
    np.testing.assert_allclose(prior_concentrations(full, "bds", 2.0), prior_concentrations(full, "bdeu", 2.0))
    # no observed row at all (a family the table never shows): BDs is BDeu on one row, still positive
    assert np.all(prior_concentrations(np.zeros((3, 2)), "bds") == 0.5)
    for prior in CPT_PRIORS:
        a = prior_concentrations(counts, prior)
        assert a.shape == counts.shape and np.all(np.isfinite(a)) and np.all(a > 0)
    # the priors without an ESS ignore it
    np.testing.assert_array_equal(prior_concentrations(counts, "jeffreys", 7.0), prior_concentrations(counts, "jeffreys"))


def test_bdeu_eb_takes_each_familys_mass_from_its_rows():
    sure = np.array([[10.0, 0, 0], [0, 8, 0], [0, 0, 12], [6, 0, 0]])  # every row at a vertex
    alike = np.array([[3.0, 4, 3], [4, 3, 3], [3, 3, 4], [4, 4, 3]])  # rows that look uniform
    a_sure, a_alike = prior_concentrations(sure, "bdeu_eb"), prior_concentrations(alike, "bdeu_eb")
    for a in (a_sure, a_alike):
        assert np.all(a == a[0, 0]) and a[0, 0] > 0  # uniform rows, as BDeu's
    assert a_sure[0, 0] < prior_concentrations(sure, "perks")[0, 0] < a_alike[0, 0]
    s = a_alike[0, 0] * 3  # the mass of a row: the marginal likelihood's optimum over [1e-2, n]
    grid = np.exp(np.linspace(np.log(1e-2), np.log(alike.sum()), 400))
    assert row_log_marginal(alike, s, np.full(3, 1 / 3))[0] >= row_log_marginal(alike, grid, np.full(3, 1 / 3)).max() - 1e-9
    np.testing.assert_allclose(prior_concentrations(np.array([[3.0, 4.0]]), "bdeu_eb", 2.0), [[1.0, 1.0]])  # a root


def test_a_sparse_row_is_less_sure_under_perks_than_under_bdeu():
    counts = np.zeros((40, 5))
    counts[0] = [3, 0, 0, 0, 0]  # three rows, all in one state
    counts[1:, 0] = 20
    lo = {p: dirichlet_marginals(prior_concentrations(counts, p) + counts, 0.05, 0.95)[1][0, 0]
          for p in ("bdeu", "perks", "jeffreys", "k2")}
    assert lo["bdeu"] > 0.95  # BDeu: Beta(3.005, 0.02), near-certain after three rows
    assert lo["perks"] < lo["bdeu"] and lo["jeffreys"] < lo["perks"] and lo["k2"] < lo["jeffreys"]


@pytest.mark.parametrize("prior", ["bds", "k2", "jeffreys", "perks", "bdeu_eb"])
def test_an_averaged_model_file_records_its_prior(tmp_path, prior):
    tab = encode_discrete(_table(200))
    arcs = pd.DataFrame(columns=["source", "target", "strength", "direction"])
    avg = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH, nx.DiGraph(
        [("a", "c"), ("b", "a")])], arcs, prior=prior)
    post = CPTPosterior(GRAPH, states=tab.states, prior=prior).fit(tab.state_frame(), show_progress=False)
    for v in ("a", "b", "c"):  # the averaged file and CPTPosterior build the same prior
        np.testing.assert_allclose(avg.fixed.alpha_post_[v], post.alpha_post_[v])
    path = tmp_path / "m.bif"
    path.write_text("network m {}\n")
    avg.save(path)
    assert json.loads(sidecar_path(path).read_text())["prior"] == prior
    back = load_posterior(path)
    assert back.meta["prior"] == prior and {"bds": "BDs", "k2": "K2", "jeffreys": "Jeffreys", "perks": "Perks",
                                            "bdeu_eb": "marginal likelihood"}[prior] in back.describe()
    for m, b in zip(avg.members, back.members, strict=True):
        for v in ("a", "b", "c"):
            np.testing.assert_allclose(b.alpha_post_[v], m.alpha_post_[v])


def test_bdeu_is_the_special_case_s_ess_over_q_with_a_uniform_base():
    counts = np.random.default_rng(1).integers(0, 6, size=(8, 3)).astype(float)
    ess = 2.5
    alpha, s, _ = hierarchical_concentrations(counts, ess, s=ess / counts.shape[0], base=np.ones(3))
    np.testing.assert_allclose(alpha, prior_concentrations(counts, "bdeu", ess))
    assert s == pytest.approx(ess / 8)


def test_s_is_the_marginal_likelihood_optimum():
    rng = np.random.default_rng(2)
    for spread in (0.3, 3.0, 30.0):  # rows that differ a lot, some, little
        rows = rng.dirichlet(spread * np.array([0.6, 0.3, 0.1]), size=12)
        sizes = rng.integers(2, 40, size=12)
        counts = np.stack([rng.multinomial(int(m), p) for m, p in zip(sizes, rows, strict=True)]).astype(float)
        _, s, base = hierarchical_concentrations(counts)
        grid = np.exp(np.linspace(np.log(1e-2), np.log(counts.sum()), 20001))
        values = row_log_marginal(counts, grid, base)
        assert row_log_marginal(counts, s, base)[0] >= values.max() - 1e-6
        assert abs(np.log(s) - np.log(grid[np.argmax(values)])) < 1e-2 or s >= counts.sum() * (1 - 1e-6)
    # rows with fewer than two counts carry no information about s: it falls back to the number of states
    assert hierarchical_concentrations(np.array([[1.0, 0, 0], [0, 0, 1], [0, 0, 0]]))[1] == 3


def test_bad_input_is_a_bnrl_error():
    with pytest.raises(ConfigError, match="equivalent_sample_size"):
        prior_concentrations(np.ones((2, 2)), "hierarchical", equivalent_sample_size=-1)
    with pytest.raises(ConfigError, match="prior"):
        prior_concentrations(np.ones((2, 2)), "flat")
    with pytest.raises(DataError, match="counts"):
        hierarchical_concentrations(np.array([[1.0, -2.0]]))
    with pytest.raises(ConfigError, match="s="):
        hierarchical_concentrations(np.ones((2, 2)), s=0.0)
    with pytest.raises(ConfigError, match="equivalent_sample_size"):
        CPTPosterior(GRAPH, prior="hierarchical", equivalent_sample_size=0)
    with pytest.raises(ConfigError, match="concentration"):
        CPTPosterior(GRAPH, prior="hierarchical", concentration=2.0)
    with pytest.raises(ConfigError, match="uniform"):
        CPTPosterior(GRAPH, prior="jeffreys", concentration=2.0)
    with pytest.raises(ConfigError, match="prior"):
        AveragedDirichletNetwork.from_table(np.zeros((3, 1), int), ["a"], {"a": ["x"]}, nx.empty_graph(["a"],
                                            create_using=nx.DiGraph), [], pd.DataFrame(), prior="flat")


def test_em_and_the_averaged_file_use_the_same_prior():
    table = _table(300)
    holes = table.copy()
    holes.loc[holes.sample(frac=0.1, random_state=0).index, "c"] = None
    tab = encode_discrete(holes, allow_missing=True)
    post = CPTPosterior(GRAPH, states=tab.states, prior="hierarchical").fit(tab.state_frame(), method="em",
                                                                          show_progress=False)
    arcs = pd.DataFrame(columns=["source", "target", "strength", "direction"])
    avg = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], arcs,
                                              prior="hierarchical")
    for v in ("a", "b", "c"):
        np.testing.assert_allclose(avg.fixed.alpha_post_[v], post.alpha_post_[v], rtol=1e-6)


def test_model_file_round_trip_and_the_query_names_the_prior(tmp_path):
    csv = tmp_path / "t.csv"
    _table().to_csv(csv, index=False)
    tab = encode_discrete(pd.read_csv(csv, dtype=str, keep_default_na=False))
    post = CPTPosterior(GRAPH, states=tab.states, prior="hierarchical").fit(tab.state_frame(), show_progress=False)
    path = save_model(post, tmp_path / "m.bif")
    doc = json.loads(sidecar_path(path).read_text())
    assert doc["prior"] == "hierarchical"
    back = load_posterior(path)
    for v in ("a", "b", "c"):
        np.testing.assert_allclose(back.alpha_post_[v], post.alpha_post_[v])
    assert "hierarchical" in back.describe()
    code, out, err = bnrl("query", path, "--target", "c", "--evidence", "a=u")
    assert code == 0, err
    assert "hierarchical" in out


def test_the_prior_selection_rule_of_the_coverage_benchmark(tmp_path):
    """benchmarks/coverage_misses.py --select: the prior closest to 0.90 on average wins only by a margin of
    0.01 over BDeu, and a prior whose intervals are more than 1.5 times as wide is not eligible."""
    import subprocess
    import sys
    from pathlib import Path

    def run(cov: dict, width: dict) -> str:
        rows = [dict(network=net, n=n, prior=p, interval=iv, kind="all", coverage=cov[p][k], width=width[p])
                for k, (net, n, iv) in enumerate([("a", 500, "averaged"), ("b", 5000, "true")]) for p in cov]
        path = tmp_path / "dev.csv"
        pd.DataFrame(rows).to_csv(path, index=False)  # "true" is read back as a boolean by pandas
        root = Path(__file__).resolve().parents[1] / "benchmarks"
        proc = subprocess.run([sys.executable, str(root / "coverage_misses.py"), "--select", str(path)],
                              capture_output=True, text=True, timeout=60, cwd=root)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stdout.strip().splitlines()[-1]

    assert run({"bdeu": [0.80, 0.82], "perks": [0.89, 0.91]}, {"bdeu": 1.0, "perks": 1.2}) == "perks"
    assert run({"bdeu": [0.80, 0.82], "perks": [0.89, 0.91]}, {"bdeu": 1.0, "perks": 1.6}) == "bdeu"  # too wide
    assert run({"bdeu": [0.88, 0.91], "bds": [0.89, 0.905]}, {"bdeu": 1.0, "bds": 1.0}) == "bdeu"  # under the margin
