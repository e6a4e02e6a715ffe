"""Continuous tables as users have them: a linear-SEM skeleton broken the ways real measurements break it.

The project's other generators (:mod:`bnrl.data.synthetic`, :mod:`bnrl.data.nonlinear`) each break one
assumption at a time. A measured table breaks several at once. :func:`make_realistic` draws a random DAG and
samples it with every knob below switched on by default; each knob names the real-data effect it imitates and
where its default comes from. **The defaults were fixed from the sources cited here before any learner was run
on this generator** (they are not tuned to any learner's result), and the benchmark of
:mod:`bnrl.experiments.realistic` uses them as they stand.

The reference data set is Sachs et al. (2005), "Causal protein-signaling networks derived from multiparameter
single-cell data", *Science* 308:523-529: 11 phosphoproteins measured by flow cytometry in single cells under
9 stimulatory / inhibitory conditions (about 700-900 cells each), whose consensus network has 17 arcs.

==========================  ===========================================================  =====================
knob (default)              what it imitates                                             where the value is from
==========================  ===========================================================  =====================
``edges_per_node`` (1.5)    sparsity of a measured network                               Sachs: 17 arcs / 11 nodes
``n_regimes`` (9)           rows pooled over conditions (batches, interventions): one     Sachs: 9 conditions
                            observational regime, the others each targeting one           (each reagent acts on
                            variable, alternately a mean ``shift`` (an activator) and a   one molecule, a few on
                            ``clamp`` (an inhibitor: the variable held low, cut from its  two)
                            parents). Rows split evenly over regimes. With fewer than
                            ``n_regimes - 1`` variables a variable is targeted twice,
                            once each way.
``shift`` (2.0)             an activator's effect, in standard deviations                Sachs's activated
                                                                                         proteins move their
                                                                                         log-intensity by ~1-3 sd
``tail_df`` (3)             heavy-tailed noise: Student-t with 3 degrees of freedom,     Cont (2001), Quant.
                            scaled to unit variance (the smallest integer df with a      Finance 1:223: tail
                            finite variance)                                             index 2-5 in measured
                                                                                         returns; ``None``: Gaussian
``nonlinear_frac`` (0.5)    monotone, saturating or threshold responses: that share of   Hill / Michaelis-Menten
                            arcs act through ``tanh`` (saturation) or a softplus         kinetics of signalling
                            (threshold), the rest linearly                               (Alon 2006, *An
                                                                                         Introduction to Systems
                                                                                         Biology*, ch. 2)
``measurement_noise`` (0.3) every column observed with independent error of 0.3 of its   reliability 1/(1+0.3^2)
                            standard deviation                                           = 0.92, "excellent" in
                                                                                         Koo & Li (2016), J.
                                                                                         Chiropr. Med. 15:155
``log_frac`` (0.2)          a share of columns recorded on the raw scale of a quantity   Sachs: intensities are
                            linear on the log scale: the column is ``exp(z)`` of the      log-normal and analysed
                            standardised latent ``z`` (log-normal, right-skewed)          after a log
``units`` (2.0)             columns in arbitrary units: each multiplied by               measured tables mix
                            ``10**U(-units, units)``                                     units; Reisach et al.
                                                                                         (2021, NeurIPS) on
                                                                                         scale artefacts
==========================  ===========================================================  =====================

The structural equations, in a topological order, for node ``j`` in regime ``r``:
``z_j = sum_p w_pj g_pj(s_p) + e_j`` with ``s_p`` the standardised latent of parent ``p`` (each latent is
rescaled to unit sample variance before its children see it: raw SEMs' variances grow along the order, the
"varsortability" of Reisach et al. 2021 that real data in arbitrary units do not show), ``|w| ~ U[0.5, 2]``
with a random sign (as RL-BIC), ``g`` the identity or a monotone nonlinearity, ``e_j`` the tail noise. In a
``shift`` regime of ``j``, ``z_j`` gets ``+ shift`` (in units of its observational sd); in a ``clamp`` regime
``z_j = -2 + 0.1 e`` (held two sds low, cut from its parents). The recorded column is then
``units_j * h_j(s_j + measurement_noise * u)`` with ``h_j = exp`` for the log-scale columns and the identity
otherwise. The true DAG is the latent one: measurement error, the log scale and the units change no arc.

Everything is drawn from one ``numpy.random.default_rng(seed)``, in a fixed order (graph, mechanisms,
regimes, data), so the same arguments give the same table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_int, check_number
from bnrl.errors import ConfigError
from bnrl.graphs import random_dag

__all__ = ["DEFAULT_KNOBS", "KNOBS", "RealisticDataset", "make_realistic", "realistic_knobs"]

#: The knobs of :func:`make_realistic` and their defaults (module docstring: the source of each).
DEFAULT_KNOBS: dict[str, float | int | None] = {
    "edges_per_node": 1.5,
    "n_regimes": 9,
    "shift": 2.0,
    "tail_df": 3,
    "nonlinear_frac": 0.5,
    "measurement_noise": 0.3,
    "log_frac": 0.2,
    "units": 2.0,
}
KNOBS: tuple[str, ...] = tuple(DEFAULT_KNOBS)
#: The value of each knob that switches its effect off (a linear-Gaussian, single-regime, exact table).
_OFF: dict[str, float | int | None] = {"n_regimes": 1, "tail_df": None, "nonlinear_frac": 0.0,
                                       "measurement_noise": 0.0, "log_frac": 0.0, "units": 0.0}
_W_RANGE = (0.5, 2.0)
_CLAMP_LEVEL, _CLAMP_NOISE = -2.0, 0.1


@dataclass(frozen=True, eq=False)
class RealisticDataset:
    """A table from :func:`make_realistic` and what produced it.

    ``data``: ``n x d`` float64 frame (columns ``X0..X{d-1}``), what a user would hold; ``dag``: the true
    (latent) DAG; ``regime``: the condition of each row (``"obs"`` or ``"shift:X3"`` / ``"clamp:X7"``, a
    pandas Series aligned with ``data``); ``targets``: regime label -> (node, kind); ``log_columns``: the
    columns recorded on the exponential scale; ``knobs``: every knob's value; ``seed``: the seed."""

    data: pd.DataFrame
    dag: nx.DiGraph
    regime: pd.Series
    targets: dict = field(default_factory=dict)
    log_columns: list = field(default_factory=list)
    knobs: dict = field(default_factory=dict)
    seed: int | None = None

    @property
    def nodes(self) -> list[str]:
        """Variable names, in column order."""
        return list(self.data.columns)

    def with_regime_column(self, name: str = "regime") -> pd.DataFrame:
        """The table with the regime of each row as one more (text) column, as a user's file would hold it."""
        if name in self.data.columns:
            raise ConfigError(f"the table already has a column {name!r}; choose another name")
        return self.data.assign(**{name: self.regime.to_numpy()})


