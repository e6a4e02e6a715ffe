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
# # 08 · From your own table to what-if answers (paper Sec 2.1 eqs. 4-6, Sec 3.1)
#
# A user has a table (sensor states, faults, outcomes) and wants to know "what happens to Y if I set X?",
# with an honest interval. That takes three steps, all in `bnrl`:
#
# 1. **structure** $G$ of $B = \langle G, P\rangle$ (eq. 4): learnt from the table under a score. For
#    discrete columns the score is eq. 10 with categorical CPTs (discrete BIC) or BDeu
#    (`bnrl.scores.discrete`); the default learner is tabu search followed by the order search
#    (`bnrl.structure.discrete`);
# 2. **parameters** $P$: the Dirichlet posterior of every CPT column on the learnt DAG (`CPTPosterior`), or,
#    for continuous columns, the Normal-Inverse-Gamma posterior of a linear-Gaussian network
#    (`LinearGaussianPosterior`);
# 3. **queries** (eq. 6) answered under posterior draws: a point answer and a credible interval.
#
# A user's table arrives as a file, so this notebook reads its tables through CSV files, with the reader every
# `bnrl` command uses (`bnrl.whatif.read_table`): cells are kept as written (`TRUE`, `None`, `01` are states),
# and only an empty cell is missing. The same path on the command line is `bnrl learn table.csv --out
# model.bif`, then `bnrl query model.bif -t T --do X=x`: the model file holds its posterior (beside the BIF,
# `model.posterior.json`), so the query answers with an interval without the table. `BNRL_QUICK=1` shrinks
# the sample sizes.

# %%
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.data import load_network, make_benchmark, sample_network
from bnrl.data.discrete import encode_discrete
from bnrl.experiments.shipped import load_shipped, shipped_label
from bnrl.graphs import structure_metrics
from bnrl.inference import posterior_query, query
from bnrl.inference.gaussian import LinearGaussianParams
from bnrl.inference.gaussian import answer as gaussian_answer
from bnrl.plots import draw_arc_strength, plot_interval_answer
from bnrl.report import claim, headline
from bnrl.scores.discrete import DiscreteBICScore
from bnrl.structure.learn import learn
from bnrl.views import BeliefWidget
from bnrl.whatif import (
    average_model,
    compare_graphs,
    draw_comparison,
    fit_model,
    learn_model,
    query_model,
    read_table,
    save_model,
    width_by_rows,
)
from bnrl.widgets import GaussianWhatIfPanel, WhatIfPanel

print("quick mode:", quick_mode())
work = Path(tempfile.mkdtemp(prefix="bnrl08_"))  # the user's folder: the table and the model files

# %% [markdown]
# ## 1. A table sampled from alarm
#
# alarm (37 variables, 46 arcs; `data/networks/alarm.bif`) plays the real system. We keep only a sample of
# its rows, as a user would have, write them to a CSV file with pandas' defaults (as users' files arrive) and
# forget the network. `read_table` reads the file back and decides the column types from the text: text
# columns are discrete, and their states are the distinct values seen, spelt as in the file (alarm's
# `TRUE`/`FALSE` stay `TRUE`/`FALSE`).

# %%
alarm = load_network("alarm")
true_dag = nx.DiGraph(alarm.edges())
true_dag.add_nodes_from(alarm.nodes())
n_rows = scaled(full=5000, quick=1000)
sample_network(alarm, n_rows, seed=0).to_csv(work / "alarm.csv")
kind, discrete = read_table(work / "alarm.csv")
table = discrete.data
print(f"{work / 'alarm.csv'}: {n_rows} rows x {table.shape[1]} columns, data type: {kind}")
display(table.head())
print({c: discrete.states[c] for c in list(discrete.columns)[:4]})

# %% [markdown]
# ## 2. The learnt network beside the true one
#
# `tabu_obs` under the discrete BIC (lower is better). On the right, arcs are coloured by their status
# against the truth: grey correct, orange reversed (often inside the Markov equivalence class, where BIC
# cannot tell the directions apart), red extra, blue dashed missing.

