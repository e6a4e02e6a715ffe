"""The continuous structure bootstrap's speed-ups change no DAG: the order search's bitmask path against the mask
path it replaced (the same steps, so the same graphs), the bootstrap's DAGs as the code before the speed-up
learnt them, ``rows="distinct"`` learning each draw's distinct rows, the worker processes against the serial run, the progress bar counting resamples either way, and
bad ``n_jobs`` refused by bnrl's guards. Small tables keep it fast."""

import json

import numpy as np
import pandas as pd
import pytest

from bnrl.errors import ConfigError
from bnrl.scores.linear import BICScore, GRSSScore, bic_nonequal_variance
from bnrl.structure.baselines import random_orders
from bnrl.structure.bootstrap import PARALLEL_MIN_COLUMNS, bootstrap_dags, bootstrap_jobs
from bnrl.structure.learn import learn
from bnrl.structure.ordering import _order_search, order_search_result
from bnrl.whatif import read_table

#: The DAGs ``bootstrap_dags(table, n_boot=4, seed=3, kind="continuous")`` learnt on the table below with the
#: order search as it was before the bitmask path (every stepwise step through ``_Selector.local``); the two
#: code paths must agree, so the test pins the old path's output, not a number of this machine.
OLD_DAGS = [
    [("a", "f"), ("b", "a"), ("c", "b"), ("c", "d"), ("c", "e"), ("d", "f"), ("e", "d"), ("e", "f"), ("g", "c"),
     ("g", "e"), ("g", "f"), ("g", "h")],
    [("b", "a"), ("b", "c"), ("c", "e"), ("d", "c"), ("d", "e"), ("d", "f"), ("e", "g"), ("f", "g"), ("g", "h")],
    [("b", "a"), ("c", "b"), ("c", "e"), ("d", "e"), ("d", "f"), ("e", "g"), ("f", "g")],
    [("b", "a"), ("c", "b"), ("c", "e"), ("d", "e"), ("e", "g"), ("f", "g")],
]


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """Eight columns (a chain, a collider, a heavy-tailed root, an isolated node) as a pandas CSV, read back by
    the reader every bnrl command uses."""
    rng = np.random.default_rng(7)
    n = 400
    a = rng.normal(size=n)
    b = 0.9 * a + rng.normal(size=n)
    c = -0.8 * b + rng.normal(size=n)
    d = rng.normal(size=n)
    e = 0.7 * d + 0.6 * c + rng.normal(size=n)
    f = rng.standard_t(5, size=n)
    g = 0.5 * f - 0.7 * e + rng.normal(size=n)
    h = rng.normal(size=n)
    path = tmp_path_factory.mktemp("boot") / "table.csv"
    pd.DataFrame({"a": a, "b": b, "c": c, "d": d, "e": e, "f": f, "g": g, "h": h}).to_csv(path, index=False)
    kind, frame = read_table(path)
    assert kind == "continuous"
    return frame


class _MaskPath:
    """A linear-Gaussian score seen through ``batch_local_scores`` (eq. 11's term of its ``RSS_i``, exactly as
    ``_Selector.local`` computes it): the order search then runs its mask path, the code before the bitmask
    path."""

    supports_local_costs = True

    def __init__(self, score):
        self.score = score
        self.nodes, self.n_variables, self.n_samples = score.nodes, score.n_variables, score.n_samples
        self._node = score._node

    def batch_local_scores(self, v, masks):
        return bic_nonequal_variance(self.score.batch_local_rss(v, masks)[:, None], masks.sum(axis=1),
                                     self.n_samples)


@pytest.mark.parametrize("make_score", [BICScore, lambda x: GRSSScore(x, n_folds=3, seed=0)],
                         ids=["bic", "grss"])
def test_bitmask_path_takes_the_mask_paths_steps(table, make_score):
    """Same start, same score, same kicks: the same order, the same DAG and the same score, to the last bit."""
    rng = np.random.default_rng(0)
    for k in range(3):
        rows = table.iloc[rng.integers(0, len(table), size=len(table))].reset_index(drop=True)
        start = random_orders(list(rows.columns), 1, seed=k)[0]
        fast = order_search_result(start, make_score(rows), restarts=4, seed=k)
        slow = _order_search(start, _MaskPath(make_score(rows)), 4, 3, k)
        assert sorted(fast.graph.edges) == sorted(slow.graph.edges)
        assert fast.order == slow.order and fast.score == slow.score


