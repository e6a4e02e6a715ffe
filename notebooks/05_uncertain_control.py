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
# # 05 · Control in an uncertain environment (paper Sec 3.4, Steps 1-8)
#
# Sec 3.4 models the "unknown environmental parameters" with a prior, learns their posterior from what the
# agents observe, and lets the Bayesian network that holds them take part in the decisions. bnrl's reading
# (the paper names no task): spread with faulty actuators. Every step, agent $i$'s move is executed as its
# mirror image (left $\leftrightarrow$ right, down $\leftrightarrow$ up) with a probability $p_i$ the agents
# do not know. The network is $A_i \to M_i$ per agent (commanded move $\to$ executed move, Step 1); its CPTs
# get Dirichlet priors and are updated after every episode (Steps 6-7); and each agent commands the move
# $c$ that maximises $P(M_i = m \mid do(A_i = c))$ for the move $m$ the team policy wants (Step 8).

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.control import CONTROLLERS, learn_wiring, run_control, run_control_result
from bnrl.envs.mpe import stack_obs
from bnrl.envs.uncertain import make_faulty_env, observed_moves
from bnrl.experiments.control import run_control_benchmark
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.marl.atma import ATMAConfig, train
from bnrl.plots import draw_scored_arcs
from bnrl.report import claim, headline
from bnrl.widgets import WhatIfPanel

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. The uncertain environment
#
# `make_faulty_env` wraps mpe2's `ParallelEnv`. The controllers never see which move was executed: they read
# it off the observed velocity (`observed_moves`), and leave out the steps where a collision's contact force
# hides it. Here every agent commands "left" and we count what its actuator did.

# %%
env = make_faulty_env("spread", 3, fault_prob=[0.0, 0.5, 0.9])
agents = env.possible_agents
obs, _ = env.reset(seed=0)
counts = np.zeros((3, 5), dtype=int)
for _ in range(scaled(full=200, quick=40)):
    if not env.agents:
        obs, _ = env.reset()
    before = stack_obs(obs, agents)
    obs, _, _, _, infos = env.step({a: 1 for a in agents})
    if obs:
        seen = observed_moves(before, stack_obs(obs, agents))
        for i, m in enumerate(seen):
            if m >= 0:
                counts[i, m] += 1
pd.DataFrame(counts, index=[f"{a} (p={p})" for a, p in zip(agents, [0.0, 0.5, 0.9], strict=True)],
             columns=["no-op", "left", "right", "down", "up"])

# %% [markdown]
# ## 2. One run of the loop
#
# The team policy is the scripted `landmark_policy` here (agent $i$ heads for landmark $i$); section 5 uses
# a trained ATMA actor. With $p = (0.1, 0.5, 0.9)$ the posterior must learn three different actuators.

# %%
faults = (0.1, 0.5, 0.9)
run = run_control_result(fault_prob=faults, episodes=scaled(full=200, quick=30), seed=0)
frame = run.frame
fig, axes = plt.subplots(1, 2, figsize=(13, 3.5))
for i, (a, p) in enumerate(zip(agents, faults, strict=True)):
    axes[0].plot(frame.episode, frame[f"fault_mean_{a}"], color=f"C{i}", label=f"{a}, true p = {p}")
    axes[0].fill_between(frame.episode, frame[f"fault_lower_{a}"], frame[f"fault_upper_{a}"], color=f"C{i}", alpha=0.2)
    axes[0].axhline(p, color=f"C{i}", ls=":")
axes[0].set(xlabel="episode", ylabel="posterior fault probability (90% interval)", ylim=(0, 1))
axes[0].legend(fontsize=8)
axes[1].plot(frame.episode, frame["on_target"])
axes[1].set(xlabel="episode", ylabel="share of moves executed as wanted", ylim=(0, 1))
plt.tight_layout()
plt.show()

# %% [markdown]
# Step 7's network is a pgmpy model with CPT posteriors: prior and posterior of agent 2's actuator, and the
# what-if query "if agent 2 commands *left*, where does it go?" with its credible interval.

# %%
run.posterior.plot_cpt(f"M_{agents[2]}")
plt.show()
run.posterior.query([f"M_{agents[2]}"], do={f"A_{agents[2]}": 1}, samples=scaled(full=1000, quick=200))

# %% [markdown]
# The same question, interactive (live in JupyterLab, `make lab`): pick an agent's commanded move, observed
# or set, and read the executed move's posterior with its interval. Driven from code below: agent 2
# commanding *left* (state 1).

# %%
panel = WhatIfPanel(run.posterior, target=f"M_{agents[2]}", variables=[f"A_{agents[2]}", f"M_{agents[2]}"],
                    samples=scaled(full=1000, quick=200))
display(panel.widget)
panel.modes[f"A_{agents[2]}"].value = "do"
panel.states[f"A_{agents[2]}"].value = "1"
panel.answer.round(3)

# %% [markdown]
# ## 3. The network's controllers against their peers
#
# `thompson` (the default) commands by one posterior draw of the CPTs per episode, `posterior` by the
# posterior mean; `none` commands what the policy wants, and `oracle` knows the true $p_i$. The same seeds
# drive every controller. The posterior-mean controller can lock itself out: a move it never commanded keeps
# its flat prior and loses to the mirrored command for good (at $p = 0.3$ it did worse than no correction in
# the benchmark); posterior sampling keeps trying it.

# %%
curves = {c: run_control(controller=c, fault_prob=faults, episodes=scaled(full=200, quick=30), seed=0)
          for c in CONTROLLERS}
