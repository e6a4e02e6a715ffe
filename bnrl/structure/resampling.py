"""The rows a continuous table's structure bootstrap learns each DAG on: a bootstrap draw's distinct rows.

Friedman, Goldszmidt & Wyner's (1999) bootstrap draws ``m`` rows with replacement. A score that treats every
row as an independent observation, such as the Gaussian BIC (eq. 11), then over-counts the evidence: with
Poisson(1)-like multiplicities ``w`` the likelihood-ratio statistic of a spurious arc is inflated by about
``E[w^2] / E[w] = 2``, which halves BIC's ``log(m) / 2`` penalty per parameter, and the order search keeps arcs
the full table does not support (on magic-irri at n = 500, the bootstrap's DAGs held about 2.4 times the arcs
of the DAG learnt from the full table; docs/benchmarks.md, 2026-12-24). This is the bootstrap's known bias
towards denser graphs (Steck & Jaakkola 2003, "Bias-corrected bootstrap and model uncertainty", NIPS).

:func:`distinct_resample` keeps each drawn row once: the resample is then a subsample without replacement of
about ``(1 - 1/e) m``, 0.632 m, rows (the rows a bootstrap sees, Efron 1983), on which a score's penalty means
what it says; subsampling without replacement estimates the variability of a statistic as the bootstrap does
(Politis & Romano 1994), here of the learnt structure. The draw itself is the bootstrap's (``m`` indices from
the generator), so a seed gives the rows it gave before, less their repeats.

The discrete bootstrap keeps its repeats (Friedman et al.'s scheme): under the discrete BIC a spurious parent
costs ``(r - 1)(q' - q)`` parameters, not one, and hill climbing on a draw holds about as many arcs as on its
distinct rows (child and insurance at n = 500 and 5,000: within 14%, 2026-12-24), where the continuous
order search held 2.4 times as many.
"""

from __future__ import annotations

import numpy as np

__all__ = ["distinct_resample"]


def distinct_resample(rng: np.random.Generator, m: int) -> np.ndarray:
    """The sorted distinct row positions of one bootstrap draw of ``m`` rows with replacement from ``rng``."""
    return np.unique(rng.integers(0, m, size=m))
