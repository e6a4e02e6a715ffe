"""MADDPG (Lowe et al. 2017; the paper's Sec. 2.2, eqs 7-8) on discrete-action particle tasks, CleanRL style.

What each network sees:

* actor ``mu_i``: agent i's local observation ``o_i`` (``actor_obs="local"``, the original MADDPG), or the
  "direct splicing" of all agents' observations, self first (``actor_obs="global"``, Sec. 3.3's baseline);
  it outputs 5 action logits. Acting samples from ``softmax(logits)``; the policy gradient (eq 7) goes
  through torch's straight-through Gumbel-softmax (one-hot forward, relaxed backward).
* critic ``Q_i`` (one per agent, centralised): all agents' local observations and one-hot actions,
  concatenated in ``possible_agents`` order.

Eq 8: ``y_i = r_i + gamma * (1 - done) * Q'_i(o'_1..o'_n, a'_1..a'_n)`` with ``a'_j ~ mu'_j(o'_j)`` drawn
from the *target* actors (a Gumbel-softmax sample as in Lowe et al.'s code; ``target_action="greedy"``
takes the arg-max instead); ``r_i`` is agent i's own mpe2 reward. Eq 7: ``-mean Q_i(o, a_1..mu_i(o_i)..a_n)``
with the other agents' actions from the replay buffer, plus the original's ``1e-3 * mean(logits^2)``.
Every agent draws its own minibatch, updates its critic then its actor, and Polyak-averages its targets;
the n agents' networks are stacked (:class:`~bnrl.marl.networks.StackedMLP`) so the n updates run as one
batched step -- the same arithmetic as n separate updates.

Schedule (the original's): an update every ``update_every`` = 100 environment steps once
``learning_starts`` = ``batch_size * max_cycles`` = 25,600 transitions (1,024 episodes) are stored.

Many worlds at once (``num_envs``, default 16): a *round* runs ``num_envs`` episodes side by side in
:class:`bnrl.envs.batched.BatchedMPE` (mpe2's physics and rewards, tested equal), one seed per round. Each
of its ``max_cycles`` steps adds ``num_envs`` transitions to the replay buffer, and the updates due are
those of the single-environment schedule on the transition count: one per ``update_every`` transitions
(:func:`~bnrl.marl.trainer.updates_due`) once ``learning_starts`` are stored. So ``episodes``, the total of
transitions, the number of updates, the minibatch size and the buffer's capacity are the same as with one
environment; what differs is that the episodes of a round are collected side by side, all under the
policy as the updates leave it at each step. ``num_envs=1`` steps mpe2's own environment (the reference
path; its logs are those of the single-environment trainer). In the log, a round's episodes share the
means of the round's losses; ``steps`` counts them as if laid end to end.

Beliefs: with ``hidden_prior`` and ``beliefs`` set (see :mod:`bnrl.marl.atma`), each agent's belief vector is
appended to its observation, so its actor reads its own and the centralised critic everyone's.

``train(config)`` writes ``out/log.csv`` (``episode``, ``return`` = mean return per agent, ``critic_loss``,
``actor_loss``: means over the episode's updates, NaN in an episode without an update, and ``steps``) and
``out/checkpoint.pt`` (networks, targets, optimisers, the replay buffer, RNG states, the log) every
``checkpoint_every`` episodes and at the end; calling it again on the same ``out`` resumes, and an
interrupted-and-resumed run logs exactly what an uninterrupted one does.
"""

from __future__ import annotations

import copy
import functools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from bnrl.envs.mpe import check_obs_mode, policy_inputs
from bnrl.marl.actions import actor_loss_eq7, greedy_actions, gumbel_softmax_action, sample_actions
from bnrl.marl.checkpoints import checkpoint_due, load_checkpoint, rng_state, run_checkpoint, set_rng_state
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

ALGO = "maddpg"
NUM_ENVS = 16
"""Default number of episodes collected at once."""


