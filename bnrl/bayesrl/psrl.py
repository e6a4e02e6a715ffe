"""Posterior sampling for reinforcement learning, PSRL (Osband, Russo & Van Roy 2013, Algorithm 1).

Sec 3.4's loop in its plainest form: keep the posterior over the environment's unknown parameters, and at the
start of every episode draw one MDP from it, solve that MDP by finite-horizon value iteration (eqs. 1-2),
and follow its optimal policy for the whole episode. Exploration comes from the draw alone: an (s, a) that
is poorly known is sometimes drawn as good, tried, and then known better.

The posterior is any *dynamics* object with ``update_one(s, a, r, s_next)`` and ``sample_mdp(rng) ->
(P [S, A, S], R [S, A])``: by default the independent conjugate prior of
:class:`bnrl.models.dynamics.TabularPosterior` (Dirichlet rows, Normal-Gamma rewards); pass a
a dynamics object built on a Pyro model fitted by NUTS to use a structured prior instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bnrl.mdp import greedy_policy, value_iteration
from bnrl.models.dynamics import TabularPosterior, TabularPrior


@dataclass
class PSRLConfig:
    """Hyperparameters of PSRL with the independent conjugate prior."""

    transition_concentration: float | None = None
    """Dirichlet concentration of every P(. | s, a); None: 1 / n_states (Osband et al. 2013's sparse prior,
    whose draws put most mass on few next states, as real transition rows do)"""
    reward_mean: float = 0.0
    """prior mean of every reward mean"""
    reward_kappa: float = 1.0
    """prior pseudo-count on each reward mean"""
    reward_shape: float = 1.0
    """Gamma shape of each reward precision"""
    reward_rate: float = 0.1
    """Gamma rate of each reward precision (0.1: a wide prior on an unvisited pair's mean reward, which is
    what makes PSRL try it; with 1.0 PSRL explored DeepSea far more slowly)"""


class PSRL:
    """PSRL over a tabular MDP of ``n_states`` x ``n_actions`` with episodes of ``horizon`` steps."""

    def __init__(self, n_states: int, n_actions: int, horizon: int, config: PSRLConfig | None = None,
                 seed: int = 0, dynamics=None):
        self.config = cfg = config or PSRLConfig()
        self.horizon = horizon
        self.rng = np.random.default_rng(seed)
        alpha = 1.0 / n_states if cfg.transition_concentration is None else cfg.transition_concentration
        self.dynamics = dynamics if dynamics is not None else TabularPosterior(TabularPrior(
            n_states, n_actions, alpha, cfg.reward_mean, cfg.reward_kappa,
            cfg.reward_shape, cfg.reward_rate))
        self.policy = np.zeros((horizon, n_states), dtype=np.int64)

    def begin_episode(self) -> None:
        # 1. draw one MDP from the posterior; 2. solve it (eqs. 1-2); 3. commit to its policy for the episode
        P, R = self.dynamics.sample_mdp(self.rng)
        Q, _ = value_iteration(P, R, self.horizon)
        self.policy = greedy_policy(Q)

    def act(self, h: int, s: int) -> int:
        return int(self.policy[h, s])

    def observe(self, h: int, s: int, a: int, r: float, s_next: int, terminated: bool) -> None:
        self.dynamics.update_one(s, a, r, s_next)

    def end_episode(self) -> None:
        pass