# %%
result = learn("tabu_obs", discrete, score="bic")
metrics = structure_metrics(result.graph, true_dag)
draw_comparison(result.graph, true_dag, titles=("alarm: true DAG", "learnt (tabu + order search)"))
plt.tight_layout()
plt.show()
status = compare_graphs(result.graph, true_dag)
display(status[status.status != "correct"])
print(f"SHD {metrics['shd']} in {result.seconds:.1f} s; score {result.params['score_value']:.1f} (the true "
      f"DAG's: {DiscreteBICScore(discrete).score(true_dag):.1f})")

# %% [markdown]
# ## 3. A what-if query with its interval
#
# The CPT posterior on the learnt DAG (BDeu prior, ESS 1), saved as a model file: `model.bif` holds the DAG
# with the posterior-mean CPTs (any BIF reader, pgmpy's included, reads it) and `model.posterior.json`
# beside it the posterior itself, the Dirichlet concentrations of every CPT column. Intervene on the heart
# rate and ask the model file for the blood pressure, $P(BP \mid do(HR = \text{HIGH}))$, as `bnrl query
# model.bif -t BP --do HR=HIGH` does, the true network's exact answer beside it.

# %%
post = fit_model(result.graph, discrete, "discrete")
save_model(post, work / "model.bif")
stored = json.loads((work / "model.posterior.json").read_text())
print(sorted(p.name for p in work.iterdir()), "| stored:", {k: stored[k] for k in ("n_rows", "equivalent_sample_size")})
samples = scaled(full=1000, quick=200)
answer, how = query_model(work / "model.bif", ["BP"], do={"HR": "HIGH"}, samples=samples)
print(how)
truth = query(alarm, "BP", do={"HR": "HIGH"}).to_frame()
answer["true network"] = truth.iloc[:, 0].reindex(answer.index.map(str)).to_numpy()
display(answer)
plot_interval_answer(answer, title="P(BP | do(HR=HIGH)) on the learnt network")
plt.scatter(range(len(answer)), answer["true network"], color="C3", marker="x", s=80, zorder=4, label="true")
plt.legend(fontsize=7)
plt.show()
inside = ((answer["lower"] <= answer["true network"]) & (answer["true network"] <= answer["upper"])).mean()
headline(f"alarm, {n_rows} rows: learnt SHD {metrics['shd']}; P(BP=HIGH | do(HR=HIGH)) = "
         f"{answer.loc['HIGH', 'mean']:.3f} [{answer.loc['HIGH', 'lower']:.3f}, {answer.loc['HIGH', 'upper']:.3f}]"
         f" vs true {answer.loc['HIGH', 'true network']:.3f}")
claim("Sec 2.1 eqs. 4-6: a BN <G, P> answers P(X | E = e) once G and its CPTs are known",
      f"G and P learnt from {n_rows} rows of alarm: SHD {metrics['shd']}; {inside:.0%} of the true answers of "
      "this query inside the 90% intervals",
      "benchmarks/bench_discrete.py (coverage over 100 random queries per network and n)")

# %% [markdown]
# ## 3b. An interval that carries the structure's uncertainty
#
# The interval above is conditional on the one learnt DAG, as if it were true. What `bnrl learn` writes by
# default is averaged over the DAGs the data support: a DAG bootstrap (Friedman, Goldszmidt & Wyner 1999;
# bnlearn's `boot.strength`): B resamples of the rows, hill climbing on each, every DAG's CPT posterior from the
# full table, and the answer's posterior draws pooled across the B DAGs (`average_model`, the model file's
# `model.posterior.json` holding every distinct DAG's posterior and each arc's strength). The arc strength is
# the share of the B DAGs holding the arc (either way); its opacity below is that share, solid arcs are in the
# learnt DAG, dashed ones are not. `bnrl query` says which interval it gives; `--fixed-structure` gives the
# one above.

