# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 09 · Bayesian LQ control of a motor with an unknown gain (paper Sec 3.4)
#
# > "Bayesian reinforcement learning methods are used as optimization decision methods for multi-agent
# > intelligent control systems facing uncertain environments." (Sec 3.4)
#
# The paper names no plant; bnrl's linear one is a DC servo motor holding a shaft angle
# (`bnrl.envs.linear_control.DCMotorEnv`, Gymnasium id `bnrl/DCMotor-v0`). Its state is the angle error and
# the speed, its control the voltage, and its dynamics are linear, $x_{t+1} = A x_t + B u_t + w_t$, with a
# gain $k$ (speed per volt) the controller does not know: the data sheet says $k_0 = 1$, the motor has
# $k = 2$. The cost is quadratic, so the Riccati equation gives the optimal controller once $(A, B)$ is known.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from IPython.display import display

from bnrl.bayesrl.lq import (
    closed_loops_under_draws,
    lqr_gain,
    nominal_gain,
    play_episode,
    run_lq,
    run_lq_result,
    true_closed_loop,
)
from bnrl.config import quick_mode, scaled
from bnrl.envs.linear_control import DCMotorEnv, motor_prior
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.models.linear_dynamics import LinearGaussianDynamics, fit_nuts, plot_rollout_bands, rollout_bands
from bnrl.report import claim, headline

print("quick mode:", quick_mode())
env = DCMotorEnv()
K_star = lqr_gain(env.A, env.B, env.Q, env.R)[0]
pd.DataFrame({"true [A | B]": list(np.round(np.hstack([env.A, env.B]), 4)),
              "nominal (prior mean)": list(np.round(motor_prior()["prior_mean"], 4))}, index=["theta'", "omega'"])

# %% [markdown]
# ## 1. A prior over the environment's parameters
#
# > "The unknown environmental parameters are modeled using a priori probability distribution ..."
#
# Every row $[A_i, B_i]$ gets a Normal-Inverse-Gamma prior centred on the nominal motor, with its own noise
# variance (`bnrl.models.linear_dynamics.LinearGaussianDynamics`, through `bnrl.models.nig`): the per-output
# form of the matrix-normal prior. Before any data, the posterior-predictive rollouts of the nominal
# controller spread widely: the prior allows motors from dead to twice as strong, and even a motor wired
# backwards, under which the nominal controller runs away (the band leaves the plot).

# %%
prior = LinearGaussianDynamics(2, 1, **motor_prior())
x0 = np.array([0.5, 0.0])
n_roll = scaled(full=400, quick=100)
true_path, _ = true_closed_loop(nominal_gain(), x0, seed=0)  # the true motor, under the nominal gain
bands = rollout_bands(prior.rollouts(x0, 50, n=n_roll, gain=nominal_gain(), u_max=12.0, seed=0), level=0.9,
                      state_names=["angle error (rad)", "speed (rad/s)"])
fig = plot_rollout_bands(bands, truth=true_path, label="prior predictive")
fig.axes[0].set_ylim(-1.5, 1.5)
fig.axes[1].set_ylim(-6, 6)
fig.suptitle("the nominal controller, predicted under the prior (90% band; some draws run away) and on the true motor")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 2. The posterior over the unknown gain as data arrive
#
# > "... and the posterior distribution is solved using Bayesian technology and observed data to estimate
# > the uncertainty of the parameter vector."
#
# `run_lq` plays 50-step episodes. The first is a commissioning episode (the nominal controller plus a small
# probing voltage); from then on Thompson sampling (`psrl`) draws $(A, B)$ from the posterior each episode
# and plays its Riccati gain, and certainty equivalence (`ce`) plays the gain of the posterior mean. The
# conjugate update after every episode is exact. The motor gain $k = B_{2} / (1 - A_{22})$ is a ratio of
# two coefficients, so its posterior is read from draws (90% interval).

