"""Environment throughput: bnrl's BatchedMPE at 1, 64 and 1,024 worlds against mpe2's single environment.

For each task (spread, line, formation; N = 3 by default) the same run measures

- ``mpe2``: one mpe2 ``ParallelEnv`` (:func:`bnrl.envs.mpe.make_env`, what a user steps), uniform random
  actions as a dict, ``reset`` after every 25-step episode;
- ``batched``: :class:`bnrl.envs.batched.BatchedMPE` (float64, ``auto_reset=True``) at each ``--num-envs``,
  random int64 actions drawn beforehand.

``env_steps_per_s`` counts one world advancing one step; ``us_per_step`` is the wall time of one ``step``
call (all worlds); ``ratio_vs_mpe2`` divides env steps/s by mpe2's on the same task in the same run.
Torch runs on ``--threads`` threads (default 1, the trainers' default ``threads=1``: on a shared 2-core
machine a second intra-op thread mostly waits for the busy core); the 1-minute load average is recorded
beside each row, since the machine may be shared.

Usage: ``python benchmarks/bench_envs.py [--tasks spread line formation] [--n-agents 3]
[--num-envs 1 64 1024] [--seconds 2] [--threads 1] [--quick]``; writes ``benchmarks/results/envs.csv``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from bnrl.envs.batched import BatchedMPE
from bnrl.envs.mpe import make_env
from bnrl.io import atomic_write_frame

OUT = Path(__file__).parent / "results" / "envs.csv"


def time_mpe2(task: str, n: int, seconds: float) -> tuple[float, float]:
    """(env steps/s, us per step) of one mpe2 ParallelEnv under random actions, resets included."""
    env = make_env(task, n)
    agents, rng = env.possible_agents, np.random.default_rng(0)
    acts = rng.integers(5, size=(4096, n))
    env.reset(seed=0)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(25):
            a = acts[steps % 4096]
            env.step({name: int(a[i]) for i, name in enumerate(agents)})
            steps += 1
        env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt, dt / steps * 1e6


def time_batched(task: str, n: int, num_envs: int, seconds: float) -> tuple[float, float]:
    """(env steps/s, us per step call) of BatchedMPE with ``num_envs`` worlds, auto-reset on."""
    env = BatchedMPE(task, n, num_envs, seed=0, auto_reset=True)
    env.reset()
    acts = torch.randint(5, (64, num_envs, n), generator=torch.Generator().manual_seed(0))
    for t in range(25):  # warm-up: one episode
        env.step(acts[t % 64])
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(25):
            env.step(acts[calls % 64])
            calls += 1
    dt = time.perf_counter() - t0
    return calls * num_envs / dt, dt / calls * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["spread", "line", "formation"])
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--quick", action="store_true", help="tiny run for the smoke test")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    if args.quick:
        args.tasks, args.num_envs, args.seconds = args.tasks[:1], [1, 8], 0.05
    torch.set_num_threads(args.threads)
    rows = []
    for task in args.tasks:
        base, us = time_mpe2(task, args.n_agents, args.seconds)
        rows.append({"task": task, "n_agents": args.n_agents, "impl": "mpe2", "num_envs": 1,
                     "env_steps_per_s": base, "us_per_step": us, "ratio_vs_mpe2": 1.0})
        for m in args.num_envs:
            rate, us = time_batched(task, args.n_agents, m, args.seconds)
            rows.append({"task": task, "n_agents": args.n_agents, "impl": "batched", "num_envs": m,
                         "env_steps_per_s": rate, "us_per_step": us, "ratio_vs_mpe2": rate / base})
        for r in rows[-len(args.num_envs) - 1:]:
            r["torch_threads"], r["load_avg_1min"] = torch.get_num_threads(), os.getloadavg()[0]
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, args.out, index=False)
    print(frame.to_string(index=False, float_format=lambda v: f"{v:,.4g}"))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
