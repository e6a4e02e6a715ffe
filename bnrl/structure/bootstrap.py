"""The DAG bootstrap of a discrete table: B learnt DAGs and the strength of each arc among them.

Friedman, Goldszmidt & Wyner (1999), "Data analysis with Bayesian networks: a bootstrap approach" (UAI): learn a
network on each of B resamples (rows drawn with replacement) of the table; the share of the B DAGs holding a
feature estimates the confidence in it. bnlearn's ``boot.strength`` (Scutari & Denis 2014, *Bayesian Networks
with Examples in R*, Sec 2.5) reports, for every pair of nodes, ``strength`` (the share of DAGs holding an arc
between them, either way) and ``direction`` (among those, the share pointing ``source -> target``), which is
what :func:`arc_strength` returns.

:func:`bootstrap_dags` runs a discrete learner of :func:`bnrl.structure.learn.learn` on each resample;
the default is bnrl's hill climbing (``"hc"``, :func:`bnrl.structure.tabu.tabu_search` with patience 0),
chosen for speed: on alarm (37 nodes) at n = 5,000 one hill climb takes about 0.4 s on a 2-core machine,
against 1.3 s for tabu search and 3.5 s for ``tabu_obs``, so 50 resamples stay well under a minute.
The resamples come from one ``numpy.random.default_rng(seed)``, so the same seed gives the same DAGs.

A continuous table (``kind="continuous"``) runs a learner of :func:`bnrl.structure.learn.learn` on each
resample instead (``rows="distinct"``: on its distinct rows; :mod:`bnrl.structure.resampling` says why the
draw, repeats and all, is the default); the default (:data:`CONTINUOUS_BOOTSTRAP_METHOD`) is the order search under the Gaussian BIC
(eq. 11, Teyssier & Koller 2005) with no restarts, from a random order per resample (seeded by ``seed + k``),
chosen for speed at d = 50, n = 10,000 (``benchmarks/bench_continuous_whatif.py --timing`` reports its time
beside the fixed-DAG learn's). The resamples are independent, so they run on ``n_jobs`` worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`; default: every core where the table has at least
:data:`PARALLEL_MIN_COLUMNS` columns, and serially inside a worker process, so pools are not nested). Every
resample's rows and seed are drawn before any is dispatched, so the DAGs, and their order, are those of the
serial run (``n_jobs=1``) with the same seed.
"""

from __future__ import annotations

import multiprocessing
import os
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed

import networkx as nx
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from bnrl.checks import check_choice, check_int
from bnrl.data import validate_frame
from bnrl.data.discrete import DEFAULT_MAX_STATES, DiscreteTable, encode_discrete
from bnrl.errors import ConfigError
from bnrl.scores.linear import VARIANCES
from bnrl.structure.discrete import BOOTSTRAP_METHOD, DISCRETE_METHODS
from bnrl.structure.learn import METHODS, learn
from bnrl.structure.resampling import DEFAULT_ROWS, bootstrap_rows

__all__ = ["BOOTSTRAP_METHOD", "CONTINUOUS_BOOTSTRAP_METHOD", "DEFAULT_BOOTSTRAPS", "PARALLEL_MIN_COLUMNS",
           "arc_strength", "bootstrap_dags", "bootstrap_jobs", "distinct_dags", "resample_rows"]

#: Number of resamples of ``bnrl learn`` (B).
DEFAULT_BOOTSTRAPS = 50
#: The learner run on each resample of a continuous table (:func:`bnrl.structure.learn.learn`'s ``obs``, no
#: restarts).
CONTINUOUS_BOOTSTRAP_METHOD = "obs"
#: Its options.
_CONTINUOUS_OPTIONS = {"obs": {"restarts": 0}}
#: ``n_jobs=None`` runs a continuous bootstrap on every core from this many columns up; below it one
#: resample's order search takes less than starting a worker process does, so it runs serially.
PARALLEL_MIN_COLUMNS = 16


def bootstrap_jobs(n_jobs, n_columns: int) -> int:
    """The number of worker processes of a continuous bootstrap: ``n_jobs`` (an integer >= 1; ``-1``: every
    core), or for ``None`` every core (:func:`os.cpu_count`) when the table has at least
    :data:`PARALLEL_MIN_COLUMNS` columns and this is not itself a worker process (a benchmark cell's
    pool), else 1."""
    if n_jobs is None:
        nested = multiprocessing.parent_process() is not None
        return 1 if nested or n_columns < PARALLEL_MIN_COLUMNS else os.cpu_count() or 1
    if n_jobs == -1:
        return os.cpu_count() or 1
    return check_int("n_jobs", n_jobs, minimum=1, hint="worker processes, -1 for every core, or None: all cores "
                     "on a table of 16 columns or more")


