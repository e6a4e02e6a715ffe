"""Bayesian RL on RiverSwim and DeepSea: regret of PSRL, its hierarchical prior, RLSVI, UCRL2, Q-learning, oracle.

RiverSwim (Osband, Russo & Van Roy 2013, Table 1): cumulative regret after 10,000 steps (500 episodes of 20),
20 seeds for every agent, mean and standard error, realised (``V* - return``, the log's ``regret``) and
expected (``V* - V^pi`` of each episode's policy, ``expected_regret``: same mean, far less noise). Published
beside it: PSRL 68.8, UCRL2 1,260. Epsilon-greedy Q-learning is first tuned on a grid of epsilon x step size
(5 seeds; the grid is written out) and run at the best cell. Also timed: the whole agent grid (wall time,
reported only when this call ran every cell), each agent's cost per episode, and bnrl's PSRL against a plain
NumPy PSRL loop written below, run in the same process, interleaved, as the median of repeated ratios.

The hierarchical prior's NUTS chain is continued when the data have doubled (the default); the same agent
continuing its chain every episode (``refit_every=1``, ``--hier-reference-seeds`` seeds) is the reference
that measures what the schedule costs in regret.

DeepSea (bsuite): N = 10, 20, 30; the learning time is the first episode at which the running share of bad
episodes falls below 0.8 (bsuite's ``find_solution``), for PSRL and RLSVI (1,000 episodes) and tuned
Q-learning (10,000).

:func:`bayesrl_benchmark` (``bnrl bench bayesrl``) writes ``OUT/bayesrl.csv`` (one row per figure, with its
target and peer), ``bayesrl_riverswim.csv`` (per agent), ``bayesrl_qlearning_grid.csv``, ``bayesrl_deepsea.csv``
and the cells under ``OUT/bayesrl_grid/`` (resumable). ``quick`` runs a tiny version for the smoke test.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from bnrl.checks import check_int
from bnrl.envs.deepsea import solve_episode
from bnrl.envs.riverswim import riverswim_mdp
from bnrl.experiments.bayesrl import run_bayesrl
from bnrl.experiments.grid import cell_key, run_grid
from bnrl.experiments.shipped import write_shipped
from bnrl.io import atomic_write_frame

__all__ = ["EPSILONS", "PUBLISHED", "STEP_SIZES", "bayesrl_benchmark", "numpy_psrl", "run_cell"]

PUBLISHED = {"psrl": 68.8, "ucrl2": 1260.0}
EPSILONS = (0.01, 0.05, 0.1, 0.2)
STEP_SIZES = (0.05, 0.1, 0.3, 0.5)


def run_cell(cell: dict) -> dict:
    """One run: ``cell`` names env, agent, episodes, seed, size and Q-learning's epsilon / step size."""
    import torch

    torch.set_num_threads(1)
    opts = {}
    if cell["agent"] == "qlearning":
        opts = {"epsilon": cell["epsilon"], "step_size": cell["step_size"]}
    if cell.get("refit_every"):  # the hierarchical prior's per-episode reference
        opts = {"refit_every": cell["refit_every"], "refit_burn_in": 0, "refit_num_samples": 1}
    start, cpu_start = time.perf_counter(), time.process_time()
    log, agent = run_bayesrl(cell["env"], cell["agent"], cell["episodes"], cell["seed"], size=cell["size"],
                             agent_options=opts, return_agent=True)
    seconds, process_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    out = {"final_regret": float(log["regret"].iloc[-1]), "final_expected_regret": float(log["expected_regret"].iloc[-1]),
           "seconds": seconds, "seconds_per_episode": seconds / cell["episodes"], "process_seconds": process_seconds}
    if cell["agent"] == "psrl_hier":  # ArviZ's split R-hat and bulk ESS of every NUTS fit of the run
        diag = agent.dynamics.diagnostics()
        first, refits = diag.iloc[0], diag.iloc[1:].dropna()  # NaN: a fit of under 8 draws
        out.update(fits=len(diag), first_fit_draws=int(first["draws"]), first_fit_max_r_hat=first["max_r_hat"],
                   first_fit_min_ess=first["min_ess_bulk"], refit_draws=float(refits["draws"].median()),
                   refit_max_r_hat_median=float(refits["max_r_hat"].median()),
                   refit_min_ess_median=float(refits["min_ess_bulk"].median()),
                   fit_seconds=float(diag["seconds"].sum()))
    if cell["env"] == "deepsea":
        solved = solve_episode(log["bad_episode"])
        out["learning_time"] = float("nan") if solved is None else float(solved)
        out["final_bad_share"] = float(log["bad_episode"].mean())
    return out


