"""Learning from continuous tables with missing cells: structural EM with multiple imputation beside its peers.

The network: the project's synthetic linear-Gaussian SEM (:func:`bnrl.data.make_benchmark`, d = 10 nodes,
edge probability 0.3, unit Gaussian noise), one per seed (0-4 by default), n rows each. Fixed before any
result was seen. Holes are punched into the same table:

* ``mcar_5``, ``mcar_10``, ``mcar_20``: every cell missing with probability 5%, 10%, 20%, independently (MCAR);
* ``mar_20``: missing at random: the cells of half the columns (chosen at random) are missing with probability
  35% where a fully observed "driver" column lies above its median and 5% elsewhere.

Each table is learnt and fitted in the same run by

* ``em``: the default (:func:`bnrl.structure.missing.learn_missing`: structural EM under the Gaussian BIC;
  :func:`bnrl.models.lg_missing.fit_lg_missing` ``method="impute"``: multiple imputation by data augmentation);
* ``em_moments``: the same DAG, the NIG posterior of EM's expected statistics (``method="em"``);
* ``pairwise``: the DAG from the pairwise-deletion covariance (``moments="pairwise"``), the parameters as ``em``;
* ``complete_case``: the peer, rows with any hole dropped first, then the same learner and conjugate posterior;
* ``complete``: the peer, the table before the holes were punched (the same for every condition);
* ``averaged``, ``complete_case_averaged`` and ``complete_averaged`` (by name, ``--ways``): what ``bnrl learn``
  gives by default, the structure-averaged model
  (:func:`bnrl.whatif.learn_model`: the default learner's DAG, then ``--bootstraps`` resamples: with holes, each
  learnt by structural EM and given one completed table; complete, the order search on each and the conjugate
  NIG; under the equal-variance BIC where the full-data DAG was learnt so), on the table with holes, on its
  complete-case rows and on the complete table. Run with ``--ways em,averaged,complete_case_averaged,
  complete_averaged --ship``, they are shipped apart, as ``data/results/missing_lg_averaged_summary.csv``.

Recorded per (seed, condition, way): SHD of the learnt DAG to the true one, rows used, and the coverage and mean
width of 90% intervals over ``--queries`` random what-if queries (:func:`bnrl.experiments.whatif.random_query`:
``E[X_j | do, evidence]`` and ``P(X_j > t | do, evidence)`` alternately, the truth exact on the true network).
``seconds``: learn and fit of that way. Written atomically after each (seed, condition); a rerun skips those
already in the file. Usage: ``python benchmarks/bench_missing_lg.py [--quick] [--n 1000] [--seeds 0,1,2,3,4]
[--queries 40] [--imputations 20] [--bootstraps 20] [--conditions mcar_5,...] [--out ...] [--ship]``; ``--ship`` writes the
per-(condition, way) summary to ``data/results/missing_lg_summary.csv``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.data import make_benchmark
from bnrl.experiments.shipped import write_shipped
from bnrl.experiments.whatif import random_query
from bnrl.graphs import structure_metrics
from bnrl.inference.gaussian import LinearGaussianParams, answer
from bnrl.io import atomic_write_frame
from bnrl.models.lg_missing import fit_lg_missing
from bnrl.structure.missing import learn_missing
from bnrl.whatif import learn_model

COLUMNS = ["seed", "n", "condition", "way", "rows", "missing_share", "shd", "queries", "coverage", "width", "seconds"]
CONDITIONS = ("mcar_5", "mcar_10", "mcar_20", "mar_20")
WAYS = ("em", "em_moments", "pairwise", "complete_case", "complete", "averaged", "complete_case_averaged",
        "complete_averaged")
#: The ways run by default (the shipped summary's); the structure-averaged ones by name (``--ways``).
DEFAULT_WAYS = WAYS[:5]
#: The default's own benchmark: the averaged model on the table with holes beside the same averaging on the
#: complete-case rows and on the complete table, and EM on one DAG (``--ways`` = these, ``--ship`` writes
#: ``data/results/missing_lg_averaged_summary.csv``).
AVERAGED_WAYS = ("em", "averaged", "complete_case_averaged", "complete_averaged")
D, EDGE_PROB = 10, 0.3


def punch(frame: pd.DataFrame, condition: str, rng: np.random.Generator) -> pd.DataFrame:
    """The table with holes: MCAR at ``mcar_P`` percent, or the MAR pattern of the module docstring."""
    m, d = frame.shape
    if condition.startswith("mcar_"):
        mask = rng.random((m, d)) < int(condition.split("_")[1]) / 100
    else:
        driver = int(rng.integers(d))
        col = frame.iloc[:, driver].to_numpy()
        p = np.where(col > np.median(col), 0.35, 0.05)[:, None]
        cols = rng.permutation([j for j in range(d) if j != driver])[: d // 2]
        mask = np.zeros((m, d), dtype=bool)
        mask[:, cols] = rng.random((m, len(cols))) < p
    return frame.mask(mask)


def one_way(table: pd.DataFrame, queries, truth, true_dag, seed: int, samples: int, imputations: int,
            moments: str = "em", method: str = "impute", n_boot: int = 0) -> dict:
    t0 = time.perf_counter()
    if n_boot:  # bnrl learn's default: the default learner's DAG and the structure-averaged model
        result, post = learn_model("continuous", table, n_boot=n_boot, seed=seed)
        graph = result.graph
    else:
        graph = learn_missing(table, seed=seed, moments=moments).graph
        post = fit_lg_missing(graph, table, method=method, n_imputations=imputations, seed=seed)
    hits, widths = [], []
    for q in queries:
        true = float(answer(truth, **q)[0])
        got = post.query(q["target"], evidence=q["evidence"], do=q["do"], threshold=q["threshold"],
                         samples=samples, level=0.9, seed=seed)
        hits.append(got["lower"] <= true <= got["upper"])
        widths.append(got["upper"] - got["lower"])
    return dict(rows=len(table), missing_share=float(table.isna().to_numpy().mean()),
                shd=structure_metrics(graph, true_dag)["shd"], queries=len(queries),
                coverage=float(np.mean(hits)), width=float(np.mean(widths)), seconds=round(time.perf_counter() - t0, 2))


def summarize(done: pd.DataFrame) -> pd.DataFrame:
    """Per (condition, way): seeds, mean rows, mean SHD, coverage pooled over every query, mean width and time."""
    g = done.assign(hits=done["coverage"] * done["queries"], wq=done["width"] * done["queries"])
    out = g.groupby(["condition", "way"], sort=False).agg(
        seeds=("seed", "nunique"), n=("n", "first"), rows=("rows", "mean"), missing_share=("missing_share", "mean"),
        shd=("shd", "mean"), queries=("queries", "sum"), hits=("hits", "sum"), wq=("wq", "sum"),
        seconds=("seconds", "mean")).reset_index()
    out["coverage"] = out["hits"] / out["queries"]
    out["width"] = out["wq"] / out["queries"]
    return out[["condition", "way", "seeds", "n", "rows", "missing_share", "shd", "queries", "coverage", "width",
                "seconds"]]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: n=300, 6 queries, 4 imputations, "
                        "3 bootstraps, seed 0, mcar_10 only")
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--queries", type=int, default=40)
    parser.add_argument("--imputations", type=int, default=20)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--bootstraps", type=int, default=20, help="resamples of the structure-averaged ways")
    parser.add_argument("--ways", default=",".join(DEFAULT_WAYS), help="comma-separated subset of " + ", ".join(WAYS))
    parser.add_argument("--conditions", default=",".join(CONDITIONS), help="comma-separated subset of "
                        + ", ".join(CONDITIONS))
    parser.add_argument("--out", type=Path, default=None, help="results csv (default results/missing_lg.csv)")
    parser.add_argument("--ship", action="store_true", help="also write data/results/missing_lg_summary.csv "
                        "(missing_lg_averaged_summary.csv with --ways em,averaged,complete_case_averaged,complete_averaged)")
    args = parser.parse_args(argv)
    out = args.out or results_dir(args.quick) / "missing_lg.csv"
    n, n_queries, imputations, samples, n_boot = ((300, 6, 4, 200, 3) if args.quick else
                                                  (args.n, args.queries, args.imputations, args.samples, args.bootstraps))
    seeds = [0] if args.quick else [int(s) for s in args.seeds.split(",")]
    conditions = ["mcar_10"] if args.quick else [c for c in CONDITIONS if c in args.conditions.split(",")]
    done = pd.read_csv(out) if out.is_file() else pd.DataFrame(columns=COLUMNS)
    for seed in seeds:
        ds = make_benchmark(d=D, n=n, edge_prob=EDGE_PROB, seed=seed)
        truth = LinearGaussianParams.from_weights(ds.weights)
        rng = np.random.default_rng([seed, n])
        queries = [random_query(truth, rng, ("mean", "prob")[q % 2]) for q in range(n_queries)]
        complete = complete_avg = None
        for condition in conditions:
            if ((done["seed"] == seed) & (done["condition"] == condition)).any():
                print(f"seed {seed} {condition}: done, skipped")
                continue
            holes = punch(ds.data, condition, np.random.default_rng([seed, CONDITIONS.index(condition)]))
            kept = holes.dropna().reset_index(drop=True)
            rows = []
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for way in [w for w in WAYS if w in args.ways.split(",")]:
                    base = dict(seed=seed, n=n, condition=condition, way=way)
                    common = (queries, truth, ds.dag, seed, samples, imputations)
                    if way == "complete":
                        complete = complete or one_way(ds.data, *common)
                        rows.append({**base, **complete})
                    elif way == "complete_averaged":
                        complete_avg = complete_avg or one_way(ds.data, *common, n_boot=n_boot)
                        rows.append({**base, **complete_avg})
                    elif way == "averaged":
                        rows.append({**base, **one_way(holes, *common, n_boot=n_boot)})
                    elif way == "complete_case_averaged":
                        rows.append({**base, **(one_way(kept, *common, n_boot=n_boot) if len(kept) > 2 * D
                                                else {"rows": len(kept)})})
                    elif way == "complete_case":
                        rows.append({**base, **(one_way(kept, *common) if len(kept) > 2 * D else {"rows": len(kept)})})
                    else:
                        rows.append({**base, **one_way(holes, *common, moments="pairwise" if way == "pairwise" else "em",
                                                       method="em" if way == "em_moments" else "impute")})
            part = pd.DataFrame(rows, columns=COLUMNS)
            done = pd.concat([done, part], ignore_index=True) if len(done) else part
            atomic_write_frame(done, out, index=False)
            print(f"--- seed {seed} {condition}\n"
                  f"{part[['way', 'rows', 'shd', 'coverage', 'width', 'seconds']].to_string(index=False)}", flush=True)
    print(f"wrote {out}")
    summary = summarize(done)
    print(summary.to_string(index=False))
    if args.ship and not args.quick:
        averaged = set(args.ways.split(",")) == set(AVERAGED_WAYS)
        name = "missing_lg_averaged_summary" if averaged else "missing_lg_summary"
        path = write_shipped(summary, name, command_line("bench_missing_lg.py", parser, args),
                             note="coverage of 90% intervals of true what-if answers, pooled over seeds and queries")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
