"""Environment throughput: bnrl's BatchedMPE at 1, 64 and 1,024 worlds against mpe2's single environment.

For each task (spread, line, formation; N = 3 by default) the same run measures

- ``mpe2``: one mpe2 ``ParallelEnv`` (:func:`bnrl.envs.mpe.make_env`, what a user steps), uniform random
  actions as a dict, ``reset`` after every 25-step episode;
- ``batched``: :class:`bnrl.envs.batched.BatchedMPE` (float64, ``auto_reset=True``) at each ``--num-envs``,
  random int64 actions drawn beforehand.

``env_steps_per_s`` counts one world advancing one step; ``us_per_step`` is the wall time of one ``step``
call (all worlds); ``ratio_vs_mpe2`` divides env steps/s by mpe2's on the same task in the same run. The
``cpu_`` columns are the same figures in this process's CPU time over the same window: on a shared machine
the wall figures fall with the load (which the CPU ones mostly do not), so the CPU ones say what the code
costs and the wall ones what a user saw at that load. Torch runs on ``--threads`` threads (default 1, the
trainers' default ``threads=1``: on a shared 2-core machine a second intra-op thread mostly waits for the
busy core); the 1-minute load average is recorded beside each row.

With ``--train-episodes E`` it also trains ATMA (its defaults) on ``--train-task`` for ``E`` episodes per
``--train-seeds`` seed, once with ``num_envs=1`` (one mpe2 environment, the single-environment path) and
once with the default ``num_envs``, one after the other for each seed, and writes the wall and CPU seconds
(CPU time is the fairer figure on a loaded machine), the final return (mean of the last 500 episodes
of 5,000, :func:`bnrl.experiments.marl.final_window`), and the updates' count and CPU seconds (both runs do
the same updates, so they bound the speed-up: ``speedup_ceiling_cpu``), and what one update may cost for
an 8x speed-up (:func:`eightfold_budget`: ``update_ms_budget`` beside the measured ``update_cpu_ms``) to
``benchmarks/results/envs_train.csv``.

Usage: ``python benchmarks/bench_envs.py [--tasks spread line formation] [--n-agents 3]
[--num-envs 1 64 1024] [--seconds 2] [--threads 1] [--train-episodes 5000 --train-seeds 0 1 2] [--quick]``;
writes ``benchmarks/results/envs.csv``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from _results import results_dir  # benchmarks/_results.py: quick runs write under results/quick

from bnrl.envs.batched import BatchedMPE
from bnrl.envs.mpe import make_env
from bnrl.io import atomic_write_frame


class UpdateTimer:
    """Counts the calls of ``bnrl.marl.atma.update`` (one update of every learner) made inside the ``with``
    block and sums their CPU seconds; the module's own function is restored on exit."""

    def __enter__(self):
        import bnrl.marl.atma as atma

        self.module, self.original, self.calls, self.cpu_seconds = atma, atma.update, 0, 0.0

        def timed(*args, **kwargs):
            c0 = time.process_time()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.calls += 1
                self.cpu_seconds += time.process_time() - c0

        atma.update = timed
        return self

    def __exit__(self, *exc) -> None:
        self.module.update = self.original


def train_speed(task: str, episodes: int, seeds: list[int]) -> pd.DataFrame:
    """ATMA with num_envs=1 and with the default num_envs, per seed: wall and CPU seconds, final return,
    and the number of updates and their CPU seconds.

    Both runs do the same updates (the single-environment schedule, see
    :class:`bnrl.marl.episodes.ParallelEpisodes`), so ``speedup_ceiling_cpu`` = the single-environment run's
    CPU seconds over the default run's update CPU seconds is the most any collection speed-up can give."""
    import tempfile

    from bnrl.experiments.marl import final_window
    from bnrl.marl.atma import ATMAConfig, train

    rows = []
    for seed in seeds:
        for m in (1, ATMAConfig().num_envs):
            with tempfile.TemporaryDirectory() as tmp, UpdateTimer() as updates:
                t0, c0 = time.perf_counter(), time.process_time()
                log = train(ATMAConfig(env=task, episodes=episodes, seed=seed, num_envs=m, out=tmp, progress=False,
                                       checkpoint_every=0))
                seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            rows.append({"task": task, "seed": seed, "episodes": episodes, "num_envs": m, "seconds": seconds,
                         "cpu_seconds": cpu,
                         "final_return": float(log["return"].tail(final_window(episodes)).mean()),
                         "updates": updates.calls, "update_cpu_seconds": updates.cpu_seconds,
                         "update_cpu_share": updates.cpu_seconds / cpu, "load_avg_1min": os.getloadavg()[0]})
            print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    single = frame[frame.num_envs == 1].set_index("seed")
    for col in ("seconds", "cpu_seconds"):
        frame[f"speedup_{col}"] = single[col].loc[frame.seed].to_numpy() / frame[col].to_numpy()
    frame["speedup_ceiling_cpu"] = single["cpu_seconds"].loc[frame.seed].to_numpy() / frame["update_cpu_seconds"]
    return eightfold_budget(frame)


