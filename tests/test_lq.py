"""The DC motor task, Thompson-sampling LQ, certainty equivalence and the oracle; the logged, resumable runner."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import scipy.linalg
import torch

import bnrl.bayesrl.lq as lq
from bnrl.bayesrl.lq import LQConfig, ce_gain, lqr_gain, run_lq, thompson_gain, usable_gain
from bnrl.envs import LINEAR_ENV_ID
from bnrl.envs.linear_control import DCMotorEnv, motor_gain, motor_matrices, motor_prior
from bnrl.errors import CheckpointError, ConfigError, DataError
from bnrl.experiments.bayesrl_linear import run_linear_logged
from bnrl.models.linear_dynamics import LinearGaussianDynamics


# --- the environment ----------------------------------------------------------------------------------
def test_env_passes_check_env_and_is_registered():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's advice on unbounded / un-normalised boxes
        check_env(DCMotorEnv())
        env = gym.make(LINEAR_ENV_ID, horizon=7)
    assert isinstance(env.unwrapped, DCMotorEnv) and env.unwrapped.horizon == 7


def test_env_true_parameters_and_prior():
    env = DCMotorEnv()
    assert np.isclose(motor_gain(env.A, env.B), 2.0) and np.isclose(env.A[1, 1], np.exp(-0.1 / 0.5))
    prior = motor_prior()
    nominal = prior["prior_mean"]
    assert np.isclose(motor_gain(nominal[:, :2], nominal[:, 2:]), 1.0)
    # the true rows lie within one prior sd (weight_sd = 0.5) of the nominal motor's
    assert np.all(np.abs(np.hstack([env.A, env.B]) - nominal) < 0.5)
    assert np.allclose(prior["prior_scale"] * np.sqrt(prior["prior_b"]), 0.5)


def test_env_common_random_numbers_and_the_cost():
    a, b = DCMotorEnv(horizon=5), DCMotorEnv(horizon=5)
    xa, _ = a.reset(seed=3)
    xb, _ = b.reset(seed=3)
    assert np.array_equal(xa, xb)
    total = 0.0
    for t in range(5):
        ua, ub = np.array([1.0]), np.array([-2.0 * t])
        ya, ra, term, trunc, info = a.step(ua)
        yb, *_ = b.step(ub)
        # the same disturbance whatever the action
        assert np.allclose(ya - a.A @ xa - a.B @ ua, yb - b.A @ xb - b.B @ ub)
        expected = xa @ a.Q @ xa + ua @ a.R @ ua + (ya @ a.P_star @ ya if t == 4 else 0.0)
        assert np.isclose(-ra, expected) and np.isclose(info["cost"], expected)
        assert not term and trunc == (t == 4)
        total += ra
        xa, xb = ya, yb
    _, r, *_, info = DCMotorEnv().step(np.array([100.0]))
    assert info["clipped"] and info["u"][0] == 12.0
    x, _ = DCMotorEnv().reset(seed=0, options={"state": [0.3, -0.1]})
    assert np.array_equal(x, [0.3, -0.1])


def test_oracle_mean_cost_is_the_exact_optimal_value():
    env = DCMotorEnv()
    K = lqr_gain(env.A, env.B, env.Q, env.R)[0]
    env.reset(seed=0)
    costs = [-lq.play_episode(env, K)[3] for _ in range(300)]
    assert abs(np.mean(costs) - env.optimal_value()) < 3 * np.std(costs) / np.sqrt(len(costs))


@pytest.mark.parametrize("kwargs, field", [({"horizon": 0}, "horizon"), ({"horizon": -3}, "horizon"),
                                           ({"noise_std": (0.1, 0.0)}, "noise_std"), ({"gain": 0.0}, "gain"),
                                           ({"time_constant": -1.0}, "time_constant"), ({"u_max": np.inf}, "u_max")])
def test_env_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        DCMotorEnv(**kwargs)


def test_env_bad_actions_and_states_are_data_errors():
    env = DCMotorEnv()
    env.reset(seed=0)
    with pytest.raises(DataError, match="action must be a finite voltage"):
        env.step(np.array([np.nan]))
    with pytest.raises(DataError, match="action must be one voltage"):
        env.step(np.array([1.0, 2.0]))
    with pytest.raises(DataError, match="options\\['state'\\]"):
        env.reset(options={"state": [np.inf, 0.0]})
    with pytest.raises(DataError, match="options\\['state'\\]"):
        env.reset(options={"state": [0.0]})


# --- the control step ---------------------------------------------------------------------------------
def test_lqr_gain_is_the_riccati_gain_and_refuses_unstabilisable_pairs():
    A, B = motor_matrices()
    Q, R = np.diag([1.0, 0.01]), np.array([[0.01]])
    K, P = lqr_gain(A, B, Q, R)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    assert np.allclose(P, P_ref) and np.allclose(K, np.linalg.solve(R + B.T @ P_ref @ B, B.T @ P_ref @ A))
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1
    # the unstable first mode is not reachable: no stabilising solution
    A_bad, B_bad = np.diag([1.5, 0.5]), np.array([[0.0], [1.0]])
    assert usable_gain(A_bad, B_bad, Q, R) is None
    with pytest.raises(DataError, match="not stabilisable"):
        lqr_gain(A_bad, B_bad, Q, R)
    with pytest.raises(DataError, match="B \\(3, 1\\)"):
        lqr_gain(A, np.ones((3, 1)), Q, R)
    with pytest.raises(DataError, match="A holds NaN"):
        lqr_gain(np.full((2, 2), np.nan), B, Q, R)


def test_oracle_run_plays_the_riccati_gain_with_zero_regret():
    env = DCMotorEnv()
    K = scipy.linalg.solve_discrete_are(env.A, env.B, env.Q, env.R)
    K = np.linalg.solve(env.R + env.B.T @ K @ env.B, env.B.T @ K @ env.A)
    frame = run_lq(agent="oracle", episodes=4, seed=1)
    assert np.allclose(frame[["K_theta", "K_omega"]].values, K) and (frame["regret"] == 0).all()
    assert list(frame["gain_source"]) == ["truth"] * 4 and list(frame["steps"]) == [50, 100, 150, 200]


def test_unusable_draws_fall_back_by_the_documented_rule(monkeypatch):
    model = LinearGaussianDynamics(2, 1, **motor_prior())
    Q, R, prev = np.diag([1.0, 0.01]), np.array([[0.01]]), np.array([[1.0, 2.0]])
    calls = []
    real = lq.usable_gain

    def only_the_mean(A, B, Q_, R_):  # every draw unusable; the posterior mean usable
        calls.append(1)
        return real(A, B, Q_, R_) if len(calls) > 3 else None

    monkeypatch.setattr(lq, "usable_gain", only_the_mean)
    K, tried, source = thompson_gain(model, Q, R, torch.Generator().manual_seed(0), prev, max_redraws=3)
    A_mean, B_mean = model.mean()
    assert (tried, source) == (3, "mean") and np.allclose(K, real(A_mean.numpy(), B_mean.numpy(), Q, R)[0])
    monkeypatch.setattr(lq, "usable_gain", lambda *a: None)
    K, tried, source = thompson_gain(model, Q, R, torch.Generator().manual_seed(0), prev, max_redraws=2)
    assert (tried, source) == (2, "previous") and np.array_equal(K, prev)
    assert ce_gain(model, Q, R, prev)[1] == "previous"


def test_thompson_sampling_learns_the_gain_and_its_regret_grows_sublinearly():
    frames = [run_lq(agent="psrl", episodes=40, seed=s, gain_draws=50) for s in range(3)]
    env = DCMotorEnv()
    K_star = lqr_gain(env.A, env.B, env.Q, env.R)[0].ravel()
    _, lo, hi = lq._gain_summary(LinearGaussianDynamics(2, 1, **motor_prior()), 200, seed=0)
    prior_width = hi - lo
    regret = np.mean([f["regret"].values for f in frames], axis=0)
    first, second = regret[20] - regret[0], regret[39] - regret[20]  # after the warm-up episode
    assert 0 < second < first
    for f in frames:
        assert f["gain_source"].iloc[0] == "warmup" and (f["gain_source"].iloc[1:] == "draw").all()
        err = np.hypot(f.K_theta - K_star[0], f.K_omega - K_star[1]) / np.linalg.norm(K_star)
        assert err[-10:].mean() < 0.1  # the draws' gains stay near K*
        last = f.iloc[-1]
        assert last.gain_lower < 2.0 < last.gain_upper and last.gain_upper - last.gain_lower < 0.5 * prior_width
    assert frames[0].equals(run_lq(agent="psrl", episodes=40, seed=0, gain_draws=50))


# --- the logged runner: resume, checkpoints, bad inputs ------------------------------------------------
def test_resume_gives_the_uninterrupted_log(tmp_path, monkeypatch):
    whole = run_linear_logged("psrl", 14, 2, tmp_path / "whole", False)
    assert list(whole.columns) == ["episode", "return", "regret"] and len(whole) == 14
    assert pd.read_csv(tmp_path / "whole" / "log.csv").shape == (14, 3)
    # stopped after 5 episodes, then asked for 14
    run_linear_logged("psrl", 5, 2, tmp_path / "split", False)
    again = run_linear_logged("psrl", 14, 2, tmp_path / "split", False)
    pd.testing.assert_frame_equal(again, whole)
    # killed mid-run at episode 13 (the last checkpoint is after episode 10), then resumed
    real = lq.play_episode
    count = {"n": 0}

    def dies(env, K, dither=None):
        count["n"] += 1
        if count["n"] > 2 * 12:  # two plays (agent, oracle) per episode
            raise KeyboardInterrupt
        return real(env, K, dither)

    monkeypatch.setattr(lq, "play_episode", dies)
    with pytest.raises(KeyboardInterrupt):
        run_linear_logged("psrl", 14, 2, tmp_path / "killed", False)
    monkeypatch.setattr(lq, "play_episode", real)
    pd.testing.assert_frame_equal(run_linear_logged("psrl", 14, 2, tmp_path / "killed", False), whole)


def test_checkpoints_from_another_run_are_refused(tmp_path):
    run_linear_logged("ce", 3, 0, tmp_path, False)
    with pytest.raises(ConfigError, match="agent='ce'"):
        run_linear_logged("psrl", 3, 0, tmp_path, False)
    with pytest.raises(ConfigError, match="seed=0"):
        run_linear_logged("ce", 3, 1, tmp_path, False)
    with pytest.raises(ConfigError, match="already holds 3 episodes"):
        run_linear_logged("ce", 2, 0, tmp_path, False)
    with pytest.raises(ConfigError, match="horizon"):
        run_lq(agent="ce", episodes=3, seed=0, horizon=20, checkpoint=str(tmp_path / "checkpoint.pt"))
    # a tabular run's checkpoint (pickled objects, another env) and a damaged file
    other = tmp_path / "other"
    other.mkdir()
    torch.save({"meta": {"format": "bnrl-bayesrl-checkpoint-1", "env": "riverswim"}, "agent": object.__new__(
        DCMotorEnv)}, other / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="linear task needs its own out folder"):
        run_linear_logged("psrl", 3, 0, other, False)
    torch.save({"meta": {"format": "bnrl-bayesrl-checkpoint-1", "env": "deepsea"}}, other / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="not a linear-task checkpoint \\(env='deepsea'\\)"):
        run_linear_logged("psrl", 3, 0, other, False)
    (other / "checkpoint.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="cannot be read"):
        run_linear_logged("psrl", 3, 0, other, False)
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "log.csv").write_text("episode,return,regret\n")
    with pytest.raises(ConfigError, match="no checkpoint.pt"):
        run_linear_logged("psrl", 3, 0, stray, False)


@pytest.mark.parametrize("kwargs, field", [
    ({"agent": "ucrl2"}, "psrl"), ({"episodes": 0}, "episodes"), ({"seed": -1}, "seed"),
    ({"progress": "yes"}, "progress"),
])
def test_runner_bad_arguments_name_the_field(tmp_path, kwargs, field):
    args = {"agent": "psrl", "episodes": 2, "seed": 0, "out": tmp_path, "progress": False, **kwargs}
    with pytest.raises(ConfigError, match=field) as err:
        run_linear_logged(**args)
    if "agent" in kwargs:
        assert all(name in str(err.value) for name in ("'psrl'", "'ce'", "'oracle'"))


@pytest.mark.parametrize("kwargs, field", [
    ({"horizon": 0}, "horizon"), ({"prior_weight_sd": 0.0}, "prior_weight_sd"),
    ({"prior_weight_sd": -1.0}, "prior_weight_sd"), ({"max_redraws": 0}, "max_redraws"),
    ({"warmup_sd": -0.1}, "warmup_sd"), ({"agent": "qlearning"}, "agent"),
])
def test_config_bad_values_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        run_lq(LQConfig(**kwargs))
    with pytest.raises(ConfigError, match=field):
        run_lq(**kwargs)


def test_run_lq_refuses_unknown_options_and_non_configs():
    with pytest.raises(ConfigError, match="unknown option\\(s\\) \\['horizn'\\]"):
        run_lq(horizn=5)
    with pytest.raises(ConfigError, match="must be an LQConfig"):
        run_lq({"agent": "psrl"})


def test_bench_quick_runs_in_a_subprocess(tmp_path, root):
    proc = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_lq.py"), "--quick", "--work",
                           str(tmp_path / "w"), "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = pd.read_csv(tmp_path / "lq_quick.csv")
    assert set(table["agent"]) == {"psrl", "ce", "oracle", "psrl_no_warmup"}
    assert (table.set_index("agent").loc["oracle", "regret_T"] == 0) and (table["regret_T"] >= 0).all()
    curves = pd.read_csv(tmp_path / "lq_quick_curves.csv")
    assert len(curves) == 4 * 8 and {"regret_mean", "regret_se", "gain_error_mean"} <= set(curves.columns)


def test_controllers_under_posterior_draws_play_the_true_motor():
    from bnrl.bayesrl.lq import closed_loops_under_draws, nominal_gain, run_lq_result, true_closed_loop

    run = run_lq_result(agent="psrl", episodes=6, seed=0, gain_draws=20)
    assert run.dynamics.n_transitions_ == 6 * 50 and len(run.frame) == 6
    env = DCMotorEnv()
    K_star = lqr_gain(env.A, env.B, env.Q, env.R)[0]
    path, ret = true_closed_loop(K_star, (0.5, 0.0), horizon=50, seed=1)
    assert path.shape == (51, 2) and np.array_equal(path[0], [0.5, 0.0]) and abs(path[-1, 0]) < 0.1
    gains, paths, returns = closed_loops_under_draws(run.dynamics, n=5, x0=(0.5, 0.0), seed=1)
    assert gains.shape == (5, 1, 2) and paths.shape == (5, 51, 2) and returns.shape == (5,)
    assert np.all(np.abs(returns - ret) < 0.05 * abs(ret))  # same disturbances: near the oracle after 6 episodes
    prior = LinearGaussianDynamics(2, 1, **motor_prior())
    spread_prior = closed_loops_under_draws(prior, n=20, seed=1)[0][:, 0, 0].std()
    assert gains[:, 0, 0].std() < spread_prior
    assert nominal_gain().shape == (1, 2) and np.all(nominal_gain() > 0)


# --- the regret benchmark's pieces: expected regret, lazy updates, oversampling, the grid ----------------
def test_expected_episode_regret_is_zero_at_the_optimum_and_the_mean_of_the_realised_regret():
    from bnrl.bayesrl.lq import expected_episode_regret, play_episode

    env = DCMotorEnv()
    K_star = lqr_gain(env.A, env.B, env.Q, env.R)[0]
    assert abs(expected_episode_regret(K_star, env)) < 1e-9
    K = 0.7 * K_star  # a stabilising gain, softer than the optimum
    expected = expected_episode_regret(K, env)
    assert expected > 0
    a, b = DCMotorEnv(), DCMotorEnv()  # common random numbers: same starts and disturbances
    a.reset(seed=5)
    b.reset(seed=5)
    diffs = []
    for _ in range(300):
        *_, ret, clipped = play_episode(a, K)
        *_, oracle_ret, _ = play_episode(b, K_star)
        assert clipped == 0  # the formula ignores the voltage limit, which these starts never reach
        diffs.append(oracle_ret - ret)
    se = np.std(diffs, ddof=1) / np.sqrt(len(diffs))
    assert abs(np.mean(diffs) - expected) < 4 * se


def test_lazy_updates_draw_only_when_the_information_has_doubled_and_resume(tmp_path):
    lazy = run_lq(agent="psrl", episodes=40, seed=1, resample="det_doubling", gain_draws=10)
    eager = run_lq(agent="psrl", episodes=40, seed=1, gain_draws=10)
    n_draws = (lazy["gain_source"] == "draw").sum()
    assert 1 <= n_draws < 15 and (eager["gain_source"] == "draw").sum() == 39
    assert set(lazy["gain_source"]) <= {"warmup", "draw", "kept", "mean", "previous"}
    drawn = lazy.index[lazy["gain_source"] == "draw"]
    # between draws the log det of the information rose by less than log 2
    gaps = lazy["info_log_det"].to_numpy()[drawn[1:] - 1] - lazy["info_log_det"].to_numpy()[drawn[:-1] - 1]
    assert (gaps >= np.log(2.0) - 1e-9).all()
    kept = lazy[lazy["gain_source"] == "kept"]
    assert (kept[["K_theta", "K_omega"]].to_numpy() == lazy.loc[kept.index - 1, ["K_theta", "K_omega"]].to_numpy()).all()
    ckpt = str(tmp_path / "c.pt")
    run_lq(agent="psrl", episodes=17, seed=1, resample="det_doubling", gain_draws=10, checkpoint=ckpt,
           checkpoint_every=5)
    resumed = run_lq(agent="psrl", episodes=40, seed=1, resample="det_doubling", gain_draws=10, checkpoint=ckpt,
                     checkpoint_every=5)
    pd.testing.assert_frame_equal(resumed, lazy)


def test_oversampled_draws_and_bad_settings():
    base = run_lq(agent="psrl", episodes=12, seed=2, gain_draws=10)
    wide = run_lq(agent="psrl", episodes=12, seed=2, gain_draws=10, draw_inflation=3.0)
    k_star = lqr_gain(DCMotorEnv().A, DCMotorEnv().B, DCMotorEnv().Q, DCMotorEnv().R)[0].ravel()
    spread = [np.std(f["K_theta"].iloc[1:] - k_star[0]) for f in (base, wide)]
    assert spread[1] > spread[0]  # inflated draws spread the gains played
    with pytest.raises(ConfigError, match="draw_inflation"):
        run_lq(episodes=2, draw_inflation=0.0)
    with pytest.raises(ConfigError, match="resample"):
        run_lq(episodes=2, resample="sometimes")


def test_a_checkpoint_of_the_format_before_resumes(tmp_path):
    """A file of the earlier layout (``meta`` beside the state, the fields added since left out) resumes to the
    uninterrupted run; the same file with another seed is refused by name."""
    import json
    from dataclasses import asdict

    opts = dict(agent="psrl", seed=1, gain_draws=10, checkpoint_every=5)
    whole = run_lq(episodes=12, **opts)
    path = tmp_path / "checkpoint.pt"
    run_lq(episodes=5, checkpoint=str(path), **opts)
    state = torch.load(path, weights_only=True)["state"]
    fixed = {k: v for k, v in asdict(LQConfig(**opts)).items()
             if k not in ("episodes", "checkpoint", "checkpoint_every", "progress", "resample", "draw_inflation")}
    meta = {"format": "bnrl-lq-checkpoint-1", "env": "linear", "agent": "psrl", "seed": 1,
            "config": json.dumps(fixed, sort_keys=True), "env_params": json.dumps(DCMotorEnv().params(), sort_keys=True)}
    torch.save({"meta": meta, **state}, path)
    pd.testing.assert_frame_equal(run_lq(episodes=12, checkpoint=str(path), **opts), whole)
    torch.save({"meta": {**meta, "config": json.dumps({**fixed, "seed": 2}, sort_keys=True)}, **state}, path)
    with pytest.raises(ConfigError, match="seed=2 there, seed=1 here"):
        run_lq(episodes=12, checkpoint=str(path), **opts)


def test_linear_grid_writes_slopes_resumes_and_refuses_bad_input(tmp_path):
    from bnrl.experiments.bayesrl_linear import run_linear_grid

    table, curves = run_linear_grid(tmp_path, ["psrl", "ce", "oracle"], seeds=2, horizon=300, progress=False)
    read = pd.read_csv(tmp_path / "summary.csv")
    assert list(read["variant"]) == ["psrl", "ce", "oracle"] and read["seeds"].eq(2).all()
    assert {"slope", "slope_lo", "slope_hi", "expected_slope", "info_min_slope", "regret_T_over_ce"} <= set(read.columns)
    assert read.set_index("variant").loc["ce", "regret_T_over_ce"] == 1.0
    assert read.set_index("variant").loc["oracle", "regret_T"] == 0.0
    assert len(pd.read_csv(tmp_path / "curves.csv")) == 3 * 6
    stamp = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").rglob("*.json")}
    again, _ = run_linear_grid(tmp_path, ["psrl", "ce", "oracle"], seeds=2, horizon=300, progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").rglob("*.json")} == stamp  # nothing rerun
    pd.testing.assert_frame_equal(again, table)
    with pytest.raises(ConfigError, match="unknown variant"):
        run_linear_grid(tmp_path, ["psrl", "nope"])
    with pytest.raises(ConfigError, match="multiple of the 50-step episode"):
        run_linear_grid(tmp_path, ["psrl"], horizon=1010)


def test_bench_bayesrl_linear_command(tmp_path):
    from bnrl.cli import run_cli

    code, out, err = run_cli("bench", "bayesrl_linear", "--horizon", "200", "--seeds", "2", "--variants", "psrl,ce",
                             "--out", str(tmp_path))
    assert code == 0, err
    assert (tmp_path / "summary.csv").exists() and "wrote" in out
    code, _, err = run_cli("bench", "bayesrl_linear", "--variants", "psrl,bogus", "--out", str(tmp_path))
    assert code != 0 and "unknown variant" in err