# %%
n_boot = scaled(full=50, quick=5)
averaged = average_model(result.graph, discrete, n_boot=n_boot)
save_model(averaged, work / "averaged.bif")
fig, ax = plt.subplots(figsize=(12, 7))
draw_arc_strength(result.graph, averaged.arcs, ax=ax, title=f"alarm: arc strength over {n_boot} bootstrap DAGs")
plt.show()
display(averaged.arcs.head(10))
both = {}
for which in ("bootstrap", "fixed"):
    ans, how = query_model(work / "averaged.bif", ["BP"], do={"HR": "HIGH"}, samples=samples, structure=which)
    print(how)
    both[which] = ans.loc["HIGH"]
side = pd.DataFrame(both).T[["point", "lower", "upper"]]
side["width"] = side["upper"] - side["lower"]
side["true network"] = float(truth.iloc[:, 0].rename(index=str).loc["HIGH"])
display(side)
fig, ax = plt.subplots(figsize=(5, 2.5))
for k, (_, row) in enumerate(side.iterrows()):
    ax.plot([row.lower, row.upper], [k, k], lw=6, color=f"C{k}", alpha=0.6)
    ax.plot(row.point, k, "k|", ms=14)
ax.axvline(side["true network"].iloc[0], color="C3", ls="--", label="true network")
ax.set_yticks(range(len(side)), ["averaged over DAGs", "fixed DAG"])
ax.set_xlabel("P(BP=HIGH | do(HR=HIGH)), 90% interval")
ax.legend(fontsize=7)
plt.show()
shipped, meta = load_shipped("coverage_summary")
print(shipped_label(meta))
display(shipped[shipped["kind"] == "all"].pivot_table(index=["network", "n"], columns="interval",
                                                      values=["coverage", "width"]).round(3))
claim("a what-if interval from a learnt network should carry the structure's uncertainty",
      f"alarm, {n_rows} rows: averaged interval width {side.loc['bootstrap', 'width']:.3f} vs fixed-DAG "
      f"{side.loc['fixed', 'width']:.3f}; the truth {side['true network'].iloc[0]:.3f}",
      "benchmarks/bench_coverage.py (coverage on six networks at n = 500 and 5,000, both intervals in one run)")

# %% [markdown]
# ## 3c. A table with missing cells, through the same CSV path
#
# Real tables have holes. Here 10% of the cells of the same rows are emptied at random and written to CSV;
# `read_table` reads an empty cell as missing (code -1). The structure comes from structural EM (Friedman 1997;
# what `learn` and `bnrl learn` do by default): the learner first on the table with its holes (each family
# scored on the rows where it is observed, the penalised node-average likelihood of Balov 2013), then on tables
# completed by one draw of every missing cell from the current DAG's EM fit, the DAG of best observed-data BIC
# kept; the bootstrap's resamples are completed the same way before each hill climb. Every DAG's CPTs come from
# EM (`bnrl.models.em.em_cpts`: E-step = every row's expected family counts given its
# observed cells, by exact inference; M-step = the Dirichlet's update; Dempster, Laird & Rubin 1977,
# Lauritzen 1995), which uses the incomplete rows too and stays unbiased when whether a cell is missing
# depends on the row's observed cells (MAR). The posterior stored is Dirichlet(BDeu + expected counts), the
# fractional-count approximation. The learnt DAG is set beside the available-case score's alone and the one
# from the complete table, and the answer beside the available-case one (each CPT from the rows observing its whole family,
# `missing_method="available"`) and the truth; the shipped benchmark below measures both, with multiple
# imputation (`"impute"`), complete-case deletion and the table without holes, under MCAR and MAR.

# %%
rng = np.random.default_rng(1)
small = table.iloc[: scaled(full=2000, quick=300)]
holes = small.astype(object).mask(rng.random(small.shape) < 0.1)
holes.to_csv(work / "alarm_holes.csv", index=False)
kind, holed = read_table(work / "alarm_holes.csv")
print(f"{kind} table, {int((holed.codes < 0).sum())} missing cells; complete rows: "
      f"{int((holed.codes >= 0).all(axis=1).sum())} of {len(holed.codes)}")
