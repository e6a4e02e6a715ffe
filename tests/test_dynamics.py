"""Tabular MDP dynamics priors: conjugate posterior (checked against Pyro NUTS), draws, rollouts, bad inputs."""

import numpy as np
import pytest
import torch

from bnrl.errors import ConfigError, DataError
from bnrl.models.dirichlet import check_concentration, dirichlet_marginals, sample_dirichlet
from bnrl.models.dynamics import TabularPosterior, TabularPrior, reward_model, transition_model


def _data(seed=0, n=60):
    rng = np.random.default_rng(seed)
    P = np.array([[[0.7, 0.3], [0.2, 0.8]], [[0.5, 0.5], [0.9, 0.1]]])
    mu = np.array([[0.5, -1.0], [2.0, 0.0]])
    s = rng.integers(0, 2, n)
    a = rng.integers(0, 2, n)
    s2 = np.array([rng.choice(2, p=P[i, j]) for i, j in zip(s, a, strict=True)])
    r = mu[s, a] + 0.5 * rng.standard_normal(n)
    return s, a, r, s2


def test_conjugate_update_matches_hand_formulas_and_is_batched():
    s, a, r, s2 = _data()
    prior = TabularPrior(2, 2, transition_concentration=0.5, reward_mean=0.0, reward_kappa=2.0,
                         reward_shape=1.5, reward_rate=0.7)
    post = TabularPosterior(prior).update(s, a, r, s2)
    one_by_one = TabularPosterior(prior)
    for x in zip(s, a, r, s2, strict=True):
        one_by_one.update_one(*x)
    np.testing.assert_allclose(post.transition_concentration(), one_by_one.transition_concentration())
    for i in range(2):
        for j in range(2):
            m = (s == i) & (a == j)
            counts = np.bincount(s2[m], minlength=2)
            np.testing.assert_allclose(post.transition_concentration()[i, j], 0.5 + counts)
            n, rr = m.sum(), r[m]
            kappa_n = 2.0 + n
            mu_n = rr.sum() / kappa_n
            rate_n = 0.7 + 0.5 * ((rr - rr.mean()) ** 2).sum() + 2.0 * n * rr.mean() ** 2 / (2 * kappa_n)
            rp = post.reward_parameters()
            assert rp["kappa"][i, j] == pytest.approx(kappa_n)
            assert rp["mu0"][i, j] == pytest.approx(mu_n)
            assert rp["shape"][i, j] == pytest.approx(1.5 + n / 2)
            assert rp["rate"][i, j] == pytest.approx(rate_n)


