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
# # 10 · Beliefs in the loop: hidden factors and the network's posterior as a policy input (Sec 3.4)
#
# Sec 3.4 feeds "the probability inference and uncertainty information provided by BN" to the actor-critic,
# aggregated by attention (Steps 5 and 8). Notebook 05 learnt one fault probability per actuator, fixed over
# the run. Here the fault is a **hidden factor drawn anew every episode**: each agent's probability $p_i$ that
# its move is mirrored comes from a Beta prior, so nothing learnt across episodes says what this episode's
# actuator does. What the agents can do is infer it within the episode: the network $p_i \to F_{i,t}$ (one
# fault coin per step) has the exact conjugate posterior $p_i \mid \text{data} \sim \mathrm{Beta}(a +
# \text{faults}, b + \text{clean steps})$, the moves read off the observed velocities. Its summary, the
# **belief vector**, is appended to each agent's observation: $(2\,P(p_i > 1/2 \mid \text{data}) - 1,\;
# \mathrm{sd}/\mathrm{sd}_\text{prior})$ (`bnrl.envs.beliefs.SUMMARY = "decision"`). The first number is
# the posterior mass on the event that decides the command (mirror it or not), centred so that its sign is the
# decision; the second says how sure that is. The oracle reads the summary's limit, $(\mathrm{sign}(2p_i - 1), 0)$.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.control.beliefs import belief_trace, calibration, run_beliefs_control
from bnrl.envs.hidden import PRIORS
from bnrl.errors import BnrlError
from bnrl.experiments.beliefs import (
    VARIANTS,
    gap_table,
    reported_gaps,
    run_beliefs_benchmark,
    schedule_gaps,
    scripted_gaps,
)
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.report import claim, headline

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. The priors
#
# Two documented priors (`bnrl.envs.hidden.PRIORS`). Under both the best command flips with the factor:
# above $p = 1/2$ an agent should command the mirror of the move it wants.

# %%
grid = np.linspace(0.005, 0.995, 200)
for name, prior in PRIORS.items():
    plt.plot(grid, prior.dist().pdf(grid), label=f"{name}: {prior.description.split(':')[0]}")
plt.axvline(0.5, color="grey", ls=":")
plt.xlabel("fault probability p (drawn per agent and episode)")
plt.ylabel("prior density")
plt.ylim(0, 4)
plt.legend(fontsize=8)
plt.show()
for name, prior in PRIORS.items():
    print(f"{name}: {prior.description}")

# %% [markdown]
# ## 2. The beliefs over one episode, against the hidden truth
#
# The scripted landmark team on spread, true factors $p = (0.1, 0.5, 0.9)$ set by intervention. The bands are
# the 90% credible intervals after each step.

# %%
truth = [0.1, 0.5, 0.9]
trace = belief_trace("landmark", "bimodal", factors=truth, seed=0)
for i, part in trace.groupby("agent"):
    plt.plot(part.step, part["mean"], color=f"C{i}", label=f"agent_{i}, true p = {truth[i]}")
    plt.fill_between(part.step, part.lower, part.upper, color=f"C{i}", alpha=0.2)
    plt.axhline(truth[i], color=f"C{i}", ls=":")
plt.xlabel("step of the episode")
plt.ylabel("posterior fault probability (90% interval)")
plt.ylim(0, 1)
plt.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## 3. Calibration
#
# Over many episodes with factors drawn from the prior: the share of agents whose 90% interval holds the true
# factor (it should stay near 0.9 at every step, since the posterior is exact), and how the intervals narrow
# as evidence arrives within the episode.

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
for name in PRIORS:
    cal = calibration(name, episodes=scaled(full=512, quick=64), seed=0)
    axes[0].plot(cal.step, cal.coverage, label=name)
    axes[1].plot(cal.step, cal.width, label=name)
