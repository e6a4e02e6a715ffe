"""Many copies of the spread, line and formation tasks stepped at once, exact to mpe2.

:class:`BatchedMPE` holds ``num_envs`` independent worlds of one task as arrays (agent positions and
velocities ``[num_envs, n_agents, 2]``, landmark positions ``[num_envs, n_landmarks, 2]``) and steps them
all with one set of array operations. It reproduces mpe2 (``simple_spread_v3``, ``simple_line_v1``,
``simple_formation_v1`` with discrete actions, as :func:`bnrl.envs.mpe.make_env` builds them) operation by
operation, so that from the same state and actions the trajectories agree to float64 rounding:

* action ``a`` in 0..4 (no-op, left, right, down, up) is the force ``5 * move(a)`` (mpe2's sensitivity 5);
* every pair of agents pushes apart with mpe2's soft contact force
  ``f_ij = 100 * (p_i - p_j) / d_ij * k * log(1 + exp(-(d_ij - s_i - s_j) / k))``, ``k = 1e-3``, added to
  agent i's action force in ascending ``j`` as mpe2's pair loop adds it; landmarks do not collide;
* integration is mpe2's: ``p += v dt``, then ``v = v (1 - 0.25) + F / m dt`` with ``dt = 0.1``, ``m = 1``
  (agents have no speed limit);
* observations are mpe2's per-agent layout (see :mod:`bnrl.envs.mpe`), in ``dtype`` (mpe2 casts its own to
  float32);
* rewards: spread's ``0.5 * global + 0.5 * local`` (``local_ratio = 0.5``; global = minus the sum over
  landmarks of the closest agent's distance, local = minus one per other agent closer than the two radii);
  line and formation's ``-mean(clip(matched distances, 0, 2))`` for every agent, where the matching of
  agents to target slots minimises the summed distance as mpe2's ``linear_sum_assignment`` does. Here it is
  found exactly by enumerating all ``N!`` assignments in batch (720 at N = 6), which is why team sizes stop at
  :data:`MAX_AGENTS`. Line's slots lie evenly from landmark 0 to landmark 1; formation's on the circle of
  radius 0.5 around the landmark, starting at the smallest agent angle.

How it is computed (the reason is speed; the arithmetic is mpe2's): the physics runs in NumPy, on the
ufuncs mpe2 itself calls (``logaddexp``, ``arctan2``, ...), over the ``N (N - 1) / 2`` agent pairs only, on
arrays laid out component-major with the worlds last (``[2, count, num_envs]``), so that every operation
is one long contiguous loop; every index (pairs, partners in mpe2's summation order, assignments) is
computed once in the constructor, so a step is a fixed few dozen array operations whatever ``num_envs`` is,
and torch's per-operation dispatch, which dominated a step of a few worlds, is paid only at the boundary.
The whole state is one ``[4N + 2L, num_envs]`` array, and every observation entry is a state entry or a
difference of two (``p_j - p_i``), so all observations are one matrix product with a fixed matrix of
0 and +-1 (:func:`observation_matrix`): each entry gets at most two nonzero terms, so it is the same
correctly rounded difference mpe2 computes. The API speaks torch: actions come in as int64 tensors (read
zero-copy), and observations, rewards and states go out as fresh tensors of ``dtype`` that no later call
writes to.

Episodes last ``max_cycles`` steps and are truncated, never terminated (mpe2's default). All worlds start
together and have the same length, so they finish on the same step; with ``auto_reset=True`` a finished
world starts a new episode at once (its last observation stays in :attr:`BatchedMPE.final_obs`).
Initial states are drawn as mpe2 draws them (agents uniform in ``[-1, 1]^2``, landmarks per task) from
this object's own torch generator, so the same ``seed`` gives the same episodes, but not mpe2's numbers:
to compare with mpe2, copy its state in with :meth:`BatchedMPE.set_state`.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import torch

from bnrl.checks import check_int
from bnrl.envs.mpe import ENV_NAMES, check_env_name, check_n_agents
from bnrl.errors import ConfigError

MAX_AGENTS = 8
"""Largest team: line and formation enumerate all N! matchings (40,320 at N = 8)."""

N_ACTIONS = 5
MOVES = ((0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))
"""mpe2's discrete moves: no-op, left, right, down, up (unit vectors, times the sensitivity 5)."""

