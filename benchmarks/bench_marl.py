"""MARL benchmark (Sec. 4.3, Figs 11-13): return per episode of each algorithm on spread, line, formation.

One cell = (algorithm, environment, seed). Each cell trains (or, for ``random``, just plays) for
``--episodes`` episodes into ``benchmarks/results/marl/<algo>_<env>_s<seed>/`` (``log.csv``, the run's
checkpoint, and ``result.json``, written atomically when the cell is done; a cell with a ``result.json`` for
the same episode count is skipped, and an unfinished trainer cell resumes from its checkpoint). Cells run in
a local process pool (``--jobs``, one torch thread each).

Outputs: ``benchmarks/results/marl.csv`` (one row per cell: ``final_return`` = mean return per agent over the
last 500 episodes, or the last tenth when fewer than 5,000 are run; ``seconds`` = wall time of the cell,
``cpu_seconds`` = its process CPU time, the fairer number on a shared machine; a resumed cell counts only
its last session) and
``benchmarks/results/marl_<env>.png`` (rolling mean of the return per episode, mean over seeds with a
min-max band, one line per algorithm; the random policy is the floor).

Usage: ``python benchmarks/bench_marl.py --algos maddpg random --envs spread line formation --seeds 0
--episodes 5000 [--jobs 2] [--agents 3]``.

To add an algorithm (ATMA), write ``run_<algo>(env, n_agents, seed, episodes, out_dir) -> DataFrame`` with
the ``log.csv`` columns (``episode``, ``return``, ...) and register it in :data:`RUNNERS`.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

from bnrl.envs.mpe import ENV_NAMES, random_policy_episode_returns
from bnrl.io import atomic_write_frame, atomic_write_text

RESULTS = Path(__file__).parent / "results"


def run_maddpg(env: str, n_agents: int, seed: int, episodes: int, out_dir: Path) -> pd.DataFrame:
    from bnrl.marl.maddpg import MADDPGConfig, train

    return train(MADDPGConfig(env=env, n_agents=n_agents, seed=seed, episodes=episodes, out=str(out_dir),
                              threads=1, progress=False))


def run_atma(env: str, n_agents: int, seed: int, episodes: int, out_dir: Path) -> pd.DataFrame:
    from bnrl.marl.atma import ATMAConfig, train

    return train(ATMAConfig(env=env, n_agents=n_agents, seed=seed, episodes=episodes, out=str(out_dir),
                            threads=1, progress=False))


def run_random(env: str, n_agents: int, seed: int, episodes: int, out_dir: Path) -> pd.DataFrame:
    returns = random_policy_episode_returns(env, episodes, seed, n_agents)
    frame = pd.DataFrame({"episode": range(episodes), "return": returns})
    atomic_write_frame(frame, out_dir / "log.csv", index=False)
    return frame


RUNNERS = {
    "maddpg": run_maddpg,
    "random": run_random,
    "atma": run_atma,
}


def final_window(episodes: int) -> int:
    return 500 if episodes >= 5000 else max(1, episodes // 10)


def run_cell(algo: str, env: str, n_agents: int, seed: int, episodes: int, root: Path) -> dict:
    import torch

    torch.set_num_threads(1)
    out_dir = root / f"{algo}_{env}_s{seed}"
    done_file = out_dir / "result.json"
    if done_file.exists():
        result = json.loads(done_file.read_text())
        if result["episodes"] == episodes and result["n_agents"] == n_agents:
            return result | {"skipped": True}
    t0, c0 = time.perf_counter(), time.process_time()
    log = RUNNERS[algo](env, n_agents, seed, episodes, out_dir)
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
    w = final_window(episodes)
    result = {
        "algo": algo, "env": env, "n_agents": n_agents, "seed": seed, "episodes": episodes,
        "final_window": w, "final_return": float(log["return"].tail(w).mean()),
        "first_return": float(log["return"].head(w).mean()), "seconds": seconds,
        "cpu_seconds": cpu_seconds,
    }
    atomic_write_text(done_file, json.dumps(result, indent=1))
    return result | {"skipped": False}


def plot(root: Path, cells: pd.DataFrame, out: Path, window: int = 100) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for env, group in cells.groupby("env"):
        fig, ax = plt.subplots(figsize=(6, 4))
        for algo, runs in group.groupby("algo"):
            curves = []
            for seed in runs["seed"]:
                log = pd.read_csv(root / f"{algo}_{env}_s{seed}" / "log.csv")
                curves.append(log.set_index("episode")["return"].rolling(window, min_periods=1).mean())
            stack = pd.concat(curves, axis=1)
            mean = stack.mean(axis=1)
            ax.plot(mean.index, mean.values, label=f"{algo} ({len(curves)} seed{'s' * (len(curves) > 1)})")
            ax.fill_between(mean.index, stack.min(axis=1), stack.max(axis=1), alpha=0.2)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"return per agent (rolling mean, {window} ep.)")
        ax.set_title(f"{env}, N={int(group['n_agents'].iloc[0])}")
        ax.legend()
        fig.tight_layout()
        path = out / f"marl_{env}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["maddpg", "random"], choices=list(RUNNERS))
    parser.add_argument("--envs", nargs="+", default=list(ENV_NAMES), choices=list(ENV_NAMES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--agents", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    root = args.out / "marl"
    grid = [(a, e, args.agents, s, args.episodes, root) for a in args.algos for e in args.envs for s in args.seeds]
    # longest cells first so the pool stays busy
    grid.sort(key=lambda c: c[0] == "random")
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_cell, *cell) for cell in grid]
        for fut in as_completed(futures):
            r = fut.result()
            rows.append(r)
            print({k: r[k] for k in ("algo", "env", "seed", "final_return", "seconds", "skipped")}, flush=True)
    frame = pd.DataFrame(rows).drop(columns="skipped").sort_values(["env", "algo", "seed"])
    atomic_write_frame(frame, args.out / "marl.csv", index=False)
    columns = [c for c in ("final_return", "seconds", "cpu_seconds") if c in frame]
    summary = frame.groupby(["env", "algo"])[columns].agg(["mean", "std", "count"])
    print(summary.to_string())
    for path in plot(root, frame, args.out):
        print(f"wrote {path}")
    print(f"wrote {args.out / 'marl.csv'}")


if __name__ == "__main__":
    main()
