"""What the control loops share: their options (a config dataclass plus overrides), the default team
policy, and their checkpoints (refused unless written by the same loop and settings)."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict

from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import N_MOVES, landmark_policy, observed_moves
from bnrl.errors import ConfigError
from bnrl.io import RunCheckpoint, refuse_fewer


def loop_checkpoint(cfg, kind: str, resumable: tuple[str, ...], key: str = "rows") -> RunCheckpoint:
    """``cfg.checkpoint`` as the :class:`~bnrl.io.RunCheckpoint` of a ``kind`` loop (``"control-loop"``,
    ``"coupled-loop"``): refused unless every setting outside ``resumable`` equals ``cfg``'s (a setting newer
    than the checkpoint was written with its default). A checkpoint of format 1 (its config as JSON beside the
    state, ``key`` among them) keeps resuming."""

    def legacy(raw: dict) -> dict | None:
        if raw.get("version") != 1 or key not in raw or "config" not in raw:
            return None
        return {"kind": kind, "config": json.loads(raw["config"]), "data": None,
                "state": {k: v for k, v in raw.items() if k not in ("version", "config")}}

    return RunCheckpoint(cfg.checkpoint, kind, cfg, resumable=resumable, defaults=type(cfg)(), legacy=legacy,
                         what=f"{kind} checkpoint",
                         fix=f"pass the same settings, or use another checkpoint file (or delete {cfg.checkpoint})")


def load_loop(ckpt: RunCheckpoint, episodes: int) -> dict:
    """The loop's saved state, refused if it already holds more than ``episodes`` episodes."""
    state = ckpt.load()
    refuse_fewer(ckpt.path, state["episodes_done"], episodes)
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
