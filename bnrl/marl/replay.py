"""The replay buffer every multi-agent trainer shares: a ring of joint transitions, sampled per learner.

Conventions: arrays are in ``env.possible_agents`` order; a batch drawn for the per-agent learners is laid
out ``(n_learners, batch, n_agents, ...)`` so that each agent's learner gets its own independent sample
(as in the original MADDPG, where every agent draws its own minibatch indices).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from bnrl.errors import ConfigError


class ReplayBuffer:
    """A ring buffer of joint transitions ``(o, a, r, o', done)``, one row per environment step.

    ``obs``/``next_obs``: ``(capacity, n_agents, obs_dim)`` float32; ``act``: ``(capacity, n_agents)`` int64
    (discrete actions; one-hot on the way out); ``rew``/``done``: ``(capacity, n_agents)`` float32. ``done``
    is mpe2's *termination* (never set by these tasks); the time-limit truncation is not a terminal state.

    Storage: one float32 row per transition, ``[o (n*d), one-hot a (n*A), o' (n*d), r (n), done (n)]``, so a
    minibatch is one gather of whole rows (few cache lines each) rather than one per field, and the one-hot
    actions are stored, not built per sample; ``obs``, ``next_obs``, ``rew`` and ``done`` are views of it.
    """

    def __init__(self, capacity: int, n_agents: int, obs_dim: int, n_actions: int):
        self.capacity, self.n_agents, self.obs_dim, self.n_actions = int(capacity), n_agents, obs_dim, n_actions
        nd, na = n_agents * obs_dim, n_agents * n_actions
        widths = {"obs": nd, "act": na, "next_obs": nd, "rew": n_agents, "done": n_agents}
        ends = np.cumsum(list(widths.values()))
        self._cols = {k: slice(int(e - w), int(e)) for (k, w), e in zip(widths.items(), ends, strict=True)}
        self._rows = np.zeros((self.capacity, int(ends[-1])), np.float32)  # lazily paged: untouched rows cost nothing
        self.obs = self._field("obs").reshape(self.capacity, n_agents, obs_dim)
        self.next_obs = self._field("next_obs").reshape(self.capacity, n_agents, obs_dim)
        self._one_hot = self._field("act").reshape(self.capacity, n_agents, n_actions)
        self.rew, self.done = self._field("rew"), self._field("done")
        self.act = np.zeros((self.capacity, n_agents), np.int64)
        self._eye = np.eye(n_actions, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def _field(self, key: str) -> np.ndarray:
        return self._rows[:, self._cols[key]]

    def __len__(self) -> int:
        return self.size

    def _write(self, rows, obs, act, rew, next_obs, done) -> None:
        act = np.asarray(act)
        self.obs[rows], self.act[rows], self.rew[rows] = obs, act, rew
        self.next_obs[rows], self.done[rows] = next_obs, done
        self._one_hot[rows] = self._eye[act]

    def add(self, obs, act, rew, next_obs, done) -> None:
        self._write(self.pos, obs, act, rew, next_obs, done)
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(self, obs, act, rew, next_obs, done) -> None:
        """Add ``k`` transitions at once (leading axis ``k``), in order, as ``k`` calls of :meth:`add` would."""
        k = len(act)
        if k > self.capacity:  # only the last `capacity` rows would survive
            obs, act, rew, next_obs, done = (x[-self.capacity:] for x in (obs, act, rew, next_obs, done))
            self.pos = (self.pos + k - self.capacity) % self.capacity
            k = self.capacity
        end = self.pos + k
        rows = slice(self.pos, end) if end <= self.capacity else np.arange(self.pos, end) % self.capacity
        self._write(rows, obs, act, rew, next_obs, done)
        self.pos = end % self.capacity
        self.size = min(self.size + k, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int, n_learners: int) -> dict[str, torch.Tensor]:
        """``n_learners`` independent minibatches (with replacement), stacked on a leading axis.

        Returns tensors ``obs``/``next_obs`` ``(L, B, n, obs_dim)``, ``act`` ``(L, B, n, n_actions)``
        one-hot, ``rew``/``done`` ``(L, B, n)``, and ``obs_act`` ``(L, B, n*obs_dim + n*n_actions)``, the
        centralised critic's input ``[o_1..o_n, a_1..a_n]`` (a view of the gathered rows).
        """
        idx = rng.integers(0, self.size, size=(n_learners, batch_size))
        return self.batch(idx)

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """The rows ``idx`` (any integer array shape ``S``) as tensors with leading shape ``S`` (see :meth:`sample`)."""
        rows = torch.from_numpy(self._rows[idx])
        shape, c = tuple(np.shape(idx)), self._cols
        n = self.n_agents
        return {
            "obs": rows[..., c["obs"]].reshape(*shape, n, self.obs_dim).contiguous(),
            "act": rows[..., c["act"]].reshape(*shape, n, self.n_actions).contiguous(),
            "rew": rows[..., c["rew"]].contiguous(),
            "next_obs": rows[..., c["next_obs"]].reshape(*shape, n, self.obs_dim).contiguous(),
            "done": rows[..., c["done"]].contiguous(),
            "obs_act": rows[..., c["obs"].start:c["act"].stop],
        }

    def state_dict(self) -> dict[str, Any]:
        """The filled part of the buffer (tensors), for checkpoints."""
        n = self.size
        return {
            "capacity": self.capacity, "pos": self.pos, "size": n,
            **{k: torch.from_numpy(np.array(getattr(self, k)[:n], order="C"))
               for k in ("obs", "next_obs", "act", "rew", "done")},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ConfigError(f"checkpoint buffer capacity {state['capacity']} != configured {self.capacity}")
        n = int(state["size"])
        self._write(slice(0, n), *(state[k].numpy() for k in ("obs", "act", "rew", "next_obs", "done")))
        self.pos, self.size = int(state["pos"]), n
