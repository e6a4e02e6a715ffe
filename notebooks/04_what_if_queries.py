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
# # 04 · What-if queries with credible intervals (paper Sec 2.1 eqs. 4-6, Sec 3.4 Step 7)
#
# A Bayesian network answers "what if" questions, but its CPTs are learnt from finite data, so each answer
# is uncertain. Sec 3.4 asks to model unknown parameters with a prior and to learn their posterior from
# observations; here the unknown parameters are the CPTs themselves:
#
# $$\theta_{i,j} \sim \mathrm{Dirichlet}(\alpha_{i,j}), \qquad x_{n,i} \mid \mathrm{pa}_n = j \sim \mathrm{Categorical}(\theta_{i,j}),$$
#
# one Dirichlet per column $j$ (parent configuration) of node $i$'s table, with BDeu concentrations by
# default. Every query is then answered under many posterior draws of the CPTs, giving a mean and a credible
# interval. All logic lives in `bnrl`; `BNRL_QUICK=1` shrinks the loops.

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pyro
import torch
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.data import load_network, sample_network
from bnrl.inference import posterior_query, query
from bnrl.models.cpt import CPTPosterior, cpt_model
from bnrl.plots import draw_network, plot_interval_answer
from bnrl.report import claim, headline
from bnrl.views import BeliefWidget, view_screenshot
from bnrl.widgets import WhatIfPanel

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. A network with known CPTs, and data sampled from it
#
# We take asia (shipped in `data/networks/asia.bif`) as the "true" system, sample a training set from it,
# and pretend we know only the graph.

# %%
asia = load_network("asia")
draw_network(asia, title="asia: the graph G we keep")
plt.show()
n_train = scaled(full=2000, quick=500)
data = sample_network(asia, n_train, seed=0)
data.head()

# %% [markdown]
# ## 2. The Pyro model and its posterior
#
# `cpt_model` is a plain Pyro model with one `theta_<node>` site per CPT and one `x_<node>` site per column
# of data. On complete data the Dirichlet is conjugate, so the posterior is exact:
# $\mathrm{Dirichlet}(\alpha + \text{counts})$.

# %%
post = CPTPosterior(asia, equivalent_sample_size=1.0).fit(data)
alpha = {v: torch.as_tensor(a) for v, a in post.alpha_.items()}
trace = pyro.poutine.trace(cpt_model).get_trace(None, post.structure_, alpha, num_rows=3)
print("sample sites:", [name for name, site in trace.nodes.items() if site["type"] == "sample"])
post.credible_intervals(0.9).query("node == 'lung'")

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
post.plot_cpt("lung", ax=axes[0])
post.plot_cpt("dysp", ax=axes[1])
plt.tight_layout()
plt.show()

# %% [markdown]
# The prior (grey) is nearly flat over each column; the posterior (blue) concentrates where the data are
# many and stays wide for rare parent configurations (e.g. tuberculosis patients are rare).
#
# ## 3. Missing values: Pyro SVI with enumeration
#
# With cells missing there is no conjugate update. `method="svi"` runs Pyro SVI with `TraceEnum_ELBO`:
# each missing cell is a discrete latent variable summed out exactly, and the guide is a product of
# Dirichlets. We hide 20% of the cells and compare with the complete-data posterior.

# %%
rng = np.random.default_rng(1)
holed = data.mask(rng.random(data.shape) < 0.2)
print(f"{int(holed.isna().sum().sum())} of {holed.size} cells hidden")
post_svi = CPTPosterior(asia).fit(holed, method="svi", num_steps=scaled(full=600, quick=60), show_progress=False)
full_mean = np.concatenate([post.posterior_mean()[v].ravel() for v in post.structure_.nodes])
svi_mean = np.concatenate([post_svi.posterior_mean()[v].ravel() for v in post.structure_.nodes])
plt.scatter(full_mean, svi_mean, s=12)
plt.plot([0, 1], [0, 1], "k--", lw=0.8)
plt.xlabel("posterior mean, complete data (conjugate)")
plt.ylabel("posterior mean, 20% missing (SVI)")
plt.show()
print("max |difference|:", float(np.abs(full_mean - svi_mean).max()))

# %% [markdown]
# ## 4. Queries with credible intervals
#
# `posterior_query` answers P(target | evidence, do(...)) on the posterior-mean network (the black tick) and
# under posterior CPT draws (bar = mean, whisker = 90% credible interval). Observing that a patient smokes
# and intervening to make them smoke give the same answer for lung cancer here (smoking has no parents in
# asia), but observing a positive X-ray is evidence that flows *up* the graph, which an intervention on the
# X-ray cannot do.

