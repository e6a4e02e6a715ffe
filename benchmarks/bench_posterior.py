"""Posterior what-if queries: speed on alarm, and calibration of the credible intervals.

Speed: one query with 1,000 posterior CPT draws on alarm (37 nodes), bnrl's batched contraction against
the peer a user would write with pgmpy alone (rebuild the network for each draw and run variable
elimination), timed in the same run; the peer runs on ``--peer-draws`` draws and is scaled per draw.

Calibration: how often the ``level`` credible interval covers the true answer, over random queries
(random target and state, 0-2 observed variables whose states come from a sampled row, sometimes one
intervention) and training-set sizes:
- ``prior-drawn``: the true CPTs are drawn from the same Dirichlet prior the posterior uses (K2,
  concentration 1). Bayesian intervals are calibrated by construction here, so coverage near ``level``
  checks the whole pipeline (counts, draws, contraction, quantiles).
- ``fixed``: the shipped networks' own CPTs (asia, sachs, alarm) with the default BDeu prior (ESS 1): the
  frequentist coverage a user actually gets; nothing guarantees it equals ``level``.

Usage: ``python benchmarks/bench_posterior.py [--queries 40] [--draws 300]``; writes
``benchmarks/results/posterior_speed.csv`` and ``benchmarks/results/posterior_calibration.csv``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import load_network, sample_network
from bnrl.errors import QueryError
from bnrl.inference import posterior_query, query
from bnrl.io import atomic_write_frame
from bnrl.models.cpt import CPTPosterior


def speed(peer_draws: int) -> pd.DataFrame:
    alarm = load_network("alarm")
    post = CPTPosterior(alarm).fit(sample_network(alarm, 1000, seed=0))
    q = dict(targets="HYPOVOLEMIA", evidence={"HRBP": "HIGH", "BP": "LOW"}, do={"INTUBATION": "NORMAL"})
    posterior_query(post, samples=10, **q)  # warm-up (imports, first contraction)
    t0 = time.perf_counter()
    posterior_query(post, samples=1000, **q)
    ours = time.perf_counter() - t0
    draws = post.posterior_samples(peer_draws, seed=0)
    t0 = time.perf_counter()
    for s in range(peer_draws):
        query(post.to_model({v: draws[v][s] for v in draws}), q["targets"], evidence=q["evidence"], do=q["do"])
    peer = (time.perf_counter() - t0) / peer_draws * 1000
    return pd.DataFrame([{"case": "alarm, 1000 draws, 2 evidence + 1 do", "bnrl_s": ours,
                          f"pgmpy_loop_s (scaled from {peer_draws} draws)": peer, "speedup": peer / ours}])


def random_query(model, rng):
    nodes = list(model.nodes())
    row = sample_network(model, 1, seed=int(rng.integers(1 << 31))).iloc[0]
    perm = [str(v) for v in rng.permutation(nodes)]
    target, rest = perm[0], perm[1:]
    n_ev = int(rng.integers(0, 3))
    evidence = {v: row[v] for v in rest[:n_ev]}
    do = {rest[n_ev]: str(rng.choice(model.states[rest[n_ev]]))} if rng.random() < 0.3 else {}
    state = str(rng.choice(model.states[target]))
    return target, state, evidence, do


def prior_drawn_network(name: str, rng) -> object:
    """The network's graph with CPTs drawn from Dirichlet(1) (the K2 prior)."""
    base = load_network(name)
    skeleton = CPTPosterior(base, prior="k2").fit(sample_network(base, 10, seed=0))
    s = skeleton.structure_
    cpts = {v: rng.dirichlet(np.ones(s.card(v)), size=s.n_cols(v)) for v in s.nodes}
    return skeleton.to_model(cpts)


def calibration(n_queries: int, draws: int, level: float, sizes, names, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for setting in ("prior-drawn", "fixed"):
        for name in names:
            for n in sizes:
                truth = prior_drawn_network(name, rng) if setting == "prior-drawn" else load_network(name)
                prior = dict(prior="k2") if setting == "prior-drawn" else {}
                post = CPTPosterior(truth, **prior).fit(sample_network(truth, n, seed=int(rng.integers(1 << 31))))
                for _ in range(n_queries):
                    target, state, evidence, do = random_query(truth, rng)
                    try:
                        ans = posterior_query(post, target, evidence=evidence, do=do, samples=draws, level=level,
                                              seed=int(rng.integers(1 << 31)))
                    except QueryError:
                        continue
                    true = float(query(truth, target, evidence=evidence, do=do)[state])
                    lo, hi = float(ans.loc[state, "lower"]), float(ans.loc[state, "upper"])
                    rows.append({"setting": setting, "network": name, "n": n, "covered": lo <= true <= hi,
                                 "width": hi - lo})
    raw = pd.DataFrame(rows)
    table = raw.groupby(["setting", "network", "n"]).agg(queries=("covered", "size"), coverage=("covered", "mean"),
                                                         mean_width=("width", "mean")).reset_index()
    overall = raw.groupby("setting").agg(queries=("covered", "size"), coverage=("covered", "mean"),
                                         mean_width=("width", "mean")).reset_index()
    overall["network"], overall["n"] = "all", "all"
    return pd.concat([table, overall[table.columns]], ignore_index=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=40, help="random queries per (setting, network, n)")
    parser.add_argument("--draws", type=int, default=300, help="posterior draws per calibration query")
    parser.add_argument("--level", type=float, default=0.9)
    parser.add_argument("--peer-draws", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    args = parser.parse_args()
    sizes, names = (100, 1000, 10000), ("asia", "sachs", "alarm")
    if args.quick:
        args.queries, args.draws, args.peer_draws, sizes, names = 2, 20, 2, (100,), ("asia",)
    sp = speed(args.peer_draws)
    atomic_write_frame(sp, results_dir(args.quick) / "posterior_speed.csv", index=False)
    print(sp.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    cal = calibration(args.queries, args.draws, args.level, sizes=sizes, names=names)
    atomic_write_frame(cal, results_dir(args.quick) / "posterior_calibration.csv", index=False)
    print(f"\ncoverage of the {args.level:.0%} credible interval")
    print(cal.to_string(index=False, float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
