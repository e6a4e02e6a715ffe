"""Multi-agent environments (Sec. 4.3): the spread, line and formation particle tasks through PettingZoo."""

from __future__ import annotations

from bnrl.envs.mpe import (
    ENV_NAMES,
    OBS_MODES,
    global_observation,
    make_env,
    policy_inputs,
    random_policy_episode_returns,
    random_policy_return,
    stack_obs,
)

__all__ = [
    "ENV_NAMES",
    "OBS_MODES",
    "global_observation",
    "make_env",
    "policy_inputs",
    "random_policy_episode_returns",
    "random_policy_return",
    "stack_obs",
]