def _draws(table, n_boot, seed):
    """The bootstrap's draws of rows (with their repeats) from ``default_rng(seed)``, in its order."""
    rng = np.random.default_rng(seed)
    return [rng.integers(0, len(table), size=len(table)) for _ in range(n_boot)]


def test_the_bootstrap_learns_the_dags_it_learnt_before_the_speed_up(table):
    dags = bootstrap_dags(table, n_boot=4, seed=3, kind="continuous")
    assert [sorted(g.edges) for g in dags] == [sorted(arcs) for arcs in OLD_DAGS]


def test_distinct_rows_learn_each_draws_distinct_rows(table):
    """``rows="distinct"``: each resample learnt on its draw's distinct rows, the same draws as the default's, and
    fewer spurious arcs than the draws with their repeats (the table has 6 true arcs; the draws' DAGs hold
    6-12)."""
    dags = bootstrap_dags(table, n_boot=4, seed=3, kind="continuous", rows="distinct")
    rng = np.random.default_rng(3)
    for k in range(4):
        rows = np.unique(rng.integers(0, len(table), size=len(table)))
        res = learn("obs", table.iloc[rows].reset_index(drop=True), seed=3 + k, kind="continuous", restarts=0)
        assert sorted(dags[k].edges) == sorted(res.graph.edges)
    assert sum(g.number_of_edges() for g in dags) < sum(len(arcs) for arcs in OLD_DAGS)
    assert all(g.number_of_edges() <= 8 for g in dags)
    with pytest.raises(ConfigError, match="rows"):
        bootstrap_dags(table, n_boot=2, kind="continuous", rows="unique")


def test_worker_processes_give_the_serial_dags_and_the_bar_counts_resamples(table, monkeypatch):
    import bnrl.structure.bootstrap as bootstrap

    counted = []

    class Bar(bootstrap.tqdm):
        def update(self, n=1):
            counted.append(n)
            return super().update(n)

    serial = bootstrap_dags(table, n_boot=5, seed=11, kind="continuous", n_jobs=1)
    monkeypatch.setattr(bootstrap, "tqdm", Bar)
    parallel = bootstrap_dags(table, n_boot=5, seed=11, kind="continuous", n_jobs=2, progress=True)
    assert counted == [1] * 5  # the bar moves once per resample, as the workers finish them
    assert [sorted(g.edges) for g in parallel] == [sorted(g.edges) for g in serial]
    assert all(list(g.nodes) == list(table.columns) for g in parallel)


def test_default_jobs_every_core_on_wide_tables_only():
    assert bootstrap_jobs(None, PARALLEL_MIN_COLUMNS - 1) == 1
    assert bootstrap_jobs(None, PARALLEL_MIN_COLUMNS) >= 1
    assert bootstrap_jobs(3, 4) == 3 and bootstrap_jobs(-1, 4) >= 1


@pytest.mark.parametrize("bad", [0, -2, 1.5, "2", True])
def test_bad_n_jobs_is_a_config_error(table, bad):
    with pytest.raises(ConfigError, match="n_jobs"):
        bootstrap_dags(table, n_boot=2, kind="continuous", n_jobs=bad)


def test_n_jobs_is_refused_for_a_discrete_bootstrap():
    states = pd.DataFrame({"x": ["a", "b"] * 20, "y": ["u", "u", "v", "v"] * 10})
    with pytest.raises(ConfigError, match="n_jobs"):
        bootstrap_dags(states, n_boot=2, n_jobs=2)


def test_cli_jobs_gives_the_serial_model_and_bad_jobs_are_one_line_errors(table, tmp_path):
    from bnrl.cli import run_cli as bnrl

    table.to_csv(tmp_path / "t.csv", index=False)
    strengths = []
    for jobs in ("1", "2"):
        code, out, err = bnrl("learn", tmp_path / "t.csv", "--model", tmp_path / f"m{jobs}.json", "--bootstraps", "4",
                              "--jobs", jobs, "--json")
        assert code == 0, err
        strengths.append(json.loads((tmp_path / f"m{jobs}.json").read_text()))  # the whole model file
    assert strengths[0]["averaged"] and strengths[0] == strengths[1]
    for extra in (["--jobs", "0"], ["--jobs", "-3"], ["--fixed-structure", "--jobs", "2"]):
        code, _, err = bnrl("learn", tmp_path / "t.csv", "--model", tmp_path / "x.json", *extra)
        assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1, (extra, err)
        assert not (tmp_path / "x.json").exists()