# mpe2's constants (mpe2/_mpe_utils/core.py, the scenarios and simple_env.py)
DT, DAMPING, CONTACT_FORCE, CONTACT_MARGIN, SENSITIVITY, MASS = 0.1, 0.25, 1e2, 1e-3, 5.0, 1.0
AGENT_SIZE = {"spread": 0.15, "line": 0.03, "formation": 0.05}
LOCAL_RATIO = {"spread": 0.5, "line": 0.0, "formation": 0.0}
LINE_SEP, FORMATION_RADIUS, MATCH_CLIP = 1.25, 0.5, 2.0
_MATCH_CHUNK = 2_000_000  # elements of one (envs x assignments x agents) block of the matching
_NP_DTYPE = {torch.float64: np.float64, torch.float32: np.float32}


def n_landmarks(task: str, n_agents: int) -> int:
    """Landmarks of ``task`` with ``n_agents`` agents: spread N, line 2, formation 1."""
    return {"spread": n_agents, "line": 2, "formation": 1}[check_env_name(task)]


def obs_dim(task: str, n_agents: int) -> int:
    """Length of one agent's observation: spread ``4 + 2N + 4(N - 1)``, line 8, formation 6."""
    n = n_agents
    return 4 + 2 * n_landmarks(task, n) + (4 * (n - 1) if task == "spread" else 0)


def partner_order(n: int) -> np.ndarray:
    """``[n - 1, n]`` indices into ``concat(x_pairs, -x_pairs)`` (pairs ``i < j`` in mpe2's loop order):
    row ``k`` holds, for each agent ``i``, its ``k``-th partner ``j != i`` in ascending ``j``, as pair
    ``(i, j)`` if ``i < j`` and as the negated pair ``(j, i)`` otherwise.

    mpe2 adds agent i's contact forces in that order (its loop over pairs ``a < b`` adds ``+f`` to ``a`` and
    ``-f`` to ``b``), and spread's observation lists the other agents in it."""
    first, second = np.triu_indices(n, 1)
    pair = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(first, second, strict=True))}
    order = np.empty((n - 1, n), np.intp)
    for i in range(n):
        for k, j in enumerate(j for j in range(n) if j != i):
            order[k, i] = pair[(i, j)] if i < j else len(pair) + pair[(j, i)]
    return order


def state_rows(n: int, n_lm: int) -> dict[str, np.ndarray]:
    """Rows of the state array ``[4n + 2 n_lm, num_envs]``: ``pos``/``vel`` ``[2, n]``, ``lm`` ``[2, n_lm]``
    (x row block, then y)."""
    rows = np.arange(4 * n + 2 * n_lm)
    return {"pos": rows[:2 * n].reshape(2, n), "vel": rows[2 * n:4 * n].reshape(2, n),
            "lm": rows[4 * n:].reshape(2, n_lm)}


def observation_matrix(task: str, n: int) -> np.ndarray:
    """``W`` ``[4n + 2L, n * obs_dim]`` with ``state.T @ W`` = every agent's mpe2 observation, flattened.

    Agent i's entries, x and y interleaved as mpe2's: ``vel_i``, ``pos_i``, ``landmark_k - pos_i`` and
    (spread) ``pos_j - pos_i`` for ``j != i`` ascending (mpe2's ``other.p_pos - agent.p_pos``), then the
    silent communication (zeros). Entries are 0, 1 or -1, at most two nonzero per column."""
    L, D = n_landmarks(task, n), obs_dim(task, n)
    rows = state_rows(n, L)
    W = np.zeros((4 * n + 2 * L, n * D))
    for i in range(n):
        terms = [[(rows["vel"][:, i], 1)], [(rows["pos"][:, i], 1)]]
        terms += [[(rows["lm"][:, k], 1), (rows["pos"][:, i], -1)] for k in range(L)]
        if task == "spread":
            terms += [[(rows["pos"][:, j], 1), (rows["pos"][:, i], -1)] for j in range(n) if j != i]
        for q, entry in enumerate(terms):
            for c in range(2):
                for row, sign in entry:
                    W[row[c], i * D + 2 * q + c] = sign
    return W