# %%
episodes = scaled(full=200, quick=12)
ts = run_lq_result(agent="psrl", episodes=episodes, seed=0)
ce = run_lq_result(agent="ce", episodes=episodes, seed=0)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
for ax, (name, run) in zip(axes, [("Thompson sampling", ts), ("certainty equivalence", ce)], strict=True):
    f = run.frame
    ax.fill_between(f.episode, f.gain_lower, f.gain_upper, alpha=0.3, label="90% interval")
    ax.plot(f.episode, f.gain_mean, label="posterior mean")
    ax.axhline(2.0, color="k", ls="--", label="true gain")
    ax.axhline(1.0, color="grey", ls=":", label="data sheet")
    ax.set(xscale="log", xlabel="episode", ylabel="motor gain k (rad/s per V)", title=name, ylim=(0, 5))
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()
ts.dynamics.coefficients(state_names=["theta", "omega"], control_names=["u"]).round(4)

# %% [markdown]
# The commissioning episode narrows the interval at once; after it, the interval on $k$ hardly narrows, and
# its mean may wander inside it. Closed-loop data barely inform one direction of $(A, B)$: with $u = -Kx$
# the regressors $[x, u]$ lie on a plane, and only a change of gain (Thompson sampling's varying draws, or
# the probing voltage) shows the rest. $k$ is a ratio that leans on that direction, while the gain the
# controller needs does not: the table's coefficients, and section 4's controllers, are well determined.
#
# ## 3. Posterior-predictive rollouts after learning
#
# The same rollouts as in section 1, now under the posterior after all episodes and Thompson sampling's
# last gain: the band has shrunk around the true motor.

# %%
K_last = np.array([[ts.frame.K_theta.iloc[-1], ts.frame.K_omega.iloc[-1]]])
true_path, _ = true_closed_loop(K_last, x0, seed=0)
bands = rollout_bands(ts.dynamics.rollouts(x0, 50, n=n_roll, gain=K_last, u_max=12.0, seed=0), level=0.9,
                      state_names=["angle error (rad)", "speed (rad/s)"])
fig = plot_rollout_bands(bands, truth=true_path, label="posterior predictive")
fig.suptitle(f"after {episodes} episodes ({episodes * 50} steps)")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4. The controller under posterior samples
#
# > "Prior distributions can model environmental model parameters, value functions, strategies, and their
# > gradients. They ensure that the Bayesian reinforcement learning method maintains a probability
# > distribution and converges to the optimal strategy."
#
# Each posterior draw of $(A, B)$ is a controller: its Riccati gain. Played on the *true* motor (same
# disturbances for all), the controllers from the posterior after the commissioning episode still differ;
# after all episodes they agree with the oracle's $K^*$.

# %%
early = run_lq_result(agent="psrl", episodes=1, seed=0).dynamics
fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), sharey=True)
for ax, (name, model) in zip(axes, [("after the commissioning episode", early),
                                    (f"after {episodes} episodes", ts.dynamics)], strict=True):
    gains, paths, _ = closed_loops_under_draws(model, n=12, x0=x0, seed=1)
    for p in paths:
        ax.plot(p[:, 0], alpha=0.6, lw=1)
    star, _ = true_closed_loop(K_star, x0, seed=1)
    ax.plot(star[:, 0], "k--", lw=2, label="oracle K*")
    ax.set(xlabel="step", title=f"{name}: gain spread {np.std(gains[:, 0, 0]):.2f}")
axes[0].set_ylabel("angle error (rad) on the true motor")
axes[0].legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 5. Regret: Thompson sampling against certainty equivalence and the oracle
#
# Regret is the oracle's return minus the agent's, on the same starts and disturbances, summed over
# episodes; the oracle (the true plant's Riccati gain) is exactly optimal here, so this is the regret against
# the optimal value with the disturbances' own noise taken out. Bands: mean ± 1 standard error over seeds.
# `benchmarks/bench_lq.py` runs the full comparison (10 seeds, T = 10,000 steps) and fits the log-log slope.
# Read the right panel against the dotted sqrt(T) line: a curve parallel to it grows like sqrt(T), one
# steeper than it grows faster. Certainty equivalence explores only by accident; its gain stops improving
# after the commissioning episode (the benchmark's `gain_error` columns), so its regret eventually grows
# linearly, while Thompson sampling pays more early for the exploration that keeps its gain improving.