learnt_holes = learn("hc", holed)  # structural EM, the default for a table with holes
learnt_available = learn("hc", holed, missing_structure="available")  # the available-case score alone
learnt_full = learn("hc", encode_discrete(small))
print("SHD to the truth: structural EM", structure_metrics(learnt_holes.graph, true_dag)["shd"],
      "| available-case score", structure_metrics(learnt_available.graph, true_dag)["shd"],
      "| complete table", structure_metrics(learnt_full.graph, true_dag)["shd"])
holed_side = {}
for way in ("em", "available"):
    holed_model = average_model(learnt_holes.graph, holed, n_boot=scaled(full=20, quick=3), missing_method=way)
    holed_side[way] = holed_model.query(["BP"], do={"HR": "HIGH"}, samples=samples).loc["HIGH"]
    print(way, "|", holed_model.describe())
holed_side = pd.DataFrame(holed_side).T[["point", "lower", "upper"]]
holed_side["true network"] = side["true network"].iloc[0]
display(holed_side)
missing, missing_meta = load_shipped("missing_summary")
print(shipped_label(missing_meta))
display(missing.pivot_table(index="condition", columns="way", values=["coverage", "width", "shd"]).round(3))

# %% [markdown]
# ## 3d. Parent configurations the table never shows
#
# A CPT has one row per configuration of its parents, and with many-state parents most of them never appear in a
# table: their posterior is their prior. Drawn independently, as BDeu's rows are, their draws average out in any
# answer that sums over many of them, so the interval shrinks although no row informs any of them. Drawn as ONE
# row (a default table, Friedman & Goldszmidt 1996, holding the summed prior mass of the rows it stands for) the
# ignorance stays whole, and no posterior mean moves. `fit_model(..., unseen=)` and `bnrl fit --unseen` choose;
# the default of a fit on a DAG you give, and why, is in docs/benchmarks.md ("Unseen parent configurations drawn
# together"). Here a child of two 12-state parents: 80 rows for 144 parent configurations.

# %%
rng = np.random.default_rng(3)
a_codes, b_codes = rng.integers(12, size=80), rng.integers(12, size=80)
c_true = np.where(rng.random(80) < 0.8, (a_codes + b_codes) % 2 == 0, rng.random(80) < 0.5)
pd.DataFrame({"a": [f"a{x}" for x in a_codes], "b": [f"b{x}" for x in b_codes],
              "c": np.where(c_true, "TRUE", "FALSE")}).to_csv(work / "many_states.csv", index=False)
kind, many = read_table(work / "many_states.csv")
family = nx.DiGraph([("a", "c"), ("b", "c")])
fig, axes = plt.subplots(1, 2, figsize=(8, 3), sharey=True)
for ax, unseen in zip(axes, ("independent", "tied"), strict=True):
    fitted = fit_model(family, many, "discrete", unseen=unseen)
    unseen_answer = posterior_query(fitted, "c", do={"a": "a3"}, samples=samples)
    plot_interval_answer(unseen_answer, ax=ax, title=f"P(c | do(a=a3)), unseen rows {unseen}")
    print(f"{unseen}: {int(fitted.tied_['c'].sum()) if 'c' in fitted.tied_ else 0} tied rows;",
          unseen_answer.loc["TRUE", ["point", "lower", "upper"]].round(3).to_dict())
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4. Interval width against the number of rows
#
# Each size is a fresh sample, a fresh structure and a fresh posterior; the interval narrows roughly like
# $1/\sqrt{n}$ once the structure is right. Small samples of alarm miss rare states (ANAPHYLAXIS is TRUE
# in 1% of rows); a column with one observed state is kept as a one-state node (with a warning), and here we
# pass alarm's state lists (`states=`), as a user who knows the sensor's possible readings would, so that
# every state keeps its place in the CPTs.

