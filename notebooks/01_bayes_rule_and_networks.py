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
# # 01 · Bayes' rule and Bayesian networks (paper Sec 2.1, eqs. 3-6)
#
# The paper builds everything on one formula, Bayes' rule, and one object, the Bayesian network
# $B = \langle G, P \rangle$. This notebook makes both concrete on a small control system and checks every
# exact answer against brute-force enumeration.
#
# Everything here calls `bnrl`; the notebook holds no logic of its own. Set `BNRL_QUICK=1` to shrink the
# sampling loop at the end (the test suite and `make demo` do).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from bnrl.config import quick_mode, scaled
from bnrl.data import load_network
from bnrl.inference import bayes_rule, enumerate_query, joint_table, query, rejection_estimate
from bnrl.models.examples import control_system_network
from bnrl.plots import draw_network, plot_distribution, plot_distributions
from bnrl.report import claim, headline

print("quick mode:", quick_mode())

# %% [markdown]
# ## 1. Bayes' rule (eq. 3)
#
# Event $B$ has states $B_i$ (here: the machine has a *fault* or is *ok*), event $A$ has states $A_j$ (the
# sensor shows *alarm* or *normal*). After observing $A_j$,
#
# $$P(B_i \mid A_j) = \frac{P(B_i)\,P(A_j \mid B_i)}{\sum_{i} P(B_i)\,P(A_j \mid B_i)} .$$
#
# $P(B_i)$ is the prior, $P(A_j \mid B_i)$ the likelihood and $P(B_i \mid A_j)$ the posterior. (The paper
# prints the normaliser as a sum over $j$; the sum that makes the posterior a distribution runs over the
# states $i$ of $B$, and that is what `bayes_rule` computes.)

# %%
prior = pd.Series({"fault": 0.05, "ok": 0.95})
p_alarm = pd.Series({"fault": 0.87, "ok": 0.06})  # P(A = alarm | B_i)
posterior = bayes_rule(prior, p_alarm)
posterior

# %% [markdown]
# The same answer by enumeration: build the joint table $P(A, B) = P(B)P(A \mid B)$ and condition on
# $A = \text{alarm}$ by keeping the matching rows and renormalising.

# %%
joint = pd.DataFrame(
    [(b, a, prior[b] * (p_alarm[b] if a == "alarm" else 1 - p_alarm[b])) for b in prior.index for a in ("alarm", "normal")],
    columns=["B", "A", "probability"],
)
rows = joint[joint.A == "alarm"]
by_enumeration = rows.set_index("B")["probability"] / rows["probability"].sum()
pd.testing.assert_series_equal(by_enumeration.rename("probability"), posterior, check_names=False)
display(joint)
plot_distributions({"prior P(B)": prior, "posterior P(B | alarm)": posterior}, title="Bayes' rule (eq. 3)")
plt.show()

# %% [markdown]
# A rare fault stays fairly unlikely even after an alarm: the false-alarm rate of the healthy machine,
# multiplied by its large prior, competes with the detection rate of the faulty one.
#
# ## 2. A Bayesian network $B = \langle G, P \rangle$ (eqs. 4-5)
#
# $G = \langle V, E \rangle$ is a DAG over the variables and $P$ holds one conditional probability table
# $P(X_m \mid P_A(X_m))$ per node. Our control loop: a hidden `fault` and the operating `load` drive a
# `sensor`; the controller sets the `actuator` from the sensor alone; `damage` depends on the fault and on
# what the actuator did.

# %%
bn = control_system_network()
draw_network(bn, title="G = <V, E>: the control system")
plt.show()
for cpd in bn.get_cpds():
    print(cpd, "\n")

# %% [markdown]
# The joint distribution factorises over $G$: $P(X_1, \dots, X_N) = \prod_m P(X_m \mid P_A(X_m))$.
# For five binary variables the whole joint has 32 rows and sums to one.

# %%
table = joint_table(bn)
print(len(table), "joint states; total probability", table.probability.sum())
table.sort_values("probability", ascending=False).head()

# %% [markdown]
# ## 3. Posterior queries $P(X_i = q \mid E = e)$ (eq. 6) by variable elimination
#
# pgmpy's variable elimination answers the query without building the joint table. Each answer below is
# checked against enumeration. Note the *explaining away*: once we also know the load was high (which
# itself raises false alarms), the alarm says less about a fault.

# %%
questions = {
    "P(fault)": {},
    "P(fault | sensor=alarm)": {"sensor": "alarm"},
    "P(fault | sensor=alarm, load=high)": {"sensor": "alarm", "load": "high"},
    "P(fault | damage=yes)": {"damage": "yes"},
}
answers = {}
for label, evidence in questions.items():
    answers[label] = query(bn, "fault", evidence=evidence)
    pd.testing.assert_series_equal(answers[label], enumerate_query(bn, "fault", evidence), check_exact=False)
fig, axes = plt.subplots(1, len(answers), figsize=(14, 3), sharey=True)
for ax, (label, dist) in zip(axes, answers.items(), strict=True):
    plot_distribution(dist, ax=ax, title=label)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 4. What if? Observing versus intervening
#
# *Observing* `actuator = shutdown` tells us the sensor probably alarmed, hence a fault is likely, and
# faults cause damage. *Forcing* the actuator to shut down, $do(\text{actuator} = \text{shutdown})$, cuts
# the arc sensor → actuator: it says nothing about the fault, and only its protective effect remains.
# We condition the mutilated network (pgmpy's `do`) by variable elimination; the tests check the answers
# against pgmpy's `CausalInference`.

# %%
what_if = {
    "P(damage | actuator=shutdown)": query(bn, "damage", evidence={"actuator": "shutdown"}),
    "P(damage | do(actuator=shutdown))": query(bn, "damage", do={"actuator": "shutdown"}),
    "P(damage | actuator=run)": query(bn, "damage", evidence={"actuator": "run"}),
    "P(damage | do(actuator=run))": query(bn, "damage", do={"actuator": "run"}),
}
pd.DataFrame(what_if).T

# %% tags=["main-figure"]
plot_distributions(what_if, title="damage: seeing vs doing")
plt.gca().set_ylim(0, 0.06)
plt.gca().set_xlim(-0.5, 0.5)
plt.show()

# %% [markdown]
# Observationally, a shut-down machine looks *more* likely to be damaged than a running one; under
# intervention, shutting down cuts the damage risk several-fold. Confusing the two is the classic error the
# what-if query avoids.
#
# ## 5. A reference network: asia
#
# bnrl ships the discrete networks users expect (`data/networks/`: asia, sachs, alarm), read with pgmpy's
# BIF reader. A doctor's query on asia: how likely is lung cancer for a smoker with dyspnoea and a positive
# X-ray?

# %%
asia = load_network("asia")
draw_network(asia, title="asia (Lauritzen & Spiegelhalter 1988)", highlight={"lung"})
plt.show()
plot_distributions(
    {
        "P(lung)": query(asia, "lung"),
        "P(lung | smoke=yes)": query(asia, "lung", evidence={"smoke": "yes"}),
        "P(lung | smoke, dysp, xray = yes)": query(asia, "lung", evidence={"smoke": "yes", "dysp": "yes", "xray": "yes"}),
    },
    title="asia: lung cancer",
)
plt.show()

# %% [markdown]
# ## 6. Exact versus sampled answers
#
# Rejection sampling draws from the network and keeps the samples that agree with the evidence. Its
# estimate of $P(\text{fault} = \text{yes} \mid \text{sensor} = \text{alarm})$ approaches the exact answer
# at the $1/\sqrt{n}$ rate.

# %%
exact = float(query(bn, "fault", evidence={"sensor": "alarm"})["yes"])
sizes = [50, 200, 800] if quick_mode() else [50, 200, 800, 3200, 12800]
reps = scaled(full=10, quick=3)
errors = pd.DataFrame(
    [(n, r, abs(float(rejection_estimate(bn, "fault", {"sensor": "alarm"}, n=n, seed=r)["yes"]) - exact))
     for n in sizes for r in range(reps)],
    columns=["n", "rep", "abs_error"],
)
mean_err = errors.groupby("n").abs_error.mean()
ax = mean_err.plot(marker="o", logx=True, logy=True, label="mean |estimate - exact|")
ax.plot(mean_err.index, mean_err.iloc[0] * (mean_err.index[0] / mean_err.index) ** 0.5, "--", label="1/sqrt(n)")
ax.set_xlabel("accepted samples n")
ax.legend()
plt.show()
mean_err

# %% [markdown]
# ## Summary
#
# The numbers below are computed by this run (the report's index shows them beside the notebook's name).

# %%
seen = float(what_if["P(damage | actuator=shutdown)"]["yes"])
done = float(what_if["P(damage | do(actuator=shutdown))"]["yes"])
slope = float(np.polyfit(np.log(mean_err.index), np.log(mean_err.to_numpy()), 1)[0])
headline(f"Seeing is not doing: P(damage=yes | actuator=shutdown) = {seen:.4f}, but "
         f"P(damage=yes | do(actuator=shutdown)) = {done:.4f}")
claim("Sec 2.1, eq. 6: a Bayesian network answers P(X | E = e) exactly",
      f"variable elimination equals brute-force enumeration on all {len(questions)} queries; rejection "
      f"sampling's error falls with log-log slope {slope:.2f} (1/sqrt(n) is -0.50)")
