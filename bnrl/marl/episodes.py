"""Episodes for the trainers: many worlds collected side by side (:class:`ParallelEpisodes`, or the
hidden-factor episodes with beliefs of :mod:`bnrl.envs.beliefs`), the evaluation environment, and the checks
that a trained policy is fed the beliefs and the inputs it was trained on."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from bnrl.envs.batched import N_ACTIONS, BatchedMPE, obs_dim
from bnrl.envs.beliefs import (
    SUMMARY,
    BeliefEpisodes,
    BeliefObservations,
    belief_size,
    check_trained_summary,
)
from bnrl.envs.hidden import make_hidden_env
from bnrl.envs.mpe import make_env, stack_obs
from bnrl.errors import ConfigError


class ParallelEpisodes:
    """Episodes collected ``num_envs`` at a time, as NumPy arrays in ``possible_agents`` order.

    ``num_envs == 1`` steps mpe2's own ParallelEnv (the reference path; episode ``k`` is reset with the
    seed drawn for it); ``num_envs > 1`` steps :class:`bnrl.envs.batched.BatchedMPE`, which reproduces mpe2's
    physics and rewards, with one seed per round of episodes. ``reset(count, seed)`` starts ``count``
    episodes (``count <= num_envs``) and returns ``obs [count, n, obs_dim]`` float32; ``step(actions
    [count, n])`` returns ``(next_obs, rewards [count, n] float32, terminated [count, n] float32)``. The
    tasks never terminate (mpe2's default), and every episode lasts ``max_cycles`` steps.

    How a trainer's schedule maps onto ``num_envs`` worlds (ATMA's and MADDPG's ``train`` loops):

    * episodes: a *round* is ``count = min(num_envs, episodes left)`` episodes run side by side for
      ``max_cycles`` steps, so ``episodes`` (and the number of transitions, ``episodes * max_cycles``) is
      the configured one whatever ``num_envs`` is;
    * replay: each step adds ``count`` transitions to the buffer, in world order; capacity and
      ``learning_starts`` count transitions, as with one environment;
    * updates: after each step, the updates due are those the single-environment schedule does on the
      transition count (:func:`updates_due`: one per ``update_every`` transitions passed), each on a
      minibatch of ``batch_size``; so the number of updates, their size, and the replay ratio
      (``batch_size / update_every`` sampled transitions per stored one) are the single-environment ones.

    What differs from one environment: a round's episodes all run under the policy as it stands at each of
    their steps (with one environment, episode ``k + 1`` runs under the updates of episode ``k``), and the
    updates due during a step come together after it. Because the updates are kept, vectorising saves the
    environment and per-step inference time only; the update time, the larger part of a run once the
    environment is batched, stays as it was.

    Why the updates stay tied to transitions, not to steps of the batched env (as Stable-Baselines3's
    ``train_freq`` is): fewer updates per transition learnt less per episode (ATMA on spread with
    ``update_every`` 4x longer ended lower on every seed tried, whether each update drew 256 transitions or
    512; runs of 2026-12-16, not shipped). On CPU the updates' arithmetic, not Python, dominates at
    these batch sizes, so fewer but larger updates save little time either. To trade returns for time,
    raise ``update_every`` explicitly.
    """

    def __init__(self, task: str, n_agents: int, max_cycles: int, num_envs: int):
        self.task, self.n_agents, self.max_cycles, self.num_envs = task, n_agents, max_cycles, num_envs
        if num_envs == 1:
            self._env = make_env(task, n_agents, max_cycles)
            self.agents = self._env.possible_agents
            self.obs_dim = int(self._env.observation_space(self.agents[0]).shape[0])
            self.n_actions = int(self._env.action_space(self.agents[0]).n)
        else:
            self._env = None
            self.obs_dim, self.n_actions = obs_dim(task, n_agents), N_ACTIONS

    def reset(self, count: int, seed: int) -> np.ndarray:
        if self.num_envs == 1:
            return stack_obs(self._env.reset(seed=int(seed))[0], self.agents)[None]

        self._env = BatchedMPE(self.task, self.n_agents, count, seed=int(seed), max_cycles=self.max_cycles)
        return self._env.reset().numpy().astype(np.float32)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.num_envs == 1:
            next_d, rew_d, term_d, _, _ = self._env.step({a: int(actions[0, i]) for i, a in enumerate(self.agents)})
            return (stack_obs(next_d, self.agents)[None], np.array([[rew_d[a] for a in self.agents]], np.float32),
                    np.array([[term_d[a] for a in self.agents]], np.float32))
        obs, rew, _ = self._env.step(torch.from_numpy(np.ascontiguousarray(actions, np.int64)))
        return obs.numpy().astype(np.float32), rew.numpy().astype(np.float32), np.zeros(rew.shape, np.float32)

    def close(self) -> None:
        if self.num_envs == 1:
            self._env.close()


def make_episodes(cfg: Any):
    """The episodes a trainer's config asks for: :class:`ParallelEpisodes` on the plain task, or, with
    ``cfg.hidden_prior`` set, :class:`bnrl.envs.beliefs.BeliefEpisodes` (hidden factors drawn per
    episode, ``cfg.beliefs`` appended to every observation)."""
    if getattr(cfg, "hidden_prior", None) is None:
        return ParallelEpisodes(cfg.env, cfg.n_agents, cfg.max_cycles, cfg.num_envs)
    return BeliefEpisodes(cfg.env, cfg.n_agents, cfg.max_cycles, cfg.num_envs, cfg.hidden_prior, cfg.beliefs,
                          getattr(cfg, "hidden_warmup", 0))


def belief_meta(cfg: Any) -> dict[str, Any]:
    """What a checkpoint's ``meta`` records of the hidden factor and the beliefs its policy reads."""
    beliefs = getattr(cfg, "beliefs", "none")
    return {"hidden_prior": getattr(cfg, "hidden_prior", None), "beliefs": beliefs,
            "belief_size": belief_size(beliefs), "belief_summary": None if beliefs == "none" else SUMMARY}


def check_policy_beliefs(meta: dict[str, Any], beliefs: str | None, where) -> None:
    """``beliefs`` (None: any) must be what the checkpoint's policy was trained to read; else ConfigError."""
    trained = meta.get("beliefs", "none")
    if beliefs is not None and beliefs != trained:
        raise ConfigError(f"the policy in {where} was trained with beliefs={trained!r} but is asked to run with "
                          f"beliefs={beliefs!r}; run it with beliefs={trained!r} or train one with {beliefs!r}")
    check_trained_summary(meta, where)


def check_policy_input(obs: np.ndarray, meta: dict[str, Any]) -> None:
    """Observations must have the width the policy was trained on; say what the beliefs have to do with it."""
    width, want = np.shape(obs)[-1], meta["obs_dim"]
    if width != want:
        k = meta.get("belief_size", 0)
        raise ConfigError(f"the policy reads {want} numbers per agent ({want - k} observation + {k} belief, "
                          f"beliefs={meta.get('beliefs', 'none')!r}), got {width}: a belief vector of the wrong "
                          f"size, or beliefs given to a policy trained without them (or the reverse)")


def make_eval_env(env: str, n_agents: int, cfg: Any, render_mode: str | None = None):
    """The ParallelEnv a trained policy runs in: mpe2's task, or its hidden-factor version with the beliefs
    the policy reads appended (:class:`bnrl.envs.beliefs.BeliefObservations`)."""
    if getattr(cfg, "hidden_prior", None) is None:
        return make_env(env, n_agents, cfg.max_cycles, render_mode=render_mode)

    e = make_hidden_env(env, n_agents, cfg.hidden_prior, cfg.max_cycles, render_mode=render_mode)
    return e if cfg.beliefs == "none" else BeliefObservations(e, cfg.beliefs)
