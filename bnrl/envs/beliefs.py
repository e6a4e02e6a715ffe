"""Sec 3.4's "probability inference and uncertainty information provided by BN" as a policy input: beliefs.

The hidden factor is each agent's fault probability ``p_i`` (:mod:`bnrl.envs.hidden`), drawn per episode
from a known ``Beta(a, b)``. Its network is ``p_i -> F_i,t`` (one Bernoulli fault coin per step), so the
posterior given the episode so far is exact and conjugate (:func:`beta_posterior`):
``p_i | data ~ Beta(a + faults_i, b + clean_i)``.

Evidence, every step (:func:`mirror_evidence`): the move each actuator made is read off the observed
velocity (:func:`bnrl.envs.uncertain.observed_moves`, as the control loop reads it, never the simulator's
truth). A commanded move ``c`` in 1..4 executed as ``c`` is a clean step, executed as ``MIRROR[c]`` a fault;
a no-op command says nothing about the fault, and an unreadable move (a collision) or one that is neither
is left out.

The belief vector (:data:`BELIEF_SIZE` = 2 numbers per agent) summarises the posterior of ``p_i``
(:func:`summarise`, :data:`SUMMARY`). The default, ``decision``, is ``(2 P(p_i > 1/2 | data) - 1, sd / sd_prior)``:
the posterior mass on the event that decides Step 8's command (mirror or not), centred so that its sign is
the decision, and the posterior sd in units of the prior's, how sure that is. ``mean_sd`` (the posterior
mean and sd, enough to rebuild the Beta by moment matching) and ``centred`` (``2 mean - 1``, scaled sd) are
the alternatives that were measured against it. Each agent's own two numbers are appended to its
observation (:class:`BeliefTracker.append`, :class:`BeliefObservations`). The ``oracle`` features are the
summary's limit under unbounded evidence (:func:`summarise_truth`: ``(sign(2 p_i - 1), 0)`` for
``decision``), same size, so the same networks read them.

These are environment wrappers: the trainers (:mod:`bnrl.marl`) and the control loops (:mod:`bnrl.control`)
both build on them, and they import neither.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from bnrl.checks import check_choice
from bnrl.envs.batched import N_ACTIONS, obs_dim
from bnrl.envs.hidden import BatchedHiddenFaults, check_warmup, fault_prior, make_hidden_env, warmup_prior
from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import MIRROR, landmark_policy, observed_moves
from bnrl.errors import ConfigError

__all__ = ["BELIEF_MODES", "BELIEF_SIZE", "BeliefEpisodes", "BeliefObservations", "BeliefTracker",
           "belief_landmark_policy", "beta_posterior", "check_beliefs", "mirror_evidence"]

#: What is appended to each agent's observation: nothing, the posterior's summary, or the truth's.
BELIEF_MODES = ("none", "posterior", "oracle")
#: Numbers per agent in the belief vector.
BELIEF_SIZE = 2
#: How the posterior is summarised (:func:`summarise`); ``SUMMARY`` is the one the trainers use. ``decision``
#: is the default because ``bnrl bench beliefs`` measured it against ``mean_sd`` (same peers and seeds; the
#: numbers are in its results, not here): it is the quantity Step 8 thresholds, it means the same under
#: every prior, and it swings to +-1 after a few steps where the mean moves little.
SUMMARIES = ("mean_sd", "centred", "decision")
SUMMARY = "decision"


def check_beliefs(mode: str, hidden_prior=None) -> str:
    """``mode`` if it is one of :data:`BELIEF_MODES` and has a hidden factor to be about; else ConfigError."""
    check_choice("beliefs", mode, BELIEF_MODES)
    if mode != "none" and hidden_prior is None:
        raise ConfigError(f"beliefs={mode!r} needs a hidden factor to be about: set hidden_prior (e.g. 'bimodal')")
    return mode


def belief_size(mode: str) -> int:
    """Numbers appended per agent for ``mode``."""
    return 0 if mode == "none" else BELIEF_SIZE


def beta_posterior(a: float, b: float, faults, clean) -> tuple[np.ndarray, np.ndarray]:
    """The conjugate Beta-Bernoulli update: ``Beta(a, b)`` and counts -> ``Beta(a + faults, b + clean)``."""
    return a + np.asarray(faults, dtype=float), b + np.asarray(clean, dtype=float)


def check_summary(summary: str) -> str:
    """``summary`` if it is one of :data:`SUMMARIES`; else ConfigError."""
    return check_choice("summary", summary, SUMMARIES, hint="a belief summary")


def check_trained_summary(meta: dict, where) -> None:
    """A checkpoint's policy must read the belief vector as this bnrl summarises it (:data:`SUMMARY`);
    checkpoints from before the summary was recorded read ``mean_sd``. Else ConfigError."""
    if meta.get("beliefs", "none") == "none":
        return
    trained = meta.get("belief_summary") or "mean_sd"
    if trained != SUMMARY:
        raise ConfigError(f"the policy in {where} was trained on beliefs summarised as {trained!r}, but bnrl now "
                          f"summarises them as {SUMMARY!r} (bnrl.envs.beliefs.SUMMARY): the same two numbers "
                          f"would mean something else; retrain it")


def summarise(alpha, beta, prior, summary: str | None = None) -> np.ndarray:
    """The belief vector ``[..., BELIEF_SIZE]`` of the posteriors ``Beta(alpha, beta)`` of ``p``.

    * ``mean_sd``: the posterior mean and sd (enough to rebuild the Beta by moment matching);
    * ``centred``: ``(2 mean - 1, sd / sd_prior)``: the same two numbers, centred on the decision boundary
      ``p = 1/2`` and with the sd in units of the prior's, so both span about [-1, 1] and [0, 1];
    * ``decision``: ``(2 P(p > 1/2 | data) - 1, sd / sd_prior)``: the posterior mass on the event that decides
      Step 8's command (mirror or not), which saturates faster than the mean.
    """
    a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    n = a + b
    mean, sd = a / n, np.sqrt(a * b / (n * n * (n + 1)))
    summary = check_summary(SUMMARY if summary is None else summary)
    if summary == "mean_sd":
        return np.stack([mean, sd], axis=-1)
    sd0 = math.sqrt(prior.a * prior.b / ((prior.a + prior.b) ** 2 * (prior.a + prior.b + 1)))
    if summary == "centred":
        return np.stack([2 * mean - 1, sd / sd0], axis=-1)
    from scipy.special import betainc

    return np.stack([2 * betainc(b, a, 0.5) - 1, sd / sd0], axis=-1)  # I_{1/2}(b, a) = P(p > 1/2)


def summarise_truth(p, summary: str | None = None) -> np.ndarray:
    """The oracle's belief vector: the limit of :func:`summarise` with unbounded evidence about ``p``
    (mean ``p``, sd 0, ``P(p > 1/2)`` the indicator)."""
    p = np.asarray(p, dtype=float)
    summary = check_summary(SUMMARY if summary is None else summary)
    first = {"mean_sd": p, "centred": 2 * p - 1, "decision": np.sign(2 * p - 1)}[summary]
    return np.stack([first, np.zeros_like(p)], axis=-1)


def belief_bounds(prior, summary: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of :func:`summarise`'s two numbers (a Beta's sd is below 1/2)."""
    prior = fault_prior(prior)
    if check_summary(SUMMARY if summary is None else summary) == "mean_sd":
        return np.zeros(BELIEF_SIZE, np.float32), np.array([1.0, 0.5], np.float32)
    sd0 = math.sqrt(prior.a * prior.b / ((prior.a + prior.b) ** 2 * (prior.a + prior.b + 1)))
    return np.array([-1.0, 0.0], np.float32), np.array([1.0, 0.5 / sd0], np.float32)


