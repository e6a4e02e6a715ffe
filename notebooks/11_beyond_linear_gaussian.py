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
# # 11 · Beyond linear-Gaussian data: an additive score and sparsity at large n
#
# The paper's eq. 11 scores a graph by linear regressions with Gaussian noise. Real mechanisms bend. This
# notebook (1) draws nonlinear additive-noise data as CAM and GraN-DAG do, (2) scores graphs with an
# additive spline model -- ridge B-splines per parent, Gaussian residuals, BIC's penalty on the smoother's
# effective degrees of freedom (`bnrl.scores.additive`) -- and compares it with eq. 11 and the peers, and
# (3) shows what happens to BIC's sparsity when the model is misspecified and `n` is large, and the held-out
# penalty multiplier of `bnrl.structure.sparsity`.

# %%
import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd

from bnrl.config import quick_mode, scaled
from bnrl.data.nonlinear import simulate_nonlinear_sem
from bnrl.experiments.nonlinear import (
    nonlinear_cell,
    plot_penalty_curve,
    plot_shd_bars,
    sparsity_case,
    summarise_nonlinear,
)
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.report import claim, headline
from bnrl.scores.additive import AdditiveScore

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. Nonlinear additive-noise data
#
# `make_nonlinear` draws an ER DAG and, per node, a mechanism: `"gp"` is CAM's sum of one GP draw per
# parent, `"gp_joint"` one GP draw on all parents, `"mlp"` GraN-DAG's random one-hidden-layer network.
# Below, one draw of each mechanism on the pair `X0 -> X1` (`simulate_nonlinear_sem`), with the ridge-spline
# fit the additive score makes and its effective degrees of freedom.

# %%
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
pair = nx.DiGraph([("X0", "X1")])
for ax, mech in zip(axes, ["gp", "gp_joint", "mlp"], strict=True):
    data = simulate_nonlinear_sem(pair, scaled(2000, 500), mechanism=mech, seed=4)
    parent, child = "X0", "X1"
    score = AdditiveScore(data)
    grid = pd.DataFrame({parent: np.linspace(data[parent].min(), data[parent].max(), 200)})
    ax.scatter(data[parent], data[child], s=4, alpha=0.3)
    ax.plot(grid[parent], score.predict(child, [parent], grid), color="tab:red", label="ridge-spline fit")
    rss, df = score.local_fit(child, [parent])
    ax.set_title(f"{mech}: {parent} -> {child} (df = {df:.1f})")
    ax.set_xlabel(parent)
    ax.set_ylabel(child)
    ax.legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 2. The additive score against eq. 11 and the peers
#
# A small run here (the order search under each score, DirectLiNGAM beside them), then the shipped full
# benchmark (`benchmarks/bench_nonlinear.py`): d = 10 and 20, GP and MLP mechanisms, beside DAGMA's
# nonlinear MLP, NOTEARS, PC with the kernel CI test and DirectLiNGAM. The dashed line is the empty graph's
# SHD: a method above it did worse than learning nothing.

# %%
d_small = scaled(10, 6)
cells = [{"method": m, "d": d_small, "mechanism": mech, "n": scaled(1000, 300), "seed": s}
         for mech in ["gp", "mlp"] for s in range(scaled(2, 1))
         for m in ["additive_obs", "eq11_obs", "directlingam"]]
small = summarise_nonlinear(pd.DataFrame([{**c, **nonlinear_cell(c)} for c in cells]))
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for ax, mech in zip(axes, ["gp", "mlp"], strict=True):
    plot_shd_bars(small, ax, d_small, mech)
fig.suptitle("this notebook's run")
plt.tight_layout()
plt.show()
small[["d", "mechanism", "method", "shd", "edges", "empty_shd", "seconds"]]

# %%
full, meta = load_shipped("nonlinear_summary")
fig, axes = plt.subplots(2, 2, figsize=(14, 9))
for ax, (d, mech) in zip(axes.ravel(), [(10, "gp"), (10, "mlp"), (20, "gp"), (20, "mlp")], strict=True):
    plot_shd_bars(full, ax, d, mech)
fig.suptitle(shipped_label(meta), fontsize=9)
plt.tight_layout()
plt.show()
full[["d", "mechanism", "method", "shd", "edges", "empty_shd", "seconds", "seeds", "best_peer_shd"]]

# %%
ours = full[full["method"] == "additive_obs"].set_index(["d", "mechanism"])
peer = full.set_index(["d", "mechanism"])["best_peer_shd"].groupby(level=[0, 1]).first()
ratio = ", ".join(f"d={d} {m}: {ours.loc[(d, m), 'shd']:.1f} vs {peer.loc[(d, m)]:.1f}" for d, m in ours.index)
headline(f"Additive spline score + order search, mean SHD vs the best peer's: {ratio}")
claim("(bnrl's target) SHD at or below the best nonlinear peer's", ratio, "data/results/nonlinear_summary.csv")