for c, f in curves.items():
    plt.plot(f.episode, f["return"].rolling(10, min_periods=1).mean(), label=c)
plt.xlabel("episode")
plt.ylabel("return (10-episode mean)")
plt.legend()
plt.show()

# %% [markdown]
# ## 4. Steps 2-4 on the loop's data: learning the wiring
#
# The network above takes $A_i \to M_i$ as given. Steps 2-4 learn a structure from observation data with the
# paper's RL search and a linear model: here RLSS_P (eq. 11, order-search step) over every agent's commanded
# and executed unit accelerations, collected by the run of section 2. A mirror fault of probability $p$ gives
# a command the linear effect $1 - 2p$ on its own axis: $+0.8$ for agent 0, none for agent 1 (no command
# helps it on average), $-0.8$ for agent 2. Arcs are coloured by their coefficient; the weak arcs that the
# time-correlated data leave (below 0.3, Sec 4.2's threshold) are dropped and listed.

# %%
wiring = learn_wiring(run.transitions, n_iterations=scaled(full=2000, quick=100), seed=0)
arcs = pd.DataFrame([(u, v, d["weight"]) for u, v, d in wiring.edges(data=True)],
                    columns=["parent", "child", "score"])
draw_scored_arcs(wiring, arcs, title="learnt actuator wiring", label="coefficient (+: forwards, -: mirrored)")
plt.show()
print("dropped as weak:", wiring.graph["dropped"], " reversed (commands are interventions):",
      wiring.graph["reversed"])
arcs

# %% [markdown]
# ## 5. With a trained ATMA team
#
# ATMA is trained on the fault-free task (notebook 06), then runs in the faulty one under each controller.
# Quick mode trains only a few episodes, so its policy is weak; the benchmark (`python
# benchmarks/bench_control.py`) uses 5,000 episodes and 3 seeds.

# %%
out = Path(tempfile.mkdtemp(prefix="bnrl-control-"))
train(ATMAConfig(env="spread", episodes=scaled(full=3000, quick=20), max_cycles=25, seed=0,
                 out=str(out / "atma"), progress=False))
_, summary = run_control_benchmark(out, ["landmark", str(out / "atma")],
                                   faults=["0.9", "mixed"], seeds=[0], episodes=scaled(full=200, quick=15),
                                   jobs=1, progress=False)
summary["policy"] = summary["policy"].map(lambda p: "atma" if "atma" in p else p)
summary[["policy", "fault", "controller", "return_tail", "on_target", "gap_closed", "fault_abs_error"]]

# %%
pivot = summary.pivot_table(index=["policy", "fault"], columns="controller", values="return_tail")
pivot[list(CONTROLLERS)].plot.barh(figsize=(7, 3.5))
plt.xlabel("mean return, last episodes")
plt.title(f"this notebook's {'smoke ' if quick_mode() else ''}run: 1 seed, ATMA trained "
          f"{scaled(full=3000, quick=20)} episodes")
plt.show()

# %% [markdown]
# ### The full run (shipped)
#
# `bnrl bench control --ship`: both policies (the scripted landmark team and ATMA trained 5,000 episodes),
# every fault setting, three seeds, 200 episodes per loop. The share of the gap between no correction and the
# oracle that a controller closes is 1 at the oracle's return and 0 at no correction's (empty where faults
# cost nothing: at $p \le 0.3$ a mirrored move is rarer than the intended one, so no correction is already
# optimal).

# %% tags=["main-figure"]
full, meta = load_shipped("control_summary")
fig, axes = plt.subplots(1, 2, figsize=(14, 3.8), sharex=True)
for ax, (policy, part) in zip(axes, full.groupby("policy", sort=False), strict=True):
    table = part.pivot(index="fault", columns="controller", values="return_tail")[list(CONTROLLERS)]
    table.plot.bar(ax=ax, rot=0, title=f"full run, {policy} team: mean return over the last episodes")
    ax.set_xlabel("fault probability p (mixed: one per agent)")
    ax.set_ylabel("return per agent")
fig.text(0.01, -0.1, shipped_label(meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
closed = full[full.controller == "thompson"].dropna(subset=["gap_closed"])
closed[["policy", "fault", "gap_closed", "fault_abs_error", "regret_per_episode"]].round(3)

# %%
worst = closed.gap_closed.min()
headline(f"Full run: Thompson sampling over the actuator network's CPT posterior closes {worst:.0%} to "
         f"{closed.gap_closed.max():.0%} of the gap from no correction to the oracle wherever faults matter, for "
         f"the scripted team and for ATMA")
claim("Sec 3.4: the BN's probability inference, updated from the collected data (Steps 6-8), lets the agents act "
      "well in an uncertain environment",
      f"faulty-actuator spread, {len(closed)} (policy, fault) settings where faults cost return: the Thompson "
      f"controller's return is the oracle's within {closed.regret_per_episode.abs().max():.2f} per episode "
      f"(share of the gap closed {worst:.2f}-{closed.gap_closed.max():.2f}); no correction loses up to "
      f"{(full[full.controller == 'oracle'].return_tail.to_numpy() - full[full.controller == 'none'].return_tail.to_numpy()).max():.1f}",
      where=meta["command"].split(" --out")[0] + " --ship")

# %% [markdown]
# Not in this loop yet: feeding the learnt wiring (section 4) back into the decision network (the loop keeps
# $A_i \to M_i$, which the CPTs can fit whatever the wiring), and updating the policy itself from the
# network (Step 6's "structure or parameters ... according to the reward" is read as the parameters only).
