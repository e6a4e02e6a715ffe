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

from bnrl.checks import check_int, check_number, check_probability
from bnrl.errors import ModelError
from bnrl.inference.batched import batched_query, relevant_nodes
from bnrl.inference.exact import as_targets, check_assignment
from bnrl.inference.posterior import answer_frame
from bnrl.io import atomic_write_text
from bnrl.models.cpt_structure import CPTStructure

__all__ = ["FILE_FORMAT", "SIDECAR_SUFFIX", "DirichletNetwork", "dirichlet_draws", "sidecar_path"]

FILE_FORMAT = "bnrl-dirichlet-posterior"
_VERSION = 1
#: Most CPT entries drawn at once (draws x entries); a query needing more draws them in chunks (~160 MB).
DRAW_BUDGET = 20_000_000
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


class DirichletNetwork:
    """A discrete network's CPT posterior: ``structure_`` (a :class:`CPTStructure`) and ``alpha_post_``
    (``node -> (n_cols, card)`` Dirichlet concentrations), read from or written to a model's sidecar file.

    Draws are made per node from a generator seeded by ``(seed, node position)``, so a node's draws do not
    depend on which other nodes a query needs, and they are kept: a batch of queries pays for each node once.
    A query whose CPTs x draws exceed :data:`DRAW_BUDGET` entries draws them in chunks instead (not kept), so
    memory stays bounded on networks with large tables.
    """

    def __init__(self, structure: CPTStructure, alpha_post: Mapping[Hashable, np.ndarray],
                 equivalent_sample_size: float | None = None, n_rows: int | None = None, meta: dict | None = None):
        self.structure_ = structure
        self.alpha_post_ = {v: np.asarray(alpha_post[v], dtype=float) for v in structure.nodes}
        for v in structure.nodes:
            if self.alpha_post_[v].shape != structure.shape(v):
                raise ModelError(f"the posterior of {v!r} has shape {self.alpha_post_[v].shape}; its CPT has "
                                 f"(parent configurations, states) = {structure.shape(v)}")
            if not np.all(np.isfinite(self.alpha_post_[v])) or np.any(self.alpha_post_[v] <= 0):
                raise ModelError(f"the posterior concentrations of {v!r} must be finite and > 0")
        self.equivalent_sample_size = equivalent_sample_size
        self.n_rows_ = n_rows
        self.meta = dict(meta or {})
        self._draws: dict = {}

    # --- from a fit, to and from a file -------------------------------------------------------------------
    @classmethod
    def from_posterior(cls, posterior) -> DirichletNetwork:
        """From a fitted :class:`~bnrl.models.cpt.CPTPosterior` (conjugate or SVI), states as text."""
        s = posterior.structure_
        if s is None or posterior.alpha_post_ is None:
            raise ModelError("the CPT posterior holds no Dirichlet concentrations (fit it with method "
                             "'conjugate' or 'svi' first)")
        text = CPTStructure(list(s.nodes), {v: [str(x) for x in s.states[v]] for v in s.nodes},
                            {v: list(s.parents[v]) for v in s.nodes})
        ess = posterior.equivalent_sample_size if posterior.prior == "bdeu" else None
        return cls(text, posterior.alpha_post_, equivalent_sample_size=ess, n_rows=getattr(posterior, "n_rows_", None),
                   meta={"method": posterior.method_, "prior": posterior.prior if isinstance(posterior.prior, str)
                         else "custom"})

    def save(self, bif_path) -> Path:
        """Write the sidecar of the (already written) BIF file ``bif_path`` atomically; return its path."""
        bif_path = Path(bif_path)
        s = self.structure_
        doc = {"format": FILE_FORMAT, "version": _VERSION, "bif": bif_path.name, "bif_sha256": _digest(bif_path),
               "equivalent_sample_size": self.equivalent_sample_size, "n_rows": self.n_rows_, **self.meta,
               "nodes": [{"name": v, "states": list(s.states[v]), "parents": list(s.parents[v]),
                          "alpha": self.alpha_post_[v].tolist()} for v in s.nodes]}
        return atomic_write_text(sidecar_path(bif_path), json.dumps(doc))

    @classmethod
    def load(cls, bif_path) -> DirichletNetwork:
        """The posterior stored beside ``bif_path``; a :class:`ModelError` names a missing, unreadable or
        stale (the BIF changed since) sidecar and the fix."""
        bif_path = Path(bif_path)
        path = sidecar_path(bif_path)
        if not path.is_file():
            raise ModelError(f"{path}: no posterior beside {bif_path.name}; write the model with `bnrl learn "
                             "--out` or `bnrl fit`, or pass --data to fit the posterior from a table")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            if doc.get("format") != FILE_FORMAT:
                raise ValueError(f"format {doc.get('format')!r}, not {FILE_FORMAT!r}")
            nodes = [n["name"] for n in doc["nodes"]]
            structure = CPTStructure(nodes, {n["name"]: list(n["states"]) for n in doc["nodes"]},
                                     {n["name"]: list(n["parents"]) for n in doc["nodes"]})
            alpha = {n["name"]: np.asarray(n["alpha"], dtype=float) for n in doc["nodes"]}
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ModelError(f"{path}: not a readable bnrl posterior file ({err}); rewrite it with `bnrl learn "
                             "--out` or `bnrl fit`") from None
        if bif_path.is_file() and doc.get("bif_sha256") != _digest(bif_path):
            raise ModelError(f"{path} was written for another version of {bif_path.name} (the BIF changed since); "
                             f"refit the model (`bnrl fit`), or delete {path.name} to query the BIF's CPTs alone")
        meta = {k: doc[k] for k in ("method", "prior") if k in doc}
        return cls(structure, alpha, equivalent_sample_size=doc.get("equivalent_sample_size"),
                   n_rows=doc.get("n_rows"), meta=meta)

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
                rng = np.random.default_rng([int(seed), position[v]])
                self._draws[key] = dirichlet_draws(self.alpha_post_[v], int(n), rng)
            out[v] = self._draws[key]
        return out

    def query(self, targets, evidence=None, do=None, samples: int = 1000, level: float = 0.9,
              seed: int = 0) -> pd.DataFrame:
        """P(targets | evidence, do(...)) with its credible interval over ``samples`` posterior CPT draws.

        The frame of :func:`bnrl.inference.posterior_query`: indexed by the target's states, columns ``point``
        (the exact answer on the posterior-mean CPTs), ``mean``, ``sd``, ``lower``, ``upper``.
        """
        check_int("samples", samples, minimum=1, hint="e.g. 1000")
        check_probability("level", level, strict=True, hint="e.g. 0.9")
        check_number("seed", seed)
        s = self.structure_
        targets = as_targets(targets)
        evidence, do = {k: str(v) for k, v in (evidence or {}).items()}, {k: str(v) for k, v in (do or {}).items()}
        check_assignment(s.nodes, s.states, targets, evidence, do)
        needed = [v for v in relevant_nodes(s.parents, targets, evidence, do) if v not in do]
        means = self.posterior_mean()
        point = batched_query(s, {v: means[v][None] for v in needed}, targets, evidence, do)
        size = sum(math.prod(s.shape(v)) for v in needed)
        if samples * size <= DRAW_BUDGET:
            draws = batched_query(s, self.posterior_samples(samples, seed, nodes=needed), targets, evidence, do)
        else:  # large CPTs: the draws in chunks that fit the budget, none kept
            position = {v: k for k, v in enumerate(s.nodes)}
            step, parts = max(1, DRAW_BUDGET // size), []
            for k, start in enumerate(range(0, samples, step)):
                m = min(step, samples - start)
                chunk = {v: dirichlet_draws(self.alpha_post_[v], m, np.random.default_rng([int(seed), position[v],
                                                                                           k + 1]))
                         for v in needed}
                parts.append(batched_query(s, chunk, targets, evidence, do))
            draws = np.concatenate(parts)
        levels = [list(s.states[t]) for t in targets]
        index = pd.Index(levels[0], name=targets[0]) if len(targets) == 1 else \
            pd.MultiIndex.from_product(levels, names=targets)
        return answer_frame(draws.reshape(samples, -1), point.reshape(-1), index, level, targets, evidence, do)

    def describe(self) -> str:
        """How the answer was computed, for the command line's header line."""
        ess = f", BDeu ESS {self.equivalent_sample_size:g}" if self.equivalent_sample_size is not None else ""
        rows = f" of {self.n_rows_} rows" if self.n_rows_ is not None else ""
        return f"Dirichlet CPT posterior{rows} (stored beside the model){ess}"
