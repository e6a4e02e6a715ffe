"""The three cooperative particle tasks of Sec. 4.3 (Figs 11-13), as mpe2 ships them.

``make_env("spread" | "line" | "formation", n_agents)`` returns mpe2's own PettingZoo ``ParallelEnv``
(``simple_spread_v3``, ``simple_line_v1``, ``simple_formation_v1``) with **discrete** actions
(``continuous_actions=False``, ``Discrete(5)``: no-op, left, right, down, up), as in the original MADDPG.
mpe2 is the source of truth: bnrl adds no wrapper, so rewards and dynamics are mpe2's.

Rewards, per agent and per step (mpe2's definitions):

* spread: ``0.5 * global + 0.5 * local`` (mpe2's default ``local_ratio=0.5``), global = minus the sum over
  landmarks of the distance to the closest agent (the same for every agent), local = minus one per other
  agent this agent collides with.
* line, formation: one shared reward, minus the mean distance (clipped to [0, 2]) of the agents to their
  target slots (bipartite matching); every agent gets the same number.

Observation settings (what a policy sees), ``OBS_MODES``:

* ``"local"``: agent i's own mpe2 observation ``o_i``. spread: ``[vel, pos, landmark rel. positions,
  other agents' rel. positions, comm]`` (18 numbers at N=3); line: ``[vel, pos, 2 landmark rel. positions]``
  (8); formation: ``[vel, pos, landmark rel. position]`` (6). Line and formation observations say nothing
  about the other agents.
* ``"global"``: the paper's "global observation" of Sec. 3.3: agent i's policy input is the *set* of all
  agents' local observations. :func:`global_observation` lays it out as an ``(n, n, obs_dim)`` array whose
  row ``i`` is ``[o_i, then the others in possible_agents order]`` ("self first"), so row ``i[0]`` is the
  attention query ``o_i`` and flattening a row gives a concatenated ("direct splicing") MLP input.

Centralised critics (MADDPG, ATMA) see every agent's local observation and action in either setting.
Arrays are always in ``env.possible_agents`` order (``agent_0, agent_1, ...``); see :func:`stack_obs`.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from bnrl.checks import check_choice, check_int

ENV_NAMES: dict[str, str] = {
    "spread": "simple_spread_v3",
    "line": "simple_line_v1",
    "formation": "simple_formation_v1",
}
"""bnrl's name -> the mpe2 module that implements the task."""

OBS_MODES: tuple[str, ...] = ("local", "global")
"""Observation settings; see the module docstring."""


def check_env_name(name: str) -> str:
    """Return ``name`` if bnrl knows it, else raise :class:`ConfigError` listing the names."""
    return check_choice("env", name, ENV_NAMES, hint="a task bnrl knows")


def check_n_agents(n_agents: Any) -> int:
    """Return ``n_agents`` as an int if it is a team (at least 2), else raise :class:`ConfigError`."""
    return check_int("n_agents", n_agents, minimum=2, hint="a team")


def check_obs_mode(mode: str) -> str:
    """Return ``mode`` if it is one of :data:`OBS_MODES`, else raise :class:`ConfigError`."""
    return check_choice("actor_obs", mode, OBS_MODES, hint="an observation setting")


def make_env(name: str, n_agents: int = 3, max_cycles: int = 25, seed: int | None = None,
             render_mode: str | None = None):
    """mpe2's ParallelEnv for ``name`` in ``{"spread", "line", "formation"}`` with ``n_agents`` agents.

    ``max_cycles`` is the episode length (the episode is *truncated*, never terminated, after it). With
    ``seed`` the environment is reset once with it, so that its first episode is reproducible; a later
    ``reset(seed=...)`` overrides it. ``render_mode`` is mpe2's (``None``, ``"rgb_array"``, ``"human"``).
    """
    check_env_name(name)
    n_agents = check_n_agents(n_agents)
    check_int("max_cycles", max_cycles, minimum=1)
    module = importlib.import_module(f"mpe2.{ENV_NAMES[name]}")
    env = module.parallel_env(N=n_agents, max_cycles=int(max_cycles), continuous_actions=False,
                              render_mode=render_mode)
    if seed is not None:
        env.reset(seed=int(seed))
    return env


def stack_obs(obs: dict[str, np.ndarray], agents: list[str]) -> np.ndarray:
    """Per-agent observations (a PettingZoo dict) as one float32 ``(n_agents, obs_dim)`` array.

    ``agents`` fixes the row order; pass ``env.possible_agents``.
    """
    return np.stack([np.asarray(obs[a], dtype=np.float32) for a in agents])


