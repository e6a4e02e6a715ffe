"""Causal-direction judges and arc optimisation (RLSS_CP, Sec. 3.2 / Fig. 7) benchmark.

- accuracy of each pairwise judge and of the ensemble on simulated cause-effect pairs of each kind
  (``simulate_pairs``: linear non-Gaussian, nonlinear additive noise, multiplicative noise);
- wall time to judge every arc of a 12-variable, 5000-sample graph (``load_benchmark("nongaussian", 0)``, its
  exact BIC optimum) with ``n_jobs=2`` versus ``n_jobs=1`` (target: under 30 s);
- SHD before / after ``optimise_arcs`` on the exact BIC optimum of the 5 non-Gaussian and the 5 Gaussian
  shipped benchmarks, for ``inverse="reverse"`` and ``"delete"``, the paper's unguarded rule, the
  ``max_score_increase=0`` guard and that guard with ``gaussian_alpha=0.01`` (:data:`GUARDS`), with the default ensemble (all judges, equal weights) and the
  ``LINEAR_JUDGES`` ensemble.

Usage: ``python benchmarks/bench_direction.py [--pairs N] [--n N] [--quick]``; writes
``benchmarks/results/direction_accuracy.csv``, ``direction_timing.csv`` and ``direction_shd.csv``.
"""

from __future__ import annotations

import argparse
import os
import time

import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import load_benchmark, make_benchmark
from bnrl.graphs import shd
from bnrl.io import atomic_write_frame
from bnrl.scores.linear import BICScore
from bnrl.structure.arcs import optimise_arcs
from bnrl.structure.direction import DirectionEnsemble, evaluate_judges
from bnrl.structure.exact import exact_search
from bnrl.structure.judges import LINEAR_JUDGES

#: The guards of optimise_arcs compared: none (the paper), no BIC increase, and also no Gaussian-looking pair.
GUARDS = {
    "none": {},
    "max_score_increase=0": {"max_score_increase": 0.0},
    "max_score_increase=0+gaussian_alpha=0.01": {"max_score_increase": 0.0, "gaussian_alpha": 0.01},
}


def dataset(noise: str, seed: int, quick: bool):
    """The shipped Sec 4.2 dataset; a 6-variable one of the same generator in quick mode."""
    return make_benchmark(d=6, n=500, noise=noise, seed=seed) if quick else load_benchmark(noise, seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=50)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="a tiny run (4 pairs of 300 per kind, one seed per noise)")
    args = ap.parse_args()
    quick = args.quick or os.environ.get("BNRL_QUICK") == "1"
    results = results_dir(quick)
    n_pairs, n = (4, 300) if quick else (args.pairs, args.n)
    seeds = range(1) if quick else range(5)
    jobs = 1 if quick else 2  # quick: no process pool to start

    t0 = time.perf_counter()
    acc = evaluate_judges(n_pairs=n_pairs, n=n, seed=0, n_jobs=jobs)
    acc["seconds"] = time.perf_counter() - t0
    atomic_write_frame(acc, results / "direction_accuracy.csv", index=False)
    print(acc.to_string(index=False), flush=True)

    ds = dataset("nongaussian", 0, quick)
    learned = exact_search(BICScore(ds.data)).graph
    timing = []
    for n_jobs in (1,) if quick else (1, 2):
        ens = DirectionEnsemble(n_jobs=n_jobs)
        t = time.perf_counter()
        ens.score_arcs(learned, ds.data)
        timing.append(
            {
                "graph": "nongaussian_seed0_exact",
                "d": ds.data.shape[1],
                "n": ds.data.shape[0],
                "n_arcs": learned.number_of_edges(),
                "judges": "+".join(ens.judge_names),
                "n_jobs": n_jobs,
                "seconds": time.perf_counter() - t,
            }
        )
    timing_frame = pd.DataFrame(timing)
    atomic_write_frame(timing_frame, results / "direction_timing.csv", index=False)
    print(timing_frame.to_string(index=False), flush=True)

    rows = []
    ensembles = {
        "all_equal": DirectionEnsemble(n_jobs=jobs),
        "linear_judges": DirectionEnsemble(LINEAR_JUDGES, n_jobs=jobs),
    }
    for noise in ("nongaussian", "gaussian"):
        for seed in seeds:
            ds = dataset(noise, seed, quick)
            learned = exact_search(BICScore(ds.data)).graph
            before = shd(learned, ds.dag)
            for ens_name, ens in ensembles.items():
                scores = ens.score_arcs(learned, ds.data)
                for inverse in ("reverse", "delete"):
                    for guard, guard_options in GUARDS.items():
                        res = optimise_arcs(
                            learned,
                            ds.data,
                            inverse=inverse,
                            ensemble=ens,
                            arc_scores=scores,
                            **guard_options,
                        )
                        ch = res.changes
                        rows.append(
                            {
                                "noise": noise,
                                "seed": seed,
                                "ensemble": ens_name,
                                "inverse": inverse,
                                "guard": guard,
                                "n_arcs": learned.number_of_edges(),
                                "k": res.k,
                                "shd_before": before,
                                "shd_after": shd(res.graph, ds.dag),
                                "accepted": int(ch["accepted"].sum()),
                                "undone": int((~ch["accepted"]).sum()),
                                "score_before": res.score_before,
                                "score_after": res.score_after,
                            }
                        )
            print(noise, seed, "done", flush=True)
    shd_frame = pd.DataFrame(rows)
    atomic_write_frame(shd_frame, results / "direction_shd.csv", index=False)
    pivot = shd_frame.pivot_table(
        index=["noise", "seed", "shd_before"], columns=["ensemble", "inverse", "guard"], values="shd_after"
    )
    print(pivot.to_string())


if __name__ == "__main__":
    main()
