"""Linear NOTEARS (Zheng, Aragam, Ravikumar & Xing, NeurIPS 2018), least-squares loss.

Solves ``min_W  1/(2n) ||X - X W||_F^2 + lambda1 ||W||_1  subject to  h(W) = tr(exp(W o W)) - d = 0`` with the
augmented Lagrangian of the paper (``rho`` raised tenfold until ``h`` shrinks by 4x, then ``alpha += rho h``).
Each inner problem is smooth after the usual split ``W = W+ - W-`` (``W+, W- >= 0``, the diagonal held at 0)
and is solved by ``scipy.optimize.minimize(method="L-BFGS-B")``; ``h`` and its gradient are eq. 12's
:func:`bnrl.structure.acyclicity.h_acyclicity` (``scipy.linalg.expm``). This is the
original ``notears/linear.py`` algorithm (the gCastle ``Notears`` class uses the polynomial ``h`` of Yu et al.
2019 instead). Weights ``|w| <= w_threshold`` are dropped at the end.

``W[i, j]`` is the weight of the edge ``i -> j`` (row -> column, the bnrl convention). The data are centred.
The search starts at ``W = 0`` and has no random step, so it is deterministic; ``seed`` is accepted for a
uniform interface and only fixes the result's provenance.
"""

from __future__ import annotations

import contextlib

import numpy as np

from bnrl.checks import check_int, check_number
from bnrl.errors import ConfigError
from bnrl.structure.acyclicity import h_acyclicity

__all__ = ["notears_linear", "single_thread_blas"]


def notears_linear(
    X: np.ndarray,
    lambda1: float = 0.1,
    w_threshold: float = 0.3,
    max_iter: int = 100,
    h_tol: float = 1e-8,
    rho_max: float = 1e16,
    seed: int = 0,
) -> np.ndarray:
    """Weighted adjacency ``W`` (``d x d``, row -> column) estimated by linear NOTEARS.

    Parameters
    ----------
    X
        ``n x d`` array of samples (centred here; the input is not modified).
    lambda1
        L1 penalty (default 0.1, the NOTEARS paper's value for the linear Gaussian experiments).
    w_threshold
        Entries with ``|w| <= w_threshold`` are set to 0 (default 0.3).
    max_iter, h_tol, rho_max
        Dual-ascent steps at most; stop once ``h(W) <= h_tol`` or ``rho >= rho_max``.
    seed
        Unused by the (deterministic) optimisation; kept so every baseline takes a seed.

    Raises
    ------
    ConfigError
        A non-2-D ``X`` or an out-of-range option.
    """
    import scipy.optimize as sopt

    X = np.asarray(X, dtype="float64")
    if X.ndim != 2 or X.shape[1] < 2 or X.shape[0] < 1:
        raise ConfigError(f"X must be an n x d array with d >= 2, got shape {X.shape}")
    lambda1 = check_number("lambda1", lambda1, minimum=0)
    w_threshold = check_number("w_threshold", w_threshold, minimum=0)
    h_tol = check_number("h_tol", h_tol, above=0)
    rho_max = check_number("rho_max", rho_max, above=0)
    max_iter = check_int("max_iter", max_iter, minimum=1)

    n, d = X.shape
    X = X - X.mean(axis=0, keepdims=True)

    def _loss(W):
        R = X - X @ W
        return 0.5 / n * (R**2).sum(), -1.0 / n * X.T @ R

    def _h(W):
        return h_acyclicity(W, grad=True)  # eq. 12 and its gradient

    def _adj(w):
        return (w[: d * d] - w[d * d :]).reshape(d, d)

    def _func(w):
        W = _adj(w)
        loss, g_loss = _loss(W)
        h, g_h = _h(W)
        obj = loss + 0.5 * rho * h * h + alpha * h + lambda1 * w.sum()
        g_smooth = g_loss + (rho * h + alpha) * g_h
        return obj, np.concatenate((g_smooth + lambda1, -g_smooth + lambda1), axis=None)

    w_est, rho, alpha, h = np.zeros(2 * d * d), 1.0, 0.0, np.inf
    bounds = [(0, 0) if i == j else (0, None) for _ in range(2) for i in range(d) for j in range(d)]
    with single_thread_blas():
        for _ in range(int(max_iter)):
            w_new, h_new = w_est, h
            while rho < rho_max:
                sol = sopt.minimize(_func, w_est, method="L-BFGS-B", jac=True, bounds=bounds)
                w_new = sol.x
                h_new, _ = _h(_adj(w_new))
                if h_new > 0.25 * h:
                    rho *= 10
                else:
                    break
            w_est, h = w_new, h_new
            alpha += rho * h
            if h <= h_tol or rho >= rho_max:
                break
    W = _adj(w_est)
    W[np.abs(W) <= w_threshold] = 0.0
    return W


@contextlib.contextmanager
def single_thread_blas():
    """Limit BLAS to one thread for the block (via threadpoolctl, a scikit-learn dependency).

    The optimisers here make many tiny ``d x d`` and ``n x d`` products; with several BLAS threads on a
    busy machine the threads' spin-waiting made them 5-50x slower, and one thread is never slower at
    these sizes. A no-op if threadpoolctl is missing.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield
