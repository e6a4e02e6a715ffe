"""The Sec 3.4 control-loop benchmark: one cell, the grid, and its summary.

``control_cell({"policy", "fault", "controller", "seed", ...})`` runs :func:`bnrl.control.run_control` on
spread with faulty actuators and reduces it to the last ``tail`` episodes' return and on-target rate, and
the final posterior fault estimates against the truth. ``policy`` is ``"landmark"`` (the scripted team) or a
trained ATMA run folder. :func:`run_control_benchmark` runs the grid through
:func:`bnrl.experiments.run_grid` (resumable, atomic) and :func:`summarize_control` measures every
controller against the two peers of the same run: ``gap_closed = (R - R_none) / (R_oracle - R_none)`` on
the last episodes, and ``regret_per_episode`` (the oracle's mean return over all episodes minus the
controller's: what learning the fault cost).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_names
from bnrl.experiments import grid, run_grid
from bnrl.io import atomic_write_frame

#: Fault settings of the benchmark: one probability for every agent, or one per agent ("mixed").
FAULTS: dict[str, tuple[float, ...]] = {
    "0.0": (0.0, 0.0, 0.0),
    "0.3": (0.3, 0.3, 0.3),
    "0.6": (0.6, 0.6, 0.6),
    "0.9": (0.9, 0.9, 0.9),
    "mixed": (0.1, 0.5, 0.9),
}


def control_cell(cell: dict) -> dict:
    """One run of the loop; returns ``return_tail`` (last ``tail`` episodes), ``return_all`` (every
    episode, learning included), ``on_target_tail, readable`` and, for the learning
    controllers, ``fault_abs_error`` (mean over agents) and ``fault_covered`` (share of agents whose final
    credible interval holds the true probability)."""
    from bnrl.control import (  # deferred: loads gymnasium, pettingzoo, scipy and torch
        atma_policy,
        run_control,
    )

    check_choice("fault", cell["fault"], FAULTS, hint="a fault setting of bnrl.experiments.control.FAULTS")
    truth = FAULTS[cell["fault"]]
    policy = None if cell["policy"] == "landmark" else atma_policy(cell["policy"])
    frame = run_control(policy=policy, fault_prob=truth, n_agents=len(truth), controller=cell["controller"],
                        episodes=int(cell.get("episodes", 200)), seed=int(cell["seed"]))
    tail = frame.iloc[-int(cell.get("tail", 50)):]
    out = {"return_tail": float(tail["return"].mean()), "return_all": float(frame["return"].mean()),
           "on_target_tail": float(tail["on_target"].mean()), "readable": float(frame["readable"].mean())}
    end = frame.iloc[-1]
    agents = [f"agent_{i}" for i in range(len(truth))]
    means = np.array([end[f"fault_mean_{a}"] for a in agents], dtype=float)
    lower = np.array([end[f"fault_lower_{a}"] for a in agents], dtype=float)
    upper = np.array([end[f"fault_upper_{a}"] for a in agents], dtype=float)
    p = np.asarray(truth)
    out["fault_abs_error"] = float(np.abs(means - p).mean()) if np.isfinite(means).all() else float("nan")
    out["fault_covered"] = float(((lower <= p) & (p <= upper)).mean()) if np.isfinite(means).all() else float("nan")
    return out


#: Team policies the benchmark knows by name (besides a trained ATMA run folder).
POLICIES = ("landmark", "atma")


def benchmark_policies(names, out, atma_episodes: int = 5000, progress: bool = True) -> list[str]:
    """The grid's ``policy`` values for ``names``: ``"landmark"`` as is; ``"atma"`` trained on the fault-free
    spread for ``atma_episodes`` into ``out/atma_spread_<episodes>`` (resumed if a run is there)."""
    from bnrl.marl.atma import ATMAConfig, train  # deferred: loads gymnasium, pettingzoo, scipy and torch

    check_names("policy name(s)", names, POLICIES)
    policies = []
    for name in names:
        if name == "atma":
            run = Path(out) / f"atma_spread_{atma_episodes}"
            train(ATMAConfig(env="spread", episodes=atma_episodes, seed=0, out=str(run), progress=progress))
            policies.append(str(run))
        else:
            policies.append(name)
    return policies


QUICK = {"policies": ("landmark",), "faults": ("0.3",), "seeds": (0,), "episodes": 2, "jobs": 1}
"""The smoke run of ``bnrl bench control --quick``."""


def control_benchmark(out, policies=POLICIES, faults=tuple(FAULTS), seeds=(0, 1, 2), episodes: int = 200,
                      atma_episodes: int = 5000, jobs: int = 2, backend: str = "local", progress: bool = True):
    """``bnrl bench control``: the policies of ``policies`` (``atma`` trained on the fault-free task for
    ``atma_episodes`` first, :func:`benchmark_policies`) under every fault, controller and seed
    (:func:`run_control_benchmark`); returns (results, summary), the summary's ATMA run named ``atma``."""
    runs = benchmark_policies(list(policies), out, atma_episodes, progress=progress)
    frame, summary = run_control_benchmark(out, runs, list(faults), seeds=seeds, episodes=episodes, jobs=jobs,
                                           backend=backend, progress=progress)
    summary["policy"] = summary["policy"].map(lambda p: "atma" if "atma" in p else p)
    return frame, summary


def run_control_benchmark(out, policies, faults=tuple(FAULTS), controllers=None, seeds=(0, 1, 2),
                          episodes: int = 200, jobs: int = 2, backend: str = "local", progress: bool = True):
    """Every policy x fault x controller x seed cell (resumable under ``out``); returns (results, summary)."""
    from bnrl.control import CONTROLLERS  # deferred: loads gymnasium, pettingzoo, scipy and torch

    controllers = list(controllers or CONTROLLERS)
    cells = [{**c, "episodes": episodes} for c in grid(policy=[str(p) for p in policies], fault=list(faults),
                                                       controller=controllers, seed=list(seeds))]
    frame = run_grid(control_cell, cells, Path(out), jobs=jobs, backend=backend, progress=progress)
    summary = summarize_control(frame)
    atomic_write_frame(frame, Path(out) / "results.csv", index=False)
    atomic_write_frame(summary, Path(out) / "summary.csv", index=False)
    return frame, summary


def summarize_control(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (policy, fault, controller): mean tail return and on-target rate over seeds, and the share of the
    none-to-oracle return gap that the controller closes (peers from the same run and seeds)."""
    keys = ["policy", "fault", "controller"]
    table = frame.groupby(keys, sort=False).agg(
        return_tail=("return_tail", "mean"), return_sd=("return_tail", "std"), return_all=("return_all", "mean"),
        on_target=("on_target_tail", "mean"), fault_abs_error=("fault_abs_error", "mean"),
        fault_covered=("fault_covered", "mean"), seeds=("seed", "nunique")).reset_index()
    peers = table.pivot_table(index=["policy", "fault"], columns="controller", values="return_tail")
    rows = []
    for r in table.itertuples(index=False):
        none = peers.loc[(r.policy, r.fault)].get("none", np.nan)
        oracle = peers.loc[(r.policy, r.fault)].get("oracle", np.nan)
        gap = oracle - none
        rows.append((r.return_tail - none) / gap if abs(gap) > 1e-9 else np.nan)
    table["gap_closed"] = rows
    # the price of learning: the oracle's mean return over all episodes minus the controller's
    oracle_all = table[table.controller == "oracle"].set_index(["policy", "fault"])["return_all"]
    table["regret_per_episode"] = [oracle_all.get((r.policy, r.fault), np.nan) - r.return_all
                                   for r in table.itertuples(index=False)]
    return table
