"""Inference on discrete Bayesian networks (paper Sec 2.1, eqs. 3-6).

- :mod:`bnrl.inference.exact`: one network, exact answers through pgmpy (posterior and what-if queries).
- :mod:`bnrl.inference.batched`: the same queries over a batch of CPT sets at once (tensor contraction).
- :mod:`bnrl.inference.posterior`: queries under the CPT posterior, with credible intervals.
"""

from bnrl._lazy import lazy_getattr

_LAZY = {**dict.fromkeys(("bayes_rule", "enumerate_query", "factor_to_series", "joint_table", "map_query", "query",
                           "rejection_estimate"), "bnrl.inference.exact"),
         **dict.fromkeys(("answer_draws", "posterior_query"), "bnrl.inference.posterior")}

__all__ = [
    "answer_draws",
    "bayes_rule",
    "enumerate_query",
    "factor_to_series",
    "joint_table",
    "map_query",
    "posterior_query",
    "query",
    "rejection_estimate",
]


__getattr__ = lazy_getattr(__name__, _LAZY)
