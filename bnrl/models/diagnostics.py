"""MCMC diagnostics that warn: split R-hat, bulk and tail ESS and divergences of every NUTS fit (ArviZ).

Every NUTS fit in the library (the CPT posterior's ``method="nuts"``, the linear dynamics' :func:`fit_nuts`,
the river prior's PSRL fits) passes its draws through :func:`fit_diagnostics`, keeps the frame, and calls
:func:`warn_unconverged`. The thresholds are those of Vehtari, Gelman, Simpson, Carpenter & Bürkner (2021,
"Rank-normalization, folding, and localization: an improved R-hat"): a fit is suspect when any parameter
has rank-normalised split R-hat above 1.01, bulk or tail ESS below 100 per chain, or when any transition
diverged. One chain is split into its two halves (so split R-hat is defined, as ArviZ would do with two
chains); the ESS threshold then counts the single chain as one.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np
import pandas as pd

from bnrl.errors import BnrlWarning

__all__ = ["ConvergenceWarning", "RHAT_MAX", "ESS_PER_CHAIN_MIN", "count_divergences", "fit_diagnostics", "mcmc_diagnostics",
           "warn_unconverged"]

RHAT_MAX = 1.01
ESS_PER_CHAIN_MIN = 100.0
COLUMNS = ["parameter", "rhat", "ess_bulk", "ess_tail", "divergences", "chains", "draws"]


class ConvergenceWarning(BnrlWarning):
    """A NUTS fit past the convergence thresholds: its draws may not represent the posterior."""


def fit_diagnostics(draws: Mapping[str, np.ndarray], divergences: int = 0, chains: int = 1) -> pd.DataFrame:
    """Per scalar parameter: ``parameter, rhat, ess_bulk, ess_tail, divergences, chains, draws``.

    ``draws`` maps each site to ``[chains * n, ...]`` (chains stacked in order, as Pyro's
    ``get_samples(group_by_chain=False)`` gives them) or, with ``chains=1``, to one chain's ``[n, ...]``.
    A scalar that never moves has R-hat inf and ESS 0 (a stuck chain, which ArviZ reports as NaN); with
    fewer than 4 draws per (half-)chain the numbers are NaN, too few to judge.
    """
    import arviz as az

    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for site, value in draws.items():
            v = np.asarray(value, dtype=float)
            per_chain = len(v) // chains
            if chains == 1:  # one chain: its two halves, so split R-hat compares them
                half = per_chain // 2
                x = np.stack([v[:half], v[half:2 * half]])
            else:
                x = v[: chains * per_chain].reshape(chains, per_chain, *v.shape[1:])
            flat = x.reshape(x.shape[0], x.shape[1], int(np.prod(v.shape[1:], dtype=int)))
            labels = [site] if v.ndim == 1 else [f"{site}[{','.join(map(str, i))}]" for i in np.ndindex(v.shape[1:])]
            for j, label in enumerate(labels):
                s = flat[:, :, j]
                if s.shape[1] < 4 or np.ptp(s) == 0:
                    rhat, bulk, tail = (np.inf, 0.0, 0.0) if s.shape[1] >= 4 else (np.nan,) * 3
                else:
                    rhat = float(az.rhat(s))
                    bulk = float(az.ess(s, method="bulk"))
                    tail = float(az.ess(s, method="tail"))
                rows.append((label, rhat, bulk, tail, int(divergences), int(chains), int(per_chain)))
    return pd.DataFrame(rows, columns=COLUMNS)


def mcmc_diagnostics(mcmc) -> pd.DataFrame:
    """:func:`fit_diagnostics` of a finished ``pyro.infer.MCMC`` (its divergences counted from Pyro's own
    ``diagnostics()``)."""
    samples = {k: v.detach().cpu().numpy() for k, v in mcmc.get_samples().items()}
    return fit_diagnostics(samples, divergences=count_divergences(mcmc), chains=int(mcmc.num_chains))


def count_divergences(mcmc) -> int:
    """Divergent transitions of a finished ``pyro.infer.MCMC`` over all its chains.

    Read from the per-chain records that Pyro's ``MCMC.diagnostics()`` reports from: that public call also
    computes Pyro's own R-hat, which asserts at least 4 draws, and PSRL's continued fits keep fewer."""
    per_chain = getattr(mcmc, "_diagnostics", None) or []
    return int(sum(len(chain.get("divergences", ())) for chain in per_chain))


def warn_unconverged(diagnostics: pd.DataFrame, fit: str) -> bool:
    """One :class:`ConvergenceWarning` naming ``fit`` and its worst numbers if it is past a threshold;
    returns whether it warned."""
    if diagnostics.empty:
        return False
    chains = int(diagnostics["chains"].iloc[0])
    rhat = float(diagnostics["rhat"].max())
    bulk = float(diagnostics["ess_bulk"].min())
    tail = float(diagnostics["ess_tail"].min())
    div = int(diagnostics["divergences"].iloc[0])
    need = ESS_PER_CHAIN_MIN * chains
    problems = []
    if rhat > RHAT_MAX:
        worst = diagnostics.loc[diagnostics["rhat"].idxmax(), "parameter"]
        problems.append(f"split R-hat {rhat:.3g} > {RHAT_MAX} ({worst})")
    if bulk < need or tail < need:
        problems.append(f"ESS bulk {bulk:.0f} / tail {tail:.0f} < {need:.0f} ({chains} chain(s) x "
                        f"{ESS_PER_CHAIN_MIN:.0f})")
    if div:
        problems.append(f"{div} divergent transition(s)")
    if not problems:
        return False
    warnings.warn(ConvergenceWarning(f"{fit}: NUTS has not converged: {'; '.join(problems)}. Draw more samples "
                                     "(or more chains) before trusting its intervals"), stacklevel=3)
    return True
