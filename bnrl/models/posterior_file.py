"""The Dirichlet posterior of a discrete model, stored beside its BIF file, and queries answered from it.

``bnrl learn --out model.bif`` and ``bnrl fit ... --out model.bif`` write two files:

* ``model.bif``: the DAG with the posterior-mean CPTs, a plain BIF file that pgmpy's ``BIFReader`` (and
  bnlearn's ``read.bif``) read as any network;
* ``model.posterior.json`` (:func:`sidecar_path`): the posterior itself, i.e. every node's states (as the
  table spells them), its parents in the CPT's column order and the Dirichlet concentrations
  ``alpha + counts`` of every CPT column, with the BDeu equivalent sample size, the number of rows, and the
  SHA-256 of the BIF file it belongs to.

Copy or move the two files together: ``bnrl query model.bif`` finds the posterior beside the BIF and answers
with credible intervals without the table; a BIF alone is answered exactly on its CPTs. A BIF edited after
the posterior was written no longer matches the recorded hash, which is a :class:`~bnrl.errors.ModelError`
(refit, or delete the sidecar to query the edited CPTs alone).

:class:`DirichletNetwork` answers queries with numpy alone: the answer under ``samples`` posterior CPT draws
by one tensor contraction (:func:`bnrl.inference.batched.batched_query`), and the point answer on the
posterior-mean CPTs by the same contraction. It imports neither pgmpy nor torch, so one query from the
command line costs little more than starting Python and pandas.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Hashable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_int, check_number, check_probability
from bnrl.errors import ModelError
from bnrl.inference.batched import batched_query, relevant_nodes
from bnrl.inference.exact import as_targets, check_assignment
from bnrl.inference.posterior import answer_frame
from bnrl.io import atomic_write_text
from bnrl.models.cpt_structure import CPTStructure
from bnrl.models.dirichlet import (
    CPT_PRIORS,
    DEFAULT_CPT_PRIOR,
    DEFAULT_UNSEEN,
    UNSEEN_ROWS,
    prior_concentrations,
    tie_unseen,
)
from bnrl.models.em import available_counts, em_cpts, impute_draws

__all__ = ["FILE_FORMAT", "FILE_MISSING_METHODS", "SIDECAR_SUFFIX", "AveragedDirichletNetwork", "DirichletNetwork",
           "dirichlet_draws", "family_concentrations", "load_posterior", "sidecar_path", "split_draws", "tied_draws",
           "unseen_words"]

FILE_FORMAT = "bnrl-dirichlet-posterior"
_VERSION = 1
#: The version of a file holding the posteriors of several DAGs (:class:`AveragedDirichletNetwork`).
_AVERAGED_VERSION = 2
#: Most CPT entries drawn at once (draws x entries); a query needing more draws them in chunks (~160 MB).
DRAW_BUDGET = 20_000_000
#: How :meth:`AveragedDirichletNetwork.from_table` fits each DAG's CPTs when cells are missing.
FILE_MISSING_METHODS: tuple[str, ...] = ("em", "impute", "available")
#: What replaces ``.bif`` (or ``.bif.gz``) in the posterior's file name.
SIDECAR_SUFFIX = ".posterior.json"


def sidecar_path(bif_path) -> Path:
    """``model.bif`` -> ``model.posterior.json`` (also for ``model.bif.gz``), in the same folder."""
    path = Path(bif_path)
    name = path.name
    for ext in (".bif.gz", ".bif"):
        if name.lower().endswith(ext):
            return path.with_name(name[: -len(ext)] + SIDECAR_SUFFIX)
    return path.with_name(name + SIDECAR_SUFFIX)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def dirichlet_draws(alpha: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` draws of every row of ``alpha`` (``(n_cols, card)``) from its Dirichlet: ``(n, n_cols, card)``.

    Drawn in log space (Gamma(a) = Gamma(a + 1) U^(1/a), then a softmax over the row), so that rows with tiny
    concentrations (BDeu over large tables) do not underflow to all zeros.
    """
    alpha = np.asarray(alpha, dtype=float)
    shape = (int(n), *alpha.shape)
    log_g = np.log(rng.standard_gamma(alpha + 1.0, size=shape)) + np.log(rng.random(shape)) / alpha
    log_g -= log_g.max(axis=-1, keepdims=True)
    g = np.exp(log_g)
    return g / g.sum(axis=-1, keepdims=True)


