# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 · ATMA versus MADDPG (paper Sec 2.2, 3.3, 4.3; eqs. 7-8, 15-18; Figs 11-13)
#
# MADDPG trains decentralised actors with centralised critics (eqs. 7-8); its critics read the concatenated
# observations and actions of a fixed team. ATMA replaces concatenation by attention (eqs. 15-18): agent
# $i$'s own observation queries all agents' observations through shared $Q, K, V$ maps, without positional
# encoding, so one set of weights serves any team size. This notebook shows both pieces on toy inputs,
# trains both on the MPE tasks spread, line and formation, renders a rollout, and tests transfer to larger
# teams. `BNRL_QUICK=1` trains ATMA on spread alone for 600 episodes (enough for it to pull away from the
# random policy; MADDPG starts learning only once 1,024 episodes are stored, so it is left to the full run);
# `make bench` / `bnrl bench marl` runs the full 5,000-episode benchmark; its shipped results (10 seeds, with
# MADDPG on ATMA's update schedule as a second peer) are drawn beside this run.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import torch
import torch.nn.functional as F

from bnrl.config import quick_mode, scaled
from bnrl.envs.mpe import make_env, record_rollout, stack_obs
from bnrl.experiments.marl import (
    ALGOS,
    plot_curve_frame,
    plot_returns,
    run_dir,
    run_marl_benchmark,
    transfer_table,
)
from bnrl.experiments.marl_transfer import SHIPPED as TRANSFER_SPREAD
from bnrl.experiments.marl_transfer import describe_transfer, plot_transfer, summarize_transfer, transfer_long
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.marl.atma import ATMAActor, attention_weights
from bnrl.marl.atma import load_policy as load_atma_policy
from bnrl.marl.maddpg import critic_input, critic_target
from bnrl.marl.networks import StackedMLP
from bnrl.plots import plot_rollout
from bnrl.report import claim, headline

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. The environments
#
# mpe2's `simple_spread_v3`, `simple_line_v1` and `simple_formation_v1` as PettingZoo `ParallelEnv`s with
# discrete actions. Line and formation observations say nothing about the other agents; ATMA's policy sees
# all agents' local observations (the paper's "global observation"), MADDPG's actors only their own.

# %%
for name in ("spread", "line", "formation"):
    env = make_env(name, n_agents=3, seed=0)
    obs, _ = env.reset(seed=0)
    x = stack_obs(obs, env.possible_agents)
    print(f"{name:10s} agents {env.possible_agents}  obs per agent {x.shape[1]}  actions {env.action_space(env.possible_agents[0]).n}")

# %% [markdown]
# ## 2. MADDPG's critic target (eq. 8) on a toy batch
#
# $y_i = r_i + \gamma (1 - d) Q^{\prime}_i(s^{\prime}, a^{\prime}_1, \ldots, a^{\prime}_n)$ with
# $a^{\prime}_j = \mu^{\prime}_j(o^{\prime}_j)$ ($d$ = done): the centralised critic reads every agent's
# observation and one-hot action, concatenated.

# %%
torch.manual_seed(0)
n, obs_dim, n_actions, batch, gamma = 3, 4, 5, 2, 0.95
target_actor = StackedMLP(n, obs_dim, n_actions, (16, 16))  # mu'_j: one network per agent
target_critic = StackedMLP(n, n * (obs_dim + n_actions), 1, (16, 16))  # Q'_i over all obs and actions
toy = {"next_obs": torch.randn(n, batch, n, obs_dim),  # (learner, sample, agent, obs)
       "rew": torch.randn(n, batch, n), "done": torch.zeros(n, batch, n)}
y = critic_target(toy, target_actor, target_critic, gamma, how="greedy")
# the same by hand for learner 0, sample 0: a'_j = argmax mu'_j(o'_j), y = r + gamma Q'_0(o', a')
o = toy["next_obs"][0, 0]
with torch.no_grad():
    a = torch.stack([F.one_hot(target_actor(o[j].expand(n, 1, obs_dim))[j, 0].argmax(), n_actions).float()
                     for j in range(n)])
    q = target_critic(torch.cat([o.reshape(-1), a.reshape(-1)]).expand(n, 1, -1))[0, 0, 0]
