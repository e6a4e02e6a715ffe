"""The spread, line and formation environments: PettingZoo API and seeding, observation layout, errors."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from bnrl.envs import (
    ENV_NAMES,
    global_observation,
    make_env,
    policy_inputs,
    random_policy_return,
    stack_obs,
)
from bnrl.errors import ConfigError


@pytest.mark.parametrize("n_agents", [3, 4])
@pytest.mark.parametrize("name", list(ENV_NAMES))
def test_parallel_api_and_seed(name, n_agents):
    env = make_env(name, n_agents)
    parallel_api_test(env, num_cycles=60)
    parallel_seed_test(lambda: make_env(name, n_agents), num_cycles=60)
    assert env.possible_agents == [f"agent_{i}" for i in range(n_agents)]
    assert env.action_space("agent_0").n == 5  # discrete, as in the original MADDPG


@pytest.mark.parametrize("name, obs_dim", [("spread", 18), ("line", 8), ("formation", 6)])
def test_obs_stacking_and_global_observation(name, obs_dim):
    env = make_env(name, 3, seed=0)
    obs, _ = env.reset(seed=1)
    agents = env.possible_agents
    stacked = stack_obs(obs, agents)
    assert stacked.shape == (3, obs_dim) and stacked.dtype == np.float32
    for i, a in enumerate(agents):
        np.testing.assert_array_equal(stacked[i], obs[a])
    g = global_observation(stacked)
    assert g.shape == (3, 3, obs_dim)
    for i in range(3):  # row i: self first, then the others in possible_agents order
        np.testing.assert_array_equal(g[i, 0], stacked[i])
        others = [j for j in range(3) if j != i]
        np.testing.assert_array_equal(g[i, 1:], stacked[others])
    assert policy_inputs(stacked, "local").shape == (3, obs_dim)
    np.testing.assert_array_equal(policy_inputs(stacked, "global")[2], g[2].reshape(-1))
    batch = np.stack([stacked, stacked + 1])
    assert global_observation(batch).shape == (2, 3, 3, obs_dim)


def test_make_env_seed_makes_first_episode_reproducible():
    a, b = make_env("line", 3, seed=5), make_env("line", 3, seed=5)
    np.testing.assert_array_equal(stack_obs(a.reset(seed=7)[0], a.possible_agents),
                                  stack_obs(b.reset(seed=7)[0], b.possible_agents))


def test_bad_environment_name_and_team_size():
    with pytest.raises(ConfigError, match="'spread', 'line', 'formation'"):
        make_env("tag")
    with pytest.raises(ConfigError, match=">= 2"):
        make_env("spread", 1)
    with pytest.raises(ConfigError):
        policy_inputs(np.zeros((3, 6)), "partial")


def test_random_policy_return_is_a_negative_reproducible_floor():
    r = random_policy_return("formation", episodes=3, seed=0)
    assert r < 0 and r == random_policy_return("formation", episodes=3, seed=0)
