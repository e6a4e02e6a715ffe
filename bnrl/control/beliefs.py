"""Beliefs in the loop (Sec 3.4): the belief tracker of :mod:`bnrl.envs.beliefs` run under a team policy.

:func:`run_beliefs_control` runs a scripted or trained (ATMA, MADDPG) team on spread's hidden-factor task,
its beliefs tracked all along; :func:`belief_trace` is one of its episodes step by step.

Calibration (:func:`calibration`): the share of agents whose equal-tailed 90% interval holds the true
per-episode ``p_i``, per step of the episode, and the intervals' mean width.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bnrl.checks import check_int
from bnrl.envs.beliefs import BeliefTracker, belief_landmark_policy
from bnrl.envs.hidden import BatchedHiddenFaults, fault_prior, make_hidden_env
from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import MOVE_VECTORS, landmark_policy
from bnrl.errors import ConfigError
from bnrl.marl.actions import sample_actions
from bnrl.marl.checkpoints import load_checkpoint

__all__ = ["belief_trace", "calibration", "run_beliefs_control"]


def calibration(prior, task: str = "spread", n_agents: int = 3, episodes: int = 64, max_cycles: int = 25,
                policy=None, level: float = 0.9, seed: int = 0, num_envs: int = 16) -> pd.DataFrame:
    """How well the beliefs know the hidden factors, per step of the episode.

    Runs ``episodes`` episodes of the batched hidden-factor task (``num_envs`` at a time) under ``policy``
    (``policy(raw_obs [E, n, d], tracker, true_factors [E, n]) -> commands [E, n]``, e.g. a trained policy on
    ``tracker.append(raw_obs, mode, true_factors)``; default uniformly random moves) and returns one row per step ``t`` (0 = before any evidence): ``coverage`` (share of agent-episodes
    whose ``level`` interval holds the true ``p``), ``width`` (mean interval width), ``abs_error`` (mean
    ``|posterior mean - p|``) and ``evidence`` (mean informative steps per agent so far).
    """
    import torch

    prior = fault_prior(prior)
    rng = np.random.default_rng(seed)
    cover, width, err, ev = (np.zeros(max_cycles + 1) for _ in range(4))
    total = 0
    done = 0
    while done < episodes:
        count = min(num_envs, episodes - done)
        env = BatchedHiddenFaults(task, n_agents, count, prior, seed=int(rng.integers(2**31 - 1)),
                                  max_cycles=max_cycles)
        obs = env.reset().numpy()
        tracker = BeliefTracker(prior, count, n_agents)
        for t in range(max_cycles + 1):
            lo, hi = tracker.interval(level)
            mean, _ = tracker.mean_sd()
            cover[t] += ((lo <= env.factors) & (env.factors <= hi)).sum()
            width[t] += (hi - lo).sum()
            err[t] += np.abs(mean - env.factors).sum()
            ev[t] += (tracker.faults + tracker.clean).sum()
            if t == max_cycles:
                break
            act = (rng.integers(0, env.n_actions, size=(count, n_agents)) if policy is None
                   else np.asarray(policy(obs, tracker, env.factors)))
            nxt = env.step(torch.as_tensor(act, dtype=torch.int64))[0].numpy()
            tracker.update(act, obs, nxt)
            obs = nxt
        total += count * n_agents
        done += count
    return pd.DataFrame({"step": np.arange(max_cycles + 1), "coverage": cover / total, "width": width / total,
                         "abs_error": err / total, "evidence": ev / total})


def _toward(obs: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """Whether each spread agent's command points toward its nearest landmark (``obs`` raw, ``(n, d)``)."""
    n = obs.shape[0]
    rel = obs[:, 4:4 + 2 * n].reshape(n, n, 2)
    nearest = rel[np.arange(n), np.linalg.norm(rel, axis=2).argmin(axis=1)]
    return (MOVE_VECTORS[commands] * nearest).sum(axis=1) > 0


def belief_trace(policy="landmark", prior="bimodal", factors=None, seed: int = 0, level: float = 0.9,
                 beliefs: str | None = None) -> pd.DataFrame:
    """One episode of :func:`run_beliefs_control`, step by step: ``step, agent, mean, lower, upper, truth``
    (the posterior of each agent's fault probability after ``step`` steps, its ``level`` interval, the truth)."""
    trace: list = []
    run_beliefs_control(policy, prior, beliefs, episodes=1, seed=seed, factors=factors, level=level, trace=trace)
    return pd.DataFrame(trace)