def numpy_psrl(seed: int, episodes: int) -> float:
    """A plain NumPy PSRL on RiverSwim (the timing peer): same prior, same planning, no bnrl code."""

    mdp = riverswim_mdp()
    P_true, R_true, H = mdp.P, mdp.R, mdp.horizon
    S, A = R_true.shape
    rng = np.random.default_rng(seed)
    counts = np.zeros((S, A, S))
    n, rsum, rsq = np.zeros((S, A)), np.zeros((S, A)), np.zeros((S, A))
    cum = np.cumsum(P_true, -1)
    regret, v_star = 0.0, mdp.optimal_value
    for _ in range(episodes):
        g = rng.standard_gamma(1.0 / S + counts)
        P = g / g.sum(-1, keepdims=True)
        kappa = 1.0 + n
        mu = rsum / kappa
        shape = 1.0 + n / 2
        rate = 0.1 + 0.5 * np.maximum(rsq - kappa * mu**2, 0.0)
        tau = rng.gamma(shape, 1.0 / rate)
        R = mu + rng.standard_normal((S, A)) / np.sqrt(kappa * tau)
        V = np.zeros(S)
        pol = np.zeros((H, S), dtype=int)
        for h in range(H - 1, -1, -1):
            Q = R + P @ V
            pol[h] = Q.argmax(1)
            V = Q.max(1)
        s, total = 0, 0.0
        for h in range(H):
            a = pol[h, s]
            r = R_true[s, a]
            s2 = min(int(np.searchsorted(cum[s, a], rng.random(), side="right")), S - 1)
            counts[s, a, s2] += 1
            n[s, a] += 1
            rsum[s, a] += r
            rsq[s, a] += r * r
            total += r
            s = s2
        regret += v_star - total
    return regret


