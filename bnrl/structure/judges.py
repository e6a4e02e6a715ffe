"""Pairwise causal-direction judges (Sec. 3.2, Fig. 7): each says which way one arc of a learned DAG points.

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

Their combination is :mod:`bnrl.structure.direction`; the pair a judge sees for an arc inside a graph is
:mod:`bnrl.structure.arc_pairs`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
from scipy.special import digamma

from bnrl.checks import check_choice, check_int
from bnrl.data.pairs import MIN_SAMPLES  # the fewest samples a judge accepts
from bnrl.errors import ConstantColumnError, DataError

__all__ = [
    "DEFAULT_JUDGES",
    "JUDGES",
    "LINEAR_JUDGES",
    "anm_hsic",
    "as_sample",
    "igci",
    "likelihood_ratio",
    "reci",
]

Judge = Callable[[np.ndarray, np.ndarray], float]


# ----------------------------------------------------------------------------------------------------------
# input handling
# ----------------------------------------------------------------------------------------------------------
def as_sample(v, name: str) -> np.ndarray:
    """``v`` as a finite 1-D float64 sample (an ``n x 1`` or ``1 x n`` array is flattened); DataError if not."""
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
    xv, yv = as_sample(x, "x"), as_sample(y, "y")
    if len(xv) != len(yv):
        raise DataError(f"x and y must have the same length, got {len(xv)} and {len(yv)}")
    if len(xv) < MIN_SAMPLES:
        raise DataError(f"a direction judge needs at least {MIN_SAMPLES} samples, got {len(xv)}")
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
    check_choice("method", method, ("entropy", "tanh", "skew"))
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
    sx = np.sign(np.mean(x**3)) or 1.0  # method == "skew"
    sy = np.sign(np.mean(y**3)) or 1.0
    xs, ys = x * sx, y * sy
    return float(np.mean(xs * ys)) * float(np.mean(xs**2 * ys - xs * ys**2))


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
    quantiles (scipy ``make_lsq_spline``). ``"gp"``: Gaussian-process regression as in Hoyer et al. and
    causal-learn (sklearn, RBF + white noise, marginal-likelihood hyperparameters fitted on 200 of the points);
    slower, and no more accurate on :func:`simulate_pairs` (``benchmarks/bench_direction.py`` times both; see
    ``docs/readings.md``).
    """
    check_choice("regressor", regressor, ("spline", "gp"))
    x, y = _pair(x, y)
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
    check_choice("estimator", estimator, ("entropy", "slope"))
    check_choice("reference", reference, ("uniform", "gaussian"))
    x, y = _pair(x, y)
    if reference == "uniform":
        x = (x - x.min()) / (x.max() - x.min())
        y = (y - y.min()) / (y.max() - y.min())
    if estimator == "entropy":
        c_xy = _spacing_entropy(y) - _spacing_entropy(x)
        return float(-2.0 * c_xy)

    def slope(a: np.ndarray, b: np.ndarray) -> float:
        order = np.argsort(a, kind="stable")
        da, db = np.diff(a[order]), np.diff(b[order])
        ok = (da != 0) & (db != 0)
        return float(np.mean(np.log(np.abs(db[ok] / da[ok])))) if ok.any() else 0.0

    return float(slope(y, x) - slope(x, y))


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
    check_int("degree", degree, minimum=1)
    x, y = _pair(x, y)
    x = (x - x.min()) / (x.max() - x.min())
    y = (y - y.min()) / (y.max() - y.min())

    def mse(a: np.ndarray, b: np.ndarray) -> float:
        fit = np.polynomial.Polynomial.fit(a, b, int(degree))
        return float(np.mean((b - fit(a)) ** 2))

    tiny = 1e-15
    return float(math.log(mse(y, x) + tiny) - math.log(mse(x, y) + tiny))


# ----------------------------------------------------------------------------------------------------------
# registry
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

#: The judges whose assumptions a linear SEM with non-Gaussian noise meets (a choice by model class, made
#: before seeing any answers): IGCI and RECI are not built for linear relations and are below chance there.
LINEAR_JUDGES: tuple[str, ...] = ("likelihood_ratio", "anm_hsic")
