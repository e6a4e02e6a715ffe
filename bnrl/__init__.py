"""bnrl: Bayesian networks and reinforcement learning for intelligent control under uncertainty.

The library behind the notebook workbench. Each part of the paper lives in its own module; see the README's
map from paper sections and equations to modules and notebooks.
"""

from __future__ import annotations

from bnrl import _quiet  # noqa: F401  (must run before pgmpy is imported)
from bnrl.errors import BnrlError

__version__ = "0.1.0"
__all__ = ["BnrlError", "__version__"]
