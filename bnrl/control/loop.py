"""The uncertain-environment control loop of Sec 3.4, one episode at a time, top to bottom.

bnrl's reading of Steps 1-8 on the particle tasks with faulty actuators (:mod:`bnrl.envs.uncertain`):

* Step 1: the Bayesian network among the agents is ``A_i -> M_i`` for every agent ``i``: the commanded move
  ``A_i`` and the move ``M_i`` its actuator made (:func:`actuator_network`). The fault probabilities are
  the "unknown environmental parameters" the network's CPTs must learn.
* Step 5: the team's policy. Any callable from stacked observations to desired moves; bnrl's is a trained
  ATMA actor (:func:`atma_policy`: attention over the other agents' observations).
* Steps 2-4 (RLSS on observation data, a linear model, the penalty schedule) run on the loop's collected
  transitions in :func:`bnrl.control.wiring.learn_wiring`, which recovers each actuator's wiring. The loop
  itself keeps the given network ``A_i -> M_i``, whose CPTs fit any wiring of one agent.
* Step 6: the agents act; every step adds one row ``(A_i, M_i)`` per agent, ``M_i`` read off the observed
  velocity (:func:`~bnrl.envs.uncertain.observed_moves`), never off the simulator's ground truth. A step
  where some agent's move is unreadable (a collision) is left out: read as the nearest move, those steps
  biased the fault estimate (``docs/readings.md``).
* Step 7: after every episode the CPTs' posterior is updated with that episode's rows
  (:class:`~bnrl.models.cpt.CPTPosterior`, Dirichlet priors, conjugate update with the previous posterior
  as the prior: sequential Bayesian updating, equal to one fit on all rows, at a cost per episode that does
  not grow with the run).
* Step 8: the network decides. For the move ``m`` the policy wants, agent ``i`` commands
  ``argmax_c P(M_i = m | do(A_i = c))`` under the posterior (:func:`command_table`; ``A_i`` has no
  parents, so the interventional and the conditional query agree). ``controller`` picks the CPTs:
  ``"thompson"`` (default: one posterior draw per episode, posterior sampling), ``"posterior"`` (the
  posterior mean, certainty-equivalent control), and the peers ``"none"`` (command what the policy wants)
  and ``"oracle"`` (the true fault probabilities).

Why Thompson sampling is the default: the posterior-mean controller can lock itself out. A move that was
never commanded keeps its flat prior, so a wrong command whose learnt probability of giving that move is a
little higher beats it, and the right one is never tried again; a posterior draw keeps trying it. The runs
(``bnrl bench control``) are in ``docs/readings.md``.

:func:`run_control` returns one row per episode: the return, the share of steps whose executed move was
the desired one (ground truth, for evaluation only) and each agent's posterior fault probability with its
credible interval (:func:`fault_estimates`). Same config, policy and seed, same result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_int, check_probability, check_seed
from bnrl.control.common import (
    check_policy_fits,
    desired_moves,
    load_loop,
    loop_checkpoint,
    merged_config,
    team_policy,
    team_step,
)
from bnrl.envs.mpe import check_env_name, stack_obs
from bnrl.envs.uncertain import MIRROR, N_MOVES, check_fault_prob, make_faulty_env
from bnrl.marl.actions import greedy_actions, sample_actions
from bnrl.marl.atma import load_policy

__all__ = ["CONTROLLERS", "ControlConfig", "ControlRun", "actuator_network", "atma_policy", "command_table",
           "fault_estimates", "run_control", "run_control_result"]

#: ``ControlConfig.controller`` values: the network's two decision rules and the two peers.
CONTROLLERS = ("thompson", "posterior", "none", "oracle")


@dataclass
class ControlConfig:
    env: str = "spread"
    """the task: spread, line or formation"""
    n_agents: int = 3
    """number of agents"""
    fault_prob: float | tuple[float, ...] = 0.9
    """each agent's (unknown) probability that its move is mirrored; one number or one per agent"""
    episodes: int = 300
    """episodes of the loop"""
    max_cycles: int = 25
    """steps per episode"""
    controller: str = "thompson"
    """thompson | posterior | none | oracle (module docstring)"""
    prior: str = "k2"
    """CPTPosterior prior of every CPT column: k2 (Dirichlet(1, ..., 1)), uniform or bdeu"""
    level: float = 0.9
    """credible level of the reported fault-probability intervals"""
    interval_draws: int = 400
    """posterior draws behind each interval"""
    seed: int = 0
    """seed of the environment resets, the faults and the Thompson draws"""
    progress: bool = False
    """show a tqdm progress bar"""
    checkpoint: str | None = None
    """a file to save the loop's state to every ``checkpoint_every`` episodes and at the end, atomically; a
    run that finds one with the same settings resumes after its last saved episode"""
    checkpoint_every: int = 50
    """episodes between checkpoints"""


