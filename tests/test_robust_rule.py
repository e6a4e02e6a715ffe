"""The rank learner's parent rule: each arc's t-test on the resample's rows (Bonferroni over the candidate arcs),
the resamples' stable arcs, and the fixed effect floor kept by name."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bnrl.data.realistic import make_realistic
from bnrl.errors import ConfigError, DataError
from bnrl.structure.auto import auto_learn
from bnrl.structure.robust import W_THRESHOLD, robust_learn, sparse_parents


def _weak_parent_table(n: int, seed: int = 0) -> pd.DataFrame:
    """``A -> Y <- B``: A strong, B weak (standardised coefficient about 0.13, under the 0.3 floor)."""
    rng = np.random.default_rng(seed)
    a, b = rng.laplace(size=n), rng.laplace(size=n)
    return pd.DataFrame({"A": a, "B": b, "Y": a + 0.15 * b + 0.6 * rng.laplace(size=n)})


def _adjacent(graph, u, v) -> bool:
    return graph.has_edge(u, v) or graph.has_edge(v, u)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_test_keeps_a_weak_real_parent_at_large_n_and_drops_it_at_small_n(seed, tmp_path):
    path = tmp_path / "weak.csv"
    _weak_parent_table(4000, seed).to_csv(path, index=False)  # a user's table, as pandas writes it
    large = robust_learn(pd.read_csv(path), seed=0)
    assert _adjacent(large.graph, "A", "Y") and _adjacent(large.graph, "B", "Y")
    assert not _adjacent(large.graph, "A", "B")
    assert large.params["alpha"] == 0.01 and large.params["rows_per_resample"] == 1000  # min(n // 2, max_rows)
    small = robust_learn(_weak_parent_table(80, seed), seed=0)
    assert _adjacent(small.graph, "A", "Y") and not _adjacent(small.graph, "B", "Y")
    assert small.params["rows_per_resample"] == 40
    floor = robust_learn(pd.read_csv(path), seed=0, w_threshold=W_THRESHOLD)  # the previous rule, by name
    assert not _adjacent(floor.graph, "B", "Y") and floor.params["alpha"] is None
    assert "effect floor" in floor.params["parent_rule"] and "t-tests" in large.params["parent_rule"]
    nonzero = floor.weights.to_numpy()[floor.weights.to_numpy() != 0]
    assert (np.abs(nonzero) > W_THRESHOLD).all()


def test_sparse_parents_test_level_follows_the_rows():
    rng = np.random.default_rng(0)
    x0 = rng.laplace(size=3000)
    x = np.column_stack([x0, 0.1 * x0 + rng.laplace(size=3000)])  # standardised coefficient about 0.1
    assert sparse_parents(x, [0, 1])[0, 1] != 0  # t about 5.5 at 3000 rows
    assert sparse_parents(x[:100], [0, 1])[0, 1] == 0  # t about 1 at 100 rows
    assert sparse_parents(x, [0, 1], w_threshold=W_THRESHOLD)[0, 1] == 0  # under the floor at any m


def test_pure_noise_gives_almost_no_arcs(tmp_path):
    rng = np.random.default_rng(1)
    noise = pd.DataFrame(rng.standard_t(3, size=(2000, 8)), columns=[f"V{i}" for i in range(8)])
    path = tmp_path / "noise.csv"
    noise.to_csv(path, index=False)
    frame = pd.read_csv(path)
    for seed in (0, 1):
        assert robust_learn(frame, seed=seed).graph.number_of_edges() <= 1
    res = auto_learn(frame, seed=0)
    assert res.graph.number_of_edges() <= 1


def test_auto_names_the_parent_rule():
    res = auto_learn(make_realistic(d=6, n=600, seed=3).data, seed=0)  # RESET fails: the rank learner
    assert res.params["branch"] == "robust"
    assert "parents by partial-regression t-tests at 0.01 family-wise" in res.params["choice"]
    assert "Scutari & Nagarajan" in res.params["choice"]


def test_bad_parent_rule_arguments(tmp_path):
    frame = _weak_parent_table(200)
    with pytest.raises(ConfigError, match="one parent rule"):
        robust_learn(frame, w_threshold=0.3, alpha=0.01)
    for bad in (0, 1, 1.5, -0.1, "often"):
        with pytest.raises(ConfigError, match="alpha"):
            robust_learn(frame, alpha=bad)
    with pytest.raises(ConfigError, match="w_threshold"):
        robust_learn(frame, w_threshold=-1)
    with pytest.raises(DataError, match="w_threshold=0.3"):  # too few rows for the test's degrees of freedom
        robust_learn(frame.iloc[:8], seed=0)
    assert robust_learn(frame.iloc[:8], seed=0, w_threshold=0.3).graph.number_of_nodes() == 3
    holed = frame.astype(object)
    holed.iloc[3, 1] = None
    holed.to_csv(tmp_path / "holed.csv", index=False)  # an empty cell, as pandas writes None
    with pytest.raises(DataError, match="NaN"):
        robust_learn(pd.read_csv(tmp_path / "holed.csv"))
