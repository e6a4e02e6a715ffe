"""Linear-Gaussian Bayesian networks with a conjugate Normal-Inverse-Gamma posterior over every node.

The continuous counterpart of :class:`bnrl.models.cpt.CPTPosterior`. On a fixed DAG G (Sec 2.1, eqs. 4-5)
every node is a linear regression on its parents with Gaussian noise,

    sigma2_j ~ InvGamma(noise_shape, noise_rate),
    w_j | sigma2_j ~ N(weight_mean, sigma2_j * weight_scale^2 I),           w_j = (intercept, parent weights),
    x_{n,j} | x_{n,Pa(j)} ~ N(w_j . (1, x_{n,Pa(j)}), sigma2_j),

and Sec 3.4 Step 7 ("the parameters of the network are optimised") becomes the exact posterior: the
likelihood factorises over nodes and the priors are independent, so each node's (w_j, sigma2_j) posterior is
the Normal-Inverse-Gamma update of its own regression (:class:`bnrl.models.nig.NIG`), in closed form.
:func:`lgbn_model` is the same network as a plain Pyro model (sites ``"{node}/sigma2"``, ``"{node}/w"``,
``"{node}/y"``), which tests check against NUTS.

The prior is stated in the data's own units: ``weight_scale`` is the prior sd of a weight per unit of noise
sd, and InvGamma(1, 1) suits noise variances near 1. Rescale columns whose spread is far from 1, or set the
options to match.

Model file (``save`` / ``load``): JSON, ``{"format": "bnrl.linear_gaussian", "version": 1, "nodes": [...]
(topological order), "edges": [[parent, child], ...], "prior": {"weight_mean", "weight_scale",
"noise_shape", "noise_rate"}, "n_rows": N, "cpds": [{"node", "parents", "intercept", "weights": [one per
parent], "noise_variance", "posterior": {"mean": [p], "precision": [[p x p]], "a", "b"}}, ...]}``. The
``posterior`` block (the NIG's sufficient statistics: ``p = 1 + len(parents)``, intercept first) is what
draws and intervals use, so queries need no data; ``intercept``, ``weights`` and ``noise_variance`` are the
posterior means, written for people to read, and must agree with the ``posterior`` block.

A structure-averaged model (:class:`AveragedLinearGaussianNetwork`, ``bnrl learn``'s default for a continuous
table) is a version-2 file: the version-1 fields above hold its fixed DAG (the one learnt DAG, so
:meth:`LinearGaussianPosterior.load` of it gives that DAG's posterior), and ``"averaged"`` adds
``{"bootstrap": {...}, "families": [{"node", "parents", "posterior"}], "structures": [{"weight", "nodes"
(topological order), "families": [indices]}], "arcs": [{"source", "target", "strength", "direction"}]}``:
every distinct family of the bootstrap's DAGs once, each DAG as its list of families with its weight, and the
arcs' strengths. :func:`load_linear_gaussian` reads either version.
"""

from __future__ import annotations

import json
import math
from collections.abc import Hashable, Mapping
from contextlib import contextmanager
from numbers import Real
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import torch
from pyro.contrib.autoname import scope

from bnrl.checks import check_choice, check_int, check_probability, check_type
from bnrl.data.loading import as_data_frame
from bnrl.errors import (
    BnrlError,
    ConfigError,
    DataError,
    ModelError,
    NodeMismatchError,
    NonNumericColumnError,
)
from bnrl.graphs import check_dag, sample_markov_equivalent
from bnrl.inference.gaussian import LinearGaussianParams, answer, check_query
from bnrl.io import atomic_write_text
from bnrl.models.nig import NIG, nig_regression_model
from bnrl.models.posterior_file import split_draws

__all__ = ["FILE_FORMAT", "AveragedLinearGaussianNetwork", "LinearGaussianPosterior", "equivalent_members", "lgbn_model",
           "load_linear_gaussian"]

#: The ``format`` field of a model file.
FILE_FORMAT = "bnrl.linear_gaussian"
_VERSION = 1
#: The version of a file holding the posteriors of several DAGs (:class:`AveragedLinearGaussianNetwork`).
_AVERAGED_VERSION = 2
_DTYPE = torch.float64
#: How :meth:`AveragedLinearGaussianNetwork.from_table` treats each bootstrap DAG: ``"sample"`` a uniform member
#: of its Markov equivalence class, ``"learnt"`` the DAG as learnt.
EQUIVALENCE: tuple[str, ...] = ("sample", "learnt")
_FIX = "write it with LinearGaussianPosterior.save (or bnrl fit) and see the schema in bnrl.models.lgbn"


def lgbn_model(data: Mapping[Hashable, torch.Tensor] | None, parents: Mapping[Hashable, list],
               priors: Mapping[Hashable, NIG], num_rows: int | None = None) -> dict[Hashable, torch.Tensor]:
    """The linear-Gaussian network as a Pyro model: one NIG regression per node, in topological order.

    ``parents`` maps every node (in topological order) to its parents; ``priors[node]`` is its NIG prior
    over (intercept, parent weights) and noise variance. Each node runs
    :func:`bnrl.models.nig.nig_regression_model` on the design ``(1, parents' values)`` under the name scope
    ``node``, so its sites are ``"{node}/sigma2"``, ``"{node}/w"`` and ``"{node}/y"`` (observed when ``data``
    holds the node's column, ``(N,)``). With ``data=None`` it draws ``num_rows`` rows from the prior.
    Returns ``node -> values``.
    """
    n = int(num_rows or 1) if data is None else int(next(iter(data.values())).shape[0])
    values: dict[Hashable, torch.Tensor] = {}
    for node, pa in parents.items():
        design = torch.stack([torch.ones(n, dtype=_DTYPE), *(values[p] for p in pa)], dim=-1)
        obs = None if data is None else data[node]
        values[node] = scope(nig_regression_model, prefix=str(node))(design, obs, priors[node])
    return values