def eightfold_budget(frame: pd.DataFrame, target: float = 8.0) -> pd.DataFrame:
    """Add what a ``target``-fold speed-up would need of one update, from the measured runs.

    Both runs do the same ``updates`` at ``u`` CPU seconds each; the rest of a run (``C1`` with one mpe2
    environment, ``C`` with the default worlds: stepping, inference, the buffer) is measured as the run's CPU
    minus its updates'. ``(C1 + N u) / (C + N u) >= target`` holds iff ``u <= (C1 - target * C) /
    ((target - 1) N)``: ``update_ms_budget`` is that bound in ms (negative: unreachable even with free
    updates), beside ``update_cpu_ms``, the update's measured cost."""
    frame = frame.copy()
    frame["other_cpu_seconds"] = frame["cpu_seconds"] - frame["update_cpu_seconds"]
    frame["update_cpu_ms"] = 1e3 * frame["update_cpu_seconds"] / frame["updates"].clip(lower=1)
    single = frame[frame.num_envs == 1].set_index("seed")["other_cpu_seconds"]
    c1 = single.loc[frame.seed].to_numpy()
    frame["update_ms_budget"] = 1e3 * (c1 - target * frame["other_cpu_seconds"]) / (
        (target - 1.0) * frame["updates"].clip(lower=1))
    frame.loc[frame.num_envs == 1, "update_ms_budget"] = np.nan
    return frame


def time_mpe2(task: str, n: int, seconds: float) -> tuple[float, float]:
    """(env steps per wall second, per CPU second) of one mpe2 ParallelEnv under random actions, resets
    included."""
    env = make_env(task, n)
    agents, rng = env.possible_agents, np.random.default_rng(0)
    acts = rng.integers(5, size=(4096, n))
    env.reset(seed=0)
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        for _ in range(25):
            a = acts[steps % 4096]
            env.step({name: int(a[i]) for i, name in enumerate(agents)})
            steps += 1
        env.reset()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return steps / dt, steps / cpu


def time_batched(task: str, n: int, num_envs: int, seconds: float) -> tuple[float, float]:
    """(env steps per wall second, per CPU second) of BatchedMPE with ``num_envs`` worlds, auto-reset on."""
    env = BatchedMPE(task, n, num_envs, seed=0, auto_reset=True)
    env.reset()
    acts = torch.randint(5, (64, num_envs, n), generator=torch.Generator().manual_seed(0))
    for t in range(25):  # warm-up: one episode
        env.step(acts[t % 64])
    calls, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        for _ in range(25):
            env.step(acts[calls % 64])
            calls += 1
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return calls * num_envs / dt, calls * num_envs / cpu


def row(task: str, n: int, impl: str, num_envs: int, rate: float, cpu_rate: float, base: tuple[float, float]):
    """One CSV row: the rates, the time per step call, and the ratios to mpe2's ``base`` (wall, CPU)."""
    return {"task": task, "n_agents": n, "impl": impl, "num_envs": num_envs, "env_steps_per_s": rate,
            "us_per_step": num_envs / rate * 1e6, "ratio_vs_mpe2": rate / base[0],
            "cpu_env_steps_per_s": cpu_rate, "cpu_us_per_step": num_envs / cpu_rate * 1e6,
            "cpu_ratio_vs_mpe2": cpu_rate / base[1]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["spread", "line", "formation"])
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--train-episodes", type=int, default=0, help="also time ATMA training (0: skip)")
    parser.add_argument("--train-task", default="spread")
    parser.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--quick", action="store_true", help="tiny run for the smoke test")
    parser.add_argument("--out", type=Path, default=None, help="results csv (default results/envs.csv)")
    args = parser.parse_args()
    args.out = args.out or results_dir(args.quick) / "envs.csv"
    if args.quick:
        args.tasks, args.num_envs, args.seconds = args.tasks[:1], [1, 8], 0.05
        if args.train_episodes:
            args.train_episodes, args.train_seeds = min(args.train_episodes, 20), args.train_seeds[:1]
    torch.set_num_threads(args.threads)
    rows = []
    for task in args.tasks:
        base = time_mpe2(task, args.n_agents, args.seconds)
        rows.append(row(task, args.n_agents, "mpe2", 1, *base, base))
        for m in args.num_envs:
            rows.append(row(task, args.n_agents, "batched", m, *time_batched(task, args.n_agents, m, args.seconds),
                            base))
        for r in rows[-len(args.num_envs) - 1:]:
            r["torch_threads"], r["load_avg_1min"] = torch.get_num_threads(), os.getloadavg()[0]
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    print(frame.to_string(index=False, float_format=lambda v: f"{v:,.4g}"))
    print(f"wrote {args.out}")
    if args.train_episodes:
        train_out = args.out.with_name(args.out.stem + "_train.csv")
        frame = train_speed(args.train_task, args.train_episodes, args.train_seeds)
        atomic_write_frame(frame, train_out, index=False)
        print(frame.to_string(index=False, float_format=lambda v: f"{v:,.4g}"))
        print(f"wrote {train_out}")


if __name__ == "__main__":
    main()
