"""Linear-Gaussian dynamics with the per-output NIG prior: closed form against NUTS, draws, rollouts, bad inputs."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch

from bnrl.errors import ConfigError, DataError
from bnrl.models.linear_dynamics import (
    LinearGaussianDynamics,
    fit_nuts,
    linear_dynamics_model,
    plot_rollout_bands,
    rollout_bands,
)

A_TRUE = np.array([[0.9, 0.2], [-0.1, 0.8]])
B_TRUE = np.array([[0.0], [0.5]])


def _data(T=40, noise=0.3, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(T, 2))
    u = rng.normal(size=(T, 1))
    return x, u, x @ A_TRUE.T + u @ B_TRUE.T + rng.normal(0, noise, (T, 2))


def test_closed_form_matches_nuts_and_arviz_summarises_the_fit():
    import arviz as az

    x, u, y = _data()
    dyn = LinearGaussianDynamics(2, 1, prior_scale=1.0, prior_a=2.0, prior_b=0.1).fit(x, u, y)
    mcmc = fit_nuts(dyn, x, u, y, num_samples=150, warmup_steps=100, num_chains=2, seed=0)
    s = mcmc.get_samples()
    post = dyn.posterior_
    sd = post.covariance_weights().diagonal(dim1=-2, dim2=-1).sqrt()  # [2, 3]
    assert s["AB"].shape == (300, 2, 3) and s["sigma2"].shape == (300, 2)
    assert torch.all((s["AB"].mean(0) - post.mean).abs() < 0.3 * sd + 0.01)
    assert torch.allclose(s["AB"].std(0), sd, rtol=0.3)
    assert torch.allclose(s["sigma2"].mean(0), post.mean_sigma2(), rtol=0.15)
    summary = az.summary(az.from_pyro(mcmc, log_likelihood=False), var_names=["AB", "sigma2"])
    assert len(summary) == 8 and float(summary["r_hat"].max()) < 1.1 and float(summary["ess_bulk"].min()) > 50


def test_pyro_model_prior_predictive_has_the_named_sites():
    import pyro.poutine as poutine

    x, u, _ = _data(T=7)
    dyn = LinearGaussianDynamics(2, 1, prior_a=3.0)
    trace = poutine.trace(linear_dynamics_model).get_trace(x, u, None, prior=dyn.prior_)
    shapes = {k: tuple(v["value"].shape) for k, v in trace.nodes.items() if v["type"] == "sample"}
    assert shapes == {"sigma2": (2,), "AB": (2, 3), "x_next": (7, 2)}
    with pytest.raises(ConfigError, match="batched NIG prior"):
        linear_dynamics_model(x, u, None, prior=None)


def test_sequential_updates_equal_one_fit_and_fit_starts_from_the_prior():
    x, u, y = _data(T=30)
    once = LinearGaussianDynamics(2, 1, prior_scale=[2.0, 0.5]).fit(x, u, y)
    twice = LinearGaussianDynamics(2, 1, prior_scale=[2.0, 0.5]).update(x[:11], u[:11], y[:11])
    twice.update(x[11:], u[11:], y[11:])
    for a, b in zip(once.state_dict().values(), twice.state_dict().values(), strict=True):
        assert torch.allclose(torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64))
    assert once.n_transitions_ == 30
    twice.fit(x[:5], u[:5], y[:5])
    assert twice.n_transitions_ == 5
    # each output row is its own regression: row 1 under prior scale 0.5 is shrunk harder towards 0
    ridge = [np.linalg.solve(np.c_[x, u].T @ np.c_[x, u] + np.eye(3) / s**2, np.c_[x, u].T @ y[:, i])
             for i, s in enumerate((2.0, 0.5))]
    assert np.allclose(once.posterior_.mean.numpy(), np.array(ridge))


def test_posterior_concentrates_on_the_truth_and_intervals_cover_it():
    x, u, y = _data(T=2000, noise=0.1, seed=1)
    dyn = LinearGaussianDynamics(2, 1).fit(x, u, y)
    A, B = dyn.mean()
    assert np.allclose(A.numpy(), A_TRUE, atol=0.02) and np.allclose(B.numpy(), B_TRUE, atol=0.02)
    table = dyn.coefficients(level=0.99, state_names=["p", "v"], control_names=["f"])
    truth = np.hstack([A_TRUE, B_TRUE]).ravel()
    assert list(table["output"]) == ["p"] * 3 + ["v"] * 3 and list(table["matrix"]) == ["A", "A", "B"] * 2
    assert np.all((table["lower"] <= truth) & (truth <= table["upper"]))
    assert abs(float(dyn.posterior_.mean_sigma2().mean()) - 0.01) < 0.002


def test_posterior_samples_are_seeded_and_match_the_marginals():
    dyn = LinearGaussianDynamics(2, 1, prior_a=2.0, prior_b=0.1).fit(*_data(T=25))
    d1, d2 = dyn.posterior_samples(20000, seed=4), dyn.posterior_samples(20000, seed=4)
    assert all(torch.equal(d1[k], d2[k]) for k in d1)
    assert d1["A"].shape == (20000, 2, 2) and d1["B"].shape == (20000, 2, 1) and d1["sigma2"].shape == (20000, 2)
    table = dyn.coefficients()
    w = torch.cat([d1["A"], d1["B"]], dim=-1).reshape(20000, -1)
    assert np.allclose(w.mean(0).numpy(), table["mean"], atol=0.01)
    assert np.allclose(w.std(0).numpy(), table["sd"], rtol=0.05)
    inside = ((w.numpy() >= table["lower"].values) & (w.numpy() <= table["upper"].values)).mean(0)
    assert np.allclose(inside, 0.9, atol=0.015)


def test_rollouts_hold_parameter_and_noise_uncertainty():
    x, u, y = _data(T=400, noise=0.05, seed=2)
    sharp = LinearGaussianDynamics(2, 1).fit(x, u, y)
    vague = LinearGaussianDynamics(2, 1).fit(x[:4], u[:4], y[:4])
    K = np.array([[0.1, 0.8]])
    r1 = sharp.rollouts([1.0, 0.0], horizon=20, n=300, gain=K, seed=0)
    assert r1.shape == (300, 21, 2) and torch.equal(r1, sharp.rollouts([1.0, 0.0], 20, n=300, gain=K, seed=0))
    # the noise-free true closed loop lies inside the sharp posterior's band
    truth = [np.array([1.0, 0.0])]
    for _ in range(20):
        truth.append((A_TRUE - B_TRUE @ K) @ truth[-1])
    bands = rollout_bands(r1, level=0.95)
    assert list(bands.columns) == ["t", "state", "median", "lower", "upper", "mean"] and len(bands) == 42
    t = np.array(truth)
    for i, name in enumerate(["x0", "x1"]):
        part = bands[bands.state == name]
        assert np.all((part.lower.values - 0.02 <= t[:, i]) & (t[:, i] <= part.upper.values + 0.02))
    wide = rollout_bands(vague.rollouts([1.0, 0.0], 20, n=300, gain=K, seed=0))
    assert (wide.upper - wide.lower).mean() > 2 * (bands.upper - bands.lower).mean()
    # a control sequence, a gain per trajectory, and the clip
    seq = sharp.rollouts([0.0, 0.0], 5, n=10, controls=np.ones((5, 1)), seed=1)
    assert seq.shape == (10, 6, 2) and float(seq[:, -1, 1].mean()) > 0.5
    per = sharp.rollouts([1.0, 0.0], 5, n=3, gain=np.stack([K, K, 0 * K]), u_max=0.01, seed=1)
    assert per.shape == (3, 6, 2)
    fig = plot_rollout_bands(bands, truth=t)
    assert len(fig.axes) == 2 and len(fig.axes[0].collections) == 1 and len(fig.axes[0].lines) == 2
    plt.close(fig)


def test_state_dict_round_trip_and_mismatch():
    dyn = LinearGaussianDynamics(2, 1).fit(*_data(T=10))
    other = LinearGaussianDynamics(2, 1).load_state_dict(dyn.state_dict())
    assert torch.equal(other.posterior_.b, dyn.posterior_.b) and other.n_transitions_ == 10
    with pytest.raises(ConfigError, match="another system"):
        LinearGaussianDynamics(3, 1).load_state_dict(dyn.state_dict())


@pytest.mark.parametrize("kwargs, field", [
    ({"prior_scale": 0.0}, "prior_scale"), ({"prior_scale": -1.0}, "prior_scale"),
    ({"prior_scale": [1.0, 2.0, 3.0]}, "prior_scale"), ({"prior_a": float("nan")}, "prior_a"),
    ({"prior_b": 0}, "prior_b"), ({"prior_mean": np.zeros((2, 2))}, "prior_mean"),
])
def test_bad_priors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        LinearGaussianDynamics(2, 1, **kwargs)


def test_bad_data_name_the_field():
    x, u, y = _data(T=6)
    dyn = LinearGaussianDynamics(2, 1)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="states holds NaN or inf \\(row 3\\)"):
        dyn.fit(bad, u, y)
    u_inf = u.copy()
    u_inf[0] = np.inf
    with pytest.raises(DataError, match="controls holds NaN"):
        dyn.update(x, u_inf, y)
    with pytest.raises(DataError, match="controls must have shape \\(6, 1\\)"):
        dyn.fit(x, u[:5], y)
    with pytest.raises(DataError, match="next_states must have shape"):
        dyn.fit(x, u, y[:, :1])
    with pytest.raises(DataError, match="states must have shape"):
        dyn.fit(x.ravel(), u, y)
    with pytest.raises(ConfigError, match="n_state"):
        LinearGaussianDynamics(0, 1)
    with pytest.raises(ConfigError, match="horizon"):
        dyn.rollouts([0.0, 0.0], horizon=0)
    with pytest.raises(DataError, match="gain must be"):
        dyn.rollouts([0.0, 0.0], horizon=3, gain=np.ones((2, 2)))
    with pytest.raises(DataError, match="x0 holds NaN"):
        dyn.rollouts([np.nan, 0.0], horizon=3)
    with pytest.raises(ConfigError, match="not both"):
        dyn.rollouts([0.0, 0.0], 3, gain=np.ones((1, 2)), controls=np.ones((3, 1)))
    with pytest.raises(ConfigError, match="level"):
        dyn.coefficients(level=1.0)
