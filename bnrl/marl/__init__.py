"""Multi-agent actor-critic trainers (Sec. 2.2 MADDPG, eqs 7-8; Sec. 3.3 ATMA, eqs 15-18).

``common`` holds what every trainer shares (replay buffer, Polyak updates, Gumbel-softmax actions, stacked
per-agent MLPs, the episode log, checkpoints, evaluation rollouts); each trainer is one module that reads
top to bottom.
"""

from __future__ import annotations

from bnrl.marl.maddpg import MADDPGConfig, evaluate, train

__all__ = ["MADDPGConfig", "evaluate", "train"]
