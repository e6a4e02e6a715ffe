"""The Dirichlet-categorical machinery shared by bnrl's CPT posteriors and its tabular MDP posteriors.

Both :mod:`bnrl.models.cpt` (one Dirichlet per CPT column, Sec 2.1 eqs. 4-5) and
:mod:`bnrl.models.dynamics` (one Dirichlet per transition row P(. | s, a), Sec 3.4) place independent
Dirichlet priors on the rows of a table of categorical distributions. The conjugate posterior, the entries'
Beta marginals, the validation of concentrations and the fast draws live here once. Arrays are ``[..., K]``
with the categories last.

:func:`prior_concentrations` builds the prior of one CPT from its counts, under any named parameter prior
(:data:`CPT_PRIORS`), so the conjugate fit, EM's pseudo-counts and the structure-averaged model file all
build it the same way.
"""

from __future__ import annotations

import numpy as np

from bnrl.checks import check_choice, check_number
from bnrl.errors import ConfigError, DataError

__all__ = ["CPT_PRIORS", "DEFAULT_CPT_PRIOR", "DEFAULT_UNSEEN", "ESS_PRIORS", "FIT_UNSEEN", "UNSEEN_ROWS", "check_concentration", "dirichlet_marginals", "dirichlet_posterior",
           "hierarchical_concentrations", "mixture_concentrations", "prior_concentrations", "row_log_marginal", "sample_dirichlet", "tie_unseen"]

#: The named CPT parameter priors :func:`prior_concentrations` builds.
CPT_PRIORS: tuple[str, ...] = ("bdeu", "bds", "k2", "jeffreys", "perks", "bdeu_eb", "hierarchical", "mixture")
#: The priors whose concentrations scale with the equivalent sample size (the others ignore it).
ESS_PRIORS: tuple[str, ...] = ("bdeu", "bds", "bdeu_eb", "hierarchical", "mixture")
#: The prior a learnt or fitted discrete model uses unless told otherwise.
DEFAULT_CPT_PRIOR = "bdeu"
#: How the rows of a CPT that no row of the table informs are drawn (:func:`tie_unseen`).
UNSEEN_ROWS: tuple[str, ...] = ("independent", "tied")
#: The way a learnt model (and a :class:`~bnrl.models.cpt.CPTPosterior`) draws them unless told otherwise.
DEFAULT_UNSEEN = "independent"
#: The way a model fitted on a DAG the user gives (``bnrl fit``, :func:`bnrl.whatif.fit_model`) draws them: tied,
#: chosen by the TRUE-DAG coverage run of ``benchmarks/bench_coverage.py`` (docs/benchmarks.md, 2026-12-24).
FIT_UNSEEN = "tied"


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


def row_log_marginal(counts: np.ndarray, s, base: np.ndarray) -> np.ndarray:
    """Log Dirichlet-multinomial marginal likelihood of the rows of ``counts`` (``(n_cols, card)``) under
    theta_j ~ Dirichlet(s * base), summed over rows, for each ``s`` of an array (the multinomial coefficients,
    which do not depend on ``s``, left out):

        sum_j [ lnG(s) - lnG(s + n_j) + sum_k ( lnG(s b_k + n_jk) - lnG(s b_k) ) ].

    Rows with fewer than 2 counts add a constant (a single draw's probability is b_k whatever ``s`` is), so
    they are skipped.
    """
    counts = np.asarray(counts, dtype=float)
    return _per_row_log_marginal(counts[counts.sum(axis=1) >= 2], s, base).sum(axis=1)


