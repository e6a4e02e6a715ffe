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
# # 03 · Causal-direction arc optimisation (paper Sec 3.2, Fig 7; RLSS_CP of Sec 4.2)
#
# A score like BIC cannot orient the arcs inside a Markov equivalence class: several DAGs fit the data
# equally well. Sec 3.2 therefore splits the learned network into its arcs, judges each arc's direction
# with a "parallel integrated causal direction judgment framework", deletes the weakest arcs, handles the
# arcs judged inverse, greedily removes arcs with a high penalty, and checks that no new disconnected
# subgraph appears. This notebook shows each judge on single pairs, then the ensemble on a learned graph.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bnrl.config import quick_mode, scaled
from bnrl.data import load_benchmark
from bnrl.data.pairs import simulate_pairs
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.graphs import structure_metrics
from bnrl.plots import draw_scored_arcs
from bnrl.report import claim, headline
from bnrl.scores.linear import BICScore
from bnrl.structure import (
    JUDGES,
    LINEAR_JUDGES,
    RLSS_CP,
    DirectionEnsemble,
    evaluate_judges,
    exact_search,
    optimise_arcs,
    order_search,
)
from bnrl.structure.pruning import hill_climb
from bnrl.structure.rlss_cp import preset_options

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. One pair at a time
#
# Each judge returns a signed strength: positive for $x \to y$, negative for $y \to x$. The likelihood
# ratio (pairwise LiNGAM) and the additive-noise test (ANM-HSIC) look at the residuals; IGCI (the paper's
# "transfer of information entropy") and RECI look at the shapes of the marginals and regressions.

# %%
kinds = ["linear_nongaussian", "nonlinear_anm", "multiplicative"]
fig, axes = plt.subplots(1, 3, figsize=(15, 4))
for ax, kind in zip(axes, kinds, strict=True):
    a, b, truth = simulate_pairs(kind, n_pairs=1, n=800, seed=3)[0]
    x, y = (a, b) if truth > 0 else (b, a)  # plot cause on the horizontal axis
    verdicts = {name: fn(x, y) for name, fn in JUDGES.items()}
    ax.scatter(x, y, s=3, alpha=0.4)
    ax.set_xlabel("cause x")
    ax.set_ylabel("effect y")
    text = "\n".join(f"{k}: {v:+.2f} {'ok' if v > 0 else 'WRONG'}" for k, v in verdicts.items())
    ax.set_title(kind)
    ax.text(0.02, 0.98, text, transform=ax.transAxes, va="top", fontsize=8, family="monospace",
            bbox={"facecolor": "white", "alpha": 0.8})
plt.tight_layout()
plt.show()

# %% [markdown]
# Accuracy over many simulated pairs says which judge fails where; no weights are fitted to it.

# %%
accuracy = evaluate_judges(kinds, n_pairs=scaled(full=50, quick=10), n=scaled(full=1000, quick=500), seed=0)
accuracy

# %% [markdown]
# ## 2. The ensemble over a learned graph
#
# We take the non-Gaussian benchmark and the exact BIC optimum: the best a score can do, with its
# orientation errors. For arc $i \to j$ both variables are first regressed on $j$'s other parents; each
# judge's scores are divided by their median magnitude over the graph's arcs and averaged.

# %%
ds = load_benchmark("nongaussian", seed=0)
X = ds.data
start = exact_search(BICScore(X)).graph
ensemble = DirectionEnsemble(LINEAR_JUDGES, n_jobs=1 if quick_mode() else 2)
scores = ensemble.score_arcs(start, X)
truth_edges = set(ds.dag.edges())
scores["true direction"] = [(p, c) in truth_edges for p, c in zip(scores.parent, scores.child, strict=True)]
draw_scored_arcs(start, scores, title="exact BIC optimum, arcs coloured by ensemble score")
plt.show()
scores.sort_values("score").head(8)