def mirror_wanted(features, summary: str | None = None) -> np.ndarray:
    """Step 8 on the belief vector: whether commanding the mirror is the better bet (``E[p] > 1/2``, or
    ``P(p > 1/2) > 1/2`` for ``decision``) per agent."""
    first = np.asarray(features, dtype=float)[..., 0]
    return first > (0.5 if check_summary(SUMMARY if summary is None else summary) == "mean_sd" else 0.0)


def mirror_evidence(commands, moves) -> tuple[np.ndarray, np.ndarray]:
    """One step's evidence about the faults: ``(fault, clean)`` boolean arrays of the commands' shape.

    ``moves`` are the read moves (``-1`` unreadable). A no-op command, an unreadable move and a move that is
    neither the command nor its mirror give neither.
    """
    c, m = np.asarray(commands), np.asarray(moves)
    informative = (c > 0) & (m >= 0)
    return informative & (m == MIRROR[c]), informative & (m == c)


class BeliefTracker:
    """Exact posteriors of every agent's ``p`` in ``num_envs`` worlds, updated step by step.

    ``reset()`` at each episode start; ``update(commands, obs_before, obs_after)`` after each step (arrays
    ``[num_envs, n_agents, ...]``, raw observations); ``alpha``/``beta`` the posterior parameters;
    :meth:`features` the belief vector of a mode; :meth:`append` adds it to the observations.
    """

    def __init__(self, prior, num_envs: int, n_agents: int):
        self.prior = fault_prior(prior)
        self.shape = (int(num_envs), int(n_agents))
        self.reset()

    def reset(self) -> None:
        self.faults = np.zeros(self.shape)
        self.clean = np.zeros(self.shape)

    @property
    def alpha(self) -> np.ndarray:
        return beta_posterior(self.prior.a, self.prior.b, self.faults, self.clean)[0]

    @property
    def beta(self) -> np.ndarray:
        return beta_posterior(self.prior.a, self.prior.b, self.faults, self.clean)[1]

    def update(self, commands, obs_before, obs_after) -> None:
        before, after = np.asarray(obs_before), np.asarray(obs_after)
        moves = observed_moves(before.reshape(-1, before.shape[-1]), after.reshape(-1, after.shape[-1]))
        fault, clean = mirror_evidence(np.asarray(commands).reshape(-1), moves)
        self.faults += fault.reshape(self.shape)
        self.clean += clean.reshape(self.shape)

    def mean_sd(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.alpha, self.beta
        n = a + b
        return a / n, np.sqrt(a * b / (n * n * (n + 1)))

    def interval(self, level: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
        """Equal-tailed ``level`` credible interval of every ``p``: ``(lower, upper)``."""
        from scipy import stats

        lo = stats.beta.ppf((1 - level) / 2, self.alpha, self.beta)
        return lo, stats.beta.ppf((1 + level) / 2, self.alpha, self.beta)

    def features(self, mode: str, factors=None) -> np.ndarray:
        """The belief vector ``[num_envs, n_agents, BELIEF_SIZE]`` (float32): ``posterior`` = :func:`summarise`
        of the posteriors; ``oracle`` = :func:`summarise_truth` of the true ``factors``; ``none`` = an empty
        last axis."""
        if mode == "none":
            return np.zeros((*self.shape, 0), np.float32)
        if mode == "oracle":
            if factors is None:
                raise ConfigError("oracle beliefs need the true factors")
            p = np.asarray(factors, dtype=float).reshape(self.shape)
            return summarise_truth(p, SUMMARY).astype(np.float32)
        check_beliefs(mode, self.prior)
        return summarise(self.alpha, self.beta, self.prior, SUMMARY).astype(np.float32)

    def append(self, obs, mode: str, factors=None) -> np.ndarray:
        """``obs`` ``[num_envs, n_agents, d]`` with each agent's belief vector appended: ``d + size``."""
        obs = np.asarray(obs, dtype=np.float32)
        return np.concatenate([obs, self.features(mode, factors)], axis=-1)


class BeliefObservations(BaseParallelWrapper):
    """A :class:`~bnrl.envs.hidden.HiddenFaults` env whose observations carry each agent's belief vector.

    Agent ``i`` observes ``[o_i, mean_i, sd_i]`` (``mode="posterior"``) or ``[o_i, p_i, 0]``
    (``mode="oracle"``), the posterior given the episode so far; ``tracker`` holds the posteriors.
    """

    def __init__(self, env, mode: str = "posterior"):
        super().__init__(env)
        prior = getattr(env, "prior", None)
        if prior is None or not hasattr(env, "factors"):
            raise ConfigError("BeliefObservations wraps a hidden-factor env (bnrl.envs.hidden.make_hidden_env)")
        self.mode = check_beliefs(mode, prior)
        if self.mode == "none":
            raise ConfigError("BeliefObservations needs beliefs 'posterior' or 'oracle'; use the env itself for none")
        self.agents_order = list(env.possible_agents)
        self.tracker = BeliefTracker(prior, 1, len(self.agents_order))
        self._last = None
        self._spaces = {}
        for a in self.agents_order:
            space = env.observation_space(a)
            lo, hi = belief_bounds(prior, SUMMARY)
            low = np.concatenate([space.low, lo]).astype(np.float32)
            high = np.concatenate([space.high, hi]).astype(np.float32)
            self._spaces[a] = spaces.Box(low=low, high=high, dtype=np.float32)

    def observation_space(self, agent):
        return self._spaces[agent]

    def _stack(self, obs: dict) -> np.ndarray:
        return np.stack([np.asarray(obs[a], dtype=np.float32) for a in self.agents_order])[None]

    def _out(self, obs: dict) -> dict:
        if not obs:
            return obs
        full = self.tracker.append(self._stack(obs), self.mode, self.env.factors)[0]
        return {a: full[i] for i, a in enumerate(self.agents_order) if a in obs}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.tracker.reset()
        self._last = self._stack(obs)
        return self._out(obs), infos

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        if obs:
            now = self._stack(obs)
            commands = np.array([[int(actions.get(a, 0)) for a in self.agents_order]])
            self.tracker.update(commands, self._last, now)
            self._last = now
        return self._out(obs), rew, term, trunc, infos


class BeliefEpisodes:
    """The trainers' episodes (:class:`bnrl.marl.episodes.ParallelEpisodes`' interface) on the hidden-factor
    task, each agent's belief vector appended to its observation.

    ``num_envs == 1`` steps :class:`~bnrl.envs.hidden.HiddenFaults` (mpe2's env); otherwise
    :class:`~bnrl.envs.hidden.BatchedHiddenFaults`, one seed per round. The posteriors restart with every
    episode (the factors are drawn anew) and are updated after every step from the raw observations and the
    commanded actions. ``factors`` is the current round's truth ``[count, n]`` (the oracle's features).

    ``warmup``: a curriculum over the hidden factor's prior. The first ``warmup`` episodes draw the factors
    from :data:`bnrl.envs.hidden.WARMUP_PRIOR` (bimodal: the factor decides the command in half of them, so
    that reading the belief is worth learning), the later ones from ``prior``; the posteriors always use the
    prior the episode was drawn from, so the beliefs stay exact. ``episodes_done`` counts the episodes
    started (a resumed trainer sets it); a round of ``num_envs`` episodes draws from one prior, the one of its
    first episode. A target that is the warm-up prior itself is not changed.
    """

    def __init__(self, task: str, n_agents: int, max_cycles: int, num_envs: int, prior, mode: str = "posterior",
                 warmup: int = 0):
        self.task, self.n_agents, self.max_cycles, self.num_envs = task, n_agents, max_cycles, num_envs
        self.prior, self.mode = fault_prior(prior), check_beliefs(mode, prior)
        self.target, self.warmup, self.episodes_done = self.prior, check_warmup(warmup), 0
        self.obs_dim, self.n_actions = obs_dim(task, n_agents) + belief_size(mode), N_ACTIONS
        self._env = None
        if num_envs == 1:
            self._env = make_hidden_env(task, n_agents, self.prior, max_cycles)
            self.agents = self._env.possible_agents

    def reset(self, count: int, seed: int) -> np.ndarray:
        self.prior = warmup_prior(self.target, self.episodes_done, self.warmup)
        self.episodes_done += int(count)
        if self.num_envs == 1:
            self._env.prior = self.prior
            raw = stack_obs(self._env.reset(seed=int(seed))[0], self.agents)[None]
            self.factors = self._env.factors[None]
        else:
            self._env = BatchedHiddenFaults(self.task, self.n_agents, count, self.prior, seed=int(seed),
                                            max_cycles=self.max_cycles)
            raw = self._env.reset().numpy().astype(np.float32)
            self.factors = self._env.factors
        self.tracker = BeliefTracker(self.prior, len(raw), self.n_agents)
        self._raw = raw
        return self.tracker.append(raw, self.mode, self.factors)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import torch

        if self.num_envs == 1:
            next_d, rew_d, _, _, _ = self._env.step({a: int(actions[0, i]) for i, a in enumerate(self.agents)})
            raw = stack_obs(next_d, self.agents)[None]
            rew = np.array([[rew_d[a] for a in self.agents]], np.float32)
        else:
            obs, rew_t, _ = self._env.step(torch.from_numpy(np.ascontiguousarray(actions, np.int64)))
            raw, rew = obs.numpy().astype(np.float32), rew_t.numpy().astype(np.float32)
        self.tracker.update(actions, self._raw, raw)
        self._raw = raw
        return self.tracker.append(raw, self.mode, self.factors), rew, np.zeros(rew.shape, np.float32)

    def close(self) -> None:
        if self.num_envs == 1:
            self._env.close()


def belief_landmark_policy(obs: np.ndarray) -> np.ndarray:
    """A scripted belief-fed spread team: :func:`~bnrl.envs.uncertain.landmark_policy`'s move, commanded as its
    mirror when the agent's belief vector says the mirror is the better bet (:func:`mirror_wanted`: Step 8 on
    the belief, the command most likely to give the wanted move)."""
    obs = np.asarray(obs, dtype=float)
    wanted = landmark_policy(obs[:, :-BELIEF_SIZE])
    return np.where(mirror_wanted(obs[:, -BELIEF_SIZE:]), MIRROR[wanted], wanted)
