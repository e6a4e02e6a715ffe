"""The two-component Dirichlet-mixture CPT prior (``prior="mixture"``,
bnrl.models.dirichlet.mixture_concentrations): each row of a family takes BDeu's ESS / (q r) per cell or
Perks' 1 / r, whichever its counts favour under the family's maximum-likelihood mixing weight. Near-deterministic
families get BDeu rows, diffuse ones Perks rows, a family of both assigns row by row, a root gets BDeu, the
weight is the marginal likelihood's optimum, bad input is a bnrl error, and a model fitted under it from a
pandas-written CSV keeps its prior through the model file. Small tables keep it fast."""

import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.data.discrete import encode_discrete
from bnrl.errors import ConfigError, DataError
from bnrl.models.cpt import CPTPosterior
from bnrl.models.dirichlet import (
    CPT_PRIORS,
    ESS_PRIORS,
    mixture_concentrations,
    prior_concentrations,
    row_log_marginal,
)
from bnrl.models.posterior_file import AveragedDirichletNetwork, load_posterior, sidecar_path
from bnrl.whatif import save_model

RNG = np.random.default_rng(7)


def _sure(q: int, r: int, low: int = 20, high: int = 60) -> np.ndarray:
    """``q`` rows, each with all its ``low``-``high`` counts in one state (near-deterministic)."""
    counts = np.zeros((q, r))
    counts[np.arange(q), np.arange(q) % r] = RNG.integers(low, high, size=q)
    return counts


def _diffuse(q: int, r: int, m: int = 12) -> np.ndarray:
    """``q`` rows of ``m`` draws each from the uniform row (diffuse)."""
    return RNG.multinomial(m, np.full(r, 1.0 / r), size=q).astype(float)


def _bdeu_rows(counts: np.ndarray, alpha: np.ndarray, ess: float = 1.0) -> np.ndarray:
    """Which rows of ``alpha`` are BDeu's ESS / (q r) (the others must be Perks' 1 / r)."""
    bdeu, perks = prior_concentrations(counts, "bdeu", ess), prior_concentrations(counts, "perks")
    is_bdeu = np.isclose(alpha, bdeu).all(axis=1)
    assert np.all(is_bdeu | np.isclose(alpha, perks).all(axis=1))  # every row is one component or the other
    return is_bdeu


def test_near_deterministic_families_get_bdeu_rows_and_diffuse_ones_perks_rows():
    for r in (2, 3, 5):
        sure = _sure(12, r)
        alpha, pi, sparse = mixture_concentrations(sure)
        assert sparse.all() and pi > 0.99
        np.testing.assert_allclose(alpha, prior_concentrations(sure, "bdeu"))
        diffuse = _diffuse(12, r)
        alpha, pi, sparse = mixture_concentrations(diffuse)
        assert not sparse.any() and pi < 0.01
        np.testing.assert_allclose(alpha, prior_concentrations(diffuse, "perks"))
        np.testing.assert_allclose(prior_concentrations(diffuse, "mixture"), alpha)


def test_a_mixed_family_assigns_row_by_row():
    sure, diffuse = _sure(10, 2, 200, 400), _diffuse(10, 2, 40)
    unseen = np.array([[0.0, 0.0], [1.0, 0.0]])  # rows with 0 or 1 counts say nothing about the component
    counts = np.vstack([sure, diffuse, unseen])
    alpha, pi, sparse = mixture_concentrations(counts, 1.0)
    assert 0.2 < pi < 0.8
    assert sparse[:10].all() and not sparse[10:20].any()
    assert np.all(sparse[20:] == (pi >= 0.5))  # they take the component the family's weight favours
    np.testing.assert_array_equal(_bdeu_rows(counts, alpha), sparse)
    assert alpha.shape == counts.shape and np.all(np.isfinite(alpha)) and np.all(alpha > 0)
    # the same rows in another order get the same priors, row for row
    order = RNG.permutation(len(counts))
    np.testing.assert_allclose(mixture_concentrations(counts[order])[0], alpha[order])


def test_the_weight_maximises_the_rows_mixture_likelihood():
    counts = np.vstack([_sure(15, 3, 2, 30), _diffuse(9, 3, 8), np.zeros((4, 3))])
    ess = 2.0
    _, pi, sparse = mixture_concentrations(counts, ess)
    q = len(counts)
    rows = counts[counts.sum(1) >= 2]
    base = np.full(3, 1 / 3)
    l1 = np.array([row_log_marginal(x[None], ess / q, base)[0] for x in rows])  # each row alone
    l2 = np.array([row_log_marginal(x[None], 1.0, base)[0] for x in rows])

    def loglik(p):
        return np.logaddexp(np.log(p) + l1, np.log1p(-p) + l2).sum()

    grid = np.linspace(1e-4, 1 - 1e-4, 2001)
    assert loglik(pi) >= max(loglik(p) for p in grid) - 1e-6
    # the hard assignment: a row takes the component of the larger posterior responsibility
    resp = 1 / (1 + np.exp(np.log1p(-pi) + l2 - np.log(pi) - l1))
    np.testing.assert_array_equal(sparse[counts.sum(1) >= 2], resp >= 0.5)


def test_no_informative_row_and_roots_get_bdeu():
    # no row with 2 or more counts: the weight stays 0.5 and every row takes BDeu (the tie's side)
    counts = np.array([[1.0, 0, 0], [0, 0, 1], [0, 0, 0]])
    alpha, pi, sparse = mixture_concentrations(counts, 3.0)
    assert pi == 0.5 and sparse.all()
    np.testing.assert_allclose(alpha, prior_concentrations(counts, "bdeu", 3.0))
    # a root (one row) has no rows to compare: BDeu's ESS / r, whatever its counts look like
    for root in (np.array([[3.0, 4.0]]), np.array([[40.0, 0.0]])):
        np.testing.assert_allclose(prior_concentrations(root, "mixture", 2.0), [[1.0, 1.0]])