# %% tags=["main-figure"]
seeds = range(scaled(full=10, quick=2))
runs = pd.concat([run_lq(agent=a, episodes=episodes, seed=s, gain_draws=20).assign(agent=a, seed=s)
                  for a in ("psrl", "ce", "oracle") for s in seeds])
stats = runs.groupby(["agent", "steps"])["regret"].agg(["mean", "sem"]).reset_index().fillna(0.0)
# after the commissioning episode: the regret added since, against the steps since (log-log)
runs["added"] = runs["regret"] - runs.groupby(["agent", "seed"])["regret"].transform("first")
added = runs[runs.steps > 50].groupby(["agent", "steps"])["added"].mean().reset_index()
fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
for a, label in [("psrl", "Thompson sampling"), ("ce", "certainty equivalence"), ("oracle", "oracle")]:
    part = stats[stats.agent == a]
    axes[0].plot(part.steps, part["mean"], label=label)
    axes[0].fill_between(part.steps, part["mean"] - part["sem"], part["mean"] + part["sem"], alpha=0.25)
    late = added[(added.agent == a) & (added.added > 0)]
    if len(late):
        axes[1].loglog(late.steps - 50, late.added, label=label)
t = np.array([50.0, (episodes - 1) * 50.0])
reference = added[added.agent == "psrl"].added.iloc[0] if (added.agent == "psrl").any() else 1e-3
axes[1].loglog(t, reference * np.sqrt(t / t[0]), "k:", label="sqrt(T) slope")
axes[0].set(xlabel="plant steps T", ylabel="cumulative regret (mean ± s.e.)")
axes[1].set(xlabel="plant steps since commissioning", ylabel="regret added since commissioning")
axes[0].legend()
axes[1].legend(fontsize=8)
plt.tight_layout()
plt.show()
final = stats.groupby("agent").tail(1).set_index("agent")
headline(f"This run ({len(seeds)} seeds, {episodes} episodes of the DC motor): cumulative regret of Thompson "
         f"sampling {final.loc['psrl', 'mean']:.3f}, certainty equivalence {final.loc['ce', 'mean']:.3f} "
         "(oracle 0)")
claim("Sec 3.4: with a prior over the unknown environment parameters, Bayesian RL 'maintains a probability "
      "distribution and converges to the optimal strategy'",
      f"DC motor with an unknown gain, this run: Thompson-sampling LQ regret {final.loc['psrl', 'mean']:.3f} after "
      f"{int(final.loc['psrl', 'steps'])} steps, certainty equivalence {final.loc['ce', 'mean']:.3f}; the "
      "T = 10,000 benchmark's log-log slope is in its output",
      where="python benchmarks/bench_lq.py")
final

# %% [markdown]
# ### 5b. To T = 100,000: why Thompson sampling grows faster than sqrt(T) on this task
#
# Theory (Abeille & Lazaric 2018; Ouyang et al. 2017) gives Thompson sampling regret of order sqrt(T), a
# log-log slope of 0.5. The shipped benchmark (`bnrl bench bayesrl_linear`, 10 seeds to T = 100,000, the slope
# of the regret added after commissioning fitted over T in [1,000, 100,000] with a 90% bootstrap interval over
# seeds) measures the slope of each variant and, on the right, the smallest eigenvalue of the design's
# information (how much the closed loop has excited its least-excited direction of (A, B)). Under
# `u = -K x` the data only see `(A, B)` through `A - B K`, so certainty equivalence, whose gain settles, stops
# learning that direction (a flat line) and its gain error stalls; Thompson sampling's own draws vary `K`
# and keep exciting it. The commissioning episode's probe sets where that direction starts: the larger the
# probe, the longer Thompson sampling's self-excitation needs to overtake it, and until then its regret grows
# almost linearly. With the smaller probe the information curve starts lower and the slope falls to the sqrt(T)
# regime within the run. In the table, `growth_exponent` compares the regret added over T in [10^4, 10^5] with
# that over [10^3, 10^4] (offset-free: a large early regret lowers the log-log slope but not this), and
# `regret_T_over_ce_peer` divides by certainty equivalence after the *same* commissioning: with the 0.1 V probe
# Thompson sampling grows like sqrt(T) and ends at about half of certainty equivalence's regret, whose gain
# stalls; with the default 0.5 V probe certainty equivalence is ahead at T = 100,000 but grows linearly.

