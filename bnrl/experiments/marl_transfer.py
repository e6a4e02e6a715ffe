"""Spread at other team sizes, over several seeds: entity ATMA trained at N = 3 and run at N = 4, 5, 6 without
retraining, beside entity and agent-level ATMA trained at that N and beside a random policy (issue 13).

:func:`bnrl.experiments.marl.transfer_table` makes that table for one seed (the grid trains its transfer sizes
for its first seed only), so :func:`run_transfer` runs one grid per seed, ``out/seed<S>/``, and
:func:`collect_transfer` stacks their ``transfer.csv`` files into one long frame, one row per (N, column,
seed). :func:`summarize_transfer` gives the mean, sd and range over seeds and :func:`plot_transfer` draws the
return per agent against N, one line per column. ``bnrl bench marl-transfer`` / ``benchmarks/bench_marl_transfer.py``
run it; ``--ship`` writes the long frame to ``data/results/marl_transfer_spread.csv`` for notebook 06.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from bnrl.errors import ConfigError, FileFormatError

COLUMNS = {"atma_entity_transferred": "entity ATMA trained at N=3",
           "atma_entity_trained_at_n": "entity ATMA trained at N",
           "atma_agent_trained_at_n": "agent-level ATMA trained at N",
           "random": "random"}
"""The table's columns (``transfer.csv``'s names) -> their legend labels."""
ALGOS = ("atma_entity", "atma_agent", "random")
SHIPPED = "marl_transfer_spread"
"""The shipped file's stem: ``data/results/marl_transfer_spread.csv``."""


def seed_dir(out, seed: int) -> Path:
    """The grid folder of one seed."""
    return Path(out) / f"seed{int(seed)}"


def run_transfer(out, seeds=(0, 1), episodes: int = 3000, sizes=(4, 5, 6), env: str = "spread", jobs: int = 2,
                 num_envs: int = 16, progress: bool = True) -> pd.DataFrame:
    """Train every cell (``ALGOS`` at N = 3 and at each of ``sizes``, one grid per seed) and return
    :func:`collect_transfer`'s long frame. Finished runs are reused and unfinished ones resume (the grid's)."""
    from bnrl.experiments.marl import run_marl_benchmark

    seeds = [int(s) for s in seeds]
    if not seeds or not sizes:
        raise ConfigError("the transfer study needs at least one seed and one team size to transfer to")
    for seed in seeds:
        run_marl_benchmark(seed_dir(out, seed), algos=ALGOS, envs=(env,), seeds=(seed,), episodes=episodes,
                           jobs=jobs, progress=progress, transfer_sizes=tuple(int(m) for m in sizes),
                           num_envs=num_envs)
    return collect_transfer(out, seeds)


def collect_transfer(out, seeds) -> pd.DataFrame:
    """The seeds' ``transfer.csv`` as one long frame: ``env, n_agents, column, seed, return`` (``column`` one
    of :data:`COLUMNS`; NaN returns, where a network cannot run at a size, are dropped)."""
    parts = []
    for seed in seeds:
        path = seed_dir(out, seed) / "transfer.csv"
        if not path.exists():
            raise FileFormatError(f"no {path}: run the transfer study for seed {seed} first (run_transfer)")
        table = pd.read_csv(path)
        missing = [c for c in COLUMNS if c not in table]
        if missing:
            raise FileFormatError(f"{path} lacks the columns {missing}; it was made with other --algos than "
                                  f"{','.join(ALGOS)}")
        long = table.melt(id_vars=["env", "n_agents"], value_vars=list(COLUMNS), var_name="column",
                          value_name="return")
        parts.append(long.assign(seed=int(seed)))
    frame = pd.concat(parts, ignore_index=True).dropna(subset=["return"])
    return frame[["env", "n_agents", "column", "seed", "return"]].sort_values(["env", "n_agents", "column", "seed"],
                                                                               ignore_index=True)


def summarize_transfer(long: pd.DataFrame) -> pd.DataFrame:
    """Per (env, N, column): the mean, sd (ddof 1; 0 for one seed), min, max and number of seeds, with the
    share of the gap from random to entity ATMA trained at N that the transferred policy closes (``closed``)."""
    _check_long(long)
    g = long.groupby(["env", "n_agents", "column"])["return"]
    summary = pd.DataFrame({"mean": g.mean(), "sd": g.std(ddof=1).fillna(0.0), "min": g.min(), "max": g.max(),
                            "seeds": g.size()}).reset_index()
    mean = summary.pivot_table(index=["env", "n_agents"], columns="column", values="mean")
    if {"atma_entity_transferred", "atma_entity_trained_at_n", "random"} <= set(mean.columns):
        closed = ((mean.atma_entity_transferred - mean.random)
                  / (mean.atma_entity_trained_at_n - mean.random)).rename("closed").reset_index()
        summary = summary.merge(closed.assign(column="atma_entity_transferred"), how="left")
    return summary


def wide_transfer(long: pd.DataFrame) -> pd.DataFrame:
    """The seed-mean table in the issue's layout: one row per (env, N), one column per :data:`COLUMNS` entry."""
    _check_long(long)
    table = long.pivot_table(index=["env", "n_agents"], columns="column", values="return", aggfunc="mean")
    return table[[c for c in COLUMNS if c in table]].reset_index().rename_axis(columns=None)


def plot_transfer(long: pd.DataFrame, env: str = "spread", ax=None, title: str | None = None):
    """Return per agent against team size N, one line per column (seed mean; the bars span the seeds' min
    to max). Returns the Axes."""
    import matplotlib.pyplot as plt

    summary = summarize_transfer(long)
    part = summary[summary.env == env]
    if part.empty:
        raise ConfigError(f"the transfer frame has no rows for env={env!r}; it has {sorted(summary.env.unique())}")
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    for column, label in COLUMNS.items():
        rows = part[part.column == column].sort_values("n_agents")
        if rows.empty:
            continue
        seeds = int(rows.seeds.max())
        ax.errorbar(rows.n_agents, rows["mean"], yerr=[rows["mean"] - rows["min"], rows["max"] - rows["mean"]],
                    marker="o", capsize=3, label=f"{label} ({seeds} seed{'s' * (seeds > 1)})")
    ax.set_xticks(sorted(part.n_agents.unique()))
    ax.set_xlabel("team size N")
    ax.set_ylabel("return per agent (100 eval. episodes)")
    ax.set_title(title or f"{env}: trained at N=3, run at N")
    ax.legend(fontsize=8)
    return ax


def ship_transfer(out, seeds, command: str, root=None) -> Path:
    """Write :func:`collect_transfer`'s frame to ``data/results/marl_transfer_spread.csv`` with its command."""
    from bnrl.experiments.shipped import write_shipped

    return write_shipped(collect_transfer(out, seeds), SHIPPED, command, root)


def _check_long(long: pd.DataFrame) -> None:
    need = {"env", "n_agents", "column", "seed", "return"}
    if not isinstance(long, pd.DataFrame) or not need <= set(long.columns):
        raise ConfigError(f"expected collect_transfer's long frame with columns {sorted(need)}, got "
                          f"{list(getattr(long, 'columns', []))}")
