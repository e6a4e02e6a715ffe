"""What the two RL searches share (:mod:`bnrl.structure.rlss` over graphs, :mod:`bnrl.structure.rlss_orders`
over orders): the encoder and the critic, the actor-critic update and the stopping rule, and the checkpoint.

Both loops import this module and neither imports the other's loop; ``cfg`` is an
:class:`~bnrl.structure.rlss.RLSSConfig` throughout.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import torch
from torch import nn

from bnrl.io import RunCheckpoint, read_checkpoint

__all__ = ["HISTORY_COLUMNS", "ORDER_OPTIONS", "RESUMABLE", "Critic", "end_iteration", "make_encoder",
           "read_search", "reinforce_step", "restore", "search_checkpoint", "snapshot"]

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
def _legacy(raw: dict) -> dict | None:
    """A search checkpoint of format 1 (config, data fingerprint and state side by side) in format 2's terms."""
    if raw.get("version") != 1 or not isinstance(raw.get("state"), dict) or "fingerprint" not in raw:
        return None
    kind = "rlss-orders" if "best_order" in raw["state"] else "rlss-graphs"
    return {"kind": kind, "config": raw["config"], "data": raw["fingerprint"],
            "state": {k: v for k, v in raw.items() if k not in ("version", "config", "fingerprint")}}


def search_checkpoint(path, cfg, frame: pd.DataFrame, kind: str = "graphs") -> RunCheckpoint:
    """``path`` as the :class:`~bnrl.io.RunCheckpoint` of a search over ``kind`` (``"graphs"`` or ``"orders"``)
    on ``frame``: a resume is refused unless it was made on the same data, over the same kind of search and with
    the same options outside :data:`RESUMABLE`. A graph search's path does not depend on the order search's
    options (nor did checkpoints made before those options existed): they are compared for order searches only."""
    resumable = RESUMABLE if kind == "orders" else (*RESUMABLE, *ORDER_OPTIONS)
    return RunCheckpoint(path, f"rlss-{kind}", cfg, data=frame, resumable=resumable, defaults=type(cfg)(),
                         legacy=_legacy, weights_only=False, what="RLSS checkpoint",
                         fix=f"pass the same options, or delete {path} (or pass resume=False) to start afresh")


def read_search(path) -> dict:
    """The loop state (iteration, best graph or order, history, ...) a search checkpoint of either format holds,
    for readers of a finished search (the benchmarks' attribution of what each part finds)."""
    return read_checkpoint(path, legacy=_legacy, weights_only=False, what="RLSS checkpoint")["state"]["state"]


def snapshot(actor, critic, opt_actor, opt_critic, gen, rng, state: dict) -> dict:
    """What a search checkpoint holds: the networks, their optimisers, both generators and the loop's state."""
    return {"actor": actor.state_dict(), "critic": critic.state_dict(), "opt_actor": opt_actor.state_dict(),
            "opt_critic": opt_critic.state_dict(), "torch_rng": gen.get_state(), "numpy_rng": rng.bit_generator.state,
            "state": {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in state.items()}}


def restore(ck: dict, actor, critic, opt_actor, opt_critic, gen, rng, state: dict) -> None:
    """Put a :func:`snapshot` back into the networks, optimisers, generators and ``state``."""
    actor.load_state_dict(ck["actor"])
    critic.load_state_dict(ck["critic"])
    opt_actor.load_state_dict(ck["opt_actor"])
    opt_critic.load_state_dict(ck["opt_critic"])
    gen.set_state(ck["torch_rng"])
    rng.bit_generator.state = ck["numpy_rng"]
    state.update(ck["state"])
