"""Markov equivalence classes: the CPDAG of a DAG, the size of its class, a uniformly drawn member
(bnrl.graphs), and the structure-averaged linear-Gaussian model that replaces each bootstrap DAG by such a
member: observational answers unchanged, do() answers spread over the class, old model files still load."""

import collections
import itertools

import networkx as nx
import numpy as np
import pandas as pd
import pytest

import bnrl.graphs as graphs
from bnrl.errors import ConfigError
from bnrl.graphs import cpdag, markov_equivalence_size, sample_markov_equivalent
from bnrl.models.lgbn import AveragedLinearGaussianNetwork, load_linear_gaussian
from bnrl.structure.bootstrap import arc_strength


def _dag(edges, nodes=None):
    g = nx.DiGraph()
    g.add_nodes_from(nodes or [])
    g.add_edges_from(edges)
    return g


def _v_structures(g):
    return {(frozenset((a, b)), c) for c in g for a, b in itertools.combinations(g.predecessors(c), 2)
            if not g.has_edge(a, b) and not g.has_edge(b, a)}


def _skeleton(g):
    return {frozenset(e) for e in g.edges}


#: a -> c <- b is compelled (a v-structure), c - d - e below it is forced by Meek's R1, f - g - h is free
MIXED = _dag([("a", "c"), ("b", "c"), ("c", "d"), ("d", "e"), ("f", "g"), ("g", "h")])


def test_sampled_member_is_markov_equivalent_and_seeded():
    for seed in range(40):
        m = sample_markov_equivalent(MIXED, seed=seed)
        assert nx.is_directed_acyclic_graph(m) and list(m.nodes) == list(MIXED.nodes)
        assert _skeleton(m) == _skeleton(MIXED) and _v_structures(m) == _v_structures(MIXED)
        assert nx.utils.graphs_equal(cpdag(m), cpdag(MIXED))
        assert {("a", "c"), ("b", "c"), ("c", "d"), ("d", "e")} <= set(m.edges)  # compelled arcs kept
        assert set(m.edges) == set(sample_markov_equivalent(MIXED, seed=seed).edges)  # same seed, same DAG
    # over seeds both orientations of each undirected pair appear
    seen = {frozenset(sample_markov_equivalent(MIXED, seed=s).edges) for s in range(40)}
    assert any(("f", "g") in e for e in seen) and any(("g", "f") in e for e in seen)
    assert any(("h", "g") in e for e in seen) and len(seen) == markov_equivalence_size(MIXED) == 3


def test_class_sizes_known_and_by_brute_force():
    path = _dag([(i, i + 1) for i in range(4)])
    complete = _dag([(i, j) for i in range(4) for j in range(i + 1, 4)])
    star = _dag([(0, i) for i in range(1, 5)])
    assert [markov_equivalence_size(g) for g in (path, complete, star, _dag([("a", "c"), ("b", "c")]))] == [5, 24,
                                                                                                          5, 1]
    rng = np.random.default_rng(3)
    for _ in range(8):
        a = np.triu(rng.random((5, 5)) < 0.5, 1)
        g = _dag(zip(*np.nonzero(a), strict=True), nodes=range(5))
        target, edges, members = cpdag(g), list(g.edges), 0
        for flips in itertools.product((0, 1), repeat=len(edges)):
            h = _dag([(v, u) if f else (u, v) for (u, v), f in zip(edges, flips, strict=True)], nodes=range(5))
            members += nx.is_directed_acyclic_graph(h) and nx.utils.graphs_equal(cpdag(h), target)
        assert markov_equivalence_size(g) == members


def test_members_are_drawn_uniformly():
    # a path of 4 nodes has 4 members (one per source vertex); a 4-clique has 4! = 24
    for g, size, draws in ((_dag([(0, 1), (1, 2), (2, 3)]), 4, 800),
                           (_dag([(i, j) for i in range(4) for j in range(i + 1, 4)]), 24, 2400)):
        counts = collections.Counter(frozenset(sample_markov_equivalent(g, seed=s).edges) for s in range(draws))
        assert len(counts) == size
        share = np.array(list(counts.values())) / draws
        assert share.min() > 0.5 / size and share.max() < 1.6 / size  # each near 1/size


def test_above_the_budget_an_approximate_member(monkeypatch):
    monkeypatch.setattr(graphs, "MEC_EXACT_BUDGET", 0)
    clique = _dag([(i, j) for i in range(5) for j in range(i + 1, 5)])
    assert markov_equivalence_size(clique) is None
    for seed in range(5):
        m = sample_markov_equivalent(clique, seed=seed)
        assert nx.is_directed_acyclic_graph(m) and _skeleton(m) == _skeleton(clique)


@pytest.fixture(scope="module")
def chain_table():
    # a -> b -> c, linear-Gaussian: x_j = intercept_j + weight_j * x_{j-1} + noise_j
    noise = np.random.default_rng(0).normal(size=(400, 3)) * [1.0, 1.0, 0.7]
    x = np.zeros_like(noise)
    for j, (intercept, weight) in enumerate(((0.0, 0.0), (1.0, 1.5), (0.0, -0.8))):
        x[:, j] = intercept + weight * (x[:, j - 1] if j else 0.0) + noise[:, j]
    return pd.DataFrame(x, columns=list("abc"))