class BatchedMPE:
    """``num_envs`` worlds of ``task`` with ``n_agents`` agents, stepped together (see the module docstring).

    ``reset()`` -> observations ``[num_envs, n_agents, obs_dim]``; ``step(actions)`` with int64 actions
    ``[num_envs, n_agents]`` in 0..4 -> ``(obs, rewards [num_envs, n_agents], done [num_envs])``, ``done``
    True on the episode's ``max_cycles``-th step. ``state()`` / ``set_state()`` read and write the physical
    state. ``seed`` seeds the generator of the initial states; ``dtype`` is float64 (exact) or float32.
    Every tensor returned is the caller's own: no later call writes to it.
    """

    def __init__(self, task: str, n_agents: int, num_envs: int, seed: int | None = None,
                 dtype: torch.dtype = torch.float64, max_cycles: int = 25, auto_reset: bool = False):
        self.task = check_env_name(task)
        self.n_agents = check_n_agents(n_agents)
        if self.n_agents > MAX_AGENTS:
            raise ConfigError(f"n_agents must be at most {MAX_AGENTS} for the batched tasks, got {n_agents!r}")
        self.num_envs = check_int("num_envs", num_envs, minimum=1)
        self.max_cycles = check_int("max_cycles", max_cycles, minimum=1)
        if dtype not in _NP_DTYPE:
            raise ConfigError(f"dtype must be torch.float64 or torch.float32, got {dtype!r}")
        self.dtype, self.auto_reset = dtype, bool(auto_reset)
        self.n_landmarks = n_landmarks(task, self.n_agents)
        self.obs_dim = obs_dim(task, self.n_agents)
        self.n_actions = N_ACTIONS
        self.name = ENV_NAMES[task]
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()  # a non-deterministic seed for this generator only (torch's global one is left alone)
        else:
            self.generator.manual_seed(int(seed))

        n, E, L = self.n_agents, self.num_envs, self.n_landmarks
        f = self._np = _NP_DTYPE[dtype]
        self._moves = np.ascontiguousarray((np.array(MOVES) * SENSITIVITY).T, f)  # [2, 5]: u of each action
        self._dist_min = f(2 * AGENT_SIZE[task])
        self._first, self._second = np.triu_indices(n, 1)  # the pairs i < j, in mpe2's loop order
        n_pairs = len(self._first)
        self._order = partner_order(n).reshape(-1)
        incidence = np.zeros((n, n_pairs), f)  # agent <- its pairs
        incidence[self._first, np.arange(n_pairs)] = 1
        incidence[self._second, np.arange(n_pairs)] = 1
        self._incidence = incidence
        self._obs_matrix = torch.from_numpy(observation_matrix(task, n)).to(dtype)
        if task != "spread":
            perms = np.array(list(itertools.permutations(range(n))), np.intp)  # [P, n]
            self._perm_index = (np.arange(n) * n + perms).reshape(-1)  # flat (agent, slot) of every assignment
            self._n_perms = len(perms)
            self._slot_offsets = np.arange(n, dtype=f)[:, None] * f(
                LINE_SEP / (n - 1) if task == "line" else 2 * math.pi / n)  # i * ideal_sep, [n, 1]
        # the whole state, one row per coordinate, the worlds along the row; pos/vel/lm are views of it
        self._state = np.zeros((4 * n + 2 * L, E), f)
        rows = state_rows(n, L)
        self._pos, self._vel, self._lm = (self._state[r[0, 0]:r[-1, -1] + 1].reshape(2, -1, E)
                                          for r in (rows["pos"], rows["vel"], rows["lm"]))
        self._slots = np.zeros((2, n, E), f)  # line's target slots (fixed per episode)
        self.steps = 0
        """Steps taken in the current episodes (every world is on the same step)."""
        self.final_obs: torch.Tensor | None = None
        self._pairs()

    # --- state ------------------------------------------------------------------------------------------
    def reset(self) -> torch.Tensor:
        """Start a new episode in every world; return the first observations."""
        self._reset_worlds()
        return self.observe()

    def _uniform(self, shape: tuple[int, ...], low: float, high: float) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator, dtype=torch.float64).mul_(high - low).add_(low)

    def _reset_worlds(self) -> None:
        """Draw new initial states (mpe2's distributions) for every world.

        The draws (this object's torch generator, shapes ``[2, num_envs, count]``) are those of the earlier,
        all-torch version of this class, so a seed still gives the same episodes."""
        m, n = self.num_envs, self.n_agents
        self._pos[:] = self._uniform((2, m, n), -1.0, 1.0).numpy().transpose(0, 2, 1)
        self._vel[:] = 0.0
        if self.task == "spread":
            self._lm[:] = self._uniform((2, m, n), -1.0, 1.0).numpy().transpose(0, 2, 1)
        elif self.task == "formation":
            self._lm[:] = self._uniform((2, m, 1), -0.5, 0.5).numpy().transpose(0, 2, 1)
        else:  # line: landmark 1 at 1.25 from landmark 0, turned by 5 degrees until it lies in [-1, 1]^2
            l0 = self._uniform((2, m), -0.25, 0.25)
            theta = self._uniform((m,), 0.0, 2 * math.pi)
            while True:
                direction = torch.stack([torch.cos(theta), torch.sin(theta)])  # [2, m]
                loc = l0 + LINE_SEP * direction
                outside = (loc.abs() >= 1.0).any(dim=0)
                if not outside.any():
                    break
                theta = torch.where(outside, theta + math.radians(5), theta)
            self._lm[:, 0], self._lm[:, 1] = l0.numpy(), loc.numpy()
            self._slots = self._line_slots(self._lm[:, 0], direction.numpy().astype(self._np))
        self.steps = 0
        self._pairs()

    def _line_slots(self, l0: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Line's slots ``l0 + (i * 1.25 / (N - 1)) * direction``, i = 0..N-1, as mpe2 computes them:
        ``[2, n, E]`` from ``l0`` and ``direction`` ``[2, E]``."""
        return l0[:, None, :] + self._slot_offsets * direction[:, None, :]

    @property
    def agent_pos(self) -> torch.Tensor:
        """Agent positions ``[num_envs, n_agents, 2]`` (a copy)."""
        return torch.from_numpy(self._pos.transpose(2, 1, 0).copy())

    @property
    def agent_vel(self) -> torch.Tensor:
        """Agent velocities ``[num_envs, n_agents, 2]`` (a copy)."""
        return torch.from_numpy(self._vel.transpose(2, 1, 0).copy())

    @property
    def landmark_pos(self) -> torch.Tensor:
        """Landmark positions ``[num_envs, n_landmarks, 2]`` (a copy)."""
        return torch.from_numpy(self._lm.transpose(2, 1, 0).copy())

    def state(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Copies of ``(agent_pos, agent_vel, landmark_pos)``: ``[num_envs, count, 2]`` each."""
        return self.agent_pos, self.agent_vel, self.landmark_pos

    def set_state(self, agent_pos: torch.Tensor, agent_vel: torch.Tensor,
                  landmark_pos: torch.Tensor) -> torch.Tensor:
        """Put every world in the given state and restart its episode clock; return the observations.

        Shapes: ``[num_envs, n_agents, 2]``, ``[num_envs, n_agents, 2]``, ``[num_envs, n_landmarks, 2]``.
        Line's slots are rebuilt from the landmarks (direction = (landmark 1 - landmark 0) / 1.25).
        """
        want = {"agent_pos": (self.num_envs, self.n_agents, 2), "agent_vel": (self.num_envs, self.n_agents, 2),
                "landmark_pos": (self.num_envs, self.n_landmarks, 2)}
        given = {"agent_pos": agent_pos, "agent_vel": agent_vel, "landmark_pos": landmark_pos}
        for name, value in given.items():
            if not isinstance(value, torch.Tensor) or tuple(value.shape) != want[name]:
                got = list(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
                raise ConfigError(f"set_state: {name} must be a tensor of shape {list(want[name])} "
                                  f"(num_envs, count, 2) for {self.task} with {self.n_agents} agents, got {got}")
            if not value.is_floating_point() or not torch.isfinite(value).all():
                raise ConfigError(f"set_state: {name} must hold finite floating-point numbers")
        for mine, value in ((self._pos, agent_pos), (self._vel, agent_vel), (self._lm, landmark_pos)):
            mine[:] = value.detach().cpu().to(self.dtype).numpy().transpose(2, 1, 0)
        if self.task == "line":
            l0, l1 = self._lm[:, 0], self._lm[:, 1]
            self._slots = self._line_slots(l0, (l1 - l0) / self._np(LINE_SEP))
        self.steps = 0
        self._pairs()
        return self.observe()

    def _pairs(self) -> None:
        """Differences ``p_i - p_j`` ``[2, pairs, E]`` and distances ``[pairs, E]`` of the agent pairs
        ``i < j`` in the current state (the next step's contact forces and this one's collisions use them).
        Distances are mpe2's ``sqrt(dx^2 + dy^2)``."""
        delta = self._pos[:, self._first] - self._pos[:, self._second]
        sq = np.square(delta)
        self._delta = delta
        self._dist = np.sqrt(sq[0] + sq[1])

    # --- one step ---------------------------------------------------------------------------------------
    def _check_actions(self, actions: Any) -> np.ndarray:
        """The actions as a NumPy int64 array ``[num_envs, n_agents]`` (a view), or a ConfigError."""
        if not isinstance(actions, torch.Tensor):
            raise ConfigError(f"actions must be a torch tensor (int64, shape [num_envs, n_agents]), "
                              f"got {type(actions).__name__}")
        if actions.dtype != torch.int64:
            raise ConfigError(f"actions must be int64 (discrete moves 0..4), got {actions.dtype}; "
                              f"use actions.long()")
        if actions.shape != (self.num_envs, self.n_agents):
            raise ConfigError(f"actions must have shape [num_envs, n_agents] = "
                              f"[{self.num_envs}, {self.n_agents}], got {list(actions.shape)}")
        if actions.device.type != "cpu":
            raise ConfigError(f"actions must be on the CPU, got a tensor on {actions.device}; use actions.cpu()")
        a = actions.numpy()
        if a.view(np.uint64).max() >= N_ACTIONS:  # one pass checks both ends: a negative is huge unsigned
            raise ConfigError(f"actions must lie in 0..{N_ACTIONS - 1} (no-op, left, right, down, up), "
                              f"got values from {int(a.min())} to {int(a.max())}")
        if not self.auto_reset and self.steps >= self.max_cycles:
            raise ConfigError(f"the episodes ended after max_cycles={self.max_cycles} steps: call reset() "
                              f"(or build with auto_reset=True)")
        return a

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply one joint action per world; return ``(obs, rewards, done)`` (see the class docstring)."""
        a = self._check_actions(actions)
        E, n = self.num_envs, self.n_agents
        force = self._moves[:, a.T]  # [2, n, E], the action force u_i
        # mpe2's contact force of pair (i, j): contact_force * delta / dist * penetration, where
        # penetration = logaddexp(0, -(dist - dist_min) / k) * k and -(dist - dist_min) = dist_min - dist
        pen = np.logaddexp(0.0, (self._dist_min - self._dist) / CONTACT_MARGIN)
        pen *= CONTACT_MARGIN
        f = CONTACT_FORCE * self._delta
        f /= self._dist
        f *= pen  # [2, pairs, E]
        terms = np.concatenate((f, -f), axis=1)[:, self._order].reshape(2, n - 1, n, E)
        for k in range(n - 1):  # + f on the first agent of a pair, - f on the second, ascending partner
            force += terms[:, k]
        # integration: p += v dt; v = v (1 - damping) + (F / m) dt (m = 1, and F / 1 is F exactly)
        self._pos += self._vel * DT
        self._vel *= 1 - DAMPING
        force *= DT
        self._vel += force
        self.steps += 1
        self._pairs()
        rewards = torch.from_numpy(self._rewards())
        obs = self.observe()
        finished = self.steps >= self.max_cycles
        self.final_obs = obs
        if self.auto_reset and finished:
            self._reset_worlds()
            obs = self.observe()
        return obs, rewards, torch.full((E,), finished)

    # --- rewards ----------------------------------------------------------------------------------------
    def _rewards(self) -> np.ndarray:
        """mpe2's per-agent rewards of the current state: ``[E, n]``."""
        if self.task == "spread":
            sq = np.square(self._pos[:, None, :, :] - self._lm[:, :, None, :])  # [2, landmark, agent, E]
            closest = np.sqrt(sq[0] + sq[1]).min(axis=1)  # [landmark, E]
            total = closest.sum(axis=0)  # mpe2's global 0 - c_0 - c_1 - ... is -(c_0 + c_1 + ...)
            hits = self._incidence @ (self._dist < self._dist_min).astype(self._np)  # [n, E]: others touching i
            ratio = LOCAL_RATIO["spread"]  # local reward -hits: global * (1 - r) + (-hits) * r
            out = hits.T * -ratio
            out -= (total * (1 - ratio))[:, None]
            return out
        slots = self._slots if self.task == "line" else self._formation_slots()
        sq = np.square(self._pos[:, :, None, :] - slots[:, None, :, :])  # [2, agent, slot, E]
        matched = self._matched_distances(np.sqrt(sq[0] + sq[1]))
        joint = np.clip(matched, 0.0, MATCH_CLIP).mean(axis=1)
        return np.repeat(-joint[:, None], self.n_agents, axis=1)

    def _formation_slots(self) -> np.ndarray:
        """Formation's slots ``[2, n, E]``: radius 0.5 around the landmark, from the smallest agent angle in
        [0, 2 pi), as mpe2's ``_find_angle`` and ``theta_min + i * ideal_sep``."""
        centre = self._lm[:, :1]  # [2, 1, E]
        rel = self._pos - centre
        angle = np.arctan2(rel[1], rel[0])
        angle = np.where(angle < 0, angle + 2 * np.pi, angle)
        theta = angle.min(axis=0) + self._slot_offsets  # [n, E]
        return centre + FORMATION_RADIUS * np.stack([np.cos(theta), np.sin(theta)])

    def _matched_distances(self, d: np.ndarray) -> np.ndarray:
        """Distances ``[E, n]`` (agent order) of the assignment of agents to slots with the least summed
        distance, from the agent-slot distances ``d`` ``[agent, slot, E]``.

        Exact: every one of the N! assignments is scored in batch (in blocks of worlds to bound memory).
        """
        n, E = d.shape[0], d.shape[2]
        P = self._n_perms
        flat = d.reshape(n * n, E)
        block = max(1, _MATCH_CHUNK // (P * n))
        out = np.empty((E, n), d.dtype)
        for s in range(0, E, block):
            per = flat[:, s:s + block][self._perm_index].reshape(P, n, -1)  # [P, agent, e]
            cost = per[:, 0].copy()
            for a in range(1, n):
                cost += per[:, a]
            out[s:s + block] = per[cost.argmin(axis=0), :, np.arange(per.shape[2])]
        return out

    # --- observations -----------------------------------------------------------------------------------
    def observe(self) -> torch.Tensor:
        """mpe2's per-agent observations of the current state: ``[E, n, obs_dim]`` (a new tensor).

        spread ``[vel, pos, landmark_k - pos (k = 0..N-1), agent_j - pos (j != i, ascending), comm (zeros)]``;
        line ``[vel, pos, landmark_0 - pos, landmark_1 - pos]``; formation ``[vel, pos, landmark - pos]``.
        One product with :func:`observation_matrix` (torch's, so it runs on torch's threads).
        """
        obs = torch.from_numpy(self._state).T @ self._obs_matrix
        return obs.view(self.num_envs, self.n_agents, self.obs_dim)