# %% tags=["main-figure"]
draws = scaled(full=2000, quick=300)
questions = {
    "P(lung)": {},
    "P(lung | smoke=yes)": {"evidence": {"smoke": "yes"}},
    "P(lung | do(smoke=yes))": {"do": {"smoke": "yes"}},
    "P(lung | xray=yes)": {"evidence": {"xray": "yes"}},
    "P(lung | do(xray=yes))": {"do": {"xray": "yes"}},
}
fig, axes = plt.subplots(1, len(questions), figsize=(16, 3), sharey=True)
rows = []
for ax, (label, kw) in zip(axes, questions.items(), strict=True):
    ans = posterior_query(post, "lung", samples=draws, **kw)
    plot_interval_answer(ans, ax=ax, title=label)
    true = float(query(asia, "lung", **kw)["yes"])
    ax.axhline(true, color="C3", lw=0.8, ls=":")
    rows.append({"query": label, "true": true, **ans.loc["yes"].to_dict()})
plt.tight_layout()
plt.show()
answers = pd.DataFrame(rows).set_index("query")
covered = int(((answers.lower <= answers.true) & (answers.true <= answers.upper)).sum())
answers.round(4)

# %% [markdown]
# The red dotted line is the answer of the true network. Each interval should cover it about 90% of the
# time; `benchmarks/bench_posterior.py` measures that coverage over many random queries.
#
# ## 5. The interval narrows as data grow

# %%
sizes = [50, 200, 1000] if quick_mode() else [50, 200, 1000, 5000, 20000]
widths = []
for n in sizes:
    sample = sample_network(asia, n, seed=2)
    ans = CPTPosterior(asia).fit(sample).query("lung", evidence={"xray": "yes"}, samples=draws)
    widths.append(float(ans.loc["yes", "upper"] - ans.loc["yes", "lower"]))
plt.loglog(sizes, widths, "o-", label="90% interval width")
plt.loglog(sizes, widths[0] * (sizes[0] / np.array(sizes)) ** 0.5, "--", label="1/sqrt(n)")
plt.xlabel("training rows n")
plt.ylabel("width of P(lung=yes | xray=yes)")
plt.legend()
plt.show()
width_slope = float(np.polyfit(np.log(sizes), np.log(widths), 1)[0])
do_smoke = answers.loc["P(lung | do(smoke=yes))"]
headline(f"P(lung=yes | do(smoke=yes)) = {do_smoke['mean']:.3f}, 90% interval [{do_smoke['lower']:.3f}, "
         f"{do_smoke['upper']:.3f}] from {n_train} rows (true {do_smoke['true']:.3f}); {covered} of {len(answers)} "
         "intervals cover the true answer")
claim("Sec 3.4 Step 7: the CPTs are optimised from the collected data",
      f"Dirichlet CPT posterior from {n_train} rows: {covered}/{len(answers)} 90% intervals cover the true "
      f"network's answer; interval width falls with log-log slope {width_slope:.2f} in the rows (1/sqrt(n): -0.50)",
      where="coverage over many random queries: python benchmarks/bench_posterior.py")

# %% [markdown]
# ## 6. Ask your own what-if question
#
# Pick a target, then for any variable a state and whether it is *observed* or *set* (do). The answer and
# its interval update as you change the dropdowns.

# %%
panel = WhatIfPanel(post, target="lung", samples=scaled(full=1000, quick=200))
display(panel.widget)

# %% [markdown]
# The panel is live in JupyterLab (`make lab`); a static report cannot run it. The same logic, driven from
# code: observing a positive X-ray raises the probability of lung cancer, and the panel says by how much and
# how sure it is.

# %%
panel.states["xray"].value = "yes"
print(panel.assignment())
panel.answer.round(4)

# %% [markdown]
# ## 7. The belief view: every node at once
#
# The panel answers one target at a time. The belief view draws the whole network with every node's
# posterior: a bar per state (the mean over posterior CPT draws) with its 90% credible interval as a
# whisker. A click on a state observes it, a shift-click (or the "click sets" toggle) sets it by do(), and
# every node updates at once (one junction tree over all the draws, `bnrl.inference.junction`); hover for
# the numbers, export the picture (SVG, PNG) or the query (JSON that `bnrl query MODEL --query` answers).
# Outside Jupyter, `bnrl serve model.bif` serves the same view as a local web page. Here: observe a
# positive X-ray, then set smoking by do(). The view's numbers are the library's: lung cancer's row below
# is `posterior_query`'s answer under the same draws.

# %%
view = BeliefWidget(post, samples=scaled(full=1000, quick=200))
view.observe_state("xray", "yes")
view.intervene("smoke", "yes")
display(view)
lung = pd.DataFrame(view.beliefs["nodes"]["lung"]).set_index("states")
library = posterior_query(post, "lung", evidence={"xray": "yes"}, do={"smoke": "yes"}, samples=view.state.samples)
library.index = library.index.map(str)
lung.join(library[["mean", "lower", "upper"]].add_prefix("query "))

# %% [markdown]
# A static report cannot run the widget; this is how it looks in JupyterLab or under `bnrl serve` (sachs
# learnt from 1,000 rows and averaged over 20 bootstrap DAGs, arc opacity = arc strength; an observed node is
# blue, a set one orange and dashed, with the arcs into it cut).

# %%
view_screenshot()