# %% [markdown]
# ## 3. Optimising the arcs, two readings
#
# `optimise_arcs` deletes the weakest $k = \max(1, \mathrm{round}(N_\text{arcs}/20))$ arcs, reverses the $k$
# most inverse ones when that keeps the graph acyclic, and greedily drops arcs while the BIC improves; any
# change that would raise the number of weakly connected components is undone and reported. The paper's
# literal reading (all judges, no score guard) deletes true arcs on near-correct graphs; the guarded
# reading only lets the judges choose among graphs BIC cannot tell apart, and leaves alone an arc whose
# pair looks Gaussian (D'Agostino-Pearson test at 1%), since no judge can orient a linear-Gaussian pair.

# %%
rows = []
for label, preset in {"paper: all judges, no guard": "paper",
                      "guarded: linear judges, no BIC increase, no Gaussian pairs": "guarded"}.items():
    res = optimise_arcs(start, X, **preset_options(preset, n_jobs=1))
    rows.append({"reading": label, "SHD before": structure_metrics(start, ds.dag)["shd"],
                 "SHD after": structure_metrics(res.graph, ds.dag)["shd"],
                 "accepted": len(res.accepted), "undone": len(res.undone)})
    last = res
pd.DataFrame(rows).set_index("reading")

# %%
last.changes

# %% [markdown]
# The benchmark (`python benchmarks/bench_direction.py`) repeats this for every seed of both noise types
# and both inverse-arc readings (reverse or delete).

# %%
before = [structure_metrics(start, ds.dag)["shd"]]
after = [structure_metrics(last.graph, ds.dag)["shd"]]
plt.bar(["before", "after (guarded)"], [np.mean(before), np.mean(after)], color=["0.6", "C0"])
plt.ylabel("SHD to the true DAG")
plt.title("nongaussian seed 0")
plt.show()

# %% [markdown]
# ## 4. RLSS_CP end to end, under eq. 11
#
# Above, the judges started from the exact optimum. RLSS_CP starts from its own search. Under eq. 11's
# per-node variances, arc moves (add / remove / reverse, `hill_climb`) stall far above the optimum, because
# every member of an equivalence class scores the same. RLSS_P's default step under eq. 11 therefore
# searches over topological orders, starting from the RL search's best DAG (`order_search`, bnrl's
# extension, Teyssier & Koller 2005). The judges then orient what the score cannot. The full runs are
# `bnrl bench structure --scores bic,bic_equal` (Figs 9-10) and `python benchmarks/bench_pruning.py`.

# %%
score = BICScore(X)
cp = RLSS_CP(score="bic", n_iterations=scaled(full=10000, quick=200), seed=0, progress=False,
             n_jobs=1 if quick_mode() else 2).fit(X)
opt = exact_search(score)
stages = {
    "RLSS search (best DAG)": cp.search_graph_,
    "hill climbing from it": hill_climb(cp.search_graph_, score),
    "order search from it (RLSS_P)": cp.pruned_graph_,
    "RLSS_CP (judges on top)": cp.graph_,
    "exact eq. 11 optimum": opt.graph,
}
pipeline = pd.DataFrame({name: {"gap to the optimum": score.score(g) - opt.score,
                                **structure_metrics(g, ds.dag)} for name, g in stages.items()}).T
fig, axes = plt.subplots(1, 2, figsize=(13, 3))
pipeline["gap to the optimum"].clip(lower=1e-2).plot.barh(ax=axes[0], logx=True, title="eq. 11 gap (log)")
pipeline["shd"].plot.barh(ax=axes[1], title="SHD to the true DAG", color="C1")
plt.tight_layout()
plt.show()
pipeline[["gap to the optimum", "shd", "tpr", "fdr", "nnz"]]

# %% [markdown]
# What the judges changed, and what they were refused (a higher BIC, a cycle, a Gaussian-looking pair):

# %%
cp.arc_optimisation_.changes

