"""bnrl: Bayesian networks and reinforcement learning for intelligent control under uncertainty.

The library behind the notebook workbench. Each part of the paper lives in its own module; see
``docs/library.md`` for the map from paper sections and equations to modules, and ``docs/notebooks.md`` for
the notebooks.
"""

from __future__ import annotations

from bnrl import _quiet  # noqa: F401  (must run before pgmpy is imported)
from bnrl.errors import BnrlError

__version__ = "0.1.0"
__all__ = ["BnrlError", "__version__"]