class LinearGaussianPosterior:
    """A linear-Gaussian Bayesian network on a given DAG, with the exact NIG posterior of every node.

    Parameters
    ----------
    weight_mean : float
        Prior mean of every intercept and weight.
    weight_scale : float
        ``> 0``: prior sd of each intercept and weight, in units of the node's noise sd.
    noise_shape, noise_rate : float
        ``> 0``: the InvGamma(shape, rate) prior of each noise variance (density ``~ s2^(-shape-1)
        exp(-rate/s2)``; "rate" is the rate of the Gamma prior on the precision).

    Attributes (after :meth:`fit` or :meth:`load`)
    ----------------------------------------------
    graph_ : networkx.DiGraph
        The DAG, its nodes in topological order.
    nodes_ : list
        That order. ``parents_``: ``node -> parents``.
    priors_, posteriors_ : dict of NIG
        ``node -> NIG`` over ``(intercept, *parent weights)`` and the noise variance.
    n_rows_ : int
        Rows the posterior was fitted on.

    Examples
    --------
    >>> import networkx as nx
    >>> rng = np.random.default_rng(0)
    >>> a = rng.normal(size=200)
    >>> df = pd.DataFrame({"a": a, "b": 1.0 + 2.0 * a + rng.normal(size=200)})
    >>> post = LinearGaussianPosterior().fit(nx.DiGraph([("a", "b")]), df)
    >>> ans = post.query("b", do={"a": 1.0})
    >>> abs(ans["point"] - 3.0) < 0.3, ans["lower"] < ans["point"] < ans["upper"]
    (True, True)
    """

    def __init__(self, weight_mean: float = 0.0, weight_scale: float = 10.0, noise_shape: float = 1.0,
                 noise_rate: float = 1.0) -> None:
        for name, value, positive in (("weight_mean", weight_mean, False), ("weight_scale", weight_scale, True),
                                      ("noise_shape", noise_shape, True), ("noise_rate", noise_rate, True)):
            ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or (positive and value <= 0):
                need = "a finite number > 0" if positive else "a finite number"
                raise ConfigError(f"{name} must be {need}, got {value!r}")
        self.weight_mean = float(weight_mean)
        self.weight_scale = float(weight_scale)
        self.noise_shape = float(noise_shape)
        self.noise_rate = float(noise_rate)
        self.graph_: nx.DiGraph | None = None
        self.nodes_: list | None = None
        self.parents_: dict[Hashable, list] | None = None
        self.priors_: dict[Hashable, NIG] | None = None
        self.posteriors_: dict[Hashable, NIG] | None = None
        self.n_rows_: int | None = None

    # --- fitting -------------------------------------------------------------------------------------------
    def prior_options(self) -> dict[str, float]:
        """The prior's hyperparameters, as passed to the constructor."""
        return {"weight_mean": self.weight_mean, "weight_scale": self.weight_scale,
                "noise_shape": self.noise_shape, "noise_rate": self.noise_rate}

    def _prior(self, p: int) -> NIG:
        return NIG.prior(p, mean=self.weight_mean, scale=self.weight_scale, a=self.noise_shape, b=self.noise_rate)

    def _set_structure(self, dag: nx.DiGraph, columns: list) -> None:
        position = {v: k for k, v in enumerate(columns)}
        order = list(nx.lexicographical_topological_sort(dag, key=lambda v: position[v]))
        graph = nx.DiGraph()
        graph.add_nodes_from(order)
        graph.add_edges_from((u, v) for u, v in dag.edges)
        self.graph_, self.nodes_ = graph, order
        rank = {v: k for k, v in enumerate(order)}
        self.parents_ = {v: sorted(dag.predecessors(v), key=rank.__getitem__) for v in order}
        self.priors_ = {v: self._prior(1 + len(self.parents_[v])) for v in order}

    def fit(self, dag, data: pd.DataFrame) -> LinearGaussianPosterior:
        """Compute every node's NIG posterior from ``data`` (one numeric column per node of ``dag``).

        Raises :class:`~bnrl.errors.CyclicGraphError` for a graph with a cycle,
        :class:`~bnrl.errors.NodeMismatchError` when the data's columns are not the graph's nodes,
        :class:`~bnrl.errors.NonNumericColumnError` for a discrete (text, categorical or boolean) column and
        :class:`~bnrl.errors.MissingValueError` for NaN / inf cells; the table checks of
        :func:`bnrl.data.loading.validate_frame` apply too (no constant column, at least as many rows as columns).
        """
        g = check_dag(dag, name="the graph")
        frame = _continuous_frame(data, list(g.nodes))
        self._set_structure(g, list(frame.columns))
        values = {v: torch.tensor(frame[v].to_numpy(), dtype=_DTYPE) for v in self.nodes_}
        n = len(frame)
        self.posteriors_ = {}
        for v in self.nodes_:
            design = torch.stack([torch.ones(n, dtype=_DTYPE), *(values[p] for p in self.parents_[v])], dim=-1)
            self.posteriors_[v] = self.priors_[v].update(design, values[v])
        self.n_rows_ = n
        return self

    def _fitted(self) -> None:
        if self.posteriors_ is None:
            raise ModelError("the posterior is not fitted; call fit(dag, data) or LinearGaussianPosterior.load")

    # --- parameters ----------------------------------------------------------------------------------------
    def network_params(self, intercept: torch.Tensor, node_weights: Mapping,
                       noise: torch.Tensor) -> LinearGaussianParams:
        """A batch of ``S`` networks on this DAG from per-node parameters: ``intercept (S, d)`` and
        ``noise (S, d)`` in :attr:`nodes_` order, ``node_weights[node] (S, len(parents_[node]))``."""
        self._fitted()
        s, d = intercept.shape
        w = torch.zeros(s, d, d, dtype=_DTYPE)
        rank = {v: k for k, v in enumerate(self.nodes_)}
        for v in self.nodes_:
            for k, p in enumerate(self.parents_[v]):
                w[:, rank[p], rank[v]] = node_weights[v][:, k]
        return LinearGaussianParams(self.nodes_, intercept, w, noise)

    def posterior_mean_params(self) -> LinearGaussianParams:
        """The posterior-mean network (``S = 1``): E[w_j] and E[sigma2_j] = b / (a - 1) per node."""
        self._fitted()
        post = self.posteriors_
        noise = torch.stack([post[v].mean_sigma2() for v in self.nodes_])[None]
        if not bool(torch.isfinite(noise).all()):
            raise ModelError("a noise variance has no posterior mean (its InvGamma shape a <= 1); fit on more "
                             "rows or raise noise_shape")
        intercept = torch.stack([post[v].mean_weights()[0] for v in self.nodes_])[None]
        return self.network_params(intercept, {v: post[v].mean_weights()[None, 1:] for v in self.nodes_}, noise)

    def posterior_samples(self, n: int, seed: int = 0) -> LinearGaussianParams:
        """``n`` exact joint draws of every node's intercept, weights and noise variance, as one batch of
        ``n`` networks (:class:`~bnrl.inference.gaussian.LinearGaussianParams`; torch tensors). Same seed,
        same draws."""
        self._fitted()
        _check_samples(n)
        gen = torch.Generator().manual_seed(int(seed))
        draws = {v: self.posteriors_[v].sample(n, generator=gen) for v in self.nodes_}
        intercept = torch.stack([draws[v][0][:, 0] for v in self.nodes_], dim=1)
        noise = torch.stack([draws[v][1] for v in self.nodes_], dim=1)
        return self.network_params(intercept, {v: draws[v][0][:, 1:] for v in self.nodes_}, noise)

    def to_pgmpy(self):
        """The posterior-mean network as a pgmpy ``LinearGaussianBayesianNetwork`` (std = sqrt of E[sigma2])."""
        from pgmpy.factors.continuous import LinearGaussianCPD
        from pgmpy.models import LinearGaussianBayesianNetwork

        params = self.posterior_mean_params()
        model = LinearGaussianBayesianNetwork()
        model.add_nodes_from(self.nodes_)
        model.add_edges_from(self.graph_.edges)
        rank = {v: k for k, v in enumerate(self.nodes_)}
        for v in self.nodes_:
            k = rank[v]
            beta = [float(params.intercept[0, k]), *(float(params.weights[0, rank[p], k]) for p in self.parents_[v])]
            model.add_cpds(LinearGaussianCPD(v, beta, math.sqrt(float(params.noise_variance[0, k])),
                                             list(self.parents_[v])))
        return model

    def summary(self, level: float = 0.9) -> pd.DataFrame:
        """Every parameter's exact posterior: one row per (node, term), ``term`` being ``"intercept"``, a parent's
        name or ``"noise_variance"``; columns ``mean, sd, lower, upper`` (equal-tailed ``level`` interval of the
        Student-t marginal of a weight, of the InvGamma of a noise variance)."""
        from scipy import stats

        self._fitted()
        check_probability("level", level, strict=True, hint="e.g. 0.9")
        q = (1.0 - float(level)) / 2.0
        rows = []
        for v in self.nodes_:
            post = self.posteriors_[v]
            a, b = float(post.a), float(post.b)
            scale = (b / a * torch.linalg.inv(post.precision).diagonal()).sqrt().numpy()
            sd = post.covariance_weights().diagonal().sqrt().numpy()
            for k, term in enumerate(["intercept", *self.parents_[v]]):
                t = stats.t(df=2 * a, loc=float(post.mean[k]), scale=float(scale[k]))
                rows.append({"node": v, "term": term, "mean": float(post.mean[k]), "sd": float(sd[k]),
                             "lower": float(t.ppf(q)), "upper": float(t.ppf(1 - q))})
            ig = stats.invgamma(a, scale=b)
            rows.append({"node": v, "term": "noise_variance", "mean": float(post.mean_sigma2()),
                         "sd": float(ig.std()), "lower": float(ig.ppf(q)), "upper": float(ig.ppf(1 - q))})
        return pd.DataFrame(rows)

    # --- queries -------------------------------------------------------------------------------------------
    def answer_draws(self, target: Hashable, evidence: Mapping[Hashable, float] | None = None,
                     do: Mapping[Hashable, float] | None = None, threshold: float | None = None,
                     samples: int = 1000, seed: int = 0) -> torch.Tensor:
        """The query's answer under each of ``samples`` posterior draws, shape ``(samples,)`` (see :meth:`query`)."""
        self._fitted()
        check_query(self.nodes_, target, evidence, do, threshold)
        _check_samples(samples)
        return answer(self.posterior_samples(samples, seed), target, evidence, do, threshold)

    def query(self, target: Hashable, evidence: Mapping[Hashable, float] | None = None,
              do: Mapping[Hashable, float] | None = None, threshold: float | None = None, samples: int = 1000,
              level: float = 0.9, seed: int = 0) -> dict[str, float]:
        """``E[X_target | do(...), evidence]`` or, with ``threshold = t``, ``P(X_target > t | do, evidence)``.

        Returns ``point`` (the exact answer of the posterior-mean network) and ``mean``, ``sd``, ``lower``,
        ``upper``: the answer's distribution over ``samples`` posterior parameter draws, each answered exactly;
        ``lower``/``upper`` bound the equal-tailed ``level`` credible interval. Unknown variables, a variable
        in both ``evidence`` and ``do`` and non-numeric values are :class:`~bnrl.errors.QueryError`;
        ``samples < 1`` or ``level`` outside (0, 1) are :class:`~bnrl.errors.ConfigError`.
        """
        self._fitted()
        check_query(self.nodes_, target, evidence, do, threshold)
        _check_samples(samples)
        check_probability("level", level, strict=True, hint="e.g. 0.9")
        draws = self.answer_draws(target, evidence, do, threshold, samples, seed).numpy()
        point = float(answer(self.posterior_mean_params(), target, evidence, do, threshold)[0])
        tail = (1.0 - float(level)) / 2.0
        return {"point": point, "mean": float(draws.mean()),
                "sd": float(draws.std(ddof=1)) if samples > 1 else 0.0,
                "lower": float(np.quantile(draws, tail)), "upper": float(np.quantile(draws, 1.0 - tail))}

    # --- model files ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The model file's content (see the module docstring), JSON-ready."""
        self._fitted()
        mean = self.posterior_mean_params()
        rank = {v: k for k, v in enumerate(self.nodes_)}
        cpds = []
        for v in self.nodes_:
            k, post = rank[v], self.posteriors_[v]
            cpds.append({
                "node": _plain(v), "parents": [_plain(p) for p in self.parents_[v]],
                "intercept": float(mean.intercept[0, k]),
                "weights": [float(mean.weights[0, rank[p], k]) for p in self.parents_[v]],
                "noise_variance": float(mean.noise_variance[0, k]),
                "posterior": {"mean": post.mean.tolist(), "precision": post.precision.tolist(),
                              "a": float(post.a), "b": float(post.b)},
            })
        return {"format": FILE_FORMAT, "version": _VERSION, "nodes": [_plain(v) for v in self.nodes_],
                "edges": [[_plain(u), _plain(v)] for u, v in self.graph_.edges], "prior": self.prior_options(),
                "n_rows": int(self.n_rows_), "cpds": cpds}

    def save(self, path) -> Path:
        """Write the model file (JSON, see the module docstring) atomically; returns the path."""
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> LinearGaussianPosterior:
        """Read a model file written by :meth:`save`. A file that does not parse or does not follow the
        schema is a :class:`~bnrl.errors.ModelError` naming the file and the fix."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ModelError(f"{path}: cannot be read ({err}); pass the path of a model file ({_FIX})") from err
        try:
            content = json.loads(text)
        except json.JSONDecodeError as err:
            raise ModelError(f"{path}: is not JSON ({err}); a linear-Gaussian model file is JSON: {_FIX}") from err
        try:
            return cls.from_dict(content)
        except ModelError as err:
            fix = "" if "save" in str(err) or "refit" in str(err) else f"; {_FIX}"
            raise ModelError(f"{path}: {err}{fix}") from err

    @classmethod
    def from_dict(cls, content) -> LinearGaussianPosterior:
        """The model of :meth:`to_dict`'s content, checked against the schema (:class:`ModelError` if not)."""
        if not isinstance(content, dict) or content.get("format") != FILE_FORMAT:
            found = content.get("format") if isinstance(content, dict) else type(content).__name__
            raise ModelError(f"not a linear-Gaussian model file (format {found!r}, expected {FILE_FORMAT!r}); "
                             f"{_FIX}")
        if content.get("version") not in (_VERSION, _AVERAGED_VERSION):
            raise ModelError(f"model file version {content.get('version')!r} is not supported (expected "
                             f"{_VERSION} or {_AVERAGED_VERSION}); {_FIX}")
        with _schema_errors():
            post = cls(**content["prior"])
            nodes = [_hashable(v) for v in content["nodes"]]
            dag = nx.DiGraph()
            dag.add_nodes_from(nodes)
            dag.add_edges_from((_hashable(u), _hashable(v)) for u, v in content["edges"])
            if len(dag) != len(nodes):
                raise ModelError("the edges name nodes that are not in 'nodes'")
            dag = check_dag(dag, name="the model file's graph")
            post._set_structure(dag, nodes)
            if post.nodes_ != nodes:
                raise ModelError("'nodes' is not in a topological order of 'edges'")
            cpds = {_hashable(c["node"]): c for c in content["cpds"]}
            if list(cpds) != nodes:
                raise ModelError("'cpds' must hold one entry per node, in the order of 'nodes'")
            post.posteriors_ = {v: _read_cpd(v, cpds[v], post.parents_[v]) for v in nodes}
            post.n_rows_ = int(content["n_rows"])
            _check_readable_fields(post, cpds)
        return post