print("eq. 8 by the trainer:", round(float(y[0, 0]), 5), " by hand:", round(float(toy["rew"][0, 0, 0] + gamma * q), 5))
print("critic input per learner and sample:", tuple(critic_input(toy["next_obs"], torch.zeros(n, batch, n, n_actions)).shape))

# %% [markdown]
# ## 3. ATMA's attention (eqs. 15-18) on a toy input
#
# $w_j = \mathrm{softmax}_j(Q o_i \cdot (K o_j)^\top / \kappa)$, $h_i = \sum_j w_j V o_j$, $m_i = f(o_i, h_i)$.
# With $\kappa = \sqrt{d_k}$ eq. 15-16 is torch's scaled dot-product attention; the weights are the same
# whatever order the other agents come in.

# %%
torch.manual_seed(1)
d_k = 8
q, k, v = torch.randn(1, 6, d_k), torch.randn(1, 6, d_k), torch.randn(1, 6, d_k)
w = attention_weights(q, k, kappa=d_k**0.5)
h = w @ v
same_as_sdpa = torch.allclose(h, F.scaled_dot_product_attention(q, k, v), atol=1e-6)
print("eq 15-16 == scaled_dot_product_attention:", same_as_sdpa)
actor = ATMAActor(1, obs_dim=6, n_actions=5, embed=16)
obs_team = torch.randn(5, 6)  # five agents
_, weights = actor(obs_team, return_weights=True)
perm = torch.tensor([0, 3, 1, 4, 2])
_, weights_perm = actor(obs_team[perm], return_weights=True)
invariant = torch.allclose(weights[0][perm], weights_perm[0], atol=1e-6)
print("agent 0's weights follow its teammates under permutation:", invariant)
plt.imshow(weights.detach().numpy(), cmap="viridis")
plt.colorbar(label="attention weight $w_{ij}$")
plt.xlabel("agent j (key)")
plt.ylabel("agent i (query)")
plt.title("eq. 15 on five agents (untrained weights)")
plt.show()

# %% [markdown]
# ## 4. Training curves (Figs 11-13)
#
# Each cell trains one algorithm on one task with one seed for `episodes` episodes through
# `bnrl.experiments.run_grid`. MADDPG keeps the original's hyperparameters (lr 1e-2, γ 0.95, τ 0.01,
# batch 1024, two 64-unit layers, an update every 100 steps once 1024 episodes are stored). ATMA has the
# same lr, γ, τ and widths but its own schedule (an update every 25 steps on 256 transitions from 100
# episodes on); `maddpg_sched` is MADDPG with ATMA's schedule, the control that separates the schedule's
# share of the gain from the attention's. The random policy is the floor.

# %%
episodes = scaled(full=5000, quick=600)
seeds = [0, 1, 2] if not quick_mode() else [0]
envs = ["spread", "line", "formation"] if not quick_mode() else ["spread"]
algos = ALGOS if not quick_mode() else ("atma", "random")
sizes = () if quick_mode() else (4, 5, 6)
out = Path(tempfile.mkdtemp(prefix="bnrl-marl-"))
frame, summary = run_marl_benchmark(out, algos=algos, envs=envs, seeds=seeds, episodes=episodes,
                                    jobs=1 if quick_mode() else 2, progress=False, transfer_sizes=sizes)
fig, axes = plt.subplots(1, len(envs), figsize=(5.4 * len(envs), 3.8), squeeze=False)
for ax, env in zip(axes[0], envs, strict=True):
    plot_returns(out / "runs", frame, env, ax=ax)
    ax.set_title(f"this run: {env}, N=3, {episodes} episodes" + (" (quick)" if quick_mode() else ""))
plt.tight_layout()
plt.show()
own = summary.set_index(["env", "algo"])
first = frame.set_index(["env", "algo"]).loc[("spread", "atma"), "first_return"]
headline(f"Eqs. 15-16 equal torch's scaled dot-product attention: {same_as_sdpa}; permutation-equivariant: "
         f"{invariant}. This run's ATMA on spread went from {float(first.mean()):.2f} (first tenth) to "
         f"{own.loc[('spread', 'atma'), 'final_return']:.2f} (last tenth) per agent in {episodes} episodes; "
         f"random: {own.loc[('spread', 'random'), 'final_return']:.2f}")
