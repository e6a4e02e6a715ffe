"""One entry point for every structure learner: ``learn(method, data, seed, **params) -> LearnResult``.

The paper's own learners (RLSS, RLSS_P, RLSS_CP; Sec 3.1-3.2, 4.2; and bnrl's RLSS_P + hill climbing) sit beside the baselines of
:mod:`bnrl.structure.baselines`, so the CLI, the benchmark and the notebooks call them all the same way.
"""

from __future__ import annotations

import time

from bnrl.data import validate_frame
from bnrl.errors import ConfigError
from bnrl.graphs import to_adjacency
from bnrl.scores.additive import ADDITIVE_SCORES
from bnrl.structure.additive import learn_additive
from bnrl.structure.auto import auto_learn
from bnrl.structure.baselines import BASELINES, LearnResult, learn_baseline
from bnrl.structure.rlss import RLSS, RLSS_P
from bnrl.structure.rlss_cp import RLSS_CP
from bnrl.structure.robust import robust_learn

RL_METHODS = ("rlss", "rlss_p", "rlss_hc", "rlss_cp")
#: ``rlss_hc`` is RLSS_P with ``prune_moves="hill_climb"`` (bnrl's extension: add/remove/reverse after the cut).
_RL_DEFAULTS = {"rlss_hc": {"prune_moves": "hill_climb"}}
#: ``auto``: ``bnrl learn``'s default for a continuous table (:mod:`bnrl.structure.auto`: the exact optimum where a
#: linear model holds at d <= 12, else ``robust``); ``robust``: the rank learner (:mod:`bnrl.structure.robust`).
DEFAULT_METHODS = {"auto": auto_learn, "robust": robust_learn}
METHODS = ("auto", "robust", *RL_METHODS, *BASELINES)
#: ``bnrl learn``'s score for the RL methods on a continuous table. Decision (2026-12-16, measured by
#: ``bnrl bench structure --methods rlss_p --scores bic,nongauss``): same SHD as eq. 11 on Gaussian data, lower on
#: non-Gaussian data, no slower; and where its residuals look Gaussian it is eq. 11 (bnrl.scores.nongaussian).
DEFAULT_LEARN_SCORE = "nongauss"


def learn(method: str, data, seed: int = 0, **params) -> LearnResult:
    """Learn a graph of ``data`` with ``method`` (one of :data:`METHODS`); ``params`` go to the learner.

    For ``rlss``/``rlss_p``/``rlss_cp`` the params are :class:`~bnrl.structure.rlss.RLSSConfig` fields
    (``score``, ``n_iterations``, ``patience``, ``time_budget_s``, ``certify``, ...) plus ``checkpoint`` (a file
    to resume from);
    ``rlss_cp`` also takes ``preset``, ``fraction``, ``inverse`` (:class:`~bnrl.structure.rlss_cp.RLSS_CP`).
    """
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method in DEFAULT_METHODS:  # options: seed, progress, time_budget_s; robust also n_boot, regimes, ...
        return DEFAULT_METHODS[method](data, seed=seed, **params)
    if params.get("score") in ADDITIVE_SCORES:  # the spline score of bnrl.scores.additive: obs, exact, RL methods

        return learn_additive(method, data, seed=seed, **params)
    if method not in RL_METHODS:
        return learn_baseline(method, data, seed=seed, **params)

    frame = validate_frame(data)
    checkpoint = params.pop("checkpoint", None)
    params.setdefault("progress", False)
    params = {**_RL_DEFAULTS.get(method, {}), **params}
    model = {"rlss": RLSS, "rlss_p": RLSS_P, "rlss_hc": RLSS_P, "rlss_cp": RLSS_CP}[method](seed=seed, **params)
    start = time.perf_counter()
    model.fit(frame, checkpoint=checkpoint)
    seconds = time.perf_counter() - start
    return LearnResult(graph=model.graph_, adjacency=to_adjacency(model.graph_, list(frame.columns)),
                       seconds=seconds, method=method,
                       params={**params, "seed": seed, "score_value": model.score_, "n_iter": model.n_iter_,
                               "stopped_early": model.stopped_early_, "score": model.config.score,
                               # why the search ended, and the exact DP's optimality certificate (or None)
                               "stop_reason": model.stop_reason_, "certificate": model.certificate_,
                               # the RL search's own time (all sessions of a resumed run) and what followed it
                               "search_seconds": model.seconds_,
                               "post_seconds": getattr(model, "post_seconds_", 0.0),
                               # what the policy sampled, and (orders) the best cost of its first batch and its last
                               "search": model.search_,
                               "first_order_cost": getattr(model, "first_order_cost_", None),
                               "order_cost": getattr(model, "order_cost_", None)},
                       is_cpdag=False, weights=None)
