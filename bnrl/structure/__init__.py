"""Structure search over DAGs. :mod:`bnrl.structure.exact` holds the exact, score-optimal oracle."""

from bnrl.structure.exact import MAX_EXACT_D, MAX_EXACT_D_EQUAL, ExactResult, ExactSearchTimeout, exact_search

__all__ = ["MAX_EXACT_D", "MAX_EXACT_D_EQUAL", "ExactResult", "ExactSearchTimeout", "exact_search"]