@dataclass
class MADDPGConfig:
    env: str = "spread"
    """the task: spread, line or formation"""
    n_agents: int = 3
    """number of agents N (>= 2)"""
    episodes: int = 5000
    """number of training episodes"""
    max_cycles: int = 25
    """steps per episode (the episode is truncated after it)"""
    lr: float = 1e-2
    """Adam learning rate of actors and critics"""
    gamma: float = 0.95
    """discount factor of eq 8"""
    tau: float = 0.01
    """Polyak rate of the target networks: target <- (1 - tau) * target + tau * online"""
    batch_size: int = 1024
    """minibatch size (each agent draws its own)"""
    hidden: int = 64
    """units in each of the two hidden ReLU layers of actors and critics"""
    buffer_size: int = 1_000_000
    """replay buffer capacity, in environment steps"""
    update_every: int = 100
    """environment steps between two updates"""
    learning_starts: int = 1024 * 25
    """stored transitions before the first update (the original: batch_size * max_cycles = 1,024 episodes)"""
    grad_clip: float = 0.5
    """gradient norm clip, per parameter tensor (as the original's tf.clip_by_norm per variable)"""
    actor_reg: float = 1e-3
    """weight of the original's actor-logit regulariser mean(logits^2)"""
    actor_obs: str = "local"
    """what an actor sees: local (its own observation) or global (all agents' observations, self first)"""
    target_action: str = "sample"
    """a'_j of eq 8: sample (Gumbel-softmax sample of the target actor, as the original) or greedy (arg-max)"""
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
    out: str = "runs/maddpg"
    """run folder: log.csv and checkpoint.pt; a folder holding a checkpoint is resumed"""
    progress: bool = True
    """show a tqdm progress bar"""


def _check_config(cfg: MADDPGConfig) -> None:
    check_trainer_config(cfg, ())
    check_obs_mode(cfg.actor_obs)


# --- the pieces of eqs 7-8 (batched over the n agents' learners) ------------------------------------------
def actor_input(obs: torch.Tensor, mode: str) -> torch.Tensor:
    """Actor inputs from stacked local observations ``(..., n, obs_dim)``: ``(..., n, in_dim)``."""
    if mode == "local":
        return obs
    n = obs.shape[-2]
    order = torch.tensor([[i] + [j for j in range(n) if j != i] for i in range(n)])
    return obs[..., order, :].flatten(-2)


def own_actor_input(obs: torch.Tensor, mode: str) -> torch.Tensor:
    """Learner ``i``'s actor input on its own minibatch: ``obs`` ``(n, B, n, d)`` -> ``(n, B, in_dim)``."""
    return _own(actor_input(obs, mode))  # (n, B, n, in) -> (n, B, in)


def _own(x: torch.Tensor) -> torch.Tensor:
    """Learner ``i``'s entry for agent ``i``: ``(n, B, n, ...)`` -> ``(n, B, ...)`` (a view)."""
    return x.diagonal(0, 0, 2).movedim(-1, 0)