# %% tags=["main-figure"]
table, meta = load_shipped("bayesrl_linear")
curves, _ = load_shipped("bayesrl_linear_curves")
shown = [v for v in ("psrl", "ce", "psrl_small_probe", "ce_small_probe", "psrl_lazy", "psrl_inflated2")
         if v in set(table.variant)]
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
for v in shown:
    part = curves[curves.variant == v].sort_values("steps")
    start = part.regret_mean.iloc[0]  # the commissioning episode's regret (episode 1)
    late = part[(part.steps > 50) & (part.regret_mean > start)]
    row = table.set_index("variant").loc[v]
    axes[0].loglog(late.steps - 50, late.regret_mean - start, label=f"{v}: slope {row.slope:.2f} "
                   f"[{row.slope_lo:.2f}, {row.slope_hi:.2f}]")
    axes[1].loglog(part.steps, part.info_min_mean, label=v)
t = np.array([1e3, 1e5])
axes[0].loglog(t, 0.05 * np.sqrt(t / t[0]), "k:", label="slope 0.5")
axes[0].axvspan(1e3, 1e5, color="0.93", zorder=0)
axes[0].set(xlabel="plant steps since commissioning", ylabel="regret added (mean over seeds)")
axes[1].set(xlabel="plant steps T", ylabel="smallest eigenvalue of the information")
axes[0].legend(fontsize=7)
axes[1].legend(fontsize=7)
fig.text(0.01, -0.1, shipped_label(meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
table[["variant", "slope", "slope_lo", "slope_hi", "growth_exponent", "growth_exponent_lo", "growth_exponent_hi",
       "regret_T", "regret_T_over_ce_peer", "ce_peer", "info_min_slope", "gain_error_end"]].round(3)

# %% [markdown]
# ## 6. Checking the closed form with NUTS (ArviZ)
#
# The conjugate posterior is exact; as a check, Pyro's NUTS samples the same model
# (`linear_dynamics_model`, sites `sigma2`, `AB`, `x_next`) on the commissioning episode's 50 transitions.
# ArviZ reports R-hat and effective sample sizes; the closed form's means and sds sit beside the chains'.
# (In quick mode the chains are short and their R-hat and ESS are not meaningful.)

# %%
import arviz as az  # noqa: E402

env_c = DCMotorEnv()
env_c.reset(seed=0)
dither = 0.5 * torch.randn(50, 1, generator=torch.Generator().manual_seed(0), dtype=torch.float64).numpy()
xs, us, ys, *_ = play_episode(env_c, nominal_gain(), dither)
closed = LinearGaussianDynamics(2, 1, **motor_prior()).fit(xs, us, ys)
n_nuts = scaled(full=300, quick=15)
mcmc = fit_nuts(closed, xs, us, ys, num_samples=n_nuts, warmup_steps=n_nuts, jit_compile=not quick_mode(), seed=0)
summary = az.summary(az.from_pyro(mcmc, log_likelihood=False), var_names=["AB"], kind="all")
table = closed.coefficients()
summary.insert(0, "closed_form_mean", table["mean"].values)
summary.insert(1, "closed_form_sd", table["sd"].values)
display(summary[["closed_form_mean", "mean", "closed_form_sd", "sd", "r_hat", "ess_bulk", "ess_tail"]].round(4))
az.plot_trace(az.from_pyro(mcmc, log_likelihood=False), var_names=["AB"], compact=True)
plt.tight_layout()
plt.show()
