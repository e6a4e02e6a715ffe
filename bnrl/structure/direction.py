"""Pairwise causal-direction judges and their ensemble (Sec. 3.2, Fig. 7: the "parallel integrated causal
direction judgment framework" that scores every arc of a learned DAG).

Every judge is a function ``judge(x, y) -> float`` on two equally long 1-D samples, **signed and comparable**:
``> 0`` favours ``x -> y``, ``< 0`` favours ``y -> x`` and the magnitude is the confidence. Inputs are
standardised (mean 0, sd 1) inside each judge, so a judge's value does not depend on the units of ``x`` and
``y``; a constant input raises :class:`~bnrl.errors.ConstantColumnError`.

Judges (:data:`JUDGES`)
-----------------------
``likelihood_ratio``
    Pairwise LiNGAM likelihood ratio (Hyvarinen & Smith 2013), non-Gaussianity based; built for linear
    non-Gaussian pairs.
``anm_hsic``
    Additive noise model (Hoyer et al. 2009): Gaussian-process regression both ways, HSIC of the residual
    against the input (Gretton et al. 2005); built for nonlinear additive noise.
``igci``
    Information-geometric causal inference with the entropy estimator (Daniusis et al. 2010, Janzing et al.
    2012): the paper's "transfer of information entropy"; built for (near-)deterministic relations.
``reci``
    Regression-error based causal inference (Bloebaum et al. 2018): the cause predicts the effect with the
    smaller error after min-max scaling; built for low-noise monotone relations.

Ensemble (the combination rule)
-------------------------------
A DAG's arcs are judged as a population: each judge's raw scores over the arcs of one graph are divided by
that judge's **robust scale** (the median of their absolute values over those arcs; 1 if that median is 0),
which puts the judges on one footing (a typical arc scores about +-1 under every judge), and the normalised
scores are averaged with fixed weights (equal by default) -- a normalised, confidence-weighted vote. No weight
or scale is fitted on known directions: the scales use the absolute values only, never which way an arc
truly points. A positive ensemble score says the arc's direction is supported, a negative one that it is
judged inverse, and a small ``|score|`` that the judges see little directed dependence (a weak arc). A single
pair (:func:`ensemble_judge`) has no population; it is normalised by the fixed :data:`REFERENCE_SCALES`
instead (median absolute raw scores on the label-free :func:`simulate_pairs` mix, see there).

Arcs inside a graph: see :func:`residualise` / :func:`arc_pair` ("with the other parents of the child
regressed out").
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from numbers import Integral

import networkx as nx
import numpy as np
import pandas as pd
from scipy.special import digamma

from bnrl.errors import ConfigError, ConstantColumnError, DataError, NodeMismatchError

__all__ = [
    "BACKENDS",
    "DEFAULT_JUDGES",
    "JUDGES",
    "LINEAR_JUDGES",
    "PAIR_KINDS",
    "REFERENCE_SCALES",
    "DirectionEnsemble",
    "anm_hsic",
    "arc_pair",
    "combine_scores",
    "ensemble_judge",
    "evaluate_judges",
    "igci",
    "likelihood_ratio",
    "reci",
    "residualise",
    "simulate_pairs",
]

Judge = Callable[[np.ndarray, np.ndarray], float]

#: Executors :class:`DirectionEnsemble` can run its judges on (``n_jobs=1`` always runs serially).
BACKENDS: tuple[str, ...] = ("process", "thread")
#: Kinds of simulated cause-effect pairs (:func:`simulate_pairs`).
PAIR_KINDS: tuple[str, ...] = ("linear_nongaussian", "nonlinear_anm", "multiplicative")

_MIN_SAMPLES = 10


# ----------------------------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------------------------
def _vector(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype="float64")
    if a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    if a.ndim != 1:
        raise DataError(f"{name} must be a 1-D sample, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise DataError(f"{name} holds NaN or +-inf; clean the sample first")
    return a


def _standardise(v: np.ndarray, name: str) -> np.ndarray:
    sd = float(v.std())
    if not sd > 1e-12 * max(1.0, float(np.abs(v).max(initial=0.0))):
        raise ConstantColumnError(
            f"{name} is constant (a single value), so it carries no information about causal direction; "
            "remove that variable"
        )
    return (v - v.mean()) / sd


def _pair(x, y) -> tuple[np.ndarray, np.ndarray]:
    xv, yv = _vector(x, "x"), _vector(y, "y")
    if len(xv) != len(yv):
        raise DataError(f"x and y must have the same length, got {len(xv)} and {len(yv)}")
    if len(xv) < _MIN_SAMPLES:
        raise DataError(f"a direction judge needs at least {_MIN_SAMPLES} samples, got {len(xv)}")
    return _standardise(xv, "x"), _standardise(yv, "y")


def _subsample(n: int, size: int, seed: int) -> np.ndarray:
    if n <= size:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=size, replace=False))


# ----------------------------------------------------------------------------------------------------------
# judge 1: pairwise LiNGAM likelihood ratio
# ----------------------------------------------------------------------------------------------------------
def _maxent_entropy(u: np.ndarray) -> float:
    """Differential entropy of a standardised sample by Hyvarinen's (1998) maximum-entropy approximation.

    The constants are those of Hyvarinen & Smith (2013, eq. 19) and of ``lingam.DirectLiNGAM``'s ``pwling``
    measure (which keeps its copy private, hence this one).
    """
    k1, k2, gamma = 79.047, 7.4129, 0.37457
    return (
        (1 + math.log(2 * math.pi)) / 2
        - k1 * (float(np.mean(np.log(np.cosh(u)))) - gamma) ** 2
        - k2 * float(np.mean(u * np.exp(-(u**2) / 2))) ** 2
    )


def likelihood_ratio(x, y, method: str = "entropy") -> float:
    """Pairwise LiNGAM log-likelihood ratio ``(1/n) [log L(x -> y) - log L(y -> x)]``.

    Source: A. Hyvarinen and S. M. Smith, "Pairwise likelihood ratios for estimation of non-Gaussian
    structural equation models", JMLR 14 (2013). For standardised ``x, y`` with correlation ``rho`` the
    linear model ``x -> y`` has residual ``r_y = y - rho x`` (and ``y -> x`` has ``r_x = x - rho y``), both of
    variance ``1 - rho^2``, so the ratio is a difference of entropies:

    * ``method="entropy"`` (default, eq. 19-20 with Hyvarinen's maximum-entropy approximation of the
      entropy ``H``): ``R = H(y) + H(r_x / sd) - H(x) - H(r_y / sd)``; valid for sub- and super-Gaussian
      noise alike. This equals ``lingam.DirectLiNGAM``'s private ``_diff_mutual_info``.
    * ``method="tanh"`` (eq. 24, for super-Gaussian / sparse variables): ``R = rho E[x tanh(y) - tanh(x) y]``.
    * ``method="skew"`` (eq. 26, for skewed variables, sign-corrected by the skewness):
      ``R = rho E[x^2 y - x y^2]``. Fails on symmetric noise (e.g. the bnrl benchmark's).

    ``> 0`` favours ``x -> y``. Linear-Gaussian pairs give ``R ~ 0`` (not identifiable).
    """
    x, y = _pair(x, y)
    rho = float(np.mean(x * y))
    if method == "entropy":
        rx, ry = x - rho * y, y - rho * x
        sx, sy = float(rx.std()), float(ry.std())
        if not (sx > 1e-12 and sy > 1e-12):  # deterministic linear relation: no direction information
            return 0.0
        return _maxent_entropy(y) + _maxent_entropy(rx / sx) - _maxent_entropy(x) - _maxent_entropy(ry / sy)
    if method == "tanh":
        return rho * float(np.mean(x * np.tanh(y) - np.tanh(x) * y))
    if method == "skew":
        sx = np.sign(np.mean(x**3)) or 1.0
        sy = np.sign(np.mean(y**3)) or 1.0
        xs, ys = x * sx, y * sy
        return float(np.mean(xs * ys)) * float(np.mean(xs**2 * ys - xs * ys**2))
    raise ConfigError(f"method must be 'entropy', 'tanh' or 'skew', got {method!r}")


# ----------------------------------------------------------------------------------------------------------
# judge 2: additive noise model + HSIC
# ----------------------------------------------------------------------------------------------------------
def _gp_residual(cause: np.ndarray, effect: np.ndarray, fit_idx: np.ndarray) -> np.ndarray:
    """Residual of a GP regression of ``effect`` on ``cause`` (hyperparameters by marginal likelihood)."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, WhiteKernel
    from sklearn.gaussian_process.kernels import ConstantKernel as C

    kernel = C(1.0, (1e-2, 1e3)) * RBF(1.0, (5e-2, 1e2)) + WhiteKernel(0.1, (1e-5, 1e1))
    gp = GaussianProcessRegressor(kernel=kernel, normalize_y=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(cause[fit_idx, None], effect[fit_idx])
    return effect - gp.predict(cause[:, None])


def _hsic(a: np.ndarray, b: np.ndarray) -> float:
    """Biased HSIC statistic with Gaussian kernels of median-heuristic width (via ``lingam.hsic``)."""
    from lingam.hsic import get_gram_matrix, get_kernel_width, hsic_teststat

    a2, b2 = a.reshape(-1, 1), b.reshape(-1, 1)
    _, ka = get_gram_matrix(a2, get_kernel_width(a2))
    _, kb = get_gram_matrix(b2, get_kernel_width(b2))
    n = len(a)
    return float(hsic_teststat(ka, kb, n)) / n  # HSIC_b = tr(K H L H) / n^2


def _spline_residual(cause: np.ndarray, effect: np.ndarray, n_knots: int = 6) -> np.ndarray:
    """Residual of a cubic least-squares regression spline of ``effect`` on ``cause`` (scipy), with
    ``n_knots`` interior knots at quantiles of ``cause``."""
    from scipy.interpolate import make_lsq_spline

    order = np.argsort(cause, kind="stable")
    cs, es = cause[order], effect[order]
    inner = np.unique(np.quantile(cs, np.linspace(0, 1, n_knots + 2)[1:-1]))
    inner = inner[(inner > cs[0]) & (inner < cs[-1])]
    knots = np.r_[[cs[0]] * 4, inner, [cs[-1]] * 4]
    try:
        spline = make_lsq_spline(cs, es, knots, k=3)
    except (ValueError, np.linalg.LinAlgError):  # too few distinct values for the knots: a cubic polynomial
        fit = np.polynomial.Polynomial.fit(cause, effect, 3)
        return effect - fit(cause)
    return effect - spline(cause)


def anm_hsic(x, y, max_samples: int = 500, regressor: str = "spline", seed: int = 0) -> float:
    """Additive-noise-model direction score ``log HSIC(r_x, y) - log HSIC(r_y, x)``.

    Source: P. O. Hoyer, D. Janzing, J. M. Mooij, J. Peters and B. Schoelkopf, "Nonlinear causal discovery
    with additive noise models", NIPS 2008 (the recipe of causal-learn's ``ANM``); HSIC from A. Gretton et
    al., "Measuring statistical dependence with Hilbert-Schmidt norms", ALT 2005. On a fixed subsample of at
    most ``max_samples`` points (seeded by ``seed``, so the score is deterministic) ``y`` is regressed on
    ``x`` and ``x`` on ``y`` nonparametrically, and the dependence of each residual on its regressor is
    measured by the biased HSIC statistic with Gaussian kernels of median width (``lingam.hsic``
    utilities). In the true direction the residual is independent of the input, so its HSIC is smaller:
    ``> 0`` (the backward residual more dependent) favours ``x -> y``. Linear-Gaussian pairs give ``~ 0``.

    ``regressor="spline"`` (default): a cubic least-squares regression spline with 6 interior knots at
    quantiles (scipy ``make_lsq_spline``; ~30 ms a pair). ``"gp"``: Gaussian-process regression as in Hoyer
    et al. and causal-learn (sklearn, RBF + white noise, marginal-likelihood hyperparameters fitted on 200 of
    the points; ~10x slower, same accuracy on :func:`simulate_pairs` in our runs).
    """
    x, y = _pair(x, y)
    if regressor not in ("spline", "gp"):
        raise ConfigError(f"regressor must be 'spline' or 'gp', got {regressor!r}")
    idx = _subsample(len(x), int(max_samples), seed)
    xs, ys = x[idx], y[idx]
    if regressor == "spline":
        ry, rx = _spline_residual(xs, ys), _spline_residual(ys, xs)
    else:
        fit_idx = _subsample(len(idx), 200, seed + 1)
        ry, rx = _gp_residual(xs, ys, fit_idx), _gp_residual(ys, xs, fit_idx)
    tiny = 1e-12
    if ry.std() < 1e-9 * ys.std() or rx.std() < 1e-9 * xs.std():  # a deterministic fit: compare fits only
        return float(np.log(rx.var() + tiny) - np.log(ry.var() + tiny))
    return float(math.log(_hsic(rx, ys) + tiny) - math.log(_hsic(ry, xs) + tiny))


# ----------------------------------------------------------------------------------------------------------
# judge 3: IGCI
# ----------------------------------------------------------------------------------------------------------
def _spacing_entropy(u: np.ndarray) -> float:
    """Differential entropy by the 1-spacing estimator (Kraskov et al. 2004 / Daniusis et al. 2010)."""
    s = np.sort(u)
    d = np.diff(s)
    d = d[d > 0]
    if len(d) == 0:
        return 0.0
    n = len(u)
    return float(digamma(n) - digamma(1) + np.mean(np.log(d)))


def igci(x, y, estimator: str = "entropy", reference: str = "uniform") -> float:
    """Information-geometric causal inference score ``C_{y -> x} - C_{x -> y}``.

    Source: P. Daniusis, D. Janzing, J. Mooij, J. Zscheischler, B. Steudel, K. Zhang and B. Schoelkopf,
    "Inferring deterministic causal relations", UAI 2010; D. Janzing, J. Mooij, K. Zhang, J. Lemeire,
    J. Zscheischler, P. Daniusis, B. Steudel and B. Schoelkopf, "Information-geometric approach to inferring
    causal directions", Artificial Intelligence 182-183 (2012). If ``y = f(x)`` with ``f`` chosen
    independently of ``p(x)``, ``C_{x->y} = E log|f'(x)| <= 0 <= C_{y->x}``.

    * ``estimator="entropy"`` (default; eq. 13 of Janzing et al.): ``C_{x->y} = H(y) - H(x)`` with the
      spacing entropy estimator, so the score is ``2 [H(x) - H(y)]``: the cause carries more entropy
      relative to the reference measure and "transfers" less of it than it has.
    * ``estimator="slope"``: ``C_{x->y} = mean log |dy / dx|`` over the x-sorted sample (eq. 12).
    * ``reference="uniform"`` (default) min-max scales both variables to ``[0, 1]`` (the uniform reference
      measure); ``"gaussian"`` standardises them (the Gaussian reference measure).

    ``> 0`` favours ``x -> y``. Known weak on additive noise that is large relative to the signal and on
    linear relations (with the Gaussian reference it only compares non-Gaussianity).
    """
    x, y = _pair(x, y)
    if reference == "uniform":
        x = (x - x.min()) / (x.max() - x.min())
        y = (y - y.min()) / (y.max() - y.min())
    elif reference != "gaussian":
        raise ConfigError(f"reference must be 'uniform' or 'gaussian', got {reference!r}")
    if estimator == "entropy":
        c_xy = _spacing_entropy(y) - _spacing_entropy(x)
        return float(-2.0 * c_xy)
    if estimator == "slope":

        def slope(a: np.ndarray, b: np.ndarray) -> float:
            order = np.argsort(a, kind="stable")
            da, db = np.diff(a[order]), np.diff(b[order])
            ok = (da != 0) & (db != 0)
            return float(np.mean(np.log(np.abs(db[ok] / da[ok])))) if ok.any() else 0.0

        return float(slope(y, x) - slope(x, y))
    raise ConfigError(f"estimator must be 'entropy' or 'slope', got {estimator!r}")


# ----------------------------------------------------------------------------------------------------------
# judge 4: RECI
# ----------------------------------------------------------------------------------------------------------
def reci(x, y, degree: int = 3) -> float:
    """Regression-error based causal inference score ``log MSE(x | y) - log MSE(y | x)``.

    Source: P. Bloebaum, D. Janzing, T. Washio, S. Shimizu and B. Schoelkopf, "Cause-effect inference by
    comparing regression errors", AISTATS 2018. Both variables are min-max scaled to ``[0, 1]``, ``y`` is
    regressed on ``x`` and ``x`` on ``y`` by least-squares polynomials of degree ``degree`` (the paper's
    simplest function class; numpy), and the cause is the variable whose regression of the other has the
    smaller mean squared error. ``> 0`` favours ``x -> y``.
    """
    x, y = _pair(x, y)
    if isinstance(degree, bool) or not isinstance(degree, Integral) or degree < 1:
        raise ConfigError(f"degree must be an integer >= 1, got {degree!r}")
    x = (x - x.min()) / (x.max() - x.min())
    y = (y - y.min()) / (y.max() - y.min())

    def mse(a: np.ndarray, b: np.ndarray) -> float:
        fit = np.polynomial.Polynomial.fit(a, b, int(degree))
        return float(np.mean((b - fit(a)) ** 2))

    tiny = 1e-15
    return float(math.log(mse(y, x) + tiny) - math.log(mse(x, y) + tiny))


# ----------------------------------------------------------------------------------------------------------
# registry and ensemble
# ----------------------------------------------------------------------------------------------------------
#: Name -> judge. Every judge is a module-level function, so it pickles for the process pool.
JUDGES: dict[str, Judge] = {
    "likelihood_ratio": likelihood_ratio,
    "anm_hsic": anm_hsic,
    "igci": igci,
    "reci": reci,
}
#: The judges an ensemble uses unless told otherwise (all of :data:`JUDGES`).
DEFAULT_JUDGES: tuple[str, ...] = tuple(JUDGES)

#: Fixed scales for :func:`ensemble_judge` on a single pair: the median absolute raw score of each judge over
#: 150 pairs of :func:`simulate_pairs` (50 of each kind, ``n = 1000``, seed 0 for each; direction labels
#: unused), rounded to two figures.
REFERENCE_SCALES: dict[str, float] = {
    "likelihood_ratio": 0.077,
    "anm_hsic": 2.2,
    "igci": 0.98,
    "reci": 1.2,
}
#: The judges whose assumptions a linear SEM with non-Gaussian noise meets (a choice by model class, made
#: before seeing any answers): IGCI and RECI are not built for linear relations and are below chance there.
LINEAR_JUDGES: tuple[str, ...] = ("likelihood_ratio", "anm_hsic")


def _resolve_judges(judges) -> list[tuple[str, Judge]]:
    if judges is None:
        judges = DEFAULT_JUDGES
    if isinstance(judges, str) or callable(judges):
        judges = [judges]
    out: list[tuple[str, Judge]] = []
    for j in judges:
        if isinstance(j, str):
            if j not in JUDGES:
                raise ConfigError(f"unknown judge {j!r}; choose from {sorted(JUDGES)} or pass a callable")
            out.append((j, JUDGES[j]))
        elif callable(j):
            out.append((getattr(j, "__name__", repr(j)), j))
        else:
            raise ConfigError(f"a judge must be a name in {sorted(JUDGES)} or a callable, got {j!r}")
    if not out:
        raise ConfigError("at least one judge is needed")
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"judge names repeat: {names}")
    return out


def _resolve_weights(weights, names: Sequence[str]) -> np.ndarray:
    if weights is None:
        return np.full(len(names), 1.0 / len(names))
    if isinstance(weights, dict):
        unknown = [k for k in weights if k not in names]
        if unknown:
            raise ConfigError(f"weights name judges {unknown} that are not in the ensemble {list(names)}")
        w = np.array([float(weights.get(n, 0.0)) for n in names])
    else:
        w = np.asarray(weights, dtype="float64").reshape(-1)
        if len(w) != len(names):
            raise ConfigError(f"need one weight per judge ({len(names)}), got {len(w)}")
    if not np.isfinite(w).all() or (w < 0).any() or not w.sum() > 0:
        raise ConfigError(f"weights must be finite, >= 0 and not all 0, got {w.tolist()}")
    return w / w.sum()


def combine_scores(raw: pd.DataFrame, weights=None) -> pd.Series:
    """The ensemble rule on a population of pairs: ``sum_k w_k s_k / median(|s_k|)`` row by row.

    ``raw`` holds one column per judge (raw scores, one row per arc or pair); each column is divided by its
    robust scale (median absolute value over the rows; 1 when that is 0) and the scaled columns are averaged
    with ``weights`` (equal by default; normalised to sum to 1). Uses no direction labels.
    """
    names = list(raw.columns)
    w = _resolve_weights(weights, names)
    values = raw.to_numpy(dtype="float64")
    scale = np.median(np.abs(values), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return pd.Series((values / scale) @ w, index=raw.index, name="score")


def ensemble_judge(x, y, judges=None, weights=None, scales: dict[str, float] | None = None) -> float:
    """One pair's ensemble score ``sum_k w_k s_k(x, y) / scale_k`` (``> 0`` favours ``x -> y``).

    A single pair has no population to take a robust scale from, so each judge is divided by the fixed
    ``scales`` (default :data:`REFERENCE_SCALES`; a callable judge not listed there gets scale 1). Over the
    arcs of a graph use :class:`DirectionEnsemble`, which takes the scales from the arcs themselves.
    """
    resolved = _resolve_judges(judges)
    names = [n for n, _ in resolved]
    w = _resolve_weights(weights, names)
    ref = REFERENCE_SCALES if scales is None else scales
    raw = np.array([f(x, y) for _, f in resolved])
    scale = np.array([float(ref.get(n, 1.0)) for n in names])
    return float((raw / scale) @ w)


# ----------------------------------------------------------------------------------------------------------
# arcs inside a graph: residualisation
# ----------------------------------------------------------------------------------------------------------
def residualise(child, parents_data) -> np.ndarray:
    """Residual of the least-squares regression (with intercept) of ``child`` on the columns of
    ``parents_data`` (an ``n x p`` array, ``p`` may be 0: then ``child`` is only centred)."""
    c = _vector(child, "child")
    z = np.asarray(parents_data, dtype="float64")
    if z.ndim == 1:
        z = z[:, None]
    if z.shape[0] != len(c):
        raise DataError(f"child has {len(c)} samples but parents_data has {z.shape[0]} rows")
    design = np.column_stack([np.ones(len(c)), z])
    beta, *_ = np.linalg.lstsq(design, c, rcond=None)
    return c - design @ beta


def arc_pair(graph: nx.DiGraph, data: pd.DataFrame, parent: Hashable, child: Hashable):
    """The pair ``(x, y)`` a judge sees for the arc ``parent -> child`` of ``graph``.

    "With the other parents of the child regressed out": let ``Z`` be the parents of ``child`` in ``graph``
    other than ``parent``. Both ``x = data[parent]`` and ``y = data[child]`` are replaced by their residuals
    from a linear least-squares regression (with intercept) on ``Z`` (:func:`residualise`). In a linear SEM
    ``y = b x + c Z + e`` this leaves ``y_res = b x_res + e`` with ``e`` independent of ``x_res``, i.e. a
    clean bivariate pair in the arc's direction. Without other parents the pair is the raw columns. Raises
    :class:`~bnrl.errors.ConstantColumnError` naming the column if either member is constant, or becomes
    constant once ``Z`` is regressed out (an exact linear function of the other parents).
    """
    others = [p for p in graph.predecessors(child) if p != parent]
    out = []
    z = data[others].to_numpy(dtype="float64") if others else np.empty((len(data), 0))
    for name in (parent, child):
        col = data[name].to_numpy(dtype="float64")
        if not col.std() > 0:
            raise ConstantColumnError(
                f"column {name!r} is constant, so the arc {parent!r} -> {child!r} cannot be judged; remove it"
            )
        r = residualise(col, z) if others else col - col.mean()
        if not r.std() > 1e-9 * col.std():
            raise ConstantColumnError(
                f"column {name!r} is constant once the other parents {others} of {child!r} are regressed out "
                f"(an exact linear function of them), so the arc {parent!r} -> {child!r} cannot be judged"
            )
        out.append(r)
    return out[0], out[1]


# ----------------------------------------------------------------------------------------------------------
# running judges in parallel
# ----------------------------------------------------------------------------------------------------------
def _limit_threads() -> None:
    """Worker initializer: one BLAS thread per worker, so ``n_jobs`` workers use ``n_jobs`` cores."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl ships with scikit-learn
        pass


def _call(task):
    fn, x, y = task
    return float(fn(x, y))


def _run_tasks(tasks: list, n_jobs: int, backend: str) -> list[float]:
    import multiprocessing

    if backend == "process" and n_jobs > 1 and multiprocessing.current_process().daemon:
        # a pool worker (e.g. a benchmark cell) may not start processes of its own: judge serially instead
        warnings.warn("DirectionEnsemble: running the judges serially, since this is a daemonic process "
                      "(a multiprocessing pool worker), which cannot start a process pool", stacklevel=3)
        n_jobs = 1
    if n_jobs == 1 or len(tasks) <= 1:
        try:
            from threadpoolctl import threadpool_limits

            with threadpool_limits(1):  # the same single-threaded arithmetic as a worker: identical results
                return [_call(t) for t in tasks]
        except ImportError:  # pragma: no cover
            return [_call(t) for t in tasks]
    executor: Executor
    if backend == "process":
        executor = ProcessPoolExecutor(max_workers=n_jobs, initializer=_limit_threads)
    else:
        executor = ThreadPoolExecutor(max_workers=n_jobs)
    with executor:
        return list(executor.map(_call, tasks, chunksize=1))


def _check_jobs(n_jobs, backend) -> int:
    if n_jobs == -1:
        n_jobs = os.cpu_count() or 1
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, Integral) or n_jobs < 1:
        raise ConfigError(f"n_jobs must be an integer >= 1 (or -1 for all cores), got {n_jobs!r}")
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return int(n_jobs)


class DirectionEnsemble:
    """Judge every arc of a DAG with several pairwise judges, in parallel, and combine them (module docstring).

    Parameters
    ----------
    judges
        Names in :data:`JUDGES` and/or callables ``f(x, y) -> float`` (module-level functions for the process
        backend, which pickles them). Default: all of :data:`JUDGES`.
    weights
        One non-negative weight per judge (sequence in judge order or a dict by name); default equal. Fixed by
        the user, never fitted.
    n_jobs
        Workers; ``1`` runs serially in this process (``-1``: all cores).
    backend
        ``"process"`` (:class:`concurrent.futures.ProcessPoolExecutor`, one BLAS thread per worker) or
        ``"thread"``. Each (arc, judge) pair is one task.
    """

    def __init__(self, judges=None, weights=None, n_jobs: int = 2, backend: str = "process"):
        self._judges = _resolve_judges(judges)
        self.judge_names = [n for n, _ in self._judges]
        self.weights = _resolve_weights(weights, self.judge_names)
        self.n_jobs = _check_jobs(n_jobs, backend)
        self.backend = backend

    def __repr__(self) -> str:
        return (
            f"DirectionEnsemble(judges={self.judge_names}, weights={self.weights.round(3).tolist()}, "
            f"n_jobs={self.n_jobs}, backend={self.backend!r})"
        )

    def judge_pairs(self, pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> pd.DataFrame:
        """Raw judge scores (one column per judge) and the combined ``score`` over a population of pairs."""
        tasks = [(fn, x, y) for x, y in pairs for _, fn in self._judges]
        values = np.array(_run_tasks(tasks, self.n_jobs, self.backend), dtype="float64")
        raw = pd.DataFrame(values.reshape(len(pairs), len(self._judges)), columns=self.judge_names)
        out = raw.copy()
        out["score"] = combine_scores(raw, self.weights) if len(raw) else pd.Series(dtype="float64")
        return out

    def score_arcs(self, graph, data: pd.DataFrame) -> pd.DataFrame:
        """Score every arc of ``graph`` on ``data`` -> DataFrame ``parent, child, <judge>..., score``.

        Each arc's pair is built by :func:`arc_pair` (the child's other parents regressed out); judge columns
        hold raw scores, ``score`` the ensemble (``> 0``: the arc's direction is supported, ``< 0``: judged
        inverse, ``|score|`` small: weak). Rows follow ``graph.edges`` order. ``graph`` must be a DAG over
        ``data``'s columns.
        """
        g, frame = check_graph_data(graph, data)
        arcs = list(g.edges)
        pairs = [arc_pair(g, frame, u, v) for u, v in arcs]
        judged = self.judge_pairs(pairs)
        head = pd.DataFrame({"parent": [u for u, _ in arcs], "child": [v for _, v in arcs]})
        out = pd.concat([head, judged], axis=1)
        return out


def check_graph_data(graph, data) -> tuple[nx.DiGraph, pd.DataFrame]:
    """Validate ``data`` (bnrl rules: numeric, finite, no constant column) and ``graph`` (a DAG over exactly
    its columns). Returns ``(DiGraph, float frame)``. Raises DataError / ConstantColumnError, GraphError /
    CyclicGraphError or NodeMismatchError (naming the missing and extra nodes)."""
    from bnrl.data.loading import validate_frame
    from bnrl.graphs import check_dag, to_digraph

    if isinstance(data, np.ndarray):
        if data.ndim != 2:
            raise DataError(f"data must be a 2-D (samples x variables) array, got shape {data.shape}")
        data = pd.DataFrame(data, columns=pd.Index([f"X{i}" for i in range(data.shape[1])]))
    if not isinstance(data, pd.DataFrame):
        raise DataError(f"data must be a pandas DataFrame or a 2-D numpy array, got {type(data).__name__}")
    g = to_digraph(graph, nodes=None) if not isinstance(graph, nx.DiGraph) else graph
    nodes, columns = list(g.nodes), list(data.columns)
    missing = [c for c in columns if c not in set(nodes)]
    extra = [n for n in nodes if n not in set(columns)]
    if missing or extra:
        raise NodeMismatchError(
            f"the graph's nodes do not match the data's columns: missing from the graph {missing}, extra in "
            f"the graph (not data columns) {extra}; pass a graph over exactly the data's columns"
        )
    frame = validate_frame(data, source="direction data")
    g = check_dag(g)
    return to_digraph(g, nodes=columns), frame


# ----------------------------------------------------------------------------------------------------------
# evaluation on simulated cause-effect pairs
# ----------------------------------------------------------------------------------------------------------
def _nongaussian(rng: np.random.Generator, n: int) -> np.ndarray:
    """``sign(e)|e|^q`` noise, ``q`` uniform on ``[0.5, 0.8] U [1.2, 2.0]`` by length (as bnrl's benchmark)."""
    from bnrl.data.synthetic import NONGAUSSIAN_Q_RANGES

    ranges = np.asarray(NONGAUSSIAN_Q_RANGES)
    lengths = ranges[:, 1] - ranges[:, 0]
    k = rng.choice(len(ranges), p=lengths / lengths.sum())
    q = rng.uniform(*ranges[k])
    e = rng.standard_normal(n)
    z = np.sign(e) * np.abs(e) ** q
    return (z - z.mean()) / z.std()


def _random_monotone(rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray]:
    family = int(rng.integers(3))
    b = float(rng.uniform(0.5, 1.5))
    if family == 0:
        return lambda t: t + b * t**3
    if family == 1:
        return lambda t: np.exp(b * t)
    c = float(rng.uniform(1.0, 3.0))
    return lambda t: np.tanh(c * t) + b * 0.3 * t


def simulate_pairs(kind: str, n_pairs: int = 50, n: int = 1000, seed: int = 0):
    """``n_pairs`` simulated cause-effect pairs with known direction: a list of ``(a, b, truth)``.

    ``truth = +1`` means ``a -> b`` and ``-1`` means ``b -> a``; the order of cause and effect is shuffled
    with probability 1/2 per pair (so a judge with a positional bias scores 50%). One
    ``numpy.random.default_rng(seed)`` draws everything. Generating models (cause ``c``, effect ``e``):

    * ``"linear_nongaussian"``: ``c = s_1``, ``e = w c + s_2`` with ``|w| ~ U[0.5, 2]``, random sign, and
      ``s_i`` independent unit-variance ``sign(z)|z|^q`` noises, ``z ~ N(0, 1)``, ``q ~ U([0.5, 0.8] U
      [1.2, 2])`` per noise (the bnrl benchmark's LiNGAM noise).
    * ``"nonlinear_anm"``: ``c ~ U[-2, 2]`` (half the pairs) or a two-component Gaussian mixture
      (``N(-1, 0.5^2)`` and ``N(1, 0.5^2)``, equal weights), ``e = f(c) + sigma sd(f(c)) z`` with ``z ~ N(0,
      1)``, ``sigma ~ U[0.1, 0.5]`` and ``f`` one of ``t + b t^3``, ``exp(b t)``, ``tanh(a t) + 0.3 b t``
      (``b ~ U[0.5, 1.5]``, ``a ~ U[1, 3]``; Hoyer et al. 2009 style).
    * ``"multiplicative"``: ``c ~ U[0, 2]``, ``e = g(c) exp(sigma z)`` with ``g`` one of ``1 + c^b``,
      ``exp(b c / 2)``, ``1 + tanh(2 c)`` (``b ~ U[0.5, 2]``), ``z ~ N(0, 1)``, ``sigma ~ U[0.2, 0.6]``: the
      noise scales with the signal (an additive noise model holds only after ``log``).
    """
    if kind not in PAIR_KINDS:
        raise ConfigError(f"kind must be one of {PAIR_KINDS}, got {kind!r}")
    for name, v, lo in (("n_pairs", n_pairs, 1), ("n", n, _MIN_SAMPLES)):
        if isinstance(v, bool) or not isinstance(v, Integral) or v < lo:
            raise ConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(int(n_pairs)):
        if kind == "linear_nongaussian":
            c = _nongaussian(rng, n)
            w = float(rng.uniform(0.5, 2.0)) * (1 if rng.random() < 0.5 else -1)
            e = w * c + _nongaussian(rng, n)
        elif kind == "nonlinear_anm":
            if rng.random() < 0.5:
                c = rng.uniform(-2, 2, n)
            else:
                c = rng.normal(np.where(rng.random(n) < 0.5, -1.0, 1.0), 0.5)
            f = _random_monotone(rng)(c)
            sigma = float(rng.uniform(0.1, 0.5))
            e = f + sigma * f.std() * rng.standard_normal(n)
        else:
            c = rng.uniform(0, 2, n)
            family = int(rng.integers(3))
            b = float(rng.uniform(0.5, 2.0))
            g = 1 + c**b if family == 0 else (np.exp(b * c / 2) if family == 1 else 1 + np.tanh(2 * c))
            e = g * np.exp(float(rng.uniform(0.2, 0.6)) * rng.standard_normal(n))
        if rng.random() < 0.5:
            out.append((c, e, 1))
        else:
            out.append((e, c, -1))
    return out


def evaluate_judges(
    kinds: Sequence[str] = PAIR_KINDS,
    n_pairs: int = 50,
    n: int = 1000,
    seed: int = 0,
    judges=None,
    weights=None,
    n_jobs: int = 1,
    backend: str = "process",
) -> pd.DataFrame:
    """Accuracy of each judge and of the ensemble on :func:`simulate_pairs` of each kind.

    Returns one row per kind: ``kind, n_pairs, n``, one accuracy column per judge and ``ensemble`` (the
    fraction of pairs whose score has the sign of the true direction; a score of exactly 0 counts as half).
    The ensemble is :func:`combine_scores` over the pairs of that kind (the same population rule as over the
    arcs of a graph; labels unused). ``seed + i`` seeds the ``i``-th kind.
    """
    ens = DirectionEnsemble(judges, weights, n_jobs=n_jobs, backend=backend)
    rows = []
    for i, kind in enumerate(kinds):
        pairs = simulate_pairs(kind, n_pairs, n, seed + i)
        truth = np.array([t for _, _, t in pairs], dtype="float64")
        judged = ens.judge_pairs([(a, b) for a, b, _ in pairs])
        row: dict[str, object] = {"kind": kind, "n_pairs": int(n_pairs), "n": int(n)}
        for col in [*ens.judge_names, "score"]:
            s = np.sign(judged[col].to_numpy())
            acc = float(np.mean(np.where(s == 0, 0.5, s == truth)))
            row["ensemble" if col == "score" else col] = acc
        rows.append(row)
    return pd.DataFrame(rows)