def run_beliefs_control(policy="landmark", prior="bimodal", beliefs: str | None = None, episodes: int = 100,
                        seed: int = 0, factors=None, level: float = 0.9, progress: bool = False,
                        trace: list | None = None) -> pd.DataFrame:
    """A team policy on spread's hidden-factor task, its beliefs tracked all along; one row per episode.

    ``policy``: ``"landmark"`` (:func:`bnrl.envs.uncertain.landmark_policy`, reads no beliefs),
    ``"belief_landmark"`` (:func:`~bnrl.envs.beliefs.belief_landmark_policy`, reads the posterior, or the
    truth with ``beliefs="oracle"``) or a run folder of
    ``bnrl train`` (ATMA or MADDPG) trained on a hidden-factor task; ``beliefs`` (None: the policy's own)
    must be what it was trained to read. ``factors``: fix every episode's hidden factors by intervention
    (``do(p = factors)``) instead of drawing them. Actions are sampled from a trained policy, as in training.
    Columns: ``episode, return`` (mean per agent), ``toward`` (share of commands pointing toward the agent's
    nearest landmark: the policy's behaviour), ``coverage`` (share of agents whose final ``level`` interval
    holds the true factor), ``abs_error``, and per agent ``factor_<i>`` (truth) and ``belief_<i>`` (final mean).
    """
    import importlib

    import torch

    check_int("episodes", episodes, minimum=1)
    if policy in ("landmark", "belief_landmark"):
        allowed = ("none",) if policy == "landmark" else ("posterior", "oracle")
        if beliefs not in (None, *allowed):
            raise ConfigError(f"the {policy} policy reads beliefs {' or '.join(map(repr, allowed))}, not {beliefs!r}")
        own = beliefs or allowed[0]
        mode, task, n, max_cycles = own, "spread", 3, 25

        def act(x):
            return landmark_policy(x) if own == "none" else belief_landmark_policy(x)
    else:
        algo = load_checkpoint(policy)["meta"]["algo"]
        fn, meta, cfg = importlib.import_module(f"bnrl.marl.{algo}").load_policy(policy, beliefs=beliefs)
        mode, task, n, max_cycles = meta.get("beliefs", "none"), meta["env"], meta["n_agents"], cfg.max_cycles
        if task != "spread":
            raise ConfigError(f"run_beliefs_control runs spread; {policy} was trained on {task!r}")

        def act(x):
            return sample_actions(fn(x)).numpy()
    env = make_hidden_env(task, n, prior, max_cycles)
    agents = list(env.possible_agents)
    tracker = BeliefTracker(env.prior, 1, n)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    rows = []
    it = range(episodes)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="beliefs control")
    for ep in it:
        obs_d, _ = env.reset(seed=int(rng.integers(2**31 - 1)), options=None if factors is None else {"factors": factors})
        tracker.reset()
        raw = stack_obs(obs_d, agents)
        total, toward, steps = np.zeros(n), 0, 0

        def record(step):
            if trace is not None:
                lo, hi = tracker.interval(level)
                mean, _ = tracker.mean_sd()
                trace.extend({"step": step, "agent": i, "mean": mean[0, i], "lower": lo[0, i], "upper": hi[0, i],
                              "truth": float(env.factors[i])} for i in range(n))
        record(0)
        while env.agents:
            command = np.asarray(act(tracker.append(raw[None], mode, env.factors[None])[0]), dtype=int)
            toward += int(_toward(raw, command).sum())
            steps += n
            obs_d, rew, _, _, _ = env.step({a: int(command[i]) for i, a in enumerate(agents)})
            total += [rew[a] for a in agents]
            if obs_d:
                nxt = stack_obs(obs_d, agents)
                tracker.update(command[None], raw[None], nxt[None])
                raw = nxt
            record(steps // n)
        lo, hi = tracker.interval(level)
        mean, _ = tracker.mean_sd()
        p = env.factors
        rows.append({"episode": ep, "return": float(total.mean()), "toward": toward / max(steps, 1),
                     "coverage": float(((lo[0] <= p) & (p <= hi[0])).mean()),
                     "abs_error": float(np.abs(mean[0] - p).mean()),
                     **{f"factor_{i}": float(p[i]) for i in range(n)},
                     **{f"belief_{i}": float(mean[0, i]) for i in range(n)}})
    env.close()
    return pd.DataFrame(rows)
