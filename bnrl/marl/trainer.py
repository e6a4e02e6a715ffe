"""What sets a trainer up: its config checks, the seeding of every generator, and the update schedule
(updates due per environment step, whatever the number of worlds collected at once)."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch

from bnrl.checks import check_choice, check_int, check_number
from bnrl.envs.beliefs import (
    check_beliefs,
)
from bnrl.envs.hidden import check_warmup, fault_prior
from bnrl.envs.mpe import check_env_name, check_n_agents
from bnrl.errors import ConfigError


def seed_everything(seed: int, threads: int = 1) -> np.random.Generator:
    """Seed Python, NumPy's legacy state and torch; set torch's thread count; return a fresh Generator."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    torch.set_num_threads(int(threads))
    return np.random.default_rng(seed)


def check_trainer_config(cfg: Any, int_fields: tuple[str, ...]) -> None:
    """The checks MADDPG's and ATMA's configs share: task, team, ``target_action``, the integer fields,
    ``tau``/``gamma``/``lr``/``grad_clip``, ``learning_starts`` and ``checkpoint_every``."""
    check_env_name(cfg.env)
    check_n_agents(cfg.n_agents)
    check_choice("target_action", cfg.target_action, ("sample", "greedy"))
    for name in ("episodes", "max_cycles", "batch_size", "hidden", "buffer_size", "update_every", "threads",
                 "num_envs", "learning_starts", *int_fields):
        check_int(name, getattr(cfg, name), minimum=1)
    check_number("tau", cfg.tau, above=0, maximum=1)
    check_number("gamma", cfg.gamma, minimum=0, maximum=1)
    check_number("lr", cfg.lr, above=0)
    check_number("grad_clip", cfg.grad_clip, above=0)
    check_int("checkpoint_every", cfg.checkpoint_every, minimum=0, hint="0: only at the end")
    if getattr(cfg, "hidden_prior", None) is not None or getattr(cfg, "beliefs", "none") != "none":
        if cfg.hidden_prior is not None:
            fault_prior(cfg.hidden_prior)
        check_beliefs(cfg.beliefs, cfg.hidden_prior)
    if getattr(cfg, "hidden_warmup", 0):
        check_warmup(cfg.hidden_warmup)
        if cfg.hidden_prior is None:
            raise ConfigError("hidden_warmup is a curriculum over the hidden factor's prior: set hidden_prior too")


def updates_due(step_before: int, step_after: int, update_every: int) -> int:
    """How many multiples of ``update_every`` the transition count passed from ``step_before`` to
    ``step_after``: the single-environment schedule (one update every ``update_every`` transitions) kept
    when ``k`` worlds add ``k`` transitions per step."""
    return step_after // update_every - step_before // update_every
