"""RLSS / RLSS_P benchmark (Sec. 4.2): score gap to the exact optimum, SHD/TPR/FDR, seconds, iterations.

For each seed and each dataset -- ``gaussian`` with the equal-variance BIC (``score="bic_equal"``) and
``nongaussian`` with the nonequal BIC (``score="bic"``), the shipped ``d=12, n=5000`` benchmarks -- one
:class:`~bnrl.structure.rlss.RLSS_P` fit with the default config is made. Its ``search_graph_`` IS the RLSS
result (same seed and config, so the same search, deterministically) and its ``graph_`` the RLSS_P result;
both rows are reported. The optimum is ``exact_search`` under the same score.

Peer (``--peer-iterations N``, default 100; 0 skips it): gCastle's ``RL`` (RL-BIC, the code base the paper
used; a benchmark-only dependency, ``pip install -e .[bench]``) and RLSS run the same number of iterations
on gaussian seed 0 in the same process: seconds per iteration and SHD, as a ratio.

Defaults against the paper (``--defaults``): on the 10 benchmark datasets (both noises,
seeds 0-4) ``learn("rlss_p")`` and ``learn("rlss_cp")`` with the defaults a user gets (``bnrl learn
--method rlss_p|rlss_cp``: eq. 11, ``n_iterations=3000, patience=500``) beside the paper's 20,000 iterations
without early stopping (``--paper-seeds`` limits those), in the same run: wall seconds (search + post-processing,
the RLSS_CP row resuming RLSS_P's search as the structure bench does), the main process's CPU seconds (the
machine is shared: wall time there depends on its load, also recorded), iterations, why the search stopped,
the gap to the exact eq. 11 optimum and the fit's own DP certificate (its time counted in ``seconds``).
Writes ``rlss_defaults.csv``.

Usage: ``python benchmarks/bench_rlss.py [--seeds 0 1 2 3 4] [--iterations N] [--noise gaussian nongaussian]
[--defaults [--defaults-only] [--paper-seeds 0 1 2 3 4]] [--quick]``; writes ``benchmarks/results/rlss.csv``,
``rlss_peer.csv`` and ``rlss_defaults.csv`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import load_benchmark, make_benchmark
from bnrl.graphs import structure_metrics
from bnrl.io import atomic_write_frame
from bnrl.scores.linear import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.rlss import RLSS_P, RLSSConfig

DATASETS = {"gaussian": ("bic_equal", "equal"), "nongaussian": ("bic", "nonequal")}


def gcastle_peer(iterations: int, noise: str = "gaussian", seed: int = 0) -> pd.DataFrame:
    """gCastle's RL (BIC, linear regression, its defaults otherwise) vs RLSS for the same iteration count."""
    import contextlib
    import io

    from castle.algorithms import RL

    ds = load_benchmark(noise, seed)
    rows = []
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(io.StringIO()):  # its tqdm bar
        peer = RL(nb_epoch=iterations, score_type="BIC", reg_type="LR", device_type="cpu", seed=seed)
        peer.learn(ds.data.to_numpy())
    peer_s = time.perf_counter() - t0
    import numpy as np

    peer_graph = pd.DataFrame(np.asarray(peer.causal_matrix), index=ds.data.columns, columns=ds.data.columns)
    ours = RLSS_P(score="bic", n_iterations=iterations, seed=seed, progress=False).fit(ds.data)
    for name, seconds, graph in (("gcastle RL", peer_s, peer_graph), ("bnrl RLSS", ours.seconds_, ours.search_graph_)):
        rows.append({"method": name, "iterations": iterations, "seconds": seconds,
                     "seconds_per_iteration": seconds / iterations, "shd": structure_metrics(graph, ds.dag)["shd"]})
    frame = pd.DataFrame(rows)
    frame["time_ratio_vs_rlss"] = frame.seconds_per_iteration / frame.seconds_per_iteration.iloc[1]
    return frame


