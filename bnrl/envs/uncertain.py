"""An uncertain environment for the Sec 3.4 control loop: the particle tasks with faulty actuators.

Sec 3.4 models "unknown environmental parameters" with a prior and learns their posterior from what the
agents observe. bnrl's reading (one the paper leaves open) is an actuator fault: every step, agent ``i``'s
commanded move is executed as its mirror image (left <-> right, down <-> up; :data:`MIRROR`) with a
probability ``fault_prob[i]`` that the agents do not know. No-op stays no-op. Rewards, observations and
dynamics are otherwise mpe2's.

:class:`FaultyActuators` is a PettingZoo ``ParallelEnv`` wrapper (it passes
``pettingzoo.test.parallel_api_test``). Its RNG is seeded by ``reset(seed=...)``, so the same seeds give
the same faults. ``infos[agent]["executed_action"]`` reports what the actuator did: ground truth for
evaluation and tests; bnrl's controllers never read it, they infer the move from the observed velocity
(:func:`observed_moves`).
"""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Real

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from bnrl.envs.mpe import check_env_name, make_env
from bnrl.errors import ConfigError

__all__ = ["MIRROR", "MOVE_VECTORS", "N_MOVES", "READ_TOLERANCE", "FaultyActuators", "check_fault_prob",
           "landmark_policy", "make_faulty_env", "observed_moves"]

#: mpe2's discrete moves: 0 no-op, 1 left, 2 right, 3 down, 4 up.
N_MOVES = 5
#: The fault: a commanded move is executed as its mirror image.
MIRROR = np.array([0, 2, 1, 4, 3])
# mpe2's dynamics (core.World): v' = (1 - damping) v + (force / mass) dt, force = 5 * unit move.
_DAMPING, _DT, _SENSITIVITY = 0.25, 0.1, 5.0
#: The unit acceleration of each move (x, y), in :data:`MIRROR`'s order.
MOVE_VECTORS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=float)


def check_fault_prob(fault_prob, n_agents: int) -> np.ndarray:
    """``fault_prob`` as one probability per agent, or :class:`ConfigError` naming what is wrong."""
    if isinstance(fault_prob, Real) and not isinstance(fault_prob, bool):
        probs = np.full(n_agents, float(fault_prob))
    elif isinstance(fault_prob, Sequence | np.ndarray) and not isinstance(fault_prob, str):
        probs = np.asarray(fault_prob, dtype=float) if all(
            isinstance(p, Real) and not isinstance(p, bool) for p in fault_prob) else np.array([np.nan])
        if probs.shape != (n_agents,):
            raise ConfigError(f"fault_prob must be one probability or one per agent ({n_agents}), got {fault_prob!r}")
    else:
        raise ConfigError(f"fault_prob must be a probability in [0, 1] or one per agent, got {fault_prob!r}")
    if not np.all((probs >= 0) & (probs <= 1)):
        raise ConfigError(f"fault_prob must lie in [0, 1], got {fault_prob!r}")
    return probs


class FaultyActuators(BaseParallelWrapper):
    """Wrap an mpe2 ``ParallelEnv`` so that each agent's move is mirrored with probability ``fault_prob[i]``."""

    def __init__(self, env, fault_prob=0.5):
        super().__init__(env)
        self.fault_prob = check_fault_prob(fault_prob, len(env.possible_agents))
        self._rng = np.random.default_rng()

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(int(seed) + 1)  # not the inner env's stream
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        executed = {}
        for i, agent in enumerate(self.env.possible_agents):
            if agent in actions:
                a = int(actions[agent])
                if not 0 <= a < N_MOVES:
                    raise ConfigError(f"{agent}'s action {actions[agent]!r} is not a move 0..{N_MOVES - 1}")
                executed[agent] = int(MIRROR[a]) if self._rng.random() < self.fault_prob[i] else a
        obs, rew, term, trunc, infos = self.env.step(executed)
        infos = {agent: {**infos.get(agent, {}), "executed_action": executed[agent]} for agent in infos}
        return obs, rew, term, trunc, infos


def make_faulty_env(name: str = "spread", n_agents: int = 3, fault_prob=0.5, max_cycles: int = 25,
                    render_mode: str | None = None) -> FaultyActuators:
    """``make_env(name, n_agents, max_cycles)`` with :class:`FaultyActuators` around it."""
    check_env_name(name)
    return FaultyActuators(make_env(name, n_agents, max_cycles, render_mode=render_mode), fault_prob)


#: Largest distance (in units of one move's acceleration) between the observed acceleration and a move's.
READ_TOLERANCE = 0.25


def observed_moves(obs_before: np.ndarray, obs_after: np.ndarray) -> np.ndarray:
    """The move each agent's actuator made, read off its observed velocity (``obs[:, 0:2]`` in all tasks).

    ``dv = v' - (1 - damping) v`` is the step's acceleration times ``dt``: ``0.5`` along one axis for a move,
    ``0`` for no-op, plus contact forces when agents collide. The move is the nearest of the five unit
    accelerations (:data:`MIRROR`'s order), or ``-1`` (unreadable) when even the nearest is farther than
    :data:`READ_TOLERANCE`: a collision's contact force hides the move. Inputs: stacked observations
    ``(n_agents, obs_dim)``.
    """
    before, after = np.asarray(obs_before, dtype=float), np.asarray(obs_after, dtype=float)
    if before.shape != after.shape or before.ndim != 2 or before.shape[1] < 2:
        raise ConfigError(f"observations must be two (n_agents, obs_dim) arrays of one shape, got "
                          f"{before.shape} and {after.shape}")
    dv = (after[:, :2] - (1 - _DAMPING) * before[:, :2]) / (_SENSITIVITY * _DT)
    dist = ((dv[:, None, :] - MOVE_VECTORS[None]) ** 2).sum(axis=2)
    move = dist.argmin(axis=1)
    return np.where(dist.min(axis=1) <= READ_TOLERANCE**2, move, -1)


def landmark_policy(obs: np.ndarray) -> np.ndarray:
    """A scripted spread policy: agent ``i`` moves along the larger axis towards landmark ``i``.

    spread's observation is ``[vel, pos, landmark rel. positions, ...]``, so landmark ``i`` is at
    ``obs[i, 4 + 2i : 6 + 2i]`` relative to agent ``i``. A cheap team policy for tests and tutorials.
    """
    obs = np.asarray(obs, dtype=float)
    n = obs.shape[0]
    rel = np.stack([obs[i, 4 + 2 * i : 6 + 2 * i] for i in range(n)])
    horizontal = np.abs(rel[:, 0]) >= np.abs(rel[:, 1])
    moves = np.where(horizontal, np.where(rel[:, 0] < 0, 1, 2), np.where(rel[:, 1] < 0, 3, 4))
    return np.where(np.abs(rel).max(axis=1) < 0.05, 0, moves)