def _per_row_log_marginal(rows: np.ndarray, s, base: np.ndarray) -> np.ndarray:
    """``(len(s), n_rows)``: each row's term of :func:`row_log_marginal` for each ``s``, every row kept."""
    from scipy.special import gammaln

    rows = np.asarray(rows, dtype=float)
    base = np.asarray(base, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if rows.size == 0:
        return np.zeros((s.size, 0))
    n_j = rows.sum(axis=1)
    sb = s[:, None, None] * base[None, None, :]
    return (gammaln(s)[:, None] - gammaln(s[:, None] + n_j[None, :])
            + (gammaln(sb + rows[None]) - gammaln(sb)).sum(axis=-1))


def _check_counts(counts) -> np.ndarray:
    """``counts`` as a float ``(parent configurations, states)`` array of finite counts >= 0, else DataError."""
    counts = np.asarray(counts, dtype=float)
    if counts.ndim != 2 or counts.size == 0:
        raise DataError(f"counts must be a (parent configurations, states) array, got shape {counts.shape}")
    if np.any(counts < 0) or not np.all(np.isfinite(counts)):
        raise DataError("category counts must be finite and >= 0")
    return counts


def hierarchical_concentrations(counts: np.ndarray, equivalent_sample_size: float = 1.0,
                                s: float | None = None, base: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """The prior of one CPT under the hierarchical Dirichlet model, by empirical Bayes: ``(alpha, s, base)``
    with ``alpha = s * base`` in every row (``(n_cols, card)``).

    Model (Azzimonti, Corani & Zaffalon 2017, ICDM, "Hierarchical multinomial-Dirichlet model for the
    estimation of conditional probability tables"; 2019, CSDA, "Hierarchical estimation of parameters in
    Bayesian networks"): the rows of a CPT are not independent a priori but share a base distribution,

        theta_j | base ~ Dirichlet(s * base)  for every parent configuration j,   base ~ Dirichlet(alpha_0),

    so a row seen rarely is pulled toward what the child does across all its parent configurations (its
    pooled distribution) instead of toward the uniform row of BDeu (Heckerman, Geiger & Chickering 1995,
    eq. 8), whose per-row mass ESS / q also shrinks with the number q of parent configurations and leaves a
    sparse row's posterior near a vertex of the simplex. The paper fixes ``s`` and integrates ``base`` out by
    variational inference; here both are set by empirical Bayes (type-II maximum likelihood, as in Minka
    2000, "Estimating a Dirichlet distribution", for ``s`` with the mean fixed), which keeps the posterior of
    every row a single Dirichlet(s * base + n_j) that the model file stores as today:

    * ``base`` = the posterior mean of the base measure given the pooled counts n_{.k} = sum_j n_jk under
      the weak uniform ``alpha_0 = ESS / card`` per state: (n_{.k} + ESS / card) / (n + ESS), the first-order
      approximation of E[base | data] (it weighs each row by its count);
    * ``s`` maximises the Dirichlet-multinomial marginal likelihood of the rows (:func:`row_log_marginal`)
      over ``[1e-2, max(n, card)]`` (a log-spaced grid of 49 points, refined by ``scipy.optimize``'s bounded
      Brent search between the best point's neighbours): a CPT whose rows look alike gets a large ``s`` (rows
      pooled), one whose rows differ a small ``s`` (rows on their own). Only rows with 2 or more counts
      inform ``s``; when there are none, ``s = card`` (one pseudo-count per state on average);
    * a CPT with one row (a root) has nothing to share: the base would be fitted to the same counts it then
      adds to, so it gets the BDeu prior, ESS / card per cell.

    ``s`` or ``base`` given fix that part (``s = ESS / q`` with a uniform ``base`` is BDeu exactly).
    """
    counts = _check_counts(counts)
    ess = check_number("equivalent_sample_size", equivalent_sample_size, above=0)
    n_cols, card = counts.shape
    if base is None:
        base = (counts.sum(axis=0) + ess / card) / (counts.sum() + ess)
    else:
        base = check_concentration(base, "base", (card,))
        base = base / base.sum()
    if s is not None:
        s = check_number("s", s, above=0)
    elif n_cols == 1:
        return np.full(counts.shape, ess / card), float(ess), np.full(card, 1.0 / card)
    elif not np.any(counts.sum(axis=1) >= 2):
        s = float(card)
    else:
        s = _best_s(counts, base)
    return np.broadcast_to(s * base, counts.shape).astype(float), float(s), base


def _best_s(counts: np.ndarray, base: np.ndarray) -> float:
    """argmax_s of :func:`row_log_marginal` over ``[1e-2, max(n, card)]``: grid in log s, then bounded Brent."""
    from scipy.optimize import minimize_scalar

    lo, hi = np.log(1e-2), np.log(max(float(counts.sum()), float(counts.shape[1]), 1.0))
    grid = np.linspace(lo, hi, 49)
    values = row_log_marginal(counts, np.exp(grid), base)
    k = int(np.argmax(values))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    res = minimize_scalar(lambda t: -float(row_log_marginal(counts, np.exp(t), base)[0]), bounds=(a, b),
                          method="bounded", options={"xatol": 1e-6})
    t = float(res.x) if -res.fun >= values[k] else float(grid[k])
    return float(np.exp(t))


def mixture_concentrations(counts: np.ndarray, equivalent_sample_size: float = 1.0,
                           max_iter: int = 500, tol: float = 1e-10) -> tuple[np.ndarray, float, np.ndarray]:
    """The prior of one CPT under a two-component Dirichlet mixture, one component per row, by empirical
    Bayes: ``(alpha, pi, sparse)`` with ``alpha`` of the counts' shape ``(q, r)`` (the Dirichlet prior of each
    CPT column of Sec 2.1 eqs. 4-5), ``pi`` the family's weight of the sparse component (1 for a root) and
    ``sparse[j]`` whether row j took it.

    Why: BDeu's mass ESS / (q r) per cell is so small in a large CPT that a row seen a few times gets a
    posterior near a vertex of the simplex (its cells' intervals miss the truth), while Perks' 1 / r per cell
    (each row's mass 1) calibrates diffuse rows but pulls near-deterministic ones toward the uniform row, and a
    query that sums over many such rows is then biased (docs/benchmarks.md, "CPT prior", the development
    networks of 2026-12-24). One family mixes both kinds of row, so no single row mass per family fits it
    (``bdeu_eb`` tried that). The remedy for count vectors that are sometimes near-deterministic and sometimes
    diffuse is a Dirichlet-mixture prior (Sjölander et al. 1996, "Dirichlet mixtures: a method for improved
    detection of weak but significant protein sequence homology", CABIOS 12(4)): every row of the family

        theta_j ~ pi Dirichlet(ESS / (q r), ..., ESS / (q r)) + (1 - pi) Dirichlet(1 / r, ..., 1 / r),

    the sparse (BDeu) component and the diffuse (Perks) one, both with a uniform base.

    * ``pi`` is the type-II maximum-likelihood weight, by EM over the rows as Sjölander et al. fit their
      mixture coefficients, each row's likelihood under a component its Dirichlet-multinomial marginal
      (:func:`row_log_marginal`'s terms): the responsibility of the sparse component for row j is
      ``pi L_j1 / (pi L_j1 + (1 - pi) L_j2)`` and the new ``pi`` their mean. Rows with fewer than 2 counts do
      not inform it (one draw has probability 1 / r under either uniform-base component); with no such row,
      ``pi = 0.5``. EM stops when ``pi`` moves less than ``tol`` or after ``max_iter`` steps.
    * **Hard assignment** (the approximation): the exact posterior of a row is a mixture of two Dirichlets,
      which the model file, EM's pseudo-counts, the averaged model and the belief view cannot hold (each keeps
      ONE Dirichlet(alpha_j + n_j) per row). So each row takes as its prior the component with the larger
      posterior responsibility given its counts, and its posterior stays one Dirichlet. A row with 0 or 1
      counts has the responsibility ``pi``, so it takes the component ``pi`` favours (BDeu on a tie,
      ``pi = 0.5``: the default's, whose prior mass over the family stays at most ESS). The posterior's
      spread within the chosen component is kept; the uncertainty about which component is not.
    * A CPT with one row (a root, q = 1) has no rows to compare: it gets BDeu's ESS / r, as ``bdeu_eb`` and
      ``hierarchical`` do (and with q = 1 and ESS = 1 the two components are the same).
    """
    counts = _check_counts(counts)
    ess = check_number("equivalent_sample_size", equivalent_sample_size, above=0)
    q, card = counts.shape
    sparse_cell = ess / counts.size
    if q == 1:
        return np.full(counts.shape, sparse_cell), 1.0, np.ones(1, dtype=bool)
    informative = counts.sum(axis=1) >= 2
    # each informative row's log marginal under the sparse (row mass ESS / q) and diffuse (row mass 1) component
    logl = _per_row_log_marginal(counts[informative], [ess / q, 1.0], np.full(card, 1.0 / card))
    gap = logl[0] - logl[1]  # log L_j1 - log L_j2
    pi = 0.5
    for _ in range(max_iter if gap.size else 0):
        new = float(np.mean(_sparse_responsibility(gap, pi)))
        moved, pi = abs(new - pi), new
        if moved < tol:
            break
    log_odds = np.full(q, _logit(pi))  # rows with 0-1 counts: the prior weight alone
    log_odds[informative] += gap
    sparse = log_odds >= 0
    alpha = np.where(sparse[:, None], sparse_cell, 1.0 / card)
    return np.broadcast_to(alpha, counts.shape).astype(float), float(pi), sparse


def _logit(p: float) -> float:
    """log(p / (1 - p)), +-inf at the ends."""
    with np.errstate(divide="ignore"):
        return float(np.log(p) - np.log1p(-p))


def _sparse_responsibility(gap: np.ndarray, pi: float) -> np.ndarray:
    """P(sparse component | row) = sigmoid(logit(pi) + log L_j1 - log L_j2), computed without overflow."""
    from scipy.special import expit

    return expit(_logit(pi) + gap)


def prior_concentrations(counts: np.ndarray, prior: str = DEFAULT_CPT_PRIOR,
                         equivalent_sample_size: float = 1.0) -> np.ndarray:
    """The Dirichlet prior of one CPT (``(n_cols, card)`` = ``(q, r)``) under a named prior of :data:`CPT_PRIORS`.

    * ``"bdeu"``: ESS / (q r) in every cell (Heckerman, Geiger & Chickering 1995, eq. 8, a uniform prior
      network); the counts only give the shape. A row's total mass ESS / q shrinks with the number of parent
      configurations, so a row seen a few times has a posterior near a vertex of the simplex.
    * ``"bds"``: BDeu's ESS spread over the parent configurations the data observe only, ESS / (q~ r) per cell
      with q~ the number of rows with at least one count (Scutari 2016, "An empirical-Bayes score for discrete
      Bayesian networks", PGM; 2018, "Dirichlet Bayesian network scores and the maximum relative entropy
      principle", Behaviormetrika). Scutari gives the unobserved rows no mass, which a score may do but a
      posterior may not (a do() can set a parent configuration the table never shows): they get the same
      ESS / (q~ r).
    * ``"k2"``: 1 in every cell (Cooper & Herskovits 1992): every row uniform over the simplex.
    * ``"jeffreys"``: 1/2 in every cell, the Jeffreys prior of a categorical row; for a binomial proportion the
      Jeffreys interval's frequentist coverage is close to nominal (Brown, Cai & DasGupta 2001, Stat. Sci.).
    * ``"perks"``: 1 / r in every cell (Perks 1947), each row's total mass 1 whatever q is (BDeu with
      ESS = q per family).
    * ``"bdeu_eb"``: BDeu's uniform rows with the family's own mass: s / r per cell, s (the mass of a row,
      ESS / q under BDeu) maximising the rows' Dirichlet-multinomial marginal likelihood
      (:func:`hierarchical_concentrations` with a uniform base; the empirical-Bayes choice of BDeu's ESS per
      family, cf. Steck 2008, "Learning the Bayesian network structure: Dirichlet prior versus data", UAI).
      Near-deterministic rows get a small s (BDeu-like), diffuse ones a large s (Perks- or K2-like). A root
      has no rows to compare and gets BDeu's ESS / r.
    * ``"hierarchical"``: :func:`hierarchical_concentrations`, an empirical-Bayes prior read from the counts
      (the rows observing the family: on a table with missing cells, the available cases), the same ESS
      setting its base measure's weak prior.
    * ``"mixture"``: :func:`mixture_concentrations`, each row BDeu's ESS / (q r) per cell or Perks' 1 / r,
      whichever component of a two-component Dirichlet mixture (Sjölander et al. 1996) its counts favour,
      the family's mixing weight by marginal likelihood; rows seen 0-1 times take the component the weight
      favours, a root gets BDeu's ESS / r.

    Only the priors of :data:`ESS_PRIORS` read ``equivalent_sample_size``. EM adds its expected counts to this
    prior as to any other. Which prior is the default, and why, is measured by ``benchmarks/bench_coverage.py``
    (docs/benchmarks.md, "CPT prior"): the hierarchical prior's plug-in ``s`` and base carry no uncertainty of
    their own and ``s`` is fitted to the same rows it then shrinks, which made its intervals too narrow; the
    mixture calibrates more single cells than BDeu, but in a family whose weight favours Perks its rarely seen
    rows get Perks' row mass and pull the answers that sum over them toward the uniform row, as Perks does.
    """
    check_choice("prior", prior, CPT_PRIORS)
    ess = check_number("equivalent_sample_size", equivalent_sample_size, above=0)
    counts = _check_counts(counts)
    card = counts.shape[1]
    if prior == "bdeu":
        return np.full(counts.shape, ess / counts.size)
    if prior == "bds":
        seen = max(int(np.count_nonzero(counts.sum(axis=1) > 0)), 1)
        return np.full(counts.shape, ess / (seen * card))
    if prior == "k2":
        return np.ones(counts.shape)
    if prior == "jeffreys":
        return np.full(counts.shape, 0.5)
    if prior == "perks":
        return np.full(counts.shape, 1.0 / card)
    if prior == "bdeu_eb":
        return hierarchical_concentrations(counts, ess, base=np.ones(card))[0]
    if prior == "mixture":
        return mixture_concentrations(counts, ess)[0]
    return hierarchical_concentrations(counts, ess)[0]


def tie_unseen(alpha: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``(alpha, tied)``: the parent configurations no row of the table shows (``seen``'s row sums are 0), if
    there are two or more, made one default row (Friedman & Goldszmidt 1996, "Learning Bayesian networks with
    local structure", UAI: a default table), else ``tied = None``.

    Each tied row then holds the default row's concentration, the sum of the tied rows' concentrations (BDe's
    mass of the context they form: ``q0 ESS / (q r)`` per cell under BDeu for ``q0`` unseen rows), and
    :func:`bnrl.models.posterior_file.tied_draws` draws them as ONE row. Why: drawn independently, the unseen rows' draws average out in
    any answer that sums over many of them, and its interval shrinks like one over the root of their number
    although no data informs any of them; drawn together, that ignorance stays whole. The rows hold no
    counts, so no likelihood or score changes, and each row's posterior mean is unchanged (the tied rows'
    concentrations are proportional to their own under every prior that is the same on each row; under a
    prior that is not, their mean becomes the default row's). ``seen``: the family's counts over the rows
    observing it (available cases on a table with holes), ``(n_cols, card)`` like ``alpha``."""
    alpha = np.asarray(alpha, dtype=float)
    mask = np.asarray(seen).sum(axis=1) == 0
    if int(mask.sum()) < 2:
        return alpha, None
    out = alpha.copy()
    out[mask] = alpha[mask].sum(axis=0)
    return out, mask