#: Options that may differ between an interrupted run and its resumption.
_RESUMABLE = ("episodes", "progress", "checkpoint", "checkpoint_every")
_KIND = "control-loop"


def _check(cfg: ControlConfig) -> np.ndarray:
    check_env_name(cfg.env)
    for name in ("n_agents", "episodes", "max_cycles", "interval_draws", "checkpoint_every"):
        check_int(name, getattr(cfg, name), minimum=2 if name == "n_agents" else 1)
    check_choice("controller", cfg.controller, CONTROLLERS)
    check_probability("level", cfg.level, strict=True)
    check_seed("seed", cfg.seed)
    return check_fault_prob(cfg.fault_prob, cfg.n_agents)


def actuator_network(agents) -> nx.DiGraph:
    """Step 1: ``A_<agent> -> M_<agent>`` for every agent (commanded move -> executed move)."""
    g = nx.DiGraph()
    g.add_edges_from((f"A_{a}", f"M_{a}") for a in agents)
    return g


def command_table(cpts: np.ndarray) -> np.ndarray:
    """Step 8: ``table[i, m]`` = the command ``c`` maximising ``cpts[i, c, m] = P(M_i = m | do(A_i = c))``.

    Ties (e.g. under a flat prior) go to ``c = m``, commanding what is wanted.
    """
    cpts = np.asarray(cpts, dtype=float)
    n, k, _ = cpts.shape
    bonus = 1e-9 * np.eye(k)[None]  # prefer the identity among equal probabilities
    return (cpts + bonus).argmax(axis=1)


def _cpt_stack(cpts: dict, agents) -> np.ndarray:
    return np.stack([np.asarray(cpts[f"M_{a}"], dtype=float) for a in agents])


def fault_estimates(posterior, agents, level: float = 0.9, draws: int = 400, seed: int = 0,
                    counts: dict | None = None) -> pd.DataFrame:
    """Each agent's fault probability under the CPT posterior: ``P(M_i = mirror(a) | A_i = a)`` averaged over
    the four moves ``a``, weighted by how often each was commanded (a move never commanded has only its
    prior, which says nothing of the fault). Columns ``agent, mean, lower, upper`` (equal-tailed ``level``
    interval of ``draws`` posterior draws); NaN for an agent that has commanded no move yet. ``counts``:
    the (command, move) counts behind the posterior (default ``posterior.counts_``)."""
    counts = posterior.counts_ if counts is None else counts
    samples = posterior.posterior_samples(draws, seed=seed)
    moves = np.arange(1, N_MOVES)
    rows = []
    for a in agents:
        theta = samples[f"M_{a}"].numpy()  # (draws, command, move)
        weight = np.asarray(counts[f"M_{a}"])[moves].sum(axis=1)
        if not weight.sum() > 0:
            rows.append({"agent": a, "mean": np.nan, "lower": np.nan, "upper": np.nan})
            continue
        fault = theta[:, moves, MIRROR[moves]] @ (weight / weight.sum())
        lo, hi = np.quantile(fault, [(1 - level) / 2, (1 + level) / 2])
        rows.append({"agent": a, "mean": float(fault.mean()), "lower": float(lo), "upper": float(hi)})
    return pd.DataFrame(rows)