def _mean_se(x: pd.Series) -> tuple[float, float]:
    x = x.dropna()
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def bayesrl_benchmark(out, quick: bool = False, seeds: int = 20, deepsea_seeds: int = 1, hier_reference_seeds: int = 3,
                      ratio_repeats: int = 7, jobs: int = 2, backend: str = "local", deepsea_sizes=(10, 20, 30),
                      hier: bool = True, command: str | None = None) -> dict[str, pd.DataFrame]:
    """The whole benchmark (module docstring) under ``out``; returns its tables by name (``figures``,
    ``riverswim``, ``qlearning_grid``, ``deepsea``). ``seeds``: RiverSwim seeds per agent; ``deepsea_seeds``:
    seeds per agent and DeepSea size; ``hier_reference_seeds``: seeds of the hierarchical prior continuing its
    chain every episode (0: leave out); ``ratio_repeats``: repeats of the PSRL-vs-NumPy timing (the median
    ratio is reported); ``hier=False`` leaves out PSRL with the hierarchical prior. With ``command`` (the
    command line that ran it) a full run also writes the summaries to ``data/results/``
    (:mod:`bnrl.experiments.shipped`) for the notebook."""
    check_int("seeds", seeds, minimum=1)
    check_int("jobs", jobs, minimum=1)
    q, out = quick, Path(out)
    seeds = list(range(2 if q else seeds))
    episodes = 12 if q else 500  # quick: 240 steps, so the hierarchical prior's chain is fitted and continued
    folder = out / ("bayesrl_grid_quick" if q else "bayesrl_grid")
    base = {"env": "riverswim", "episodes": episodes, "size": 0, "epsilon": 0.0, "step_size": 0.0}

    # 1. tune Q-learning's epsilon and step size (5 seeds), report the grid
    tune = [dict(base, agent="qlearning", seed=s, epsilon=e, step_size=a)
            for e in (EPSILONS[:2] if q else EPSILONS) for a in (STEP_SIZES[:2] if q else STEP_SIZES)
            for s in seeds[:5]]
    before = {f.stem for f in (folder / "cells").glob("*.json")}  # cells finished by an earlier call
    tuned = run_grid(run_cell, tune, folder, backend=backend, jobs=jobs, progress=not q)
    qgrid = tuned.groupby(["epsilon", "step_size"])["final_regret"].agg(["mean", "sem"]).reset_index()
    atomic_write_frame(qgrid, out / "bayesrl_qlearning_grid.csv", index=False)
    best = qgrid.loc[qgrid["mean"].idxmin()]
    eps, step = float(best["epsilon"]), float(best["step_size"])

    # 2. RiverSwim: every agent x seed, timed as a whole
    agents = ["oracle", "psrl", "ucrl2", "rlsvi", "qlearning"] + (["psrl_hier"] if hier else [])
    cells = [dict(base, agent=a, seed=s, **({"epsilon": eps, "step_size": step} if a == "qlearning" else {}))
             for a in agents for s in seeds]
    # cells finished by an earlier call (the tuning grid above shares tuned Q-learning's first seeds: not those)
    tuned_keys = {cell_key(c) for c in tune}
    cached = sum(key in before and key not in tuned_keys for key in map(cell_key, cells))
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    river = run_grid(run_cell, cells, folder, backend=backend, jobs=jobs, progress=not q)
    grid_seconds = time.perf_counter() - start if cached == 0 else float("nan")
    load_after = os.getloadavg()[0]
    hier_ref = pd.DataFrame()
    if "psrl_hier" in agents and hier_reference_seeds > 0:
        ref_cells = [dict(base, agent="psrl_hier", seed=s, refit_every=1) for s in seeds[:hier_reference_seeds]]
        hier_ref = run_grid(run_cell, ref_cells, folder, backend=backend, jobs=jobs, progress=not q)
    rows = []
    for a in agents:
        part = river[river["agent"] == a]
        m, se = _mean_se(part["final_regret"])
        me, see = _mean_se(part["final_expected_regret"])
        rows.append({"agent": a, "seeds": len(part), "regret_mean": m, "regret_se": se, "expected_regret_mean": me,
                     "expected_regret_se": see, "published": PUBLISHED.get(a, float("nan")),
                     "cpu_seconds": part["seconds"].sum(), "ms_per_episode": 1e3 * part["seconds_per_episode"].mean()})
    if len(hier_ref):
        m, se = _mean_se(hier_ref["final_regret"])
        me, see = _mean_se(hier_ref["final_expected_regret"])
        rows.append({"agent": "psrl_hier_every_episode", "seeds": len(hier_ref), "regret_mean": m, "regret_se": se,
                     "expected_regret_mean": me, "expected_regret_se": see, "published": float("nan"),
                     "cpu_seconds": hier_ref["seconds"].sum(),
                     "ms_per_episode": 1e3 * hier_ref["seconds_per_episode"].mean()})
    per_agent = pd.DataFrame(rows).set_index("agent")
    atomic_write_frame(per_agent.reset_index(), out / "bayesrl_riverswim.csv", index=False)

    # 3. bnrl's PSRL against the plain NumPy loop, same process, same episodes
    reps = seeds[:2] if q else seeds[:3]
    ratios, np_regret = [], []
    run_bayesrl("riverswim", "psrl", 5, 0)  # warm both paths up (imports, caches) before timing
    numpy_psrl(0, 5)
    for _ in range(1 if q else ratio_repeats):  # interleaved, so a change of machine load hits both
        t0 = time.perf_counter()
        for s in reps:
            run_bayesrl("riverswim", "psrl", episodes, s)
        t_bnrl = time.perf_counter() - t0
        t0 = time.perf_counter()
        np_regret = [numpy_psrl(s, episodes) for s in reps]
        ratios.append(t_bnrl / (time.perf_counter() - t0))

    # 4. DeepSea learning times
    sizes = [4, 5] if q else list(deepsea_sizes)
    ds_seeds = seeds[:1] if q else list(range(deepsea_seeds))
    ds_cells = [dict(base, env="deepsea", agent=a, size=n, seed=s, episodes=(20 if q else 1000))
                for a in ("psrl", "rlsvi") for n in sizes for s in ds_seeds]
    ds_cells += [dict(base, env="deepsea", agent="qlearning", size=n, seed=s, episodes=(50 if q else 10000),
                      epsilon=eps, step_size=step) for n in sizes for s in ds_seeds]
    deep = run_grid(run_cell, ds_cells, folder, backend=backend, jobs=jobs, progress=not q)
    deep_summary = deep.groupby(["agent", "size"]).agg(
        runs=("seed", "size"), episodes=("episodes", "max"), solved_runs=("learning_time", lambda x: int(x.notna().sum())),
        learning_time_mean=("learning_time", "mean"), final_bad_share=("final_bad_share", "mean"),
        ms_per_episode=("seconds_per_episode", lambda x: 1e3 * x.mean())).reset_index()
    atomic_write_frame(deep_summary, out / "bayesrl_deepsea.csv", index=False)

    # 5. the figures, each beside its target and peer
    pr = per_agent.loc["psrl"]
    ql = per_agent.loc["qlearning"]
    figures = [
        ("riverswim_psrl_regret", pr["regret_mean"], "<= 70", "published PSRL 68.8"),
        ("riverswim_psrl_expected_regret", pr["expected_regret_mean"], "<= 70", "published PSRL 68.8"),
        ("riverswim_ucrl2_regret", per_agent.loc["ucrl2"]["regret_mean"], "reported", "published UCRL2 1260"),
        ("riverswim_rlsvi_regret", per_agent.loc["rlsvi"]["regret_mean"], "reported", "PSRL"),
        ("riverswim_qlearning_over_psrl", ql["regret_mean"] / pr["regret_mean"], ">= 15",
         f"tuned Q-learning (epsilon {eps}, step {step})"),
        ("riverswim_grid_seconds", grid_seconds, "< 60", f"{len(cells)} runs ({len(agents)} agents x {len(seeds)} "
         f"seeds), {jobs} workers, wall time of this call"
         + (f" (NaN: {cached} cells finished by an earlier call)" if cached else "")
         + f"; 1-min load average {load_before:.1f} at its start, {load_after:.1f} at its end"),
        ("riverswim_grid_cell_seconds_per_worker", river["seconds"].sum() / jobs, "< 60",
         f"sum of the {len(cells)} runs' own times / {jobs} workers"),
        ("riverswim_grid_cpu_seconds_per_worker", river["process_seconds"].sum() / jobs, "< 60",
         f"CPU time of the {len(cells)} runs / {jobs} workers: near the wall time on an otherwise idle "
         f"{jobs}-core machine (less pool start-up); the hierarchical prior's share "
         f"{river.loc[river['agent'] == 'psrl_hier', 'process_seconds'].sum() / river['process_seconds'].sum():.2f}"),
        ("psrl_time_over_numpy_loop", float(np.median(ratios)), "<= 3",
         f"plain NumPy PSRL, {len(reps)} runs per timing, same process, median of {len(ratios)} interleaved "
         f"repeats (range {min(ratios):.2f}-{max(ratios):.2f}; its regret {np.mean(np_regret):.1f})"),
    ]
    if "psrl_hier" in per_agent.index:
        hi = per_agent.loc["psrl_hier"]
        figures += [("riverswim_hier_over_independent_expected_regret", hi["expected_regret_mean"] / pr["expected_regret_mean"],
                     "< 1", "PSRL, independent prior"),
                    ("riverswim_hier_ms_per_episode", hi["ms_per_episode"], "reported",
                     f"independent PSRL {pr['ms_per_episode']:.2f} ms")]
        hc = river[river["agent"] == "psrl_hier"]
        figures += [
            ("riverswim_hier_nuts_share_of_time", hc["fit_seconds"].sum() / hc["seconds"].sum(), "reported",
             f"{hc['fits'].mean():.1f} NUTS fits per run on average"),
            ("riverswim_hier_first_fit_max_r_hat", hc["first_fit_max_r_hat"].median(), "< 1.1",
             f"ArviZ split R-hat, worst parameter, median over {len(hc)} runs; {int(hc['first_fit_draws'].iloc[0])} "
             f"draws, min bulk ESS median {hc['first_fit_min_ess'].median():.1f}"),
            ("riverswim_hier_refit_max_r_hat", hc["refit_max_r_hat_median"].median(), "< 1.1",
             f"continued fits, worst parameter, median over fits and runs; {hc['refit_draws'].median():.0f} draws "
             f"each, min bulk ESS median {hc['refit_min_ess_median'].median():.1f}")]
    if "psrl_hier_every_episode" in per_agent.index:
        ref = per_agent.loc["psrl_hier_every_episode"]
        same = river[(river["agent"] == "psrl_hier") & river["seed"].isin(hier_ref["seed"])]
        figures += [("riverswim_hier_doubling_over_every_episode_expected_regret",
                     same["final_expected_regret"].mean() / ref["expected_regret_mean"], "reported",
                     f"the chain continued every episode, same {int(ref['seeds'])} seeds "
                     f"({ref['ms_per_episode']:.1f} ms per episode, the doubling schedule "
                     f"{1e3 * same['seconds_per_episode'].mean():.1f})")]
    for _, r in deep_summary.iterrows():
        figures.append((f"deepsea_{r['agent']}_N{r['size']}_learning_time", r["learning_time_mean"],
                        "<= 1000 (N=20)" if r["agent"] != "qlearning" else "fails within 10000",
                        f"{r['solved_runs']}/{r['runs']} runs solved in {r['episodes']} episodes"))
    result = pd.DataFrame(figures, columns=["figure", "value", "target", "peer"])
    atomic_write_frame(result, out / ("bayesrl_quick.csv" if q else "bayesrl.csv"), index=False)
    if command is not None and not q:
        for frame, name in ((result, "bayesrl"), (per_agent.reset_index(), "bayesrl_riverswim"),
                            (qgrid, "bayesrl_qlearning_grid"), (deep_summary, "bayesrl_deepsea")):
            write_shipped(frame, name, command, note="times measured on a 2-core machine shared with other jobs")
    return {"figures": result, "riverswim": per_agent, "qlearning_grid": qgrid, "deepsea": deep_summary}
