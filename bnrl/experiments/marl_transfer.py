"""Spread at other team sizes, over several seeds: entity ATMA trained at N = 3 and run at N = 4, 5, 6 without
retraining, beside entity and agent-level ATMA trained at that N and beside a random policy.

:func:`bnrl.experiments.marl.transfer_table` makes that table for one seed (the grid trains its transfer sizes
for its first seed only), so :func:`run_transfer` trains every seed's runs in one grid (``out/seed<S>/runs``,
smallest N first), writes each seed's table (:func:`seed_table`: a run not trained to the end counts as
missing) and :func:`collect_transfer` stacks them into one long frame, one row per (N, column, seed). :func:`summarize_transfer` gives the mean, sd and range over seeds and :func:`plot_transfer` draws the
return per agent against N, one line per column. ``bnrl bench marl_transfer`` runs it (:func:`transfer_benchmark`); ``--ship``
writes the long frame to ``data/results/marl_transfer_spread.csv`` for notebook 06.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bnrl.errors import ConfigError, FileFormatError
from bnrl.experiments.grid import run_grid
from bnrl.experiments.marl import marl_cell, random_returns, run_dir
from bnrl.experiments.shipped import write_shipped
from bnrl.io import atomic_write_frame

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


def transfer_cells(out, seeds=(0, 1), episodes: int = 3000, sizes=(4, 5, 6), env: str = "spread",
                   num_envs: int = 16) -> list[dict]:
    """The study's training cells (:func:`bnrl.experiments.marl.marl_cell`), cheapest team size first and the
    seeds side by side, so that a study cut short has every seed at the small sizes rather than one seed at all."""
    cells = []
    for n in (3, *[int(m) for m in sizes if int(m) != 3]):
        for algo in ALGOS if n == 3 else ALGOS[:-1]:  # the random floor is evaluated, not trained, at N
            cells += [{"algo": algo, "env": env, "seed": int(s), "episodes": int(episodes), "n_agents": n,
                       "root": str(seed_dir(out, s) / "runs"), "num_envs": int(num_envs)} for s in seeds]
    return cells


QUICK = {"seeds": (0,), "episodes": 2, "sizes": (4,), "jobs": 1, "progress": False}
"""The smoke run of ``bnrl bench marl_transfer --quick``."""


def transfer_benchmark(out, **options) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """``bnrl bench marl_transfer``: :func:`run_transfer` (``options``), its long frame written to
    ``out/transfer_seeds.csv``; returns (long, the seed-mean table, :func:`summarize_transfer`)."""
    long = run_transfer(out, **options)
    atomic_write_frame(long, Path(out) / "transfer_seeds.csv", index=False)
    return long, wide_transfer(long), summarize_transfer(long)


def run_transfer(out, seeds=(0, 1), episodes: int = 3000, sizes=(4, 5, 6), env: str = "spread", jobs: int = 2,
                 num_envs: int = 16, progress: bool = True) -> pd.DataFrame:
    """Train every cell of :func:`transfer_cells` in one grid (finished runs are reused, unfinished ones
    resume), write each seed's table to ``out/seed<S>/transfer.csv`` (:func:`seed_table`) and return
    :func:`collect_transfer`'s long frame."""
    seeds = [int(s) for s in seeds]
    if not seeds or not sizes:
        raise ConfigError("the transfer study needs at least one seed and one team size to transfer to")
    run_grid(marl_cell, transfer_cells(out, seeds, episodes, sizes, env, num_envs), out, jobs=jobs,
             progress=progress)
    for seed in seeds:
        atomic_write_frame(seed_table(out, seed, episodes, sizes, env), seed_dir(out, seed) / "transfer.csv",
                           index=False)
    return collect_transfer(out, seeds)


def finished(run: Path, episodes: int) -> bool:
    """Whether a run folder holds a run that trained all ``episodes`` (its ``result.json`` says so)."""
    done = Path(run) / "result.json"
    return done.exists() and json.loads(done.read_text()).get("episodes") == int(episodes)


def batched_returns(run, n_agents: int, episodes: int = 100, seed: int = 1000) -> np.ndarray:
    """Per-episode return (mean per agent) of a trained ATMA run's actor with ``n_agents`` agents, actions
    sampled as :func:`bnrl.marl.atma.evaluate` does, all ``episodes`` side by side in
    :class:`bnrl.envs.batched.BatchedMPE` (mpe2's physics and rewards, tested equal; its own draw of start
    states): seconds where mpe2 one world at a time takes minutes under load. No learning."""
    import torch

    from bnrl.envs.batched import BatchedMPE  # deferred: loads gymnasium, scipy and torch
    from bnrl.marl.actions import sample_actions  # deferred: loads gymnasium, pettingzoo, scipy and torch
    from bnrl.marl.atma import load_policy  # deferred: loads gymnasium, pettingzoo, scipy and torch
    from bnrl.marl.rollouts import batched_rollout  # deferred: loads gymnasium, pettingzoo, scipy and torch

    policy, meta, cfg = load_policy(run, n_agents=n_agents)
    if cfg.hidden_prior is not None:
        raise ConfigError(f"{run} was trained with hidden factors; evaluate it with bnrl.marl.atma.evaluate")
    torch.manual_seed(seed)
    worlds = BatchedMPE(meta["env"], meta["n_agents"], int(episodes), seed=int(seed), max_cycles=cfg.max_cycles)
    return batched_rollout(worlds, lambda obs: sample_actions(policy(obs.numpy())), cfg.max_cycles)