def atma_policy(run_dir, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """A trained ATMA actor (:func:`bnrl.marl.atma.load_policy`) as a desired-move policy (arg-max moves)."""
    import torch

    policy, meta, _ = load_policy(run_dir)
    choose = greedy_actions if deterministic else sample_actions

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return choose(policy(obs)).numpy()

    act.env, act.obs_dim = meta["env"], meta["obs_dim"]  # checked by run_control against its environment
    return act


@dataclass(frozen=True, eq=False)
class ControlRun:
    """:func:`run_control_result`: ``frame`` (one row per episode, :func:`run_control`), ``transitions`` (the
    ``A_<agent>, M_<agent>`` rows Step 7 learnt from) and ``posterior`` (the final
    :class:`~bnrl.models.cpt.CPTPosterior`; None for the peers, which learn nothing)."""

    frame: pd.DataFrame
    transitions: pd.DataFrame
    posterior: object | None


def _transitions(commands, moves, agents) -> pd.DataFrame:
    c = np.asarray(commands, dtype=int).reshape(-1, len(agents))
    m = np.asarray(moves, dtype=int).reshape(-1, len(agents))
    return pd.DataFrame({**{f"A_{a}": c[:, i] for i, a in enumerate(agents)},
                         **{f"M_{a}": m[:, i] for i, a in enumerate(agents)}})


def _save(cfg: ControlConfig, done: int, rng, table, alpha, prior_alpha, commands, moves, rows) -> None:
    import json

    import torch

    def tensors(d):
        return None if d is None else {k: torch.as_tensor(v) for k, v in d.items()}

    loop_checkpoint(cfg, _KIND, _RESUMABLE).save({
        "episodes_done": done,
        "rng": json.dumps(rng.bit_generator.state), "table": torch.as_tensor(table),
        "alpha": tensors(alpha), "prior_alpha": tensors(prior_alpha),
        "commands": torch.as_tensor(np.asarray(commands, dtype=np.int64).reshape(-1, table.shape[0])),
        "moves": torch.as_tensor(np.asarray(moves, dtype=np.int64).reshape(-1, table.shape[0])),
        "rows": json.dumps(rows)})


def _resume(cfg: ControlConfig, rng, commands, moves, rows):
    """Load ``cfg.checkpoint`` into the loop's state; refuse one written with other settings."""
    import json

    state = load_loop(loop_checkpoint(cfg, _KIND, _RESUMABLE), cfg.episodes)
    rng.bit_generator.state = json.loads(state["rng"])
    commands.extend(state["commands"].numpy())
    moves.extend(state["moves"].numpy())
    rows.extend(json.loads(state["rows"]))

    def arrays(d):
        return None if d is None else {k: v.numpy() for k, v in d.items()}

    return state["episodes_done"], state["table"].numpy(), arrays(state["alpha"]), arrays(state["prior_alpha"])


def run_control(config: ControlConfig | None = None, policy: Callable | None = None, **overrides) -> pd.DataFrame:
    """Run the Sec 3.4 loop (module docstring); one row per episode.

    ``policy`` maps stacked observations ``(n_agents, obs_dim)`` to desired moves ``(n_agents,)``; default
    :func:`~bnrl.envs.uncertain.landmark_policy` (spread only). Columns: ``episode, return`` (summed reward,
    mean per agent), ``on_target`` (share of agent-steps whose executed move was the desired one), ``readable`` (share of
    the episode's steps whose moves could all be read, hence used by Step 7), and per agent
    ``fault_mean_<agent>, fault_lower_<agent>, fault_upper_<agent>`` after the episode's update (NaN for
    the peers, which learn nothing). ``frame.attrs["config"]`` is the config used.
    """
    return run_control_result(config, policy, **overrides).frame


def run_control_result(config: ControlConfig | None = None, policy: Callable | None = None,
                       **overrides) -> ControlRun:
    """:func:`run_control` that also returns the transitions and the final CPT posterior (:class:`ControlRun`)."""
    from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro

    cfg = merged_config(ControlConfig, config, overrides)
    true_fault = _check(cfg)
    policy = team_policy(policy, cfg.env)

    env = make_faulty_env(cfg.env, cfg.n_agents, cfg.fault_prob, cfg.max_cycles)
    agents = list(env.possible_agents)
    check_policy_fits(policy, cfg, env)
    network = actuator_network(agents)
    states = {v: list(range(N_MOVES)) for v in network.nodes}
    rng = np.random.default_rng(cfg.seed)
    learns = cfg.controller in ("posterior", "thompson")
    # the oracle's CPTs: the true P(M | A)
    oracle = np.zeros((len(agents), N_MOVES, N_MOVES))
    for i, p in enumerate(true_fault):
        oracle[i, np.arange(N_MOVES), np.arange(N_MOVES)] += 1 - p
        oracle[i, np.arange(N_MOVES), MIRROR] += p
    table = np.tile(np.arange(N_MOVES), (len(agents), 1))  # before any data: command what is wanted
    if cfg.controller == "oracle":
        table = command_table(oracle)
    commands: list[np.ndarray] = []
    moves: list[np.ndarray] = []
    rows: list[dict] = []
    alpha = prior_alpha = None  # the current posterior's and the prior's Dirichlet concentrations
    start = 0
    if cfg.checkpoint and Path(cfg.checkpoint).exists():
        start, table, alpha, prior_alpha = _resume(cfg, rng, commands, moves, rows)
    episodes = range(start, cfg.episodes)
    if cfg.progress:
        from tqdm.auto import tqdm

        episodes = tqdm(episodes, desc=f"control[{cfg.controller}]", initial=start, total=cfg.episodes)
    for ep in episodes:
        obs_d, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
        total, hits, steps, readable = np.zeros(len(agents)), 0, 0, 0
        first = len(commands)
        while env.agents:
            obs = stack_obs(obs_d, agents)
            wanted = desired_moves(policy, obs, len(agents))
            command = table[np.arange(len(agents)), wanted]  # Step 8
            obs_d, rew, hit, seen = team_step(env, agents, obs, command, wanted)  # Step 6
            total, hits, steps = total + rew, hits + hit, steps + len(agents)
            if seen is not None:
                readable += int((seen >= 0).all())
                if (seen >= 0).all():  # a collision hides a move: such steps are left out of Step 7
                    commands.append(command)
                    moves.append(seen)
        row = {"episode": ep, "return": float(total.mean()), "on_target": hits / max(steps, 1),
               "readable": readable / cfg.max_cycles}
        if learns and len(commands) > first:  # Step 7: this episode's rows update the posterior
            data = _transitions(commands[first:], moves[first:], agents)
            posterior = CPTPosterior(network, states=states, prior=cfg.prior if alpha is None else alpha).fit(
                data, method="conjugate", show_progress=False)
            prior_alpha = posterior.alpha_ if prior_alpha is None else prior_alpha
            alpha = posterior.alpha_post_
            if cfg.controller == "posterior":
                cpts = _cpt_stack(posterior.posterior_mean(), agents)
            else:
                draw = posterior.posterior_samples(1, seed=cfg.seed * 100_003 + ep)
                cpts = np.stack([draw[f"M_{a}"][0].numpy() for a in agents])
            table = command_table(cpts)
            counts = {v: alpha[v] - prior_alpha[v] for v in alpha}
            est = fault_estimates(posterior, agents, cfg.level, cfg.interval_draws, seed=ep, counts=counts)
            for r in est.itertuples():
                row |= {f"fault_mean_{r.agent}": r.mean, f"fault_lower_{r.agent}": r.lower,
                        f"fault_upper_{r.agent}": r.upper}
        elif learns and rows:  # nothing readable this episode: the posterior stands
            row |= {k: v for k, v in rows[-1].items() if k.startswith("fault_")}
        else:
            row |= {f"fault_{k}_{a}": np.nan for a in agents for k in ("mean", "lower", "upper")}
        rows.append(row)
        if cfg.checkpoint and ((ep + 1) % cfg.checkpoint_every == 0 or ep + 1 == cfg.episodes):
            _save(cfg, ep + 1, rng, table, alpha, prior_alpha, commands, moves, rows)
    env.close()
    frame = pd.DataFrame(rows)
    frame.attrs["config"] = asdict(cfg)
    transitions = _transitions(commands, moves, agents)
    posterior = None
    if learns and len(transitions):  # the same posterior in one fit, with the original prior (for plots)
        posterior = CPTPosterior(network, states=states, prior=cfg.prior).fit(
            transitions, method="conjugate", show_progress=False)
    return ControlRun(frame=frame, transitions=transitions, posterior=posterior)
