"""PSRL's hierarchical river prior: the NUTS chain beside the importance sampler, and the independent prior.

RiverSwim (Osband, Russo & Van Roy 2013), 500 episodes of 20 steps, ``--seeds`` seeds, in one run:

* ``psrl``: the independent conjugate prior (the reference);
* ``psrl_hier``: the hierarchical prior by one NUTS chain, continued when the data have doubled
  (:mod:`bnrl.models.river_prior`; the sampler whose SBC fails);
* ``psrl_hier_is``: the same prior by the conditional-Laplace importance sampler, a fresh fit every episode
  (:mod:`bnrl.models.river_importance`).

Per agent: regret after the run, realised and expected (``V* - V^pi`` of each episode's policy), mean and
standard error over seeds; CPU seconds per episode (``time.process_time``, after an untimed two-episode run that pays the imports); for the
hierarchical agents, over every fit whose R-hat and ESS were measured: the median of the worst-parameter R-hat
and of the smallest bulk ESS, and (importance sampler) the largest Pareto k-hat and the smallest weights' ESS of
every fit. Cells run through :func:`bnrl.experiments.run_grid` (resumable under ``--work``). Writes
``benchmarks/results/river_sampler.csv``; ``--ship`` also writes ``data/results/river_sampler.csv``.
Usage: ``python benchmarks/bench_river_sampler.py [--seeds 20] [--episodes 500] [--jobs 1] [--quick]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _results import command_line, results_dir  # benchmarks/_results.py

AGENTS = ("psrl", "psrl_hier", "psrl_hier_is")


def river_cell(cell: dict) -> dict:
    """One run of one agent; its regret, CPU time and (hierarchical agents) the fits' diagnostics."""
    import warnings

    import torch

    from bnrl.experiments.bayesrl import run_bayesrl

    torch.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the NUTS agent's convergence warning is what this measures
        run_bayesrl("riverswim", cell["agent"], 2, int(cell["seed"]))  # imports and first calls, untimed
        start = time.process_time()
        log, agent = run_bayesrl("riverswim", cell["agent"], int(cell["episodes"]), int(cell["seed"]),
                                 return_agent=True)
    seconds = time.process_time() - start
    out = {"regret": float(log["regret"].iloc[-1]), "expected_regret": float(log["expected_regret"].iloc[-1]),
           "cpu_seconds_per_episode": seconds / int(cell["episodes"])}
    if hasattr(agent.dynamics, "fits_"):
        diag = agent.dynamics.diagnostics()
        measured = diag.dropna(subset=["max_r_hat"])
        if cell["agent"] == "psrl_hier":
            measured = measured.iloc[1:]  # the continued fits (the first is a full NUTS run)
        out.update(fits=len(diag), measured_fits=len(measured),
                   rhat_worst_median=float(measured["max_r_hat"].median()),
                   ess_bulk_min_median=float(measured["min_ess_bulk"].median()),
                   fit_seconds_per_episode=float(diag["seconds"].sum()) / int(cell["episodes"]))
        if "max_khat" in diag:
            out.update(khat_max=float(diag["max_khat"].max()), ess_weights_min=float(diag["min_ess_weights"].min()))
    return out


def summarize(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for agent, part in frame.groupby("agent", sort=False):
        n = len(part)
        row = {"agent": agent, "seeds": n}
        for col in ("regret", "expected_regret"):
            row[f"{col}_mean"] = float(part[col].mean())
            row[f"{col}_se"] = float(part[col].std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
        row["cpu_ms_per_episode"] = 1000 * float(part["cpu_seconds_per_episode"].mean())
        for col in ("rhat_worst_median", "ess_bulk_min_median", "khat_max", "ess_weights_min", "fit_seconds_per_episode"):
            if col in part:
                vals = part[col].dropna()
                agg = {"khat_max": np.max, "ess_weights_min": np.min}.get(col, np.median)
                row[col] = float(agg(vals)) if len(vals) else float("nan")
        rows.append(row)
    table = pd.DataFrame(rows)
    psrl_ms = table.set_index("agent")["cpu_ms_per_episode"].get("psrl", np.nan)
    table["cpu_over_psrl"] = table["cpu_ms_per_episode"] / psrl_ms
    return table


def main(argv=None) -> None:
    from bnrl.experiments import grid, run_grid
    from bnrl.io import atomic_write_frame

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="2 seeds, 10 episodes: a smoke test")
    parser.add_argument("--work", type=Path, default=None, help="cells folder (default results/river_sampler_cells)")
    parser.add_argument("--out", type=Path, default=None, help="results folder (default results/)")
    parser.add_argument("--ship", action="store_true", help="also write data/results/river_sampler.csv")
    args = parser.parse_args(argv)
    args.out = args.out or results_dir(args.quick)
    args.work = args.work or args.out / "river_sampler_cells"
    seeds, episodes = (2, 10) if args.quick else (args.seeds, args.episodes)
    cells = [{**c, "episodes": episodes} for c in grid(agent=list(AGENTS), seed=list(range(seeds)))]
    frame = run_grid(river_cell, cells, args.work / ("quick" if args.quick else "full"), jobs=args.jobs)
    table = summarize(frame)
    name = "river_sampler_quick" if args.quick else "river_sampler"
    atomic_write_frame(table, args.out / f"{name}.csv", index=False)
    if args.ship:
        from bnrl.experiments.shipped import write_shipped

        print(f"wrote {write_shipped(table, 'river_sampler', command_line(__file__, parser, args))}")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


if __name__ == "__main__":
    main()
