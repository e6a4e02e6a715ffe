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
# # 07 · Bayesian reinforcement learning on tabular MDPs (paper Sec 3.4, Sec 2.2)
#
# > "Bayesian reinforcement learning methods are used as optimization decision methods for multi-agent
# > intelligent control systems facing uncertain environments." (Sec 3.4)
#
# This notebook makes Sec 3.4's opening paragraph concrete on two environments where uncertainty decides
# the outcome: **RiverSwim** (Osband, Russo & Van Roy 2013), where dithering exploration settles for a small
# reward, and **DeepSea** (bsuite), where only deep exploration ever finds the treasure. The paper's own
# baseline, epsilon-greedy Q-learning (Sec 2.2, eqs. 1-2, Fig. 1), is held against posterior sampling (PSRL),
# randomised value functions (RLSVI), optimism (UCRL2) and an oracle. (The linear control task lives in
# notebook 09.)

# %%
import matplotlib.pyplot as plt
import numpy as np
import torch
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.envs.deepsea import solve_episode
from bnrl.envs.riverswim import RiverSwimEnv
from bnrl.experiments.bayesrl import posterior_snapshots, regret_curves, run_bayesrl
from bnrl.models.calibration import SBC_CASES, plot_ecdf_difference, sbc_ranks, sbc_test
from bnrl.models.diagnostics import mcmc_diagnostics, warn_unconverged
from bnrl.models.dynamics_plots import (
    plot_hyperparameters,
    plot_regret_curves,
    plot_rollout_returns,
    plot_transition_posteriors,
)
from bnrl.models.river_prior import (
    RiverPriorConfig,
    arviz_summary,
    fit_nuts,
    move_counts,
    river_model,
    river_potential,
)

torch.set_num_threads(1)
print("quick mode:", quick_mode())

# %% [markdown]
# ## The environment and its exact optimal value
#
# Eq. 2 defines $V_\pi(s) = E[\sum_{t=0}^H r_t \mid \pi, s_0 = s]$ and eq. 1 $V^*(s) = \max_\pi V_\pi(s)$.
# With the true RiverSwim MDP both are exact by backward induction (`bnrl.mdp.value_iteration`);
# $V^*_0$ of the leftmost state is the reference of every regret below.

# %%
env = RiverSwimEnv()
mdp = env.mdp()
print(f"RiverSwim: {mdp.n_states} states, {mdp.n_actions} actions, horizon {mdp.horizon}; V*_0 = {env.optimal_value:.4f}")
print("optimal first action per state:", mdp.optimal_policy()[0].tolist(), "(1 = swim right)")

# %% [markdown]
# ## Prior to posterior as data arrive
#
# > "The unknown environmental parameters are modeled using a priori probability distribution, and the
# > posterior distribution is solved using Bayesian technology and observed data to estimate the
# > uncertainty of the parameter vector."
#
# Every transition row $P(\cdot \mid s, a)$ gets a Dirichlet prior (concentration $1/S$), updated by
# conjugacy as PSRL plays. One panel per state-action: bars are the posterior mean of each next state,
# whiskers its 90% interval, colours the number of episodes seen. Rows that PSRL visits sharpen; rows it
# has no reason to visit keep their prior.

# %%
marks = [0, 2, 10, 50] if not quick_mode() else [0, 2, 10]
snaps = posterior_snapshots(marks, seed=0)
fig = plot_transition_posteriors(snaps)
plt.show()

# %% [markdown]
# ## Posterior-predictive rollouts
#
# Each rollout draws one MDP from the posterior and plays the true optimal policy in it. Early on the
# predicted returns are spread wide; after 50 episodes they sit on the true env's returns.

# %%
policy = mdp.optimal_policy()
n_roll = scaled(2000, 300)
fig, axes = plt.subplots(1, 2, figsize=(10, 3))
for ax, ep in zip(axes, [marks[1], marks[-1]], strict=True):
    roll = snaps[ep].rollouts(policy, n=n_roll, horizon=mdp.horizon, seed=1)
    plot_rollout_returns(roll, mdp.sample_returns(policy, n_roll, seed=2), ax=ax)
    ax.set_title(f"after {ep} episodes")
plt.show()

