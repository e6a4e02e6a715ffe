"""One training update's cost against its GEMM floor: ATMA, MADDPG and MADDPG on ATMA's schedule.

For each algo, with the defaults a user gets (spread, N = 3; ATMA's shared networks; the batch each schedule
draws: ``atma`` and ``maddpg_sched`` 256, ``maddpg`` 1,024), the same process builds the networks and the
optimisers as ``train`` does, fills a replay buffer with random transitions, and times ``update`` on
minibatches drawn beforehand (the draw is not timed). The algos take turns, ``--reps`` updates each per
round for ``--rounds`` rounds, so a change of the machine's load falls on all of them alike; the medians
over the rounds are reported, in wall and in CPU time (CPU time is the fairer figure on a shared machine).

Beside each update: its FLOPs (:class:`torch.utils.flop_counter.FlopCounterMode`, the matrix products), this
core's fp32 GEMM rate measured in the same run at two sizes (``768x64 @ 64x64``, the networks' typical
product at batch 256, and a large ``1024^3`` one), the GEMM floor = FLOPs / the small product's rate, and
the measured CPU time over that floor (what the update spends beyond its matrix products).
``atma_fused_sdpa`` is ATMA with eqs 15-17 all through torch's fused scaled-dot-product kernel
(``bnrl.marl.atma.SMALL_SET = 0``), the peer of the explicit small-set path; ``ratio_vs_atma`` divides each
row's CPU ms by ATMA's. Torch runs on ``--threads`` threads (default 1, the trainers' default).

Usage: ``python benchmarks/bench_update.py [--algos atma atma_fused_sdpa maddpg maddpg_sched] [--reps 20]
[--rounds 10] [--threads 1] [--quick]``; writes ``benchmarks/results/update.csv``.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from dataclasses import replace

import numpy as np
import pandas as pd
import torch
from _results import command_line, results_dir  # benchmarks/_results.py: quick runs write under results/quick
from torch.utils.flop_counter import FlopCounterMode

from bnrl.envs.batched import N_ACTIONS, obs_dim
from bnrl.experiments.marl import schedule_of
from bnrl.io import atomic_write_frame
from bnrl.marl import atma, maddpg
from bnrl.marl.networks import make_adam
from bnrl.marl.replay import ReplayBuffer

ALGOS = ("atma", "atma_fused_sdpa", "maddpg", "maddpg_sched")
TASK, N_AGENTS = "spread", 3


class Setup:
    """One algo's update, ready to call: networks, targets, optimisers and minibatches as ``train`` makes them."""

    def __init__(self, algo: str, n_batches: int, seed: int = 0):
        self.algo = algo
        self.module = maddpg if algo.startswith("maddpg") else atma
        if self.module is atma:
            cfg = atma.ATMAConfig(env=TASK, n_agents=N_AGENTS)
        else:
            cfg = replace(maddpg.MADDPGConfig(env=TASK, n_agents=N_AGENTS), **schedule_of(algo))
        self.cfg, d = cfg, obs_dim(TASK, N_AGENTS)
        torch.manual_seed(seed)
        actor, critic = self.module._build(cfg, d, N_ACTIONS)
        self.nets = (actor, critic, copy.deepcopy(actor), copy.deepcopy(critic))
        self.opts = (make_adam(actor, cfg.lr), make_adam(critic, cfg.lr))
        rng = np.random.default_rng(seed)
        buf = ReplayBuffer(20_000, N_AGENTS, d, N_ACTIONS)
        k = 20_000
        obs = rng.normal(size=(k, N_AGENTS, d)).astype(np.float32)
        buf.add_batch(obs, rng.integers(N_ACTIONS, size=(k, N_AGENTS)), -rng.random((k, N_AGENTS), np.float32),
                      np.roll(obs, 1, axis=0), np.zeros((k, N_AGENTS), np.float32))
        learners = 1 if self.module is atma and cfg.share_policy and cfg.shared_minibatch else N_AGENTS
        self.batches = [buf.sample(rng, cfg.batch_size, learners) for _ in range(n_batches)]
        self.calls = 0

    def __call__(self) -> None:
        batch = self.batches[self.calls % len(self.batches)]
        self.calls += 1
        small_set = atma.SMALL_SET
        if self.algo == "atma_fused_sdpa":
            atma.SMALL_SET = 0  # every attention call through torch's fused kernel
        try:
            self.module.update(batch, *self.nets, *self.opts, self.cfg)
        finally:
            atma.SMALL_SET = small_set

    def flops(self) -> int:
        counter = FlopCounterMode(display=False)
        with counter:
            self()
        return int(counter.get_total_flops())