axes[0].axhline(0.9, color="grey", ls=":")
axes[0].set(xlabel="step", ylabel="coverage of the 90% intervals", ylim=(0.6, 1))
axes[1].set(xlabel="step", ylabel="mean interval width", ylim=(0, 1))
axes[0].legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4. Every variant, same budget and seeds
#
# `beliefs`: ATMA reading the belief vector (each agent's token in the attention is its observation plus its
# belief, so the attention aggregates the beliefs with the rest). `none`: ATMA without. `oracle`: ATMA given
# the true $p$. `maddpg_beliefs`: MADDPG with the beliefs. `thompson_commands`: notebook 05's Thompson command
# correction, which learns across episodes, on plain ATMA. Quick mode trains a few episodes only: a smoke run.

# %%
out = Path(tempfile.mkdtemp(prefix="bnrl-beliefs-"))
episodes = scaled(full=1000, quick=32)
summary, gaps = run_beliefs_benchmark(out, priors=["bimodal"], seeds=[0], episodes=episodes, jobs=1,
                                      progress=False, calibration_episodes=scaled(full=64, quick=16))
curves = pd.read_csv(out / "curves.csv")
for v in VARIANTS:
    c = curves[curves.variant == v]
    plt.plot(c.episode, c["return"], label=v)
plt.xlabel("episode")
plt.ylabel("return per agent (rolling mean)")
plt.title(f"this notebook's {'smoke ' if quick_mode() else ''}run: bimodal prior, 1 seed, {episodes} episodes")
plt.legend(fontsize=8)
plt.show()
gaps.T

# %% [markdown]
# ### The full run (shipped, when there is one)
#
# `bnrl bench beliefs --ship` writes the seed-mean curves (band: min to max over seeds) and the summary.
#
# What the belief summary changed (3,000 episodes, seeds 0-2, the same `none` runs as peers): with the
# posterior's mean and sd as the belief vector, ATMA closed 34% of the none-to-oracle gap on the bimodal prior
# and 17% on the skewed one; with the `decision` summary 93% on bimodal (88%, 89%, 106%) and 43% on skewed.
#
# **The skewed prior, and the curriculum.** Trained on skewed episodes alone, the belief-fed policy did not use
# its belief: under `do(p = 1)` (every actuator always mirrored, 50 episodes) the seed-0 policy's return fell
# to -38 per agent (-44 in the earlier run), the oracle's to -25.5 only. Mirrored actuators are a quarter of
# the skewed episodes and the belief says so only after a few steps, so reading it is rarely worth learning;
# the oracle's feature is clean from the first step. A policy trained on bimodal alone does flip, but run on
# skewed episodes it did no better than the skewed-trained one. The fix is a curriculum over the hidden factor's
# prior (`hidden_warmup` of ATMA and MADDPG, `bnrl bench beliefs --warmup`, default the first third of the
# episodes): every trained variant first trains on bimodal episodes, where the factor decides the command in
# half of them, then on its own prior, on which the whole final window lies. On bimodal it changes nothing. The
# seed-0 belief policy so trained keeps a return of -22.3 under `do(p = 1)`.
#
# The curriculum also changed the peers, for the worse: on skewed, `none` fell from -22.8 to -24.0 and the
# oracle from -20.9 to -21.9 (same code, same seeds, a run with `--warmup 0` beside it), so the curriculum's own
# run would flatter the beliefs (115% of its gap). The figure reported is therefore the curriculum's beliefs
# against the peers trained without it: 65% of the gap (53%, 79%, 59% per seed; gap 1.91 per agent), against
# 42% for the beliefs trained without it (34%, 45%, 46%). The curriculum's beliefs were ahead of the plain ones
# on every seed (-21.5 against -22.0 per agent). The 90% belief intervals cover 90% of the true factors on
# skewed, as on bimodal.

# %%
try:
    full, meta = load_shipped("beliefs_curves")
except BnrlError as err:  # no shipped run yet: say so and go on
    print(f"no shipped full run: {err}")
