"""Bayesian RL agents (Sec 3.4): PSRL, RLSVI, UCRL2, epsilon-greedy Q-learning and the oracle.

One file per agent, each with its config dataclass; :mod:`bnrl.mdp` holds the finite-horizon
Bellman recursion (eqs. 1-2) they share and :func:`bnrl.bayesrl.agents.make_agent` builds one by name.
"""