def test_averaged_model_draws_members_obs_unchanged_do_spread(chain_table, tmp_path):
    # a pandas-written CSV, as a user's table
    chain_table.to_csv(tmp_path / "t.csv", index=False)
    table = pd.read_csv(tmp_path / "t.csv")
    chain = _dag([("a", "b"), ("b", "c")])
    dags = [chain] * 30
    learnt = AveragedLinearGaussianNetwork.from_table(chain, dags, table, arc_strength, equivalence="learnt")
    sampled = AveragedLinearGaussianNetwork.from_table(chain, dags, table, arc_strength, seed=2)
    assert learnt.n_distinct == 1 and sampled.n_distinct == 3  # a - b - c: three members, all drawn
    assert sampled.bootstrap["equivalence"] == "sample" and learnt.bootstrap["equivalence"] == "learnt"
    assert all(nx.utils.graphs_equal(cpdag(g), cpdag(chain)) for g in sampled.dags_)
    assert [set(g.edges) for g in sampled.bootstrap_dags_] == [set(chain.edges)] * 30
    # the arcs' strengths count the DAGs used: b - c is held both ways
    bc = sampled.arcs[sampled.arcs[["source", "target"]].apply(frozenset, axis=1) == frozenset("bc")].iloc[0]
    assert bc.strength == pytest.approx(1.0) and 0.5 <= bc.direction < 1.0
    # observational answers: the same on every member (the NIG prior aside)
    for query in ({"target": "c", "evidence": {"a": 0.5}}, {"target": "a", "evidence": {"c": -2.0}}):
        one, two = learnt.query(**query, samples=2000, seed=1), sampled.query(**query, samples=2000, seed=1)
        assert one["point"] == pytest.approx(two["point"], abs=0.02)
        assert two["upper"] - two["lower"] == pytest.approx(one["upper"] - one["lower"], rel=0.15)
    # a do() answer differs: on the members where c does not descend from a, do(a) leaves c alone
    do = {"target": "c", "do": {"a": 3.0}}
    one, two = learnt.query(**do, samples=2000, seed=1), sampled.query(**do, samples=2000, seed=1)
    assert one["upper"] < float(table["c"].mean())  # the chain: c falls with a
    assert two["upper"] > float(table["c"].mean()) > two["lower"]  # the class: no effect is in the interval
    assert sampled.query(**do, samples=500, seed=4) == sampled.query(**do, samples=500, seed=4)


def test_bagged_posteriors_and_bad_options(chain_table):
    chain = _dag([("a", "b"), ("b", "c")])
    rng = np.random.default_rng(0)
    rows = [rng.integers(0, len(chain_table), size=len(chain_table)) for _ in range(6)]
    bag = AveragedLinearGaussianNetwork.from_table(chain, [chain] * 6, chain_table, arc_strength, resamples=rows)
    assert len(bag.members) == 6 and bag.n_structures == 6 and bag.bootstrap["posteriors"] == "resample"
    plain = AveragedLinearGaussianNetwork.from_table(chain, [chain] * 6, chain_table, arc_strength,
                                                     equivalence="learnt")
    query = {"target": "b", "evidence": {"a": 1.0}, "samples": 3000, "seed": 0}
    wide, narrow = bag.query(**query), plain.query(**query)
    assert wide["upper"] - wide["lower"] > narrow["upper"] - narrow["lower"]  # the resamples' spread added
    with pytest.raises(ConfigError, match="resamples"):
        AveragedLinearGaussianNetwork.from_table(chain, [chain] * 6, chain_table, arc_strength, resamples=rows[:2])
    with pytest.raises(ConfigError, match="equivalence"):
        AveragedLinearGaussianNetwork.from_table(chain, [chain], chain_table, arc_strength, equivalence="all")


def test_version_2_files_from_before_still_load(chain_table, tmp_path):
    import json

    chain = _dag([("a", "b"), ("b", "c")])
    model = AveragedLinearGaussianNetwork.from_table(chain, [chain, chain.reverse()], chain_table, arc_strength,
                                                     equivalence="learnt", bootstrap={"n_boot": 2, "seed": 0})
    doc = model.to_dict()
    del doc["averaged"]["bootstrap"]["equivalence"]  # the file as bnrl wrote it before members were drawn
    (tmp_path / "old.json").write_text(json.dumps(doc))
    back = load_linear_gaussian(tmp_path / "old.json")
    assert isinstance(back, AveragedLinearGaussianNetwork) and back.n_distinct == 2
    query = {"target": "c", "do": {"a": 1.0}, "samples": 400, "seed": 2}
    assert back.query(**query) == pytest.approx(model.query(**query), rel=1e-9)


def test_table_with_holes_draws_members_too(tmp_path):
    from bnrl.data import make_benchmark
    from bnrl.whatif import average_model

    ds = make_benchmark(d=4, n=200, edge_prob=0.6, seed=3)
    ds.data.mask(np.random.default_rng(4).random(ds.data.shape) < 0.1).to_csv(tmp_path / "h.csv", index=False)
    holes = pd.read_csv(tmp_path / "h.csv")
    model = average_model(nx.DiGraph(ds.dag), holes, n_boot=3, seed=1, kind="continuous")
    assert model.bootstrap["equivalence"] == "sample" and len(model.dags_) == 3
    for used, learnt in zip(model.dags_, model.bootstrap_dags_, strict=True):
        assert nx.utils.graphs_equal(cpdag(used), cpdag(learnt))
    assert {frozenset(m.graph_.edges) for m in model.members} == {frozenset(g.edges) for g in model.dags_}
