"""bnrl.scores.registry: make_score builds every named score, each class's declared capabilities match what
it does, and an unknown name is a ConfigError that lists the names."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bnrl.data.discrete import encode_discrete
from bnrl.errors import ConfigError, MissingValueError
from bnrl.scores.linear import bic_nonequal_variance
from bnrl.scores.registry import SCORE_NAMES, make_score, score_class


def _tables(tmp_path):
    """A continuous and a discrete table, each read back from a CSV written by pandas."""
    rng = np.random.default_rng(0)
    m = 200
    a = rng.laplace(size=m)
    b = np.sin(a) + 0.8 * a + 0.5 * rng.laplace(size=m)
    c = -0.6 * b + 0.5 * rng.laplace(size=m)
    pd.DataFrame({"a": a, "b": b, "c": c}).to_csv(tmp_path / "cont.csv", index=False)
    s = rng.integers(0, 3, size=m)
    t = (s + rng.integers(0, 2, size=m)) % 3
    u = np.where(rng.random(m) < 0.5, "TRUE", "FALSE")
    pd.DataFrame({"s": s, "t": t, "u": u}).to_csv(tmp_path / "disc.csv", index=False)
    return pd.read_csv(tmp_path / "cont.csv"), pd.read_csv(tmp_path / "disc.csv", keep_default_na=False)


@pytest.mark.parametrize("name", SCORE_NAMES)
def test_declared_capabilities_match_behaviour(name, tmp_path):
    cont, disc = _tables(tmp_path)
    cls = score_class(name)
    table = disc if cls.data_type == "discrete" else cont
    score = make_score(name, table)
    assert isinstance(score, cls) and score.lower_is_better
    assert score.kind in ("linear-gaussian", "non-gaussian", "discrete", "additive")
    d = score.n_variables
    graphs = [np.zeros((d, d), bool), np.triu(np.ones((d, d), bool), 1), np.tril(np.ones((d, d), bool), -1)]
    graphs.append(np.eye(d, k=1, dtype=bool))
    # local costs: declared -> batch_local_scores sums to the graph's score; not declared -> no such method
    assert score.supports_local_costs == hasattr(score, "batch_local_scores")
    if score.supports_local_costs:
        for a in graphs:
            total = sum(float(score.batch_local_scores(v, a[:, v][None])[0]) for v in range(d))
            assert total == pytest.approx(score.score(a), rel=1e-9, abs=1e-9)
    elif score.decomposable:  # eq. 11's local formula of the residual sums of squares is the score
        a = graphs[1]
        rss = np.array([score.batch_local_rss(v, a[:, v][None])[0] for v in range(d)])
        if score.kind == "linear-gaussian":
            assert float(bic_nonequal_variance(rss, a.sum(), score.n_samples)) == pytest.approx(score.score(a))
    # fit floor: declared -> a bound under every graph's cost
    assert score.supports_fit_floor == hasattr(score, "fit_floor")
    if score.supports_fit_floor:
        assert score.fit_floor() <= min(score.score(a) for a in graphs) + 1e-9
    # missing cells: declared -> scores a table with a hole; not declared -> refuses it
    holed = table.copy()
    if cls.data_type == "discrete":
        holed = holed.astype(object)
        holed.iloc[3, 1] = None
        holed = encode_discrete(holed, min_columns=2, allow_missing=True)
    else:
        holed.iloc[3, 1] = np.nan
    if score.supports_missing:
        assert np.isfinite(make_score(name, holed).score(graphs[1]))
    else:
        with pytest.raises((ConfigError, MissingValueError)):
            make_score(name, holed)


def test_unknown_name_lists_the_names():
    with pytest.raises(ConfigError) as err:
        make_score("bicc", pd.DataFrame({"a": [1.0, 2.0], "b": [2.0, 1.0]}))
    for name in SCORE_NAMES:
        assert repr(name) in str(err.value)


def test_a_name_fixes_its_options(tmp_path):
    cont, _ = _tables(tmp_path)
    assert make_score("bic_equal", cont).variance == "equal"
    with pytest.raises(ConfigError, match="variance"):
        make_score("bic_equal", cont, variance="nonequal")
    assert make_score("bdeu", _tables(tmp_path)[1], equivalent_sample_size=5).equivalent_sample_size == 5