# %% [markdown]
# ## 3. Sparsity under misspecification at large n
#
# BIC charges `log m` per parameter; a misspecified model gains likelihood from extra parents at a rate
# that grows like `m`. Below, eq. 11's linear model on CAM-style GP data at `n = 50,000` (quick mode: 3,000):
# BIC's graph, the graph under the penalty multiplier chosen on held-out likelihood (one-standard-error
# rule, `bnrl.structure.sparsity.select_penalty`), the additive spline score's graph and the empty graph, with their
# edges and SHD; then the held-out curve that made the choice. The held-out rule only removes edges that do
# not help prediction: under misspecification some wrong edges do help, and only a better model (the
# spline score) removes those.

# %%
table, selection = sparsity_case(d=10, n=scaled(50000, 3000), mechanism="gp", edges_per_node=1.0, seed=0,
                                 restarts=scaled(2, 1), grid=(1, 2, 4, 8, 16, 32))
print(table.to_string(index=False))
fig, axes = plt.subplots(1, 2, figsize=(13, 4))
plot_penalty_curve(selection, axes[0])
axes[0].set_title("held-out choice of the penalty multiplier")
axes[1].bar(table["graph"], table["shd"], color=["tab:blue", "tab:orange", "tab:green", "tab:grey"])
axes[1].tick_params(axis="x", rotation=20)
for i, e in enumerate(table["edges"]):
    axes[1].annotate(f"{e} edges", (i, table["shd"].iloc[i]), ha="center", va="bottom")
axes[1].set_ylabel("SHD")
axes[1].set_title("SHD beside the empty graph's")
plt.tight_layout()
plt.show()

# %%
print("chosen multiplier:", selection.penalty, "| rule:", selection.rule)
selection.table

# %% [markdown]
# ## 4. The RL search at d = 50 and 100
#
# At d = 50-100 RLSS samples topological orders (CORL's reading,
# `bnrl.structure.rlss_orders`), rewards each by its complete DAG's score, and climbs the best sampled order
# by the order search's insertion moves (its polish, `RLSSConfig.order_polish`); RLSS_P then cuts at 0.3 and
# RLSS_CP runs the judges. The peer is order search from random orders, restarted for as long as RLSS_P took
# on the same dataset, with the same cut. A run takes tens of minutes, so the notebook plots the shipped run
# of `benchmarks/bench_scaling.py`: SHD beside the empty graph's, each method's time as a ratio to DAGMA's
# in that run, and which part found what (the SHD of the policy's best order's DAG, after the polish, after
# the cut and the judges, and the peer's before and after its cut).

# %%
scale, scale_meta = load_shipped("scaling_summary")
parts, _ = load_shipped("scaling_attribution")
ok = scale[scale["status"] == "ok"]
cols = ["rlss", "rlss_p", "rlss_cp", "dagma", "orders_restart"]
shd_table = ok.pivot_table(index=["d", "noise"], columns="method", values="shd", aggfunc="median")[cols]
shd_table["empty graph"] = ok.groupby(["d", "noise"])["shd_empty"].median()
secs = ok.pivot_table(index=["d", "noise"], columns="method", values="seconds", aggfunc="median")[cols]
fig, axes = plt.subplots(1, 2, figsize=(14, 4.5))
shd_table.plot.bar(ax=axes[0], rot=0)
axes[0].set_yscale("symlog")
axes[0].set_ylabel("SHD (median over seeds; symlog)")
axes[0].set_title("SHD beside the empty graph's")
(secs.div(secs["dagma"], axis=0)).drop(columns="dagma").plot.bar(ax=axes[1], rot=0)
axes[1].axhline(1.0, color="grey", lw=1)
axes[1].set_ylabel("seconds / DAGMA's (same run)")
axes[1].set_title("time as a ratio to DAGMA's")
fig.suptitle(shipped_label(scale_meta), fontsize=8)
plt.tight_layout()
plt.show()
print(parts.to_string(index=False))

# %%
rl = shd_table[["rlss_p", "rlss_cp"]].max(axis=1)
meets = bool(((rl <= shd_table["dagma"]) & (rl <= shd_table["orders_restart"])).all())
seeds = ok.groupby(["d", "noise"])["seed"].nunique()
beats = bool((rl < shd_table["orders_restart"]).any())
measured = "; ".join(f"d={d} {noise} ({seeds[(d, noise)]} seed(s)): RLSS_P {row.rlss_p:g}, RLSS_CP "
                     f"{row.rlss_cp:g}, DAGMA {row.dagma:g}, peer {row.orders_restart:g} (empty {row['empty graph']:g})"
                     for (d, noise), row in shd_table.iterrows())
measured += "; the RL search " + ("beats the peer somewhere" if beats else "never beats the peer (ties at best)")
headline(f"RL over orders + polish at d = 50-100, SHD: {measured}")
claim("(bnrl's target) at d = 50 and 100 RLSS_P and RLSS_CP at or below DAGMA's SHD and the random-restart peer's "
      "at the same wall time", f"{'met' if meets else 'missed'}: {measured}", "data/results/scaling_summary.csv")

