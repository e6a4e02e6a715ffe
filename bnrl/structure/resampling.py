"""The rows a continuous table's structure bootstrap learns each DAG on: the bootstrap draw, or its distinct rows.

Friedman, Goldszmidt & Wyner's (1999) bootstrap draws ``m`` rows with replacement (``rows="draw"``, the default).
A score that treats every row as an independent observation, such as the Gaussian BIC (eq. 11), then
over-counts the evidence: with Poisson(1)-like multiplicities ``w`` the likelihood-ratio statistic of a
spurious arc is inflated by about ``E[w^2] / E[w] = 2``, which halves BIC's ``log(m) / 2`` penalty per
parameter, and the order search keeps arcs the full table does not support: the bootstrap's known bias towards
denser graphs (Steck & Jaakkola 2003, "Bias-corrected bootstrap and model uncertainty", NIPS). On the
structure-averaging benchmark's networks its DAGs hold 1.1-2.4 times the arcs of the same learner's DAG on the
full table (``benchmarks/bench_bootstrap_density.py``, ``data/results/bootstrap_density.csv``).

``rows="distinct"`` keeps each drawn row once: the resample is then a subsample without replacement of about
``(1 - 1/e) m``, 0.632 m, rows (Efron 1983; subsampling, Politis & Romano 1994), and its DAGs hold about as many
arcs as the full table's. It is not the default because it answers worse: on the 20 cells of the
structure-averaging benchmark (the same data and queries) its averaged intervals covered the truth in 11 cells
of the 0.87-0.95 band against 16 for the draws, lower on do() queries in 9 of the 10 (network, n)
(``data/results/lg_averaging_distinct_summary.csv`` beside ``lg_averaging_summary.csv``, docs/benchmarks.md).
The draws' spurious arcs carry near-zero coefficients, so they leave observational answers alone, but they widen
do() answers, and that width is what the learner-bootstrap's spread of structures otherwise lacks.

The discrete bootstrap keeps its repeats too: under the discrete BIC a spurious parent costs ``(r - 1)(q' - q)``
parameters, not one, and hill climbing on a draw holds about as many arcs as on its distinct rows (child and
insurance at n = 500 and 5,000: within 14%, 2026-12-24).
"""

from __future__ import annotations

import numpy as np

from bnrl.checks import check_choice

__all__ = ["DEFAULT_ROWS", "ROWS", "bootstrap_rows"]

#: What a resample is: the draw with its repeats, or the draw's distinct rows.
ROWS = ("draw", "distinct")
#: The default (module docstring: the measured reason).
DEFAULT_ROWS = "draw"


def bootstrap_rows(rng: np.random.Generator, m: int, rows: str = DEFAULT_ROWS) -> np.ndarray:
    """One bootstrap draw of ``m`` row positions with replacement from ``rng``: as drawn (``"draw"``) or its
    sorted distinct positions (``"distinct"``). Either way the generator advances alike, so a seed gives the
    same draws."""
    check_choice("rows", rows, ROWS)
    drawn = rng.integers(0, m, size=m)
    return drawn if rows == "draw" else np.unique(drawn)
