"""Entity tokens: every agent's view of an MPE task split into one token per entity (self, each landmark, each
other agent), so that one attention network runs at any team size (ATMA's ``attention="entity"``).

The flat observation layouts are mpe2's (:mod:`bnrl.envs.mpe`, :meth:`bnrl.envs.batched.BatchedMPE.observe`),
with ``L`` landmarks and the belief vector ``b_i`` (``belief_size`` numbers, :mod:`bnrl.envs.beliefs`) appended
when present:

* spread: ``[vel, pos, landmark_k - pos (k < L = N), agent_j - pos (j != i, ascending), comm_j (j != i), b_i]``;
* line: ``[vel, pos, landmark_0 - pos, landmark_1 - pos, b_i]``;
* formation: ``[vel, pos, landmark - pos, b_i]``.

:func:`entity_tokens` maps the team's stacked observations ``(..., n, obs_dim)`` to tokens
``(..., n, T, token_dim)``: agent i's ``T = 1 + L + (n - 1)`` tokens are, in this order, itself, landmarks
``0..L-1``, then the other agents in ascending index. Each token is
``[type one-hot (self, landmark, agent), x, y, vx, vy, cx, cy, belief]``:

* self: its absolute position, its velocity, no comm, its belief ``b_i``;
* landmark k: its position relative to agent i (from ``o_i``), zeros elsewhere;
* other agent j: its position relative to agent i, its velocity ``v_j``, the comm channel ``o_i`` holds for it
  (spread; zeros on the other tasks), its belief ``b_j``.

Where ``o_i`` itself holds a number (spread's relative positions and comm) the token copies it, so the tokens
hold every number of ``o_i`` exactly (:func:`flat_observation` inverts the split). Line's and formation's
``o_i`` say nothing about the other agents; their tokens then come from the team's observations (Sec 3.3's
global observation: agent i's policy reads every ``o_j``): ``pos_j - pos_i`` and ``vel_j`` from ``o_j``, as the
agent-level ATMA actor reads them. Velocity ``v_j`` comes from ``o_j`` on spread too, for the same reason.
"""

from __future__ import annotations

import torch

from bnrl.envs.batched import n_landmarks, obs_dim
from bnrl.envs.mpe import check_env_name
from bnrl.errors import ConfigError

TOKEN_TYPES = ("self", "landmark", "agent")
"""The entity types, in the order of the one-hot that starts every token."""
FEATURES = ("x", "y", "vx", "vy", "cx", "cy")
"""The numbers after the type one-hot (then the belief, if any)."""


def token_dim(belief_size: int = 0) -> int:
    """Numbers per token: the type one-hot, :data:`FEATURES` and the belief vector."""
    return len(TOKEN_TYPES) + len(FEATURES) + int(belief_size)


def n_tokens(task: str, n_agents: int) -> int:
    """Tokens per agent: self, every landmark, every other agent."""
    return 1 + n_landmarks(task, n_agents) + n_agents - 1


def describe_layout(task: str, attention: str, n_agents: int | None = None, belief_size: int = 0) -> str:
    """One line naming an observation layout, for errors: entity tokens (any N) or flat agent-level observations."""
    check_env_name(task)
    belief = f" + {belief_size} belief" if belief_size else ""
    if attention == "entity":
        lms = "N landmarks" if task == "spread" else f"{n_landmarks(task, 2)} landmark" + "s" * (task == "line")
        return (f"{task} entity tokens (self, {lms}, N-1 other agents; {token_dim(belief_size)} numbers per "
                f"token, any N)")
    if attention == "agent":
        size = f"{obs_dim(task, n_agents)}{belief} numbers per agent at N={n_agents}" if n_agents else "flat"
        return f"{task} agent-level observations ({size})"
    raise ConfigError(f"attention must be 'agent' or 'entity', got {attention!r}")