def seed_table(out, seed: int, episodes: int, sizes=(4, 5, 6), env: str = "spread", eval_episodes: int = 100,
               eval_seed: int = 1000) -> pd.DataFrame:
    """One seed's table (:func:`bnrl.experiments.marl.transfer_table`'s columns): entity ATMA trained at N=3
    run at each N, each ATMA trained at that N, random. A run that has not trained all ``episodes`` counts as
    missing (NaN), never as trained, so a study cut short says what it lacks."""
    root = seed_dir(out, seed) / "runs"

    def score(run: Path, n: int) -> float:
        if not finished(run, episodes):
            return float("nan")
        return float(batched_returns(run, n, eval_episodes, eval_seed).mean())

    rows = []
    for n in (3, *[int(m) for m in sizes if int(m) != 3]):
        row = {"env": env, "n_agents": n,
               "atma_entity_transferred": score(run_dir(root, "atma_entity", env, 3, seed), n)}
        for algo in ALGOS[:-1]:
            row[f"{algo}_trained_at_n"] = score(run_dir(root, algo, env, n, seed), n)
        row["random"] = float(random_returns(env, eval_episodes, eval_seed, n).mean())
        rows.append(row)
    return pd.DataFrame(rows)


def collect_transfer(out, seeds) -> pd.DataFrame:
    """The seeds' ``transfer.csv`` as one long frame: ``env, n_agents, column, seed, return`` (``column`` one
    of :data:`COLUMNS`; NaN returns, where a network cannot run at a size, are dropped)."""
    parts = []
    for seed in seeds:
        path = seed_dir(out, seed) / "transfer.csv"
        if not path.exists():
            raise FileFormatError(f"no {path}: run the transfer study for seed {seed} first (run_transfer)")
        parts.append(transfer_long(pd.read_csv(path), seed, str(path)))
    return pd.concat(parts, ignore_index=True).sort_values(["env", "n_agents", "column", "seed"], ignore_index=True)


def transfer_long(table: pd.DataFrame, seed: int = 0, name: str = "the transfer table") -> pd.DataFrame:
    """One seed's :func:`bnrl.experiments.marl.transfer_table` (with ``algos=("atma_entity", "atma_agent")``)
    as :func:`collect_transfer`'s long frame."""
    missing = [c for c in ("env", "n_agents", *COLUMNS) if c not in table]
    if missing:
        raise FileFormatError(f"{name} lacks the columns {missing}; it was made with other algorithms than "
                              f"{','.join(ALGOS)}")
    long = table.melt(id_vars=["env", "n_agents"], value_vars=list(COLUMNS), var_name="column", value_name="return")
    return long.assign(seed=int(seed)).dropna(subset=["return"])[["env", "n_agents", "column", "seed", "return"]]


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


def describe_transfer(long: pd.DataFrame, env: str = "spread") -> str:
    """One sentence per moved size: the transferred policy's seed-mean return beside each policy trained at that
    N and random ("not trained" where a study cut short lacks the run), for a notebook's claim."""
    summary = summarize_transfer(long)
    means = summary[summary.env == env].pivot_table(index="n_agents", columns="column", values="mean")
    seeds = summary[summary.env == env].pivot_table(index="n_agents", columns="column", values="seeds")

    def value(n: int, column: str) -> str:
        if column not in means or pd.isna(means.loc[n, column]):
            return "not trained"
        k = int(seeds.loc[n, column])
        return f"{means.loc[n, column]:.2f} ({k} seed{'s' * (k > 1)})"

    moved = [n for n in means.index if n != 3 and "atma_entity_transferred" in means]
    return "; ".join(f"N={n}: trained at N=3 {value(n, 'atma_entity_transferred')}, entity trained at N "
                     f"{value(n, 'atma_entity_trained_at_n')}, agent-level trained at N "
                     f"{value(n, 'atma_agent_trained_at_n')}, random {value(n, 'random')}" for n in moved)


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


def ship_transfer(out, seeds, command: str, root=None, note: str | None = None) -> Path:
    """Write :func:`collect_transfer`'s frame to ``data/results/marl_transfer_spread.csv`` with its command
    (and ``note``, e.g. which runs a study cut short lacks)."""
    return write_shipped(collect_transfer(out, seeds), SHIPPED, command, root, note=note)


def _check_long(long: pd.DataFrame) -> None:
    need = {"env", "n_agents", "column", "seed", "return"}
    if not isinstance(long, pd.DataFrame) or not need <= set(long.columns):
        raise ConfigError(f"expected collect_transfer's long frame with columns {sorted(need)}, got "
                          f"{list(getattr(long, 'columns', []))}")
