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
* on the learnt DAG only, the structure-averaged interval that also carries the structure's uncertainty:
  the library's own (:func:`bnrl.whatif.average_model`, ``bags`` bootstrap DAGs learnt by ``method``, each with
  its NIG posterior on the full table, draws pooled), which ``bnrl learn`` gives by default.
  The credible interval is conditional on the one learnt DAG; this one is not.

Cells return sums per query kind so a resumable grid (:func:`bnrl.experiments.grid.run_grid`) can hold them;
:func:`summarize_cells` turns them into coverage, widths and ratios per (dag, n, kind).

:func:`averaging_cell` is the structure-averaging benchmark on named linear-Gaussian networks
(:data:`LG_NETWORKS`, :func:`lg_network`): rows sampled from the true network, the model learnt by
:func:`bnrl.whatif.learn_model` with its defaults (what ``bnrl learn`` gives: the default learner's DAG, a
50-DAG bootstrap), and each query asked of the averaged model and of its fixed DAG (``--fixed-structure``),
observational (evidence only) and do() queries apart (:func:`split_query`); :func:`summarize_averaging`.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
import pandas as pd
import torch

from bnrl.checks import check_choice
from bnrl.data.synthetic import make_benchmark, node_names, simulate_weights
from bnrl.graphs import structure_metrics
from bnrl.inference.gaussian import LinearGaussianParams, answer, condition, intervene, joint_gaussian
from bnrl.models.lgbn import AveragedLinearGaussianNetwork, LinearGaussianPosterior
from bnrl.models.nig import NIG
from bnrl.structure.bootstrap import arc_strength, bootstrap_dags
from bnrl.structure.learn import learn
from bnrl.whatif import average_model, learn_model, width_by_rows

__all__ = ["AVERAGING_VARIANTS", "INTERVALS", "KINDS", "LG_NETWORKS", "MODES", "averaging_cell", "bootstrap_params", "interval_width_by_rows", "lg_network",
           "random_query", "sample_rows", "split_query", "summarize_averaging", "summarize_cells", "summarize_true_dag", "true_dag_cell", "whatif_cell"]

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