def tied_draws(alpha: np.ndarray, tied: np.ndarray | None, n: int, rng: np.random.Generator) -> np.ndarray:
    """:func:`dirichlet_draws` of a CPT whose ``tied`` rows (a mask, from :func:`tie_unseen`) share one draw."""
    if tied is None:
        return dirichlet_draws(alpha, n, rng)
    out = np.empty((int(n), *alpha.shape))
    out[:, ~tied] = dirichlet_draws(alpha[~tied], n, rng)
    out[:, tied] = dirichlet_draws(alpha[tied][:1], n, rng)
    return out


class DirichletNetwork:
    """A discrete network's CPT posterior: ``structure_`` (a :class:`CPTStructure`) and ``alpha_post_``
    (``node -> (n_cols, card)`` Dirichlet concentrations), read from or written to a model's sidecar file.

    Draws are made per node from a generator seeded by ``(seed, node position)``, so a node's draws do not
    depend on which other nodes a query needs, and they are kept: a batch of queries pays for each node once.
    A query whose CPTs x draws exceed :data:`DRAW_BUDGET` entries draws them in chunks instead (not kept), so
    memory stays bounded on networks with large tables. ``tied`` (``node -> mask of rows``, from
    :func:`tie_unseen`) names the rows drawn as one; they must hold the same concentrations.
    """

    def __init__(self, structure: CPTStructure, alpha_post: Mapping[Hashable, np.ndarray],
                 equivalent_sample_size: float | None = None, n_rows: int | None = None, meta: dict | None = None,
                 tied: Mapping[Hashable, np.ndarray] | None = None):
        self.structure_ = structure
        self.alpha_post_ = {v: np.asarray(alpha_post[v], dtype=float) for v in structure.nodes}
        self.tied_: dict = {}
        for v in structure.nodes:
            if self.alpha_post_[v].shape != structure.shape(v):
                raise ModelError(f"the posterior of {v!r} has shape {self.alpha_post_[v].shape}; its CPT has "
                                 f"(parent configurations, states) = {structure.shape(v)}")
            if not np.all(np.isfinite(self.alpha_post_[v])) or np.any(self.alpha_post_[v] <= 0):
                raise ModelError(f"the posterior concentrations of {v!r} must be finite and > 0")
            mask = None if tied is None else tied.get(v)
            if mask is not None:
                mask = np.asarray(mask, dtype=bool)
                rows = self.alpha_post_[v][mask] if mask.shape == (structure.shape(v)[0],) else None
                if rows is None or len(rows) < 2 or not np.allclose(rows, rows[0], rtol=1e-9, atol=0):
                    raise ModelError(f"the tied rows of {v!r} must be two or more of its {structure.shape(v)[0]} "
                                     "parent configurations, with one concentration; rewrite the model file")
                self.tied_[v] = mask
        self.equivalent_sample_size = equivalent_sample_size
        self.n_rows_ = n_rows
        self.meta = dict(meta or {})
        self.stream: tuple[int, ...] = ()  # extra keys of the draws' generators (one per DAG of an average)
        self._draws: dict = {}

    # --- from a fit, to and from a file -------------------------------------------------------------------
    @classmethod
    def from_posterior(cls, posterior) -> DirichletNetwork:
        """From a fitted :class:`~bnrl.models.cpt.CPTPosterior` (conjugate, EM or SVI), states as text, its
        tied rows (``unseen="tied"``, :func:`bnrl.models.dirichlet.tie_unseen`) kept."""
        s = posterior.structure_
        if s is None or posterior.alpha_post_ is None:
            raise ModelError("the CPT posterior holds no Dirichlet concentrations (fit it with method "
                             "'conjugate' or 'svi' first)")
        text = CPTStructure(list(s.nodes), {v: [str(x) for x in s.states[v]] for v in s.nodes},
                            {v: list(s.parents[v]) for v in s.nodes})
        ess = posterior.equivalent_sample_size if posterior.prior in CPT_PRIORS else None
        meta = {"method": posterior.method_, "prior": posterior.prior if isinstance(posterior.prior, str) else "custom",
                "unseen": posterior.unseen_}
        return cls(text, posterior.alpha_post_, equivalent_sample_size=ess, n_rows=getattr(posterior, "n_rows_", None),
                   meta=meta, tied=posterior.tied_)

    def save(self, bif_path) -> Path:
        """Write the sidecar of the (already written) BIF file ``bif_path`` atomically; return its path."""
        bif_path = Path(bif_path)
        s = self.structure_
        doc = {"format": FILE_FORMAT, "version": _VERSION, "bif": bif_path.name, "bif_sha256": _digest(bif_path),
               "equivalent_sample_size": self.equivalent_sample_size, "n_rows": self.n_rows_, **self.meta,
               "nodes": [{"name": v, "states": list(s.states[v]), "parents": list(s.parents[v]),
                          "alpha": self.alpha_post_[v].tolist(), **_tied_field(self, v)} for v in s.nodes]}
        return atomic_write_text(sidecar_path(bif_path), json.dumps(doc))

    @classmethod
    def load(cls, bif_path) -> DirichletNetwork:
        """The posterior stored beside ``bif_path`` (of a structure-averaged file: its fixed DAG's); a
        :class:`ModelError` names a missing, unreadable or stale (the BIF changed since) sidecar and the fix."""
        post = load_posterior(bif_path)
        return post.fixed if isinstance(post, AveragedDirichletNetwork) else post

    # --- reading the posterior -----------------------------------------------------------------------------
    def posterior_mean(self) -> dict[Hashable, np.ndarray]:
        """Posterior-mean CPT of every node, ``(n_cols, card)``."""
        return {v: a / a.sum(axis=1, keepdims=True) for v, a in self.alpha_post_.items()}

    def posterior_samples(self, n: int, seed: int = 0, nodes=None) -> dict[Hashable, np.ndarray]:
        """``n`` posterior draws of the CPTs of ``nodes`` (default all): ``node -> (n, n_cols, card)``."""
        check_int("n", n, minimum=1)
        position = {v: k for k, v in enumerate(self.structure_.nodes)}
        out = {}
        for v in self.structure_.nodes if nodes is None else nodes:
            key = (v, int(n), int(seed))
            if key not in self._draws:
                rng = np.random.default_rng([int(seed), *self.stream, position[v]])
                self._draws[key] = tied_draws(self.alpha_post_[v], self.tied_.get(v), int(n), rng)
            out[v] = self._draws[key]
        return out

    def _check_query(self, targets, evidence, do, samples, level, seed):
        check_int("samples", samples, minimum=1, hint="e.g. 1000")
        check_probability("level", level, strict=True, hint="e.g. 0.9")
        check_number("seed", seed)
        s = self.structure_
        targets = as_targets(targets)
        evidence, do = {k: str(v) for k, v in (evidence or {}).items()}, {k: str(v) for k, v in (do or {}).items()}
        check_assignment(s.nodes, s.states, targets, evidence, do)
        levels = [list(s.states[t]) for t in targets]
        index = pd.Index(levels[0], name=targets[0]) if len(targets) == 1 else \
            pd.MultiIndex.from_product(levels, names=targets)
        return targets, evidence, do, index

    def answer_draws(self, targets, evidence, do, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(point, draws)`` of a checked query: the answer on the posterior-mean CPTs (``(n_states,)``) and
        under ``samples`` posterior CPT draws (``(samples, n_states)``; ``samples`` may be 0)."""
        s = self.structure_
        needed = [v for v in relevant_nodes(s.parents, targets, evidence, do) if v not in do]
        means = self.posterior_mean()
        point = batched_query(s, {v: means[v][None] for v in needed}, targets, evidence, do).reshape(-1)
        if samples == 0:
            return point, np.empty((0, point.size))
        size = sum(math.prod(s.shape(v)) for v in needed)
        if samples * size <= DRAW_BUDGET:
            draws = batched_query(s, self.posterior_samples(samples, seed, nodes=needed), targets, evidence, do)
        else:  # large CPTs: the draws in chunks that fit the budget, none kept
            position = {v: k for k, v in enumerate(s.nodes)}
            step, parts = max(1, DRAW_BUDGET // size), []
            for k, start in enumerate(range(0, samples, step)):
                m = min(step, samples - start)
                chunk = {v: tied_draws(self.alpha_post_[v], self.tied_.get(v), m,
                                       np.random.default_rng([int(seed), *self.stream, position[v], k + 1]))
                         for v in needed}
                parts.append(batched_query(s, chunk, targets, evidence, do))
            draws = np.concatenate(parts)
        return point, draws.reshape(samples, -1)

    def query(self, targets, evidence=None, do=None, samples: int = 1000, level: float = 0.9,
              seed: int = 0) -> pd.DataFrame:
        """P(targets | evidence, do(...)) with its credible interval over ``samples`` posterior CPT draws.

        The frame of :func:`bnrl.inference.posterior_query`: indexed by the target's states, columns ``point``
        (the exact answer on the posterior-mean CPTs), ``mean``, ``sd``, ``lower``, ``upper``.
        """
        targets, evidence, do, index = self._check_query(targets, evidence, do, samples, level, seed)
        point, draws = self.answer_draws(targets, evidence, do, int(samples), seed)
        return answer_frame(draws, point, index, level, targets, evidence, do)

    def describe(self) -> str:
        """How the answer was computed, for the command line's header line."""
        ess = _prior_words(self.meta, self.equivalent_sample_size)
        rows = f" of {self.n_rows_} rows" if self.n_rows_ is not None else ""
        return (f"Dirichlet CPT posterior{rows} (stored beside the model){ess}{_holes(self.meta)}{_unseen(self.meta)}; "
                "interval: on a fixed DAG")


#: How the command line's header line names the way missing cells were fitted (a model file's ``method``).
_HOLES = {"em": ", missing cells by EM (fractional counts)", "available": ", missing cells by available cases",
          "svi": ", missing cells by SVI", "impute": ", missing cells by multiple imputation (data augmentation)"}


#: How the command line's header line names a model file's CPT prior (a file without a ``prior`` field: BDeu).
_PRIOR_WORDS = {"bdeu": "BDeu ESS {ess:g}", "bds": "BDs ESS {ess:g} (BDeu over the observed parent configurations)",
                "k2": "K2 prior (1 per cell)", "jeffreys": "Jeffreys prior (1/2 per cell)",
                "perks": "Perks prior (1/states per cell)",
                "bdeu_eb": "BDeu with each family's mass by marginal likelihood (roots: ESS {ess:g})",
                "hierarchical": "hierarchical prior (rows shrunk to the child's pooled distribution, ESS {ess:g})",
                "mixture": "mixture prior (each row BDeu ESS {ess:g} or Perks, by marginal likelihood)"}


def _prior_words(meta: Mapping, ess: float | None) -> str:
    """``", BDeu ESS 1"``, ``", Jeffreys prior (1/2 per cell)"``, ...: the CPT prior a model file was fitted
    under (a file without a ``prior`` field was written by BDeu)."""
    if ess is None:
        return ""
    words = _PRIOR_WORDS.get(meta.get("prior", "bdeu"))
    return f", {words.format(ess=ess)}" if words else ""


def _holes(meta: Mapping) -> str:
    return _HOLES.get(meta.get("method"), "")


def unseen_words(unseen: str | None) -> str:
    """``", parent configurations the table never shows drawn as one row"`` for ``"tied"``, else ``""``: how
    the command line's header line names the way a posterior draws its unseen rows."""
    return ", parent configurations the table never shows drawn as one row" if unseen == "tied" else ""


def _unseen(meta: Mapping) -> str:
    return unseen_words(meta.get("unseen"))


def _tied_field(net: DirichletNetwork, v) -> dict:
    """The ``tied`` field of a node's (or family's) entry in a model file: its tied rows' indices, if any."""
    mask = net.tied_.get(v)
    return {} if mask is None else {"tied": np.flatnonzero(mask).tolist()}


def _tied_mask(entry: Mapping, n_cols: int) -> np.ndarray | None:
    if "tied" not in entry:
        return None
    rows = np.asarray(entry["tied"], dtype=int)
    if rows.ndim != 1 or np.any(rows < 0) or np.any(rows >= n_cols):
        raise ValueError(f"tied rows {entry['tied']!r} are not rows of a CPT of {n_cols} parent configurations")
    mask = np.zeros(n_cols, dtype=bool)
    mask[rows] = True
    return mask


def _read_sidecar(bif_path) -> tuple[Path, dict]:
    bif_path = Path(bif_path)
    path = sidecar_path(bif_path)
    if not path.is_file():
        raise ModelError(f"{path}: no posterior beside {bif_path.name}; write the model with `bnrl learn "
                         "--out` or `bnrl fit`, or pass --data to fit the posterior from a table")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("format") != FILE_FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, not {FILE_FORMAT!r}")
        if doc.get("version", _VERSION) not in (_VERSION, _AVERAGED_VERSION):
            raise ValueError(f"version {doc.get('version')!r} (this bnrl reads {_VERSION} and {_AVERAGED_VERSION})")
    except (OSError, ValueError) as err:
        raise ModelError(f"{path}: not a readable bnrl posterior file ({err}); rewrite it with `bnrl learn "
                         "--out` or `bnrl fit`") from None
    if bif_path.is_file() and doc.get("bif_sha256") != _digest(bif_path):
        raise ModelError(f"{path} was written for another version of {bif_path.name} (the BIF changed since); "
                         f"refit the model (`bnrl fit`), or delete {path.name} to query the BIF's CPTs alone")
    return path, doc


def load_posterior(bif_path) -> DirichletNetwork | AveragedDirichletNetwork:
    """The posterior stored beside ``bif_path``: a :class:`DirichletNetwork` (one DAG) or an
    :class:`AveragedDirichletNetwork` (the DAGs of a bootstrap); errors as :meth:`DirichletNetwork.load`."""
    path, doc = _read_sidecar(bif_path)
    meta = {k: doc[k] for k in ("method", "prior", "unseen") if k in doc}
    try:
        if doc.get("version", _VERSION) == _AVERAGED_VERSION:
            return AveragedDirichletNetwork._from_doc(doc, meta)
        nodes = [n["name"] for n in doc["nodes"]]
        structure = CPTStructure(nodes, {n["name"]: list(n["states"]) for n in doc["nodes"]},
                                 {n["name"]: list(n["parents"]) for n in doc["nodes"]})
        alpha = {n["name"]: np.asarray(n["alpha"], dtype=float) for n in doc["nodes"]}
        tied = {n["name"]: _tied_mask(n, len(alpha[n["name"]])) for n in doc["nodes"]}
    except (ValueError, KeyError, TypeError, IndexError) as err:
        raise ModelError(f"{path}: not a readable bnrl posterior file ({err}); rewrite it with `bnrl learn "
                         "--out` or `bnrl fit`") from None
    return DirichletNetwork(structure, alpha, equivalent_sample_size=doc.get("equivalent_sample_size"),
                            n_rows=doc.get("n_rows"), meta=meta, tied=tied)


def family_concentrations(codes: np.ndarray, parent_codes: list[np.ndarray], card: int, parent_cards: list[int],
                          equivalent_sample_size: float, prior: str = DEFAULT_CPT_PRIOR) -> np.ndarray:
    """The Dirichlet posterior of one CPT, ``(n_cols, card)``: the prior
    (:func:`bnrl.models.dirichlet.prior_concentrations`; ``"bdeu"``: ``ESS / (q r)`` per cell, Heckerman, Geiger
    & Chickering 1995, eq. 8 with a uniform prior network; ``"hierarchical"``: rows shrunk toward the child's
    pooled distribution) plus the counts of each (parent configuration, state), the last parent varying fastest
    (pgmpy's column order). Rows where the node or a parent is missing (code ``-1``) are left out of the counts
    (available cases)."""
    counts = _family_counts(codes, parent_codes, card, parent_cards)
    return counts + prior_concentrations(counts, prior, equivalent_sample_size)


def _family_counts(codes: np.ndarray, parent_codes: list[np.ndarray], card: int, parent_cards: list[int]) -> np.ndarray:
    table = np.column_stack([*parent_codes, codes]) if parent_codes else np.asarray(codes)[:, None]
    k = len(parent_codes)
    return available_counts(table, k, list(range(k)), [*parent_cards, card])


def split_draws(samples: int, weights) -> np.ndarray:
    """``samples`` draws shared over DAGs in proportion to ``weights`` (largest remainders, ties to the first):
    integers summing to ``samples``."""
    w = np.asarray(weights, dtype=float)
    exact = samples * w / w.sum()
    out = np.floor(exact).astype(int)
    rest = int(samples - out.sum())
    if rest:
        order = np.argsort(-(exact - out), kind="stable")
        out[order[:rest]] += 1
    return out


class AveragedDirichletNetwork:
    """A discrete model averaged over several DAGs: the Dirichlet CPT posterior of each (from the full table)
    with its weight (how many of the bootstrap's B DAGs it is), plus ``fixed``, the one learnt DAG of the BIF.

    A query pools the draws across the DAGs (Friedman, Goldszmidt & Wyner 1999; the bootstrap's DAGs as an
    approximate posterior over structures): the ``samples`` draws are split over the DAGs in proportion to
    their weights (:func:`split_draws`), each DAG's share drawn from its own CPT posterior, and the point is
    the weighted average of the DAGs' posterior-mean answers. ``query(..., structure="fixed")`` answers on
    the fixed DAG alone. ``arcs`` is :func:`bnrl.structure.bootstrap.arc_strength`'s frame.
    """

    def __init__(self, fixed: DirichletNetwork, members: list[DirichletNetwork], weights, arcs: pd.DataFrame,
                 bootstrap: Mapping | None = None):
        if not members:
            raise ModelError("a structure-averaged posterior needs at least one DAG")
        w = np.asarray(weights, dtype=float)
        if w.shape != (len(members),) or np.any(w <= 0):
            raise ModelError("one positive weight per DAG is needed")
        nodes = set(fixed.structure_.nodes)
        for m in members:
            if set(m.structure_.nodes) != nodes:
                raise ModelError("every DAG of an average must have the fixed DAG's nodes")
        self.fixed = fixed
        self.members = list(members)
        self.weights = w
        for k, m in enumerate(self.members):
            m.stream = (k + 1,)
        self.arcs = arcs.reset_index(drop=True)
        self.bootstrap = dict(bootstrap or {})
        self.structure_ = fixed.structure_
        self.equivalent_sample_size = fixed.equivalent_sample_size
        self.n_rows_ = fixed.n_rows_
        self.meta = fixed.meta

    @classmethod
    def from_table(cls, codes: np.ndarray, columns: list, states: Mapping, fixed_dag, dags, arcs: pd.DataFrame,
                   equivalent_sample_size: float = 1.0, bootstrap: Mapping | None = None,
                   missing: str = "em", seed: int = 0, prior: str = DEFAULT_CPT_PRIOR,
                   unseen: str = DEFAULT_UNSEEN) -> AveragedDirichletNetwork:
        """From the full table's codes (``(m, d)``, ``-1`` missing) over ``columns``, the fixed DAG, the
        bootstrap's ``dags`` (repeats merged, weight = count) and their ``arcs``.

        Complete table: each family's concentrations (:func:`family_concentrations`) computed once and shared
        by every DAG holding it. With missing cells, ``missing`` says how each DAG's CPT posterior is fitted:
        ``"em"`` (the default): BDeu + the expected counts at the EM fixed point of that DAG
        (:func:`bnrl.models.em.em_cpts`; the fractional-count approximation its docstring describes), each
        distinct DAG fitted once, and each started from the CPTs an earlier DAG holding the same family
        converged to (most families repeat across a bootstrap, so later fits take few iterations);
        ``"impute"``: multiple imputation (Rubin 1987) by data augmentation: each of the B bootstrap DAGs is a
        member of its own (weight 1) whose posterior is Dirichlet(BDeu + the counts of one completed table,
        :func:`bnrl.models.em.impute_draws`'s chain started at that DAG's EM fixed point, seeded by ``(seed,
        k)``), so the pooled draws carry the missing cells' share of the variance that fractional counts
        leave out; ``"available"``: BDeu + the counts of the rows observing the family, as on a complete
        table. ``prior`` names the CPT prior (:data:`bnrl.models.dirichlet.CPT_PRIORS`), built per family from
        the rows observing it (:func:`bnrl.models.dirichlet.prior_concentrations`) and the same for EM and
        imputation, which add their counts to it. ``unseen`` (:data:`UNSEEN_ROWS`): ``"tied"`` draws each
        CPT's parent configurations that no row observing the family shows as one row (:func:`tie_unseen`,
        its concentration the sum of theirs: prior plus, with holes, their expected or imputed counts)."""
        import networkx as nx

        check_choice("missing", missing, FILE_MISSING_METHODS)
        check_choice("prior", prior, CPT_PRIORS)
        check_choice("unseen", unseen, UNSEEN_ROWS)
        pos = {c: j for j, c in enumerate(columns)}
        text = {c: [str(x) for x in states[c]] for c in columns}
        cards = [len(text[c]) for c in columns]
        method = missing if bool((np.asarray(codes) < 0).any()) else "conjugate"
        cache: dict = {}  # (node, parents) -> concentrations of the family (available cases)
        fitted: dict = {}  # DAG's arcs -> its nodes' concentrations (EM)
        start: dict = {}  # (node, parents) -> the CPT an earlier DAG's EM converged to

        def em_fit(parents) -> tuple:
            key = frozenset((p, v) for v in parents for p in parents[v])
            if key not in fitted:
                par = [[pos[p] for p in parents[c]] for c in columns]
                alpha0 = [prior_alpha(c, parents[c]) for c in columns]
                init = [start.get((c, tuple(parents[c]))) for c in columns]
                res = em_cpts(codes, cards, par, alpha0, init=init, what="the CPT posterior of a bootstrap DAG")
                for j, c in enumerate(columns):
                    start[(c, tuple(parents[c]))] = res.cpts[j]
                fitted[key] = (par, alpha0, res)
            return fitted[key]

        priors: dict = {}  # (node, parents) -> the family's prior concentrations (from its available cases)
        seen: dict = {}  # (node, parents) -> the family's counts over the rows observing it

        def seen_counts(v, parents_v) -> np.ndarray:
            key = (v, tuple(parents_v))
            if key not in seen:
                seen[key] = _family_counts(codes[:, pos[v]], [codes[:, pos[p]] for p in parents_v], cards[pos[v]],
                                           [cards[pos[p]] for p in parents_v])
            return seen[key]

        def prior_alpha(v, parents_v) -> np.ndarray:
            key = (v, tuple(parents_v))
            if key not in priors:
                priors[key] = prior_concentrations(seen_counts(v, parents_v), prior, equivalent_sample_size)
            return priors[key]

        def tie(v, parents_v, a) -> tuple[np.ndarray, np.ndarray | None]:
            return tie_unseen(a, seen_counts(v, parents_v)) if unseen == "tied" else (a, None)

        def network(dag, imputation: int | None = None, n_imputations: int = 1):
            order = list(nx.lexicographical_topological_sort(dag, key=lambda v: pos[v]))
            parents = {v: sorted(dag.predecessors(v), key=lambda p: pos[p]) for v in order}
            alpha, tied = {}, {}
            if method in ("em", "impute"):
                par, alpha0, res = em_fit(parents)
                counts = res.counts
                if imputation is not None:  # one completed table of the data-augmentation chain started at EM
                    counts = impute_draws(codes, cards, par, alpha0, res.cpts, n_imputations,
                                          seed=[int(seed), imputation])[-1]
                alpha = {c: alpha0[j] + counts[j] for j, c in enumerate(columns)}
                tied = {}
                for c in columns:
                    alpha[c], tied[c] = tie(c, parents[c], alpha[c])
            for v in order if not alpha else ():
                key = (v, tuple(parents[v]))
                if key not in cache:
                    cache[key] = tie(v, parents[v], prior_alpha(v, parents[v]) + seen_counts(v, parents[v]))
                alpha[v], tied[v] = cache[key]
            return DirichletNetwork(CPTStructure(order, text, parents), alpha,
                                    equivalent_sample_size=equivalent_sample_size, n_rows=int(len(codes)),
                                    meta={"method": method, "prior": prior, "unseen": unseen}, tied=tied)

        fixed = network(fixed_dag)  # first: EM on it starts where CPTPosterior.fit's does (available cases)
        groups: dict = {}
        for g in dags:
            key = frozenset(g.edges)
            groups.setdefault(key, [g, 0])[1] += 1
        if method == "impute":  # every bootstrap DAG its own imputation: B members of weight 1
            members = [network(g, imputation=k) for k, g in enumerate(dags)]
            return cls(fixed, members, np.ones(len(members)), arcs, bootstrap=bootstrap)
        members = [network(g) for g, _ in groups.values()]
        weights = [c for _, c in groups.values()]
        return cls(fixed, members, weights, arcs, bootstrap=bootstrap)

    @property
    def n_distinct(self) -> int:
        """How many distinct DAGs the members hold (imputations of one DAG count once)."""
        return len({tuple((v, tuple(m.structure_.parents[v])) for v in m.structure_.nodes) for m in self.members})

    @property
    def n_structures(self) -> int:
        """How many DAGs the bootstrap learnt (B), repeats included."""
        return int(round(self.weights.sum()))

    def query(self, targets, evidence=None, do=None, samples: int = 1000, level: float = 0.9, seed: int = 0,
              structure: str = "averaged") -> pd.DataFrame:
        """P(targets | evidence, do(...)) with its interval, pooled over the DAGs (``structure="averaged"``)
        or on the fixed DAG (``"fixed"``); the frame of :meth:`DirichletNetwork.query`."""
        if structure == "fixed":
            return self.fixed.query(targets, evidence, do, samples=samples, level=level, seed=seed)
        if structure != "averaged":
            raise ModelError(f"structure must be 'averaged' or 'fixed', got {structure!r}")
        targets, evidence, do, index = self.fixed._check_query(targets, evidence, do, samples, level, seed)
        shares = split_draws(int(samples), self.weights)
        points, parts = [], []
        for m, n_k in zip(self.members, shares, strict=True):
            point, draws = m.answer_draws(targets, evidence, do, int(n_k), seed)
            points.append(point)
            parts.append(draws)
        point = np.average(np.stack(points), axis=0, weights=self.weights)
        return answer_frame(np.concatenate(parts), point, index, level, targets, evidence, do)

    def describe(self, structure: str = "averaged") -> str:
        """How the answer was computed, for the command line's header line."""
        if structure == "fixed":
            return self.fixed.describe()
        ess = _prior_words(self.meta, self.equivalent_sample_size)
        how = self.bootstrap.get("method", "?")
        if self.bootstrap.get("missing_structure") == "sem":  # bnrl.structure.discrete_missing's bootstrap
            how += " on resamples completed by draws from the EM fit"
        return (f"Dirichlet CPT posteriors of {self.n_rows_} rows (stored beside the model){ess}{_holes(self.meta)}"
                f"{_unseen(self.meta)}; "
                f"interval: averaged over {self.n_structures} structures ({self.n_distinct} distinct; bootstrap DAGs by "
                f"{how})")

    def save(self, bif_path) -> Path:
        """Write the sidecar of the (already written) BIF ``bif_path`` atomically: ``nodes``, the fixed DAG's
        posterior as a one-DAG file holds it (so a reader of that layout still finds it), then every distinct
        family of the bootstrap's DAGs once (``families``), each DAG as its list of families with its weight
        (``structures``), and the arcs' strengths (``arcs``)."""
        bif_path = Path(bif_path)
        families, ids = [], {}

        def refs(net):
            out = []
            for v in net.structure_.nodes:
                a = net.alpha_post_[v]
                key = (v, tuple(net.structure_.parents[v]), id(a))
                if key not in ids:
                    ids[key] = len(families)
                    families.append({"node": v, "parents": list(net.structure_.parents[v]), "alpha": a.tolist(),
                                     **_tied_field(net, v)})
                out.append(ids[key])
            return out

        f = self.fixed.structure_
        doc = {"format": FILE_FORMAT, "version": _AVERAGED_VERSION, "bif": bif_path.name,
               "bif_sha256": _digest(bif_path), "equivalent_sample_size": self.equivalent_sample_size,
               "n_rows": self.n_rows_, **self.meta, "bootstrap": self.bootstrap,
               "nodes": [{"name": v, "states": list(f.states[v]), "parents": list(f.parents[v]),
                          "alpha": self.fixed.alpha_post_[v].tolist(), **_tied_field(self.fixed, v)} for v in f.nodes],
               "structures": [{"weight": float(w), "families": refs(m)} for m, w in zip(self.members, self.weights,
                                                                                         strict=True)],
               "families": families,
               "arcs": [{"source": r.source, "target": r.target, "strength": float(r.strength),
                         "direction": float(r.direction)} for r in self.arcs.itertuples()]}
        return atomic_write_text(sidecar_path(bif_path), json.dumps(doc))

    @classmethod
    def _from_doc(cls, doc: dict, meta: dict) -> AveragedDirichletNetwork:
        states = {n["name"]: list(n["states"]) for n in doc["nodes"]}
        ess, n_rows = doc.get("equivalent_sample_size"), doc.get("n_rows")
        fixed = DirichletNetwork(CPTStructure([n["name"] for n in doc["nodes"]], states,
                                              {n["name"]: list(n["parents"]) for n in doc["nodes"]}),
                                 {n["name"]: np.asarray(n["alpha"], dtype=float) for n in doc["nodes"]},
                                 equivalent_sample_size=ess, n_rows=n_rows, meta=meta,
                                 tied={n["name"]: _tied_mask(n, len(n["alpha"])) for n in doc["nodes"]})
        fams = doc["families"]
        alphas = [np.asarray(f["alpha"], dtype=float) for f in fams]
        ties = [_tied_mask(f, len(a)) for f, a in zip(fams, alphas, strict=True)]

        def network(ref):
            order = [fams[i]["node"] for i in ref]
            structure = CPTStructure(order, states, {fams[i]["node"]: list(fams[i]["parents"]) for i in ref})
            return DirichletNetwork(structure, {fams[i]["node"]: alphas[i] for i in ref}, equivalent_sample_size=ess,
                                    n_rows=n_rows, meta=meta, tied={fams[i]["node"]: ties[i] for i in ref})

        arcs = pd.DataFrame(doc["arcs"], columns=["source", "target", "strength", "direction"])
        return cls(fixed, [network(st["families"]) for st in doc["structures"]],
                   [st["weight"] for st in doc["structures"]], arcs, bootstrap=doc.get("bootstrap"))