def resample_rows(table: DiscreteTable, rng: np.random.Generator) -> DiscreteTable:
    """One nonparametric bootstrap resample (Efron 1979): ``m`` rows drawn with replacement, the states kept."""
    m = len(table.codes)
    rows = rng.integers(0, m, size=m)
    return DiscreteTable(data=table.data.iloc[rows].reset_index(drop=True), codes=table.codes[rows],
                         states=table.states)


def bootstrap_dags(data, n_boot: int = DEFAULT_BOOTSTRAPS, method: str | None = None, score: str = "bic",
                   equivalent_sample_size: float = 1.0, seed: int = 0,
                   max_states: int = DEFAULT_MAX_STATES, kind: str = "discrete",
                   progress: bool = False, n_jobs: int | None = None,
                   variance: str = "nonequal", rows: str = DEFAULT_ROWS) -> list[nx.DiGraph]:
    """The B DAGs of the bootstrap of Friedman, Goldszmidt & Wyner (1999): ``method`` learnt on each of
    ``n_boot`` resamples (:func:`resample_rows`) of ``data`` (a frame of states or a
    :class:`~bnrl.data.discrete.DiscreteTable`; with ``kind="continuous"`` a numeric frame, resampled by rows
    and learnt by :func:`bnrl.structure.learn.learn`, default :data:`CONTINUOUS_BOOTSTRAP_METHOD`). A learner
    returning a CPDAG (``pc``, ``ges``) is refused: the posterior needs DAGs. ``progress``: a tqdm bar over the
    resamples (with its estimate of the time left). ``n_jobs`` (continuous only; :func:`bootstrap_jobs`): the
    worker processes learning the resamples; any value gives the DAGs of ``n_jobs=1``. ``variance``
    (continuous, the default learner ``obs`` only): ``"equal"`` learns each resample under the equal-variance
    BIC as the default learner's equal-variance branch does (``obs``'s ``variance="equal"``), for a table whose
    full-data DAG was learnt so. ``rows`` (continuous only; :func:`bnrl.structure.resampling.bootstrap_rows`):
    ``"draw"`` learns each draw as drawn, ``"distinct"`` its distinct rows."""
    check_int("n_boot", n_boot, minimum=1, hint="e.g. 50")
    check_choice("kind", kind, ("discrete", "continuous"))
    check_choice("variance", variance, VARIANCES)
    if kind == "continuous":
        method = method or CONTINUOUS_BOOTSTRAP_METHOD
        if variance == "equal" and method != CONTINUOUS_BOOTSTRAP_METHOD:
            raise ConfigError(f"variance='equal' is an option of the {CONTINUOUS_BOOTSTRAP_METHOD!r} bootstrap; "
                              f"got method {method!r}")
        options = {**_CONTINUOUS_OPTIONS.get(method, {}), **({"variance": "equal"} if variance == "equal" else {})}
        return _continuous_dags(data, int(n_boot), method, int(seed), progress, n_jobs, options, rows)
    if variance != "nonequal" or rows != DEFAULT_ROWS:
        raise ConfigError("variance and rows apply to a continuous table's bootstrap")
    if n_jobs not in (None, 1):
        raise ConfigError("n_jobs applies to a continuous table's bootstrap; a discrete one runs serially")
    method = method or BOOTSTRAP_METHOD
    check_choice("method", method, [m for m in DISCRETE_METHODS if m != "pc"],
                 hint="the bootstrap's learner must return a DAG (pc returns a CPDAG)")
    table = data if isinstance(data, DiscreteTable) else encode_discrete(data, max_states=max_states)
    rng = np.random.default_rng(int(seed))
    dags = []
    for k in tqdm(range(int(n_boot)), desc="structure bootstrap", unit="resample", disable=not progress, leave=False):
        res = learn(method, resample_rows(table, rng), seed=int(seed) + k, kind="discrete", score=score,
                    equivalent_sample_size=equivalent_sample_size)
        g = nx.DiGraph()
        g.add_nodes_from(table.columns)
        g.add_edges_from(res.graph.edges)
        dags.append(g)
    return dags