def gemm_rate(m: int, k: int, n: int, seconds: float) -> float:
    """fp32 ``(m x k) @ (k x n)`` products per CPU second on this core, in GFLOP/s (median of 5 windows)."""
    a, b = torch.randn(m, k), torch.randn(k, n)
    a @ b
    rates = []
    for _ in range(5):
        calls, t0 = 0, time.process_time()
        while (elapsed := time.process_time() - t0) < seconds / 5 or calls < 3:
            a @ b
            calls += 1
        rates.append(2.0 * m * k * n * calls / elapsed / 1e9)
    return float(np.median(rates))


def time_updates(setups: list[Setup], reps: int, rounds: int, warmup: int) -> dict[str, tuple[float, float]]:
    """Median (wall ms, CPU ms) per update of each setup, the setups taking turns for ``rounds`` rounds."""
    for s in setups:
        for _ in range(warmup):
            s()
    wall = {s.algo: [] for s in setups}
    cpu = {s.algo: [] for s in setups}
    for r in range(rounds):
        for s in setups if r % 2 == 0 else setups[::-1]:
            w0, c0 = time.perf_counter(), time.process_time()
            for _ in range(reps):
                s()
            wall[s.algo].append((time.perf_counter() - w0) / reps * 1e3)
            cpu[s.algo].append((time.process_time() - c0) / reps * 1e3)
    return {a: (float(np.median(wall[a])), float(np.median(cpu[a]))) for a in wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--reps", type=int, default=20, help="updates per algo per round")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=20, help="untimed updates per algo first")
    parser.add_argument("--gemm-seconds", type=float, default=2.0, help="CPU seconds per GEMM rate measurement")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="a tiny run, for the smoke test (tests/test_atma.py)")
    args = parser.parse_args()
    if args.quick:
        args.reps, args.rounds, args.warmup, args.gemm_seconds = 2, 2, 1, 0.1
    torch.set_num_threads(args.threads)
    setups = [Setup(algo, n_batches=8) for algo in args.algos]
    flops = {s.algo: s.flops() for s in setups}
    small, large = gemm_rate(768, 64, 64, args.gemm_seconds), gemm_rate(1024, 1024, 1024, args.gemm_seconds)
    times = time_updates(setups, args.reps, args.rounds, args.warmup)
    rows = []
    for s in setups:
        wall_ms, cpu_ms = times[s.algo]
        floor_ms = flops[s.algo] / (small * 1e9) * 1e3
        rows.append({"algo": s.algo, "task": TASK, "n_agents": N_AGENTS, "batch_size": s.cfg.batch_size,
                     "ms_wall": wall_ms, "ms_cpu": cpu_ms, "gflop": flops[s.algo] / 1e9,
                     "gemm_gflops_768x64x64": small, "gemm_gflops_1024cubed": large, "gemm_floor_ms": floor_ms,
                     "ratio_cpu_vs_floor": cpu_ms / floor_ms, "threads": args.threads,
                     "load_avg_1min": os.getloadavg()[0], "torch": torch.__version__})
    frame = pd.DataFrame(rows)
    if "atma" in times:
        frame["ratio_vs_atma"] = frame["ms_cpu"] / times["atma"][1]
    frame["command"] = command_line(__file__, parser, args)
    path = atomic_write_frame(frame, results_dir(args.quick) / "update.csv", index=False)
    print(frame.drop(columns=["command", "task", "n_agents", "torch"]).to_string(
        index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
