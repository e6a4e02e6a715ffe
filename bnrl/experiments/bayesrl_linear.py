"""``bnrl bayesrl --env linear``: one LQ agent on the DC servo motor, logged per episode, resumable.

:func:`run_linear_logged` plays ``episodes`` episodes of :func:`bnrl.bayesrl.lq.run_lq` (50 plant steps each)
and writes ``out/log.csv`` with one row per episode:

* ``episode`` (1-based);
* ``return``: the undiscounted return of the episode, ``-cost`` (the motor's quadratic cost, terminal cost
  included, see :mod:`bnrl.envs.linear_control`), so returns are negative;
* ``regret``: cumulative ``oracle_return - return``, where the oracle (the LQR gain of the true plant,
  *exactly* optimal for this task) plays the same starts and disturbances. Its expectation is the regret
  against the env's exact optimal value; the common random numbers take the disturbances' own noise out.

The run's state is saved atomically to ``out/checkpoint.pt`` every 10 episodes and at the end; calling
again with the same arguments resumes and writes the same log as an uninterrupted run. A checkpoint from
another agent, env or seed is refused with a :class:`~bnrl.errors.ConfigError` naming the field.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from bnrl.bayesrl.lq import AGENTS, LQConfig, run_lq
from bnrl.checks import check_bool, check_choice, check_int
from bnrl.errors import ConfigError
from bnrl.io import atomic_write_frame

__all__ = ["AGENTS", "LOG_COLUMNS", "run_linear_logged"]

LOG_COLUMNS = ("episode", "return", "regret")


def run_linear_logged(agent: str, episodes: int, seed: int, out: Path, progress: bool) -> pd.DataFrame:
    """Play ``episodes`` episodes of ``agent`` (``psrl`` = Thompson-sampling LQ, ``ce`` = certainty
    equivalence, ``oracle``) with ``seed``; write and return ``out/log.csv`` (columns :data:`LOG_COLUMNS`)."""
    check_choice("agent", agent, AGENTS, hint="on the linear task psrl is Thompson-sampling LQ control")
    episodes = check_int("episodes", episodes, minimum=1)
    seed = check_int("seed", seed, minimum=0)
    check_bool("progress", progress)
    if out is None or not isinstance(out, str | Path):
        raise ConfigError(f"out must be a folder path, got {out!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out={str(out)!r} is a file; give a folder for log.csv and checkpoint.pt")
    ckpt = out / "checkpoint.pt"
    if (out / "log.csv").exists() and not ckpt.exists():
        raise ConfigError(f"{out} holds a log.csv but no checkpoint.pt, so it is not a resumable linear run; "
                          "use another out folder")
    frame = run_lq(LQConfig(agent=agent, episodes=episodes, seed=seed, checkpoint=str(ckpt), progress=progress))
    log = frame.loc[:, list(LOG_COLUMNS)]
    atomic_write_frame(log, out / "log.csv", index=False)
    return log
