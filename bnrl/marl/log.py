"""The per-episode training log every trainer writes to ``log.csv`` (one row per episode)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bnrl.io import atomic_write_frame

LOG_COLUMNS = ("episode", "return", "critic_loss", "actor_loss")
"""Columns every trainer's ``log.csv`` starts with (``return`` = mean return per agent)."""


@dataclass
class EpisodeLog:
    """Per-episode rows; ``frame()`` gives the DataFrame, ``write(path)`` the CSV (atomically)."""

    rows: list[dict[str, float]] = field(default_factory=list)

    def append(self, **row: float) -> None:
        self.rows.append(row)

    def frame(self) -> pd.DataFrame:
        frame = pd.DataFrame(self.rows)
        if frame.empty:
            frame = pd.DataFrame(columns=list(LOG_COLUMNS))
        return frame

    def write(self, path: str | os.PathLike) -> Path:
        return atomic_write_frame(self.frame(), path, index=False)

    def state_dict(self) -> dict[str, Any]:
        return {"rows": json.dumps(self.rows)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rows = json.loads(state["rows"])


def nanmean(values: list[float]) -> float:
    """Mean of ``values``, NaN when empty (an episode in which no update happened)."""
    return float(np.mean(values)) if values else float("nan")


def log_round(log: EpisodeLog, first_episode: int, ep_return: np.ndarray, critic_losses: list[float],
              actor_losses: list[float], global_step: int, max_cycles: int) -> int:
    """Log a round of ``len(ep_return)`` episodes collected side by side; return the next episode number.

    Row ``first_episode + j``: ``return`` = episode j's return averaged over agents (``ep_return [count, n]``);
    ``critic_loss``/``actor_loss`` = the means over the round's updates (shared by its episodes, which
    ran during them); ``steps`` = transitions collected up to episode j, counting the round's episodes as
    if laid end to end (with one environment, the step count at the episode's end).
    """
    count = len(ep_return)
    c_loss, a_loss = nanmean(critic_losses), nanmean(actor_losses)
    for j in range(count):
        log.append(episode=first_episode + j, **{"return": float(ep_return[j].mean())}, critic_loss=c_loss,
                   actor_loss=a_loss, steps=global_step - (count - 1 - j) * max_cycles)
    return first_episode + count
