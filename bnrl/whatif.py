"""From a user's table to what-if answers: learn a network, fit its parameter posterior, save it, query it.

The one path the ``bnrl learn`` / ``bnrl fit`` / ``bnrl query`` commands and notebook 08 share, for both kinds
of table (:mod:`bnrl.data.discrete` decides which a table is):

* **discrete** (states): a structure learner of :mod:`bnrl.structure.discrete` under the discrete BIC / BDeu,
  then the Dirichlet CPT posterior (:class:`~bnrl.models.cpt.CPTPosterior`, BDeu prior with the same
  equivalent sample size) on the learnt DAG. Model file: BIF (``.bif``) holding the DAG and the
  posterior-mean CPTs, readable by pgmpy's ``BIFReader``; a query with ``data`` refits the posterior on the
  file's DAG to report credible intervals.
  ``save_model`` also writes the posterior itself beside it, ``model.posterior.json`` (the Dirichlet
  concentrations of every CPT column, :mod:`bnrl.models.posterior_file`), so a query of the BIF alone answers
  with credible intervals; copy the two files together.
* **continuous** (real numbers): a learner of :mod:`bnrl.structure.learn`, then the linear-Gaussian network
  with the conjugate Normal-Inverse-Gamma posterior (:class:`~bnrl.models.lgbn.LinearGaussianPosterior`);
  by default averaged over the DAGs of a structure bootstrap
  (:class:`~bnrl.models.lgbn.AveragedLinearGaussianNetwork`, :func:`average_model`), as for a discrete table.
  Model file: its JSON (``.json``), which stores the posterior itself (every DAG's, and the arcs' strengths).

Tables come through :func:`read_table` (the reader of every command): cells are kept as written, and
only an empty cell (or one of ``na_values``) is missing. :func:`query_batch` answers a table of queries on
one model, loading it once.

File kinds go by extension: ``.bif`` (also ``.bif.gz`` to read) is a discrete model, ``.json`` a
linear-Gaussian one. A model of the wrong kind for the table, a table whose columns or states do not match the
model, and a file that does not parse are :mod:`bnrl.errors` with the fix; every file is written atomically
after every check has passed, so nothing is left half-written.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_type
from bnrl.data import read_bif, validate_frame
from bnrl.data.discrete import DEFAULT_MAX_STATES, DiscreteTable, encode_discrete, load_typed_table
from bnrl.data.loading import read_cells
from bnrl.errors import ConfigError, DataError, ModelError, NodeMismatchError, QueryError
from bnrl.graphs import to_digraph
from bnrl.inference import posterior_query, query
from bnrl.models.dirichlet import DEFAULT_UNSEEN, FIT_UNSEEN
from bnrl.models.em import MISSING_METHODS
from bnrl.models.posterior_file import (
    AveragedDirichletNetwork,
    DirichletNetwork,
    load_posterior,
    sidecar_path,
    unseen_words,
)
from bnrl.scores.linear import VARIANCES

__all__ = ["MODEL_KINDS", "STATUS_COLORS", "STRUCTURES", "average_model", "bootstrap_variance", "check_family_rows",
           "compare_graphs",
           "draw_comparison", "fit_model", "learn_model", "load_model", "model_kind",
           "parse_assignments", "query_batch", "query_model", "read_regime_table", "read_table", "save_model",
           "stored_posterior", "to_dag", "width_by_rows"]

#: How a learnt model's interval treats the structure: averaged over the bootstrap's DAGs, or on the one DAG.
STRUCTURES: tuple[str, ...] = ("bootstrap", "fixed")
#: Model file endings and the table kind each holds.
MODEL_KINDS: dict[str, str] = {".bif": "discrete", ".json": "continuous"}


def model_kind(path) -> str:
    """``"discrete"`` for a ``.bif`` (or ``.bif.gz``) file, ``"continuous"`` for ``.json``; else an error."""
    name = Path(path).name.lower()
    if name.endswith(".bif") or name.endswith(".bif.gz"):
        return "discrete"
    if name.endswith(".json"):
        return "continuous"
    raise ConfigError(f"{path}: a model file is .bif (discrete network with CPTs) or .json (linear-Gaussian "
                      "network); rename it or choose one of these")


def _check_kind(path, kind: str) -> None:
    want = model_kind(path)
    if want != kind:
        fix = ".bif" if kind == "discrete" else ".json"
        raise DataError(f"{path} is a {want} model file but the table is {kind}; write a {fix} model for "
                        f"{kind} data (or force the table's kind with --data-type {want})")


def to_dag(graph: nx.DiGraph) -> nx.DiGraph:
    """The graph itself if it is a DAG; a CPDAG (undirected edges as both arcs) becomes one of its DAGs."""
    if nx.is_directed_acyclic_graph(graph):
        return graph
    from bnrl.structure.discrete import cpdag_to_dag  # deferred: loads scipy, torch

    return cpdag_to_dag(graph)


def fit_model(graph, table, kind: str, equivalent_sample_size: float = 1.0, seed: int = 0,
              missing_method: str = "em", unseen: str | None = None):
    """The parameter posterior on ``graph``: a fitted ``CPTPosterior`` (discrete ``table``, a
    :class:`~bnrl.data.discrete.DiscreteTable` or frame of states) or ``LinearGaussianPosterior`` (a frame).

    A continuous table with missing (NaN) cells is fitted by EM and multiple imputation
    (:func:`bnrl.models.lg_missing.fit_lg_missing`: a ``MissingLinearGaussianPosterior``). A discrete table
    with missing cells is fitted by ``missing_method`` (:data:`bnrl.models.em.MISSING_METHODS`):
    ``"em"`` (the default: EM for the CPTs, the posterior Dirichlet(BDeu + expected counts at the fixed point);
    valid when cells are missing at random), ``"available"`` (each CPT's Dirichlet posterior from the rows
    observing its family; valid only when cells are missing completely at random) or ``"svi"`` (the holes
    enumerated by Pyro; far slower, see ``CPTPosterior.fit``). ``unseen`` (discrete): how each CPT's parent
    configurations that no row shows are drawn (:data:`bnrl.models.dirichlet.UNSEEN_ROWS`); None: the default
    for a DAG the user gives (:data:`bnrl.models.dirichlet.FIT_UNSEEN`, chosen by ``benchmarks/bench_coverage.py
    --structure true``; docs/benchmarks.md)."""
    dag = to_dag(nx.DiGraph(graph))
    if unseen is not None and kind != "discrete":
        raise ConfigError("unseen applies to a discrete table's CPTs; a continuous model has none")
    if kind == "discrete":
        from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro, torch

        tab = table if isinstance(table, DiscreteTable) else encode_discrete(table, max_states=DEFAULT_MAX_STATES,
                                                                             allow_missing=True)
        _same_nodes(dag, tab.columns)
        post = CPTPosterior(dag, states=tab.states, equivalent_sample_size=equivalent_sample_size,
                            unseen=FIT_UNSEEN if unseen is None else unseen)
        if tab.has_missing:  # EM by default (CPTPosterior.fit's "em"); "available" and "svi" by name
            check_choice("missing_method", missing_method, MISSING_METHODS)
            check_family_rows(dag, tab)
            return post.fit(tab.state_frame(), method=missing_method, seed=seed, show_progress=False)
        return post.fit(tab.state_frame(), method="conjugate", seed=seed, show_progress=False)
    if kind == "continuous":
        from bnrl.models.lgbn import LinearGaussianPosterior  # deferred: loads pyro, torch

        frame = table.data if isinstance(table, DiscreteTable) else table
        _same_nodes(dag, list(frame.columns))
        if frame.isna().to_numpy().any():  # holes: EM, then multiple imputation (bnrl.models.lg_missing)
            from bnrl.models.lg_missing import fit_lg_missing  # deferred: loads pyro, torch

            return fit_lg_missing(dag, frame, seed=seed)
        return LinearGaussianPosterior().fit(dag, frame)
    raise ConfigError(f"kind must be 'discrete' or 'continuous', got {kind!r}")


def check_family_rows(dag: nx.DiGraph, table: DiscreteTable) -> None:
    """A table with missing cells must observe every family of ``dag`` (a node with all its parents) together
    on at least one row, or nothing in it informs that CPT: a :class:`DataError` naming the family otherwise."""
    observed = table.codes >= 0
    pos = {c: j for j, c in enumerate(table.columns)}
    for v in dag.nodes:
        family = [v, *sorted(dag.predecessors(v), key=lambda p: pos[p])]
        rows = int(observed[:, [pos[u] for u in family]].all(axis=1).sum())
        if rows < 1:
            parents = family[1:]
            raise DataError(f"no row observes {v!r} together with its parent(s) {parents}: too little complete "
                            f"information for this parent set; fill those cells, or drop an arc into {v!r}")


def _same_nodes(dag: nx.DiGraph, columns: list) -> None:
    missing = [v for v in dag.nodes if v not in set(columns)]
    extra = [c for c in columns if c not in set(dag.nodes)]
    if missing or extra:
        raise NodeMismatchError(f"the graph's nodes and the table's columns differ: columns missing for {missing}, "
                                f"columns not in the graph {extra}; pass a table with one column per node")


def save_model(posterior, path) -> Path:
    """Write a fitted posterior atomically: ``.bif`` (posterior-mean CPTs) or ``.json`` (the NIG posterior)."""
    path = Path(path)
    kind = model_kind(path)
    from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro, torch

    if kind == "discrete" and isinstance(posterior, AveragedDirichletNetwork):
        fixed = getattr(posterior, "fixed_posterior", None)
        if fixed is None:
            raise ConfigError("this averaged posterior carries no fitted fixed-DAG posterior to write the BIF from; "
                              "build it with bnrl.whatif.average_model or learn_model")
        _write_bif(fixed.posterior_mean_model(), path)
        posterior.save(path)
        return path
    if kind == "discrete":
        check_type("posterior", posterior, CPTPosterior, hint=f"{path}: a .bif file holds a discrete network; "
                                                               "this model is linear-Gaussian, write it to a .json file")
        _write_bif(posterior.posterior_mean_model(), path)

        if posterior.alpha_post_ is not None:  # the posterior travels beside the BIF (bnrl.models.posterior_file)
            DirichletNetwork.from_posterior(posterior).save(path)
        else:  # NUTS draws: no concentrations to store, and an older file's posterior must not answer for it
            sidecar_path(path).unlink(missing_ok=True)
        return path
    if isinstance(posterior, CPTPosterior | AveragedDirichletNetwork):
        raise ConfigError(f"{path}: a .json model file holds a linear-Gaussian network; this model is "
                          "discrete, write it to a .bif file")
    return posterior.save(path)


def _write_bif(model, path: Path) -> Path:
    from pgmpy.readwrite import BIFWriter

    bad = [v for v in model.nodes if not str(v).replace("_", "").replace("-", "").replace(".", "").isalnum()]
    if bad:
        raise DataError(f"BIF names must be letters, digits, '_', '-' or '.': rename the column(s) {bad[:5]}")
    for v in model.nodes:  # a BIF state list is '{ a, b }': these would not read back as written
        unwritable = [st for st in model.states[v]
                      if any(ch in str(st) for ch in ',{}"\n') or str(st) != str(st).strip() or not str(st)]
        if unwritable:
            raise DataError(f"column {v!r} has state(s) {unwritable[:5]} that a BIF file cannot hold (a comma, brace, "
                            "double quote, or leading/trailing space); recode them in the table (e.g. ',' -> '_')")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".bif")
    os.close(fd)
    try:
        BIFWriter(model).write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_model(path):
    """``(kind, model)``: a pgmpy ``DiscreteBayesianNetwork`` from a BIF file, or from its JSON file a fitted
    ``LinearGaussianPosterior`` (one DAG) or ``AveragedLinearGaussianNetwork`` (averaged over structures). A
    file that does not parse is a :class:`ModelError`."""
    kind = model_kind(path)
    if not Path(path).is_file():
        raise ModelError(f"{path}: no such model file; check the path")
    if kind == "discrete":
        return kind, read_bif(path)
    from bnrl.models.lg_missing import load_lg_model  # deferred: loads pyro, torch

    return kind, load_lg_model(path)


def parse_assignments(text: str | None, option: str) -> dict[str, str]:
    """``"A=a,B=b"`` as ``{"A": "a", "B": "b"}``; a malformed item raises :class:`ConfigError`."""
    out: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        name, sep, state = item.partition("=")
        if not sep or not name.strip() or not state.strip():
            raise ConfigError(f"{option}: cannot read {item!r}; write NAME=STATE items separated by commas, "
                              "e.g. --evidence xray=yes,smoke=no")
        if name.strip() in out:
            raise ConfigError(f"{option}: {name.strip()!r} is given twice")
        out[name.strip()] = state.strip()
    return out


def _floats(values: Mapping[str, str] | None, option: str) -> dict[str, float]:
    out = {}
    for k, v in (values or {}).items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            raise QueryError(f"{option}: {k}={v!r} is not a number; a linear-Gaussian model takes numeric "
                             "values (e.g. X1=0.5)") from None
    return out


def query_model(path, targets: list[str], evidence: Mapping | None = None, do: Mapping | None = None,
                data=None, samples: int = 1000, level: float = 0.9, equivalent_sample_size: float = 1.0,
                threshold: float | None = None, seed: int = 0, structure: str | None = None) -> tuple[pd.DataFrame, str]:
    """Answer a what-if query on a model file: ``(answer frame, how it was answered)``.

    ``structure``: ``None`` answers as the model file was learnt (a structure-averaged posterior, discrete or
    linear-Gaussian, pools its DAGs; "how" says ``interval: averaged over N structures`` or ``interval: on a
    fixed DAG``); ``"fixed"`` answers on the file's one learnt DAG alone; ``"bootstrap"`` insists on the
    average (an error for a file of one DAG).

    The frame has the columns ``point, mean, sd, lower, upper`` (one row per target state for a discrete
    model; one row for a linear-Gaussian one, ``E[target]`` or with ``threshold`` ``P(target > threshold)``).
    Discrete: without ``data`` the exact answer on the file's CPTs (one ``probability`` column,
    :func:`bnrl.inference.query`); with ``data`` (a frame of states) the CPT posterior from it on the file's
    DAG. Continuous: the stored posterior, or with ``data`` the posterior refitted on it.
    """
    if model_kind(path) == "discrete":
        if threshold is not None:
            raise ConfigError("--threshold applies to linear-Gaussian (.json) models; a discrete query asks for "
                              "the target's states")
        if data is None:
            answer, how = _stored_posterior_answer(path, targets, evidence, do, samples, level, seed, structure)
            if answer is not None:
                return answer, how
    kind, model = load_model(path)
    if kind == "discrete":
        if data is None:
            return query(model, targets, evidence=evidence, do=do).to_frame(), "exact, on the network's own CPTs"
        from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro, torch

        post = CPTPosterior(model, equivalent_sample_size=equivalent_sample_size, unseen=FIT_UNSEEN).fit(
            data, show_progress=False, seed=seed)
        answer = posterior_query(post, targets, evidence=evidence, do=do, samples=samples, level=level, seed=seed)
        return answer, (f"CPT posterior from {len(data)} rows ({post.method_}), BDeu ESS {equivalent_sample_size}"
                        f"{unseen_words(post.unseen_)}, {samples} draws, {level:.0%} interval; interval: on a fixed DAG")
    if len(targets) != 1:
        raise QueryError(f"a linear-Gaussian model answers one target at a time, got {targets}")
    from bnrl.models.lgbn import (  # deferred: loads torch
        AveragedLinearGaussianNetwork,
        LinearGaussianPosterior,
    )

    check_choice("structure", structure, (None, *STRUCTURES))
    averaged = isinstance(model, AveragedLinearGaussianNetwork)
    if structure == "bootstrap" and not averaged:
        raise ConfigError(f"{path} holds the posterior of one DAG; learn it again without --fixed-structure for an "
                          "interval averaged over structures")
    which = "fixed" if structure == "fixed" or not averaged else "averaged"
    post = model
    fixed = model.fixed if averaged else model
    holes = f"; {fixed.describe()}" if hasattr(fixed, "missing_cells_") else ""  # fitted to a table with holes
    how = (model.describe(which) if averaged else
           f"NIG posterior of {post.n_rows_} rows (from the model file); interval: on a fixed DAG")
    how = how.replace("; interval:", f"{holes}; interval:", 1)
    refit = None
    if data is not None and data.isna().to_numpy().any():  # holes: EM and imputation (bnrl.models.lg_missing)
        from bnrl.models.lg_missing import fit_lg_missing  # deferred: loads pyro, torch

        def refit(dag, table):
            return fit_lg_missing(dag, table, seed=seed, prior=model.prior_options())
    if data is not None and which == "averaged":  # every DAG of the average refitted on the table
        dags = [m.graph_ for m, w in zip(model.members, model.weights, strict=True) for _ in range(int(round(w)))]
        post = AveragedLinearGaussianNetwork.from_table(model.fixed.graph_, dags, data, model.arcs, fit=refit,
                                                        bootstrap=model.bootstrap, **model.prior_options())
        how = how.replace(f"of {model.n_rows_} rows (from the model file)", f"refitted on {len(data)} rows")
    elif data is not None:
        post = (refit(model.graph_, data) if refit is not None else
                LinearGaussianPosterior(**model.prior_options()).fit(model.graph_, data))
        holes = f"; {post.describe()}" if refit is not None else ""
        how = f"NIG posterior refitted on {len(data)} rows{holes}; interval: on a fixed DAG"
    options = {"structure": which} if isinstance(post, AveragedLinearGaussianNetwork) else {}
    ans = post.query(targets[0], evidence=_floats(evidence, "--evidence"), do=_floats(do, "--do"),
                     threshold=threshold, samples=samples, level=level, seed=seed, **options)
    what = f"P({targets[0]} > {threshold})" if threshold is not None else f"E[{targets[0]}]"
    frame = pd.DataFrame([ans], index=pd.Index([what], name="answer"))
    return frame, f"{how}, {samples} draws, {level:.0%} interval"


_STORED: dict = {}  # model path -> (sidecar's mtime, DirichletNetwork): a batch loads it once


def stored_posterior(path):
    """The posterior stored beside a ``.bif`` model (a :class:`~bnrl.models.posterior_file.DirichletNetwork`,
    or an :class:`~bnrl.models.posterior_file.AveragedDirichletNetwork` for a structure-averaged model), or
    None when there is none (a BIF written elsewhere: its CPTs are all there is)."""
    side = sidecar_path(path)
    if not side.is_file():
        return None
    if not Path(path).is_file():
        raise ModelError(f"{path}: no such model file; check the path")
    key, stamp = str(Path(path).resolve()), side.stat().st_mtime_ns
    if key not in _STORED or _STORED[key][0] != stamp:
        _STORED[key] = (stamp, load_posterior(path))
    return _STORED[key][1]


def _stored_posterior_answer(path, targets, evidence, do, samples, level, seed, structure=None):
    post = stored_posterior(path)
    if post is None:
        return None, None
    if structure not in (None, "fixed", "bootstrap"):
        raise ConfigError(f"structure must be one of {', '.join(STRUCTURES)} (or None), got {structure!r}")
    if isinstance(post, AveragedDirichletNetwork):
        which = "fixed" if structure == "fixed" else "averaged"
        answer = post.query(targets, evidence=evidence, do=do, samples=samples, level=level, seed=seed,
                            structure=which)
        return answer, f"{post.describe(which)}, {samples} draws, {level:.0%} interval"
    if structure == "bootstrap":
        raise ConfigError(f"{path} holds the posterior of one DAG; learn it again without --fixed-structure for an "
                          "interval averaged over structures")
    answer = post.query(targets, evidence=evidence, do=do, samples=samples, level=level, seed=seed)
    return answer, f"{post.describe()}, {samples} draws, {level:.0%} interval"


def read_table(path, data_type: str = "auto", max_states: int = DEFAULT_MAX_STATES, na_values=None,
               allow_missing: bool = True):
    """A user's table file as ``(kind, table)``: the reader every ``bnrl`` command uses
    (:func:`bnrl.data.discrete.load_typed_table`). Cells are kept as written (``TRUE``, ``None``, ``01`` are
    states, not booleans, missing cells or numbers); only an empty cell, or one of ``na_values`` (a list, or
    comma-separated tokens), is missing. ``kind`` is ``"discrete"`` (a :class:`DiscreteTable`) or
    ``"continuous"`` (a float frame); pass ``table`` on to :func:`bnrl.structure.learn.learn` and :func:`fit_model`. A
    discrete table may hold missing cells (``allow_missing``, as ``bnrl learn`` and ``bnrl fit`` read it;
    code ``-1`` in the table): the learners score each family on the rows where it is observed and the
    posterior enumerates the holes (:func:`fit_model`)."""
    return load_typed_table(path, data_type, max_states, na_values=na_values, allow_missing=allow_missing)


def read_regime_table(path, column: str, na_values=None) -> tuple[pd.DataFrame, pd.Series]:
    """A continuous table whose column ``column`` names each row's regime (condition, batch, intervention):
    ``(the numeric frame without it, the regime labels as written)``, for ``bnrl learn --regime-column``. A
    missing column, a non-numeric other column, or a missing regime cell is a :class:`DataError` naming it."""
    cells, source = read_cells(path, na_values=na_values)
    if column not in cells.columns:
        raise DataError(f"{source}: no column {column!r} for --regime-column; the columns are "
                        f"{', '.join(map(str, cells.columns))}")
    regimes = cells.pop(column)
    if regimes.isna().any():
        row = int(np.flatnonzero(regimes.isna().to_numpy())[0]) + 1
        raise DataError(f"{source}: the regime column {column!r} is empty at data row {row}; give every row a regime")
    numeric = {}
    for c in cells.columns:
        values = pd.to_numeric(cells[c], errors="coerce")
        bad = values.isna() & cells[c].notna()
        if bad.any():
            raise DataError(f"{source}: column {c!r} holds {cells[c][bad].iloc[0]!r}, not a number; with "
                            "--regime-column every other column must be numeric (continuous)")
        numeric[c] = values.astype("float64")
    frame = validate_frame(pd.DataFrame(numeric, index=cells.index), source=source)
    return frame.reset_index(drop=True), regimes.astype(str).reset_index(drop=True)


def query_batch(path, queries: pd.DataFrame, data=None, samples: int = 1000, level: float = 0.9,
                equivalent_sample_size: float = 1.0, threshold: float | None = None, seed: int = 0,
                structure: str | None = None) -> pd.DataFrame:
    """Answer many queries on one model, loading it (and fitting its posterior) once (``structure`` as in
    :func:`query_model`).

    ``queries`` has a ``target`` column (one variable, or several separated by commas for a joint query) and
    optional ``evidence`` and ``do`` columns written as on the command line (``A=a,B=b``; an empty cell for
    none). Returns one row per answer: ``query`` (the queries' row, from 1), ``target``, ``state`` (the
    target's state; ``a|b`` for a joint one), ``evidence``, ``do``, then ``point, mean, sd, lower, upper``.
    A bad query is a :class:`QueryError` naming its row.
    """
    if not isinstance(queries, pd.DataFrame) or "target" not in queries.columns:
        raise QueryError("the queries table needs a 'target' column (and optional 'evidence' and 'do' columns: "
                         "NAME=STATE items separated by commas)")
    extra = [c for c in queries.columns if c not in ("target", "evidence", "do")]
    if extra:
        raise QueryError(f"the queries table has unknown column(s) {extra}; use target, evidence and do")
    if data is not None and model_kind(path) == "discrete":
        from bnrl.models.cpt import CPTPosterior  # deferred: loads pyro, torch

        _, net = load_model(path)
        post = CPTPosterior(net, equivalent_sample_size=equivalent_sample_size, unseen=FIT_UNSEEN).fit(
            data, show_progress=False, seed=seed)

        def ask(t, ev, dd):
            return posterior_query(post, t, evidence=ev, do=dd, samples=samples, level=level, seed=seed)
    else:
        def ask(t, ev, dd):
            return query_model(path, t, evidence=ev, do=dd, data=data, samples=samples, level=level,
                               equivalent_sample_size=equivalent_sample_size, threshold=threshold, seed=seed,
                               structure=structure)[0]
    frames = []
    for k, row in enumerate(queries.itertuples(index=False), start=1):
        cell = row._asdict()
        text = {c: "" if pd.isna(cell.get(c)) else str(cell.get(c)) for c in ("target", "evidence", "do")}
        targets = [t.strip() for t in text["target"].split(",") if t.strip()]
        try:
            ev, dd = parse_assignments(text["evidence"], "evidence"), parse_assignments(text["do"], "do")
            if not targets:
                raise QueryError("no target")
            ans = ask(targets, ev, dd)
        except (QueryError, ConfigError) as err:
            raise QueryError(f"query {k} (target {text['target']!r}): {err}") from None
        states = ["|".join(map(str, i)) if isinstance(i, tuple) else str(i) for i in ans.index]
        frames.append(pd.DataFrame({"query": k, "target": ",".join(targets), "state": states,
                                    "evidence": text["evidence"], "do": text["do"]}).join(
            ans.reset_index(drop=True)))
    if not frames:
        raise QueryError("the queries table has no rows")
    return pd.concat(frames, ignore_index=True)


def average_model(graph, table, n_boot: int | None = None, method: str | None = None, score: str = "bic",
                  equivalent_sample_size: float = 1.0, seed: int = 0, missing_method: str = "em",
                  kind: str = "discrete", missing_structure: str | None = None, progress: bool = False,
                  n_jobs: int | None = None, variance: str = "nonequal", rows: str | None = None):
    """The structure-averaged posterior of a table. ``kind="continuous"``: an
    :class:`~bnrl.models.lgbn.AveragedLinearGaussianNetwork` (:func:`_average_continuous`). ``"discrete"``
    (the default): an
    :class:`~bnrl.models.posterior_file.AveragedDirichletNetwork` pooling the CPT posteriors (from the full
    table) of the ``n_boot`` DAGs of the bootstrap (:func:`bnrl.structure.bootstrap.bootstrap_dags`, learner
    ``method``, default hill climbing), with ``graph`` (the DAG learnt from the full table) as its fixed DAG
    and the arcs' strengths (:func:`bnrl.structure.bootstrap.arc_strength`). ``fixed_posterior`` holds the
    fitted :class:`~bnrl.models.cpt.CPTPosterior` of ``graph``, which :func:`save_model` writes as the BIF.

    With missing cells, the DAGs themselves come, for ``missing_structure="sem"`` (the default,
    :data:`bnrl.structure.discrete_missing.DEFAULT_MISSING_STRUCTURE`), from resamples completed by draws under
    ``graph``'s EM fit (:func:`bnrl.structure.discrete_missing.augmented_bootstrap_dags`), for ``"available"``
    from the available-case score on the resamples with their holes (each family scored on the rows observing
    it, :func:`bnrl.scores.discrete.pnal_bic_local`); every DAG's CPT posterior, the fixed one's
    included, is fitted by ``missing_method`` as in :func:`fit_model`: by default BDeu + the expected counts
    at that DAG's EM fixed point (:func:`bnrl.models.em.em_cpts`); ``"available"``: BDeu + the counts of the
    rows where its family is observed (:func:`bnrl.models.posterior_file.family_concentrations`); ``"svi"``
    fits the fixed DAG by SVI and the bootstrap's DAGs by EM; ``"impute"``: the fixed DAG by EM, and every
    bootstrap DAG's posterior from its own completed table (multiple imputation by data augmentation,
    :meth:`~bnrl.models.posterior_file.AveragedDirichletNetwork.from_table`). ``progress``: a tqdm bar over the
    bootstrap's resamples (``bnrl learn --model`` shows it when stderr is a terminal). ``n_jobs``: the worker
    processes of a complete continuous table's bootstrap (:func:`bnrl.structure.bootstrap.bootstrap_jobs`; the
    same DAGs for any value); a discrete table's bootstrap runs serially. ``variance`` (continuous only;
    :func:`bootstrap_variance` of the learnt result): ``"equal"`` where the full-data DAG was learnt under the
    equal-variance BIC, whose DAG is identified, so the average resamples under that model and keeps each DAG
    as learnt (no Markov-equivalent member drawn), see :func:`_average_continuous`. ``rows`` (continuous
    only; :data:`bnrl.structure.resampling.ROWS`, default the draw with its repeats): what each bootstrap DAG is
    learnt on (:mod:`bnrl.structure.resampling` gives the measured reason for the default)."""
    # deferred: loads scipy, torch
    from bnrl.structure.bootstrap import BOOTSTRAP_METHOD, DEFAULT_BOOTSTRAPS, arc_strength, bootstrap_dags

    # deferred: loads scipy, torch
    from bnrl.structure.discrete_missing import (
        DEFAULT_MISSING_STRUCTURE,
        MISSING_STRUCTURES,
        augmented_bootstrap_dags,
    )

    check_choice("variance", variance, VARIANCES)
    if kind == "continuous":
        return _average_continuous(graph, table, n_boot, method, seed, progress, n_jobs, variance, rows)
    check_choice("kind", kind, ("discrete", "continuous"))
    if variance != "nonequal" or rows is not None:
        raise ConfigError("variance and rows apply to a continuous table's structure average")
    if n_jobs not in (None, 1):
        raise ConfigError("--jobs (n_jobs) applies to a continuous table's bootstrap; a discrete one runs serially")
    tab = table if isinstance(table, DiscreteTable) else encode_discrete(table, max_states=DEFAULT_MAX_STATES,
                                                                         allow_missing=True)
    n_boot = DEFAULT_BOOTSTRAPS if n_boot is None else n_boot
    method = method or BOOTSTRAP_METHOD
    check_choice("missing_method", missing_method, (*MISSING_METHODS, "impute"))
    missing_structure = missing_structure or DEFAULT_MISSING_STRUCTURE
    check_choice("missing_structure", missing_structure, MISSING_STRUCTURES)
    fixed = fit_model(graph, tab, "discrete", equivalent_sample_size=equivalent_sample_size, seed=seed,
                      missing_method="em" if missing_method == "impute" else missing_method, unseen=DEFAULT_UNSEEN)
    if missing_structure == "sem" and tab.has_missing:
        dags = augmented_bootstrap_dags(tab, to_dag(nx.DiGraph(graph)), n_boot, method=method, score=score,
                                        equivalent_sample_size=equivalent_sample_size, seed=seed,
                                        progress=progress)
    else:
        dags = bootstrap_dags(tab, n_boot=n_boot, method=method, score=score,
                              equivalent_sample_size=equivalent_sample_size, seed=seed, progress=progress)
    averaged = AveragedDirichletNetwork.from_table(
        tab.codes, tab.columns, tab.states, to_dag(nx.DiGraph(graph)), dags, arc_strength(dags),
        equivalent_sample_size=equivalent_sample_size,
        bootstrap={"n_boot": int(n_boot), "method": method, "score": score, "seed": int(seed),
                   **({"missing_structure": missing_structure} if tab.has_missing else {})},
        missing={"svi": "em"}.get(missing_method, missing_method), seed=seed)
    averaged.fixed_posterior = fixed
    return averaged


def bootstrap_variance(result) -> str:
    """``"equal"`` if the learnt ``result`` (a :class:`~bnrl.structure.baselines.LearnResult` of a continuous
    table) is the equal-variance BIC's DAG (the default learner's, or structural EM's, ``params["score"] ==
    "bic_equal"``), else ``"nonequal"``: the ``variance`` its structure average resamples under
    (:func:`average_model`)."""
    return "equal" if (getattr(result, "params", None) or {}).get("score") == "bic_equal" else "nonequal"


def _average_continuous(graph, table, n_boot: int | None, method: str | None, seed: int, progress: bool = False,
                        n_jobs: int | None = None, variance: str = "nonequal", rows: str | None = None):
    """The structure-averaged linear-Gaussian model of a continuous table: the ``n_boot`` DAGs of the
    bootstrap (:func:`bnrl.structure.bootstrap.bootstrap_dags` with ``kind="continuous"``: by default the
    order search under the Gaussian BIC on each resample), each with its NIG posterior fitted on the FULL
    table by :func:`fit_model` (as the discrete average fits every DAG's CPTs on the full table), ``graph``
    (the DAG learnt from the full table) as its fixed DAG, and the arcs' strengths with their direction
    (:func:`bnrl.structure.bootstrap.arc_strength`). Each bootstrap DAG is first replaced by a member of its
    Markov equivalence class drawn uniformly (``from_table``'s ``equivalence="sample"``): the BIC cannot tell
    the members apart, their do() answers differ.

    ``variance="equal"`` (the full-data DAG is the equal-variance BIC's): each resample is learnt as the default
    learner's equal-variance branch learns (``obs`` with ``variance="equal"``: the equal-variance order search,
    pruned) and every DAG is kept as learnt (``equivalence="learnt"``). With equal noise variances the DAG is
    identified within its class (Peters & Buehlmann 2014), so drawing members the data can tell apart would
    spread the do() answers over DAGs the model itself rules out; the bootstrap resamples the structure within
    the model class the full data chose (a bootstrap of the learner whose variance model is fixed)."""
    from bnrl.models.lgbn import AveragedLinearGaussianNetwork  # deferred: loads pyro, torch

    # deferred: loads scipy, torch
    from bnrl.structure.bootstrap import (
        CONTINUOUS_BOOTSTRAP_METHOD,
        DEFAULT_BOOTSTRAPS,
        arc_strength,
        bootstrap_dags,
        bootstrap_jobs,
    )
    from bnrl.structure.resampling import (  # deferred: loads scipy, torch (with the bootstrap)
        DEFAULT_ROWS,
        ROWS,
    )

    frame = table.data if isinstance(table, DiscreteTable) else table
    n_boot = DEFAULT_BOOTSTRAPS if n_boot is None else n_boot
    rows = DEFAULT_ROWS if rows is None else rows
    check_choice("rows", rows, ROWS)
    bootstrap_jobs(n_jobs, frame.shape[1])  # a bad n_jobs is refused on any table; one with holes runs serially
    if frame.isna().to_numpy().any():
        return _average_with_holes(graph, frame, n_boot, method, seed, progress, variance, rows)
    method = method or CONTINUOUS_BOOTSTRAP_METHOD
    dags = bootstrap_dags(frame, n_boot=n_boot, method=method, seed=seed, kind="continuous", progress=progress,
                          n_jobs=n_jobs, variance=variance, rows=rows)
    # unequal variances: each DAG replaced by a uniform member of its Markov equivalence class (from_table's
    # default); equal: the DAGs as learnt. The arcs' strengths are counted on the DAGs used.
    return AveragedLinearGaussianNetwork.from_table(
        to_dag(nx.DiGraph(graph)), dags, frame, arc_strength, seed=seed,
        equivalence="learnt" if variance == "equal" else "sample",
        bootstrap={"n_boot": int(n_boot), "method": method, "seed": int(seed), "variance": variance,
                   "rows": rows})


def _average_with_holes(graph, frame: pd.DataFrame, n_boot: int, method: str | None, seed: int,
                        progress: bool = False, variance: str = "nonequal", rows: str = "draw"):
    """The structure-averaged linear-Gaussian model of a table with missing cells: the DAGs of a bootstrap of
    its rows, holes and all, each learnt by structural EM (:func:`bnrl.structure.missing.bootstrap_missing_dags`);
    a DAG drawn ``c`` times gets ``c`` completed tables of data augmentation on the full table (one per bootstrap
    DAG, as the discrete average's ``"impute"``), each a member of weight 1, so the pooled draws carry both the
    structure's and the missing cells' uncertainty. Each bootstrap DAG is first replaced by a uniformly drawn
    member of its Markov equivalence class (:func:`bnrl.models.lgbn.equivalent_members`), unless
    ``variance="equal"`` (the full-data DAG is the equal-variance BIC's, which identifies the DAG): the DAGs are
    then kept as structural EM learnt them (each resample's EM takes the equal-variance DAG where its own
    residual variances are alike). The fixed DAG ``graph``
    keeps the full imputation posterior of :func:`bnrl.models.lg_missing.fit_lg_missing`."""
    from bnrl.models.lg_missing import fit_lg_missing  # deferred: loads pyro, torch
    from bnrl.models.lgbn import (  # deferred: loads pyro, torch
        AveragedLinearGaussianNetwork,
        equivalent_members,
    )
    from bnrl.structure.bootstrap import arc_strength, distinct_dags  # deferred: loads scipy, torch
    from bnrl.structure.missing import bootstrap_missing_dags  # deferred: loads scipy, torch

    if method is not None:
        raise ConfigError("a table with missing cells is bootstrapped by structural EM; drop --bootstrap-method")
    fixed = fit_lg_missing(to_dag(nx.DiGraph(graph)), frame, seed=seed)
    learnt = bootstrap_missing_dags(frame, n_boot, seed=seed, progress=progress, rows=rows)
    # each DAG replaced by a uniform member of its Markov equivalence class, as from_table does for a complete
    # table: the observed-data Gaussian BIC is the same on every member, their do() answers are not
    dags = learnt if variance == "equal" else equivalent_members(learnt, seed)
    members = []
    for k, (dag, count) in enumerate(distinct_dags(dags)):
        post = fit_lg_missing(dag, frame, n_imputations=int(count), seed=int(seed) + 1 + k)
        members += [m for m, _ in post.as_members()]
    model = AveragedLinearGaussianNetwork(fixed, members, [1.0] * len(members), arc_strength(dags),
                                          bootstrap={"n_boot": int(n_boot), "method": "structural EM",
                                                     "seed": int(seed),
                                                     "equivalence": "learnt" if variance == "equal" else "sample",
                                                     "variance": variance, "rows": rows})
    model.dags_, model.bootstrap_dags_ = dags, learnt
    return model


def learn_model(kind: str, table, structure: str | None = None, n_boot: int | None = None,
                boot_method: str | None = None, method: str | None = None, seed: int = 0, score: str | None = None,
                equivalent_sample_size: float = 1.0, progress: bool = False, missing_method: str = "em",
                missing_structure: str | None = None, **rl_options):
    """Learn a model of a table: ``(LearnResult, posterior)``. The DAG comes from :func:`bnrl.structure.learn.learn`; the
    posterior is, for ``structure="bootstrap"`` (the default for both kinds of table), :func:`average_model`'s
    (intervals averaged over the bootstrap's DAGs: an ``AveragedDirichletNetwork`` or, for a continuous
    table, an ``AveragedLinearGaussianNetwork``), and for ``"fixed"`` :func:`fit_model`'s on the one learnt
    DAG. A discrete table with missing cells: the structure by ``missing_structure``, ``"sem"`` (the default:
    structural EM, :func:`bnrl.structure.discrete_missing.structural_em`, and the bootstrap of completed
    resamples) or ``"available"`` (the available-case score), the CPTs by ``missing_method`` (default
    ``"em"``, see :func:`fit_model`)."""
    from bnrl.structure.learn import learn  # deferred: loads scipy, torch

    structure = structure or "bootstrap"
    check_choice("structure", structure, STRUCTURES)
    check_choice("kind", kind, ("discrete", "continuous"))
    if structure == "fixed" and (n_boot is not None or boot_method is not None):
        raise ConfigError("--bootstraps and --bootstrap-method apply to a structure-averaged model; drop them or "
                          "--fixed-structure")
    options = {k: v for k, v in rl_options.items() if v is not None}  # None: the learner's default
    if kind == "discrete":
        options["equivalent_sample_size"] = equivalent_sample_size
    result = learn(method, table, seed=seed, kind=kind, score=score, progress=progress,
                   missing_structure=missing_structure, **options)
    if structure == "fixed":
        return result, fit_model(result.graph, table, kind, equivalent_sample_size=equivalent_sample_size, seed=seed,
                                 missing_method=missing_method,
                                 unseen=DEFAULT_UNSEEN if kind == "discrete" else None)
    return result, average_model(result.graph, table, n_boot=n_boot, method=boot_method, score=score or "bic",
                                 equivalent_sample_size=equivalent_sample_size, seed=seed,
                                 missing_method=missing_method, kind=kind, missing_structure=missing_structure,
                                 progress=progress, variance=bootstrap_variance(result) if kind == "continuous"
                                 else "nonequal")


def compare_graphs(est, true) -> pd.DataFrame:
    """Every arc of either graph with its status against the true DAG: ``correct`` (in both, same direction),
    ``reversed`` (in the truth the other way; for a CPDAG's undirected edge too), ``extra`` (not in the
    truth), ``missing`` (in the truth, not learnt). Columns ``source, target, status`` (the learnt direction
    for correct / reversed / extra, the true one for missing)."""
    e, t = to_digraph(est), to_digraph(true)
    rows, seen = [], set()
    for u, v in e.edges:
        pair = frozenset((u, v))
        if pair in seen:
            continue
        seen.add(pair)
        if e.has_edge(v, u):  # undirected
            status = "reversed" if (t.has_edge(u, v) or t.has_edge(v, u)) else "extra"
        elif t.has_edge(u, v):
            status = "correct"
        elif t.has_edge(v, u):
            status = "reversed"
        else:
            status = "extra"
        rows.append((u, v, status))
    rows += [(u, v, "missing") for u, v in t.edges if frozenset((u, v)) not in seen]
    return pd.DataFrame(rows, columns=["source", "target", "status"])


#: Colours of :func:`draw_comparison`.
STATUS_COLORS = {"correct": "0.35", "reversed": "C1", "extra": "C3", "missing": "C0"}


def draw_comparison(est, true, axes=None, titles=("true DAG", "learnt DAG")):
    """The true DAG and the learnt one side by side in the true graph's layout; on the learnt side arcs are
    coloured by :func:`compare_graphs` (grey correct, orange reversed, red extra, blue dashed missing)."""
    import matplotlib.pyplot as plt

    t, e = to_digraph(true), to_digraph(est)
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(13, 5))
    for layer, nodes in enumerate(nx.topological_generations(t)):
        for n in nodes:
            t.nodes[n]["layer"] = layer
    pos = {n: (x, -y) for n, (x, y) in nx.multipartite_layout(t, subset_key="layer", align="horizontal").items()}
    status = compare_graphs(e, t)
    opts = dict(node_size=500, font_size=6, font_color="white", arrowsize=10)
    nx.draw_networkx(t, pos=pos, ax=axes[0], edge_color="0.35", **opts)
    g = nx.DiGraph()
    g.add_nodes_from(t.nodes)
    g.add_edges_from(zip(status.source, status.target, strict=True))
    colors = [STATUS_COLORS[s] for s in status.status]
    styles = ["dashed" if s == "missing" else "solid" for s in status.status]
    nx.draw_networkx(g, pos=pos, ax=axes[1], edgelist=list(zip(status.source, status.target, strict=True)),
                     edge_color=colors, style=styles, **opts)
    counts = status.status.value_counts()
    for ax, title in zip(axes, titles, strict=True):
        ax.set_axis_off()
        ax.set_title(title)
    axes[1].set_title(f"{titles[1]}: " + ", ".join(f"{counts.get(k, 0)} {k}" for k in STATUS_COLORS))
    return axes


def width_by_rows(sample, learn, fit, ask, sizes, seed: int = 0) -> pd.DataFrame:
    """How a what-if answer's credible interval narrows with the number of rows.

    For each ``n`` in ``sizes``: ``table = sample(n, seed)``, ``graph = learn(table)``, ``post = fit(graph,
    table)``, ``answer = ask(post)`` (a dict or one-row frame with ``point, lower, upper``). Returns one row
    per ``n``: ``n, edges, point, lower, upper, width``."""
    rows = []
    for n in sizes:
        table = sample(int(n), seed)
        graph = learn(table)
        ans = ask(fit(graph, table))
        if isinstance(ans, pd.DataFrame):
            ans = ans.iloc[0].to_dict()
        rows.append({"n": int(n), "edges": graph.number_of_edges(), "point": float(ans["point"]),
                     "lower": float(ans["lower"]), "upper": float(ans["upper"]),
                     "width": float(ans["upper"]) - float(ans["lower"])})
    return pd.DataFrame(rows)
