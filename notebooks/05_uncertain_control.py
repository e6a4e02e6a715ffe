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
# Quick mode trains only a few episodes, so its policy is weak; the benchmark (`bnrl bench control`) uses
# 5,000 episodes and 3 seeds.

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
# ## 6. Step 6's structure updates: a coupled wiring
#
# With a faulty actuator the network $A_i \to M_i$ is right and only its CPTs are unknown. A *wiring* makes
# the structure unknown too: agent $i$ is moved by agent $j$'s command, through a signed swap of the axes
# (`bnrl.envs.wirings`). The `coupled` wiring below permutes the agents and swaps or flips the axes; a 0.1
# mirror fault sits on top. No per-agent correction can help here: agent $i$'s own command does nothing to
# agent $i$.
#
# The loop of `bnrl.control.coupled` starts from $A_i \to M_i$ and, every $K$ episodes, re-learns the wiring
# with RLSS_P on all its readable transitions (Steps 2-4), rebuilds the decision network from the learnt
# graph, refits its Dirichlet CPTs, and decides jointly (Step 8): for the team's desired joint move $m$ it
# commands $\arg\max_a P(M = m \mid do(A = a))$, a MAP query (pgmpy variable elimination) over the decision
# network with the commands as uniform roots.

# %%
from bnrl.control.coupled import COUPLED_CONTROLLERS, run_coupled  # noqa: E402
from bnrl.control.coupled_plots import draw_wiring, plot_shd_curves  # noqa: E402
from bnrl.envs.wirings import WIRINGS, describe, named_wiring  # noqa: E402

pd.DataFrame({name: describe(named_wiring(name, 3)) for name in WIRINGS}).T

# %%
coupled_kw = dict(wiring="coupled", fault_prob=0.1, episodes=scaled(full=50, quick=6),
                  relearn_every=scaled(full=5, quick=3), n_iterations=scaled(full=200, quick=30),
                  max_cycles=scaled(full=25, quick=15), seed=0)
shown_rules = COUPLED_CONTROLLERS if not quick_mode() else ("learnt", "uncoupled", "oracle")
coupled = {c: run_coupled(controller=c, **coupled_kw) for c in shown_rules}
learnt = coupled["learnt"]
shown = sorted(learnt.graphs)[:3]
fig, axes = plt.subplots(1, len(shown) + 1, figsize=(4 * (len(shown) + 1), 5))
for ax, ep in zip(axes, shown, strict=False):
    draw_wiring(learnt.graphs[ep], learnt.truth, ax=ax,
                title=f"learnt after episode {ep + 1}: SHD {learnt.frame.shd[ep]:.0f}")
draw_wiring(learnt.truth, learnt.truth, ax=axes[-1], title="true wiring (green dashed: sign flip)")
plt.tight_layout()
plt.show()

# %% [markdown]
# The learnt wiring's structural Hamming distance to the true one, episode by episode (12 at the start: the
# six arcs of $A_i \to M_i$'s accelerations are wrong and the six true ones missing), and the return of every
# decision rule on the same seeds: `learnt` (the above), `uncoupled` (the loop's $A_i \to M_i$, today's
# rule), `true_graph` (the true graph, CPTs learnt), `oracle` (true graph and CPTs) and `none`.

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 3.5))
plot_shd_curves(learnt.frame.assign(seed=0, episode=learnt.frame.episode + 1), ax=axes[0],
                title="this notebook's run")
for c, r in coupled.items():
    axes[1].plot(r.frame.episode + 1, r.frame["return"].rolling(5, min_periods=1).mean(), label=c)
axes[1].set(xlabel="episode", ylabel="return (5-episode mean)")
axes[1].legend(fontsize=8)
plt.tight_layout()
plt.show()
pd.DataFrame({c: {"return, all episodes": r.frame["return"].mean(), "moves as wanted, last 3": r.frame.on_target.tail(3).mean(),
                  "final SHD": r.frame.shd.iloc[-1]} for c, r in coupled.items()}).T.round(3)

# %% [markdown]
# ### The full run (shipped)
#
# `python benchmarks/bench_wiring.py --ship`: five seeds, 50 episodes, a re-learn every 5 episodes (RLSS_P,
# 200 iterations), the same five decision rules.

# %%
wiring_summary, wiring_meta = load_shipped("wiring_summary")
wiring_curves, _ = load_shipped("wiring_curves")
fig, axes = plt.subplots(1, 2, figsize=(13, 3.5))
plot_shd_curves(wiring_curves[wiring_curves.controller == "learnt"], ax=axes[0], title="full run: learnt wiring")
for c, part in wiring_curves.groupby("controller", sort=False):
    mean = part.groupby("episode")["return"].mean().rolling(5, min_periods=1).mean()
    axes[1].plot(mean.index, mean.to_numpy(), label=c)
