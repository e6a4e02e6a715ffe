"""What the two RL searches share (:mod:`bnrl.structure.rlss` over graphs, :mod:`bnrl.structure.rlss_orders`
over orders): the encoder and the critic, the actor-critic update and the stopping rule, and the checkpoint.

Both loops import this module and neither imports the other's loop; ``cfg`` is an
:class:`~bnrl.structure.rlss.RLSSConfig` throughout.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict

import numpy as np
import pandas as pd
import torch
from torch import nn

from bnrl.errors import ConfigError
from bnrl.io import load_torch_checkpoint

__all__ = ["CHECKPOINT_VERSION", "HISTORY_COLUMNS", "ORDER_OPTIONS", "RESUMABLE", "Critic", "data_fingerprint",
           "end_iteration", "load_checkpoint", "make_encoder", "reinforce_step"]

#: The format of a search checkpoint (graphs or orders).
CHECKPOINT_VERSION = 1
# Options that may change between an interrupted run and its resumption (they do not alter the search path).
RESUMABLE = ("n_iterations", "time_budget_s", "patience", "certify", "checkpoint_every", "progress", "threads",
             "prune_threshold", "prune_standardize", "prune_greedy", "prune_moves", "order_restarts",
             "order_polish")
# (the prune_* options act after the search, so RLSS, RLSS_P and RLSS_CP can share one search checkpoint)
# The order search's options: compared only when resuming an order search.
ORDER_OPTIONS = ("search", "orders_from_d", "order_reward_rows")

#: The columns of a fitted search's ``history_``.
HISTORY_COLUMNS = [
    "iteration",
    "mean_reward",
    "best_score",
    "mean_h",
    "lambda1",
    "lambda2",
    "dag_fraction",
    "seconds",
]


# ----------------------------------------------------------------------------------------------------------
# the update and the stopping rule
# ----------------------------------------------------------------------------------------------------------
def reinforce_step(cfg, state: dict, rew: np.ndarray, enc: torch.Tensor, log_prob: torch.Tensor,
                   entropy: torch.Tensor, actor: nn.Module, critic: nn.Module, opt_actor, opt_critic,
                   per_input: int) -> float:
    """One actor-critic update (RL-BIC's): advantage ``reward - moving baseline - critic``, standardised over
    the batch (``normalize_advantage``), REINFORCE on ``log_prob`` with an entropy bonus, the critic regressed
    on ``reward - baseline``; both clipped and stepped by Adam. Updates ``state["baseline"]``; returns the
    batch's mean reward."""
    rew_t = torch.as_tensor(rew, dtype=torch.float32)
    mean_r = float(rew.mean())
    b = mean_r if state["baseline"] is None else state["baseline"]
    b = cfg.baseline_decay * b + (1 - cfg.baseline_decay) * mean_r
    state["baseline"] = b
    value = critic(enc.detach()).repeat_interleave(per_input)
    adv = (rew_t - b - value).detach()
    if cfg.normalize_advantage:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    loss_actor = -(adv * log_prob.float()).mean() - cfg.entropy_weight * entropy
    loss_critic = nn.functional.mse_loss(value, rew_t - b)
    opt_actor.zero_grad()
    loss_actor.backward()
    nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
    opt_actor.step()
    opt_critic.zero_grad()
    loss_critic.backward()
    nn.utils.clip_grad_norm_(critic.parameters(), cfg.max_grad_norm)
    opt_critic.step()
    return mean_r


def end_iteration(cfg, state: dict, it: int, t_start: float, row: tuple, bar, save_checkpoint
                  ) -> str | None:
    """An iteration's bookkeeping: the ``history`` row (``row`` plus the seconds so far), the progress bar,
    the checkpoint; returns ``"time_budget"`` or ``"patience"`` (no better DAG or order for ``patience``
    iterations) when the search must stop before ``n_iterations``, else None."""
    state["iteration"] = it
    elapsed = time.perf_counter() - t_start
    state["seconds"] = elapsed
    row = (*row, elapsed)
    if it % cfg.log_every == 0 or it == cfg.n_iterations:
        state["history"].append(row)
    bar.update(1)
    if it % cfg.checkpoint_every == 0:
        save_checkpoint()
    out_of_time = cfg.time_budget_s is not None and elapsed >= cfg.time_budget_s
    out_of_patience = cfg.patience is not None and it - state["last_improved"] >= cfg.patience
    if (out_of_time or out_of_patience) and it < cfg.n_iterations:
        if not state["history"] or state["history"][-1][0] != it:
            state["history"].append(row)
        return "time_budget" if out_of_time else "patience"
    return None


# ----------------------------------------------------------------------------------------------------------
# networks
# ----------------------------------------------------------------------------------------------------------
def make_encoder(cfg) -> nn.Module:
    """The variable-token encoder: a transformer (``encoder="attention"``) or a per-token MLP."""
    k = cfg.hidden_dim
    if cfg.encoder == "attention":
        layer = nn.TransformerEncoderLayer(k, cfg.n_heads, dim_feedforward=2 * k, dropout=0.0, batch_first=True)
        return nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
    blocks: list[nn.Module] = []
    for _ in range(cfg.n_layers):
        blocks += [nn.Linear(k, k), nn.ReLU()]
    return nn.Sequential(*blocks, nn.LayerNorm(k))


class Critic(nn.Module):
    """Predicts the reward (minus the moving baseline) from the mean-pooled encoding (RL-BIC)."""

    def __init__(self, cfg):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(cfg.hidden_dim, cfg.critic_hidden), nn.ReLU(), nn.Linear(cfg.critic_hidden, 1)
        )

    def forward(self, enc: torch.Tensor) -> torch.Tensor:
        return self.net(enc.mean(dim=-2)).squeeze(-1)