@contextmanager
def _schema_errors():
    """A model file's content that breaks the schema, as one :class:`ModelError` naming what and the fix."""
    try:
        yield
    except ModelError:
        raise
    except BnrlError as err:
        raise ModelError(f"the model file is not valid ({err}); {_FIX}") from err
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, RuntimeError) as err:
        what = f"missing field {err}" if isinstance(err, KeyError) else f"{type(err).__name__}: {err}"
        raise ModelError(f"the model file does not follow the schema ({what}); {_FIX}") from err


def _read_cpd(node, cpd: Mapping, parents: list) -> NIG:
    if [_hashable(p) for p in cpd["parents"]] != parents:
        raise ModelError(f"node {node!r}: 'parents' {cpd['parents']} do not match the edges ({parents})")
    block = cpd["posterior"]
    p = 1 + len(parents)
    mean = torch.tensor(block["mean"], dtype=_DTYPE)
    precision = torch.tensor(block["precision"], dtype=_DTYPE)
    a, b = torch.tensor(float(block["a"]), dtype=_DTYPE), torch.tensor(float(block["b"]), dtype=_DTYPE)
    if mean.shape != (p,) or precision.shape != (p, p):
        raise ModelError(f"node {node!r}: the posterior needs mean [{p}] and precision [{p} x {p}] (intercept "
                         f"first), got {list(mean.shape)} and {list(precision.shape)}")
    finite = all(bool(torch.isfinite(t).all()) for t in (mean, precision, a, b))
    if not finite or float(a) <= 0 or float(b) <= 0 or torch.linalg.cholesky_ex(precision)[1] != 0:
        raise ModelError(f"node {node!r}: the posterior needs finite values, a > 0, b > 0 and a positive "
                         "definite precision")
    return NIG(mean, precision, a, b)


