"""ATMA: the attention-based multi-agent actor-critic of Sec. 3.3 (eqs 15-18), CleanRL style.

ATMA is MADDPG (:mod:`bnrl.marl.maddpg`: eqs 7-8, target networks, replay buffer, straight-through
Gumbel-softmax, the original's schedule and hyperparameters) with both networks replaced by attention over
the set of agents. Everything but the two networks is MADDPG's.

What each network sees:

* actor ``mu`` (Sec. 3.3's "global observation"): agent i's query is its own local observation ``o_i``;
  keys and values are *all* agents' local observations ``o_1..o_n`` (itself included), through shared
  matrices ``Q``, ``K``, ``V`` (no bias):

  - eq 15: ``w_ij = softmax_j( (Q o_i) . (K o_j) / kappa )`` with ``kappa = sqrt(key_dim)``;
  - eqs 16-17: ``h_i = sum_j w_ij V o_j``;
  - eq 18: ``m_i = f(o_i, h_i)``, an MLP (two ``hidden``-unit ReLU layers) on ``[o_i, h_i]`` whose output is
    the 5 action logits.

  There is no positional encoding, so ``mu(o_i, {o_j})`` is invariant to the order of the other agents, and
  with ``share_policy=True`` (the default: one set of weights for all the homogeneous agents) the same
  weights run for any team size whose observations have the same length.
* critic ``Q_i`` (centralised; its fusion differs from the actor's because its input is state-action pairs,
  as Sec. 3.3 says). Design: every agent's pair is embedded, ``e_j = relu(W_e [o_j, a_j] + b_e)``
  (``a_j`` one-hot); agent i's embedding queries all agents' embeddings with a *separate* attention
  (its own ``Q_c``, ``K_c``, ``V_c``; eqs 15-17 on ``e`` instead of ``o``), giving ``c_i``; then
  ``Q_i = g(e_i, c_i)``, an MLP (two ``hidden``-unit ReLU layers) on ``[e_i, c_i]``. It is size-agnostic
  and order-invariant in the other agents like the actor; with ``share_policy`` one critic serves every
  agent (``e_i`` tells it whose value it is).

With ``share_policy=False`` each agent has its own actor and critic weights (the same architectures,
stacked), which ties the networks to the team size.

Entity attention (``attention="entity"``): the networks above attend over agents, each token a whole
observation ``o_j``, whose length on spread grows with N. With entity attention each agent's view is split into
tokens, one per entity (itself, each landmark, each other agent, each with its type one-hot;
:mod:`bnrl.marl.entities`), and eqs 15-17 run over agent i's tokens with its self token as the query
(:class:`EntityEncoder`; eq 18's ``o_i`` is the self token's embedding). No actor weight depends on N or on
the number of landmarks, so one actor runs at any team size on all three tasks. The critic is only used in
training: by default (``entity_critic="agent"``) it is the agent-level critic above on the flat observations,
tied to the trained N; ``entity_critic="entity"`` summarises each agent's tokens the same way (its own
encoder) and then attends over the agents, so it too runs at any N, but that per-agent summary loses which
landmark in one agent's view is which in another's, and it learnt less on spread.

Training is MADDPG's: eq 8's target ``y_i = r_i + gamma (1 - done) Q'_i(o', a')`` with ``a'_j`` drawn from
the target actor, eq 7's actor loss with agent i's buffer action replaced by its Gumbel-softmax action,
per-tensor gradient clipping, Polyak targets, MADDPG's lr, gamma, tau and network widths. With shared
weights the n agents' losses are summed into one step, computed on ONE minibatch (``shared_minibatch``;
MADDPG draws one per agent), so the target and critic passes run once rather than n times.

ATMA's update schedule is its own (the paper gives none): an update every 25 steps (once per episode) on
256 transitions, from 100 stored episodes on, where MADDPG updates every 100 steps on 1,024 transitions
from 1,024 episodes on; ``bnrl bench marl`` measures both schedules (its results, not this docstring, hold
the numbers) and runs ``maddpg_sched`` (MADDPG with this schedule) as the control that
separates the schedule's share of the gain from the attention's.

Episodes are collected ``num_envs`` at a time, with MADDPG's semantics (see :mod:`bnrl.marl.maddpg`).

Beliefs (Sec 3.4 Steps 5 and 8): with ``hidden_prior`` set, each agent's fault probability is drawn
anew every episode (:mod:`bnrl.envs.hidden`), and ``beliefs="posterior"`` appends agent j's belief vector
``b_j`` (the exact posterior's mean and sd of its fault probability given the episode so far,
:mod:`bnrl.envs.beliefs`) to its observation. Each agent's token in the attention is then ``[o_j, b_j]``:
agent i's query carries its own belief, and the keys and values carry every agent's, so eq 15's weights and
eq 17's ``h_i`` aggregate the beliefs with the rest of the observations, and the critic's ``e_j`` embed them
with ``(o_j, a_j)``. The networks are unchanged but for their input width; the checkpoint records the
beliefs and their size, and a policy run with other beliefs (or none) is a :class:`ConfigError`.

``train(config)`` writes ``out/log.csv`` (``episode``, ``return`` = mean return per agent, ``critic_loss``,
``actor_loss``, ``steps``) and ``out/checkpoint.pt`` with MADDPG's semantics (resume, seeds).
``evaluate(out, n_agents=M)`` runs a trained shared policy with ``M`` agents without retraining (transfer).
An entity-attention policy runs at any M on every task. An agent-level one needs observations of the same
length: line's and formation's keep theirs for every N, spread's grow with N (18 numbers at N=3, 24 at N=4), so
an agent-level spread policy cannot run at another size and says so. The checkpoint records the layout its
networks read (``meta["attention"]``, ``meta["layout"]``); resuming or loading it with another attention or
another task raises :class:`~bnrl.errors.LayoutMismatchError` naming both layouts.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from torch import nn
from tqdm.auto import tqdm

from bnrl.checks import check_choice, check_number
from bnrl.envs.batched import obs_dim as flat_dim
from bnrl.envs.mpe import check_n_agents, make_env
from bnrl.errors import CheckpointError, ConfigError, LayoutMismatchError
from bnrl.marl.actions import actor_loss_eq7, greedy_actions, gumbel_softmax_action, sample_actions
from bnrl.marl.checkpoints import checkpoint_due, load_checkpoint, rng_state, run_checkpoint, set_rng_state
from bnrl.marl.entities import describe_layout, entity_tokens, token_dim
from bnrl.marl.episodes import (
    belief_meta,
    check_policy_beliefs,
    check_policy_input,
    make_episodes,
    make_eval_env,
)
from bnrl.marl.log import EpisodeLog, log_round
from bnrl.marl.networks import StackedMLP, clip_grad_norm_per_model_, make_adam, soft_update
from bnrl.marl.replay import ReplayBuffer
from bnrl.marl.rollouts import rollout
from bnrl.marl.trainer import check_trainer_config, seed_everything, updates_due

ALGO = "atma"
NUM_ENVS = 16
"""Default number of episodes collected at once."""
ATTENTIONS = ("agent", "entity")
"""What the attention of eqs 15-17 runs over: every agent's whole observation, or entity tokens."""


