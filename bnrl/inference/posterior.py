"""What-if queries under the CPT posterior: each answer with a credible interval (paper Sec 3.4, Step 7).

The CPTs are uncertain after finite data (their posterior comes from :class:`bnrl.models.cpt.CPTPosterior`),
so a query's answer is uncertain too. :func:`posterior_query` reports

* ``point``: the exact answer on the posterior-mean network (pgmpy variable elimination or causal
  inference on :meth:`~bnrl.models.cpt.CPTPosterior.posterior_mean_model`);
* ``mean``, ``sd``, ``lower``, ``upper``: the distribution of the answer over ``samples`` posterior CPT
  draws, each draw answered exactly (:func:`bnrl.inference.batched.batched_query`); ``lower``/``upper``
  are the equal-tailed ``level`` credible interval (quantiles of the draws).

``point`` and ``mean`` differ in general: the answer is a nonlinear function of the CPTs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from bnrl.checks import check_int, check_probability
from bnrl.inference.batched import batched_query
from bnrl.inference.exact import as_targets, query

if TYPE_CHECKING:
    import torch


def answer_draws(posterior, targets, evidence=None, do=None, samples: int = 1000, seed: int = 0) -> torch.Tensor:
    """The answer to the query under each of ``samples`` posterior CPT draws: shape ``(samples, *cards)``."""
    check_int("samples", samples, minimum=1, hint="e.g. 1000")
    draws = posterior.posterior_samples(samples, seed=seed)
    return batched_query(posterior.structure_, draws, targets, evidence, do)


def posterior_query(posterior, targets, evidence=None, do=None, samples: int = 1000, level: float = 0.9,
                    seed: int = 0) -> pd.DataFrame:
    """P(targets | evidence, do) with its posterior uncertainty: one row per target state.

    Returns a DataFrame indexed by the target's states (a MultiIndex for several targets) with columns
    ``point``, ``mean``, ``sd``, ``lower``, ``upper``; ``attrs`` records ``samples``, ``level`` and the query.

    >>> from bnrl.data import load_network
    >>> from bnrl.models.cpt import CPTPosterior
    >>> from pgmpy.sampling import BayesianModelSampling
    >>> asia = load_network("asia")
    >>> data = BayesianModelSampling(asia).forward_sample(size=500, seed=0, show_progress=False)
    >>> post = CPTPosterior(asia).fit(data)
    >>> answer = posterior_query(post, "lung", evidence={"xray": "yes"}, samples=200)
    >>> list(answer.columns)
    ['point', 'mean', 'sd', 'lower', 'upper']
    """
    check_probability("level", level, strict=True, hint="e.g. 0.9")
    targets = as_targets(targets)
    draws = answer_draws(posterior, targets, evidence, do, samples, seed).reshape(samples, -1).numpy()
    point = query(posterior.posterior_mean_model(), targets, evidence=evidence, do=do)
    return answer_frame(draws, point.to_numpy(), point.index, level, targets, evidence, do)


def answer_frame(draws: np.ndarray, point: np.ndarray, index: pd.Index, level: float, targets, evidence=None,
                 do=None) -> pd.DataFrame:
    """The answer's frame from its ``(samples, n_states)`` posterior draws and its ``point`` value: columns
    ``point, mean, sd, lower, upper`` (the equal-tailed ``level`` interval), indexed by ``index``."""
    samples = draws.shape[0]
    tail = (1 - float(level)) / 2
    frame = pd.DataFrame(
        {
            "point": np.asarray(point, dtype=float).reshape(-1),
            "mean": draws.mean(axis=0),
            "sd": draws.std(axis=0, ddof=1) if samples > 1 else np.zeros(draws.shape[1]),
            "lower": np.quantile(draws, tail, axis=0),
            "upper": np.quantile(draws, 1 - tail, axis=0),
        },
        index=index,
    )
    frame.attrs.update(samples=samples, level=float(level), targets=list(targets), evidence=dict(evidence or {}),
                       do=dict(do or {}))
    return frame