def _check_readable_fields(post: LinearGaussianPosterior, cpds: Mapping) -> None:
    """The posterior means written for people must agree with the posterior blocks (an edited file fails)."""
    mean = post.posterior_mean_params()
    rank = {v: k for k, v in enumerate(post.nodes_)}
    for v, cpd in cpds.items():
        k = rank[v]
        written = [float(cpd["intercept"]), *map(float, cpd["weights"]), float(cpd["noise_variance"])]
        derived = [float(mean.intercept[0, k]), *(float(mean.weights[0, rank[p], k]) for p in post.parents_[v]),
                   float(mean.noise_variance[0, k])]
        if len(written) != len(derived) or not np.allclose(written, derived, rtol=1e-9, atol=1e-12):
            raise ModelError(f"node {v!r}: 'intercept', 'weights' or 'noise_variance' disagree with its "
                             "'posterior' block (was the file edited?); edit the data and refit instead")


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def _hashable(value):
    if isinstance(value, list):
        raise ModelError(f"node names must be strings or numbers, got the list {value!r}")
    return value


def _check_samples(samples) -> None:
    check_int("samples", samples, minimum=1, hint="e.g. 1000")


def _continuous_frame(data, nodes: list) -> pd.DataFrame:
    """``data`` as a validated float frame over exactly ``nodes``, refusing discrete columns."""
    check_type("data", data, pd.DataFrame, hint="a pandas DataFrame with one column per node", error=DataError)
    missing = [v for v in nodes if v not in set(data.columns)]
    extra = [c for c in data.columns if c not in set(nodes)]
    if missing or extra:
        raise NodeMismatchError(
            f"the data's columns do not match the graph's nodes: missing columns {missing}, extra columns "
            f"{extra}; pass a table with exactly one column per node (e.g. data[list(graph.nodes)])"
        )
    hint = ("the linear-Gaussian model takes continuous (numeric) columns; for discrete data use "
            "bnrl.models.cpt.CPTPosterior (bnrl fit/learn --data-type discrete)")
    for c in data.columns:
        dtype = data[c].dtype
        if isinstance(dtype, pd.CategoricalDtype) or pd.api.types.is_bool_dtype(dtype):
            raise NonNumericColumnError(f"column {c!r} is discrete ({dtype}); {hint}")
    try:
        return as_data_frame(data, purpose="a linear-Gaussian network", min_columns=1)
    except NonNumericColumnError as err:
        raise NonNumericColumnError(f"{err} ({hint})") from err


