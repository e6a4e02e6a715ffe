"""Every structure score by its name: :func:`make_score` is the one place a name (``--score``, ``score=``,
:attr:`~bnrl.structure.rlss.RLSSConfig.score`) becomes a score object.

Each score class declares what it supports as class attributes, which the learners read instead of probing
for methods:

* ``kind`` -- ``"linear-gaussian"``, ``"non-gaussian"``, ``"discrete"`` or ``"additive"``;
* ``data_type`` -- ``"continuous"`` (real numbers) or ``"discrete"`` (states);
* ``supports_local_costs`` -- ``batch_local_scores(node, masks)`` returns the node's local costs (whose sum
  over nodes is the graph's score), which tabu search, the order search and the exact DP use directly; a
  score without it gives residual sums of squares (``batch_local_rss``) that eq. 11's local formula turns into
  costs;
* ``supports_fit_floor`` -- ``fit_floor()`` returns a lower bound of every graph's cost (RLSS normalises eq.
  13's ``S`` between it and the empty graph's cost; without it RLSS takes the complete graph's fit term);
* ``supports_missing`` -- the score takes a table with missing cells (each family scored on the rows where it
  is observed); the others refuse one.

All scores are costs: LOWER IS BETTER (eqs. 10, 11 and 14 minimise).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bnrl.checks import check_choice
from bnrl.errors import ConfigError
from bnrl.scores.additive import AdditiveScore
from bnrl.scores.discrete import BDeuScore, DiscreteBICScore
from bnrl.scores.linear import BICScore, GRSSScore
from bnrl.scores.nongaussian import NonGaussianScore

__all__ = ["SCORES", "SCORE_NAMES", "ScoreSpec", "make_score", "score_class"]


@dataclass(frozen=True)
class ScoreSpec:
    """A named score: its class, the options the name fixes, and what it models (for messages)."""

    cls: type
    about: str
    fixed: dict = field(default_factory=dict)


#: The scores by name.
SCORES: dict[str, ScoreSpec] = {
    "bic": ScoreSpec(BICScore, "eq. 11, a linear-Gaussian model with one noise variance per node",
                     {"variance": "nonequal"}),
    "bic_equal": ScoreSpec(BICScore, "a linear-Gaussian model with one shared noise variance", {"variance": "equal"}),
    "grss": ScoreSpec(GRSSScore, "cross-validated linear residuals", {"variance": "nonequal"}),
    "nongauss": ScoreSpec(NonGaussianScore, "it scores each variable's non-Gaussian residual on its parents"),
    "discrete_bic": ScoreSpec(DiscreteBICScore, "eq. 10 with categorical CPTs"),
    "bdeu": ScoreSpec(BDeuScore, "the BDeu marginal likelihood of categorical CPTs"),
    "additive": ScoreSpec(AdditiveScore, "ridge B-spline regressions per node, BIC with effective degrees of freedom"),
}
#: Values of ``name`` in :func:`make_score`.
SCORE_NAMES: tuple[str, ...] = tuple(SCORES)


def _spec(name: str) -> ScoreSpec:
    return SCORES[check_choice("score", name, SCORE_NAMES, hint="the structure scores of bnrl.scores")]


def score_class(name: str) -> type:
    """The class of score ``name`` (its capability attributes, module docstring); ConfigError for an unknown
    name, listing :data:`SCORE_NAMES`."""
    return _spec(name).cls


def make_score(name: str, table, **options):
    """The score object of ``name`` (:data:`SCORE_NAMES`) on ``table`` (a DataFrame or array: real numbers,
    or states for ``discrete_bic`` / ``bdeu``); ``options`` go to the class (e.g. ``equivalent_sample_size``
    of ``bdeu``, ``penalty`` of ``additive``). Unknown ``name``: ConfigError listing the names."""
    spec = _spec(name)
    clash = sorted(set(options) & set(spec.fixed))
    if clash:
        raise ConfigError(f"score {name!r} fixes {', '.join(f'{k}={spec.fixed[k]!r}' for k in clash)}; drop "
                          f"the option(s) or pick the score of the other setting ({', '.join(SCORE_NAMES)})")
    return spec.cls(table, **{**options, **spec.fixed})
