"""Where the intervals of ``bench_coverage.py`` miss: a breakdown of its ``--per-query`` file.

For every (network, n, prior, interval) of the file, over the queries whose truth is not exactly 0 or 1:
coverage and the share of misses with the truth below the interval (``below``: the posterior too high) by

* the truth's size (``truth``: < 0.01, 0.01-0.1, 0.1-0.5, >= 0.5),
* the query's kind (observational, do),
* ``rows``: how many table rows hold the query's evidence or do() value (< 10, 10-99, >= 100).

Usage: ``python benchmarks/coverage_misses.py PER_QUERY.csv [--by truth|kind|rows] [--prior P] [--interval I]``.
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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("per_query")
    parser.add_argument("--by", choices=("truth", "kind", "rows"), default="truth")
    parser.add_argument("--prior", default=None)
    parser.add_argument("--interval", default=None)
    args = parser.parse_args(argv)
    frame = pd.read_csv(args.per_query)
    for col in ("prior", "interval"):
        if getattr(args, col) is not None:
            frame = frame[frame[col] == getattr(args, col)]
    print(breakdown(frame, args.by).to_string(index=False, float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