@dataclass
class ATMAConfig:
    env: str = "spread"
    """the task: spread, line or formation"""
    n_agents: int = 3
    """number of agents N (>= 2)"""
    episodes: int = 5000
    """number of training episodes"""
    max_cycles: int = 25
    """steps per episode (the episode is truncated after it)"""
    lr: float = 1e-2
    """Adam learning rate of actor and critic (MADDPG's)"""
    gamma: float = 0.95
    """discount factor of eq 8"""
    tau: float = 0.01
    """Polyak rate of the target networks: target <- (1 - tau) * target + tau * online"""
    batch_size: int = 256
    """minibatch size (ATMA's schedule, see the module docstring; MADDPG: 1024)"""
    hidden: int = 64
    """units in each of the two hidden ReLU layers of the fusion MLPs f (actor) and g (critic)"""
    embed: int = 64
    """key/value width of the attention (Q, K, V map to it) and of the critic's (o_j, a_j) embedding"""
    kappa: float | None = None
    """eq 15's normalisation factor; None = sqrt(embed), the scaled dot product"""
    share_policy: bool = True
    """one set of actor (and critic) weights for all the homogeneous agents: lets a policy run at any N"""
    attention: str = "agent"
    """what eqs 15-17 attend over. ``agent``: agent i's whole observation o_i queries every o_j (the paper's
    Sec 3.3 reading; it ties spread's networks to N, whose o_i grows with N). ``entity``: o_i is split into
    tokens (self, each landmark, each other agent, bnrl.marl.entities) and agent i's self token queries its
    tokens, so one actor runs at any N on all three tasks (needs share_policy; the critic: entity_critic).
    The default is ``agent`` because every shipped Figs 11-13 result was made with it; with the agent-level
    critic (entity_critic's default) the entity actor learnt more on spread at the trained size, at about
    the same CPU time (``bnrl bench marl_transfer``, seeds 0-1, measures both); choose ``entity`` to move
    a policy across N (``bnrl bench marl --algos atma_entity,atma_agent`` compares them on every task)"""
    entity_layers: int = 1
    """with attention="entity": rounds of attention over the tokens; the first ``entity_layers - 1`` let every
    token attend to every other (so a landmark token can see which agents are near it), the last is the self
    token's query of eqs 15-17"""
    entity_heads: int = 1
    """with attention="entity": attention heads of each round (each its own eq 15 weights over the tokens, so
    the self token can attend to several entities at once); embed must be a multiple of it"""
    entity_critic: str = "agent"
    """with attention="entity": the centralised critic. ``agent``: agent-level ATMACritic on the flat
    observations (tied to the trained N; only the actor moves across N); ``entity``: EntityCritic over entity
    tokens (runs at any N). Default agent: the entity critic summarises each agent's tokens separately, so it
    loses which landmark in one agent's view is which in another's (spread's reward needs that), and its runs
    learnt less (benchmarks/results/marl_transfer_spread); checkpoints from before this option are entity"""
    shared_minibatch: bool = True
    """with share_policy: one minibatch trains every agent's loss (each agent's eq 8 target, Q and eq 7
    actor loss on the same transitions), so the target and critic passes run once instead of n times;
    False: one minibatch per agent, as MADDPG"""
    buffer_size: int = 1_000_000
    """replay buffer capacity, in environment steps"""
    update_every: int = 25
    """transitions between two updates (one per 25-step episode; MADDPG: 100), whatever num_envs is: fewer
    updates, even larger ones at the same replay ratio, learnt less (bnrl.marl.episodes.ParallelEpisodes)"""
    learning_starts: int = 100 * 25
    """stored transitions before the first update (100 episodes; MADDPG: 1,024 episodes)"""
    grad_clip: float = 0.5
    """gradient norm clip, per parameter tensor (as MADDPG)"""
    actor_reg: float = 1e-3
    """weight of MADDPG's actor-logit regulariser mean(logits^2)"""
    target_action: str = "sample"
    """a'_j of eq 8: sample (Gumbel-softmax sample of the target actor) or greedy (arg-max)"""
    seed: int = 0
    """seed of torch, NumPy and the environment resets"""
    threads: int = 1
    """torch CPU threads"""
    num_envs: int = NUM_ENVS
    """episodes collected at once (bnrl.envs.batched.BatchedMPE); 1 = one mpe2 environment, the reference
    path; the replay ratio stays the single-environment one (see bnrl.marl.trainer.updates_due)"""
    hidden_prior: str | None = None
    """hidden factors (bnrl.envs.hidden.PRIORS, e.g. bimodal): each agent's mirror-fault probability drawn
    anew every episode; None = the plain task"""
    beliefs: str = "none"
    """what is appended to each agent's observation: none, posterior (the exact posterior's mean and sd of
    its fault probability, bnrl.envs.beliefs) or oracle (the true factor and 0)"""
    hidden_warmup: int = 0
    """a curriculum: the first hidden_warmup episodes draw the factors from bnrl.envs.hidden.WARMUP_PRIOR
    (bimodal), the rest from hidden_prior (bnrl.envs.beliefs.BeliefEpisodes)"""
    checkpoint_every: int = 500
    """episodes between checkpoints (and log.csv writes); 0 = only at the end"""
    out: str = "runs/atma"
    """run folder: log.csv and checkpoint.pt; a folder holding a checkpoint is resumed"""
    progress: bool = True
    """show a tqdm progress bar"""