# %% [markdown]
# ## 5. Continuous tables as users have them
#
# Measured tables break several assumptions at once. `bnrl.data.realistic.make_realistic` draws a linear-SEM
# skeleton and then pools rows over 9 regimes (shifts and clamps, as the 9 conditions of Sachs et al. 2005's
# flow-cytometry data), gives the noise Student-t tails (3 df), bends half the arcs through saturating or threshold
# responses, adds measurement error to every column (reliability 0.92), records a fifth of the columns on the
# exponential scale and every column in arbitrary units. The knobs were fixed from those sources before any learner
# was run on the generator (its docstring cites each). `bnrl learn`'s default for such a table (`auto`,
# `bnrl.structure.auto`) first fits the exact optimum of the linear non-Gaussian score and checks each node's
# residuals for linearity (RESET); where they fail it goes to the rank learner (`bnrl.structure.robust`:
# nonparanormal ranks, a DirectLiNGAM order, regressions whose arcs pass a t-test at 0.01 family-wise, Bonferroni
# over the candidate arcs, on each half-subsample, the arcs stable over the subsamples) and prints one line saying
# so.

# %%
from bnrl.data.realistic import make_realistic
from bnrl.experiments.realistic import PEERS, plot_realistic, realistic_cell, verdicts
from bnrl.graphs import structure_metrics
from bnrl.structure.learn import learn

real = make_realistic(d=10, n=scaled(2000, 600), seed=0)
fig, axes = plt.subplots(1, 3, figsize=(14, 3.5))
for ax, col in zip(axes, ["X0", real.log_columns[0], "X2"], strict=True):
    ax.hist(real.data[col], bins=60)
    ax.set_title(f"{col}{' (log-scale column)' if col in real.log_columns else ''}")
plt.tight_layout()
plt.show()
res = learn("auto", real.data, seed=0)
print("choice:", res.params["choice"])
print("SHD", structure_metrics(res.graph, real.dag)["shd"], "| empty graph", real.dag.number_of_edges(),
      "| unstable arcs dropped", int((~res.params["arc_strength"]["kept"]).sum()))
res.params["arc_strength"].head(10)

# %% [markdown]
# A small run here (one table per method), then the shipped grid (`bnrl bench structure --generator realistic
# --ship`): d = 10, 20, 50, n from 1,000 to 5,000, every knob on, and at d = 10 each knob switched off in turn;
# 5 seeds, the peers on the raw table with their defaults and a 60 s cap per cell. Bars are median DAG SHD, the
# dashed line the empty graph's.

# %%
small_rows = [{"method": m, **realistic_cell({"d": 10, "n": scaled(2000, 600), "knobs": "all", "method": m,
                                              "seed": 0, "cap_s": 60.0})}
              for m in ["auto", "auto_regime", *PEERS, "empty"]]
pd.DataFrame(small_rows)[["method", "shd", "shd_cpdag", "edges", "shd_empty", "seconds", "status"]]

# %%
realistic, real_meta = load_shipped("realistic_summary")
axes = plot_realistic(realistic, knobs="all")
plt.suptitle(shipped_label(real_meta), fontsize=8)
plt.tight_layout()
plt.show()
ablation = realistic[(realistic.d == 10) & (realistic.n == 2000)]
ablation.pivot_table(index="knobs", columns="method", values="shd")

# %%
table_v = verdicts(realistic)
for col, what in (("shd", "DAG"), ("shd_cpdag", "CPDAG")):
    ok = table_v[f"{col}_le_empty"] & table_v[f"{col}_le_best_peer"]
    lost = "; ".join(f"d={r['d']} n={r['n']} {r['knobs']}: {r[col + '_auto']:g} vs {r[col + '_best_peer_name']} "
                     f"{r[col + '_best_peer']:g}" for _, r in table_v[~ok].iterrows()) or "none"
    claim(f"(bnrl's target) on realistic tables the default's median {what} SHD at or below the empty graph's and "
          "the best peer's (DAGMA, DirectLiNGAM, PC, GES) in every cell",
          f"{int(ok.sum())} of {len(table_v)} cells; cells where it loses: {lost}", "data/results/realistic_summary.csv")
table_v[["d", "n", "knobs", "shd_auto", "shd_best_peer", "shd_best_peer_name", "shd_empty", "shd_cpdag_auto",
         "shd_cpdag_best_peer", "seconds"]]

# %% [markdown]
# With the regime column (`auto_regime`, `bnrl learn --regime-column`), each regime is a context variable of
# Joint Causal Inference: exogenous, a candidate parent of every measured node, dropped from the reported graph.
# Its arcs name the regime's targets; the shipped grid records how many of the generator's (regime, target) pairs
# were reported (recall) and how many reported ones are true (precision), beside the graph's SHD with and without
# the column.

# %%
jci = realistic[realistic.method.isin(["auto", "auto_regime"]) & (realistic.knobs != "none")
                & (realistic.knobs != "no_regimes")]
jci.pivot_table(index=["d", "n", "knobs"], columns="method",
                values=["shd", "shd_cpdag", "target_recall", "target_precision"]).dropna(axis=1, how="all")
