"""The Dirichlet-categorical machinery shared by bnrl's CPT posteriors and its tabular MDP posteriors.

Both :mod:`bnrl.models.cpt` (one Dirichlet per CPT column, Sec 2.1 eqs. 4-5) and
:mod:`bnrl.models.dynamics` (one Dirichlet per transition row P(. | s, a), Sec 3.4) place independent
Dirichlet priors on the rows of a table of categorical distributions. The conjugate posterior, the entries'
Beta marginals, the validation of concentrations and the fast draws live here once. Arrays are ``[..., K]``
with the categories last.
"""

from __future__ import annotations

import numpy as np

from bnrl.errors import ConfigError, DataError

__all__ = ["check_concentration", "dirichlet_marginals", "dirichlet_posterior", "sample_dirichlet"]


def check_concentration(alpha, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``alpha`` as a float array (broadcast to ``shape``), every entry finite and > 0, else ConfigError.

    The error names ``name``, the field the caller set, so a user knows which prior to fix.
    """
    a = np.asarray(alpha, dtype=float)
    if shape is not None:
        try:
            a = np.broadcast_to(a, shape).astype(float)
        except ValueError:
            raise ConfigError(f"{name} has shape {a.shape}; it must broadcast to {shape}") from None
    if a.size == 0 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        shown = np.nanmin(a) if a.size and not np.all(np.isnan(a)) else a
        raise ConfigError(f"{name} must be finite and > 0 everywhere (a Dirichlet concentration); got {shown!r}")
    return a


def dirichlet_posterior(alpha: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The conjugate update: Dirichlet(alpha) prior and categorical counts give Dirichlet(alpha + counts)."""
    counts = np.asarray(counts, dtype=float)
    if np.any(counts < 0) or not np.all(np.isfinite(counts)):
        raise DataError("category counts must be finite and >= 0")
    return np.asarray(alpha, dtype=float) + counts


def sample_dirichlet(alpha: np.ndarray, rng: np.random.Generator, size: tuple[int, ...] = ()) -> np.ndarray:
    """Draws ``[*size, ..., K]`` from Dirichlet(alpha) rows by normalised Gamma variates (numpy, fast path).

    A row whose Gamma draws all underflow to 0 (tiny concentrations) is put on its largest concentration's
    category, which is where such a Dirichlet's mass sits.
    """
    alpha = np.asarray(alpha, dtype=float)
    g = rng.standard_gamma(np.broadcast_to(alpha, (*size, *alpha.shape)))
    total = g.sum(-1, keepdims=True)
    empty = total[..., 0] <= 0
    if np.any(empty):
        fill = np.zeros_like(g)
        np.put_along_axis(fill, np.broadcast_to(alpha, g.shape).argmax(-1)[..., None], 1.0, axis=-1)
        g = np.where(empty[..., None], fill, g)
        total = g.sum(-1, keepdims=True)
    return g / total


def dirichlet_marginals(a: np.ndarray, lo_q: float, hi_q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and quantiles of each Dirichlet(a_row) entry's Beta(a_k, sum - a_k) marginal, rows on the last axis."""
    from scipy.stats import beta

    a = np.asarray(a, dtype=float)
    total = a.sum(axis=-1, keepdims=True)
    rest = np.maximum(total - a, 1e-300)  # a one-category row: Beta(a, 0) is a point mass at 1
    mean = a / total
    lo = np.where(total - a > 0, beta.ppf(lo_q, a, rest), 1.0)
    hi = np.where(total - a > 0, beta.ppf(hi_q, a, rest), 1.0)
    return mean, lo, hi
