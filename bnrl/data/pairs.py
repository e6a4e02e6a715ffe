"""Simulated cause-effect pairs with a known direction, for measuring the direction judges (Sec. 3.2).

:func:`simulate_pairs` draws pairs of three kinds (:data:`PAIR_KINDS`), each built for one family of judges;
:func:`bnrl.structure.direction.evaluate_judges` scores the judges on them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bnrl.checks import check_choice, check_int
from bnrl.data.synthetic import NONGAUSSIAN_Q_RANGES

__all__ = ["MIN_SAMPLES", "PAIR_KINDS", "simulate_pairs"]

#: The fewest samples a direction judge accepts (:mod:`bnrl.structure.judges`), so the shortest pair drawn.
MIN_SAMPLES = 10

#: Kinds of simulated cause-effect pairs (:func:`simulate_pairs`).
PAIR_KINDS: tuple[str, ...] = ("linear_nongaussian", "nonlinear_anm", "multiplicative")


def _nongaussian(rng: np.random.Generator, n: int) -> np.ndarray:
    """``sign(e)|e|^q`` noise, ``q`` uniform on ``[0.5, 0.8] U [1.2, 2.0]`` by length (as bnrl's benchmark)."""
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
    check_choice("kind", kind, PAIR_KINDS)
    n_pairs, n = check_int("n_pairs", n_pairs, minimum=1), check_int("n", n, minimum=MIN_SAMPLES)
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
