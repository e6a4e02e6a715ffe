"""What the control loops share: their options (a config dataclass plus overrides), the default team
policy, and their checkpoints (refused unless written by the same loop and settings)."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict

from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import N_MOVES, landmark_policy, observed_moves
from bnrl.errors import ConfigError
from bnrl.io import load_torch_checkpoint


def load_loop_checkpoint(cfg, version: int, resumable: tuple[str, ...], what: str, key: str = "rows") -> dict:
    """``cfg.checkpoint`` as a dict, after checking its ``version``, that it holds ``key``, that every setting
    outside ``resumable`` equals ``cfg``'s, and that it holds at most ``cfg.episodes`` episodes."""
    state = load_torch_checkpoint(cfg.checkpoint, what=f"{what} checkpoint")
    if not isinstance(state, dict) or state.get("version") != version or key not in state:
        raise ConfigError(f"{cfg.checkpoint} is not a {what} checkpoint of this bnrl; remove it")
    saved, now, default = json.loads(state["config"]), asdict(cfg), asdict(type(cfg)())
    # a setting newer than the checkpoint was written with its default
    differ = sorted(k for k in now if k not in resumable and saved.get(k, default[k]) != now[k])
    if differ:
        raise ConfigError(f"checkpoint {cfg.checkpoint} was written with other settings ({', '.join(differ)}); "
                          "use another checkpoint file or the same settings")
    if state["episodes_done"] > cfg.episodes:
        raise ConfigError(f"checkpoint {cfg.checkpoint} already holds {state['episodes_done']} episodes, more than "
                          f"episodes={cfg.episodes}")
    return state


def merged_config(cls, config, overrides: dict):
    """``cls(**config's fields, **overrides)``; :class:`ConfigError` for a config of another type or an
    override that is not a field."""
    if config is not None and not isinstance(config, cls):
        raise ConfigError(f"config must be a {cls.__name__} (or None), got {type(config).__name__}")
    unknown = sorted(set(overrides) - set(cls.__dataclass_fields__))
    if unknown:
        raise ConfigError(f"unknown option(s) {unknown}; {cls.__name__}'s fields are "
                          f"{sorted(cls.__dataclass_fields__)}")
    return cls(**{**(asdict(config) if config is not None else {}), **overrides})


def team_policy(policy: Callable | None, env: str) -> Callable:
    """``policy``, or :func:`~bnrl.envs.uncertain.landmark_policy` on spread when it is None."""
    if policy is None:
        if env != "spread":
            raise ConfigError(f"the default landmark_policy is for spread; pass a policy for {env!r}")
        policy = landmark_policy
    if not callable(policy):
        raise ConfigError(f"policy must be a callable obs -> moves, got {type(policy).__name__}")
    return policy


def desired_moves(policy: Callable, obs, n_agents: int):
    """The team policy's desired moves for stacked observations, checked: ``n_agents`` moves in 0..4."""
    import numpy as np

    wanted = np.asarray(policy(obs), dtype=int)
    if wanted.shape != (n_agents,) or wanted.min() < 0 or wanted.max() >= N_MOVES:
        raise ConfigError(f"the policy must return {n_agents} moves in 0..{N_MOVES - 1}, got {wanted!r}")
    return wanted


def team_step(env, agents, obs, command, wanted):
    """Step 6: one step of the joint ``command``. Returns the next observations (a dict), the rewards
    ``(n_agents,)``, how many agents' executed move was the ``wanted`` one (ground truth, for evaluation),
    and the moves read off the velocities (:func:`~bnrl.envs.uncertain.observed_moves`; None after the
    last step)."""
    import numpy as np

    obs_d, rew, _, _, infos = env.step({a: int(command[i]) for i, a in enumerate(agents)})
    hits = sum(infos[a]["executed_action"] == wanted[i] for i, a in enumerate(agents))
    seen = observed_moves(obs, stack_obs(obs_d, agents)) if obs_d else None
    return obs_d, np.array([rew[a] for a in agents], dtype=float), int(hits), seen


def check_policy_fits(policy: Callable, cfg, env) -> None:
    """Refuse a trained policy (one with ``env`` / ``obs_dim`` attributes, :func:`~bnrl.control.loop.atma_policy`)
    whose task or observation size is not the loop's."""
    agents = env.possible_agents
    trained_env, obs_dim = getattr(policy, "env", None), getattr(policy, "obs_dim", None)
    if trained_env is not None and trained_env != cfg.env:
        raise ConfigError(f"the policy was trained on {trained_env!r} but the loop runs {cfg.env!r}; "
                          f"pass env={trained_env!r}")
    if obs_dim is not None and obs_dim != env.observation_space(agents[0]).shape[0]:
        raise ConfigError(f"the policy reads {obs_dim} numbers per observation, {cfg.env} with "
                          f"n_agents={cfg.n_agents} gives {env.observation_space(agents[0]).shape[0]}; "
                          "use the team size it was trained with")
