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

# The linear control task: a DC servo motor with an unknown gain, registered with Gymnasium.
import gymnasium as _gym  # noqa: E402

from bnrl.envs.linear_control import DCMotorEnv, motor_matrices, motor_prior  # noqa: E402

LINEAR_ENV_ID = "bnrl/DCMotor-v0"
if LINEAR_ENV_ID not in _gym.registry:
    _gym.register(id=LINEAR_ENV_ID, entry_point="bnrl.envs.linear_control:DCMotorEnv")
__all__ += ["LINEAR_ENV_ID", "DCMotorEnv", "motor_matrices", "motor_prior"]

# The tabular Bayesian RL envs: RiverSwim and DeepSea, registered with Gymnasium.
from bnrl.envs.deepsea import DeepSeaEnv  # noqa: E402
from bnrl.envs.riverswim import RiverSwimEnv  # noqa: E402

RIVERSWIM_ENV_ID, DEEPSEA_ENV_ID = "bnrl/RiverSwim-v0", "bnrl/DeepSea-v0"
if RIVERSWIM_ENV_ID not in _gym.registry:
    _gym.register(id=RIVERSWIM_ENV_ID, entry_point="bnrl.envs.riverswim:RiverSwimEnv")
if DEEPSEA_ENV_ID not in _gym.registry:
    _gym.register(id=DEEPSEA_ENV_ID, entry_point="bnrl.envs.deepsea:DeepSeaEnv")
__all__ += ["DEEPSEA_ENV_ID", "RIVERSWIM_ENV_ID", "DeepSeaEnv", "RiverSwimEnv"]
