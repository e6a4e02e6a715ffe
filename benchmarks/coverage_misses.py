"""Where the intervals of ``bench_coverage.py`` miss: a breakdown of its ``--per-query`` file.

For every (network, n, prior, interval) of the file, over the queries whose truth is not exactly 0 or 1:
coverage and the share of misses with the truth below the interval (``below``: the posterior too high) by

* the truth's size (``truth``: < 0.01, 0.01-0.1, 0.1-0.5, >= 0.5),
* the query's kind (observational, do),
* ``rows``: how many table rows hold the query's evidence or do() value (< 10, 10-99, >= 100).

With ``--cells NET1,NET2 --n N --priors P1,P2 --seeds S``, the same question one level down, with no query
in between: each CPT cell's 90% marginal interval (Beta quantiles of its Dirichlet posterior on the TRUE DAG,
the network's states declared) against the true probability, by how many rows observe the cell's parent
configuration and by the true probability's size (cells whose truth is exactly 0 or 1 apart).

Usage: ``python benchmarks/coverage_misses.py PER_QUERY.csv [--by truth|kind|rows] [--prior P] [--interval I]``
or ``python benchmarks/coverage_misses.py --cells mildew,barley --n 500 --priors bdeu [--seeds 1]``.

``--select DEV1.csv,DEV2.csv`` applies the CPT-prior selection rule of docs/benchmarks.md ("Choosing the CPT
prior") to development runs of ``bench_coverage.py``: per (network, n) cell the interval the run reports
(``averaged`` for a learnt run, ``true`` for a true-DAG one), score = mean |coverage - 0.90| over the cells,
eligible if the mean width ratio to BDeu is at most 1.5, and the winner replaces BDeu only if its score is at
least 0.01 lower; it prints the cells, the scores and the chosen prior (last line).
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

BINS = {"truth": ([0, 0.01, 0.1, 0.5, 1.0], ["<0.01", "0.01-0.1", "0.1-0.5", ">=0.5"]),
        "rows": ([-1, 9, 99, np.inf], ["<10", "10-99", ">=100"])}


def breakdown(frame: pd.DataFrame, by: str) -> pd.DataFrame:
    """Coverage, misses below / above the interval, queries, mean width, per cell and ``by`` group."""
    d = frame[~frame["sure"].astype(bool)].copy()
    d["covered"] = (d["lower"] - 1e-12 <= d["truth"]) & (d["truth"] <= d["upper"] + 1e-12)
    d["below"] = d["truth"] < d["lower"] - 1e-12
    d["above"] = d["truth"] > d["upper"] + 1e-12
    d["width"] = d["upper"] - d["lower"]
    if by in BINS:
        edges, labels = BINS[by]
        d["group"] = pd.cut(d[by], edges, labels=labels, include_lowest=True)
    else:
        d["group"] = d[by]
    keys = ["network", "n", "prior", "interval", "group"]
    out = d.groupby(keys, observed=True).agg(queries=("covered", "size"), coverage=("covered", "mean"),
                                             below=("below", "sum"), above=("above", "sum"),
                                             width=("width", "mean")).reset_index()
    return out.rename(columns={"group": by})


def cell_coverage(name: str, n: int, priors: list[str], seeds: int = 1) -> pd.DataFrame:
    """One row per (data set, prior, CPT cell) of network ``name``'s TRUE DAG: the cell's true probability,
    its parent configuration's row count, whether its 90% marginal interval holds the truth, and the width."""
    import warnings

    from bench_coverage import LEVEL, bundled

    from bnrl.data import forward_sample
    from bnrl.data.discrete import encode_discrete
    from bnrl.models.dirichlet import dirichlet_marginals, prior_concentrations
    from bnrl.models.em import available_counts

    net = bundled(name)
    declared = {v: [str(x) for x in net.get_cpds(v).state_names[v]] for v in net.nodes()}
    tail = (1 - LEVEL) / 2
    parts = []
    for seed in range(seeds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = encode_discrete(forward_sample(net, n, seed=seed), max_states=200, states=declared)
        pos = {c: j for j, c in enumerate(table.columns)}
        for v in net.nodes():
            cpd = net.get_cpds(v)
            parents = list(cpd.variables[1:])  # pgmpy's column order, the last parent fastest, as the counts
            theta = cpd.get_values().T
            k = len(parents)
            counts = available_counts(table.codes[:, [*(pos[p] for p in parents), pos[v]]], k, list(range(k)),
                                      [*(len(declared[p]) for p in parents), len(declared[v])])
            for prior in priors:
                _, lo, hi = dirichlet_marginals(prior_concentrations(counts, prior) + counts, tail, 1 - tail)
                parts.append(pd.DataFrame({"network": name, "n": n, "seed": seed, "prior": prior, "node": v,
                                           "rows": np.repeat(counts.sum(1), theta.shape[1]),
                                           "truth": theta.ravel(), "lower": lo.ravel(), "upper": hi.ravel()}))
    out = pd.concat(parts, ignore_index=True)
    out["covered"] = (out["lower"] - 1e-12 <= out["truth"]) & (out["truth"] <= out["upper"] + 1e-12)
    out["below"] = out["truth"] < out["lower"] - 1e-12
    out["width"] = out["upper"] - out["lower"]
    return out


def cell_breakdown(cells: pd.DataFrame) -> pd.DataFrame:
    """Coverage of the cells whose truth is in (0, 1), by row count of their parent configuration and truth size."""
    d = cells[(cells["truth"] > 1e-12) & (cells["truth"] < 1 - 1e-12)].copy()
    d["rows"] = pd.cut(d["rows"], [-1, 0, 2, 9, 99, np.inf], labels=["0", "1-2", "3-9", "10-99", ">=100"])
    d["truth"] = pd.cut(d["truth"], BINS["truth"][0], labels=BINS["truth"][1], include_lowest=True)
    return d.groupby(["network", "n", "prior", "rows", "truth"], observed=True).agg(
        cells=("covered", "size"), coverage=("covered", "mean"), below=("below", "mean"),
        width=("width", "mean")).reset_index()


TARGET, MAX_WIDTH_RATIO, MARGIN = 0.90, 1.5, 0.01


def select_prior(runs: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """``(scores, chosen)`` by the fixed rule above, from the ``kind == "all"`` rows of the runs."""
    d = runs[(runs["kind"] == "all") & runs["interval"].astype(str).str.lower().isin(["averaged", "true"])].copy()
    base = d[d["prior"] == "bdeu"].set_index(["network", "n"])["width"]
    d["width_ratio"] = d["width"].to_numpy() / base.reindex(pd.MultiIndex.from_frame(d[["network", "n"]])).to_numpy()
    d["error"] = (d["coverage"] - TARGET).abs()
    scores = d.groupby("prior").agg(cells=("error", "size"), score=("error", "mean"), coverage=("coverage", "mean"),
                                    width_ratio=("width_ratio", "mean"))
    eligible = scores[scores["width_ratio"] <= MAX_WIDTH_RATIO]
    best = str(eligible["score"].idxmin())
    chosen = best if eligible.loc[best, "score"] <= scores.loc["bdeu", "score"] - MARGIN else "bdeu"
    return scores, chosen


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("per_query", nargs="?")
    parser.add_argument("--cells", default=None, help="networks whose CPT cells to check on the true DAG")
    parser.add_argument("--n", type=int, default=500)
    parser.add_argument("--priors", default="bdeu")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--select", default=None, help="development runs (csv, comma-separated) to choose a prior from")
    parser.add_argument("--by", choices=("truth", "kind", "rows"), default="truth")
    parser.add_argument("--prior", default=None)
    parser.add_argument("--interval", default=None)
    args = parser.parse_args(argv)
    if args.select:
        runs = pd.concat([pd.read_csv(f, comment="#") for f in args.select.split(",")], ignore_index=True)
        scores, chosen = select_prior(runs)
        cells = runs[(runs["kind"] == "all") & runs["interval"].astype(str).str.lower().isin(["averaged", "true"])]
        print(cells.pivot_table(index=["network", "n"], columns="prior", values="coverage").round(3).to_string())
        print(scores.round(4).to_string())
        print(chosen)
        return
    if args.cells:
        priors = [p for p in args.priors.split(",") if p]
        cells = pd.concat([cell_coverage(name, args.n, priors, args.seeds) for name in args.cells.split(",")])
        table = cell_breakdown(cells)
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        print(cell_breakdown(cells.assign(rows=0)).groupby(["network", "n", "prior"]).apply(
            lambda g: np.average(g["coverage"], weights=g["cells"]), include_groups=False).rename("all cells"))
        return
    if args.per_query is None:
        parser.error("give a --per-query file or --cells")
    frame = pd.read_csv(args.per_query)
    for col in ("prior", "interval"):
        if getattr(args, col) is not None:
            frame = frame[frame[col] == getattr(args, col)]
    print(breakdown(frame, args.by).to_string(index=False, float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
