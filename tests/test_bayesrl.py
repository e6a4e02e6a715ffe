"""Tabular Bayesian RL: envs, planning, the agents, the logged / resumable runner, the CLI and the bench."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from bnrl.bayesrl.agents import make_agent
from bnrl.bayesrl.ucrl2 import optimistic_transitions
from bnrl.envs.deepsea import DeepSeaEnv, solve_episode
from bnrl.envs.riverswim import RiverSwimEnv, riverswim_mdp
from bnrl.errors import ConfigError
from bnrl.experiments.bayesrl import run_bayesrl
from bnrl.mdp import TabularMDP, policy_value, value_iteration


# --- environments ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env", [RiverSwimEnv(), DeepSeaEnv(5)], ids=["riverswim", "deepsea"])
def test_envs_pass_gymnasium_check_env(env):
    check_env(env, skip_render_check=True)


def test_envs_are_registered_with_gymnasium():
    from bnrl.envs import DEEPSEA_ENV_ID, RIVERSWIM_ENV_ID

    assert gym.make(RIVERSWIM_ENV_ID).unwrapped.optimal_value == pytest.approx(RiverSwimEnv().optimal_value)
    assert gym.make(DEEPSEA_ENV_ID, size=7).observation_space.n == 49


def test_riverswim_is_the_issue_s_mdp_and_its_optimal_value_is_exact():
    mdp = riverswim_mdp()
    assert mdp.n_states == 6 and mdp.n_actions == 2 and mdp.horizon == 20 and mdp.initial_state == 0
    np.testing.assert_allclose(mdp.P[2, 1, [1, 2, 3]], [0.05, 0.6, 0.35])
    np.testing.assert_allclose(mdp.P[0, 1, [0, 1]], [0.4, 0.6])
    np.testing.assert_allclose(mdp.P[5, 1, [4, 5]], [0.4, 0.6])
    assert np.all(mdp.P[np.arange(6), 0, np.maximum(np.arange(6) - 1, 0)] == 1.0)
    assert mdp.R[0, 0] == 0.005 and mdp.R[5, 1] == 1.0 and mdp.R.sum() == pytest.approx(1.005)
    env = RiverSwimEnv()
    env.reset(seed=3)
    policy = mdp.optimal_policy()
    returns = []
    for _ in range(3000):
        s, _ = env.reset()
        total = 0.0
        for h in range(20):
            s, r, term, trunc, _ = env.step(int(policy[h, s]))
            total += r
        assert trunc and not term
        returns.append(total)
    assert np.mean(returns) == pytest.approx(env.optimal_value, abs=4 * np.std(returns) / np.sqrt(3000))


def test_deepsea_rewards_only_the_all_right_path_and_flags_bad_episodes():
    env = DeepSeaEnv(6, mapping_seed=1)
    assert env.optimal_value == pytest.approx(0.99)
    assert len(np.unique(env.right)) == 2  # the action mapping is randomised per cell
    env.reset(seed=0)
    total = 0.0
    for row in range(6):
        _, r, term, _, info = env.step(int(env.right[row, row]))
        total += r
    assert term and total == pytest.approx(0.99) and info["bad_episode"] is False
    env.reset()
    _, _, _, _, _ = env.step(1 - int(env.right[0, 0]))  # left on the diagonal: bad
    for _ in range(5):
        _, _, term, _, info = env.step(0)
    assert term and info["bad_episode"] is True
    assert solve_episode([1, 1, 0, 0, 0]) == 3  # 1, 1, 2/3 < 0.8: episode 3
    assert solve_episode([1, 1, 1]) is None


# --- planning ----------------------------------------------------------------------------------------------
def test_value_iteration_is_batched_and_matches_policy_evaluation():
    rng = np.random.default_rng(0)
    P = rng.dirichlet(np.ones(4), size=(3, 4, 2))
    R = rng.random((3, 4, 2))
    Q, V = value_iteration(P, R, 5)
    for k in range(3):
        Qk, Vk = value_iteration(P[k], R[k], 5)
        np.testing.assert_allclose(Q[k], Qk)
        np.testing.assert_allclose(policy_value(P[k], R[k], Qk.argmax(-1)), Vk)
    # no policy does better than the greedy one; a batch of policies is evaluated as each one alone
    pols = rng.integers(0, 2, size=(20, 5, 4))
    batch = policy_value(P[0], R[0], pols)
    assert batch.shape == (20, 6, 4) and np.all(batch[:, 0] <= V[0, 0] + 1e-12)
    for pol, v in zip(pols[:3], batch[:3], strict=True):
        states = np.arange(4)
        expect = np.zeros((6, 4))
        for h in range(4, -1, -1):
            expect[h] = R[0][states, pol[h]] + P[0][states, pol[h]] @ expect[h + 1]
        np.testing.assert_allclose(v, expect)


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True])
def test_horizon_must_be_positive(horizon):
    with pytest.raises(ConfigError, match="horizon"):
        value_iteration(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)), horizon)
    with pytest.raises(ConfigError, match="horizon"):
        TabularMDP(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)), horizon)


def test_ucrl2_inner_maximisation_solves_the_l1_ball_linear_program():
    from scipy.optimize import linprog

    rng = np.random.default_rng(1)
    for _ in range(20):
        S = 5
        p_hat = rng.dirichlet(np.ones(S))
        V = rng.random(S)
        radius = rng.uniform(0, 1.5)
        p = optimistic_transitions(p_hat[None, None].copy(), np.array([[radius]]), V)[0, 0]
        assert p.sum() == pytest.approx(1.0) and np.all(p >= -1e-12)
        assert np.abs(p - p_hat).sum() <= radius + 1e-9
        # LP over (p, t): max V.p s.t. sum p = 1, |p - p_hat| <= t, sum t <= radius
        c = np.concatenate([-V, np.zeros(S)])
        A_ub = np.block([[np.eye(S), -np.eye(S)], [-np.eye(S), -np.eye(S)], [np.zeros((1, S)), np.ones((1, S))]])
        b_ub = np.concatenate([p_hat, -p_hat, [radius]])
        A_eq = np.concatenate([np.ones(S), np.zeros(S)])[None]
        lp = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=[(0, 1)] * S + [(0, None)] * S)
        assert V @ p == pytest.approx(-lp.fun, abs=1e-7)


# --- agents ------------------------------------------------------------------------------------------------
def test_psrl_learns_riverswim_and_the_oracle_has_no_expected_regret():
    psrl = run_bayesrl("riverswim", "psrl", 200, seed=0)
    oracle = run_bayesrl("riverswim", "oracle", 200, seed=0)
    q = run_bayesrl("riverswim", "qlearning", 200, seed=0)
    assert oracle["expected_regret"].abs().max() < 1e-9
    late = np.diff(psrl["expected_regret"].to_numpy())[-50:]
    assert late.mean() < 0.1  # PSRL found the far reward
    assert psrl["regret"].iloc[-1] < q["regret"].iloc[-1] / 3
    assert q["expected_regret"].isna().all()
    assert list(psrl.columns[:3]) == ["episode", "return", "regret"]


def test_qlearning_applies_the_bellman_update():
    agent = make_agent("qlearning", RiverSwimEnv(), seed=0, step_size=0.5, gamma=0.9, epsilon=0.0)
    agent.Q[:] = [[1.0, 2.0]] * 6
    agent.observe(0, 3, 1, 1.0, 4, terminated=False)
    assert agent.Q[3, 1] == pytest.approx(2.0 + 0.5 * (1.0 + 0.9 * 2.0 - 2.0))
    agent.observe(0, 2, 0, 1.0, 1, terminated=True)
    assert agent.Q[2, 0] == pytest.approx(1.0 + 0.5 * (1.0 - 1.0))
    with pytest.raises(ConfigError, match="epsilon"):
        make_agent("qlearning", RiverSwimEnv(), epsilon=1.5)


@pytest.mark.parametrize("agent", ["psrl", "rlsvi", "ucrl2", "qlearning", "oracle"])
def test_every_agent_runs_on_deepsea_and_is_seeded(agent):
    a = run_bayesrl("deepsea", agent, 8, seed=2, size=4)
    b = run_bayesrl("deepsea", agent, 8, seed=2, size=4)
    assert a.equals(b)
    assert a["bad_episode"].dtype == bool and len(a) == 8


def test_psrl_solves_a_small_deepsea():
    log = run_bayesrl("deepsea", "psrl", 150, seed=0, size=8)
    assert solve_episode(log["bad_episode"]) is not None
    assert log["return"].iloc[-20:].mean() > 0.9


class _BoxEnv(RiverSwimEnv):
    def __init__(self):
        super().__init__()
        self.observation_space = gym.spaces.Box(0, 1, (2,))


def test_a_non_discrete_space_is_refused_naming_it():
    with pytest.raises(ConfigError, match="observation_space"):
        make_agent("psrl", _BoxEnv())
    with pytest.raises(ConfigError, match="unknown agent"):
        make_agent("dqn", RiverSwimEnv())
    with pytest.raises(ConfigError, match="no option"):
        make_agent("psrl", RiverSwimEnv(), epsilon=0.1)


@pytest.mark.parametrize("field,kwargs", [("agent", dict(agent="ucrl2")), ("env", dict(env="deepsea")),
                                          ("seed", dict(seed=1))])
def test_a_checkpoint_of_another_run_is_refused(tmp_path, field, kwargs):
    run_bayesrl("riverswim", "psrl", 5, seed=0, out=tmp_path)
    args = {"env": "riverswim", "agent": "psrl", "episodes": 10, "seed": 0, **kwargs}
    with pytest.raises(ConfigError, match=f"{field}="):
        run_bayesrl(out=tmp_path, **args)
    with pytest.raises(ConfigError, match="already holds 5 episodes"):
        run_bayesrl("riverswim", "psrl", 4, seed=0, out=tmp_path)
    (tmp_path / "checkpoint.pt").write_text("not a checkpoint")
    with pytest.raises(ConfigError, match="cannot be read.*move or delete it"):
        run_bayesrl("riverswim", "psrl", 10, seed=0, out=tmp_path)


# --- the hierarchical river prior (NUTS) -------------------------------------------------------------------
def test_move_counts_and_the_river_draws_are_valid_mdps():
    from bnrl.models.river_prior import RiverPriorConfig, move_counts, river_dynamics

    mdp = riverswim_mdp()
    counts = np.round(mdp.P * 40)
    moves = move_counts(counts)
    np.testing.assert_allclose(moves.sum(-1), counts.sum(-1))
    assert moves[2, 1].tolist() == [2.0, 24.0, 14.0]  # right in the interior: 0.05 / 0.6 / 0.35 of 40
    bad = np.zeros((6, 2, 6))
    bad[0, 0, 3] = 1
    with pytest.raises(ConfigError, match="at most one state"):
        move_counts(bad)
    dyn = river_dynamics(6, 2, RiverPriorConfig(num_samples=10, warmup_steps=10, first_fit=10_000))
    P, R = dyn.sample_mdp(np.random.default_rng(0))
    assert P.shape == (6, 2, 6) and R.shape == (6, 2)
    np.testing.assert_allclose(P.sum(-1), 1.0)
    assert np.all(P[2, :, [0, 4, 5]] == 0)  # a swim moves one state at most
    with pytest.raises(ConfigError, match="pool_scale"):
        RiverPriorConfig(pool_scale=0.0)


def test_the_closed_form_river_potential_is_pyros_potential_value_and_gradient():
    import math

    import torch
    from pyro.infer.mcmc.util import initialize_model
    from pyro.ops.integrator import potential_grad

    from bnrl.models.river_prior import move_counts, river_model, river_potential, split_diagnostics

    counts = np.round(riverswim_mdp().P * 40)
    counts[1:-1, 0] = np.round(riverswim_mdp().P[1:-1, 1] * 7)  # a "left" with all three moves seen
    args = (torch.as_tensor(move_counts(counts)[1:-1], dtype=torch.float64), math.log(10.0), 1.5)
    _, pyro_potential, _, _ = initialize_model(river_model, args, max_plate_nesting=2)
    fast = river_potential(*args)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):  # including far-out points (a near-degenerate phi, a huge or tiny kappa)
        z = {"phi": 4 * torch.randn(2, 2, dtype=torch.float64, generator=gen),
             "kappa": 4 * torch.randn(2, dtype=torch.float64, generator=gen)}
        grad_ref, value_ref = potential_grad(pyro_potential, z)
        grad, value = potential_grad(fast, z)
        assert float(value) == pytest.approx(float(value_ref), rel=1e-12, abs=1e-9)
        for site in ("phi", "kappa"):
            torch.testing.assert_close(grad[site], grad_ref[site], rtol=1e-9, atol=1e-9)
    # the diagnostics: ArviZ's split R-hat and bulk ESS; a chain that never moved is R-hat inf, ESS 0
    rng = np.random.default_rng(0)
    mixed = {"x": rng.standard_normal((200, 2))}
    r_hat, ess = split_diagnostics(mixed)
    assert r_hat < 1.05 and ess > 100
    drifting = {"x": np.cumsum(rng.standard_normal(200))}  # a random walk: not one distribution
    assert split_diagnostics(drifting)[0] > 1.1
    assert split_diagnostics({"x": np.ones((10, 2)), "y": rng.standard_normal(10)}) == (np.inf, 0.0)


def _play(agent, episodes: int, seed: int = 0) -> None:
    env = RiverSwimEnv()
    env.reset(seed=seed)
    for _ in range(episodes):
        s, _ = env.reset()
        agent.begin_episode()
        for h in range(20):
            a = agent.act(h, s)
            s2, r, *_ = env.step(a)
            agent.observe(h, s, a, r, s2, False)
            s = s2


def test_hierarchical_psrl_continues_its_nuts_chain_with_an_arviz_summary():
    import torch

    from bnrl.bayesrl.psrl import PSRL
    from bnrl.models.diagnostics import ConvergenceWarning
    from bnrl.models.river_prior import RiverPriorConfig, arviz_summary, river_dynamics

    torch.set_num_threads(1)
    config = dict(num_samples=30, warmup_steps=50, first_fit=20, refit_num_samples=8)
    dyn = river_dynamics(6, 2, RiverPriorConfig(**config), seed=0)
    with pytest.warns(ConvergenceWarning, match="PSRL's MCMC posterior, fit at 20 transitions") as caught:
        _play(PSRL(6, 2, 20, seed=0, dynamics=dyn), 4)  # 30 draws: far below 100 effective ones
    assert sum(issubclass(w.category, ConvergenceWarning) for w in caught) == 1  # once per posterior
    per = dyn.diagnostics(per_parameter=True)
    assert list(per.columns) == ["episode", "transitions", "parameter", "rhat", "ess_bulk", "ess_tail", "divergences",
                                 "draws"]
    assert set(per["transitions"]) == {20, 40} and (per["divergences"] >= 0).all()
    assert [f["transitions"] for f in dyn.fits_] == [20, 40]  # refits when the data doubled (60 < 80)
    # the refit continued the first chain: no new warm-up, the first fit's adapted mass matrix, its own draws
    assert dyn.last_mcmc_.warmup_steps == 0
    (imm,) = dyn.last_mcmc_.kernel.inverse_mass_matrix.values()
    assert not torch.allclose(imm, torch.ones_like(imm))
    assert dyn.last_mcmc_.num_samples == 2 + 8  # two burn-in draws dropped
    diag = dyn.diagnostics()
    assert diag["draws"].tolist() == [30, 8]
    assert np.all(np.isfinite(diag["max_r_hat"])) and (diag["min_ess_bulk"] > 0).all()
    summary = arviz_summary(dyn.last_mcmc_)
    assert {"r_hat", "ess_bulk", "mean"} <= set(summary.columns)
    assert any(i.startswith("kappa") for i in summary.index) and any(i.startswith("phi") for i in summary.index)
    # refit_every=1: the chain moves on every episode once the first fit is done
    every = river_dynamics(6, 2, RiverPriorConfig(**config, refit_every=1), seed=0)
    _play(PSRL(6, 2, 20, seed=0, dynamics=every), 4)
    assert [f["transitions"] for f in every.fits_] == [20, 40, 60]
    with pytest.raises(ConfigError, match="refit_every"):
        RiverPriorConfig(refit_every=0)
    # refit_warmup: a refit on doubled data re-adapts the mass matrix from the kept one
    adapted = river_dynamics(6, 2, RiverPriorConfig(**config, refit_warmup=20), seed=0)
    _play(PSRL(6, 2, 20, seed=0, dynamics=adapted), 2)
    first_imm = adapted.chain_["inverse_mass_matrix"]  # the first fit's (at 20 transitions)
    _play(PSRL(6, 2, 20, seed=1, dynamics=adapted), 1)  # the refit at 40 transitions
    assert adapted.last_mcmc_.warmup_steps == 20
    (new_imm,) = adapted.chain_["inverse_mass_matrix"].values()
    (old_imm,) = first_imm.values()
    assert not torch.allclose(new_imm, old_imm)
    with pytest.raises(ConfigError, match="refit_warmup"):
        RiverPriorConfig(refit_warmup=-1)


def test_hierarchical_psrl_continues_its_chain_when_the_data_double():
    # resuming it to the same log: tests/test_resume.py
    opts = {"first_fit": 20, "num_samples": 10, "warmup_steps": 10, "refit_num_samples": 8}
    _, agent = run_bayesrl("riverswim", "psrl_hier", 5, seed=0, agent_options=opts, return_agent=True)
    assert [f["transitions"] for f in agent.dynamics.fits_] == [20, 40, 80]


# --- CLI and benchmark smoke tests -------------------------------------------------------------------------
def test_cli_resumes_to_the_same_log_and_reports_bad_input(tmp_path):
    import subprocess
    import sys

    import pandas as pd
    from typer.testing import CliRunner

    from bnrl.cli import app
    from bnrl.errors import BnrlError

    runner = CliRunner()

    def bnrl(*args):
        return runner.invoke(app, ["bayesrl", "--env", "deepsea", "--size", "4", "--agent", "psrl", "--seed", "3",
                                   "--no-progress", *args])

    assert bnrl("--episodes", "60", "--out", str(tmp_path / "a")).exit_code == 0
    assert bnrl("--episodes", "50", "--out", str(tmp_path / "b")).exit_code == 0
    again = bnrl("--episodes", "60", "--out", str(tmp_path / "b"))
    assert again.exit_code == 0 and "60 episodes" in again.output
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "a" / "log.csv"), pd.read_csv(tmp_path / "b" / "log.csv"))
    for args, match in ((["--agent", "ucrl2", "--episodes", "60", "--out", str(tmp_path / "b")], "agent="),
                        (["--env", "linear", "--agent", "rlsvi", "--out", str(tmp_path / "c")], "linear"),
                        (["--agent", "dqn", "--out", str(tmp_path / "c")], "agent")):
        result = bnrl(*args)
        assert isinstance(result.exception, BnrlError) and match in str(result.exception)
    assert "--episodes" in runner.invoke(app, ["bayesrl", "--help"]).output
    # the console entry point turns the error into one line and exit status 2
    run = subprocess.run([sys.executable, "-m", "bnrl.cli", "bayesrl", "--agent", "dqn", "--out", str(tmp_path / "d")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.startswith("error:") and run.stderr.count("\n") == 1


def test_snapshots_curves_and_plots():
    import matplotlib

    matplotlib.use("Agg")
    from bnrl.experiments.bayesrl import posterior_snapshots, regret_curves
    from bnrl.models.dynamics_plots import (
        plot_regret_curves,
        plot_rollout_returns,
        plot_transition_posteriors,
    )

    snaps = posterior_snapshots([3, 0], seed=1)
    assert sorted(snaps) == [0, 3]
    assert snaps[0].counts_.sum() == 0 and snaps[3].counts_.sum() == 60
    curves = regret_curves("riverswim", ["oracle", "psrl"], 5, [0, 1])
    assert len(curves) == 20 and set(curves["agent"]) == {"oracle", "psrl"}
    mdp = riverswim_mdp()
    returns = mdp.sample_returns(mdp.optimal_policy(), 4000, seed=0)
    assert returns.mean() == pytest.approx(mdp.optimal_value, abs=4 * returns.std() / np.sqrt(4000))
    assert plot_transition_posteriors(snaps).axes
    assert plot_regret_curves(curves).axes
    roll = snaps[3].rollouts(mdp.optimal_policy(), 50, 20, seed=0)
    assert plot_rollout_returns(roll, returns).axes