def global_observation(stacked: np.ndarray) -> np.ndarray:
    """The "global observation" setting: ``(n, obs_dim)`` -> ``(n, n, obs_dim)``, row ``i`` self first.

    Row ``i`` is ``[o_i] + [o_j for j != i in possible_agents order]``. Works on a leading batch axis too:
    ``(..., n, obs_dim)`` -> ``(..., n, n, obs_dim)``.
    """
    stacked = np.asarray(stacked)
    n = stacked.shape[-2]
    order = np.array([[i] + [j for j in range(n) if j != i] for i in range(n)])
    return stacked[..., order, :]


def policy_inputs(stacked: np.ndarray, mode: str) -> np.ndarray:
    """What each agent's policy sees: ``local`` -> ``(n, obs_dim)``, ``global`` -> ``(n, n * obs_dim)``.

    The ``global`` form is the flattened :func:`global_observation` (self first, then the others), the
    "direct splicing" input of an MLP policy; set-based policies (attention) use
    :func:`global_observation` itself.
    """
    check_obs_mode(mode)
    if mode == "local":
        return np.asarray(stacked)
    g = global_observation(stacked)
    return g.reshape(*g.shape[:-2], -1)


def random_policy_episode_returns(name: str, episodes: int = 100, seed: int = 0, n_agents: int = 3,
                                  max_cycles: int = 25) -> np.ndarray:
    """Per-episode return of uniformly random actions, averaged over agents (the floor of Figs 11-13).

    The return of an episode is the sum of an agent's rewards over its ``max_cycles`` steps, averaged over
    the agents, the same quantity the trainers log as ``return``.
    """
    env = make_env(name, n_agents, max_cycles)
    rng = np.random.default_rng(seed)
    agents = env.possible_agents
    n_actions = env.action_space(agents[0]).n
    out = np.empty(episodes)
    for ep in range(episodes):
        env.reset(seed=int(rng.integers(2**31 - 1)))
        total = 0.0
        while env.agents:
            acts = rng.integers(n_actions, size=len(agents))
            _, rew, _, _, _ = env.step({a: int(acts[i]) for i, a in enumerate(agents)})
            total += sum(rew[a] for a in agents)
        out[ep] = total / len(agents)
    env.close()
    return out


def random_policy_return(name: str, episodes: int = 100, seed: int = 0, n_agents: int = 3,
                         max_cycles: int = 25) -> float:
    """Mean over ``episodes`` of :func:`random_policy_episode_returns`: one number, the random floor."""
    return float(random_policy_episode_returns(name, episodes, seed, n_agents, max_cycles).mean())


def record_rollout(name: str, act, n_agents: int = 3, seed: int = 0, max_cycles: int = 25):
    """One episode of ``act`` on task ``name``, recorded as the world's positions step by step.

    ``act(stacked_obs) -> int actions (n_agents,)`` (e.g. the arg-max of a trained policy's logits). Returns a
    pandas frame with one row per entity and step: ``step`` (0 = after reset), ``kind`` (``agent`` or
    ``landmark``), ``index``, ``x``, ``y``, ``size`` (the entity's radius in world units) and ``reward`` (the
    team's mean reward of the step that led there; NaN at step 0). This is what :func:`bnrl.plots.plot_rollout`
    draws, at true scale, instead of mpe2's small rendered sprites.
    """
    import pandas as pd

    env = make_env(name, n_agents, max_cycles)
    agents = env.possible_agents
    obs, _ = env.reset(seed=int(seed))
    world = env.unwrapped.world
    rows: list[dict] = []

    def record(step: int, reward: float) -> None:
        for kind, entities in (("agent", world.agents), ("landmark", world.landmarks)):
            for i, e in enumerate(entities):
                rows.append({"step": step, "kind": kind, "index": i, "x": float(e.state.p_pos[0]),
                             "y": float(e.state.p_pos[1]), "size": float(e.size), "reward": reward})

    record(0, float("nan"))
    for step in range(1, max_cycles + 1):
        actions = np.asarray(act(stack_obs(obs, agents))).reshape(-1)
        obs, rew, _, trunc, _ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
        record(step, float(np.mean([rew[a] for a in agents])))
        if all(trunc.values()):
            break
    env.close()
    return pd.DataFrame(rows)
