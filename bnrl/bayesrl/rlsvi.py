"""Randomised least-squares value iteration, RLSVI (Osband, Van Roy & Wen 2016, Algorithm 1), tabular.

Thompson sampling over value functions instead of over MDPs: at the start of every episode, going backwards
from the last step, regress the targets

    y = r + max_a' Q~_{h+1}(s', a')        (0 after the episode's end),

of every past transition at step h on one-hot (s, a) features with the Bayesian linear Q function of
:class:`bnrl.models.value.BayesianLinearQ` (Normal-Inverse-Gamma prior), draw one weight vector from its
posterior, and take it as Q~_h. Then act greedily on Q~ for the episode. Each step h has its own regression
(a time-inhomogeneous Q, as in the paper's finite-horizon version). The draw's randomness is what explores:
an (s, a) with few data keeps a wide posterior and is sometimes valued high.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from bnrl.models.value import BayesianLinearQ, onehot_posterior_draw


@dataclass
class RLSVIConfig:
    """Hyperparameters of RLSVI (the value model's prior)."""

    prior_mean: float = 0.0
    """prior mean of every Q~_h(s, a)"""
    prior_scale: float = 10.0
    """prior standard deviation of every Q~_h(s, a), in units of the noise sigma (wide: the returns of a
    20-step RiverSwim episode reach about 10, and a narrow prior explores too little)"""
    noise_shape: float = 2.0
    """inverse-gamma shape of the regression noise variance"""
    noise_scale: float = 1.0
    """inverse-gamma scale of the regression noise variance"""


class RLSVI:
    """Tabular RLSVI over ``n_states`` x ``n_actions`` with episodes of ``horizon`` steps."""

    def __init__(self, n_states: int, n_actions: int, horizon: int, config: RLSVIConfig | None = None,
                 seed: int = 0):
        self.config = cfg = config or RLSVIConfig()
        self.S, self.A, self.horizon = n_states, n_actions, horizon
        self.model = BayesianLinearQ(n_states * n_actions, cfg.prior_mean, cfg.prior_scale, cfg.noise_shape,
                                     cfg.noise_scale)
        self.generator = torch.Generator().manual_seed(int(seed))
        # one row per past episode and step: s, a, r, s_next, terminated (NaN-free; unused steps flagged)
        self.data: list[np.ndarray] = []
        self._episode = np.zeros((horizon, 5))
        self._steps = 0
        self.policy = np.zeros((horizon, n_states), dtype=np.int64)

    def begin_episode(self) -> None:
        H, S, A = self.horizon, self.S, self.A
        data = np.stack(self.data) if self.data else np.zeros((0, H, 5))
        q_next = np.zeros((S, A))
        for h in range(H - 1, -1, -1):
            rows = data[:, h]
            rows = rows[rows[:, 0] >= 0]
            s, a, r, s2, done = rows[:, 0].astype(int), rows[:, 1].astype(int), rows[:, 2], rows[:, 3].astype(int), rows[:, 4]
            y = r + np.where(done > 0, 0.0, q_next.max(-1)[s2])
            w = onehot_posterior_draw(self.model, s * A + a, y, self.generator)
            q_next = w.reshape(S, A)
            self.policy[h] = q_next.argmax(-1)

    def act(self, h: int, s: int) -> int:
        return int(self.policy[h, s])

    def observe(self, h: int, s: int, a: int, r: float, s_next: int, terminated: bool) -> None:
        self._episode[h] = (s, a, r, s_next, float(terminated or h == self.horizon - 1))
        self._steps = h + 1

    def end_episode(self) -> None:
        ep = self._episode.copy()
        ep[self._steps:, 0] = -1  # steps after an early end carry no data
        self.data.append(ep)
        self._episode = np.zeros((self.horizon, 5))
        self._steps = 0