def _check_config(cfg: ATMAConfig) -> None:
    check_trainer_config(cfg, ("embed", "entity_layers", "entity_heads"))
    if cfg.embed % cfg.entity_heads:
        raise ConfigError(f"embed={cfg.embed} must be a multiple of entity_heads={cfg.entity_heads}")
    check_number("kappa", cfg.kappa, above=0, optional=True, hint="None: sqrt(embed)")
    check_choice("attention", cfg.attention, ATTENTIONS)
    check_choice("entity_critic", cfg.entity_critic, ATTENTIONS)
    if cfg.attention == "entity" and not cfg.share_policy:
        raise ConfigError("attention='entity' runs one shared network at any team size: it needs "
                          "share_policy=True (or use attention='agent' for one network per agent)")


# --- eqs 15-18 -------------------------------------------------------------------------------------------
SMALL_SET = 8
"""Largest set :func:`attend` runs by its explicit products (more than one query); larger sets, and a single
query, go through torch's fused scaled-dot-product kernel, whose fixed cost per call dominates at a few
agents (``benchmarks/bench_update.py`` measures the update both ways)."""


def attention_weights(q_i: torch.Tensor, K_all: torch.Tensor, kappa: float) -> torch.Tensor:
    """Eq 15: ``w_ij = softmax_j(q_i . k_j / kappa)`` with ``q_i = Q o_i`` and ``k_j = K o_j``.

    ``q_i``: ``(..., n_queries, d_k)``; ``K_all``: ``(..., n, d_k)`` (one row per agent j) -> ``w``:
    ``(..., n_queries, n)``, each row summing to 1. With ``kappa = sqrt(d_k)`` it is the scaled dot product.
    The scores are formed as ``(..., n, n_queries)`` and normalised over their second-to-last axis, so ``w``
    is a transposed view: the same numbers, and torch's softmax over a last axis of a few agents is
    several times slower than over an outer one.
    """
    return torch.softmax((K_all @ q_i.transpose(-1, -2)) * (1.0 / kappa), dim=-2).transpose(-1, -2)


def aggregate(w: torch.Tensor, V_all: torch.Tensor) -> torch.Tensor:
    """Eqs 16-17: ``h_i = sum_j w_ij v_j`` with ``v_j = V o_j``: ``(..., nq, n)``, ``(..., n, d_v)`` -> ``(..., nq, d_v)``."""
    return w @ V_all


def attend(q: torch.Tensor, K_all: torch.Tensor, V_all: torch.Tensor, kappa: float) -> torch.Tensor:
    """Eqs 15-17 in one call, ``aggregate(attention_weights(q, K, kappa), V)`` (tested equal), for the training
    passes that never read the weights: by exactly those two products for small sets (``SMALL_SET``), else
    through torch's fused scaled-dot-product kernel (``scale = 1 / kappa``), which does not build ``w``."""
    if q.shape[-2] > 1 and K_all.shape[-2] <= SMALL_SET:
        return aggregate(attention_weights(q, K_all, kappa), V_all)
    return F.scaled_dot_product_attention(q, K_all, V_all, scale=1.0 / kappa)


def _one(p: torch.Tensor) -> torch.Tensor:
    """A one-model stacked parameter ``(1, ...)`` as ``(...)``: a view, whose gradient is a reshape (indexing
    ``p[0]`` would scatter it into a fresh zero tensor)."""
    return p.squeeze(0)


def _glorot(m: int, a: int, b: int) -> nn.Parameter:
    bound = math.sqrt(6.0 / (a + b))
    return nn.Parameter(torch.empty(m, a, b).uniform_(-bound, bound))


