"""Silence pgmpy's own import-time deprecation notices.

pgmpy 1.1 imports its deprecated ``pgmpy.estimators`` package from inside ``pgmpy.inference``; the
FutureWarning it prints is about pgmpy's internals, not about bnrl's calls (bnrl uses ``causal_discovery``,
``parameter_estimator`` and ``structure_score``). Only that message is filtered.
"""

from __future__ import annotations

import warnings

warnings.filterwarnings("ignore", message=r"`pgmpy\.estimators\.", category=FutureWarning)
