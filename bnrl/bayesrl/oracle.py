"""The oracle: it knows the true MDP and follows its optimal policy, the reference of every regret.

Its expected regret is exactly 0; its realised regret (optimal value minus the episode's return) is a
zero-mean random walk whose spread shows how noisy a realised-regret curve is.
"""

from __future__ import annotations

from dataclasses import dataclass

from bnrl.mdp import TabularMDP


@dataclass
class OracleConfig:
    """The oracle has no hyperparameters."""


class Oracle:
    """Act optimally in ``mdp`` (a :class:`bnrl.mdp.TabularMDP`)."""

    def __init__(self, mdp: TabularMDP, config: OracleConfig | None = None, seed: int = 0):
        self.config = config or OracleConfig()
        self.policy = mdp.optimal_policy()

    def begin_episode(self) -> None:
        pass

    def act(self, h: int, s: int) -> int:
        return int(self.policy[h, s])

    def observe(self, h: int, s: int, a: int, r: float, s_next: int, terminated: bool) -> None:
        pass

    def end_episode(self) -> None:
        pass