class SetAttention(nn.Module):
    """Eqs 15-17 with ``n_models`` stacked sets of bias-free ``Q``, ``K``, ``V`` matrices.

    ``forward(x_query (M, S, nq, d_in), x_set (M, S, n, d_in))`` -> ``(h (M, S, nq, d_v), w (M, S, nq, n))``;
    model ``m`` only sees slice ``m``. No positional encoding: permuting ``x_set``'s rows leaves ``h`` as it is.
    ``heads > 1`` splits ``Q o``, ``K o``, ``V o`` into that many equal parts, each with its own eq 15 weights
    (``kappa = sqrt(d_k / heads)`` by default), and concatenates the parts of ``h``; ``w`` is then their mean.
    ``need_weights=False`` returns ``w = None`` and computes ``h`` by :func:`attend`.
    """

    def __init__(self, n_models: int, d_in: int, d_k: int, d_v: int, kappa: float | None = None, heads: int = 1):
        super().__init__()
        if d_k % heads or d_v % heads:
            raise ConfigError(f"the attention width ({d_k}) must be a multiple of heads={heads}")
        self.Wq, self.Wk, self.Wv = _glorot(n_models, d_in, d_k), _glorot(n_models, d_in, d_k), _glorot(
            n_models, d_in, d_v)
        self.heads = int(heads)
        self.kappa = float(kappa) if kappa is not None else math.sqrt(d_k // heads)

    def project(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(x Q, x K, x V)`` of one model (``n_models == 1``): ``(..., d_in)`` -> three ``(..., d)``."""
        return x @ _one(self.Wq), x @ _one(self.Wk), x @ _one(self.Wv)

    def forward(self, x_query: torch.Tensor, x_set: torch.Tensor,
                need_weights: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        if self.Wq.shape[0] == 1:  # one model: plain matrix products (one GEMM each, not a batch of small ones)
            q, k, v = x_query @ _one(self.Wq), x_set @ _one(self.Wk), x_set @ _one(self.Wv)
        else:
            q = torch.einsum("msqd,mdk->msqk", x_query, self.Wq)
            k = torch.einsum("msjd,mdk->msjk", x_set, self.Wk)
            v = torch.einsum("msjd,mdk->msjk", x_set, self.Wv)
        if self.heads > 1:  # (..., rows, H * d) -> (..., H, rows, d)
            q, k, v = (x.unflatten(-1, (self.heads, -1)).transpose(-2, -3) for x in (q, k, v))
            if not need_weights:
                return attend(q, k, v, self.kappa).transpose(-2, -3).flatten(-2), None
            w = attention_weights(q, k, self.kappa)
            return aggregate(w, v).transpose(-2, -3).flatten(-2), w.mean(dim=-3)
        if not need_weights:
            return attend(q, k, v, self.kappa), None
        w = attention_weights(q, k, self.kappa)
        return aggregate(w, v), w


def _queries(x: torch.Tensor, n_models: int) -> torch.Tensor:
    """``(S, n, f)`` -> ``(M, S, nq, f)``: shared weights (M=1) query with every agent, else model i with agent i."""
    if n_models == 1:
        return x.unsqueeze(0)
    return x.transpose(0, 1).unsqueeze(2)


def _sets(x: torch.Tensor, n_models: int) -> torch.Tensor:
    """``(S, n, f)`` -> ``(M, S, n, f)``: every model attends over all n agents of its sample."""
    return x.unsqueeze(0).expand(n_models, *x.shape)


def _unlayout(y: torch.Tensor, n_models: int) -> torch.Tensor:
    """Inverse of :func:`_queries`: ``(M, S, nq, f)`` -> ``(S, n, f)``."""
    if n_models == 1:
        return y[0]
    return y[:, :, 0].transpose(0, 1)


def _mlp(net: StackedMLP, x: torch.Tensor) -> torch.Tensor:
    """A :class:`StackedMLP` on ``(M, S, nq, in)`` -> ``(M, S, nq, out)``."""
    M, S, nq, _ = x.shape
    return net(x.reshape(M, S * nq, -1)).reshape(M, S, nq, -1)


class ATMAActor(nn.Module):
    """The policy of eqs 15-18: ``(..., n, obs_dim)`` local observations -> ``(..., n, n_actions)`` logits.

    Agent i's logits are ``f([o_i, h_i])`` with ``h_i`` agent i's attention over all n observations; any
    ``n`` works with shared weights (``n_models=1``); ``n_models=n`` gives agent i its own weights.
    """

    def __init__(self, n_models: int, obs_dim: int, n_actions: int, embed: int = 64, hidden: int = 64,
                 kappa: float | None = None):
        super().__init__()
        self.n_models = n_models
        self.attention = SetAttention(n_models, obs_dim, embed, embed, kappa)
        self.fuse = StackedMLP(n_models, obs_dim + embed, n_actions, (hidden, hidden))  # f of eq 18

    def forward(self, obs: torch.Tensor, return_weights: bool = False):
        lead, (n, d) = obs.shape[:-2], obs.shape[-2:]
        x = obs.reshape(-1, n, d)
        if self.n_models == 1 and self.attention.heads == 1 and not return_weights:  # shared weights, as below
            q, k, v = self.attention.project(x)  # every agent's query, key and value
            h = attend(q, k, v, self.attention.kappa)
            return _dense(self.fuse, torch.cat([x, h], dim=-1)).reshape(*lead, n, -1)
        xq = _queries(x, self.n_models)
        h, w = self.attention(xq, _sets(x, self.n_models), need_weights=return_weights)
        logits = _unlayout(_mlp(self.fuse, torch.cat([xq, h], dim=-1)), self.n_models)
        logits = logits.reshape(*lead, n, -1)
        if return_weights:
            return logits, _unlayout(w, self.n_models).reshape(*lead, n, n)
        return logits


class ATMACritic(nn.Module):
    """The centralised critic: ``(..., n, obs_dim)``, ``(..., n, n_actions)`` -> ``Q_i`` ``(..., n)``.

    ``e_j = relu(W_e [o_j, a_j] + b_e)``; agent i's ``e_i`` queries all ``e_j`` with its own attention
    (eqs 15-17 on embeddings), ``c_i = sum_j w_ij V_c e_j``; ``Q_i = g([e_i, c_i])``.
    """

    def __init__(self, n_models: int, obs_dim: int, n_actions: int, embed: int = 64, hidden: int = 64,
                 kappa: float | None = None):
        super().__init__()
        self.n_models = n_models
        self.encode = StackedMLP(n_models, obs_dim + n_actions, embed, ())
        self.attention = SetAttention(n_models, embed, embed, embed, kappa)
        self.head = StackedMLP(n_models, 2 * embed, 1, (hidden, hidden))  # g

    def embed(self, obs: torch.Tensor, act: torch.Tensor, obs_part: torch.Tensor | None = None) -> torch.Tensor:
        """``e_j = relu(W_e [o_j, a_j] + b_e)`` of one model (``n_models == 1``): ``(..., d)``, ``(..., A)`` ->
        ``(..., E)``, as ``(W_o o_j + b_e) + W_a a_j`` on the two row blocks of ``W_e`` (no concatenated copy);
        ``obs_part``: the first term, :meth:`embed_obs`, when it is already at hand."""
        W = _one(self.encode.weights[0])
        if obs_part is None:
            obs_part = self.embed_obs(obs)
        e = torch.addmm(obs_part.reshape(-1, W.shape[1]), act.reshape(-1, act.shape[-1]), W[obs.shape[-1]:])
        return e.relu_().reshape(*act.shape[:-1], -1)

    def embed_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """``W_o o_j + b_e``: the observation's share of :meth:`embed` (no action, no relu)."""
        W = _one(self.encode.weights[0])
        return torch.addmm(_one(self.encode.biases[0]), obs.reshape(-1, obs.shape[-1]), W[:obs.shape[-1]])

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        lead, n = obs.shape[:-2], obs.shape[-2]
        if self.n_models == 1:  # shared weights: the same steps as below, as plain products on (S, n, .)
            e = torch.relu(_dense(self.encode, torch.cat([obs, act], dim=-1)))
            q, k, v = self.attention.project(e)
            c = attend(q, k, v, self.attention.kappa)
            return _dense(self.head, torch.cat([e, c], dim=-1)).squeeze(-1)
        x = torch.cat([obs, act], dim=-1).reshape(-1, n, obs.shape[-1] + act.shape[-1])
        M, S = self.n_models, x.shape[0]
        e = torch.relu(self.encode(_sets(x, M).reshape(M, S * n, -1))).reshape(M, S, n, -1)  # (M, S, n, E)
        eq = e if M == 1 else e[torch.arange(M), :, torch.arange(M)].unsqueeze(2)  # model i queries with e_i
        c, _ = self.attention(eq, e, need_weights=False)
        q = _unlayout(_mlp(self.head, torch.cat([eq, c], dim=-1)), M)  # (S, n, 1)
        return q.reshape(*lead, n)

    def own_action_q(self, obs: torch.Tensor, act: torch.Tensor, own_act: torch.Tensor) -> torch.Tensor:
        """``Q_i(o, a_1..a'_i..a_n)`` for every i at once: agent i's action replaced by ``own_act[..., i, :]``,
        every other agent's kept from ``act``; ``(S, n, d)``, ``(S, n, A)``, ``(S, n, A)`` -> ``(S, n)``.

        Eq 7's n critic passes (one per learner, :func:`~bnrl.marl.actions.actor_loss_eq7`) as one: in pass i
        only ``e_i`` changes, so the other agents' embeddings, keys and values are computed once, and agent
        i's key and value in its own pass are its replaced ones. The same function as ``forward`` on the n
        joint actions (tested equal); shared weights only (``n_models == 1``).
        """
        if self.n_models != 1:
            raise ConfigError("own_action_q needs shared critic weights (n_models == 1)")
        n, att = obs.shape[-2], self.attention
        base = self.embed_obs(obs)  # W_o o_j + b_e: the same in every pass
        e = self.embed(obs, act, base)  # (S, n, E): buffer actions
        e_own = self.embed(obs, own_act, base)  # (S, n, E): a'_i
        k, v = e @ _one(att.Wk), e @ _one(att.Wv)
        q, k_own, v_own = att.project(e_own)  # pass i's query is agent i's replaced embedding
        mine = torch.eye(n, dtype=torch.bool)  # (n, n): in pass i, agent j == i is the replaced one
        # eq 15's scores, laid out (S, j, i) as in attention_weights: q_i . k_j, and q_i . k'_i for j == i
        s = torch.where(mine, (q * k_own).sum(-1).unsqueeze(-2), k @ q.transpose(-1, -2))
        w = torch.softmax(s * (1.0 / att.kappa), dim=-2)  # (S, j, i)
        c = (w.masked_fill(mine, 0.0).transpose(-1, -2) @ v  # eqs 16-17: sum_{j != i} w_ij v_j + w_ii v'_i
             + w.diagonal(dim1=-2, dim2=-1).unsqueeze(-1) * v_own)  # (S, n, E)
        return _dense(self.head, torch.cat([e_own, c], dim=-1)).squeeze(-1)


def _dense(net: StackedMLP, x: torch.Tensor) -> torch.Tensor:
    """A one-model :class:`StackedMLP` on ``(..., in)`` -> ``(..., out)`` as plain ``addmm`` products (the
    same function as ``net(x[None])[0]``, without the batched-matmul overhead on many tokens)."""
    lead = x.shape[:-1]
    x = x.reshape(-1, x.shape[-1])
    last = len(net.weights) - 1
    for k, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        x = torch.addmm(_one(b), x, _one(w))
        if k < last:  # in place: addmm's backward does not read its output, relu's does
            x = x.relu_()
    return x.reshape(*lead, -1)


class EntityEncoder(nn.Module):
    """Eqs 15-17 over one agent's entity tokens: ``(S, T, token_dim)`` -> ``(u_self (S, E), h (S, E), w (S, T))``.

    Every token is embedded, ``u_t = relu(W_u x_t + b_u)`` (a linear key of a raw relative position cannot
    tell near from far, its embedding can); ``layers - 1`` rounds of self-attention with a residual,
    ``u <- u + relu(W_r [u, h(u)] + b_r)`` with ``h`` eqs 15-17 queried by every token; then the self token
    (token 0) queries all tokens: ``h = sum_t w_t V u_t``, ``w = softmax_t((Q u_self) . (K u_t) / kappa)``.
    No positional encoding: permuting the landmark or other-agent tokens leaves ``(u_self, h)`` as it is.
    """

    def __init__(self, d_token: int, embed: int, kappa: float | None = None, layers: int = 1, heads: int = 1):
        super().__init__()
        self.embed = StackedMLP(1, d_token, embed, ())
        self.mixers = nn.ModuleList(SetAttention(1, embed, embed, embed, kappa, heads) for _ in range(layers - 1))
        self.mix_out = nn.ModuleList(StackedMLP(1, 2 * embed, embed, ()) for _ in range(layers - 1))
        self.attention = SetAttention(1, embed, embed, embed, kappa, heads)

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        u = torch.relu(_dense(self.embed, tokens)).unsqueeze(0)  # (1, S, T, E)
        for mix, out in zip(self.mixers, self.mix_out, strict=True):
            h, _ = mix(u, u)
            u = u + torch.relu(_dense(out, torch.cat([u, h], dim=-1)))
        h, w = self.attention(u[:, :, :1], u)  # the self token's query
        return u[0, :, 0], h[0, :, 0], w[0, :, 0]


class EntityActor(nn.Module):
    """The policy of eqs 15-18 over entity tokens: ``(..., n, obs_dim)`` -> ``(..., n, n_actions)`` logits.

    Agent i's logits are ``f([u_i, h_i])`` (eq 18 with the self token's embedding ``u_i`` for ``o_i``), ``h_i``
    its :class:`EntityEncoder` attention over its tokens (:func:`bnrl.marl.entities.entity_tokens` of the
    team's observations). The weights do not depend on n: the same actor runs at any team size.
    """

    def __init__(self, task: str, n_actions: int, embed: int = 64, hidden: int = 64, kappa: float | None = None,
                 layers: int = 1, belief_size: int = 0, heads: int = 1):
        super().__init__()
        self.task, self.belief_size = task, int(belief_size)
        self.encoder = EntityEncoder(token_dim(belief_size), embed, kappa, layers, heads)
        self.fuse = StackedMLP(1, 2 * embed, n_actions, (hidden, hidden))  # f of eq 18

    def forward(self, obs: torch.Tensor, return_weights: bool = False):
        lead, (n, d) = obs.shape[:-2], obs.shape[-2:]
        tok = entity_tokens(obs.reshape(-1, n, d), self.task, self.belief_size)  # (S, n, T, D)
        u, h, w = self.encoder(tok.reshape(-1, *tok.shape[-2:]))
        logits = _dense(self.fuse, torch.cat([u, h], dim=-1)).reshape(*lead, n, -1)
        if return_weights:
            return logits, w.reshape(*lead, n, tok.shape[-2])
        return logits


class EntityCritic(nn.Module):
    """The centralised critic over entity tokens: ``(..., n, obs_dim)``, ``(..., n, n_actions)`` -> ``(..., n)``.

    Each agent j's tokens are summarised by the critic's own :class:`EntityEncoder` as ``[u_j, h_j]``; then
    :class:`ATMACritic` runs on those summaries in place of ``o_j`` (``e_j = relu(W_e [u_j, h_j, a_j] + b_e)``,
    agent i's ``e_i`` attends over all ``e_j``, ``Q_i = g([e_i, c_i])``), so it too runs at any n.
    """

    def __init__(self, task: str, n_actions: int, embed: int = 64, hidden: int = 64, kappa: float | None = None,
                 layers: int = 1, belief_size: int = 0, heads: int = 1):
        super().__init__()
        self.task, self.belief_size = task, int(belief_size)
        self.encoder = EntityEncoder(token_dim(belief_size), embed, kappa, layers, heads)
        self.agents = ATMACritic(1, 2 * embed, n_actions, embed, hidden, kappa)

    def summarise(self, obs: torch.Tensor) -> torch.Tensor:
        """Every agent's ``[u_j, h_j]``: ``(..., n, obs_dim)`` -> ``(..., n, 2 embed)`` (no action enters it)."""
        lead, (n, d) = obs.shape[:-2], obs.shape[-2:]
        tok = entity_tokens(obs.reshape(-1, n, d), self.task, self.belief_size)
        u, h, _ = self.encoder(tok.reshape(-1, *tok.shape[-2:]))
        return torch.cat([u, h], dim=-1).reshape(*lead, n, -1)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.agents(self.summarise(obs), act)


def _build(cfg: ATMAConfig, obs_dim: int, n_actions: int, belief_size: int = 0):
    """The actor and critic ``cfg`` asks for (agent-level or entity attention)."""
    if cfg.attention == "entity":
        args = (cfg.env, n_actions, cfg.embed, cfg.hidden, cfg.kappa, cfg.entity_layers, belief_size,
                cfg.entity_heads)
        if cfg.entity_critic == "entity":
            return EntityActor(*args), EntityCritic(*args)
        return EntityActor(*args), ATMACritic(1, obs_dim, n_actions, cfg.embed, cfg.hidden, cfg.kappa)
    m = 1 if cfg.share_policy else cfg.n_agents
    actor = ATMAActor(m, obs_dim, n_actions, cfg.embed, cfg.hidden, cfg.kappa)
    critic = ATMACritic(m, obs_dim, n_actions, cfg.embed, cfg.hidden, cfg.kappa)
    return actor, critic


def layout_of(cfg: ATMAConfig, n_agents: int | None = None, belief_size: int = 0) -> str:
    """The observation layout a network built from ``cfg`` reads (:func:`bnrl.marl.entities.describe_layout`)."""
    return describe_layout(cfg.env, cfg.attention, n_agents or cfg.n_agents, belief_size)


# --- MADDPG's eqs 7-8 with the attention networks ----------------------------------------------------------
def _own(x: torch.Tensor) -> torch.Tensor:
    """Learner ``i``'s entry for agent ``i``: ``(n, B, n, ...)`` -> ``(n, B, ...)`` with one minibatch per
    learner; with one shared minibatch ``(1, B, n, ...)`` -> ``(n, B, ...)`` (every agent on the same rows)."""
    if x.shape[0] == 1:
        return x[0].transpose(0, 1)
    i = torch.arange(x.shape[0])
    return x[i, :, i]


@torch.no_grad()
def critic_target(batch: dict[str, torch.Tensor], target_actor: ATMAActor, target_critic: ATMACritic,
                  gamma: float, how: str = "sample") -> torch.Tensor:
    """Eq 8's ``y_i = r_i + gamma (1 - done_i) Q'_i(o', a')``, ``a'_j`` from the target actor: ``(n, B)``."""
    logits = target_actor(batch["next_obs"])  # (n, B, n, A)
    if how == "greedy":
        a_next = F.one_hot(greedy_actions(logits), logits.shape[-1]).float()
    else:
        a_next = gumbel_softmax_action(logits).detach()
    q_next = _own(target_critic(batch["next_obs"], a_next))
    return _own(batch["rew"]) + gamma * (1.0 - _own(batch["done"])) * q_next


def update(batch, actor, critic, target_actor, target_critic, actor_opt, critic_opt, cfg: ATMAConfig):
    """One update of every agent's learner (critic by eq 8, actor by eq 7, then Polyak). Returns mean losses."""
    n = batch["obs"].shape[2]
    y = critic_target(batch, target_actor, target_critic, cfg.gamma, cfg.target_action)
    q = _own(critic(batch["obs"], batch["act"]))
    critic_loss = ((q - y) ** 2).mean(dim=1)  # (n,)
    critic_opt.zero_grad()
    critic_loss.sum().backward()
    clip_grad_norm_per_model_(critic, cfg.grad_clip)
    critic_opt.step()

    logits = _own(actor(batch["obs"]))  # (n, B, A): agent i's logits on learner i's minibatch
    buffer_act = batch["act"]
    if isinstance(critic, EntityCritic):  # the token summaries do not depend on the actions: once, not n times
        with torch.no_grad():
            summary = critic.summarise(batch["obs"])
        summary = summary.expand(n, *summary.shape[1:])

        def q_of(acts):
            return _own(critic.agents(summary, acts))
    elif critic.n_models == 1 and batch["obs"].shape[0] == 1:  # shared critic, one minibatch for all learners
        buffer_act = None  # q_of gets learner i's own action a_i alone; the others' are the buffer's

        def q_of(own):  # (n, B, A) -> Q_i (n, B): the n passes in one
            return critic.own_action_q(batch["obs"][0], batch["act"][0], own.transpose(0, 1)).T
    else:
        obs = batch["obs"].expand(n, *batch["obs"].shape[1:])  # a shared minibatch serves each agent's loss

        def q_of(acts):
            return _own(critic(obs, acts))
    actor_loss = actor_loss_eq7(logits, buffer_act, q_of, critic, cfg.actor_reg)
    actor_opt.zero_grad()
    actor_loss.sum().backward()
    clip_grad_norm_per_model_(actor, cfg.grad_clip)
    actor_opt.step()

    soft_update(target_actor, actor, cfg.tau)
    soft_update(target_critic, critic, cfg.tau)
    return float(critic_loss.detach().mean()), float(actor_loss.detach().mean())


def train(config: ATMAConfig) -> pd.DataFrame:
    """Train ATMA; return the per-episode log (also ``out/log.csv``). Resumes from ``out/checkpoint.pt``."""
    cfg = config
    _check_config(cfg)
    out = Path(cfg.out)
    rng = seed_everything(cfg.seed, cfg.threads)

    worlds = make_episodes(cfg)
    n, obs_dim, n_actions = cfg.n_agents, worlds.obs_dim, worlds.n_actions

    beliefs = belief_meta(cfg)
    actor, critic = _build(cfg, obs_dim, n_actions, beliefs["belief_size"])
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    actor_opt, critic_opt = make_adam(actor, cfg.lr), make_adam(critic, cfg.lr)
    buffer = ReplayBuffer(cfg.buffer_size, n, obs_dim, n_actions)
    log = EpisodeLog()
    start_episode, global_step, seconds = 0, 0, 0.0

    def layout_mismatch(saved: dict, differ: list[str]) -> None:
        if "attention" in differ:
            trained = _saved_config({"config": saved})
            raise LayoutMismatchError(
                f"checkpoint {ckpt.path} was trained with attention={trained.attention!r} on "
                f"{layout_of(trained, n, beliefs['belief_size'])}, but the config asks for "
                f"attention={cfg.attention!r} on {layout_of(cfg, n, beliefs['belief_size'])}; use a new out "
                f"folder (or attention={trained.attention!r})")

    ckpt = run_checkpoint(cfg, ALGO, on_mismatch=layout_mismatch,
                          normalise=lambda c: asdict(_saved_config({"config": c})))
    if ckpt.exists():
        state = ckpt.load()
        for module, key in ((actor, "actor"), (critic, "critic"), (target_actor, "target_actor"),
                            (target_critic, "target_critic"), (actor_opt, "actor_opt"),
                            (critic_opt, "critic_opt"), (buffer, "buffer"), (log, "log")):
            module.load_state_dict(state[key])
        set_rng_state(rng, state["rng"])
        start_episode, global_step, seconds = state["episode"], state["global_step"], state["seconds"]
        worlds.episodes_done = start_episode  # where a hidden-factor curriculum resumes (BeliefEpisodes)

    def checkpoint(episode: int) -> None:
        ckpt.save({
            "meta": {"algo": ALGO, "env": cfg.env, "n_agents": n, "obs_dim": obs_dim, "n_actions": n_actions,
                     **beliefs, "attention": cfg.attention, "layout": layout_of(cfg, n, beliefs["belief_size"])},
            "episode": episode, "global_step": global_step,
            "seconds": seconds + time.perf_counter() - t0,
            "actor": actor.state_dict(), "critic": critic.state_dict(),
            "target_actor": target_actor.state_dict(), "target_critic": target_critic.state_dict(),
            "actor_opt": actor_opt.state_dict(), "critic_opt": critic_opt.state_dict(),
            "buffer": buffer.state_dict(), "log": log.state_dict(), "rng": rng_state(rng),
        })
        log.write(out / "log.csv")

    t0 = time.perf_counter()
    bar = tqdm(initial=start_episode, total=cfg.episodes, disable=not cfg.progress, desc=f"atma {cfg.env} N={n}")
    episode = start_episode
    while episode < cfg.episodes:  # one round: `count` episodes side by side, max_cycles steps
        count = min(cfg.num_envs, cfg.episodes - episode)
        obs = worlds.reset(count, int(rng.integers(2**31 - 1)))
        ep_return = np.zeros((count, n))
        critic_losses, actor_losses = [], []
        for _ in range(cfg.max_cycles):
            with torch.inference_mode():
                act = sample_actions(actor(torch.from_numpy(obs))).numpy()  # every agent sees all o_j
            next_obs, rew, done = worlds.step(act)
            buffer.add_batch(obs, act, rew, next_obs, done)
            ep_return += rew
            obs = next_obs
            global_step += count
            if len(buffer) >= cfg.learning_starts:
                for _ in range(updates_due(global_step - count, global_step, cfg.update_every)):
                    batch = buffer.sample(rng, cfg.batch_size,
                                          1 if cfg.share_policy and cfg.shared_minibatch else n)
                    c_loss, a_loss = update(batch, actor, critic, target_actor, target_critic,
                                            actor_opt, critic_opt, cfg)
                    critic_losses.append(c_loss)
                    actor_losses.append(a_loss)
        episode = log_round(log, episode, ep_return, critic_losses, actor_losses, global_step, cfg.max_cycles)
        bar.update(count)
        if episode % 50 < count:
            bar.set_postfix({"return": f"{np.mean([r['return'] for r in log.rows[-100:]]):.2f}"})
        if checkpoint_due(episode - count, episode, cfg.checkpoint_every, cfg.episodes):
            checkpoint(episode)
    bar.close()
    worlds.close()
    if start_episode >= cfg.episodes:  # nothing left to do: keep log.csv in step with the checkpoint
        log.write(out / "log.csv")
    return log.frame()


def _saved_config(state: dict) -> ATMAConfig:
    """The config a checkpoint was trained with; checkpoints from before ``attention`` existed are agent-level."""
    saved = dict(state["config"])
    saved.setdefault("attention", "agent")
    saved.setdefault("entity_layers", ATMAConfig.entity_layers)
    saved.setdefault("entity_heads", 1)
    # before the option existed an entity run's critic was the entity one (agent-level runs: unused)
    saved.setdefault("entity_critic", "entity" if saved["attention"] == "entity" else ATMAConfig.entity_critic)
    return ATMAConfig(**saved)


def load_policy(out_dir: str | Path, env: str | None = None, n_agents: int | None = None,
                beliefs: str | None = None, attention: str | None = None):
    """The trained actor of a run folder: ``(policy, meta, config)``, ``meta["n_agents"]`` the team it runs.

    ``policy(obs)`` maps stacked local observations ``(n, obs_dim)`` to logits ``(n, n_actions)``.
    ``n_agents`` other than the trained size is transfer: an entity-attention policy runs at any size; an
    agent-level one only where the observations keep their length (line, formation; not spread) and with
    shared weights; otherwise :class:`ConfigError` says why. ``env`` or ``attention`` other than the
    checkpoint's raise :class:`LayoutMismatchError` naming both observation layouts.
    """
    state = load_checkpoint(out_dir, algo=ALGO)
    meta = dict(state["meta"])
    cfg = _saved_config(state)
    k = meta.get("belief_size", 0)
    trained_layout = layout_of(cfg, meta["n_agents"], k)
    for key, want in (("env", env), ("attention", attention)):
        if want is not None and want != getattr(cfg, key):
            asked = describe_layout(env or cfg.env, attention or cfg.attention, n_agents or meta["n_agents"], k)
            raise LayoutMismatchError(
                f"checkpoint {out_dir} was trained with {key}={getattr(cfg, key)!r} on {trained_layout}, but "
                f"{key}={want!r} was asked for, which reads {asked}; run it with {key}={getattr(cfg, key)!r} "
                f"or train a run for {want!r}")
    check_policy_beliefs(meta, beliefs, out_dir)
    meta.setdefault("attention", cfg.attention)
    meta.setdefault("layout", trained_layout)
    if n_agents is not None and n_agents != meta["n_agents"]:
        n_agents = check_n_agents(n_agents)
        if not cfg.share_policy:
            raise ConfigError(f"checkpoint {out_dir} was trained with n_agents={meta['n_agents']!r} and "
                              f"share_policy=False (one network per agent), so it cannot run n_agents={n_agents!r}")
        if cfg.attention == "entity":
            obs_dim = flat_dim(meta["env"], n_agents) + k
        else:
            e = make_env(meta["env"], n_agents, cfg.max_cycles)
            obs_dim = int(e.observation_space(e.possible_agents[0]).shape[0]) + k
            e.close()
            if obs_dim != meta["obs_dim"]:
                raise ConfigError(f"{meta['env']} observations have {meta['obs_dim']} numbers with "
                                  f"n_agents={meta['n_agents']!r} but {obs_dim} with n_agents={n_agents!r}, so the "
                                  f"agent-level checkpoint {out_dir} cannot run at that team size (train with "
                                  f"attention='entity' to transfer)")
        meta["trained_n_agents"], meta["n_agents"], meta["obs_dim"] = meta["n_agents"], n_agents, obs_dim
    actor, _ = _build(cfg, state["meta"]["obs_dim"], meta["n_actions"], k)
    try:
        actor.load_state_dict(state["actor"])
    except RuntimeError as err:
        raise CheckpointError(f"checkpoint {out_dir}'s actor weights do not fit the {trained_layout} network "
                              f"its config describes ({str(err).splitlines()[0]}); move or delete it") from None
    actor.eval()

    @torch.no_grad()
    def policy(obs: np.ndarray) -> torch.Tensor:
        check_policy_input(obs, meta)
        return actor(torch.from_numpy(np.asarray(obs, np.float32)))

    return policy, meta, cfg


def evaluate(out_dir: str | Path, n_agents: int | None = None, episodes: int = 100, seed: int = 0,
             env: str | None = None, deterministic: bool = False, frames: list | None = None) -> pd.DataFrame:
    """Roll out a trained run's actor (no learning): per-episode ``episode``, ``return`` (mean per agent).

    ``n_agents`` defaults to the checkpoint's; another size runs the same weights with that many agents
    (transfer, see :func:`load_policy`). ``env`` other than the checkpoint's raises :class:`ConfigError`
    naming both. Actions are sampled (``deterministic=True``: arg-max); ``frames``: see
    :func:`~bnrl.marl.rollouts.rollout`.
    """
    policy, meta, cfg = load_policy(out_dir, env=env, n_agents=n_agents)
    torch.manual_seed(seed)
    e = make_eval_env(meta["env"], meta["n_agents"], cfg, render_mode="rgb_array" if frames is not None else None)
    choose = greedy_actions if deterministic else sample_actions
    frame = rollout(e, lambda obs: choose(policy(obs)).numpy(), episodes, seed, frames)
    e.close()
    return frame