@pytest.fixture
def one_thread():
    """NUTS on these tiny models is overhead-bound: one torch thread is faster on a shared machine."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _nuts(model, *args):
    from pyro.infer import MCMC, NUTS

    torch.manual_seed(0)
    mcmc = MCMC(NUTS(model, max_plate_nesting=2, jit_compile=True, ignore_jit_warnings=True), num_samples=300,
                warmup_steps=200, disable_progbar=True)
    mcmc.run(*args)
    return mcmc.get_samples()


def test_conjugate_posterior_agrees_with_pyro_nuts(one_thread):
    s, a, r, s2 = _data(n=40)
    prior = TabularPrior(2, 2)
    post = TabularPosterior(prior).update(s, a, r, s2)
    pt = prior.tensors()
    s_t, a_t = torch.as_tensor(s), torch.as_tensor(a)
    P_draws = _nuts(transition_model, pt["alpha"], s_t, a_t, torch.as_tensor(s2))["P"]
    R_draws = _nuts(reward_model, pt["mu0"], pt["kappa"], pt["shape"], pt["rate"], s_t, a_t,
                    torch.as_tensor(r, dtype=torch.float64))
    P_mean, R_mean = post.mean_mdp()
    np.testing.assert_allclose(P_draws.mean(0).numpy(), P_mean, atol=0.05)
    np.testing.assert_allclose(R_draws["mu"].mean(0).numpy(), R_mean, atol=0.1)
    rp = post.reward_parameters()
    np.testing.assert_allclose(R_draws["tau"].mean(0).numpy(), rp["shape"] / rp["rate"], rtol=0.25)
    # the full model's Predictive draws (conjugate parameters) have NUTS's spread
    exact = post.posterior_samples(4000, seed=1)
    np.testing.assert_allclose(exact["P"].mean(0).numpy(), P_mean, atol=0.02)
    np.testing.assert_allclose(exact["P"].std(0).numpy(), P_draws.std(0).numpy(), atol=0.03)


def test_fast_draws_match_the_posterior_moments_and_are_seeded():
    s, a, r, s2 = _data()
    post = TabularPosterior(TabularPrior(2, 2)).update(s, a, r, s2)
    P, R = post.sample_mdp(np.random.default_rng(0), (20000,))
    P_mean, R_mean = post.mean_mdp()
    np.testing.assert_allclose(P.mean(0), P_mean, atol=0.01)
    np.testing.assert_allclose(R.mean(0), R_mean, atol=0.03)
    np.testing.assert_allclose(P.sum(-1), 1.0)
    again = post.sample_mdp(np.random.default_rng(0), (20000,))
    np.testing.assert_array_equal(P, again[0])


def test_rollouts_follow_the_policy_and_the_drawn_support():
    post = TabularPosterior(TabularPrior(3, 2, transition_concentration=0.05))
    post.update([0] * 50, [1] * 50, [1.0] * 50, [2] * 50)
    policy = np.ones((4, 3), dtype=int)
    roll = post.rollouts(policy, n=30, horizon=4, seed=0)
    assert len(roll) == 30 * 4
    assert (roll["action"] == 1).all()
    first = roll[roll["t"] == 0]
    assert (first["next_state"] == 2).mean() > 0.9  # 50 observations of 0 -1-> 2
    assert first["reward"].mean() == pytest.approx(1.0, abs=0.3)
    with pytest.raises(ConfigError, match="horizon"):
        post.rollouts(policy, n=3, horizon=0)


def test_transition_intervals_narrow_with_data():
    post = TabularPosterior(TabularPrior(2, 1))
    before = post.transition_intervals()
    post.update([0] * 200, [0] * 200, [0.0] * 200, [1] * 200)
    after = post.transition_intervals()
    width = lambda f: (f["upper"] - f["lower"]).to_numpy()  # noqa: E731
    assert width(after)[:2].max() < 0.05 < width(before)[:2].min()
    np.testing.assert_allclose(after["prior_mean"], before["mean"])


def test_shared_dirichlet_helpers():
    draws = sample_dirichlet(np.array([2.0, 1.0, 1.0]), np.random.default_rng(0), (50000,))
    np.testing.assert_allclose(draws.mean(0), [0.5, 0.25, 0.25], atol=0.01)
    tiny = sample_dirichlet(np.full(3, 1e-300), np.random.default_rng(0), (10,))
    np.testing.assert_allclose(tiny.sum(-1), 1.0)
    mean, lo, hi = dirichlet_marginals(np.array([[2.0, 1.0, 1.0]]), 0.05, 0.95)
    assert np.all(lo < mean) and np.all(mean < hi)
    with pytest.raises(ConfigError, match="my_alpha"):
        check_concentration([1.0, 0.0], "my_alpha")


@pytest.mark.parametrize("field,value", [("transition_concentration", 0.0), ("transition_concentration", -1.0),
                                         ("reward_kappa", 0.0), ("reward_shape", -2.0), ("reward_rate", 0.0),
                                         ("reward_rate", float("inf"))])
def test_bad_prior_names_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        TabularPrior(3, 2, **{field: value})


@pytest.mark.parametrize("field,kwargs", [
    ("s ", dict(s=[3], a=[0], r=[0.0], s_next=[0])),
    ("s_next", dict(s=[0], a=[0], r=[0.0], s_next=[-1])),
    ("a ", dict(s=[0], a=[2], r=[0.0], s_next=[0])),
    ("reward", dict(s=[0], a=[0], r=[float("nan")], s_next=[0])),
    ("reward", dict(s=[0], a=[0], r=[float("inf")], s_next=[0])),
])
def test_transitions_outside_the_spaces_or_non_finite_are_refused(field, kwargs):
    post = TabularPosterior(TabularPrior(3, 2))
    with pytest.raises(DataError, match=field.strip()):
        post.update(**kwargs)
    assert post.counts_.sum() == 0  # nothing half-applied
    with pytest.raises(DataError, match="reward"):
        post.update_one(0, 0, float("nan"), 0)