def test_the_prior_is_named_and_reads_the_ess():
    assert "mixture" in CPT_PRIORS and "mixture" in ESS_PRIORS
    counts = _sure(6, 2)
    np.testing.assert_allclose(prior_concentrations(counts, "mixture", 3.0), prior_concentrations(counts, "bdeu", 3.0))


def test_bad_input_is_a_bnrl_error():
    with pytest.raises(DataError, match="counts"):
        prior_concentrations(np.array([[1.0, -2.0], [0.0, 1.0]]), "mixture")
    with pytest.raises(DataError, match="counts"):
        mixture_concentrations(np.array([1.0, 2.0]))
    with pytest.raises(DataError, match="counts"):
        mixture_concentrations(np.array([[1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(ConfigError, match="equivalent_sample_size"):
        prior_concentrations(np.ones((2, 2)), "mixture", equivalent_sample_size=0)
    with pytest.raises(ConfigError, match="equivalent_sample_size"):
        CPTPosterior(nx.DiGraph([("a", "c")]), prior="mixture", equivalent_sample_size=-1)
    with pytest.raises(ConfigError, match="concentration"):
        CPTPosterior(nx.DiGraph([("a", "c")]), prior="mixture", concentration=2.0)


def _table(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """a -> c <- b: c a copy of a when b is TRUE (near-deterministic rows), uniform when b is FALSE (diffuse)."""
    rng = np.random.default_rng(seed)
    a = rng.choice(["p", "q", "r"], size=n)
    b = rng.choice(["TRUE", "FALSE"], size=n)
    c = np.where(b == "TRUE", a, rng.choice(["p", "q", "r"], size=n))
    return pd.DataFrame({"a": a, "b": b, "c": c})


GRAPH = nx.DiGraph([("a", "c"), ("b", "c")])


def test_a_model_fitted_from_a_pandas_csv_keeps_its_prior(tmp_path):
    csv = tmp_path / "t.csv"
    _table().to_csv(csv, index=False)
    tab = encode_discrete(pd.read_csv(csv, dtype=str, keep_default_na=False))
    post = CPTPosterior(GRAPH, states=tab.states, prior="mixture").fit(tab.state_frame(), show_progress=False)
    counts, alpha = post.counts_["c"], post.alpha_["c"]
    np.testing.assert_allclose(alpha, prior_concentrations(counts, "mixture"))
    sparse = mixture_concentrations(counts)[2]
    true_rows = [j for j, (_, bv) in enumerate((x, y) for x in tab.states["a"] for y in tab.states["b"])
                 if bv == "TRUE"]
    assert sparse[true_rows].all() and not np.delete(sparse, true_rows).any()  # copied rows BDeu, diffuse Perks
    path = save_model(post, tmp_path / "m.bif")
    assert json.loads(sidecar_path(path).read_text())["prior"] == "mixture"
    back = load_posterior(path)
    for v in ("a", "b", "c"):
        np.testing.assert_allclose(back.alpha_post_[v], post.alpha_post_[v])
    assert "mixture" in back.describe()


def test_em_on_a_csv_with_holes_builds_the_prior_from_the_available_cases(tmp_path):
    holes = _table(300).astype(object)
    holes.loc[holes.sample(frac=0.1, random_state=0).index, "c"] = None
    holes.loc[holes.sample(frac=0.05, random_state=1).index, "a"] = pd.NA
    csv = tmp_path / "holes.csv"
    holes.to_csv(csv, index=False)  # None and NA are written as empty cells
    tab = encode_discrete(pd.read_csv(csv, dtype=str), allow_missing=True)
    post = CPTPosterior(GRAPH, states=tab.states, prior="mixture").fit(tab.state_frame(), method="em",
                                                                     show_progress=False)
    assert post.method_ == "em" and post.n_missing_ > 0
    for v in ("a", "b", "c"):
        np.testing.assert_allclose(post.alpha_[v], prior_concentrations(post.counts_[v], "mixture"))
        extra = post.alpha_post_[v] - post.alpha_[v]  # EM's expected counts: one per row in every column
        assert np.all(extra >= -1e-9) and np.allclose(extra.sum(), 300)
    sparse = mixture_concentrations(post.counts_["c"])[2]
    assert sparse.any() and not sparse.all()  # still BDeu on the copied rows, Perks on the diffuse ones
    arcs = pd.DataFrame(columns=["source", "target", "strength", "direction"])
    avg = AveragedDirichletNetwork.from_table(tab.codes, tab.columns, tab.states, GRAPH, [GRAPH], arcs,
                                              prior="mixture")
    path = tmp_path / "avg.bif"
    path.write_text("network m {}\n")
    avg.save(path)
    assert json.loads(sidecar_path(path).read_text())["prior"] == "mixture"
    assert "mixture" in load_posterior(path).describe()


def test_the_coverage_benchmark_runs_the_mixture_beside_bdeu(tmp_path):
    root = Path(__file__).resolve().parents[1] / "benchmarks"
    out = tmp_path / "cov.csv"
    proc = subprocess.run([sys.executable, str(root / "bench_coverage.py"), "--networks", "asia", "--sizes", "300",
                           "--queries", "4", "--samples", "200", "--priors", "bdeu,mixture", "--structure", "true",
                           "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=root)
    assert proc.returncode == 0, proc.stderr[-2000:]
    frame = pd.read_csv(out)
    assert set(frame["prior"]) == {"bdeu", "mixture"}
    assert frame["coverage"].dropna().between(0, 1).all() and (frame["width"].dropna() >= 0).all()