summary.round(2)

# %% [markdown]
# ### The full run (shipped)
#
# The grid above is this notebook's own run (in quick mode a smoke run, too short for any learning). The full
# Figs 11-13 grid, 5,000 episodes and ten seeds per algorithm and task, was measured by the command in the
# caption. `maddpg_sched` is MADDPG on ATMA's update schedule (one shared minibatch, ATMA's batch size), so the
# grid separates what the schedule gives from what the attention gives and shipped by `bnrl bench marl --ship` (`data/results/marl_curves.csv` and `marl_summary.csv`).

# %% tags=["main-figure"]
full_curves, meta = load_shipped("marl_curves")
full_summary, _ = load_shipped("marl_summary")
fig, axes = plt.subplots(1, 3, figsize=(16, 3.8))
for ax, (env, fig_no) in zip(axes, [("spread", 11), ("line", 12), ("formation", 13)], strict=True):
    plot_curve_frame(full_curves, env, ax=ax, title=f"full run: {env}, N=3 (Fig {fig_no})")
fig.text(0.01, -0.1, shipped_label(meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
full_summary.round(2)

# %%
final = full_summary.set_index(["env", "algo"])
faster = {env: final.loc[(env, "atma"), "episodes_to_maddpg_final"] for env in ("spread", "line", "formation")}
seeds = int(final["seeds"].min())
headline(f"Full run (5,000 episodes, {seeds} seeds): final return ATMA vs MADDPG "
         + ", ".join(f"{env} {final.loc[(env, 'atma'), 'final_return']:.2f} vs "
                     f"{final.loc[(env, 'maddpg'), 'final_return']:.2f}" for env in ("spread", "line", "formation")))
for env, fig_no in (("spread", 11), ("line", 12), ("formation", 13)):
    claim(f"Fig {fig_no}: ATMA converges faster than MADDPG on {env} (and, on spread, to a better return)",
          f"final return ATMA {final.loc[(env, 'atma'), 'final_return']:.2f} ± "
          f"{final.loc[(env, 'atma'), 'final_return_sd']:.2f} vs MADDPG {final.loc[(env, 'maddpg'), 'final_return']:.2f}"
          f" ± {final.loc[(env, 'maddpg'), 'final_return_sd']:.2f}; ATMA's seed-mean curve reaches MADDPG's final "
          f"return at episode {faster[env]:.0f}" if faster[env] == faster[env] else
          f"final return ATMA {final.loc[(env, 'atma'), 'final_return']:.2f} vs MADDPG "
          f"{final.loc[(env, 'maddpg'), 'final_return']:.2f}; ATMA's curve never reaches MADDPG's final return",
          where=meta["command"].split(" --out")[0] + " --ship")
for env in ("spread", "line", "formation"):
    atma, sched = final.loc[(env, "atma")], final.loc[(env, "maddpg_sched")]
    claim(f"Sec 3.3: the attention, not only the training schedule, is what lifts ATMA on {env}",
          f"ATMA {atma['final_return']:.2f} [{atma['final_return_ci_low']:.2f}, {atma['final_return_ci_high']:.2f}]"
          f" vs MADDPG on ATMA's schedule {sched['final_return']:.2f} [{sched['final_return_ci_low']:.2f}, "
          f"{sched['final_return_ci_high']:.2f}] (95% intervals over {seeds} seeds)",
          where=meta["command"].split(" --out")[0] + " --ship")

# %% [markdown]
# ## 5. A rendered rollout of this run's trained ATMA policy on spread

# %%
policy, _, _ = load_atma_policy(run_dir(out / "runs", "atma", "spread", 3, 0))
positions = record_rollout("spread", lambda obs: policy(obs).argmax(-1).numpy(), n_agents=3, seed=7)
plot_rollout(positions, title=f"ATMA on spread after {episodes} training episodes (greedy actions)")
plt.show()

# %% [markdown]
# ## 6. Transfer to larger teams (beyond the paper)
#
# The paper motivates attention by team-size independence but does not test it. ATMA trained with three
# agents runs unchanged with four, five and six on line and formation (their observations have the same
# length at every size; spread's grow with N, so an agent-level spread policy cannot be reused as it is:
# section 7 moves spread with entity-wise attention). The grid above
# also trained ATMA at each of those sizes, the column to compare with. The table drawn is the shipped one
# (`bnrl bench marl --transfer 4,5,6 --ship`: 5,000 training episodes at every size, 100 evaluation
# episodes); a full run of this notebook draws its own beside it.

# %%
shipped_transfer, transfer_meta = load_shipped("marl_transfer")
tables = {"shipped full run": shipped_transfer}
if sizes:
    tables["this run"] = pd.concat([transfer_table(out / "runs", env, sizes) for env in ("line", "formation")],
                                   ignore_index=True)
columns = ["atma_transferred", "atma_trained_at_n", "random"]
fig, axes = plt.subplots(len(tables), 2, figsize=(11, 3.2 * len(tables)), squeeze=False)
for row, (label, table) in zip(axes, tables.items(), strict=True):
    for ax, (env, part) in zip(row, table.groupby("env"), strict=True):
        part.plot(x="n_agents", y=columns, marker="o", ax=ax, title=f"{label}: {env}")
        ax.set_ylabel("return per agent")
fig.text(0.01, -0.06, shipped_label(transfer_meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
moved = shipped_transfer[shipped_transfer.n_agents != 3]
gap = moved.assign(closed=(moved.atma_transferred - moved.random) / (moved.atma_trained_at_n - moved.random))
claim("Sec 3.3: concatenation 'can only be applied in an environment with a fixed number of agents'; "
      "attention without positional encoding removes that limit",
      "ATMA trained at N=3, run at N=4-6 without retraining, closes this share of the gap from random to ATMA "
      "trained at that N: " + "; ".join(f"{r.env} N={r.n_agents} {r.closed:.0%}" for r in gap.itertuples()),
      where=transfer_meta["command"].split(" --out")[0] + " --ship")
shipped_transfer.round(2)

# %% [markdown]
# ## 7. Spread at other team sizes: entity-wise attention
#
# With `ATMAConfig(attention="entity")` each agent's observation is split into entity tokens (itself, every
# landmark, every other agent, each with its type; `bnrl.marl.entities`) and eqs. 15-17 run over agent $i$'s
# tokens with its self token as the query, so no actor weight depends on N and a spread policy trained with
# three agents runs with four, five or six. The critic, used only in training, is by default the agent-level
# one on the flat observations (`entity_critic="agent"`): an entity critic that summarises each agent's
# tokens on its own cannot tell which landmark in one agent's view is which in another's, and on spread runs
# with it learnt less (`entity_critic="entity"` keeps it, a critic that also runs at any N). The plot is the
# shipped study (`bnrl bench marl_transfer --ship`: every run 3,000 training episodes, each point
# 100 evaluation episodes in the batched worlds): entity ATMA trained at N=3 and run at N, beside entity and
# agent-level ATMA trained at that N, and random; bars span the seeds. Runs a study cut short lacks are left
# out, and the caption's note names them. A full run of this notebook adds its own one-seed study from the
# grid above.

# %%
spread_transfer, spread_meta = load_shipped(TRANSFER_SPREAD)
studies = {"shipped full run": spread_transfer}
if sizes:
    studies["this run"] = transfer_long(transfer_table(out / "runs", "spread", sizes,
                                                       algos=("atma_entity", "atma_agent")), seed=0)
fig, axes = plt.subplots(1, len(studies), figsize=(6.5 * len(studies), 4.2), squeeze=False)
for ax, (label, study) in zip(axes[0], studies.items(), strict=True):
    plot_transfer(study, ax=ax, title=f"{label}: spread, entity ATMA trained at N=3, run at N")
fig.text(0.01, -0.1, shipped_label(spread_meta) + (f"; {spread_meta['note']}" if "note" in spread_meta else ""),
         fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
claim("Sec 3.3: attention without positional encoding lets one policy serve any team size (spread, whose "
      "observations grow with N, needs entity tokens for it)",
      "return per agent on spread, seed mean: " + describe_transfer(spread_transfer),
      where=spread_meta["command"])
summarize_transfer(spread_transfer).round(2)
