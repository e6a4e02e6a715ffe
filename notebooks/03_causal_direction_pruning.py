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
from bnrl.graphs import structure_metrics
from bnrl.plots import draw_scored_arcs
from bnrl.scores import BICScore
from bnrl.structure import (
    JUDGES,
    LINEAR_JUDGES,
    DirectionEnsemble,
    evaluate_judges,
    exact_search,
    optimise_arcs,
    simulate_pairs,
)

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
# reading only lets the judges choose among graphs BIC cannot tell apart.

# %%
rows = []
for label, kwargs in {
    "paper: all judges, no guard": dict(ensemble=DirectionEnsemble(list(JUDGES), n_jobs=1)),
    "guarded: linear judges, no BIC increase": dict(ensemble=ensemble, max_score_increase=0.0),
}.items():
    res = optimise_arcs(start, X, **kwargs)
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