else:
    fig, axes = plt.subplots(1, full.prior.nunique(), figsize=(13, 3.8), squeeze=False)
    for ax, (prior, part) in zip(axes[0], full.groupby("prior", sort=False), strict=True):
        for v, c in part.groupby("variant", sort=False):
            ax.plot(c.episode, c["mean"], label=v)
            ax.fill_between(c.episode, c["min"], c["max"], alpha=0.15)
        ax.set(title=f"full run, {prior} prior", xlabel="episode", ylabel="return per agent (rolling mean)")
    axes[0][0].legend(fontsize=8)
    fig.text(0.01, -0.1, shipped_label(meta), fontsize=8, wrap=True)
    plt.tight_layout()
    plt.show()
    full_summary = load_shipped("beliefs_summary")[0]
    display(gap_table(full_summary).T)
    try:  # the same benchmark without the curriculum: the peers the beliefs are measured against
        plain = load_shipped("beliefs_nowarmup_summary")[0]
    except BnrlError as err:
        print(f"no shipped run without the curriculum: {err}")
        plain = None
    else:
        display(schedule_gaps(full_summary, plain))
    full_gaps = reported_gaps(full_summary, plain)
    display(full_gaps)
    parts = [f"{r.prior}: gap {r.gap:.2f}, beliefs close {r.closed:.0%} ({r.closed_per_seed}; peers: {r.peers})"
             for r in full_gaps.itertuples()]
    headline(f"Full run: ATMA reading the exact posterior of per-episode hidden faults, against ATMA without it "
             f"and ATMA given the truth ({'; '.join(parts)}); target 50% met on "
             f"{int(full_gaps.target_met.sum())} of {len(full_gaps)} priors")
    claim("Sec 3.4 Steps 5 and 8: the BN's probability inference and uncertainty information, aggregated by the "
          "attention of the actor-critic, lets the agents act well in an uncertain environment",
          "; ".join(parts) + f" (share of the none-to-oracle gap; {meta['command'].split('--episodes ')[-1].split()[0]}"
          " training episodes)", where=meta["command"].split(" --out")[0] + " --ship")

# %% [markdown]
# ### Do the beliefs carry what the decision needs? The scripted team, no training
#
# The landmark team without beliefs, with them (Step 8 on the belief: command the mirror of the wanted move
# when the posterior puts more than half its mass above $p = 1/2$) and with the true factors, on the same
# episodes. Where this closes
# most of the gap and trained ATMA does not, the information is in the belief vector and what is missing is
# the training it takes the attention policy to learn to use it.

# %%
scripted = scripted_gaps(list(PRIORS), episodes=scaled(full=200, quick=6))
scripted.set_index("prior")[["return_none", "return_beliefs", "return_oracle"]].plot.barh(figsize=(7, 3))
plt.xlabel("return per agent, scripted landmark team")
plt.show()
scripted

# %% [markdown]
# ## 5. What if the hidden factor were fixed? An intervention on $p$
#
# `do(p = 0)` (healthy actuators) against `do(p = 1)` (always mirrored), the same episodes otherwise. A
# belief-fed policy must change its behaviour: once its belief says "mirrored", it commands *away* from the
# landmark it wants to reach. `toward` is the share of its commands that point toward the nearest landmark.
# Shown for the scripted belief-fed team (Step 8 on the belief: command the mirror when the posterior says
# the mirror is the better bet), the scripted team without beliefs, and the ATMA trained with beliefs above
# (weak in quick mode).

# %%
policies = {"belief_landmark": "belief_landmark", "landmark": "landmark",
            "atma beliefs": str(out / "runs" / "beliefs_bimodal_s0")}
rows = []
for label, policy in policies.items():
    for p in (0.0, 1.0):
        f = run_beliefs_control(policy, "bimodal", episodes=scaled(full=50, quick=6), seed=1, factors=[p, p, p])
        rows.append({"policy": label, "do(p)": p, "toward": f.toward.mean(), "return": f["return"].mean()})
whatif = pd.DataFrame(rows)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
for ax, col in zip(axes, ["toward", "return"], strict=True):
    whatif.pivot(index="policy", columns="do(p)", values=col).plot.barh(ax=ax)
    ax.set_xlabel({"toward": "share of commands toward the nearest landmark", "return": "return per agent"}[col])
plt.tight_layout()
plt.show()
whatif
