"""EM for the CPTs of a discrete Bayesian network on a table with missing cells, and draws of the missing cells.

With cells missing at random (MAR: whether a cell is missing may depend on the row's observed cells, not on
the missing value itself; Rubin 1976), the likelihood of the observed cells alone is the right basis for the
CPTs, and EM maximises it (Dempster, Laird & Rubin 1977; for Bayesian networks Lauritzen 1995; Koller &
Friedman 2009, Sec 19.2). Available-case estimates (each CPT from the rows observing its whole family) are
unbiased only under MCAR: under MAR they are biased as soon as missingness depends on a variable outside
the family. Per DAG, :func:`em_cpts` iterates

* **E-step**: the expected family counts ``n_bar[v][j, k] = sum_rows P(Pa_v = j, X_v = k | row's observed
  cells, theta)``. A complete row adds its indicator counts (fixed, counted once). The incomplete rows are
  grouped by their codes (missingness pattern and observed values; each distinct row once, weighted by how
  often it occurs), and their posteriors come from one exact contraction per chunk of rows: the likelihood
  ``P_r = sum_x prod_v theta_v[x_pa, x_v] prod_u e_ru[x_u]`` of every distinct row ``r`` (``e_ru`` the
  indicator of row ``r``'s observed state of ``u``, all ones where ``u`` is missing), batched over rows with
  opt_einsum. Its reverse-mode derivative gives every family's posterior at once:
  ``theta_v[j, k] d/dtheta_v[j, k] sum_r w_r log P_r = n_bar[v][j, k]`` (Darwiche 2003, "A differential
  approach to inference in Bayesian networks"; Koller & Friedman 2009, Sec 19.2), which is the two-pass
  calibration of a junction tree written as backpropagation through the same contraction.
* **M-step**: ``theta_v[j] = (alpha_v[j] + n_bar_v[j]) / sum(alpha_v[j] + n_bar_v[j])``: the MAP under the
  pseudo-count prior (the mode of Dirichlet(alpha + 1 + n_bar), alpha the BDeu concentrations), which is
  also the posterior mean of Dirichlet(alpha + n_bar). A BDeu alpha below 1 has no interior mode of its own,
  so the pseudo-count form keeps every entry positive (no row's likelihood collapses to zero).

The objective ``log p(observed cells | theta) + sum_v sum_jk alpha_v[j, k] log theta_v[j, k]`` (the
observed-data log-likelihood plus the log of the pseudo-count prior) never decreases from one iteration to
the next (Dempster, Laird & Rubin 1977, Theorem 1; tests assert it). The loop stops when it rises by less
than ``tol`` nats per row, or warns (:class:`EMConvergenceWarning`) at ``max_iter``.

**The posterior stored from EM**: Dirichlet(alpha + n_bar) at the fixed point, the standard fractional-count
approximation (Koller & Friedman 2009, Sec 19.3). Its mean is EM's CPT, but it
counts every incomplete row as if its expected family counts had been observed, so it ignores the share of
the variance that the missing cells carry (the missing information, Louis 1982) and is over-confident, the
more so the more cells are missing. :func:`impute_draws` is the correction measured beside it: data
augmentation (Tanner & Wong 1987), a Gibbs chain alternating CPT draws theta ~ Dirichlet(alpha + counts of
the completed table) and single-site draws of every missing cell given its Markov blanket; its completed
tables are proper multiple imputations (Rubin 1987), and the posterior is the mixture over them of the
complete-data Dirichlets (each imputation's Dirichlet(alpha + counts)), whose spread carries the missing
information.

Everything here works on the integer codes of a table (``(m, d)``, ``-1`` missing) and node positions, so the
CPT posterior (:mod:`bnrl.models.cpt`) and a model file's structure-averaged posterior
(:mod:`bnrl.models.posterior_file`) share it. torch (for the reverse pass) is imported by :func:`em_cpts`
itself, so that importing this module costs no more than numpy.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from bnrl.checks import check_int, check_number
from bnrl.errors import DataError, ModelError
from bnrl.models.diagnostics import ConvergenceWarning

__all__ = ["EMConvergenceWarning", "EMResult", "MISSING_METHODS", "available_counts", "em_cpts", "impute_draws"]

#: How a table with missing cells is fitted, by name: EM (the default), available cases, Pyro SVI.
MISSING_METHODS: tuple[str, ...] = ("em", "available", "svi")
#: Most entries of one intermediate of the E-step's contraction (rows x table), ~32 MB of float64; more rows
#: are contracted in chunks.
ROW_BUDGET = 4_000_000


class EMConvergenceWarning(ConvergenceWarning):
    """EM stopped at its ``max_iter`` guard before its objective settled within the tolerance."""


@dataclass
class EMResult:
    """What :func:`em_cpts` returns, node by node in the order of ``cards``.

    ``counts``: expected family counts at the last E-step, ``(n_cols, card)``, summing to the table's rows;
    ``cpts``: the CPTs of the M-step from them (the posterior mean of Dirichlet(alpha + counts));
    ``objective`` and ``loglik``: per E-step, the penalised and the plain observed-data log-likelihood;
    ``converged``: whether the tolerance was met before ``max_iter``.
    """

    counts: list[np.ndarray]
    cpts: list[np.ndarray]
    objective: list[float] = field(default_factory=list)
    loglik: list[float] = field(default_factory=list)
    converged: bool = False

    @property
    def n_iter(self) -> int:
        """E-steps run."""
        return len(self.objective)


def _columns(codes: np.ndarray, parents: Sequence[int], cards: Sequence[int]) -> np.ndarray:
    """Each row's parent configuration (the last parent varying fastest, pgmpy's column order)."""
    column = np.zeros(len(codes), dtype=np.int64)
    for p in parents:
        column = column * int(cards[p]) + codes[:, p]
    return column


def available_counts(codes: np.ndarray, node: int, parents: Sequence[int], cards: Sequence[int],
                     weights: np.ndarray | None = None) -> np.ndarray:
    """Counts of (parent configuration, state) of ``node`` over the rows of ``codes`` (``(m, d)``, ``-1``
    missing) that observe it and all its ``parents`` (available cases), ``(n_cols, card)``; ``weights``: one
    count per row (default 1)."""
    family = [*parents, node]
    ok = (codes[:, family] >= 0).all(axis=1)
    n_cols, card = math.prod(int(cards[p]) for p in parents), int(cards[node])
    flat = _columns(codes[ok], parents, cards) * card + codes[ok, node]
    w = None if weights is None else np.asarray(weights, dtype=float)[ok]
    return np.bincount(flat, weights=w, minlength=n_cols * card).reshape(n_cols, card).astype(float)


def _check_inputs(codes, cards, parents, alpha) -> np.ndarray:
    codes = np.asarray(codes)
    if codes.ndim != 2 or codes.shape[1] != len(cards) or len(parents) != len(cards) or len(alpha) != len(cards):
        raise ModelError(f"codes {codes.shape}, {len(cards)} cards, {len(parents)} parent lists and {len(alpha)} "
                         "priors must describe the same nodes")
    if len(codes) < 1:
        raise DataError("the table has no rows; EM needs at least one")
    empty = [j for j in range(codes.shape[1]) if not (codes[:, j] >= 0).any()]
    if empty:
        raise DataError(f"column(s) at position(s) {empty} hold no value at all, so nothing informs their CPTs; "
                        "remove them or fill them in")
    return codes


class _EStep:
    """The E-step of one DAG: the distinct incomplete rows' contraction, compiled once, reused per iteration."""

    def __init__(self, codes: np.ndarray, cards: Sequence[int], parents: Sequence[Sequence[int]]):
        import opt_einsum
        import torch

        self.torch = torch
        d = len(cards)
        self.cards, self.parents = [int(c) for c in cards], [list(p) for p in parents]
        complete = (codes >= 0).all(axis=1)
        self.complete_counts = [available_counts(codes[complete], v, self.parents[v], self.cards) for v in range(d)]
        rows, weights = (np.unique(codes[~complete], axis=0, return_counts=True) if (~complete).any()
                         else (np.empty((0, d), dtype=np.int64), np.empty(0)))
        self.weights = torch.as_tensor(weights, dtype=torch.float64)
        sym = [opt_einsum.get_symbol(k + 1) for k in range(d)]
        batch = opt_einsum.get_symbol(0)
        factors = ["".join(sym[p] for p in self.parents[v]) + sym[v] for v in range(d)]
        self.equation = ",".join(factors + [batch + s for s in sym]) + "->" + batch
        self.factor_shapes = [tuple(self.cards[p] for p in self.parents[v]) + (self.cards[v],) for v in range(d)]
        self.chunks, self.expressions = [], {}
        if len(rows):
            path, per_row = _elimination_path(self.parents, self.cards)
            step = int(max(1, min(len(rows), ROW_BUDGET // per_row)))
            for start in range(0, len(rows), step):
                part = rows[start:start + step]
                ind = []
                for u in range(d):  # e_ru: the observed state's indicator, all ones where the cell is missing
                    e = np.ones((len(part), self.cards[u]))
                    seen = part[:, u] >= 0
                    e[seen] = 0.0
                    e[np.flatnonzero(seen), part[seen, u]] = 1.0
                    ind.append(torch.as_tensor(e, dtype=torch.float64))
                self.chunks.append((slice(start, start + len(part)), ind))
                if len(part) not in self.expressions:
                    self.expressions[len(part)] = opt_einsum.contract_expression(
                        self.equation, *self.factor_shapes, *[(len(part), c) for c in self.cards], optimize=path)

    def __call__(self, cpts: Sequence[np.ndarray]) -> tuple[list[np.ndarray], float]:
        """``(expected counts per node, observed-data log-likelihood)`` at the CPTs ``cpts``."""
        torch = self.torch
        loglik = float(sum((c * np.log(t)).sum() for c, t in zip(self.complete_counts, cpts, strict=True)))
        counts = [c.copy() for c in self.complete_counts]
        if not self.chunks:
            return counts, loglik
        theta = [torch.tensor(np.asarray(t, dtype=float).reshape(s), dtype=torch.float64, requires_grad=True)
                 for t, s in zip(cpts, self.factor_shapes, strict=True)]
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # small contractions: on a loaded machine torch's thread pool spins (10x slower)
        try:
            for rows, ind in self.chunks:
                like = self.expressions[ind[0].shape[0]](*theta, *ind, backend="torch")
                if not bool((like > 0).all()):
                    raise ModelError("a row's observed cells have probability zero under the CPTs (underflow on a "
                                     "very large network); fit with method='available'")
                part = (self.weights[rows] * torch.log(like)).sum()
                part.backward()
                loglik += float(part.detach())
        finally:
            torch.set_num_threads(threads)
        for v, t in enumerate(theta):  # theta d/dtheta of sum_r w_r log P_r: the incomplete rows' expected counts
            counts[v] += (t.detach() * t.grad).numpy().reshape(counts[v].shape)
        return counts, loglik


def _elimination_path(parents: Sequence[Sequence[int]], cards: Sequence[int]) -> tuple[list[tuple[int, ...]], int]:
    """An opt_einsum path for the E-step's contraction (operands: the d CPTs, then the d indicators) by variable
    elimination, and the largest intermediate's entries per row.

    Each indicator is first multiplied into its node's CPT (scope: row, family); then the variables are summed
    out one at a time in the min-weight order (the next variable is the one whose neighbours' joint table is
    smallest; Koller & Friedman 2009, Sec 9.4.3), the operands holding it multiplied pairwise. Every
    intermediate's scope is then the row and one elimination clique, so memory and time stay bounded by the
    DAG's induced width; opt_einsum's own greedy order, free to form outer products of indicators over the
    shared row index, built intermediates of 1e10 entries on hill-climb DAGs of the child network.
    """
    d = len(cards)
    ops: list[set] = [{*parents[v], v} for v in range(d)] + [{u} for u in range(d)]
    path: list[tuple[int, ...]] = []

    def contract(i: int, j: int) -> None:
        merged = ops[i] | ops[j]
        for k in sorted((i, j), reverse=True):
            del ops[k]
        ops.append(merged)
        path.append((i, j))

    for v in range(d):  # the indicator of v (now at position d - v after earlier merges) into v's CPT
        contract(0, d - v)
    widest = max(math.prod(cards[u] for u in scope) for scope in ops)
    left = set(range(d))
    while left:
        def weight(x: int) -> int:
            return math.prod(cards[u] for u in set().union(*(o for o in ops if x in o)))

        x = min(sorted(left), key=weight)
        widest = max(widest, weight(x))
        holding = [k for k, o in enumerate(ops) if x in o]
        while len(holding) > 1:
            contract(holding[0], holding[1])
            holding = [k for k, o in enumerate(ops) if x in o]
        for o in ops:
            o.discard(x)  # summed out (opt_einsum drops an index no later operand or the output holds)
        left.discard(x)
    while len(ops) > 1:
        contract(0, 1)
    return path, int(widest)


def em_cpts(codes: np.ndarray, cards: Sequence[int], parents: Sequence[Sequence[int]], alpha: Sequence[np.ndarray],
            init: Sequence[np.ndarray | None] | None = None, tol: float = 1e-6, max_iter: int = 500,
            what: str = "EM") -> EMResult:
    """EM for every CPT of one DAG on a table with missing cells (the module docstring's E- and M-steps).

    Parameters
    ----------
    codes : array (m, d)
        The table's state codes, ``-1`` for a missing cell.
    cards : sequence of int
        Every node's number of states, in the columns' order.
    parents : sequence of sequences of int
        Every node's parents (column positions) in its CPT's column order; together a DAG.
    alpha : sequence of arrays (n_cols, card)
        The Dirichlet prior's concentrations (BDeu), all > 0.
    init : sequence of arrays or None, optional
        Starting CPTs (a ``None`` entry, or no ``init``: the available-case posterior mean of that node, which
        is the complete-data answer on complete rows). A structure-averaged fit starts each DAG from the
        CPTs that earlier DAGs with the same family converged to.
    tol : float
        Stop once the objective rises by less than ``tol`` nats per row over one iteration.
    max_iter : int
        E-steps at most; reaching it without meeting ``tol`` warns :class:`EMConvergenceWarning`.
    what : str
        The fit's name in the warning.

    Returns
    -------
    EMResult
        The expected counts (the Dirichlet posterior is ``alpha + counts``) and CPTs at the fixed point, and
        the objective and log-likelihood per iteration.
    """
    check_number("tol", tol, above=0)
    check_int("max_iter", max_iter, minimum=1)
    codes = _check_inputs(codes, cards, parents, alpha)
    d = len(cards)
    alpha = [np.asarray(a, dtype=float) for a in alpha]
    cpts = []
    for v in range(d):
        start = None if init is None else init[v]
        if start is None:
            a = alpha[v] + available_counts(codes, v, parents[v], cards)
            start = a / a.sum(axis=1, keepdims=True)
        cpts.append(np.asarray(start, dtype=float))
    estep = _EStep(codes, cards, parents)
    result = EMResult(counts=[], cpts=cpts)
    m = len(codes)
    for _ in range(int(max_iter)):
        counts, loglik = estep(cpts)
        objective = loglik + float(sum((a * np.log(t)).sum() for a, t in zip(alpha, cpts, strict=True)))
        post = [a + c for a, c in zip(alpha, counts, strict=True)]
        result.counts, result.loglik, result.objective = counts, [*result.loglik, loglik], [*result.objective,
                                                                                             objective]
        cpts = [p / p.sum(axis=1, keepdims=True) for p in post]
        result.cpts = cpts
        if not estep.chunks or (len(result.objective) > 1 and result.objective[-1] - result.objective[-2] < tol * m):
            result.converged = True
            break
    if not result.converged:
        rise = result.objective[-1] - result.objective[-2] if len(result.objective) > 1 else float("nan")
        warnings.warn(EMConvergenceWarning(
            f"{what}: EM stopped at max_iter={max_iter} with the objective still rising by {rise / m:.2g} nats per "
            f"row (tolerance {tol:g}); raise max_iter, or loosen tol"), stacklevel=2)
    return result


def impute_draws(codes: np.ndarray, cards: Sequence[int], parents: Sequence[Sequence[int]],
                 alpha: Sequence[np.ndarray], cpts: Sequence[np.ndarray], n_imputations: int,
                 seed: int | Sequence[int] = 0,
                 burn_in: int = 5, thin: int = 2) -> list[list[np.ndarray]]:
    """Proper multiple imputations by data augmentation (Tanner & Wong 1987): the family counts of
    ``n_imputations`` completed tables, ``[imputation][node] -> (n_cols, card)``.

    The chain starts from ``cpts`` (EM's fixed point) and alternates (i) every missing cell drawn from its
    full conditional given the row's other cells and the current CPTs, node by node (single-site Gibbs over
    the Markov blanket: ``P(x_v | rest) ∝ theta_v[pa_v, x_v] prod_{c child of v} theta_c[pa_c, x_c]``,
    vectorised over the rows missing ``v``), and (ii) every CPT drawn from Dirichlet(alpha + counts of the
    completed table). After ``burn_in`` sweeps, every ``thin``-th completed table is kept. Same seed, same
    imputations. The posterior of the CPTs is then the equal mixture over the imputations of
    Dirichlet(alpha + counts_i) (Rubin 1987: multiple imputation's posterior as the average of the completed
    data's posteriors)."""
    check_int("n_imputations", n_imputations, minimum=1)
    check_int("burn_in", burn_in, minimum=0)
    check_int("thin", thin, minimum=1)
    codes = _check_inputs(codes, cards, parents, alpha)
    rng = np.random.default_rng(seed)
    d = len(cards)
    cards = [int(c) for c in cards]
    parents = [list(p) for p in parents]
    children = [[c for c in range(d) if v in parents[c]] for v in range(d)]
    alpha = [np.asarray(a, dtype=float) for a in alpha]
    theta = [np.asarray(t, dtype=float) for t in cpts]
    hole = codes < 0
    x = codes.copy()
    for v in range(d):  # start: each missing cell from its CPT given whatever the parents are now (forward)
        rows = np.flatnonzero(hole[:, v])
        if len(rows):
            probs = theta[v][_columns(x[rows], parents[v], cards)]
            x[rows, v] = _categorical(probs, rng)
    order = [v for v in range(d) if hole[:, v].any()]
    out = []
    for sweep in range(burn_in + thin * int(n_imputations)):
        for v in order:
            rows = np.flatnonzero(hole[:, v])
            sub = x[rows]
            logp = np.log(theta[v][_columns(sub, parents[v], cards)])
            for c in children[v]:
                for k in range(cards[v]):  # the child's CPT entry with v set to k
                    sub[:, v] = k
                    logp[:, k] += np.log(theta[c][_columns(sub, parents[c], cards), sub[:, c]])
            logp -= logp.max(axis=1, keepdims=True)
            p = np.exp(logp)
            x[rows, v] = _categorical(p / p.sum(axis=1, keepdims=True), rng)
        counts = [available_counts(x, v, parents[v], cards) for v in range(d)]
        for v in range(d):
            g = rng.standard_gamma(alpha[v] + counts[v])
            theta[v] = np.maximum(g, 1e-300) / np.maximum(g, 1e-300).sum(axis=1, keepdims=True)
        if sweep >= burn_in and (sweep - burn_in) % thin == thin - 1:
            out.append(counts)
    return out


def _categorical(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row of ``probs`` (``(n, k)``, rows summing to 1)."""
    u = rng.random((len(probs), 1))
    return np.minimum((np.cumsum(probs, axis=1) < u).sum(axis=1), probs.shape[1] - 1)

