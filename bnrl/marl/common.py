"""Pieces every multi-agent trainer shares: replay buffer, Polyak updates, Gumbel-softmax actions and eq 7's
actor loss, stacked per-agent MLPs with per-agent gradient clipping, the config checks, episodes collected
from many worlds at once, the per-episode log, checkpoints, rollouts.

Conventions: arrays are in ``env.possible_agents`` order; a batch drawn for the per-agent learners is laid
out ``(n_learners, batch, n_agents, ...)`` so that each agent's learner gets its own independent sample
(as in the original MADDPG, where every agent draws its own minibatch indices).
"""

from __future__ import annotations

import json
import math
import os
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn

from bnrl.envs.batched import N_ACTIONS, BatchedMPE, obs_dim
from bnrl.envs.beliefs import (
    SUMMARY,
    BeliefEpisodes,
    BeliefObservations,
    belief_size,
    check_beliefs,
    check_trained_summary,
)
from bnrl.envs.hidden import check_warmup, fault_prior, make_hidden_env
from bnrl.envs.mpe import check_env_name, check_n_agents, make_env, stack_obs
from bnrl.errors import CheckpointError, ConfigError
from bnrl.io import RunCheckpoint, atomic_write_frame, read_checkpoint

LOG_COLUMNS = ("episode", "return", "critic_loss", "actor_loss")
"""Columns every trainer's ``log.csv`` starts with (``return`` = mean return per agent)."""