def defaults_vs_paper(seeds, paper_seeds, noises, folder: Path, quick: bool = False) -> pd.DataFrame:
    """The default RLSS_P / RLSS_CP beside the paper's 20,000 iterations on the same datasets, one row per fit."""
    import os
    import tempfile

    from bnrl.structure.learn import learn

    runs = {"default": {}, "paper_20k": {"n_iterations": 20000, "patience": None}}
    if quick:  # a smoke run: the same code path, a few iterations
        runs = {"default": {"n_iterations": 20, "patience": 10}, "paper_20k": {"n_iterations": 30, "patience": None}}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for noise in noises:
            for seed in seeds:
                ds = make_benchmark(d=5, n=500, noise=noise, seed=seed) if quick else load_benchmark(noise, seed)
                opt = exact_search(BICScore(ds.data)).score
                for run, params in runs.items():
                    if run == "paper_20k" and seed not in paper_seeds:
                        continue
                    ckpt = str(Path(tmp) / f"{noise}_{seed}_{run}.pt")
                    for method in ("rlss_p",) if quick else ("rlss_p", "rlss_cp"):
                        c0 = time.process_time()
                        res = learn(method, ds.data, seed=seed, checkpoint=ckpt, **params)
                        cpu = time.process_time() - c0
                        if method == "rlss_p":
                            search_cpu = cpu
                        else:  # resumed the search: count the search's CPU once, as its wall time is
                            cpu += search_cpu
                        p = res.params
                        value = p["score_value"]
                        cert = p["certificate"] or {}
                        rows.append({
                            "run": run, "method": method, "noise": noise, "seed": seed, "score": p["score"],
                            "seconds": p["search_seconds"] + p["post_seconds"] + cert.get("seconds", 0.0),
                            "cpu_seconds": cpu,
                            "search_seconds": p["search_seconds"], "n_iter": p["n_iter"],
                            "stop_reason": p["stop_reason"], "score_value": value, "optimum": opt,
                            "gap": value - opt, "optimal": bool(value - opt <= 1e-6 * max(1.0, abs(opt))),
                            "certificate_optimal": cert.get("optimal"), "certificate_seconds": cert.get("seconds"),
                            "shd": structure_metrics(res.graph, ds.dag)["shd"], "shd_empty": ds.dag.number_of_edges(),
                            "load_average": os.getloadavg()[0],
                        })
                        print({k: rows[-1][k] for k in ("run", "method", "noise", "seed", "seconds", "cpu_seconds",
                                                         "n_iter", "gap", "shd")}, flush=True)
                        frame = pd.DataFrame(rows)
                        atomic_write_frame(frame, folder / "rlss_defaults.csv", index=False)
    frame = pd.DataFrame(rows)
    summary = frame.groupby(["run", "method"]).agg(
        datasets=("optimal", "size"), optimum_reached=("optimal", "sum"), seconds_median=("seconds", "median"),
        seconds_max=("seconds", "max"), cpu_seconds_max=("cpu_seconds", "max"), shd_median=("shd", "median"),
        n_iter_median=("n_iter", "median"))
    paper = summary.xs("paper_20k", level="run")["seconds_median"] if "paper_20k" in summary.index else None
    if paper is not None:
        summary["time_vs_paper_20k"] = [summary.loc[(r, m), "seconds_median"] / paper.get(m, float("nan"))
                                        for r, m in summary.index]
    print(summary.to_string())
    return frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--iterations", type=int, default=RLSSConfig().n_iterations)
    parser.add_argument("--noise", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    parser.add_argument("--peer-iterations", type=int, default=100)
    parser.add_argument("--out", type=Path, default=None, help="the score-gap CSV (default results/rlss.csv); "
                        "rlss_peer.csv and rlss_defaults.csv go beside it")
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_benchmarks.py)")
    parser.add_argument("--defaults", action="store_true", help="also the default RLSS_P/RLSS_CP vs 20,000 iterations")
    parser.add_argument("--defaults-only", action="store_true", help="only the defaults-vs-paper comparison")
    parser.add_argument("--paper-seeds", type=int, nargs="+", default=None,
                        help="seeds of the 20,000-iteration runs (default: --seeds)")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "rlss.csv"
    if args.quick:
        args.seeds, args.iterations, args.noise, args.peer_iterations = [0], 20, ["nongaussian"], 0
        args.defaults_only = True
    if args.defaults or args.defaults_only:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        defaults_vs_paper(args.seeds, args.seeds if args.paper_seeds is None else args.paper_seeds, args.noise,
                          args.out.parent, quick=args.quick)
        if args.defaults_only:
            return

    rows = []
    for noise in args.noise:
        score_name, variance = DATASETS[noise]
        for seed in args.seeds:
            ds = load_benchmark(noise, seed)
            score = BICScore(ds.data, variance=variance)
            opt = exact_search(score)
            t0 = time.perf_counter()
            est = RLSS_P(score=score_name, n_iterations=args.iterations, seed=seed, progress=False).fit(ds.data)
            total = time.perf_counter() - t0
            for method, graph, value in (
                ("RLSS", est.search_graph_, est.search_score_),
                ("RLSS_P", est.graph_, est.score_),
            ):
                m = structure_metrics(graph, ds.dag)
                rows.append(
                    {
                        "method": method, "noise": noise, "score": score_name, "seed": seed,
                        "score_value": value, "optimum": opt.score, "gap": value - opt.score,
                        "reached_optimum": bool(value - opt.score <= 1e-6 * max(1.0, abs(opt.score))),
                        "shd": m["shd"], "tpr": m["tpr"], "fdr": m["fdr"],
                        "optimum_shd": structure_metrics(opt.graph, ds.dag)["shd"],
                        "seconds": est.seconds_ if method == "RLSS" else total,
                        "iterations": est.n_iter_,
                    }
                )
                print({k: rows[-1][k] for k in ("method", "noise", "seed", "gap", "shd", "seconds", "iterations")},
                      flush=True)
    if args.peer_iterations:
        peer = gcastle_peer(args.peer_iterations)
        atomic_write_frame(peer, args.out.with_name("rlss_peer.csv"), index=False)
        print(peer.to_string(index=False))
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    print(frame.groupby(["method", "noise"])[["gap", "shd", "tpr", "fdr", "seconds"]].mean().to_string())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
