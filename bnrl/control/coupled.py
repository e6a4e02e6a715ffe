"""The Sec 3.4 loop with Step 6's structure updates: learn the wiring online, decide jointly over it.

On a wired task (:mod:`bnrl.envs.wirings`: agent ``j``'s command may move agent ``i``) the network
``A_i -> M_i`` of :mod:`bnrl.control.loop` is wrong, and no per-agent correction can fix it. bnrl's
reading of the steps here, one episode at a time, top to bottom in :func:`run_coupled`:

* Step 1: the loop starts from the network ``A_i -> M_i`` (nothing known of the wiring).
* Steps 2-4, every ``relearn_every`` (K) episodes: the structure is re-learnt with RLSS_P on all readable
  transitions so far (:func:`learn_coupled_wiring`: :func:`~bnrl.control.wiring.learn_wiring`, unit
  accelerations, eq. 11's BIC). Commands are the loop's own interventions: within a step nothing causes
  them, so arcs *between* commands (their correlation is the policy's, which sees the shared observation,
  not the wiring's) are dropped and listed in ``graph.graph["policy_arcs"]``. With eq. 11 decomposable,
  dropping them changes no move's parents.
* Step 6: the decision network is rebuilt from the learnt graph (:func:`decision_graph`: ``A_j -> M_i``
  wherever a command axis of ``j`` drives a move axis of ``i``).
* Step 7: its CPTs are refitted after every episode on all readable transitions
  (:class:`~bnrl.models.cpt.CPTPosterior`, Dirichlet prior, conjugate update; refitted whole, because a
  new graph changes the families).
* Step 8: the decision is joint. For the team's desired joint move ``m`` the team commands
  ``argmax_a P(M = m | do(A = a))`` (:func:`joint_command`), a MAP query over the decision network: with
  the commands as roots given a uniform prior (they are decisions: ``do`` cuts nothing else),
  ``P(A = a | M = m)`` is proportional to ``P(M = m | do(A = a))``, and pgmpy's variable elimination gives
  it for every joint command at once. Thompson sampling, as in the loop: one posterior draw of the CPTs
  per episode. ``decision="eu"`` decides by expected utility instead (:func:`expected_utility_command`):
  ``argmax_a sum_i E[u(M_i, m_i) | do(A = a)]`` with :func:`move_utility` (progress along the wanted move),
  the interventional move distributions from one pgmpy query per agent (:func:`move_tables`). It differs
  from MAP where no joint command is likely to give the whole wanted joint move (a shared wiring).
* A wiring that changes within the run (``switch_at``, ``switch_to``: the env is rewired by intervention):
  with ``detect``, every episode's surprise under the current network (:func:`episode_surprise`, nats per
  readable step) is compared with its recent level; a jump of ``detect_margin`` means a new wiring, and the
  loop forgets the transitions before that episode and re-learns the structure at once (Step 6's
  "continuously updates the structure"), its K-episode schedule restarting there.

``controller`` picks the decision network: ``"learnt"`` (the above), ``"uncoupled"`` (the loop's
``A_i -> M_i``, never re-learnt: today's decision rule), ``"true_graph"`` (the true wiring's graph, CPTs
learnt: what structure learning can at best give), ``"oracle"`` (true graph, true CPTs) and ``"none"``
(command what the policy wants).

Each row of :func:`run_coupled` carries the structural Hamming distance of the current wiring graph to
the true one (:func:`~bnrl.envs.wirings.wiring_graph`, over ``learn_wiring``'s node names). Same config,
policy and seed, same result; a checkpointed run resumes to the same result.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_bool, check_choice, check_int, check_number, check_seed
from bnrl.control.common import (
    check_policy_fits,
    desired_moves,
    load_loop,
    loop_checkpoint,
    merged_config,
    team_policy,
    team_step,
)
from bnrl.control.wiring import learn_wiring
from bnrl.envs.mpe import check_env_name, stack_obs
from bnrl.envs.uncertain import MIRROR, MOVE_VECTORS, N_MOVES, check_fault_prob
from bnrl.envs.wirings import WIRINGS, Wiring, describe, make_wired_env, named_wiring, wiring_graph
from bnrl.errors import ConfigError
from bnrl.graphs import shd
from bnrl.structure.learn import METHODS

__all__ = ["COUPLED_CONTROLLERS", "DECISIONS", "CoupledConfig", "CoupledRun", "coupled_summary", "decision_graph",
           "decision_network", "episode_surprise", "expected_utility_command", "joint_command", "learn_coupled_wiring", "move_tables", "move_utility", "oracle_cpts", "run_coupled", "wiring_shd"]

#: ``CoupledConfig.controller`` values (module docstring).
COUPLED_CONTROLLERS = ("learnt", "uncoupled", "true_graph", "oracle", "none")
#: ``CoupledConfig.decision`` values: Step 8 as a MAP query or by expected utility.
DECISIONS = ("map", "eu")


@dataclass
class CoupledConfig:
    env: str = "spread"
    """the task: spread, line or formation"""
    n_agents: int = 3
    """number of agents"""
    wiring: str = "coupled"
    """the true wiring, a name in bnrl.envs.wirings.WIRINGS (fixed over the run)"""
    fault_prob: float | tuple[float, ...] = 0.1
    """each wired move is mirrored with this probability (> 0: a noiseless wiring has no BIC)"""
    episodes: int = 50
    """episodes of the loop"""
    max_cycles: int = 25
    """steps per episode"""
    controller: str = "learnt"
    """learnt | uncoupled | true_graph | oracle | none (module docstring)"""
    relearn_every: int = 5
    """K: episodes between structure re-learns (learnt only)"""
    switch_at: int | None = None
    """the episode (0-based) from which the true wiring is ``switch_to``: a wiring that changes within the run
    (WiredActuators' rewiring intervention); None = fixed"""
    switch_to: str = "mirrored"
    """the wiring from ``switch_at`` on, a name in bnrl.envs.wirings.WIRINGS"""
    detect: bool = False
    """watch the surprise of every episode's moves under the current decision network (episode_surprise); a
    rise of ``detect_margin`` nats per step over the mean of the last ``detect_window`` episodes since the
    last change is taken as a change of wiring: the transitions before that episode are forgotten and
    (learnt) the structure is re-learnt at once, the K-episode schedule restarting there"""
    detect_margin: float = 1.0
    """nats per readable step that the surprise must rise by to count as a change"""
    detect_window: int = 5
    """episodes whose mean surprise is the reference (at least 2 must be in since the last change)"""
    decision: str = "map"
    """Step 8's rule: map (the joint command most likely to give the wanted joint move, joint_command) or eu
    (the one of highest expected utility, expected_utility_command)"""
    method: str = "rlss_p"
    """the structure learner of Steps 2-4 (a bnrl.structure.learn method)"""
    n_iterations: int = 200
    """RL iterations of each re-learn (RL methods)"""
    min_weight: float = 0.3
    """learn_wiring's coefficient threshold (Sec 4.2's 0.3)"""
    prior: str = "k2"
    """CPTPosterior prior of every CPT column"""
    seed: int = 0
    """seed of the resets, the faults, the Thompson draws and the structure learner"""
    progress: bool = False
    """show a tqdm progress bar"""
    checkpoint: str | None = None
    """a file to save the loop's state to every ``checkpoint_every`` episodes and at the end (atomic); a run
    that finds one with the same settings resumes after its last saved episode"""
    checkpoint_every: int = 10
    """episodes between checkpoints"""


_RESUMABLE = ("episodes", "progress", "checkpoint", "checkpoint_every")
_KIND = "coupled-loop"
_SMOOTH = 1e-6  # the oracle's CPTs are smoothed so that no joint move has probability exactly 0


def _check(cfg: CoupledConfig) -> np.ndarray:
    check_env_name(cfg.env)
    for name, low in (("n_agents", 2), ("episodes", 1), ("max_cycles", 1), ("relearn_every", 1),
                      ("n_iterations", 1), ("checkpoint_every", 1), ("detect_window", 2)):
        check_int(name, getattr(cfg, name), minimum=low)
    check_choice("controller", cfg.controller, COUPLED_CONTROLLERS)
    check_choice("decision", cfg.decision, DECISIONS)
    for name in ("wiring", "switch_to"):
        check_choice(name, getattr(cfg, name), WIRINGS)
    check_int("switch_at", cfg.switch_at, minimum=1, optional=True, hint="the episode the wiring changes at")
    check_bool("detect", cfg.detect)
    check_number("detect_margin", cfg.detect_margin, above=0, hint="a margin in nats")
    check_seed("seed", cfg.seed)
    check_number("min_weight", cfg.min_weight, minimum=0)
    check_choice("method", cfg.method, METHODS, hint="a structure learner")
    return check_fault_prob(cfg.fault_prob, cfg.n_agents)


# ----------------------------------------------------------------------------------------------------------
# Steps 2-4 and 6: the learnt wiring and the decision network built from it
# ----------------------------------------------------------------------------------------------------------
def learn_coupled_wiring(transitions: pd.DataFrame, agents, method: str = "rlss_p", seed: int = 0,
                         min_weight: float = 0.3, **params) -> nx.DiGraph:
    """Steps 2-4: :func:`~bnrl.control.wiring.learn_wiring` with the arcs between commands dropped (module
    docstring), over all four nodes of every agent (a column that never varied keeps its node, no arcs)."""
    graph = learn_wiring(transitions, method=method, seed=seed, min_weight=min_weight, **params)
    policy_arcs = [(u, v) for u, v in graph.edges if u.startswith("cmd_") and v.startswith("cmd_")]
    graph.remove_edges_from(policy_arcs)
    graph.add_nodes_from(f"{k}_{ax}_{a}" for a in agents for k in ("cmd", "move") for ax in "xy")
    graph.graph["policy_arcs"] = policy_arcs
    return graph


def wiring_shd(graph: nx.DiGraph, truth: nx.DiGraph) -> int:
    """Structural Hamming distance of a wiring graph to the true one (:func:`bnrl.graphs.shd`)."""
    g = nx.DiGraph(graph)
    g.add_nodes_from(truth.nodes)
    extra = [v for v in g.nodes if v not in truth]
    if extra:
        raise ConfigError(f"the graph has nodes the true wiring lacks: {extra[:5]}; compare graphs of one team")
    return int(shd(g, truth))


def decision_graph(graph: nx.DiGraph, agents) -> nx.DiGraph:
    """Step 6: the decision network's DAG over ``A_<agent>, M_<agent>`` from a wiring graph.

    ``A_j -> M_i`` where some ``cmd_*_j -> move_*_i`` arc is; ``M_i -> M_k`` (``i != k``) where some
    ``move_*_i -> move_*_k`` arc is, unless such arcs close a cycle (then all move-to-move arcs are left out:
    the wiring has none). Arcs into commands are never kept: commands are decisions.
    """
    agents = list(agents)
    out = nx.DiGraph()
    out.add_nodes_from(f"{k}_{a}" for k in "AM" for a in agents)
    moves = nx.DiGraph()
    for u, v in graph.edges:
        (ku, _, au), (kv, _, av) = u.split("_", 2), v.split("_", 2)  # cmd_x_agent_0 -> cmd, x, agent_0
        if au not in agents or av not in agents:
            raise ConfigError(f"arc {u} -> {v} names an agent that is not in {agents}")
        if ku == "cmd" and kv == "move":
            out.add_edge(f"A_{au}", f"M_{av}")
        elif ku == "move" and kv == "move" and au != av:
            moves.add_edge(f"M_{au}", f"M_{av}")
    if nx.is_directed_acyclic_graph(nx.compose(out, moves)):
        out.add_edges_from(moves.edges)
    return out


def _true_decision_graph(wiring: Wiring, agents) -> nx.DiGraph:
    return decision_graph(wiring_graph(wiring, agents), agents)


def oracle_cpts(wiring: Wiring, fault_prob, agents) -> dict[str, np.ndarray]:
    """The true CPT ``P(M_i | A_{source(i)})`` of every move under ``wiring`` and the mirror fault, shaped
    ``(N_MOVES, N_MOVES)`` (one row per command), smoothed by 1e-6 and renormalised."""
    probs = check_fault_prob(fault_prob, wiring.n_agents)
    tables = wiring.tables()
    out = {}
    for i, a in enumerate(agents):
        cpt = np.zeros((N_MOVES, N_MOVES))
        cpt[np.arange(N_MOVES), tables[i]] += 1 - probs[i]
        cpt[np.arange(N_MOVES), MIRROR[tables[i]]] += probs[i]
        cpt += _SMOOTH
        out[f"M_{a}"] = cpt / cpt.sum(axis=1, keepdims=True)
    return out


def decision_network(graph: nx.DiGraph, cpts: dict[str, np.ndarray]):
    """The pgmpy decision network: commands uniform (decisions), moves with ``cpts`` (node -> (n_cols, card))."""
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork

    model = DiscreteBayesianNetwork()
    model.add_nodes_from(graph.nodes)
    model.add_edges_from(graph.edges)
    states = list(range(N_MOVES))
    for v in nx.topological_sort(graph):
        parents = list(graph.predecessors(v)) if v.startswith("M_") else []
        if v.startswith("A_"):
            values = np.full((N_MOVES, 1), 1.0 / N_MOVES)
        else:
            values = np.asarray(cpts[v], dtype=float).T
        model.add_cpds(TabularCPD(v, N_MOVES, values, evidence=parents or None,
                                  evidence_card=[N_MOVES] * len(parents) or None,
                                  state_names={u: states for u in [v, *parents]}))
    return model


def move_utility(executed, wanted) -> np.ndarray:
    """The team's utility of Step 8's expected-utility rule, per agent: ``u(m, w) = v(m) . v(w)``, the
    executed unit acceleration's component along the wanted one (:data:`~bnrl.envs.uncertain.MOVE_VECTORS`):
    the first-order progress toward where the agent wants to go (1 for the wanted move, 0 for a
    perpendicular move or a no-op, -1 for the opposite one). A wanted no-op is spoiled by any move:
    ``u(m, no-op) = -|v(m)|^2`` (0 for the no-op, -1 for a move). Broadcasts over its arguments."""
    v, w = MOVE_VECTORS[np.asarray(executed, dtype=int)], MOVE_VECTORS[np.asarray(wanted, dtype=int)]
    stop = (w == 0).all(axis=-1)
    return np.where(stop, -(v ** 2).sum(axis=-1), (v * w).sum(axis=-1))


def move_tables(model, agents) -> list[np.ndarray]:
    """``P(M_i = m | do(A = a))`` for every agent ``i``, each shaped ``(N_MOVES,) * n_agents + (N_MOVES,)``
    (joint command, then ``i``'s move), from one pgmpy variable-elimination query per agent.

    The commands are roots with a uniform CPD (decisions), so conditioning on them is ``do``:
    ``P(M_i, A) / P(A)`` with ``P(A) = N_MOVES ** -n``."""
    from pgmpy.inference import VariableElimination

    agents = list(agents)
    names = [f"A_{a}" for a in agents]
    infer = VariableElimination(model)
    out = []
    for a in agents:
        order = [*names, f"M_{a}"]
        factor = infer.query(order, joint=True, show_progress=False)
        values = np.transpose(factor.values, [factor.variables.index(v) for v in order])
        out.append(values / values.sum(axis=-1, keepdims=True))
    return out


def expected_utility_command(tables, wanted) -> np.ndarray:
    """Step 8 by expected utility: ``argmax_a sum_i E[u(M_i, wanted_i) | do(A = a)]`` (:func:`move_utility`,
    :func:`move_tables`). Unlike the MAP rule it gives partial credit: where no joint command is likely to
    make the whole wanted joint move (two agents wired to one command, or an uncertain CPT) it picks the one
    that brings the team's moves closest in expectation. Ties go to the joint command closest to ``wanted``."""
    wanted = np.asarray(wanted, dtype=int)
    n = len(tables)
    if wanted.shape != (n,) or not np.isin(wanted, np.arange(N_MOVES)).all():
        raise ConfigError(f"wanted must be {n} moves in 0..{N_MOVES - 1}, got {wanted!r}")
    score = sum(t @ move_utility(np.arange(N_MOVES), wanted[i]) for i, t in enumerate(tables))
    grids = np.meshgrid(*[np.arange(N_MOVES)] * n, indexing="ij")
    score = score + 1e-9 * sum((g == wanted[i]) for i, g in enumerate(grids))
    return np.array(np.unravel_index(int(score.argmax()), score.shape))


def joint_command(model, wanted, agents) -> np.ndarray:
    """Step 8: ``argmax_a P(M = wanted | do(A = a))`` over the joint commands, by a pgmpy query (module
    docstring). ``model``: a pgmpy network over ``A_<agent>, M_<agent>`` whose ``A_`` nodes are roots with
    uniform CPDs. Ties go to the joint command closest to ``wanted`` (most agents commanding their own move).
    """
    from pgmpy.inference import VariableElimination

    agents = list(agents)
    wanted = np.asarray(wanted, dtype=int)
    if wanted.shape != (len(agents),) or not np.isin(wanted, np.arange(N_MOVES)).all():
        raise ConfigError(f"wanted must be {len(agents)} moves in 0..{N_MOVES - 1}, got {wanted!r}")
    evidence = {f"M_{a}": int(wanted[i]) for i, a in enumerate(agents)}
    names = [f"A_{a}" for a in agents]
    factor = VariableElimination(model).query(names, evidence=evidence, joint=True, show_progress=False)
    values = np.transpose(factor.values, [factor.variables.index(n) for n in names])
    score = values / values.max()
    grids = np.meshgrid(*[np.arange(N_MOVES)] * len(agents), indexing="ij")
    score = score + 1e-9 * sum((g == wanted[i]) for i, g in enumerate(grids))
    return np.array(np.unravel_index(int(score.argmax()), score.shape))


def episode_surprise(posterior, commands, moves, agents) -> float:
    """Mean surprise ``-log P(M = m | do(A = a))`` (nats per readable step) of an episode's transitions under
    a fitted :class:`~bnrl.models.cpt.CPTPosterior` of the decision network (its posterior-mean CPTs; every
    variable is observed, so it is the sum of each move's log CPT entry). A wiring that changed makes moves
    the old network thought unlikely, and the surprise jumps."""
    s = posterior.structure_
    mean = posterior.posterior_mean()
    frame = _frame(commands, moves, agents)
    if frame.empty:
        raise ConfigError("episode_surprise needs at least one transition")
    codes = {c: frame[c].to_numpy() for c in frame}
    logp = sum(np.log(mean[v][s.column_index(v, codes), codes[v]]) for v in s.nodes if v.startswith("M_"))
    return float(-np.mean(logp))


# ----------------------------------------------------------------------------------------------------------
# the loop
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CoupledRun:
    """:func:`run_coupled`: ``frame`` (one row per episode), ``transitions`` (``A_<agent>, M_<agent>``),
    ``graphs`` (episode after which it was learnt -> the learnt wiring graph; the learnt controller only),
    ``truth`` (the true wiring graph) and ``decision`` (the last decision network's DAG)."""

    frame: pd.DataFrame
    transitions: pd.DataFrame
    graphs: dict[int, nx.DiGraph] = field(default_factory=dict)
    truth: nx.DiGraph | None = None
    decision: nx.DiGraph | None = None


def _frame(commands, moves, agents) -> pd.DataFrame:
    c = np.asarray(commands, dtype=int).reshape(-1, len(agents))
    m = np.asarray(moves, dtype=int).reshape(-1, len(agents))
    return pd.DataFrame({**{f"A_{a}": c[:, i] for i, a in enumerate(agents)},
                         **{f"M_{a}": m[:, i] for i, a in enumerate(agents)}})


def _graph_json(g: nx.DiGraph) -> str:
    return json.dumps({"edges": [[u, v, d.get("weight", 1.0)] for u, v, d in g.edges(data=True)]})


def _graph_from(text: str, nodes) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(nodes)
    for u, v, w in json.loads(text)["edges"]:
        g.add_edge(u, v, weight=w)
    return g


def _save(cfg, done, rng, commands, moves, rows, graphs, current) -> None:
    import torch

    n = cfg.n_agents
    loop_checkpoint(cfg, _KIND, _RESUMABLE, key="graphs").save({
        "episodes_done": done,
        "rng": json.dumps(rng.bit_generator.state),
        "commands": torch.as_tensor(np.asarray(commands, dtype=np.int64).reshape(-1, n)),
        "moves": torch.as_tensor(np.asarray(moves, dtype=np.int64).reshape(-1, n)),
        "rows": json.dumps(rows), "graphs": json.dumps({str(k): _graph_json(g) for k, g in graphs.items()}),
        "current": _graph_json(current)})


def _resume(cfg, rng, commands, moves, rows, graphs, nodes) -> tuple[int, nx.DiGraph]:
    state = load_loop(loop_checkpoint(cfg, _KIND, _RESUMABLE, key="graphs"), cfg.episodes)
    rng.bit_generator.state = json.loads(state["rng"])
    commands.extend(state["commands"].numpy())
    moves.extend(state["moves"].numpy())
    rows.extend(json.loads(state["rows"]))
    graphs.update({int(k): _graph_from(v, nodes) for k, v in json.loads(state["graphs"]).items()})
    return state["episodes_done"], _graph_from(state["current"], nodes)


def run_coupled(config: CoupledConfig | None = None, policy: Callable | None = None, **overrides) -> CoupledRun:
    """Run the loop with structure updates (module docstring) and return a :class:`CoupledRun`.

    ``policy`` maps stacked observations ``(n_agents, obs_dim)`` to desired moves (default
    :func:`~bnrl.envs.uncertain.landmark_policy`, spread only). ``frame`` columns: ``episode, return`` (mean
    per agent), ``on_target`` (share of agent-steps whose executed move was the desired one: ground truth, for
    evaluation), ``readable``, ``shd`` (the current wiring graph's SHD to the truth, after the episode's
    update; NaN for ``none``), ``arcs`` (arcs of the current decision network) and ``relearnt``.
    """
    from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro

    cfg = merged_config(CoupledConfig, config, overrides)
    _check(cfg)
    policy = team_policy(policy, cfg.env)

    wiring = named_wiring(cfg.wiring, cfg.n_agents)
    after = named_wiring(cfg.switch_to, cfg.n_agents) if cfg.switch_at is not None else wiring
    env = make_wired_env(cfg.env, cfg.n_agents, wiring, cfg.fault_prob, cfg.max_cycles)
    agents = list(env.possible_agents)
    check_policy_fits(policy, cfg, env)

    def wiring_at(ep: int) -> Wiring:
        return after if cfg.switch_at is not None and ep >= cfg.switch_at else wiring

    truth = wiring_graph(wiring, agents)
    nodes = list(truth.nodes)
    identity = wiring_graph(named_wiring("identity", cfg.n_agents), agents)  # Step 1's A_i -> M_i
    # the wiring graph each controller decides with
    current = {"learnt": identity, "uncoupled": identity, "true_graph": truth, "oracle": truth,
               "none": identity}[cfg.controller]
    rng = np.random.default_rng(cfg.seed)
    commands: list[np.ndarray] = []
    moves: list[np.ndarray] = []
    rows: list[dict] = []
    graphs: dict[int, nx.DiGraph] = {}
    start = 0
    if cfg.checkpoint and Path(cfg.checkpoint).exists():
        start, current = _resume(cfg, rng, commands, moves, rows, graphs, nodes)
    # the episode the data (and the K-episode schedule) start from: 0, or the last detected change
    since = max([0, *(r["episode"] for r in rows if r.get("detected"))])
    states = {f"{k}_{a}": list(range(N_MOVES)) for k in "AM" for a in agents}
    episodes = range(start, cfg.episodes)
    if cfg.progress:
        from tqdm.auto import tqdm

        episodes = tqdm(episodes, desc=f"coupled[{cfg.controller}]", initial=start, total=cfg.episodes)
    for ep in episodes:
        truth = wiring_graph(wiring_at(ep), agents)
        if cfg.controller in ("true_graph", "oracle"):  # they know the wiring, and when it changes
            current = truth
        dag = decision_graph(current, agents)
        model = posterior = None
        if cfg.controller == "oracle":
            model = decision_network(dag, oracle_cpts(wiring_at(ep), cfg.fault_prob, agents))
        elif cfg.controller != "none" and commands:  # Step 7 on all data so far, one Thompson draw (Step 8)
            posterior = CPTPosterior(dag, states=states, prior=cfg.prior).fit(
                _frame(commands, moves, agents), method="conjugate", show_progress=False)
            draw = posterior.posterior_samples(1, seed=cfg.seed * 100_003 + ep)
            model = decision_network(dag, {v: draw[v][0].numpy() for v in dag.nodes if v.startswith("M_")})
        tables = move_tables(model, agents) if model is not None and cfg.decision == "eu" else None
        decided: dict[tuple, np.ndarray] = {}  # wanted joint move -> joint command, this episode
        reset_options = {"wiring": wiring_at(ep)} if cfg.switch_at is not None else None  # do(wiring)
        obs_d, _ = env.reset(seed=int(rng.integers(2**31 - 1)), options=reset_options)
        total, hits, steps, readable = np.zeros(len(agents)), 0, 0, 0
        first = len(commands)  # this episode's transitions start here
        while env.agents:
            obs = stack_obs(obs_d, agents)
            wanted = desired_moves(policy, obs, len(agents))
            key = tuple(int(w) for w in wanted)
            if key not in decided:
                decided[key] = (wanted if model is None else joint_command(model, wanted, agents)
                                if tables is None else expected_utility_command(tables, wanted))
            command = decided[key]
            obs_d, rew, hit, seen = team_step(env, agents, obs, command, wanted)  # Step 6
            total, hits, steps = total + rew, hits + hit, steps + len(agents)
            if seen is not None and (seen >= 0).all():  # a collision hides a move: such steps are left out
                readable += 1
                commands.append(np.asarray(command, dtype=int))
                moves.append(seen)
        surprise = (episode_surprise(posterior, commands[first:], moves[first:], agents)
                    if posterior is not None and len(commands) > first else float("nan"))
        detected = False
        if cfg.detect and cfg.controller in ("learnt", "uncoupled", "true_graph") and np.isfinite(surprise):
            recent = [r["surprise"] for r in rows if r["episode"] >= since and np.isfinite(r.get("surprise", np.nan))]
            recent = recent[-cfg.detect_window:]
            if len(recent) >= 2 and surprise > np.mean(recent) + cfg.detect_margin:
                detected, since = True, ep  # a new wiring: forget what was seen under the old one
                del commands[:first], moves[:first]
        relearn = cfg.controller == "learnt" and len(commands) > 1 and (
            detected or (ep + 1 - since) % cfg.relearn_every == 0)
        if relearn:  # Steps 2-4 on all the loop's data (since the last detected change)
            params = {"n_iterations": cfg.n_iterations} if cfg.method.startswith("rlss") else {}
            try:
                current = learn_coupled_wiring(_frame(commands, moves, agents), agents, method=cfg.method,
                                               seed=cfg.seed * 1000 + ep, min_weight=cfg.min_weight, **params)
                graphs[ep] = current
            except ConfigError:  # too little variation yet: keep the current graph
                relearn = False
        rows.append({"episode": ep, "return": float(total.mean()), "on_target": hits / max(steps, 1),
                     "readable": readable / cfg.max_cycles,
                     "shd": float("nan") if cfg.controller == "none" else wiring_shd(current, truth),
                     "arcs": int(decision_graph(current, agents).number_of_edges()), "relearnt": bool(relearn),
                     "surprise": surprise, "detected": detected})
        if cfg.checkpoint and ((ep + 1) % cfg.checkpoint_every == 0 or ep + 1 == cfg.episodes):
            _save(cfg, ep + 1, rng, commands, moves, rows, graphs, current)
    env.close()
    frame = pd.DataFrame(rows)
    frame.attrs["config"] = asdict(cfg)
    return CoupledRun(frame=frame, transitions=_frame(commands, moves, agents), graphs=graphs, truth=truth,
                      decision=decision_graph(current, agents))


def coupled_summary(run: CoupledRun, tail: int = 50) -> list[str]:
    """Lines that say how a :func:`run_coupled` run went (for the CLI): the return and on-target rate of the
    last ``tail`` episodes, the true wiring, the decision network's arcs and when the learnt SHD reached 0."""
    cfg, f = run.frame.attrs["config"], run.frame
    last = f.tail(min(tail, len(f)))
    agents = [f"agent_{i}" for i in range(cfg["n_agents"])]
    lines = [f"{cfg['controller']} on {cfg['env']}, wiring {cfg['wiring']}, fault {cfg['fault_prob']}: mean return per "
             f"agent over the last {len(last)} episodes {last['return'].mean():.2f}; moves executed as wanted "
             f"{last['on_target'].mean():.1%}",
             "  true wiring: " + "; ".join(f"{a} {how}" for a, how in describe(
                 named_wiring(cfg["wiring"], cfg["n_agents"]), agents).items()),
             "  decision network: " + ", ".join(f"{u} -> {v}" for u, v in sorted(run.decision.edges))]
    if f["shd"].notna().any():
        zero = f.index[f["shd"] == 0]
        lines.append(f"  wiring SHD to the truth: {f['shd'].iloc[-1]:.0f} at the end; "
                     + (f"first 0 after episode {int(f.episode[zero[0]]) + 1}" if len(zero) else "never 0"))
    return lines