axes[1].set(xlabel="episode", ylabel="return (mean over seeds, 5-episode mean)", title="full run")
axes[1].legend(fontsize=8)
fig.text(0.01, -0.1, shipped_label(wiring_meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()
wiring_summary[["controller", "return_all", "return_tail", "gap_closed", "gap_closed_all", "final_shd",
                "shd_zero_at_per_seed", "seeds_reaching_0"]].round(3)

# %%
row = wiring_summary.set_index("controller").loc["learnt"]
headline(f"Full run, coupled wiring: the learnt wiring's SHD reached 0 on {int(row.seeds_reaching_0)} of "
         f"{int(row.seeds)} seeds (after episodes {row.shd_zero_at_per_seed}); the joint decision over it closes "
         f"{row.gap_closed:.0%} of the gap from the uncoupled rule to the oracle over the last episodes")
claim("Sec 3.4 Step 6: the agents continuously update the structure of the Bayesian network (bnrl's target: "
      "SHD 0 within 50 episodes on a coupled wiring)",
      f"SHD 0 after episodes {row.shd_zero_at_per_seed} (seeds {wiring_summary.seeds.max()}); final SHD "
      f"{row.final_shd:.1f}; return closes {row.gap_closed:.0%} of the uncoupled-to-oracle gap (last episodes), "
      f"{row.gap_closed_all:.0%} over all episodes",
      where=wiring_meta["command"] + " --ship")

# %% [markdown]
# ## 7. A wiring that changes within the run
#
# At episode `switch_at` the team is rewired by intervention (`reset(options={"wiring": ...})`): here from
# `coupled` to `mirrored`, so the cross-agent arcs vanish and every agent is moved by its own command again.
# With `detect=True` the loop scores every episode's moves under its current decision network (the surprise,
# nats per readable step: `episode_surprise`); a jump of `detect_margin` (1 nat) over the recent level is taken
# as a new wiring, the transitions from before are forgotten and the structure is re-learnt at once. Without
# it the loop keeps re-learning on old and new data mixed.

# %%
switch_kw = dict(wiring="coupled", switch_to="mirrored", switch_at=scaled(full=20, quick=4),
                 episodes=scaled(full=40, quick=9), relearn_every=scaled(full=5, quick=2),
                 n_iterations=scaled(full=200, quick=30), max_cycles=scaled(full=25, quick=20), seed=1)
switched = {f"learnt, detect={d}": run_coupled(controller="learnt", detect=d, **switch_kw).frame
            for d in (True, False)}
fig, axes = plt.subplots(1, 2, figsize=(13, 3.5))
for label, f in switched.items():
    axes[0].plot(f.episode + 1, f.shd, marker=".", label=label)
    axes[1].plot(f.episode + 1, f.surprise, marker=".", label=label)
on = switched["learnt, detect=True"]
for ax in axes:
    ax.axvline(switch_kw["switch_at"] + 1, color="grey", ls=":", label="rewired")
axes[1].scatter(on.episode[on.detected] + 1, on.surprise[on.detected], s=120, facecolors="none",
                edgecolors="red", label="change detected")
axes[0].set(xlabel="episode", ylabel="SHD to the wiring of the time")
axes[1].set(xlabel="episode", ylabel="surprise (nats per readable step)")
axes[1].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# Measured (`python benchmarks/bench_wiring.py --wiring coupled --switch-at 20 --switch-to mirrored
# --episodes 40 --seeds 0 1 2 --controllers learnt oracle --detect`, against the same command without
# `--detect`, `--out benchmarks/results/wiring_switch_nodetect`), 3 seeds, 40 episodes, rewired at episode 20,
# a re-learn every 5 episodes: with detection the change was caught in the first episode after it on every
# seed (one false alarm before it, on seed 2, cost nothing: the wiring was relearnt to SHD 0), and the SHD to
# the new wiring was 0 for good after 5, 10 and 5 episodes. The mean return per agent from the switch on was
# -19.7, against -16.2 for the oracle and -37.3 without detection, which never had the new wiring again
# within the run (final SHD 8, 7 and 6).
#
# Step 8 can also decide by expected utility (`decision="eu"`: the joint command of highest expected progress
# along every agent's wanted move, `expected_utility_command`) instead of the MAP joint move. On the `shared`
# wiring (agent 0's command moves agents 0 and 1), where the wanted joint move is often out of reach, it cut
# the learnt loop's regret to the oracle over 50 episodes from 1.35 to 0.98 per agent and episode (3 seeds),
# and changed nothing once the CPTs were learnt (last 10 episodes -20.19 against -20.18) or for the oracle.
# On the `coupled` wiring (`python benchmarks/bench_wiring.py --wiring coupled --seeds 0 1 2 --decision eu`,
# shipped as `data/results/wiring_eu_summary.csv`, against the same command with `--decision map`), the learnt
# wiring reached SHD 0 after 5, 5 and 10 episodes (MAP: 5, 10 and 5; target within 50), the learnt loop's
# regret was 1.94 per agent and episode against 2.38 under MAP (mean return -18.0 against -18.4), the
# true-graph loop's 0.91 against 0.73, and the last 10 episodes were the same under both rules (-15.47, as the
# oracle's): once the graph and its CPTs are learnt the two rules pick the same joint commands. The learnt
# loop's lower regret comes from seed 1 alone (mean return -18.3 against -20.3; on seeds 0 and 2 MAP was ahead
# by 0.2 and 0.4), where its graph was right after 5 episodes under EU and 10 under MAP: with 3 seeds, no
# difference between the rules is established on this wiring.
#
# Not in this loop yet: updating the policy itself from the network (Step 6's "according to the reward" is
# read as the network's structure and parameters; the team policy is fixed).
