"""Rolling a policy out without learning: one mpe2 world at a time, or a batch of worlds side by side."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from bnrl.envs.mpe import stack_obs


def rollout(env, policy: Callable[[np.ndarray], np.ndarray], episodes: int, seed: int = 0,
            frames: list | None = None) -> pd.DataFrame:
    """Run ``policy`` for ``episodes`` episodes; one row per episode (``episode``, ``return``).

    ``policy`` maps the stacked local observations ``(n_agents, obs_dim)`` (``possible_agents`` order) to
    integer actions ``(n_agents,)``. ``return`` is the episode's summed reward averaged over agents. Episode
    ``k`` is reset with the ``k``-th seed drawn from ``numpy.random.default_rng(seed)``. If ``frames`` is a
    list, ``env.render()`` is appended to it after the reset and after every step (make the env with
    ``render_mode="rgb_array"``).
    """
    rng = np.random.default_rng(seed)
    agents = env.possible_agents
    rows = []
    for ep in range(episodes):
        obs_d, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
        if frames is not None:
            frames.append(env.render())
        total = np.zeros(len(agents))
        while env.agents:
            act = np.asarray(policy(stack_obs(obs_d, agents)))
            obs_d, rew, _, _, _ = env.step({a: int(act[i]) for i, a in enumerate(agents)})
            total += [rew[a] for a in agents]
            if frames is not None:
                frames.append(env.render())
        rows.append({"episode": ep, "return": float(total.mean())})
    return pd.DataFrame(rows)


def batched_rollout(worlds, policy: Callable, max_cycles: int) -> np.ndarray:
    """One episode in each of ``worlds``' environments side by side (:class:`bnrl.envs.batched.BatchedMPE`):
    reset, then ``max_cycles`` steps of ``policy`` (observations ``[num_envs, n_agents, obs_dim]`` to int64
    actions ``[num_envs, n_agents]``). Returns each episode's summed reward averaged over agents, the quantity
    :func:`rollout` gives one mpe2 world at a time."""
    obs, total = worlds.reset(), np.zeros(worlds.num_envs)
    for _ in range(max_cycles):
        obs, rew, _ = worlds.step(policy(obs))
        total += rew.numpy().mean(axis=1)
    return total
