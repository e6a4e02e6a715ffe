"""Dirichlet priors over the columns of a Bayesian network's CPTs, and their posterior (Pyro).

A discrete Bayesian network is the pair B = <G, P> (paper Sec 2.1, eqs. 4-5): the DAG G and, for every node
X_i, the conditional probability table P(X_i | Pa(X_i)) whose joint product is P. Sec 3.4 Step 7 reads "the
conditional probability table of the Bayesian network is optimized"; here, with G fixed, the CPTs are learnt
from data the Bayesian way. Every column of every CPT (one column per configuration of the node's parents)
gets a Dirichlet prior,

    theta_{i, j} ~ Dirichlet(alpha_{i, j}),        x_{n, i} | pa_n = j ~ Categorical(theta_{i, j}),

and the posterior over the theta's is computed one of three ways:

* ``"conjugate"`` (exact, complete data): the Dirichlet is conjugate to the categorical likelihood, so the
  posterior is Dirichlet(alpha + counts), column by column.
* ``"svi"`` (approximate, any data, missing cells allowed): Pyro SVI with ``TraceEnum_ELBO``; the missing
  cells are discrete latent sites that Pyro enumerates in parallel, and the guide is a mean-field product
  of Dirichlets (one learnt concentration array per ``theta`` site). With complete data that family holds
  the exact posterior; with missing data the true posterior is a mixture and the guide is an approximation.
* ``"nuts"`` (sampling check, complete data): NUTS over the ``theta`` sites of the same Pyro model.

:func:`cpt_model` is a plain Pyro model in the style of the Pyro examples: named ``pyro.sample`` sites
``theta_{node}`` inside a ``pyro.plate`` over parent configurations and ``x_{node}`` inside
``pyro.plate("data", N)``; :func:`cpt_guide` is the Dirichlet guide beside it. :class:`CPTPosterior` wraps
them behind an sklearn/pgmpy-shaped ``fit`` and hands back pgmpy networks.

Column order follows pgmpy's :class:`~pgmpy.factors.discrete.TabularCPD`: the parent configurations are
counted in mixed radix with the LAST parent varying fastest. Arrays here are ``(n_cols, card)`` (one row per
parent configuration); pgmpy's CPD values are the transpose, ``(card, n_cols)``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import warnings
from collections.abc import Hashable, Mapping, Sequence
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd
import pyro
import pyro.distributions as dist
import torch
from pyro import poutine
from pyro.distributions import constraints

from bnrl import _quiet  # noqa: F401
from bnrl.checks import check_choice, check_int, check_number, check_probability, check_type
from bnrl.errors import (
    ConfigError,
    DataError,
    DuplicateColumnError,
    EmptyDataError,
    ModelError,
    NodeMismatchError,
)
from bnrl.graphs import check_dag
from bnrl.inference.posterior import posterior_query
from bnrl.models.cpt_structure import CPTStructure, _plain
from bnrl.models.diagnostics import mcmc_diagnostics, warn_unconverged
from bnrl.models.dirichlet import (
    CPT_PRIORS,
    DEFAULT_UNSEEN,
    ESS_PRIORS,
    UNSEEN_ROWS,
    dirichlet_marginals,
    dirichlet_posterior,
    prior_concentrations,
    tie_unseen,
)
from bnrl.models.em import em_cpts

__all__ = [
    "METHODS",
    "PRIORS",
    "CPTPosterior",
    "CPTStructure",
    "cpt_guide",
    "cpt_model",
    "cpt_prior",
]

#: Values accepted by :meth:`CPTPosterior.fit`'s ``method``.
METHODS: tuple[str, ...] = ("auto", "conjugate", "em", "svi", "nuts", "available")
#: Named priors accepted by :class:`CPTPosterior` (or pass a dict of concentration arrays).
PRIORS: tuple[str, ...] = (*CPT_PRIORS, "uniform")

_DTYPE = torch.float64  # float32 Dirichlet draws with small concentrations underflow to exactly 0


# ----------------------------------------------------------------------------------------------------------
# the Pyro model and guide
# ----------------------------------------------------------------------------------------------------------
def cpt_prior(structure: CPTStructure, alpha: Mapping[Hashable, torch.Tensor]) -> dict[Hashable, torch.Tensor]:
    """Sample every CPT from its Dirichlet prior: site ``theta_{node}``, shape ``(n_cols, card)``.

    Each column is drawn inside ``pyro.plate("{node}_parent_configs", n_cols)``. With ``alpha`` replaced by
    the posterior concentrations this samples the (conjugate or variational) posterior, which is how
    :meth:`CPTPosterior.posterior_samples` uses it through :class:`pyro.infer.Predictive`.
    """
    theta = {}
    for node in structure.nodes:
        n_cols, _ = structure.shape(node)
        with pyro.plate(f"{node}_parent_configs", n_cols, dim=-1):
            theta[node] = pyro.sample(f"theta_{node}", dist.Dirichlet(alpha[node]))
    return theta


def cpt_model(
    data: Mapping[Hashable, torch.Tensor] | None,
    structure: CPTStructure,
    alpha: Mapping[Hashable, torch.Tensor],
    num_rows: int | None = None,
) -> dict[Hashable, torch.Tensor]:
    """Dirichlet-categorical Bayesian network over the CPT columns (Sec 2.1 eqs. 4-5; Sec 3.4 Step 7).

    For each node in topological order: ``theta_{node} ~ Dirichlet(alpha[node])`` inside a plate over the
    node's parent configurations (shape ``(n_cols, card)``), then inside ``pyro.plate("data", N)`` the codes
    ``x_{node} ~ Categorical(theta_{node}[column of the row's parent codes])``.

    Parameters
    ----------
    data : dict of torch.LongTensor or None
        ``node -> codes`` of shape ``(N,)`` (see :meth:`CPTStructure.encode`); ``-1`` marks a missing cell.
        A node with missing cells is observed through ``obs_mask`` and its missing cells are latent discrete
        sites marked ``infer={"enumerate": "parallel"}``, so ``TraceEnum_ELBO`` sums them out exactly. With
        ``data=None`` the model samples ``num_rows`` rows from the prior (prior predictive).
    structure : CPTStructure
        Nodes, states and parents.
    alpha : dict of torch.Tensor
        ``node -> concentrations`` of shape ``(n_cols, card)``, all positive.
    num_rows : int, optional
        Rows to generate when ``data`` is None (default 1).

    Returns
    -------
    dict
        ``node -> codes`` of the rows (observed, imputed or generated).

    Notes
    -----
    The model is written for one unbatched draw of ``theta`` (SVI, NUTS, sequential ``Predictive``).
    """
    if data is None:
        n = 1 if num_rows is None else int(num_rows)
    else:
        n = int(next(iter(data.values())).shape[0])
    theta = cpt_prior(structure, alpha)
    rows = pyro.plate("data", n, dim=-1)
    values: dict[Hashable, torch.Tensor] = {}
    for node in structure.nodes:
        column = structure.column_index(node, values)
        probs = theta[node][column]
        with rows:
            fn = dist.Categorical(probs=probs)
            obs = None if data is None else data[node]
            if obs is None:
                values[node] = pyro.sample(f"x_{node}", fn)
            else:
                observed = obs >= 0
                if bool(observed.all()):
                    values[node] = pyro.sample(f"x_{node}", fn, obs=obs)
                else:
                    # pyro 1.9 drops ``infer=`` on the ``x_{node}_unobserved`` site that obs_mask creates,
                    # so mark it for parallel enumeration through infer_config instead
                    with poutine.infer_config(config_fn=_enumerate_latent):
                        values[node] = pyro.sample(
                            f"x_{node}",
                            fn,
                            obs=obs.clamp(min=0),  # masked cells need a valid placeholder code
                            obs_mask=observed,
                            infer={"enumerate": "parallel"},
                        )
    return values


def _enumerate_latent(msg) -> dict:
    """``infer`` config of the latent half of an ``obs_mask`` site: enumerate it in parallel."""
    return {} if msg["is_observed"] else {"enumerate": "parallel"}


def cpt_guide(
    data: Mapping[Hashable, torch.Tensor] | None,
    structure: CPTStructure,
    alpha: Mapping[Hashable, torch.Tensor],
    num_rows: int | None = None,
    init: Mapping[Hashable, torch.Tensor] | None = None,
) -> dict[Hashable, torch.Tensor]:
    """Mean-field Dirichlet guide for :func:`cpt_model`: ``theta_{node} ~ Dirichlet(q_concentration_{node})``.

    One ``pyro.param`` per ``theta`` site, shape ``(n_cols, card)``, constrained positive and initialised
    from ``init`` (default: the prior ``alpha``). Bind ``init`` with :func:`functools.partial` before handing
    the guide to SVI. The missing cells of the model are enumerated, so they need no guide sites.
    """
    start = alpha if init is None else init
    theta = {}
    for node in structure.nodes:
        n_cols, _ = structure.shape(node)
        q = pyro.param(
            f"q_concentration_{node}", lambda node=node: start[node].clone(), constraint=constraints.positive
        )
        with pyro.plate(f"{node}_parent_configs", n_cols, dim=-1):
            theta[node] = pyro.sample(f"theta_{node}", dist.Dirichlet(q))
    return theta


# ----------------------------------------------------------------------------------------------------------
# the estimator
# ----------------------------------------------------------------------------------------------------------
class CPTPosterior:
    """Bayesian CPT learning for a fixed DAG: Dirichlet priors over every CPT column and their posterior.

    The structure G of B = <G, P> (Sec 2.1 eqs. 4-5) is given; ``fit`` optimises the conditional probability
    tables P (Sec 3.4 Step 7) by computing their posterior, exactly (conjugate update) or with Pyro (SVI with
    a Dirichlet guide, which also handles missing cells, or NUTS as a sampling check).

    Parameters
    ----------
    graph : networkx.DiGraph or pgmpy DAG / DiscreteBayesianNetwork
        The DAG. A ``DiscreteBayesianNetwork`` with CPDs also gives the states (and each node's parent order)
        of the nodes that have a CPD.
    states : dict, optional
        ``node -> list of states``, overriding the network's. Nodes without known states get the sorted
        distinct observed values of their column at ``fit``.
    prior : {"bdeu", "bds", "k2", "jeffreys", "perks", "hierarchical", "uniform"} or dict
        A name of :data:`bnrl.models.dirichlet.CPT_PRIORS` builds each CPT's prior from its family's counts
        by :func:`bnrl.models.dirichlet.prior_concentrations` (its docstring gives each prior and its source):
        ``"bdeu"``: alpha = ``equivalent_sample_size / (card * n_cols)`` in every cell (the whole network's
        prior counts equal one sample of that size); ``"bds"``: the same mass spread over the observed parent
        configurations only; ``"k2"``, ``"jeffreys"``, ``"perks"``: 1, 1/2 and 1/card in every cell;
        ``"hierarchical"``: every row of a CPT shares a base distribution, alpha = s * base, both set by
        empirical Bayes from the family's counts (base = the child's pooled distribution under a weak prior
        of mass ``equivalent_sample_size``), so a sparse row shrinks toward the child's pooled distribution.
        With missing cells the counts are those of the rows observing the family. ``"uniform"``: every cell
        is ``concentration`` (default 1.0). A dict gives each node's concentrations, an array broadcastable
        to ``(n_cols, card)`` (one row per parent configuration in pgmpy's column order).
    equivalent_sample_size : float
        The equivalent sample size of ``"bdeu"``, ``"bds"`` and ``"hierarchical"``, > 0.
    concentration : float, optional
        The cell concentration of ``prior="uniform"``, > 0.
    unseen : {"independent", "tied"} or None
        How the parent configurations no row observing the family shows are drawn
        (:data:`bnrl.models.dirichlet.UNSEEN_ROWS`): ``"tied"`` as one default row holding the sum of their
        concentrations (:func:`bnrl.models.dirichlet.tie_unseen`), ``"independent"`` each on its own. None: the
        default (:data:`bnrl.models.dirichlet.DEFAULT_UNSEEN`) for the Dirichlet posteriors; NUTS draws the
        independent rows' model, so it is ``"independent"`` there.

    Attributes
    ----------
    structure_ : CPTStructure
        Nodes (topological order), states and parents used by the fit.
    alpha_ : dict of numpy.ndarray
        Prior concentrations, ``(n_cols, card)`` per node.
    alpha_post_ : dict of numpy.ndarray or None
        Posterior concentrations (``"conjugate"``: exact; ``"svi"``: the fitted guide, approximate with
        missing data). None after ``"nuts"``.
    samples_ : dict of numpy.ndarray or None
        NUTS draws, ``(num_samples, n_cols, card)`` per node; None otherwise.
    diagnostics_ : pandas.DataFrame or None
        After ``"nuts"``: split R-hat, bulk and tail ESS and divergences per parameter
        (:func:`bnrl.models.diagnostics.fit_diagnostics`); a fit past the thresholds also warned.
    counts_ : dict of numpy.ndarray
        Counts of each (parent configuration, state) over the rows where the node and its parents are observed.
    method_ : str
        The method used (``"auto"`` resolved).
    unseen_ : str or None
        How the fit draws the unseen rows (``unseen`` resolved).
    tied_ : dict of numpy.ndarray
        ``node -> mask`` of its tied rows (nodes with fewer than two unseen rows absent); their ``alpha_post_``
        rows hold the tied concentration.
    em_ : bnrl.models.em.EMResult or None
        After ``"em"``: the expected counts, the CPTs and the objective per iteration; None otherwise.
    losses_ : list of float
        SVI loss (negative ELBO, up to a constant when cells are missing) per step; empty otherwise.

    Examples
    --------
    >>> import networkx as nx
    >>> df = pd.DataFrame({"a": ["x", "y", "x", "x"], "b": [0, 1, 1, 1]})
    >>> post = CPTPosterior(nx.DiGraph([("a", "b")]), prior="k2").fit(df, method="conjugate")
    >>> post.alpha_post_["b"].tolist()
    [[2.0, 3.0], [1.0, 2.0]]
    """

    def __init__(
        self,
        graph,
        states: Mapping[Hashable, Sequence] | None = None,
        prior: str | Mapping[Hashable, Any] = "bdeu",
        equivalent_sample_size: float = 1.0,
        concentration: float | None = None,
        unseen: str | None = None,
    ) -> None:
        self.graph = graph
        self.states = states
        self.prior = prior
        self.equivalent_sample_size = equivalent_sample_size
        self.concentration = concentration
        if unseen is not None:
            check_choice("unseen", unseen, UNSEEN_ROWS)
        self.unseen = unseen
        self._dag = check_dag(graph)
        self._check_prior_options()
        self._known_states, self._parent_order = self._read_graph(graph, states)
        self.structure_: CPTStructure | None = None
        self.alpha_: dict[Hashable, np.ndarray] | None = None
        self.alpha_post_: dict[Hashable, np.ndarray] | None = None
        self.samples_: dict[Hashable, np.ndarray] | None = None
        self.diagnostics_: pd.DataFrame | None = None
        self.counts_: dict[Hashable, np.ndarray] | None = None
        self.method_: str | None = None
        self.losses_: list[float] = []
        self.em_ = None
        self.unseen_: str | None = None
        self.tied_: dict[Hashable, np.ndarray] = {}

    # --- set-up --------------------------------------------------------------------------------------------
    def _check_prior_options(self) -> None:
        prior = self.prior
        if isinstance(prior, Mapping):
            if self.concentration is not None:
                raise ConfigError("concentration applies only to prior='uniform'; a dict prior gives its own")
            return
        check_choice("prior", prior, PRIORS, hint="or a dict node -> concentration array of shape (n_cols, card)")
        check_number("equivalent_sample_size", self.equivalent_sample_size, above=0)
        if prior == "uniform":
            check_number("concentration", self.concentration, above=0, optional=True)
        elif prior in ESS_PRIORS and self.concentration is not None:
            raise ConfigError(f"concentration applies only to prior='uniform'; {prior!r} uses "
                              "equivalent_sample_size")
        elif self.concentration is not None:
            raise ConfigError(f"prior={prior!r} fixes its concentrations; use prior='uniform' to choose one")

    def _read_graph(self, graph, states) -> tuple[dict, dict]:
        nodes = list(self._dag.nodes)
        known: dict[Hashable, list] = {}
        order: dict[Hashable, list] = {v: list(self._dag.predecessors(v)) for v in nodes}
        get_cpds = getattr(graph, "get_cpds", None)
        if callable(get_cpds) and hasattr(graph, "states"):
            for cpd in get_cpds() or []:
                var = cpd.variable
                known[var] = list(cpd.state_names[var])
                if set(cpd.variables[1:]) == set(order[var]):
                    order[var] = list(cpd.variables[1:])
        if states is not None:
            check_type("states", states, Mapping, hint="a dict node -> list of states")
            extra = [v for v in states if v not in set(nodes)]
            if extra:
                raise NodeMismatchError(
                    f"states name node(s) {extra} that are not in the graph; its nodes are {nodes}"
                )
            for v, s in states.items():
                s = list(s) if not isinstance(s, str) else [s]
                if len(s) < 1 or len(set(s)) != len(s):
                    raise ConfigError(f"states of {v!r} must be a non-empty list without repeats, got {s}")
                known[v] = s
        return known, order

    def _build_structure(self, frame: pd.DataFrame) -> CPTStructure:
        nodes = list(self._dag.nodes)
        position = {v: k for k, v in enumerate(nodes)}
        topo = list(nx.lexicographical_topological_sort(self._dag, key=lambda v: position[v]))
        states = {}
        for v in topo:
            if v in self._known_states:
                states[v] = list(self._known_states[v])
                continue
            observed = pd.unique(frame[v].dropna())
            if len(observed) == 0:
                raise DataError(
                    f"column {v!r} holds no observed values, so its states cannot be inferred; "
                    "pass them with CPTPosterior(..., states={...})"
                )
            values = [_plain(u) for u in observed]
            if all(isinstance(u, float) and u.is_integer() for u in values):
                values = [int(u) for u in values]
            try:
                values = sorted(values)
            except TypeError:
                values = sorted(values, key=str)
            states[v] = values
        return CPTStructure(topo, states, {v: self._parent_order[v] for v in topo})

    def _prior_alpha(self, s: CPTStructure, counts: Mapping[Hashable, np.ndarray]) -> dict[Hashable, np.ndarray]:
        alpha = {}
        if isinstance(self.prior, Mapping):
            missing = [v for v in s.nodes if v not in self.prior]
            extra = [v for v in self.prior if v not in set(s.nodes)]
            if missing or extra:
                raise NodeMismatchError(
                    f"the prior dict does not name the graph's nodes: missing {missing}, extra {extra}"
                )
        for v in s.nodes:
            shape = s.shape(v)
            if isinstance(self.prior, Mapping):
                raw = np.asarray(self.prior[v], dtype=float)
                try:
                    a = np.broadcast_to(raw, shape).astype(float)
                except ValueError:
                    raise ConfigError(
                        f"prior concentrations of {v!r} have shape {raw.shape}; they must broadcast to "
                        f"(n_cols, card) = {shape} (one row per parent configuration)"
                    ) from None
            elif self.prior in CPT_PRIORS:  # the prior read from the family's (available) counts
                a = prior_concentrations(counts[v], self.prior, self.equivalent_sample_size)
            else:
                a = np.full(shape, 1.0 if self.concentration is None else float(self.concentration))
            if not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise ConfigError(
                    f"prior concentrations of {v!r} must all be finite and > 0; got min {np.nanmin(a):.4g}"
                )
            alpha[v] = a
        return alpha

    def _check_frame(self, data) -> pd.DataFrame:
        check_type("data", data, pd.DataFrame, hint="a pandas DataFrame with one column per node", error=DataError)
        if data.columns.has_duplicates:
            dup = sorted({str(c) for c in data.columns[data.columns.duplicated()]})
            raise DuplicateColumnError(f"data columns repeat: {dup}; give each node one column")
        nodes = list(self._dag.nodes)
        missing = [v for v in nodes if v not in set(data.columns)]
        extra = [c for c in data.columns if c not in set(nodes)]
        if missing or extra:
            raise NodeMismatchError(
                f"the data's columns and the graph's nodes differ: missing {missing}, extra {extra}; "
                "pass one column per node"
            )
        if len(data) < 1:
            raise EmptyDataError("data has no rows; fit needs at least one row")
        return data

    # --- fitting -------------------------------------------------------------------------------------------
    def fit(
        self,
        data: pd.DataFrame,
        method: str = "auto",
        num_samples: int = 500,
        num_steps: int = 1000,
        seed: int = 0,
        *,
        num_warmup: int | None = None,
        learning_rate: float = 0.01,
        show_progress: bool = True,
    ) -> CPTPosterior:
        """Compute the posterior of every CPT column from ``data`` (Sec 3.4 Step 7).

        Parameters
        ----------
        data : pandas.DataFrame
            One column per graph node holding that node's states; NaN/None marks a missing cell.
        method : {"auto", "conjugate", "em", "svi", "nuts", "available"}
            ``"auto"``: ``"conjugate"`` on complete data, ``"em"`` when cells are missing.
            ``"conjugate"``: exact Dirichlet(alpha + counts), complete data only. ``"em"``: EM for the CPTs
            (:func:`bnrl.models.em.em_cpts`; exact E-steps, valid under MAR) and the posterior
            Dirichlet(alpha + expected counts at the fixed point), the fractional-count approximation (its
            mean is EM's answer; it ignores the missing information's share of the variance, Louis 1982);
            the run is kept as ``em_`` (objective per iteration); on complete data it equals
            ``"conjugate"``. ``"svi"``: Pyro SVI with
            ``TraceEnum_ELBO`` and the Dirichlet guide :func:`cpt_guide`; missing cells are enumerated;
            approximate (mean-field) when cells are missing, exact family otherwise. ``"nuts"``: NUTS over
            the ``theta`` sites, complete data only. ``"available"``: available-case analysis (Little & Rubin
            2002, Sec 3.4): each CPT's Dirichlet(alpha + counts) over the rows where its node and parents are
            all observed; exact on complete data, valid under MCAR, and it ignores what the incomplete rows
            say about a family (wider, not narrower, than the full-information posterior); no optimisation,
            so fast where SVI's enumeration is slow.
        num_samples : int
            NUTS draws kept (``"nuts"`` only).
        num_steps : int
            SVI steps (``"svi"`` only).
        seed : int
            Seed for ``pyro.set_rng_seed``; the same seed gives the same result.
        num_warmup : int, optional
            NUTS warm-up steps (default ``num_samples``).
        learning_rate : float
            Initial ClippedAdam step size of SVI on the log-concentrations (decays tenfold over
            ``num_steps``). SVI starts from alpha + the counts over the rows where each family is observed,
            rescaled to all rows (exact on complete data), and refines it; the returned concentrations are
            the geometric mean of the iterates over the last quarter of the steps.
        show_progress : bool
            Show a tqdm bar over SVI steps / the NUTS progress bar.

        Returns
        -------
        CPTPosterior
            ``self``, with ``structure_``, ``alpha_``, ``counts_`` and ``alpha_post_`` or ``samples_`` set.

        Raises
        ------
        NodeMismatchError
            The columns are not the graph's nodes.
        DataError
            A value that is not a state of its node, no rows, or ``"conjugate"`` / ``"nuts"`` with missing cells.
        ConfigError
            Unknown method or out-of-range options.
        """
        check_choice("method", method, METHODS)
        check_int("num_samples", num_samples, minimum=1)
        check_int("num_steps", num_steps, minimum=1)
        check_int("num_warmup", num_warmup, minimum=0, optional=True)
        check_number("learning_rate", learning_rate, above=0)
        check_int("seed", seed)

        frame = self._check_frame(data)
        structure = self._build_structure(frame)
        codes = structure.encode(frame)
        counts = _family_counts(structure, codes)
        alpha = self._prior_alpha(structure, counts)
        n_missing = int(sum(int((c < 0).sum()) for c in codes.values()))
        if method == "auto":
            method = "em" if n_missing else "conjugate"
        if n_missing and method in ("conjugate", "nuts"):
            raise DataError(
                f"data has {n_missing} missing cell(s); method={method!r} needs complete data. Use "
                "method='em' (EM over the missing values) or 'svi' (Pyro enumerates them), or drop the "
                "incomplete rows first"
            )

        self.structure_, self.alpha_ = structure, alpha
        self.counts_ = counts
        self.alpha_post_, self.samples_, self.losses_, self.diagnostics_ = None, None, [], None
        self.n_rows_, self.n_missing_ = len(frame), n_missing
        self.em_ = None
        pyro.set_rng_seed(int(seed))
        if method in ("conjugate", "available"):  # available: the counts of the rows observing each family
            self.alpha_post_ = {v: dirichlet_posterior(alpha[v], self.counts_[v]) for v in structure.nodes}
        elif method == "em":
            s, pos = structure, {v: j for j, v in enumerate(structure.nodes)}
            self.em_ = em_cpts(np.stack([codes[v].numpy() for v in s.nodes], axis=1), [s.card(v) for v in s.nodes],
                               [[pos[p] for p in s.parents[v]] for v in s.nodes], [alpha[v] for v in s.nodes],
                               what="CPTPosterior.fit(method='em')")
            self.alpha_post_ = {v: alpha[v] + self.em_.counts[pos[v]] for v in s.nodes}
        elif method == "svi":
            self._fit_svi(codes, num_steps, learning_rate, show_progress)
        else:
            if self.unseen == "tied":
                raise ConfigError("unseen='tied' draws a Dirichlet posterior's unseen rows as one; NUTS draws the "
                                  "independent rows' model. Use method='conjugate', 'em' or 'svi', or unseen=None")
            self._fit_nuts(codes, num_samples, num_samples if num_warmup is None else num_warmup, show_progress)
        self.method_ = method
        self.unseen_ = "independent" if method == "nuts" else (self.unseen or DEFAULT_UNSEEN)
        self.tied_ = {}
        if self.unseen_ == "tied":  # the rows no row observing the family shows, drawn as one (tie_unseen)
            for v in structure.nodes:
                self.alpha_post_[v], mask = tie_unseen(self.alpha_post_[v], self.counts_[v])
                if mask is not None:
                    self.tied_[v] = mask
        return self

    def _fit_svi(self, codes, num_steps: int, lr: float, show_progress: bool) -> None:
        from pyro.infer import SVI, TraceEnum_ELBO
        from pyro.optim import ClippedAdam
        from tqdm.auto import tqdm

        s = self.structure_
        alpha_t = _tensors(self.alpha_)
        # start from alpha + available-case counts, rescaled to all rows: exact on complete data and near the
        # optimum otherwise. (Started from a small BDeu alpha, the reparameterised Dirichlet gradients push the
        # concentrations towards 0 and SVI converges poorly.)
        init = {}
        for v in s.nodes:
            c = self.counts_[v]
            init[v] = self.alpha_[v] + (self.n_rows_ / c.sum() if c.sum() > 0 else 0.0) * c
        guide = functools.partial(cpt_guide, init=_tensors(init))
        elbo = TraceEnum_ELBO(max_plate_nesting=1)
        optim = ClippedAdam({"lr": lr, "lrd": 0.1 ** (1.0 / num_steps), "clip_norm": 10.0})
        tail = max(1, num_steps // 4)  # Polyak-average the log-concentrations over the last quarter of steps
        sums = {v: np.zeros(s.shape(v)) for v in s.nodes}
        with pyro.get_param_store().scope(), _default_dtype(_DTYPE), warnings.catch_warnings():
            # complete data has nothing to enumerate; TraceEnum_ELBO then says so on every step
            warnings.filterwarnings("ignore", message="TraceEnum_ELBO found no sample sites", category=UserWarning)
            svi = SVI(cpt_model, guide, optim, loss=elbo)
            bar = tqdm(range(num_steps), desc="SVI", disable=not show_progress, leave=False)
            for step in bar:
                loss = float(svi.step(codes, s, alpha_t))
                if not math.isfinite(loss):
                    raise ModelError(
                        f"SVI diverged at step {step} (loss {loss}); lower learning_rate"
                    )
                self.losses_.append(loss)
                if step % 25 == 0:
                    bar.set_postfix(loss=f"{loss:.4g}")
                if step >= num_steps - tail:
                    for v in s.nodes:
                        sums[v] += np.log(pyro.param(f"q_concentration_{v}").detach().cpu().numpy())
        self.alpha_post_ = {v: np.exp(sums[v] / tail) for v in s.nodes}

    def _fit_nuts(self, codes, num_samples: int, num_warmup: int, show_progress: bool) -> None:
        from pyro.infer import MCMC, NUTS

        s = self.structure_
        kernel = NUTS(cpt_model, max_plate_nesting=1, jit_compile=True, ignore_jit_warnings=True)
        mcmc = MCMC(kernel, num_samples=num_samples, warmup_steps=num_warmup, disable_progbar=not show_progress)
        with pyro.validation_enabled(False), warnings.catch_warnings():  # codes were checked by encode()
            warnings.filterwarnings("ignore", message=r"`torch\.jit\.trace` is deprecated", category=DeprecationWarning)
            mcmc.run(codes, s, _tensors(self.alpha_))
        draws = mcmc.get_samples()
        self.samples_ = {v: draws[f"theta_{v}"].detach().cpu().numpy().astype(float) for v in s.nodes}
        self.diagnostics_ = mcmc_diagnostics(mcmc)
        warn_unconverged(self.diagnostics_, "CPTPosterior.fit(method='nuts')")

    # --- reading the posterior -----------------------------------------------------------------------------
    def _fitted(self) -> CPTStructure:
        if self.structure_ is None:
            raise ModelError("this CPTPosterior is not fitted yet; call fit(data) first")
        return self.structure_

    def posterior_samples(self, n: int, seed: int = 0) -> dict[Hashable, torch.Tensor]:
        """``n`` posterior draws of every CPT: ``node -> tensor (n, n_cols, card)``, rows summing to 1.

        Conjugate / SVI: :class:`pyro.infer.Predictive` over :func:`cpt_prior` with the posterior
        concentrations. NUTS: ``n`` draws resampled with replacement from the stored chain.
        """
        s = self._fitted()
        check_int("n", n, minimum=1)
        pyro.set_rng_seed(int(seed))
        if self.samples_ is not None:
            rng = np.random.default_rng(int(seed))
            total = next(iter(self.samples_.values())).shape[0]
            pick = rng.integers(0, total, size=int(n))
            return {v: torch.as_tensor(self.samples_[v][pick], dtype=_DTYPE) for v in s.nodes}
        from pyro.infer import Predictive

        sites = [f"theta_{v}" for v in s.nodes]
        draws = Predictive(cpt_prior, num_samples=int(n), return_sites=sites, parallel=True)(
            s, _tensors(self.alpha_post_)
        )
        out = {v: draws[f"theta_{v}"].reshape(int(n), *s.shape(v)) for v in s.nodes}
        for v, mask in self.tied_.items():  # tied rows hold one concentration: the first one's draw is theirs
            rows = torch.as_tensor(np.flatnonzero(mask))
            out[v][:, rows] = out[v][:, rows[:1]]
        return out

    def posterior_mean(self) -> dict[Hashable, np.ndarray]:
        """Posterior mean CPT of every node, ``(n_cols, card)`` (alpha_post / row sum, or the draws' mean)."""
        s = self._fitted()
        if self.samples_ is not None:
            return {v: self.samples_[v].mean(axis=0) for v in s.nodes}
        return {v: a / a.sum(axis=1, keepdims=True) for v, a in self.alpha_post_.items()}

    def posterior_mean_model(self):
        """The network B = <G, P> (Sec 2.1 eqs. 4-5) with P = the posterior mean CPTs, checked by pgmpy."""
        return self.to_model(self.posterior_mean())

    def to_model(self, cpts: Mapping[Hashable, Any]):
        """A pgmpy ``DiscreteBayesianNetwork`` from one CPT set (e.g. one posterior draw).

        Parameters
        ----------
        cpts : dict
            ``node -> array (n_cols, card)`` whose rows sum to 1 (numpy or torch).

        Returns
        -------
        pgmpy.models.DiscreteBayesianNetwork
            With one ``TabularCPD`` per node (values ``(card, n_cols)``, ``state_names`` set); ``check_model()``
            has passed.
        """
        from pgmpy.factors.discrete import TabularCPD
        from pgmpy.models import DiscreteBayesianNetwork

        s = self._fitted()
        check_type("cpts", cpts, Mapping, hint="a dict node -> array (n_cols, card)", error=ModelError)
        missing = [v for v in s.nodes if v not in cpts]
        extra = [v for v in cpts if v not in set(s.nodes)]
        if missing or extra:
            raise NodeMismatchError(f"cpts do not name the network's nodes: missing {missing}, extra {extra}")
        model = DiscreteBayesianNetwork()
        model.add_nodes_from(s.nodes)
        model.add_edges_from((p, v) for v in s.nodes for p in s.parents[v])
        for v in s.nodes:
            table = cpts[v]
            table = table.detach().cpu().numpy() if torch.is_tensor(table) else np.asarray(table, dtype=float)
            if table.shape != s.shape(v):
                raise ModelError(f"CPT of {v!r} has shape {table.shape}; expected (n_cols, card) = {s.shape(v)}")
            if not np.all(np.isfinite(table)) or np.any(table < 0) or not np.allclose(table.sum(axis=1), 1.0):
                raise ModelError(f"CPT of {v!r} must be finite, non-negative, with each row summing to 1")
            parents = s.parents[v]
            model.add_cpds(
                TabularCPD(
                    v,
                    s.card(v),
                    table.T,
                    evidence=parents or None,
                    evidence_card=[s.card(p) for p in parents] or None,
                    state_names={u: list(s.states[u]) for u in [v, *parents]},
                )
            )
        try:
            model.check_model()
        except Exception as err:
            raise ModelError(f"the CPTs do not form a valid network: {err}") from None
        return model

    def credible_intervals(self, level: float = 0.9) -> pd.DataFrame:
        """Equal-tailed credible interval of every CPT entry, beside the prior's.

        One row per (node, parent configuration, state). Conjugate / SVI: the entry's marginal under
        Dirichlet(a) is Beta(a_k, sum(a) - a_k), whose quantiles come from ``scipy.stats.beta.ppf``; NUTS:
        the draws' empirical quantiles. The prior columns always use the Beta marginals of ``alpha_``.

        Returns
        -------
        pandas.DataFrame
            Columns ``node, column, parents, state, mean, lower, upper, prior_mean, prior_lower, prior_upper``.
        """
        s = self._fitted()
        check_probability("level", level, strict=True)
        lo_q, hi_q = (1 - level) / 2, (1 + level) / 2
        frames = []
        for v in s.nodes:
            labels = s.column_labels(v)
            p_mean, p_lo, p_hi = dirichlet_marginals(self.alpha_[v], lo_q, hi_q)
            if self.samples_ is not None:
                draws = self.samples_[v]
                mean, lo, hi = draws.mean(0), np.quantile(draws, lo_q, axis=0), np.quantile(draws, hi_q, axis=0)
            else:
                mean, lo, hi = dirichlet_marginals(self.alpha_post_[v], lo_q, hi_q)
            n_cols, card = s.shape(v)
            frames.append(
                pd.DataFrame(
                    {
                        "node": [v] * (n_cols * card),
                        "column": np.repeat(np.arange(n_cols), card),
                        "parents": np.repeat(labels, card),
                        "state": list(s.states[v]) * n_cols,
                        "mean": mean.reshape(-1),
                        "lower": lo.reshape(-1),
                        "upper": hi.reshape(-1),
                        "prior_mean": p_mean.reshape(-1),
                        "prior_lower": p_lo.reshape(-1),
                        "prior_upper": p_hi.reshape(-1),
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

    def query(self, targets, evidence=None, do=None, samples: int = 1000, level: float = 0.9, seed: int = 0):
        """P(targets | evidence, do(...)) with its credible interval over ``samples`` posterior CPT draws.

        See :func:`bnrl.inference.posterior_query` (columns ``point, mean, sd, lower, upper``).
        """
        self._fitted()
        return posterior_query(self, targets, evidence=evidence, do=do, samples=samples, level=level, seed=seed)

    def plot_cpt(self, node: Hashable, ax=None, level: float = 0.9):
        """Draw ``node``'s CPT, prior against posterior: :func:`bnrl.plots.plot_cpt` (returns its ``Axes``)."""
        from bnrl.plots import plot_cpt  # deferred: loads matplotlib

        return plot_cpt(self, node, ax=ax, level=level)


# ----------------------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _default_dtype(dtype: torch.dtype):
    """Temporarily set torch's default float dtype (Pyro's enumeration makes some factors in it)."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        yield
    finally:
        torch.set_default_dtype(old)


def _tensors(arrays: Mapping[Hashable, np.ndarray]) -> dict[Hashable, torch.Tensor]:
    return {v: torch.as_tensor(np.asarray(a, dtype=float), dtype=_DTYPE) for v, a in arrays.items()}


def _family_counts(s: CPTStructure, codes: Mapping[Hashable, torch.Tensor]) -> dict[Hashable, np.ndarray]:
    """Counts of (parent configuration, state) over the rows where the node and all its parents are observed."""
    arrays = {v: c.numpy() for v, c in codes.items()}
    out = {}
    for v in s.nodes:
        n_cols, card = s.shape(v)
        ok = arrays[v] >= 0
        for p in s.parents[v]:
            ok &= arrays[p] >= 0
        column = s.column_index(v, {p: arrays[p][ok] for p in s.parents[v]})
        flat = np.asarray(column, dtype=np.int64) * card + arrays[v][ok]
        out[v] = np.bincount(flat, minlength=n_cols * card).reshape(n_cols, card).astype(float)
    return out
