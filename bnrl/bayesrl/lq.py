"""Thompson-sampling LQ control, its certainty-equivalent peer and the LQR oracle, on the DC motor, CleanRL style.

The plant (:class:`bnrl.envs.linear_control.DCMotorEnv`) is ``x' = A x + B u + w`` with ``A``, ``B`` unknown
to the learners; they know the cost ``x'Qx + u'Ru`` and hold the conjugate posterior of
:class:`bnrl.models.linear_dynamics.LinearGaussianDynamics` from the motor's prior (:func:`motor_prior`). Each
episode of ``horizon`` steps, every agent fixes one feedback gain ``K`` and plays ``u = -K x`` (clipped to
the motor's voltage limit, and the clipped voltage is what it learns from):

* ``psrl`` -- Thompson sampling (posterior sampling for LQ; Abeille & Lazaric 2018, Ouyang et al. 2017):
  draw ``(A, B)`` from the posterior, solve its Riccati equation (:func:`lqr_gain`), act with that gain.
* ``ce`` -- certainty equivalence: the LQR gain of the posterior *mean* ``(A, B)``; no deliberate exploration.
* ``oracle`` -- the LQR gain of the true ``(A, B)``; with the env's terminal cost ``x_H' P* x_H`` it is the
  exactly optimal policy of every episode, the reference for regret.

**Commissioning.** The learners' first ``warmup_episodes`` (default 1) play the nominal motor's gain plus a
white probing voltage (sd ``warmup_sd``). Closed-loop data alone, ``u = -K x``, leave the direction
``[K, -I]`` of ``(A, B)`` at its prior width; a draw from the broad prior can then flip the gain's sign and
hold the motor at its voltage limit for a whole episode, a cost no later learning repays. The probing episode
identifies all of ``(A, B)`` roughly, as commissioning a drive does (and as the LQ-learning analyses assume
with an initial stabilising controller). ``bench_lq`` measures Thompson sampling without it
(``psrl_no_warmup``). The oracle needs none.

**Draws that cannot be controlled.** A draw is *usable* when ``scipy.linalg.solve_discrete_are`` returns a
finite solution and the gain stabilises the drawn model (spectral radius of ``A - B K`` below 1): exactly
when the drawn pair is stabilisable (and detectable through ``Q > 0``). Thompson sampling redraws up to
``max_redraws`` times; if no draw is usable it takes the posterior mean's gain, and if that is not usable
either, the previous episode's gain (at the start: the prior mean's, the nominal motor's, which is checked
to be usable). Certainty equivalence falls back the same way. ``redraws`` and ``gain_source`` are logged.

**Regret** (column ``regret``): the cumulative ``oracle_return - return``, where the oracle plays a twin of
the env with the same seed, so both see the same starts and disturbances (common random numbers, see
:mod:`bnrl.envs.linear_control`). Because the oracle is exactly optimal, its expectation is the regret
against the exact optimal value ``V*`` (:meth:`DCMotorEnv.optimal_value`); ``regret_vs_value`` is that
other reading (``sum(-V* - return)``), which carries the disturbances' own sqrt(T) noise. Time ``t`` counts
plant steps (``steps``), so regret over ``T`` steps is the row with ``steps == T``.

:func:`run_lq` is the loop, top to bottom, with its settings in :class:`LQConfig`. With ``checkpoint`` set it
saves its whole state atomically every ``checkpoint_every`` episodes and at the end; calling it again with
the same settings resumes and returns what an uninterrupted run returns.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.linalg
import torch
from tqdm.auto import tqdm

from bnrl.checks import check_bool, check_choice, check_int, check_number
from bnrl.envs.linear_control import DCMotorEnv, motor_gain, motor_prior
from bnrl.errors import CheckpointError, ConfigError, DataError
from bnrl.io import RunCheckpoint, refuse_fewer
from bnrl.models.linear_dynamics import LinearGaussianDynamics

__all__ = ["AGENTS", "LQConfig", "LQRun", "ce_gain", "closed_loops_under_draws", "expected_episode_regret",
           "lqr_gain", "nominal_gain",
           "play_episode", "run_lq", "run_lq_result", "thompson_gain", "true_closed_loop", "usable_gain"]

#: The agents by name: Thompson sampling ("psrl"), certainty equivalence, and the oracle.
AGENTS: tuple[str, ...] = ("psrl", "ce", "oracle")
ENV_NAME = "linear"
#: The checkpoint layout before bnrl.io's common one (still read).
_FORMAT = "bnrl-lq-checkpoint-1"


@dataclass
class LQConfig:
    agent: str = "psrl"
    """``psrl`` (Thompson sampling), ``ce`` (certainty equivalence) or ``oracle`` (knows A and B)"""
    episodes: int = 200
    """episodes to play; ``episodes * horizon`` plant steps in all"""
    horizon: int = 50
    """plant steps per episode (one gain per episode)"""
    seed: int = 0
    """seeds the env's starts and disturbances and the agent's draws"""
    prior_weight_sd: float = 0.5
    """prior sd of every coefficient of [A | B] about the nominal motor (:func:`motor_prior`)"""
    warmup_episodes: int = 1
    """commissioning episodes (``psrl`` and ``ce``): the nominal motor's gain plus a white probing voltage"""
    warmup_sd: float = 0.5
    """sd of the probing voltage (V) in the warm-up episodes"""
    max_redraws: int = 20
    """Thompson draws tried per episode before falling back (see the module docstring)"""
    resample: str = "episode"
    """when Thompson sampling draws a new gain: ``episode`` (every episode) or ``det_doubling`` (lazy updates,
    Abeille & Lazaric 2018: only once the determinant of the design's precision has doubled since the last draw;
    the gain is kept in between)"""
    draw_inflation: float = 1.0
    """Thompson draws are ``mean + c (draw - mean)`` with this ``c``: 1 is the posterior; above 1 oversamples
    (the inflated draws of Abeille & Lazaric's frequentist analysis), which excites the closed loop more"""
    gain_draws: int = 200
    """posterior draws of the motor gain logged per episode (its mean and 90% interval); own RNG stream"""
    checkpoint: str | None = None
    """file to save the whole state to; an existing one is resumed"""
    checkpoint_every: int = 10
    """episodes between checkpoints"""
    progress: bool = False
    """show a tqdm bar over episodes"""