# %% [markdown]
# On Gaussian data the same pipeline must not pretend to orient: the judges' verdicts on linear-Gaussian
# pairs are noise, so the guard leaves the arcs they call inverse alone and RLSS_CP returns RLSS_P's graph
# unless a reversal is free and the pair is non-Gaussian. The order search alone, from a random order,
# is the peer that says how much the RL start is worth (the benchmark's `order_from_random`).

# %%
gauss = load_benchmark("gaussian", seed=0)
gcp = RLSS_CP(score="bic", n_iterations=scaled(full=10000, quick=200), seed=0, progress=False,
              n_jobs=1 if quick_mode() else 2).fit(gauss.data)
random_start = list(np.random.default_rng(0).permutation(gauss.data.columns))
pd.DataFrame({
    "RLSS_P": structure_metrics(gcp.pruned_graph_, gauss.dag),
    "RLSS_CP": structure_metrics(gcp.graph_, gauss.dag),
    "order search from a random order": structure_metrics(order_search(random_start, BICScore(gauss.data)),
                                                          gauss.dag),
}).T[["shd", "tpr", "fdr", "nnz"]]

# %%
gcp.arc_optimisation_.undone[["action", "parent", "child", "reason"]]

# %% [markdown]
# ## 5. The full run (shipped): do the judges earn their place?
#
# The cells above are one dataset, and in quick mode a 200-iteration search. The full Figs 9-10 grid
# (`bnrl bench structure --ship`, five seeds, the RL defaults a user gets: at most 3,000 iterations with early
# stopping, `bic_equal` on Gaussian and `nongauss` on non-Gaussian data) has RLSS_P and RLSS_CP on the same search
# per seed, beside order search from a random order (`obs`, no RL and no judges), the exact eq. 11 optimum
# and DirectLiNGAM. Each line below is one seed.

# %% tags=["main-figure"]
full, meta = load_shipped("structure_shd")
compare = ["obs", "exact", "rlss_p", "rlss_cp", "directlingam"]
fig, axes = plt.subplots(1, 2, figsize=(13, 3.6), sharey=True)
for ax, noise in zip(axes, ["nongaussian", "gaussian"], strict=True):
    table = full[(full.noise == noise) & full.method.isin(compare)].pivot(index="seed", columns="method",
                                                                          values="shd")[compare]
    for seed, row in table.iterrows():
        ax.plot(range(len(compare)), row.to_numpy(), marker="o", alpha=0.7, label=f"seed {seed}")
    ax.set_xticks(range(len(compare)), compare)
    ax.set_title(f"full run, {noise} noise: SHD per seed")
    ax.set_ylabel("SHD")
axes[-1].legend(fontsize=8)
fig.text(0.01, -0.1, shipped_label(meta), fontsize=8, wrap=True)
plt.tight_layout()
plt.show()

# %%
shd = full.pivot_table(index=["noise", "seed"], columns="method", values="shd")
non = shd.loc["nongaussian"]
better, worse = int((non.rlss_cp < non.rlss_p).sum()), int((non.rlss_cp > non.rlss_p).sum())
as_optimum = int((non.rlss_p == non.exact).sum())
headline(f"Full run, non-Gaussian: RLSS_CP beats RLSS_P on {better} of {len(non)} seeds and is worse on {worse} "
         f"(SHD {' '.join(f'{v:g}' for v in non.rlss_cp)} vs {' '.join(f'{v:g}' for v in non.rlss_p)}); "
         f"DirectLiNGAM {' '.join(f'{v:g}' for v in non.directlingam)}")
claim("Sec 3.2 / Fig 7: optimising weak and inverse arcs by causal direction improves the pruned network (RLSS_CP "
      "over RLSS_P)",
      f"non-Gaussian: RLSS_CP better on {better}/{len(non)} seeds, worse on {worse}; RLSS_P equals the exact eq. 11 "
      f"optimum's SHD on {as_optimum}/{len(non)} seeds, whose remaining errors the guarded judges may not undo",
      where=meta["command"].split(" --out")[0] + " --ship")
shd.round(0)
