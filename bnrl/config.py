"""Run-wide settings read from the environment."""

from __future__ import annotations

import os

QUICK_ENV = "BNRL_QUICK"


def quick_mode() -> bool:
    """True when notebooks and examples should shrink their loops (``BNRL_QUICK=1``).

    The test suite and ``bnrl report --quick`` set it; a user running a notebook by hand gets the full run.
    """
    return os.environ.get(QUICK_ENV, "0").strip().lower() not in ("", "0", "false", "no")


def scaled(full: int, quick: int) -> int:
    """Pick a loop size: ``quick`` in quick mode, ``full`` otherwise."""
    return quick if quick_mode() else full
