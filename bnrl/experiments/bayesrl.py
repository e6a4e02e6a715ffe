"""Run one tabular Bayesian RL agent on RiverSwim or DeepSea, logged per episode, resumable.

:func:`run_bayesrl` plays ``episodes`` episodes of agent ``agent`` in env ``env`` and returns (and with
``out`` writes to ``out/log.csv``) one row per episode:

* ``episode`` (1-based), ``return`` (the undiscounted return of that episode),
* ``regret``: cumulative ``V*_0 - return`` against the env's exact optimal value (realised regret),
* ``expected_regret``: cumulative ``V*_0 - V^pi_0`` of the policy the agent committed to for the episode
  (exact; NaN for Q-learning, whose policy changes within an episode),
* ``bad_episode`` (DeepSea only: bsuite's flag, see :mod:`bnrl.envs.deepsea`).

With ``out`` the run saves its whole state (agent, env, RNGs, rows) to ``out/checkpoint.pt`` every
``checkpoint_every`` episodes, atomically, and a later call with the same arguments resumes from it and
gives the same log as an uninterrupted run. A checkpoint written for another env, agent, seed or options is
refused with a :class:`~bnrl.errors.ConfigError` naming the field that differs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from bnrl.bayesrl.agents import AGENTS, make_agent
from bnrl.checks import check_int, check_names, check_seed
from bnrl.errors import ConfigError
from bnrl.io import RunCheckpoint, atomic_write_frame, refuse_fewer
from bnrl.mdp import policy_value

__all__ = ["AGENTS", "ENVS", "make_tabular_env", "posterior_snapshots", "regret_curves", "run_bayesrl"]

ENVS: tuple[str, ...] = ("riverswim", "deepsea")
_FORMAT = "bnrl-bayesrl-checkpoint-1"  # the checkpoints written before bnrl.io.RunCheckpoint
_RESUMABLE = ("episodes", "checkpoint_every", "progress")


def make_tabular_env(name: str, size: int = 10, mapping_seed: int = 0):
    """``RiverSwimEnv()`` or ``DeepSeaEnv(size, mapping_seed)`` by name."""
    if name == "riverswim":
        from bnrl.envs.riverswim import RiverSwimEnv  # deferred: loads scipy

        return RiverSwimEnv()
    if name == "deepsea":
        from bnrl.envs.deepsea import DeepSeaEnv  # deferred: loads scipy

        return DeepSeaEnv(size, mapping_seed)
    raise ConfigError(f"unknown env {name!r}; choose one of {', '.join(ENVS)}")


def run_bayesrl(env: str, agent: str, episodes: int, seed: int = 0, out: str | Path | None = None,
                progress: bool = False, size: int = 10, checkpoint_every: int = 50,
                agent_options: dict | None = None, return_agent: bool = False):
    """Play ``episodes`` episodes of ``agent`` on ``env``; see the module docstring for the log's columns.

    Parameters
    ----------
    env : {"riverswim", "deepsea"}
    agent : {"psrl", "psrl_hier", "rlsvi", "ucrl2", "qlearning", "oracle"}
    episodes : int
        Episodes to play (a resumed run plays the ones its checkpoint lacks).
    seed : int
        Seeds the agent and the env (and DeepSea's action mapping). Same seed, same log.
    out : path, optional
        Run folder for ``log.csv`` and ``checkpoint.pt``.
    size : int
        DeepSea's N.
    agent_options : dict, optional
        Fields of the agent's config dataclass (e.g. ``{"epsilon": 0.05}`` for Q-learning).
    return_agent : bool
        Return ``(log, agent)`` instead of the log alone (e.g. for the NUTS fits' diagnostics).
    """
    episodes = check_int("episodes", episodes, minimum=1)
    seed = check_seed("seed", seed)
    checkpoint_every = check_int("checkpoint_every", checkpoint_every, minimum=1)
    check_names("agent", [agent], AGENTS)
    options = dict(agent_options or {})
    settings = {"env": env, "agent": agent, "seed": seed, "size": size if env == "deepsea" else None,
                "agent_options": json.dumps(options, sort_keys=True), "episodes": episodes,
                "checkpoint_every": checkpoint_every, "progress": progress}
    ckpt = _checkpoint(Path(out), settings) if out is not None else None
    if ckpt is not None and ckpt.exists():
        state = ckpt.load()
        env_obj, learner, rows = state["env"], state["agent"], state["rows"]
        refuse_fewer(ckpt.path, len(rows), episodes, fix="ask for at least as many or use another --out")
    else:
        env_obj = make_tabular_env(env, size=size, mapping_seed=seed)
        learner = make_agent(agent, env_obj, seed=seed, **options)
        env_obj.reset(seed=seed)
        rows = []
    mdp = env_obj.mdp()
    v_star = float(env_obj.optimal_value)
    done = len(rows)
    regret = rows[-1]["regret"] if rows else 0.0
    expected = rows[-1]["expected_regret"] if rows else 0.0
    pending: list[tuple[int, np.ndarray]] = []  # (row, policy) whose expected regret is still to be added
    s0 = mdp.initial_state

    def settle() -> None:
        # the committed policies' exact values, all pending episodes in one batched backward pass (eq. 2)
        nonlocal expected
        if pending:
            values = policy_value(mdp.P, mdp.R, np.stack([p for _, p in pending]))[:, 0, s0]
            for (i, _), v in zip(pending, values, strict=True):
                expected += v_star - float(v)
                rows[i]["expected_regret"] = expected
            pending.clear()

    bar = tqdm(total=episodes, initial=done, desc=f"{agent} on {env}", unit="ep", disable=not progress)
    try:
        for ep in range(done, episodes):
            s, _ = env_obj.reset()
            learner.begin_episode()
            policy = None if learner.policy is None else learner.policy.copy()
            total, info = 0.0, {}
            for h in range(env_obj.horizon):
                a = learner.act(h, s)
                s2, r, terminated, truncated, info = env_obj.step(a)
                learner.observe(h, s, a, r, s2, terminated)
                total += r
                s = s2
                if terminated or truncated:
                    break
            learner.end_episode()
            regret += v_star - total
            row = {"episode": ep + 1, "return": total, "regret": regret, "expected_regret": float("nan")}
            if policy is not None:
                pending.append((len(rows), policy))
            if env == "deepsea":
                row["bad_episode"] = bool(info.get("bad_episode", False))
            rows.append(row)
            bar.update()
            if ckpt is not None and ((ep + 1) % checkpoint_every == 0 or ep + 1 == episodes):
                settle()
                ckpt.save({"env": env_obj, "agent": learner, "rows": rows})
                atomic_write_frame(pd.DataFrame(rows), Path(out) / "log.csv", index=False)
        settle()
    finally:
        bar.close()
    frame = pd.DataFrame(rows)
    if out is not None:
        atomic_write_frame(frame, Path(out) / "log.csv", index=False)
        dynamics = getattr(learner, "dynamics", None)
        if hasattr(dynamics, "fits_"):  # an MCMC-backed posterior: every NUTS fit's convergence, per parameter
            atomic_write_frame(dynamics.diagnostics(per_parameter=True), Path(out) / "diagnostics.csv", index=False)
    return (frame, learner) if return_agent else frame


def _checkpoint(out: Path, settings: dict) -> RunCheckpoint:
    """``out/checkpoint.pt`` of the run ``settings`` name: resumed only into the same env, agent, seed, size and
    agent options. A checkpoint written before the common format (a ``meta`` beside the state) keeps resuming."""

    def legacy(raw: dict) -> dict | None:
        meta = raw.get("meta")
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            return None
        return {"kind": "bayesrl", "config": {k: v for k, v in meta.items() if k != "format"}, "data": None,
                "state": {k: v for k, v in raw.items() if k != "meta"}}

    return RunCheckpoint(out / "checkpoint.pt", "bayesrl", settings, resumable=_RESUMABLE, legacy=legacy,
                         weights_only=False, what="bayesrl checkpoint",
                         fix=f"pass the same settings, or use another --out (or delete {out}) to start afresh")


def regret_curves(env: str, agents, episodes: int, seeds, size: int = 10, agent_options: dict | None = None,
                  progress: bool = False) -> pd.DataFrame:
    """Long table of every (agent, seed) run's log: columns ``agent, seed`` plus the log's columns.

    ``agent_options`` maps an agent name to its config fields. Feeds
    :func:`bnrl.models.dynamics_plots.plot_regret_curves`.
    """
    frames = []
    for agent in agents:
        for seed in seeds:
            log = run_bayesrl(env, agent, episodes, seed, size=size, progress=progress,
                              agent_options=(agent_options or {}).get(agent))
            frames.append(log.assign(agent=agent, seed=seed))
    return pd.concat(frames, ignore_index=True)


def posterior_snapshots(episodes, seed: int = 0):
    """PSRL's independent posterior on RiverSwim after each count of episodes in ``episodes`` (sorted).

    Returns ``{episodes_seen: TabularPosterior}`` (deep copies), the data behind the prior-to-posterior
    small multiples of notebook 07.
    """
    import copy

    marks = sorted({check_int("episodes", e, minimum=0) for e in episodes})
    env_obj = make_tabular_env("riverswim")
    learner = make_agent("psrl", env_obj, seed=seed)
    env_obj.reset(seed=seed)
    out = {}
    for ep in range(marks[-1] + 1):
        if ep in marks:
            out[ep] = copy.deepcopy(learner.dynamics)
        if ep == marks[-1]:
            break
        s, _ = env_obj.reset()
        learner.begin_episode()
        for h in range(env_obj.horizon):
            a = learner.act(h, s)
            s2, r, terminated, truncated, _ = env_obj.step(a)
            learner.observe(h, s, a, r, s2, terminated)
            s = s2
    return out