# %%
sizes = [250, 1000] if quick_mode() else [250, 1000, 4000, 16000]
widths = width_by_rows(
    sample=lambda n, seed: encode_discrete(sample_network(alarm, n, seed=seed), states=alarm.states),
    learn=lambda t: learn(None, t).graph,
    fit=lambda g, t: fit_model(g, t, "discrete"),
    ask=lambda p: posterior_query(p, "BP", do={"HR": "HIGH"}, samples=samples).loc[["HIGH"]],
    sizes=sizes,
)
display(widths)
fig, ax = plt.subplots(figsize=(5, 3))
ax.loglog(widths.n, widths.width, "o-", label="90% interval width")
ax.loglog(widths.n, widths.width.iloc[0] * (widths.n / widths.n.iloc[0]) ** -0.5, "k--", label=r"$n^{-1/2}$")
ax.set_xlabel("rows")
ax.set_ylabel("width")
ax.set_title("P(BP=HIGH | do(HR=HIGH))")
ax.legend(fontsize=7)
plt.show()

# %% [markdown]
# ## 5. The what-if panel on the learnt model
#
# Pick a target, observe or set any variable; the panel answers with its interval (logic in
# `bnrl.widgets.WhatIfPanel`, which takes any fitted `CPTPosterior`).

# %%
panel = WhatIfPanel(post, target="BP", variables=["HR", "CO", "TPR", "HYPOVOLEMIA"], samples=samples)
panel.states["HR"].value = "HIGH"
panel.modes["HR"].value = "do"
display(panel.widget)
display(panel.answer)

# %% [markdown]
# ## 5b. The belief view of the model file
#
# The whole learnt network at once, from the structure-averaged model file of section 3b: every node's
# posterior as bars with 90% whiskers, each arc drawn at the opacity of its bootstrap strength. Click a state
# to observe it, shift-click to set it by do(); `bnrl serve averaged.bif` serves the same view as a web page.
# Here the heart rate is set, as in section 3; BP's numbers are those `bnrl query averaged.bif -t BP --do
# HR=HIGH` prints (same draws, same seed), and HR's parents keep their prior beliefs under do().

# %%
view = BeliefWidget(work / "averaged.bif", samples=samples)
prior = view.beliefs["nodes"]
view.intervene("HR", "HIGH")
display(view)
bp = pd.DataFrame(view.beliefs["nodes"]["BP"]).set_index("states")
bp_query, _ = query_model(work / "averaged.bif", ["BP"], do={"HR": "HIGH"}, samples=samples)
display(bp.join(bp_query[["mean", "lower", "upper"]].rename(index=str).add_prefix("query ")))
hr_parents = view.state.parents["HR"]
print("HR's parents", hr_parents, "unchanged by do(HR):",
      all(np.allclose(view.beliefs["nodes"][p]["mean"], prior[p]["mean"]) for p in hr_parents))

# %% [markdown]
# ## 6. The same for a continuous table
#
# A linear SEM of the paper's Sec 4.2 (12 variables, Gaussian noise). The table is continuous, so `bnrl`
# learns the DAG under eq. 11 (order search) and fits the linear-Gaussian network with the conjugate
# Normal-Inverse-Gamma posterior; a query is $E[X_j \mid do(X_i = v)]$ with its interval, and
# $P(X_j > t \mid do(\dots))$ with `threshold`. As for the discrete table, what `bnrl learn --model m.json`
# writes by default is averaged over the DAGs of a bootstrap (`learn_model("continuous", ...)`: the default
# learner's DAG, then the order search on the distinct rows of each resample, every DAG's NIG posterior from
# the full table, the answer's draws pooled across the DAGs); the model file holds each arc's strength and
# direction. Which DAGs the bootstrap may return follows the model the default learner chose: with unequal
# noise variances the Gaussian BIC cannot tell the members of a Markov equivalence class apart while their
# do() answers differ, so each DAG is replaced by a member of its class drawn uniformly; this SEM's noise
# variances are equal, the default learner takes the equal-variance BIC, which identifies the DAG (Peters &
# Buehlmann 2014), and the bootstrap resamples under that model and keeps each DAG as learnt.