# ----------------------------------------------------------------------------------------------------------
# checkpoints
# ----------------------------------------------------------------------------------------------------------
def data_fingerprint(frame: pd.DataFrame) -> str:
    """The data's identity in a checkpoint: SHA-256 of its float64 values and its column names."""
    h = hashlib.sha256(np.ascontiguousarray(frame.to_numpy(dtype="float64")).tobytes())
    h.update(repr(list(frame.columns)).encode())
    return h.hexdigest()


def load_checkpoint(
    path, cfg, fingerprint, actor, critic, opt_actor, opt_critic, gen, rng, state, kind: str = "graphs"
) -> None:
    """Restore a search from ``path`` into the networks, optimisers, generators and ``state``: refused
    (:class:`ConfigError`) unless it is an RLSS checkpoint of this version, made on the same data
    (``fingerprint``), over the same kind of search (``kind``: ``"graphs"`` or ``"orders"``) and with the same
    options outside :data:`RESUMABLE`."""
    ck = load_torch_checkpoint(path, weights_only=False, what="RLSS checkpoint")
    if not isinstance(ck, dict) or ck.get("version") != CHECKPOINT_VERSION:
        raise ConfigError(
            f"{path} is not an RLSS checkpoint of this version; delete it or pass resume=False"
        )
    if ck["fingerprint"] != fingerprint:
        raise ConfigError(
            f"checkpoint {path} was made on different data; use another checkpoint path or resume=False"
        )
    now = asdict(cfg)
    if ("best_order" in ck["state"]) != (kind == "orders"):
        raise ConfigError(
            f"checkpoint {path} holds a search over {'orders' if kind == 'graphs' else 'graphs'}, and this fit "
            f"searches over {kind} (RLSSConfig.search); use another checkpoint path, or resume=False"
        )
    # a graph search's path does not depend on the order search's options (nor did checkpoints made before
    # those options existed): they are compared for order-search checkpoints only
    ignore = RESUMABLE if "best_order" in ck["state"] else (*RESUMABLE, *ORDER_OPTIONS)
    diff = sorted(k for k in now if k not in ignore and ck["config"].get(k) != now[k])
    if diff:
        raise ConfigError(
            f"checkpoint {path} was made with different options {diff}; use the same options, another "
            "checkpoint path, or resume=False"
        )
    actor.load_state_dict(ck["actor"])
    critic.load_state_dict(ck["critic"])
    opt_actor.load_state_dict(ck["opt_actor"])
    opt_critic.load_state_dict(ck["opt_critic"])
    gen.set_state(ck["torch_rng"])
    rng.bit_generator.state = ck["numpy_rng"]
    state.update(ck["state"])