# %% [markdown]
# ## Regret of every agent
#
# > "They ensure that the Bayesian reinforcement learning method maintains a probability distribution and
# > converges to the optimal strategy."
#
# Converging to the optimal strategy shows as a cumulative regret that flattens. Curves are means over
# seeds with $\pm 1$ standard-error bands; the expected regret ($V^* - V^{\pi_k}$ of each episode's policy)
# removes the episodes' own noise. The full benchmark (`bnrl bench bayesrl`, 20 seeds, 500 episodes) is in
# `benchmarks/results/bayesrl_riverswim.csv`.

# %%
episodes = scaled(500, 60)
seeds = range(scaled(5, 2))
agents = ["oracle", "psrl", "rlsvi", "ucrl2", "qlearning"]
curves = regret_curves("riverswim", agents, episodes, seeds)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
plot_regret_curves(curves, "regret", ax=axes[0])
plot_regret_curves(curves[curves["agent"] != "qlearning"], "expected_regret", ax=axes[1])
axes[0].set_title("realised regret")
axes[1].set_title("expected regret (Q-learning has none: its policy moves within an episode)")
plt.show()
display(curves.groupby("agent").last()[["regret", "expected_regret"]])

# %% [markdown]
# ## A structured prior, fitted by NUTS, with its ArviZ summary
#
# > "Prior distributions can model environmental model parameters, value functions, strategies, and their
# > gradients."
#
# The independent prior learns each state's swim on its own. `bnrl.models.river_prior` says instead that
# one current acts on every interior state: each action's move distribution $\phi_a$ (left / stay / right)
# is shared, with a pooling strength $\kappa_a$ learnt from the data. NUTS fits the six hyperparameters
# (on `river_potential`, the model's potential and gradient in closed form, which tests check against
# Pyro's own); the table is ArviZ's summary (`arviz.from_pyro`, split $\hat R$ and bulk ESS).

# %%
data = snaps[marks[-1]]
args = (torch.as_tensor(move_counts(data.counts_)[1:-1]), RiverPriorConfig().pool_loc, RiverPriorConfig().pool_scale)
mcmc = fit_nuts(river_model, args, num_samples=scaled(400, 60), warmup_steps=scaled(300, 60), seed=0,
                potential=river_potential)
display(arviz_summary(mcmc)[["mean", "sd", "hdi_3%", "hdi_97%", "ess_bulk", "r_hat"]].round(3))
# every NUTS fit is judged against Vehtari et al.'s thresholds; one past them warns, naming its numbers
warn_unconverged(mcmc_diagnostics(mcmc), "the river prior's NUTS fit above")
rng = np.random.default_rng(0)
n_prior = 4000
prior = {"kappa": np.exp(args[1] + args[2] * rng.standard_normal((n_prior, 2))),
         "phi": rng.dirichlet(np.ones(3), size=(n_prior, 2))}
post = {k: v.numpy() for k, v in mcmc.get_samples().items()}
fig = plot_hyperparameters(prior, post)
plt.show()

# %% [markdown]
# PSRL accepts this model as its dynamics (agent `psrl_hier`): one NUTS chain, adapted once, is continued on
# all data whenever the data have doubled, and every episode takes a draw of the hyperparameters from its
# latest stretch and a fresh draw of each state's moves given them. The benchmark measures its regret against
# the independent prior, its cost per episode, and what the doubling schedule costs against continuing the
# chain every episode (`refit_every=1`).

# %%
hier = run_bayesrl("riverswim", "psrl_hier", scaled(200, 8), seed=0)
indep = run_bayesrl("riverswim", "psrl", scaled(200, 8), seed=0)
print(f"expected regret after {len(hier)} episodes: hierarchical {hier['expected_regret'].iloc[-1]:.1f}, "
      f"independent {indep['expected_regret'].iloc[-1]:.1f} (one seed; the benchmark averages 20)")

# %% [markdown]
# That chain does not mix: its continued fits keep a handful of strongly autocorrelated draws (the warning
# above). The agent `psrl_hier_is` draws the same posterior by importance sampling
# (`bnrl.models.river_importance`): given the counts the posterior factorises over actions into three
# dimensions (log kappa and phi's two log-ratios), so a proposal built from the conditional mode of phi at each
# point of a grid over log kappa follows the banana, and exact importance weights correct what is left. Every
# fit reports its Pareto k-hat (trustworthy below 0.7) and its weights' effective sample size, and R-hat and
# ESS over four independent batches, in the same terms as a chain's. Each episode gets a fresh fit.