def critic_input(obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """Centralised critic input ``[o_1..o_n, a_1..a_n]``: ``(..., n, d)``, ``(..., n, A)`` -> ``(..., n*(d+A))``."""
    return torch.cat([obs.flatten(-2), act.flatten(-2)], dim=-1)


@functools.lru_cache(maxsize=8)
def _own_slots(n: int, width: int, n_actions: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Learner ``i``'s own-action columns of the critic input ``(n, A)`` (with the learner index ``(n, 1)``
    beside them) and the 0/1 mask ``(n, 1, width)`` that zeroes them (read only)."""
    learner = torch.arange(n).unsqueeze(1)
    slot = width - n * n_actions + learner * n_actions + torch.arange(n_actions)
    keep = torch.ones(n, 1, width)
    keep[learner, 0, slot] = 0.0
    return learner, slot, keep


def own_action_q(critic: StackedMLP, x: torch.Tensor, a_own: torch.Tensor) -> torch.Tensor:
    """Eq 7's ``Q_i(o, a_1..a_i..a_n)`` of every learner ``i``: its own action ``a_i = a_own[i]`` ``(n, B, A)``,
    the others those of the critic input ``x`` ``(n, B, n*(d+A))`` (the buffer's): ``(n, B)``.

    The first layer is taken as two products, ``[o, a with slot i zeroed] W + a_i W[slot i]``: the same sum
    as on the spliced input :func:`critic_input`, with the (straight-through) gradient reaching ``a_i``
    through the ``A`` rows of its slot instead of all ``n*(d+A)`` inputs.
    """
    n, _, width = x.shape
    learner, slot, keep = _own_slots(n, width, a_own.shape[-1])
    w, b = critic.weights._parameters["0"], critic.biases._parameters["0"]
    h = torch.baddbmm(b, x * keep, w) + torch.bmm(a_own, w[learner, slot])
    return critic(h.relu_(), start=1).squeeze(-1)


def target_actions(target_actor: StackedMLP, next_obs: torch.Tensor, mode: str, how: str) -> torch.Tensor:
    """``a'_j = mu'_j(o'_j)`` one-hot, for every learner's minibatch: ``(L, B, n, d)`` -> ``(L, B, n, A)``."""
    L, B, n, _ = next_obs.shape
    x = actor_input(next_obs, mode)  # (L, B, n, in)
    x = x.permute(2, 0, 1, 3).reshape(n, L * B, -1)  # actor j gets o'_j of every sample
    logits = target_actor(x).reshape(n, L, B, -1).permute(1, 2, 0, 3)
    if how == "greedy":
        return F.one_hot(greedy_actions(logits), logits.shape[-1]).float()
    return gumbel_softmax_action(logits).detach()


@torch.no_grad()
def critic_target(batch: dict[str, torch.Tensor], target_actor: StackedMLP, target_critic: StackedMLP,
                  gamma: float, mode: str = "local", how: str = "sample") -> torch.Tensor:
    """Eq 8's ``y_i = r_i + gamma (1 - done_i) Q'_i(o', a')`` for every learner ``i``: shape ``(n, B)``."""
    a_next = target_actions(target_actor, batch["next_obs"], mode, how)
    q_next = target_critic(critic_input(batch["next_obs"], a_next)).squeeze(-1)  # (n, B)
    # learner i's own reward on its own minibatch: (n, B)
    return _own(batch["rew"]) + gamma * (1.0 - _own(batch["done"])) * q_next


def update(batch, actor, critic, target_actor, target_critic, actor_opt, critic_opt, cfg: MADDPGConfig):
    """One MADDPG update of every agent (critic by eq 8, actor by eq 7, then Polyak). Returns mean losses."""
    # critic, eq 8
    y = critic_target(batch, target_actor, target_critic, cfg.gamma, cfg.actor_obs, cfg.target_action)
    x = batch["obs_act"] if "obs_act" in batch else critic_input(batch["obs"], batch["act"])  # (n, B, n*(d+A))
    q = critic(x).squeeze(-1)
    critic_loss = ((q - y) ** 2).mean(dim=1)  # (n,)
    critic_opt.zero_grad()
    critic_loss.sum().backward()
    clip_grad_norm_per_model_(critic, cfg.grad_clip)
    critic_opt.step()

    # actor, eq 7: replace agent i's buffer action by a_i = gumbel_softmax(mu_i(o_i)) in critic i's input
    logits = actor(own_actor_input(batch["obs"], cfg.actor_obs))  # (n, B, A)
    actor_loss = actor_loss_eq7(logits, None, lambda a_own: own_action_q(critic, x, a_own), critic, cfg.actor_reg)
    actor_opt.zero_grad()
    actor_loss.sum().backward()
    clip_grad_norm_per_model_(actor, cfg.grad_clip)
    actor_opt.step()

    soft_update(target_actor, actor, cfg.tau)
    soft_update(target_critic, critic, cfg.tau)
    return float(critic_loss.detach().mean()), float(actor_loss.detach().mean())


def _build(cfg: MADDPGConfig, obs_dim: int, n_actions: int):
    n = cfg.n_agents
    in_dim = obs_dim if cfg.actor_obs == "local" else n * obs_dim
    actor = StackedMLP(n, in_dim, n_actions, (cfg.hidden, cfg.hidden))
    critic = StackedMLP(n, n * (obs_dim + n_actions), 1, (cfg.hidden, cfg.hidden))
    return actor, critic


def train(config: MADDPGConfig) -> pd.DataFrame:
    """Train MADDPG; return the per-episode log (also ``out/log.csv``). Resumes from ``out/checkpoint.pt``."""
    cfg = config
    _check_config(cfg)
    out = Path(cfg.out)
    rng = seed_everything(cfg.seed, cfg.threads)

    worlds = make_episodes(cfg)
    n, obs_dim, n_actions = cfg.n_agents, worlds.obs_dim, worlds.n_actions

    actor, critic = _build(cfg, obs_dim, n_actions)
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    actor_opt, critic_opt = make_adam(actor, cfg.lr), make_adam(critic, cfg.lr)
    buffer = ReplayBuffer(cfg.buffer_size, n, obs_dim, n_actions)
    log = EpisodeLog()
    start_episode, global_step, seconds = 0, 0, 0.0

    ckpt = run_checkpoint(cfg, ALGO)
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
                     **belief_meta(cfg)},
            "episode": episode, "global_step": global_step,
            "seconds": seconds + time.perf_counter() - t0,
            "actor": actor.state_dict(), "critic": critic.state_dict(),
            "target_actor": target_actor.state_dict(), "target_critic": target_critic.state_dict(),
            "actor_opt": actor_opt.state_dict(), "critic_opt": critic_opt.state_dict(),
            "buffer": buffer.state_dict(), "log": log.state_dict(), "rng": rng_state(rng),
        })
        log.write(out / "log.csv")

    t0 = time.perf_counter()
    bar = tqdm(initial=start_episode, total=cfg.episodes, disable=not cfg.progress, desc=f"maddpg {cfg.env} N={n}")
    episode = start_episode
    while episode < cfg.episodes:  # one round: `count` episodes side by side, max_cycles steps
        count = min(cfg.num_envs, cfg.episodes - episode)
        obs = worlds.reset(count, int(rng.integers(2**31 - 1)))
        ep_return = np.zeros((count, n))
        critic_losses, actor_losses = [], []
        for _ in range(cfg.max_cycles):
            with torch.inference_mode():  # actor j acts on agent j's input in every world: (n, count, in)
                x = torch.from_numpy(policy_inputs(obs, cfg.actor_obs)).transpose(0, 1)
                act = sample_actions(actor(x)).T.numpy()
            next_obs, rew, done = worlds.step(act)
            buffer.add_batch(obs, act, rew, next_obs, done)
            ep_return += rew
            obs = next_obs
            global_step += count
            if len(buffer) >= cfg.learning_starts:
                for _ in range(updates_due(global_step - count, global_step, cfg.update_every)):
                    batch = buffer.sample(rng, cfg.batch_size, n)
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


def load_policy(out_dir: str | Path, env: str | None = None, n_agents: int | None = None,
                beliefs: str | None = None):
    """The trained actors of a run folder: ``(policy, meta, config)``.

    ``policy(obs)`` maps stacked local observations ``(n, obs_dim)`` to logits ``(n, n_actions)``. Asking
    for another environment or team size than the checkpoint's raises :class:`ConfigError` (MADDPG's
    networks are sized for one team).
    """
    state = load_checkpoint(out_dir, algo=ALGO, env=env, n_agents=n_agents)
    meta, saved = state["meta"], state["config"]
    cfg = MADDPGConfig(**saved)
    check_policy_beliefs(meta, beliefs, out_dir)
    actor, _ = _build(cfg, meta["obs_dim"], meta["n_actions"])
    actor.load_state_dict(state["actor"])
    actor.eval()

    @torch.no_grad()
    def policy(obs: np.ndarray) -> torch.Tensor:
        check_policy_input(obs, meta)
        x = torch.from_numpy(policy_inputs(np.asarray(obs, np.float32), cfg.actor_obs)).unsqueeze(1)
        return actor(x).squeeze(1)

    return policy, meta, cfg


def evaluate(out_dir: str | Path, n_agents: int | None = None, episodes: int = 100, seed: int = 0,
             env: str | None = None, deterministic: bool = False, frames: list | None = None) -> pd.DataFrame:
    """Roll out a trained run's actors (no learning): per-episode ``episode``, ``return`` (mean per agent).

    Actions are sampled from the policies (``deterministic=True``: arg-max). ``n_agents``/``env`` default to
    the checkpoint's; other values raise :class:`ConfigError` naming both. ``frames``: see
    :func:`~bnrl.marl.rollouts.rollout`.
    """
    policy, meta, cfg = load_policy(out_dir, env=env, n_agents=n_agents)
    torch.manual_seed(seed)
    e = make_eval_env(meta["env"], meta["n_agents"], cfg, render_mode="rgb_array" if frames is not None else None)
    choose = greedy_actions if deterministic else sample_actions
    frame = rollout(e, lambda obs: choose(policy(obs)).numpy(), episodes, seed, frames)
    e.close()
    return frame