#: Fields that may differ between a run and its resumption.
_RESUMABLE = ("episodes", "checkpoint", "checkpoint_every", "progress")
RESAMPLE = ("episode", "det_doubling")


def _check(cfg: LQConfig) -> LQConfig:
    check_choice("agent", cfg.agent, AGENTS, hint="psrl is Thompson sampling")
    for name in ("episodes", "horizon", "max_redraws", "gain_draws", "checkpoint_every"):
        check_int(name, getattr(cfg, name), minimum=1)
    check_int("warmup_episodes", cfg.warmup_episodes, minimum=0)
    check_number("warmup_sd", cfg.warmup_sd, minimum=0)
    check_int("seed", cfg.seed, minimum=0)
    check_number("prior_weight_sd", cfg.prior_weight_sd, above=0, hint="it is a prior scale (an sd)")
    check_bool("progress", cfg.progress)
    check_choice("resample", cfg.resample, RESAMPLE, hint="det_doubling is the lazy update of Abeille & Lazaric")
    check_number("draw_inflation", cfg.draw_inflation, above=0, hint="1 draws from the posterior itself")
    return cfg


# --- the control step: the Riccati equation and the rules for draws that cannot be controlled ------------
def lqr_gain(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """The infinite-horizon discrete LQR: ``P`` solves the DARE ``P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA``
    (``scipy.linalg.solve_discrete_are``) and ``K = (R + B'PB)^-1 B'PA``, so that ``u = -K x``.

    Raises :class:`DataError` when ``(A, B)`` is not stabilisable (no usable solution, see
    :func:`usable_gain`) or the shapes do not match.
    """
    A, B, Q, R = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, Q, R))
    n, m = B.shape
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m):
        raise DataError(f"lqr_gain: A must be [n, n], B [n, m], Q [n, n], R [m, m]; got A {A.shape}, B {B.shape}, "
                        f"Q {Q.shape}, R {R.shape}")
    for name, mat in (("A", A), ("B", B), ("Q", Q), ("R", R)):
        if not np.all(np.isfinite(mat)):
            raise DataError(f"lqr_gain: {name} holds NaN or inf")
    found = usable_gain(A, B, Q, R)
    if found is None:
        raise DataError("lqr_gain: (A, B) is not stabilisable (the Riccati equation has no stabilising "
                        f"solution) for A={A.tolist()}, B={B.tolist()}")
    return found