def realistic_knobs(preset: str = "all", **overrides) -> dict:
    """The knob values of a named setting: ``"all"`` (every default of :data:`DEFAULT_KNOBS`), ``"none"``
    (each effect off: one regime, Gaussian, linear, exact, natural scale) or ``"no_<knob>"`` (the defaults with
    that one knob off, e.g. ``"no_regimes"``, ``"no_tails"``); ``overrides`` then replace single values."""
    names = {"regimes": "n_regimes", "tails": "tail_df", "nonlinear": "nonlinear_frac",
             "measurement": "measurement_noise", "log": "log_frac", "units": "units"}
    if preset == "all":
        knobs = dict(DEFAULT_KNOBS)
    elif preset == "none":
        knobs = {**DEFAULT_KNOBS, **_OFF}
    elif preset.startswith("no_") and preset[3:] in names:
        key = names[preset[3:]]
        knobs = {**DEFAULT_KNOBS, key: _OFF[key]}
    else:
        raise ConfigError(f"unknown knob setting {preset!r}; use 'all', 'none' or one of "
                          f"{', '.join('no_' + k for k in names)}")
    bad = sorted(set(overrides) - set(KNOBS))
    if bad:
        raise ConfigError(f"unknown knob(s) {bad}; the knobs are {', '.join(KNOBS)}")
    return {**knobs, **overrides}


def _check_knobs(d: int, knobs: dict) -> dict:
    k = check_number("edges_per_node", knobs["edges_per_node"], above=0, hint="e.g. 1.5 (Sachs et al. 2005)")
    if 2.0 * k / (d - 1) > 1.0:
        raise ConfigError(f"edges_per_node={k} asks for more edges than the {d * (d - 1) // 2} pairs of {d} nodes; "
                          f"use edges_per_node <= {(d - 1) / 2:g}")
    out = {"edges_per_node": float(k)}
    out["n_regimes"] = check_int("n_regimes", knobs["n_regimes"], minimum=1, maximum=2 * d + 1,
                                 hint=f"1 is a single observational regime; at most 2d + 1 = {2 * d + 1}")
    out["shift"] = check_number("shift", knobs["shift"], hint="a mean shift in standard deviations, e.g. 2")
    df = knobs["tail_df"]
    out["tail_df"] = None if df is None else check_number("tail_df", df, above=2,
                                                          hint="Student-t degrees of freedom > 2 (finite variance), "
                                                               "or None for Gaussian noise")
    out["nonlinear_frac"] = check_number("nonlinear_frac", knobs["nonlinear_frac"], minimum=0, maximum=1)
    out["measurement_noise"] = check_number("measurement_noise", knobs["measurement_noise"], minimum=0,
                                            hint="error sd as a share of the column's sd, e.g. 0.3")
    out["log_frac"] = check_number("log_frac", knobs["log_frac"], minimum=0, maximum=1)
    out["units"] = check_number("units", knobs["units"], minimum=0, maximum=6,
                                hint="orders of magnitude either way, e.g. 2")
    return out


def _noise(rng: np.random.Generator, size, df) -> np.ndarray:
    if df is None:
        return rng.standard_normal(size)
    return rng.standard_t(df, size=size) / np.sqrt(df / (df - 2.0))