def _continuous_dags(data, n_boot: int, method: str, seed: int, progress: bool = False,
                     n_jobs: int | None = None, options: dict | None = None,
                     rows: str = DEFAULT_ROWS) -> list[nx.DiGraph]:
    """The continuous bootstrap of :func:`bootstrap_dags`: rows drawn with replacement from one
    ``default_rng(seed)`` (:func:`bnrl.structure.resampling.bootstrap_rows`: as drawn, or their distinct rows),
    ``method`` learnt on each with seed ``seed + k``; a CPDAG learner is refused. The rows of every resample are drawn first, then learnt serially or on
    :func:`bootstrap_jobs` processes."""
    frame = validate_frame(data)
    dag_methods = [m for m in METHODS if m not in ("pc", "ges", "pc_kci")]
    if method not in dag_methods:
        raise ConfigError(f"the bootstrap's learner must be a DAG learner of {', '.join(dag_methods)}; got {method!r}")
    jobs = min(bootstrap_jobs(n_jobs, frame.shape[1]), n_boot)
    rng = np.random.default_rng(seed)
    tasks = [(k, bootstrap_rows(rng, len(frame), rows)) for k in range(n_boot)]
    bar = tqdm(total=n_boot, desc="structure bootstrap", unit="resample", disable=not progress, leave=False)
    edges: list = [None] * n_boot
    with bar:
        if jobs == 1:
            for k, picked in tasks:
                edges[k] = _learn_resample(frame, picked, method, seed + k, options)
                bar.update()
        else:
            pool = ProcessPoolExecutor(max_workers=jobs, initializer=_set_worker_frame, initargs=(frame,))
            try:
                futures = {pool.submit(_learn_in_worker, picked, method, seed + k, options): k for k, picked in tasks}
                for future in as_completed(futures):
                    edges[futures[future]] = future.result()
                    bar.update()
            finally:  # an error or Ctrl-C: the resamples not started yet are dropped, not learnt
                pool.shutdown(wait=True, cancel_futures=True)
    dags = []
    for arcs in edges:
        g = nx.DiGraph()
        g.add_nodes_from(frame.columns)
        g.add_edges_from(arcs)
        dags.append(g)
    return dags


def _learn_resample(frame: pd.DataFrame, rows: np.ndarray, method: str, seed: int, options: dict | None = None) -> list:
    """The arcs ``method`` (with ``options``) learns on the resample ``frame.iloc[rows]`` with ``seed`` (a DAG
    learner)."""
    res = learn(method, frame.iloc[rows].reset_index(drop=True), seed=seed, kind="continuous", **(options or {}))
    if res.is_cpdag:
        raise ConfigError(f"the bootstrap's learner {method!r} returned a CPDAG; choose a DAG learner")
    return list(res.graph.edges)


_WORKER_FRAME: pd.DataFrame | None = None  # the table, set once per worker process by _set_worker_frame


def _set_worker_frame(frame: pd.DataFrame) -> None:
    global _WORKER_FRAME
    _WORKER_FRAME = frame


def _learn_in_worker(rows: np.ndarray, method: str, seed: int, options: dict | None = None) -> list:
    return _learn_resample(_WORKER_FRAME, rows, method, seed, options)


def distinct_dags(dags) -> list[tuple[nx.DiGraph, int]]:
    """The distinct DAGs among ``dags`` with how many times each occurs, in order of first appearance."""
    keys = [frozenset(g.edges) for g in dags]
    counts = Counter(keys)
    out, seen = [], set()
    for g, key in zip(dags, keys, strict=True):
        if key not in seen:
            seen.add(key)
            out.append((g, counts[key]))
    return out


def arc_strength(dags, weights=None) -> pd.DataFrame:
    """bnlearn's ``boot.strength`` (Friedman et al. 1999; Scutari & Denis 2014): for every pair of nodes joined
    in at least one DAG, ``source, target, strength, direction``: ``strength`` the (weighted) share of DAGs
    holding an arc between the two, ``direction`` the share of those with the arc ``source -> target``; the
    pair is written in its majority direction (``direction >= 0.5``). Sorted by strength, strongest first."""
    dags = list(dags)
    if not dags:
        raise ConfigError("arc_strength needs at least one DAG")
    w = np.ones(len(dags)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(dags),) or np.any(w < 0) or w.sum() <= 0:
        raise ConfigError("weights must be one non-negative number per DAG, not all zero")
    w = w / w.sum()
    forward: dict = {}
    for g, wk in zip(dags, w, strict=True):
        for u, v in g.edges:
            forward[(u, v)] = forward.get((u, v), 0.0) + wk
    rows, done = [], set()
    for (u, v), f in forward.items():
        if frozenset((u, v)) in done:
            continue
        done.add(frozenset((u, v)))
        b = forward.get((v, u), 0.0)
        total = f + b
        if b > f or (b == f and str(v) < str(u)):
            u, v, f = v, u, b
        rows.append({"source": u, "target": v, "strength": min(total, 1.0), "direction": f / total})
    frame = pd.DataFrame(rows, columns=["source", "target", "strength", "direction"])
    return frame.sort_values(["strength", "direction"], ascending=False, kind="stable").reset_index(drop=True)