# %%
hier_is, is_agent = run_bayesrl("riverswim", "psrl_hier_is", scaled(200, 8), seed=0, return_agent=True)
fits = is_agent.dynamics.diagnostics()
print(f"expected regret after {len(hier_is)} episodes: {hier_is['expected_regret'].iloc[-1]:.1f}; over its "
      f"{len(fits)} fits: largest k-hat {fits['max_khat'].max():.2f}, smallest weights' ESS "
      f"{fits['min_ess_weights'].min():.0f}, worst-parameter R-hat (median over the measured fits) "
      f"{fits['max_r_hat'].median():.3f}, smallest bulk ESS {fits['min_ess_bulk'].median():.0f}")
fits.dropna().round(3)

# %% [markdown]
# ## DeepSea: deep exploration or none
#
# bsuite's learning time is the first episode at which the running share of *bad* episodes (a left move on
# the diagonal, after which the treasure is out of reach) falls below 0.8. Epsilon-greedy Q-learning would
# need about $2^N$ episodes; posterior sampling needs a number polynomial in $N$.

# %%
size = scaled(10, 6)
ds_eps = scaled(600, 120)
fig, ax = plt.subplots(figsize=(6, 3.2))
for agent in ["psrl", "rlsvi", "qlearning"]:
    log = run_bayesrl("deepsea", agent, ds_eps, seed=0, size=size)
    share = log["bad_episode"].cumsum() / log["episode"]
    ax.plot(log["episode"], share, label=f"{agent} (solved at {solve_episode(log['bad_episode'])})")
ax.axhline(0.8, color="0.5", ls="--", lw=1)
ax.set_xlabel("episode")
ax.set_ylabel("running share of bad episodes")
ax.set_title(f"DeepSea N = {size}")
ax.legend(fontsize=7)
plt.show()

# %% [markdown]
# ## Are these posteriors calibrated?
#
# A posterior routine is calibrated when the rank of a parameter drawn from the prior, among posterior draws
# given data simulated from it, is uniform (simulation-based calibration, Talts et al. 2018). A wrong update
# bends the rank distribution: an over-confident posterior piles ranks at both ends, a biased one tilts them.
# The plots are Säilynoja et al.'s ECDF difference: the rank ECDF minus the uniform, inside a band that holds
# a whole uniform ECDF with probability 0.95. `bnrl bench calibration` runs every model of the library with
# 200 replications; here, two of them with fewer.

# %%
reps = scaled(200, 30)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
for ax, name in zip(axes, ["tabular_dynamics", "linear_q"], strict=True):
    ranks = sbc_ranks(SBC_CASES[name](), reps, draws=99, seed=0)
    result = sbc_test(ranks)
    plot_ecdf_difference(ranks, ax=ax)
    print(f"{name}: smallest p-value {result['pvalue'].min():.3f} over {len(result)} parameters "
          f"(passes at the Bonferroni threshold {result['threshold'].iloc[0]:.4f}: {bool(result['passed'].all())})")
plt.tight_layout()
plt.show()

# %% [markdown]
# The river prior as PSRL draws from it, both ways: the NUTS chain's continued fit (10 kept draws) piles its
# ranks at both ends (over-confident); the importance sampler's fresh fit stays inside the band. The full
# benchmark (200 replications each, `docs/benchmarks.md`) fails the first on all 8 parameters and passes the
# second; in quick mode 20 replications are too few to see the first one fail.

# %%
reps = scaled(200, 20)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
for ax, (name, draws) in zip(axes, [("river_psrl_refit", 10), ("river_psrl_importance", 99)], strict=True):
    ranks = sbc_ranks(SBC_CASES[name](), reps, draws=draws, seed=0)
    result = sbc_test(ranks)
    plot_ecdf_difference(ranks, ax=ax)
    print(f"{name}: smallest p-value {result['pvalue'].min():.2g} over {len(result)} parameters "
          f"(passes at {result['threshold'].iloc[0]:.4f}: {bool(result['passed'].all())})")
plt.tight_layout()
plt.show()

