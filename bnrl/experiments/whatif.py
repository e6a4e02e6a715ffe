"""Calibration of linear-Gaussian what-if answers against the true network (continuous data).

One cell of :func:`whatif_cell` draws a random linear-Gaussian SEM (:func:`bnrl.data.synthetic.make_benchmark`,
unit noise, zero intercepts), samples ``n`` rows, fits :class:`~bnrl.models.lgbn.LinearGaussianPosterior` on
the TRUE DAG or on a DAG learnt from the same rows (:func:`bnrl.structure.learn.learn`), and asks random
queries (:func:`random_query`): ``E[X_j | do, evidence]`` or ``P(X_j > t | do, evidence)``. Against each
query's true answer (the true network, exactly) it records

* the Bayesian ``level`` credible interval from posterior draws: covered or not, and its width;
* the peer a frequentist would use: a bootstrap-refit percentile interval (:func:`bootstrap_params`, the
  posterior-mean network refitted on resampled rows, same DAG): covered or not, and its width;
* the plug-in error ``|point - truth|`` of the posterior-mean network (no interval) beside the error of the
  posterior mean answer;
* on the learnt DAG only, a "bagged" interval that also carries the structure's uncertainty
  (:func:`_bagged_answers`: learn the DAG again on resampled rows, pool the posterior answers of every bag).
  The credible interval is conditional on the one learnt DAG; this one is not.

Cells return sums per query kind so a resumable grid (:func:`bnrl.experiments.grid.run_grid`) can hold them;
:func:`summarize_cells` turns them into coverage, widths and ratios per (dag, n, kind).
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
import pandas as pd
import torch

from bnrl.data.synthetic import make_benchmark
from bnrl.graphs import structure_metrics
from bnrl.inference.gaussian import LinearGaussianParams, answer, condition, intervene, joint_gaussian
from bnrl.models.lgbn import LinearGaussianPosterior
from bnrl.models.nig import NIG
from bnrl.whatif import width_by_rows

__all__ = ["KINDS", "bootstrap_params", "interval_width_by_rows", "random_query", "summarize_cells", "whatif_cell"]

#: Query kinds: the conditional mean, or the probability of exceeding a threshold.
KINDS = ("mean", "prob")
_MEASURES = ("queries", "covered_bayes", "covered_boot", "width_bayes", "width_boot", "err_plugin", "err_bayes",
             "bagged_queries", "covered_bagged", "width_bagged")


def random_query(truth: LinearGaussianParams, rng: np.random.Generator, kind: str = "mean") -> dict:
    """A random what-if query on the true network: a target, one ``do`` (probability 0.6) and 0-2 observed
    variables, never none of both. The ``do`` value is the variable's observational mean plus U(-2, 2) of its
    sd; evidence values come from one row drawn from the true network under that ``do`` (so they are
    plausible); for ``kind="prob"`` the threshold is the true conditional mean plus U(-1.5, 1.5) true
    conditional sds, so the true probability stays between about 0.07 and 0.93."""
    nodes = list(truth.nodes)
    perm = [nodes[k] for k in rng.permutation(len(nodes))]
    target, rest = perm[0], perm[1:]
    n_ev = min(int(rng.integers(0, 3)), len(rest) - 1)
    use_do = rng.random() < 0.6 or n_ev == 0
    mean, cov = joint_gaussian(truth)
    do: dict[Hashable, float] = {}
    if use_do:
        k = truth.index(rest[-1])
        do = {rest[-1]: float(mean[0, k] + cov[0, k, k].sqrt() * rng.uniform(-2, 2))}
    evidence: dict[Hashable, float] = {}
    if n_ev:
        m, c = joint_gaussian(intervene(truth, do))
        row = rng.multivariate_normal(m[0].numpy(), c[0].numpy() + 1e-12 * np.eye(len(nodes)))
        evidence = {v: float(row[truth.index(v)]) for v in rest[:n_ev]}
    threshold = None
    if kind == "prob":
        mu = float(answer(truth, target, evidence, do)[0])
        var = _conditional_variance(truth, target, evidence, do)
        threshold = mu + float(np.sqrt(var)) * float(rng.uniform(-1.5, 1.5))
    return {"target": target, "evidence": evidence, "do": do, "threshold": threshold}


def _conditional_variance(params: LinearGaussianParams, target, evidence, do) -> float:
    mean, cov = joint_gaussian(intervene(params, do))
    obs = [params.index(v) for v in evidence]
    _, cov = condition(mean, cov, obs, torch.tensor(list(evidence.values()), dtype=torch.float64))
    k = params.index(target)
    return float(cov[0, k, k])


def bootstrap_params(post: LinearGaussianPosterior, data: pd.DataFrame, n_boot: int = 200,
                     seed: int = 0) -> LinearGaussianParams:
    """The frequentist peer: ``n_boot`` posterior-mean networks on ``post``'s DAG and prior, each refitted on
    ``len(data)`` rows drawn with replacement (percentile bootstrap), as one batch of networks. Every node's
    refits are one batched NIG update."""
    rng = np.random.default_rng(seed)
    rows = torch.as_tensor(rng.integers(0, len(data), size=(int(n_boot), len(data))))
    values = {v: torch.tensor(data[v].to_numpy(dtype=float))[rows] for v in post.nodes_}
    opts = post.prior_options()
    fits = {}
    for v in post.nodes_:
        design = torch.stack([torch.ones_like(values[v]), *(values[p] for p in post.parents_[v])], dim=-1)
        prior = NIG.prior(design.shape[-1], mean=opts["weight_mean"], scale=opts["weight_scale"],
                          a=opts["noise_shape"], b=opts["noise_rate"], batch_shape=(int(n_boot),))
        fits[v] = prior.update(design, values[v])
    intercept = torch.stack([fits[v].mean_weights()[:, 0] for v in post.nodes_], dim=1)
    noise = torch.stack([fits[v].mean_sigma2() for v in post.nodes_], dim=1)
    return post.network_params(intercept, {v: fits[v].mean_weights()[:, 1:] for v in post.nodes_}, noise)


def _interval(draws: torch.Tensor, level: float) -> tuple[float, float]:
    tail = (1.0 - level) / 2.0
    x = draws.numpy()
    return float(np.quantile(x, tail)), float(np.quantile(x, 1.0 - tail))


def _bagged_answers(cell: dict, data: pd.DataFrame, queries: list[dict]) -> list[torch.Tensor]:
    """Structure uncertainty too: ``cell["bags"]`` times, learn a DAG on rows drawn with replacement (seed
    ``seed * 1000 + bag``), fit the posterior on those rows and answer every query under ``draws // bags``
    posterior draws; each query's answers over all bags pooled (bootstrap model averaging over DAGs)."""
    from bnrl.structure.learn import learn  # deferred: loads scipy

    rng = np.random.default_rng([cell["seed"], cell["n"], 7])
    per_bag = max(cell["draws"] // cell["bags"], 1)
    pooled: list[list[torch.Tensor]] = [[] for _ in queries]
    for bag in range(cell["bags"]):
        rows = data.iloc[rng.integers(0, len(data), size=len(data))].reset_index(drop=True)
        dag = learn(cell["method"], rows, seed=cell["seed"] * 1000 + bag).graph
        draws = LinearGaussianPosterior().fit(dag, rows).posterior_samples(per_bag, seed=bag)
        for k, query in enumerate(queries):
            pooled[k].append(answer(draws, **query))
    return [torch.cat(p) for p in pooled]


def whatif_cell(cell: dict) -> dict:
    """One (seed, n, dag) cell; see the module docstring. Keys: ``seed``, ``n``, ``dag`` (``"true"`` or
    ``"learnt"``), ``d``, ``edge_prob``, ``method`` (the learner for ``"learnt"``), ``queries``, ``draws``,
    ``boot``, ``bags`` (structure bootstraps of the ``"learnt"`` DAG; 0 for none), ``level``. The queries depend
    on (seed, n) only, so the true and learnt DAGs answer the same."""
    ds = make_benchmark(d=cell["d"], n=cell["n"], edge_prob=cell["edge_prob"], seed=cell["seed"])
    truth = LinearGaussianParams.from_weights(ds.weights)
    if cell["dag"] == "true":
        dag = ds.dag
    else:
        from bnrl.structure.learn import learn  # deferred: loads scipy

        dag = learn(cell["method"], ds.data, seed=cell["seed"]).graph
    shd = structure_metrics(dag, ds.dag)["shd"]
    post = LinearGaussianPosterior().fit(dag, ds.data)
    draws = post.posterior_samples(cell["draws"], seed=cell["seed"])
    point = post.posterior_mean_params()
    boot = bootstrap_params(post, ds.data, cell["boot"], seed=cell["seed"])
    rng = np.random.default_rng([cell["seed"], cell["n"]])
    queries = [random_query(truth, rng, KINDS[q % len(KINDS)]) for q in range(cell["queries"])]
    bagged = (_bagged_answers(cell, ds.data, queries) if cell["dag"] == "learnt" and cell.get("bags", 0)
              else [None] * len(queries))
    out = {f"{kind}_{m}": 0.0 for kind in KINDS for m in _MEASURES}
    for q, (query, bag) in enumerate(zip(queries, bagged, strict=True)):
        kind = KINDS[q % len(KINDS)]
        true = float(answer(truth, **query)[0])
        bayes = answer(draws, **query)
        lo, hi = _interval(bayes, cell["level"])
        blo, bhi = _interval(answer(boot, **query), cell["level"])
        rec = {"queries": 1, "covered_bayes": lo <= true <= hi, "covered_boot": blo <= true <= bhi,
               "width_bayes": hi - lo, "width_boot": bhi - blo,
               "err_plugin": abs(float(answer(point, **query)[0]) - true), "err_bayes": abs(float(bayes.mean()) - true)}
        if bag is not None:
            glo, ghi = _interval(bag, cell["level"])
            rec.update(bagged_queries=1, covered_bagged=glo <= true <= ghi, width_bagged=ghi - glo)
        for m, v in rec.items():
            out[f"{kind}_{m}"] += float(v)
    return {**out, "shd": int(shd)}


def summarize_cells(cells: pd.DataFrame) -> pd.DataFrame:
    """Per (dag, n, kind): queries, coverage of both intervals, mean widths and errors, and the ratios
    against the peers (``width_ratio`` = Bayes / bootstrap width, ``err_ratio`` = posterior-mean error /
    plug-in error; ``coverage_bagged``/``width_bagged``: the structure-bootstrap interval, NaN on the true
    DAG); ``kind = "all"`` rows pool the coverage of both kinds (widths are on different scales)."""
    rows = []
    for (dag, n), group in cells.groupby(["dag", "n"], sort=False):
        total = {m: 0.0 for m in ("queries", "covered_bayes", "covered_boot", "bagged_queries", "covered_bagged")}
        for kind in KINDS:
            s = {m: float(group[f"{kind}_{m}"].sum()) for m in _MEASURES}
            q = max(s["queries"], 1.0)
            for m in total:
                total[m] += s[m]
            rows.append({"dag": dag, "n": n, "kind": kind, "queries": int(s["queries"]),
                         "coverage_bayes": s["covered_bayes"] / q, "coverage_bootstrap": s["covered_boot"] / q,
                         "width_bayes": s["width_bayes"] / q, "width_bootstrap": s["width_boot"] / q,
                         "width_ratio": s["width_bayes"] / s["width_boot"] if s["width_boot"] else np.nan,
                         "err_plugin": s["err_plugin"] / q, "err_bayes_mean": s["err_bayes"] / q,
                         "err_ratio": s["err_bayes"] / s["err_plugin"] if s["err_plugin"] else np.nan,
                         "coverage_bagged": _ratio(s["covered_bagged"], s["bagged_queries"]),
                         "width_bagged": _ratio(s["width_bagged"], s["bagged_queries"]),
                         "mean_shd": float(group["shd"].mean())})
        q = max(total["queries"], 1.0)
        rows.append({"dag": dag, "n": n, "kind": "all", "queries": int(total["queries"]),
                     "coverage_bayes": total["covered_bayes"] / q, "coverage_bootstrap": total["covered_boot"] / q,
                     "coverage_bagged": _ratio(total["covered_bagged"], total["bagged_queries"]),
                     "mean_shd": float(group["shd"].mean())})
    return pd.DataFrame(rows)


def _ratio(num: float, den: float) -> float:
    return num / den if den else float("nan")


def interval_width_by_rows(sizes: Sequence[int], target: Hashable | None = None, do: dict | None = None,
                           evidence: dict | None = None, d: int = 6, edge_prob: float = 0.5, seed: int = 0,
                           samples: int = 500, level: float = 0.9) -> pd.DataFrame:
    """One what-if query asked of models fitted on the TRUE DAG to the first ``n`` rows of one SEM sample, for
    each ``n`` in ``sizes`` (:func:`bnrl.whatif.width_by_rows`), beside the true network's answer: columns
    ``n, edges, point, lower, upper, width, truth``. By default the target is the last node (in topological
    order) with an ancestor, set by ``do(first ancestor = 1)``."""
    import networkx as nx

    ds = make_benchmark(d=d, n=int(max(sizes)), edge_prob=edge_prob, seed=seed)
    if target is None:
        order = list(nx.topological_sort(ds.dag))
        target = next(v for v in reversed(order) if nx.ancestors(ds.dag, v))
        if do is None and evidence is None:
            do = {next(v for v in order if v in nx.ancestors(ds.dag, target)): 1.0}
    frame = width_by_rows(sample=lambda n, _seed: ds.data.iloc[:n], learn=lambda _table: ds.dag,
                          fit=lambda dag, table: LinearGaussianPosterior().fit(dag, table),
                          ask=lambda post: post.query(target, evidence=evidence, do=do, samples=samples, level=level,
                                                      seed=seed),
                          sizes=sizes, seed=seed)
    frame["truth"] = float(answer(LinearGaussianParams.from_weights(ds.weights), target, evidence, do)[0])
    frame.attrs.update(target=target, do=dict(do or {}), evidence=dict(evidence or {}))
    return frame