def _nig_fit(prior: Mapping):
    """The default fit of :meth:`AveragedLinearGaussianNetwork.from_table`: ``fit(dag, table)``, the conjugate
    NIG posterior of ``dag`` on a validated ``table`` (the full table or a resample of it), each (table,
    family) posterior computed once and shared by every DAG holding it."""
    cache: dict = {}

    def fit(dag, table):
        post = LinearGaussianPosterior(**prior)
        post._set_structure(check_dag(dag, name="a bootstrap DAG"), list(table.columns))
        n = len(table)
        post.posteriors_ = {}
        for v in post.nodes_:
            key = (id(table), v, tuple(post.parents_[v]))
            if key not in cache:  # the table is kept with its entry, so its id stays its own
                design = np.column_stack([np.ones(n), *(table[p].to_numpy() for p in post.parents_[v])])
                cache[key] = (table, post.priors_[v].update(torch.tensor(design, dtype=_DTYPE),
                                                            torch.tensor(table[v].to_numpy(), dtype=_DTYPE)))
            post.posteriors_[v] = cache[key][1]
        post.n_rows_ = n
        return post

    return fit


def _member_seed(seed: int, k: int) -> int:
    """The seed of the ``k``-th DAG's draws: one stream per DAG, fixed by ``(seed, k)``."""
    return int(np.random.SeedSequence([int(seed) % 2**63, int(k)]).generate_state(1, dtype=np.uint64)[0] >> 1)