def _monotone(kind: int, s: np.ndarray) -> np.ndarray:
    """0: identity; 1: saturation ``tanh``; 2: threshold (softplus ``log(1 + e^(2s)) / 2``, centred)."""
    if kind == 0:
        return s
    if kind == 1:
        return np.tanh(s)
    return np.logaddexp(0.0, 2.0 * s) / 2.0 - 0.5


def _standardise(z: np.ndarray) -> np.ndarray:
    sd = z.std()
    return (z - z.mean()) / (sd if sd > 0 else 1.0)


def make_realistic(d: int = 10, n: int = 2000, seed: int | None = 0, preset: str = "all",
                   **knobs) -> RealisticDataset:
    """A random DAG on ``d`` nodes and ``n`` rows of the misspecified SEM of the module docstring.

    ``preset`` picks a knob setting (:func:`realistic_knobs`: ``"all"``, ``"none"``, ``"no_<knob>"``) and
    ``knobs`` override single values (:data:`KNOBS`). One ``numpy.random.default_rng(seed)`` draws
    everything, so the same arguments give the same dataset.

    >>> ds = make_realistic(d=6, n=300, seed=1)
    >>> ds.data.shape, len(ds.regime.unique()), nx.is_directed_acyclic_graph(ds.dag)
    ((300, 6), 9, True)
    """
    d = check_int("d", d, minimum=2, hint="a structure needs at least 2 variables")
    n = check_int("n", n, minimum=1, hint="the number of rows")
    if isinstance(seed, np.random.Generator):
        raise ConfigError("make_realistic takes an integer seed (or None) so the dataset records it")
    seed = check_int("seed", seed, minimum=0, optional=True)
    k = _check_knobs(d, realistic_knobs(preset, **knobs))
    if n < 2 * k["n_regimes"]:
        raise ConfigError(f"n={n} rows cannot fill {k['n_regimes']} regimes; use n >= {2 * k['n_regimes']} "
                          "or fewer regimes")
    rng = np.random.default_rng(seed)
    names = [f"X{i}" for i in range(d)]
    drawn = random_dag(d, 2.0 * k["edges_per_node"] / (d - 1), seed=rng, nodes=names)
    dag = nx.DiGraph()
    dag.add_nodes_from(names)
    dag.add_edges_from(sorted(drawn.edges))
    # mechanisms: a weight and a response shape per arc
    weights, shapes = {}, {}
    for u, v in sorted(dag.edges):
        weights[(u, v)] = rng.choice([-1.0, 1.0]) * rng.uniform(*_W_RANGE)
        shapes[(u, v)] = int(rng.integers(1, 3)) if rng.random() < k["nonlinear_frac"] else 0
    # regimes: the first observational, then one target each, shift and clamp alternating
    n_int = k["n_regimes"] - 1
    perm = rng.permutation(d)
    target_nodes = [names[perm[r % d]] for r in range(n_int)]  # past d targets, a node is hit a second time
    labels = ["obs"]
    targets = {}
    for r, node in enumerate(target_nodes):
        kind = "shift" if (r + r // d) % 2 == 0 else "clamp"  # the second visit swaps the kind
        label = f"{kind}:{node}"
        labels.append(label)
        targets[label] = (node, kind)
    row_regime = np.repeat(np.arange(k["n_regimes"]), int(np.ceil(n / k["n_regimes"])))[:n]
    n_log = int(round(k["log_frac"] * d))
    log_columns = sorted((names[i] for i in rng.permutation(d)[:n_log]), key=names.index)
    scales = 10.0 ** rng.uniform(-k["units"], k["units"], size=d)
    # data
    latent: dict[str, np.ndarray] = {}
    std: dict[str, np.ndarray] = {}
    obs_rows = row_regime == 0
    for v in nx.lexicographical_topological_sort(dag, key=names.index):
        z = _noise(rng, n, k["tail_df"])
        for u in sorted(dag.predecessors(v), key=names.index):
            z = z + weights[(u, v)] * _monotone(shapes[(u, v)], std[u])
        ref = z[obs_rows] if obs_rows.sum() > 1 else z
        sd = ref.std() if ref.std() > 0 else 1.0
        for r, label in enumerate(labels[1:], start=1):
            node, kind = targets[label]
            if node != v:
                continue
            rows = row_regime == r
            if kind == "shift":
                z[rows] = z[rows] + k["shift"] * sd
            else:
                z[rows] = ref.mean() + sd * (_CLAMP_LEVEL + _CLAMP_NOISE * rng.standard_normal(rows.sum()))
        latent[v] = z
        std[v] = _standardise(z)
    columns = {}
    for j, v in enumerate(names):
        s = std[v] + k["measurement_noise"] * rng.standard_normal(n)
        if v in log_columns:
            s = np.exp(s)
        columns[v] = scales[j] * s
    data = pd.DataFrame(columns, columns=pd.Index(names))
    regime = pd.Series(np.asarray(labels, dtype=object)[row_regime], name="regime")
    return RealisticDataset(data=data, dag=dag, regime=regime, targets=targets, log_columns=log_columns,
                            knobs=k, seed=seed)