# --- seeding ----------------------------------------------------------------------------------------------
def seed_everything(seed: int, threads: int = 1) -> np.random.Generator:
    """Seed Python, NumPy's legacy state and torch; set torch's thread count; return a fresh Generator."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    torch.set_num_threads(int(threads))
    return np.random.default_rng(seed)


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """Every RNG state a trainer uses (torch's global generator and ``rng``), checkpoint-ready."""
    return {"torch": torch.get_rng_state(), "numpy": json.dumps(rng.bit_generator.state)}


def set_rng_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` saved."""
    torch.set_rng_state(state["torch"])
    rng.bit_generator.state = json.loads(state["numpy"])


# --- replay buffer ----------------------------------------------------------------------------------------
class ReplayBuffer:
    """A ring buffer of joint transitions ``(o, a, r, o', done)``, one row per environment step.

    ``obs``/``next_obs``: ``(capacity, n_agents, obs_dim)`` float32; ``act``: ``(capacity, n_agents)`` int64
    (discrete actions; one-hot on the way out); ``rew``/``done``: ``(capacity, n_agents)`` float32. ``done``
    is mpe2's *termination* (never set by these tasks); the time-limit truncation is not a terminal state.

    Storage: one float32 row per transition, ``[o (n*d), one-hot a (n*A), o' (n*d), r (n), done (n)]``, so a
    minibatch is one gather of whole rows (few cache lines each) rather than one per field, and the one-hot
    actions are stored, not built per sample; ``obs``, ``next_obs``, ``rew`` and ``done`` are views of it.
    """

    def __init__(self, capacity: int, n_agents: int, obs_dim: int, n_actions: int):
        self.capacity, self.n_agents, self.obs_dim, self.n_actions = int(capacity), n_agents, obs_dim, n_actions
        nd, na = n_agents * obs_dim, n_agents * n_actions
        widths = {"obs": nd, "act": na, "next_obs": nd, "rew": n_agents, "done": n_agents}
        ends = np.cumsum(list(widths.values()))
        self._cols = {k: slice(int(e - w), int(e)) for (k, w), e in zip(widths.items(), ends, strict=True)}
        self._rows = np.zeros((self.capacity, int(ends[-1])), np.float32)  # lazily paged: untouched rows cost nothing
        self.obs = self._field("obs").reshape(self.capacity, n_agents, obs_dim)
        self.next_obs = self._field("next_obs").reshape(self.capacity, n_agents, obs_dim)
        self._one_hot = self._field("act").reshape(self.capacity, n_agents, n_actions)
        self.rew, self.done = self._field("rew"), self._field("done")
        self.act = np.zeros((self.capacity, n_agents), np.int64)
        self._eye = np.eye(n_actions, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def _field(self, key: str) -> np.ndarray:
        return self._rows[:, self._cols[key]]

    def __len__(self) -> int:
        return self.size

    def _write(self, rows, obs, act, rew, next_obs, done) -> None:
        act = np.asarray(act)
        self.obs[rows], self.act[rows], self.rew[rows] = obs, act, rew
        self.next_obs[rows], self.done[rows] = next_obs, done
        self._one_hot[rows] = self._eye[act]

    def add(self, obs, act, rew, next_obs, done) -> None:
        self._write(self.pos, obs, act, rew, next_obs, done)
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add_batch(self, obs, act, rew, next_obs, done) -> None:
        """Add ``k`` transitions at once (leading axis ``k``), in order, as ``k`` calls of :meth:`add` would."""
        k = len(act)
        if k > self.capacity:  # only the last `capacity` rows would survive
            obs, act, rew, next_obs, done = (x[-self.capacity:] for x in (obs, act, rew, next_obs, done))
            self.pos = (self.pos + k - self.capacity) % self.capacity
            k = self.capacity
        end = self.pos + k
        rows = slice(self.pos, end) if end <= self.capacity else np.arange(self.pos, end) % self.capacity
        self._write(rows, obs, act, rew, next_obs, done)
        self.pos = end % self.capacity
        self.size = min(self.size + k, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int, n_learners: int) -> dict[str, torch.Tensor]:
        """``n_learners`` independent minibatches (with replacement), stacked on a leading axis.

        Returns tensors ``obs``/``next_obs`` ``(L, B, n, obs_dim)``, ``act`` ``(L, B, n, n_actions)``
        one-hot, ``rew``/``done`` ``(L, B, n)``, and ``obs_act`` ``(L, B, n*obs_dim + n*n_actions)``, the
        centralised critic's input ``[o_1..o_n, a_1..a_n]`` (a view of the gathered rows).
        """
        idx = rng.integers(0, self.size, size=(n_learners, batch_size))
        return self.batch(idx)

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """The rows ``idx`` (any integer array shape ``S``) as tensors with leading shape ``S`` (see :meth:`sample`)."""
        rows = torch.from_numpy(self._rows[idx])
        shape, c = tuple(np.shape(idx)), self._cols
        n = self.n_agents
        return {
            "obs": rows[..., c["obs"]].reshape(*shape, n, self.obs_dim).contiguous(),
            "act": rows[..., c["act"]].reshape(*shape, n, self.n_actions).contiguous(),
            "rew": rows[..., c["rew"]].contiguous(),
            "next_obs": rows[..., c["next_obs"]].reshape(*shape, n, self.obs_dim).contiguous(),
            "done": rows[..., c["done"]].contiguous(),
            "obs_act": rows[..., c["obs"].start:c["act"].stop],
        }

    def state_dict(self) -> dict[str, Any]:
        """The filled part of the buffer (tensors), for checkpoints."""
        n = self.size
        return {
            "capacity": self.capacity, "pos": self.pos, "size": n,
            **{k: torch.from_numpy(np.array(getattr(self, k)[:n], order="C"))
               for k in ("obs", "next_obs", "act", "rew", "done")},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ConfigError(f"checkpoint buffer capacity {state['capacity']} != configured {self.capacity}")
        n = int(state["size"])
        self._write(slice(0, n), *(state[k].numpy() for k in ("obs", "act", "rew", "next_obs", "done")))
        self.pos, self.size = int(state["pos"]), n


# --- networks ---------------------------------------------------------------------------------------------
class StackedMLP(nn.Module):
    """``n_models`` independent MLPs of the same shape evaluated in one batched matmul per layer.

    Input ``(n_models, batch, in_dim)`` -> output ``(n_models, batch, out_dim)``; model ``k`` only ever sees
    slice ``k``, so it is exactly ``n_models`` separate networks (separate parameters, separate gradients).
    ``len(hidden)`` ReLU layers; weights Glorot-uniform and biases zero (TensorFlow's ``fully_connected``
    defaults, which the original MADDPG used).
    """

    def __init__(self, n_models: int, in_dim: int, out_dim: int, hidden: tuple[int, ...] = (64, 64)):
        super().__init__()
        dims = (in_dim, *hidden, out_dim)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            bound = math.sqrt(6.0 / (a + b))
            self.weights.append(nn.Parameter(torch.empty(n_models, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.zeros(n_models, 1, b)))

    def forward(self, x: torch.Tensor, start: int = 0) -> torch.Tensor:
        """``start`` > 0: apply the layers from ``start`` on, ``x`` being layer ``start - 1``'s activated output."""
        # the ParameterLists' own dicts: indexing a ParameterList costs microseconds per item in Python
        weights, biases = tuple(self.weights._parameters.values()), tuple(self.biases._parameters.values())
        last = len(weights) - 1
        for k in range(start, last + 1):
            x = torch.baddbmm(biases[k], x, weights[k])
            if k < last:  # in place: baddbmm's backward does not need its output, relu's keeps it
                x = x.relu_()
        return x


def parameters_of(module: nn.Module) -> list[nn.Parameter]:
    """``list(module.parameters())``, in that order; for a :class:`StackedMLP` read off its ParameterLists'
    dicts (the recursive ``parameters()`` walk costs tens of microseconds a call in the training step)."""
    if type(module) is StackedMLP:
        return [*module.weights._parameters.values(), *module.biases._parameters.values()]
    return list(module.parameters())


def clip_grad_norm_per_model_(module: nn.Module, max_norm: float) -> None:
    """Clip every parameter tensor's gradient to norm ``max_norm``, separately for each stacked model.

    The original MADDPG clips each variable's gradient on its own (``tf.clip_by_norm`` per variable), not
    the global norm; for a :class:`StackedMLP` parameter ``(n_models, ...)`` that is one norm per slice.
    The factors of all slices are computed at once and applied in one multi-tensor call.
    """
    rows = [p.grad.view(p.grad.shape[0], -1) for p in parameters_of(module) if p.grad is not None]
    if not rows:
        return
    norms = torch.cat([torch.linalg.vector_norm(r, dim=1) for r in rows])  # one per (tensor, model)
    scale = (max_norm / torch.clamp(norms, min=max_norm)).unsqueeze(1)
    torch._foreach_mul_(rows, list(scale.split([len(r) for r in rows])))  # rows are views: grads scale in place


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: ``target <- (1 - tau) * target + tau * source`` (one fused call for every tensor)."""
    torch._foreach_lerp_(parameters_of(target), parameters_of(source), tau)


class FusedAdam(torch.optim.Adam):
    """``torch.optim.Adam(fused=True)`` with its per-step Python overhead cut: once every parameter has its
    state, :meth:`step` calls the fused kernel itself (what ``Adam.step`` ends in, so bit-identical; tested),
    and :meth:`zero_grad` sets the gradients to None directly. Anything else (a closure, amsgrad, several
    groups, the first step) goes through ``Adam.step``. The optimizer-step hooks and the profiler label
    that torch wraps around ``step`` are left out (nothing here registers any)."""

    def step(self, closure=None):
        group = self.param_groups[0] if len(self.param_groups) == 1 else None
        if (closure is not None or group is None or not group["fused"] or group["amsgrad"] or group["maximize"]
                or group["capturable"] or group["differentiable"] or group["decoupled_weight_decay"]
                or isinstance(group["lr"], torch.Tensor)):
            return super().step(closure)
        params = group["params"]
        states = [self.state.get(p) for p in params]
        if any(not s or p.grad is None for p, s in zip(params, states, strict=True)):
            return super().step()
        steps = [s["step"] for s in states]
        torch._foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(params, [p.grad for p in params], [s["exp_avg"] for s in states],
                           [s["exp_avg_sq"] for s in states], [], steps, amsgrad=False, lr=group["lr"],
                           beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"],
                           maximize=False, grad_scale=None, found_inf=None)
        return None

    step.hooked = True  # keep torch.optim.Optimizer from wrapping it in its profiling/hook layer

    def zero_grad(self, set_to_none: bool = True) -> None:
        if not set_to_none:
            return super().zero_grad(False)
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None


def make_adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam with torch's default settings, stepping every parameter tensor in one fused kernel
    (:class:`FusedAdam`) rather than a Python loop or a chain of multi-tensor calls: the same update rule
    (equal to the ``foreach`` one up to float rounding), a fraction of the per-step overhead. The state_dict
    is Adam's usual one, so checkpoints written with ``foreach`` load (and then step with ``foreach``)."""
    return FusedAdam(module.parameters(), lr=lr, fused=True)


def set_requires_grad(module: nn.Module, flag: bool) -> None:
    for p in parameters_of(module):
        p.requires_grad_(flag)


# --- actions ----------------------------------------------------------------------------------------------
def gumbel_noise(like: torch.Tensor) -> torch.Tensor:
    """Gumbel(0, 1) noise shaped as ``like`` (contiguous): the very draws ``F.gumbel_softmax`` takes,
    ``-log(E)`` with ``E = -torch.empty_like(like).exponential_()``, from the same generator in the same order.

    torch's CPU ``exponential_`` draws, element by element, a 53-bit uniform ``U`` (``random64``) and returns
    ``-log1p(-U)`` in float64 cast to the tensor's dtype; a float64 ``uniform_`` consumes the generator the
    same way, so ``-log1p(-U)`` vectorised gives the same numbers at a third of the cost (tested equal).
    """
    u = torch.empty(like.shape, dtype=torch.float64).uniform_()
    return u.neg_().log1p_().neg_().to(like.dtype).log_().neg_()


def _one_hot_argmax(z_t: torch.Tensor, top: torch.Tensor) -> torch.Tensor:
    """One-hot of ``argmax`` over the leading (action) axis of ``z_t``, whose maxima are ``top``, as floats:
    ``z_t == top`` where every column has one maximum; columns with tied maxima (or a NaN) get the first
    maximal index, as ``argmax`` gives it (torch's short-axis argmax is slow, so only then)."""
    hot = z_t == top
    if int(hot.sum()) != top.numel():
        idx = z_t.argmax(0)
        hot = idx == torch.arange(len(z_t)).reshape(-1, *([1] * idx.dim()))
    return hot.to(z_t.dtype)


class _StraightThroughGumbel(torch.autograd.Function):
    """``F.gumbel_softmax(logits, tau, hard=True)``: forward the one-hot of ``argmax(logits + g)``, backward
    the gradient of the relaxed sample ``softmax((logits + g) / tau)``, with the same noise ``g``.

    The reductions over the action axis run action-major (a short last axis makes torch's softmax and
    argmax kernels slow); softmax's backward is written out, ``s * (grad - sum(grad * s))``. The forward
    value is the exact one-hot (torch's ``y_hard - y_soft.detach() + y_soft`` is within a rounding of it).
    """

    @staticmethod
    def forward(ctx, logits: torch.Tensor, tau: float) -> torch.Tensor:
        z = logits + gumbel_noise(logits)
        if tau != 1.0:
            z = z / tau
        z_t = z.movedim(-1, 0).contiguous()  # (A, ...)
        top = z_t.amax(0)
        if ctx.needs_input_grad[0]:
            e_t = (z_t - top).exp_()
            ctx.save_for_backward(e_t.div_(e_t.sum(0)))
            ctx.tau = tau
        return _one_hot_argmax(z_t, top).movedim(0, -1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (s_t,) = ctx.saved_tensors
        g_t = grad.movedim(-1, 0)
        grad_z = s_t * (g_t - (g_t * s_t).sum(0))
        if ctx.tau != 1.0:
            grad_z = grad_z / ctx.tau
        return grad_z.movedim(0, -1), None


def gumbel_softmax_action(logits: torch.Tensor, tau: float = 1.0) -> torch.Tensor:
    """Differentiable discrete action for the policy gradient (eq 7): straight-through Gumbel-softmax.

    The forward value is a one-hot sample from ``softmax(logits)``; the backward pass uses the gradient of
    the relaxed sample ``softmax((logits + g) / tau)``. The same function (and the same noise draws) as
    ``F.gumbel_softmax(logits, tau, hard=True)``, in fewer and faster ops (:class:`_StraightThroughGumbel`).
    """
    return _StraightThroughGumbel.apply(logits, tau)


def actor_loss_eq7(logits: torch.Tensor, buffer_act: torch.Tensor, q_of: Callable[[torch.Tensor], torch.Tensor],
                   critic: nn.Module, actor_reg: float) -> torch.Tensor:
    """Eq 7, the deterministic policy gradient of MADDPG (and ATMA), as one loss per learner: ``(n,)``.

    Learner i's loss is ``-mean_B Q_i(o, a_1..a_i..a_n) + actor_reg * mean(logits_i^2)`` where ``a_i`` is
    :func:`gumbel_softmax_action` of its own ``logits[i]`` ``(n, B, A)`` (so the gradient reaches agent i's
    policy) and every other ``a_j`` is the replay buffer's, ``buffer_act`` ``(n or 1, B, n, A)``. ``q_of``
    maps the joint actions ``(n, B, n, A)`` to ``Q_i`` ``(n, B)``; with ``buffer_act=None`` it gets the own
    actions ``a_i`` ``(n, B, A)`` alone and takes the others from the buffer itself. The ``critic`` it uses is
    frozen meanwhile, so only the actors receive gradients. The ``1e-3 * mean(logits^2)`` term is the
    original MADDPG code's.
    """
    n = logits.shape[0]
    a_new = gumbel_softmax_action(logits)
    if buffer_act is None:  # q_of splices learner i's own action into its input itself
        acts = a_new
    else:
        mine = torch.eye(n, dtype=torch.bool).reshape(n, 1, n, 1)
        acts = torch.where(mine, a_new.unsqueeze(2), buffer_act)
    set_requires_grad(critic, False)
    q_pi = q_of(acts)
    set_requires_grad(critic, True)
    return -q_pi.mean(dim=1) + actor_reg * (logits**2).mean(dim=(1, 2))


@torch.no_grad()
def sample_actions(logits: torch.Tensor) -> torch.Tensor:
    """Integer actions sampled from ``softmax(logits)`` (Gumbel-max, same noise source as eq 7's)."""
    return (logits + gumbel_noise(logits)).argmax(dim=-1)  # F.gumbel_softmax(logits, hard=True)'s sample


@torch.no_grad()
def greedy_actions(logits: torch.Tensor) -> torch.Tensor:
    """Integer actions ``argmax(logits)``."""
    return logits.argmax(dim=-1)


# --- config checks --------------------------------------------------------------------------------------
def check_positive_ints(cfg: Any, names: tuple[str, ...]) -> None:
    """Each ``cfg.<name>`` must be an integer >= 1 (a bool or a float is refused): else :class:`ConfigError`."""
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")


def check_trainer_config(cfg: Any, int_fields: tuple[str, ...]) -> None:
    """The checks MADDPG's and ATMA's configs share: task, team, ``target_action``, the integer fields,
    ``tau``/``gamma``/``lr``/``grad_clip``, ``learning_starts`` and ``checkpoint_every``."""
    check_env_name(cfg.env)
    check_n_agents(cfg.n_agents)
    if cfg.target_action not in ("sample", "greedy"):
        raise ConfigError(f"target_action must be 'sample' or 'greedy', got {cfg.target_action!r}")
    check_positive_ints(cfg, ("episodes", "max_cycles", "batch_size", "hidden", "buffer_size", "update_every",
                              "threads", "num_envs", "learning_starts", *int_fields))
    if not 0.0 < cfg.tau <= 1.0 or not 0.0 <= cfg.gamma <= 1.0 or cfg.lr <= 0 or cfg.grad_clip <= 0:
        raise ConfigError("need 0 < tau <= 1, 0 <= gamma <= 1, lr > 0 and grad_clip > 0")
    c = cfg.checkpoint_every
    if isinstance(c, bool) or not isinstance(c, int | np.integer) or c < 0:
        raise ConfigError(f"checkpoint_every must be an integer >= 0, got {c!r}")
    if getattr(cfg, "hidden_prior", None) is not None or getattr(cfg, "beliefs", "none") != "none":
        if cfg.hidden_prior is not None:
            fault_prior(cfg.hidden_prior)
        check_beliefs(cfg.beliefs, cfg.hidden_prior)
    if getattr(cfg, "hidden_warmup", 0):
        check_warmup(cfg.hidden_warmup)
        if cfg.hidden_prior is None:
            raise ConfigError("hidden_warmup is a curriculum over the hidden factor's prior: set hidden_prior too")


# --- collecting episodes ----------------------------------------------------------------------------------
class ParallelEpisodes:
    """Episodes collected ``num_envs`` at a time, as NumPy arrays in ``possible_agents`` order.

    ``num_envs == 1`` steps mpe2's own ParallelEnv (the reference path; episode ``k`` is reset with the
    seed drawn for it); ``num_envs > 1`` steps :class:`bnrl.envs.batched.BatchedMPE`, which reproduces mpe2's
    physics and rewards, with one seed per round of episodes. ``reset(count, seed)`` starts ``count``
    episodes (``count <= num_envs``) and returns ``obs [count, n, obs_dim]`` float32; ``step(actions
    [count, n])`` returns ``(next_obs, rewards [count, n] float32, terminated [count, n] float32)``. The
    tasks never terminate (mpe2's default), and every episode lasts ``max_cycles`` steps.

    How a trainer's schedule maps onto ``num_envs`` worlds (ATMA's and MADDPG's ``train`` loops):

    * episodes: a *round* is ``count = min(num_envs, episodes left)`` episodes run side by side for
      ``max_cycles`` steps, so ``episodes`` (and the number of transitions, ``episodes * max_cycles``) is
      the configured one whatever ``num_envs`` is;
    * replay: each step adds ``count`` transitions to the buffer, in world order; capacity and
      ``learning_starts`` count transitions, as with one environment;
    * updates: after each step, the updates due are those the single-environment schedule does on the
      transition count (:func:`updates_due`: one per ``update_every`` transitions passed), each on a
      minibatch of ``batch_size``; so the number of updates, their size, and the replay ratio
      (``batch_size / update_every`` sampled transitions per stored one) are the single-environment ones.

    What differs from one environment: a round's episodes all run under the policy as it stands at each of
    their steps (with one environment, episode ``k + 1`` runs under the updates of episode ``k``), and the
    updates due during a step come together after it. Because the updates are kept, vectorising saves the
    environment and per-step inference time only; the update time, the larger part of a run once the
    environment is batched, stays as it was.

    Why the updates stay tied to transitions, not to steps of the batched env (as Stable-Baselines3's
    ``train_freq`` is): fewer updates per transition learnt less per episode (ATMA on spread with
    ``update_every`` 4x longer ended lower on every seed tried, whether each update drew 256 transitions or
    512; runs of 2026-12-16, not shipped). On CPU the updates' arithmetic, not Python, dominates at
    these batch sizes, so fewer but larger updates save little time either. To trade returns for time,
    raise ``update_every`` explicitly.
    """

    def __init__(self, task: str, n_agents: int, max_cycles: int, num_envs: int):
        self.task, self.n_agents, self.max_cycles, self.num_envs = task, n_agents, max_cycles, num_envs
        if num_envs == 1:
            self._env = make_env(task, n_agents, max_cycles)
            self.agents = self._env.possible_agents
            self.obs_dim = int(self._env.observation_space(self.agents[0]).shape[0])
            self.n_actions = int(self._env.action_space(self.agents[0]).n)
        else:
            self._env = None
            self.obs_dim, self.n_actions = obs_dim(task, n_agents), N_ACTIONS

    def reset(self, count: int, seed: int) -> np.ndarray:
        if self.num_envs == 1:
            return stack_obs(self._env.reset(seed=int(seed))[0], self.agents)[None]

        self._env = BatchedMPE(self.task, self.n_agents, count, seed=int(seed), max_cycles=self.max_cycles)
        return self._env.reset().numpy().astype(np.float32)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.num_envs == 1:
            next_d, rew_d, term_d, _, _ = self._env.step({a: int(actions[0, i]) for i, a in enumerate(self.agents)})
            return (stack_obs(next_d, self.agents)[None], np.array([[rew_d[a] for a in self.agents]], np.float32),
                    np.array([[term_d[a] for a in self.agents]], np.float32))
        obs, rew, _ = self._env.step(torch.from_numpy(np.ascontiguousarray(actions, np.int64)))
        return obs.numpy().astype(np.float32), rew.numpy().astype(np.float32), np.zeros(rew.shape, np.float32)

    def close(self) -> None:
        if self.num_envs == 1:
            self._env.close()


def make_episodes(cfg: Any):
    """The episodes a trainer's config asks for: :class:`ParallelEpisodes` on the plain task, or, with
    ``cfg.hidden_prior`` set, :class:`bnrl.envs.beliefs.BeliefEpisodes` (hidden factors drawn per
    episode, ``cfg.beliefs`` appended to every observation)."""
    if getattr(cfg, "hidden_prior", None) is None:
        return ParallelEpisodes(cfg.env, cfg.n_agents, cfg.max_cycles, cfg.num_envs)
    return BeliefEpisodes(cfg.env, cfg.n_agents, cfg.max_cycles, cfg.num_envs, cfg.hidden_prior, cfg.beliefs,
                          getattr(cfg, "hidden_warmup", 0))


def belief_meta(cfg: Any) -> dict[str, Any]:
    """What a checkpoint's ``meta`` records of the hidden factor and the beliefs its policy reads."""
    beliefs = getattr(cfg, "beliefs", "none")
    return {"hidden_prior": getattr(cfg, "hidden_prior", None), "beliefs": beliefs,
            "belief_size": belief_size(beliefs), "belief_summary": None if beliefs == "none" else SUMMARY}


def check_policy_beliefs(meta: dict[str, Any], beliefs: str | None, where) -> None:
    """``beliefs`` (None: any) must be what the checkpoint's policy was trained to read; else ConfigError."""
    trained = meta.get("beliefs", "none")
    if beliefs is not None and beliefs != trained:
        raise ConfigError(f"the policy in {where} was trained with beliefs={trained!r} but is asked to run with "
                          f"beliefs={beliefs!r}; run it with beliefs={trained!r} or train one with {beliefs!r}")
    check_trained_summary(meta, where)


def check_policy_input(obs: np.ndarray, meta: dict[str, Any]) -> None:
    """Observations must have the width the policy was trained on; say what the beliefs have to do with it."""
    width, want = np.shape(obs)[-1], meta["obs_dim"]
    if width != want:
        k = meta.get("belief_size", 0)
        raise ConfigError(f"the policy reads {want} numbers per agent ({want - k} observation + {k} belief, "
                          f"beliefs={meta.get('beliefs', 'none')!r}), got {width}: a belief vector of the wrong "
                          f"size, or beliefs given to a policy trained without them (or the reverse)")


def make_eval_env(env: str, n_agents: int, cfg: Any, render_mode: str | None = None):
    """The ParallelEnv a trained policy runs in: mpe2's task, or its hidden-factor version with the beliefs
    the policy reads appended (:class:`bnrl.envs.beliefs.BeliefObservations`)."""
    if getattr(cfg, "hidden_prior", None) is None:
        return make_env(env, n_agents, cfg.max_cycles, render_mode=render_mode)

    e = make_hidden_env(env, n_agents, cfg.hidden_prior, cfg.max_cycles, render_mode=render_mode)
    return e if cfg.beliefs == "none" else BeliefObservations(e, cfg.beliefs)


def updates_due(step_before: int, step_after: int, update_every: int) -> int:
    """How many multiples of ``update_every`` the transition count passed from ``step_before`` to
    ``step_after``: the single-environment schedule (one update every ``update_every`` transitions) kept
    when ``k`` worlds add ``k`` transitions per step."""
    return step_after // update_every - step_before // update_every


# --- episode log ------------------------------------------------------------------------------------------
@dataclass
class EpisodeLog:
    """Per-episode rows; ``frame()`` gives the DataFrame, ``write(path)`` the CSV (atomically)."""

    rows: list[dict[str, float]] = field(default_factory=list)

    def append(self, **row: float) -> None:
        self.rows.append(row)

    def frame(self) -> pd.DataFrame:
        frame = pd.DataFrame(self.rows)
        if frame.empty:
            frame = pd.DataFrame(columns=list(LOG_COLUMNS))
        return frame

    def write(self, path: str | os.PathLike) -> Path:
        return atomic_write_frame(self.frame(), path, index=False)

    def state_dict(self) -> dict[str, Any]:
        return {"rows": json.dumps(self.rows)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rows = json.loads(state["rows"])


def nanmean(values: list[float]) -> float:
    """Mean of ``values``, NaN when empty (an episode in which no update happened)."""
    return float(np.mean(values)) if values else float("nan")


def log_round(log: EpisodeLog, first_episode: int, ep_return: np.ndarray, critic_losses: list[float],
              actor_losses: list[float], global_step: int, max_cycles: int) -> int:
    """Log a round of ``len(ep_return)`` episodes collected side by side; return the next episode number.

    Row ``first_episode + j``: ``return`` = episode j's return averaged over agents (``ep_return [count, n]``);
    ``critic_loss``/``actor_loss`` = the means over the round's updates (shared by its episodes, which
    ran during them); ``steps`` = transitions collected up to episode j, counting the round's episodes as
    if laid end to end (with one environment, the step count at the episode's end).
    """
    count = len(ep_return)
    c_loss, a_loss = nanmean(critic_losses), nanmean(actor_losses)
    for j in range(count):
        log.append(episode=first_episode + j, **{"return": float(ep_return[j].mean())}, critic_loss=c_loss,
                   actor_loss=a_loss, steps=global_step - (count - 1 - j) * max_cycles)
    return first_episode + count


def checkpoint_due(before: int, after: int, every: int, total: int) -> bool:
    """Checkpoint after a round that ended at episode ``after`` (began at ``before``)? At the end, and
    whenever the round passed a multiple of ``every`` (0: only at the end)."""
    return after == total or (every > 0 and after // every > before // every)


# --- checkpoints ------------------------------------------------------------------------------------------
RESUMABLE: tuple[str, ...] = ("episodes", "out", "checkpoint_every", "progress", "threads")
"""The trainer settings a resumed run may change; every other one (and the seed) must be the checkpoint's."""


def _legacy(raw: dict) -> dict | None:
    """A trainer checkpoint of format 1 (``meta``, ``config`` and the state side by side) in format 2's terms."""
    meta = raw.get("meta")
    if not isinstance(meta, dict) or not isinstance(raw.get("config"), dict):
        return None
    return {"kind": meta.get("algo"), "config": raw["config"], "data": None,
            "state": {k: v for k, v in raw.items() if k != "config"}}


def run_checkpoint(cfg, algo: str, on_mismatch=None, normalise=None) -> RunCheckpoint:
    """``cfg.out/checkpoint.pt`` as the :class:`~bnrl.io.RunCheckpoint` of a ``algo`` run with config ``cfg``:
    a resume is refused unless every setting outside :data:`RESUMABLE` is the checkpoint's. ``normalise(config)``
    fills in what a format-1 checkpoint's config lacked (a trainer's older defaults)."""
    out = Path(cfg.out)

    def legacy(raw: dict) -> dict | None:
        saved = _legacy(raw)
        if saved is not None and normalise is not None:
            saved["config"] = normalise(saved["config"])
        return saved

    return RunCheckpoint(out / "checkpoint.pt", algo, cfg, resumable=RESUMABLE, defaults=type(cfg)(),
                         legacy=legacy, what="training checkpoint", on_mismatch=on_mismatch,
                         fix=f"pass the same config, or delete {out} (or use a new out folder) to start afresh")


def load_checkpoint(path: str | os.PathLike, algo: str | None = None, env: str | None = None,
                    n_agents: int | None = None) -> dict[str, Any]:
    """A trained run's checkpoint (its state, with ``config`` the settings it was trained with), checked to be
    the one asked for.

    A checkpoint carries ``meta = {"algo", "env", "n_agents", "obs_dim", "n_actions"}``. Passing ``algo``,
    ``env`` or ``n_agents`` that differ from the checkpoint's raises :class:`ConfigError` naming both.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise ConfigError(f"no checkpoint at {path}: train a run into that folder first")
    saved = read_checkpoint(path, legacy=_legacy, what="training checkpoint")
    state = saved["state"]
    meta = state.get("meta") if isinstance(state, dict) else None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path} is not a bnrl training checkpoint (no meta); move or delete it")
    for key, want in (("algo", algo), ("env", env), ("n_agents", n_agents)):
        if want is not None and meta[key] != want:
            raise ConfigError(
                f"checkpoint {path} was trained with {key}={meta[key]!r}, but {key}={want!r} was asked for; "
                f"use a new out folder (or {key}={meta[key]!r})"
            )
    return {**state, "config": saved["config"]}


# --- rollouts ---------------------------------------------------------------------------------------------
def rollout(env, policy: Callable[[np.ndarray], np.ndarray], episodes: int, seed: int = 0,
            frames: list | None = None) -> pd.DataFrame:
    """Run ``policy`` for ``episodes`` episodes; one row per episode (``episode``, ``return``).

    ``policy`` maps the stacked local observations ``(n_agents, obs_dim)`` (``possible_agents`` order) to
    integer actions ``(n_agents,)``. ``return`` is the episode's summed reward averaged over agents. Episode
    ``k`` is reset with the ``k``-th seed drawn from ``numpy.random.default_rng(seed)``. If ``frames`` is a
    list, ``env.render()`` is appended to it after the reset and after every step (make the env with
    ``render_mode="rgb_array"``).
    """
    rng = np.random.default_rng(seed)
    agents = env.possible_agents
    rows = []
    for ep in range(episodes):
        obs_d, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
        if frames is not None:
            frames.append(env.render())
        total = np.zeros(len(agents))
        while env.agents:
            act = np.asarray(policy(stack_obs(obs_d, agents)))
            obs_d, rew, _, _, _ = env.step({a: int(act[i]) for i, a in enumerate(agents)})
            total += [rew[a] for a in agents]
            if frames is not None:
                frames.append(env.render())
        rows.append({"episode": ep, "return": float(total.mean())})
    return pd.DataFrame(rows)


def batched_rollout(worlds, policy: Callable, max_cycles: int) -> np.ndarray:
    """One episode in each of ``worlds``' environments side by side (:class:`bnrl.envs.batched.BatchedMPE`):
    reset, then ``max_cycles`` steps of ``policy`` (observations ``[num_envs, n_agents, obs_dim]`` to int64
    actions ``[num_envs, n_agents]``). Returns each episode's summed reward averaged over agents, the quantity
    :func:`rollout` gives one mpe2 world at a time."""
    obs, total = worlds.reset(), np.zeros(worlds.num_envs)
    for _ in range(max_cycles):
        obs, rew, _ = worlds.step(policy(obs))
        total += rew.numpy().mean(axis=1)
    return total