def equivalent_members(dags, seed: int = 0) -> list[nx.DiGraph]:
    """Each of ``dags`` replaced by a member of its Markov equivalence class drawn uniformly
    (:func:`bnrl.graphs.sample_markov_equivalent`), the ``k``-th seeded by ``(seed, k)``: the Gaussian BIC
    cannot tell the members apart, and their do() answers differ."""
    return [sample_markov_equivalent(g, seed=[int(seed) % 2**63, k, 1]) for k, g in enumerate(dags)]


class AveragedLinearGaussianNetwork:
    """A linear-Gaussian model averaged over several DAGs: the NIG posterior of each DAG (fitted on the full
    table) with its weight (how many of the bootstrap's B DAGs it is), plus ``fixed``, the one learnt DAG.

    The continuous counterpart of :class:`bnrl.models.posterior_file.AveragedDirichletNetwork`. The
    bootstrap's DAGs stand in for the posterior over structures (Friedman, Goldszmidt & Wyner 1999, the DAG
    bootstrap; bnlearn's ``averaged.network`` idea), so an answer's distribution is the mixture

        p(answer | data) ~= sum_k w_k p(answer | G_k, data),

    each component the exact NIG posterior of :class:`LinearGaussianPosterior` on ``G_k`` (Sec 3.4 Step 7).
    A query splits its ``samples`` draws over the DAGs in proportion to their weights
    (:func:`bnrl.models.posterior_file.split_draws`), draws each share from that DAG's posterior (one stream
    per DAG, :func:`_member_seed`), pools them, and reports the weighted average of the DAGs' posterior-mean
    answers as the point. ``query(..., structure="fixed")`` answers on the fixed DAG alone. ``arcs`` is
    :func:`bnrl.structure.bootstrap.arc_strength`'s frame (``source, target, strength, direction``).

    ``nodes_``, ``parents_``, ``graph_``, ``n_rows_`` and :meth:`prior_options` are the fixed DAG's, so code
    that draws or refits a model's graph reads them as from one :class:`LinearGaussianPosterior`.
    """

    def __init__(self, fixed: LinearGaussianPosterior, members: list[LinearGaussianPosterior], weights,
                 arcs: pd.DataFrame, bootstrap: Mapping | None = None):
        fixed._fitted()
        if not members:
            raise ModelError("a structure-averaged posterior needs at least one DAG")
        w = np.asarray(weights, dtype=float)
        if w.shape != (len(members),) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ModelError("one positive weight per DAG is needed")
        for m in members:
            m._fitted()
            if set(m.nodes_) != set(fixed.nodes_):
                raise ModelError("every DAG of an average must have the fixed DAG's nodes")
        self.fixed = fixed
        self.members = list(members)
        self.weights = w
        self.arcs = pd.DataFrame(arcs, columns=["source", "target", "strength", "direction"]).reset_index(drop=True)
        self.bootstrap = dict(bootstrap or {})
        self.nodes_, self.parents_, self.graph_ = fixed.nodes_, fixed.parents_, fixed.graph_
        self.n_rows_ = fixed.n_rows_
        self._points: dict = {}
        self._draws: tuple = (None, [])

    @classmethod
    def from_table(cls, fixed_dag, dags, data: pd.DataFrame, arcs, fit=None,
                   bootstrap: Mapping | None = None, equivalence: str = "sample", seed: int = 0,
                   resamples=None, **prior) -> AveragedLinearGaussianNetwork:
        """Fit the fixed DAG and each DAG of ``dags`` (the bootstrap's B DAGs, in order).

        ``equivalence="sample"`` (the default) first replaces the ``k``-th DAG by a member of its Markov
        equivalence class drawn uniformly (:func:`bnrl.graphs.sample_markov_equivalent`, seeded by
        ``(seed, k)``): under a score-equivalent score (the Gaussian BIC) a search's DAG is one member of a
        class of equally fitting DAGs, picked by its path; a uniform structure prior weighs them alike, and
        do() answers differ between them (IDA, Maathuis, Kalisch & Buehlmann 2009). Observational answers are
        the same on every member (up to the NIG prior, which is not score equivalent). ``"learnt"`` keeps the
        DAGs as learnt (the model of version-2 files written before).

        ``resamples`` (optional): one array of row positions per DAG, the rows its bootstrap run drew; each
        DAG's NIG posterior is then fitted on its own resample (the bagged posterior, BayesBag: Buehlmann
        2014; Huggins & Miller 2023), a member per DAG. Without it (the default) every DAG's posterior is
        fitted on the full table and repeated DAGs are merged (weight = count).

        ``fit(dag, data) -> LinearGaussianPosterior`` fits one DAG (default: the conjugate NIG posterior
        with the prior options ``prior``, each family's posterior on one table computed once and shared by
        every DAG holding it); pass another fit (e.g. one for a table with missing cells) to use it for every
        DAG. ``arcs``: the arcs' strengths as a frame, or a function of the DAGs used (after sampling) that
        returns it (:func:`bnrl.structure.bootstrap.arc_strength`). The DAGs used are kept as ``dags_``, the
        DAGs given as ``bootstrap_dags_`` (in memory only, not in the model file)."""
        check_choice("equivalence", equivalence, EQUIVALENCE)
        given = dags = [nx.DiGraph(g) for g in dags]
        if not dags:
            raise ConfigError("a structure-averaged model needs at least one bootstrap DAG")
        if equivalence == "sample":
            dags = equivalent_members(dags, seed)
        if resamples is not None and len(resamples) != len(dags):
            raise ConfigError(f"resamples needs one array of rows per DAG: {len(dags)} DAGs, "
                              f"{len(resamples)} resamples")
        if fit is None:
            data, fit = _continuous_frame(data, list(nx.DiGraph(fixed_dag).nodes)), _nig_fit(prior)
        fixed = fit(nx.DiGraph(fixed_dag), data)
        if resamples is not None:
            base = data.reset_index(drop=True)
            members = [fit(g, base.iloc[np.asarray(rows, dtype=np.int64)]) for g, rows in
                       zip(dags, resamples, strict=True)]
            weights = [1.0] * len(members)
        else:
            groups: dict = {}
            for g in dags:
                groups.setdefault(frozenset(g.edges), [g, 0])[1] += 1
            members = [fit(g, data) for g, _ in groups.values()]
            weights = [c for _, c in groups.values()]
        info = {**dict(bootstrap or {}), "equivalence": equivalence,
                **({"posteriors": "resample"} if resamples is not None else {})}
        model = cls(fixed, members, weights, arcs(dags) if callable(arcs) else arcs, bootstrap=info)
        model.dags_, model.bootstrap_dags_ = dags, given
        return model

    # --- the members ---------------------------------------------------------------------------------------
    @property
    def n_structures(self) -> int:
        """How many DAGs the bootstrap learnt (B), repeats included."""
        return int(round(self.weights.sum()))

    @property
    def n_distinct(self) -> int:
        """How many distinct DAGs the members hold (a DAG may hold several members: one per imputation of a
        table with missing cells)."""
        return len({frozenset(m.graph_.edges) for m in self.members})

    def prior_options(self) -> dict[str, float]:
        """The fixed DAG's prior hyperparameters (every member shares them when built by :meth:`from_table`)."""
        return self.fixed.prior_options()

    def posterior_mean_params(self) -> LinearGaussianParams:
        """The fixed DAG's posterior-mean network (a mixture over DAGs is not one network)."""
        return self.fixed.posterior_mean_params()

    def member_draws(self, samples: int, seed: int = 0) -> list[tuple[LinearGaussianPosterior, float,
                                                                      LinearGaussianParams | None]]:
        """``(member, weight, draws)`` per DAG: its share of ``samples`` posterior draws (:func:`split_draws`;
        ``None`` where the share is 0), each from its own stream. The draws :meth:`query` pools; they are kept
        (for the last ``(samples, seed)``), so a batch of queries draws once."""
        _check_samples(samples)
        key = (int(samples), int(seed))
        if self._draws[0] != key:
            shares = split_draws(int(samples), self.weights)
            self._draws = (key, [(m, float(w), m.posterior_samples(int(k), seed=_member_seed(seed, i)) if k else None)
                                 for i, (m, w, k) in enumerate(zip(self.members, self.weights, shares, strict=True))])
        return list(self._draws[1])

    # --- queries -------------------------------------------------------------------------------------------
    def answer_draws(self, target: Hashable, evidence: Mapping[Hashable, float] | None = None,
                     do: Mapping[Hashable, float] | None = None, threshold: float | None = None,
                     samples: int = 1000, seed: int = 0) -> torch.Tensor:
        """The query's answer under each of ``samples`` draws pooled over the DAGs, shape ``(samples,)``."""
        check_query(self.nodes_, target, evidence, do, threshold)
        parts = [answer(draws, target, evidence, do, threshold)
                 for _, _, draws in self.member_draws(samples, seed) if draws is not None]
        return torch.cat(parts)

    def point(self, target: Hashable, evidence=None, do=None, threshold=None) -> float:
        """The weighted average over the DAGs of each DAG's answer on its posterior-mean network."""
        check_query(self.nodes_, target, evidence, do, threshold)
        values = []
        for k, m in enumerate(self.members):
            if k not in self._points:
                self._points[k] = m.posterior_mean_params()
            values.append(float(answer(self._points[k], target, evidence, do, threshold)[0]))
        return float(np.average(values, weights=self.weights))

    def query(self, target: Hashable, evidence: Mapping[Hashable, float] | None = None,
              do: Mapping[Hashable, float] | None = None, threshold: float | None = None, samples: int = 1000,
              level: float = 0.9, seed: int = 0, structure: str = "averaged") -> dict[str, float]:
        """:meth:`LinearGaussianPosterior.query`'s answer pooled over the DAGs (``structure="averaged"``) or on
        the fixed DAG (``"fixed"``): ``point, mean, sd, lower, upper``."""
        if structure == "fixed":
            return self.fixed.query(target, evidence, do, threshold, samples=samples, level=level, seed=seed)
        if structure != "averaged":
            raise ConfigError(f"structure must be 'averaged' or 'fixed', got {structure!r}")
        check_query(self.nodes_, target, evidence, do, threshold)
        _check_samples(samples)
        check_probability("level", level, strict=True, hint="e.g. 0.9")
        draws = self.answer_draws(target, evidence, do, threshold, samples, seed).numpy()
        tail = (1.0 - float(level)) / 2.0
        return {"point": self.point(target, evidence, do, threshold), "mean": float(draws.mean()),
                "sd": float(draws.std(ddof=1)) if samples > 1 else 0.0,
                "lower": float(np.quantile(draws, tail)), "upper": float(np.quantile(draws, 1.0 - tail))}

    def describe(self, structure: str = "averaged") -> str:
        """How the answer was computed, for the command line's header line."""
        if structure == "fixed":
            return f"NIG posterior of {self.n_rows_} rows (from the model file); interval: on a fixed DAG"
        how = self.bootstrap.get("method", "?")
        if self.bootstrap.get("rows") == "distinct":  # the default and older files: the draw, repeats and all
            how += " on each resample's distinct rows"
        if self.bootstrap.get("variance") == "equal":
            how += " under equal noise variances, each DAG as learnt"
        return (f"NIG posteriors of {self.n_rows_} rows (from the model file); interval: averaged over "
                f"{self.n_structures} structures ({self.n_distinct} distinct; bootstrap DAGs by {how})")

    # --- model files ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The version-2 model file's content (see the module docstring), JSON-ready."""
        doc = self.fixed.to_dict()
        families, ids, structures = [], {}, []
        for m, w in zip(self.members, self.weights, strict=True):
            refs = []
            for v in m.nodes_:
                post = m.posteriors_[v]
                key = (v, tuple(m.parents_[v]), id(post))
                if key not in ids:
                    ids[key] = len(families)
                    families.append({"node": _plain(v), "parents": [_plain(p) for p in m.parents_[v]],
                                     "posterior": {"mean": post.mean.tolist(), "precision": post.precision.tolist(),
                                                   "a": float(post.a), "b": float(post.b)}})
                refs.append(ids[key])
            structures.append({"weight": float(w), "nodes": [_plain(v) for v in m.nodes_], "families": refs})
        doc["version"] = _AVERAGED_VERSION
        doc["averaged"] = {"bootstrap": self.bootstrap, "families": families, "structures": structures,
                           "arcs": [{"source": _plain(r.source), "target": _plain(r.target),
                                     "strength": float(r.strength), "direction": float(r.direction)}
                                    for r in self.arcs.itertuples()]}
        return doc

    def save(self, path) -> Path:
        """Write the model file (JSON, version 2) atomically; returns the path."""
        return atomic_write_text(path, json.dumps(self.to_dict()) + "\n")

    @classmethod
    def from_dict(cls, content) -> AveragedLinearGaussianNetwork:
        """The model of :meth:`to_dict`'s content, checked against the schema (:class:`ModelError` if not)."""
        fixed = LinearGaussianPosterior.from_dict(content)
        block = content.get("averaged") if isinstance(content, dict) else None
        if content.get("version") != _AVERAGED_VERSION or not isinstance(block, dict):
            raise ModelError("not a structure-averaged model file (version 2 with an 'averaged' block); "
                             f"{_FIX}")
        with _schema_errors():
            fams = block["families"]
            members = []
            for st in block["structures"]:
                order = [_hashable(v) for v in st["nodes"]]
                chosen = {_hashable(fams[i]["node"]): fams[i] for i in st["families"]}
                dag = nx.DiGraph()
                dag.add_nodes_from(order)
                dag.add_edges_from((_hashable(p), v) for v, f in chosen.items() for p in f["parents"])
                post = LinearGaussianPosterior(**fixed.prior_options())
                post._set_structure(check_dag(dag, name="a DAG of the model file"), order)
                if post.nodes_ != order or set(chosen) != set(order):
                    raise ModelError("a structure's 'nodes' is not a topological order of its families")
                post.posteriors_ = {v: _read_cpd(v, chosen[v], post.parents_[v]) for v in order}
                post.n_rows_ = fixed.n_rows_
                members.append(post)
            arcs = pd.DataFrame(block["arcs"], columns=["source", "target", "strength", "direction"])
            return cls(fixed, members, [float(st["weight"]) for st in block["structures"]], arcs,
                       bootstrap=block.get("bootstrap"))

    @classmethod
    def load(cls, path) -> AveragedLinearGaussianNetwork:
        """Read a version-2 model file; errors as :meth:`LinearGaussianPosterior.load`."""
        post = load_linear_gaussian(path)
        if not isinstance(post, cls):
            raise ModelError(f"{path}: holds the posterior of one DAG (version 1); learn it again without "
                             "--fixed-structure for a structure-averaged model")
        return post


def load_linear_gaussian(path) -> LinearGaussianPosterior | AveragedLinearGaussianNetwork:
    """A linear-Gaussian model file of either version: a :class:`LinearGaussianPosterior` (version 1, one
    DAG) or an :class:`AveragedLinearGaussianNetwork` (version 2); errors as :meth:`LinearGaussianPosterior.load`."""
    path = Path(path)
    fixed = LinearGaussianPosterior.load(path)  # the file's checks, and its fixed DAG
    content = json.loads(path.read_text(encoding="utf-8"))
    if content.get("version") != _AVERAGED_VERSION:
        return fixed
    try:
        return AveragedLinearGaussianNetwork.from_dict(content)
    except ModelError as err:
        raise ModelError(f"{path}: {err}") from err