def usable_gain(A, B, Q, R) -> tuple[np.ndarray, np.ndarray] | None:
    """``(K, P)`` if the DARE has a finite solution whose gain stabilises ``(A, B)``, else None."""
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(P)):
        return None
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    if not np.all(np.isfinite(K)) or np.max(np.abs(np.linalg.eigvals(A - B @ K))) >= 1.0:
        return None
    return K, P


def thompson_gain(model: LinearGaussianDynamics, Q, R, generator: torch.Generator, previous: np.ndarray,
                  max_redraws: int = 20, inflation: float = 1.0) -> tuple[np.ndarray, int, str]:
    """One Thompson-sampling gain: ``(K, draws tried, source)``, source ``"draw"``, ``"mean"`` or ``"previous"``
    (the module docstring's rule). ``inflation`` c draws ``mean + c (draw - mean)``."""
    mean_A, mean_B = (m.numpy() for m in model.mean())
    for tried in range(1, max_redraws + 1):
        d = model.posterior_samples(1, generator=generator)
        A, B = d["A"][0].numpy(), d["B"][0].numpy()
        if inflation != 1.0:
            A, B = mean_A + inflation * (A - mean_A), mean_B + inflation * (B - mean_B)
        found = usable_gain(A, B, Q, R)
        if found is not None:
            return found[0], tried, "draw"
    K, source = ce_gain(model, Q, R, previous)
    return K, max_redraws, source


def ce_gain(model: LinearGaussianDynamics, Q, R, previous: np.ndarray) -> tuple[np.ndarray, str]:
    """The certainty-equivalent gain (LQR of the posterior mean): ``(K, "mean")``, or ``(previous, "previous")``
    when the mean is not stabilisable."""
    A, B = model.mean()
    found = usable_gain(A.numpy(), B.numpy(), Q, R)
    return (found[0], "mean") if found is not None else (previous, "previous")


def nominal_gain(prior_weight_sd: float = 0.5) -> np.ndarray:
    """The LQR gain of the prior mean (the nominal motor): the warm-up controller and the first fallback."""
    A, B = LinearGaussianDynamics(2, 1, **motor_prior(prior_weight_sd)).mean()
    env = DCMotorEnv()
    return lqr_gain(A.numpy(), B.numpy(), env.Q, env.R)[0]