# %%
sem = make_benchmark(d=12, n=scaled(full=2000, quick=500), seed=0)
sem.data.to_csv(work / "sem.csv", index=False)
kind, sem_table = read_table(work / "sem.csv")
print("data type:", kind, "| column dtypes:", set(map(str, sem_table.dtypes)))
cont, lg_avg = learn_model("continuous", sem_table, n_boot=n_boot)  # what `bnrl learn --model m.json` does
print(cont.params["choice"])
draw_comparison(cont.graph, sem.dag, titles=("linear SEM: true DAG", "learnt (bnrl learn's default)"))
plt.tight_layout()
plt.show()
lg = fit_model(cont.graph, sem_table, "continuous")
order = list(nx.topological_sort(sem.dag))
cause, effect = order[0], order[-1]
ans = lg.query(effect, do={cause: 1.0}, samples=samples)
ans_p = lg.query(effect, do={cause: 1.0}, threshold=0.0, samples=samples)
print(f"E[{effect} | do({cause}=1)] = {ans['point']:.3f}, 90% interval [{ans['lower']:.3f}, {ans['upper']:.3f}]")
print(f"P({effect} > 0 | do({cause}=1)) = {ans_p['point']:.3f} [{ans_p['lower']:.3f}, {ans_p['upper']:.3f}]")
save_model(lg_avg, work / "sem_model.json")
fig, ax = plt.subplots(figsize=(9, 5))
draw_arc_strength(cont.graph, lg_avg.arcs, ax=ax, title=f"linear SEM: arc strength over {n_boot} bootstrap DAGs")
plt.show()
display(lg_avg.arcs.head(10))
true_effect = float(gaussian_answer(LinearGaussianParams.from_weights(sem.weights), effect, do={cause: 1.0})[0])
lg_side = {}
for which in ("bootstrap", "fixed"):
    frame, how = query_model(work / "sem_model.json", [str(effect)], do={str(cause): "1"}, samples=samples,
                             structure=which)
    print(how)
    lg_side[which] = frame.iloc[0]
lg_side = pd.DataFrame(lg_side).T[["point", "lower", "upper"]]
lg_side["width"] = lg_side["upper"] - lg_side["lower"]
lg_side["true network"] = true_effect
display(lg_side)
shipped_lg, meta_lg = load_shipped("lg_averaging_summary")
print(shipped_label(meta_lg))
display(shipped_lg[shipped_lg["kind"] == "all"].pivot_table(index=["network", "n"], columns="mode",
                                                            values=["coverage_averaged", "coverage_fixed"]).round(3))
cwidths = width_by_rows(
    sample=lambda n, seed: make_benchmark(d=12, n=n, seed=0).data,
    learn=lambda t: learn("obs", t).graph,
    fit=lambda g, t: fit_model(g, t, "continuous"),
    ask=lambda p: p.query(effect, do={cause: 1.0}, samples=samples),
    sizes=[200, 800] if quick_mode() else [200, 800, 3200, 12800],
)
display(cwidths)
fig, ax = plt.subplots(figsize=(5, 3))
ax.loglog(cwidths.n, cwidths.width, "o-", color="C2")
ax.set_xlabel("rows")
ax.set_ylabel("90% interval width")
ax.set_title(f"E[{effect} | do({cause}=1)], linear-Gaussian")
plt.show()

# %% [markdown]
# The continuous panel: tick a variable, give it a value, and choose whether it is observed or set; tick
# `P(target > t)` for a probability instead of a mean. The histogram is the answer over posterior draws.

# %%
cpanel = GaussianWhatIfPanel(lg, target=str(effect), samples=samples)
cpanel.use[str(cause)].value, cpanel.modes[str(cause)].value, cpanel.values[str(cause)].value = True, "do", 1.0
print(cpanel.assignment())
cpanel.widget

# %% [markdown]
# The belief view of the averaged linear-Gaussian network: each node shows the mean of its posterior (the
# tick), the 90% credible interval of that mean over the draws pooled across the bootstrap's DAGs (the coloured
# bar) and the spread of the variable itself (grey: mean +- 1 sd under the mixture of the DAGs' posterior-mean
# networks); each arc is drawn by its strength. Click a node to give it a value, observed or set by do().

# %%
cview = BeliefWidget(lg_avg, samples=samples)  # the averaged model: arcs drawn by their bootstrap strength
cview.intervene(str(cause), 1.0)
display(cview)
pd.DataFrame(cview.beliefs["nodes"]).T.loc[[str(cause), str(effect)]]