def _bagged_answers(cell: dict, dag, data: pd.DataFrame, queries: list[dict]) -> list[torch.Tensor]:
    """Structure uncertainty too: the library's structure-averaged model (:func:`bnrl.whatif.average_model`,
    ``cell["bags"]`` bootstrap DAGs learnt by ``cell["method"]``, each NIG posterior on the full table),
    every query answered under its ``cell["draws"]`` pooled draws."""
    model = average_model(dag, data, n_boot=cell["bags"], method=cell["method"], seed=cell["seed"], kind="continuous")
    return [model.answer_draws(samples=cell["draws"], seed=cell["seed"], **query) for query in queries]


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
        dag = learn(cell["method"], ds.data, seed=cell["seed"]).graph
    shd = structure_metrics(dag, ds.dag)["shd"]
    post = LinearGaussianPosterior().fit(dag, ds.data)
    draws = post.posterior_samples(cell["draws"], seed=cell["seed"])
    point = post.posterior_mean_params()
    boot = bootstrap_params(post, ds.data, cell["boot"], seed=cell["seed"])
    rng = np.random.default_rng([cell["seed"], cell["n"]])
    queries = [random_query(truth, rng, KINDS[q % len(KINDS)]) for q in range(cell["queries"])]
    bagged = (_bagged_answers(cell, dag, ds.data, queries) if cell["dag"] == "learnt" and cell.get("bags", 0)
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


#: The networks of the structure-averaging benchmark (:func:`averaging_cell`): pgmpy's bundled copies of three
#: of bnlearn's Gaussian networks of 8-80 nodes (ecoli70: 46 nodes, magic-niab: 44, magic-irri: 64), and two
#: random networks of :func:`lg_network` (``random20``, ``random35``). None is used elsewhere in the project.
LG_NETWORKS: tuple[str, ...] = ("ecoli70", "magic-niab", "magic-irri", "random20", "random35")
#: Query modes: evidence only, or one do() (on an ancestor of the target) with at most one observation.
MODES: tuple[str, ...] = ("obs", "do")
#: The random networks: (nodes, edge probability, seed), the seeds fixed before any run.
_RANDOM_NETWORKS = {"random20": (20, 0.15, 20261224), "random35": (35, 0.08, 20261225),
                    # the timing table's network (d = 50), not a coverage network
                    "random50": (50, 0.05, 20261226)}


def lg_network(name: str) -> LinearGaussianParams:
    """A true linear-Gaussian network of :data:`LG_NETWORKS`: a bnlearn Gaussian network as pgmpy bundles it
    (``pgmpy.utils.get_example_model``, read offline), or ``random{d}``: the random DAG and weights of
    :func:`bnrl.data.synthetic.simulate_weights` (``|w|`` in [0.5, 2], random sign) with noise variances
    U(0.25, 2) and intercepts N(0, 1), all from one ``default_rng(seed)``."""
    import warnings

    check_choice("network", name, (*LG_NETWORKS, "random50"))
    if name in _RANDOM_NETWORKS:
        d, p, seed = _RANDOM_NETWORKS[name]
        rng = np.random.default_rng(seed)
        names = node_names(d)
        w = pd.DataFrame(simulate_weights(d, p, seed=rng), index=names, columns=names)
        noise = rng.uniform(0.25, 2.0, size=d)
        intercept = rng.normal(size=d)
        return LinearGaussianParams.from_weights(w, noise_variance=noise, intercept=intercept)
    from pgmpy.utils import get_example_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        return LinearGaussianParams.from_pgmpy(get_example_model(name))


def sample_rows(truth: LinearGaussianParams, n: int, seed: int) -> pd.DataFrame:
    """``n`` rows of the true network (its joint Gaussian, :func:`bnrl.inference.gaussian.joint_gaussian`), the
    columns in a random order (a learner must not be handed the true topological order)."""
    mean, cov = joint_gaussian(truth)
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(mean[0].numpy(), cov[0].numpy(), size=int(n), method="cholesky")
    frame = pd.DataFrame(x, columns=list(truth.nodes))
    return frame[[truth.nodes[k] for k in rng.permutation(len(truth.nodes))]]


def _dag_of(params: LinearGaussianParams):
    """The DAG of a network's nonzero weights."""
    import networkx as nx

    nodes = list(params.nodes)
    dag = nx.DiGraph()
    dag.add_nodes_from(nodes)
    dag.add_edges_from((nodes[i], nodes[j]) for i, j in zip(*np.nonzero(params.weights[0].numpy()), strict=True))
    return dag


def split_query(truth: LinearGaussianParams, rng: np.random.Generator, mode: str, kind: str = "mean") -> dict:
    """A random query of one ``mode``: ``"obs"``, a target and 1-2 observed other variables (values drawn
    from the network, so plausible); ``"do"``, a target with an ancestor, ``do(ancestor = its mean + U(-2, 2)
    sds)`` and 0-1 observed variables. ``kind="prob"`` asks ``P(target > t)`` with ``t`` the true conditional
    mean plus U(-1.5, 1.5) true conditional sds, as :func:`random_query` does."""
    import networkx as nx

    nodes = list(truth.nodes)
    dag = _dag_of(truth)
    mean, cov = joint_gaussian(truth)
    do: dict[Hashable, float] = {}
    if mode == "do":
        targets = [v for v in nodes if nx.ancestors(dag, v)]
        target = targets[int(rng.integers(len(targets)))]
        anc = sorted(nx.ancestors(dag, target), key=nodes.index)
        k = truth.index(anc[int(rng.integers(len(anc)))])
        do = {nodes[k]: float(mean[0, k] + cov[0, k, k].sqrt() * rng.uniform(-2, 2))}
        n_ev = int(rng.integers(0, 2))
    else:
        target = nodes[int(rng.integers(len(nodes)))]
        n_ev = int(rng.integers(1, 3))
    rest = [v for v in nodes if v != target and v not in do]
    chosen = [rest[i] for i in rng.choice(len(rest), size=n_ev, replace=False)]
    evidence: dict[Hashable, float] = {}
    if chosen:
        m, c = joint_gaussian(intervene(truth, do))
        row = rng.multivariate_normal(m[0].numpy(), c[0].numpy() + 1e-12 * np.eye(len(nodes)))
        evidence = {v: float(row[truth.index(v)]) for v in chosen}
    threshold = None
    if kind == "prob":
        mu = float(answer(truth, target, evidence, do)[0])
        threshold = mu + float(np.sqrt(_conditional_variance(truth, target, evidence, do))) * float(rng.uniform(-1.5, 1.5))
    return {"target": target, "evidence": evidence, "do": do, "threshold": threshold}


#: The intervals :func:`averaging_cell` scores: the library's default (``averaged``), its fixed DAG, the NIG
#: posterior on the TRUE DAG from the same rows (``true_dag``: the reference a structure learner cannot beat,
#: which shows how far one data set's intervals miss even when the structure is right), and the other ways of
#: building the average from the same bootstrap DAGs (:data:`AVERAGING_VARIANTS`).
INTERVALS: tuple[str, ...] = ("averaged", "fixed", "true_dag")
#: Other averages built from the default model's own bootstrap DAGs (no second bootstrap): ``learnt``, the
#: DAGs as the search returned them (no Markov-equivalent member drawn); ``bayesbag``, each DAG's
#: NIG posterior fitted on the resample it was learnt on (Buehlmann 2014; Huggins & Miller 2023).
AVERAGING_VARIANTS: tuple[str, ...] = ("learnt", "bayesbag")


def _variants(model, data: pd.DataFrame, cell: dict) -> dict:
    """The models of :data:`AVERAGING_VARIANTS` named in ``cell["variants"]``, from ``model``'s bootstrap DAGs.
    ``bayesbag`` needs each DAG's resample: the rows drawn from ``default_rng(seed)`` in the order
    :func:`bnrl.structure.bootstrap.bootstrap_dags` draws them, repeats kept (BayesBag fits each posterior on
    the bootstrap draw itself; the DAG was learnt on its distinct rows), checked by learning the first
    resample's DAG again (a changed resampling scheme is an error, not a silent mismatch)."""
    given, fixed, out = model.bootstrap_dags_, model.fixed.graph_, {}
    for name in cell.get("variants", ()):
        check_choice("variant", name, AVERAGING_VARIANTS)
        resamples = None
        if name == "bayesbag":
            rng = np.random.default_rng(cell["seed"])
            resamples = [rng.integers(0, len(data), size=len(data)) for _ in given]
            first = bootstrap_dags(data, n_boot=1, seed=cell["seed"], kind="continuous")[0]
            if set(first.edges) != set(given[0].edges):
                raise RuntimeError("the bootstrap's resampling changed: bayesbag's resamples no longer match")
        out[name] = AveragedLinearGaussianNetwork.from_table(
            fixed, given, data, arc_strength, seed=cell["seed"], resamples=resamples,
            equivalence="learnt" if name == "learnt" else "sample")
    return out


def averaging_cell(cell: dict) -> dict:
    """One (network, n, seed) cell of the structure-averaging benchmark. Keys: ``network`` (of
    :data:`LG_NETWORKS`), ``n``, ``seed``, ``queries`` (per mode, half of each kind), ``samples`` (draws per
    answer), ``level``, optionally ``variants`` (of :data:`AVERAGING_VARIANTS`). The model is
    :func:`bnrl.whatif.learn_model`'s default for a continuous table (what ``bnrl learn --model m.json``
    writes); every query is answered by it (the averaged interval), by its fixed DAG (``--fixed-structure``)
    and by each variant built from the same bootstrap DAGs, against the true network's exact answer. Returns
    sums per (mode, kind, interval): queries, covered and width, plus the learnt DAG's SHD, the distinct DAGs
    and seconds."""
    import time

    truth = lg_network(cell["network"])
    data = sample_rows(truth, cell["n"], seed=[cell["seed"], cell["n"]])
    start = time.perf_counter()
    result, model = learn_model("continuous", data, seed=cell["seed"])
    seconds = time.perf_counter() - start
    variants = _variants(model, data, cell)
    variants["true_dag"] = LinearGaussianPosterior().fit(_dag_of(truth), data[list(truth.nodes)])
    out = {"d": len(truth.nodes), "shd": int(structure_metrics(result.graph, _dag_of(truth))["shd"]),
           "n_distinct": model.n_distinct, "seconds": seconds}
    rng = np.random.default_rng([cell["seed"], cell["n"], 11])
    for mode in MODES:
        for q in range(cell["queries"]):
            kind = KINDS[q % len(KINDS)]
            query = split_query(truth, rng, mode, kind)
            true = float(answer(truth, **query)[0])
            for which in ("averaged", "fixed", *variants):
                ask = variants.get(which, model)
                options = {} if which == "true_dag" else {"structure": "fixed" if which == "fixed" else "averaged"}
                ans = ask.query(**query, samples=cell["samples"], level=cell["level"], seed=cell["seed"], **options)
                key = f"{mode}_{kind}_{which}"
                out[f"{key}_queries"] = out.get(f"{key}_queries", 0) + 1
                out[f"{key}_covered"] = out.get(f"{key}_covered", 0) + float(ans["lower"] <= true <= ans["upper"])
                out[f"{key}_width"] = out.get(f"{key}_width", 0.0) + ans["upper"] - ans["lower"]
    return out


def true_dag_cell(cell: dict) -> dict:
    """The reference of :func:`averaging_cell` alone, cheap enough for many data sets: the NIG posterior on the
    TRUE DAG from the same rows (``sample_rows`` with the same seed) asked the same queries (the same query
    stream), so its per-seed coverage shows how much one data set's coverage scatters when the structure is
    right. Keys as :func:`averaging_cell` (``network``, ``n``, ``seed``, ``queries``, ``samples``, ``level``);
    returns per mode ``{mode}_queries`` and ``{mode}_covered``."""
    truth = lg_network(cell["network"])
    data = sample_rows(truth, cell["n"], seed=[cell["seed"], cell["n"]])
    post = LinearGaussianPosterior().fit(_dag_of(truth), data[list(truth.nodes)])
    rng = np.random.default_rng([cell["seed"], cell["n"], 11])
    out: dict = {}
    for mode in MODES:
        hits = []
        for q in range(cell["queries"]):
            query = split_query(truth, rng, mode, KINDS[q % len(KINDS)])
            true = float(answer(truth, **query)[0])
            ans = post.query(**query, samples=cell["samples"], level=cell["level"], seed=cell["seed"])
            hits.append(ans["lower"] <= true <= ans["upper"])
        out[f"{mode}_queries"], out[f"{mode}_covered"] = len(hits), int(np.sum(hits))
    return out


def summarize_true_dag(cells: pd.DataFrame) -> pd.DataFrame:
    """Per (network, n, mode) of :func:`true_dag_cell`'s cells: seeds, pooled coverage, the sd of the per-seed
    coverages, its standard error (sd / sqrt(seeds)), and the lowest and highest per-seed coverage."""
    rows = []
    for (net, n), group in cells.groupby(["network", "n"], sort=False):
        for mode in MODES:
            per_seed = group[f"{mode}_covered"] / group[f"{mode}_queries"]
            sd = float(per_seed.std(ddof=1)) if len(group) > 1 else np.nan
            rows.append({"network": net, "n": int(n), "mode": mode, "seeds": len(group),
                         "queries_per_seed": int(group[f"{mode}_queries"].iloc[0]),
                         "coverage_true_dag": float(group[f"{mode}_covered"].sum() / group[f"{mode}_queries"].sum()),
                         "sd_between_seeds": sd, "se": sd / np.sqrt(len(group)),
                         "lowest_seed": float(per_seed.min()), "highest_seed": float(per_seed.max())})
    return pd.DataFrame(rows)


def _intervals_of(cells: pd.DataFrame) -> list[str]:
    """The intervals a grid's cells scored: ``averaged``, ``fixed``, and those of :data:`INTERVALS` and
    :data:`AVERAGING_VARIANTS` present in every cell."""
    found = [w for w in (*INTERVALS[2:], *AVERAGING_VARIANTS) if f"obs_mean_{w}_queries" in cells
             and cells[f"obs_mean_{w}_queries"].notna().all()]
    return [*INTERVALS[:2], *found]


def summarize_averaging(cells: pd.DataFrame) -> pd.DataFrame:
    """Per (network, n, mode, kind) and per (network, n, mode) pooled over kinds (``kind = "all"``, coverage
    only: the widths of means and probabilities are on different scales): queries, the coverage and mean
    width of each interval (the structure-averaged default, the fixed DAG's, and the variants the cells
    scored), ``width_ratio`` (averaged / fixed), the standard error of each coverage between data sets
    (``se_*``: the sd of the per-seed coverages over sqrt(seeds), empty with one seed; queries on one data set
    are correlated, so this is the honest one), whether the averaged coverage lies in the target band
    [0.87, 0.95] (``in_target``, on the pooled rows), and the learnt DAG's mean SHD, distinct bootstrap DAGs and
    learn seconds."""
    names = _intervals_of(cells)
    rows = []
    for (net, n), group in cells.groupby(["network", "n"], sort=False):
        common = {"network": net, "n": int(n), "d": int(group["d"].iloc[0]) if "d" in group else None,
                  "seeds": len(group), "mean_shd": float(group["shd"].mean()),
                  "mean_distinct_dags": float(group["n_distinct"].mean()),
                  "mean_learn_seconds": float(group["seconds"].mean())}

        def coverage(keys, w, g=group):
            q = sum(g[f"{k}_{w}_queries"] for k in keys)
            per_seed = sum(g[f"{k}_{w}_covered"] for k in keys) / q
            se = float(per_seed.std(ddof=1) / np.sqrt(len(g))) if len(g) > 1 else np.nan
            return float(sum(g[f"{k}_{w}_covered"].sum() for k in keys) / q.sum()), se, int(q.sum())

        for mode in MODES:
            for kind in KINDS:
                key = f"{mode}_{kind}"
                row = {**common, "mode": mode, "kind": kind}
                for w in names:
                    cov, se, q = coverage([key], w)
                    row.update({"queries": q, f"coverage_{w}": cov, f"se_{w}": se,
                                f"width_{w}": float(group[f"{key}_{w}_width"].sum()) / q})
                row["width_ratio"] = row["width_averaged"] / row["width_fixed"] if row["width_fixed"] else np.nan
                rows.append(row)
            row = {**common, "mode": mode, "kind": "all"}
            for w in names:
                cov, se, q = coverage([f"{mode}_{k}" for k in KINDS], w)
                row.update({"queries": q, f"coverage_{w}": cov, f"se_{w}": se})
            row["in_target"] = bool(0.87 <= row["coverage_averaged"] <= 0.95)
            rows.append(row)
    frame = pd.DataFrame(rows)
    first = ["network", "n", "d", "seeds", "mean_shd", "mean_distinct_dags", "mean_learn_seconds", "mode", "kind",
             "queries"]
    measures = [f"{m}_{w}" for m in ("coverage", "se", "width") for w in names]
    return frame[[*first, *measures, "width_ratio", "in_target"]]