def closed_loops_under_draws(model: LinearGaussianDynamics, n: int = 8, x0=(0.5, 0.0), horizon: int = 50,
                             seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What Thompson sampling would do with each of ``n`` posterior draws: ``(gains [k, 1, 2], trajectories
    [k, horizon + 1, 2], returns [k])`` of the *true* plant from ``x0`` under each usable draw's LQR gain,
    every trajectory with the same disturbances (one env seed). Unusable draws are left out (``k <= n``)."""
    n = check_int("n", n, minimum=1)
    draws = model.posterior_samples(n, seed=seed)
    env = DCMotorEnv(horizon=horizon)
    gains, paths, returns = [], [], []
    for A, B in zip(draws["A"].numpy(), draws["B"].numpy(), strict=True):
        found = usable_gain(A, B, env.Q, env.R)
        if found is not None:
            path, total = true_closed_loop(found[0], x0, horizon, seed)
            gains.append(found[0])
            paths.append(path)
            returns.append(total)
    return np.array(gains), np.array(paths), np.array(returns)


def true_closed_loop(K, x0=(0.5, 0.0), horizon: int = 50, seed: int = 0) -> tuple[np.ndarray, float]:
    """The true motor from ``x0`` under ``u = -K x`` (clipped) for ``horizon`` steps with the disturbances of
    env seed ``seed``: ``(trajectory [horizon + 1, 2], return)``."""
    env = DCMotorEnv(horizon=horizon)
    env.reset(seed=seed)
    x, _ = env.reset(options={"state": np.asarray(x0, dtype=float)})
    K = np.atleast_2d(np.asarray(K, dtype=float))
    path, total = [x], 0.0
    for _ in range(horizon):
        x, r, *_ = env.step(np.clip(-K @ x, -env.u_max, env.u_max))
        path.append(x)
        total += r
    return np.array(path), total


def expected_episode_regret(K, env: DCMotorEnv) -> float:
    """The exact expected regret of one episode played with ``u = -K x`` against the oracle, on the linear
    closed loop (the voltage limit ignored): ``tr((P_0 - P*) S0) + sum_{t=1..H} tr((P_t - P*) W)``, where
    ``P_H = P*`` (the env's terminal cost) and ``P_t = Q + K'RK + (A - BK)' P_{t+1} (A - BK)``, ``S0`` and
    ``W`` the start and disturbance covariances. The oracle's ``P_t`` is ``P*`` at every t, so this is the
    regret's expectation over starts and disturbances given the gain: the realised regret without its noise.
    An unstable closed loop (spectral radius of ``A - BK`` at least 1) gives inf: there the voltage limit, which
    the formula ignores, decides the cost, and :func:`run_lq` counts that episode's realised regret instead."""
    K = np.atleast_2d(np.asarray(K, dtype=float))
    closed = env.A - env.B @ K
    if np.max(np.abs(np.linalg.eigvals(closed))) >= 1.0:
        return float("inf")
    stage = env.Q + K.T @ env.R @ K
    P, total = env.P_star, 0.0
    for _ in range(env.horizon):
        total += float(np.trace((P - env.P_star) @ env.W))
        P = stage + closed.T @ P @ closed
    return total + float(np.trace((P - env.P_star) @ env.S0))


def _log_det_information(model: LinearGaussianDynamics) -> tuple[float, float]:
    """``(log det, smallest eigenvalue)`` of the posterior precision of the first output's coefficients: the
    design's information, ``sum z z'`` plus the (tiny) prior precision, the same for both outputs up to that."""
    eig = np.linalg.eigvalsh(model.posterior_.precision[0].numpy())
    return float(np.log(eig).sum()), float(eig.min())


# --- one episode --------------------------------------------------------------------------------------
def play_episode(env: DCMotorEnv, K: np.ndarray, dither: np.ndarray | None = None):
    """Play ``u = -K x (+ dither[t])``, clipped, for one episode: ``(states, controls, next_states, return,
    clipped steps)``."""
    x, _ = env.reset()
    xs, us, ys, total, clipped = [], [], [], 0.0, 0
    for t in range(env.horizon):
        raw = -K @ x + (0.0 if dither is None else dither[t])
        u = np.clip(raw, -env.u_max, env.u_max)
        y, reward, terminated, truncated, info = env.step(u)
        xs.append(x)
        us.append(info["u"])
        ys.append(y)
        total += reward
        clipped += bool(np.any(u != raw))
        x = y
        if terminated or truncated:
            break
    return np.array(xs), np.array(us), np.array(ys), total, clipped


def _gain_summary(model: LinearGaussianDynamics, draws: int, seed: int) -> tuple[float, float, float]:
    """The motor gain's posterior mean and 90% interval from ``draws`` draws (a stream of its own)."""
    d = model.posterior_samples(draws, seed=seed)
    k = motor_gain(d["A"].numpy(), d["B"].numpy())
    lo, hi = np.quantile(k, [0.05, 0.95])
    return float(np.mean(k)), float(lo), float(hi)


# --- checkpoints --------------------------------------------------------------------------------------
def _settings(cfg: LQConfig, env: DCMotorEnv) -> dict:
    """The run's settings as its checkpoint records them: the config and the motor's parameters."""
    return {**asdict(cfg), "env_params": json.dumps(env.params(), sort_keys=True)}


def _checkpoint(path: Path, cfg: LQConfig, env: DCMotorEnv) -> RunCheckpoint:
    """The run's checkpoint (:class:`bnrl.io.RunCheckpoint`, kind ``"lq"``): resumed only into the same agent,
    seed, settings outside :data:`_RESUMABLE` and motor. A file of the format before (a ``meta`` of format
    ``bnrl-lq-checkpoint-1`` beside the state) keeps resuming; a tabular bayesrl run's file of that format is
    refused by name."""

    def legacy(raw: dict) -> dict | None:
        meta = raw.get("meta")
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            found = meta.get("env") if isinstance(meta, dict) else None
            raise CheckpointError(f"{path} is not a linear-task checkpoint (env={found!r}); remove it or use "
                                  "another out folder")
        config = {**json.loads(meta["config"]), "env_params": meta["env_params"]}
        return {"kind": "lq", "config": config, "data": None, "state": {k: v for k, v in raw.items() if k != "meta"}}

    return RunCheckpoint(path, "lq", _settings(cfg, env), resumable=_RESUMABLE, defaults=asdict(LQConfig()),
                         legacy=legacy, what="linear-task checkpoint",
                         fix=f"pass the same settings, or use another out folder (or delete {path}) to start afresh")


def _state(model, generator, env, oracle_env, previous, rows, drawn_at) -> dict:
    return {"posterior": model.state_dict(), "generator": generator.get_state(),
            "env_rng": json.dumps(env.np_random.bit_generator.state),
            "oracle_rng": json.dumps(oracle_env.np_random.bit_generator.state),
            "previous_gain": torch.as_tensor(previous), "rows": json.dumps(rows), "drawn_at": json.dumps(drawn_at)}


def _load(ckpt: RunCheckpoint) -> dict:
    try:
        return ckpt.load()
    except CheckpointError as err:
        raise CheckpointError(f"{err}. (A tabular bayesrl run's checkpoint cannot be read here either: the linear "
                              "task needs its own out folder)") from None


# --- the loop -----------------------------------------------------------------------------------------
@dataclass
class LQRun:
    """What :func:`run_lq_result` returns: the per-episode ``frame`` and the final ``dynamics`` posterior."""

    frame: pd.DataFrame
    dynamics: LinearGaussianDynamics


def run_lq(config: LQConfig | None = None, **overrides) -> pd.DataFrame:
    """Play ``config.episodes`` episodes; one row per episode.

    Columns: ``episode`` (1-based), ``steps`` (plant steps so far), ``return`` (= -cost), ``oracle_return``
    (the oracle on the same starts and disturbances), ``regret`` (cumulative ``oracle_return - return``),
    ``regret_vs_value`` (cumulative ``-V* - return``), ``expected_regret`` (cumulative
    :func:`expected_episode_regret` of each gain played: the regret without the disturbances' noise; the
    probing episodes, and those that hit the voltage limit or were unstable, add their realised regret), ``info_log_det`` and ``info_min`` (log determinant and smallest
    eigenvalue of the design's information after the episode: how well the closed loop has excited every
    direction of ``(A, B)``), ``clipped`` (steps at the voltage limit), ``redraws`` (Thompson draws tried),
    ``gain_source`` (``kept`` when lazy updates keep the last draw's gain), ``K_theta``, ``K_omega`` (the gain
    played) and ``gain_mean``, ``gain_lower``, ``gain_upper`` (the motor gain's posterior after the episode).
    """
    return run_lq_result(config, **overrides).frame


def run_lq_result(config: LQConfig | None = None, **overrides) -> LQRun:
    """:func:`run_lq`, also returning the agent's final posterior (the prior for the oracle, which learns nothing)."""
    if config is not None and not isinstance(config, LQConfig):
        raise ConfigError(f"config must be an LQConfig (or None), got {type(config).__name__}")
    unknown = sorted(set(overrides) - set(LQConfig.__dataclass_fields__))
    if unknown:
        raise ConfigError(f"unknown option(s) {unknown}; LQConfig's fields are {sorted(LQConfig.__dataclass_fields__)}")
    cfg = _check(LQConfig(**{**asdict(config or LQConfig()), **overrides}))
    env, oracle_env = DCMotorEnv(horizon=cfg.horizon), DCMotorEnv(horizon=cfg.horizon)
    Q, R, v_star = env.Q, env.R, env.optimal_value()
    K_star, _ = lqr_gain(env.A, env.B, Q, R)  # only the oracle (and the regret's twin) reads the true A, B
    model = LinearGaussianDynamics(2, 1, **motor_prior(cfg.prior_weight_sd))
    previous = nominal = nominal_gain(cfg.prior_weight_sd)
    generator = torch.Generator().manual_seed(cfg.seed)
    env.reset(seed=cfg.seed)
    oracle_env.reset(seed=cfg.seed)
    rows = []
    drawn_at = None  # log det of the information at the last Thompson draw (lazy updates)
    ckpt = _checkpoint(Path(cfg.checkpoint), cfg, env) if cfg.checkpoint else None
    if ckpt is not None and ckpt.exists():
        state = _load(ckpt)
        rows = json.loads(state["rows"])
        refuse_fewer(ckpt.path, len(rows), cfg.episodes, fix="ask for at least as many or use another out folder")
        model.load_state_dict(state["posterior"])
        generator.set_state(state["generator"])
        env.np_random.bit_generator.state = json.loads(state["env_rng"])
        oracle_env.np_random.bit_generator.state = json.loads(state["oracle_rng"])
        previous = state["previous_gain"].numpy()
        drawn_at = json.loads(state.get("drawn_at", "null"))
    regret = rows[-1]["regret"] if rows else 0.0
    expected = rows[-1].get("expected_regret", 0.0) if rows else 0.0
    regret_value = rows[-1]["regret_vs_value"] if rows else 0.0
    bar = tqdm(total=cfg.episodes, initial=len(rows), desc=f"{cfg.agent} on {ENV_NAME}", unit="ep",
               disable=not cfg.progress)
    try:
        for ep in range(len(rows), cfg.episodes):
            # 1. choose this episode's gain
            redraws, dither = 0, None
            if cfg.agent != "oracle" and ep < cfg.warmup_episodes:
                K, source = nominal, "warmup"
                dither = cfg.warmup_sd * torch.randn(cfg.horizon, 1, generator=generator, dtype=torch.float64).numpy()
            elif cfg.agent == "psrl" and (cfg.resample == "episode" or drawn_at is None
                                          or _log_det_information(model)[0] >= drawn_at + np.log(2.0)):
                K, redraws, source = thompson_gain(model, Q, R, generator, previous, cfg.max_redraws,
                                                   cfg.draw_inflation)
                drawn_at = _log_det_information(model)[0]
            elif cfg.agent == "psrl":
                K, source = previous, "kept"
            elif cfg.agent == "ce":
                K, source = ce_gain(model, Q, R, previous)
            else:
                K, source = K_star, "truth"
            # 2. play it, and the oracle on the twin env (same starts and disturbances)
            xs, us, ys, ret, clipped = play_episode(env, K, dither)
            *_, oracle_ret, _ = play_episode(oracle_env, K_star)
            # 3. the conjugate posterior update with the episode's transitions
            if cfg.agent != "oracle":
                model.update(xs, us, ys)
            previous = K
            regret += oracle_ret - ret
            regret_value += -v_star - ret
            exact = expected_episode_regret(K, env) if dither is None and not clipped else float("inf")
            expected += exact if np.isfinite(exact) else oracle_ret - ret  # probing, clipped or unstable: realised
            mean, lo, hi = _gain_summary(model, cfg.gain_draws, seed=cfg.seed * 1_000_003 + ep)
            log_det, info_min = _log_det_information(model)
            rows.append({"episode": ep + 1, "steps": (ep + 1) * cfg.horizon, "return": ret,
                         "oracle_return": oracle_ret, "regret": regret, "regret_vs_value": regret_value,
                         "expected_regret": expected, "info_log_det": log_det, "info_min": info_min,
                         "clipped": int(clipped), "redraws": redraws, "gain_source": source,
                         "K_theta": float(K[0, 0]), "K_omega": float(K[0, 1]), "gain_mean": mean,
                         "gain_lower": lo, "gain_upper": hi})
            bar.update()
            if ckpt is not None and ((ep + 1) % cfg.checkpoint_every == 0 or ep + 1 == cfg.episodes):
                ckpt.save(_state(model, generator, env, oracle_env, previous, rows, drawn_at))
    finally:
        bar.close()
    return LQRun(pd.DataFrame(rows), model)
