"""A structured prior over RiverSwim's dynamics, shared across states, fitted by NUTS: PSRL on any Pyro model.

The independent prior of :mod:`bnrl.models.dynamics` learns each P(. | s, a) from that pair's own visits. But
a river is one river: the current pushes every interior state the same way. The hierarchical model says so,
over *relative moves* m in (-1, 0, +1) (left, stay, right; clipped at the banks):

    phi_a ~ Dirichlet(1, 1, 1),    kappa_a ~ LogNormal(pool_loc, pool_scale)      (per action: the current)
    theta_{s, a} ~ Dirichlet(kappa_a phi_a)                                       (interior states s)
    theta_{s, a} ~ Dirichlet(end_concentration)                                   (the two banks)
    move counts n_{s, a} ~ Multinomial(theta_{s, a})

so the interior states share one unknown move distribution per action (the "current strength" phi_a) and
``kappa_a`` says how alike they are, learnt from the data. The model also encodes the river's support
(a swim moves at most one state), which the independent prior does not know. theta is integrated out
(Dirichlet-multinomial) for NUTS, which then samples only the six hyperparameters; given them, theta_{s, a}
| data is Dirichlet(kappa_a phi_a + n_{s, a}) exactly, which is how every episode's MDP is drawn.

:class:`MCMCDynamics` is the general piece: it wraps any Pyro model with named sites, refits it by NUTS on
a doubling schedule (when the number of observed transitions has doubled since the last fit, as UCRL2's
epochs do), keeps every fit's ArviZ summary (R-hat, ESS), and gives PSRL ``sample_mdp(rng)`` from a fresh
posterior draw each episode (between refits: another draw from the last chain, combined with all data
seen so far through the model's exact conditional). Rewards keep the independent Normal-Gamma posterior.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyro
import pyro.distributions as dist
import torch

from bnrl.errors import ConfigError
from bnrl.models.dirichlet import sample_dirichlet
from bnrl.models.dynamics import TabularPosterior, TabularPrior

__all__ = ["MCMCDynamics", "RiverPriorConfig", "arviz_summary", "fit_nuts", "move_counts",
           "river_dynamics", "river_model"]

_DTYPE = torch.float64
MOVES = np.array([-1, 0, 1])


@dataclass
class RiverPriorConfig:
    """Hyperparameters of the hierarchical river prior and of its NUTS refits."""

    pool_loc: float = math.log(10.0)
    """log-scale location of each action's pooling strength kappa_a"""
    pool_scale: float = 1.5
    """log-scale spread of kappa_a (wide: how alike the states are is learnt)"""
    end_concentration: float = 0.5
    """Dirichlet concentration of the two banks' own move distributions"""
    reward_mean: float = 0.0
    """Normal-Gamma prior of the rewards (as PSRL's)"""
    reward_kappa: float = 1.0
    """prior pseudo-count on each reward mean"""
    reward_shape: float = 1.0
    """Gamma shape of each reward precision"""
    reward_rate: float = 0.1
    """Gamma rate of each reward precision"""
    num_samples: int = 50
    """NUTS draws kept per refit"""
    warmup_steps: int = 50
    """NUTS warm-up steps per refit"""
    max_tree_depth: int = 4
    """NUTS's tree depth cap (the six-dimensional posterior needs no deeper trees; each level doubles the cost)"""
    first_fit: int = 100
    """transitions before the first NUTS fit (until then the hyperparameters are prior draws; the states'
    move distributions are always conditioned on all data)"""

    def __post_init__(self) -> None:
        for name in ("pool_scale", "end_concentration", "reward_kappa", "reward_shape", "reward_rate"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("num_samples", "warmup_steps", "max_tree_depth", "first_fit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {v!r}")


def move_counts(counts: np.ndarray) -> np.ndarray:
    """Transition counts ``[S, A, S]`` as relative-move counts ``[S, A, 3]`` (left, stay, right).

    A move of more than one state has no place in the river model: :class:`ConfigError` says so.
    """
    S = counts.shape[0]
    out = np.zeros((S, counts.shape[1], 3))
    for k, m in enumerate(MOVES):
        for s in range(S):
            out[s, :, k] += counts[s, :, s + m] if 0 <= s + m < S else 0.0
    if not np.isclose(out.sum(), counts.sum()):
        raise ConfigError("the river prior needs moves of at most one state; the data holds longer jumps, so "
                          "use the independent prior (agent psrl) for this env")
    return out


def river_model(moves: torch.Tensor, pool_loc: float, pool_scale: float) -> None:
    """The hierarchical river prior with theta integrated out (Pyro; sites ``phi``, ``kappa``, ``moves``).

    ``moves [n_interior, A, 3]``: the interior states' relative-move counts. ``phi [A, 3]`` and ``kappa [A]``
    sit in ``pyro.plate("actions", A)``; the counts are Dirichlet-multinomial given them, in plates
    ``interior`` x ``actions``.
    """
    n_int, A, _ = moves.shape
    with pyro.plate("actions", A, dim=-1):
        phi = pyro.sample("phi", dist.Dirichlet(torch.ones(A, 3, dtype=_DTYPE)))
        kappa = pyro.sample("kappa", dist.LogNormal(torch.tensor(pool_loc, dtype=_DTYPE),
                                                    torch.tensor(pool_scale, dtype=_DTYPE)))
        with pyro.plate("interior", n_int, dim=-2):
            pyro.sample("moves", dist.DirichletMultinomial(kappa[..., None] * phi, total_count=moves.sum(-1)),
                        obs=moves)


def fit_nuts(model: Callable, args: tuple, num_samples: int, warmup_steps: int, seed: int,
             max_tree_depth: int = 10):
    """Run NUTS (JIT-compiled) on ``model(*args)`` and return the :class:`pyro.infer.MCMC` object (one chain)."""
    from pyro.infer import MCMC, NUTS

    pyro.set_rng_seed(int(seed))
    kernel = NUTS(model, max_plate_nesting=2, max_tree_depth=max_tree_depth, jit_compile=True,
                  ignore_jit_warnings=True)
    mcmc = MCMC(kernel, num_samples=num_samples, warmup_steps=warmup_steps, disable_progbar=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mcmc.run(*args)
    return mcmc


def arviz_summary(mcmc) -> pd.DataFrame:
    """ArviZ's summary of an MCMC fit (``arviz.from_pyro``): mean, sd, HDI, ESS and R-hat per parameter.

    A single chain is split into its two halves first, so R-hat is the split R-hat (it compares the halves)
    instead of undefined.
    """
    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        idata = az.from_pyro(mcmc)
        post = idata.posterior
        if post.sizes["chain"] == 1:
            half = post.sizes["draw"] // 2
            split = {k: np.stack([v.values[0, :half], v.values[0, half:2 * half]]) for k, v in post.items()}
            idata = az.from_dict(posterior=split)
        return az.summary(idata, round_to=None)


class MCMCDynamics:
    """A PSRL dynamics posterior from any Pyro model with named sites, refitted by NUTS on a doubling schedule.

    Parameters
    ----------
    n_states, n_actions : int
        The MDP's sizes (rewards use the independent Normal-Gamma posterior of :class:`TabularPosterior`).
    model : callable
        A Pyro model; ``model_args(counts) -> tuple`` gives its arguments from the transition counts.
    draw_mdp : callable
        ``draw_mdp(sites, counts, rng) -> P [S, A, S]``: one MDP from one posterior draw ``sites`` (a dict of
        numpy arrays, one entry per sample site) and the data.
    prior_draws : callable
        ``prior_draws(n, seed) -> dict of arrays``: draws from the prior, used before the first fit.
    reward_prior : TabularPrior
        Its reward fields give the reward posterior.
    """

    def __init__(self, n_states: int, n_actions: int, model: Callable, model_args: Callable, draw_mdp: Callable,
                 prior_draws: Callable, reward_prior: TabularPrior, num_samples: int = 100,
                 warmup_steps: int = 100, seed: int = 0, max_tree_depth: int = 10, first_fit: int = 1):
        self.data = TabularPosterior(reward_prior)
        self.model, self.model_args, self.draw_mdp = model, model_args, draw_mdp
        self.num_samples, self.warmup_steps = num_samples, warmup_steps
        self.max_tree_depth, self.first_fit = max_tree_depth, first_fit
        self.draws = prior_draws(num_samples, seed)
        self.fitted_at = 0
        self.fits_: list[dict] = []
        self.last_mcmc_ = None

    def update_one(self, s: int, a: int, r: float, s_next: int) -> None:
        self.data.update_one(s, a, r, s_next)

    def refit_due(self) -> bool:
        n = int(self.data.n_.sum())
        return n >= 2 * self.fitted_at if self.fitted_at else n >= self.first_fit

    def refit(self, seed: int) -> None:
        """NUTS on all data so far; keeps its draws and its ArviZ summary's worst R-hat and ESS."""
        start = time.perf_counter()
        mcmc = fit_nuts(self.model, self.model_args(self.data.counts_), self.num_samples, self.warmup_steps, seed,
                        self.max_tree_depth)
        seconds = time.perf_counter() - start
        self.draws = {k: v.detach().cpu().numpy() for k, v in mcmc.get_samples().items()}
        self.fitted_at = int(self.data.n_.sum())
        summary = arviz_summary(mcmc)
        self.fits_.append({"transitions": self.fitted_at, "seconds": seconds,
                           "max_r_hat": float(summary["r_hat"].max()), "min_ess_bulk": float(summary["ess_bulk"].min())})
        self.last_mcmc_ = mcmc

    def sample_mdp(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """One MDP for this episode: refit if due, then a random chain draw through ``draw_mdp``."""
        if self.refit_due():
            self.refit(int(rng.integers(2**31)))
        k = int(rng.integers(len(next(iter(self.draws.values())))))
        sites = {name: v[k] for name, v in self.draws.items()}
        P = self.draw_mdp(sites, self.data.counts_, rng)
        _, R = self.data.sample_mdp(rng)
        return P, R

    def __getstate__(self):  # MCMC objects do not pickle; checkpoints keep the draws and the fit log
        state = dict(self.__dict__)
        state["last_mcmc_"] = None
        return state


def river_dynamics(n_states: int, n_actions: int, config: RiverPriorConfig | None = None,
                   seed: int = 0) -> MCMCDynamics:
    """:class:`MCMCDynamics` with :func:`river_model`: interior states share each action's move distribution."""
    cfg = config or RiverPriorConfig()
    if n_states < 3:
        raise ConfigError(f"the river prior needs at least 3 states (two banks and an interior), got {n_states}")
    S, A = n_states, n_actions

    def model_args(counts):
        return (torch.as_tensor(move_counts(counts)[1:-1], dtype=_DTYPE), cfg.pool_loc, cfg.pool_scale)

    def prior_draws(n, seed_):
        rng = np.random.default_rng(seed_)
        return {"phi": sample_dirichlet(np.ones((A, 3)), rng, (n,)),
                "kappa": np.exp(cfg.pool_loc + cfg.pool_scale * rng.standard_normal((n, A)))}

    def draw_mdp(sites, counts, rng):
        moves = move_counts(counts)
        alpha = np.empty((S, A, 3))
        alpha[1:-1] = sites["kappa"][:, None] * sites["phi"] + moves[1:-1]
        alpha[[0, -1]] = cfg.end_concentration + moves[[0, -1]]
        theta = sample_dirichlet(np.maximum(alpha, 1e-12), rng)
        P = np.zeros((S, A, S))
        states = np.arange(S)
        for k, m in enumerate(MOVES):
            np.add.at(P, (states[:, None], np.arange(A)[None, :], np.clip(states + m, 0, S - 1)[:, None]),
                      theta[:, :, k])
        return P

    reward_prior = TabularPrior(S, A, 1.0, cfg.reward_mean, cfg.reward_kappa, cfg.reward_shape, cfg.reward_rate)
    return MCMCDynamics(S, A, river_model, model_args, draw_mdp, prior_draws, reward_prior,
                        cfg.num_samples, cfg.warmup_steps, seed, cfg.max_tree_depth, cfg.first_fit)
