"""Sec 3.4's uncertain environment (faulty actuators) and the control loop (Steps 1-8) that learns the fault."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from pettingzoo.test import parallel_api_test

from bnrl.control import (
    CONTROLLERS,
    ControlConfig,
    actuator_network,
    atma_policy,
    command_table,
    run_control,
)
from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import MIRROR, landmark_policy, make_faulty_env, observed_moves
from bnrl.errors import ConfigError


def _random_steps(fault_prob, episodes=4, seed=0):
    env = make_faulty_env("spread", 3, fault_prob, max_cycles=10)
    agents = env.possible_agents
    rng = np.random.default_rng(seed)
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed * 100 + ep)
        while env.agents:
            cmd = rng.integers(5, size=3)
            before = stack_obs(obs, agents)
            obs, _, _, _, info = env.step({a: int(cmd[i]) for i, a in enumerate(agents)})
            executed = np.array([info[a]["executed_action"] for a in agents])
            out.append((cmd, executed, before, stack_obs(obs, agents) if obs else None))
    return out


@pytest.mark.parametrize("name", ["spread", "line", "formation"])
def test_faulty_env_is_a_parallel_env(name):
    parallel_api_test(make_faulty_env(name, 3, fault_prob=0.4), num_cycles=30)


def test_fault_probability_zero_one_and_rate():
    assert all((c == e).all() for c, e, _, _ in _random_steps(0.0))
    assert all((MIRROR[c] == e).all() for c, e, _, _ in _random_steps(1.0))
    steps = _random_steps([0.0, 0.5, 1.0], episodes=20)
    cmd = np.array([c for c, _, _, _ in steps])
    ex = np.array([e for _, e, _, _ in steps])
    moving = cmd[:, 1] > 0
    rate = (ex[moving, 1] != cmd[moving, 1]).mean()
    assert abs(rate - 0.5) < 4 * np.sqrt(0.25 / moving.sum())
    assert (ex[cmd == 0] == 0).all()  # no-op stays no-op
    # same seeds, same faults
    again = _random_steps([0.0, 0.5, 1.0], episodes=20)
    assert all((e1 == e2).all() for (_, e1, _, _), (_, e2, _, _) in zip(steps, again, strict=True))


def test_observed_moves_read_the_velocity():
    steps = [s for s in _random_steps(0.5, episodes=10) if s[3] is not None]
    read = np.array([observed_moves(b, a) for _, _, b, a in steps])
    executed = np.array([e for _, e, _, _ in steps])
    readable = read >= 0
    assert readable.mean() > 0.9
    assert (read[readable] == executed[readable]).mean() > 0.99  # what it reads, it reads right
    with pytest.raises(ConfigError, match="shape"):
        observed_moves(np.zeros((3, 6)), np.zeros((2, 6)))


def test_faulty_env_rejects_a_move_that_does_not_exist():
    env = make_faulty_env("spread", 3, 0.5)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="not a move"):
        env.step({a: 7 for a in env.possible_agents})


@pytest.mark.parametrize("bad", [1.5, -0.1, [0.1, 0.2], "half", True, [0.1, "x", 0.2]])
def test_bad_fault_probabilities(bad):
    with pytest.raises(ConfigError, match="fault_prob"):
        make_faulty_env("spread", 3, bad)


def test_command_table_inverts_the_believed_fault():
    flat = np.full((2, 5, 5), 0.2)
    assert (command_table(flat) == np.arange(5)).all()  # ties: command what is wanted
    cpts = np.zeros((2, 5, 5))
    for i, p in enumerate((0.2, 0.8)):
        cpts[i, np.arange(5), np.arange(5)] += 1 - p
        cpts[i, np.arange(5), MIRROR] += p
    table = command_table(cpts)
    assert (table[0] == np.arange(5)).all() and (table[1] == MIRROR).all()
    assert list(actuator_network(["a", "b"]).edges) == [("A_a", "M_a"), ("A_b", "M_b")]


def test_the_loop_learns_the_fault_and_recovers_the_oracle():
    fast = dict(fault_prob=[0.1, 0.9], n_agents=2, episodes=40, seed=3)
    runs = {c: run_control(controller=c, **fast) for c in CONTROLLERS}
    last = {c: f.iloc[-20:] for c, f in runs.items()}
    # the uncorrected team misses its moves at the fault rate; the network's controllers find the oracle's
    assert last["none"]["on_target"].mean() < 0.6
    for c in ("posterior", "thompson"):
        assert last[c]["on_target"].mean() > 0.85
        assert last[c]["return"].mean() > last["none"]["return"].mean() + 5
        assert abs(last[c]["return"].mean() - last["oracle"]["return"].mean()) < 2
    post = runs["posterior"]
    for agent, p in (("agent_0", 0.1), ("agent_1", 0.9)):
        end = post.iloc[-1]
        assert end[f"fault_lower_{agent}"] <= end[f"fault_mean_{agent}"] <= end[f"fault_upper_{agent}"]
        assert abs(end[f"fault_mean_{agent}"] - p) < 0.05
        width = post[f"fault_upper_{agent}"] - post[f"fault_lower_{agent}"]
        assert width.iloc[-1] < width.iloc[0]  # the posterior narrows as data come in
    assert runs["none"].filter(like="fault_mean").isna().all().all()  # the peers learn nothing
    assert (post["readable"] > 0.5).all()
    pd.testing.assert_frame_equal(post, run_control(controller="posterior", **fast))  # same seed, same result
    pd.testing.assert_frame_equal(runs["thompson"], run_control(controller="thompson", **fast))


def test_the_loop_runs_a_trained_atma_policy(tmp_path):
    from bnrl.marl.atma import ATMAConfig, train

    train(ATMAConfig(env="spread", n_agents=3, episodes=3, max_cycles=5, batch_size=8, hidden=8, embed=8,
                     buffer_size=200, update_every=2, learning_starts=8, checkpoint_every=0,
                     out=str(tmp_path / "atma"), progress=False))
    policy = atma_policy(tmp_path / "atma")
    frame = run_control(ControlConfig(episodes=3, max_cycles=5), policy=policy)
    assert len(frame) == 3 and frame["return"].notna().all()
    assert frame.attrs["config"]["controller"] == "thompson"
    with pytest.raises(ConfigError, match="trained on 'spread'"):
        run_control(episodes=1, env="line", policy=policy)
    with pytest.raises(ConfigError, match="team size"):
        run_control(episodes=1, n_agents=4, fault_prob=0.5, policy=policy)


def test_landmark_policy_moves_towards_its_landmark():
    obs = np.zeros((2, 18))
    obs[0, 4:6] = [-1.0, 0.2]  # agent 0's landmark 0 lies to the left
    obs[1, 6:8] = [0.1, 0.5]   # agent 1's landmark 1 lies above
    assert landmark_policy(obs).tolist() == [1, 4]


@pytest.mark.parametrize("bad, match", [
    ({"controller": "magic"}, "controller"), ({"episodes": 0}, "episodes"), ({"level": 1.5}, "level"),
    ({"env": "nope"}, "env='nope' is not supported"), ({"n_agents": 1}, "n_agents"), ({"seed": "0"}, "seed"),
    ({"fault_prob": 2.0}, "fault_prob"), ({"env": "line"}, "landmark_policy"),
])
def test_the_loop_rejects_bad_configs(bad, match):
    with pytest.raises(ConfigError, match=match):
        run_control(**{"episodes": 1, **bad})


def test_the_loop_rejects_unknown_options():
    with pytest.raises(ConfigError, match="episodess"):
        run_control(episodess=3)
    with pytest.raises(ConfigError, match="ControlConfig"):
        run_control(config={"episodes": 3})


def test_the_loop_rejects_bad_policies():
    with pytest.raises(ConfigError, match="callable"):
        run_control(episodes=1, policy="atma")
    with pytest.raises(ConfigError, match="moves in 0..4"):
        run_control(episodes=1, policy=lambda obs: np.full(3, 7))


def test_thompson_sampling_escapes_the_lock_out_of_certainty_equivalence():
    # at p = 0.3 a move the posterior-mean controller never commanded keeps its flat prior and loses to the
    # mirrored command for good; posterior sampling keeps trying it (module docstring, measured)
    fast = dict(fault_prob=0.3, episodes=60, seed=0)
    runs = {c: run_control(controller=c, **fast).iloc[-20:]["on_target"].mean() for c in CONTROLLERS}
    assert runs["thompson"] == pytest.approx(runs["oracle"], abs=0.05)
    assert runs["posterior"] < runs["oracle"] - 0.05


def test_control_benchmark_grid_measures_against_its_peers(tmp_path):
    from bnrl.experiments.control import control_cell, run_control_benchmark

    frame, summary = run_control_benchmark(tmp_path, ["landmark"], faults=["0.9"], seeds=[0], episodes=12,
                                           jobs=1, progress=False)
    assert len(frame) == 4 and (tmp_path / "summary.csv").exists()
    gap = summary.set_index("controller")["gap_closed"]
    assert gap["none"] == pytest.approx(0.0) and gap["oracle"] == pytest.approx(1.0)
    assert gap["posterior"] > 0.5
    regret = summary.set_index("controller")["regret_per_episode"]
    assert regret["oracle"] == pytest.approx(0.0) and regret["none"] > regret["thompson"] > 0
    learned = frame.set_index("controller")
    assert np.isnan(learned.loc["none", "fault_abs_error"]) and learned.loc["posterior", "fault_abs_error"] < 0.2
    again, _ = run_control_benchmark(tmp_path, ["landmark"], faults=["0.9"], seeds=[0], episodes=12, jobs=1,
                                     progress=False)  # finished cells are read back, not rerun
    pd.testing.assert_frame_equal(frame, again)
    with pytest.raises(ConfigError, match="fault setting"):
        control_cell({"policy": "landmark", "fault": "0.95", "controller": "none", "seed": 0})


def test_step7_sequential_updates_equal_one_fit_on_everything():
    from bnrl.control import run_control_result
    from bnrl.models.cpt import CPTPosterior

    run = run_control_result(fault_prob=[0.2, 0.7], n_agents=2, episodes=8, seed=1)
    batch = CPTPosterior(actuator_network(["agent_0", "agent_1"]), states={
        v: list(range(5)) for v in ["A_agent_0", "M_agent_0", "A_agent_1", "M_agent_1"]}, prior="k2").fit(
        run.transitions, method="conjugate", show_progress=False)
    for v, a in batch.alpha_post_.items():
        np.testing.assert_allclose(run.posterior.alpha_post_[v], a)
    # the last row's estimate is the final posterior's (draws seeded by the episode)
    from bnrl.control import fault_estimates

    est = fault_estimates(run.posterior, ["agent_0", "agent_1"], seed=7).set_index("agent")
    assert est.loc["agent_1", "mean"] == pytest.approx(run.frame.iloc[-1]["fault_mean_agent_1"], abs=0.02)


def test_a_loop_checkpoint_is_not_shortened(tmp_path):
    # resuming to the uninterrupted result: tests/test_resume.py
    ck = tmp_path / "loop.pt"
    settings = dict(fault_prob=[0.3, 0.8], n_agents=2, seed=4, controller="thompson")
    run_control(episodes=7, checkpoint=str(ck), checkpoint_every=3, **settings)
    with pytest.raises(ConfigError, match="already holds 7 episodes, more than episodes=5"):
        run_control(episodes=5, checkpoint=str(ck), **settings)
    with pytest.raises(ConfigError, match="checkpoint_every"):
        run_control(episodes=5, checkpoint_every=0)


@pytest.fixture(scope="module")
def loop_run():
    from bnrl.control import run_control_result

    return run_control_result(fault_prob=[0.1, 0.5, 0.9], episodes=60, seed=0)


@pytest.mark.parametrize("method, params", [("rlss_p", {"n_iterations": 100}), ("obs", {})])
def test_steps_2_to_4_learn_each_actuators_wiring(loop_run, method, params):
    from bnrl.control import learn_wiring, wiring_frame

    frame = wiring_frame(loop_run.transitions)
    assert frame.shape == (len(loop_run.transitions), 12) and set(np.unique(frame.to_numpy())) <= {-1.0, 0.0, 1.0}
    g = learn_wiring(loop_run.transitions, method=method, **params)
    w = nx_weights(g)
    # the healthy actuator drives its own axes forwards (1 - 2 * 0.1), the faulty one backwards (1 - 2 * 0.9)
    for axis in "xy":
        assert w[(f"cmd_{axis}_agent_0", f"move_{axis}_agent_0")] == pytest.approx(0.8, abs=0.1)
        assert w[(f"cmd_{axis}_agent_2", f"move_{axis}_agent_2")] == pytest.approx(-0.8, abs=0.1)
    # at p = 0.5 no command moves the agent on average; no agent's command moves another
    for u, v in g.edges:
        assert not (v.startswith("move_") and v.endswith("agent_1")), (u, v)
        if u.startswith("cmd_") and v.startswith("move_"):
            assert u.rsplit("_", 1)[1] == v.rsplit("_", 1)[1], (u, v)
    assert all(abs(x) >= 0.3 for x in w.values())
    assert not any(v.startswith("cmd_") and u.startswith("move_") for u, v in g.edges)


def nx_weights(g):
    return {(u, v): d["weight"] for u, v, d in g.edges(data=True)}


def test_learn_wiring_bad_input(loop_run):
    from bnrl.control import learn_wiring

    with pytest.raises(ConfigError, match="DataFrame"):
        learn_wiring(loop_run.transitions.to_numpy())
    with pytest.raises(ConfigError, match="missing"):
        learn_wiring(loop_run.transitions.drop(columns=["M_agent_1"]))
    with pytest.raises(ConfigError, match="moves 0..4"):
        learn_wiring(loop_run.transitions.assign(A_agent_0=-1))
    with pytest.raises(ConfigError, match="min_weight"):
        learn_wiring(loop_run.transitions, min_weight=-1)
    still = loop_run.transitions.assign(A_agent_0=0)  # agent 0 never commands a move: its cmd columns are constant
    g = learn_wiring(still, method="obs")
    assert {"cmd_x_agent_0", "cmd_y_agent_0"} <= set(g.graph["constant"])