def _check(obs: torch.Tensor, task: str, belief_size: int) -> tuple[int, int]:
    check_env_name(task)
    if not isinstance(obs, torch.Tensor) or obs.dim() < 2:
        raise ConfigError(f"observations must be a tensor (..., n_agents, obs_dim), got "
                          f"{getattr(obs, 'shape', type(obs).__name__)}")
    n, width = obs.shape[-2], obs.shape[-1]
    if n < 2:
        raise ConfigError(f"entity tokens need a team (n_agents >= 2 on the second-last axis), got {n}")
    want = obs_dim(task, n) + int(belief_size)
    if width != want:
        raise ConfigError(f"{task} observations of {n} agents have {want} numbers per agent "
                          f"({want - belief_size} observation + {belief_size} belief), got {width}")
    return n, n_landmarks(task, n)


def entity_tokens(obs: torch.Tensor, task: str, belief_size: int = 0) -> torch.Tensor:
    """Split the team's observations ``(..., n, obs_dim)`` into tokens ``(..., n, T, token_dim)`` (module docstring)."""
    n, L = _check(obs, task, belief_size)
    lead, k = obs.shape[:-2], int(belief_size)
    base = obs_dim(task, n)
    vel, pos = obs[..., 0:2], obs[..., 2:4]  # (..., n, 2)
    belief = obs[..., base:]  # (..., n, k)
    lm = obs[..., 4:4 + 2 * L].reshape(*lead, n, L, 2)
    others = torch.tensor([[j for j in range(n) if j != i] for i in range(n)])  # (n, n - 1)
    if task == "spread":
        rel = obs[..., 4 + 2 * L:4 + 2 * L + 2 * (n - 1)].reshape(*lead, n, n - 1, 2)
        comm = obs[..., 4 + 2 * L + 2 * (n - 1):base].reshape(*lead, n, n - 1, 2)
    else:
        rel = pos[..., others, :] - pos.unsqueeze(-2)
        comm = torch.zeros_like(rel)
    zeros2 = obs.new_zeros(*lead, n, 1, 2)

    def onehot(t: int, count: int) -> torch.Tensor:
        row = obs.new_zeros(len(TOKEN_TYPES))
        row[t] = 1.0
        return row.expand(*lead, n, count, len(TOKEN_TYPES))

    me = torch.cat([onehot(0, 1), pos.unsqueeze(-2), vel.unsqueeze(-2), zeros2, belief.unsqueeze(-2)], dim=-1)
    lm_tok = torch.cat([onehot(1, L), lm, obs.new_zeros(*lead, n, L, 4 + k)], dim=-1)
    ag_tok = torch.cat([onehot(2, n - 1), rel, vel[..., others, :], comm, belief[..., others, :]], dim=-1)
    return torch.cat([me, lm_tok, ag_tok], dim=-2)


def flat_observation(tokens: torch.Tensor, task: str, belief_size: int = 0) -> torch.Tensor:
    """The inverse of :func:`entity_tokens` on agent i's own numbers: tokens ``(..., n, T, token_dim)`` ->
    ``(..., n, obs_dim)``, mpe2's flat layout (with the belief appended)."""
    check_env_name(task)
    n, T = tokens.shape[-3], tokens.shape[-2]
    if T != n_tokens(task, n) or tokens.shape[-1] != token_dim(belief_size):
        raise ConfigError(f"{task} tokens of {n} agents must have shape (..., {n}, {n_tokens(task, n)}, "
                          f"{token_dim(belief_size)}), got {list(tokens.shape)}")
    L, f = n_landmarks(task, n), len(TOKEN_TYPES)
    me = tokens[..., 0, :]
    parts = [me[..., f + 2:f + 4], me[..., f:f + 2], tokens[..., 1:1 + L, f:f + 2].flatten(-2)]
    if task == "spread":
        ag = tokens[..., 1 + L:, :]
        parts += [ag[..., f:f + 2].flatten(-2), ag[..., f + 4:f + 6].flatten(-2)]
    parts.append(me[..., f + len(FEATURES):])
    return torch.cat(parts, dim=-1)
